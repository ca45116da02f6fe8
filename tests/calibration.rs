//! Subject calibration while tracking (issue 16, item 1): the simulator draws a performer who
//! is not the nominal model — taller or shorter, with segments and marker placement of their
//! own — and records the body it used in `truth/subject.xml`; the tracker sees only the nominal
//! `observations/subject.xml`. The body the tracker fits (`RES/subject.xml`, summary.json's
//! `subject`) must come close to the truth: its standing height, and its markers on a common
//! pose, much closer than the nominal model's.
use std::path::Path;
use std::process::Command;
use trellis_model::{ObservedSequence, Subject, Summary};

fn trellis(args: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_trellis")).args(args).output().unwrap();
    assert!(
        o.status.success(),
        "trellis {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// RMS distance (mm) between the markers of `a` and `b` in the zero pose at the origin: the
/// bodies' own marker layouts compared, whatever the motion.
fn marker_rms_mm(a: &Subject, b: &Subject) -> f64 {
    let (mut da, mut db) = (a.data(), b.data());
    a.set_pose(&mut da, &a.zero_pose(0.0, 0.0, 0.0));
    b.set_pose(&mut db, &b.zero_pose(0.0, 0.0, 0.0));
    let (pa, pb) = (a.markers(&da), b.markers(&db));
    let ss: f64 = pa.iter().zip(&pb).map(|(p, q)| (p - q).norm_squared()).sum();
    1000.0 * (ss / pa.len() as f64).sqrt()
}

/// Simulates `scenes/paper.toml` on a ring of four cameras with a performer of `stature_m`
/// (segments ±3%, markers 8 mm off on the skin), tracks it, and checks the calibrated body.
fn check(stature_m: f64, seed: u64) {
    let tmp = tempfile::tempdir().unwrap();
    let paper = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper.toml")).unwrap();
    let scene = paper.replace(
        "[subject]\n",
        &format!("[subject]\nstature_m = {stature_m}\nsegment_pct = 3.0\nskin_offset_mm = 8.0\n"),
    );
    assert_ne!(scene, paper, "scenes/paper.toml has no [subject] table to vary");
    let scene_path = tmp.path().join("scene.toml");
    std::fs::write(&scene_path, scene).unwrap();
    let (seq, res) = (tmp.path().join("seq"), tmp.path().join("res"));
    let seed = seed.to_string();
    trellis(
        &[
            "simulate",
            "--scene",
            scene_path.to_str().unwrap(),
            "--out",
            seq.to_str().unwrap(),
        ]
        .iter()
        .copied()
        .chain(["--seed", &seed, "--cameras", "4", "--duration", "8"])
        .collect::<Vec<_>>(),
    );
    trellis(&["track", seq.to_str().unwrap(), "--out", res.to_str().unwrap()]);

    let obs = ObservedSequence::load(&seq).unwrap();
    let names = obs.meta.markers.clone();
    let truth = Subject::load(&seq.join("truth/subject.xml"), &names).unwrap();
    let fitted = Subject::load(&res.join("subject.xml"), &names).unwrap();
    let drawn = obs.load_truth(&seq).unwrap().variation.unwrap().subject.unwrap();
    let report = Summary::load(&res.join("summary.json")).unwrap().subject.unwrap();

    let stature_err = (report.stature_m - drawn.stature_m).abs() / drawn.stature_m;
    let nominal_err = (report.model_stature_m - drawn.stature_m).abs() / drawn.stature_m;
    assert!(
        nominal_err > 0.03,
        "the drawn performer ({:.3} m) is too close to the model",
        drawn.stature_m
    );
    assert!(
        stature_err < 0.015,
        "fitted stature {:.3} m vs the performer's {:.3} m (nominal {:.3} m)",
        report.stature_m,
        drawn.stature_m,
        report.model_stature_m
    );
    let (before, after) = (marker_rms_mm(&obs.subject, &truth), marker_rms_mm(&fitted, &truth));
    eprintln!(
        "performer {:.3} m, fitted {:.3} m (nominal {:.3} m); markers on the zero pose {before:.1} mm → {after:.1} mm",
        drawn.stature_m, report.stature_m, report.model_stature_m
    );
    assert!(
        after < 0.4 * before && after < 20.0,
        "markers on the zero pose: nominal {before:.1} mm from the performer's, fitted {after:.1} mm"
    );
}

#[test]
fn recovers_a_shorter_performer() {
    check(1.62, 3);
}

#[test]
fn recovers_a_taller_performer() {
    check(1.90, 4);
}
