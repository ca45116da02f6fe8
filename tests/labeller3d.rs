//! End-to-end tests of `trellis track --tracker 3d` (the 3D-first labeller) and `--tracker
//! sht` on the simulator's sequences: the same result folder as the MHT's, scored alike.
use std::path::Path;
use std::process::{Command, Output};

fn trellis(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trellis"))
        .args(args)
        .output()
        .expect("the trellis binary runs")
}

fn ok(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn simulate(seq: &Path, cameras: &str, seconds: &str, extra: &[&str]) {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper.toml");
    let mut args = vec![
        "simulate",
        "--scene",
        scene.to_str().unwrap(),
        "--out",
        seq.to_str().unwrap(),
        "--cameras",
        cameras,
        "--duration",
        seconds,
        "--seed",
        "3",
    ];
    args.extend_from_slice(extra);
    ok(&trellis(&args));
}

fn summary(res: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(res.join("summary.json")).unwrap()).unwrap()
}

fn accuracy(res: &Path, seq: &Path) -> f64 {
    let o = trellis(&[
        "score",
        res.to_str().unwrap(),
        "--truth",
        seq.to_str().unwrap(),
        "--json",
    ]);
    ok(&o);
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    json["detection_accuracy"].as_f64().unwrap()
}

/// Eight cameras: the 3D-first labeller writes the MHT's result folder (one label per
/// detection), keeps no hypotheses (summary I = J = 0, its own stage times) and labels at
/// least 98% of the detections right.
#[test]
fn the_3d_labeller_writes_the_result_folder_and_labels_eight_cameras_well() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, res) = (tmp.path().join("seq"), tmp.path().join("res"));
    simulate(&seq, "8", "2", &[]);
    ok(&trellis(&[
        "track",
        seq.to_str().unwrap(),
        "--out",
        res.to_str().unwrap(),
        "--tracker",
        "3d",
    ]));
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
    assert_eq!(truth.lines().count(), labels.lines().count(), "one label per detection");
    let s = summary(&res);
    assert_eq!((s["states"].as_u64(), s["hypotheses"].as_u64()), (Some(0), Some(0)));
    for stage in ["reconstruction", "labelling", "solving", "boot", "reacquisition"] {
        assert!(s["stage_ms_per_frame"][stage].is_number(), "stage {stage}");
    }
    let acc = accuracy(&res, &seq);
    assert!(acc >= 0.98, "detection accuracy {acc}");
}

/// Noise-free, no false alarms, every visible marker detected, eight cameras: 3D-first is at
/// its best, and labels at least 99.5% right (the rest: markers only one camera sees).
#[test]
fn the_3d_labeller_is_near_exact_on_clean_data() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, res) = (tmp.path().join("seq"), tmp.path().join("res"));
    simulate(
        &seq,
        "8",
        "1",
        &["--noise", "0", "--false-alarms", "0", "--detect-prob", "1"],
    );
    ok(&trellis(&[
        "track",
        seq.to_str().unwrap(),
        "--out",
        res.to_str().unwrap(),
        "--tracker",
        "3d",
    ]));
    let acc = accuracy(&res, &seq);
    assert!(acc >= 0.995, "detection accuracy {acc}");
}

/// `--tracker sht` is the MHT with I = J = 1, whatever --states and --hypotheses say; an
/// unknown tracker is refused.
#[test]
fn sht_is_the_single_hypothesis_tracker_and_unknown_trackers_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, res) = (tmp.path().join("seq"), tmp.path().join("res"));
    simulate(&seq, "2", "0.5", &[]);
    let (seq_s, res_s) = (seq.to_str().unwrap(), res.to_str().unwrap());
    ok(&trellis(&[
        "track",
        seq_s,
        "--out",
        res_s,
        "--tracker",
        "sht",
        "--states",
        "5",
    ]));
    let s = summary(&res);
    assert_eq!((s["states"].as_u64(), s["hypotheses"].as_u64()), (Some(1), Some(1)));
    let o = trellis(&["track", seq_s, "--out", res_s, "--tracker", "4d"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("4d"));
}
