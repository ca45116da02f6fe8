//! State update (paper §3, step 5): the pose that best explains an association, by
//! Levenberg–Marquardt on whitened reprojection residuals with MuJoCo's site Jacobians chained
//! through each camera's projection Jacobian. Steps are taken in the tangent space of qpos
//! (`mj_integratePos`), so the root quaternion stays a unit quaternion; hinge angles are
//! projected back into their limits after every step. An optional Gaussian prior around the
//! prediction holds joints that no detection constrains (switchable: the paper uses the
//! likelihood alone), and the likelihood's visibility terms can join the cost
//! ([`SolverConfig::visibility`], the tracker's second solve of its leading candidates).
use crate::visibility::{NearParts, VisibilityModel};
use nalgebra::{DMatrix, DVector, Point2, Point3};
use trellis_model::camera::Camera;
use trellis_model::subject::{Data, Subject};

#[cfg(test)]
mod testutil;
mod visibility_terms;

/// One detection assigned to one marker in one camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// The marker's index.
    pub marker: usize,
    /// The camera's index in the rig.
    pub camera: usize,
    /// The detection (px).
    pub z: Point2<f64>,
}

/// A Gaussian prior on the state in information form: the tangent deviation δ = x ⊖ mean
/// costs ½ δᵀ Λ δ, i.e. covariance Λ⁻¹.
#[derive(Clone, Debug)]
pub struct Prior {
    /// The mean state (qpos).
    pub mean: Vec<f64>,
    /// Λ (nv × nv); a zero row and column leave that direction free.
    info: DMatrix<f64>,
}

impl Prior {
    /// Independent dofs with the given std each (`f64::INFINITY` leaves a dof free).
    pub fn diagonal(mean: Vec<f64>, std: &[f64]) -> Prior {
        let info = DMatrix::from_diagonal(&DVector::from_iterator(std.len(), std.iter().map(|s| 1.0 / (s * s))));
        Prior { mean, info }
    }

    /// From a covariance matrix P: Λ = P⁻¹ by its Cholesky factor. `None` if P is not
    /// positive definite.
    pub fn from_covariance(mean: Vec<f64>, cov: &DMatrix<f64>) -> Option<Prior> {
        let info = cov.clone().cholesky()?.inverse();
        Some(Prior { mean, info })
    }

    /// Λ, the prior's information matrix.
    pub fn information(&self) -> &DMatrix<f64> {
        &self.info
    }

    /// ½ δᵀ Λ δ for a tangent deviation `delta`.
    pub fn cost(&self, delta: &[f64]) -> f64 {
        let d = DVector::from_column_slice(delta);
        0.5 * d.dot(&(&self.info * &d))
    }
}

/// One pose solve's noise model, iteration budget and stopping rules.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolverConfig {
    /// Detection noise σ (px) that whitens the residuals.
    pub sigma_px: f64,
    /// Levenberg–Marquardt iterations per solve, at most.
    pub max_iterations: usize,
    /// Stop when a step moves no dof by more than this (rad or m).
    pub step_tolerance: f64,
    /// Stop when a step lowers the cost by less than this fraction, or when the decreases
    /// still to come, extrapolated from two undamped steps, sum to less.
    pub cost_tolerance: f64,
    /// Rejected steps (each with more damping) before an iteration gives up.
    pub max_rejections: usize,
    /// Also minimise the likelihood's visibility terms under this model (`None`: reprojection
    /// only): −ln v for every observed marker and −ln(1 − λ_D v) for every marker a camera
    /// could see but did not. Reprojection alone leaves the joints that no detection fixes
    /// where the prediction put them, which can fold a limb in front of the marker the
    /// association sees, or leave the markers it calls hidden in plain view; the path score
    /// then charges the association for a pose it does not describe.
    pub visibility: Option<VisibilityModel>,
}

impl Default for SolverConfig {
    fn default() -> Self {
        SolverConfig {
            sigma_px: 1.0,
            max_iterations: 30,
            step_tolerance: 1e-3,
            cost_tolerance: 1e-4,
            max_rejections: 7,
            visibility: None,
        }
    }
}

/// Result of a solve.
#[derive(Clone, Debug)]
pub struct Solution {
    /// The solved state.
    pub qpos: Vec<f64>,
    /// ½ Σ whitened residual² (+ ½ prior²) at `qpos`.
    pub cost: f64,
    /// Iterations made.
    pub iterations: usize,
    /// Gauss–Newton information JᵀJ at the last linearisation (nv × nv): the inverse of the
    /// posterior covariance of the state, which the tracker carries to the next frame.
    pub information: Option<DMatrix<f64>>,
}

/// Reusable buffers for one worker (the MuJoCo data block and Jacobians).
pub struct PoseSolver {
    /// MuJoCo data block, also lent to callers between solves (it holds the last pose set).
    pub data: Data,
    /// Marker Jacobians (3 × nv per marker), also lent to callers between solves.
    pub jac: Vec<f64>,
    tangent: Vec<f64>,
    /// Translational Jacobian of one point (3 × nv), for the visibility terms.
    point_jac: Vec<f64>,
    /// The dofs of the limbs ([`crate::limbs::limbs`]): the only ones the visibility terms'
    /// gradient acts on (their cost still counts everywhere, so LM accepts no step that
    /// worsens it). The root and trunk are fixed by their markers and the motion; letting the
    /// terms turn them lets a pose creep round until it faces backwards (seen at 12.5 fps).
    limb_dof: Vec<bool>,
    /// Per marker, the dofs that move it (its body's ancestors): the only nonzero columns of
    /// its Jacobian, which keeps the normal equations cheap.
    chain: Vec<Vec<usize>>,
    /// The normal equations at the last linearisation: H (nv × nv, column-major, lower
    /// triangle) and g, and the buffers of the damped factorisation and its step.
    h: Vec<f64>,
    g: Vec<f64>,
    factor: Vec<f64>,
    step: Vec<f64>,
    /// The parts near each ray at a recent pose, for the visibility terms.
    near: NearParts,
    /// Scratch reused by every linearisation (markers, one observation's Jacobian rows, the
    /// body's parts, one visibility term's gradient row, which camera saw which marker).
    marker_buf: Vec<Point3<f64>>,
    row_buf: Vec<[f64; 2]>,
    shape_buf: Vec<trellis_model::shapes::Shape>,
    vis_row: Vec<f64>,
    seen_by: Vec<bool>,
}

/// Pose solvers kept for reuse: each owns a MuJoCo data block, whose allocation (and the page
/// faults of its first use) costs more than many solves. A solver carries no state from one
/// use to the next that could change a result (every use sets the pose first), so which one a
/// worker gets does not matter and results stay bit-identical for any thread count.
#[derive(Default)]
pub struct SolverPool {
    free: std::sync::Mutex<Vec<PoseSolver>>,
}

impl SolverPool {
    /// A solver for `subject`, returned to the pool when dropped.
    pub fn get<'a>(&'a self, subject: &Subject) -> PooledSolver<'a> {
        let solver = self.free.lock().ok().and_then(|mut v| v.pop());
        PooledSolver {
            pool: self,
            solver: Some(solver.unwrap_or_else(|| PoseSolver::new(subject))),
        }
    }
}

/// A solver on loan from a [`SolverPool`].
pub struct PooledSolver<'a> {
    pool: &'a SolverPool,
    solver: Option<PoseSolver>,
}

impl std::ops::Deref for PooledSolver<'_> {
    type Target = PoseSolver;
    fn deref(&self) -> &PoseSolver {
        self.solver.as_ref().expect("held until drop")
    }
}

impl std::ops::DerefMut for PooledSolver<'_> {
    fn deref_mut(&mut self) -> &mut PoseSolver {
        self.solver.as_mut().expect("held until drop")
    }
}

impl Drop for PooledSolver<'_> {
    fn drop(&mut self) {
        if let (Some(s), Ok(mut free)) = (self.solver.take(), self.pool.free.lock()) {
            free.push(s);
        }
    }
}

impl PoseSolver {
    /// A solver with buffers sized for `subject`.
    pub fn new(subject: &Subject) -> PoseSolver {
        let m = &subject.model;
        let (dof_body, parent) = (m.dof_bodyid(), m.body_parentid());
        let chain = subject
            .marker_bodies
            .iter()
            .map(|&b| {
                let mut ancestors = vec![false; parent.len()];
                let mut x = b;
                while x != 0 {
                    ancestors[x] = true;
                    x = parent[x] as usize;
                }
                (0..subject.nv).filter(|&d| ancestors[dof_body[d] as usize]).collect()
            })
            .collect();
        let nv = subject.nv;
        PoseSolver {
            data: subject.data(),
            jac: vec![0.0; 3 * nv * subject.n_markers()],
            tangent: vec![0.0; nv],
            point_jac: vec![0.0; 3 * nv],
            limb_dof: {
                let mut v = vec![false; nv];
                crate::limbs::limbs(subject)
                    .iter()
                    .flat_map(|l| l.dofs.iter())
                    .for_each(|&d| v[d] = true);
                v
            },
            chain,
            h: vec![0.0; nv * nv],
            g: vec![0.0; nv],
            factor: vec![0.0; nv * nv],
            step: vec![0.0; nv],
            near: NearParts::default(),
            marker_buf: Vec::new(),
            row_buf: Vec::with_capacity(nv),
            shape_buf: Vec::new(),
            vis_row: Vec::new(),
            seen_by: Vec::new(),
        }
    }

    /// The dofs that move `marker` (the nonzero columns of its Jacobian).
    pub fn chain(&self, marker: usize) -> &[usize] {
        &self.chain[marker]
    }

    /// Cost at `qpos` and, if `want_normal`, the normal equations in `h` (lower triangle) and
    /// `g`; `None` when a marker falls behind its camera.
    #[allow(clippy::too_many_arguments)]
    fn linearise(
        &mut self,
        subject: &Subject,
        cameras: &[Camera],
        obs: &[Observation],
        prior: Option<&Prior>,
        qpos: &[f64],
        cfg: &SolverConfig,
        want_normal: bool,
    ) -> Option<f64> {
        let nv = subject.nv;
        subject.set_pose(&mut self.data, qpos);
        if want_normal {
            subject.marker_jacobians(&mut self.data, &mut self.jac);
            self.h.fill(0.0);
            self.g.fill(0.0);
        }
        let mut markers = std::mem::take(&mut self.marker_buf);
        subject.markers_into(&self.data, &mut markers);
        let inv = 1.0 / cfg.sigma_px;
        let mut cost = 0.0;
        let row = &mut self.row_buf;
        for o in obs {
            let cam = &cameras[o.camera];
            let (uv, dp) = cam.project_with_jacobian(&markers[o.marker])?;
            let e = [(uv.x - o.z.x) * inv, (uv.y - o.z.y) * inv];
            cost += 0.5 * (e[0] * e[0] + e[1] * e[1]);
            if want_normal {
                let block = &self.jac[o.marker * 3 * nv..(o.marker + 1) * 3 * nv];
                let dofs = &self.chain[o.marker];
                row.clear();
                for &d in dofs {
                    let (a, b, c) = (block[d], block[nv + d], block[2 * nv + d]);
                    row.push([
                        (dp[(0, 0)] * a + dp[(0, 1)] * b + dp[(0, 2)] * c) * inv,
                        (dp[(1, 0)] * a + dp[(1, 1)] * b + dp[(1, 2)] * c) * inv,
                    ]);
                }
                let h = &mut self.h[..nv * nv];
                for (x, (&dx, rx)) in dofs.iter().zip(row.iter()).enumerate() {
                    self.g[dx] += rx[0] * e[0] + rx[1] * e[1];
                    // Column dy of the column-major H, rows dx: the lower triangle.
                    for (&dy, ry) in dofs[..=x].iter().zip(&row[..=x]) {
                        // SAFETY: chains hold dofs < nv (built from 0..nv), so dy·nv + dx < nv².
                        unsafe { *h.get_unchecked_mut(dy * nv + dx) += rx[0] * ry[0] + rx[1] * ry[1] };
                    }
                }
            }
        }
        if let Some(vt) = &cfg.visibility {
            cost += self.visibility_terms(subject, cameras, obs, &markers, vt, want_normal);
        }
        self.marker_buf = markers;
        if let Some(p) = prior {
            subject.difference(&p.mean, qpos, &mut self.tangent);
            // ½ δᵀΛδ, and its gradient Λδ: d(x ⊖ mean)/d(dx) ≈ I, exact for hinges and
            // the root position, first order for the root rotation, which is all Gauss–Newton
            // needs.
            let info = p.information().as_slice();
            for (y, col) in info.chunks_exact(nv).enumerate() {
                let grad: f64 = col.iter().zip(&self.tangent).map(|(a, d)| a * d).sum();
                cost += 0.5 * grad * self.tangent[y];
                if want_normal {
                    self.g[y] += grad;
                    self.h[y * nv + y..(y + 1) * nv]
                        .iter_mut()
                        .zip(&col[y..])
                        .for_each(|(h, a)| *h += a);
                }
            }
        }
        Some(cost)
    }

    /// Minimises the whitened reprojection error of `obs` (plus the prior) from `start`.
    /// Observations whose marker falls behind its camera at some trial pose make that trial
    /// fail and LM back off, so the result always projects.
    pub fn solve(
        &mut self,
        subject: &Subject,
        cameras: &[Camera],
        obs: &[Observation],
        prior: Option<&Prior>,
        start: &[f64],
        cfg: &SolverConfig,
    ) -> Solution {
        let mut x = start.to_vec();
        // With nothing to solve, the start's cost only; otherwise the first iteration's normal
        // equations come with it.
        let trivial = (obs.is_empty() && prior.is_none()) || cfg.max_iterations == 0;
        let first = self.linearise(subject, cameras, obs, prior, &x, cfg, !trivial);
        let (Some(mut cost), false) = (first, trivial) else {
            return Solution {
                qpos: x,
                cost: first.unwrap_or(f64::INFINITY),
                iterations: 0,
                information: None,
            };
        };
        let nv = subject.nv;
        let mut lambda = 1e-3;
        let mut it = 0;
        let mut trial = vec![0.0; x.len()];
        let mut held = vec![false; nv];
        // The decrease of the last step accepted at the first try, for the stopping rule below.
        let mut last_gain: Option<f64> = None;
        while it < cfg.max_iterations {
            it += 1;
            if it > 1 && self.linearise(subject, cameras, obs, prior, &x, cfg, true).is_none() {
                break;
            }
            // Joints at a limit that the gradient pushes further out are held there for this
            // step (an active set): projecting a full step back onto the limit instead makes LM
            // zig-zag and crawl.
            for j in &subject.joints {
                let (q, gd) = (x[j.qpos], self.g[j.dof]);
                held[j.dof] = (q <= j.range[0] + 1e-9 && gd > 0.0) || (q >= j.range[1] - 1e-9 && gd < 0.0);
            }
            let mut improved = false;
            let mut rejected = false;
            for _ in 0..=cfg.max_rejections {
                // (H + λ diag(H)) δ = −g over the free dofs; a held dof's row and column are
                // the identity's, so its step is 0.
                self.factor.copy_from_slice(&self.h);
                for (d, &held) in held.iter().enumerate() {
                    if held {
                        (0..nv).for_each(|i| self.factor[d * nv + i] = 0.0);
                        (0..d).for_each(|j| self.factor[j * nv + d] = 0.0);
                        self.factor[d * nv + d] = 1.0;
                        self.step[d] = 0.0;
                    } else {
                        self.factor[d * nv + d] += lambda * (self.h[d * nv + d] + 1e-6);
                        self.step[d] = -self.g[d];
                    }
                }
                if !crate::spd::cholesky_in_place(&mut self.factor, nv) {
                    lambda *= 10.0;
                    continue;
                }
                crate::spd::cholesky_solve(&self.factor, nv, &mut self.step);
                trial.copy_from_slice(&x);
                subject.integrate(&mut trial, &self.step);
                subject.clamp_to_limits(&mut trial);
                let new_cost = self
                    .linearise(subject, cameras, obs, prior, &trial, cfg, false)
                    .unwrap_or(f64::INFINITY);
                if new_cost < cost {
                    let small = self.step.iter().all(|s| s.abs() < cfg.step_tolerance);
                    let gain = cost - new_cost;
                    let tol = cfg.cost_tolerance * cost.max(1e-12);
                    let mut flat = gain < tol;
                    // Two undamped steps in a row give the convergence rate r; the decreases
                    // still to come sum to about gain·r/(1 − r). Below the tolerance, the next
                    // iteration would only confirm convergence (8–13% of the tracker's time).
                    // Damped steps are left out: their small gains say nothing about the rate.
                    if let (false, Some(pg)) = (rejected, last_gain) {
                        let r = gain / pg;
                        flat |= r < 1.0 && gain * r / (1.0 - r) < tol;
                    }
                    last_gain = (!rejected).then_some(gain);
                    x.copy_from_slice(&trial);
                    cost = new_cost;
                    lambda = (lambda / 3.0).max(1e-9);
                    improved = !(small || flat);
                    break;
                }
                // A rejected step too small to count ends the solve: more damping only
                // shortens it, and an accepted shorter step would end it anyway.
                if self.step.iter().all(|s| s.abs() < cfg.step_tolerance) {
                    break;
                }
                rejected = true;
                lambda *= 4.0;
            }
            if !improved {
                break;
            }
        }
        Solution {
            qpos: x,
            cost,
            iterations: it,
            information: Some(self.information(nv)),
        }
    }

    /// The full symmetric H from its lower triangle (the information at the last
    /// linearisation).
    fn information(&self, nv: usize) -> DMatrix<f64> {
        DMatrix::from_fn(
            nv,
            nv,
            |i, j| if i >= j { self.h[j * nv + i] } else { self.h[i * nv + j] },
        )
    }
}
/// World marker positions at a pose (convenience for callers that hold a solver).
pub fn markers_at(subject: &Subject, data: &mut Data, qpos: &[f64]) -> Vec<Point3<f64>> {
    subject.set_pose(data, qpos);
    subject.markers(data)
}

#[cfg(test)]
mod tests {
    use super::testutil::{projected, random_pose, rng};
    use super::*;
    use nalgebra::Vector2;
    use trellis_model::rig::Rig;

    #[test]
    fn marker_jacobian_matches_finite_differences() {
        let s = Subject::humanoid("fullbody").unwrap();
        let mut r = rng(42);
        let q = random_pose(&s, &mut r);
        let mut d = s.data();
        s.set_pose(&mut d, &q);
        let mut jac = vec![0.0; 3 * s.nv * s.n_markers()];
        s.marker_jacobians(&mut d, &mut jac);
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for dof in 0..s.nv {
            let mut dq = vec![0.0; s.nv];
            dq[dof] = h;
            let mut qp = q.clone();
            s.integrate(&mut qp, &dq);
            dq[dof] = -h;
            let mut qm = q.clone();
            s.integrate(&mut qm, &dq);
            let mp = markers_at(&s, &mut d, &qp);
            let mm = markers_at(&s, &mut d, &qm);
            for k in 0..s.n_markers() {
                let fd = (mp[k] - mm[k]) / (2.0 * h);
                for a in 0..3 {
                    worst = worst.max((fd[a] - jac[k * 3 * s.nv + a * s.nv + dof]).abs());
                }
            }
        }
        assert!(worst < 1e-6, "worst Jacobian error {worst}");
    }

    #[test]
    fn converges_from_perturbed_starts() {
        let s = Subject::humanoid("paper15").unwrap();
        let rig = Rig::ring(4, 4.5, 2.0, Point3::new(0.0, 0.0, 1.0), 640, 480, 60f64.to_radians());
        let mut solver = PoseSolver::new(&s);
        let mut r = rng(7);
        let mut converged = 0;
        let trials = 20;
        for _ in 0..trials {
            let truth = random_pose(&s, &mut r);
            let ms = markers_at(&s, &mut solver.data, &truth);
            let obs = projected(&rig.cameras, &ms, |_, _| true, Vector2::zeros());
            // Perturb: 10 cm in position, 10° in heading, 10° in every joint.
            let mut start = truth.clone();
            let mut dq = vec![0.0; s.nv];
            for (i, v) in dq.iter_mut().enumerate() {
                *v = (r() - 0.5) * 2.0 * if i < 3 { 0.1 } else { 10f64.to_radians() };
            }
            s.integrate(&mut start, &dq);
            s.clamp_to_limits(&mut start);
            let sol = solver.solve(
                &s,
                &rig.cameras,
                &obs,
                None,
                &start,
                &SolverConfig {
                    max_iterations: 50,
                    ..Default::default()
                },
            );
            let err = markers_at(&s, &mut solver.data, &sol.qpos)
                .iter()
                .zip(&ms)
                .map(|(a, b)| (a - b).norm())
                .fold(0.0, f64::max);
            if err < 1e-3 && sol.cost < 1e-4 {
                converged += 1;
            }
        }
        // Noise-free, 4 views, 15 markers: the marker positions are recovered exactly.
        assert!(converged >= trials - 1, "{converged}/{trials} converged");
    }

    /// The stopping rules (a flat step, or the decreases still to come extrapolated from two
    /// undamped steps) leave almost nothing on the table: from the same start, a solve run to
    /// far tighter tolerances ends at nearly the same cost. Noisy detections from two cameras
    /// and a prior, as the tracker solves them, so the residual is not zero and convergence is
    /// linear.
    #[test]
    fn stopping_early_leaves_little_cost() {
        let s = Subject::humanoid("paper15").unwrap();
        let rig = Rig::ring(2, 4.5, 2.0, Point3::new(0.0, 0.0, 1.0), 640, 480, 60f64.to_radians());
        let mut solver = PoseSolver::new(&s);
        let mut r = rng(11);
        let tight = SolverConfig {
            max_iterations: 200,
            step_tolerance: 1e-9,
            cost_tolerance: 1e-12,
            ..Default::default()
        };
        let mut worst: f64 = 0.0;
        for _ in 0..20 {
            let truth = random_pose(&s, &mut r);
            let ms = markers_at(&s, &mut solver.data, &truth);
            let mut obs = projected(&rig.cameras, &ms, |_, _| true, Vector2::zeros());
            obs.iter_mut()
                .for_each(|o| o.z += Vector2::new(r() - 0.5, r() - 0.5) * 3.0);
            let mut start = truth.clone();
            let dq: Vec<f64> = (0..s.nv)
                .map(|i| (r() - 0.5) * 2.0 * if i < 3 { 0.05 } else { 5f64.to_radians() })
                .collect();
            s.integrate(&mut start, &dq);
            s.clamp_to_limits(&mut start);
            // A prior around the start, as the prediction is.
            let prior = Prior::diagonal(start.clone(), &vec![0.05; s.nv]);
            let quick = solver.solve(&s, &rig.cameras, &obs, Some(&prior), &start, &SolverConfig::default());
            let best = solver.solve(&s, &rig.cameras, &obs, Some(&prior), &start, &tight);
            assert!(best.iterations > quick.iterations, "the tight solve should run longer");
            worst = worst.max((quick.cost - best.cost) / best.cost);
        }
        // The flat test alone allows 1e-4 of the cost per step; a few times that overall.
        // Within the cost tolerance (1e-4 of the cost) overall: 4.5e-5 here, 1.6e-4 if the
        // extrapolated rule is ten times too lax.
        assert!(worst < 1e-4, "the early stop left {worst:.1e} of the cost");
    }

    #[test]
    fn a_prior_has_the_inverse_covariance_as_information() {
        let p = Prior::diagonal(vec![0.0; 4], &[0.5, 2.0, f64::INFINITY, 0.1]);
        assert_eq!(p.information()[(0, 0)], 4.0);
        assert_eq!(p.information()[(2, 2)], 0.0);
        assert!((p.cost(&[1.0, 2.0, 5.0, 0.1]) - 0.5 * (4.0 + 1.0 + 1.0)).abs() < 1e-12);
        let b = DMatrix::from_fn(3, 3, |i, j| ((i * 3 + j) as f64).sin());
        let cov = &b * b.transpose() + DMatrix::identity(3, 3) * 0.1;
        let p = Prior::from_covariance(vec![0.0; 3], &cov).unwrap();
        assert!((p.information() * &cov - DMatrix::identity(3, 3)).amax() < 1e-10);
        // ½ δᵀ P⁻¹ δ against a direct solve.
        let d = DVector::from_vec(vec![0.3, -1.0, 0.5]);
        let direct = 0.5 * d.dot(&cov.clone().lu().solve(&d).unwrap());
        assert!((p.cost(d.as_slice()) - direct).abs() < 1e-10);
        assert!(Prior::from_covariance(vec![0.0; 3], &(-cov)).is_none());
    }

    /// A pooled solver, whatever it solved before, gives bit for bit what a fresh one gives:
    /// what makes results independent of which worker got which solver.
    #[test]
    fn a_reused_solver_solves_like_a_fresh_one() {
        let s = Subject::humanoid("paper15").unwrap();
        let rig = Rig::ring(2, 4.5, 2.0, Point3::new(0.0, 0.0, 1.0), 640, 480, 60f64.to_radians());
        let mut r = rng(3);
        let mut problem = |solver: &mut PoseSolver| {
            let truth = random_pose(&s, &mut r);
            let ms = markers_at(&s, &mut solver.data, &truth);
            let obs = projected(&rig.cameras, &ms, |_, _| true, Vector2::zeros());
            let start = random_pose(&s, &mut r);
            (obs, start)
        };
        let pool = SolverPool::default();
        let (first, second) = {
            let mut fresh = PoseSolver::new(&s);
            (problem(&mut fresh), problem(&mut fresh))
        };
        let cfg = SolverConfig::default();
        let expected = PoseSolver::new(&s).solve(&s, &rig.cameras, &second.0, None, &second.1, &cfg);
        {
            let mut used = pool.get(&s);
            used.solve(&s, &rig.cameras, &first.0, None, &first.1, &cfg);
        }
        let mut reused = pool.get(&s);
        let got = reused.solve(&s, &rig.cameras, &second.0, None, &second.1, &cfg);
        assert!(got.iterations > 1, "premise: the solve should take several steps");
        assert_eq!(got.qpos, expected.qpos);
        assert_eq!(got.cost.to_bits(), expected.cost.to_bits());
        // Setting the pose the data block already holds leaves it as a fresh computation would.
        s.set_pose(&mut reused.data, &first.1);
        let a = s.markers(&reused.data);
        s.set_pose(&mut reused.data, &first.1);
        let mut fresh = s.data();
        s.set_pose(&mut fresh, &first.1);
        assert_eq!(a, s.markers(&reused.data));
        assert_eq!(a, s.markers(&fresh));
        // A pose that differs in one joint only is computed afresh.
        let mut bent = first.1.clone();
        bent[s.joints[3].qpos] += 0.3;
        s.set_pose(&mut reused.data, &bent);
        s.set_pose(&mut fresh, &bent);
        assert_eq!(s.markers(&reused.data), s.markers(&fresh));
        assert_ne!(s.markers(&reused.data), a);
    }

    #[test]
    fn prior_holds_unobserved_joints() {
        let s = Subject::humanoid("paper15").unwrap();
        let rig = Rig::ring(2, 4.5, 2.0, Point3::new(0.0, 0.0, 1.0), 640, 480, 60f64.to_radians());
        let mut solver = PoseSolver::new(&s);
        let q = s.a_pose(0.0, 0.0, 0.3);
        // No observations at all: with a prior the solution is the prior's mean.
        let prior = Prior::diagonal(q.clone(), &vec![0.1; s.nv]);
        let mut start = q.clone();
        start[0] += 0.05;
        let sol = solver.solve(&s, &rig.cameras, &[], Some(&prior), &start, &SolverConfig::default());
        assert!((sol.qpos[0] - q[0]).abs() < 1e-6, "{}", sol.qpos[0] - q[0]);
    }
}
