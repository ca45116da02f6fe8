//! Eq. 13, the score of a path: its parent's score, plus the log-likelihood of the frame at
//! the solved state — log p(z | Ω, x) + log P(Ω | x), Gaussian detections of the associated
//! markers, the missed ones' 1 − P_D and Poisson false alarms, uniform over each image — less
//! the motion prior's cost ½ δᵀ Λ δ at the solved state. Recovery candidates pay their own
//! margins on top ([`crate::config::RecoveryConfig`]: a fresh start's birth cost, a refresh's
//! cost, a re-acquired limb's jump). Also the posterior information each candidate carries.
use super::Context;
use crate::association::{log_gaussian, CameraAssociation, CameraPrediction, MAX_DETECT_PROB, MIN_FALSE_ALARMS};
use crate::solver::{PoseSolver, Prior};
use nalgebra::{DMatrix, Point2};
use trellis_model::subject::Subject;

/// What a detection costs (nats) when its marker does not project into its camera, or its
/// innovation covariance is singular: an association the pose cannot explain.
pub(super) const IMPOSSIBLE_COST: f64 = 1e9;
/// Smallest detection probability whose log is taken (ln of it ≈ −690 nats).
const MIN_DETECT_PROB: f64 = 1e-300;
/// Added to every diagonal entry of the posterior information, so a dof that no detection
/// constrains keeps a finite covariance (a std of 10 m or 10 rad).
const INFORMATION_FLOOR: f64 = 0.01;

/// log p(z | Ω, x) + log P(Ω | x) of `frame` under association `assoc`, given what each
/// camera is expected to see at x (`preds`, [`super::expected::Spread::None`]), up to a
/// constant the frame's associations share: per associated detection ln P_D + ln N(z; u, S),
/// per missed marker ln(1 − P_D), per false alarm ln(λ_FA / A) (A the image area in px²).
pub(super) fn log_likelihood(
    preds: &[CameraPrediction],
    frame: &[Vec<Point2<f64>>],
    assoc: &[CameraAssociation],
    areas: &[f64],
    false_alarms: f64,
) -> f64 {
    let mut ll = 0.0;
    for (c, (p, a)) in preds.iter().zip(assoc).enumerate() {
        let mut used = 0;
        for (m, d) in a.iter().enumerate() {
            let pd = p.pd[m].min(MAX_DETECT_PROB);
            match (d, p.uv[m]) {
                (Some(q), Some(u)) => {
                    let lg = log_gaussian(&(frame[c][*q] - u), &p.cov[m]).map_or(-IMPOSSIBLE_COST, |v| v.0);
                    ll += pd.max(MIN_DETECT_PROB).ln() + lg;
                    used += 1;
                }
                (Some(_), None) => ll -= IMPOSSIBLE_COST,
                (None, _) => ll += (1.0 - pd).ln(),
            }
        }
        ll += (frame[c].len() - used) as f64 * (false_alarms.max(MIN_FALSE_ALARMS) / areas[c]).ln();
    }
    ll
}

/// The prior's cost ½ δᵀ Λ δ at `q` (δ = q ⊖ mean), with the dofs `free` left out (δ = 0
/// there: a re-acquired limb's).
pub(super) fn prior_cost(subject: &Subject, prior: &Prior, q: &[f64], free: &[usize]) -> f64 {
    let mut d = vec![0.0; subject.nv];
    subject.difference(&prior.mean, q, &mut d);
    free.iter().for_each(|&k| d[k] = 0.0);
    prior.cost(&d)
}

/// Posterior information from the solver's (plus the predicted covariance's information
/// when the prior was not part of the solve), with [`INFORMATION_FLOOR`] on the diagonal.
/// Only survivors invert it, when they propose.
pub(super) fn posterior(nv: usize, information: Option<DMatrix<f64>>, pred: Option<&DMatrix<f64>>) -> DMatrix<f64> {
    let mut h = information.unwrap_or_else(|| DMatrix::zeros(nv, nv));
    if let Some(p) = pred.and_then(|p| p.clone().try_inverse()) {
        h += p;
    }
    for d in 0..nv {
        h[(d, d)] += INFORMATION_FLOOR;
    }
    h
}

impl Context {
    /// [`log_likelihood`] at `qpos` (leaves `solver.data` there).
    pub(super) fn log_likelihood(
        &self,
        solver: &mut PoseSolver,
        qpos: &[f64],
        frame: &[Vec<Point2<f64>>],
        assoc: &[CameraAssociation],
    ) -> f64 {
        let preds = self.predict_cameras(solver, qpos, super::expected::Spread::None);
        log_likelihood(&preds, frame, assoc, &self.areas, self.cfg.association.false_alarms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::association::{camera_costs, AssociationConfig};
    use nalgebra::Matrix2;

    /// Two cameras: three markers, one that does not project in camera 1.
    fn scene() -> (Vec<CameraPrediction>, Vec<Vec<Point2<f64>>>, [f64; 2]) {
        let preds = vec![
            CameraPrediction {
                uv: vec![
                    Some(Point2::new(10.0, 10.0)),
                    Some(Point2::new(30.0, 12.0)),
                    Some(Point2::new(50.0, 40.0)),
                ],
                pd: vec![0.9, 0.6, 0.3],
                cov: vec![
                    Matrix2::new(4.0, 1.0, 1.0, 3.0),
                    Matrix2::new(2.0, 0.0, 0.0, 2.0),
                    Matrix2::new(9.0, -2.0, -2.0, 5.0),
                ],
            },
            CameraPrediction {
                uv: vec![Some(Point2::new(5.0, 6.0)), None, Some(Point2::new(20.0, 22.0))],
                pd: vec![0.95, 0.0, 0.5],
                cov: vec![Matrix2::new(1.0, 0.0, 0.0, 1.0); 3],
            },
        ];
        let frame = vec![
            vec![Point2::new(11.0, 9.0), Point2::new(31.5, 13.0), Point2::new(70.0, 70.0)],
            vec![Point2::new(5.5, 6.5), Point2::new(19.0, 21.0)],
        ];
        (preds, frame, [640.0 * 480.0, 320.0 * 240.0])
    }

    /// ln N(z; u, S) written out: −½ rᵀ S⁻¹ r − ln(2π √det S), with the 2×2 inverse by hand.
    fn ln_normal(z: Point2<f64>, u: Point2<f64>, s: Matrix2<f64>) -> f64 {
        let (a, b, c, d) = (s[(0, 0)], s[(0, 1)], s[(1, 0)], s[(1, 1)]);
        let det = a * d - b * c;
        let (x, y) = (z.x - u.x, z.y - u.y);
        let m2 = (d * x * x - (b + c) * x * y + a * y * y) / det;
        -0.5 * m2 - (2.0 * std::f64::consts::PI * det.sqrt()).ln()
    }

    /// The likelihood against the Gaussian / missed / Poisson-false-alarm terms written out.
    #[test]
    fn log_likelihood_is_the_gaussian_and_poisson_terms() {
        let (p, frame, areas) = scene();
        let fa = 1.5;
        // Camera 0: marker 0 → detection 0, marker 1 → 1, marker 2 missed, detection 2 a false
        // alarm; camera 1: marker 0 → 0, marker 2 → 1.
        let assoc = vec![vec![Some(0), Some(1), None], vec![Some(0), None, Some(1)]];
        let expect = 0.9f64.ln()
            + ln_normal(frame[0][0], p[0].uv[0].unwrap(), p[0].cov[0])
            + 0.6f64.ln()
            + ln_normal(frame[0][1], p[0].uv[1].unwrap(), p[0].cov[1])
            + (1.0 - 0.3f64).ln()
            + (fa / areas[0]).ln()
            + 0.95f64.ln()
            + ln_normal(frame[1][0], p[1].uv[0].unwrap(), p[1].cov[0])
            + (1.0f64 - 0.0).ln()
            + 0.5f64.ln()
            + ln_normal(frame[1][1], p[1].uv[2].unwrap(), p[1].cov[2]);
        let got = log_likelihood(&p, &frame, &assoc, &areas, fa);
        assert!((got - expect).abs() < 1e-9, "{got} vs {expect}");
        // Everything a false alarm, every marker missed.
        let none = vec![vec![None; 3]; 2];
        let expect = (0.1f64.ln() + 0.4f64.ln() + 0.7f64.ln() + 3.0 * (fa / areas[0]).ln())
            + (0.05f64.ln() + 0.5f64.ln() + 2.0 * (fa / areas[1]).ln());
        assert!((log_likelihood(&p, &frame, &none, &areas, fa) - expect).abs() < 1e-9);
        // A detection given to a marker that does not project is impossible.
        let bad = vec![vec![None; 3], vec![None, Some(0), None]];
        assert!(log_likelihood(&p, &frame, &bad, &areas, fa) < -1e8);
    }

    /// The association's costs and the likelihood agree: the cost difference of two
    /// associations of a camera is minus their likelihood difference.
    #[test]
    fn association_costs_are_minus_the_likelihood_up_to_a_constant() {
        let (p, frame, areas) = scene();
        let cfg = AssociationConfig {
            false_alarms: 0.7,
            gate: f64::INFINITY,
        };
        let costs = camera_costs(&p[0], &frame[0], areas[0], &cfg);
        let q = frame[0].len();
        let cost = |a: &CameraAssociation| -> f64 {
            a.iter()
                .enumerate()
                .map(|(m, d)| costs.get(m, d.unwrap_or(q + m)))
                .sum()
        };
        let ll = |a: &CameraAssociation| {
            log_likelihood(
                &p[..1],
                &frame[..1],
                std::slice::from_ref(a),
                &areas[..1],
                cfg.false_alarms,
            )
        };
        let base = vec![None, None, None];
        for a in [
            vec![Some(0), Some(1), None],
            vec![Some(1), None, Some(2)],
            vec![None, Some(0), Some(2)],
        ] {
            let d_cost = cost(&a) - cost(&base);
            let d_ll = ll(&a) - ll(&base);
            assert!((d_cost + d_ll).abs() < 1e-9, "{a:?}: {d_cost} vs {d_ll}");
        }
    }

    /// The prior's cost is ½ δᵀΛδ of the tangent deviation, the free dofs left out; the
    /// posterior floors the information's diagonal and adds the prediction's information.
    #[test]
    fn prior_cost_and_posterior_floor() {
        let s = Subject::humanoid("paper15").unwrap();
        let mean = s.a_pose(0.0, 0.0, 0.0);
        let std: Vec<f64> = (0..s.nv).map(|d| 0.1 + 0.01 * d as f64).collect();
        let prior = Prior::diagonal(mean.clone(), &std);
        let mut q = mean.clone();
        q[0] += 0.2;
        let knee = s.joint("l_elbow").unwrap();
        q[knee.qpos] += 0.3;
        let expect = 0.5 * (0.2f64 / std[0]).powi(2) + 0.5 * (0.3 / std[knee.dof]).powi(2);
        assert!((prior_cost(&s, &prior, &q, &[]) - expect).abs() < 1e-9);
        let without_knee = 0.5 * (0.2f64 / std[0]).powi(2);
        assert!((prior_cost(&s, &prior, &q, &[knee.dof]) - without_knee).abs() < 1e-9);
        let pred = DMatrix::from_diagonal_element(3, 3, 0.25);
        let h = posterior(3, Some(DMatrix::from_diagonal_element(3, 3, 2.0)), Some(&pred));
        assert!((h - DMatrix::from_diagonal_element(3, 3, 2.0 + 4.0 + INFORMATION_FLOOR)).amax() < 1e-12);
        assert_eq!(
            posterior(2, None, None),
            DMatrix::from_diagonal_element(2, 2, INFORMATION_FLOOR)
        );
    }
}
