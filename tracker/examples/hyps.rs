//! Developer view of the trellis around a frame: `cargo run --release -p trellis-tracker
//! --example hyps -- SEQDIR FROM TO MARKER...` prints, for each frame in FROM..=TO, every
//! retained hypothesis: its parent and score, the 3D error of the named markers against the
//! truth and the detection each took per camera, its likelihood at the solved pose (σ = 1 px,
//! no prediction spread) with the named markers' terms, and the error of its prediction.
//! HY_DETAIL=1 adds, per camera and named marker, P_D, the residual, the term, and the body
//! parts its ray to the camera passes within 3 cm of (what hides it).
use mujoco_rs::prelude::MjtObjBase;
use std::path::PathBuf;
use trellis_model::ObservedSequence;
use trellis_tracker::visibility::VisibilityModel;
use trellis_tracker::{Tracker, TrackerConfig};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let dir = PathBuf::from(&a[1]);
    let (from, to): (usize, usize) = (a[2].parse().unwrap(), a[3].parse().unwrap());
    let seq = ObservedSequence::load(&dir).unwrap();
    let names = seq.subject.marker_names.clone();
    let want: Vec<usize> = a[4..]
        .iter()
        .map(|n| names.iter().position(|m| m == n).unwrap())
        .collect();
    let truth: Vec<Vec<f64>> = std::fs::read_to_string(dir.join("truth/pose.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').skip(1).map(|v| v.parse().unwrap()).collect())
        .collect();
    let frames = seq.observations.frames.clone();
    let detail = std::env::var("HY_DETAIL").is_ok();
    let rig = seq.rig.clone();
    let mut tr = Tracker::new(seq.subject, seq.rig, TrackerConfig::default(), seq.meta.fps);
    for (k, f) in frames.iter().enumerate().take(to + 1) {
        tr.push(&f.cameras);
        if k < from {
            continue;
        }
        let s = tr.subject();
        let mut d = s.data();
        s.set_pose(&mut d, &truth[k]);
        let tm = s.markers(&d);
        println!("frame {k}");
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
            // The likelihood's terms per marker (seen: ln P_D + Gaussian, σ = 1 px; missed: ln(1 − P_D)).
            let vis = VisibilityModel::default();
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
                            pd.ln() - 0.5 * r.norm_squared() - (std::f64::consts::TAU).ln()
                        }
                        None => (1.0 - pd).ln(),
                    };
                    if detail && want.contains(&mk) {
                        let resid = det.map_or("-".to_string(), |q| {
                            format!("{:.2} px", (frames[k].cameras[c][q] - u).norm())
                        });
                        println!(
                            "      camera {c} {}: P_D {pd:.3}, residual {resid}, term {t:.2}",
                            names[mk]
                        );
                        // The parts the ray to the camera passes within 3 cm of.
                        for sh in shapes.iter().filter(|sh| sh.clearance(&m[mk], &cam.centre()) < 0.03) {
                            let own = if sh.body == s.marker_bodies[mk] {
                                " (its own)"
                            } else {
                                ""
                            };
                            println!(
                                "         body {}{own}: clearance {:.1} mm",
                                s.model.id_to_name(MjtObjBase::mjOBJ_BODY, sh.body).unwrap_or("?"),
                                1e3 * sh.clearance(&m[mk], &cam.centre())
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
            let detail: Vec<String> = want.iter().map(|&w| format!("{}:{:.2}", names[w], terms[w])).collect();
            println!(
                "  {i} <- {:?} {:8.2}  {}  merged {}  ll {:.2} ({}) pred err [{}]",
                h.parent,
                h.log_prob,
                parts.join("  "),
                h.merged.len(),
                ll,
                detail.join(" "),
                pred_err.join(",")
            );
        }
    }
}
