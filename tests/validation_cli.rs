//! Every command checks its settings before it writes anything: a table of bad invocations,
//! each exit code 2 with a message naming the flag (or the file), no panic, and nothing left
//! in the working folder (no output folder, no half-built one beside it).
use std::path::Path;
use std::process::{Command, Output};

fn trellis_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trellis"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("the trellis binary runs")
}

fn ok(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// The names in `dir`, sorted.
fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn bad_settings_exit_2_name_the_flag_and_leave_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper.toml");
    let scene = scene.to_str().unwrap();
    ok(&trellis_in(
        dir,
        &["simulate", "--scene", scene, "--out", "seq", "--duration", "1"],
    ));
    std::fs::create_dir(dir.join("other")).unwrap();
    std::fs::write(dir.join("other/notes.txt"), "mine").unwrap();
    std::fs::create_dir(dir.join("empty-bench")).unwrap();
    // A shard's output with the header and no runs.
    std::fs::write(dir.join("empty-bench/runs.csv"), trellis_bench::sweep::runs_csv(&[])).unwrap();
    std::fs::write(dir.join("bad.c3d"), "not a c3d file at all").unwrap();
    let before = listing(dir);
    let seq_before = listing(&dir.join("seq"));

    let track = |extra: &[&'static str]| {
        let mut v = vec!["track", "seq", "--out", "out"];
        v.extend_from_slice(extra);
        v
    };
    let sim = |extra: &[&'static str]| {
        let mut v = vec!["simulate", "--scene", scene, "--out", "out"];
        v.extend_from_slice(extra);
        v
    };
    let bench = |extra: &[&'static str]| {
        let mut v = vec!["bench", "--out", "out", "--cameras", "1", "--fps", "25", "--seeds", "1"];
        v.extend_from_slice(extra);
        v
    };
    let demo = |extra: &[&'static str]| {
        let mut v = vec!["demo", "--out", "out"];
        v.extend_from_slice(extra);
        v
    };
    let import = |extra: &[&'static str]| {
        let mut v = vec![
            "import",
            "--detections",
            "seq/observations/detections.csv",
            "--rig",
            "seq/observations/rig.toml",
            "--out",
            "out",
        ];
        v.extend_from_slice(extra);
        v
    };
    // (invocation, what the message must name)
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (track(&["--noise", "NaN"]), "--noise"),
        (track(&["--noise", "0"]), "--noise"),
        (track(&["--noise", "101"]), "--noise"),
        (track(&["--detect-prob", "0"]), "--detect-prob"),
        (track(&["--detect-prob", "2"]), "--detect-prob"),
        (track(&["--false-alarms", "-1"]), "--false-alarms"),
        (track(&["--false-alarms", "1e9"]), "--false-alarms"),
        (track(&["--states", "0"]), "--states"),
        (track(&["--states", "65"]), "--states"),
        (track(&["--hypotheses", "0"]), "--hypotheses"),
        (track(&["--hypotheses", "65"]), "--hypotheses"),
        (track(&["--lag", "1001"]), "--lag"),
        (track(&["--rig", "no-such-rig.toml"]), "--rig"),
        (track(&["--subject", "no-such.xml"]), "--subject"),
        (track(&["--tracker", "nope"]), "--tracker"),
        (vec!["track", "seq", "--out", "seq"], "--out"),
        (vec!["track", "seq", "--out", "seq/observations"], "--out"),
        (vec!["track", "seq", "--out", "other"], "--out"),
        (vec!["track", "no-such-seq", "--out", "out"], "no-such-seq"),
        (sim(&["--duration", "0"]), "--duration"),
        (sim(&["--fps", "-1"]), "--fps"),
        (sim(&["--noise", "-1"]), "--noise"),
        (sim(&["--detect-prob", "1.5"]), "--detect-prob"),
        (sim(&["--false-alarms", "-2"]), "--false-alarms"),
        (sim(&["--cameras", "0"]), "--cameras"),
        (vec!["simulate", "--scene", scene, "--out", "other"], "--out"),
        (bench(&["--duration", "0"]), "--duration"),
        (bench(&["--duration", "0.001"]), "--duration"),
        (demo(&["--duration", "0.001"]), "--duration"),
        (bench(&["--cameras", "0"]), "--cameras"),
        (bench(&["--fps", "0"]), "--fps"),
        (bench(&["--shard", "3/2"]), "--shard"),
        (bench(&["--seeds", "x"]), "--seeds"),
        (bench(&["--trackers", "nope"]), "--trackers"),
        (bench(&["--tolerance", "-1"]), "--tolerance"),
        (bench(&["--scene", "no-such-scene.toml"]), "no-such-scene.toml"),
        (
            vec![
                "bench",
                "--out",
                "other",
                "--cameras",
                "1",
                "--fps",
                "25",
                "--seeds",
                "1",
                "--duration",
                "1",
                "--trackers",
                "sht",
            ],
            "--out",
        ),
        (vec!["bench", "merge", "--out", "out"], "<DIRS>"),
        (
            vec!["bench", "merge", "empty-bench", "--out", "out"],
            "nothing to merge",
        ),
        (vec!["bench", "merge", "no-such-shard", "--out", "out"], "no-such-shard"),
        (demo(&["--sweep-duration", "0"]), "--sweep-duration"),
        (demo(&["--duration", "0"]), "--duration"),
        (demo(&["--sweep-seeds", "x"]), "--sweep-seeds"),
        (import(&["--markers", "paper15", "--fps", "0"]), "--fps"),
        (import(&["--markers", "nope", "--fps", "25"]), "--markers"),
        (
            vec![
                "import",
                "--detections",
                "no.csv",
                "--rig",
                "seq/observations/rig.toml",
                "--markers",
                "paper15",
                "--fps",
                "25",
                "--out",
                "out",
            ],
            "--detections",
        ),
        (
            vec![
                "import",
                "--detections",
                "seq/observations/detections.csv",
                "--rig",
                "no.toml",
                "--markers",
                "paper15",
                "--fps",
                "25",
                "--out",
                "out",
            ],
            "--rig",
        ),
        (vec!["stats", "bad.c3d"], "bad.c3d"),
        (vec!["stats", "no-such.c3d"], "No such file"),
    ];
    for (args, want) in &cases {
        let o = trellis_in(dir, args);
        let err = String::from_utf8_lossy(&o.stderr);
        let cmd = args.join(" ");
        assert_eq!(o.status.code(), Some(2), "`{cmd}`: {err}");
        assert!(err.contains(want), "`{cmd}`: the message does not name `{want}`: {err}");
        assert!(!err.contains("panicked"), "`{cmd}`: {err}");
        assert_eq!(listing(dir), before, "`{cmd}` left something behind");
        assert_eq!(listing(&dir.join("seq")), seq_before, "`{cmd}` wrote into the sequence");
        assert_eq!(listing(&dir.join("other")), ["notes.txt"], "`{cmd}` wrote into other/");
        // Readable errors: no Rust debug text; an OS error said once.
        assert!(!err.contains("Os {") && !err.contains("kind:"), "`{cmd}`: {err}");
        assert!(err.matches("os error").count() <= 1, "`{cmd}`: {err}");
    }

    // The bench finds its default scene from any folder (here: the temporary one).
    let o = trellis_in(
        dir,
        &[
            "bench",
            "--out",
            "b",
            "--cameras",
            "1",
            "--fps",
            "25",
            "--seeds",
            "1",
            "--duration",
            "1",
            "--trackers",
            "sht",
        ],
    );
    ok(&o);
    assert!(dir.join("b/runs.csv").is_file());
}

/// `--help` states the upper limits and the rig formats.
#[test]
fn help_states_limits_and_rig_formats() {
    let tmp = tempfile::tempdir().unwrap();
    let o = trellis_in(tmp.path(), &["track", "--help"]);
    ok(&o);
    let help = String::from_utf8_lossy(&o.stdout);
    for want in [
        "1 to 64",
        "0 to 1000",
        "at most 100",
        "at most 1",
        ".qca",
        "calibration TOML",
        "--fill-gaps",
    ] {
        assert!(help.contains(want), "track --help does not say `{want}`");
    }
}
