//! Camera rigs: the TOML file format, its validation, and the generators `ring` and `pair`.
use crate::camera::{Camera, Distortion};
use crate::error::{parse_toml, read_to_string, write_atomic, Error, Result};
use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A set of calibrated cameras observing the capture volume.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    pub cameras: Vec<Camera>,
}

/// One camera as written in `rig.toml`.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    name: String,
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    #[serde(default, skip_serializing_if = "Distortion::is_zero")]
    distortion: Distortion,
    /// Camera centre in world coordinates (m).
    position: [f64; 3],
    /// World-to-camera rotation, rows (OpenCV R).
    rotation: [[f64; 3]; 3],
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RigFile {
    #[serde(rename = "camera", default)]
    cameras: Vec<CameraFile>,
}

impl Rig {
    /// `n` cameras evenly spaced on a circle of `radius` at `height`, aimed at `target`.
    pub fn ring(
        n: usize,
        radius: f64,
        height: f64,
        target: Point3<f64>,
        width: u32,
        image_height: u32,
        hfov: f64,
    ) -> Rig {
        let cameras = (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                let pos = Point3::new(target.x + radius * a.cos(), target.y + radius * a.sin(), height);
                Camera::look_at(format!("cam{i}"), pos, target, width, image_height, hfov)
            })
            .collect();
        Rig { cameras }
    }

    /// The paper's set-up: two cameras at `radius` from the target, 90° apart in azimuth.
    pub fn pair(radius: f64, height: f64, target: Point3<f64>, width: u32, image_height: u32, hfov: f64) -> Rig {
        let cameras = [0f64, 90.0]
            .iter()
            .enumerate()
            .map(|(i, deg)| {
                let a = (deg - 45.0).to_radians();
                let pos = Point3::new(target.x + radius * a.cos(), target.y + radius * a.sin(), height);
                Camera::look_at(format!("cam{i}"), pos, target, width, image_height, hfov)
            })
            .collect();
        Rig { cameras }
    }

    /// Loads a rig: a Qualisys calibration ([`crate::qca`]) when the file name ends in `.qca` or `.qca.txt`,
    /// a Pose2Sim/anipose calibration ([`crate::calibration_toml`]) when the TOML's tables hold
    /// a `matrix`, the Trellis TOML format otherwise.
    pub fn load(path: &Path) -> Result<Rig> {
        if crate::qca::is_qca_path(path) {
            return crate::qca::load(path);
        }
        let text = read_to_string(path)?;
        if crate::calibration_toml::is_calibration_toml(&text) {
            return crate::calibration_toml::parse(path, &text);
        }
        Rig::from_toml(path, &text)
    }

    /// Parses and validates a rig; `path` only names the source in errors.
    pub fn from_toml(path: &Path, text: &str) -> Result<Rig> {
        let file: RigFile = parse_toml(path, text)?;
        if file.cameras.is_empty() {
            return Err(Error::invalid(path, "camera", "the rig has no cameras"));
        }
        let mut cameras = Vec::with_capacity(file.cameras.len());
        for (i, c) in file.cameras.into_iter().enumerate() {
            let field = |f: &str| format!("camera[{i}].{f}");
            let finite = [
                c.fx,
                c.fy,
                c.cx,
                c.cy,
                c.distortion.k1,
                c.distortion.k2,
                c.distortion.p1,
                c.distortion.p2,
                c.distortion.k3,
            ];
            let names = [
                "fx",
                "fy",
                "cx",
                "cy",
                "distortion.k1",
                "distortion.k2",
                "distortion.p1",
                "distortion.p2",
                "distortion.k3",
            ];
            for (v, n) in finite.iter().zip(names) {
                if !v.is_finite() {
                    return Err(Error::invalid(path, field(n), "must be a finite number"));
                }
            }
            if c.position
                .iter()
                .chain(c.rotation.iter().flatten())
                .any(|v| !v.is_finite())
            {
                return Err(Error::invalid(
                    path,
                    field("position/rotation"),
                    "must be finite numbers",
                ));
            }
            if c.width == 0 || c.height == 0 {
                return Err(Error::invalid(
                    path,
                    field("width/height"),
                    "image size must be positive",
                ));
            }
            if c.fx <= 0.0 || c.fy <= 0.0 {
                return Err(Error::invalid(path, field("fx/fy"), "focal lengths must be positive"));
            }
            let r = Matrix3::from_row_slice(&c.rotation.concat());
            let ortho = (r * r.transpose() - Matrix3::identity()).abs().max();
            if ortho > 1e-6 || (r.determinant() - 1.0).abs() > 1e-6 {
                return Err(Error::invalid(
                    path,
                    field("rotation"),
                    "must be a proper rotation (orthonormal, det = +1)",
                ));
            }
            let pos = Vector3::from(c.position);
            cameras.push(Camera {
                name: c.name,
                width: c.width,
                height: c.height,
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                distortion: c.distortion,
                rotation: r,
                translation: -(r * pos),
            });
        }
        Ok(Rig { cameras })
    }

    pub fn to_toml(&self) -> String {
        let file = RigFile {
            cameras: self
                .cameras
                .iter()
                .map(|c| {
                    let r = c.rotation;
                    CameraFile {
                        name: c.name.clone(),
                        width: c.width,
                        height: c.height,
                        fx: c.fx,
                        fy: c.fy,
                        cx: c.cx,
                        cy: c.cy,
                        distortion: c.distortion,
                        position: c.centre().coords.into(),
                        rotation: [0, 1, 2].map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]),
                    }
                })
                .collect(),
        };
        let body = toml::to_string(&file).expect("a rig always serialises");
        format!("# Trellis rig: position = camera centre (m, world, Z up); rotation = world-to-camera rows (OpenCV R,\n# camera x right, y down, z forward); pixels with (0,0) at the centre of the top-left pixel.\n\n{body}")
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        write_atomic(path, self.to_toml().as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    #[test]
    fn toml_round_trip_preserves_projection() {
        let rig = Rig::ring(5, 4.5, 2.0, Point3::new(0.0, 0.0, 1.0), 640, 480, 1.0);
        let back = Rig::from_toml(&PathBuf::from("r.toml"), &rig.to_toml()).unwrap();
        let p = Point3::new(0.3, -0.2, 1.4);
        for (a, b) in rig.cameras.iter().zip(&back.cameras) {
            let (ua, ub) = (a.project(&p).unwrap(), b.project(&p).unwrap());
            assert!((ua - ub).norm() < 1e-9);
        }
    }

    /// A hand-written rig.toml: a camera at (0, −4, 1) looking along +y, level; the point
    /// (0.5, 0, 1.2) is 4 m ahead, 0.5 m right, 0.2 m up: u = 800 · 0.5 / 4 + 319.5 = 419.5,
    /// v = 239.5 − 800 · 0.2 / 4 = 199.5.
    #[test]
    fn rig_toml_projects_a_known_point_in_closed_form() {
        let text = "[[camera]]\nname = \"front\"\nwidth = 640\nheight = 480\nfx = 800.0\nfy = 800.0\n\
                    cx = 319.5\ncy = 239.5\nposition = [0.0, -4.0, 1.0]\n\
                    rotation = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]\n";
        let rig = Rig::from_toml(&PathBuf::from("r.toml"), text).unwrap();
        let uv = rig.cameras[0].project(&Point3::new(0.5, 0.0, 1.2)).unwrap();
        assert!((uv.x - 419.5).abs() < 1e-9 && (uv.y - 199.5).abs() < 1e-9, "{uv}");
    }

    #[test]
    fn ring_cameras_all_see_the_target_at_the_centre() {
        let rig = Rig::ring(8, 4.5, 2.5, Point3::new(0.0, 0.0, 1.0), 640, 480, 1.0);
        for c in &rig.cameras {
            let uv = c.project(&Point3::new(0.0, 0.0, 1.0)).unwrap();
            assert!((uv.x - 319.5).abs() < 1e-9 && (uv.y - 239.5).abs() < 1e-9);
            let d = (c.centre() - Point3::new(0.0, 0.0, 1.0)).norm();
            assert!((d - 4.5f64.hypot(1.5)).abs() < 1e-9);
        }
    }

    #[test]
    fn bad_rigs_name_the_field() {
        let p = PathBuf::from("bad.toml");
        let good = Rig::pair(4.5, 2.0, Point3::new(0.0, 0.0, 1.0), 640, 480, 1.0).to_toml();
        let nan = good.replacen("fx = ", "fx = nan #", 1);
        let e = Rig::from_toml(&p, &nan).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("camera[0].fx"), "{e}");
        let e = Rig::from_toml(&p, "").unwrap_err().to_string();
        assert!(e.contains("no cameras"), "{e}");
        let unknown = good.replacen("width = ", "colour = 3\nwidth = ", 1);
        let e = Rig::from_toml(&p, &unknown).unwrap_err().to_string();
        assert!(e.contains("bad.toml:") && e.contains("colour"), "{e}");
    }
}
