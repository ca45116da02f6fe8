//! Predictors of the next state from a hypothesis's past states (paper §3: the baseline is
//! constant velocity in joint space). A trait, so a better motion model can be swapped in.
use trellis_model::subject::Subject;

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
    pub damping: f64,
    /// Largest root translation per frame (m).
    pub max_linear_step: f64,
    /// Largest rotation per frame of the root or a joint (rad).
    pub max_angular_step: f64,
}

impl ConstantVelocity {
    /// Caps for a frame interval `dt`: 6 m/s and 25 rad/s, beyond a dancer's peaks.
    pub fn for_interval(dt: f64) -> ConstantVelocity {
        ConstantVelocity {
            damping: 1.0,
            max_linear_step: 6.0 * dt,
            max_angular_step: 25.0 * dt,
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
