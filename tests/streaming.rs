//! Tracking in a fixed window (`Tracker::with_window`) gives exactly the answer of the tracker
//! that keeps every frame, while deciding and dropping frames as it goes; a window too short
//! for the paths to meet forces decisions by pruning (counted in the warnings) and still gives
//! one well-formed answer per frame. And `trellis track`, which streams its input and output,
//! writes the same files as the whole-sequence writer.
use std::path::Path;
use std::process::Command;
use trellis_model::result::{labels_csv, pose_csv, write_results, Measured};
use trellis_model::{FrameResult, ObservedSequence};
use trellis_tracker::{Tracker, TrackerConfig};

fn simulate(dir: &Path, seconds: &str, seed: &str) -> std::path::PathBuf {
    let out = dir.join(format!("seq-{seed}"));
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_trellis"))
        .args([
            "simulate",
            "--scene",
            scene.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--duration", seconds, "--seed", seed])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// The best path of a tracker that keeps every frame, and (decided during the run, decided at
/// the end, warnings) of one with a window of `window` frames.
fn both(
    seq: &ObservedSequence,
    cfg: &TrackerConfig,
    window: usize,
) -> (Vec<FrameResult>, (usize, Vec<FrameResult>, Vec<String>)) {
    let new = || Tracker::new(seq.subject.clone(), seq.rig.clone(), cfg.clone(), seq.meta.fps);
    let mut whole = new();
    let mut windowed = new().with_window(window);
    let mut decided = Vec::new();
    for f in &seq.observations.frames {
        whole.push(&f.cameras);
        windowed.push(&f.cameras);
        decided.extend(windowed.take_decided());
    }
    let during = decided.len();
    decided.extend(windowed.rest_of_best_path());
    (whole.best_path(), (during, decided, windowed.warnings()))
}

#[test]
fn a_window_decides_frames_as_it_goes_and_changes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = ObservedSequence::load(&simulate(tmp.path(), "12", "2")).unwrap();
    let n = seq.meta.frames;
    // The shape fit off (settled from the start) and on (decisions wait for its last fit).
    let mut off = TrackerConfig::default();
    off.shape.enabled = false;
    for (what, cfg) in [("shape fit off", off), ("default", TrackerConfig::default())] {
        let (whole, (during, windowed, warnings)) = both(&seq, &cfg, 250);
        assert_eq!(windowed.len(), n, "{what}");
        assert!(
            during > n / 4,
            "{what}: only {during} of {n} frames decided while tracking"
        );
        assert_eq!(windowed, whole, "{what}: the window changed the answer");
        assert!(warnings.iter().all(|w| !w.contains("pruning")), "{what}: {warnings:?}");
    }
}

#[test]
fn a_window_too_short_for_the_paths_to_meet_prunes_and_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = ObservedSequence::load(&simulate(tmp.path(), "6", "1")).unwrap();
    let cfg = TrackerConfig::default();
    // L + 2 frames: the least the fixed-lag output allows.
    let (whole, (_, windowed, warnings)) = both(&seq, &cfg, 0);
    assert_eq!(windowed.len(), whole.len());
    for (w, f) in windowed.iter().zip(&seq.observations.frames) {
        assert_eq!(w.labels.len(), f.cameras.len());
        for (l, d) in w.labels.iter().zip(&f.cameras) {
            assert_eq!(l.len(), d.len());
        }
    }
    let pruned = warnings.iter().any(|w| w.contains("decided by pruning"));
    // Either the paths always met within L + 2 frames (then the answer is the same), or the
    // pruning was reported.
    assert!(pruned || windowed == whole, "{warnings:?}");
}

#[test]
fn track_streams_the_same_files_as_the_whole_sequence_writer() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = simulate(tmp.path(), "8", "3");
    let res = tmp.path().join("res");
    let o = Command::new(env!("CARGO_BIN_EXE_trellis"))
        .args(["track", dir.to_str().unwrap(), "--out", res.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let seq = ObservedSequence::load(&dir).unwrap();
    let (rig, observations) = (seq.rig.clone(), seq.observations.clone());
    let run = trellis_tracker::run::track_sequence(seq, TrackerConfig::default(), &|| {});
    let read = |f: &str| std::fs::read_to_string(res.join(f)).unwrap();
    let names = &run.subject.marker_names;
    assert_eq!(read("labels.csv"), labels_csv(&run.best, names));
    assert_eq!(read("labels_online.csv"), labels_csv(&run.online, names));
    assert_eq!(read("pose.csv"), pose_csv(&run.best, &run.subject));
    assert_eq!(read("subject.xml"), run.subject.xml);
    // The files written at the end from what the stream kept: the same bytes as the whole
    // writer's (markers.c3d measured against each frame's detections as it was decided).
    let whole = tmp.path().join("whole");
    let measured = Measured {
        rig: &rig,
        observations: &observations,
        fill_gaps: false,
    };
    write_results(
        &whole,
        &run.best,
        Some(&run.online),
        &run.subject,
        &run.summary,
        measured,
    )
    .unwrap();
    for f in ["pose.bvh", "markers.c3d"] {
        let (streamed, written) = (
            std::fs::read(res.join(f)).unwrap(),
            std::fs::read(whole.join(f)).unwrap(),
        );
        assert!(streamed == written, "{f} differs from the whole writer's");
    }
}

/// `DetectionStream` gives the frames `Observations::load` gives — rows in frame order
/// (streamed) or not (read whole), with blank lines and non-finite values — counts every
/// non-finite detection though it keeps only the first hundred texts, and refuses a bad line
/// at `open`, naming it.
#[test]
fn the_detection_stream_reads_what_the_whole_reader_reads() {
    use trellis_model::{DetectionStream, Observations};
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("detections.csv");
    let mut rows = vec!["frame,camera,x,y".to_string()];
    for f in 0..30 {
        for c in 0..3 {
            for d in 0..(f + c) % 4 {
                rows.push(format!("{f},{c},{}.25,{}", 10 * d + c, f));
            }
        }
        if f % 7 == 0 {
            rows.push(String::new());
        }
    }
    for i in 0..150 {
        rows.push(format!("29,1,NaN,{i}"));
    }
    let mut shuffled = rows.clone();
    shuffled[1..].reverse();
    for (what, lines, frames) in [
        ("ordered", &rows, 30),
        ("reversed", &shuffled, 30),
        ("longer", &rows, 33),
    ] {
        std::fs::write(&path, lines.join("\n") + "\n").unwrap();
        let (whole, w) = Observations::load(&path, frames, 3).unwrap();
        let stream = DetectionStream::open(&path, frames, 3).unwrap();
        assert_eq!(stream.warned, w.len(), "{what}");
        assert_eq!(stream.warnings.len(), 101, "{what}: a hundred texts and a count");
        let streamed: Vec<_> = stream.map(|f| f.unwrap()).collect();
        // (NaN is not equal to itself: compared as printed.)
        assert_eq!(format!("{streamed:?}"), format!("{:?}", whole.frames), "{what}");
    }
    let mut bad = rows.clone();
    bad.push("12,1,3.0".into());
    std::fs::write(&path, bad.join("\n")).unwrap();
    let e = DetectionStream::open(&path, 30, 3)
        .err()
        .expect("a missing field")
        .to_string();
    assert!(e.contains(&format!("detections.csv:{}:", bad.len())), "{e}");
}
