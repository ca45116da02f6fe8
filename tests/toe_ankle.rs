//! The paper's own case (Ringer & Lasenby 2002): a toe marker, unseen in a camera, reappears
//! right next to its ankle, which is occluded there. Labelling by proximity — all a single
//! hypothesis can do — calls it the ankle; the MHT keeps the toe alternative, and once the
//! next frame arrives its best path revises the earlier frame. The default MHT does exactly
//! that here; the paper's MHT (pose update by reprojection alone) keeps the ankle reading a
//! frame longer and revises it later (when each variant revises has changed with small
//! changes to the pose solver: it was right at frame K before the solver's extrapolated stop),
//! and the test checks that its final best path is right.
//!
//! The sequence is the simulator's, so its occlusions are geometrically right: `scenes/paper.toml`,
//! seed 40, 4 s, where at frame 80 the right toe reappears in camera 0 beside the occluded
//! right ankle. The test first checks that premise against the truth, so a change to the
//! simulator that moves the moment fails with a clear message; `trellis dev find-toe
//! SEQDIR...` (docs/dev-tools.md) lists such moments in other sequences.
use std::path::Path;
use std::process::Command;
use trellis_model::truth::Label;
use trellis_model::ObservedSequence;
use trellis_tracker::{Tracker, TrackerConfig};

const SEED: &str = "40";
const K: usize = 80;
const CAMERA: usize = 0;

/// Tracks with `cfg`; returns the label (marker index) of detection `d` of frame K by the
/// best hypothesis of frame K, by the best path once frame K + 1 is in, and at the end.
fn track(seq: &Path, cfg: TrackerConfig, d: usize) -> [Option<usize>; 3] {
    let s = ObservedSequence::load(seq).unwrap();
    let frames = s.observations.frames;
    let mut tracker = Tracker::new(s.subject, s.rig, cfg, s.meta.fps);
    let mut out = [None; 3];
    for (k, f) in frames.iter().enumerate() {
        tracker.push(&f.cameras);
        if k == K {
            out[0] = tracker.hypotheses(K)[0].labels[CAMERA][d];
        }
        if k == K + 1 {
            out[1] = tracker.best_path()[K].labels[CAMERA][d];
        }
    }
    out[2] = tracker.best_path()[K].labels[CAMERA][d];
    out
}

#[test]
fn the_mht_revises_the_reappearing_toe_that_the_single_hypothesis_tracker_calls_an_ankle() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_trellis"))
        .args([
            "simulate",
            "--scene",
            scene.to_str().unwrap(),
            "--seed",
            SEED,
            "--duration",
            "7",
        ])
        .args(["--out", seq.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    // The premise, from the truth: at frame K the camera sees the right toe, which it did not
    // see at K − 1, and does not see the right ankle, which the body hides.
    let obs = ObservedSequence::load(&seq).unwrap();
    let truth = obs.load_truth(&seq).unwrap();
    let marker = |name: &str| obs.meta.markers.iter().position(|m| m == name).unwrap();
    let (toe, ank) = (marker("RTOE"), marker("RANK"));
    let is_toe = |l: &Label| matches!(l, Label::Markers(ms) if ms.contains(&toe));
    let d = truth.labels[K][CAMERA]
        .iter()
        .position(is_toe)
        .expect("premise: the camera sees RTOE at frame K");
    assert!(
        !truth.labels[K - 1][CAMERA].iter().any(is_toe),
        "premise: RTOE reappears at frame K"
    );
    let cameras = obs.rig.cameras.len();
    assert!(
        !truth.visibility[K][ank * cameras + CAMERA],
        "premise: RANK is occluded in the camera at frame K"
    );
    // … and next to where the ankle is (about the toe–ankle distance, as the camera sees it).
    let cam = &obs.rig.cameras[CAMERA];
    let toe_uv = obs.observations.frames[K].cameras[CAMERA][d];
    let gap = (toe_uv - cam.project(&truth.markers[K][ank]).unwrap()).norm();
    assert!(
        gap < 20.0,
        "premise: the toe's detection is {gap:.1} px from the hidden ankle"
    );
    let names = &obs.subject.marker_names;
    let rtoe = names.iter().position(|m| m == "RTOE");
    let name = |l: Option<usize>| l.map_or("FA", |m| names[m].as_str());

    // The paper's setting: the body model is the subject's exactly (so no shape fit), as it is
    // here. The default tracker, which does not know that, fits the body and widens its gates
    // by the model's spread until then; on this knife-edge moment its path differs (it read the
    // ankle for 0.44 s when measured), so its labels are printed, not asserted.
    let exact = |mut c: TrackerConfig| {
        c.shape.enabled = false;
        c
    };
    let sht = exact(TrackerConfig::with_hypotheses(1, 1));
    let [sht_k, sht_next, sht_end] = track(&seq, sht, d);
    // The paper's MHT (default I, J, no visibility solve).
    let paper = exact(TrackerConfig {
        visibility_solve: false,
        ..TrackerConfig::default()
    });
    let [mht_k, mht_next, mht_end] = track(&seq, paper, d);
    let [def_k, def_next, def_end] = track(&seq, exact(TrackerConfig::default()), d);
    let [_, cal_next, cal_end] = track(&seq, TrackerConfig::default(), d);
    eprintln!(
        "toe {gap:.1} px from the hidden ankle; SHT: {} → {} → {}; paper's MHT: {} → {} → {}; \
         MHT: {} → {} → {}; with the shape fit: {} → {}",
        name(sht_k),
        name(sht_next),
        name(sht_end),
        name(mht_k),
        name(mht_next),
        name(mht_end),
        name(def_k),
        name(def_next),
        name(def_end),
        name(cal_next),
        name(cal_end)
    );
    // The single-hypothesis tracker takes the nearest explanation, an ankle, and keeps it.
    let ankles = [
        names.iter().position(|m| m == "RANK"),
        names.iter().position(|m| m == "LANK"),
    ];
    assert!(
        ankles.contains(&sht_k) && sht_end == sht_k,
        "the single-hypothesis tracker should call the toe an ankle and keep it"
    );
    // The default MHT's best at frame K calls it an ankle too, but one frame later its best
    // path is right, and stays right.
    assert!(
        ankles.contains(&def_k),
        "at frame K itself the toe should still look like an ankle"
    );
    assert_eq!(
        def_next, rtoe,
        "the best path at frame K + 1 should revise frame K to RTOE"
    );
    assert_eq!(def_end, rtoe, "the final best path should label frame K's toe RTOE");
    assert_eq!(
        mht_end,
        rtoe,
        "the paper's MHT's final best path should label frame K's toe RTOE (it read {} at K + 1)",
        name(mht_next)
    );
}
