//! 3D points from one frame's 2D detections, the way a 3D-first motion-capture pipeline makes
//! them: every detection's ray (the lens distortion undone), epipolar matching of every pair
//! of cameras, triangulation of each consistent set of two or more rays, and a greedy
//! selection in which every detection joins at most one point.
//!
//! Consistency is judged in the images, in units of the detection noise σ: a set of rays is
//! consistent when the point triangulated from all of them reprojects within `gate_sigma`·σ
//! of each detection. Points that more cameras agree on are taken first (among equals the one
//! with the smaller reprojection error), so a ghost — the chance intersection of two rays of
//! different markers — loses its rays to the real points they belong to. A ghost that
//! survives that is caught by the ray-consistency test over all cameras: a real marker in
//! front of a camera and inside its image is seen there unless something hides it, a ghost is
//! seen nowhere else; a point that `max_unseen` or more such cameras fail to see is dropped.
//!
//! The start-up of the MHT uses these points for a metric first guess of the subject, and the
//! 3D-first labeller is built on them.
use nalgebra::{Matrix3, Point2, Point3, Vector3};
use trellis_model::{Camera, Rig};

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
    /// A point that this many cameras should see (in front, inside the image) but do not is a
    /// ghost; `usize::MAX` keeps every point.
    pub max_unseen: usize,
}

impl Default for ReconstructConfig {
    fn default() -> Self {
        ReconstructConfig {
            sigma_px: 1.0,
            gate_sigma: 3.5,
            min_depth_m: 0.2,
            max_unseen: usize::MAX,
        }
    }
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

/// Gauss–Newton refinement of `p` on the reprojection error of its detections (through each
/// camera's distortion); returns the point and its per-ray squared errors (px²).
fn refine(cams: &[&Camera], uvs: &[Point2<f64>], mut p: Point3<f64>) -> Option<(Point3<f64>, Vec<f64>)> {
    for _ in 0..3 {
        let mut h = Matrix3::zeros();
        let mut g = Vector3::zeros();
        for (cam, z) in cams.iter().zip(uvs) {
            let (u, j) = cam.project_with_jacobian(&p)?;
            let r = z - u;
            h += j.transpose() * j;
            g += j.transpose() * r;
        }
        let step = h.try_inverse()? * g;
        p += step;
        if step.norm() < 1e-7 {
            break;
        }
    }
    let errs = cams
        .iter()
        .zip(uvs)
        .map(|(cam, z)| cam.project(&p).map(|u| (z - u).norm_squared()))
        .collect::<Option<Vec<f64>>>()?;
    Some((p, errs))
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
    let (p, errs) = refine(&cams, &uvs, p)?;
    Some((p, (errs.iter().sum::<f64>() / errs.len() as f64).sqrt()))
}

/// A candidate point under construction.
#[derive(Clone, Debug)]
struct Candidate {
    position: Point3<f64>,
    rays: Vec<(usize, usize)>,
    sq_errors: Vec<f64>,
}

impl Candidate {
    fn rms(&self) -> f64 {
        (self.sq_errors.iter().sum::<f64>() / self.sq_errors.len() as f64).sqrt()
    }
}

/// The reconstruction of one frame: `frame[c]` are camera `c`'s detections (pixels).
pub fn reconstruct(rig: &Rig, frame: &[Vec<Point2<f64>>], cfg: &ReconstructConfig) -> Vec<Point3d> {
    let gate = cfg.gate_sigma * cfg.sigma_px;
    let gate2 = gate * gate;
    let rays: Vec<Vec<Ray>> = rig
        .cameras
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
    // The gate as an angle per camera, with room for distortion's magnification.
    let angle: Vec<f64> = rig.cameras.iter().map(|c| 1.5 * gate / c.fx.min(c.fy)).collect();
    let in_front = |c: usize, p: &Point3<f64>| rig.cameras[c].to_camera(p).z >= cfg.min_depth_m;
    // Every consistent pair of rays, grown by the detections of the other cameras it meets.
    let mut cands: Vec<Candidate> = Vec::new();
    let nc = rays.len();
    for a in 0..nc {
        for b in a + 1..nc {
            for (i, ra) in rays[a].iter().enumerate() {
                for (j, rb) in rays[b].iter().enumerate() {
                    let Some(p) = pair_point_within(ra, rb, angle[a], angle[b]) else {
                        continue;
                    };
                    if !(in_front(a, &p) && in_front(b, &p)) {
                        continue;
                    }
                    let cams = [&rig.cameras[a], &rig.cameras[b]];
                    let uvs = [frame[a][i], frame[b][j]];
                    let Some((p, errs)) = refine(&cams, &uvs, p) else {
                        continue;
                    };
                    if errs.iter().any(|&e| e > gate2) {
                        continue;
                    }
                    let mut cand = Candidate {
                        position: p,
                        rays: vec![(a, i), (b, j)],
                        sq_errors: errs,
                    };
                    grow(rig, frame, &mut cand, gate2, cfg.min_depth_m);
                    cands.push(cand);
                }
            }
        }
    }
    // The same point is found from each of its pairs: keep one copy per ray set.
    for c in &mut cands {
        c.rays.sort_unstable();
    }
    cands.sort_by(|x, y| {
        y.rays
            .len()
            .cmp(&x.rays.len())
            .then(x.rms().total_cmp(&y.rms()))
            .then(x.rays.cmp(&y.rays))
    });
    cands.dedup_by(|x, y| x.rays == y.rays);
    // Greedy: most rays first, then smallest error; each detection joins one point. A
    // candidate that lost some rays to better points is re-made from the rays it has left.
    let mut used: Vec<Vec<bool>> = frame.iter().map(|d| vec![false; d.len()]).collect();
    let mut out: Vec<Point3d> = Vec::new();
    let mut queue = cands;
    while !queue.is_empty() {
        let c = queue.remove(0);
        let free: Vec<(usize, usize)> = c.rays.iter().copied().filter(|&(k, d)| !used[k][d]).collect();
        if free.len() < 2 {
            continue;
        }
        let c = if free.len() == c.rays.len() {
            c
        } else {
            // Re-triangulate from the free rays, and put it back in its place in the order.
            let dets: Vec<(usize, Point2<f64>)> = free.iter().map(|&(k, d)| (k, frame[k][d])).collect();
            let cams: Vec<&Camera> = dets.iter().map(|(k, _)| &rig.cameras[*k]).collect();
            let uvs: Vec<Point2<f64>> = dets.iter().map(|(_, z)| *z).collect();
            let Some((p, errs)) = refine(&cams, &uvs, c.position) else {
                continue;
            };
            if errs.iter().any(|&e| e > gate2) {
                continue;
            }
            let re = Candidate {
                position: p,
                rays: free,
                sq_errors: errs,
            };
            let at = queue
                .iter()
                .position(|q| {
                    (q.rays.len(), -q.rms()) < (re.rays.len(), -re.rms())
                        || ((q.rays.len(), -q.rms()) == (re.rays.len(), -re.rms()) && q.rays > re.rays)
                })
                .unwrap_or(queue.len());
            queue.insert(at, re);
            continue;
        };
        if cfg.max_unseen != usize::MAX && unseen(rig, &c, cfg.min_depth_m) >= cfg.max_unseen {
            continue;
        }
        for &(k, d) in &c.rays {
            used[k][d] = true;
        }
        out.push(Point3d {
            position: c.position,
            rms_px: c.rms(),
            rays: c.rays,
        });
    }
    out
}

/// Closest point between two rays (the midpoint of their common perpendicular), `None` when
/// they are parallel or it lies behind either origin.
fn pair_point(a: &Ray, b: &Ray) -> Option<Point3<f64>> {
    pair_point_within(a, b, f64::INFINITY, f64::INFINITY)
}

/// [`pair_point`], also `None` when the rays miss each other by more than a reprojection error
/// of `gate_a` (radians, about camera a: pixels over focal length) at a's depth plus `gate_b`
/// at b's — a cheap test before the point is triangulated and checked in the images.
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

/// Adds to `cand`, camera by camera, the nearest detection its point reprojects onto within
/// the gate, keeping it only if every ray stays within the gate after re-triangulation.
fn grow(rig: &Rig, frame: &[Vec<Point2<f64>>], cand: &mut Candidate, gate2: f64, min_depth: f64) {
    for (c, cam) in rig.cameras.iter().enumerate() {
        if cand.rays.iter().any(|&(k, _)| k == c) || cam.to_camera(&cand.position).z < min_depth {
            continue;
        }
        let Some(u) = cam.project(&cand.position) else { continue };
        let best = frame[c]
            .iter()
            .enumerate()
            .map(|(d, z)| (d, (z - u).norm_squared()))
            .filter(|&(_, e)| e <= gate2)
            .min_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)));
        let Some((d, _)) = best else { continue };
        let mut rays = cand.rays.clone();
        rays.push((c, d));
        let cams: Vec<&Camera> = rays.iter().map(|(k, _)| &rig.cameras[*k]).collect();
        let uvs: Vec<Point2<f64>> = rays.iter().map(|&(k, i)| frame[k][i]).collect();
        if let Some((p, errs)) = refine(&cams, &uvs, cand.position) {
            if errs.iter().all(|&e| e <= gate2) {
                *cand = Candidate {
                    position: p,
                    rays,
                    sq_errors: errs,
                };
            }
        }
    }
}

/// How many cameras that do not contribute a ray should see the point (it is in front of
/// them, inside their image) — the evidence against a two-ray ghost.
fn unseen(rig: &Rig, cand: &Candidate, min_depth: f64) -> usize {
    rig.cameras
        .iter()
        .enumerate()
        .filter(|(c, cam)| {
            !cand.rays.iter().any(|&(k, _)| k == *c)
                && cam.to_camera(&cand.position).z >= min_depth
                && cam.project(&cand.position).is_some_and(|u| cam.in_image(&u))
        })
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use trellis_model::Distortion;

    fn lens() -> Distortion {
        Distortion {
            k1: -0.12,
            k2: 0.03,
            p1: 0.001,
            p2: -0.0008,
            k3: 0.0,
        }
    }

    /// A ring of `n` distorted cameras 4 m out, 2 m up, looking at (0, 0, 1).
    fn rig(n: usize) -> Rig {
        let mut r = Rig::ring(n, 4.0, 2.0, Point3::new(0.0, 0.0, 1.0), 640, 480, 60f64.to_radians());
        for c in &mut r.cameras {
            c.distortion = lens();
        }
        r
    }

    fn seen(rig: &Rig, pts: &[Point3<f64>]) -> Vec<Vec<Point2<f64>>> {
        rig.cameras
            .iter()
            .map(|c| pts.iter().filter_map(|p| c.project(p)).collect())
            .collect()
    }

    /// Triangulation through distorted lenses recovers a known point exactly (noise-free), and
    /// the closed-form nearest point of two rays is the midpoint of their common perpendicular.
    #[test]
    fn triangulation_recovers_known_points_through_distortion() {
        let r = rig(3);
        for p in [
            Point3::new(0.3, -0.2, 1.4),
            Point3::new(-0.5, 0.6, 0.1),
            Point3::new(0.0, 0.0, 1.9),
        ] {
            let dets: Vec<(usize, Point2<f64>)> = (0..3).map(|c| (c, r.cameras[c].project(&p).unwrap())).collect();
            let (q, rms) = triangulate(&r, &dets).unwrap();
            assert!((q - p).norm() < 1e-9, "{q} vs {p}");
            assert!(rms < 1e-6);
            let (q2, _) = triangulate(&r, &dets[..2]).unwrap();
            assert!((q2 - p).norm() < 1e-9);
        }
        // Two skew lines: x axis at z = 0 and the line through (0, 0, 2) along y. Their common
        // perpendicular runs from (0, 0, 0) to (0, 0, 2): the midpoint is (0, 0, 1).
        let a = Ray {
            origin: Point3::new(-5.0, 0.0, 0.0),
            dir: Vector3::x(),
        };
        let b = Ray {
            origin: Point3::new(0.0, -5.0, 2.0),
            dir: Vector3::y(),
        };
        assert!((pair_point(&a, &b).unwrap() - Point3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
        assert!((nearest_point(&[a, b]).unwrap() - Point3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
    }

    /// Markers seen by all cameras come back as points with every camera's ray, and nothing else.
    #[test]
    fn well_separated_markers_are_reconstructed_with_all_their_rays() {
        let r = rig(4);
        let pts: Vec<Point3<f64>> = (0..12)
            .map(|i| {
                let t = i as f64;
                Point3::new(0.4 * (t * 1.3).sin(), 0.4 * (t * 0.7).cos(), 0.2 + 0.13 * t)
            })
            .collect();
        let frame = seen(&r, &pts);
        let out = reconstruct(&r, &frame, &ReconstructConfig::default());
        assert_eq!(out.len(), pts.len());
        for (m, p) in pts.iter().enumerate() {
            let q = out
                .iter()
                .find(|q| (q.position - p).norm() < 1e-6)
                .expect("reconstructed");
            assert_eq!(q.rays, (0..4).map(|c| (c, m)).collect::<Vec<_>>());
        }
    }

    /// Brute force on small scenes (three cameras, four markers, a false alarm per camera,
    /// one marker missed by camera 2): every choice of at most one detection per camera (two
    /// or more cameras) whose triangulated point reprojects within the gate is a consistent set.
    /// Every point the matcher returns must be such a set, no detection may join two points,
    /// and a marker seen by all three cameras must come back with its three rays unless brute
    /// force finds another consistent three-ray set sharing one of them.
    #[test]
    fn matcher_agrees_with_brute_force_on_small_scenes() {
        let r = rig(3);
        let cfg = ReconstructConfig::default();
        let gate2 = (cfg.gate_sigma * cfg.sigma_px).powi(2);
        let mut s = 7u64;
        let mut rnd = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut checked = 0;
        for _ in 0..40 {
            let pts: Vec<Point3<f64>> = (0..4)
                .map(|_| Point3::new(rnd() - 0.5, rnd() - 0.5, 0.2 + 1.6 * rnd()))
                .collect();
            let mut frame = seen(&r, &pts);
            for (c, f) in frame.iter_mut().enumerate() {
                if c == 2 {
                    f.remove(0);
                }
                f.push(Point2::new(40.0 + 500.0 * rnd(), 40.0 + 400.0 * rnd()));
            }
            let consistent = |rays: &[(usize, usize)]| {
                let dets: Vec<(usize, Point2<f64>)> = rays.iter().map(|&(c, d)| (c, frame[c][d])).collect();
                let cams: Vec<&Camera> = dets.iter().map(|(c, _)| &r.cameras[*c]).collect();
                let uvs: Vec<Point2<f64>> = dets.iter().map(|(_, z)| *z).collect();
                triangulate(&r, &dets)
                    .and_then(|(p, _)| refine(&cams, &uvs, p))
                    .is_some_and(|(_, e)| e.iter().all(|&e| e <= gate2 * 1.0001))
            };
            let out = reconstruct(&r, &frame, &cfg);
            let mut used = std::collections::HashSet::new();
            for p in &out {
                assert!(p.rays.len() >= 2 && consistent(&p.rays), "{:?}", p.rays);
                for ray in &p.rays {
                    assert!(used.insert(*ray), "detection {ray:?} used twice");
                }
            }
            // Marker m is detection m in cameras 0 and 1 and m − 1 in camera 2.
            let mut triples: Vec<Vec<(usize, usize)>> = Vec::new();
            for i in 0..frame[0].len() {
                for j in 0..frame[1].len() {
                    for k in 0..frame[2].len() {
                        let t = vec![(0, i), (1, j), (2, k)];
                        if consistent(&t) {
                            triples.push(t);
                        }
                    }
                }
            }
            for m in 1..4 {
                let truth = vec![(0, m), (1, m), (2, m - 1)];
                let rival = triples
                    .iter()
                    .any(|t| *t != truth && t.iter().any(|x| truth.contains(x)));
                if !rival {
                    assert!(out.iter().any(|p| p.rays == truth), "marker {m} not found: {out:?}");
                    checked += 1;
                }
            }
        }
        assert!(
            checked >= 60,
            "only {checked} markers free of rivals: the test checks too little"
        );
    }

    /// A two-ray ghost that the other cameras would see but do not is dropped by the
    /// ray-consistency test, and kept without it.
    #[test]
    fn ghosts_that_other_cameras_do_not_see_are_dropped() {
        let r = rig(4);
        let p = Point3::new(0.1, 0.2, 1.0);
        // Only cameras 0 and 1 see the point: to cameras 2 and 3 it is a ghost.
        let mut frame = vec![Vec::new(); 4];
        frame[0].push(r.cameras[0].project(&p).unwrap());
        frame[1].push(r.cameras[1].project(&p).unwrap());
        assert_eq!(reconstruct(&r, &frame, &ReconstructConfig::default()).len(), 1);
        let strict = ReconstructConfig {
            max_unseen: 2,
            ..ReconstructConfig::default()
        };
        assert!(reconstruct(&r, &frame, &strict).is_empty());
    }
}
