//! Benchmark of the k-best kernels, per call: the 25 best of dense uniform 50×50 matrices
//! (`murty_k_best`) and the tracker's per-camera case, 4 best of 39 × (39 + 39) gated frames
//! (`k_best`, through components). Prints the median and quartiles over all calls.
//!
//!   cargo bench -p trellis-tracker --bench murty -- [dense|tracker] [--reps N] [--seeds N] [--raw]
//!   cargo bench -p trellis-tracker --bench murty -- --dump DIR
//!
//! `--dump` writes the dense matrices (`dense50_s<seed>.f64`, row-major little-endian `f64`)
//! and our 25 costs for each (`dense50_s<seed>.costs`, one per line), so another
//! implementation can be timed on identical inputs and checked against the same answers; and
//! both lists in full (`dense50_s<seed>.k25`, `tracker39_s<seed>.k4`), to compare builds.
//! `--raw` prints every call's time (µs, one a line) instead of the summary, for pooling
//! runs alternated with another build or implementation.
use std::hint::black_box;
use std::time::Instant;

use trellis_tracker::assign::{bench as gen, k_best, murty_k_best, CostMatrix};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let flag = |name: &str| args.iter().position(|a| a == name).map(|i| args[i + 1].clone());
    let reps: usize = flag("--reps").map_or(200, |s| s.parse().expect("--reps N"));
    let seeds: u64 = flag("--seeds").map_or(5, |s| s.parse().expect("--seeds N"));
    let dense: Vec<CostMatrix> = (1..=seeds).map(|s| gen::dense_uniform(50, 50, s)).collect();
    if let Some(dir) = flag("--dump") {
        std::fs::create_dir_all(&dir).expect("dump dir");
        for (s, m) in (1..=seeds).zip(&dense) {
            let bytes: Vec<u8> = m.data().iter().flat_map(|x| x.to_le_bytes()).collect();
            std::fs::write(format!("{dir}/dense50_s{s}.f64"), bytes).expect("write matrix");
            let costs: String = murty_k_best(m, 25)
                .iter()
                .map(|a| format!("{:.17e}\n", a.cost))
                .collect();
            std::fs::write(format!("{dir}/dense50_s{s}.costs"), costs).expect("write costs");
            write_list(&format!("{dir}/dense50_s{s}.k25"), &murty_k_best(m, 25));
            write_list(
                &format!("{dir}/tracker39_s{s}.k4"),
                &k_best(&gen::tracker_frame(39, 39, s), 4),
            );
        }
        return;
    }
    let raw = args.iter().any(|a| a == "--raw");
    let report = |what: &str, t: &[f64], inputs: u64| {
        if raw {
            t.iter().for_each(|x| println!("{x:.3}"));
        } else {
            report(what, t, inputs);
        }
    };
    let which = args.iter().find(|a| !a.starts_with("--") && a.parse::<u64>().is_err());
    if which.is_none_or(|w| w == "dense") {
        let t = per_call(&dense, reps, |m| drop(black_box(murty_k_best(m, 25))));
        report(
            &format!("25 best of dense uniform 50×50 (murty_k_best), {seeds} seeds × {reps}"),
            &t,
            seeds,
        );
    }
    if which.is_none_or(|w| w == "tracker") {
        let frames: Vec<CostMatrix> = (1..=seeds).map(|s| gen::tracker_frame(39, 39, s)).collect();
        let t = per_call(&frames, 10 * reps, |m| drop(black_box(k_best(m, 4))));
        report(
            &format!(
                "4 best of tracker frame 39×(39+39) (k_best), {seeds} seeds × {}",
                10 * reps
            ),
            &t,
            seeds,
        );
    }
}

/// Times each call separately, the inputs taken in turn (so drift hits all of them alike),
/// after one untimed round.
fn per_call(inputs: &[CostMatrix], reps: usize, f: impl Fn(&CostMatrix)) -> Vec<f64> {
    inputs.iter().for_each(&f);
    let mut t = Vec::with_capacity(reps * inputs.len());
    for _ in 0..reps {
        for m in inputs {
            let start = Instant::now();
            f(black_box(m));
            t.push(start.elapsed().as_secs_f64() * 1e6);
        }
    }
    t
}

/// One assignment a line: its cost (bits in hex, then decimal) and its columns.
fn write_list(path: &str, list: &[trellis_tracker::assign::Assignment]) {
    let text: String = list
        .iter()
        .map(|a| format!("{:016x} {:.17e} {:?}\n", a.cost.to_bits(), a.cost, a.row_to_col))
        .collect();
    std::fs::write(path, text).expect("write list");
}

/// Median and quartiles of all calls, then the median per input (`t` interleaves `inputs`).
fn report(what: &str, t: &[f64], inputs: u64) {
    let sorted = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v
    };
    let q = |v: &[f64], p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    let all = sorted(t.to_vec());
    let per: Vec<String> = (0..inputs as usize)
        .map(|i| {
            let v = sorted(t.iter().skip(i).step_by(inputs as usize).copied().collect());
            format!("{:.1}", q(&v, 0.5))
        })
        .collect();
    println!(
        "{what}: median {:.1} µs (quartiles {:.1} – {:.1}); per seed {}",
        q(&all, 0.5),
        q(&all, 0.25),
        q(&all, 0.75),
        per.join(" ")
    );
}
