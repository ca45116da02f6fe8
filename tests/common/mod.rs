//! Helpers the integration tests share: running the `trellis` binary and scoring its results.
//! Each test file uses what it needs (hence `dead_code` allowed).
#![allow(dead_code)]
use std::path::Path;
use std::process::{Command, Output};

/// Runs `trellis ARGS` and returns what it did.
pub fn trellis(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trellis"))
        .args(args)
        .output()
        .expect("the trellis binary runs")
}

/// Asserts that a run succeeded, showing its stderr if not.
pub fn ok(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A path in the repository, as a string for the command line.
pub fn repo(p: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(p)
        .to_string_lossy()
        .into_owned()
}

/// `trellis score RES --truth SEQ`'s detection accuracy.
pub fn accuracy(res: &Path, seq: &Path) -> f64 {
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

/// Simulates `seconds` of `scenes/paper.toml` with `seed` into `out`.
pub fn simulate_paper(out: &Path, seconds: &str, seed: &str) {
    let scene = repo("scenes/paper.toml");
    ok(&trellis(&[
        "simulate",
        "--scene",
        &scene,
        "--out",
        out.to_str().unwrap(),
        "--duration",
        seconds,
        "--seed",
        seed,
    ]));
}
