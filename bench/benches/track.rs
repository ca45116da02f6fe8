//! Benchmark: tracking speed on `scenes/paper.toml` (2 cameras, 25 fps, 15 markers) with the
//! default I and J, all cores (rayon), with the per-stage breakdown; plus the k-best
//! assignment kernels; and the time without the visibility solve, timed alternately with the
//! default. Run with `cargo bench -p trellis-bench --bench track`; `-- --murty [ROUNDS]` times
//! only the 25 best of 50×50, printing the median of 200 calls per round (`--raw`: every call,
//! in µs), for side-by-side comparisons that the tracking part would take minutes away from.
use std::path::Path;
use std::time::Instant;
use trellis_model::Subject;
use trellis_sim::{simulate, Scene};
use trellis_tracker::assign::{bench as gen, k_best, murty_k_best, solve};
use trellis_tracker::{Tracker, TrackerConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(at) = args.iter().position(|a| a == "--murty") {
        let rounds = args.get(at + 1).and_then(|a| a.parse().ok()).unwrap_or(1);
        murty_only(rounds, args.iter().any(|a| a == "--raw"));
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut scene = Scene::load(&root.join("scenes/paper.toml")).expect("paper scene");
    let seqs: Vec<_> = (1..=3)
        .map(|seed| {
            scene.seed = seed;
            simulate(&scene, &|_| {}).expect("simulation")
        })
        .collect();
    // The default, then without the visibility solve, back to back: the machine's speed
    // drifts by more than the difference, so only figures taken together compare.
    let default = TrackerConfig::default();
    let paper_update = TrackerConfig {
        visibility_solve: false,
        ..TrackerConfig::default()
    };
    // Alternated sequence by sequence, three rounds, so a drift in between hits both alike.
    let (mut secs, mut secs_paper, mut stages, mut frames) = (0.0, 0.0, [0.0f64; 3], 0usize);
    for _ in 0..3 {
        for seq in &seqs {
            let (t, st, n) = track_one(seq, &default);
            secs += t;
            stages.iter_mut().zip(st).for_each(|(a, b)| *a += b);
            frames += n;
            secs_paper += track_one(seq, &paper_update).0;
        }
    }
    let ms = 1e3 * secs / frames as f64;
    let ms_paper = 1e3 * secs_paper / frames as f64;
    println!(
        "paper.toml, I = {}, J = {}, {} threads: {:.2} ms/frame, {:.0} frames/s ({:.1}× real time at 25 fps)",
        default.states,
        default.hypotheses,
        rayon::current_num_threads(),
        ms,
        1e3 / ms,
        40.0 / ms
    );
    let per = |v: f64| 1e3 * v / frames as f64;
    println!(
        "  stage CPU time per frame (summed over threads): association {:.2} ms, visibility {:.2} ms, pose solving {:.2} ms",
        per(stages[0]),
        per(stages[1]),
        per(stages[2])
    );
    println!(
        "  without the visibility solve: {ms_paper:.2} ms/frame ({:.2}× the time)",
        ms / ms_paper
    );
    let time = |n: usize, f: &mut dyn FnMut()| {
        let t = Instant::now();
        for _ in 0..n {
            f();
        }
        1e6 * t.elapsed().as_secs_f64() / n as f64
    };
    let m30 = gen::dense_uniform(30, 30, 1);
    let m50 = gen::dense_uniform(50, 50, 2);
    let frame = gen::tracker_frame(15, 20, 3);
    println!(
        "  LAP 30×30: {:.1} µs; 50×50: {:.1} µs",
        time(200, &mut || drop(solve(&m30))),
        time(200, &mut || drop(solve(&m50)))
    );
    println!(
        "  25 best of 50×50 (Murty): {:.0} µs",
        time(200, &mut || drop(murty_k_best(&m50, 25)))
    );
    println!(
        "  tracker frame 15×(20+15), J = 10, components + Murty: {:.1} µs",
        time(500, &mut || drop(k_best(&frame, 10)))
    );
}

/// The median time of 200 calls of the 25 best of the 50×50 matrix, per round, in ms.
fn murty_only(rounds: usize, raw: bool) {
    let m50 = gen::dense_uniform(50, 50, 2);
    for _ in 0..20 {
        drop(murty_k_best(&m50, 25));
    }
    for _ in 0..rounds {
        let mut t: Vec<f64> = (0..200)
            .map(|_| {
                let s = Instant::now();
                drop(murty_k_best(&m50, 25));
                s.elapsed().as_secs_f64()
            })
            .collect();
        if raw {
            t.iter().for_each(|x| println!("{:.2}", 1e6 * x));
        }
        t.sort_by(f64::total_cmp);
        println!("{:.4}", 1e3 * t[t.len() / 2]);
    }
}

/// Tracks one sequence with `cfg`: seconds, stage CPU seconds, frames.
fn track_one(seq: &trellis_model::Sequence, cfg: &TrackerConfig) -> (f64, [f64; 3], usize) {
    let subject = Subject::from_xml(&seq.subject_xml, &seq.meta.markers).expect("subject");
    let mut tracker = Tracker::new(subject, seq.rig.clone(), cfg.clone(), seq.meta.fps);
    let t = Instant::now();
    for f in &seq.observations.frames {
        tracker.push(&f.cameras);
    }
    let _ = tracker.best_path();
    let secs = t.elapsed().as_secs_f64();
    let st = tracker.stage_times();
    (
        secs,
        [st.association, st.visibility, st.solving],
        seq.observations.frames.len(),
    )
}
