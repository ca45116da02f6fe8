//! Interrupts: SIGINT or SIGTERM while `trellis simulate --images`, `track`, `bench` or
//! `demo` is writing leaves neither the output folder nor a hidden `.NAME.partial-PID` one,
//! and the process exits with 128 + the signal. An interrupted `bench` run again with the same
//! `--out` skips the runs it finished and ends with the same runs.csv as an uninterrupted one.
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_trellis"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn scene() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes/paper.toml")
        .to_string_lossy()
        .into_owned()
}

fn spawn(args: &[&str]) -> Child {
    bin()
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the trellis binary runs")
}

/// Names in `dir`, hidden ones included, sorted.
fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Waits (up to a minute) until `ready()` holds while `child` still runs.
fn wait_until(child: &mut Child, what: &str, ready: &dyn Fn() -> bool) {
    let t = Instant::now();
    while !ready() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "{what}: the process ended before it could be interrupted"
        );
        assert!(t.elapsed() < Duration::from_secs(60), "{what}: never got there");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Sends `signal` (`INT` or `TERM`) with the system's `kill`, waits, and checks the exit
/// status is 128 + the signal and the message on stderr.
fn interrupt(child: Child, signal: &str) {
    let pid = child.id().to_string();
    let sent = Command::new("kill")
        .args([&format!("-{signal}"), &pid])
        .status()
        .unwrap();
    assert!(sent.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let want = if signal == "INT" { 130 } else { 143 };
    assert_eq!(
        out.status.code(),
        Some(want),
        "exit {:?} (signal {:?}): {stderr}",
        out.status.code(),
        out.status.signal()
    );
    assert!(stderr.contains("interrupted"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// A partial folder of `name` in `dir` (`.NAME.partial-PID`).
fn partial(dir: &Path, name: &str) -> Option<PathBuf> {
    entries(dir)
        .into_iter()
        .find(|e| e.starts_with(&format!(".{name}.partial-")))
        .map(|e| dir.join(e))
}

#[test]
fn an_interrupted_simulate_with_images_leaves_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let out = dir.join("seq");
    let mut child = spawn(&[
        "simulate",
        "--scene",
        &scene(),
        "--out",
        out.to_str().unwrap(),
        "--duration",
        "20",
        "--images",
    ]);
    // Interrupted once it has written some images.
    wait_until(&mut child, "simulate --images", &|| {
        partial(dir, "seq").is_some_and(|p| std::fs::read_dir(p.join("images/cam0")).is_ok_and(|d| d.count() > 4))
    });
    interrupt(child, "INT");
    assert!(entries(dir).is_empty(), "left {:?}", entries(dir));
}

#[test]
fn an_interrupted_track_leaves_nothing_and_an_earlier_result_intact() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let seq = dir.join("seq");
    let res = dir.join("res");
    let sim = bin()
        .args([
            "simulate",
            "--scene",
            &scene(),
            "--out",
            seq.to_str().unwrap(),
            "--duration",
            "20",
        ])
        .output()
        .unwrap();
    assert!(sim.status.success());
    for signal in ["TERM", "INT"] {
        let mut child = spawn(&["track", seq.to_str().unwrap(), "--out", res.to_str().unwrap()]);
        wait_until(&mut child, "track", &|| partial(dir, "res").is_some());
        std::thread::sleep(Duration::from_millis(300));
        interrupt(child, signal);
        assert_eq!(entries(dir), ["seq"], "SIG{signal}");
    }
    // An earlier result stays as it was.
    let short = dir.join("short");
    let sim = bin()
        .args([
            "simulate",
            "--scene",
            &scene(),
            "--out",
            short.to_str().unwrap(),
            "--duration",
            "1",
        ])
        .output()
        .unwrap();
    assert!(sim.status.success());
    let done = bin()
        .args(["track", short.to_str().unwrap(), "--out", res.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(done.status.success());
    let before = std::fs::read(res.join("labels.csv")).unwrap();
    let mut child = spawn(&["track", seq.to_str().unwrap(), "--out", res.to_str().unwrap()]);
    wait_until(&mut child, "track over a result", &|| partial(dir, "res").is_some());
    interrupt(child, "INT");
    assert_eq!(entries(dir), ["res", "seq", "short"]);
    assert_eq!(std::fs::read(res.join("labels.csv")).unwrap(), before);
}

#[test]
fn an_interrupted_demo_leaves_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let out = dir.join("demo");
    let mut child = spawn(&[
        "demo",
        "--out",
        out.to_str().unwrap(),
        "--duration",
        "6",
        "--sweep-duration",
        "3",
        "--sweep-seeds",
        "1",
    ]);
    // Once the sequence is simulated (and the tracking under way).
    wait_until(&mut child, "demo", &|| {
        partial(dir, "demo").is_some_and(|p| p.join("paper/observations/meta.toml").is_file())
    });
    interrupt(child, "INT");
    assert!(entries(dir).is_empty(), "left {:?}", entries(dir));
}

/// runs.csv without its timing columns (the last two), which differ between attempts.
fn untimed(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| l.rsplitn(3, ',').nth(2).unwrap().to_string())
        .collect()
}

#[test]
fn an_interrupted_bench_leaves_only_its_journal_and_resumes_where_it_stopped() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let bench = |out: &Path| -> Vec<String> {
        [
            "bench",
            "--cameras",
            "2",
            "--fps",
            "25",
            "--seeds",
            "1..6",
            "--trackers",
            "mht",
            "--duration",
            "3",
            "--out",
            out.to_str().unwrap(),
        ]
        .map(String::from)
        .into()
    };
    // The uninterrupted sweep, for reference.
    let whole = dir.join("whole");
    let args = bench(&whole);
    let o = bin().args(&args).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let out = dir.join("cut");
    let journal = dir.join("cut.resume.csv");
    let args = bench(&out);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut child = spawn(&args);
    // Interrupted after two runs are recorded (of six).
    let rows = || std::fs::read_to_string(&journal).map_or(0, |t| t.lines().count().saturating_sub(1));
    wait_until(&mut child, "bench", &|| rows() >= 2);
    interrupt(child, "INT");
    let done = rows();
    assert!((2..6).contains(&done), "{done} runs recorded");
    assert_eq!(entries(dir), ["cut.resume.csv", "whole"]);

    let o = bin().args(&args).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("resuming: {done} runs done before")),
        "{stderr}"
    );
    assert_eq!(untimed(&out.join("runs.csv")), untimed(&whole.join("runs.csv")));
    assert_eq!(
        entries(dir),
        ["cut", "whole"],
        "the journal is removed once the output is in place"
    );
}
