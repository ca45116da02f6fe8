//! `trellis dev diagnose`: one frame of a result folder set against the truth — where each
//! marker truly was (the simulated body's) and where the tracker put it (its calibrated
//! body's), whether each camera truly saw it and what the visibility model says, and which
//! detection each side gives it.
use super::{check_frame, Labelled, VisibilityFlags};
use anyhow::Result;
use std::path::PathBuf;
use trellis_model::result::{read_labels, read_poses};
use trellis_model::truth::Label;

#[derive(clap::Args)]
pub struct Args {
    /// Sequence folder written by `trellis simulate` (with its truth/).
    pub seqdir: PathBuf,
    /// Result folder written by `trellis track` from that sequence.
    pub resdir: PathBuf,
    /// The frame to show.
    pub frame: usize,
    /// The visibility model whose v is shown.
    #[command(flatten)]
    pub visibility: VisibilityFlags,
}

pub fn run(args: &Args) -> Result<()> {
    let seq = Labelled::load(&args.seqdir)?;
    let (obs, truth, frame) = (&seq.seq, &seq.truth, args.frame);
    check_frame("FRAME", frame, obs.meta.frames, &args.seqdir)?;
    let s = &obs.subject;
    let cameras = obs.rig.cameras.len();
    let solved = read_poses(&args.resdir.join("pose.csv"), s.nq)?;
    let labels = read_labels(
        &args.resdir.join("labels.csv"),
        obs.meta.frames,
        cameras,
        &obs.meta.markers,
    )?;
    // Before the subject was found there is no solved pose: NaN shows as such below.
    let res_q = solved
        .get(frame)
        .cloned()
        .flatten()
        .unwrap_or_else(|| vec![f64::NAN; s.nq]);
    // Where the markers truly were and the parts of the body that made them; where the
    // tracker's calibrated body puts them at its pose.
    let (true_body, res_body) = (seq.true_body()?, seq.result_body(&args.resdir)?);
    let (true_body, res_body) = (true_body.as_ref().unwrap_or(s), res_body.as_ref().unwrap_or(s));
    let tm = truth.markers[frame].clone();
    let mut d = true_body.data();
    true_body.set_pose(&mut d, &truth.poses[frame]);
    let shapes = true_body.shapes(&d);
    let mut d = res_body.data();
    res_body.set_pose(&mut d, &res_q);
    let rm = res_body.markers(&d);
    let model = args.visibility.model();
    for m in 0..s.n_markers() {
        let (t, r) = (tm[m], rm[m]);
        println!(
            "  {:5} truth ({:6.3},{:6.3},{:6.3}) solved ({:6.3},{:6.3},{:6.3})",
            s.marker_names[m], t.x, t.y, t.z, r.x, r.y, r.z
        );
    }
    let nan = (f64::NAN, f64::NAN);
    for (c, cam) in obs.rig.cameras.iter().enumerate() {
        println!("camera {c}");
        let truth_labels = &truth.labels[frame][c];
        let res_labels = labels[frame].get(c).map_or(&[][..], Vec::as_slice);
        for m in 0..s.n_markers() {
            let name = &s.marker_names[m];
            let tv = truth.visibility[frame][m * cameras + c] as u8;
            let v = model.visibility(&shapes, &tm[m], s.marker_bodies[m], cam);
            let tu = cam.project(&tm[m]).map_or(nan, |u| (u.x, u.y));
            let ru = cam.project(&rm[m]).map_or(nan, |u| (u.x, u.y));
            let td: Vec<usize> = (0..truth_labels.len())
                .filter(|&i| matches!(&truth_labels[i], Label::Markers(ms) if ms.contains(&m)))
                .collect();
            let rd: Vec<usize> = (0..res_labels.len()).filter(|&i| res_labels[i] == Some(m)).collect();
            println!(
                "  {name:5} truth-vis {tv} model-v {v:.3} truth uv ({:7.1},{:7.1}) solved uv ({:7.1},{:7.1}) 3D err {:5.1} mm  truth det {td:?} tracker det {rd:?}",
                tu.0, tu.1, ru.0, ru.1, 1000.0 * (tm[m] - rm[m]).norm()
            );
        }
        for (i, p) in obs.observations.frames[frame].cameras[c].iter().enumerate() {
            let t = trellis_model::truth::label_text(&truth_labels[i], &s.marker_names);
            print!("[{i}:{t} ({:.1},{:.1})] ", p.x, p.y);
        }
        println!();
    }
    Ok(())
}
