//! Rendering and image-detector cost for the full-body subject (39 markers) in the studio8
//! ring (8 cameras at 4.5 m, 640×480, 60°): camera-frames per second of the renderer on all
//! cores and on one, the image detector's own cost per camera-frame (exposure: false-alarm
//! spots and pixel noise; blobs: threshold, components, centroids, truth), and the cost of
//! writing a PNG and an EXR. Run with `cargo bench -p trellis-sim --bench render`.
use nalgebra::Point2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::Instant;
use trellis_model::rig::Rig;
use trellis_model::subject::Subject;
use trellis_sim::image_detect::{complete_exposure, draw_spots, expose_near_threshold, BlobFinder, ImageDetector};
use trellis_sim::render::{write_depth_exr, write_png, CameraRays, Rendered, Renderer};
use trellis_sim::scene::{Detector, SensorSpec};

/// Poses with every hinge uniform within its limits, standing near the volume centre.
fn random_poses(subject: &Subject, n: usize) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    (0..n)
        .map(|_| {
            let mut q = subject.a_pose(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(0.0..6.3),
            );
            for j in &subject.joints {
                q[j.qpos] = rng.gen_range(j.range[0]..=j.range[1]);
            }
            q
        })
        .collect()
}

/// Seconds to update and render every camera of every pose, best of `reps` passes.
fn render_all(subject: &Subject, renderer: &mut Renderer, rays: &[CameraRays], poses: &[Vec<f64>], reps: usize) -> f64 {
    let mut data = subject.data();
    let mut out = Rendered::default();
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        for q in poses {
            subject.set_pose(&mut data, q);
            renderer.update(&subject.shapes(&data), &subject.markers(&data));
            for r in rays {
                renderer.render_into(r, None, &mut out);
                black_box(&out);
            }
        }
        best = best.min(t.elapsed().as_secs_f64());
    }
    best
}

fn main() {
    let subject = Subject::humanoid("fullbody").expect("the built-in humanoid loads");
    let rig = Rig::ring(
        8,
        4.5,
        2.5,
        nalgebra::Point3::new(0.0, 0.0, 1.0),
        640,
        480,
        60f64.to_radians(),
    );
    let poses = random_poses(&subject, 25);
    let cams = rig.cameras.len();
    let threads = rayon::current_num_threads();

    let t = Instant::now();
    let rays: Vec<CameraRays> = rig.cameras.iter().map(CameraRays::new).collect();
    println!(
        "per-pixel rays: {:.1} ms per camera (once per sequence)",
        1e3 * t.elapsed().as_secs_f64() / cams as f64
    );

    let sensor = SensorSpec {
        detector: Detector::Image,
        ..SensorSpec::default()
    };
    let mut data = subject.data();
    subject.set_pose(&mut data, &poses[0]);
    let mut renderer =
        Renderer::new(&subject.shapes(&data), subject.n_markers(), sensor.render_options()).expect("Embree device");

    let camera_frames = (poses.len() * cams) as f64;
    let secs = render_all(&subject, &mut renderer, &rays, &poses, 3);
    println!(
        "render 640×480, {} cameras × {} poses, {threads} threads: {:.0} camera-frames/s ({:.2} ms each)",
        cams,
        poses.len(),
        camera_frames / secs,
        1e3 * secs / camera_frames
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("thread pool");
    let secs1 = pool.install(|| render_all(&subject, &mut renderer, &rays, &poses, 2));
    println!(
        "render, 1 thread: {:.0} camera-frames/s ({:.2} ms each)",
        camera_frames / secs1,
        1e3 * secs1 / camera_frames
    );

    // The detector's own work on rendered frames: false-alarm spots and the noise that can
    // cross the threshold, then blobs; and the noise of the whole image (for --images only).
    let mut frames = Vec::new();
    for q in &poses {
        subject.set_pose(&mut data, q);
        renderer.update(&subject.shapes(&data), &subject.markers(&data));
        for r in &rays {
            frames.push(renderer.render(r, None));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut finder = BlobFinder::new();
    let (mut spotted, mut image) = (Vec::new(), Vec::new());
    let (mut t_expose, mut t_blobs, mut t_full, mut blobs) = (f64::INFINITY, f64::INFINITY, f64::INFINITY, 0usize);
    let (sigma, thr) = (sensor.pixel_noise, sensor.threshold);
    for _ in 0..3 {
        let (mut te, mut tb, mut tf) = (0.0, 0.0, 0.0);
        blobs = 0;
        for f in &frames {
            let spots = [Point2::new(rng.gen_range(0.0..639.0), rng.gen_range(0.0..479.0))];
            let key = rng.gen();
            let t = Instant::now();
            spotted.clone_from(&f.intensity);
            draw_spots(&mut spotted, f.width, f.height, &spots, 250.0);
            expose_near_threshold(&spotted, sigma, key, thr, &mut image);
            te += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let b = finder.find(&image, f.width, f.height, thr, sensor.min_blob_area, &f.footprints);
            tb += t.elapsed().as_secs_f64();
            blobs += b.len();
            let t = Instant::now();
            complete_exposure(&spotted, sigma, key, thr, &mut image);
            tf += t.elapsed().as_secs_f64();
        }
        t_expose = t_expose.min(te);
        t_blobs = t_blobs.min(tb);
        t_full = t_full.min(tf);
    }
    let n = frames.len() as f64;
    println!(
        "image detector per camera-frame ({threads} threads): spots + noise near the threshold {:.0} µs, blobs {:.0} µs ({:.1} blobs); noise on the rest of the image (--images) {:.0} µs",
        1e6 * t_expose / n,
        1e6 * t_blobs / n,
        blobs as f64 / n,
        1e6 * t_full / n
    );

    // The whole image detector (draws λ_D, renders, exposes, finds blobs, shuffles).
    let mut det = ImageDetector::new();
    let t = Instant::now();
    let mut dets = 0;
    for (k, q) in poses.iter().enumerate() {
        subject.set_pose(&mut data, q);
        renderer.update(&subject.shapes(&data), &subject.markers(&data));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        rng.set_stream(k as u64);
        for r in &rays {
            dets += det.detect(&sensor, &renderer, r, &mut rng).detections.len();
        }
    }
    let s = t.elapsed().as_secs_f64();
    println!(
        "image detector end to end ({threads} threads): {:.0} camera-frames/s ({:.2} ms each, {:.1} detections)",
        camera_frames / s,
        1e3 * s / camera_frames,
        dets as f64 / camera_frames
    );

    let dir = tempfile::tempdir().expect("temp dir");
    let f = &frames[0];
    let t = Instant::now();
    for i in 0..10 {
        write_png(&dir.path().join(format!("{i}.png")), f.width, f.height, &f.intensity).expect("png");
    }
    let png = t.elapsed().as_secs_f64() / 10.0;
    let t = Instant::now();
    for i in 0..10 {
        write_depth_exr(&dir.path().join(format!("{i}.exr")), f.width, f.height, &f.depth).expect("exr");
    }
    let exr = t.elapsed().as_secs_f64() / 10.0;
    let size = |p: &str| std::fs::metadata(dir.path().join(p)).map(|m| m.len()).unwrap_or(0);
    println!(
        "writing: PNG {:.1} ms ({} kB), EXR {:.1} ms ({} kB) per camera-frame",
        1e3 * png,
        size("0.png") / 1000,
        1e3 * exr,
        size("0.exr") / 1000
    );
}
