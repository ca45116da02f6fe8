//! `trellis simulate --motion FILE.c3d` (C3D playback of the real Dance1 capture) end to end:
//! the sequence's marker set is the file's, both trackers run on it and score against the
//! file's own labels, and a duration the file cannot fill exits 2 leaving nothing behind.
mod common;
use common::{accuracy, ok, repo, trellis};

#[test]
fn dance1_plays_and_both_trackers_label_it() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    let dance1 = repo("tests/data/Dance1.c3d");
    ok(&trellis(&[
        "simulate",
        "--scene",
        &repo("scenes/dance1.toml"),
        "--duration",
        "3",
        "--out",
        seq.to_str().unwrap(),
    ]));
    let meta = std::fs::read_to_string(seq.join("observations/meta.toml")).unwrap();
    assert!(meta.contains("\"Channel101\"") && meta.contains("\"Channel164\""));
    let xml = std::fs::read_to_string(seq.join("observations/subject.xml")).unwrap();
    assert_eq!(xml.matches("name=\"Channel1").count(), 40, "a site per file marker");
    // Measured (4 cameras, 50 fps, 3 s, seed 1): MHT 0.88, 3D-first 0.45 (it does not fit the
    // subject's scale, 1.125 here); floors a few points below.
    let (mht, l3d) = (tmp.path().join("mht"), tmp.path().join("l3d"));
    ok(&trellis(&[
        "track",
        seq.to_str().unwrap(),
        "--out",
        mht.to_str().unwrap(),
    ]));
    ok(&trellis(&[
        "track",
        seq.to_str().unwrap(),
        "--tracker",
        "3d",
        "--out",
        l3d.to_str().unwrap(),
    ]));
    let (a_mht, a_3d) = (accuracy(&mht, &seq), accuracy(&l3d, &seq));
    eprintln!("Dance1, 4 cameras, 3 s: MHT {a_mht:.3}, 3D-first {a_3d:.3}");
    assert!(a_mht > 0.85, "MHT {a_mht}");
    assert!(a_3d > 0.40, "3D-first {a_3d}");
    // The file lasts 7.64 s: 9 s cannot be played; exit 2, the error says how long may be.
    let bad = tmp.path().join("bad");
    let o = trellis(&[
        "simulate",
        "--scene",
        &repo("scenes/paper.toml"),
        "--motion",
        &dance1,
        "--duration",
        "9",
        "--out",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("Dance1.c3d") && err.contains("at most 7.68 s"), "{err}");
    assert!(!bad.exists());
}
