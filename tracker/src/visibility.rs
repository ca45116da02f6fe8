//! The tracker's visibility model (paper §3, "blurry limb edges"): the probability that a
//! marker is detected by a camera, P_D = λ_D · v, where v ∈ [0, 1] is a soft visibility of the
//! marker from the camera centre against the subject's own capsules, spheres and ellipsoids.
//! The ramp is centred on the surface, a Gaussian CDF of the clearance with scale w/2: ≈ 0 when
//! the ray goes deeper than w into a part, ≈ 1 when it clears every part by more than w (a ramp
//! that starts at the surface would call a grazing but visible ray hidden); 0 behind the camera
//! or outside the image. A small floor keeps a hidden marker's detection possible at a high cost, so a body
//! model that is slightly wrong cannot forbid the true association outright. The marker's own
//! body part is ignored for the first few centimetres of the ray, so the skin a marker sits on
//! does not hide it while the far side of the same limb still can.
use crate::camera::Camera;
use crate::shapes::Shape;
use nalgebra::Point3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VisibilityModel {
    /// λ_D: probability that a fully visible marker is detected.
    pub detect_prob: f64,
    /// Blur width w (m): clearance beyond which a part no longer dims the marker.
    pub blur: f64,
    /// Length of ray (m) along which the marker's own body part is ignored.
    pub own_skip: f64,
    /// Smallest v of a marker that projects into the image.
    pub floor: f64,
}

impl Default for VisibilityModel {
    fn default() -> Self {
        VisibilityModel {
            detect_prob: 0.95,
            blur: 0.02,
            own_skip: 0.04,
            floor: 1e-3,
        }
    }
}

/// Standard normal CDF Φ(x) (Abramowitz & Stegun 7.1.26 for erfc; |error| < 1.5e-7).
pub fn normal_cdf(x: f64) -> f64 {
    normal_cdf_and_slope(x).0
}

/// Φ(x) and its exact derivative (the approximation's own, within ~1e-6 of the Gaussian
/// density), so a solver minimising a cost built from Φ gets the gradient of that cost.
pub fn normal_cdf_and_slope(x: f64) -> (f64, f64) {
    const P: f64 = 0.3275911;
    const A: [f64; 5] = [0.254829592, -0.284496736, 1.421413741, -1.453152027, 1.061405429];
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + P * z);
    // erfc(z) ≈ e^{−z²} Σ a_i t^{i+1}, and its derivative in z.
    let (mut poly, mut dpoly) = (0.0, 0.0);
    for (i, a) in A.iter().enumerate().rev() {
        poly = poly * t + a;
        dpoly = dpoly * t + a * (i + 1) as f64;
    }
    let e = (-z * z).exp();
    let erfc = t * poly * e;
    // d/dz [Σ a_i t^{i+1}] = Σ (i+1) a_i t^i · dt/dz, dt/dz = −P t².
    let derfc = e * (-P * t * t * dpoly - 2.0 * z * t * poly);
    let slope = -derfc / (2.0 * std::f64::consts::SQRT_2);
    if x >= 0.0 {
        (1.0 - 0.5 * erfc, slope)
    } else {
        (0.5 * erfc, slope)
    }
}

impl VisibilityModel {
    /// Soft visibility v of a marker at `p` on body `body` from `camera`.
    pub fn visibility(&self, shapes: &[Shape], p: &Point3<f64>, body: usize, camera: &Camera) -> f64 {
        self.visibility_uncertain(shapes, p, body, camera, 0.0)
    }

    /// Soft visibility when the marker's position is itself uncertain by `sd` (m): the edge
    /// is blurred by the blur width and the uncertainty together, v = min over parts of
    /// Φ(clearance / s) with s² = (w/2)² + sd², the probability that the ray clears the part
    /// if the clearance is Gaussian. A limb whose pose is badly known is then not declared
    /// hidden with certainty, so its detections can still be associated and correct it.
    pub fn visibility_uncertain(
        &self,
        shapes: &[Shape],
        p: &Point3<f64>,
        body: usize,
        camera: &Camera,
        sd: f64,
    ) -> f64 {
        match camera.project(p) {
            Some(uv) if camera.in_image(&uv) => {}
            _ => return 0.0,
        }
        let c = camera.centre();
        let d = c - p;
        let len = d.norm();
        if len <= self.own_skip {
            return 1.0;
        }
        let dir = d / len;
        let skipped = p + dir * self.own_skip;
        let scale = (0.25 * self.blur * self.blur + sd * sd).sqrt();
        let mut v = 1.0f64;
        for s in shapes {
            let start = if s.body == body { &skipped } else { p };
            // Bounding-sphere cull: beyond 4 s the part cannot dim the marker (Φ(4) ≈ 1).
            let far = crate::shapes::point_segment_distance(&s.centre, start, &c) > s.bounding_radius() + 4.0 * scale;
            if far {
                continue;
            }
            v = v.min(normal_cdf(s.clearance(start, &c) / scale));
            if v <= self.floor {
                break;
            }
        }
        v.max(self.floor)
    }

    /// P_D = λ_D · v.
    pub fn detect_prob(&self, shapes: &[Shape], p: &Point3<f64>, body: usize, camera: &Camera) -> f64 {
        self.detect_prob * self.visibility(shapes, p, body, camera)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_cdf_slope_is_its_derivative_and_the_density() {
        for i in -60..=60 {
            let x = i as f64 / 10.0 + 0.013;
            let (_, slope) = normal_cdf_and_slope(x);
            let h = 1e-6;
            let fd = (normal_cdf(x + h) - normal_cdf(x - h)) / (2.0 * h);
            let density = (-0.5 * x * x).exp() / std::f64::consts::TAU.sqrt();
            assert!((slope - fd).abs() < 1e-8, "x {x}: slope {slope} fd {fd}");
            assert!((slope - density).abs() < 2e-6, "x {x}: slope {slope} density {density}");
        }
    }

    #[test]
    fn normal_cdf_matches_known_values() {
        for (x, p) in [
            (0.0, 0.5),
            (1.0, 0.841344746),
            (-1.0, 0.158655254),
            (2.0, 0.977249868),
            (-3.0, 0.001349898),
        ] {
            assert!((normal_cdf(x) - p).abs() < 2e-7, "{x}: {}", normal_cdf(x));
        }
    }
}
