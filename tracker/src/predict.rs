//! Predictors of the next state from a hypothesis's past states (paper §3: the baseline is
//! constant velocity in joint space), and the prediction's uncertainty: the process noise Q of
//! the constant-velocity model ([`MotionConfig`], [`ProcessNoise`]), the predicted covariance
//! P_pred = P_post + Q and the Gaussian motion prior built from it. A trait, so a better
//! motion model can be swapped in.
use crate::solver::Prior;
use nalgebra::DMatrix;
use trellis_model::subject::Subject;

/// Predicts the next state of a path.
pub trait Predictor: Send + Sync {
    /// Predicts the state at frame k from the state at k-1 (`last`) and the path's velocity
    /// there (tangent per frame; absent on a path's first frame). Writes into `out` (nq values).
    fn predict(&self, subject: &Subject, last: &[f64], velocity: Option<&[f64]>, out: &mut [f64]);
}

/// x̂_k = x_{k-1} ⊕ α v_{k-1}, v_{k-1} = x_{k-1} ⊖ x_{k-2}: constant velocity in the tangent space of qpos,
/// with the velocity scaled by `damping` α ∈ [0, 1] (1 = pure constant velocity) and each
/// step capped at what a human can do in one frame, so one bad solve cannot fling the
/// prediction (and every later one) out of the capture volume.
#[derive(Clone, Copy, Debug)]
pub struct ConstantVelocity {
    /// α: the fraction of the last velocity carried into the next frame.
    pub damping: f64,
    /// Largest root translation per frame (m).
    pub max_linear_step: f64,
    /// Largest rotation per frame of the root or a joint (rad).
    pub max_angular_step: f64,
}

/// Fastest root translation the predictor extrapolates (m/s), beyond a dancer's peaks.
pub const MAX_LINEAR_SPEED: f64 = 6.0;
/// Fastest rotation of the root or a joint the predictor extrapolates (rad/s).
pub const MAX_ANGULAR_SPEED: f64 = 25.0;

impl ConstantVelocity {
    /// Caps for a frame interval `dt` (s): [`MAX_LINEAR_SPEED`] and [`MAX_ANGULAR_SPEED`].
    pub fn for_interval(dt: f64) -> ConstantVelocity {
        ConstantVelocity {
            damping: 1.0,
            max_linear_step: MAX_LINEAR_SPEED * dt,
            max_angular_step: MAX_ANGULAR_SPEED * dt,
        }
    }
}

impl Default for ConstantVelocity {
    fn default() -> Self {
        ConstantVelocity::for_interval(0.04)
    }
}

impl Predictor for ConstantVelocity {
    fn predict(&self, subject: &Subject, last: &[f64], velocity: Option<&[f64]>, out: &mut [f64]) {
        out.copy_from_slice(last);
        if let Some(v) = velocity {
            let mut v = v.to_vec();
            for (d, x) in v.iter_mut().enumerate() {
                let cap = if d < 3 {
                    self.max_linear_step
                } else {
                    self.max_angular_step
                };
                *x = (*x * self.damping).clamp(-cap, cap);
            }
            subject.integrate(out, &v);
            subject.clamp_to_limits(out);
        }
    }
}

/// How the tracker models and uses the prediction's uncertainty: the constant-velocity
/// model's process noise (an unmodelled acceleration over one frame, x = a·dt²/2, combined
/// with a floor for the state's own uncertainty) and the two switches that use it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionConfig {
    /// Unmodelled linear acceleration of the root (m/s²).
    pub accel_linear: f64,
    /// Unmodelled angular acceleration of the root and the joints (rad/s²).
    pub accel_angular: f64,
    /// Floor of the root position's prediction std (m).
    pub floor_linear: f64,
    /// Floor of the rotations' prediction std (rad).
    pub floor_angular: f64,
    /// Hold joints near the prediction with the Gaussian motion prior in the solve and the
    /// score (the paper: the likelihood alone).
    pub prior: bool,
    /// Add the projected prediction uncertainty J P_pred Jᵀ to Σ in the association (the
    /// paper: Σ alone).
    pub prediction_covariance: bool,
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig {
            accel_linear: 15.0,
            accel_angular: 60.0,
            floor_linear: 0.01,
            floor_angular: 0.05,
            prior: true,
            prediction_covariance: true,
        }
    }
}

/// The process noise Q of the constant-velocity model at one frame interval: a std per
/// tangent dof (root position, then root rotation and joints), the same for every path.
#[derive(Clone, Debug, PartialEq)]
pub struct ProcessNoise {
    std: Vec<f64>,
}

impl ProcessNoise {
    /// Q for a frame interval `dt` (s) and `nv` tangent dofs: per dof the floor and the
    /// displacement a·dt²/2 of the unmodelled acceleration, added in quadrature.
    pub fn new(cfg: &MotionConfig, dt: f64, nv: usize) -> ProcessNoise {
        let h = 0.5 * dt * dt;
        let lin = cfg.floor_linear.hypot(cfg.accel_linear * h);
        let ang = cfg.floor_angular.hypot(cfg.accel_angular * h);
        ProcessNoise {
            std: (0..nv).map(|d| if d < 3 { lin } else { ang }).collect(),
        }
    }

    /// Std of the prediction per tangent dof (m for the root position, rad otherwise).
    pub fn std(&self) -> &[f64] {
        &self.std
    }

    /// P_pred = P_post + Q: the covariance of a prediction from a state whose posterior
    /// information is `info` (P_post = 0 when it is unknown or not positive definite).
    pub fn predicted_covariance(&self, info: Option<&DMatrix<f64>>) -> DMatrix<f64> {
        let nv = self.std.len();
        let mut p = info
            .cloned()
            .and_then(|h| h.cholesky())
            .map_or_else(|| DMatrix::zeros(nv, nv), |l| l.inverse());
        for (d, q) in self.std.iter().enumerate() {
            p[(d, d)] += q * q;
        }
        p
    }

    /// The Gaussian motion prior around `pred` with covariance `p_pred` (Q alone if `p_pred`
    /// is not positive definite).
    pub fn motion_prior(&self, pred: &[f64], p_pred: &DMatrix<f64>) -> Prior {
        Prior::from_covariance(pred.to_vec(), p_pred).unwrap_or_else(|| Prior::diagonal(pred.to_vec(), &self.std))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The floor dominates at high frame rates and the acceleration at low ones; root position
    /// and rotations get their own.
    #[test]
    fn process_noise_is_the_floor_and_the_unmodelled_acceleration_in_quadrature() {
        let cfg = MotionConfig::default();
        let fast = ProcessNoise::new(&cfg, 1e-4, 9);
        assert!((fast.std()[0] - cfg.floor_linear).abs() < 1e-9);
        assert!((fast.std()[5] - cfg.floor_angular).abs() < 1e-9);
        let slow = ProcessNoise::new(&cfg, 1.0, 9);
        // a·dt²/2 against a floor 1/750 (linear) and 1/600 (angular) of it.
        assert!((slow.std()[2] / (0.5 * cfg.accel_linear) - 1.0).abs() < 1e-5);
        assert!((slow.std()[8] / (0.5 * cfg.accel_angular) - 1.0).abs() < 1e-5);
        assert_eq!(slow.std().len(), 9);
    }

    /// P_pred = P_post + Q: the inverse of the posterior information plus Q's variances, and
    /// Q alone for an unknown or indefinite posterior.
    #[test]
    fn predicted_covariance_adds_the_process_noise_to_the_posterior() {
        let noise = ProcessNoise::new(&MotionConfig::default(), 0.04, 3);
        let q2: Vec<f64> = noise.std().iter().map(|s| s * s).collect();
        let b = DMatrix::from_fn(3, 3, |i, j| ((2 * i + j) as f64).cos());
        let cov = &b * b.transpose() + DMatrix::identity(3, 3) * 0.2;
        let info = cov.clone().try_inverse().unwrap();
        let p = noise.predicted_covariance(Some(&info));
        for i in 0..3 {
            for j in 0..3 {
                let q = if i == j { q2[i] } else { 0.0 };
                assert!((p[(i, j)] - cov[(i, j)] - q).abs() < 1e-9, "({i}, {j})");
            }
        }
        let none = noise.predicted_covariance(None);
        assert_eq!(none, DMatrix::from_diagonal(&nalgebra::DVector::from_vec(q2.clone())));
        let indefinite = -info;
        assert_eq!(noise.predicted_covariance(Some(&indefinite)), none);
        // An indefinite P_pred falls back to Q in the prior.
        let prior = noise.motion_prior(&[0.0; 3], &(-cov));
        assert!((prior.information()[(1, 1)] - 1.0 / q2[1]).abs() < 1e-6);
    }
}
