//! End-to-end tests of `trellis track`, `trellis score` and `trellis dev`: the result folder,
//! a C3D file a real reader (Python's `c3d`) opens, the score's JSON keys, bad input, and a
//! developer tool that agrees with the score.
mod common;
use common::{ok, trellis};
use std::path::Path;
use std::process::Command;

fn scene() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes/paper.toml")
        .to_string_lossy()
        .into_owned()
}

#[test]
fn track_writes_results_that_score_and_a_real_c3d_reader_opens() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, res) = (tmp.path().join("seq"), tmp.path().join("res"));
    let (seq_s, res_s) = (seq.to_str().unwrap(), res.to_str().unwrap());
    ok(&trellis(&[
        "simulate",
        "--scene",
        &scene(),
        "--out",
        seq_s,
        "--duration",
        "3",
        "--seed",
        "2",
    ]));
    let started = std::time::Instant::now();
    ok(&trellis(&["track", seq_s, "--out", res_s]));
    let took = started.elapsed().as_secs_f64();
    // summary.json's wall-clock by stage adds up to its ms_per_frame, which covers loading and
    // writing too, and cannot exceed what the whole command took.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(res.join("summary.json")).unwrap()).unwrap();
    let total = summary["ms_per_frame"].as_f64().unwrap();
    let stages = summary["wall_ms_per_frame"].as_object().unwrap();
    let sum: f64 = stages.values().map(|v| v.as_f64().unwrap()).sum();
    assert!(
        (sum - total).abs() < 1e-9 * total,
        "stages {sum} ms vs {total} ms per frame"
    );
    for stage in ["load", "start-up", "propose", "solve", "relabelling", "output"] {
        assert!(stages.contains_key(stage), "no stage {stage}: {stages:?}");
    }
    let frames = summary["frames"].as_f64().unwrap();
    assert!(
        total * frames / 1e3 <= took,
        "{} s claimed, {took} s taken",
        total * frames / 1e3
    );
    for f in [
        "labels.csv",
        "labels_online.csv",
        "pose.csv",
        "markers.c3d",
        "summary.json",
    ] {
        assert!(res.join(f).is_file(), "missing {f}");
    }
    let truth = std::fs::read_to_string(seq.join("truth/labels.csv")).unwrap();
    let labels = std::fs::read_to_string(res.join("labels.csv")).unwrap();
    assert!(labels.starts_with("frame,camera,detection,label\n"));
    assert_eq!(truth.lines().count(), labels.lines().count(), "one label per detection");
    let o = trellis(&["score", res_s, "--truth", seq_s, "--json"]);
    ok(&o);
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let mut keys: Vec<&str> = json.as_object().unwrap().keys().map(String::as_str).collect();
    keys.sort_unstable();
    let mut want = vec![
        "detection_accuracy",
        "frame_accuracy",
        "marker_recall",
        "false_alarm_rejection",
        "label_swaps",
        "marker_rmse_mm",
        "joint_rmse_deg",
        "frames",
        "ms_per_frame",
        "realtime_factor",
    ];
    want.sort_unstable();
    assert_eq!(keys, want);
    let acc = json["detection_accuracy"].as_f64().unwrap();
    // The A-pose opening and the first moves of a 3 s clip: far better than chance.
    assert!(acc > 0.9, "detection accuracy {acc}");
    // Python's `c3d` reader (installed by scripts/setup.sh) opens the solved markers.
    let script = "import sys, warnings; warnings.simplefilter('ignore'); import c3d\n\
                  r = c3d.Reader(open(sys.argv[1], 'rb'))\n\
                  n = sum(1 for _ in r.read_frames())\n\
                  print(len(r.point_labels), n, r.point_rate)";
    let py = Command::new("python3")
        .args(["-c", script, res.join("markers.c3d").to_str().unwrap()])
        .output()
        .expect("python3 runs");
    assert!(
        py.status.success(),
        "Python c3d could not read the file: {}",
        String::from_utf8_lossy(&py.stderr)
    );
    let out = String::from_utf8_lossy(&py.stdout);
    assert_eq!(
        out.split_whitespace().collect::<Vec<_>>(),
        ["15", "75", "25.0"],
        "{out}"
    );
}

#[test]
fn tracker_survives_bad_detections_and_score_rejects_mismatched_results() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, other, res) = (tmp.path().join("seq"), tmp.path().join("other"), tmp.path().join("res"));
    let (seq_s, other_s, res_s) = (seq.to_str().unwrap(), other.to_str().unwrap(), res.to_str().unwrap());
    ok(&trellis(&[
        "simulate",
        "--scene",
        &scene(),
        "--out",
        seq_s,
        "--duration",
        "2",
    ]));
    ok(&trellis(&[
        "simulate",
        "--scene",
        &scene(),
        "--out",
        other_s,
        "--duration",
        "3",
    ]));
    // NaN and off-image detections, and a frame with no detections at all.
    let path = seq.join("observations/detections.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text
        .lines()
        .map(String::from)
        .filter(|l| !l.starts_with("10,"))
        .collect();
    lines.insert(1, "0,0,NaN,12.0".into());
    lines.insert(2, "0,1,-500.0,20.0".into());
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    let o = trellis(&["track", seq_s, "--out", res_s]);
    ok(&o);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("warning"),
        "no warning for bad detections"
    );
    let labels = std::fs::read_to_string(res.join("labels.csv")).unwrap();
    assert_eq!(labels.lines().count(), lines.len(), "every detection keeps a label");
    assert!(labels.contains("\n0,0,0,FA\n"), "the NaN detection is a false alarm");
    // A result scored against a sequence of another length: exit code 2 with a clear error.
    let o = trellis(&["score", res_s, "--truth", other_s]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("labels.csv"));
    // A rig that does not match the metadata.
    let rig = seq.join("observations/rig.toml");
    let r = std::fs::read_to_string(&rig).unwrap();
    let one = &r[..r.rfind("[[camera]]").unwrap()];
    std::fs::write(&rig, one).unwrap();
    let o = trellis(&["track", seq_s, "--out", res_s]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("rig.toml"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The tracker's output is bit-identical whatever the thread count (hypotheses, limb
/// re-acquisition and the final relabelling all run in parallel).
#[test]
fn tracking_is_bit_identical_on_one_thread_and_on_four() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    let seq_s = seq.to_str().unwrap();
    ok(&trellis(&[
        "simulate",
        "--scene",
        &scene(),
        "--out",
        seq_s,
        "--duration",
        "4",
        "--seed",
        "3",
    ]));
    let run = |threads: &str| {
        let res = tmp.path().join(format!("res{threads}"));
        let o = Command::new(env!("CARGO_BIN_EXE_trellis"))
            .env("RAYON_NUM_THREADS", threads)
            .args(["track", seq_s, "--out", res.to_str().unwrap()])
            .output()
            .unwrap();
        ok(&o);
        ["labels.csv", "labels_online.csv", "pose.csv"].map(|f| std::fs::read(res.join(f)).unwrap())
    };
    let (one, four) = (run("1"), run("4"));
    for (f, (a, b)) in ["labels.csv", "labels_online.csv", "pose.csv"]
        .iter()
        .zip(one.iter().zip(&four))
    {
        assert!(a == b, "{f} differs between 1 and 4 threads");
    }
}

/// `trellis dev quick-eval` on a short sequence: its accuracy is the one `trellis score`
/// gives the same tracker's result, over every detection; a bad path is exit code 2 with an
/// error naming it. The developer tools stay out of `trellis --help`.
#[test]
fn dev_quick_eval_agrees_with_score_and_names_a_bad_path() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, res) = (tmp.path().join("seq"), tmp.path().join("res"));
    let (seq_s, res_s) = (seq.to_str().unwrap(), res.to_str().unwrap());
    ok(&trellis(&[
        "simulate",
        "--scene",
        &scene(),
        "--out",
        seq_s,
        "--duration",
        "2",
        "--seed",
        "2",
    ]));
    ok(&trellis(&["track", seq_s, "--out", res_s]));
    let o = trellis(&["score", res_s, "--truth", seq_s, "--json"]);
    ok(&o);
    let score: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let o = trellis(&["dev", "quick-eval", seq_s]);
    ok(&o);
    let out = String::from_utf8_lossy(&o.stdout);
    // `SEQDIR: 0.9xxx (… ms/frame)` then `all: 0.9xxx (right of total detections)`.
    let per_seq = out
        .lines()
        .find_map(|l| l.strip_prefix(&format!("{seq_s}: ")))
        .unwrap_or_else(|| panic!("no line for the sequence in {out}"));
    let acc: f64 = per_seq.split_whitespace().next().unwrap().parse().unwrap();
    let want = score["detection_accuracy"].as_f64().unwrap();
    assert!((acc - want).abs() < 6e-5, "quick-eval {acc}, score {want}");
    assert!(acc > 0.9, "{out}");
    let all = out.lines().find(|l| l.starts_with("all: ")).expect("a pooled line");
    let detections = std::fs::read_to_string(seq.join("truth/labels.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert!(
        all.ends_with(&format!(" of {detections} detections)")),
        "{all}: expected {detections} detections"
    );

    let missing = tmp.path().join("no-such-sequence");
    let o = trellis(&["dev", "quick-eval", missing.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(missing.to_str().unwrap()), "{err}");

    let help = trellis(&["--help"]);
    assert!(!String::from_utf8_lossy(&help.stdout).contains("\n  dev "));
    let help = trellis(&["dev", "--help"]);
    ok(&help);
    let text = String::from_utf8_lossy(&help.stdout);
    for tool in ["quick-eval", "away", "find-toe", "hyps", "diagnose", "vis-calib"] {
        assert!(text.contains(tool), "`trellis dev --help` does not list {tool}: {text}");
    }
}

/// `dev diagnose` on a varied performer: its "truth" positions are where the markers truly
/// were (truth/markers.csv, the simulated body), not the nominal model's at the true pose —
/// which puts a performer of another stature centimetres off — and its "solved" ones come from
/// the tracker's calibrated body (RESDIR/subject.xml), near the truth.
#[test]
fn diagnose_shows_the_true_and_the_calibrated_body() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, res) = (tmp.path().join("seq"), tmp.path().join("res"));
    let (seq_s, res_s) = (seq.to_str().unwrap(), res.to_str().unwrap());
    let realistic = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/studio-realistic.toml");
    ok(&trellis(&[
        "simulate",
        "--scene",
        realistic.to_str().unwrap(),
        "--out",
        seq_s,
        "--duration",
        "0.3",
        "--seed",
        "3",
    ]));
    ok(&trellis(&["track", seq_s, "--out", res_s]));
    let frame = 20;
    let out = trellis(&["dev", "diagnose", seq_s, res_s, &frame.to_string()]);
    ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    let truth = std::fs::read_to_string(seq.join("truth/markers.csv")).unwrap();
    let triple = |s: &str| -> [f64; 3] {
        let v: Vec<f64> = s.split(',').map(|x| x.trim().parse().unwrap()).collect();
        [v[0], v[1], v[2]]
    };
    let (mut checked, mut worst_solved) = (0, 0.0f64);
    for line in truth.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f[0] != frame.to_string() {
            continue;
        }
        let want = [f[2], f[3], f[4]].map(|x| x.parse::<f64>().unwrap());
        let shown = text
            .lines()
            .find(|l| l.split_whitespace().next() == Some(f[1]) && l.contains(" truth ("))
            .unwrap_or_else(|| panic!("no line for {} in {text}", f[1]));
        let inside = |key: &str| {
            let from = shown.find(key).unwrap() + key.len();
            triple(&shown[from..from + shown[from..].find(')').unwrap()])
        };
        let (t, s) = (inside("truth ("), inside("solved ("));
        for k in 0..3 {
            assert!((t[k] - want[k]).abs() < 1.5e-3, "{}: shown {t:?}, truth {want:?}", f[1]);
        }
        worst_solved = worst_solved.max((0..3).map(|k| (s[k] - want[k]).powi(2)).sum::<f64>().sqrt());
        checked += 1;
    }
    assert_eq!(checked, 39, "every marker of the full-body set");
    assert!(worst_solved < 0.1, "a solved marker {worst_solved} m from the truth");
}
