//! `trellis dev vis-calib`: how well the tracker's soft visibility model predicts what the
//! simulator's Embree ray casts saw — the calibration figures of docs/tracker.md.
use super::{Labelled, VisibilityFlags};
use anyhow::Result;
use std::path::{Path, PathBuf};
use trellis_model::result::read_poses;

#[derive(clap::Args)]
pub struct Args {
    /// Sequence folders written by `trellis simulate`; `SEQDIR:RESDIR` evaluates the model at
    /// the poses the tracker solved (RESDIR/pose.csv) instead of the true ones.
    #[arg(value_name = "SEQDIR[:RESDIR]", required = true)]
    pub inputs: Vec<String>,
    #[command(flatten)]
    pub visibility: VisibilityFlags,
}

pub fn run(args: &Args) -> Result<()> {
    let model = args.visibility.model();
    // Per bin of v (tenths): (truly visible, all).
    let mut bins = [(0usize, 0usize); 10];
    // Per marker, [hidden, visible]: (sum of v, count).
    let mut per: Vec<[(f64, usize); 2]> = Vec::new();
    let mut names = Vec::new();
    let (mut ll, mut n) = (0.0, 0usize);
    for input in &args.inputs {
        let (dir, res) = input
            .split_once(':')
            .map_or((input.as_str(), None), |(a, b)| (a, Some(b)));
        let seq = Labelled::load(Path::new(dir))?;
        let (obs, truth) = (&seq.seq, &seq.truth);
        let s = &obs.subject;
        if !names.is_empty() && names != s.marker_names {
            anyhow::bail!("{dir}: another marker set than the sequences before it");
        }
        names = s.marker_names.clone();
        per.resize(s.n_markers(), [(0.0, 0); 2]);
        let poses: Vec<Option<Vec<f64>>> = match res {
            Some(r) => read_poses(&PathBuf::from(r).join("pose.csv"), s.nq)?,
            None => truth.poses.iter().cloned().map(Some).collect(),
        };
        let cameras = obs.rig.cameras.len();
        // The body the poses belong to: the simulated one at the true poses, the tracker's
        // calibrated one at its own.
        let body = match res {
            Some(r) => seq.result_body(Path::new(r))?,
            None => seq.true_body()?,
        };
        let body = body.as_ref().unwrap_or(s);
        let mut d = body.data();
        for (f, q) in poses.iter().enumerate().take(obs.meta.frames) {
            // Frames before the tracker found the subject have no pose to test.
            let Some(q) = q else { continue };
            body.set_pose(&mut d, q);
            let ms = body.markers(&d);
            let shapes = body.shapes(&d);
            for (c, cam) in obs.rig.cameras.iter().enumerate() {
                for m in 0..s.n_markers() {
                    if cam.project(&ms[m]).is_none_or(|u| !cam.in_image(&u)) {
                        continue;
                    }
                    let t = truth.visibility[f][m * cameras + c];
                    let v = model.visibility(&shapes, &ms[m], s.marker_bodies[m], cam);
                    let b = ((v * 10.0) as usize).min(9);
                    bins[b].0 += t as usize;
                    bins[b].1 += 1;
                    per[m][t as usize].0 += v;
                    per[m][t as usize].1 += 1;
                    let pd = model.detect_prob * v;
                    ll += if t { pd.ln() } else { (1.0 - pd).ln() };
                    n += 1;
                }
            }
        }
    }
    println!("v bin    truly visible");
    for (b, (t, k)) in bins.iter().enumerate() {
        println!(
            "{:.1}-{:.1}  {:6.3} of {k}",
            b as f64 / 10.0,
            (b + 1) as f64 / 10.0,
            *t as f64 / (*k).max(1) as f64
        );
    }
    for (m, p) in per.iter().enumerate() {
        println!(
            "{:5} hidden: mean v {:.3} ({})  visible: mean v {:.3} ({})",
            names[m],
            p[0].0 / p[0].1.max(1) as f64,
            p[0].1,
            p[1].0 / p[1].1.max(1) as f64,
            p[1].1
        );
    }
    println!(
        "mean log-likelihood of the truth's visibility: {:.4} per marker-camera ({n} pairs)",
        ll / n.max(1) as f64
    );
    Ok(())
}
