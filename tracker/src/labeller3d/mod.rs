//! A 3D-first labeller, the peer of the MHT in the bench: what a commercial optical
//! motion-capture pipeline (Vicon, Qualisys, OptiTrack) or a research labeller working on 3D
//! points does. Per frame:
//!
//! 1. reconstruction ([`crate::reconstruct`]): the detections' rays matched across every pair
//!    of cameras and triangulated, each detection joining at most one point; where the
//!    skeleton expects markers, points near them win ties over ghosts;
//! 2. prediction: the skeleton (the same subject model and MuJoCo kinematics as the MHT) one
//!    frame on at constant velocity in joint space, and each marker's 3D covariance from the
//!    state's (posterior plus process noise, through the marker Jacobians);
//! 3. labelling ([`label`]): gated Hungarian assignment of points to markers (a missed column
//!    per marker; points no marker takes are ghosts and stay unlabelled);
//! 4. refit: the pose solved on the 2D rays of the labelled points under a Gaussian prior
//!    around the prediction, then labelled again at the solved pose and solved again if the
//!    labels changed;
//! 5. every 2D detection takes the label of the point it joined (none if it joined none, as
//!    every detection of a marker that only one camera sees).
//!
//! Start-up, and re-labelling after loss, fit the skeleton to the point cloud alone
//! (`boot.rs`). The performer's shape is calibrated on the labeller's own frames
//! (`calibrate.rs`): the scale at the first start-up, the whole shape while tracking. The subject counts as lost when, for `loss_after_s`, fewer than `min_points`
//! points or less than `loss_fraction` of the cloud are labelled.
//!
//! It reads only observations, never truth. Everything is sequential except the start-up's
//! seeds, which run in parallel and are collected in seed order, so results do not depend on
//! the thread count.
use crate::config::ShapeConfig;
use crate::limbs::{limbs, Limb};
use crate::mht::shape::ShapeFit;
use crate::predict::{ConstantVelocity, MotionConfig, Predictor, ProcessNoise};
use crate::reconstruct::{reconstruct_with, Expected, Point3d, ReconstructConfig};
use crate::solver::{Observation, PoseSolver, SolverConfig, SolverPool};
use label::{Labelling, Predicted};
use nalgebra::{DMatrix, Matrix3, Point2};
use std::time::Instant;
use trellis_model::rig::Rig;
use trellis_model::subject::Subject;
use trellis_model::FrameResult;

mod boot;
mod calibrate;
pub mod label;
#[cfg(test)]
mod tests;

/// How near (m) an unlabelled point must be to a limb's missed marker to try re-acquiring
/// the limb: about a forearm's length.
const REACH_M: f64 = 0.5;
/// Std (rad) added to a released limb's joints in the motion prior of its re-acquisition.
const RELEASE_RAD: f64 = 0.5;
/// Spreads (m) of a released limb's markers in the rounds of its re-acquisition.
const REACQUIRE: [f64; 4] = [0.2, 0.1, 0.05, 0.02];

/// Everything that shapes the 3D-first labeller.
#[derive(Clone, Debug)]
pub struct Labeller3dConfig {
    /// Detection noise σ (px): the reconstruction's gates, the points' covariances and the
    /// pose solver's whitening.
    pub sigma_px: f64,
    /// The reconstruction (its `sigma_px` is replaced by the one above).
    pub reconstruct: ReconstructConfig,
    /// χ² gate (3 dof) of a point on a marker's predicted position (16: 99.9%).
    pub gate_chi2: f64,
    /// Std (m) of a marker's placement on the nominal subject: the floor of every gate.
    pub model_std_m: f64,
    /// The MHT's motion model: the constant-velocity prediction's process noise (unmodelled
    /// accelerations in m/s² and rad/s², floors in m and rad), and whether the refit holds the
    /// joints near the prediction (`prior`) and the gates widen by the prediction's uncertainty
    /// (`prediction_covariance`; off, a gate is the placement error and the point's alone).
    pub motion: MotionConfig,
    /// Share of the last frame-to-frame motion carried into the prediction (1: constant
    /// velocity). A pose fitted to few points moves noisily from frame to frame, and carrying
    /// all of that motion on lets a wrong turn grow: with two cameras (paper scene, seeds 1–3)
    /// full constant velocity labelled 43% right, half of it 68%; with four or eight cameras
    /// the two are alike.
    pub velocity_damping: f64,
    /// Levenberg–Marquardt iterations per pose solve, at most.
    pub solver_iterations: usize,
    /// Fewest labelled points to solve a pose from.
    pub min_points: usize,
    /// A frame is poor when less than this fraction of its points is labelled.
    pub loss_fraction: f64,
    /// The subject is lost after this long (s) of poor frames, and found again from the cloud.
    pub loss_after_s: f64,
    /// The performer's calibration (as the MHT's; its `fit.sigma_px` is replaced by the one
    /// above). Off, the nominal subject is taken as exact.
    pub shape: ShapeConfig,
}

impl Default for Labeller3dConfig {
    fn default() -> Self {
        Labeller3dConfig {
            sigma_px: 1.0,
            reconstruct: ReconstructConfig::default(),
            gate_chi2: 16.0,
            model_std_m: 0.01,
            motion: MotionConfig::default(),
            velocity_damping: 0.5,
            solver_iterations: 30,
            min_points: 4,
            loss_fraction: 0.5,
            loss_after_s: 0.2,
            shape: ShapeConfig::default(),
        }
    }
}

/// Time spent per stage (s).
#[derive(Clone, Copy, Debug, Default)]
pub struct StageTimes3d {
    /// Reconstruction of the frame's 3D points.
    pub reconstruction: f64,
    /// Predicted markers and the gated Hungarian labelling.
    pub labelling: f64,
    /// Pose solves of the refit.
    pub solving: f64,
    /// Start-up and re-labelling after loss.
    pub boot: f64,
    /// Re-acquisition of lost limbs.
    pub reacquisition: f64,
}

/// The tracked state after a frame.
#[derive(Clone, Debug)]
struct State {
    qpos: Vec<f64>,
    /// Tangent velocity per frame (`None` on the first frame after a start).
    velocity: Option<Vec<f64>>,
    /// Posterior information of the state (tangent space).
    info: DMatrix<f64>,
}

/// A pose and the labelling it was solved from.
#[derive(Clone, Debug)]
struct Fit {
    qpos: Vec<f64>,
    info: DMatrix<f64>,
    labelling: Labelling,
}

/// The 3D-first labeller: fed one frame at a time, it returns each frame's pose and labels
/// as the frame arrives.
pub struct Labeller3d {
    subject: Subject,
    rig: Rig,
    cfg: Labeller3dConfig,
    dt: f64,
    predictor: ConstantVelocity,
    /// The constant-velocity model's process noise Q at this frame rate.
    noise: ProcessNoise,
    solver_cfg: SolverConfig,
    pool: SolverPool,
    limbs: Vec<Limb>,
    /// Per marker, the marker at its place when the subject is turned round (start-up).
    twin: Vec<usize>,
    state: Option<State>,
    /// The last pose solved, kept after a loss to seed the search for the subject.
    recent: Option<Vec<f64>>,
    /// Time (s) the frames have been poor in a row.
    poor_s: f64,
    frames: usize,
    /// The last frame's points (indices into its sanitised detections), for inspection.
    points: Vec<Point3d>,
    warnings: Vec<String>,
    times: StageTimes3d,
    /// The performer's shape fitted so far, and the nominal subject it is relative to.
    shape: ShapeFit,
    /// What the body model leaves of the markers' places (m), for the report.
    spread_m: f64,
}

impl Labeller3d {
    /// A labeller for `subject` seen by `rig` at `fps` frames per second (25 if `fps` is not
    /// a positive number).
    pub fn new(subject: Subject, rig: Rig, mut cfg: Labeller3dConfig, fps: f64) -> Labeller3d {
        cfg.reconstruct.sigma_px = cfg.sigma_px;
        cfg.velocity_damping = cfg.velocity_damping.clamp(0.0, 1.0);
        let dt = if fps.is_finite() && fps > 0.0 { 1.0 / fps } else { 0.04 };
        let solver_cfg = SolverConfig {
            sigma_px: cfg.sigma_px,
            max_iterations: cfg.solver_iterations,
            ..SolverConfig::default()
        };
        let twin = boot::twins(&subject);
        let mut shape_cfg = cfg.shape;
        shape_cfg.fit.sigma_px = cfg.sigma_px;
        let shape = ShapeFit::new(shape_cfg, subject.clone(), 1.0 / dt);
        let noise = ProcessNoise::new(&cfg.motion, dt, subject.nv);
        let predictor = ConstantVelocity {
            damping: cfg.velocity_damping,
            ..ConstantVelocity::for_interval(dt)
        };
        Labeller3d {
            limbs: limbs(&subject),
            twin,
            subject,
            rig,
            cfg,
            dt,
            predictor,
            noise,
            solver_cfg,
            pool: SolverPool::default(),
            state: None,
            recent: None,
            poor_s: 0.0,
            frames: 0,
            points: Vec::new(),
            warnings: Vec::new(),
            times: StageTimes3d::default(),
            shape,
            spread_m: shape_cfg.uncalibrated_sd_m,
        }
    }

    /// The subject it labels against.
    pub fn subject(&self) -> &Subject {
        &self.subject
    }

    /// Gives back the subject (for writing results).
    pub fn into_subject(self) -> Subject {
        self.subject
    }

    /// Warnings about the input so far (skipped detections, missing cameras).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The last frame's 3D points; their rays index the frame's finite, in-image detections.
    pub fn points(&self) -> &[Point3d] {
        &self.points
    }

    /// Time spent so far per stage (seconds).
    pub fn stage_times(&self) -> StageTimes3d {
        self.times
    }

    /// An information matrix with a floor of 0.01 (10 m, 10 rad), so a dof nothing
    /// constrains stays finite.
    fn floored(info: &DMatrix<f64>) -> DMatrix<f64> {
        let mut h = info.clone();
        for d in 0..h.nrows() {
            h[(d, d)] += 0.01;
        }
        h
    }

    /// Posterior covariance from an information matrix (floored).
    fn covariance(info: &DMatrix<f64>) -> DMatrix<f64> {
        Self::floored(info).cholesky().map_or_else(
            || DMatrix::identity(info.nrows(), info.nrows()) * 100.0,
            |l| l.inverse(),
        )
    }

    /// The state covariance the gates at the prediction widen by: `p`, or nothing without
    /// [`MotionConfig::prediction_covariance`].
    fn gate_covariance(&self, p: &DMatrix<f64>) -> DMatrix<f64> {
        if self.cfg.motion.prediction_covariance {
            p.clone()
        } else {
            DMatrix::zeros(p.nrows(), p.ncols())
        }
    }

    /// The markers at `qpos` with their covariances J P Jᵀ under the state covariance `p`.
    fn predicted(&self, solver: &mut PoseSolver, qpos: &[f64], p: &DMatrix<f64>) -> Predicted {
        let s = &self.subject;
        let nv = s.nv;
        s.set_pose(&mut solver.data, qpos);
        s.marker_jacobians(&mut solver.data, &mut solver.jac);
        let positions = s.markers(&solver.data);
        let cov = (0..positions.len())
            .map(|m| {
                let j = &solver.jac[m * 3 * nv..(m + 1) * 3 * nv];
                let dofs = solver.chain(m);
                // J P Jᵀ over the dofs that move the marker (the other columns of J are 0).
                let mut jp = vec![[0.0; 3]; dofs.len()];
                for (a, &da) in dofs.iter().enumerate() {
                    for &db in dofs {
                        let v = p[(da, db)];
                        (0..3).for_each(|r| jp[a][r] += v * j[r * nv + db]);
                    }
                }
                Matrix3::from_fn(|r, c| dofs.iter().enumerate().map(|(a, &da)| j[r * nv + da] * jp[a][c]).sum())
            })
            .collect();
        Predicted { positions, cov }
    }

    /// The 2D observations of a labelling: every ray of every labelled point.
    fn observations(points: &[Point3d], frame: &[Vec<Point2<f64>>], labelling: &Labelling) -> Vec<Observation> {
        let mut obs = Vec::new();
        for (m, p) in labelling.point_of.iter().enumerate() {
            if let Some(j) = p {
                for &(c, d) in &points[*j].rays {
                    obs.push(Observation {
                        marker: m,
                        camera: c,
                        z: frame[c][d],
                    });
                }
            }
        }
        obs
    }

    /// Labels at the prediction, solve, label again at the solved pose (under the posterior
    /// covariance) and solve again if the labels changed.
    fn track(&mut self, frame: &[Vec<Point2<f64>>], points: &[Point3d], pred: &[f64], pred_cov: &DMatrix<f64>) -> Fit {
        let mut solver = self.pool.get(&self.subject);
        let (gate, model) = (self.cfg.gate_chi2, self.cfg.model_std_m);
        let t = Instant::now();
        let expected = self.predicted(&mut solver, pred, &self.gate_covariance(pred_cov));
        let mut labelling = label::label(&expected, points, model, gate);
        self.times.labelling += t.elapsed().as_secs_f64();
        let motion = self.noise.motion_prior(pred, pred_cov);
        let prior = self.cfg.motion.prior.then_some(&motion);
        let mut qpos = pred.to_vec();
        let mut info = motion.information().clone();
        for round in 0..2 {
            let obs = Self::observations(points, frame, &labelling);
            if labelling.labelled() < self.cfg.min_points {
                break;
            }
            let t = Instant::now();
            let sol = solver.solve(&self.subject, &self.rig.cameras, &obs, prior, &qpos, &self.solver_cfg);
            self.times.solving += t.elapsed().as_secs_f64();
            qpos = sol.qpos;
            info = sol.information.unwrap_or(info);
            if round == 1 {
                break;
            }
            let t = Instant::now();
            let post = Self::covariance(&info);
            let at = self.predicted(&mut solver, &qpos, &post);
            let again = label::label(&at, points, model, gate);
            self.times.labelling += t.elapsed().as_secs_f64();
            if again.point_of == labelling.point_of {
                break;
            }
            labelling = again;
        }
        Fit { qpos, info, labelling }
    }

    /// Re-acquisition of lost limbs, the skeleton fit's re-labelling: every limb with a missed
    /// marker and an unlabelled point within [`REACH_M`] of one is released (its joints' prior
    /// spread widened by [`RELEASE_RAD`]) and its markers re-labelled with a shrinking spread,
    /// alternated with pose solves, the other markers keeping their posterior spread. The
    /// result replaces `fit` if its tight labelling (the placement error alone) costs less.
    fn reacquire(
        &mut self,
        frame: &[Vec<Point2<f64>>],
        points: &[Point3d],
        pred: &[f64],
        pred_cov: &DMatrix<f64>,
        fit: Fit,
    ) -> Fit {
        let (gate, model) = (self.cfg.gate_chi2, self.cfg.model_std_m);
        let mut solver = self.pool.get(&self.subject);
        let s = &self.subject;
        s.set_pose(&mut solver.data, &fit.qpos);
        let markers = s.markers(&solver.data);
        let mut taken = vec![false; points.len()];
        fit.labelling.point_of.iter().flatten().for_each(|&j| taken[j] = true);
        let loose: Vec<usize> = (0..self.limbs.len())
            .filter(|&l| {
                self.limbs[l].markers.iter().any(|&m| {
                    fit.labelling.point_of[m].is_none()
                        && points
                            .iter()
                            .zip(&taken)
                            .any(|(p, &t)| !t && (p.position - markers[m]).norm() <= REACH_M)
                })
            })
            .collect();
        if loose.is_empty() {
            return fit;
        }
        let t = Instant::now();
        let tight = |solver: &mut PoseSolver, q: &[f64]| {
            s.set_pose(&mut solver.data, q);
            label::label(&Predicted::isotropic(s.markers(&solver.data), 0.0), points, model, gate)
        };
        let before = tight(&mut solver, &fit.qpos);
        let mut cov = pred_cov.clone();
        let mut limb_marker = vec![false; s.n_markers()];
        for &l in &loose {
            self.limbs[l]
                .dofs
                .iter()
                .for_each(|&d| cov[(d, d)] += RELEASE_RAD * RELEASE_RAD);
            self.limbs[l].markers.iter().for_each(|&m| limb_marker[m] = true);
        }
        let prior = self.noise.motion_prior(pred, &cov);
        let mut q = fit.qpos.clone();
        let mut info = fit.info.clone();
        let mut post = Self::covariance(&info);
        for r in REACQUIRE {
            let mut at = self.predicted(&mut solver, &q, &post);
            for (m, c) in at.cov.iter_mut().enumerate() {
                if limb_marker[m] {
                    *c += Matrix3::identity() * (r * r);
                }
            }
            let lab = label::label(&at, points, model, gate);
            if lab.labelled() < self.cfg.min_points {
                break;
            }
            let obs = Self::observations(points, frame, &lab);
            let sol = solver.solve(s, &self.rig.cameras, &obs, Some(&prior), &q, &self.solver_cfg);
            q = sol.qpos;
            info = sol.information.unwrap_or(info);
            post = Self::covariance(&info);
        }
        let after = tight(&mut solver, &q);
        self.times.reacquisition += t.elapsed().as_secs_f64();
        if after.cost < before.cost && after.labelled() > before.labelled() {
            Fit {
                qpos: q,
                info,
                labelling: after,
            }
        } else {
            fit
        }
    }

    /// Zeroes the velocity of every limb with no labelled marker: with no evidence of its
    /// motion, extrapolating would carry a hidden limb ever further from where it reappears.
    fn hold_unseen_limbs(&self, labelling: &Labelling, velocity: &mut [f64]) {
        for limb in &self.limbs {
            if !limb.markers.iter().any(|&m| labelling.point_of[m].is_some()) {
                limb.dofs.iter().for_each(|&d| velocity[d] = 0.0);
            }
        }
    }

    /// Whether a labelling explains the frame: enough points, and enough of the cloud.
    fn explains(&self, labelling: &Labelling, points: usize) -> bool {
        let n = labelling.labelled();
        n >= self.cfg.min_points && n as f64 >= self.cfg.loss_fraction * points as f64
    }

    /// Processes the next frame (one list of detections per camera, in the rig's order).
    pub fn push(&mut self, frame: &[Vec<Point2<f64>>]) -> FrameResult {
        let (dets, used, counts) = self.sanitise(frame);
        let k = self.frames;
        self.frames += 1;
        let mut solver = self.pool.get(&self.subject);
        // The prediction and its covariance, while tracking.
        let prediction = self.state.as_ref().map(|st| {
            let mut pred = vec![0.0; self.subject.nq];
            self.predictor
                .predict(&self.subject, &st.qpos, st.velocity.as_deref(), &mut pred);
            (pred, self.noise.predicted_covariance(Some(&Self::floored(&st.info))))
        });
        let t = Instant::now();
        let expected: Vec<Expected> = match &prediction {
            Some((pred, p)) => {
                let e = self.predicted(&mut solver, pred, &self.gate_covariance(p));
                let s2 = self.cfg.model_std_m.powi(2);
                e.positions
                    .iter()
                    .zip(&e.cov)
                    .map(|(x, c)| Expected {
                        position: *x,
                        radius_m: (self.cfg.gate_chi2 * (c.symmetric_eigenvalues().max() + s2)).sqrt(),
                    })
                    .collect()
            }
            None => Vec::new(),
        };
        drop(solver);
        let points = reconstruct_with(&self.rig, &dets, &self.cfg.reconstruct, &expected);
        self.times.reconstruction += t.elapsed().as_secs_f64();
        let mut fit = None;
        if let Some((pred, p)) = &prediction {
            let f = self.track(&dets, &points, pred, p);
            let f = self.reacquire(&dets, &points, pred, p, f);
            let good = self.explains(&f.labelling, points.len());
            self.poor_s = if good { 0.0 } else { self.poor_s + self.dt };
            if self.poor_s + 1e-9 < self.cfg.loss_after_s {
                let mut v = vec![0.0; self.subject.nv];
                let last = &self.state.as_ref().expect("tracking").qpos;
                self.subject.difference(last, &f.qpos, &mut v);
                self.hold_unseen_limbs(&f.labelling, &mut v);
                self.state = Some(State {
                    qpos: f.qpos.clone(),
                    velocity: Some(v),
                    info: f.info.clone(),
                });
                fit = Some(f);
            } else {
                // Lost: look for the subject afresh, its last pose a seed among the standard ones.
                self.warnings
                    .push(format!("frame {k}: subject lost; searching the point cloud again"));
                self.recent = Some(f.qpos);
                self.state = None;
                self.poor_s = 0.0;
            }
        }
        if fit.is_none() && self.state.is_none() {
            let t = Instant::now();
            let found = if self.shape.wants_startup() {
                self.startup_shape(&dets, &points)
            } else {
                self.boot(&dets, &points)
                    .filter(|f| self.explains(&f.labelling, points.len()))
            };
            self.times.boot += t.elapsed().as_secs_f64();
            if let Some(f) = found {
                self.state = Some(State {
                    qpos: f.qpos.clone(),
                    velocity: None,
                    info: f.info.clone(),
                });
                fit = Some(f);
            }
        }
        if let Some(f) = &fit {
            self.recent = Some(f.qpos.clone());
            self.offer_to_shape(k, &dets, &points, f);
        }
        let out = self.result(fit.as_ref(), &points, &used, &counts);
        self.points = points;
        out
    }

    /// The frame's result: the pose, and each input detection labelled through its point.
    fn result(&self, fit: Option<&Fit>, points: &[Point3d], used: &[Vec<usize>], counts: &[usize]) -> FrameResult {
        let mut labels: Vec<Vec<Option<usize>>> = counts.iter().map(|&n| vec![None; n]).collect();
        if let Some(f) = fit {
            for (m, p) in f.labelling.point_of.iter().enumerate() {
                if let Some(j) = p {
                    for &(c, d) in &points[*j].rays {
                        labels[c][used[c][d]] = Some(m);
                    }
                }
            }
        }
        FrameResult {
            qpos: fit.map(|f| f.qpos.clone()),
            labels,
        }
    }

    /// Leaves out non-finite and off-image detections (with a warning; they stay unlabelled)
    /// and pads or trims the camera list to the rig. Returns the detections kept, their input
    /// indices and each camera's input count.
    #[allow(clippy::type_complexity)]
    fn sanitise(&mut self, frame: &[Vec<Point2<f64>>]) -> (Vec<Vec<Point2<f64>>>, Vec<Vec<usize>>, Vec<usize>) {
        let k = self.frames;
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
        (out, used, counts)
    }
}
