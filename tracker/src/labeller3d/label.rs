//! Gated Hungarian assignment of a frame's 3D points to the skeleton's markers.
//!
//! Rows are markers, columns the points plus one "missed" column per marker. A point p may
//! take marker m when its Mahalanobis distance d² = Δᵀ S⁻¹ Δ, with S = Σ_m + Σ_p + s² I (the
//! marker's predicted covariance, the point's triangulation covariance and the model's
//! marker-placement error s), is within the χ² gate. It costs its negative log-likelihood
//! d² + ln det S, and a missed marker costs the same for every marker: the gate plus the
//! largest ln det S₀ (S₀ = Σ_m + s² I), so that each marker's whole gate stays open while two
//! markers competing for one point are decided by likelihood — a tightly predicted marker
//! close by beats a loosely predicted one whose Mahalanobis distance is smaller (a
//! Mahalanobis cost alone favours the vaguest prediction). Costs are offset by the smallest
//! ln det S₀ to stay non-negative; every marker takes one column, so offsets do not change
//! the optimum. Points no marker takes are ghosts (or markers the skeleton does not expect)
//! and stay unlabelled.
use crate::assign::{self, CostMatrix};
use crate::reconstruct::Point3d;
use nalgebra::{Matrix3, Point3};

/// Where the skeleton puts its markers, with each position's covariance (m²).
#[derive(Clone, Debug)]
pub struct Predicted {
    /// World positions (m), one per marker.
    pub positions: Vec<Point3<f64>>,
    /// Their covariances (m²).
    pub cov: Vec<Matrix3<f64>>,
}

impl Predicted {
    /// The same isotropic spread `std` (m) for every marker (start-up, re-acquisition).
    pub fn isotropic(positions: Vec<Point3<f64>>, std: f64) -> Predicted {
        let cov = vec![Matrix3::identity() * (std * std); positions.len()];
        Predicted { positions, cov }
    }
}

/// One labelling of the points.
#[derive(Clone, Debug, PartialEq)]
pub struct Labelling {
    /// Per marker, the index of its point (`None`: missed).
    pub point_of: Vec<Option<usize>>,
    /// The assignment's cost (see the module doc).
    pub cost: f64,
}

impl Labelling {
    /// Markers that took a point.
    pub fn labelled(&self) -> usize {
        self.point_of.iter().flatten().count()
    }

    /// Every marker missed, at `gate` each.
    pub fn none(markers: usize, gate: f64) -> Labelling {
        Labelling {
            point_of: vec![None; markers],
            cost: gate * markers as f64,
        }
    }
}

/// The gated Hungarian labelling of `points` by the markers `pred`, with placement error
/// `model_std` (m) and the χ² gate `gate` (3 dof).
pub fn label(pred: &Predicted, points: &[Point3d], model_std: f64, gate: f64) -> Labelling {
    let n = pred.positions.len();
    let p = points.len();
    if n == 0 {
        return Labelling {
            point_of: Vec::new(),
            cost: 0.0,
        };
    }
    let s2 = model_std * model_std;
    let s0: Vec<Matrix3<f64>> = pred.cov.iter().map(|c| c + Matrix3::identity() * s2).collect();
    let ln_det = |s: &Matrix3<f64>| s.determinant().max(1e-300).ln();
    let (lo, hi) = s0
        .iter()
        .map(ln_det)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    let mut costs = CostMatrix::filled(n, p + n, f64::INFINITY);
    for (m, s0) in s0.iter().enumerate() {
        for (j, pt) in points.iter().enumerate() {
            let s = s0 + pt.cov;
            let delta = pt.position - pred.positions[m];
            // λ_max(S) ≤ trace(S): a point outside the gate's bounding sphere is skipped
            // before S is inverted.
            if delta.norm_squared() > gate * s.trace() {
                continue;
            }
            let Some(inv) = s.try_inverse() else { continue };
            let d2 = delta.dot(&(inv * delta));
            if d2 <= gate {
                costs.set(m, j, d2 + (ln_det(&s) - lo).max(0.0));
            }
        }
        costs.set(m, p + m, gate + hi - lo);
    }
    match assign::solve(&costs) {
        Some(sol) => Labelling {
            point_of: sol
                .assignment
                .row_to_col
                .iter()
                .map(|&c| (c < p).then_some(c))
                .collect(),
            cost: sol.assignment.cost,
        },
        // Cannot happen (every marker has its missed column).
        None => Labelling::none(n, gate),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(x: f64, y: f64, z: f64) -> Point3d {
        Point3d {
            position: Point3::new(x, y, z),
            rays: vec![(0, 0), (1, 0)],
            rms_px: 0.0,
            cov: Matrix3::identity() * 1e-6,
        }
    }

    /// Each marker takes its nearest point one-to-one, a point outside every gate is left
    /// unlabelled, and a marker with nothing in its gate is missed.
    #[test]
    fn markers_take_their_points_and_ghosts_stay_unlabelled() {
        let pred = Predicted::isotropic(
            vec![
                Point3::new(0.0, 0.0, 1.0),
                Point3::new(0.1, 0.0, 1.0),
                Point3::new(2.0, 0.0, 1.0),
            ],
            0.01,
        );
        let pts = vec![point(0.105, 0.0, 1.0), point(0.5, 0.5, 1.0), point(0.004, 0.0, 1.0)];
        let l = label(&pred, &pts, 0.005, 16.0);
        assert_eq!(l.point_of, vec![Some(2), Some(0), None]);
        assert_eq!(l.labelled(), 2);
    }

    /// Two markers competing for one point: the one it is likelier under takes it, even
    /// though the other marker's Mahalanobis distance is smaller (its spread is wider).
    #[test]
    fn competing_markers_are_decided_by_likelihood() {
        let pred = Predicted {
            positions: vec![Point3::new(0.0, 0.0, 1.0), Point3::new(0.03, 0.0, 1.0)],
            cov: vec![
                Matrix3::identity() * 0.01f64.powi(2),
                Matrix3::identity() * 0.2f64.powi(2),
            ],
        };
        let pts = vec![point(0.012, 0.0, 1.0)];
        let l = label(&pred, &pts, 0.0, 16.0);
        assert_eq!(l.point_of, vec![Some(0), None]);
    }
}
