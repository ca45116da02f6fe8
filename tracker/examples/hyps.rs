//! Developer view of the trellis around a frame: `cargo run --release -p trellis-tracker
//! --example hyps -- SEQDIR FROM TO MARKER...` prints, for each frame in FROM..=TO, every
//! retained hypothesis: its parent and score, the 3D error of the named markers against the
//! truth and the detection each took per camera, its likelihood at the solved pose (σ = 1 px,
//! no prediction spread) with the named markers' terms, and the error of its prediction.
use std::path::PathBuf;
use trellis_tracker::input::ObservedSequence;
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
