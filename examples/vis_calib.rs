//! Developer check of the visibility model against the simulator's truth: at the true pose of
//! every frame, the model's v for every marker and camera against the Embree visibility.
//! Prints a reliability table (fraction truly visible per bin of v), per marker the mean v of
//! hidden and visible markers, and the mean log-likelihood of the truth under P_D = λ_D v.
//! `cargo run --release --example vis_calib -- SEQDIR...` (env VC_BLUR, VC_SKIP override).
use std::path::PathBuf;
use trellis_model::ObservedSequence;
use trellis_tracker::visibility::VisibilityModel;

fn rows(p: &PathBuf) -> Vec<Vec<String>> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

fn main() {
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
    let mut model = VisibilityModel::default();
    model.blur = env("VC_BLUR").unwrap_or(model.blur);
    model.own_skip = env("VC_SKIP").unwrap_or(model.own_skip);
    let mut bins = [(0usize, 0usize); 10];
    let mut per: Vec<[(f64, usize); 2]> = Vec::new();
    let mut names = Vec::new();
    let (mut ll, mut n) = (0.0, 0usize);
    for arg in std::env::args().skip(1) {
        // SEQDIR, or SEQDIR:RESDIR to evaluate at the tracker's solved poses instead.
        let (dir, res) = arg.split_once(':').map_or((arg.as_str(), None), |(a, b)| (a, Some(b)));
        let dir = PathBuf::from(dir);
        let obs = ObservedSequence::load(&dir).unwrap();
        let s = &obs.subject;
        names = s.marker_names.clone();
        per.resize(s.n_markers(), [(0.0, 0); 2]);
        let poses = rows(&res.map_or(dir.join("truth/pose.csv"), |r| PathBuf::from(r).join("pose.csv")));
        let vis = rows(&dir.join("truth/visibility.csv"));
        let mut d = s.data();
        for r in &vis {
            let f: usize = r[0].parse().unwrap();
            let c: usize = r[1].parse().unwrap();
            let q: Vec<f64> = poses[f][1..].iter().map(|v| v.parse().unwrap_or(f64::NAN)).collect();
            if q.iter().any(|v| !v.is_finite()) {
                continue;
            }
            s.set_pose(&mut d, &q);
            let ms = s.markers(&d);
            let shapes = s.shapes(&d);
            let cam = &obs.rig.cameras[c];
            for m in 0..s.n_markers() {
                if cam.project(&ms[m]).is_none_or(|u| !cam.in_image(&u)) {
                    continue;
                }
                let t = r[2 + m] == "1";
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
        "mean log-likelihood of the truth's visibility: {:.4} per marker-camera",
        ll / n as f64
    );
}
