//! Developer loop: track sequence folders and print label accuracy against their truth,
//! using only the tracker crate. `cargo run --release -p trellis-tracker --example
//! quick_eval -- I J SEQDIR...`. QE_TIMELINE=1 lists the frames with errors, QE_CONFUSION=1
//! the commonest (truth → tracker) mistakes, QE_FRAME=K the mistakes of frame K.
mod common;

use std::collections::HashMap;
use std::path::PathBuf;
use trellis_model::ObservedSequence;
use trellis_tracker::{Tracker, TrackerConfig};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let (i, j): (usize, usize) = (a[1].parse().unwrap(), a[2].parse().unwrap());
    let mut total = (0usize, 0usize);
    for dir in &a[3..] {
        let dir = PathBuf::from(dir);
        let seq = ObservedSequence::load(&dir).unwrap();
        let names = seq.subject.marker_names.clone();
        let mut cfg = TrackerConfig::with_hypotheses(i, j);
        let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
        if let Some(v) = env("QE_ITERS") {
            cfg.solver.max_iterations = v as usize;
        }
        cfg.motion.accel_angular = env("QE_ACC_ANG").unwrap_or(cfg.motion.accel_angular);
        cfg.motion.accel_linear = env("QE_ACC_LIN").unwrap_or(cfg.motion.accel_linear);
        cfg.motion.floor_angular = env("QE_FLOOR_ANG").unwrap_or(cfg.motion.floor_angular);
        cfg.motion.floor_linear = env("QE_FLOOR_LIN").unwrap_or(cfg.motion.floor_linear);
        cfg.visibility.blur = env("QE_BLUR").unwrap_or(cfg.visibility.blur);
        cfg.association.gate = env("QE_GATE").unwrap_or(cfg.association.gate);
        let t = std::time::Instant::now();
        let mut tr = Tracker::new(seq.subject, seq.rig, cfg, seq.meta.fps);
        for f in &seq.observations.frames {
            tr.push(&f.cameras);
        }
        let ms = 1e3 * t.elapsed().as_secs_f64() / seq.meta.frames as f64;
        let best = tr.best_path();
        let truth = common::truth_labels(&dir);
        let (mut ok, mut n) = (0, 0);
        let mut per_frame = vec![(0usize, 0usize); best.len()];
        // (truth, tracker) → count, for QE_CONFUSION.
        let mut confusion: HashMap<(String, String), usize> = HashMap::new();
        for ((f, c, d), t) in &truth {
            let got = best[*f].labels[*c][*d].map_or("FA", |m| names[m].as_str());
            let good = common::is_right(t, got) as usize;
            ok += good;
            n += 1;
            if good == 0 && std::env::var("QE_FRAME").ok().and_then(|v| v.parse::<usize>().ok()) == Some(*f) {
                println!("frame {f} camera {c} detection {d}: truth {t}, tracker {got}");
            }
            if good == 0 {
                *confusion.entry((t.clone(), got.to_string())).or_default() += 1;
            }
            per_frame[*f].0 += good;
            per_frame[*f].1 += 1;
        }
        if std::env::var("QE_CONFUSION").is_ok() {
            let mut c: Vec<_> = confusion.into_iter().collect();
            c.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            let top: Vec<String> = c.iter().take(6).map(|((t, g), n)| format!("{t}→{g} {n}")).collect();
            println!("  errors: {}", top.join(", "));
        }
        if std::env::var("QE_TIMELINE").is_ok() {
            let line: Vec<String> = per_frame
                .iter()
                .enumerate()
                .filter(|(_, p)| p.0 < p.1)
                .map(|(f, p)| format!("{f}:{}/{}", p.0, p.1))
                .collect();
            println!("{}", line.join(" "));
        }
        println!("{}: {:.4} ({ms:.2} ms/frame)", dir.display(), ok as f64 / n as f64);
        total.0 += ok;
        total.1 += n;
    }
    println!(
        "all: {:.4} ({} of {} detections)",
        total.0 as f64 / total.1 as f64,
        total.0,
        total.1
    );
}
