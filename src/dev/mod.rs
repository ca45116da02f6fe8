//! `trellis dev …`: the developers' tools — small programs that look inside a tracking run
//! with the simulator's truth beside it (accuracy of a setting over many sequences, the
//! trellis of hypotheses around a frame, the visibility model against the truth, …). They
//! are hidden from `trellis --help` because users never need them; `trellis dev --help`
//! lists them and docs/dev-tools.md shows a use of each.
//!
//! Every tool reads sequences, truth and results through `trellis_model`'s readers, so a
//! malformed file is an error naming it (exit code 2), never a panic. The tracker is driven
//! through its public API only (`Tracker::new`, `push`, `hypotheses`, `best_path`), and the
//! tracker settings the tools expose live in one place, [`TrackerFlags`].
use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use std::ops::Range;
use std::path::{Path, PathBuf};
use trellis_model::truth::Label;
use trellis_model::{Frame, FrameResult, ObservedSequence, Subject, Truth};
use trellis_tracker::visibility::VisibilityModel;
use trellis_tracker::{Tracker, TrackerConfig};

mod away;
mod diagnose;
mod find_toe;
mod hyps;
mod quick_eval;
mod vis_calib;

#[derive(Args)]
pub struct DevArgs {
    #[command(subcommand)]
    tool: Tool,
}

#[derive(Subcommand)]
enum Tool {
    /// Track sequences and print their label accuracy against the truth (tuning loop).
    ///
    /// Tracks every SEQDIR with the given settings and prints, per sequence and pooled, the
    /// share of detections (false alarms included) the final best path labels right — the
    /// same figure as `trellis score`'s detection accuracy, without writing a result folder.
    QuickEval(quick_eval::Args),
    /// Accuracy after the subject leaves the view for a stretch of frames (recovery scan).
    ///
    /// Tracks SEQDIR with the detections of frames FROM..TO reduced to the false alarms, as if
    /// the subject had walked out of view, and prints the accuracy of the final best path from
    /// --settle seconds after TO to the end.
    Away(away::Args),
    /// Find the paper's toe/ankle case in simulated sequences and show how it was labelled.
    ///
    /// Lists the frames where a toe marker reappears in a camera while its ankle is hidden
    /// there (from the truth), with the single-hypothesis tracker's label for it, and the
    /// MHT's at that frame, one frame later and on its final best path.
    FindToe(find_toe::Args),
    /// Every retained hypothesis around a frame, with its likelihood terms.
    ///
    /// For each frame in FROM..=TO: each hypothesis' parent and path log-probability, the 3D
    /// error of the named markers against the truth and the detection each took per camera,
    /// the likelihood at the solved pose (σ = 1 px, no prediction spread) with the named
    /// markers' terms, and its prediction's error.
    Hyps(hyps::Args),
    /// One frame of a result against the truth: markers, visibility, labels, per camera.
    ///
    /// Prints the true and solved 3D position of every marker, and per camera each marker's
    /// true visibility, the visibility model's v at the true pose, its true and solved
    /// projections, and which detection the truth and the tracker give it.
    Diagnose(diagnose::Args),
    /// The visibility model against the simulator's Embree visibility (reliability table).
    ///
    /// At the true pose of every frame (or the tracker's solved pose), computes the model's
    /// soft visibility v for every marker in the image of every camera and prints the share
    /// truly visible per bin of v, per marker the mean v of hidden and of visible markers, and
    /// the mean log-likelihood of the truth's visibility under P_D = λ_D v.
    VisCalib(vis_calib::Args),
}

pub fn run(args: &DevArgs) -> Result<()> {
    match &args.tool {
        Tool::QuickEval(a) => quick_eval::run(a),
        Tool::Away(a) => away::run(a),
        Tool::FindToe(a) => find_toe::run(a),
        Tool::Hyps(a) => hyps::run(a),
        Tool::Diagnose(a) => diagnose::run(a),
        Tool::VisCalib(a) => vis_calib::run(a),
    }
}

fn defaults() -> TrackerConfig {
    TrackerConfig::default()
}

/// The tracker settings a developer tunes from the command line. Every tool that runs the
/// tracker takes these; [`TrackerFlags::config`] is the only place that maps them onto
/// [`TrackerConfig`] (and [`TrackerFlags::visibility_model`] onto the visibility model), so
/// a change to the configuration's layout is made here alone.
#[derive(Args, Clone, Debug)]
pub struct TrackerFlags {
    /// I: state hypotheses kept per frame (1 with --hypotheses 1 is the single-hypothesis
    /// tracker).
    #[arg(long, value_name = "I", default_value_t = defaults().states)]
    pub states: usize,
    /// J: association hypotheses tried per state.
    #[arg(long, value_name = "J", default_value_t = defaults().hypotheses)]
    pub hypotheses: usize,
    /// The paper's pose update: no second solve of the leading candidates with the
    /// likelihood's visibility terms.
    #[arg(long)]
    pub no_visibility_solve: bool,
    /// Levenberg–Marquardt iterations per pose solve, at most.
    #[arg(long, value_name = "N", default_value_t = defaults().solver.max_iterations)]
    pub solver_iterations: usize,
    /// Angular acceleration (rad/s²) that spreads the constant-velocity prediction.
    #[arg(long, value_name = "RAD_PER_S2", default_value_t = defaults().motion.accel_angular)]
    pub accel_angular: f64,
    /// Linear acceleration (m/s²) that spreads the constant-velocity prediction.
    #[arg(long, value_name = "M_PER_S2", default_value_t = defaults().motion.accel_linear)]
    pub accel_linear: f64,
    /// Floor (rad) on the prediction's angular uncertainty.
    #[arg(long, value_name = "RAD", default_value_t = defaults().motion.floor_angular)]
    pub floor_angular: f64,
    /// Floor (m) on the prediction's positional uncertainty.
    #[arg(long, value_name = "M", default_value_t = defaults().motion.floor_linear)]
    pub floor_linear: f64,
    /// Blur width w (m) of the soft visibility: clearance beyond which a body part no longer
    /// dims a marker.
    #[arg(long, value_name = "M", default_value_t = defaults().visibility.blur)]
    pub blur: f64,
    /// χ² gate (2 degrees of freedom) on a detection's innovation.
    #[arg(long, value_name = "CHI2", default_value_t = defaults().association.gate)]
    pub gate: f64,
}

impl TrackerFlags {
    /// The tracker configuration these flags describe (everything else at its default).
    pub fn config(&self) -> TrackerConfig {
        let mut cfg = TrackerConfig::with_hypotheses(self.states.max(1), self.hypotheses.max(1));
        cfg.visibility_solve = !self.no_visibility_solve;
        cfg.solver.max_iterations = self.solver_iterations;
        cfg.motion.accel_angular = self.accel_angular;
        cfg.motion.accel_linear = self.accel_linear;
        cfg.motion.floor_angular = self.floor_angular;
        cfg.motion.floor_linear = self.floor_linear;
        cfg.visibility.blur = self.blur;
        cfg.association.gate = self.gate;
        cfg
    }

    /// The same settings with I = J = 1: the single-hypothesis tracker.
    pub fn single(&self) -> TrackerFlags {
        TrackerFlags {
            states: 1,
            hypotheses: 1,
            ..self.clone()
        }
    }

    /// The visibility model the tracker runs with under these flags (λ_D and the blur).
    pub fn visibility_model(&self) -> VisibilityModel {
        self.config().visibility
    }
}

/// The soft-visibility model's settings, for the tools that evaluate the model alone
/// (without running the tracker).
#[derive(Args, Clone, Debug)]
pub struct VisibilityFlags {
    /// Blur width w (m): clearance beyond which a body part no longer dims a marker.
    #[arg(long, value_name = "M", default_value_t = VisibilityModel::default().blur)]
    pub blur: f64,
    /// Length of ray (m) along which the marker's own body part is ignored.
    #[arg(long, value_name = "M", default_value_t = VisibilityModel::default().own_skip)]
    pub own_skip: f64,
}

impl VisibilityFlags {
    pub fn model(&self) -> VisibilityModel {
        VisibilityModel {
            blur: self.blur,
            own_skip: self.own_skip,
            ..VisibilityModel::default()
        }
    }
}

/// A simulated sequence folder: what the tracker may read, and the truth beside it.
pub struct Labelled {
    pub dir: PathBuf,
    pub seq: ObservedSequence,
    pub truth: Truth,
}

impl Labelled {
    /// Reads `dir`'s observations and truth through the model's readers, and checks that the
    /// truth labels exactly the detections there are (so the tools may index both alike).
    pub fn load(dir: &Path) -> Result<Labelled> {
        let seq = ObservedSequence::load(dir)?;
        let truth = seq.load_truth(dir)?;
        for (f, (frame, labels)) in seq.observations.frames.iter().zip(&truth.labels).enumerate() {
            for (c, (dets, ls)) in frame.cameras.iter().zip(labels).enumerate() {
                if dets.len() != ls.len() {
                    bail!(
                        "{}: frame {f}, camera {c}: {} labels for {} detections",
                        dir.join("truth/labels.csv").display(),
                        ls.len(),
                        dets.len()
                    );
                }
            }
        }
        Ok(Labelled {
            dir: dir.to_path_buf(),
            seq,
            truth,
        })
    }

    /// The body that made the detections: truth/subject.xml where the simulator varied the
    /// performer (`None`: the nominal model did). The nominal model at the true pose puts a
    /// performer of another stature centimetres off.
    pub fn true_body(&self) -> Result<Option<Subject>> {
        let xml = self.truth.subject_xml.as_deref();
        Ok(xml.map(|x| Subject::from_xml(x, self.names())).transpose()?)
    }

    /// The body a result folder was tracked with at its end: its calibrated subject.xml
    /// (`None` when it has none, e.g. with the shape fit off).
    pub fn result_body(&self, resdir: &Path) -> Result<Option<Subject>> {
        let path = resdir.join("subject.xml");
        Ok(path.is_file().then(|| Subject::load(&path, self.names())).transpose()?)
    }

    /// The marker names, in the subject's order.
    pub fn names(&self) -> &[String] {
        &self.seq.subject.marker_names
    }

    /// A tracker for this sequence with `cfg`, given a fresh copy of its subject and rig
    /// (the tracker owns them; the sequence keeps its own for the tools' kinematics).
    pub fn tracker(&self, cfg: TrackerConfig) -> Result<Tracker> {
        let fresh = ObservedSequence::load(&self.dir)?;
        Ok(Tracker::new(fresh.subject, fresh.rig, cfg, self.seq.meta.fps))
    }

    /// Tracks `frames` (this sequence's detections, perhaps altered) with `cfg` and returns
    /// the final best path.
    pub fn track(&self, cfg: TrackerConfig, frames: &[Frame]) -> Result<Vec<FrameResult>> {
        let mut tracker = self.tracker(cfg)?;
        for f in frames {
            tracker.push(&f.cameras);
        }
        Ok(tracker.best_path())
    }

    /// The detections of every frame, per camera.
    pub fn frames(&self) -> &[Frame] {
        &self.seq.observations.frames
    }

    /// (right, total) detections of frames `range` that `path` labels as the truth does.
    pub fn count_right(&self, path: &[FrameResult], range: Range<usize>) -> (usize, usize) {
        let (mut ok, mut n) = (0, 0);
        for f in range.filter(|f| *f < path.len()) {
            for (c, labels) in self.truth.labels[f].iter().enumerate() {
                for (d, truth) in labels.iter().enumerate() {
                    ok += is_right(truth, path[f].labels[c][d]) as usize;
                    n += 1;
                }
            }
        }
        (ok, n)
    }
}

/// Whether the tracker's label `got` (a marker, or `None` for a false alarm) is right for the
/// truth label `truth`: a merged blob is right under any of its markers.
pub fn is_right(truth: &Label, got: Option<usize>) -> bool {
    match truth {
        Label::FalseAlarm => got.is_none(),
        Label::Markers(ms) => got.is_some_and(|m| ms.contains(&m)),
    }
}

/// A tracker label as written in `labels.csv`: the marker's name, or `FA`.
pub fn label_name(names: &[String], label: Option<usize>) -> &str {
    label.map_or("FA", |m| names[m].as_str())
}

/// Checks a frame number given on the command line against the sequence's length.
pub fn check_frame(flag: &str, frame: usize, frames: usize, dir: &Path) -> Result<()> {
    if frame >= frames {
        bail!(
            "{flag} {frame}: {} has frames 0..{} only",
            dir.display(),
            frames.saturating_sub(1)
        );
    }
    Ok(())
}
