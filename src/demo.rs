//! `trellis demo`: the paper's scenario end to end — simulate `scenes/paper.toml`, track it
//! with the MHT and with I = J = 1, score both — and the paper's figures from this very run
//! (`DIR/figures/`, see `trellis_bench::figures`), plus a small accuracy-against-cameras sweep.
use crate::cli::{check_overrides, print_summary, progress_bar, run_tracker, simulate_to, warn_if_no_font};
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;
use trellis_bench::figures::{self, choose_frame, FrameScene, Recording};
use trellis_bench::sweep::{parse_seeds, run_sweep, summary_markdown, write_tables, SweepSpec, TrackerKind};
use trellis_model::error::write_atomic;
use trellis_model::result::{write_results, Measured};
use trellis_model::{ObservedSequence, StagedDir};
use trellis_sim::Overrides;
use trellis_tracker::run::{track_sequence_with, TrackRun};
use trellis_tracker::{Tracker, TrackerConfig};

#[derive(Args)]
pub struct DemoArgs {
    /// Where to write everything.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Length of the tracked sequence in seconds [default: the scene's, 20 s].
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Length in seconds of each run of the accuracy-against-cameras sweep
    /// (cameras 1–4 at 25 fps, MHT and SHT).
    #[arg(long, default_value_t = 8.0, allow_negative_numbers = true)]
    pub sweep_duration: f64,
    /// Seeds of that sweep: a range `1..2` (inclusive) or a list `1,2,7`.
    #[arg(long, default_value = "1..2")]
    pub sweep_seeds: String,
}

/// Frames on each side of the chosen frame in the trellis figure.
const HALF_WINDOW: usize = 5;

/// Tracks `seq` and keeps every frame's hypotheses for the figures.
fn track_recording(seq: ObservedSequence, cfg: TrackerConfig, pb: &ProgressBar) -> (TrackRun, Recording) {
    let mut recording = Recording::default();
    let run = track_sequence_with(seq, cfg, &|| pb.inc(1), &mut |tracker: &Tracker| {
        recording = tracker.trellis();
    });
    (run, recording)
}

fn step(i: usize, what: &str) {
    println!("[{i}/4] {what}");
}

/// `trellis demo`: every setting is checked before anything is written; the folder is built
/// beside its target and renamed into place at the end (see [`run`]).
pub fn demo(args: &DemoArgs) -> Result<()> {
    check_overrides(&Overrides {
        duration: args.duration,
        ..Overrides::default()
    })?;
    if !(args.sweep_duration.is_finite() && args.sweep_duration > 0.0) {
        anyhow::bail!(
            "--sweep-duration {}: must be a positive number (s)",
            args.sweep_duration
        );
    }
    let sweep_seeds = parse_seeds(&args.sweep_seeds)
        .with_context(|| format!("--sweep-seeds `{}`: expected `a..b` or `a,b,c`", args.sweep_seeds))?;
    // The demo's scene and sweep run at 25 fps.
    if let Some(d) = args.duration.filter(|d| d * 25.0 < 0.5) {
        anyhow::bail!("--duration {d}: shorter than one frame at 25 fps");
    }
    if args.sweep_duration * 25.0 < 0.5 {
        anyhow::bail!(
            "--sweep-duration {}: shorter than one frame at 25 fps",
            args.sweep_duration
        );
    }
    let out = &args.out;
    if out.exists() && !out.is_dir() {
        anyhow::bail!("--out {}: exists and is not a folder", out.display());
    }
    run(args, sweep_seeds)
}

fn run(args: &DemoArgs, sweep_seeds: Vec<u64>) -> Result<()> {
    let start = Instant::now();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scene = root.join("scenes/paper.toml");
    // Everything is built beside the target and renamed into place at the end, so a failure
    // or a Ctrl-C leaves no demo folder (and an earlier one intact).
    let staging = StagedDir::new(&args.out, "paper/observations/meta.toml", "a demo output folder")?;
    let tmp = staging.path().to_path_buf();
    let out = tmp.as_path();
    // Where a file under construction will be once the folder is in place.
    let shown = |p: &Path| args.out.join(p.strip_prefix(out).unwrap_or(p));
    let fig_dir = out.join("figures");
    std::fs::create_dir_all(&fig_dir).with_context(|| format!("creating {}", fig_dir.display()))?;

    step(1, "simulating scenes/paper.toml");
    let dir = out.join("paper");
    let t = Instant::now();
    let overrides = Overrides {
        duration: args.duration,
        ..Overrides::default()
    };
    let seq = simulate_to(&scene, &overrides, &dir, false)?;
    print_summary(&seq, &shown(&dir), t.elapsed().as_secs_f64());

    step(2, "tracking with the MHT and with I = J = 1, scoring both");
    let default = TrackerConfig::default();
    let (mht_dir, sht_dir) = (out.join("paper-mht"), out.join("paper-sht"));
    let input = ObservedSequence::load(&dir)?;
    let (rig, detections, fps) = (input.rig.clone(), input.observations.clone(), input.meta.fps);
    let pb = progress_bar(input.meta.frames, "tracking (MHT)");
    let (mht, recording) = track_recording(input, default.clone(), &pb);
    pb.finish_and_clear();
    for w in mht.warnings.iter().take(5) {
        eprintln!("warning: {w}");
    }
    let measured = Measured {
        rig: &rig,
        observations: &detections,
        fill_gaps: false,
    };
    write_results(
        &mht_dir,
        &mht.best,
        Some(&mht.online),
        &mht.subject,
        &mht.summary,
        measured,
    )?;
    let mut sht_cfg = default.clone();
    sht_cfg.set_hypotheses(1, 1);
    let sht = run_tracker(ObservedSequence::load(&dir)?, sht_cfg, true);
    write_results(
        &sht_dir,
        &sht.best,
        Some(&sht.online),
        &sht.subject,
        &sht.summary,
        measured,
    )?;
    println!();
    println!("| tracker | detection accuracy | frame accuracy | marker recall | false-alarm rejection | label swaps | 3D marker RMSE | ms/frame |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    for (name, what, res) in [
        (
            "MHT",
            format!("I = {}, J = {}", default.states, default.hypotheses),
            &mht_dir,
        ),
        ("SHT", "I = 1, J = 1".to_string(), &sht_dir),
    ] {
        let s = trellis_bench::score::score(res, &dir)?;
        println!(
            "| {name} ({what}) | {:.4} | {:.3} | {:.4} | {:.4} | {} | {:.0} mm | {:.2} |",
            s.detection_accuracy,
            s.frame_accuracy,
            s.marker_recall,
            s.false_alarm_rejection,
            s.label_swaps,
            s.marker_rmse_mm,
            s.ms_per_frame
        );
    }
    println!();

    step(
        3,
        "drawing the hypotheses at a frame where they disagree, and the trellis",
    );
    let mut files: Vec<PathBuf> = Vec::new();
    match choose_frame(&recording, Some(&sht.best), Some(&seq.truth.labels), HALF_WINDOW + 1) {
        None => eprintln!("warning: no frame with two hypotheses that label it differently: no hypothesis figures"),
        Some(choice) => {
            let k = choice.frame;
            let hyps = recording.frame(k);
            println!(
                "  frame {k} ({:.2} s): {} hypotheses, #2 at Δ log p = {:.2}; the final best path went through #{}{}",
                k as f64 / fps,
                hyps.len(),
                choice.gap,
                choice.final_rank + 1,
                if choice.differs_from_sht {
                    "; the single-hypothesis tracker labelled it otherwise"
                } else {
                    ""
                }
            );
            let frame_scene = FrameScene {
                subject: &mht.subject,
                rig: &rig,
                frame: k,
                fps,
                detections: &detections.frames[k].cameras,
                hypotheses: hyps,
                final_rank: Some(choice.final_rank),
                truth: seq.truth.labels.get(k).map(Vec::as_slice),
            };
            files.extend(figures::camera_views(&fig_dir.join("camera_views"), &frame_scene)?);
            files.extend(figures::top_hypotheses(&fig_dir.join("hypotheses"), &frame_scene)?);
            let window = k.saturating_sub(HALF_WINDOW)..k + HALF_WINDOW + 1;
            files.extend(figures::trellis(&fig_dir.join("trellis"), &recording, window, k, fps)?);
            let path = fig_dir.join("chosen_frame.json");
            write_atomic(&path, chosen_json(&choice, hyps, &mht.subject.marker_names).as_bytes())?;
            files.push(path);
        }
    }

    step(4, "sweeping cameras 1–4 at 25 fps, MHT and SHT");
    let spec = SweepSpec {
        scene: scene.clone(),
        cameras: vec![1, 2, 3, 4],
        fps: vec![25.0],
        seeds: sweep_seeds,
        trackers: vec![TrackerKind::Mht, TrackerKind::Sht],
        duration: Some(args.sweep_duration),
        shard: None,
    };
    let sweep_dir = out.join("sweep");
    std::fs::create_dir_all(&sweep_dir).with_context(|| format!("creating {}", sweep_dir.display()))?;
    let work = sweep_dir.join(format!(".work-{}", std::process::id()));
    let pb = ProgressBar::new(spec.cells().len() as u64);
    pb.set_style(
        ProgressStyle::with_template("sweep [{bar:40}] {pos}/{len} runs (eta {eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let runs = run_sweep(&spec, &work, &|| pb.inc(1));
    let _ = std::fs::remove_dir_all(&work);
    let runs = runs?;
    pb.finish_and_clear();
    let cells = write_tables(&sweep_dir, &runs)?;
    print!("{}", summary_markdown(&cells));
    files.extend(trellis_bench::plot::accuracy_vs_cameras(
        &fig_dir.join("accuracy_vs_cameras"),
        &cells,
    )?);

    staging
        .commit()
        .with_context(|| format!("writing {}", args.out.display()))?;
    warn_if_no_font();
    println!(
        "wrote the sequence to {}, the results to {} and {}, the sweep's tables to {}",
        shown(&dir).display(),
        shown(&mht_dir).display(),
        shown(&sht_dir).display(),
        shown(&sweep_dir).display()
    );
    println!("figures:");
    for f in &files {
        println!("  {}", shown(f).display());
    }
    println!("in {:.1} s", start.elapsed().as_secs_f64());
    Ok(())
}

/// `chosen_frame.json`: the frame, why it was chosen, and each hypothesis' labels there (per
/// camera, per detection: marker name or `FA`).
fn chosen_json(choice: &figures::Choice, hyps: &[trellis_tracker::Hypothesis], names: &[String]) -> String {
    let hypotheses: Vec<serde_json::Value> = hyps
        .iter()
        .enumerate()
        .map(|(i, h)| {
            let labels: Vec<Vec<&str>> = h
                .labels
                .iter()
                .map(|c| c.iter().map(|l| l.map_or("FA", |m| names[m].as_str())).collect())
                .collect();
            serde_json::json!({
                "rank": i + 1,
                "log_prob": h.log_prob,
                "parent": h.parent,
                "merged": h.merged.len(),
                "labels": labels,
            })
        })
        .collect();
    let v = serde_json::json!({
        "frame": choice.frame,
        "final_rank": choice.final_rank + 1,
        "gap": choice.gap,
        "differs_from_sht": choice.differs_from_sht,
        "disputed": figures::disputed(hyps, figures::TOP),
        "hypotheses": hypotheses,
    });
    serde_json::to_string_pretty(&v).expect("serialises")
}
