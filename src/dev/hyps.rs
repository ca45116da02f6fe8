//! `trellis dev hyps`: the trellis around a frame, hypothesis by hypothesis — how the toe/ankle
//! readings of docs/experiments.md were seen to stay among the kept hypotheses, and what
//! each one's likelihood charges it for.
use super::{check_frame, Labelled, TrackerFlags};
use anyhow::{bail, Context, Result};
use mujoco_rs::prelude::MjtObjBase;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Sequence folder written by `trellis simulate` (its truth/ gives the true pose).
    pub seqdir: PathBuf,
    /// First frame to print.
    #[arg(long, value_name = "FROM")]
    pub from: usize,
    /// Last frame to print (inclusive) [default: FROM].
    #[arg(long, value_name = "TO")]
    pub to: Option<usize>,
    /// Markers to break down (names of the sequence's marker set, e.g. RTOE RANK).
    #[arg(value_name = "MARKER", required = true)]
    pub markers: Vec<String>,
    /// Also print, per camera and named marker, P_D, the residual, the likelihood term and
    /// the body parts its ray to the camera passes within 3 cm of (what hides it).
    #[arg(long)]
    pub detail: bool,
    #[command(flatten)]
    pub tracker: TrackerFlags,
}

pub fn run(args: &Args) -> Result<()> {
    let seq = Labelled::load(&args.seqdir)?;
    let names = seq.names();
    let (from, to) = (args.from, args.to.unwrap_or(args.from));
    check_frame("--from", from, seq.seq.meta.frames, &args.seqdir)?;
    check_frame("--to", to, seq.seq.meta.frames, &args.seqdir)?;
    if to < from {
        bail!("--to {to} is before --from {from}");
    }
    let want: Vec<usize> = args
        .markers
        .iter()
        .map(|n| {
            names
                .iter()
                .position(|m| m == n)
                .with_context(|| format!("MARKER `{n}`: not in the marker set ({})", names.join(", ")))
        })
        .collect::<Result<_>>()?;
    let frames = seq.frames();
    let rig = &seq.seq.rig;
    let vis = args.tracker.visibility_model();
    let mut tr = seq.tracker(args.tracker.config())?;
    for (k, f) in frames.iter().enumerate().take(to + 1) {
        tr.push(&f.cameras);
        if k < from {
            continue;
        }
        // The tracker's body as it is now, and where the markers truly were (the simulated
        // body's, which the tracker's model of it may misplace).
        let s = tr.subject();
        let mut d = s.data();
        let tm = &seq.truth.markers[k];
        println!("frame {k}");
        // The shape the tracker has fitted by now, for the named markers.
        let shape = tr.body_shape();
        let offsets: Vec<String> = want
            .iter()
            .map(|&w| format!("{} {:.0}mm", names[w], 1e3 * shape.offsets[w].norm()))
            .collect();
        println!("  body: scale {:.4}, fitted offsets {}", shape.scale, offsets.join(" "));
        for (i, h) in tr.hypotheses(k).iter().enumerate() {
            let Some(q) = &h.qpos else { continue };
            s.set_pose(&mut d, q);
            let m = s.markers(&d);
            let parts: Vec<String> = want
                .iter()
                .map(|&w| {
                    let dets: Vec<String> = h
                        .labels
                        .iter()
                        .map(|l| {
                            l.iter()
                                .position(|x| *x == Some(w))
                                .map_or("-".into(), |p| p.to_string())
                        })
                        .collect();
                    format!(
                        "{} {:3.0}mm [{}]",
                        names[w],
                        1e3 * (m[w] - tm[w]).norm(),
                        dets.join(",")
                    )
                })
                .collect();
            // The likelihood's terms per marker (seen: ln P_D + Gaussian, σ = 1 px; missed:
            // ln(1 − P_D)).
            let shapes = s.shapes(&d);
            let mut ll = 0.0;
            let mut terms = vec![0.0; names.len()];
            for (c, cam) in rig.cameras.iter().enumerate() {
                for mk in 0..names.len() {
                    let Some(u) = cam.project(&m[mk]) else { continue };
                    let pd = vis
                        .detect_prob(&shapes, &m[mk], s.marker_bodies[mk], cam)
                        .min(1.0 - 1e-12);
                    let det = h.labels[c].iter().position(|x| *x == Some(mk));
                    let t = match det {
                        Some(q) => {
                            let r = frames[k].cameras[c][q] - u;
                            pd.ln() - 0.5 * r.norm_squared() - std::f64::consts::TAU.ln()
                        }
                        None => (1.0 - pd).ln(),
                    };
                    if args.detail && want.contains(&mk) {
                        let resid = det.map_or("-".to_string(), |q| {
                            format!("{:.2} px", (frames[k].cameras[c][q] - u).norm())
                        });
                        println!(
                            "      camera {c} {}: P_D {pd:.3}, residual {resid}, term {t:.2}",
                            names[mk]
                        );
                        // The parts the ray to the camera passes within 3 cm of.
                        let centre = cam.centre();
                        for sh in shapes.iter().filter(|sh| sh.clearance(&m[mk], &centre) < 0.03) {
                            let own = if sh.body == s.marker_bodies[mk] {
                                " (its own)"
                            } else {
                                ""
                            };
                            println!(
                                "         body {}{own}: clearance {:.1} mm",
                                s.model.id_to_name(MjtObjBase::mjOBJ_BODY, sh.body).unwrap_or("?"),
                                1e3 * sh.clearance(&m[mk], &centre)
                            );
                        }
                    }
                    terms[mk] += t;
                    ll += t;
                }
            }
            let pred_err: Vec<String> = match &h.predicted {
                Some(pq) => {
                    let mut dp = s.data();
                    s.set_pose(&mut dp, pq);
                    let pm = s.markers(&dp);
                    want.iter()
                        .map(|&w| format!("{:.0}", 1e3 * (pm[w] - tm[w]).norm()))
                        .collect()
                }
                None => vec![],
            };
            let named: Vec<String> = want.iter().map(|&w| format!("{}:{:.2}", names[w], terms[w])).collect();
            println!(
                "  {i} <- {:?} {:8.2}  {}  merged {}  ll {:.2} ({}) pred err [{}]",
                h.parent,
                h.log_prob,
                parts.join("  "),
                h.merged.len(),
                ll,
                named.join(" "),
                pred_err.join(",")
            );
        }
    }
    Ok(())
}
