//! The calibration TOML of Pose2Sim and anipose: one table per camera (`[cam_1]`, `[cam_2]`,
//! …, or any name) with `name`, `size = [width, height]` (px), `matrix` (the 3×3 intrinsic
//! matrix K), `distortions` (OpenCV k1 k2 p1 p2 [k3]), `rotation` (a Rodrigues vector, rad)
//! and `translation` (m), both world to camera as OpenCV writes them: `x_cam = R·X + t`;
//! `fisheye` (optional). Other tables (`[metadata]`) are ignored. OpenCV's pixel convention
//! is Trellis's ((0, 0) the centre of the top-left pixel), so K is taken as written.
//!
//! The fisheye (equidistant) lens model is not one [`crate::camera`] can represent: such a
//! camera is an error, not an approximation.
use crate::camera::{Camera, Distortion};
use crate::error::{parse_toml, Error, Result};
use crate::rig::Rig;
use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::Deserialize;
use std::path::Path;

/// True when a TOML text is a calibration file of this kind rather than a Trellis rig: a
/// top-level table holding a `matrix`.
pub fn is_calibration_toml(text: &str) -> bool {
    match toml::from_str::<toml::Table>(text) {
        Ok(t) => !t.contains_key("camera") && t.values().any(|v| v.get("matrix").is_some()),
        Err(_) => false,
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CamFile {
    name: Option<String>,
    size: [f64; 2],
    matrix: [[f64; 3]; 3],
    distortions: Vec<f64>,
    rotation: [f64; 3],
    translation: [f64; 3],
    #[serde(default)]
    fisheye: bool,
}

/// Parses a calibration TOML; `path` only names the source in errors. Cameras come in the
/// order of the number in their table's name (`cam_2` before `cam_10`), other names after,
/// alphabetically.
pub fn parse(path: &Path, text: &str) -> Result<Rig> {
    let table: toml::Table = parse_toml(path, text)?;
    let mut keys: Vec<&String> = table
        .iter()
        .filter(|(_, v)| v.get("matrix").is_some())
        .map(|(k, _)| k)
        .collect();
    if keys.is_empty() {
        return Err(Error::invalid(path, "cam_*", "no camera table (one with a `matrix`)"));
    }
    let number = |k: &str| k.rsplit('_').next().and_then(|n| n.parse::<u64>().ok());
    keys.sort_by_key(|k| (number(k).is_none(), number(k), (*k).clone()));
    let mut cameras = Vec::with_capacity(keys.len());
    for key in keys {
        let field = |f: &str| format!("{key}.{f}");
        let c: CamFile = table[key].clone().try_into().map_err(|e: toml::de::Error| {
            Error::invalid(path, key.as_str(), e.message().replace('\n', " ").trim().to_string())
        })?;
        if c.fisheye {
            return Err(Error::invalid(
                path,
                field("fisheye"),
                "fisheye lenses (OpenCV's equidistant model) are not supported; calibrate with the pinhole model",
            ));
        }
        let k = c.matrix;
        let numbers = k
            .iter()
            .flatten()
            .chain(&c.size)
            .chain(&c.distortions)
            .chain(&c.rotation)
            .chain(&c.translation);
        if numbers.clone().any(|v| !v.is_finite()) {
            return Err(Error::invalid(path, key.as_str(), "every number must be finite"));
        }
        let (w, h) = (c.size[0], c.size[1]);
        if !(w >= 1.0 && h >= 1.0 && w.fract() == 0.0 && h.fract() == 0.0 && w <= 1e6 && h <= 1e6) {
            return Err(Error::invalid(
                path,
                field("size"),
                "must be [width, height] in whole pixels",
            ));
        }
        if !(k[0][0] > 0.0 && k[1][1] > 0.0) {
            return Err(Error::invalid(
                path,
                field("matrix"),
                "focal lengths K[0][0], K[1][1] must be positive",
            ));
        }
        if k[0][1] != 0.0 || k[1][0] != 0.0 || k[2] != [0.0, 0.0, 1.0] {
            return Err(Error::invalid(
                path,
                field("matrix"),
                "must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)",
            ));
        }
        let d = &c.distortions;
        let extra_zero = d.len() > 5 && d[5..].iter().all(|&v| v == 0.0);
        if !((4..=5).contains(&d.len()) || extra_zero) {
            return Err(Error::invalid(
                path,
                field("distortions"),
                format!("expected k1 k2 p1 p2 [k3] (4 or 5 values), found {}", d.len()),
            ));
        }
        let rotation: Matrix3<f64> = Rotation3::new(Vector3::from(c.rotation)).into_inner();
        cameras.push(Camera {
            name: c.name.unwrap_or_else(|| key.clone()),
            width: w as u32,
            height: h as u32,
            fx: k[0][0],
            fy: k[1][1],
            cx: k[0][2],
            cy: k[1][2],
            distortion: Distortion {
                k1: d[0],
                k2: d[1],
                p1: d[2],
                p2: d[3],
                k3: d.get(4).copied().unwrap_or(0.0),
            },
            rotation,
            translation: Vector3::from(c.translation),
        });
    }
    Ok(Rig { cameras })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;
    use std::path::PathBuf;

    /// Two cameras: `cam_1` rotated 90° about its z axis (Rodrigues (0, 0, π/2)), `cam_2`
    /// unrotated with distortion; written as Pose2Sim writes them.
    const TEXT: &str = r#"
[cam_2]
name = "side"
size = [ 640.0, 480.0,]
matrix = [ [ 500.0, 0.0, 320.0,], [ 0.0, 510.0, 240.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.2, 0.05, 0.001, -0.002,]
rotation = [ 0.0, 0.0, 0.0,]
translation = [ 0.0, 0.0, 0.0,]
fisheye = false

[cam_1]
name = "top"
size = [ 1920.0, 1080.0,]
matrix = [ [ 1000.0, 0.0, 959.5,], [ 0.0, 1000.0, 539.5,], [ 0.0, 0.0, 1.0,],]
distortions = [ 0.0, 0.0, 0.0, 0.0,]
rotation = [ 0.0, 0.0, 1.5707963267948966,]
translation = [ 0.1, 0.0, 2.0,]
fisheye = false

[metadata]
adjusted = false
error = 0.0
"#;

    #[test]
    fn cameras_project_known_points_in_closed_form() {
        let p = PathBuf::from("calib.toml");
        assert!(is_calibration_toml(TEXT));
        let rig = parse(&p, TEXT).unwrap();
        assert_eq!(rig.cameras.len(), 2);
        let (top, side) = (&rig.cameras[0], &rig.cameras[1]);
        assert_eq!((top.name.as_str(), top.width, top.height), ("top", 1920, 1080));
        assert_eq!(side.name, "side");
        // R = Rz(90°) maps X = (0.2, 0.3, 1) to (−0.3, 0.2, 1); + t = (−0.2, 0.2, 3).
        // u = 1000 · (−0.2 / 3) + 959.5 = 892.8333…, v = 1000 · (0.2 / 3) + 539.5 = 606.1666…
        let uv = top.project(&Point3::new(0.2, 0.3, 1.0)).unwrap();
        assert!((uv.x - (959.5 - 200.0 / 3.0)).abs() < 1e-9, "{uv}");
        assert!((uv.y - (539.5 + 200.0 / 3.0)).abs() < 1e-9, "{uv}");
        // Distorted camera at the origin: the hand computation of camera.rs's test, k3 = 0.
        // x = 0.2, y = −0.1, r² = 0.05; radial = 1 − 0.01 + 0.000125 = 0.990125;
        // xd = 0.198025 − 0.00004 − 0.00026 = 0.197725, yd = −0.0990125 + 0.00007 + 0.00008
        // = −0.0988625; u = 500 xd + 320 = 418.8625, v = 510 yd + 240 = 189.580125.
        let uv = side.project(&Point3::new(0.2, -0.1, 1.0)).unwrap();
        assert!((uv.x - 418.8625).abs() < 1e-9, "{uv}");
        assert!((uv.y - 189.580125).abs() < 1e-9, "{uv}");
        // Rig::load dispatches on the content of a .toml.
        let dir = tempfile_dir();
        let path = dir.join("Calib_scene.toml");
        std::fs::write(&path, TEXT).unwrap();
        assert_eq!(Rig::load(&path).unwrap(), rig);
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn tempfile_dir() -> PathBuf {
        let d = std::env::temp_dir().join(format!("trellis-calib-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn bad_calibrations_name_the_table_and_field() {
        let p = PathBuf::from("calib.toml");
        let fish = TEXT.replacen("fisheye = false", "fisheye = true", 1);
        let e = parse(&p, &fish).unwrap_err().to_string();
        assert!(e.contains("calib.toml") && e.contains("cam_2.fisheye"), "{e}");
        let skew = TEXT.replacen("[ 500.0, 0.0, 320.0,]", "[ 500.0, 3.0, 320.0,]", 1);
        let e = parse(&p, &skew).unwrap_err().to_string();
        assert!(e.contains("cam_2.matrix"), "{e}");
        let short = TEXT.replacen("[ -0.2, 0.05, 0.001, -0.002,]", "[ -0.2,]", 1);
        let e = parse(&p, &short).unwrap_err().to_string();
        assert!(e.contains("cam_2.distortions"), "{e}");
        let missing = TEXT.replacen("rotation = [ 0.0, 0.0, 0.0,]\n", "", 1);
        let e = parse(&p, &missing).unwrap_err().to_string();
        assert!(e.contains("cam_2") && e.contains("rotation"), "{e}");
        assert!(!is_calibration_toml("[[camera]]\nname = \"a\"\n"));
    }
}
