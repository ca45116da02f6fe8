//! Adversarial sequences through `trellis track` (the MHT and the 3D-first labeller): every
//! detection on one pixel, 1,000 detections per camera-frame, a camera that never sees
//! anything, frames where no camera sees anything, a subject that never appears, detections
//! all outside the image, and non-finite coordinates. Each must finish with exit code 0, one
//! label per input detection, one pose row per frame, and its input problems counted in
//! summary.json. The sequences are a short simulated paper clip whose detections are replaced
//! and written back with the model's own writers (`Observations::save`, `Meta::save`).
use nalgebra::Point2;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use trellis_model::{Frame, Meta, ObservedSequence};

fn trellis(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trellis"))
        .args(args)
        .output()
        .expect("the trellis binary runs")
}

fn ok(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what}: exit {:?}\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A small deterministic generator (xorshift), so the clutter is the same on every run.
struct Rng(u64);

impl Rng {
    fn unit(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A simulated 2 s paper clip in `dir/base` (two 640×480 cameras, 25 fps).
fn base(dir: &Path) -> PathBuf {
    let seq = dir.join("base");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper.toml");
    ok(
        &trellis(&[
            "simulate",
            "--scene",
            scene.to_str().unwrap(),
            "--out",
            seq.to_str().unwrap(),
            "--duration",
            "2",
            "--seed",
            "3",
        ]),
        "simulate",
    );
    seq
}

/// Copies the observations of `base` into `dir/name` with the detections `edit` makes of
/// them (and `frames` frames, if given); returns the new sequence folder.
fn variant(
    base: &Path,
    dir: &Path,
    name: &str,
    frames: Option<usize>,
    edit: &mut dyn FnMut(usize, &mut Frame),
) -> PathBuf {
    let out = dir.join(name);
    let obs = out.join("observations");
    std::fs::create_dir_all(&obs).unwrap();
    for f in ["rig.toml", "subject.xml"] {
        std::fs::copy(base.join("observations").join(f), obs.join(f)).unwrap();
    }
    let mut seq = ObservedSequence::load(base).unwrap();
    let mut meta: Meta = seq.meta.clone();
    if let Some(n) = frames {
        meta.frames = n;
        seq.observations.frames.resize(n, Frame::default());
        seq.observations.frames.truncate(n);
    }
    let cams = meta.cameras.len();
    for (k, f) in seq.observations.frames.iter_mut().enumerate() {
        f.cameras.resize(cams, Vec::new());
        edit(k, f);
    }
    meta.save(&obs.join("meta.toml")).unwrap();
    seq.observations.save(&obs.join("detections.csv")).unwrap();
    out
}

/// What a finished run wrote.
struct Run {
    /// The label of each input detection, in labels.csv's order.
    labels: Vec<String>,
    /// (frame, camera, label) of each detection labelled with a marker.
    owned: Vec<(String, String, String)>,
    pose_rows: Vec<String>,
    warnings: u64,
}

fn track(seq: &Path, tracker: &str) -> Run {
    let res = seq.with_file_name(format!("{}-{tracker}", seq.file_name().unwrap().to_string_lossy()));
    let o = trellis(&[
        "track",
        seq.to_str().unwrap(),
        "--out",
        res.to_str().unwrap(),
        "--tracker",
        tracker,
    ]);
    ok(&o, &format!("track {} --tracker {tracker}", seq.display()));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    let read = |f: &str| std::fs::read_to_string(res.join(f)).unwrap();
    let summary: serde_json::Value = serde_json::from_str(&read("summary.json")).unwrap();
    let rows: Vec<Vec<String>> = read("labels.csv")
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    Run {
        labels: rows.iter().map(|r| r[3].clone()).collect(),
        owned: rows
            .iter()
            .filter(|r| r[3] != "FA")
            .map(|r| (r[0].clone(), r[1].clone(), r[3].clone()))
            .collect(),
        pose_rows: read("pose.csv").lines().skip(1).map(String::from).collect(),
        warnings: summary["warnings"].as_u64().expect("summary.json counts warnings"),
    }
}

/// Input detections of a sequence.
fn detections(seq: &Path) -> usize {
    let s = ObservedSequence::load(seq).unwrap();
    s.observations
        .frames
        .iter()
        .flat_map(|f| &f.cameras)
        .map(Vec::len)
        .sum()
}

/// Rows of pose.csv with a solved pose (a row with values after the frame number).
fn posed(run: &Run) -> usize {
    run.pose_rows
        .iter()
        .filter(|r| r.split(',').nth(1).is_some_and(|v| !v.is_empty()))
        .count()
}

fn fa(run: &Run) -> usize {
    run.labels.iter().filter(|l| *l == "FA").count()
}

#[test]
fn adversarial_sequences_finish_with_sensible_output_and_counted_warnings() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let base = base(dir);
    let frames = ObservedSequence::load(&base).unwrap().meta.frames;
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut uniform = |n: usize| -> Vec<Point2<f64>> {
        (0..n)
            .map(|_| Point2::new(640.0 * rng.unit(), 480.0 * rng.unit()))
            .collect()
    };
    let clutter: Vec<Vec<Vec<Point2<f64>>>> = (0..frames).map(|_| vec![uniform(3), uniform(3)]).collect();
    let thousand: Vec<Vec<Vec<Point2<f64>>>> = (0..6).map(|_| vec![uniform(1000), uniform(1000)]).collect();

    let one_pixel = variant(&base, dir, "one-pixel", None, &mut |_, f| {
        f.cameras
            .iter_mut()
            .flatten()
            .for_each(|p| *p = Point2::new(320.0, 240.0));
    });
    let crowd = variant(&base, dir, "thousand", Some(6), &mut |k, f| {
        f.cameras = thousand[k].clone()
    });
    let blind = variant(&base, dir, "blind-camera", None, &mut |_, f| f.cameras[1].clear());
    let dark = variant(&base, dir, "dark-frames", None, &mut |k, f| {
        if (10..30).contains(&k) {
            f.cameras.iter_mut().for_each(Vec::clear);
        }
    });
    let absent = variant(&base, dir, "no-subject", None, &mut |k, f| {
        f.cameras = clutter[k].clone()
    });
    let outside = variant(&base, dir, "outside", None, &mut |_, f| {
        for (c, dets) in f.cameras.iter_mut().enumerate() {
            for (i, p) in dets.iter_mut().enumerate() {
                *p = match (c + i) % 4 {
                    0 => Point2::new(-p.x - 1.0, p.y),
                    1 => Point2::new(p.x + 640.0, p.y),
                    2 => Point2::new(p.x, -p.y - 1.0),
                    _ => Point2::new(p.x, p.y + 480.0),
                };
            }
        }
    });
    let non_finite = variant(&base, dir, "non-finite", None, &mut |k, f| {
        if k % 3 == 0 {
            let bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][k % 9 / 3];
            f.cameras[k % 2].push(Point2::new(bad, 100.0));
            f.cameras[(k + 1) % 2].insert(0, Point2::new(200.0, bad));
        }
    });

    for tracker in ["mht", "3d"] {
        let all = |seq: &Path| {
            let run = track(seq, tracker);
            assert_eq!(
                run.labels.len(),
                detections(seq),
                "{}: one label per detection",
                seq.display()
            );
            let n = ObservedSequence::load(seq).unwrap().meta.frames;
            assert_eq!(run.pose_rows.len(), n, "{}: one pose row per frame", seq.display());
            // No marker labels two detections of one camera-frame.
            let mut owned = run.owned.clone();
            owned.sort();
            assert!(
                owned.windows(2).all(|w| w[0] != w[1]),
                "{}: a marker used twice",
                seq.display()
            );
            // Every solved value is a finite number.
            for row in &run.pose_rows {
                for v in row.split(',').skip(1).filter(|v| !v.is_empty()) {
                    assert!(
                        v.parse::<f64>().is_ok_and(f64::is_finite),
                        "{}: pose value {v}",
                        seq.display()
                    );
                }
            }
            run
        };
        // Every detection on one pixel: the run ends (what the tracker makes of a body folded
        // onto one pixel is its business; the output stays well-formed).
        all(&one_pixel);
        // 1,000 uniform detections per camera-frame: runs to the end.
        all(&crowd);
        // One camera sees nothing: every label of that camera is trivially absent, the run ends.
        all(&blind);
        // Twenty frames with nothing seen: those frames have no detections to label; the run
        // goes on and finds the subject again afterwards.
        let run = all(&dark);
        assert!(posed(&run) > 0, "{tracker}: dark frames: never found the subject");
        // A subject that never appears: three uniform false alarms per camera-frame are mostly
        // labelled false alarms (15 markers could be claimed by chance, but not most of them).
        let run = all(&absent);
        assert!(
            fa(&run) * 2 > run.labels.len(),
            "{tracker}: no subject: only {} of {} FA",
            fa(&run),
            run.labels.len()
        );
        // Everything outside the image: all false alarms, no pose, a warning per camera-frame
        // with detections.
        let run = all(&outside);
        assert_eq!(fa(&run), run.labels.len(), "{tracker}: outside the image");
        assert_eq!(posed(&run), 0, "{tracker}: outside the image");
        assert!(run.warnings as usize >= frames, "{tracker}: {} warnings", run.warnings);
        // Non-finite coordinates: each warned of (at reading and at tracking), labelled FA.
        let run = all(&non_finite);
        let bad = (0..frames).filter(|k| k % 3 == 0).count();
        assert!(run.warnings as usize >= 2 * bad, "{tracker}: {} warnings", run.warnings);
    }
}

/// Output to a pipe whose reader has gone (`trellis stats X | head -1`): no panic; the
/// process ends as other tools do, by SIGPIPE, or succeeds if it wrote nothing more.
#[test]
fn a_closed_pipe_on_stdout_is_not_a_panic() {
    use std::os::fd::{FromRawFd, OwnedFd};
    use std::os::unix::process::ExitStatusExt;
    let tmp = tempfile::tempdir().unwrap();
    let seq = base(tmp.path());
    let res = tmp.path().join("res");
    ok(
        &trellis(&["track", seq.to_str().unwrap(), "--out", res.to_str().unwrap()]),
        "track",
    );
    let cases: [Vec<&str>; 4] = [
        vec!["--help"],
        vec!["simulate", "--help"],
        vec!["stats", seq.to_str().unwrap()],
        vec!["score", res.to_str().unwrap(), "--truth", seq.to_str().unwrap()],
    ];
    for args in cases {
        let mut fds = [0; 2];
        // SAFETY: a fresh pipe; each end is owned exactly once below.
        assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
        let (read, write) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
        drop(read);
        let o = Command::new(env!("CARGO_BIN_EXE_trellis"))
            .args(&args)
            .stdout(write)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(
            o.status.success() || o.status.signal() == Some(libc::SIGPIPE),
            "{args:?}: {:?} {stderr}",
            o.status
        );
    }
}

/// Every C3D file that crashed the reader while fuzzing (`fuzz/regressions/c3d/`) is a clean
/// error through `trellis stats`: exit code 2, one line naming the file, no panic.
#[test]
fn c3d_files_that_crashed_the_reader_are_clean_errors() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions/c3d");
    let tmp = tempfile::tempdir().unwrap();
    let mut n = 0;
    for f in std::fs::read_dir(&dir).unwrap() {
        let from = f.unwrap().path();
        // `stats` reads a file as C3D by its extension.
        let path = tmp.path().join(format!("{n}.c3d"));
        std::fs::copy(&from, &path).unwrap();
        let o = trellis(&["stats", path.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{}: {stderr}", from.display());
        assert!(!stderr.contains("panicked"), "{}: {stderr}", from.display());
        assert!(stderr.contains("not a readable C3D file"), "{stderr}");
        n += 1;
    }
    assert!(n > 0);
}
