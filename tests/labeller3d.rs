//! End-to-end tests of `trellis track --tracker 3d` (the 3D-first labeller) and `--tracker
//! sht` on the simulator's sequences: the same result folder as the MHT's, scored alike.
mod common;
use common::{accuracy, ok, trellis};
use std::path::Path;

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

/// A performer 8% taller than the model (1.874 m for the 1.735 m nominal), four cameras: the
/// 3D labeller calibrates the subject itself — the scale at start-up, the whole shape while
/// tracking — and labels at least 95% of the detections right (uncalibrated it labelled 71%
/// of seeds 1–3; calibrated 98.1–98.6%), with the fitted stature (summary.json's `subject`
/// and RES/subject.xml) within 2% of the drawn performer's (0.1–0.4% measured).
#[test]
fn the_3d_labeller_calibrates_a_taller_performer() {
    let tmp = tempfile::tempdir().unwrap();
    let paper = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper.toml")).unwrap();
    let scene = paper.replace("[subject]\n", "[subject]\nstature_m = 1.874\n");
    assert_ne!(scene, paper, "scenes/paper.toml has no [subject] table to vary");
    let scene_path = tmp.path().join("tall.toml");
    std::fs::write(&scene_path, scene).unwrap();
    let (seq, res) = (tmp.path().join("seq"), tmp.path().join("res"));
    let (seq_s, res_s) = (seq.to_str().unwrap(), res.to_str().unwrap());
    ok(&trellis(&[
        "simulate",
        "--scene",
        scene_path.to_str().unwrap(),
        "--out",
        seq_s,
        "--cameras",
        "4",
        "--duration",
        "4",
        "--seed",
        "3",
    ]));
    ok(&trellis(&["track", seq_s, "--out", res_s, "--tracker", "3d"]));
    let obs = trellis_model::ObservedSequence::load(&seq).unwrap();
    let drawn = obs.load_truth(&seq).unwrap().variation.unwrap().subject.unwrap();
    let model = trellis_model::Summary::load(&res.join("summary.json"))
        .unwrap()
        .subject
        .unwrap();
    assert!(
        (drawn.stature_m / model.model_stature_m - 1.08).abs() < 0.005,
        "the performer ({:.3} m) is not 8% taller than the model ({:.3} m)",
        drawn.stature_m,
        model.model_stature_m
    );
    let err = (model.stature_m - drawn.stature_m).abs() / drawn.stature_m;
    assert!(
        err < 0.02,
        "fitted stature {:.3} m vs the performer's {:.3} m",
        model.stature_m,
        drawn.stature_m
    );
    // The subject written is the calibrated body, not the nominal one.
    let written = trellis_model::Subject::load(&res.join("subject.xml"), &obs.meta.markers).unwrap();
    let height = |s: &trellis_model::Subject| {
        let mut d = s.data();
        s.set_pose(&mut d, &s.zero_pose(0.0, 0.0, 0.0));
        let z: Vec<f64> = s.markers(&d).iter().map(|p| p.z).collect();
        z.iter().copied().fold(f64::NEG_INFINITY, f64::max) - z.iter().copied().fold(f64::INFINITY, f64::min)
    };
    let ratio = height(&written) / height(&obs.subject);
    assert!(
        (ratio - model.scale).abs() < 0.05 && ratio > 1.04,
        "written subject's marker span {ratio:.3}× the nominal's (scale {:.3})",
        model.scale
    );
    let acc = accuracy(&res, &seq);
    assert!(acc >= 0.95, "detection accuracy {acc}");
}
