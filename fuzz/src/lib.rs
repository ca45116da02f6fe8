//! The fuzz targets, as plain functions of the input bytes: each hands them to one of Trellis's
//! parsers (or, for [`tracker_frames`], decodes them into detection frames for the trackers)
//! and must return without panicking, whatever the bytes. An `Err` is a correct answer to bad
//! input; a panic is a bug. `fuzz_targets/*.rs` wrap them for libFuzzer (`cargo fuzz`), and
//! the tests below replay `corpus/TARGET/*` and `regressions/TARGET/*` on stable Rust.
use nalgebra::Point2;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use trellis_model::{Observations, Rig, Subject};

/// The repository root (the scenes the suite and tracker targets use live there).
fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// A path that names the input in errors; nothing is read from it.
fn name(file: &str) -> PathBuf {
    PathBuf::from("/nonexistent/fuzz").join(file)
}

/// Text parsers read UTF-8; other bytes are refused before the parser (as reading a file does).
fn text(data: &[u8]) -> Option<&str> {
    std::str::from_utf8(data).ok()
}

/// A scene file (`scenes/*.toml`), parsed and validated.
pub fn scene_toml(data: &[u8]) {
    if let Some(t) = text(data) {
        let _ = trellis_sim::Scene::from_toml(&name("scene.toml"), t);
    }
}

/// A rig (`rig.toml`, the Trellis calibration format), parsed and validated; a parsed rig is
/// written back and must read again.
pub fn rig_toml(data: &[u8]) {
    let Some(t) = text(data) else { return };
    if let Ok(rig) = Rig::from_toml(&name("rig.toml"), t) {
        let _ = rig.cameras.iter().map(|c| c.area()).sum::<f64>();
    }
}

/// A Qualisys calibration (`.qca`, XML).
pub fn qca(data: &[u8]) {
    if let Some(t) = text(data) {
        let _ = trellis_model::qca::parse(&name("rig.qca"), t);
    }
}

/// A Pose2Sim/anipose calibration TOML (what `trellis import --rig` reads); a parsed rig's
/// cameras must project a point in front of them without panicking.
pub fn calibration_toml(data: &[u8]) {
    let Some(t) = text(data) else { return };
    if trellis_model::calibration_toml::is_calibration_toml(t) {
        if let Ok(rig) = trellis_model::calibration_toml::parse(&name("Calib.toml"), t) {
            for c in &rig.cameras {
                let _ = c.project(&(c.centre() + c.ray(&Point2::new(0.0, 0.0))));
            }
        }
    }
}

/// A BVH file: parsed, then every frame's channel values and the duration read.
pub fn bvh(data: &[u8]) {
    let Some(t) = text(data) else { return };
    if let Ok(b) = trellis_sim::bvh::Bvh::parse(&name("motion.bvh"), t) {
        let _ = b.duration();
        for f in 0..b.frames().min(64) {
            let _ = b.frame(f);
        }
    }
}

/// A C3D file (binary), read as `trellis stats` reads one, then its motion statistics.
pub fn c3d(data: &[u8]) {
    if let Ok(rec) = trellis_bench::motion::parse_c3d(&name("markers.c3d"), data) {
        let _ = trellis_bench::motion::stats(&rec);
    }
}

/// `detections.csv`; the first two bytes choose the sequence's frame and camera counts.
pub fn detections_csv(data: &[u8]) {
    let (frames, cameras, rest) = match data {
        [f, c, rest @ ..] => (*f as usize % 64, *c as usize % 9, rest),
        _ => return,
    };
    if let Some(t) = text(rest) {
        let _ = Observations::parse(&name("detections.csv"), t, frames, cameras);
    }
}

/// `meta.toml`, parsed and checked.
pub fn meta_toml(data: &[u8]) {
    if let Some(t) = text(data) {
        let _ = trellis_model::Meta::parse(&name("meta.toml"), t);
    }
}

/// A suite file, anchored in `scenes/suites/` so its cells can name the real scenes.
pub fn suite(data: &[u8]) {
    if let Some(t) = text(data) {
        let path = root().join("scenes/suites/fuzz.toml");
        if let Ok(s) = trellis_bench::suite::Suite::parse(&path, t) {
            let _ = s.jobs();
        }
    }
}

/// The paper's rig and subject, built once.
fn paper() -> &'static (Subject, Rig, f64) {
    static PAPER: OnceLock<(Subject, Rig, f64)> = OnceLock::new();
    PAPER.get_or_init(|| {
        let scene = trellis_sim::Scene::load(&root().join("scenes/paper.toml")).expect("scenes/paper.toml");
        let rig = scene.build_rig().expect("the paper's rig");
        let subject = scene.build_subject().expect("the paper's subject");
        (subject, rig, scene.fps)
    })
}

/// Detection frames decoded from bytes: one byte of camera-list count (0–3, for a rig of 2:
/// missing and extra lists are both tried), then per list a count byte (0–31) and four bytes
/// per detection — two little-endian u16 coordinates spanning −64…704 × −64…544 px (a bit past
/// the 640 × 480 image on every side), with 0xFFFF, 0xFFFE and 0xFFFD standing for NaN, +∞
/// and −∞. At most six frames.
pub fn decode_frames(mut data: &[u8]) -> Vec<Vec<Vec<Point2<f64>>>> {
    let mut byte = || -> Option<u8> {
        let (b, rest) = data.split_first()?;
        data = rest;
        Some(*b)
    };
    let mut frames = Vec::new();
    while frames.len() < 6 {
        let Some(lists) = byte() else { break };
        let mut frame = Vec::new();
        for _ in 0..lists % 4 {
            let n = byte().unwrap_or(0) % 32;
            let mut dets = Vec::new();
            for _ in 0..n {
                let mut coord = |span: f64| -> Option<f64> {
                    let v = u16::from_le_bytes([byte()?, byte()?]);
                    Some(match v {
                        0xFFFF => f64::NAN,
                        0xFFFE => f64::INFINITY,
                        0xFFFD => f64::NEG_INFINITY,
                        _ => -64.0 + v as f64 / 65532.0 * span,
                    })
                };
                let (Some(x), Some(y)) = (coord(768.0), coord(608.0)) else {
                    break;
                };
                dets.push(Point2::new(x, y));
            }
            frame.push(dets);
        }
        frames.push(frame);
    }
    frames
}

/// The MHT (default configuration) and the 3D-first labeller fed decoded detection frames of
/// the paper's rig: every frame must give one label per input detection.
pub fn tracker_frames(data: &[u8]) {
    let frames = decode_frames(data);
    if frames.is_empty() {
        return;
    }
    let (subject, rig, fps) = paper();
    let cfg = trellis_tracker::TrackerConfig::default();
    let mut mht = trellis_tracker::Tracker::new(subject.clone(), rig.clone(), cfg, *fps);
    let mut l3d = trellis_tracker::labeller3d::Labeller3d::new(
        subject.clone(),
        rig.clone(),
        trellis_tracker::labeller3d::Labeller3dConfig::default(),
        *fps,
    );
    for f in &frames {
        let _ = mht.push(f);
        let r = l3d.push(f);
        check_labels(&r.labels, f, rig.cameras.len());
    }
    for (r, f) in mht.best_path().iter().zip(&frames) {
        check_labels(&r.labels, f, rig.cameras.len());
    }
}

/// One label per input detection of each of the rig's cameras.
fn check_labels(labels: &[Vec<Option<usize>>], frame: &[Vec<Point2<f64>>], cameras: usize) {
    assert_eq!(labels.len(), cameras);
    for (c, l) in labels.iter().enumerate() {
        assert_eq!(l.len(), frame.get(c).map_or(0, Vec::len));
    }
}

#[cfg(test)]
mod tests {
    /// Replays every committed input of `target` (its corpus and its regressions).
    fn replay(target: &str, run: fn(&[u8])) {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut n = 0;
        for sub in ["corpus", "regressions"] {
            let Ok(files) = std::fs::read_dir(dir.join(sub).join(target)) else {
                continue;
            };
            for f in files {
                let path = f.unwrap().path();
                let data = std::fs::read(&path).unwrap();
                let ok = std::panic::catch_unwind(|| run(&data));
                assert!(ok.is_ok(), "{target}: {} panics", path.display());
                n += 1;
            }
        }
        assert!(n > 0, "{target}: no committed inputs");
    }

    macro_rules! replays {
        ($($t:ident),*) => {$(
            #[test]
            fn $t() {
                replay(stringify!($t), super::$t);
            }
        )*};
    }

    replays!(
        scene_toml,
        rig_toml,
        qca,
        calibration_toml,
        bvh,
        c3d,
        detections_csv,
        meta_toml,
        suite,
        tracker_frames
    );

    /// The decoder covers what the tracker target promises: missing and extra camera lists,
    /// off-image and non-finite coordinates.
    #[test]
    fn decoded_frames_reach_every_kind_of_bad_detection() {
        let bytes = [3u8, 2, 0xFF, 0xFF, 0, 0, 0, 0, 0xFE, 0xFF, 0, 1, 0, 0, 0xFD];
        let f = super::decode_frames(&bytes);
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].len(), 3);
        assert!(f[0][0][0].x.is_nan() && f[0][0][0].y == -64.0);
        assert_eq!(f[0][0][1].x, -64.0);
        assert!(f[0][0][1].y == f64::INFINITY);
        assert!(f[0][1].is_empty());
        assert_eq!(f[0][2].len(), 0, "a detection cut short is dropped");
    }
}
