//! `trellis dev away`: how well the tracker finds the subject again after it has been out of
//! view — the scan behind the start-up and recovery figures in docs/tracker.md.
use super::{check_frame, Labelled, TrackerFlags};
use anyhow::{bail, Result};
use std::path::PathBuf;
use trellis_model::truth::Label;

#[derive(clap::Args)]
pub struct Args {
    /// Sequence folder written by `trellis simulate` (its truth/ tells the false alarms apart).
    pub seqdir: PathBuf,
    /// First frame of the absence.
    #[arg(long, value_name = "FROM")]
    pub from: usize,
    /// Frame after the last of the absence (exclusive).
    #[arg(long, value_name = "TO")]
    pub to: usize,
    /// Seconds after the subject is back before scoring starts (time to find it again).
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub settle: f64,
    #[command(flatten)]
    pub tracker: TrackerFlags,
}

pub fn run(args: &Args) -> Result<()> {
    let seq = Labelled::load(&args.seqdir)?;
    let n = seq.seq.meta.frames;
    check_frame("--from", args.from, n, &args.seqdir)?;
    if args.to <= args.from || args.to > n {
        bail!(
            "--to {}: expected a frame after --from {} and at most {n}",
            args.to,
            args.from
        );
    }
    if args.settle.is_nan() || args.settle < 0.0 {
        bail!("--settle {}: expected seconds ≥ 0", args.settle);
    }
    // The subject out of view: only the false alarms remain in frames FROM..TO.
    let mut frames = seq.frames().to_vec();
    for (k, frame) in frames.iter_mut().enumerate().take(args.to).skip(args.from) {
        for (c, dets) in frame.cameras.iter_mut().enumerate() {
            let labels = &seq.truth.labels[k][c];
            let mut d = 0;
            dets.retain(|_| {
                d += 1;
                labels[d - 1] == Label::FalseAlarm
            });
        }
    }
    let best = seq.track(args.tracker.config(), &frames)?;
    let after = args.to + (args.settle * seq.seq.meta.fps).round() as usize;
    if after >= n {
        bail!(
            "nothing to score: --to {} plus --settle {} s reaches frame {after}, past the sequence's {n} frames",
            args.to,
            args.settle
        );
    }
    let (ok, total) = seq.count_right(&best, after..n);
    println!(
        "acc {:.4} ({ok} of {total} detections of frames {after}..{n})",
        ok as f64 / total.max(1) as f64
    );
    Ok(())
}
