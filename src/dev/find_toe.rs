//! `trellis dev find-toe`: searches simulated sequences for the paper's own case — a toe
//! marker reappearing in a camera right beside its ankle, which is hidden there — and shows
//! how the single-hypothesis tracker and the MHT labelled it (tests/toe_ankle.rs tests one
//! such moment).
use super::{label_name, Labelled, TrackerFlags};
use anyhow::{Context, Result};
use std::collections::HashMap;
use std::path::PathBuf;
use trellis_model::truth::Label;
use trellis_model::FrameResult;
use trellis_tracker::TrackerConfig;

#[derive(clap::Args)]
pub struct Args {
    /// Sequence folders written by `trellis simulate` (each needs its truth/).
    #[arg(value_name = "SEQDIR", required = true)]
    pub seqdirs: Vec<PathBuf>,
    /// The toe and ankle markers of each side, as TOE:ANKLE.
    #[arg(
        long,
        value_name = "TOE:ANKLE",
        value_delimiter = ',',
        default_value = "LTOE:LANK,RTOE:RANK"
    )]
    pub pairs: Vec<String>,
    /// The MHT's settings (the single-hypothesis tracker takes the same with I = J = 1).
    #[command(flatten)]
    pub tracker: TrackerFlags,
}

/// A moment of the case: the frame, camera and detection where the toe reappears.
#[derive(Clone, Copy)]
struct Moment {
    frame: usize,
    camera: usize,
    detection: usize,
    toe: usize,
}

/// What one tracker said of each moment: its best hypothesis at the frame, the best path
/// once the next frame was in, and the final best path.
struct Said {
    at_k: HashMap<(usize, usize, usize), Option<usize>>,
    at_k1: HashMap<(usize, usize, usize), Option<usize>>,
    best: Vec<FrameResult>,
}

pub fn run(args: &Args) -> Result<()> {
    for dir in &args.seqdirs {
        let seq = Labelled::load(dir)?;
        let names = seq.names();
        let marker = |n: &str| {
            names
                .iter()
                .position(|m| m == n)
                .with_context(|| format!("--pairs: no marker `{n}` in {} ({})", dir.display(), names.join(", ")))
        };
        let mut pairs = Vec::new();
        for p in &args.pairs {
            let (toe, ankle) = p
                .split_once(':')
                .with_context(|| format!("--pairs `{p}`: expected TOE:ANKLE"))?;
            pairs.push((marker(toe)?, marker(ankle)?));
        }
        let frames = seq.frames();
        let cameras = seq.seq.rig.cameras.len();
        let has = |k: usize, c: usize, m: usize| {
            seq.truth.labels[k][c]
                .iter()
                .position(|l| *l == Label::Markers(vec![m]))
        };
        let mut moments = Vec::new();
        for &(toe, ankle) in &pairs {
            for k in 1..frames.len().saturating_sub(1) {
                for c in 0..cameras {
                    let Some(d) = has(k, c, toe) else { continue };
                    let seen_before = has(k - 1, c, toe).is_some();
                    let ankle_visible = seq.truth.visibility[k][ankle * cameras + c];
                    if !seen_before && !ankle_visible {
                        moments.push(Moment {
                            frame: k,
                            camera: c,
                            detection: d,
                            toe,
                        });
                    }
                }
            }
        }
        let sht = said(&seq, args.tracker.single().config(), &moments)?;
        let mht = said(&seq, args.tracker.config(), &moments)?;
        for m in &moments {
            let key = (m.frame, m.camera, m.detection);
            let nm = |l: Option<usize>| label_name(names, l).to_string();
            println!(
                "{} {} k={} c={} d={}: SHT {} best {} | MHT at k {} at k+1 {} best {}",
                dir.display(),
                names[m.toe],
                m.frame,
                m.camera,
                m.detection,
                nm(sht.at_k[&key]),
                nm(sht.best[m.frame].labels[m.camera][m.detection]),
                nm(mht.at_k[&key]),
                nm(mht.at_k1.get(&key).copied().flatten()),
                nm(mht.best[m.frame].labels[m.camera][m.detection])
            );
        }
        if moments.is_empty() {
            println!("{}: no toe reappears beside its hidden ankle", dir.display());
        }
    }
    Ok(())
}

/// Tracks the sequence with `cfg`, noting what the tracker said of each moment.
fn said(seq: &Labelled, cfg: TrackerConfig, moments: &[Moment]) -> Result<Said> {
    let mut tracker = seq.tracker(cfg)?;
    let mut at_k = HashMap::new();
    let mut at_k1 = HashMap::new();
    for (k, f) in seq.frames().iter().enumerate() {
        tracker.push(&f.cameras);
        if !moments.iter().any(|m| m.frame == k || m.frame + 1 == k) {
            continue;
        }
        let now = tracker.hypotheses(k);
        for m in moments {
            let key = (m.frame, m.camera, m.detection);
            if m.frame == k {
                at_k.insert(key, now.first().and_then(|h| h.labels[m.camera][m.detection]));
            }
            if m.frame + 1 == k {
                let parent = now.first().and_then(|h| h.parent).unwrap_or(0);
                let then = tracker.hypotheses(m.frame);
                at_k1.insert(key, then.get(parent).and_then(|h| h.labels[m.camera][m.detection]));
            }
        }
    }
    Ok(Said {
        at_k,
        at_k1,
        best: tracker.best_path(),
    })
}
