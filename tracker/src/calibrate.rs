//! Subject calibration without an operator: the performer's stature, segment lengths and
//! marker placement, estimated from tracked frames against the nominal model.
//!
//! A real performer never matches the model the tracker is given: a few percent in stature
//! or in one segment, or a marker a centimetre off, moves projections by pixels, which at
//! σ ≈ 1 px is enough to push detections out of their gates or onto a neighbour's label.
//! Commercial systems calibrate from a range-of-motion trial with an operator; here the
//! tracker's own labelled frames serve. The shape is
//!
//! * one overall scale s (every length of the body),
//! * one factor 1 + g_b per body b that scales its segment — the offsets of its children, its
//!   sites and its geoms, as [`Subject::perturbed`] does,
//! * one offset o_m per marker (metres, in its body's frame),
//!
//! and it is fitted by alternating two steps over a set of labelled frames: each frame's pose
//! solved for the current shape (the ordinary pose solver), then the shape by Gauss–Newton on
//! the frames' reprojection residuals with the poses held (finite-difference Jacobians, one
//! rebuilt model per parameter), under a Gaussian prior that says how far real people are
//! from the model. Residuals are Huber-weighted so a mislabelled detection cannot drag the
//! body. Parameters the frames do not constrain stay at the prior's mean.
use crate::solver::{Observation, PoseSolver, Prior, SolverConfig};
use nalgebra::{DMatrix, DVector, Vector3};
use rayon::prelude::*;
use trellis_model::subject::Data;
use trellis_model::{Rig, Subject};

/// How the body may differ from the nominal model, and how the fit runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationConfig {
    /// Detection noise σ (px) that whitens the residuals.
    pub sigma_px: f64,
    /// Residuals beyond this many σ count linearly (Huber), not quadratically.
    pub huber_sigma: f64,
    /// Prior std of ln(scale): how far in stature a performer may be from the model (0.08 ≈
    /// 1.60–1.88 m at one std for a 1.74 m model).
    pub scale_sd: f64,
    /// Prior std of each segment's relative length change.
    pub segment_sd: f64,
    /// Prior std (m) of each marker's offset from its nominal site, per axis.
    pub offset_sd_m: f64,
    /// Alternations of pose and shape.
    pub rounds: usize,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig {
            sigma_px: 1.0,
            huber_sigma: 3.0,
            scale_sd: 0.08,
            segment_sd: 0.04,
            offset_sd_m: 0.012,
            rounds: 8,
        }
    }
}

/// A body shape relative to the nominal subject.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyShape {
    /// Overall scale of every length.
    pub scale: f64,
    /// Per body (MuJoCo body index), its segment's relative length change g_b.
    pub segments: Vec<f64>,
    /// Per marker, its offset (m) from the nominal site, in its body's frame.
    pub offsets: Vec<Vector3<f64>>,
}

impl BodyShape {
    /// The nominal model itself.
    pub fn nominal(subject: &Subject) -> BodyShape {
        BodyShape {
            scale: 1.0,
            segments: vec![0.0; subject.model.ffi().nbody as usize],
            offsets: vec![Vector3::zeros(); subject.n_markers()],
        }
    }

    /// Only an overall scale.
    pub fn scaled(subject: &Subject, scale: f64) -> BodyShape {
        BodyShape {
            scale,
            ..BodyShape::nominal(subject)
        }
    }

    /// The nominal subject with this shape, edited in place (fast: the fit's Jacobians
    /// rebuild it per parameter; markers are exact, a lone geom stays where its nominal
    /// inertial frame puts it).
    pub fn apply(&self, nominal: &Subject) -> Subject {
        nominal.perturbed(self.scale, &self.segments, &self.offsets)
    }

    /// The nominal subject with this shape compiled from its rewritten MJCF, so geoms and the
    /// text (for `subject.xml`) are exact too; [`BodyShape::apply`] when the nominal file
    /// cannot be rewritten.
    pub fn compiled(&self, nominal: &Subject) -> Subject {
        let edit = trellis_model::mjcf::BodyEdit {
            scale: self.scale,
            limb: &self.segments,
            offsets: &self.offsets,
        };
        trellis_model::mjcf::varied_subject(nominal, &edit).unwrap_or_else(|_| self.apply(nominal))
    }

    /// The stature this shape gives the nominal subject (m): the model's standing height
    /// times the scale, and times the leg, trunk and neck segments' factors along the way.
    pub fn stature(&self, nominal: &Subject) -> f64 {
        standing_height(&self.apply(nominal))
    }
}

/// Height (m) of the highest point of the subject's geoms in its zero pose with the feet on
/// the floor: the stature of the model.
pub fn standing_height(subject: &Subject) -> f64 {
    let mut d = subject.data();
    subject.set_pose(&mut d, &subject.zero_pose(0.0, 0.0, 0.0));
    let shapes = subject.shapes(&d);
    // Every shape is centrally symmetric about its centre, so its top is as far above the
    // centre as its bottom is below.
    let (lo, hi) = shapes.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
        let bottom = s.lowest_z();
        (lo.min(bottom), hi.max(2.0 * s.centre.z - bottom))
    });
    hi - lo
}

/// One labelled frame: the detections given to markers, and the pose solved for them.
#[derive(Clone, Debug)]
pub struct Sample {
    /// The frame's pose (updated by the fit).
    pub qpos: Vec<f64>,
    /// Its labelled detections.
    pub obs: Vec<Observation>,
}

/// The parameters of the shape fit, as indices into one vector: ln s, then the free segments,
/// then three per marker.
struct Layout {
    /// Bodies whose segment factor is fitted (their factor moves some marker).
    segments: Vec<usize>,
    markers: usize,
}

impl Layout {
    fn new(subject: &Subject) -> Layout {
        let model = &subject.model;
        let parent: Vec<usize> = model.body_parentid().iter().map(|&p| p as usize).collect();
        let nbody = parent.len();
        // A body's factor moves its own markers and, through its children's offsets, every
        // marker below them.
        let carries = |b: usize| {
            (0..subject.n_markers()).any(|m| {
                let mut x = subject.marker_bodies[m];
                if x == b {
                    return true;
                }
                while x != 0 {
                    if parent[x] == b {
                        return true;
                    }
                    x = parent[x];
                }
                false
            })
        };
        Layout {
            segments: (1..nbody).filter(|&b| carries(b)).collect(),
            markers: subject.n_markers(),
        }
    }

    fn len(&self) -> usize {
        1 + self.segments.len() + 3 * self.markers
    }

    fn vector(&self, shape: &BodyShape) -> DVector<f64> {
        let mut v = DVector::zeros(self.len());
        v[0] = shape.scale.ln();
        for (i, &b) in self.segments.iter().enumerate() {
            v[1 + i] = shape.segments[b];
        }
        for m in 0..self.markers {
            for a in 0..3 {
                v[1 + self.segments.len() + 3 * m + a] = shape.offsets[m][a];
            }
        }
        v
    }

    fn shape(&self, v: &DVector<f64>, nominal: &Subject) -> BodyShape {
        let mut s = BodyShape::nominal(nominal);
        s.scale = v[0].exp();
        for (i, &b) in self.segments.iter().enumerate() {
            s.segments[b] = v[1 + i];
        }
        for m in 0..self.markers {
            s.offsets[m] = Vector3::from_fn(|a, _| v[1 + self.segments.len() + 3 * m + a]);
        }
        s
    }

    /// Prior std of every parameter.
    fn prior_sd(&self, cfg: &CalibrationConfig) -> DVector<f64> {
        let mut sd = DVector::from_element(self.len(), cfg.offset_sd_m);
        sd[0] = cfg.scale_sd;
        for i in 0..self.segments.len() {
            sd[1 + i] = cfg.segment_sd;
        }
        sd
    }
}

/// Whitened residuals (2 per observation) of `samples` under `subject`; an observation whose
/// marker falls behind its camera gets a large residual.
fn residuals(subject: &Subject, rig: &Rig, samples: &[Sample], sigma: f64) -> Vec<f64> {
    // MuJoCo data belongs to one model: each shape needs its own.
    residuals_in(subject, &mut subject.data(), rig, samples, sigma)
}

/// [`residuals`] in the caller's `data` (of `subject`'s model): a pose Jacobian evaluates one
/// body at a frame's 30-odd perturbed poses, and a new MuJoCo data per pose cost more than
/// the kinematics.
fn residuals_in(subject: &Subject, data: &mut Data, rig: &Rig, samples: &[Sample], sigma: f64) -> Vec<f64> {
    let mut out = Vec::new();
    for s in samples {
        subject.set_pose(data, &s.qpos);
        let markers = subject.markers(data);
        for o in &s.obs {
            match rig.cameras[o.camera].project(&markers[o.marker]) {
                Some(u) => {
                    out.push((u.x - o.z.x) / sigma);
                    out.push((u.y - o.z.y) / sigma);
                }
                None => {
                    out.push(1e3);
                    out.push(1e3);
                }
            }
        }
    }
    out
}

/// The 3D spread (m) of the markers about their places in `subject` that the residuals of
/// `samples` show beyond the detection noise σ. A detection's residual has per-axis variance
/// v = σ² + (f/z)² s² for a marker spread s seen at depth z by a focal length f, so |r|²/v is
/// χ² with two degrees of freedom, whose median is 2 ln 2. The estimate takes the median of
/// |r|² / (σ² + (f/z)² s²) to 2 ln 2 (bisection on s), after the residuals are scaled up by
/// 2n / (2n − p) for the p dofs the fit took from n detections: a median, so that a few
/// mislabelled detections (tens of pixels off) do not pass for a misfitting body. It tells how
/// much the body model itself is off — before the shape is fitted, or what a fitted shape
/// still leaves.
pub fn excess_spread(subject: &Subject, rig: &Rig, samples: &[Sample], sigma_px: f64, fitted_dof: usize) -> f64 {
    let mut data = subject.data();
    // Per detection: squared residual (px²) and squared projection gain (f/z)² (px²/m²).
    let mut terms: Vec<(f64, f64)> = Vec::new();
    for s in samples {
        subject.set_pose(&mut data, &s.qpos);
        let markers = subject.markers(&data);
        for o in &s.obs {
            let cam = &rig.cameras[o.camera];
            let Some(u) = cam.project(&markers[o.marker]) else {
                continue;
            };
            let z = cam.to_camera(&markers[o.marker]).z;
            terms.push(((u - o.z).norm_squared(), (0.5 * (cam.fx + cam.fy) / z).powi(2)));
        }
    }
    let n = terms.len();
    if 2 * n <= fitted_dof {
        return 0.0;
    }
    let inflate = (2 * n) as f64 / (2 * n - fitted_dof) as f64;
    let median_ratio = |s: f64| {
        let mut r: Vec<f64> = terms
            .iter()
            .map(|&(sq, g)| inflate * sq / (sigma_px * sigma_px + g * s * s))
            .collect();
        let mid = r.len() / 2;
        *r.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    let target = 2.0 * std::f64::consts::LN_2;
    if median_ratio(0.0) <= target {
        return 0.0;
    }
    // The median ratio falls as s grows; 1 m is far beyond any body model's error.
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if median_ratio(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Huber weights of whitened residual pairs (one weight per observation, applied to both).
fn huber(r: &[f64], k: f64) -> Vec<f64> {
    r.chunks(2)
        .flat_map(|p| {
            let n = (p[0] * p[0] + p[1] * p[1]).sqrt();
            let w = if n <= k { 1.0 } else { k / n };
            [w, w]
        })
        .collect()
}

/// Fits the shape to `samples` from `start`; the samples' poses are refined along with it and
/// come back solved for the returned shape.
pub fn calibrate(
    nominal: &Subject,
    rig: &Rig,
    samples: &mut [Sample],
    start: &BodyShape,
    cfg: &CalibrationConfig,
) -> BodyShape {
    fit_shape(nominal, rig, samples, start, cfg).shape
}

/// A prior std at or below this holds its parameters (a fit of fewer parameters).
pub const HELD: f64 = 1e-5;

impl CalibrationConfig {
    /// The fit of the overall scale alone (segments and markers held).
    pub fn scale_only(&self) -> CalibrationConfig {
        CalibrationConfig {
            segment_sd: HELD / 10.0,
            offset_sd_m: HELD / 10.0,
            ..*self
        }
    }

    /// The fit of the scale and the segments (markers held).
    pub fn without_markers(&self) -> CalibrationConfig {
        CalibrationConfig {
            offset_sd_m: HELD / 10.0,
            ..*self
        }
    }
}

/// A fit of the shape and what it says about itself.
#[derive(Clone, Debug)]
pub struct ShapeFitResult {
    /// The fitted shape.
    pub shape: BodyShape,
    /// How much better (nats: half the drop of Σ whitened residual², Huber-weighted) the
    /// samples fit the new shape than the start's, poses re-solved for each.
    pub improvement: f64,
    /// Number of shape parameters fitted (the degrees of freedom of that improvement).
    pub parameters: usize,
    /// Posterior std (m) of a marker's offset, averaged over the markers and axes: how well
    /// the samples pin the fitted markers down.
    pub marker_sd_m: f64,
}

impl ShapeFitResult {
    /// Whether this fit improves on `simpler` (a fit with fewer free parameters, or `None`:
    /// the start's shape) by more than fitting noise would: twice the gain exceeds the 99.9%
    /// point of χ² with as many degrees of freedom as the extra parameters (k + 3√(2k), the
    /// normal approximation). A body that already fits gains only noise from extra
    /// parameters, so the simpler shape stands.
    pub fn beats(&self, simpler: Option<&ShapeFitResult>) -> bool {
        let (gain, k) = match simpler {
            Some(s) => (
                self.improvement - s.improvement,
                self.parameters.saturating_sub(s.parameters),
            ),
            None => (self.improvement, self.parameters),
        };
        let k = k as f64;
        k > 0.0 && 2.0 * gain > k + 3.0 * (2.0 * k).sqrt()
    }
}

/// [`calibrate`], with the fit's improvement and uncertainty.
pub fn fit_shape(
    nominal: &Subject,
    rig: &Rig,
    samples: &mut [Sample],
    start: &BodyShape,
    cfg: &CalibrationConfig,
) -> ShapeFitResult {
    let layout = Layout::new(nominal);
    let sd = layout.prior_sd(cfg);
    let mut theta = layout.vector(start);
    let solver_cfg = SolverConfig {
        sigma_px: cfg.sigma_px,
        ..SolverConfig::default()
    };
    let data_cost = |theta: &DVector<f64>, samples: &[Sample]| {
        let r = residuals(&layout.shape(theta, nominal).apply(nominal), rig, samples, cfg.sigma_px);
        robust_cost(&r, &DVector::zeros(0), &DVector::zeros(0), cfg.huber_sigma)
    };
    solve_poses(&layout.shape(&theta, nominal).apply(nominal), rig, samples, &solver_cfg);
    let before = data_cost(&theta, samples);
    let mut hessian = None;
    for _ in 0..cfg.rounds {
        let (taken, h) = joint_step(nominal, rig, samples, &layout, &mut theta, &sd, cfg);
        hessian = h.or(hessian);
        if !taken {
            break;
        }
    }
    let after = data_cost(&theta, samples);
    let nseg = 1 + layout.segments.len();
    let marker_sd_m = hessian
        .and_then(|h| h.cholesky())
        .map(|c| {
            let cov = c.inverse();
            let n = 3 * layout.markers;
            ((0..n).map(|i| cov[(nseg + i, nseg + i)]).sum::<f64>() / n as f64).sqrt()
        })
        .unwrap_or(cfg.offset_sd_m);
    // Parameters held by a prior far tighter than the data could move them do not count.
    let free =
        1 + if cfg.segment_sd > HELD {
            layout.segments.len()
        } else {
            0
        } + if cfg.offset_sd_m > HELD { 3 * layout.markers } else { 0 };
    ShapeFitResult {
        shape: layout.shape(&theta, nominal),
        improvement: before - after,
        parameters: free,
        marker_sd_m,
    }
}

/// Each sample's pose solved for `subject`, from its current pose, with a weak prior there so
/// a frame with few detections cannot wander.
fn solve_poses(subject: &Subject, rig: &Rig, samples: &mut [Sample], cfg: &SolverConfig) {
    let std: Vec<f64> = (0..subject.nv).map(|d| if d < 3 { 0.5 } else { 1.0 }).collect();
    // Each frame on its own (one solver per worker: a solve does not depend on the last).
    samples.par_iter_mut().for_each_init(
        || PoseSolver::new(subject),
        |solver, s| {
            let prior = Prior::diagonal(s.qpos.clone(), &std);
            s.qpos = solver
                .solve(subject, &rig.cameras, &s.obs, Some(&prior), &s.qpos, cfg)
                .qpos;
        },
    );
}

/// The robust cost: Huber over the whitened residual pairs plus the shape prior.
fn robust_cost(r: &[f64], theta: &DVector<f64>, sd: &DVector<f64>, k: f64) -> f64 {
    let data: f64 = r
        .chunks(2)
        .map(|p| {
            let e = (p[0] * p[0] + p[1] * p[1]).sqrt();
            if e <= k {
                0.5 * e * e
            } else {
                k * e - 0.5 * k * k
            }
        })
        .sum();
    data + theta
        .iter()
        .zip(sd.iter())
        .map(|(t, s)| 0.5 * (t / s).powi(2))
        .sum::<f64>()
}

/// One frame's share of the reduced shape system in [`joint_step`]: its data terms, its
/// Schur complement, and A⁻¹B, A⁻¹g to recover its pose step.
struct FrameBlock {
    h_data: DMatrix<f64>,
    g_data: DVector<f64>,
    h_schur: DMatrix<f64>,
    g_schur: DVector<f64>,
    ainv_b: DMatrix<f64>,
    ainv_g: DVector<f64>,
}

/// One Gauss–Newton step of shape and poses together (a bundle adjustment whose "cameras" are
/// the frames' poses): Jacobians by finite differences — a rebuilt model per scale or segment
/// parameter, one per axis for all marker offsets at once (each offset moves only its own
/// marker), one kinematics pass per frame and tangent dof for the poses — the poses eliminated
/// frame by frame (Schur complement), the step halved until the robust cost decreases.
/// Returns whether a step was taken, and the reduced (shape) Hessian it was taken with.
fn joint_step(
    nominal: &Subject,
    rig: &Rig,
    samples: &mut [Sample],
    layout: &Layout,
    theta: &mut DVector<f64>,
    sd: &DVector<f64>,
    cfg: &CalibrationConfig,
) -> (bool, Option<DMatrix<f64>>) {
    let n = layout.len();
    let h = 1e-6;
    let subject = layout.shape(theta, nominal).apply(nominal);
    let eval = |t: &DVector<f64>, samples: &[Sample]| {
        residuals(&layout.shape(t, nominal).apply(nominal), rig, samples, cfg.sigma_px)
    };
    let r0 = residuals(&subject, rig, samples, cfg.sigma_px);
    let w = huber(&r0, cfg.huber_sigma);
    let m = r0.len();
    // Shape Jacobian (all rows): one rebuilt model per scale or segment parameter, one per
    // axis for every marker offset at once — built in parallel, filled in order.
    let mut jt = DMatrix::zeros(m, n);
    let nseg = 1 + layout.segments.len();
    let marker_of_row: Vec<usize> = samples
        .iter()
        .flat_map(|s| s.obs.iter().flat_map(|o| [o.marker, o.marker]))
        .collect();
    let moved: Vec<Vec<f64>> = (0..nseg + 3)
        .into_par_iter()
        .map(|p| {
            let mut t = theta.clone();
            if p < nseg {
                t[p] += h;
            } else {
                (0..layout.markers).for_each(|k| t[nseg + 3 * k + p - nseg] += h);
            }
            eval(&t, samples)
        })
        .collect();
    for (p, r) in moved.iter().enumerate() {
        for i in 0..m {
            let col = if p < nseg {
                p
            } else {
                nseg + 3 * marker_of_row[i] + p - nseg
            };
            jt[(i, col)] = (r[i] - r0[i]) / h;
        }
    }
    // Reduced system over the shape, with every frame's pose eliminated: each frame's blocks
    // in parallel, summed in frame order (the same sums as one thread would make).
    let nv = subject.nv;
    let mut hred = DMatrix::zeros(n, n);
    let mut gred = DVector::zeros(n);
    for p in 0..n {
        let info = 1.0 / (sd[p] * sd[p]);
        hred[(p, p)] += info;
        gred[p] += info * theta[p];
    }
    let first_rows: Vec<usize> = samples
        .iter()
        .scan(0, |row, s| {
            let first = *row;
            *row += 2 * s.obs.len();
            Some(first)
        })
        .collect();
    let blocks: Vec<Option<FrameBlock>> = samples
        .par_iter()
        .zip(&first_rows)
        .map(|(s, &row)| {
            let rows = 2 * s.obs.len();
            // Pose Jacobian of this frame by tangent finite differences.
            let mut jq = DMatrix::zeros(rows, nv);
            let mut data = subject.data();
            for d in 0..nv {
                let mut dq = vec![0.0; nv];
                dq[d] = h;
                let mut q = s.qpos.clone();
                subject.integrate(&mut q, &dq);
                let moved = Sample {
                    qpos: q,
                    obs: s.obs.clone(),
                };
                let r = residuals_in(&subject, &mut data, rig, std::slice::from_ref(&moved), cfg.sigma_px);
                for i in 0..rows {
                    jq[(i, d)] = (r[i] - r0[row + i]) / h;
                }
            }
            let wf = DVector::from_column_slice(&w[row..row + rows]);
            let rf = DVector::from_column_slice(&r0[row..row + rows]);
            let wjq = DMatrix::from_fn(rows, nv, |i, j| wf[i] * jq[(i, j)]);
            let mut a = jq.transpose() * &wjq;
            for d in 0..nv {
                // A little damping keeps unseen dofs (no detection moves them) invertible.
                a[(d, d)] += 1e-6 + 1e-3 * a[(d, d)];
            }
            let g = wjq.transpose() * &rf; // nv

            // A row's shape Jacobian is nonzero only in the scale and segment columns and its
            // marker's three offset columns (17 of 131 for the full-body set): the products
            // with it visit those alone (dense, they were a tenth of a studio's tracking time).
            let mut b = DMatrix::zeros(nv, n); // wjqᵀ J
            let mut h_data = DMatrix::zeros(n, n); // Jᵀ W J
            let mut g_data = DVector::zeros(n); // Jᵀ W r
            let mut cols = Vec::with_capacity(nseg + 3);
            for i in 0..rows {
                let ri = row + i;
                let first = nseg + 3 * marker_of_row[ri];
                cols.clear();
                cols.extend(
                    (0..nseg)
                        .chain(first..first + 3)
                        .map(|p| (p, jt[(ri, p)]))
                        .filter(|&(_, x)| x != 0.0),
                );
                let wr = wf[i] * rf[i];
                for &(p, jp) in &cols {
                    for d in 0..nv {
                        b[(d, p)] += wjq[(i, d)] * jp;
                    }
                    g_data[p] += jp * wr;
                    let wjp = wf[i] * jp;
                    for &(q, jqp) in &cols {
                        h_data[(q, p)] += jqp * wjp;
                    }
                }
            }
            let chol = a.cholesky()?;
            let ainv_b = chol.solve(&b);
            let ainv_g = chol.solve(&g);
            Some(FrameBlock {
                h_schur: b.transpose() * &ainv_b,
                g_schur: b.transpose() * &ainv_g,
                h_data,
                g_data,
                ainv_b,
                ainv_g,
            })
        })
        .collect();
    let mut frame_blocks = Vec::with_capacity(samples.len());
    for block in blocks {
        let Some(f) = block else {
            return (false, None);
        };
        hred += &f.h_data;
        gred += &f.g_data;
        hred -= &f.h_schur;
        gred -= &f.g_schur;
        frame_blocks.push((f.ainv_b, f.ainv_g));
    }
    let Some(dtheta) = hred.clone().cholesky().map(|c| -c.solve(&gred)) else {
        return (false, None);
    };
    let dq: Vec<DVector<f64>> = frame_blocks.iter().map(|(ab, ag)| -(ag + ab * &dtheta)).collect();
    let c0 = robust_cost(&r0, theta, sd, cfg.huber_sigma);
    let mut alpha = 1.0;
    for _ in 0..8 {
        let t = &*theta + alpha * &dtheta;
        let trial: Vec<Sample> = samples
            .iter()
            .zip(&dq)
            .map(|(s, d)| {
                let mut q = s.qpos.clone();
                let step: Vec<f64> = d.iter().map(|v| alpha * v).collect();
                subject.integrate(&mut q, &step);
                subject.clamp_to_limits(&mut q);
                Sample {
                    qpos: q,
                    obs: s.obs.clone(),
                }
            })
            .collect();
        if robust_cost(&eval(&t, &trial), &t, sd, cfg.huber_sigma) < c0 {
            *theta = t;
            samples.clone_from_slice(&trial);
            return (true, Some(hred));
        }
        alpha *= 0.5;
    }
    (false, Some(hred))
}

#[cfg(test)]
mod tests;
