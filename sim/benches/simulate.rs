//! Benchmark: whole-pipeline simulation speed (choreography, MuJoCo kinematics, Embree
//! occlusion, analytic detector) of `scenes/studio8.toml` on one core, and the cost of
//! writing the sequence folder. Run with `cargo bench -p trellis-sim --bench simulate`.
use std::path::Path;
use std::time::Instant;
use trellis_model::Staging;
use trellis_sim::{simulate, Scene};

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let scene = Scene::load(&root.join("scenes/studio8.toml")).expect("studio8 scene");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("thread pool");
    let frames = scene.frames();
    // Warm-up, then the best of three.
    let mut best = f64::INFINITY;
    let mut seq = None;
    for _ in 0..4 {
        let t = Instant::now();
        let s = pool.install(|| simulate(&scene, &|_| {})).expect("simulation");
        best = best.min(t.elapsed().as_secs_f64());
        seq = Some(s);
    }
    let seq = seq.expect("at least one run");
    let cams = seq.rig.cameras.len();
    println!(
        "studio8 ({} cameras, {} markers, {} frames): {:.1} µs/frame, {:.0} frames/s on one core",
        cams,
        seq.meta.markers.len(),
        frames,
        1e6 * best / frames as f64,
        frames as f64 / best
    );
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("seq");
    let t = Instant::now();
    Staging::new(&out).and_then(|s| s.commit(&seq)).expect("write");
    let w = t.elapsed().as_secs_f64();
    println!(
        "writing the folder: {:.1} µs/frame ({:.0} frames/s)",
        1e6 * w / frames as f64,
        frames as f64 / w
    );
}
