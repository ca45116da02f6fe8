//! A wrong but complete reading — it explains as many detections as the right one, so the loss
//! monitor never fires — is replaced once a periodic fresh start explains the data better
//! (`RecoveryConfig::birth_every_s`). One camera of a random rig, a varied performer starting
//! in any pose (tests/data/suite-birth.toml): measured 0.818 detection accuracy with the
//! periodic start against 0.684 without, the longest wrong spell 1.5 s against 3 s.
use std::path::Path;
use std::process::Command;
use trellis_bench::sweep::read_runs_csv;
use trellis_tracker::TrackerKind;

#[test]
fn a_periodic_fresh_start_replaces_a_wrong_reading() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("bench");
    let suite = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/suite-birth.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_trellis"))
        .args([
            "bench",
            "--suite",
            suite.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let runs = read_runs_csv(&out.join("runs.csv")).unwrap();
    let score = |kind: &str| {
        let kind = TrackerKind::parse(kind).unwrap();
        &runs.iter().find(|r| r.tracker == kind).expect("the run").score
    };
    let (with, without) = (score("mht"), score("mht-no-periodic-birth"));
    println!(
        "detection accuracy {:.3} with the periodic start, {:.3} without; longest wrong spell {} s, {} s",
        with.detection_accuracy, without.detection_accuracy, with.longest_wrong_s, without.longest_wrong_s
    );
    assert!(with.detection_accuracy > 0.78, "with: {}", with.detection_accuracy);
    assert!(
        with.detection_accuracy > without.detection_accuracy + 0.06,
        "{} against {} without",
        with.detection_accuracy,
        without.detection_accuracy
    );
    assert!(with.longest_wrong_s < without.longest_wrong_s);
}
