//! The multiple hypothesis tracker (paper §3): per frame, every retained state hypothesis i
//! predicts, proposes its J best associations, solves the pose for each, and scores the path
//! (eq. 13) at the solved state; the I best distinct paths survive, a candidate with the same
//! association and the same pose as a better one merging into it. Back-pointers keep every
//! surviving path, so the answer at the end is the best path — which may revise earlier frames,
//! and is relabelled frame by frame between its neighbours (`smooth`) — and a fixed-lag mode
//! commits frame k − L as frame k arrives. Limbs the best candidate leaves suspect are
//! re-acquired (`reacquire`). I = J = 1 is the single-hypothesis tracker the paper improves on.
use crate::association::{best_associations, log_gaussian, AssociationConfig, CameraAssociation, CameraPrediction};
use crate::limbs::{limbs, Limb};
use crate::predict::{ConstantVelocity, Predictor};
use crate::solver::{Observation, PoseSolver, Prior, SolverConfig, SolverPool};
use crate::visibility::VisibilityModel;
use nalgebra::{DMatrix, Matrix2, Matrix3, Point2};
use rayon::prelude::*;
use std::collections::HashMap;
use std::time::Instant;
use trellis_model::camera::Camera;
use trellis_model::rig::Rig;
use trellis_model::subject::Subject;
use trellis_model::FrameResult;

mod reacquire;
mod smooth;
#[cfg(test)]
mod testutil;

/// Everything that shapes the tracker.
#[derive(Clone, Debug)]
pub struct TrackerConfig {
    /// I: state hypotheses kept per frame.
    pub states: usize,
    /// J: association hypotheses tried per state.
    pub hypotheses: usize,
    /// λ_D: probability that a visible marker is detected.
    pub detect_prob: f64,
    /// λ_FA: expected false alarms per camera-frame.
    pub false_alarms: f64,
    /// Σ = σ² I: detection noise (px).
    pub sigma_px: f64,
    /// χ² gate (2 dof) on the innovation.
    pub gate: f64,
    /// Blur width of the soft visibility (m).
    pub blur: f64,
    /// Add the projected prediction uncertainty to Σ in the association (the paper: Σ alone).
    pub prediction_covariance: bool,
    /// Hold joints near the prediction with a Gaussian prior (the paper: likelihood alone).
    pub prior: bool,
    /// Spread of the constant-velocity prediction: linear (m/s²) and angular (rad/s²)
    /// accelerations, and a floor for the state's own uncertainty (m, rad).
    pub accel_linear: f64,
    pub accel_angular: f64,
    pub floor_linear: f64,
    pub floor_angular: f64,
    /// Fixed lag L of the online output (frames).
    pub lag: usize,
    /// Levenberg–Marquardt iterations per pose solve, at most.
    pub solver_iterations: usize,
    /// Solve the I best candidates of each frame again with the likelihood's visibility terms
    /// (paper: reprojection alone), so they are scored at the pose their association describes.
    pub visibility_solve: bool,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            states: 8,
            hypotheses: 4,
            detect_prob: 0.95,
            false_alarms: 1.0,
            sigma_px: 1.0,
            gate: 16.0,
            blur: 0.02,
            prediction_covariance: true,
            prior: true,
            accel_linear: 15.0,
            accel_angular: 60.0,
            floor_linear: 0.01,
            floor_angular: 0.05,
            lag: 10,
            solver_iterations: 30,
            visibility_solve: true,
        }
    }
}

#[derive(Clone, Debug)]
struct Node {
    parent: Option<usize>,
    qpos: Option<Vec<f64>>,
    /// Posterior information of the state (tangent space); kept for the latest frame only,
    /// and inverted to a covariance only when the node proposes (in parallel, not here).
    info: Option<DMatrix<f64>>,
    assoc: Vec<CameraAssociation>,
    log_prob: f64,
    /// Tangent velocity per frame along this path (`None` on a path's first frame, or where
    /// it was re-initialised).
    velocity: Option<Vec<f64>>,
    /// The pose predicted from the parent (`None` for a fresh start).
    predicted: Option<Vec<f64>>,
    /// Candidates with the same association that merged into this one: (parent, log_prob).
    merged: Vec<(Option<usize>, f64)>,
}

/// One retained hypothesis of one frame, for inspection (the demo's figures).
#[derive(Clone, Debug)]
pub struct Hypothesis {
    /// Index of the hypothesis it extends in the previous frame's list.
    pub parent: Option<usize>,
    /// Solved pose (`None` before the subject was found).
    pub qpos: Option<Vec<f64>>,
    /// The pose predicted from the parent, before association (`None` for a fresh start).
    pub predicted: Option<Vec<f64>>,
    /// Per camera, per input detection: marker or `None` (false alarm).
    pub labels: Vec<Vec<Option<usize>>>,
    /// Path log-probability relative to the frame's best (0 for the best).
    pub log_prob: f64,
    /// Less likely candidates with the same association that merged into this one:
    /// (their parent, their log-probability on the same scale).
    pub merged: Vec<(Option<usize>, f64)>,
}

/// Spreads (m) of the alternating association and solving that finds a lost subject or limb.
const WIDE: [f64; 5] = [0.25, 0.12, 0.06, 0.03, 0.015];
/// How far behind the leader (nats) the best hypothesis facing the other way may be and still
/// keep its slot.
const MODE_MARGIN: f64 = 100.0;
/// Largest joint (or root rotation) difference (rad) at which two candidates with the same
/// association merge.
const MERGE_RAD: f64 = 0.15;
/// The same, shorter, for the per-frame re-association of the best path.
const REACH: [f64; 3] = [0.2, 0.06, 0.02];

/// Which marker a reading facing backwards calls each marker: the one-to-one matching of the
/// A-pose's markers to their places with the body turned half round about the vertical that
/// moves them least (in squared distance), e.g. LSHO → RSHO and LTOE → RANK (and LANK → RTOE).
fn twins(subject: &Subject) -> Vec<usize> {
    let mut d = subject.data();
    subject.set_pose(&mut d, &subject.a_pose(0.0, 0.0, 0.0));
    let m = subject.markers(&d);
    let n = m.len();
    let costs = crate::assign::CostMatrix::from_fn(n, n, |i, j| {
        (m[j] - nalgebra::Point3::new(-m[i].x, -m[i].y, m[i].z)).norm_squared()
    });
    crate::assign::solve(&costs).map_or_else(|| (0..n).collect(), |s| s.assignment.row_to_col)
}

/// Do two poses agree closely enough for equal associations to be one hypothesis (every
/// joint and the root's rotation within [`MERGE_RAD`])? `dq` is scratch of length nv.
fn poses_agree(s: &Subject, a: &[f64], b: &[f64], dq: &mut [f64]) -> bool {
    s.difference(a, b, dq);
    dq[3..].iter().all(|v| v.abs() < MERGE_RAD)
}

/// The best-scoring candidate (the earlier rank among equals).
fn best_candidate<'a>(cands: impl Iterator<Item = &'a Candidate>) -> Option<&'a Candidate> {
    cands.max_by(|a, b| a.log_prob.total_cmp(&b.log_prob).then(b.rank.cmp(&a.rank)))
}

/// The limb checks of a candidate, with the association and pose they were made at.
type TopCheck = (Vec<CameraAssociation>, Vec<f64>, Vec<reacquire::LimbCheck>);

/// Heading of a pose about the vertical (rad), from its root quaternion (w, x, y, z at 3..7).
fn heading(q: &[f64]) -> f64 {
    2.0 * q[6].atan2(q[3])
}

/// Whether two poses face more than 90° apart.
fn opposed(a: &[f64], b: &[f64]) -> bool {
    let turn =
        (heading(a) - heading(b) + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    turn.abs() > std::f64::consts::FRAC_PI_2
}

/// The prediction uncertainty added to Σ in the association.
#[derive(Clone, Copy)]
enum Spread<'a> {
    None,
    /// The same 3D std (m) for every marker (start-up).
    Isotropic(f64),
    /// A covariance of the state's tangent (nv × nv), projected through the marker Jacobians.
    State(&'a DMatrix<f64>),
    /// `spread` for the markers of one limb, `still` for the others (limb re-acquisition).
    Limb {
        markers: &'a [usize],
        spread: f64,
        still: f64,
    },
}

#[derive(Clone)]
struct Candidate {
    qpos: Vec<f64>,
    /// Posterior information (inverted into the node's covariance if the candidate survives).
    info: DMatrix<f64>,
    velocity: Option<Vec<f64>>,
    assoc: Vec<CameraAssociation>,
    log_prob: f64,
    parent: Option<usize>,
    predicted: Option<Vec<f64>>,
    /// Order among candidates of equal score (parent, association rank).
    rank: (usize, usize),
}

/// Per-frame counters for the bench's timing breakdown.
#[derive(Clone, Copy, Debug, Default)]
pub struct StageTimes {
    pub association: f64,
    pub visibility: f64,
    pub solving: f64,
}

impl StageTimes {
    fn add(&mut self, t: &StageTimes) {
        self.association += t.association;
        self.visibility += t.visibility;
        self.solving += t.solving;
    }
}

/// One hypothesis' proposal for the next frame: prediction, motion prior, J associations.
struct Proposal {
    parent: usize,
    pred: Vec<f64>,
    p_pred: DMatrix<f64>,
    prior: Option<Prior>,
    assocs: Vec<Vec<CameraAssociation>>,
}

pub struct Tracker {
    subject: Subject,
    rig: Rig,
    cfg: TrackerConfig,
    dt: f64,
    predictor: Box<dyn Predictor>,
    vis: VisibilityModel,
    assoc_cfg: AssociationConfig,
    solver_cfg: SolverConfig,
    areas: Vec<f64>,
    /// Nodes of every frame (back-pointers into the previous frame's list).
    history: Vec<Vec<Node>>,
    /// Per frame and camera, the input index of each detection the tracker used (non-finite
    /// and off-image detections are left out, and labelled false alarms).
    used: Vec<Vec<Vec<usize>>>,
    /// Per frame and camera, the number of input detections.
    counts: Vec<Vec<usize>>,
    /// The sanitised detections of every frame (for relabelling the chosen path).
    frames: Vec<Vec<Vec<Point2<f64>>>>,
    /// Consecutive frames in which the best path explained too little.
    poor: usize,
    /// Consecutive frames in which it left more detections unexplained than false alarms
    /// account for (a limb was lost).
    partial: usize,
    /// Limb refreshes since the best path last explained its detections.
    refreshes: usize,
    /// The skeleton's limbs, and for each the consecutive frames the best path left it suspect.
    limbs: Vec<Limb>,
    suspect: Vec<usize>,
    warnings: Vec<String>,
    times: StageTimes,
    /// Solvers reused across frames and workers.
    pool: SolverPool,
    /// Per marker, the marker at its place when the subject is turned round (LTOE → RANK).
    twin: Vec<usize>,
}

impl Tracker {
    pub fn new(subject: Subject, rig: Rig, cfg: TrackerConfig, fps: f64) -> Tracker {
        let vis = VisibilityModel {
            detect_prob: cfg.detect_prob,
            blur: cfg.blur,
            ..VisibilityModel::default()
        };
        let assoc_cfg = AssociationConfig {
            false_alarms: cfg.false_alarms,
            gate: cfg.gate,
        };
        let solver_cfg = SolverConfig {
            sigma_px: cfg.sigma_px,
            max_iterations: cfg.solver_iterations,
            ..SolverConfig::default()
        };
        let areas = rig.cameras.iter().map(Camera::area).collect();
        let limbs = limbs(&subject);
        let twin = twins(&subject);
        Tracker {
            subject,
            rig,
            cfg,
            dt: 1.0 / fps,
            predictor: Box::new(ConstantVelocity::for_interval(1.0 / fps)),
            vis,
            assoc_cfg,
            solver_cfg,
            areas,
            history: Vec::new(),
            used: Vec::new(),
            counts: Vec::new(),
            frames: Vec::new(),
            poor: 0,
            partial: 0,
            refreshes: 0,
            limbs,
            suspect: Vec::new(),
            warnings: Vec::new(),
            times: StageTimes::default(),
            pool: SolverPool::default(),
            twin,
        }
    }

    /// Replaces the constant-velocity predictor.
    pub fn with_predictor(mut self, p: Box<dyn Predictor>) -> Tracker {
        self.predictor = p;
        self
    }

    /// Time spent so far per stage (seconds).
    pub fn stage_times(&self) -> StageTimes {
        self.times
    }

    /// Gives back the subject (for writing results).
    pub fn into_subject(self) -> Subject {
        self.subject
    }

    pub fn subject(&self) -> &Subject {
        &self.subject
    }

    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// Warnings about the input so far (skipped detections, missing cameras).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// Frames processed so far.
    pub fn frames(&self) -> usize {
        self.history.len()
    }

    /// Std of the prediction per tangent dof (root position, root rotation, joints).
    fn prediction_std(&self) -> Vec<f64> {
        let h = 0.5 * self.dt * self.dt;
        let lin = self.cfg.floor_linear.hypot(self.cfg.accel_linear * h);
        let ang = self.cfg.floor_angular.hypot(self.cfg.accel_angular * h);
        (0..self.subject.nv).map(|d| if d < 3 { lin } else { ang }).collect()
    }

    /// P_pred = P_post + Q: the covariance of the prediction from `node`, with Q the
    /// constant-velocity model's process noise.
    fn predicted_covariance(&self, node: &Node) -> DMatrix<f64> {
        let nv = self.subject.nv;
        let mut p = node
            .info
            .clone()
            .and_then(|h| h.cholesky())
            .map_or_else(|| DMatrix::zeros(nv, nv), |l| l.inverse());
        for (d, q) in self.prediction_std().iter().enumerate() {
            p[(d, d)] += q * q;
        }
        p
    }

    /// The Gaussian motion prior around `pred` with covariance `p_pred` (the process noise
    /// alone if `p_pred` is not positive definite).
    fn motion_prior(&self, pred: &[f64], p_pred: &DMatrix<f64>) -> Prior {
        Prior::from_covariance(pred.to_vec(), p_pred)
            .unwrap_or_else(|| Prior::diagonal(pred.to_vec(), &self.prediction_std()))
    }

    /// What each camera is expected to see at `qpos`, with the innovation covariance
    /// S = Σ + (projected prediction uncertainty) given by `spread`.
    fn predict_cameras(&self, solver: &mut PoseSolver, qpos: &[f64], spread: Spread) -> Vec<CameraPrediction> {
        let s = &self.subject;
        s.set_pose(&mut solver.data, qpos);
        if let Spread::State(_) = spread {
            s.marker_jacobians(&mut solver.data, &mut solver.jac);
        }
        let markers = s.markers(&solver.data);
        let shapes = s.shapes(&solver.data);
        let sigma2 = self.cfg.sigma_px * self.cfg.sigma_px;
        let nv = s.nv;
        // Per marker, the 3×3 covariance of its predicted position.
        let marker_cov: Vec<Matrix3<f64>> = (0..markers.len())
            .map(|m| match spread {
                Spread::None => Matrix3::zeros(),
                Spread::Isotropic(v) => Matrix3::identity() * (v * v),
                Spread::Limb { markers, spread, still } => {
                    let v = if markers.contains(&m) { spread } else { still };
                    Matrix3::identity() * (v * v)
                }
                Spread::State(cov) => {
                    // J P Jᵀ over the dofs that move the marker (the other columns of J are 0).
                    let j = &solver.jac[m * 3 * nv..(m + 1) * 3 * nv];
                    let dofs = solver.chain(m);
                    let mut jp = vec![[0.0; 3]; dofs.len()];
                    for (a, &da) in dofs.iter().enumerate() {
                        for &db in dofs {
                            let p = cov[(da, db)];
                            (0..3).for_each(|r| jp[a][r] += p * j[r * nv + db]);
                        }
                    }
                    Matrix3::from_fn(|r, c| dofs.iter().enumerate().map(|(a, &da)| j[r * nv + da] * jp[a][c]).sum())
                }
            })
            .collect();
        self.rig
            .cameras
            .iter()
            .map(|cam| {
                let n = markers.len();
                let mut p = CameraPrediction {
                    uv: Vec::with_capacity(n),
                    pd: Vec::with_capacity(n),
                    cov: Vec::with_capacity(n),
                };
                for (m, x) in markers.iter().enumerate() {
                    match cam.project_with_jacobian(x) {
                        Some((uv, j)) => {
                            p.uv.push(Some(uv));
                            let sd = (marker_cov[m].trace() / 3.0).sqrt();
                            p.pd.push(
                                self.vis.detect_prob
                                    * self.vis.visibility_uncertain(&shapes, x, s.marker_bodies[m], cam, sd),
                            );
                            p.cov
                                .push(Matrix2::identity() * sigma2 + j * marker_cov[m] * j.transpose());
                        }
                        None => {
                            p.uv.push(None);
                            p.pd.push(0.0);
                            p.cov.push(Matrix2::identity() * sigma2);
                        }
                    }
                }
                p
            })
            .collect()
    }

    /// log p(z | Ω, x) + log P(Ω | x) at `qpos`, up to the frame's shared constant.
    fn log_likelihood(
        &self,
        solver: &mut PoseSolver,
        qpos: &[f64],
        frame: &[Vec<Point2<f64>>],
        assoc: &[CameraAssociation],
    ) -> f64 {
        let preds = self.predict_cameras(solver, qpos, Spread::None);
        let mut ll = 0.0;
        for (c, (p, a)) in preds.iter().zip(assoc).enumerate() {
            let mut used = 0;
            for (m, d) in a.iter().enumerate() {
                let pd = p.pd[m].min(1.0 - 1e-12);
                match (d, p.uv[m]) {
                    (Some(q), Some(u)) => {
                        let lg = log_gaussian(&(frame[c][*q] - u), &p.cov[m]).map_or(-1e9, |v| v.0);
                        ll += pd.max(1e-300).ln() + lg;
                        used += 1;
                    }
                    (Some(_), None) => ll -= 1e9,
                    (None, _) => ll += (1.0 - pd).ln(),
                }
            }
            ll += (frame[c].len() - used) as f64 * (self.cfg.false_alarms.max(1e-12) / self.areas[c]).ln();
        }
        ll
    }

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

    /// What hypothesis `parent` proposes for the next frame, before any solving: its
    /// prediction and motion prior, and its J best associations. `None` before the subject
    /// was found.
    fn propose(
        &self,
        solver: &mut PoseSolver,
        parent: usize,
        node: &Node,
        frame: &[Vec<Point2<f64>>],
    ) -> (Option<Proposal>, StageTimes) {
        let mut times = StageTimes::default();
        let Some(last) = node.qpos.as_deref() else {
            return (None, times);
        };
        let s = &self.subject;
        let mut pred = vec![0.0; s.nq];
        self.predictor.predict(s, last, node.velocity.as_deref(), &mut pred);
        let p_pred = self.predicted_covariance(node);
        let spread = if self.cfg.prediction_covariance {
            Spread::State(&p_pred)
        } else {
            Spread::None
        };
        let t = Instant::now();
        let preds = self.predict_cameras(solver, &pred, spread);
        times.visibility += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let assocs = best_associations(&preds, frame, &self.areas, &self.assoc_cfg, self.cfg.hypotheses);
        times.association += t.elapsed().as_secs_f64();
        let prior = self.cfg.prior.then(|| self.motion_prior(&pred, &p_pred));
        let proposal = Proposal {
            parent,
            pred,
            p_pred,
            prior,
            assocs: assocs.into_iter().map(|a| a.cameras).collect(),
        };
        (Some(proposal), times)
    }

    /// The candidates of one proposal, one job each: association `j` solved from the
    /// prediction, or (`None`) the best parent's wide-gate re-association, so a limb that
    /// drifted out of its gates can find its detections again. Jobs run in parallel. With
    /// `again`, association `j` is solved from that pose with the visibility terms.
    fn solve_job(
        &self,
        solver: &mut PoseSolver,
        p: &Proposal,
        node: &Node,
        job: Option<usize>,
        frame: &[Vec<Point2<f64>>],
        again: Option<&[f64]>,
    ) -> (Candidate, StageTimes) {
        let mut times = StageTimes::default();
        let s = &self.subject;
        let last = node.qpos.as_deref().expect("proposals come from posed nodes");
        let pred = &p.pred;
        let prior = p.prior.as_ref();
        // The predicted covariance joins the posterior only when the prior was not in the solve.
        let pred_cov = if prior.is_none() { Some(&p.p_pred) } else { None };
        let Some(j) = job else {
            let t = Instant::now();
            let q_std = self.prediction_std();
            let weak = Prior::diagonal(pred.clone(), &q_std.iter().map(|v| v * 10.0).collect::<Vec<_>>());
            let pr = prior.unwrap_or(&weak);
            let (q, assoc, information) = self.refine(solver, frame, pred.clone(), pr, &REACH, Spread::Isotropic);
            let mut d = vec![0.0; s.nv];
            s.difference(&pr.mean, &q, &mut d);
            let prior_cost = if prior.is_some() { pr.cost(&d) } else { 0.0 };
            let lp = node.log_prob + self.log_likelihood(solver, &q, frame, &assoc) - prior_cost;
            let info = self.posterior(information, pred_cov);
            times.solving += t.elapsed().as_secs_f64();
            // The correction is not motion: the path keeps its velocity.
            let cand = Candidate {
                qpos: q,
                info,
                velocity: node.velocity.clone(),
                assoc,
                log_prob: lp,
                parent: Some(p.parent),
                predicted: Some(pred.clone()),
                rank: (p.parent, p.assocs.len()),
            };
            return (cand, times);
        };
        let a = &p.assocs[j];
        let obs = Self::observations(frame, a);
        let t = Instant::now();
        let sol = match again {
            None => solver.solve(s, &self.rig.cameras, &obs, prior, pred, &self.solver_cfg),
            Some(start) => solver.solve(s, &self.rig.cameras, &obs, prior, start, &self.visibility_cfg()),
        };
        times.solving += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let mut lp = node.log_prob + self.log_likelihood(solver, &sol.qpos, frame, a);
        times.visibility += t.elapsed().as_secs_f64();
        if let Some(pr) = prior {
            let mut d = vec![0.0; s.nv];
            s.difference(&pr.mean, &sol.qpos, &mut d);
            lp -= pr.cost(&d);
        }
        let info = self.posterior(sol.information, pred_cov);
        let mut v = vec![0.0; s.nv];
        s.difference(last, &sol.qpos, &mut v);
        self.hold_unseen_limbs(a, &mut v);
        let cand = Candidate {
            qpos: sol.qpos,
            info,
            velocity: Some(v),
            assoc: a.clone(),
            log_prob: lp,
            parent: Some(p.parent),
            predicted: Some(pred.clone()),
            rank: (p.parent, j),
        };
        (cand, times)
    }

    /// The solve jobs of a proposal (see [`Tracker::solve_job`]): each of its associations,
    /// and for the best hypothesis the wide-gate re-association (`None`), unless J = 1.
    fn jobs_of(&self, p: &Proposal) -> Vec<Option<usize>> {
        let wide = p.parent == 0 && self.cfg.hypotheses > 1;
        (0..p.assocs.len()).map(Some).chain(wide.then_some(None)).collect()
    }

    /// Every retained hypothesis extended by its J best associations (and the best one by a
    /// wide-gate re-association; J = 1 is the single-hypothesis tracker: one association per
    /// frame, nothing else), then the leaders' second solve ([`Tracker::solve_again`]) while the
    /// best candidate's suspect limbs are re-acquired ([`Tracker::reacquire`]); with the limb
    /// checks that were made.
    /// Proposals, then every candidate's solve, run in parallel; the candidates come back in a
    /// fixed order, whatever the thread count.
    fn extend_all(&mut self, prev: &[Node], frame: &[Vec<Point2<f64>>]) -> (Vec<Candidate>, Option<TopCheck>) {
        let proposals: Vec<(Option<Proposal>, StageTimes)> = prev
            .par_iter()
            .enumerate()
            .map_init(
                || self.pool.get(&self.subject),
                |solver, (i, n)| self.propose(solver, i, n, frame),
            )
            .collect();
        let mut jobs: Vec<(&Proposal, Option<usize>)> = Vec::new();
        let mut times = StageTimes::default();
        for (p, t) in &proposals {
            times.add(t);
            if let Some(p) = p {
                jobs.extend(self.jobs_of(p).into_iter().map(|j| (p, j)));
            }
        }
        let mut solved: Vec<(Candidate, StageTimes)> = jobs
            .par_iter()
            .map_init(
                || self.pool.get(&self.subject),
                |solver, &(p, job)| self.solve_job(solver, p, &prev[p.parent], job, frame, None),
            )
            .collect();
        // Limbs the best candidate leaves suspect for a second frame are re-acquired, alongside
        // the leaders' second solves (the best before its second solve stands for the best).
        let top = (self.poor < 3 && self.cfg.hypotheses > 1)
            .then(|| best_candidate(solved.iter().map(|(c, _)| c)).cloned())
            .flatten();
        let (_, reacquired) = rayon::join(
            || {
                if self.cfg.visibility_solve {
                    self.solve_again(&mut solved, &jobs, prev, frame);
                }
            },
            || {
                top.map(|top| {
                    let t = Instant::now();
                    let checks = self.check_limbs(&mut self.pool.get(&self.subject), frame, &top.qpos, &top.assoc);
                    // The parent's motion prior, as its proposal built it.
                    let motion = top
                        .parent
                        .and_then(|i| proposals[i].0.as_ref())
                        .map(|p| p.prior.clone().unwrap_or_else(|| self.motion_prior(&p.pred, &p.p_pred)));
                    let fresh = motion.map_or_else(Vec::new, |m| self.reacquire(frame, &top, &checks, prev, &m));
                    (fresh, (top.assoc, top.qpos, checks), t.elapsed().as_secs_f64())
                })
            },
        );
        let mut cands: Vec<Candidate> = solved
            .into_iter()
            .map(|(c, t)| {
                times.add(&t);
                c
            })
            .collect();
        let top_check = reacquired.map(|(fresh, check, secs)| {
            times.solving += secs;
            cands.extend(fresh);
            check
        });
        self.times.add(&times);
        (cands, top_check)
    }

    /// The I best association candidates solved again from their poses with the likelihood's
    /// visibility terms ([`SolverConfig::visibility`]); each keeps the better-scoring pose. Only the
    /// leaders, because they are the ones that can survive, less those that repeat a better
    /// leader's association at an agreeing pose, because `select` merges them into it (seeds
    /// 1–20 and 1–40 at 12.5 fps: no change in accuracy beyond noise); from their own poses, because
    /// from the prediction the extra terms can pull a whole body round (tried: at 12.5 fps a
    /// sequence turned to face backwards). Collected in candidate order, whatever the thread
    /// count.
    fn solve_again(
        &self,
        solved: &mut [(Candidate, StageTimes)],
        jobs: &[(&Proposal, Option<usize>)],
        prev: &[Node],
        frame: &[Vec<Point2<f64>>],
    ) {
        let mut order: Vec<usize> = (0..solved.len()).filter(|&i| jobs[i].1.is_some()).collect();
        order.sort_by(|&a, &b| solved[b].0.log_prob.total_cmp(&solved[a].0.log_prob).then(a.cmp(&b)));
        let s = &self.subject;
        let mut dq = vec![0.0; s.nv];
        let mut kept: Vec<usize> = Vec::with_capacity(self.cfg.states);
        for &i in order.iter().take(self.cfg.states) {
            let c = &solved[i].0;
            let merges = kept.iter().any(|&k| {
                let o = &solved[k].0;
                o.assoc == c.assoc && poses_agree(s, &o.qpos, &c.qpos, &mut dq)
            });
            if !merges {
                kept.push(i);
            }
        }
        let order = kept;
        let again: Vec<(usize, (Candidate, StageTimes))> = order
            .par_iter()
            .map_init(
                || self.pool.get(&self.subject),
                |solver, &i| {
                    let (p, job) = jobs[i];
                    let start = solved[i].0.qpos.clone();
                    (i, self.solve_job(solver, p, &prev[p.parent], job, frame, Some(&start)))
                },
            )
            .collect();
        for (i, (c, t)) in again {
            solved[i].1.add(&t);
            if c.log_prob > solved[i].0.log_prob {
                solved[i].0 = c;
            }
        }
    }

    /// The solver's configuration with the likelihood's visibility terms.
    fn visibility_cfg(&self) -> SolverConfig {
        SolverConfig {
            visibility: Some(self.vis),
            // The visibility cost is kinked where the nearest part changes, so runs of rejected
            // steps are common and seldom end in a gain; the result is kept only if it scores
            // better anyway.
            max_rejections: 2,
            ..self.solver_cfg
        }
    }

    /// Zeroes the velocity of every limb `assoc` gives no detection: with no evidence of its
    /// motion, extrapolating the last velocity would carry a hidden limb (a leg swinging
    /// behind the other) ever further from where it reappears; holding it still is the better
    /// guess.
    fn hold_unseen_limbs(&self, assoc: &[CameraAssociation], velocity: &mut [f64]) {
        for limb in &self.limbs {
            if !limb.markers.iter().any(|&m| assoc.iter().any(|a| a[m].is_some())) {
                limb.dofs.iter().for_each(|&d| velocity[d] = 0.0);
            }
        }
    }

    /// Posterior information from the solver's (plus the predicted covariance's information
    /// when the prior was not part of the solve), with a floor of 0.01 (10 m / 10 rad) so a
    /// dof no detection constrains stays finite. Only survivors invert it, when they propose.
    fn posterior(&self, information: Option<DMatrix<f64>>, pred: Option<&DMatrix<f64>>) -> DMatrix<f64> {
        let nv = self.subject.nv;
        let mut h = information.unwrap_or_else(|| DMatrix::zeros(nv, nv));
        if let Some(p) = pred.and_then(|p| p.clone().try_inverse()) {
            h += p;
        }
        for d in 0..nv {
            h[(d, d)] += 0.01;
        }
        h
    }

    /// Alternates association (with a shrinking isotropic spread, so the first rounds reach
    /// far) and pose solving under `prior`, from `seed`. Returns the pose, its association
    /// and the last information matrix.
    fn refine<'a>(
        &self,
        solver: &mut PoseSolver,
        frame: &[Vec<Point2<f64>>],
        seed: Vec<f64>,
        prior: &Prior,
        spreads: &[f64],
        spread_of: impl Fn(f64) -> Spread<'a>,
    ) -> (Vec<f64>, Vec<CameraAssociation>, Option<DMatrix<f64>>) {
        let s = &self.subject;
        let mut q = seed;
        let mut assoc = vec![vec![None; s.n_markers()]; frame.len()];
        let mut information = None;
        for &spread in spreads {
            let preds = self.predict_cameras(solver, &q, spread_of(spread));
            let Some(best) = best_associations(&preds, frame, &self.areas, &self.assoc_cfg, 1)
                .into_iter()
                .next()
            else {
                break;
            };
            assoc = best.cameras;
            let obs = Self::observations(frame, &assoc);
            if obs.len() < 4 {
                break;
            }
            let sol = solver.solve(s, &self.rig.cameras, &obs, Some(prior), &q, &self.solver_cfg);
            q = sol.qpos;
            information = sol.information;
        }
        // Too few detections to solve even once: the pose stays the seed, known as well as the
        // prior says (not as badly as the information floor alone would say).
        let information = information.or_else(|| Some(prior.information().clone()));
        (q, assoc, information)
    }

    /// A fresh path from `seed`: wide-gate refinement under a diagonal prior of `std` around
    /// the seed, scored on this frame alone (plus `base`), with no velocity yet.
    #[allow(clippy::too_many_arguments)]
    fn start_from(
        &self,
        solver: &mut PoseSolver,
        frame: &[Vec<Point2<f64>>],
        seed: Vec<f64>,
        std: &[f64],
        base: f64,
        parent: Option<usize>,
        rank: (usize, usize),
    ) -> Candidate {
        let prior = Prior::diagonal(seed.clone(), std);
        let (q, assoc, information) = self.refine(solver, frame, seed, &prior, &WIDE, Spread::Isotropic);
        let ll = self.log_likelihood(solver, &q, frame, &assoc);
        let info = self.posterior(information, None);
        Candidate {
            qpos: q,
            info,
            velocity: None,
            assoc,
            log_prob: base + ll,
            parent,
            predicted: None,
            rank,
        }
    }

    /// Start-up and recovery without truth: the subject is assumed near the standard A-pose,
    /// anywhere, facing any way. Its centre is triangulated from the per-camera medians of the
    /// detections; every heading in 30° steps is refined by alternating association and pose
    /// solving with a shrinking prediction spread, in parallel (collected in heading order, so
    /// the result does not depend on the thread count); the distinct best become hypotheses.
    /// After a loss the joints of the `recent` pose (the best path's last) seed a second set of
    /// headings: a subject back in view a second later is nearer that pose than the A-pose.
    fn initialise(
        &self,
        frame: &[Vec<Point2<f64>>],
        base: f64,
        parent: Option<usize>,
        recent: Option<&[f64]>,
    ) -> Vec<Candidate> {
        let s = &self.subject;
        let Some(centre) = crate::init::locate(s, &self.rig, frame) else {
            return Vec::new();
        };
        let mut std = vec![0.3; s.nv];
        std[..6].iter_mut().for_each(|v| *v = f64::INFINITY);
        let kinds = if recent.is_some() { 2 } else { 1 };
        let mut fresh: Vec<Candidate> = (0..12 * kinds)
            .into_par_iter()
            .map_init(
                || self.pool.get(s),
                |solver, i| {
                    let heading = (i % 12) as f64 * std::f64::consts::TAU / 12.0;
                    let mut seed = s.a_pose(centre.x, centre.y, heading);
                    if let (Some(r), true) = (recent, i >= 12) {
                        seed[7..].copy_from_slice(&r[7..]);
                    }
                    self.start_from(solver, frame, seed, &std, base, parent, (usize::MAX, i))
                },
            )
            .collect();
        // The best start's twin facing the other way: its detections relabelled by `twin` and
        // solved from the A-pose turned round. A pose far from the A-pose often converges only
        // to the reading facing backwards (a symmetric marker set fits it nearly as well); the
        // twin gives the right one its chance, and the motion then tells them apart.
        if let Some(best) = best_candidate(fresh.iter()) {
            let obs: Vec<Observation> = Self::observations(frame, &best.assoc)
                .into_iter()
                .map(|o| Observation {
                    marker: self.twin[o.marker],
                    ..o
                })
                .collect();
            let seed = s.a_pose(centre.x, centre.y, heading(&best.qpos) + std::f64::consts::PI);
            let mut solver = self.pool.get(s);
            let prior = Prior::diagonal(seed.clone(), &std);
            let turned = solver
                .solve(s, &self.rig.cameras, &obs, Some(&prior), &seed, &self.solver_cfg)
                .qpos;
            fresh.push(self.start_from(&mut solver, frame, turned, &std, base, parent, (usize::MAX, 12 * kinds)));
        }
        fresh
    }

    /// Recovery of lost limbs: when the best path leaves more detections unexplained than
    /// false alarms account for, the best candidate is re-seeded twice — as it is, and with
    /// its joints back in the A-pose — and refined with wide association gates, so limbs that
    /// drifted out of their gates can find their detections again.
    fn refresh(&self, frame: &[Vec<Point2<f64>>], best: &Candidate, base: f64) -> Vec<Candidate> {
        let s = &self.subject;
        let mut std = vec![0.5; s.nv];
        std[..3].iter_mut().for_each(|v| *v = 0.1);
        std[3..6].iter_mut().for_each(|v| *v = 0.2);
        let (x, y) = (best.qpos[0], best.qpos[1]);
        let mut a_pose = s.a_pose(x, y, heading(&best.qpos));
        a_pose[..7].copy_from_slice(&best.qpos[..7]);
        [best.qpos.clone(), a_pose]
            .into_par_iter()
            .enumerate()
            .map_init(
                || self.pool.get(s),
                |solver, (i, seed)| self.start_from(solver, frame, seed, &std, base, best.parent, (usize::MAX - 1, i)),
            )
            .collect()
    }

    /// Processes the next frame (one list of detections per camera, in the rig's order).
    /// Returns the fixed-lag output for frame k − L once k ≥ L.
    pub fn push(&mut self, frame: &[Vec<Point2<f64>>]) -> Option<FrameResult> {
        let frame = self.sanitise(frame);
        let k = self.history.len();
        let prev: Vec<Node> = self.history.last().cloned().unwrap_or_default();
        let tracking = prev.iter().any(|n| n.qpos.is_some());
        let (mut cands, top_check) = if tracking {
            self.extend_all(&prev, &frame)
        } else {
            (Vec::new(), None)
        };
        let best_prev = prev
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.log_prob.total_cmp(&b.1.log_prob))
            .map(|(i, n)| (i, n.log_prob));
        if tracking && self.partial >= 3 && self.poor < 3 {
            if let Some(top) = best_candidate(cands.iter()) {
                let base = top.parent.map_or(0.0, |p| prev[p].log_prob) - 10.0;
                let fresh = self.refresh(&frame, top, base);
                cands.extend(fresh);
            }
            self.partial = 0;
            self.refreshes += 1;
        }
        // Three limb refreshes in a row did not help: look for the whole subject again.
        let lost = self.poor >= 3 || self.refreshes >= 3;
        if !tracking || lost {
            let (parent, base) = best_prev.map_or((None, 0.0), |(i, lp)| (Some(i), lp));
            // A fresh start competes on this frame's evidence, with a small birth cost.
            let base = if tracking { base - 20.0 } else { base };
            let recent = best_prev.and_then(|(i, _)| prev[i].qpos.as_deref());
            cands.extend(self.initialise(&frame, base, parent, recent));
            self.poor = 0;
            self.refreshes = 0;
        }
        let nodes = self.select(cands);
        let nodes = if nodes.is_empty() {
            // Nothing to track yet: every detection is a false alarm.
            let parent = best_prev.map(|(i, _)| i);
            vec![Node {
                parent,
                qpos: None,
                info: None,
                assoc: vec![vec![None; self.subject.n_markers()]; frame.len()],
                log_prob: 0.0,
                velocity: None,
                predicted: None,
                merged: Vec::new(),
            }]
        } else {
            nodes
        };
        self.update_quality(&nodes[0], &frame);
        self.update_suspects(&nodes[0], &frame, top_check);
        // Only the latest frame's information is needed again.
        if let Some(last) = self.history.last_mut() {
            last.iter_mut().for_each(|n| n.info = None);
        }
        self.history.push(nodes);
        self.frames.push(frame);
        let lag = self.cfg.lag;
        (k >= lag).then(|| self.path_result(k - lag))
    }

    /// Sorts candidates by score (total order, index tie-break), merges equal associations and
    /// keeps the I best.
    fn select(&self, mut cands: Vec<Candidate>) -> Vec<Node> {
        cands.retain(|c| c.log_prob.is_finite());
        cands.sort_by(|a, b| b.log_prob.total_cmp(&a.log_prob).then(a.rank.cmp(&b.rank)));
        // Association → indices in `out` of the nodes with it.
        let mut seen: HashMap<Vec<CameraAssociation>, Vec<usize>> = HashMap::new();
        let mut out: Vec<Node> = Vec::new();
        let mut other_mode: Option<Candidate> = None;
        let keep = self.cfg.states.max(1);
        let s = &self.subject;
        let mut dq = vec![0.0; s.nv];
        for c in cands {
            // Equal associations are one hypothesis only if their poses agree too: with a limb
            // that no camera sees, two pasts can explain a frame alike and still hold the limb
            // in different places, and merging them would throw the right place away.
            let same = seen.get(&c.assoc).and_then(|nodes| {
                nodes.iter().copied().find(|&i| {
                    let q = out[i].qpos.as_deref().expect("kept nodes have a pose");
                    poses_agree(s, q, &c.qpos, &mut dq)
                })
            });
            if let Some(i) = same {
                out[i].merged.push((c.parent, c.log_prob));
            } else if out.len() < keep {
                seen.entry(c.assoc.clone()).or_default().push(out.len());
                out.push(Self::node(c));
            } else if other_mode.is_none() && keep > 1 {
                // The best candidate facing the other way, should the kept ones all face alike.
                let top = out[0].qpos.as_deref().expect("kept nodes have a pose");
                if opposed(&c.qpos, top) && c.log_prob >= out[0].log_prob - MODE_MARGIN {
                    other_mode = Some(c);
                }
            }
        }
        // A subject read facing backwards explains a symmetric marker set almost as well as the
        // right reading, until the motion tells them apart: one slot stays with the best
        // hypothesis of the other facing, so that reading is not crowded out by the leader's
        // own variants before the motion decides.
        if let Some(c) = other_mode {
            fn pose(n: &Node) -> &[f64] {
                n.qpos.as_deref().expect("kept nodes have a pose")
            }
            if !out.iter().any(|n| opposed(pose(n), pose(&out[0]))) {
                out.pop();
                out.push(Self::node(c));
            }
        }
        // Keep scores small: the offset is shared by all paths.
        if let Some(top) = out.first().map(|n| n.log_prob) {
            for n in &mut out {
                n.log_prob -= top;
                n.merged.iter_mut().for_each(|m| m.1 -= top);
            }
        }
        out
    }

    fn node(c: Candidate) -> Node {
        Node {
            parent: c.parent,
            qpos: Some(c.qpos),
            info: Some(c.info),
            assoc: c.assoc,
            log_prob: c.log_prob,
            velocity: c.velocity,
            predicted: c.predicted,
            merged: Vec::new(),
        }
    }

    /// Tracks whether the best path still explains the detections; after a few frames that
    /// it does not (the subject was lost), the next frame re-initialises.
    fn update_quality(&mut self, best: &Node, frame: &[Vec<Point2<f64>>]) {
        if best.qpos.is_none() {
            return;
        }
        let total: usize = frame.iter().map(Vec::len).sum();
        let assigned: usize = best.assoc.iter().flatten().filter(|d| d.is_some()).count();
        let expected_fa = self.cfg.false_alarms * frame.len() as f64;
        let poor = total as f64 > 2.0 * expected_fa + 3.0 && (assigned as f64) < 0.3 * total as f64;
        self.poor = if poor { self.poor + 1 } else { 0 };
        // Two more unexplained detections than false alarms usually make, three frames running.
        let partial = (total - assigned) as f64 >= expected_fa + 2.0;
        self.partial = if partial { self.partial + 1 } else { 0 };
        if !partial {
            self.refreshes = 0;
        }
    }

    /// Counts, per limb, the consecutive frames the best path left it suspect.
    fn update_suspects(&mut self, best: &Node, frame: &[Vec<Point2<f64>>], top: Option<TopCheck>) {
        let Some(q) = best.qpos.as_deref() else {
            self.suspect.clear();
            return;
        };
        let checks = match top {
            Some((a, tq, c)) if a == best.assoc && tq == q => c,
            _ => self.check_limbs(&mut self.pool.get(&self.subject), frame, q, &best.assoc),
        };
        self.suspect.resize(self.limbs.len(), 0);
        for (n, c) in self.suspect.iter_mut().zip(&checks) {
            *n = if c.suspect { *n + 1 } else { 0 };
        }
    }

    /// Leaves out non-finite and off-image detections (with a warning; they are labelled false
    /// alarms) and pads or trims the camera list to the rig. Records the index map.
    fn sanitise(&mut self, frame: &[Vec<Point2<f64>>]) -> Vec<Vec<Point2<f64>>> {
        let k = self.history.len();
        let n = self.rig.cameras.len();
        if frame.len() != n {
            self.warnings.push(format!(
                "frame {k}: {} camera lists for a rig of {n}; missing cameras treated as empty",
                frame.len()
            ));
        }
        let mut used = Vec::with_capacity(n);
        let mut counts = Vec::with_capacity(n);
        let mut out = Vec::with_capacity(n);
        for (c, cam) in self.rig.cameras.iter().enumerate() {
            let dets = frame.get(c).map(Vec::as_slice).unwrap_or(&[]);
            let idx: Vec<usize> = (0..dets.len())
                .filter(|&i| dets[i].x.is_finite() && dets[i].y.is_finite() && cam.in_image(&dets[i]))
                .collect();
            if idx.len() != dets.len() {
                self.warnings.push(format!(
                    "frame {k}, camera {c}: ignored {} non-finite or off-image detections",
                    dets.len() - idx.len()
                ));
            }
            out.push(idx.iter().map(|&i| dets[i]).collect());
            counts.push(dets.len());
            used.push(idx);
        }
        self.used.push(used);
        self.counts.push(counts);
        out
    }

    /// Labels of an association of frame `k`, as input detection → marker per camera.
    fn labels_of(&self, assoc: &[CameraAssociation], k: usize) -> Vec<Vec<Option<usize>>> {
        assoc
            .iter()
            .enumerate()
            .map(|(c, a)| {
                let mut l = vec![None; self.counts[k][c]];
                for (m, d) in a.iter().enumerate() {
                    if let Some(q) = d {
                        l[self.used[k][c][*q]] = Some(m);
                    }
                }
                l
            })
            .collect()
    }

    /// Frame `k` of the path `idx` (node indices, by frame), relabelled between its
    /// neighbours on the path where that explains it better. Relabelling revises a frame in
    /// the light of the next, so the single-hypothesis tracker (I = 1), which by definition
    /// commits each frame once, does not.
    fn smoothed(&self, solver: &mut PoseSolver, k: usize, idx: &dyn Fn(usize) -> usize) -> FrameResult {
        let node = &self.history[k][idx(k)];
        let pose = |f: usize| self.history[f][idx(f)].qpos.as_deref();
        if self.cfg.states > 1 && k > 0 && k + 1 < self.history.len() {
            if let (Some(b), Some(a)) = (pose(k - 1), pose(k + 1)) {
                if let Some((q, assoc)) = self.relabel(solver, k, node, b, a) {
                    return FrameResult {
                        qpos: Some(q),
                        labels: self.labels_of(&assoc, k),
                    };
                }
            }
        }
        FrameResult {
            qpos: node.qpos.clone(),
            labels: self.labels_of(&node.assoc, k),
        }
    }

    /// Result of frame `f` along the path of the current best hypothesis.
    fn path_result(&self, f: usize) -> FrameResult {
        let last = self.history.len() - 1;
        // Node indices of frames f − 1 ..= f + 1 on the path.
        let mut near = [0usize; 3];
        let mut idx = 0;
        for k in (f.saturating_sub(1)..=last).rev() {
            idx = idx.min(self.history[k].len() - 1);
            if k + 1 >= f && k <= f + 1 {
                near[k + 1 - f] = idx;
            }
            idx = self.history[k][idx].parent.unwrap_or(0);
        }
        let mut solver = self.pool.get(&self.subject);
        self.smoothed(&mut solver, f, &|k| near[k + 1 - f])
    }

    /// The hypotheses retained at frame `k` (best first), with their parents and the
    /// candidates merged into them: the trellis of paths.
    pub fn hypotheses(&self, k: usize) -> Vec<Hypothesis> {
        self.history.get(k).map_or_else(Vec::new, |nodes| {
            nodes
                .iter()
                .map(|n| Hypothesis {
                    parent: n.parent,
                    qpos: n.qpos.clone(),
                    predicted: n.predicted.clone(),
                    labels: self.labels_of(&n.assoc, k),
                    log_prob: n.log_prob,
                    merged: n.merged.clone(),
                })
                .collect()
        })
    }

    /// The best path over the whole sequence (revising earlier frames).
    pub fn best_path(&self) -> Vec<FrameResult> {
        let idx = self.path_indices();
        (0..self.history.len())
            .into_par_iter()
            .map_init(
                || self.pool.get(&self.subject),
                |solver, k| self.smoothed(solver, k, &|f| idx[f]),
            )
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::twins;
    use trellis_model::subject::Subject;

    /// Turned round, the left toe stands where the right ankle was (and so on): the relabelling
    /// that the start-up's twin uses, derived from the A-pose alone.
    #[test]
    fn turning_round_maps_left_to_right_and_toes_to_ankles() {
        let s = Subject::humanoid("paper15").unwrap();
        let t = twins(&s);
        let name = |m: usize| s.marker_names[m].as_str();
        let id = |n: &str| s.marker_names.iter().position(|m| m == n).unwrap();
        for (a, b) in [
            ("HEAD", "HEAD"),
            ("LSHO", "RSHO"),
            ("LELB", "RELB"),
            ("LWRA", "RWRA"),
            ("LHIP", "RHIP"),
            ("LKNE", "RKNE"),
            ("LTOE", "RANK"),
            ("LANK", "RTOE"),
        ] {
            assert_eq!(name(t[id(a)]), b, "{a}");
            assert_eq!(name(t[id(b)]), a, "{b}");
        }
    }
}
