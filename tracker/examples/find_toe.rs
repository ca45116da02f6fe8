//! Developer search for the paper's case in simulated sequences: frames where a toe marker
//! reappears in a camera while its ankle is occluded there (from the truth), with what the
//! single-hypothesis tracker labelled it, and what the MHT's best hypothesis said at that
//! frame, its best path one frame later, and its final best path. `cargo run --release -p
//! trellis-tracker --example find_toe -- SEQDIR...`
mod common;

use std::collections::HashMap;
use std::path::PathBuf;
use trellis_model::ObservedSequence;
use trellis_tracker::{Tracker, TrackerConfig};

fn main() {
    for dir in std::env::args().skip(1) {
        let dir = PathBuf::from(dir);
        let labels = common::truth_labels(&dir);
        let vis: Vec<Vec<String>> = std::fs::read_to_string(dir.join("truth/visibility.csv"))
            .unwrap()
            .lines()
            .map(|l| l.split(',').map(String::from).collect())
            .collect();
        let head = &vis[0];
        let visible = |f: usize, c: usize, m: &str| -> bool {
            let col = head.iter().position(|h| h == m).unwrap();
            vis.iter()
                .skip(1)
                .find(|r| r[0] == f.to_string() && r[1] == c.to_string())
                .is_some_and(|r| r[col] == "1")
        };
        let seq = ObservedSequence::load(&dir).unwrap();
        let names = seq.subject.marker_names.clone();
        let frames = seq.observations.frames.clone();
        let n = frames.len();
        // candidates
        let mut cands = Vec::new();
        for (side, toe, ank) in [("L", "LTOE", "LANK"), ("R", "RTOE", "RANK")] {
            for k in 1..n - 1 {
                for c in 0..2 {
                    for d in 0..frames[k].cameras[c].len() {
                        if labels.get(&(k, c, d)).map(String::as_str) != Some(toe) {
                            continue;
                        }
                        let before = (0..frames[k - 1].cameras[c].len())
                            .any(|e| labels.get(&(k - 1, c, e)).map(String::as_str) == Some(toe));
                        if before || visible(k, c, ank) {
                            continue;
                        }
                        cands.push((side, k, c, d));
                    }
                }
            }
        }
        let run = |i: usize, j: usize| {
            let s = ObservedSequence::load(&dir).unwrap();
            let cfg = TrackerConfig::with_hypotheses(i, j);
            let mut tr = Tracker::new(s.subject, s.rig, cfg, s.meta.fps);
            let mut at_k = HashMap::new();
            let mut at_k1 = HashMap::new();
            for (k, f) in frames.iter().enumerate() {
                tr.push(&f.cameras);
                for &(_, ck, c, d) in &cands {
                    if ck == k {
                        at_k.insert((ck, c, d), tr.hypotheses(k)[0].labels[c][d]);
                    }
                    if ck + 1 == k {
                        let p = tr.hypotheses(k)[0].parent.unwrap_or(0);
                        at_k1.insert((ck, c, d), tr.hypotheses(ck).get(p).and_then(|h| h.labels[c][d]));
                    }
                }
            }
            let best = tr.best_path();
            (at_k, at_k1, best)
        };
        let (s_k, _, s_best) = run(1, 1);
        let d = TrackerConfig::default();
        let (m_k, m_k1, m_best) = run(d.states, d.hypotheses);
        for &(side, k, c, d) in &cands {
            let nm = |l: Option<usize>| l.map_or("FA".to_string(), |m| names[m].clone());
            println!(
                "{} {side} k={k} c={c} d={d}: SHT {} best {} | MHT at k {} at k+1 {} best {}",
                dir.display(),
                nm(s_k[&(k, c, d)]),
                nm(s_best[k].labels[c][d]),
                nm(m_k[&(k, c, d)]),
                nm(m_k1[&(k, c, d)]),
                nm(m_best[k].labels[c][d])
            );
        }
    }
}
