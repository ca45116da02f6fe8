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
use nalgebra::{Point3, Vector3};
use trellis_model::camera::Camera;
use trellis_model::shapes::{Segment, Shape, Witness};

/// See [`VisibilityModel::nearest_part`].
#[derive(Clone, Copy, Debug)]
pub struct Nearest {
    /// Where the ray passes the part closest: the clearance (m), the points and the
    /// clearance's gradient there.
    pub witness: Witness,
    /// Index of the part in the shapes given.
    pub part: usize,
    /// Distance from the marker to the camera centre.
    pub len: f64,
}

/// The ray from a marker (on body `body`) to a camera centre, prepared for culling many
/// parts: it starts at the marker for other parts and at `skipped`, `own_skip` along it, for
/// the marker's own part.
struct MarkerRay<'a> {
    marker: &'a Point3<f64>,
    skipped: Point3<f64>,
    body: usize,
    segments: [Segment; 2],
}

impl<'a> MarkerRay<'a> {
    fn new(marker: &'a Point3<f64>, skipped: Point3<f64>, centre: &Point3<f64>, body: usize) -> Self {
        let segments = [Segment::new(marker, centre), Segment::new(&skipped, centre)];
        MarkerRay {
            marker,
            skipped,
            body,
            segments,
        }
    }

    /// Where the ray starts for `shape`.
    fn start(&self, shape: &Shape) -> &Point3<f64> {
        if shape.body == self.body {
            &self.skipped
        } else {
            self.marker
        }
    }

    /// Whether `shape`'s bounding sphere lies farther than `reach` from the ray.
    fn beyond(&self, shape: &Shape, reach: f64) -> bool {
        let cull = shape.bounding_radius() + reach;
        let segment = &self.segments[usize::from(shape.body == self.body)];
        cull < 0.0 || segment.distance_squared(&shape.centre) > cull * cull
    }
}

/// The body's parts as one camera sees them, shared by every marker's ray to it: each part's
/// centre relative to the camera centre, and its squared distance. From these the distance of
/// a centre from the line of a ray is |w|² − (w·u)², one dot product, and a part that far
/// from the line is at least as far from the ray on it: a pre-cull that drops only parts the
/// exact cull ([`MarkerRay::beyond`]) drops too, so v comes out the same, bit for bit.
pub struct PartsFromCamera {
    rel: Vec<(Vector3<f64>, f64)>,
}

impl PartsFromCamera {
    /// Slack (m) on the pre-cull's radius: far above its rounding (≈ 1e-15 m²), far below
    /// any part.
    const SLACK: f64 = 1e-6;

    /// The parts `shapes` as seen from `camera`.
    pub fn new(shapes: &[Shape], camera: &Camera) -> PartsFromCamera {
        let c = camera.centre();
        let rel = shapes
            .iter()
            .map(|s| {
                let w = s.centre - c;
                (w, w.norm_squared())
            })
            .collect();
        PartsFromCamera { rel }
    }

    /// Whether part `i`'s bounding sphere, grown by `reach`, misses the line through the
    /// camera along the unit vector `u`.
    fn misses_line(&self, i: usize, shape: &Shape, u: &Vector3<f64>, reach: f64) -> bool {
        let (w, w2) = &self.rel[i];
        let t = w.dot(u);
        let r = shape.bounding_radius() + reach + Self::SLACK;
        r > 0.0 && w2 - t * t > r * r
    }
}

/// Per camera and marker, the parts that come within `reach` of the ray at some pose
/// ([`NearParts::ensure`]), with that pose's part centres, markers and camera centres. The
/// distance from a part's centre to a ray moves by at most the centre's own motion plus the
/// ray's near end's (under twice the marker's), so at a later pose the lists still hold every
/// part within `reach` less those motions ([`NearParts::covers`]): a test that needs no
/// farther, run over the listed parts only, gets exactly the answer of running over all. A
/// solve's steps move the pose little, so one list serves most of its evaluations (across the
/// tracker's candidates, rebuilding cost more than it saved).
#[derive(Clone, Debug, Default)]
pub struct NearParts {
    parts: Vec<Vec<usize>>,
    centres: Vec<Point3<f64>>,
    markers: Vec<Point3<f64>>,
    cameras: Vec<Point3<f64>>,
    reach: f64,
}

impl NearParts {
    /// Slack (m) beyond the visibility's own reach with which lists are built: how far the
    /// parts and markers may move in total before they are rebuilt.
    pub const MARGIN: f64 = 0.05;

    /// Part centres at the pose the lists were built at.
    pub fn built_at(&self) -> &[Point3<f64>] {
        &self.centres
    }

    /// The parts listed near the ray from `marker` to `camera`.
    pub fn parts(&self, camera: usize, marker: usize) -> &[usize] {
        &self.parts[camera * self.markers.len() + marker]
    }

    /// The clearance (m) within which the lists hold every part at this pose (−∞ if they
    /// were built for other parts, markers or cameras).
    pub fn covers(&self, shapes: &[Shape], markers: &[Point3<f64>], cameras: &[Camera]) -> f64 {
        let same = self.centres.len() == shapes.len()
            && self.markers.len() == markers.len()
            && self.cameras.len() == cameras.len()
            && cameras.iter().zip(&self.cameras).all(|(c, o)| c.centre() == *o);
        if !same {
            return f64::NEG_INFINITY;
        }
        // The largest motion; a NaN position counts as infinitely far.
        let moved = |a: &[Point3<f64>], b: &mut dyn Iterator<Item = Point3<f64>>| {
            let far = |d: f64| if d.is_nan() { f64::INFINITY } else { d };
            a.iter().zip(b).map(|(x, y)| far((x - y).norm())).fold(0.0, f64::max)
        };
        let dc = moved(&self.centres, &mut shapes.iter().map(|s| s.centre));
        let dm = moved(&self.markers, &mut markers.iter().copied());
        self.reach - dc - 2.0 * dm
    }

    /// Makes the lists hold every part within the model's reach at this pose, rebuilding
    /// them (with [`NearParts::MARGIN`] to spare) if they do not; returns the clearance they
    /// cover.
    pub fn ensure(
        &mut self,
        vt: &VisibilityModel,
        shapes: &[Shape],
        markers: &[Point3<f64>],
        bodies: &[usize],
        cameras: &[Camera],
    ) -> f64 {
        let covered = self.covers(shapes, markers, cameras);
        if covered >= vt.reach() {
            return covered;
        }
        self.reach = vt.reach() + Self::MARGIN;
        self.parts.clear();
        for cam in cameras {
            let centre = cam.centre();
            for (p, &body) in markers.iter().zip(bodies) {
                let len = (centre - p).norm();
                // Only rays well away from the camera keep the near end's motion under twice
                // the marker's; any other keeps every part.
                if len < 2.0 * vt.own_skip.max(0.05) {
                    self.parts.push((0..shapes.len()).collect());
                    continue;
                }
                let ray = MarkerRay::new(p, p + (centre - p) * (vt.own_skip / len), &centre, body);
                let near = (0..shapes.len()).filter(|&i| !ray.beyond(&shapes[i], self.reach));
                self.parts.push(near.collect());
            }
        }
        self.centres = shapes.iter().map(|s| s.centre).collect();
        self.markers = markers.to_vec();
        self.cameras = cameras.iter().map(Camera::centre).collect();
        self.reach
    }
}

/// The soft visibility and detection probability of the likelihood (see the module's doc).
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
        self.visibility_uncertain_from(shapes, None, p, body, camera, sd)
    }

    /// [`VisibilityModel::visibility_uncertain`], with the parts as `camera` sees them
    /// ([`PartsFromCamera`], made once for all the markers): the same v, found faster.
    pub fn visibility_uncertain_from(
        &self,
        shapes: &[Shape],
        seen: Option<&PartsFromCamera>,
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
        let ray = MarkerRay::new(p, p + dir * self.own_skip, &c, body);
        let scale = (0.25 * self.blur * self.blur + sd * sd).sqrt();
        let mut v = 1.0f64;
        let (reach, from_camera) = (4.0 * scale, -dir);
        for (i, s) in shapes.iter().enumerate() {
            if seen.is_some_and(|f| f.misses_line(i, s, &from_camera, reach)) {
                continue;
            }
            // Bounding-sphere cull: beyond 4 s the part cannot dim the marker (Φ(4) ≈ 1).
            if ray.beyond(s, reach) {
                continue;
            }
            v = v.min(normal_cdf(s.clearance(ray.start(s), &c) / scale));
            if v <= self.floor {
                break;
            }
        }
        v.max(self.floor)
    }

    /// The part nearest to the ray from a marker at `p` on body `body` to `camera` (smallest
    /// clearance, within 4 edge scales w/2, the marker's own part from `own_skip` on), which
    /// sets v = max(Φ(clearance / (w/2)), floor); with `len`, the ray's length. `None` when
    /// nothing dims the marker or it cannot be seen at all (outside the image, behind the
    /// camera, or nearer the camera than `own_skip`). For the solver's visibility terms: the
    /// same model as [`VisibilityModel::visibility`], with where its edge is attained.
    pub fn nearest_part(&self, shapes: &[Shape], p: &Point3<f64>, body: usize, camera: &Camera) -> Option<Nearest> {
        self.nearest_part_among(shapes, 0..shapes.len(), p, body, camera)
    }

    /// [`VisibilityModel::nearest_part`] over the parts `among` only (indices into `shapes`):
    /// the same answer whenever the parts left out are farther than [`VisibilityModel::reach`]
    /// from the ray.
    pub fn nearest_part_among(
        &self,
        shapes: &[Shape],
        among: impl IntoIterator<Item = usize>,
        p: &Point3<f64>,
        body: usize,
        camera: &Camera,
    ) -> Option<Nearest> {
        match camera.project(p) {
            Some(uv) if camera.in_image(&uv) => {}
            _ => return None,
        }
        let centre = camera.centre();
        let len = (centre - p).norm();
        if len <= self.own_skip {
            return None;
        }
        let ray = MarkerRay::new(p, p + (centre - p) * (self.own_skip / len), &centre, body);
        let mut best: Option<(Witness, usize)> = None;
        for i in among {
            let sh = &shapes[i];
            let reach = best.map_or(self.reach(), |(w, _)| w.clearance);
            if ray.beyond(sh, reach) {
                continue;
            }
            let w = sh.witness(ray.start(sh), &centre);
            if w.clearance < reach && best.is_none_or(|(b, _)| w.clearance < b.clearance) {
                best = Some((w, i));
            }
        }
        best.map(|(witness, part)| Nearest { witness, part, len })
    }

    /// The clearance (m) beyond which [`VisibilityModel::nearest_part`] ignores a part: two
    /// blur widths, four edge scales, where Φ(4) ≈ 1.
    pub fn reach(&self) -> f64 {
        2.0 * self.blur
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

    /// `base` with every joint set to a point of its range, from `lo` over `span` of it, drawn
    /// by a fixed chaotic sequence in `x` (limbs crossing rays at many angles).
    fn scattered(s: &trellis_model::Subject, mut base: Vec<f64>, x: &mut f64, lo: f64, span: f64) -> Vec<f64> {
        for j in &s.joints {
            *x = (*x * 7.31 + 0.13) % 1.0;
            base[j.qpos] = j.range[0] + (lo + span * *x) * (j.range[1] - j.range[0]);
        }
        base
    }

    /// The nearest part that the solver's visibility terms use gives the model's own v:
    /// Φ(clearance / (w/2)) floored, and v ≈ 1 (or 0 out of view) where there is none.
    #[test]
    fn nearest_part_gives_the_visibility() {
        use trellis_model::rig::Rig;
        use trellis_model::subject::Subject;
        let s = Subject::humanoid("paper15").unwrap();
        let rig = Rig::ring(4, 4.5, 1.5, Point3::new(0.0, 0.0, 1.0), 640, 480, 60f64.to_radians());
        let vis = VisibilityModel::default();
        let mut d = s.data();
        let (mut near, mut x) = (0, 0.37);
        for k in 0..12 {
            let q = scattered(
                &s,
                s.a_pose(0.2 * k as f64 - 1.0, 0.1, 0.5 * k as f64),
                &mut x,
                0.2,
                0.6,
            );
            s.set_pose(&mut d, &q);
            let (ms, shapes) = (s.markers(&d), s.shapes(&d));
            for cam in &rig.cameras {
                for (m, p) in ms.iter().enumerate() {
                    let v = vis.visibility(&shapes, p, s.marker_bodies[m], cam);
                    match vis.nearest_part(&shapes, p, s.marker_bodies[m], cam) {
                        Some(n) => {
                            near += 1;
                            let expect = normal_cdf(n.witness.clearance / (0.5 * vis.blur)).max(vis.floor);
                            assert!((v - expect).abs() < 1e-12, "v {v} against {expect}");
                        }
                        None => assert!(v == 0.0 || v > 0.9999, "v {v} with no part near"),
                    }
                }
            }
        }
        assert!(near > 50, "only {near} rays pass near a part");
    }

    /// The pre-cull drops only parts the exact cull drops, at poses where limbs cross rays
    /// and from cameras near and far: v with it is v without it, bit for bit.
    #[test]
    fn the_pre_cull_drops_only_what_the_exact_cull_drops() {
        use trellis_model::rig::Rig;
        use trellis_model::subject::Subject;
        let s = Subject::humanoid("paper15").unwrap();
        let vis = VisibilityModel::default();
        let mut d = s.data();
        let (mut x, mut dropped, mut kept) = (0.61, 0, 0);
        for (k, radius) in [1.2, 3.0, 6.0].into_iter().enumerate() {
            let rig = Rig::ring(5, radius, 1.5, Point3::new(0.0, 0.0, 1.0), 640, 480, 70f64.to_radians());
            for pose in 0..6 {
                let base = s.a_pose(0.3 * pose as f64 - 0.8, 0.2, 0.9 * (pose + k) as f64);
                let q = scattered(&s, base, &mut x, 0.1, 0.8);
                s.set_pose(&mut d, &q);
                let (ms, shapes) = (s.markers(&d), s.shapes(&d));
                for cam in &rig.cameras {
                    let seen = PartsFromCamera::new(&shapes, cam);
                    for (m, p) in ms.iter().enumerate() {
                        let body = s.marker_bodies[m];
                        for sd in [0.0, 0.004, 0.03, 0.2] {
                            let plain = vis.visibility_uncertain_from(&shapes, None, p, body, cam, sd);
                            let fast = vis.visibility_uncertain_from(&shapes, Some(&seen), p, body, cam, sd);
                            assert_eq!(plain.to_bits(), fast.to_bits(), "marker {m}, sd {sd}");
                            let c = cam.centre();
                            let len = (c - p).norm();
                            let u = (p - c) / len;
                            let ray = MarkerRay::new(p, p + (c - p) * (vis.own_skip / len), &c, body);
                            let reach = 4.0 * (0.25 * vis.blur * vis.blur + sd * sd).sqrt();
                            for (i, sh) in shapes.iter().enumerate() {
                                if seen.misses_line(i, sh, &u, reach) {
                                    assert!(ray.beyond(sh, reach), "part {i} dropped but near the ray");
                                    dropped += 1;
                                } else {
                                    kept += 1;
                                }
                            }
                        }
                    }
                }
            }
        }
        assert!(dropped > kept && kept > 1000, "dropped {dropped}, kept {kept}");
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
