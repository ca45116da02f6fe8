//! The reconstruction against closed forms, brute force and constructed scenes.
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
                .and_then(|(p, _)| refine(cams.len(), |i| (cams[i], uvs[i]), p, 1e-7))
                .is_some_and(|r| r.errs.iter().all(|&e| e <= gate2 * 1.0001))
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

/// Marker A is hidden from camera 2, where marker B's detection lies 1.5 px from A's
/// projection. A's well-seen point takes that detection while growing (it fits), but the
/// per-camera reassignment gives it back to B, which fits it better; without the
/// reassignment A keeps it.
#[test]
fn a_hidden_markers_neighbour_keeps_its_detection() {
    let r = rig(4);
    let a = Point3::new(0.1, 0.0, 1.2);
    let cam2 = &r.cameras[2];
    let ua = cam2.project(&a).unwrap();
    let depth = (a - cam2.centre()).norm();
    let b = cam2.centre() + cam2.ray(&Point2::new(ua.x + 1.5, ua.y)) * (depth + 0.25);
    let proj = |c: usize, p: &Point3<f64>| r.cameras[c].project(p).unwrap();
    // A in cameras 0, 1, 3 (detection 0 there); B in 0, 1 (detection 1) and 2 (detection 0).
    let frame = vec![
        vec![proj(0, &a), proj(0, &b)],
        vec![proj(1, &a), proj(1, &b)],
        vec![proj(2, &b)],
        vec![proj(3, &a)],
    ];
    let a_rays = vec![(0, 0), (1, 0), (3, 0)];
    let b_rays = vec![(0, 1), (1, 1), (2, 0)];
    let out = reconstruct(&r, &frame, &ReconstructConfig::default());
    let rays: Vec<&Vec<(usize, usize)>> = out.iter().map(|p| &p.rays).collect();
    assert_eq!(rays, vec![&a_rays, &b_rays], "{out:?}");
    assert!((out[0].position - a).norm() < 1e-6 && (out[1].position - b).norm() < 1e-6);
    let greedy = ReconstructConfig {
        reassign_rounds: 0,
        ..ReconstructConfig::default()
    };
    let out = reconstruct(&r, &frame, &greedy);
    assert!(
        out.iter().any(|p| p.rays.contains(&(2, 0)) && p.rays.contains(&(3, 0))),
        "{out:?}"
    );
}

/// The χ² bound against tabulated 99.9% points.
#[test]
fn chi2_bound_matches_tables() {
    for (k, exact) in [(1, 10.828), (3, 16.266), (7, 24.322), (13, 34.528)] {
        let v = chi2_999(k);
        assert!(v >= exact && v < 1.031 * exact, "k = {k}: {v} vs {exact}");
    }
}

/// A point's covariance is σ² (Σ JᵀJ)⁻¹: two perpendicular undistorted cameras at distance
/// d with focal length f see a point at their common target to σd/f across each ray.
#[test]
fn point_covariance_matches_the_closed_form() {
    let target = Point3::new(0.0, 0.0, 1.0);
    let mut r = Rig::ring(2, 4.0, 1.0, target, 640, 480, 60f64.to_radians());
    // A ring of two puts them opposite; move the second a quarter turn round.
    r.cameras[1] = Camera::look_at("b", Point3::new(0.0, 4.0, 1.0), target, 640, 480, 60f64.to_radians());
    let frame: Vec<Vec<Point2<f64>>> = r.cameras.iter().map(|c| vec![c.project(&target).unwrap()]).collect();
    let cfg = ReconstructConfig {
        sigma_px: 2.0,
        ..ReconstructConfig::default()
    };
    let out = reconstruct(&r, &frame, &cfg);
    assert_eq!(out.len(), 1);
    let f = r.cameras[0].fx;
    let across = 2.0 * 4.0 / f;
    // Camera 0 on +x fixes y and z, camera 1 on +y fixes x and z.
    let c = out[0].cov;
    assert!((c[(0, 0)].sqrt() - across).abs() < 1e-3 * across, "{c}");
    assert!((c[(1, 1)].sqrt() - across).abs() < 1e-3 * across, "{c}");
    assert!((c[(2, 2)].sqrt() - across / 2f64.sqrt()).abs() < 1e-3 * across, "{c}");
}
