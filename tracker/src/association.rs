//! Association (paper §3, steps 3–4): the J most likely joint associations of one frame's
//! detections with a hypothesis's predicted markers.
//!
//! Per camera the cost matrix is rectangular: rows are the N markers, columns the Q detections
//! followed by N "missed" columns, one per marker (docs/tracker.md, step 3). Every detection is a false
//! alarm by default, so assigning marker r to detection q costs
//! `-ln(P_D(r) g(z_q; u_r, S_r)) + ln(λ_FA / A)`, leaving r unseen costs `-ln(1 - P_D(r))`,
//! and every other missed column and every pair outside the χ² gate is forbidden. Each
//! association is then exactly one assignment — the square form of the paper lets dummy rows
//! and columns permute and returns the same association many times — and the sum of costs is
//! -ln f(Ω) up to a constant shared by all associations of the frame. Cameras are independent
//! given the state, so the J best joint associations come from a priority-queue merge of the
//! per-camera k-best lists.
use crate::assign::{k_best, k_best_combinations, CostMatrix};
use nalgebra::{Matrix2, Point2};

/// What a hypothesis predicts one camera sees: per marker, where it projects, how likely it is
/// detected and the innovation covariance of its detection.
#[derive(Clone, Debug, Default)]
pub struct CameraPrediction {
    /// Per marker, its projection (px; `None` behind the camera).
    pub uv: Vec<Option<Point2<f64>>>,
    /// Per marker, the probability P_D = λ_D · v that it is detected.
    pub pd: Vec<f64>,
    /// Per marker, the innovation covariance S of its detection (px²).
    pub cov: Vec<Matrix2<f64>>,
}

impl CameraPrediction {
    /// Makes every marker whose projection, P_D or covariance is not finite (a pose solved to
    /// NaN, a degenerate Jacobian) unpredictable — not projected, P_D = 0, S = I — so no NaN
    /// reaches a cost matrix; returns how many markers it changed.
    pub fn make_finite(&mut self) -> usize {
        let mut changed = 0;
        for m in 0..self.pd.len() {
            let uv_ok = self.uv[m].is_none_or(|u| u.x.is_finite() && u.y.is_finite());
            if !(uv_ok && self.pd[m].is_finite() && self.cov[m].iter().all(|v| v.is_finite())) {
                self.uv[m] = None;
                self.pd[m] = 0.0;
                self.cov[m] = Matrix2::identity();
                changed += 1;
            }
        }
        changed
    }
}

/// Largest detection probability used (a marker is never certain to be seen).
pub const MAX_DETECT_PROB: f64 = 1.0 - 1e-12;
/// Smallest false-alarm rate used (false alarms per camera-frame), so a detection can always
/// be one.
pub const MIN_FALSE_ALARMS: f64 = 1e-12;

/// The association's model of the clutter and its gate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AssociationConfig {
    /// λ_FA: expected false alarms per camera-frame.
    pub false_alarms: f64,
    /// χ² gate on the Mahalanobis distance² (2 dof).
    pub gate: f64,
}

impl Default for AssociationConfig {
    fn default() -> Self {
        // χ²₂ at 99.97%: a true detection falls outside the gate once in ~3,000.
        AssociationConfig {
            false_alarms: 1.0,
            gate: 16.0,
        }
    }
}

/// One camera's association: for each marker, the detection it made (or `None`, missed).
pub type CameraAssociation = Vec<Option<usize>>;

/// A joint association over all cameras with its cost (−log-likelihood up to a constant).
#[derive(Clone, Debug, PartialEq)]
pub struct JointAssociation {
    /// −log-likelihood up to the frame's shared constant (nats).
    pub cost: f64,
    /// Per camera, the marker → detection map.
    pub cameras: Vec<CameraAssociation>,
}

/// log of the normalised 2D Gaussian density of a residual `r` under covariance `s`.
pub fn log_gaussian(r: &nalgebra::Vector2<f64>, s: &Matrix2<f64>) -> Option<(f64, f64)> {
    let det = s.determinant();
    let inv = s.try_inverse()?;
    let d2 = (r.transpose() * inv * r)[0];
    Some((-0.5 * d2 - (std::f64::consts::TAU * det.sqrt()).ln(), d2))
}

/// The N × (Q + N) cost matrix of one camera.
pub fn camera_costs(
    pred: &CameraPrediction,
    detections: &[Point2<f64>],
    area: f64,
    cfg: &AssociationConfig,
) -> CostMatrix {
    let n = pred.pd.len();
    let q = detections.len();
    let cols = q + n;
    let ln_fa_density = (cfg.false_alarms.max(MIN_FALSE_ALARMS) / area).ln();
    let mut data = vec![f64::INFINITY; n * cols];
    for r in 0..n {
        // A non-finite prediction is a marker not expected (as `CameraPrediction::make_finite`
        // makes it).
        let finite_uv = pred.uv[r].is_none_or(|u| u.x.is_finite() && u.y.is_finite());
        let pd = if finite_uv && pred.pd[r].is_finite() && pred.cov[r].iter().all(|v| v.is_finite()) {
            pred.pd[r].clamp(0.0, MAX_DETECT_PROB)
        } else {
            0.0
        };
        data[r * cols + q + r] = -(1.0 - pd).ln();
        let Some(u) = pred.uv[r] else { continue };
        if pd <= 0.0 {
            continue;
        }
        // S⁻¹ and ln det S once per marker, not per detection; the gate bounds each
        // coordinate of the residual (|r_x| ≤ √(gate S_xx)) before the quadratic form.
        let s = &pred.cov[r];
        let Some(inv) = s.try_inverse() else { continue };
        let base = -pd.ln() + (std::f64::consts::TAU * s.determinant().sqrt()).ln() + ln_fa_density;
        if !base.is_finite() {
            continue;
        }
        let (bx, by) = ((cfg.gate * s[(0, 0)]).sqrt(), (cfg.gate * s[(1, 1)]).sqrt());
        for (j, z) in detections.iter().enumerate() {
            let d = z - u;
            if d.x.abs() > bx || d.y.abs() > by {
                continue;
            }
            let d2 = d.dot(&(inv * d));
            // NaN fails the test: a pair the model cannot score is forbidden.
            if d2 <= cfg.gate {
                data[r * cols + j] = base + 0.5 * d2;
            }
        }
    }
    CostMatrix::new(n, cols, data)
}

/// The `j` best joint associations of a frame, cheapest first.
pub fn best_associations(
    preds: &[CameraPrediction],
    frame: &[Vec<Point2<f64>>],
    areas: &[f64],
    cfg: &AssociationConfig,
    j: usize,
) -> Vec<JointAssociation> {
    let per_camera: Vec<Vec<(f64, CameraAssociation)>> = preds
        .iter()
        .zip(frame)
        .zip(areas)
        .map(|((p, dets), &a)| {
            let q = dets.len();
            k_best(&camera_costs(p, dets, a, cfg), j)
                .into_iter()
                .map(|asg| (asg.cost, asg.row_to_col.iter().map(|&c| (c < q).then_some(c)).collect()))
                .collect()
        })
        .collect();
    let lists: Vec<Vec<f64>> = per_camera.iter().map(|l| l.iter().map(|(c, _)| *c).collect()).collect();
    k_best_combinations(&lists, j)
        .into_iter()
        .map(|(cost, idx)| JointAssociation {
            cost,
            cameras: idx
                .iter()
                .enumerate()
                .map(|(c, &i)| per_camera[c][i].1.clone())
                .collect(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force: every injective partial map marker → detection, scored directly as a
    /// log-likelihood (not through the cost matrix).
    fn brute(
        pred: &CameraPrediction,
        dets: &[Point2<f64>],
        area: f64,
        cfg: &AssociationConfig,
    ) -> Vec<(f64, CameraAssociation)> {
        let n = pred.pd.len();
        let mut out = Vec::new();
        let mut cur = vec![None; n];
        fn rec(
            r: usize,
            cur: &mut Vec<Option<usize>>,
            out: &mut Vec<(f64, CameraAssociation)>,
            pred: &CameraPrediction,
            dets: &[Point2<f64>],
            area: f64,
            cfg: &AssociationConfig,
        ) {
            if r == cur.len() {
                // log f = Σ_assigned ln(P_D g) + Σ_missed ln(1 - P_D) + n_FA ln(λ/A) (+ const)
                let mut ll = 0.0;
                let mut used = 0;
                for (m, a) in cur.iter().enumerate() {
                    match a {
                        Some(q) => {
                            let (lg, d2) = log_gaussian(&(dets[*q] - pred.uv[m].unwrap()), &pred.cov[m]).unwrap();
                            if d2 > cfg.gate {
                                return;
                            }
                            ll += pred.pd[m].ln() + lg;
                            used += 1;
                        }
                        None => ll += (1.0 - pred.pd[m]).ln(),
                    }
                }
                ll += (dets.len() - used) as f64 * (cfg.false_alarms / area).ln();
                // Reference: everything a false alarm, every marker missed.
                let base = dets.len() as f64 * (cfg.false_alarms / area).ln();
                out.push((-(ll - base), cur.clone()));
                return;
            }
            cur[r] = None;
            rec(r + 1, cur, out, pred, dets, area, cfg);
            for q in 0..dets.len() {
                if !cur[..r].contains(&Some(q)) {
                    cur[r] = Some(q);
                    rec(r + 1, cur, out, pred, dets, area, cfg);
                }
            }
            cur[r] = None;
        }
        rec(0, &mut cur, &mut out, pred, dets, area, cfg);
        out.sort_by(|a, b| a.0.total_cmp(&b.0));
        out
    }

    #[test]
    fn k_best_associations_equal_brute_force_likelihoods() {
        let mut s = 99u64;
        let mut r = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let cfg = AssociationConfig {
            false_alarms: 1.0,
            gate: 16.0,
        };
        let area = 100.0 * 100.0;
        for _ in 0..40 {
            let n = 3 + (r() * 2.0) as usize;
            let q = 1 + (r() * 4.0) as usize;
            let pred = CameraPrediction {
                uv: (0..n).map(|_| Some(Point2::new(r() * 20.0, r() * 20.0))).collect(),
                pd: (0..n).map(|_| 0.5 + 0.45 * r()).collect(),
                cov: (0..n)
                    .map(|_| Matrix2::new(4.0 + r() * 4.0, 1.0, 1.0, 4.0 + r() * 4.0))
                    .collect(),
            };
            let dets: Vec<Point2<f64>> = (0..q).map(|_| Point2::new(r() * 20.0, r() * 20.0)).collect();
            let expect = brute(&pred, &dets, area, &cfg);
            let got = best_associations(
                std::slice::from_ref(&pred),
                std::slice::from_ref(&dets),
                &[area],
                &cfg,
                10,
            );
            assert_eq!(got.len(), expect.len().min(10));
            for (g, e) in got.iter().zip(&expect) {
                assert!((g.cost - e.0).abs() < 1e-9, "{} vs {}", g.cost, e.0);
            }
            // No duplicates.
            for a in 0..got.len() {
                for b in a + 1..got.len() {
                    assert_ne!(got[a].cameras, got[b].cameras);
                }
            }
        }
    }

    /// Markers whose prediction is NaN or infinite are treated as not expected, with or
    /// without `make_finite` first; a singular or indefinite covariance forbids the marker's
    /// pairings. The matrix holds only finite costs and +∞, and the ranking equals brute
    /// force over the healthy markers alone (the broken ones missed).
    #[test]
    fn non_finite_predictions_never_reach_the_cost_matrix() {
        let cfg = AssociationConfig::default();
        let area = 100.0 * 100.0;
        let good = |x: f64| (Some(Point2::new(x, 10.0)), 0.9, Matrix2::identity() * 4.0);
        let markers = [
            good(5.0),
            (Some(Point2::new(f64::NAN, 10.0)), 0.9, Matrix2::identity() * 4.0),
            good(12.0),
            (Some(Point2::new(8.0, 10.0)), f64::NAN, Matrix2::identity() * 4.0),
            (Some(Point2::new(8.0, 10.0)), 0.9, Matrix2::identity() * f64::INFINITY),
            (Some(Point2::new(8.0, 10.0)), 0.9, Matrix2::zeros()),
            (Some(Point2::new(8.0, 10.0)), 0.9, Matrix2::new(1.0, 2.0, 2.0, 1.0)),
            (Some(Point2::new(8.0, f64::INFINITY)), 0.9, Matrix2::identity()),
        ];
        let pred = CameraPrediction {
            uv: markers.iter().map(|m| m.0).collect(),
            pd: markers.iter().map(|m| m.1).collect(),
            cov: markers.iter().map(|m| m.2).collect(),
        };
        let dets = vec![Point2::new(5.5, 10.0), Point2::new(8.0, 10.0), Point2::new(11.0, 10.5)];
        let costs = camera_costs(&pred, &dets, area, &cfg);
        assert!(costs.data().iter().all(|c| c.is_finite() || *c == f64::INFINITY));
        let mut clean = pred.clone();
        // The covariance [[1, 2], [2, 1]] is finite but indefinite: left to the cost matrix.
        assert_eq!(clean.make_finite(), 4);
        let healthy = CameraPrediction {
            uv: vec![markers[0].0, markers[2].0],
            pd: vec![0.9, 0.9],
            cov: vec![markers[0].2, markers[2].2],
        };
        let expect = brute(&healthy, &dets, area, &cfg);
        // The singular and the indefinite covariance forbid every pairing of their markers,
        // which are then always missed at −ln(1 − P_D) each.
        let missed = -2.0 * (1.0f64 - 0.9).ln();
        for p in [&pred, &clean] {
            let got = best_associations(std::slice::from_ref(p), std::slice::from_ref(&dets), &[area], &cfg, 6);
            assert_eq!(got.len(), expect.len().min(6));
            for (g, e) in got.iter().zip(&expect) {
                assert!((g.cost - e.0 - missed).abs() < 1e-9, "{} vs {}", g.cost, e.0 + missed);
                assert_eq!((g.cameras[0][0], g.cameras[0][2]), (e.1[0], e.1[1]));
                assert!((g.cameras[0].iter().enumerate()).all(|(m, d)| m == 0 || m == 2 || d.is_none()));
            }
        }
    }
}
