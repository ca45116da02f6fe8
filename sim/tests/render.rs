//! The renderer and the image detector against closed forms: centroids of isolated markers vs
//! their projections, merging, partial occlusion by a limb edge, depth, determinism, and the
//! image files written into a sequence folder.
use nalgebra::{Matrix3, Point2, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trellis_model::camera::Camera;
use trellis_model::shapes::{Shape, ShapeKind};
use trellis_model::Label;
use trellis_sim::detect::CameraFrame;
use trellis_sim::image_detect::{expose, BlobFinder, ImageDetector};
use trellis_sim::render::{read_depth_exr, read_png, CameraRays, RenderOptions, Renderer, NO_MARKER};
use trellis_sim::scene::{Detector, SensorSpec};

/// The paper's lens: 640×480, 60° horizontal field of view (f ≈ 554 px).
fn camera_at(position: Point3<f64>, target: Point3<f64>) -> Camera {
    Camera::look_at("c", position, target, 640, 480, 60f64.to_radians())
}

/// A sensor with the image detector, no pixel noise, no false alarms and no misses.
fn ideal_sensor() -> SensorSpec {
    SensorSpec {
        detector: Detector::Image,
        pixel_noise: 0.0,
        false_alarms: 0.0,
        detect_prob: 1.0,
        ..SensorSpec::default()
    }
}

fn sphere(centre: Point3<f64>, radius: f64) -> Shape {
    Shape {
        kind: ShapeKind::Sphere { radius },
        body: 0,
        centre,
        rotation: Matrix3::identity(),
    }
}

/// A vertical capsule (axis along world z).
fn capsule(centre: Point3<f64>, radius: f64, half_length: f64) -> Shape {
    Shape {
        kind: ShapeKind::Capsule { radius, half_length },
        body: 0,
        centre,
        rotation: Matrix3::identity(),
    }
}

fn detect_once(sensor: &SensorSpec, shapes: &[Shape], markers: &[Point3<f64>], cam: &Camera, seed: u64) -> CameraFrame {
    let mut r = Renderer::new(shapes, markers.len(), sensor.render_options()).expect("Embree device");
    r.update(shapes, markers);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    ImageDetector::new().detect(sensor, &r, &CameraRays::new(cam), &mut rng)
}

/// Markers at random sub-pixel positions on a grid of cells `cell` px apart, all at depth
/// `depth` in front of `cam` (which looks along +y from the origin).
fn marker_grid(cam: &Camera, depth: f64, cell: f64, rng: &mut ChaCha8Rng) -> Vec<Point3<f64>> {
    let mut out = Vec::new();
    let mut v = cell;
    while v < cam.height as f64 - cell {
        let mut u = cell;
        while u < cam.width as f64 - cell {
            let uv = Point2::new(u + rng.gen_range(-0.5..0.5), v + rng.gen_range(-0.5..0.5));
            let d = cam.ray(&uv);
            // Along the ray to camera-frame depth `depth`.
            let dc = cam.rotation * d;
            out.push(cam.centre() + d * (depth / dc.z));
            u += cell;
        }
        v += cell;
    }
    out
}

/// Centroid errors (px) of every detection against its marker's projection.
fn centroid_errors(cam: &Camera, markers: &[Point3<f64>], f: &CameraFrame) -> Vec<f64> {
    f.detections
        .iter()
        .zip(&f.labels)
        .map(|(d, l)| {
            let Label::Markers(ms) = l else {
                panic!("a false alarm without false alarms or noise")
            };
            assert_eq!(ms.len(), 1, "isolated markers merged: {ms:?}");
            (d - cam.project(&markers[ms[0]]).expect("in front")).norm()
        })
        .collect()
}

/// (a) Isolated, unoccluded markers, no pixel noise: the image centroid against the exact
/// projection of the marker centre.
///
/// The error is sampling, not rendering: a sharp disc of radius ρ px, integrated over square
/// pixels (4×4 sub-samples), thresholded, and weighted by intensity − threshold, has a
/// centroid pulled towards the centres of its brightest pixels ("pixel locking"). A model of
/// exactly that (a disc of gray 225–250 on gray 10, threshold 90, 2000 random sub-pixel
/// offsets) gives, for ρ = 0.84 px (a 7 mm marker at 4.6 m with f = 554 px), mean 0.115 px
/// and max 0.29 px; for ρ = 1.49 px (2.6 m), mean 0.031 px and max 0.094 px. The perspective
/// offset between the centre's projection and the disc's centroid is ~10⁻³ px, and the
/// bilinear ray interpolation ~10⁻³ px. The bounds are the model's figures with a margin for
/// the obliquity of markers off the axis (their images are ellipses) and 8-bit rounding;
/// measured here: mean 0.097 / max 0.246 px at 4.6 m, 0.044 / 0.120 px at 2.6 m.
#[test]
fn isolated_marker_centroids_match_the_projection() {
    let sensor = ideal_sensor();
    let mut report = Vec::new();
    for (depth, distortion, mean_bound, max_bound) in
        [(4.6, 0.0, 0.15, 0.35), (2.6, 0.0, 0.07, 0.18), (2.6, -0.15, 0.07, 0.18)]
    {
        let mut cam = camera_at(Point3::origin(), Point3::new(0.0, 1.0, 0.0));
        cam.distortion.k1 = distortion;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let markers = marker_grid(&cam, depth, 24.0, &mut rng);
        let f = detect_once(&sensor, &[], &markers, &cam, 1);
        assert_eq!(f.detections.len(), markers.len(), "every marker makes one blob");
        let e = centroid_errors(&cam, &markers, &f);
        let mean = e.iter().sum::<f64>() / e.len() as f64;
        let max = e.iter().cloned().fold(0.0, f64::max);
        report.push(format!(
            "depth {depth} m, k1 {distortion}: mean {mean:.3} px, max {max:.3} px over {}",
            e.len()
        ));
        assert!(mean < mean_bound && max < max_bound, "{}", report.last().unwrap());
    }
    println!("{}", report.join("\n"));
}

/// (b) Two markers whose projections are closer than their blobs are wide make one blob,
/// whose truth lists both; a third, far away, stays alone.
#[test]
fn close_markers_merge_into_one_detection_listing_both() {
    let cam = camera_at(Point3::origin(), Point3::new(0.0, 1.0, 0.0));
    // At 4.6 m a 7 mm marker is ~1.7 px wide; 9 mm apart is ~1.1 px.
    let markers = [
        Point3::new(0.0, 4.6, 0.0),
        Point3::new(0.009, 4.6, 0.0),
        Point3::new(0.4, 4.6, 0.1),
    ];
    let f = detect_once(&ideal_sensor(), &[], &markers, &cam, 2);
    assert_eq!(f.detections.len(), 2, "{f:?}");
    let merged = f
        .labels
        .iter()
        .position(|l| *l == Label::Markers(vec![0, 1]))
        .expect("a merged blob");
    assert!(f.labels.contains(&Label::Markers(vec![2])));
    // The merged centroid lies between the two projections.
    let (a, b) = (cam.project(&markers[0]).unwrap(), cam.project(&markers[1]).unwrap());
    let c = f.detections[merged];
    assert!(
        c.x > a.x + 0.2 && c.x < b.x - 0.2 && (c.y - a.y).abs() < 0.2,
        "{c} between {a} and {b}"
    );
}

/// (c) A marker half hidden behind a limb's edge: the blob is what is left of it, so its
/// centroid moves away from the limb, by about 4ρ/3π for a half disc of radius ρ.
#[test]
fn partial_occlusion_shifts_the_centroid_away_from_the_occluder() {
    let cam = camera_at(Point3::origin(), Point3::new(0.0, 1.0, 0.0));
    let marker = [Point3::new(0.0, 2.0, 0.0)];
    let uv = cam.project(&marker[0]).unwrap();
    let rho = cam.fx * 0.007 / 2.0; // ≈ 1.9 px
                                    // Without the limb: on the projection.
    let f = detect_once(&ideal_sensor(), &[], &marker, &cam, 3);
    assert_eq!(f.detections.len(), 1);
    let free = f.detections[0];
    assert!((free - uv).norm() < 0.1, "{free} vs {uv}");
    // A vertical forearm at 1 m whose left edge (x = 0) is on the line of sight: it hides the
    // marker's +x half, which is the image's +u side.
    let limb = [capsule(Point3::new(0.04, 1.0, 0.0), 0.04, 0.2)];
    let f = detect_once(&ideal_sensor(), &limb, &marker, &cam, 3);
    assert_eq!(f.detections.len(), 1);
    assert_eq!(f.labels[0], Label::Markers(vec![0]));
    let hidden = f.detections[0];
    let shift = uv.x - hidden.x;
    let expected = 4.0 * rho / (3.0 * std::f64::consts::PI);
    println!(
        "partial occlusion: shift {shift:.3} px (half disc {expected:.3} px); unoccluded error {:.3} px",
        (free - uv).norm()
    );
    assert!(
        (shift - expected).abs() < 0.25,
        "shift {shift:.3} px, half disc {expected:.3} px"
    );
    assert!((hidden.y - uv.y).abs() < 0.1);
}

/// (d) Depth along the optical axis. Each shape sits on the ray through a pixel centre, at
/// distance L from the camera; that ray meets its surface at L − reach (reach: the radius
/// for a sphere, `r·L/d` for a vertical capsule whose axis is at horizontal distance d,
/// `1/|diag(1/r) Rᵀ u|` for an ellipsoid), so the pixel's depth is `(L − reach) z / L` with z
/// the centre's camera-frame depth; on the optical axis that is z − r. Within 1 mm (the
/// ellipsoid's mesh lies within 0.4 mm of it). Background is +∞.
#[test]
fn depth_matches_closed_forms() {
    // Odd image sizes put pixel (320, 240) on the optical axis.
    let cam = Camera::look_at(
        "c",
        Point3::origin(),
        Point3::new(0.0, 1.0, 0.0),
        641,
        481,
        60f64.to_radians(),
    );
    let rays = CameraRays::new(&cam);
    let on_ray = |x: u32, y: u32, dist: f64| cam.centre() + cam.ray(&Point2::new(x as f64, y as f64)) * dist;
    let tilt = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), 0.3);
    let pixels = [(320, 240), (500, 150), (120, 300), (180, 90)];
    let shapes = [
        sphere(on_ray(320, 240, 4.0), 0.15),
        sphere(on_ray(500, 150, 3.7), 0.1),
        capsule(on_ray(120, 300, 3.2), 0.05, 0.2),
        Shape {
            kind: ShapeKind::Ellipsoid {
                radii: Vector3::new(0.12, 0.08, 0.2),
            },
            body: 0,
            centre: on_ray(180, 90, 4.7),
            rotation: *tilt.matrix(),
        },
    ];
    let marker = [on_ray(420, 330, 2.7)];
    let mut r = Renderer::new(&shapes, 1, RenderOptions::default()).unwrap();
    r.update(&shapes, &marker);
    let img = r.render(&rays, None);
    let depth = |(x, y): (u32, u32)| img.depth[img.index(x, y)] as f64;
    let expected = |c: &Point3<f64>, reach: f64| {
        let pc = cam.to_camera(c);
        (pc.norm() - reach) * pc.z / pc.norm()
    };
    let e = &shapes[3];
    let ShapeKind::Ellipsoid { radii } = e.kind else {
        unreachable!()
    };
    let u = (e.centre - cam.centre()).normalize();
    let reaches = [
        0.15,
        0.1,
        0.05 * shapes[2].centre.coords.norm() / shapes[2].centre.xy().coords.norm(),
        1.0 / (e.rotation.transpose() * u).component_div(&radii).norm(),
    ];
    assert!(
        (depth(pixels[0]) - (4.0 - 0.15)).abs() < 1e-3,
        "on the axis: {}",
        depth(pixels[0])
    );
    for ((s, &px), &reach) in shapes.iter().zip(&pixels).zip(&reaches) {
        let (got, want) = (depth(px), expected(&s.centre, reach));
        assert!(
            (got - want).abs() < 1e-3,
            "{:?}: depth {got:.5} m, closed form {want:.5} m",
            s.kind
        );
    }
    assert!((depth((420, 330)) - expected(&marker[0], 0.007)).abs() < 1e-3, "marker");
    assert_eq!(img.marker[img.index(420, 330)], 0);
    assert_eq!(img.depth[0], f32::INFINITY);
    assert_eq!(img.marker[0], NO_MARKER);
    assert_eq!(img.intensity[0], 10);
}

/// A body in front of a camera, for the determinism tests: the humanoid's shapes and markers.
fn humanoid_frame() -> (Vec<Shape>, Vec<Point3<f64>>) {
    let subject = trellis_model::subject::Subject::humanoid("fullbody").expect("humanoid");
    let mut data = subject.data();
    subject.set_pose(&mut data, &subject.a_pose(0.0, 0.0, 0.4));
    (subject.shapes(&data), subject.markers(&data))
}

/// (e) Same scene and seed → identical images and detections, whatever the thread count;
/// the detector's partial noise gives the blobs of the fully exposed image.
#[test]
fn rendering_and_detection_are_deterministic() {
    let (shapes, markers) = humanoid_frame();
    let cam = camera_at(Point3::new(3.0, -3.0, 1.5), Point3::new(0.0, 0.0, 1.0));
    let rays = CameraRays::new(&cam);
    let sensor = SensorSpec {
        detector: Detector::Image,
        false_alarms: 3.0,
        ..SensorSpec::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut r = Renderer::new(&shapes, markers.len(), sensor.render_options()).unwrap();
            r.update(&shapes, &markers);
            let clean = r.render(&rays, None);
            let mut det = ImageDetector::new();
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let frame = det.detect(&sensor, &r, &rays, &mut rng);
            let (image, rendered) = det.image();
            (clean, frame, image.to_vec(), rendered.clone())
        })
    };
    let (clean1, frame1, image1, rendered1) = run(1);
    let (clean2, frame2, image2, rendered2) = run(2);
    assert_eq!(clean1, clean2);
    assert_eq!(frame1, frame2);
    assert_eq!(image1, image2);
    assert_eq!(rendered1, rendered2);
    assert!(frame1.detections.len() > 20, "{} detections", frame1.detections.len());
    assert!(
        clean1.intensity.iter().any(|&v| (40..=70).contains(&v)),
        "the body is drawn"
    );
    // The full exposure with the same key gives the detector's image and its blobs.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let drawn: Vec<bool> = (0..markers.len())
        .map(|_| rng.gen::<f64>() < sensor.detect_prob)
        .collect();
    let n_fa =
        rand_distr::Distribution::sample(&rand_distr::Poisson::new(sensor.false_alarms).unwrap(), &mut rng) as usize;
    let spots: Vec<Point2<f64>> = (0..n_fa)
        .map(|_| Point2::new(rng.gen_range(-0.5..639.5), rng.gen_range(-0.5..479.5)))
        .collect();
    let key: u64 = rng.gen();
    let mut r = Renderer::new(&shapes, markers.len(), sensor.render_options()).unwrap();
    r.update(&shapes, &markers);
    let render = r.render(&rays, Some(&drawn));
    assert_eq!(render, rendered1);
    let mut full = Vec::new();
    expose(
        &render.intensity,
        640,
        480,
        &spots,
        250.0,
        sensor.pixel_noise,
        key,
        &mut full,
    );
    assert_eq!(full, image1);
    let blobs = BlobFinder::new().find(
        &full,
        640,
        480,
        sensor.threshold,
        sensor.min_blob_area,
        &render.footprints,
    );
    assert_eq!(blobs.len(), frame1.detections.len());
    for b in &blobs {
        assert!(frame1.detections.contains(&b.centroid));
    }
}

/// λ_D and λ_FA: on a small camera with well-separated markers, the detection count is
/// λ_D · markers + λ_FA per camera-frame on average, and false alarms are labelled so.
#[test]
fn misses_and_false_alarms_follow_their_rates() {
    let cam = Camera::look_at(
        "c",
        Point3::origin(),
        Point3::new(0.0, 1.0, 0.0),
        160,
        120,
        60f64.to_radians(),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    // At 0.8 m a marker is ~1.2 px in radius: always above the threshold.
    let markers = marker_grid(&cam, 0.8, 20.0, &mut rng);
    let sensor = SensorSpec {
        detector: Detector::Image,
        detect_prob: 0.7,
        false_alarms: 1.5,
        ..SensorSpec::default()
    };
    let mut r = Renderer::new(&[], markers.len(), sensor.render_options()).unwrap();
    r.update(&[], &markers);
    let rays = CameraRays::new(&cam);
    let mut det = ImageDetector::new();
    let (mut hits, mut fas, frames) = (0usize, 0usize, 400);
    for k in 0..frames {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        rng.set_stream(k);
        let f = det.detect(&sensor, &r, &rays, &mut rng);
        for l in &f.labels {
            match l {
                Label::FalseAlarm => fas += 1,
                Label::Markers(m) => hits += m.len(),
            }
        }
    }
    let n = markers.len() as f64;
    let hit_rate = hits as f64 / (frames as f64 * n);
    let fa_rate = fas as f64 / frames as f64;
    // σ(hit rate) = sqrt(0.21 / (400 n)) ≈ 0.004 for n = 35; a spot can land on a marker's
    // blob (≈ 1% of the image), so the false-alarm rate is a little under 1.5 (σ ≈ 0.06).
    assert!((hit_rate - 0.7).abs() < 0.02, "hit rate {hit_rate} over {n} markers");
    assert!((fa_rate - 1.5).abs() < 0.2, "false alarms {fa_rate}");
}

/// (f) The library side of `trellis simulate --images`: a 0.2 s clip of the paper's scene
/// with the image detector, images written into the sequence folder and read back.
#[test]
fn simulate_with_images_writes_readable_files() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut scene = trellis_sim::Scene::load(&root.join("scenes/paper.toml")).unwrap();
    scene
        .apply(&trellis_sim::Overrides {
            duration: Some(0.2),
            ..Default::default()
        })
        .unwrap();
    scene.sensor.detector = Detector::Image;
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("seq");
    let staging = trellis_model::Staging::new(&out).unwrap();
    let seq = trellis_sim::simulate::simulate_with_images(
        &scene,
        &|img| trellis_sim::render::write_camera_image(&staging.path().join("images"), img),
        &|_| {},
    )
    .unwrap();
    staging.commit(&seq).unwrap();
    // Determinism of the whole pipeline across thread counts, images included.
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let again = one.install(|| trellis_sim::simulate(&scene, &|_| {})).unwrap();
    assert_eq!(seq.observations, again.observations);
    assert_eq!(seq.truth, again.truth);
    let frames = scene.frames();
    assert_eq!(frames, 5);
    for c in 0..2 {
        for f in 0..frames {
            let dir = out.join(format!("images/cam{c}"));
            let (w, h, px) = read_png(&dir.join(format!("{f:06}.png"))).unwrap();
            assert_eq!((w, h, px.len()), (640, 480, 640 * 480));
            let (w, h, z) = read_depth_exr(&dir.join(format!("{f:06}_depth.exr"))).unwrap();
            assert_eq!((w, h, z.len()), (640, 480, 640 * 480));
            assert!(z.iter().any(|d| d.is_infinite()) && z.iter().any(|d| (2.0..8.0).contains(d)));
            // As many blobs in the written image as detections in the observations.
            let blobs = BlobFinder::new().find(&px, w, h, scene.sensor.threshold, scene.sensor.min_blob_area, &[]);
            assert_eq!(blobs.len(), seq.observations.frames[f].cameras[c].len());
        }
    }
}
