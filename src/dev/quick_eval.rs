//! `trellis dev quick-eval`: the tuning loop — track sequence folders with a setting and print
//! the label accuracy against their truth, per sequence and pooled (the figure the
//! experiments in docs/experiments.md compare), without writing result folders.
use super::{label_name, Labelled, TrackerFlags};
use anyhow::Result;
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// Sequence folders written by `trellis simulate` (each needs its truth/).
    #[arg(value_name = "SEQDIR", required = true)]
    pub seqdirs: Vec<PathBuf>,
    #[command(flatten)]
    pub tracker: TrackerFlags,
    /// Also list, per sequence, the frames with a mistake as `frame:right/detections`.
    #[arg(long)]
    pub timeline: bool,
    /// Also list, per sequence, the six commonest mistakes as `truth→tracker count`.
    #[arg(long)]
    pub confusion: bool,
    /// Also print every mistake of this frame (detection, truth and tracker label).
    #[arg(long, value_name = "K")]
    pub frame: Option<usize>,
}

pub fn run(args: &Args) -> Result<()> {
    let cfg = args.tracker.config();
    let (mut all_ok, mut all_n) = (0usize, 0usize);
    for dir in &args.seqdirs {
        let seq = Labelled::load(dir)?;
        if let Some(k) = args.frame {
            super::check_frame("--frame", k, seq.seq.meta.frames, dir)?;
        }
        let names = seq.names();
        let t = Instant::now();
        let best = seq.track(cfg.clone(), seq.frames())?;
        let ms = 1e3 * t.elapsed().as_secs_f64() / seq.seq.meta.frames.max(1) as f64;
        let (mut ok, mut n) = (0usize, 0usize);
        let mut per_frame = vec![(0usize, 0usize); best.len()];
        // (truth, tracker) → count of the mistakes.
        let mut confusion: HashMap<(String, String), usize> = HashMap::new();
        for (f, cams) in seq.truth.labels.iter().enumerate() {
            for (c, dets) in cams.iter().enumerate() {
                for (d, truth) in dets.iter().enumerate() {
                    let got = best[f].labels[c][d];
                    let good = super::is_right(truth, got);
                    ok += good as usize;
                    n += 1;
                    per_frame[f].0 += good as usize;
                    per_frame[f].1 += 1;
                    if good {
                        continue;
                    }
                    let t = trellis_model::truth::label_text(truth, names);
                    let g = label_name(names, got);
                    if args.frame == Some(f) {
                        println!("frame {f} camera {c} detection {d}: truth {t}, tracker {g}");
                    }
                    *confusion.entry((t, g.to_string())).or_default() += 1;
                }
            }
        }
        if args.confusion {
            let mut c: Vec<_> = confusion.into_iter().collect();
            c.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            let top: Vec<String> = c.iter().take(6).map(|((t, g), n)| format!("{t}→{g} {n}")).collect();
            println!("  errors: {}", top.join(", "));
        }
        if args.timeline {
            let line: Vec<String> = per_frame
                .iter()
                .enumerate()
                .filter(|(_, p)| p.0 < p.1)
                .map(|(f, p)| format!("{f}:{}/{}", p.0, p.1))
                .collect();
            println!("{}", line.join(" "));
        }
        println!("{}: {:.4} ({ms:.2} ms/frame)", dir.display(), share(ok, n));
        all_ok += ok;
        all_n += n;
    }
    println!("all: {:.4} ({all_ok} of {all_n} detections)", share(all_ok, all_n));
    Ok(())
}

/// `ok / n`, or 1 when there is nothing to label (no detection can be wrong).
fn share(ok: usize, n: usize) -> f64 {
    if n == 0 {
        1.0
    } else {
        ok as f64 / n as f64
    }
}
