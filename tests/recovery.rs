//! Start-up and recovery without truth (issue 4, item 6): the tracker finds the subject from
//! the first frames wherever it starts and however it faces, and finds it again after a camera
//! drops out or the subject leaves the view for a second. The sequences are the simulator's
//! (`scenes/paper.toml`); the truth is read only to build the disturbances and to score.
use std::path::Path;
use std::process::Command;
use trellis_model::truth::Label;
use trellis_model::FrameResult;
use trellis_model::ObservedSequence;
use trellis_model::Truth;
use trellis_tracker::{Tracker, TrackerConfig};

/// Simulates `seconds` of `scenes/paper.toml` with `seed` into `dir`; returns what the tracker
/// may read and the truth, both through the model's readers.
fn simulate(dir: &Path, seed: u64, seconds: f64) -> (ObservedSequence, Truth) {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_trellis"))
        .args(["simulate", "--scene", scene.to_str().unwrap()])
        .args(["--seed", &seed.to_string(), "--duration", &seconds.to_string()])
        .args(["--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let seq = ObservedSequence::load(dir).unwrap();
    let truth = seq.load_truth(dir).unwrap();
    (seq, truth)
}

/// Tracks `frames` (the sequence in `dir`, perhaps disturbed) with the default tracker; returns
/// the best path and, per frame, the root position (x, y) of that frame's best hypothesis.
fn track(dir: &Path, frames: &[Vec<Vec<nalgebra::Point2<f64>>>]) -> (Vec<FrameResult>, Vec<Option<(f64, f64)>>) {
    let seq = ObservedSequence::load(dir).unwrap();
    let mut t = Tracker::new(seq.subject, seq.rig, TrackerConfig::default(), seq.meta.fps);
    let mut roots = Vec::new();
    for (k, f) in frames.iter().enumerate() {
        t.push(f);
        roots.push(t.hypotheses(k)[0].qpos.as_ref().map(|q| (q[0], q[1])));
    }
    (t.best_path(), roots)
}

/// Fraction of the detections of frames `range` labelled as the truth labels them (a merged
/// blob counts as right under either of its markers).
fn accuracy(truth: &Truth, out: &[FrameResult], range: std::ops::Range<usize>) -> f64 {
    let (mut ok, mut n) = (0, 0);
    for f in range {
        for (c, dets) in truth.labels[f].iter().enumerate() {
            for (d, t) in dets.iter().enumerate() {
                let got = out[f].labels[c][d];
                ok += match t {
                    Label::FalseAlarm => got.is_none(),
                    Label::Markers(ms) => got.is_some_and(|m| ms.contains(&m)),
                } as usize;
                n += 1;
            }
        }
    }
    ok as f64 / n as f64
}

#[test]
fn the_subject_is_found_wherever_it_starts_and_however_it_faces() {
    let tmp = tempfile::tempdir().unwrap();
    let mut starts = Vec::new();
    for seed in 1..=4 {
        let dir = tmp.path().join(format!("seq{seed}"));
        let (seq, truth) = simulate(&dir, seed, 1.5);
        // Premise: where the truth starts (root position and heading).
        let q = &truth.poses[0];
        starts.push((q[0], q[1], 2.0 * q[6].atan2(q[3])));
        let frames: Vec<_> = seq.observations.frames.iter().map(|f| f.cameras.clone()).collect();
        let (out, _) = track(&dir, &frames);
        let acc = accuracy(&truth, &out, 0..frames.len());
        assert!(acc > 0.98, "seed {seed}: {acc:.4} of the first 1.5 s labelled right");
    }
    let spread = |f: fn(&(f64, f64, f64)) -> f64| {
        let v: Vec<f64> = starts.iter().map(f).collect();
        v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
    };
    let headings: Vec<f64> = starts.iter().map(|s| s.2.to_degrees()).collect();
    let span = (0..headings.len())
        .flat_map(|a| (0..headings.len()).map(move |b| (a, b)))
        .map(|(a, b)| {
            (headings[a] - headings[b])
                .rem_euclid(360.0)
                .min((headings[b] - headings[a]).rem_euclid(360.0))
        })
        .fold(0.0, f64::max);
    assert!(
        spread(|s| s.0) > 0.5 && spread(|s| s.1) > 0.5 && span > 90.0,
        "premise: the starts differ in place and heading: {starts:?}"
    );
}

#[test]
fn the_subject_is_found_again_after_a_camera_drops_out_or_it_leaves_the_view() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    let (seq, truth) = simulate(&dir, 2, 8.0);
    let frames: Vec<Vec<Vec<nalgebra::Point2<f64>>>> =
        seq.observations.frames.iter().map(|f| f.cameras.clone()).collect();
    let n = frames.len();
    // One second (25 frames) of trouble, then 3 s to score from 1 s after it ends.
    let gap = 75..100;
    let after = 125..n;
    let undisturbed = accuracy(&truth, &track(&dir, &frames).0, after.clone());
    assert!(
        undisturbed > 0.99,
        "premise: the undisturbed sequence tracks ({undisturbed:.4})"
    );

    // Camera 1 sends nothing for a second.
    let mut dropped = frames.clone();
    dropped[gap.clone()].iter_mut().for_each(|f| f[1].clear());
    let acc = accuracy(&truth, &track(&dir, &dropped).0, after.clone());
    assert!(
        acc > 0.98,
        "after camera 1 dropped out: {acc:.4} (undisturbed {undisturbed:.4})"
    );

    // The subject leaves the view: for a second the cameras see only clutter.
    let mut away = frames.clone();
    for (k, f) in away.iter_mut().enumerate().take(gap.end).skip(gap.start) {
        for (c, dets) in f.iter_mut().enumerate() {
            let mut d = 0;
            dets.retain(|_| {
                d += 1;
                truth.labels[k][c][d - 1] == Label::FalseAlarm
            });
        }
    }
    let (out, roots) = track(&dir, &away);
    // With nothing to see, the estimate stays about where the subject was last seen (it once
    // flew metres away, its prior having forgotten how well the pose was known).
    let (x0, y0) = roots[gap.start - 1].expect("tracking before the gap");
    let drift = roots[gap.clone()]
        .iter()
        .flatten()
        .map(|(x, y)| (x - x0).hypot(y - y0))
        .fold(0.0, f64::max);
    assert!(
        drift < 1.0,
        "the estimate drifted {drift:.2} m while the subject was away"
    );
    // When it is back (here, a second later, in another pose), it is found facing the right way:
    // a symmetric marker set also fits the subject read facing backwards.
    let acc = accuracy(&truth, &out, after);
    assert!(
        acc > 0.98,
        "after the subject was out of view: {acc:.4} (undisturbed {undisturbed:.4})"
    );
}
