//! What the cameras are expected to see at a pose (the measurement model every stage shares):
//! per camera and marker, where it projects, its detection probability P_D = λ_D · v (the
//! soft visibility, blurred further by the marker's own position uncertainty) and the
//! innovation covariance S = Σ + J_proj C J_projᵀ of its detection, C the marker's 3D
//! covariance given by a [`Spread`]: none (the likelihood), isotropic (the wide-gate
//! refinement), the state's covariance projected through the marker Jacobians (the
//! association from a prediction), or one limb's (limb re-acquisition).
use super::Context;
use crate::association::CameraPrediction;
use crate::solver::PoseSolver;
use crate::visibility::PartsFromCamera;
use nalgebra::{DMatrix, Matrix2, Matrix3};

/// The prediction uncertainty added to Σ in the association.
#[derive(Clone, Copy)]
pub(super) enum Spread<'a> {
    /// Σ alone (the likelihood of a solved pose).
    None,
    /// The same 3D std (m) for every marker.
    Isotropic(f64),
    /// A covariance of the state's tangent (nv × nv), projected through the marker Jacobians.
    State(&'a DMatrix<f64>),
    /// `spread` (m) for the markers of one limb, `still` (m) for the others.
    Limb {
        markers: &'a [usize],
        spread: f64,
        still: f64,
    },
}

impl Context {
    /// What each camera is expected to see at `qpos`, with the innovation covariance
    /// S = Σ + (projected prediction uncertainty) given by `spread`. Leaves `solver.data` at
    /// `qpos`.
    pub(super) fn predict_cameras(
        &self,
        solver: &mut PoseSolver,
        qpos: &[f64],
        spread: Spread,
    ) -> Vec<CameraPrediction> {
        let s = &self.subject;
        s.set_pose(&mut solver.data, qpos);
        if let Spread::State(_) = spread {
            s.marker_jacobians(&mut solver.data, &mut solver.jac);
        }
        let markers = s.markers(&solver.data);
        let shapes = s.shapes(&solver.data);
        let sigma2 = self.cfg.solver.sigma_px * self.cfg.solver.sigma_px;
        let vis = &self.cfg.visibility;
        let nv = s.nv;
        // Per marker, the 3×3 covariance of its predicted position: the spread's, plus how far
        // the body model itself may put it (before and after the shape fit).
        let body = Matrix3::identity() * (self.body_sd_m * self.body_sd_m);
        let marker_cov: Vec<Matrix3<f64>> = (0..markers.len())
            .map(|m| {
                body + match spread {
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
                }
            })
            .collect();
        self.rig
            .cameras
            .iter()
            .map(|cam| {
                let n = markers.len();
                let seen = PartsFromCamera::new(&shapes, cam);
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
                                vis.detect_prob
                                    * vis.visibility_uncertain_from(
                                        &shapes,
                                        Some(&seen),
                                        x,
                                        s.marker_bodies[m],
                                        cam,
                                        sd,
                                    ),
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
                if p.make_finite() > 0 {
                    self.unpredictable.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
                p
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mht::testutil::{standing, tracked};
    use nalgebra::{DMatrix, Matrix3xX};

    /// The projected state covariance (computed over each marker's chain of dofs only) against
    /// the dense J_proj (J P Jᵀ + s² I) J_projᵀ with the full marker Jacobian and the body
    /// model's spread s; Σ + J_proj s² I J_projᵀ without a state spread; and P_D = λ_D · v of
    /// the visibility blurred by the body's spread.
    #[test]
    fn state_spread_is_the_dense_projected_covariance() {
        let (q, _) = standing();
        let mut t = tracked(&standing().1, 1);
        t.ctx.body_sd_m = 0.012;
        let ctx = &t.ctx;
        let body = Matrix3::identity() * 0.012f64.powi(2);
        let s = &ctx.subject;
        let nv = s.nv;
        let b = DMatrix::from_fn(nv, nv, |i, j| ((3 * i + 7 * j) as f64 * 0.37).sin() * 0.05);
        let p = &b * b.transpose() + DMatrix::identity(nv, nv) * 1e-4;
        let mut solver = ctx.pool.get(s);
        let with = ctx.predict_cameras(&mut solver, &q, Spread::State(&p));
        let plain = ctx.predict_cameras(&mut solver, &q, Spread::None);
        let mut d = s.data();
        s.set_pose(&mut d, &q);
        let mut jac = vec![0.0; 3 * nv * s.n_markers()];
        s.marker_jacobians(&mut d, &mut jac);
        let markers = s.markers(&d);
        let shapes = s.shapes(&d);
        let sigma2 = ctx.cfg.solver.sigma_px.powi(2);
        let mut checked = 0;
        for (c, cam) in ctx.rig.cameras.iter().enumerate() {
            for (m, x) in markers.iter().enumerate() {
                let Some((_, jp)) = cam.project_with_jacobian(x) else {
                    continue;
                };
                let jm = Matrix3xX::from_fn(nv, |r, k| jac[m * 3 * nv + r * nv + k]);
                let c3 = &jm * &p * jm.transpose() + body;
                let expect = Matrix2::identity() * sigma2 + jp * c3 * jp.transpose();
                let got = with[c].cov[m];
                assert!((got - expect).amax() < 1e-9 * expect.amax(), "camera {c}, marker {m}");
                let expect_plain = Matrix2::identity() * sigma2 + jp * body * jp.transpose();
                assert!((plain[c].cov[m] - expect_plain).amax() < 1e-9 * expect_plain.amax());
                let v = ctx
                    .cfg
                    .visibility
                    .visibility_uncertain(&shapes, x, s.marker_bodies[m], cam, 0.012);
                assert!((plain[c].pd[m] - ctx.cfg.visibility.detect_prob * v).abs() < 1e-12);
                checked += 1;
            }
        }
        assert_eq!(checked, 2 * s.n_markers(), "every marker projects in both cameras");
    }
}
