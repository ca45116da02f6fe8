//! Developer scan of recovery: `away SEQDIR FROM TO` tracks the sequence with the detections of
//! frames FROM..TO reduced to the false alarms (the subject out of view) and prints the
//! accuracy of the final best path from a second after TO (AWAY_PAPER=1: without the
//! visibility solve).
mod common;

use std::path::PathBuf;
use trellis_model::ObservedSequence;
use trellis_tracker::{Tracker, TrackerConfig};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let dir = PathBuf::from(&a[1]);
    let (g0, g1): (usize, usize) = (a[2].parse().unwrap(), a[3].parse().unwrap());
    let truth = common::truth_labels(&dir);
    let seq = ObservedSequence::load(&dir).unwrap();
    let names = seq.subject.marker_names.clone();
    let mut frames: Vec<_> = seq.observations.frames.iter().map(|f| f.cameras.clone()).collect();
    for (k, f) in frames.iter_mut().enumerate().take(g1).skip(g0) {
        for (c, dets) in f.iter_mut().enumerate() {
            let mut d = 0;
            dets.retain(|_| {
                d += 1;
                truth.get(&(k, c, d - 1)).map(String::as_str) == Some("FA")
            });
        }
    }
    let after = g1 + (seq.meta.fps.round() as usize);
    // AWAY_PAPER=1: the paper's pose update (no visibility solve), for comparison.
    let cfg = TrackerConfig {
        visibility_solve: std::env::var("AWAY_PAPER").is_err(),
        ..TrackerConfig::default()
    };
    let mut t = Tracker::new(seq.subject, seq.rig, cfg, seq.meta.fps);
    for f in &frames {
        t.push(f);
    }
    let best = t.best_path();
    let (mut ok, mut n) = (0, 0);
    for ((f, c, d), tl) in &truth {
        if *f < after {
            continue;
        }
        let got = best[*f].labels[*c][*d].map_or("FA", |m| names[m].as_str());
        ok += common::is_right(tl, got) as usize;
        n += 1;
    }
    println!("acc {:.4}", ok as f64 / n as f64);
}
