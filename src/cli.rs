//! The subcommands' bodies: read arguments, call the libraries, report progress.
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;
use trellis_model::result::{check_result_dir, Summary};
use trellis_model::result_stream::ResultStream;
use trellis_model::ObservedSequence;
use trellis_model::Sequence;
use trellis_model::{StagedDir, Staging};
use trellis_sim::render::write_camera_image;
use trellis_sim::simulate::simulate_with_images;
use trellis_sim::{simulate as run_simulation, Overrides, Scene};
use trellis_tracker::labeller3d::Labeller3dConfig;
use trellis_tracker::run::{track_sequence, track_stream, track_stream_3d, TrackRun, WINDOW_S};
use trellis_tracker::{TrackerConfig, TrackerKind};

#[derive(Args)]
pub struct SimulateArgs {
    /// Scene file (TOML), e.g. scenes/paper.toml or scenes/studio8.toml.
    #[arg(long)]
    pub scene: PathBuf,
    /// Output sequence folder (replaced if it already holds a Trellis sequence).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of all random choices [default: the scene's `seed`, else 1].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Number of cameras of a generated rig, 1 to 64 [default: the scene's]. For the paper's pair:
    /// 1 keeps its first camera, 3 or more make a ring of that many at the same distance; for
    /// a random rig (`kind = "random"`), the number drawn.
    #[arg(long)]
    pub cameras: Option<usize>,
    /// Frame rate in Hz [default: the scene's `fps`].
    #[arg(long, allow_negative_numbers = true)]
    pub fps: Option<f64>,
    /// Length in seconds [default: the scene's `duration`].
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Expected false alarms per camera-frame [default: the scene's, 1.0 if unset].
    #[arg(long, allow_negative_numbers = true)]
    pub false_alarms: Option<f64>,
    /// Detection noise σ in pixels [default: the scene's, 1.0 if unset].
    #[arg(long, allow_negative_numbers = true)]
    pub noise: Option<f64>,
    /// Probability that a visible marker is detected [default: the scene's, 0.95 if unset].
    #[arg(long, allow_negative_numbers = true)]
    pub detect_prob: Option<f64>,
    /// Use this rig file instead of the scene's rig: a rig.toml, a Qualisys calibration
    /// (.qca, .qca.txt) or a Pose2Sim/anipose calibration TOML.
    #[arg(long)]
    pub rig: Option<PathBuf>,
    /// Play this BVH file (retargeted onto the subject, after a 1 s blend from the A-pose)
    /// instead of the scene's motion.
    #[arg(long, value_name = "FILE.bvh")]
    pub motion: Option<PathBuf>,
    /// Render every camera-frame and write images/cam{c}/{frame:06}.png (8-bit gray) and
    /// {frame:06}_depth.exr (depth in m along the optical axis) into the sequence folder.
    #[arg(long)]
    pub images: bool,
}

/// Checks the overrides a command line gives a scene, naming the flag (the scene's own
/// values are checked, naming the scene file, when it loads).
pub fn check_overrides(o: &Overrides) -> Result<()> {
    let positive = |v: Option<f64>, flag: &str, what: &str| match v {
        Some(x) if !(x.is_finite() && x > 0.0) => anyhow::bail!("{flag} {x}: must be a positive number {what}"),
        _ => Ok(()),
    };
    positive(o.fps, "--fps", "(Hz)")?;
    positive(o.duration, "--duration", "(s)")?;
    if let Some(x) = o.noise_px {
        if !(x.is_finite() && (0.0..=MAX_NOISE_PX).contains(&x)) {
            anyhow::bail!("--noise {x}: must be a number of pixels from 0 to {MAX_NOISE_PX}");
        }
    }
    if let Some(x) = o.detect_prob {
        if !(0.0..=1.0).contains(&x) {
            anyhow::bail!("--detect-prob {x}: must be a probability from 0 to 1");
        }
    }
    if let Some(x) = o.false_alarms {
        if !(x.is_finite() && (0.0..=MAX_FALSE_ALARMS).contains(&x)) {
            anyhow::bail!("--false-alarms {x}: must be a number from 0 to {MAX_FALSE_ALARMS} per camera-frame");
        }
    }
    if let Some(n) = o.cameras {
        if !(1..=MAX_CAMERAS).contains(&n) {
            anyhow::bail!("--cameras {n}: must be from 1 to {MAX_CAMERAS}");
        }
    }
    Ok(())
}

/// Upper limits of the sizes and rates a command line may ask for (see each flag's help).
pub const MAX_STATES: usize = 64;
pub const MAX_HYPOTHESES: usize = 64;
pub const MAX_LAG: usize = 1000;
pub const MAX_FALSE_ALARMS: f64 = 1000.0;
pub const MAX_NOISE_PX: f64 = 100.0;
pub const MAX_CAMERAS: usize = 64;

impl SimulateArgs {
    fn overrides(&self) -> Overrides {
        Overrides {
            seed: self.seed,
            cameras: self.cameras,
            fps: self.fps,
            duration: self.duration,
            false_alarms: self.false_alarms,
            noise_px: self.noise,
            detect_prob: self.detect_prob,
            rig: self.rig.clone(),
            motion: self.motion.clone(),
        }
    }
}

pub fn progress_bar(len: usize, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len as u64);
    pb.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames ({rate} frames/s, eta {eta})")
            .expect("valid template")
            .with_key("rate", |s: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                let _ = write!(w, "{:.0}", s.per_sec());
            })
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// Loads a scene, applies overrides, simulates and writes the folder atomically; with
/// `images`, also renders and writes every camera-frame under `images/`.
pub fn simulate_to(scene_path: &Path, overrides: &Overrides, out: &Path, images: bool) -> Result<Sequence> {
    check_overrides(overrides)?;
    let mut scene = Scene::load(scene_path)?;
    scene.apply(overrides)?;
    let staging = Staging::new(out)?;
    let pb = progress_bar(scene.frames(), "simulating");
    let progress = |n: usize| pb.inc(n as u64);
    let seq = if images {
        simulate_with_images(
            &scene,
            &|img| write_camera_image(&staging.path().join("images"), img),
            &progress,
        )?
    } else {
        run_simulation(&scene, &progress)?
    };
    pb.finish_and_clear();
    staging
        .commit(&seq)
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(seq)
}

pub fn simulate(args: &SimulateArgs) -> Result<()> {
    let t = Instant::now();
    let seq = simulate_to(&args.scene, &args.overrides(), &args.out, args.images)?;
    print_summary(&seq, &args.out, t.elapsed().as_secs_f64());
    Ok(())
}

pub fn print_summary(seq: &Sequence, out: &Path, secs: f64) {
    let m = &seq.meta;
    let cams = m.cameras.len();
    let camera_frames = (m.frames * cams).max(1);
    let dets: usize = seq
        .observations
        .frames
        .iter()
        .flat_map(|f| &f.cameras)
        .map(Vec::len)
        .sum();
    let labels = seq.truth.labels.iter().flatten().flatten();
    let (mut fa, mut merged) = (0usize, 0usize);
    for l in labels {
        match l {
            trellis_model::Label::FalseAlarm => fa += 1,
            trellis_model::Label::Markers(v) if v.len() > 1 => merged += 1,
            _ => {}
        }
    }
    let vis: usize = seq
        .truth
        .visibility
        .iter()
        .map(|v| v.iter().filter(|&&b| b).count())
        .sum();
    let vis_share = vis as f64 / (m.frames * cams * m.markers.len()).max(1) as f64;
    println!("wrote {}", out.display());
    println!(
        "  {} frames at {} Hz ({:.1} s), {} cameras, {} markers",
        m.frames,
        rate(m.fps),
        m.frames as f64 / m.fps,
        cams,
        m.markers.len()
    );
    println!(
        "  {} detections ({:.1} per camera-frame): {} false alarms, {} merged blobs",
        dets,
        dets as f64 / camera_frames as f64,
        fa,
        merged
    );
    println!(
        "  markers visible from a camera: {:.1}% of marker-camera pairs",
        100.0 * vis_share
    );
    println!(
        "  simulated in {secs:.2} s ({:.0} frames/s)",
        m.frames as f64 / secs.max(1e-9)
    );
}

/// A rate for people: at most three decimals, trailing zeros dropped (25, 12.5, 65.036).
pub fn rate(hz: f64) -> String {
    let s = format!("{hz:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

#[derive(Args)]
pub struct TrackArgs {
    /// Sequence folder (only its observations/ are read).
    pub seqdir: PathBuf,
    /// Result folder: labels.csv, labels_online.csv, pose.csv, pose.bvh, markers.c3d,
    /// subject.xml, summary.json. Built beside it and renamed into place; an earlier result
    /// there is replaced, any other folder (the input above all) refused.
    #[arg(long)]
    pub out: PathBuf,
    /// The tracker: `mht` (I and J below), `sht` (I = J = 1, every other mechanism on: the
    /// fair single-hypothesis baseline), `3d` (the 3D-first labeller: uses --noise only),
    /// `sht-paper` (I = J = 1 without the multi-hypothesis mechanisms), or
    /// `mht-no-<mechanism>` (an ablation: shape-fit, wide-reassociation, limb-reacquisition,
    /// limb-refresh, reinitialise, periodic-birth, other-facing, smoothing, visibility-solve, prior,
    /// prediction-covariance).
    #[arg(long, default_value = "mht", value_parser = parse_tracker)]
    pub tracker: TrackerKind,
    /// I: state hypotheses kept per frame, 1 to 64 (1 with --hypotheses 1 is the
    /// single-hypothesis baseline).
    #[arg(long, default_value_t = TrackerConfig::default().states)]
    pub states: usize,
    /// J: association hypotheses tried per state, 1 to 64.
    #[arg(long, default_value_t = TrackerConfig::default().hypotheses)]
    pub hypotheses: usize,
    /// Fixed lag L (frames, 0 to 1000) of the online output written to labels_online.csv.
    #[arg(long, default_value_t = TrackerConfig::default().lag)]
    pub lag: usize,
    /// Expected false alarms per camera-frame the tracker assumes, 0 to 1000.
    #[arg(long, default_value_t = TrackerConfig::default().association.false_alarms, allow_negative_numbers = true)]
    pub false_alarms: f64,
    /// Detection noise σ (px) the tracker assumes: more than 0, at most 100.
    #[arg(long, default_value_t = TrackerConfig::default().solver.sigma_px, allow_negative_numbers = true)]
    pub noise: f64,
    /// Detection probability λ_D the tracker assumes: more than 0, at most 1.
    #[arg(long, default_value_t = TrackerConfig::default().visibility.detect_prob, allow_negative_numbers = true)]
    pub detect_prob: f64,
    /// The paper's likelihood alone: no prior holding joints near the prediction.
    #[arg(long)]
    pub no_prior: bool,
    /// The paper's Σ alone in the association: no projected prediction uncertainty.
    #[arg(long)]
    pub paper_covariance: bool,
    /// The paper's pose update alone: no second solve of the leading candidates with the
    /// likelihood's visibility terms.
    #[arg(long)]
    pub no_visibility_solve: bool,
    /// Track with this rig instead of the folder's observations/rig.toml: a rig.toml, a
    /// Qualisys calibration (.qca, .qca.txt) or a Pose2Sim/anipose calibration TOML, with the
    /// same cameras.
    #[arg(long, value_name = "FILE")]
    pub rig: Option<PathBuf>,
    /// Start from this subject model (MJCF) instead of the folder's observations/subject.xml,
    /// e.g. the calibrated RESDIR/subject.xml of an earlier take of the same performer.
    #[arg(long, value_name = "FILE.xml")]
    pub subject: Option<PathBuf>,
    /// Take the subject model as exact: no fit of its stature, segments and marker placement.
    #[arg(long)]
    pub no_shape_fit: bool,
    /// In markers.c3d, write the skeleton's estimate of a marker no detection measured as a
    /// valid (modelled, residual 0) point instead of a gap (residual −1).
    #[arg(long)]
    pub fill_gaps: bool,
}

/// `--tracker NAME` and `--trackers A,B`: a tracker the tracker crate knows.
pub fn parse_tracker(s: &str) -> std::result::Result<TrackerKind, String> {
    TrackerKind::parse(s).ok_or_else(|| format!("unknown tracker `{s}` ({})", TrackerKind::names()))
}

impl TrackArgs {
    /// Checks every setting against its range, naming the flag, before any work.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_STATES).contains(&self.states) {
            anyhow::bail!("--states {}: must be from 1 to {MAX_STATES}", self.states);
        }
        if !(1..=MAX_HYPOTHESES).contains(&self.hypotheses) {
            anyhow::bail!("--hypotheses {}: must be from 1 to {MAX_HYPOTHESES}", self.hypotheses);
        }
        if self.lag > MAX_LAG {
            anyhow::bail!("--lag {}: must be from 0 to {MAX_LAG} frames", self.lag);
        }
        if !(self.noise.is_finite() && self.noise > 0.0 && self.noise <= MAX_NOISE_PX) {
            anyhow::bail!(
                "--noise {}: must be more than 0 and at most {MAX_NOISE_PX} px",
                self.noise
            );
        }
        if !(self.detect_prob > 0.0 && self.detect_prob <= 1.0) {
            anyhow::bail!(
                "--detect-prob {}: must be a probability more than 0 and at most 1",
                self.detect_prob
            );
        }
        if !(self.false_alarms.is_finite() && (0.0..=MAX_FALSE_ALARMS).contains(&self.false_alarms)) {
            anyhow::bail!(
                "--false-alarms {}: must be from 0 to {MAX_FALSE_ALARMS} per camera-frame",
                self.false_alarms
            );
        }
        check_result_dir(&self.out)?;
        if same_folder(&self.out, &self.seqdir) {
            anyhow::bail!("--out {}: is the input sequence folder", self.out.display());
        }
        Ok(())
    }

    /// The MHT's configuration: the tracker's own, with I and J from the flags for `mht` and
    /// its ablations, and the sensor and switches the flags give.
    pub fn config(&self) -> TrackerConfig {
        let mut cfg = self.tracker.config().unwrap_or_default();
        if matches!(self.tracker, TrackerKind::Mht | TrackerKind::MhtWithout(_)) {
            cfg.states = self.states;
            cfg.hypotheses = self.hypotheses;
        }
        cfg.lag = self.lag;
        cfg.association.false_alarms = self.false_alarms;
        cfg.solver.sigma_px = self.noise;
        cfg.visibility.detect_prob = self.detect_prob;
        cfg.motion.prior &= !self.no_prior;
        cfg.motion.prediction_covariance &= !self.paper_covariance;
        cfg.visibility_solve &= !self.no_visibility_solve;
        cfg.shape.enabled &= !self.no_shape_fit;
        cfg
    }

    /// The 3D-first labeller's settings (`--tracker 3d`).
    pub fn config_3d(&self) -> Labeller3dConfig {
        Labeller3dConfig {
            sigma_px: self.noise,
            ..Labeller3dConfig::default()
        }
    }
}

/// Tracks a loaded sequence with a progress bar, printing the first few input warnings.
pub fn run_tracker(seq: ObservedSequence, cfg: TrackerConfig, show_progress: bool) -> TrackRun {
    let pb = if show_progress {
        progress_bar(seq.meta.frames, "tracking")
    } else {
        ProgressBar::hidden()
    };
    let run = track_sequence(seq, cfg, &|| pb.inc(1));
    pb.finish_and_clear();
    for w in run.warnings.iter().take(5) {
        eprintln!("warning: {w}");
    }
    run
}

/// Tracks the sequence in `args.seqdir` with the tracker `args` choose (and the rig and
/// subject they may override) and writes the result folder `args.out`.
fn track_to(args: &TrackArgs) -> Result<Summary> {
    args.validate()?;
    let (seqdir, out) = (&args.seqdir, &args.out);
    let loading = std::time::Instant::now();
    // The detections are read, and the results written, frame by frame.
    let (mut seq, detections) = ObservedSequence::open(seqdir)?;
    if let Some(rig) = &args.rig {
        seq = seq.with_rig(rig).context("--rig")?;
    }
    if let Some(subject) = &args.subject {
        seq = seq.with_subject(subject).context("--subject")?;
    }
    let fps = seq.meta.fps;
    let staging = StagedDir::new(out, "summary.json", "a tracking result folder")?;
    let writing = || format!("writing {}", out.display());
    let mut stream = ResultStream::create(staging.path(), &seq.subject, args.fill_gaps).with_context(writing)?;
    let loading = loading.elapsed().as_secs_f64();
    let pb = progress_bar(seq.meta.frames, "tracking");
    let mut run = match args.tracker {
        TrackerKind::ThreeD => track_stream_3d(seq, detections, args.config_3d(), &mut stream, &|| pb.inc(1)),
        _ => track_stream(seq, detections, args.config(), WINDOW_S, &mut stream, &|| pb.inc(1)),
    }
    .with_context(writing)?;
    pb.finish_and_clear();
    run.summary.add_wall("load", loading);
    for w in run.warnings.iter().take(5) {
        eprintln!("warning: {w}");
    }
    stream
        .finish(&run.subject, fps, &run.summary)
        .and_then(|()| staging.commit())
        .with_context(writing)?;
    Ok(run.summary)
}

/// True when two paths name the same existing folder.
pub fn same_folder(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

pub fn track(args: &TrackArgs) -> Result<()> {
    let summary = track_to(args)?;
    if args.tracker == TrackerKind::ThreeD {
        println!(
            "labelled {} frames (3D-first) in {:.2} ms/frame; wrote {}",
            summary.frames,
            summary.ms_per_frame,
            args.out.display()
        );
        return Ok(());
    }
    println!(
        "tracked {} frames (I = {}, J = {}) in {:.2} ms/frame; wrote {}",
        summary.frames,
        summary.states,
        summary.hypotheses,
        summary.ms_per_frame,
        args.out.display()
    );
    Ok(())
}

#[derive(Args)]
pub struct ScoreArgs {
    /// Result folder written by `trellis track`.
    pub resdir: PathBuf,
    /// Sequence folder whose truth/ the result is scored against.
    #[arg(long)]
    pub truth: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn score(args: &ScoreArgs) -> Result<()> {
    let s = trellis_bench::score::score(&args.resdir, &args.truth)?;
    if args.json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        println!("detection accuracy     {:.4}", s.detection_accuracy);
        println!("frame accuracy         {:.4}", s.frame_accuracy);
        println!("marker recall          {:.4}", s.marker_recall);
        println!("false-alarm rejection  {:.4}", s.false_alarm_rejection);
        println!("label swaps            {}", s.label_swaps);
        println!("3D marker RMSE         {:.1} mm", s.marker_rmse_mm);
        println!("joint angle RMSE       {:.2} deg", s.joint_rmse_deg);
        println!("frames                 {}", s.frames);
        println!(
            "time                   {:.2} ms/frame ({:.1}× real time)",
            s.ms_per_frame, s.realtime_factor
        );
    }
    Ok(())
}

#[derive(Args)]
pub struct StatsArgs {
    /// A .c3d file, a .bvh file (retargeted onto the full-body humanoid) or a sequence folder.
    pub path: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn stats(args: &StatsArgs) -> Result<()> {
    let rec = trellis_bench::motion::read_any(&args.path)?;
    let s = trellis_bench::motion::stats(&rec);
    if args.json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        let n = rec.markers.first().map_or(0, Vec::len);
        println!(
            "{}: {} frames at {} Hz, {} markers",
            args.path.display(),
            rec.markers.len(),
            rate(rec.fps),
            n
        );
        println!(
            "speed (m/s)          p50 {:.2}  p90 {:.2}  p95 {:.2}  p99 {:.2}",
            s.speed_p50, s.speed_p90, s.speed_p95, s.speed_p99
        );
        println!(
            "acceleration (m/s²)  p50 {:.1}  p90 {:.1}  p95 {:.1}",
            s.accel_p50, s.accel_p90, s.accel_p95
        );
    }
    Ok(())
}

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub merge: Option<BenchCommand>,
    /// Run the cells of this suite file (TOML: named cells of a scene, `set` values merged
    /// over it, cameras, fps, trackers, seeds) instead of sweeping one scene.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["scene", "cameras", "fps", "seeds", "trackers", "duration"])]
    pub suite: Option<PathBuf>,
    /// Scene to sweep (a relative path not found here is looked up in the Trellis checkout,
    /// so the default works from any directory).
    #[arg(long, default_value = "scenes/paper.toml")]
    pub scene: PathBuf,
    /// Camera counts (a generated rig's count is overridden), each 1 to 64.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,8")]
    pub cameras: Vec<usize>,
    /// Frame rates (Hz).
    #[arg(long, value_delimiter = ',', default_value = "12.5,25,50,100")]
    pub fps: Vec<f64>,
    /// Seeds: a range `1..5` (inclusive) or a list `1,2,7`.
    #[arg(long, default_value = "1..5")]
    pub seeds: String,
    /// Trackers, comma-separated: `mht` (default I and J), `sht` (I = J = 1, every other
    /// mechanism on: the fair single-hypothesis baseline), `3d` (the 3D-first labeller),
    /// `sht-paper`, `mht-no-<mechanism>` (ablations; see `trellis track --help`).
    #[arg(long, value_delimiter = ',', default_value = "mht,sht")]
    pub trackers: Vec<String>,
    /// Override the scene's duration (s) [default: the scene's].
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Run only shard k of n (`k/n`, 1-based), for array jobs; merge with `trellis bench merge`.
    #[arg(long)]
    pub shard: Option<String>,
    /// Output folder: runs.csv, summary.md, summary.json and the figures; built beside it and
    /// renamed into place (an earlier bench output there is replaced). Finished runs are
    /// recorded in OUT.resume.csv until then, so the same command after an interrupt
    /// skips them.
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    #[command(flatten)]
    pub check: CheckArgs,
    /// Keep every run's sequence and result under OUT/runs/{run}-{cell}-{cameras}c-{fps}fps-s{seed}-{tracker}/
    /// (seq/ and res/), to look into a run with `trellis score` or `trellis dev`.
    #[arg(long)]
    pub keep: bool,
}

/// The regression check and the baseline, for a run and for a merge.
#[derive(Args)]
pub struct CheckArgs {
    /// Compare with this baseline (a JSON array of cells, as written by --write-baseline or a
    /// copied summary.json); exit 1 when a cell's mean detection accuracy drops by more than
    /// --tolerance or its worst run falls below the cell's `floor_detection_accuracy`.
    #[arg(long, value_name = "BASELINE.json")]
    pub check: Option<PathBuf>,
    /// Allowed drop of mean detection accuracy per cell in --check.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.01)]
    pub tolerance: f64,
    /// Also write a baseline for --check: every cell, with its floor at its worst run's
    /// detection accuracy minus --floor-margin.
    #[arg(long, value_name = "FILE")]
    pub write_baseline: Option<PathBuf>,
    /// Margin below each cell's worst run for the floors of --write-baseline.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.02)]
    pub floor_margin: f64,
}

impl CheckArgs {
    /// Checks the numbers, and that the baseline reads, before any work.
    fn validate(&self) -> Result<()> {
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            anyhow::bail!("--tolerance {}: must be a number ≥ 0", self.tolerance);
        }
        if !(self.floor_margin.is_finite() && self.floor_margin >= 0.0) {
            anyhow::bail!("--floor-margin {}: must be a number ≥ 0", self.floor_margin);
        }
        if let Some(base) = &self.check {
            trellis_bench::check::check(&[], base, self.tolerance)?;
        }
        Ok(())
    }

    /// Writes the baseline if asked, then checks: returns whether the check (if any) passed.
    fn finish(&self, cells: &[trellis_bench::summary::CellSummary]) -> Result<bool> {
        use trellis_bench::check::{baseline_json, check, unchecked};
        if let Some(path) = &self.write_baseline {
            trellis_model::error::write_atomic(path, baseline_json(cells, self.floor_margin).as_bytes())?;
            println!(
                "wrote the baseline {} (floors: worst − {})",
                path.display(),
                self.floor_margin
            );
        }
        let Some(base) = &self.check else {
            return Ok(true);
        };
        for c in unchecked(cells, base)? {
            eprintln!("note: {c}: not in the baseline, not checked");
        }
        let failures = check(cells, base, self.tolerance)?;
        for f in &failures {
            eprintln!("regression: {f}");
        }
        if failures.is_empty() {
            println!(
                "check against {} passed ({} cells, tolerance {}, floors where given)",
                base.display(),
                cells.len(),
                self.tolerance
            );
        }
        Ok(failures.is_empty())
    }
}

#[derive(clap::Subcommand)]
pub enum BenchCommand {
    /// Join shards' runs.csv into one set of outputs.
    Merge {
        /// Shard output folders (each with a runs.csv).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        check: CheckArgs,
    },
}

/// Parses `k/n` with 1 ≤ k ≤ n.
fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let parsed = s
        .split_once('/')
        .and_then(|(k, n)| Some((k.parse::<usize>().ok()?, n.parse::<usize>().ok()?)));
    match parsed {
        Some((k, n)) if k >= 1 && k <= n => Ok((k, n)),
        _ => anyhow::bail!("--shard `{s}`: expected k/n with 1 ≤ k ≤ n"),
    }
}

/// `trellis bench`: returns whether the check (if any) passed.
pub fn bench(args: &BenchArgs) -> Result<bool> {
    use trellis_bench::suite::Suite;
    use trellis_bench::sweep::{
        merge_runs, parse_seeds, run_jobs_journaled, shard, summary_markdown, write_outputs, Journal, OutputDir,
        SweepSpec, TrackerKind,
    };
    if let Some(BenchCommand::Merge { dirs, out, check }) = &args.merge {
        check.validate()?;
        let paths: Vec<PathBuf> = dirs.iter().map(|d| d.join("runs.csv")).collect();
        let runs = merge_runs(&paths)?;
        if runs.is_empty() {
            anyhow::bail!("bench merge: the runs.csv files hold no runs; nothing to merge");
        }
        let staging = OutputDir::new(out)?;
        let cells = write_outputs(staging.path(), &runs)?;
        staging.commit()?;
        print!("{}", summary_markdown(&cells));
        warn_if_no_font();
        println!("merged {} runs into {}", runs.len(), out.display());
        return check.finish(&cells);
    }
    let shard_of = args.shard.as_deref().map(parse_shard).transpose()?;
    args.check.validate()?;
    for &n in &args.cameras {
        check_overrides(&Overrides {
            cameras: Some(n),
            ..Overrides::default()
        })?;
    }
    for &f in &args.fps {
        check_overrides(&Overrides {
            fps: Some(f),
            ..Overrides::default()
        })?;
    }
    check_overrides(&Overrides {
        duration: args.duration,
        ..Overrides::default()
    })?;
    if let Some(d) = args.duration {
        if let Some(f) = args.fps.iter().find(|&&f| (d * f).round() < 1.0) {
            anyhow::bail!("--duration {d}: shorter than one frame at {} fps", rate(*f));
        }
    }
    let jobs = match &args.suite {
        Some(path) => Suite::load(path)?.jobs(),
        None => {
            let seeds = parse_seeds(&args.seeds)
                .with_context(|| format!("--seeds `{}`: expected `a..b` or `a,b,c`", args.seeds))?;
            let trackers = args
                .trackers
                .iter()
                .map(|t| {
                    TrackerKind::parse(t)
                        .with_context(|| format!("--trackers: unknown tracker `{t}` ({})", TrackerKind::names()))
                })
                .collect::<Result<Vec<_>>>()?;
            SweepSpec {
                scene: in_checkout(&args.scene),
                cameras: args.cameras.clone(),
                fps: args.fps.clone(),
                seeds,
                trackers,
                duration: args.duration,
                shard: shard_of,
            }
            .jobs()?
        }
    };
    let jobs = shard(jobs, shard_of);
    let pb = ProgressBar::new(jobs.len() as u64);
    pb.set_style(
        ProgressStyle::with_template("bench [{bar:40}] {pos}/{len} runs (eta {eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let staging = OutputDir::new(&args.out)?;
    let work = staging.path().join(".work");
    let keep = args.keep.then(|| staging.path().join("runs"));
    // Runs finished by an interrupted attempt with the same --out are not done again.
    let journal = Journal::open(&args.out)?;
    if journal.resumed() > 0 {
        eprintln!(
            "resuming: {} runs done before, from {}",
            journal.resumed(),
            journal.path().display()
        );
    }
    let runs = run_jobs_journaled(&jobs, &work, keep.as_deref(), Some(&journal), &|| pb.inc(1));
    let _ = std::fs::remove_dir_all(&work);
    let runs = runs?;
    pb.finish_and_clear();
    let cells = write_outputs(staging.path(), &runs)?;
    staging.commit()?;
    journal.finish();
    print!("{}", summary_markdown(&cells));
    warn_if_no_font();
    println!("wrote {} runs to {}", runs.len(), args.out.display());
    args.check.finish(&cells)
}

/// A relative path that does not exist from here but does in the Trellis checkout (the
/// built-in scenes): the checkout's; any other path as given.
pub fn in_checkout(path: &Path) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    if path.is_relative() && !path.exists() && root.exists() {
        root
    } else {
        path.to_path_buf()
    }
}

/// Says once, on stderr, when figures can only be written as SVG (no font for PNG).
pub fn warn_if_no_font() {
    if let Err(why) = trellis_bench::plot::font() {
        eprintln!("warning: {why}");
    }
}
