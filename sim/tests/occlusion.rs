//! Embree occlusion against the exact analytic test on random poses of the full-body subject,
//! plus closed-form cases (a marker behind the torso, markers outside the image or behind
//! the camera).
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trellis_model::camera::Camera;
use trellis_model::rig::Rig;
use trellis_model::shapes::{Shape, ShapeKind};
use trellis_model::subject::Subject;
use trellis_sim::occlusion::{analytic_blocked, analytic_visibility, in_view, occlusion_segment, Occluder, QueryMode};

const HFOV_DEG: f64 = 60.0;

/// A random pose: every hinge uniform within its limits, the root anywhere within ±1 m at a
/// random heading, at standing height.
fn random_pose(subject: &Subject, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let mut q = subject.a_pose(
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
        rng.gen_range(0.0..std::f64::consts::TAU),
    );
    for j in &subject.joints {
        q[j.qpos] = rng.gen_range(j.range[0]..=j.range[1]);
    }
    q
}

/// Cameras 1.5–3 m from the subject at heights 0.3–2.5 m, aimed at random markers: many rays
/// graze the body at short range.
fn close_cameras(markers: &[Point3<f64>], root: Point3<f64>, n: usize, rng: &mut ChaCha8Rng) -> Vec<Camera> {
    (0..n)
        .map(|i| {
            let a = rng.gen_range(0.0..std::f64::consts::TAU);
            let r = rng.gen_range(1.5..3.0);
            let pos = Point3::new(root.x + r * a.cos(), root.y + r * a.sin(), rng.gen_range(0.3..2.5));
            let target = markers[rng.gen_range(0..markers.len())];
            Camera::look_at(format!("close{i}"), pos, target, 640, 480, HFOV_DEG.to_radians())
        })
        .collect()
}

/// An upper bound on the distance from the segment to the shape's surface (exact for spheres
/// and capsules; for an ellipsoid, the normalised-frame distance scaled by its largest radius
/// rather than its smallest).
fn clearance_upper_bound(s: &Shape, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let c = s.clearance(a, b);
    match s.kind {
        ShapeKind::Ellipsoid { radii } => c * radii.max() / radii.min(),
        _ => c,
    }
}

#[test]
fn embree_agrees_with_the_analytic_test_on_random_poses() {
    let subject = Subject::humanoid("fullbody").expect("the built-in humanoid loads");
    let mut data = subject.data();
    let mut rng = ChaCha8Rng::seed_from_u64(20240611);
    let ring = Rig::ring(8, 4.5, 2.0, Point3::new(0.0, 0.0, 1.0), 640, 480, HFOV_DEG.to_radians());

    subject.set_pose(&mut data, &subject.a_pose(0.0, 0.0, 0.0));
    let mut occ = Occluder::new(&subject.shapes(&data)).expect("Embree device");

    let (mut rays, mut agree, mut blocked, mut packet_differs, mut grazing) = (0usize, 0usize, 0usize, 0usize, 0usize);
    let mut worst_graze: f64 = 0.0;
    let mut disagreements = Vec::new();
    for _ in 0..250 {
        let q = random_pose(&subject, &mut rng);
        subject.set_pose(&mut data, &q);
        let markers = subject.markers(&data);
        let shapes = subject.shapes(&data);
        let mut cameras = ring.cameras.clone();
        cameras.extend(close_cameras(&markers, Point3::new(q[0], q[1], 0.0), 8, &mut rng));

        occ.update(&shapes);
        occ.set_query_mode(QueryMode::Single);
        let embree = occ.visibility(&markers, &cameras);
        occ.set_query_mode(QueryMode::Packet8);
        let packets = occ.visibility(&markers, &cameras);
        let exact = analytic_visibility(&shapes, &markers, &cameras);
        assert_eq!(embree.len(), markers.len() * cameras.len());
        assert_eq!(exact.len(), embree.len());

        for (m, p) in markers.iter().enumerate() {
            for (c, cam) in cameras.iter().enumerate() {
                let k = m * cameras.len() + c;
                if !in_view(cam, p) {
                    assert!(
                        !embree[k] && !exact[k] && !packets[k],
                        "a marker out of view was visible"
                    );
                    continue;
                }
                rays += 1;
                blocked += usize::from(!exact[k]);
                packet_differs += usize::from(packets[k] != embree[k]);
                let (a, b) = occlusion_segment(p, &cam.centre()).expect("cameras are far from markers");
                let (nearest, graze) = shapes
                    .iter()
                    .enumerate()
                    .map(|(i, s)| (i, clearance_upper_bound(s, &a, &b).abs()))
                    .fold((0, f64::INFINITY), |best, x| if x.1 < best.1 { x } else { best });
                grazing += usize::from(graze < 1e-3);
                if embree[k] == exact[k] {
                    agree += 1;
                    continue;
                }
                worst_graze = worst_graze.max(graze);
                disagreements.push((m, c, embree[k], shapes[nearest].kind, graze));
            }
        }
    }
    let rate = agree as f64 / rays as f64;
    println!(
        "{rays} rays in view ({:.1}% blocked, {grazing} within 1 mm of a surface): agreement {:.4}%, {} \
         disagreements, max |clearance| of a disagreement {:.3} mm; packet vs single differ on {packet_differs}",
        100.0 * blocked as f64 / rays as f64,
        100.0 * rate,
        disagreements.len(),
        1e3 * worst_graze,
    );
    for (m, c, e, kind, g) in disagreements.iter().take(10) {
        println!(
            "  marker {m} camera {c}: Embree visible = {e}, nearest {kind:?} at {:.3} mm",
            1e3 * g
        );
    }
    assert!(rays >= 20_000, "only {rays} rays");
    assert!(
        blocked * 20 > rays,
        "too few occluded rays ({blocked}) to test anything"
    );
    assert!(rate >= 0.999, "agreement {rate}");
    assert!(worst_graze < 1e-3, "a disagreement {worst_graze} m from every surface");
    assert!(
        packet_differs * 10_000 <= rays,
        "packets and single rays differ on {packet_differs} rays"
    );
}

/// The subject in the A-pose at the origin facing +x, with its chest ellipsoid.
fn a_pose_shapes() -> (Vec<Shape>, Shape) {
    let subject = Subject::humanoid("fullbody").expect("the built-in humanoid loads");
    let mut data = subject.data();
    subject.set_pose(&mut data, &subject.a_pose(0.0, 0.0, 0.0));
    let shapes = subject.shapes(&data);
    let chest = *shapes
        .iter()
        .find(|s| matches!(s.kind, ShapeKind::Ellipsoid { .. }))
        .expect("the humanoid has an ellipsoid chest");
    (shapes, chest)
}

#[test]
fn marker_behind_the_torso_is_hidden_from_the_front_only() {
    let (shapes, chest) = a_pose_shapes();
    let (front, back) = (Vector3::x(), -Vector3::x());
    // 30 cm behind the chest centre, on the line through it: the chest is 11 cm deep.
    let marker = chest.centre + back * 0.3;
    let cam = |name: &str, dir: Vector3<f64>| {
        Camera::look_at(name, chest.centre + dir * 4.0, marker, 640, 480, HFOV_DEG.to_radians())
    };
    let cameras = [cam("front", front), cam("back", back)];
    // The front ray runs through the chest centre: deep inside the ellipsoid.
    let (a, b) = occlusion_segment(&marker, &cameras[0].centre()).unwrap();
    assert!(chest.clearance(&a, &b) < -0.1);
    let (a, b) = occlusion_segment(&marker, &cameras[1].centre()).unwrap();
    assert!(shapes.iter().all(|s| s.clearance(&a, &b) > 0.05));

    let mut occ = Occluder::new(&shapes).unwrap();
    occ.update(&shapes);
    for mode in [QueryMode::Single, QueryMode::Packet8] {
        occ.set_query_mode(mode);
        assert_eq!(occ.visibility(&[marker], &cameras), vec![false, true], "{mode:?}");
    }
    assert_eq!(analytic_visibility(&shapes, &[marker], &cameras), vec![false, true]);
    // Row-major layout: a second marker in front of the chest is seen by the front camera
    // only.
    let markers = [marker, chest.centre + front * 0.3];
    let expect = vec![false, true, true, false];
    assert_eq!(occ.visibility(&markers, &cameras), expect);
    assert_eq!(analytic_visibility(&shapes, &markers, &cameras), expect);
}

#[test]
fn markers_outside_the_image_or_behind_the_camera_are_invisible() {
    let (shapes, _) = a_pose_shapes();
    let eye = Point3::new(0.0, 3.0, 1.0);
    let camera = Camera::look_at("c", eye, Point3::new(0.0, 4.0, 1.0), 640, 480, HFOV_DEG.to_radians());
    // Nothing lies between the camera (at y = 3, looking along +y, away from the subject) and
    // any of these points.
    let ahead = Point3::new(0.0, 5.0, 1.0);
    let outside_left = Point3::new(-2.0, 5.0, 1.0); // 45° off axis, beyond the 30° half-field
    let outside_top = Point3::new(0.0, 5.0, 2.5); // 37° up, beyond the 24° half-height
    let behind = Point3::new(0.0, 2.0, 1.0);
    let markers = [ahead, outside_left, outside_top, behind];
    for p in &markers {
        assert!(!analytic_blocked(&shapes, p, &eye));
    }
    let expect = vec![true, false, false, false];
    let cameras = [camera];
    let mut occ = Occluder::new(&shapes).unwrap();
    for mode in [QueryMode::Single, QueryMode::Packet8] {
        occ.set_query_mode(mode);
        assert_eq!(occ.visibility(&markers, &cameras), expect, "{mode:?}");
    }
    assert_eq!(analytic_visibility(&shapes, &markers, &cameras), expect);
    // No markers, or no cameras: empty results.
    assert!(occ.visibility(&[], &cameras).is_empty());
    assert!(occ.visibility(&markers, &[]).is_empty());
}
