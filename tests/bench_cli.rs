//! `trellis bench`: a sweep or a suite split into shards and merged gives the same runs as the
//! whole, the regression check fails on a baseline it cannot meet and passes on its own, and bad
//! arguments or suite files are errors (exit 2) that name the file, line and field and leave no
//! output folder.
use std::path::Path;
use std::process::{Command, Output};

fn trellis(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trellis"))
        .args(args)
        .output()
        .expect("the trellis binary runs")
}

const SWEEP: [&str; 8] = ["--cameras", "2", "--fps", "25", "--seeds", "1..2", "--duration", "2"];

fn sweep(out: &Path, extra: &[&str]) -> Output {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper.toml");
    let mut args = vec![
        "bench",
        "--scene",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(SWEEP);
    args.extend(extra);
    trellis(&args)
}

#[test]
fn shards_merge_to_the_whole_sweep_and_the_check_can_fail() {
    let tmp = tempfile::tempdir().unwrap();
    let (all, s1, s2, merged) = (
        tmp.path().join("all"),
        tmp.path().join("s1"),
        tmp.path().join("s2"),
        tmp.path().join("merged"),
    );
    for (dir, extra) in [
        (&all, vec![]),
        (&s1, vec!["--shard", "1/2"]),
        (&s2, vec!["--shard", "2/2"]),
    ] {
        let o = sweep(dir, &extra);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let o = trellis(&[
        "bench",
        "merge",
        s1.to_str().unwrap(),
        s2.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = |d: &Path| {
        let mut v: Vec<String> = std::fs::read_to_string(d.join("runs.csv"))
            .unwrap()
            .lines()
            .map(|l| {
                // Drop the timing columns (the last two), which differ from run to run.
                let v: Vec<&str> = l.split(',').collect();
                v[..v.len() - 2].join(",")
            })
            .collect();
        v.sort();
        v
    };
    assert_eq!(rows(&all), rows(&merged));
    assert_eq!(rows(&all).len(), 1 + 4, "header + 2 seeds × 2 trackers");
    // A baseline no tracker can reach makes the check fail with exit code 1.
    let base = tmp.path().join("base.json");
    let summary = std::fs::read_to_string(all.join("summary.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&summary).unwrap();
    let mut cells = v.as_array().unwrap().clone();
    for c in &mut cells {
        c["mean_detection_accuracy"] = serde_json::json!(1.5);
    }
    std::fs::write(&base, serde_json::to_string(&cells).unwrap()).unwrap();
    let o = sweep(&tmp.path().join("again"), &["--check", base.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("regression"));
    // Bad arguments: exit code 2.
    assert_eq!(
        sweep(&tmp.path().join("bad"), &["--shard", "3/2"]).status.code(),
        Some(2)
    );
    assert_eq!(
        trellis(&[
            "bench",
            "--seeds",
            "9..1",
            "--out",
            tmp.path().join("b2").to_str().unwrap()
        ])
        .status
        .code(),
        Some(2)
    );
}

/// A suite file under tests/data.
fn data(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
        .to_str()
        .unwrap()
        .to_string()
}

/// runs.csv rows without the timing columns, sorted.
fn rows(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_to_string(dir.join("runs.csv"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            v[..v.len() - 2].join(",")
        })
        .collect();
    v.sort();
    v
}

#[test]
fn a_suite_runs_end_to_end_and_its_shards_merge_and_check() {
    let tmp = tempfile::tempdir().unwrap();
    let suite = data("suite-tiny.toml");
    let dir = |n: &str| tmp.path().join(n);
    let s = |p: &Path| p.to_str().unwrap().to_string();
    for (out, extra) in [("all", None), ("s1", Some("1/2")), ("s2", Some("2/2"))] {
        let mut args = vec![
            "bench".to_string(),
            "--suite".into(),
            suite.clone(),
            "--out".into(),
            s(&dir(out)),
        ];
        if let Some(k) = extra {
            args.extend(["--shard".into(), k.into()]);
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = trellis(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let all = dir("all");
    // Every output is there and parses.
    for f in [
        "runs.csv",
        "summary.md",
        "summary.json",
        "detection_distribution.svg",
        "lock_distribution.svg",
    ] {
        assert!(all.join(f).is_file(), "{f} missing");
    }
    assert_eq!(
        rows(&all).len(),
        1 + 5,
        "header + 2 seeds × 2 trackers + 1 seed × 1 tracker"
    );
    let csv = std::fs::read_to_string(all.join("runs.csv")).unwrap();
    assert!(csv.starts_with("run,cell,cameras,fps,seed,tracker,"), "{csv}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(all.join("summary.json")).unwrap()).unwrap();
    let cells = summary.as_array().unwrap();
    assert_eq!(cells.len(), 3, "pair × (MHT, SHT), ring-mismatched × MHT");
    for c in cells {
        for k in [
            "cell",
            "cameras",
            "fps",
            "tracker",
            "runs",
            "mean_detection_accuracy",
            "worst_detection_accuracy",
            "p10_detection_accuracy",
            "mean_frame_accuracy",
            "lock_s",
            "longest_wrong_s",
            "mean_rmse_seen_mm",
            "mean_rmse_all_mm",
            "mean_ms_per_frame",
        ] {
            assert!(c.get(k).is_some(), "summary.json cell lacks {k}: {c}");
        }
    }
    assert_eq!(cells[2]["cell"], "ring-mismatched");
    assert_eq!(cells[2]["cameras"], 3);
    let md = std::fs::read_to_string(all.join("summary.md")).unwrap();
    assert!(md.contains("### pair") && md.contains("### ring-mismatched"), "{md}");
    assert!(md.contains("MHT detection accuracy mean / worst / p10"));
    // Shards merge into the whole, summary included (timing aside); the merge writes a
    // baseline that the same runs pass.
    let base = dir("base.json");
    let o = trellis(&[
        "bench",
        "merge",
        &s(&dir("s2")),
        &s(&dir("s1")),
        "--out",
        &s(&dir("merged")),
        "--write-baseline",
        &s(&base),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(rows(&all), rows(&dir("merged")));
    let without_timing = |d: &Path| {
        let mut v: Vec<serde_json::Value> =
            serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap();
        for c in &mut v {
            c.as_object_mut().unwrap().remove("mean_ms_per_frame");
        }
        v
    };
    assert_eq!(without_timing(&all), without_timing(&dir("merged")));
    let check = |base: &Path| {
        trellis(&[
            "bench",
            "merge",
            &s(&dir("s1")),
            &s(&dir("s2")),
            "--out",
            &s(&dir("checked")),
            "--check",
            &s(base),
        ])
    };
    let o = check(&base);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A doctored baseline: a mean no run reaches, then a floor above the worst run.
    let text = std::fs::read_to_string(&base).unwrap();
    let cells: Vec<serde_json::Value> = serde_json::from_str(&text).unwrap();
    for (field, value) in [("mean_detection_accuracy", 1.5), ("floor_detection_accuracy", 1.5)] {
        let mut doctored = cells.clone();
        doctored[0][field] = serde_json::json!(value);
        let bad = dir(&format!("bad-{field}.json"));
        std::fs::write(&bad, serde_json::to_string(&doctored).unwrap()).unwrap();
        let o = check(&bad);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(
            err.contains("regression: cell \"pair\", 2 cameras, 25 fps, mht"),
            "{err}"
        );
    }
}

#[test]
fn bad_suites_name_file_line_and_field_and_leave_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let paper = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper.toml");
    let head = format!(
        "seeds = \"1..2\"\n[[cell]]\nname = \"c\"\nscene = {:?}\n",
        paper.to_str().unwrap()
    );
    let cases: [(&str, String, &str); 7] = [
        ("unknown", format!("seeds = \"1..2\"\ncolour = 3\n{}", &head[15..]), "unknown.toml:2: unknown field `colour`"),
        ("no-cells", "seeds = \"1..2\"\n".into(), "no-cells.toml:1: cell:"),
        ("empty-seeds", head.replace("1..2", "5..1"), "empty-seeds.toml:1: seeds: `5..1` is an empty range"),
        ("empty-list", head.replace("\"1..2\"", "[]"), "empty-list.toml:1: seeds: the list is empty"),
        (
            "out-of-range",
            format!("{head}[cell.set]\nsubject = {{ scale = 3.0 }}\n"),
            "out-of-range.toml:6: cell \"c\": set.subject.scale: must be between 0.5 and 2",
        ),
        (
            "negative",
            format!("{head}[cell.set.sensor]\nnoise_px = -1.0\n"),
            "negative.toml:6: cell \"c\": set.sensor.noise_px: must be a number ≥ 0",
        ),
        // A minimum above its maximum: until the simulator has `stature_m` this is an unknown
        // field; either way the message points at the suite's line and the merged field.
        (
            "min-above-max",
            format!("{head}[cell.set]\nrig = {{ kind = \"pair\", radius = 4.5, height = 2.0 }}\nsubject = {{ stature_m = [1.95, 1.5] }}\n"),
            "min-above-max.toml:7: cell \"c\": set.subject.stature_m:",
        ),
    ];
    for (name, text, want) in cases {
        let file = tmp.path().join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let out = tmp.path().join(format!("out-{name}"));
        let o = trellis(&[
            "bench",
            "--suite",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(want), "{name}: expected `{want}` in: {err}");
        assert!(!out.exists(), "{name}: an output folder was left");
    }
    // Only the suite files: no output and no partial folders beside them.
    let left: Vec<String> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.ends_with(".toml"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    // --suite does not mix with the plain sweep's flags.
    let file = tmp.path().join("unknown.toml");
    let o = trellis(&["bench", "--suite", file.to_str().unwrap(), "--seeds", "1..2"]);
    assert_eq!(o.status.code(), Some(2));
}
