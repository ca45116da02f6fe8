//! The multiple hypothesis tracker (paper §3): per frame, every retained state hypothesis i
//! predicts, proposes its J best associations, solves the pose for each, and scores the path
//! (eq. 13) at the solved state; the I best distinct paths survive, a candidate with the same
//! association and the same pose as a better one merging into it. Back-pointers keep every
//! surviving path, so the answer at the end is the best path — which may revise earlier frames,
//! and is relabelled frame by frame between its neighbours (`smooth`) — and a fixed-lag mode
//! commits frame k − L as frame k arrives. I = J = 1 is the single-hypothesis tracker the paper
//! improves on.
//!
//! [`Tracker::push`] runs the stages, one module each:
//!
//! * `input` — the detections as given, sanitised, and the map of labels back to them;
//! * `extend` — proposals (prediction, motion prior, J associations) and their solve jobs,
//!   the wide-gate re-association and the leaders' second solve with the visibility terms;
//! * `reacquire` — limb checks and re-acquisition of suspect limbs;
//! * `startup` — fresh paths: start-up, recovery after a loss, limb refreshes;
//! * `scoring` — eq. 13: likelihood at the solved state, prior cost, the posterior;
//! * `expected` — what the cameras are expected to see at a pose, shared by all of them;
//! * `select` — sorting, merging and the I survivors (and the other-facing slot);
//! * `monitor` — the counters that decide recovery;
//! * [`trellis`] — the nodes per frame, back-pointers, best path and fixed-lag commit;
//! * `smooth` — the two-sided relabelling of the chosen path.
//!
//! The stateful stages own their state (`Trellis`, `Monitor`, `InputLog`); the others are
//! functions of the read-only `Context` (subject, rig, configuration, predictor, solvers).
use crate::association::CameraAssociation;
use crate::limbs::{limbs, Limb};
use crate::predict::{ConstantVelocity, Predictor, ProcessNoise};
use crate::solver::{Observation, SolverPool};
use crate::timing::Laps;
use input::InputLog;
use monitor::Monitor;
use nalgebra::{DMatrix, Point2};
use rayon::prelude::*;
use shape::ShapeFit;
use smooth::RelabelKey;
use trellis::Node;
use trellis_model::camera::Camera;
use trellis_model::rig::Rig;
use trellis_model::subject::Subject;
use trellis_model::FrameResult;

pub use crate::config::{RecoveryConfig, TrackerConfig};
pub use trellis::{Hypothesis, Linked, Trellis};

mod expected;
mod extend;
mod input;
mod monitor;
mod reacquire;
mod scoring;
mod select;
pub(crate) mod shape;
mod smooth;
mod startup;
#[cfg(test)]
mod testutil;
pub mod trellis;

/// Scales of the current body estimate that the first start-up tries (people differ from the
/// nominal model by about ±10% in stature).
const STARTUP_SCALES: [f64; 3] = [0.9, 1.0, 1.1];
/// Half the 99.9% point of χ² with one degree of freedom (nats): what a scale fitted to one
/// frame must gain over the current one to replace it.
const SCALE_TEST_NATS: f64 = 5.4;

/// Per-frame counters for the bench's timing breakdown (seconds, summed over threads).
#[derive(Clone, Copy, Debug, Default)]
pub struct StageTimes {
    /// Building and ranking the associations.
    pub association: f64,
    /// Predicting what the cameras see (visibility) and scoring solved poses.
    pub visibility: f64,
    /// Pose solving.
    pub solving: f64,
}

impl StageTimes {
    fn add(&mut self, t: &StageTimes) {
        self.association += t.association;
        self.visibility += t.visibility;
        self.solving += t.solving;
    }
}

/// What every stage reads and none changes while a frame is processed.
struct Context {
    subject: Subject,
    rig: Rig,
    cfg: TrackerConfig,
    /// Image area per camera (px²), the false alarms' uniform density.
    areas: Vec<f64>,
    /// The skeleton's limbs.
    limbs: Vec<Limb>,
    /// Per marker, the marker at its place when the subject is turned round (LTOE → RANK).
    twin: Vec<usize>,
    predictor: Box<dyn Predictor>,
    /// The prediction's process noise at the sequence's frame interval.
    noise: ProcessNoise,
    /// Solvers reused across frames and workers.
    pool: SolverPool,
    /// Std (m) of a marker's position that the body model itself leaves: the subject's
    /// shape before it is fitted, and what remains after (skin, marker wobble).
    body_sd_m: f64,
    /// Camera predictions with a non-finite marker made unpredictable (see
    /// `CameraPrediction::make_finite`), counted for the run's warnings.
    unpredictable: std::sync::atomic::AtomicUsize,
}

/// A candidate for the next frame's list of hypotheses.
#[derive(Clone)]
struct Candidate {
    qpos: Vec<f64>,
    /// Posterior information (inverted into the node's covariance if the candidate survives).
    info: DMatrix<f64>,
    velocity: Option<Vec<f64>>,
    assoc: Vec<CameraAssociation>,
    /// Path score (eq. 13).
    log_prob: f64,
    parent: Option<usize>,
    predicted: Option<Vec<f64>>,
    /// Order among candidates of equal score: (parent, association rank) for extensions,
    /// (usize::MAX − 2, job) for limb re-acquisitions, (usize::MAX − 1, seed) for refreshes,
    /// (usize::MAX, heading) for fresh starts.
    rank: (usize, usize),
}

/// The detections an association gives the solver.
fn observations(frame: &[Vec<Point2<f64>>], assoc: &[CameraAssociation]) -> Vec<Observation> {
    let mut obs = Vec::new();
    for (c, a) in assoc.iter().enumerate() {
        for (m, d) in a.iter().enumerate() {
            if let Some(q) = d {
                obs.push(Observation {
                    marker: m,
                    camera: c,
                    z: frame[c][*q],
                });
            }
        }
    }
    obs
}

/// The multiple hypothesis tracker: push frames, read the fixed-lag output as it comes and the
/// best path at the end.
pub struct Tracker {
    ctx: Context,
    /// Nodes of every frame (back-pointers into the previous frame's list).
    trellis: Trellis<Node>,
    input: InputLog,
    monitor: Monitor,
    shape: ShapeFit,
    times: StageTimes,
    /// Wall-clock per stage of [`Tracker::push`].
    laps: Laps,
    /// With [`Tracker::with_window`]: the most frames held, and what was decided.
    window: Option<Window>,
    /// Bumped whenever the body is replaced (a [`RelabelKey`] names the body by it).
    subject_generation: usize,
    /// Frames relabelled for the fixed-lag output or decided, for reuse
    /// ([`Tracker::smoothed_again`]).
    relabelled: std::collections::HashMap<usize, (RelabelKey, FrameResult)>,
    /// The best path's pose at the last frame it explained (no more unexplained detections
    /// than false alarms make): after a loss it seeds the fresh start, not the lost pose.
    last_explained: Option<Vec<f64>>,
}

/// The fixed window of [`Tracker::with_window`]: frames of the best path that no later frame
/// can change are handed out ([`Tracker::take_decided`]) and dropped, so memory does not grow
/// with the capture.
struct Window {
    /// Most frames held (at least L + 2, for the fixed-lag output).
    frames: usize,
    /// The next frame to decide.
    next: usize,
    /// Decided frames not yet taken.
    decided: Vec<FrameResult>,
    /// Decisions forced because the paths had not met within the window.
    forced: usize,
}

impl Tracker {
    /// A tracker of `subject` seen by `rig` at `fps` frames per second.
    /// The pruning `cfg` asks for runs only at the frame rates it allows
    /// ([`TrackerConfig::at_frame_period`]).
    pub fn new(subject: Subject, rig: Rig, cfg: TrackerConfig, fps: f64) -> Tracker {
        let cfg = cfg.at_frame_period(fps);
        let dt = 1.0 / fps;
        let mut shape_cfg = cfg.shape;
        shape_cfg.fit.sigma_px = cfg.solver.sigma_px;
        let shape = ShapeFit::new(shape_cfg, subject.clone(), fps);
        let ctx = Context {
            areas: rig.cameras.iter().map(Camera::area).collect(),
            limbs: limbs(&subject),
            twin: startup::twins(&subject),
            predictor: Box::new(ConstantVelocity::for_interval(dt)),
            noise: ProcessNoise::new(&cfg.motion, dt, subject.nv),
            pool: SolverPool::default(),
            body_sd_m: if cfg.shape.enabled {
                cfg.shape.uncalibrated_sd_m
            } else {
                0.0
            },
            unpredictable: Default::default(),
            subject,
            rig,
            cfg,
        };
        Tracker {
            monitor: Monitor::new(&ctx.cfg.recovery, fps),
            shape,
            ctx,
            trellis: Trellis::default(),
            input: InputLog::default(),
            times: StageTimes::default(),
            window: None,
            subject_generation: 0,
            relabelled: Default::default(),
            last_explained: None,
            laps: Laps::default(),
        }
    }

    /// Holds at most `frames` frames (at least L + 2): frame k of the best path is decided
    /// once every retained hypothesis descends from one node at frame k + 1 (they all will
    /// from then on, so the final best path passes there: the answer is exactly the one
    /// without a window) and the shape fit is done (the subject the frame is relabelled
    /// with is then the final one). When the paths have not met `frames` frames back, the
    /// hypotheses off the best path there are pruned (N-scan pruning) and the frame decided
    /// anyway — the window's only cost, counted in the warnings. Decided frames come out of
    /// [`Tracker::take_decided`]; [`Tracker::rest_of_best_path`] gives the others at the end.
    pub fn with_window(mut self, frames: usize) -> Tracker {
        self.window = Some(Window {
            frames: frames.max(self.ctx.cfg.lag + 2),
            next: 0,
            decided: Vec::new(),
            forced: 0,
        });
        self
    }

    /// The frames decided since the last call, in order (see [`Tracker::with_window`]).
    pub fn take_decided(&mut self) -> Vec<FrameResult> {
        self.window
            .as_mut()
            .map_or_else(Vec::new, |w| std::mem::take(&mut w.decided))
    }

    /// The best path over the frames not yet decided (all of them without a window).
    pub fn rest_of_best_path(&self) -> Vec<FrameResult> {
        let first = self.window.as_ref().map_or(0, |w| w.next);
        let Some(last) = self.trellis.len().checked_sub(1) else {
            return Vec::new();
        };
        if first > last {
            return Vec::new();
        }
        let from = first.saturating_sub(1).max(self.trellis.first());
        let idx = self.trellis.path_to(last, 0, from);
        (first..=last)
            .into_par_iter()
            .map_init(
                || self.ctx.pool.get(&self.ctx.subject),
                |solver, k| self.smoothed_again(solver, k, &|f| idx[f - from]).1,
            )
            .collect()
    }

    /// Decides what the window allows after a frame (see [`Tracker::with_window`]) and drops
    /// what no stage needs again.
    fn decide(&mut self) {
        let Some(w) = self.window.as_ref() else { return };
        let (frames, next) = (w.frames, w.next);
        let Some(last) = self.trellis.len().checked_sub(1) else {
            return;
        };
        let settled = self.shape.settled();
        // Frames before the meeting point are decided (smoothing reads one frame ahead).
        let met = self.trellis.coalesced();
        let mut upto = match met {
            Some((f, _)) if settled => f.max(next),
            _ => next,
        };
        let mut end = met.filter(|_| settled);
        let mut forced = false;
        if last + 1 - next > frames {
            // Forced: by pruning when the paths have not met, and in any case before the
            // shape is settled (the frames are relabelled with the body as it is now).
            let f = last + 1 - frames;
            if met.is_none_or(|(m, _)| m < f) {
                let node = self.trellis.best_path_from(f)[0];
                self.trellis.keep_descendants_of(f, node);
                end = Some((f, node));
                forced = true;
            } else {
                end = met;
                forced |= !settled;
            }
            upto = upto.max(f);
        }
        if upto > next {
            let (f, node) = end.expect("a decision point");
            let from = next.saturating_sub(1).max(self.trellis.first());
            let idx = self.trellis.path_to(f, node, from);
            // Many frames fall due at once when the shape settles: relabelled side by side.
            let decided: Vec<(RelabelKey, FrameResult)> = (next..upto)
                .into_par_iter()
                .map_init(
                    || self.ctx.pool.get(&self.ctx.subject),
                    |solver, k| self.smoothed_again(solver, k, &|j| idx[j - from]),
                )
                .collect();
            let w = self.window.as_mut().expect("checked");
            for (k, (key, r)) in (next..upto).zip(decided) {
                w.decided.push(r.clone());
                self.relabelled.insert(k, (key, r));
            }
            w.next = upto;
            w.forced += if forced { upto - next } else { 0 };
        }
        // Kept: the frame before the next to decide (smoothing), and from frame k − L on for
        // the next fixed-lag output (which walks back one frame before it).
        let keep = upto
            .saturating_sub(1)
            .min((last + 1).saturating_sub(self.ctx.cfg.lag + 1));
        self.trellis.drop_before(keep);
        self.input.drop_before(keep);
        self.relabelled.retain(|&k, _| k >= keep);
    }

    /// Replaces the constant-velocity predictor.
    pub fn with_predictor(mut self, p: Box<dyn Predictor>) -> Tracker {
        self.ctx.predictor = p;
        self
    }

    /// Time spent so far per stage (seconds).
    pub fn stage_times(&self) -> StageTimes {
        self.times
    }

    /// Wall-clock time so far per stage of [`Tracker::push`] (they add up to the time spent
    /// in it).
    pub fn wall_times(&self) -> &Laps {
        &self.laps
    }

    /// Gives back the subject (for writing results).
    pub fn into_subject(self) -> Subject {
        self.ctx.subject
    }

    /// The subject tracked.
    pub fn subject(&self) -> &Subject {
        &self.ctx.subject
    }

    /// The configuration the tracker runs with.
    pub fn config(&self) -> &TrackerConfig {
        &self.ctx.cfg
    }

    /// Warnings about the input so far (skipped detections, missing cameras: the first
    /// hundred), one for camera predictions that had a non-finite marker (made unpredictable
    /// instead), and one for decisions the window forced.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = self.input.warnings().to_vec();
        if self.input.warned() > w.len() {
            w.push(format!(
                "… and {} more warnings about the input",
                self.input.warned() - w.len()
            ));
        }
        w.extend(self.own_warnings());
        w
    }

    /// How many warnings were given ([`Tracker::warnings`] lists the first ones).
    pub fn warning_count(&self) -> usize {
        self.input.warned() + self.own_warnings().len()
    }

    fn own_warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        let n = self.ctx.unpredictable.load(std::sync::atomic::Ordering::Relaxed);
        if n > 0 {
            w.push(format!(
                "{n} camera predictions had a non-finite marker (a pose solved to NaN?); those markers were treated as unpredictable"
            ));
        }
        if let Some(win) = self.window.as_ref().filter(|w| w.forced > 0) {
            w.push(format!(
                "{} frames were decided by pruning: the hypotheses had not met within the window of {} frames",
                win.forced, win.frames
            ));
        }
        w
    }

    /// Frames processed so far.
    pub fn frames(&self) -> usize {
        self.trellis.len()
    }

    /// The shape fitted to the subject so far, relative to the nominal model.
    pub fn body_shape(&self) -> &crate::calibrate::BodyShape {
        self.shape.shape()
    }

    /// The nominal model the tracker was given.
    pub fn nominal_subject(&self) -> &Subject {
        self.shape.nominal()
    }

    /// The fitted shape for `summary.json`; `None` when the shape fit is off.
    pub fn subject_report(&self) -> Option<trellis_model::result::SubjectReport> {
        if !self.ctx.cfg.shape.enabled {
            return None;
        }
        Some(self.shape.report(&self.ctx.subject, self.ctx.body_sd_m))
    }

    /// Rebuilds the context around a new body (same joints and markers).
    fn set_subject(&mut self, subject: Subject) {
        self.ctx.twin = startup::twins(&subject);
        self.ctx.limbs = limbs(&subject);
        self.ctx.subject = subject;
        self.subject_generation += 1;
        // Pooled solvers hold MuJoCo data of the old body.
        self.ctx.pool = SolverPool::default();
    }

    /// The start-up's scale search: start-up runs with the body scaled to 0.9, 1 and 1.1 of the
    /// current estimate (people differ from the model by that much, and a start with the
    /// wrong scale can settle on a wrong heading); from the best, the frame's labels give a
    /// scale fit and start-up runs again with it while the scale still moves (at most three
    /// times). The body whose best start explains the frame best is kept.
    fn startup_shape(&mut self, frame: &[Vec<Point2<f64>>]) {
        use crate::calibrate::BodyShape;
        let base = self.shape.shape().clone();
        // (score, shape, best start's pose and labelled detections)
        let mut tried: Vec<(f64, BodyShape, Vec<f64>, Vec<Observation>)> = Vec::new();
        let try_shape = |this: &mut Tracker, shape: BodyShape, tried: &mut Vec<_>| -> bool {
            this.set_subject(shape.apply(this.shape.nominal()));
            let fresh = this.ctx.initialise(frame, 0.0, None, None);
            let Some(best) = select::best_candidate(fresh.iter()) else {
                return false;
            };
            tried.push((
                best.log_prob,
                shape,
                best.qpos.clone(),
                observations(frame, &best.assoc),
            ));
            true
        };
        for f in STARTUP_SCALES {
            let shape = BodyShape {
                scale: base.scale * f,
                ..base.clone()
            };
            if !try_shape(self, shape, &mut tried) {
                break;
            }
        }
        for _ in 0..3 {
            let Some((_, shape, q, obs)) = tried.iter().max_by(|a, b| a.0.total_cmp(&b.0)).cloned() else {
                break;
            };
            self.shape.set(shape.clone());
            let Some(next) = self.shape.startup_scale(&self.ctx.rig, &q, obs) else {
                break;
            };
            if tried.iter().any(|t| (next.scale / t.1.scale - 1.0).abs() < 0.003) {
                break;
            }
            try_shape(self, next, &mut tried);
        }
        // The current estimate (tried second, at factor 1) stands unless another scale explains
        // the frame better by more than a one-parameter fit of noise would (the 99.9% point of
        // χ²₁ / 2: a likelihood-ratio test, as for the shape fits).
        let incumbent = tried.iter().find(|t| t.1 == base).map(|t| t.0);
        let best = tried.iter().map(|t| t.0).fold(f64::NEG_INFINITY, f64::max);
        if let Some(i) = incumbent.filter(|&i| best - i < SCALE_TEST_NATS) {
            tried.retain(|t| t.0 == i);
        }
        let Some((_, keep, q, obs)) = tried.into_iter().max_by(|a, b| a.0.total_cmp(&b.0)) else {
            self.shape.set(base.clone());
            self.set_subject(base.apply(self.shape.nominal()));
            return;
        };
        self.shape.set(keep.clone());
        self.set_subject(keep.compiled(self.shape.nominal()));
        // How far the body is off, from the start's own residuals.
        self.ctx.body_sd_m = self.shape.spread_at(&self.ctx.subject, &self.ctx.rig, &q, obs);
        self.shape.started();
    }

    /// Processes the next frame (one list of detections per camera, in the rig's order).
    /// Returns the fixed-lag output for frame k − L once k ≥ L.
    pub fn push(&mut self, frame: &[Vec<Point2<f64>>]) -> Option<FrameResult> {
        self.laps.start();
        let frame = self.input.sanitise(&self.ctx.rig, frame);
        self.laps.lap("input");
        if self.shape.wants_startup() && !self.trellis.last().iter().any(|n| n.qpos.is_some()) {
            self.startup_shape(&frame);
            self.laps.lap("start-up");
        }
        let ctx = &self.ctx;
        let rec = &ctx.cfg.recovery;
        let prev = self.trellis.last();
        let tracking = prev.iter().any(|n| n.qpos.is_some());
        let (mut cands, top_check) = if tracking {
            let (cands, check, times) = ctx.extend_all(prev, &frame, &self.monitor, &mut self.laps);
            self.times.add(&times);
            (cands, check)
        } else {
            (Vec::new(), None)
        };
        let best_prev = prev
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.log_prob.total_cmp(&b.1.log_prob))
            .map(|(i, n)| (i, n.log_prob));
        if tracking && rec.limb_refresh && self.monitor.wants_refresh() {
            if let Some(top) = select::best_candidate(cands.iter()) {
                let base = top.parent.map_or(0.0, |p| prev[p].log_prob) - rec.refresh_cost;
                let fresh = ctx.refresh(&frame, top, base);
                cands.extend(fresh);
            }
            self.monitor.refreshed();
            self.laps.lap("limb refresh");
        }
        let lost = rec.reinitialise && self.monitor.lost();
        if !tracking || lost || (rec.reinitialise && self.monitor.wants_birth()) {
            let (parent, base) = best_prev.map_or((None, 0.0), |(i, lp)| (Some(i), lp));
            // A fresh start competes on this frame's evidence, with a small birth cost: after a
            // loss, and every `birth_every_s` while tracking (every frame at long frame periods;
            // a wrong but complete reading never counts as lost), when only the trellis tells
            // whether it is better.
            let base = if tracking { base - rec.birth_cost } else { base };
            // Joints to seed from besides the standing poses: the best path's last; after a
            // loss (or with no pose left) its last that explained the frame — the pose before
            // it went wrong, not the lost one.
            let last = best_prev.and_then(|(i, _)| prev[i].qpos.as_deref());
            let recent = match self.last_explained.as_deref() {
                Some(q) if lost || !tracking => Some(q),
                _ => last,
            };
            cands.extend(ctx.initialise(&frame, base, parent, recent));
            if !tracking || lost {
                self.monitor.restarted();
            } else {
                // The loss counters run on: a periodic start does not mean the path explains.
                self.monitor.born();
            }
            self.laps.lap("start-up");
        }
        let other_facing = rec.other_facing_slot.then_some(rec.other_facing_margin);
        let nodes = select::select(&ctx.subject, cands, ctx.cfg.states.max(1), other_facing);
        let nodes = if nodes.is_empty() {
            // Nothing to track yet: every detection is a false alarm.
            vec![Node {
                parent: best_prev.map(|(i, _)| i),
                qpos: None,
                info: None,
                assoc: vec![vec![None; ctx.subject.n_markers()]; frame.len()],
                log_prob: 0.0,
                velocity: None,
                predicted: None,
                merged: Vec::new(),
            }]
        } else {
            nodes
        };
        self.laps.lap("select");
        let best = &nodes[0];
        let checks = best.qpos.as_deref().map(|q| {
            let total: usize = frame.iter().map(Vec::len).sum();
            let assigned: usize = best.assoc.iter().flatten().filter(|d| d.is_some()).count();
            let expected_fa = ctx.cfg.association.false_alarms * frame.len() as f64;
            self.monitor.explained(total, assigned, expected_fa);
            if self.monitor.explained_last() {
                self.last_explained = best.qpos.clone();
            }
            match top_check {
                Some((a, tq, c)) if a == best.assoc && tq == q => c,
                _ => ctx.check_limbs(&mut ctx.pool.get(&ctx.subject), &frame, q, &best.assoc),
            }
        });
        self.monitor.suspects(checks.as_deref());
        // Only the latest frame's information is needed again.
        if let Some(last) = self.trellis.last_mut() {
            last.iter_mut().for_each(|n| n.info = None);
        }
        self.trellis.push(nodes);
        self.input.keep(frame);
        self.laps.lap("monitor");
        let committed = self.trellis.committed_frame(self.ctx.cfg.lag);
        if let Some(f) = committed {
            self.offer_to_shape(f);
            self.laps.lap("shape fit");
        }
        let online = committed.map(|f| self.path_result(f));
        self.laps.lap("online output");
        self.decide();
        self.laps.lap("relabelling");
        online
    }

    /// Offers committed frame `f` of the best path to the shape fit, and takes the rebuilt
    /// body when a fit was made.
    fn offer_to_shape(&mut self, f: usize) {
        let path = self.trellis.best_path_from(f);
        let node = &self.trellis.frame(f)[path[0]];
        let Some(q) = node.qpos.as_deref() else {
            return;
        };
        let frame = self.input.frame(f);
        let obs = observations(frame, &node.assoc);
        let detections = frame.iter().map(Vec::len).sum();
        if let Some((subject, spread)) = self
            .shape
            .offer(&self.ctx.rig, &self.ctx.subject, f, q, obs, detections)
        {
            if let Some(subject) = subject {
                self.set_subject(subject);
            }
            self.ctx.body_sd_m = spread;
        }
    }

    /// Result of frame `f` along the path of the current best hypothesis (walked back only to
    /// frame f − 1).
    fn path_result(&mut self, f: usize) -> FrameResult {
        let first = f.saturating_sub(1);
        let path = self.trellis.best_path_from(first);
        let (key, result) = {
            let mut solver = self.ctx.pool.get(&self.ctx.subject);
            self.smoothed_again(&mut solver, f, &|k| path[k - first])
        };
        self.relabelled.insert(f, (key, result.clone()));
        result
    }

    /// The public view of a node of frame `k`.
    fn hypothesis(&self, k: usize, n: &Node) -> Hypothesis {
        Hypothesis {
            parent: n.parent,
            qpos: n.qpos.clone(),
            predicted: n.predicted.clone(),
            labels: self.input.labels_of(&n.assoc, k),
            log_prob: n.log_prob,
            merged: n.merged.clone(),
        }
    }

    /// The hypotheses retained at frame `k` (best first), with their parents and the
    /// candidates merged into them.
    pub fn hypotheses(&self, k: usize) -> Vec<Hypothesis> {
        self.trellis.frame(k).iter().map(|n| self.hypothesis(k, n)).collect()
    }

    /// The trellis of paths so far: every frame's retained hypotheses.
    pub fn trellis(&self) -> Trellis<Hypothesis> {
        self.trellis.map(|k, n| self.hypothesis(k, n))
    }

    /// The best path over the whole sequence (revising earlier frames); with a window, only
    /// while nothing was decided (else see [`Tracker::rest_of_best_path`]).
    pub fn best_path(&self) -> Vec<FrameResult> {
        assert_eq!(self.trellis.first(), 0, "frames were dropped: use rest_of_best_path");
        let idx = self.trellis.best_path_indices();
        (0..self.trellis.len())
            .into_par_iter()
            .map_init(
                || self.ctx.pool.get(&self.ctx.subject),
                |solver, k| self.smoothed_again(solver, k, &|f| idx[f]).1,
            )
            .collect()
    }
}
