//! Occlusion cost per frame for the full-body subject (39 markers) in the studio8 ring (8
//! cameras at 4.5 m, 640×480, 60°): Embree (scene update + commit + every ray) against the
//! analytic test. Run with `cargo bench -p trellis-sim --bench occlusion`.
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::Instant;
use trellis_model::rig::Rig;
use trellis_model::shapes::Shape;
use trellis_model::subject::Subject;
use trellis_sim::occlusion::{analytic_visibility_into, in_view, Occluder, QueryMode};

struct Frame {
    markers: Vec<Point3<f64>>,
    shapes: Vec<Shape>,
}

/// Poses with every hinge uniform within its limits (more self-occlusion than dancing).
fn random_frames(subject: &Subject, n: usize) -> Vec<Frame> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut data = subject.data();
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
            subject.set_pose(&mut data, &q);
            Frame {
                markers: subject.markers(&data),
                shapes: subject.shapes(&data),
            }
        })
        .collect()
}

/// Mean µs per frame of `timed`, each frame's time being its fastest of `reps` runs, so that
/// other load on the machine (preemption) inflates the figure as little as possible. `setup`
/// runs untimed before each timed call; both get `state`.
fn time_frames<S>(
    frames: &[Frame],
    reps: usize,
    state: &mut S,
    mut setup: impl FnMut(&mut S, &Frame),
    mut timed: impl FnMut(&mut S, &Frame),
) -> f64 {
    let mut best = vec![f64::INFINITY; frames.len()];
    for _ in 0..reps {
        for (f, b) in frames.iter().zip(&mut best) {
            setup(state, f);
            let start = Instant::now();
            timed(state, f);
            *b = b.min(start.elapsed().as_secs_f64());
        }
    }
    best.iter().sum::<f64>() * 1e6 / frames.len() as f64
}

fn main() {
    let subject = Subject::humanoid("fullbody").expect("the built-in humanoid loads");
    let rig = Rig::ring(8, 4.5, 2.0, Point3::new(0.0, 0.0, 1.0), 640, 480, 60f64.to_radians());
    let cams = &rig.cameras;
    let frames = random_frames(&subject, 500);
    let reps = 30;
    let mut occ = Occluder::new(&frames[0].shapes).expect("Embree device");

    let rays: usize = frames
        .iter()
        .map(|f| {
            f.markers
                .iter()
                .map(|p| cams.iter().filter(|c| in_view(c, p)).count())
                .sum::<usize>()
        })
        .sum();
    println!(
        "fullbody ({} markers, {} shapes) × {} cameras, {} random poses; {:.0} rays in view per frame; \
         ellipsoid mesh {} triangles",
        frames[0].markers.len(),
        frames[0].shapes.len(),
        cams.len(),
        frames.len(),
        rays as f64 / frames.len() as f64,
        occ.mesh_triangles()
    );

    let view = time_frames(
        &frames,
        reps,
        &mut (),
        |_, _| (),
        |_, f| {
            black_box(
                f.markers
                    .iter()
                    .map(|p| cams.iter().filter(|c| in_view(c, p)).count())
                    .sum::<usize>(),
            );
        },
    );
    let update = time_frames(&frames, reps, &mut occ, |_, _| (), |occ, f| occ.update(&f.shapes));
    let embree = |occ: &mut Occluder, mode| {
        occ.set_query_mode(mode);
        // The rays alone, the update running untimed before them; then the whole frame.
        let mut out = Vec::new();
        let rays = time_frames(
            &frames,
            reps,
            occ,
            |occ, f| occ.update(&f.shapes),
            |occ, f| occ.visibility_into(&f.markers, cams, &mut out),
        );
        let full = time_frames(
            &frames,
            reps,
            occ,
            |_, _| (),
            |occ, f| {
                occ.update(&f.shapes);
                occ.visibility_into(&f.markers, cams, &mut out);
            },
        );
        (rays, full)
    };
    let (single_rays, single_full) = embree(&mut occ, QueryMode::Single);
    let (packet_rays, packet_full) = embree(&mut occ, QueryMode::Packet8);
    let analytic = time_frames(
        &frames,
        reps,
        &mut Vec::new(),
        |_, _| (),
        |out, f| analytic_visibility_into(&f.shapes, &f.markers, cams, out),
    );

    println!("  projection + image test only      {view:7.2} µs/frame");
    println!("  Embree update + commit            {update:7.2} µs/frame");
    println!("  Embree rays, single  (occluded1)  {single_rays:7.2} µs/frame");
    println!("  Embree rays, packets (occluded8)  {packet_rays:7.2} µs/frame");
    println!("  Embree frame, single              {single_full:7.2} µs/frame  (update + commit + all rays)");
    println!("  Embree frame, packets             {packet_full:7.2} µs/frame");
    println!("  analytic frame                    {analytic:7.2} µs/frame");
}
