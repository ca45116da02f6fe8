//! The visibility terms of the pose solver ([`SolverConfig::visibility`](super::SolverConfig::visibility)):
//! the likelihood's −ln v of every observed marker and −ln(1 − λ_D v) of every marker a camera
//! could see but did not, as extra least-squares terms on the limbs' dofs.
use super::{Observation, PoseSolver};
use crate::visibility::{Nearest, VisibilityModel};
use nalgebra::Point3;
use trellis_model::camera::Camera;
use trellis_model::subject::Subject;

impl PoseSolver {
    /// The visibility terms of [`SolverConfig::visibility`]: returns their cost and, with
    /// `want_normal`, adds them to the lower triangle of `h` and to `g` (after
    /// `marker_jacobians`, which also ran `mj_comPos`). Each term f(x) of a clearance x is
    /// linearised as a residual r with ½r² = f: g += f′ ∇x, H += (f′² / 2f) ∇x ∇xᵀ.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn visibility_terms(
        &mut self,
        subject: &Subject,
        cameras: &[Camera],
        obs: &[Observation],
        markers: &[Point3<f64>],
        vt: &VisibilityModel,
        want_normal: bool,
    ) -> f64 {
        let nv = subject.nv;
        let mut shapes = std::mem::take(&mut self.shape_buf);
        subject.shapes_into(&self.data, &mut shapes);
        let mut row = std::mem::take(&mut self.vis_row);
        row.clear();
        row.resize(nv, 0.0);
        let scale = 0.5 * vt.blur;
        let mut cost = 0.0;
        self.near.ensure(vt, &shapes, markers, &subject.marker_bodies, cameras);
        let seen_by = &mut self.seen_by;
        seen_by.clear();
        seen_by.resize(cameras.len() * markers.len(), false);
        obs.iter()
            .for_each(|o| seen_by[o.camera * markers.len() + o.marker] = true);
        for (c, cam) in cameras.iter().enumerate() {
            let centre = cam.centre();
            for (m, p) in markers.iter().enumerate() {
                let seen = seen_by[c * markers.len() + m];
                let body = subject.marker_bodies[m];
                // Nothing near the ray (or no ray): v is constant, the term too.
                let Some(Nearest {
                    witness: w,
                    part: i,
                    len,
                }) = vt.nearest_part_among(&shapes, self.near.parts(c, m).iter().copied(), p, body, cam)
                else {
                    continue;
                };
                let x = w.clearance / scale;
                let (phi, slope) = crate::visibility::normal_cdf_and_slope(x);
                if phi <= vt.floor {
                    cost += if seen {
                        -vt.floor.ln()
                    } else {
                        -(1.0 - vt.detect_prob * vt.floor).ln()
                    };
                    continue;
                }
                let dens = slope / scale;
                // f and df/d(clearance).
                let (f, df) = if seen {
                    (-phi.ln(), -dens / phi)
                } else {
                    let q = 1.0 - vt.detect_prob * phi;
                    (-q.ln(), vt.detect_prob * dens / q)
                };
                cost += f;
                if !want_normal || f <= 1e-12 {
                    continue;
                }
                let sh = &shapes[i];
                let point = [w.core.x, w.core.y, w.core.z];
                // SAFETY: model and data belong together; point_jac holds 3 × nv values; the
                // body id comes from the model's own geom table; jacr may be null.
                unsafe {
                    mujoco_rs::mujoco_c::mj_jac(
                        subject.model.ffi(),
                        self.data.ffi(),
                        self.point_jac.as_mut_ptr(),
                        std::ptr::null_mut(),
                        &point,
                        sh.body as i32,
                    )
                };
                // The segment's near end moves with the marker: P = start + s (centre − start),
                // and an own-part start p + k (centre − p)/|centre − p| also turns with the ray.
                let n = w.normal;
                let np = if sh.body == body {
                    let dir = (centre - p) / len;
                    let k = vt.own_skip / len;
                    (n - (n - dir * dir.dot(&n)) * k) * (1.0 - w.s)
                } else {
                    n * (1.0 - w.s)
                };
                let block = &self.jac[m * 3 * nv..(m + 1) * 3 * nv];
                let qj = &self.point_jac;
                for (d, r) in row.iter_mut().enumerate() {
                    // Limbs only: see `limb_dof`.
                    *r = if self.limb_dof[d] {
                        let dp = np.x * block[d] + np.y * block[nv + d] + np.z * block[2 * nv + d];
                        let dq = n.x * qj[d] + n.y * qj[nv + d] + n.z * qj[2 * nv + d];
                        dp - dq
                    } else {
                        0.0
                    };
                }
                let curv = df * df / (2.0 * f);
                for x in 0..nv {
                    if row[x] == 0.0 {
                        continue;
                    }
                    self.g[x] += df * row[x];
                    for y in 0..=x {
                        self.h[y * nv + x] += curv * row[x] * row[y];
                    }
                }
            }
        }
        self.shape_buf = shapes;
        self.vis_row = row;
        cost
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{projected, random_pose, rng};
    use super::super::{markers_at, PoseSolver, SolverConfig};
    use crate::visibility::VisibilityModel;
    use nalgebra::{Point3, Vector2};
    use trellis_model::rig::Rig;
    use trellis_model::subject::Subject;

    /// The visibility terms' gradient (with reprojection) against central differences of the
    /// cost, over random poses seen by a ring of cameras, where parts hide and half-hide markers;
    /// on the root and trunk the gradient must be reprojection's alone.
    #[test]
    fn visibility_terms_gradient_matches_finite_differences() {
        let s = Subject::humanoid("paper15").unwrap();
        let rig = Rig::ring(4, 4.5, 2.0, Point3::new(0.0, 0.0, 1.0), 640, 480, 60f64.to_radians());
        let cfg = SolverConfig {
            visibility: Some(VisibilityModel::default()),
            ..Default::default()
        };
        let mut solver = PoseSolver::new(&s);
        let mut r = rng(11);
        let (mut checked, mut worst) = (0, 0.0f64);
        for _ in 0..12 {
            let q = random_pose(&s, &mut r);
            let ms = markers_at(&s, &mut solver.data, &q);
            // Every other marker seen (1 px off), the rest missed: both kinds of term.
            let obs = projected(&rig.cameras, &ms, |c, m| (m + c) % 2 == 0, Vector2::new(1.0, -0.5));
            let cost = solver.linearise(&s, &rig.cameras, &obs, None, &q, &cfg, true).unwrap();
            let g = solver.g.clone();
            let plain = SolverConfig::default();
            let reproj = solver
                .linearise(&s, &rig.cameras, &obs, None, &q, &plain, true)
                .unwrap();
            assert!(cost > reproj, "no visibility term is active");
            let g_plain = solver.g.clone();
            let h = 1e-6;
            for dof in 0..s.nv {
                // The terms move the limbs only: the root's and trunk's gradient is reprojection's.
                if !solver.limb_dof[dof] {
                    assert!((g[dof] - g_plain[dof]).abs() < 1e-9, "dof {dof} is not a limb's");
                    continue;
                }
                let at = |sign: f64, solver: &mut PoseSolver| {
                    let mut dq = vec![0.0; s.nv];
                    dq[dof] = sign * h;
                    let mut x = q.clone();
                    s.integrate(&mut x, &dq);
                    solver.linearise(&s, &rig.cameras, &obs, None, &x, &cfg, false).unwrap()
                };
                let fd = (at(1.0, &mut solver) - at(-1.0, &mut solver)) / (2.0 * h);
                let err = (fd - g[dof]).abs() / (1.0 + g[dof].abs());
                // A step that moves the nearest part past another one makes the cost kinked
                // there; such dofs are rare and skipped, the rest must agree closely.
                let kinked = {
                    let c0 = solver.linearise(&s, &rig.cameras, &obs, None, &q, &cfg, false).unwrap();
                    let second = (at(1.0, &mut solver) + at(-1.0, &mut solver) - 2.0 * c0) / (h * h);
                    second.abs() > 1e7
                };
                if !kinked {
                    worst = worst.max(err);
                    checked += 1;
                }
            }
        }
        let limb = solver.limb_dof.iter().filter(|&&l| l).count();
        assert!(checked > 12 * limb * 9 / 10, "only {checked} dofs checked");
        assert!(worst < 1e-4, "worst relative gradient error {worst}");
    }

    /// The visibility terms of a solver that listed the parts near each ray at an earlier,
    /// nearby pose (or a far one) are bit for bit those of a fresh solver, which tests every
    /// part; checked to fail when the lists are never rebuilt.
    #[test]
    fn near_part_lists_change_no_visibility_term() {
        let s = Subject::humanoid("paper15").unwrap();
        let rig = Rig::ring(3, 4.5, 2.0, Point3::new(0.0, 0.0, 1.0), 640, 480, 60f64.to_radians());
        let cfg = SolverConfig {
            visibility: Some(VisibilityModel::default()),
            ..Default::default()
        };
        let mut reused = PoseSolver::new(&s);
        let mut r = rng(17);
        let (mut kept, mut rebuilt) = (0, 0);
        for _ in 0..10 {
            let base = random_pose(&s, &mut r);
            for step in [0.0, 0.005, 0.02, 0.3] {
                let mut q = base.clone();
                let dq: Vec<f64> = (0..s.nv).map(|_| (r() - 0.5) * 2.0 * step).collect();
                s.integrate(&mut q, &dq);
                s.clamp_to_limits(&mut q);
                let ms = markers_at(&s, &mut reused.data, &q);
                let obs = projected(&rig.cameras, &ms, |c, m| (m + c) % 3 != 0, Vector2::new(0.5, 0.5));
                let before = reused.near.built_at().to_vec();
                let cost = reused.linearise(&s, &rig.cameras, &obs, None, &q, &cfg, true).unwrap();
                if reused.near.built_at() == before {
                    kept += 1;
                } else {
                    rebuilt += 1;
                }
                let mut fresh = PoseSolver::new(&s);
                let expect = fresh.linearise(&s, &rig.cameras, &obs, None, &q, &cfg, true).unwrap();
                assert_eq!(cost.to_bits(), expect.to_bits());
                assert_eq!(reused.g, fresh.g);
                assert_eq!(reused.h, fresh.h);
            }
        }
        assert!(kept >= 10 && rebuilt >= 10, "kept {kept}, rebuilt {rebuilt}");
    }

    /// A marker that the association sees but the start pose hides behind a part swung in
    /// front of it is brought into view by the solve with the visibility terms (checked to
    /// fail without them: 1 of 10).
    #[test]
    fn visibility_solve_brings_a_seen_marker_into_view() {
        let s = Subject::humanoid("paper15").unwrap();
        let rig = Rig::ring(1, 4.5, 1.0, Point3::new(0.0, 0.0, 1.0), 640, 480, 60f64.to_radians());
        let mut solver = PoseSolver::new(&s);
        let vis = VisibilityModel::default();
        let mut r = rng(5);
        let (mut cases, mut fixed) = (0, 0);
        for _ in 0..400 {
            let truth = random_pose(&s, &mut r);
            let ms = markers_at(&s, &mut solver.data, &truth);
            let shapes = s.shapes(&solver.data);
            let v = |m: usize, c: usize, shapes: &[trellis_model::shapes::Shape], ms: &[Point3<f64>]| {
                vis.visibility(shapes, &ms[m], s.marker_bodies[m], &rig.cameras[c])
            };
            // A marker the truth shows camera 0 (v > 0.9) among the others it hides.
            let Some(target) = (0..s.n_markers()).find(|&m| v(m, 0, &shapes, &ms) > 0.9) else {
                continue;
            };
            // Start: the truth with the target's limb turned 40° somewhere it is hidden.
            let mut start = truth.clone();
            let mut hidden = false;
            for dof in 6..s.nv {
                for sign in [1.0, -1.0] {
                    let mut dq = vec![0.0; s.nv];
                    dq[dof] = sign * 40f64.to_radians();
                    let mut x = truth.clone();
                    s.integrate(&mut x, &dq);
                    s.clamp_to_limits(&mut x);
                    let mx = markers_at(&s, &mut solver.data, &x);
                    let sx = s.shapes(&solver.data);
                    // Hidden, and the target's own position barely moved (a part swung in front).
                    if v(target, 0, &sx, &mx) < 0.05 && (mx[target] - ms[target]).norm() < 0.01 {
                        start = x;
                        hidden = true;
                        break;
                    }
                }
                if hidden {
                    break;
                }
            }
            if !hidden {
                continue;
            }
            cases += 1;
            let seen = |_, m| m == target || (m < target && v(m, 0, &shapes, &ms) > 0.5);
            let obs = projected(&rig.cameras, &ms, seen, Vector2::zeros());
            let cfg = SolverConfig {
                visibility: Some(VisibilityModel::default()),
                ..Default::default()
            };
            let sol = solver.solve(&s, &rig.cameras, &obs, None, &start, &cfg);
            let m = markers_at(&s, &mut solver.data, &sol.qpos);
            let sh = s.shapes(&solver.data);
            if v(target, 0, &sh, &m) > 0.5 {
                fixed += 1;
            }
            if cases == 10 {
                break;
            }
        }
        assert!(cases >= 5, "only {cases} cases found");
        assert!(fixed * 10 >= cases * 8, "{fixed} of {cases} brought into view");
    }
}
