//! Motion statistics of any recording — a C3D file, a BVH file (retargeted by the simulator)
//! or a simulated sequence's truth — so generated dances can be held against real ones.
use nalgebra::Point3;
use std::path::Path;
use trellis_model::error::{Error, Result};
use trellis_sim::choreography::{motion_stats, MotionStats};

/// Marker trajectories in metres (frame-major; NaN where a marker is missing) and the rate.
pub struct Recording {
    pub markers: Vec<Vec<Point3<f64>>>,
    pub fps: f64,
}

/// The C3D reader's error in words: the OS's message for a read failure, else the
/// variant's name spelt out ("InvalidHeaderStartBlock" → "invalid header start block").
fn c3d_error(e: &c3dio::C3dParseError) -> String {
    match e {
        c3dio::C3dParseError::ReadError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            "the file ends early (truncated, or not C3D)".into()
        }
        c3dio::C3dParseError::ReadError(io) => io.to_string(),
        other => {
            let debug = format!("{other:?}");
            let name = debug.split('(').next().unwrap_or(&debug);
            let mut words = String::new();
            for (i, ch) in name.chars().enumerate() {
                if ch.is_uppercase() && i > 0 {
                    words.push(' ');
                }
                words.extend(ch.to_lowercase());
            }
            words
        }
    }
}

/// Reads a C3D file's 3D points (units from POINT:UNITS; invalid points become NaN).
pub fn read_c3d(path: &Path) -> Result<Recording> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_c3d(path, &bytes)
}

/// [`read_c3d`] from the file's bytes (`path` names it in errors).
pub fn parse_c3d(path: &Path, bytes: &[u8]) -> Result<Recording> {
    let bad = |why: String| Error::Model(format!("{}: not a readable C3D file: {why}", path.display()));
    claimed_size_fits(bytes).map_err(bad)?;
    let c3d = c3d_from_bytes(bytes).ok_or_else(|| bad("malformed header or parameter blocks".into()))?;
    let c3d = c3d.map_err(bad)?;
    let p = &c3d.points;
    let units: String = p.units.iter().collect();
    let scale = match units.trim() {
        "m" => 1.0,
        "cm" => 0.01,
        _ => 0.001,
    };
    let mut markers = Vec::with_capacity(p.rows());
    for f in 0..p.rows() {
        markers.push(
            (0..p.cols())
                .map(|m| {
                    let q = &p[f][m];
                    if q.residual < 0.0 {
                        Point3::new(f64::NAN, f64::NAN, f64::NAN)
                    } else {
                        Point3::new(
                            q.point[0] as f64 * scale,
                            q.point[1] as f64 * scale,
                            q.point[2] as f64 * scale,
                        )
                    }
                })
                .collect(),
        );
    }
    if p.frame_rate <= 0.0 || !p.frame_rate.is_finite() {
        return Err(Error::invalid(
            path,
            "POINT:RATE",
            "the frame rate is missing or not positive",
        ));
    }
    Ok(Recording {
        markers,
        fps: p.frame_rate as f64,
    })
}

/// Checks that the frames and points the C3D header claims fit in the file before `c3dio`
/// allocates room for them (a 2 KB file claiming 65,535 frames of 65,535 points made it ask for
/// tens of GB, found by fuzzing): every frame takes at least 8 bytes per point and 2 per
/// analog sample (the integer format).
fn claimed_size_fits(bytes: &[u8]) -> std::result::Result<(), String> {
    if bytes.len() < 512 {
        return Err("shorter than its 512-byte header".into());
    }
    let param = bytes[0] as usize;
    let Some(proc_type) = param.checked_sub(1).and_then(|b| bytes.get(512 * b + 3)) else {
        return Err(format!("parameter block {param} is not in the file"));
    };
    // 84 Intel and 85 DEC store integers little-endian, 86 MIPS big-endian.
    let u16_at = |i: usize| {
        let b = [bytes[i], bytes[i + 1]];
        if *proc_type == 86 {
            u16::from_be_bytes(b)
        } else {
            u16::from_le_bytes(b)
        }
    };
    let (points, analog) = (u16_at(2) as usize, u16_at(4) as usize);
    let (first, last, data) = (u16_at(6), u16_at(8), u16_at(16) as usize);
    if last < first {
        return Err(format!("last frame {last} before first frame {first}"));
    }
    if data <= param {
        return Err(format!("data block {data} not after the parameter block {param}"));
    }
    let frames = (last - first) as usize + 1;
    let needed = 512 * (data - 1) + frames * (8 * points + 2 * analog);
    if needed > bytes.len() {
        return Err(format!(
            "the header claims {frames} frames of {points} points and {analog} analog samples, \
             more than the file's {} bytes hold",
            bytes.len()
        ));
    }
    Ok(())
}

/// `c3dio`'s reader, which panics on some malformed files (block numbers of 0, blocks out of
/// order: found by fuzzing, `fuzz/regressions/c3d/`): its panic is caught (quietly) and
/// becomes `None`, so a bad file is an error like any other.
fn c3d_from_bytes(bytes: &[u8]) -> Option<std::result::Result<c3dio::C3d, String>> {
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let read = std::panic::catch_unwind(|| c3dio::C3d::from_bytes(bytes).map_err(|e| c3d_error(&e)));
    std::panic::set_hook(hook);
    read.ok()
}

/// Reads a simulated sequence's true marker positions and its frame rate (through the model's
/// truth reader).
pub fn read_sequence(dir: &Path) -> Result<Recording> {
    let meta = trellis_model::Meta::load(&dir.join("observations/meta.toml"))?;
    let truth = trellis_model::Truth::load(&dir.join("truth"), meta.frames, meta.cameras.len(), &meta.markers)?;
    Ok(Recording {
        markers: truth.markers,
        fps: meta.fps,
    })
}

/// A BVH file's motion as the markers of the full-body humanoid it is retargeted onto (BVH
/// has joints, not markers, and its units are the exporter's): no blend from the A-pose, at
/// the file's own frame rate.
pub fn read_bvh(path: &Path) -> Result<Recording> {
    use trellis_sim::bvh::{Bvh, BvhConfig, Retargeter};
    let bvh = Bvh::load(path)?;
    let subject = trellis_model::Subject::humanoid("fullbody")?;
    let cfg = BvhConfig {
        blend: 0.0,
        ..BvhConfig::new(path)
    };
    let fps = 1.0 / bvh.frame_time;
    // The converter's T-pose first frame is skipped, so the motion is one frame shorter.
    let duration = (bvh.duration() - 2.0 * bvh.frame_time).max(0.0);
    let frames = Retargeter::new(&subject, &bvh, &cfg)?.play(fps, duration)?.frames;
    Ok(Recording {
        markers: trellis_sim::choreography::marker_trajectories(&subject, &frames),
        fps,
    })
}

/// Reads whatever `path` is: a `.c3d` or `.bvh` file or a sequence folder.
pub fn read_any(path: &Path) -> Result<Recording> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if path.is_dir() {
        read_sequence(path)
    } else if ext == "c3d" {
        read_c3d(path)
    } else if ext == "bvh" {
        read_bvh(path)
    } else {
        Err(Error::invalid(
            path,
            "file",
            "expected a .c3d or .bvh file or a sequence folder",
        ))
    }
}

/// Speed and acceleration percentiles of a recording.
pub fn stats(rec: &Recording) -> MotionStats {
    motion_stats(&rec.markers, rec.fps)
}
