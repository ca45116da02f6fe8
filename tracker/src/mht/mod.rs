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
use input::InputLog;
use monitor::Monitor;
use nalgebra::{DMatrix, Point2};
use rayon::prelude::*;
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
mod smooth;
mod startup;
#[cfg(test)]
mod testutil;
pub mod trellis;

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
    times: StageTimes,
}

impl Tracker {
    /// A tracker of `subject` seen by `rig` at `fps` frames per second.
    pub fn new(subject: Subject, rig: Rig, cfg: TrackerConfig, fps: f64) -> Tracker {
        let dt = 1.0 / fps;
        let ctx = Context {
            areas: rig.cameras.iter().map(Camera::area).collect(),
            limbs: limbs(&subject),
            twin: startup::twins(&subject),
            predictor: Box::new(ConstantVelocity::for_interval(dt)),
            noise: ProcessNoise::new(&cfg.motion, dt, subject.nv),
            pool: SolverPool::default(),
            subject,
            rig,
            cfg,
        };
        Tracker {
            monitor: Monitor::new(&ctx.cfg.recovery),
            ctx,
            trellis: Trellis::default(),
            input: InputLog::default(),
            times: StageTimes::default(),
        }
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

    /// Warnings about the input so far (skipped detections, missing cameras).
    pub fn warnings(&self) -> &[String] {
        self.input.warnings()
    }

    /// Frames processed so far.
    pub fn frames(&self) -> usize {
        self.trellis.len()
    }

    /// Processes the next frame (one list of detections per camera, in the rig's order).
    /// Returns the fixed-lag output for frame k − L once k ≥ L.
    pub fn push(&mut self, frame: &[Vec<Point2<f64>>]) -> Option<FrameResult> {
        let frame = self.input.sanitise(&self.ctx.rig, frame);
        let ctx = &self.ctx;
        let rec = &ctx.cfg.recovery;
        let prev = self.trellis.last();
        let tracking = prev.iter().any(|n| n.qpos.is_some());
        let (mut cands, top_check) = if tracking {
            let (cands, check, times) = ctx.extend_all(prev, &frame, &self.monitor);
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
        }
        if !tracking || (rec.reinitialise && self.monitor.lost()) {
            let (parent, base) = best_prev.map_or((None, 0.0), |(i, lp)| (Some(i), lp));
            // A fresh start competes on this frame's evidence, with a small birth cost.
            let base = if tracking { base - rec.birth_cost } else { base };
            let recent = best_prev.and_then(|(i, _)| prev[i].qpos.as_deref());
            cands.extend(ctx.initialise(&frame, base, parent, recent));
            self.monitor.restarted();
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
        let best = &nodes[0];
        let checks = best.qpos.as_deref().map(|q| {
            let total: usize = frame.iter().map(Vec::len).sum();
            let assigned: usize = best.assoc.iter().flatten().filter(|d| d.is_some()).count();
            let expected_fa = ctx.cfg.association.false_alarms * frame.len() as f64;
            self.monitor.explained(total, assigned, expected_fa);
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
        let committed = self.trellis.committed_frame(self.ctx.cfg.lag);
        committed.map(|f| self.path_result(f))
    }

    /// Result of frame `f` along the path of the current best hypothesis (walked back only to
    /// frame f − 1).
    fn path_result(&self, f: usize) -> FrameResult {
        let first = f.saturating_sub(1);
        let path = self.trellis.best_path_from(first);
        let mut solver = self.ctx.pool.get(&self.ctx.subject);
        self.smoothed(&mut solver, f, &|k| path[k - first])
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

    /// The best path over the whole sequence (revising earlier frames).
    pub fn best_path(&self) -> Vec<FrameResult> {
        let idx = self.trellis.best_path_indices();
        (0..self.trellis.len())
            .into_par_iter()
            .map_init(
                || self.ctx.pool.get(&self.ctx.subject),
                |solver, k| self.smoothed(solver, k, &|f| idx[f]),
            )
            .collect()
    }
}
