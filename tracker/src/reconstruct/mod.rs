//! 3D points from one frame's 2D detections, the way a 3D-first motion-capture pipeline makes
//! them: every detection's ray (the lens distortion undone), epipolar matching of every pair
//! of cameras, triangulation of each consistent set of two or more rays, a greedy selection in
//! which every detection joins at most one point, and a per-camera reassignment of the rays.
//!
//! Consistency is judged in the images, in units of the detection noise σ: a set of rays is
//! consistent when the point triangulated from all of them reprojects within `gate_sigma`·σ
//! of each detection and its total squared error passes a χ² test (99.9%, 2n − 3 degrees of
//! freedom for n rays). A pair of rays that passes is grown one ray at a time by the detection
//! of another camera that fits it best under the noise plus the point's own uncertainty (a
//! pair's point is uncertain along its rays), searched in a per-camera grid of the image. A
//! pair whose two rays a grown candidate already holds is not grown again, so a marker seen by
//! n cameras is found once rather than n(n − 1)/2 times. Points that more cameras agree on are
//! taken first (then, given where a skeleton expects its markers, those near an expected
//! marker, nearer first; then the smaller reprojection error), so a ghost — the chance
//! intersection of two rays of different markers — loses its rays to the real points.
//!
//! Greedy growth lets a well-seen point take a ray that is another point's: where a marker is
//! hidden from a camera, a neighbouring marker's detection often lies within the gate of its
//! projection (on studio8, 18% of the points had such a ray). So the rays are then reassigned
//! camera by camera, by an optimal assignment of the camera's detections to the points'
//! projections (squared Mahalanobis distance, a missed ray costing the gate²), and the points
//! re-triangulated; each ray goes to the point it fits best. A point near an expected marker
//! that lost its only other ray to a point of three or more is given it back when that point
//! fits it badly without it (`Frame::transfer`).
//!
//! A ghost that survives that can be caught by the ray-consistency test over all cameras: a
//! real marker in front of a camera and inside its image is seen there unless something hides
//! it, a ghost is seen nowhere else; a point that `max_unseen` or more such cameras fail to see
//! (no detection within the gate) is dropped. Self-occlusion makes real markers fail it too,
//! so it is off by default; the 3D-first labeller ([`crate::labeller3d`]) leaves ghosts
//! unlabelled instead.
use crate::assign::{self, CostMatrix};
use nalgebra::{Matrix2, Matrix3, Point2, Point3, Vector3};
use trellis_model::{Camera, Rig};

/// The 95% point of χ²(2): a ray that fits a point this badly, left out of it, is transferred
/// to another point that needs it (see `Frame::transfer`).
const TRANSFER_CHI2: f64 = 5.99;

/// Settings of the reconstruction; pixel tolerances are multiples of σ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReconstructConfig {
    /// Detection noise σ (px).
    pub sigma_px: f64,
    /// Largest reprojection error of a ray in a point, in σ (3.5σ: a true ray is rejected
    /// about once in 450).
    pub gate_sigma: f64,
    /// Nearest depth (m) in front of a camera at which a point may lie.
    pub min_depth_m: f64,
    /// A point that this many cameras should see (in front, inside the image, no detection
    /// within the gate) is a ghost; `usize::MAX` keeps every point.
    pub max_unseen: usize,
    /// Rounds of per-camera ray reassignment after the greedy selection (0: greedy alone).
    pub reassign_rounds: usize,
}

impl Default for ReconstructConfig {
    fn default() -> Self {
        ReconstructConfig {
            sigma_px: 1.0,
            gate_sigma: 3.5,
            min_depth_m: 0.2,
            max_unseen: usize::MAX,
            reassign_rounds: 2,
        }
    }
}

/// Where a skeleton expects a marker: a point within `radius_m` of `position` ranks before
/// one with as many rays that is near no expected marker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Expected {
    /// The marker's expected world position (m).
    pub position: Point3<f64>,
    /// How far from it a point counts as near it (m).
    pub radius_m: f64,
}

/// A reconstructed point and the detections it was made from.
#[derive(Clone, Debug, PartialEq)]
pub struct Point3d {
    /// World position (m).
    pub position: Point3<f64>,
    /// The rays it joins: (camera, detection index in that camera's list), cameras ascending.
    pub rays: Vec<(usize, usize)>,
    /// Root-mean-square reprojection error over its rays (px).
    pub rms_px: f64,
    /// Covariance of `position` (m²) for detection noise σ: σ² (Σ JᵀJ)⁻¹ over its rays' projection
    /// Jacobians — long along the rays when they are nearly parallel.
    pub cov: Matrix3<f64>,
}

/// One detection's ray: camera centre and unit direction in the world.
#[derive(Clone, Copy, Debug)]
struct Ray {
    origin: Point3<f64>,
    dir: Vector3<f64>,
}

/// The point nearest, in the least-squares sense, to all `rays`: argmin_p Σ |(I − d dᵀ)(p − o)|².
/// `None` when the rays are (nearly) parallel.
fn nearest_point(rays: &[Ray]) -> Option<Point3<f64>> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for r in rays {
        let m = Matrix3::identity() - r.dir * r.dir.transpose();
        a += m;
        b += m * r.origin.coords;
    }
    // Parallel rays make `a` singular; a small smallest eigenvalue means a badly conditioned depth.
    let eig = a.symmetric_eigenvalues();
    if eig.min() < 1e-9 {
        return None;
    }
    a.try_inverse().map(|inv| Point3::from(inv * b))
}

/// A point refined on the reprojection error of its rays.
struct Refined {
    p: Point3<f64>,
    /// Per-ray squared reprojection errors (px²).
    errs: Vec<f64>,
    /// Σ JᵀJ over the rays' projection Jacobians at `p` (px²/m²): σ² times its inverse is the
    /// point's covariance.
    info: Matrix3<f64>,
}

/// Gauss–Newton refinement of `p` on the reprojection error of the `n` detections `ray(i)`
/// (camera, pixel), through each camera's distortion, until a step is shorter than `tol` (m;
/// at most three steps).
fn refine<'a>(
    n: usize,
    ray: impl Fn(usize) -> (&'a Camera, Point2<f64>),
    mut p: Point3<f64>,
    tol: f64,
) -> Option<Refined> {
    for _ in 0..3 {
        let mut h = Matrix3::zeros();
        let mut g = Vector3::zeros();
        for i in 0..n {
            let (cam, z) = ray(i);
            let (u, j) = cam.project_with_jacobian(&p)?;
            h += j.transpose() * j;
            g += j.transpose() * (z - u);
        }
        let step = h.try_inverse()? * g;
        p += step;
        if step.norm() < tol {
            break;
        }
    }
    let mut errs = Vec::with_capacity(n);
    let mut info = Matrix3::zeros();
    for i in 0..n {
        let (cam, z) = ray(i);
        let (u, j) = cam.project_with_jacobian(&p)?;
        errs.push((z - u).norm_squared());
        info += j.transpose() * j;
    }
    Some(Refined { p, errs, info })
}

/// The 99.9% point of χ²(k) (Wilson–Hilferty; at most 3.1% above the exact value for k ≥ 1): the
/// bound on a point's total squared reprojection error in σ², 2n − 3 degrees of freedom for n
/// rays. Each ray within the gate is not enough: two markers that several cameras see nearly
/// in line make a point of rays from both, each within the gate of a compromise position but
/// all together far too many σ from it.
fn chi2_999(k: usize) -> f64 {
    let k = k.max(1) as f64;
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + 3.09 * a.sqrt()).powi(3)
}

/// Step length (m) at which the reconstruction's refinements stop: 10 µm, a few hundredths of
/// a pixel at the distances of a capture volume.
const STEP_TOL_M: f64 = 1e-5;

/// [`refine`] on the rays `rays` of `frame`.
fn refine_rays(rig: &Rig, frame: &[Vec<Point2<f64>>], rays: &[(usize, usize)], p: Point3<f64>) -> Option<Refined> {
    refine(
        rays.len(),
        |i| (&rig.cameras[rays[i].0], frame[rays[i].0][rays[i].1]),
        p,
        STEP_TOL_M,
    )
}

/// σ² info⁻¹ (m²); a huge isotropic covariance if `info` is singular.
fn covariance(info: &Matrix3<f64>, sigma: f64) -> Matrix3<f64> {
    info.try_inverse()
        .map_or_else(|| Matrix3::identity() * 1e6, |inv| inv * (sigma * sigma))
}

/// Triangulates one point from detections `(camera, pixel)` of `rig` (two or more cameras):
/// the rays' nearest point refined on the reprojection error. Returns the point and its RMS
/// reprojection error (px), or `None` when the rays are parallel or the point is behind a
/// camera.
pub fn triangulate(rig: &Rig, detections: &[(usize, Point2<f64>)]) -> Option<(Point3<f64>, f64)> {
    let cams: Vec<&Camera> = detections.iter().map(|(c, _)| &rig.cameras[*c]).collect();
    let uvs: Vec<Point2<f64>> = detections.iter().map(|(_, z)| *z).collect();
    let rays: Vec<Ray> = cams
        .iter()
        .zip(&uvs)
        .map(|(cam, z)| Ray {
            origin: cam.centre(),
            dir: cam.ray(z),
        })
        .collect();
    let p = nearest_point(&rays)?;
    let r = refine(detections.len(), |i| (cams[i], uvs[i]), p, 1e-7)?;
    Some((r.p, (r.errs.iter().sum::<f64>() / r.errs.len() as f64).sqrt()))
}

/// A candidate point under construction.
#[derive(Clone, Debug)]
struct Candidate {
    position: Point3<f64>,
    rays: Vec<(usize, usize)>,
    /// RMS reprojection error (px).
    rms: f64,
    /// Σ JᵀJ at `position` (see [`Refined::info`]).
    info: Matrix3<f64>,
    /// The nearest expected marker within its radius, and the distance in radii.
    near: Option<(usize, f64)>,
}

impl Candidate {
    fn cov(&self, sigma: f64) -> Matrix3<f64> {
        covariance(&self.info, sigma)
    }

    /// Greedy order: more rays, then near an expected marker, then nearer it (in radii), then
    /// smaller error, then rays.
    fn order(&self, other: &Candidate) -> std::cmp::Ordering {
        let dist = |c: &Candidate| c.near.map_or(f64::INFINITY, |n| n.1);
        other
            .rays
            .len()
            .cmp(&self.rays.len())
            .then(other.near.is_some().cmp(&self.near.is_some()))
            .then(dist(self).total_cmp(&dist(other)))
            .then(self.rms.total_cmp(&other.rms))
            .then(self.rays.cmp(&other.rays))
    }
}

/// Everything one frame's reconstruction shares.
struct Frame<'a> {
    rig: &'a Rig,
    dets: &'a [Vec<Point2<f64>>],
    cfg: &'a ReconstructConfig,
    expected: &'a [Expected],
    rays: Vec<Vec<Ray>>,
    /// The gate as an angle per camera (rad), with room for distortion's magnification.
    angle: Vec<f64>,
    gate2: f64,
    /// Per camera, its detections bucketed by image position.
    grids: Vec<Grid>,
}

/// A camera's detections bucketed in square cells of the image, so that the detections near
/// a projection are found without scanning them all.
struct Grid {
    cols: usize,
    rows: usize,
    cells: Vec<Vec<usize>>,
}

/// Side of a grid cell (px).
const CELL_PX: f64 = 16.0;

impl Grid {
    fn new(cam: &Camera, dets: &[Point2<f64>]) -> Grid {
        let cols = (cam.width as f64 / CELL_PX).ceil().max(1.0) as usize;
        let rows = (cam.height as f64 / CELL_PX).ceil().max(1.0) as usize;
        let mut g = Grid {
            cols,
            rows,
            cells: vec![Vec::new(); cols * rows],
        };
        for (d, z) in dets.iter().enumerate() {
            let (c, r) = (g.col(z.x), g.row(z.y));
            g.cells[r * cols + c].push(d);
        }
        g
    }

    /// The cell column of x (detections off the image go to the border cells).
    fn col(&self, x: f64) -> usize {
        ((x / CELL_PX).floor().max(0.0) as usize).min(self.cols - 1)
    }

    fn row(&self, y: f64) -> usize {
        ((y / CELL_PX).floor().max(0.0) as usize).min(self.rows - 1)
    }

    /// Calls `f` with every detection in the cells the square of half-side `radius` around
    /// `u` touches (and perhaps a few more).
    fn visit(&self, u: &Point2<f64>, radius: f64, mut f: impl FnMut(usize)) {
        if !(u.x + radius >= 0.0 && u.y + radius >= 0.0)
            || u.x - radius > self.cols as f64 * CELL_PX
            || u.y - radius > self.rows as f64 * CELL_PX
        {
            return;
        }
        let (c0, c1) = (self.col(u.x - radius), self.col(u.x + radius));
        let (r0, r1) = (self.row(u.y - radius), self.row(u.y + radius));
        for r in r0..=r1 {
            for c in c0..=c1 {
                self.cells[r * self.cols + c].iter().for_each(|&d| f(d));
            }
        }
    }
}

impl Frame<'_> {
    fn in_front(&self, c: usize, p: &Point3<f64>) -> bool {
        self.rig.cameras[c].to_camera(p).z >= self.cfg.min_depth_m
    }

    fn near(&self, p: &Point3<f64>) -> Option<(usize, f64)> {
        self.expected
            .iter()
            .enumerate()
            .map(|(i, e)| (i, (e.position - p).norm() / e.radius_m.max(1e-9)))
            .filter(|&(_, d)| d <= 1.0)
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
    }

    /// A candidate from `rays` refined from `p`, if every ray stays within the gate.
    fn candidate(&self, rays: Vec<(usize, usize)>, p: Point3<f64>) -> Option<Candidate> {
        let r = refine_rays(self.rig, self.dets, &rays, p)?;
        let total: f64 = r.errs.iter().sum();
        let sigma2 = self.cfg.sigma_px * self.cfg.sigma_px;
        if r.errs.iter().any(|&e| e > self.gate2)
            || total > sigma2 * chi2_999(2 * rays.len() - 3)
            || !rays.iter().all(|&(k, _)| self.in_front(k, &r.p))
        {
            return None;
        }
        Some(Candidate {
            position: r.p,
            near: self.near(&r.p),
            rms: (r.errs.iter().sum::<f64>() / r.errs.len() as f64).sqrt(),
            info: r.info,
            rays,
        })
    }

    /// Every consistent pair of free rays, grown by the free detections of the other cameras.
    /// A pair both of whose rays already belong to one grown candidate is not grown again:
    /// a marker seen by n cameras is found from its first pair instead of all n(n − 1)/2.
    fn candidates(&self, free: &[Vec<bool>]) -> Vec<Candidate> {
        let nc = self.rays.len();
        let mut cands: Vec<Candidate> = Vec::new();
        // Per camera pair (a < b), which detection pairs (i·n_b + j) a grown candidate holds.
        let pair = |a: usize, b: usize| a * nc + b;
        let mut covered: Vec<Vec<bool>> = vec![Vec::new(); nc * nc];
        for a in 0..nc {
            for b in a + 1..nc {
                covered[pair(a, b)] = vec![false; self.dets[a].len() * self.dets[b].len()];
            }
        }
        for a in 0..nc {
            for b in a + 1..nc {
                let nb = self.dets[b].len();
                for (i, ra) in self.rays[a].iter().enumerate() {
                    if !free[a][i] {
                        continue;
                    }
                    for (j, rb) in self.rays[b].iter().enumerate() {
                        if !free[b][j] || covered[pair(a, b)][i * nb + j] {
                            continue;
                        }
                        let Some(p) = pair_point_within(ra, rb, self.angle[a], self.angle[b]) else {
                            continue;
                        };
                        if !(self.in_front(a, &p) && self.in_front(b, &p)) {
                            continue;
                        }
                        let Some(mut cand) = self.candidate(vec![(a, i), (b, j)], p) else {
                            continue;
                        };
                        self.grow(&mut cand, free);
                        cand.rays.sort_unstable();
                        for (x, &(k, d)) in cand.rays.iter().enumerate() {
                            for &(l, e) in &cand.rays[x + 1..] {
                                covered[pair(k, l)][d * self.dets[l].len() + e] = true;
                            }
                        }
                        cands.push(cand);
                    }
                }
            }
        }
        cands
    }

    /// Adds to `cand`, one at a time, the free detection of another camera that best fits its
    /// point — the smallest Mahalanobis distance under σ²I plus the point's own uncertainty
    /// projected into that camera, within the gate — keeping each only if every ray stays
    /// within the gate after re-triangulation. The point's uncertainty matters: a pair's point
    /// is uncertain along the rays, and its projection into a third camera can miss that
    /// camera's detection by more than the noise alone allows; the best-fitting ray fixes it
    /// before the next is judged.
    fn grow(&self, cand: &mut Candidate, free: &[Vec<bool>]) {
        let nc = self.rig.cameras.len();
        // Per camera: 0 = open, 1 = one detection failed the re-triangulation, 2 = done.
        let mut state = vec![0u8; nc];
        cand.rays.iter().for_each(|&(k, _)| state[k] = 2);
        let mut failed: Option<(usize, usize)> = None;
        let gate2 = self.cfg.gate_sigma * self.cfg.gate_sigma;
        loop {
            let cov = cand.cov(self.cfg.sigma_px);
            let sigma2 = self.cfg.sigma_px * self.cfg.sigma_px;
            let mut best: Option<(f64, usize, usize)> = None;
            for (c, cam) in self.rig.cameras.iter().enumerate() {
                if state[c] == 2 || !self.in_front(c, &cand.position) {
                    continue;
                }
                let Some((u, j)) = cam.project_with_jacobian(&cand.position) else {
                    continue;
                };
                let s = Matrix2::identity() * sigma2 + j * cov * j.transpose();
                let Some(inv) = s.try_inverse() else { continue };
                // The gate's radius along the innovation's longest axis bounds the search.
                let (h, det) = (0.5 * s.trace(), s.determinant());
                let radius = self.cfg.gate_sigma * (h + (h * h - det).max(0.0).sqrt()).sqrt();
                self.grids[c].visit(&u, radius, |d| {
                    if !free[c][d] || failed == Some((c, d)) {
                        return;
                    }
                    let e = self.dets[c][d] - u;
                    let m2 = e.dot(&(inv * e));
                    if m2 <= gate2 && best.is_none_or(|b| (m2, c, d) < b) {
                        best = Some((m2, c, d));
                    }
                });
            }
            let Some((_, c, d)) = best else { break };
            let mut rays = cand.rays.clone();
            rays.push((c, d));
            match self.candidate(rays, cand.position) {
                Some(grown) => {
                    *cand = grown;
                    state[c] = 2;
                }
                // The runner-up in that camera gets one chance.
                None => {
                    state[c] += 1;
                    failed = Some((c, d));
                }
            }
        }
    }

    /// The squared Mahalanobis distance of detection `ray` from the projection of `cand`'s
    /// point into its camera, under σ²I plus the point's projected uncertainty.
    fn mahalanobis2(&self, cand: &Candidate, (c, d): (usize, usize)) -> Option<f64> {
        let cov = cand.cov(self.cfg.sigma_px);
        let (u, j) = self.rig.cameras[c].project_with_jacobian(&cand.position)?;
        let s = Matrix2::identity() * (self.cfg.sigma_px * self.cfg.sigma_px) + j * cov * j.transpose();
        let e = self.dets[c][d] - u;
        Some(e.dot(&(s.try_inverse()? * e)))
    }

    /// How many cameras that do not contribute a ray should see the point (it is in front of
    /// them, inside their image) but have no detection within the gate of it — the evidence
    /// against a two-ray ghost.
    fn unseen(&self, cand: &Candidate) -> usize {
        self.rig
            .cameras
            .iter()
            .enumerate()
            .filter(|(c, cam)| {
                !cand.rays.iter().any(|&(k, _)| k == *c)
                    && self.in_front(*c, &cand.position)
                    && cam.project(&cand.position).is_some_and(|u| {
                        cam.in_image(&u) && self.dets[*c].iter().all(|z| (z - u).norm_squared() > self.gate2)
                    })
            })
            .count()
    }

    /// Greedy: candidates in [`Candidate::order`]; each detection joins one point. A candidate
    /// that lost some rays to better points is re-made from the rays it has left and put back
    /// in its place in the order. Marks the rays taken in `free`; returns the points and the
    /// candidates left with fewer than two rays.
    fn select(&self, mut cands: Vec<Candidate>, free: &mut [Vec<bool>]) -> (Vec<Candidate>, Vec<Candidate>) {
        cands.sort_by(Candidate::order);
        cands.dedup_by(|x, y| x.rays == y.rays);
        let mut out = Vec::new();
        let mut left_out = Vec::new();
        let mut queue = std::collections::VecDeque::from(cands);
        while let Some(c) = queue.pop_front() {
            let left: Vec<(usize, usize)> = c.rays.iter().copied().filter(|&(k, d)| free[k][d]).collect();
            if left.len() < 2 {
                left_out.push(c);
                continue;
            }
            if left.len() < c.rays.len() {
                if let Some(re) = self.candidate(left, c.position) {
                    let at = queue
                        .iter()
                        .position(|q| q.order(&re) == std::cmp::Ordering::Greater)
                        .unwrap_or(queue.len());
                    queue.insert(at, re);
                }
                continue;
            }
            if self.cfg.max_unseen != usize::MAX && self.unseen(&c) >= self.cfg.max_unseen {
                continue;
            }
            for &(k, d) in &c.rays {
                free[k][d] = false;
            }
            out.push(c);
        }
        (out, left_out)
    }

    /// A candidate near an expected marker that the greedy left out because one of its rays
    /// went to a point of three or more rays near another expected marker gets that ray back
    /// when the point stays consistent without it and fits the ray badly without it (the
    /// leave-one-out test): one more point, no ray fewer. The typical
    /// case: a marker hidden from a camera where a neighbour's detection falls within the gate
    /// of its projection, so its point takes that detection from the neighbour's two-ray point.
    fn transfer(&self, pts: &mut Vec<Candidate>, left_out: Vec<Candidate>, free: &mut [Vec<bool>]) {
        for y in left_out {
            let Some((target, _)) = y.near else { continue };
            let taken: Vec<(usize, usize)> = y.rays.iter().copied().filter(|&(k, d)| !free[k][d]).collect();
            if taken.len() != 1 || y.rays.len() < 2 {
                continue;
            }
            let r = taken[0];
            let Some(xi) = pts.iter().position(|p| p.rays.contains(&r)) else {
                continue;
            };
            if pts[xi].rays.len() < 3 || pts[xi].near.is_some_and(|n| n.0 == target) {
                continue;
            }
            let rest: Vec<(usize, usize)> = pts[xi].rays.iter().copied().filter(|&x| x != r).collect();
            let (Some(x), Some(y)) = (
                self.candidate(rest, pts[xi].position),
                self.candidate(y.rays, y.position),
            ) else {
                continue;
            };
            // Leave-one-out: r must fit the point made without it worse than its own rays would
            // (beyond the 95% point of χ²(2)), or the point keeps it.
            if self.mahalanobis2(&x, r).is_some_and(|m2| m2 <= TRANSFER_CHI2) {
                continue;
            }
            for &(k, d) in &y.rays {
                free[k][d] = false;
            }
            pts[xi] = x;
            pts.push(y);
        }
    }

    /// One round of per-camera reassignment: in each camera, the optimal assignment of its
    /// detections to the points' projections (cost: the squared Mahalanobis distance under σ²I
    /// plus the point's projected uncertainty; a point without a ray there costs the gate²), then every point re-triangulated from its new rays (its worst ray
    /// dropped while any is outside the gate). Returns whether any ray moved; points left
    /// with fewer than two rays are dropped and their rays freed.
    fn reassign(&self, pts: &mut Vec<Candidate>, free: &mut [Vec<bool>]) -> bool {
        let n = pts.len();
        if n == 0 {
            return false;
        }
        let sigma2 = self.cfg.sigma_px * self.cfg.sigma_px;
        let g2 = self.cfg.gate_sigma * self.cfg.gate_sigma;
        let covs: Vec<Matrix3<f64>> = pts.iter().map(|p| p.cov(self.cfg.sigma_px)).collect();
        let mut rays: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
        for (c, cam) in self.rig.cameras.iter().enumerate() {
            let m = self.dets[c].len();
            // Each point's projection and the inverse of its innovation covariance there.
            let proj: Vec<Option<(Point2<f64>, Matrix2<f64>)>> = pts
                .iter()
                .zip(&covs)
                .map(|(p, cov)| {
                    if !self.in_front(c, &p.position) {
                        return None;
                    }
                    let (u, j) = cam.project_with_jacobian(&p.position)?;
                    let s = Matrix2::identity() * sigma2 + j * cov * j.transpose();
                    Some((u, s.try_inverse()?))
                })
                .collect();
            let costs = CostMatrix::from_fn(n, m + n, |r, col| {
                if col >= m {
                    return if col - m == r { g2 } else { f64::INFINITY };
                }
                proj[r].map_or(f64::INFINITY, |(u, inv)| {
                    let e = self.dets[c][col] - u;
                    let m2 = e.dot(&(inv * e));
                    if m2 <= g2 {
                        m2
                    } else {
                        f64::INFINITY
                    }
                })
            });
            match assign::solve(&costs) {
                Some(sol) => {
                    for (r, &col) in sol.assignment.row_to_col.iter().enumerate() {
                        if col < m {
                            rays[r].push((c, col));
                        }
                    }
                }
                // Cannot happen (every point has its missed column); keep the rays as they are.
                None => {
                    for (r, p) in pts.iter().enumerate() {
                        rays[r].extend(p.rays.iter().filter(|&&(k, _)| k == c));
                    }
                }
            }
        }
        if rays.iter().zip(pts.iter()).all(|(r, p)| *r == p.rays) {
            return false;
        }
        for p in pts.iter() {
            for &(k, d) in &p.rays {
                free[k][d] = true;
            }
        }
        let old = std::mem::take(pts);
        for (p, mut r) in old.into_iter().zip(rays) {
            if r == p.rays {
                pts.push(p);
                continue;
            }
            let made = loop {
                if r.len() < 2 {
                    break None;
                }
                let Some(q) = refine_rays(self.rig, self.dets, &r, p.position) else {
                    break None;
                };
                let errs = &q.errs;
                let worst = (0..errs.len()).max_by(|&x, &y| errs[x].total_cmp(&errs[y]).then(y.cmp(&x)));
                match worst {
                    Some(w) if errs[w] > self.gate2 => {
                        r.remove(w);
                    }
                    _ => break self.candidate(r, q.p),
                }
            };
            pts.extend(made);
        }
        for p in pts.iter() {
            for &(k, d) in &p.rays {
                free[k][d] = false;
            }
        }
        true
    }
}

/// The reconstruction of one frame: `frame[c]` are camera `c`'s detections (pixels).
pub fn reconstruct(rig: &Rig, frame: &[Vec<Point2<f64>>], cfg: &ReconstructConfig) -> Vec<Point3d> {
    reconstruct_with(rig, frame, cfg, &[])
}

/// [`reconstruct`], with the markers a skeleton expects breaking ties between candidates
/// with as many rays: of two points that share a ray, the one near an expected marker wins.
pub fn reconstruct_with(
    rig: &Rig,
    frame: &[Vec<Point2<f64>>],
    cfg: &ReconstructConfig,
    expected: &[Expected],
) -> Vec<Point3d> {
    let gate = cfg.gate_sigma * cfg.sigma_px;
    let nc = rig.cameras.len().min(frame.len());
    let rays: Vec<Vec<Ray>> = rig.cameras[..nc]
        .iter()
        .zip(frame)
        .map(|(cam, dets)| {
            dets.iter()
                .map(|z| Ray {
                    origin: cam.centre(),
                    dir: cam.ray(z),
                })
                .collect()
        })
        .collect();
    let f = Frame {
        rig,
        dets: &frame[..nc],
        cfg,
        expected,
        rays,
        angle: rig.cameras.iter().map(|c| 1.5 * gate / c.fx.min(c.fy)).collect(),
        gate2: gate * gate,
        grids: rig.cameras[..nc]
            .iter()
            .zip(frame)
            .map(|(c, d)| Grid::new(c, d))
            .collect(),
    };
    let mut free: Vec<Vec<bool>> = f.dets.iter().map(|d| vec![true; d.len()]).collect();
    let cands = f.candidates(&free);
    let (mut pts, left_out) = f.select(cands, &mut free);
    f.transfer(&mut pts, left_out, &mut free);
    for _ in 0..cfg.reassign_rounds {
        if !f.reassign(&mut pts, &mut free) {
            break;
        }
        // Rays freed by the reassignment may make points of their own.
        let more = f.candidates(&free);
        let (more, left_out) = f.select(more, &mut free);
        pts.extend(more);
        f.transfer(&mut pts, left_out, &mut free);
    }
    pts.sort_by(|x, y| x.rays.cmp(&y.rays));
    pts.into_iter()
        .map(|c| Point3d {
            cov: c.cov(cfg.sigma_px),
            position: c.position,
            rms_px: c.rms,
            rays: c.rays,
        })
        .collect()
}

/// Closest point between two rays (the midpoint of their common perpendicular), `None` when
/// they are parallel or it lies behind either origin.
#[cfg(test)]
fn pair_point(a: &Ray, b: &Ray) -> Option<Point3<f64>> {
    pair_point_within(a, b, f64::INFINITY, f64::INFINITY)
}

/// The closest point between two rays, also `None` when the rays miss each other by more than
/// a reprojection error of `gate_a` (radians, about camera a: pixels over focal length) at a's
/// depth plus `gate_b` at b's — a cheap test before the point is triangulated and checked in
/// the images.
fn pair_point_within(a: &Ray, b: &Ray, gate_a: f64, gate_b: f64) -> Option<Point3<f64>> {
    let w = a.origin - b.origin;
    let (ab, aw, bw) = (a.dir.dot(&b.dir), a.dir.dot(&w), b.dir.dot(&w));
    let den = 1.0 - ab * ab;
    if den < 1e-9 {
        return None;
    }
    let s = (ab * bw - aw) / den;
    let t = (bw - ab * aw) / den;
    if s <= 0.0 || t <= 0.0 {
        return None;
    }
    let (pa, pb) = (a.origin + a.dir * s, b.origin + b.dir * t);
    if (pa - pb).norm() > gate_a * s + gate_b * t {
        return None;
    }
    Some(Point3::from(0.5 * (pa.coords + pb.coords)))
}

#[cfg(test)]
mod tests;
