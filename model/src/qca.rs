//! Imports Qualisys Track Manager (QTM) calibration exports (`.qca`, `.qca.txt`: XML) as a [`Rig`].
//!
//! A file holds `<calibration>` → `<cameras>` → `<camera active serial …>`, each camera with `<fov_marker>`,
//! `<fov_video>` (image rectangles in sensor pixels), `<transform x y z r11 … r33>` and `<intrinsic …>`. The
//! conventions below were decided against the format's units and against a real QTM 2021.1 export of an Oqus rig
//! (four cameras checked; read, not copied: it is not in this repository); the fixture `tests/data/two_cameras.qca`
//! pins them with closed-form projections.
//!
//! - **Image.** The camera's image is its `fov_marker` rectangle (the marker-mode image, where a mocap camera's
//!   detections come from); [`ImageArea::Video`] takes `fov_video` instead. `left`, `top`, `right`, `bottom` are
//!   inclusive pixel indices on the sensor, so width = right − left + 1 and height = bottom − top + 1: a full
//!   1280 × 1024 Oqus 300 sensor reads right = 1279, bottom = 1023, with `sensorMaxU` = 81919 = 64 · 1280 − 1.
//!   (`right − left` would make every image one pixel short.)
//! - **Pixels.** `focalLengthU/V` and `centerPointU/V` are in sensor subpixels, 64 to the pixel, counted from the
//!   sensor's top-left pixel. So fx = focalLengthU / 64 and cx = centerPointU / 64 − left (cy likewise with `top`):
//!   pixel (0, 0) of the image is sensor pixel (left, top) of the chosen rectangle, and the principal point moves
//!   with the crop. Subpixel 0 is taken as the centre of the first pixel, as Trellis counts pixels; the format does
//!   not say whether it is that pixel's centre or its edge, so absolute positions carry up to ½ px of doubt.
//! - **Distortion is not scaled.** k1, k2, k3 = `radialDistortion1/2/3`, p1, p2 = `tangentalDistortion1/2`, as
//!   written. The radial terms multiply r², r⁴, r⁶ with r the normalised (x/z, y/z) radius: unitless, untouched by
//!   the 1/64 that converts subpixels to pixels. A change of pixel unit could only rescale them by powers of the
//!   ratio (k1 by s², k2 by s⁴), never all of them, tangential ones too, by one factor; Pose2Sim's uniform 1/64 is
//!   the intrinsic-matrix scaling misapplied, hidden there because its writer multiplies by 64 again. The values
//!   agree: real files hold k1 ≈ −0.13 (25 mm lens) and −0.36 (16 mm lens), i.e. a few to ten per cent of barrel
//!   distortion at the image corners, as such lenses have; divided by 64 they would be invisible (< 0.2 %).
//!   The tangential pairing (p1 = `tangentalDistortion1`) is the natural reading but is not verified against a
//!   known projection: should QTM define it in its y-up camera frame, p1 changes sign. Typical values (~1e-3)
//!   move a corner pixel by about one pixel.
//! - **Pose.** `x y z` is the camera centre in mm (→ m). Write M for the matrix whose row i is (ri1, ri2, ri3):
//!   its rows are the camera's axes in the world — QTM's camera frame has x right, y up and z backwards (the
//!   camera looks along −z) — so M is world-to-camera in QTM axes and the camera-to-world matrix ("object view")
//!   is R_qtm = Mᵀ, listed column by column. OpenCV's frame (x right, y down, z forward) is QTM's turned half a
//!   turn about x, so R = diag(1, −1, −1) · R_qtmᵀ = diag(1, −1, −1) · M and t = −R c. On the real export, rows
//!   as axes make every camera look down into the capture volume (its optical axis passes within 0.5 m of the
//!   vertical through the origin) with x nearly level and y up; reading the rij as row-major camera-to-world
//!   instead makes one camera look upside down away from the volume and the others miss it by metres.
//!   The fixture checks that a point in front of the camera projects with positive depth.
//!   M must be a rotation to 1e-4 (files round to about 6 decimals); it is then snapped to the nearest exact
//!   rotation, so the rig saves and reloads as TOML.
//! - **Cameras kept.** Cameras with `active="0"` (switched off in QTM) or `calibrated="false"` (a failed camera:
//!   its numbers are meaningless) are skipped without a message, and their numbers are not read; the others keep
//!   the file's order and are named by `serial` (`cam<i>` without one). A file with none left is an error.
//! - **Ignored.** `focallength` (mm), `sensorMin/Max*`, the `fov_*_max` rectangles, `viewrotation` (QTM's display
//!   rotation: intrinsics stay in the sensor's orientation), residuals and the `<results>`. `skew` must be zero
//!   (below 1e-3 px): the camera model has none. `skew` and `radialDistortion3` default to 0 when absent; every
//!   other value named above is required.
//!
//! Errors name the file and the line, and for a camera its index among the file's `<camera>` elements and its
//! serial, e.g. `rig.qca:14: camera[1] (serial 10002): transform.r12: missing attribute`.
use crate::camera::{Camera, Distortion};
use crate::error::{read_to_string, Error, Result};
use crate::rig::Rig;
use nalgebra::{Matrix3, Vector3};
use roxmltree::{Document, Node};
use std::path::Path;

/// Sensor subpixels per pixel in `focalLength*` and `centerPoint*`.
const SUBPIXELS: f64 = 64.0;
/// Largest accepted |M Mᵀ − I| entry and |det M − 1| of a file's rotation.
const ROTATION_TOLERANCE: f64 = 1e-4;
/// Largest accepted skew, in pixels per unit of normalised y.
const MAX_SKEW_PX: f64 = 1e-3;

/// Which of a camera's rectangles is its image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ImageArea {
    /// `fov_marker`: the marker-mode image, where detections come from.
    #[default]
    Marker,
    /// `fov_video`: the video-mode image.
    Video,
}

impl ImageArea {
    fn element(self) -> &'static str {
        match self {
            ImageArea::Marker => "fov_marker",
            ImageArea::Video => "fov_video",
        }
    }
}

/// True when `path` names a Qualisys calibration: its file name ends in `.qca` or `.qca.txt` (any case).
pub fn is_qca_path(path: &Path) -> bool {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    name.ends_with(".qca") || name.ends_with(".qca.txt")
}

/// Reads a QTM calibration file as a rig, with the marker image of each camera.
pub fn load(path: &Path) -> Result<Rig> {
    load_with(path, ImageArea::Marker)
}

/// Reads a QTM calibration file as a rig, with the chosen image of each camera.
pub fn load_with(path: &Path, area: ImageArea) -> Result<Rig> {
    let text = read_to_string(path)?;
    parse_with(path, &text, area)
}

/// Parses QTM calibration XML with the marker image of each camera; `path` only names the source in errors.
pub fn parse(path: &Path, text: &str) -> Result<Rig> {
    parse_with(path, text, ImageArea::Marker)
}

/// Parses QTM calibration XML with the chosen image of each camera; `path` only names the source in errors.
pub fn parse_with(path: &Path, text: &str, area: ImageArea) -> Result<Rig> {
    let doc = Document::parse(text).map_err(|e| xml_error(path, text, &e))?;
    let file = File { path, doc: &doc };
    let root = doc.root_element();
    let calibration = if root.has_tag_name("calibration") {
        root
    } else {
        root.descendants()
            .find(|n| n.has_tag_name("calibration"))
            .ok_or_else(|| file.error(root, "no <calibration> element: not a QTM calibration file"))?
    };
    let cameras = child(calibration, "cameras").ok_or_else(|| file.error(calibration, "no <cameras> element"))?;
    let mut rig = Vec::new();
    for (index, node) in cameras.children().filter(|n| n.has_tag_name("camera")).enumerate() {
        let cam = CameraNode {
            file: &file,
            node,
            index,
        };
        if cam.is_used()? {
            rig.push(cam.camera(area)?);
        }
    }
    if rig.is_empty() {
        return Err(file.error(cameras, "no active, calibrated camera in the file"));
    }
    Ok(Rig { cameras: rig })
}

/// A roxmltree error as `file:line: message`; errors without a position point at the end of the text.
fn xml_error(path: &Path, text: &str, e: &roxmltree::Error) -> Error {
    use roxmltree::Error as X;
    let line = match e {
        X::UnexpectedEndOfStream | X::UnclosedRootNode => text.lines().count().max(1),
        _ => e.pos().row as usize,
    };
    Error::parse(path, line, format!("malformed XML: {e}"))
}

fn child<'a, 'i>(node: Node<'a, 'i>, name: &str) -> Option<Node<'a, 'i>> {
    node.children().find(|n| n.has_tag_name(name))
}

struct File<'a, 'i> {
    path: &'a Path,
    doc: &'a Document<'i>,
}

impl File<'_, '_> {
    fn line(&self, pos: usize) -> usize {
        self.doc.text_pos_at(pos).row as usize
    }

    fn error(&self, node: Node, msg: impl Into<String>) -> Error {
        Error::parse(self.path, self.line(node.range().start), msg)
    }
}

/// One `<camera>` element and what its errors need to name it.
struct CameraNode<'f, 'a, 'i> {
    file: &'f File<'a, 'i>,
    node: Node<'a, 'i>,
    index: usize,
}

impl<'a, 'i> CameraNode<'_, 'a, 'i> {
    fn label(&self) -> String {
        match self.node.attribute("serial") {
            Some(s) => format!("camera[{}] (serial {s})", self.index),
            None => format!("camera[{}]", self.index),
        }
    }

    fn error_at(&self, pos: usize, field: &str, msg: impl std::fmt::Display) -> Error {
        Error::parse(
            self.file.path,
            self.file.line(pos),
            format!("{}: {field}: {msg}", self.label()),
        )
    }

    /// False for cameras switched off (`active="0"`) or whose calibration failed (`calibrated="false"`).
    fn is_used(&self) -> Result<bool> {
        if let Some(a) = self.node.attribute_node("active") {
            let v = a.value().trim();
            match v.parse::<i64>() {
                Ok(0) => return Ok(false),
                Ok(_) => {}
                Err(_) => return Err(self.error_at(a.range().start, "active", format!("{v:?} is not 0 or 1"))),
            }
        }
        let failed = self
            .node
            .attribute("calibrated")
            .is_some_and(|c| c.trim().eq_ignore_ascii_case("false"));
        Ok(!failed)
    }

    fn element(&self, name: &str) -> Result<Node<'a, 'i>> {
        child(self.node, name)
            .ok_or_else(|| self.error_at(self.node.range().start, name, format!("missing <{name}> element")))
    }

    fn text(&self, elem: Node<'a, 'i>, name: &str) -> Result<(&'a str, usize)> {
        let field = format!("{}.{name}", elem.tag_name().name());
        let attr = elem
            .attribute_node(name)
            .ok_or_else(|| self.error_at(elem.range().start, &field, "missing attribute"))?;
        Ok((attr.value(), attr.range().start))
    }

    fn float_at(&self, elem: Node<'a, 'i>, name: &str) -> Result<(f64, usize)> {
        let (text, pos) = self.text(elem, name)?;
        let field = format!("{}.{name}", elem.tag_name().name());
        let v: f64 = text
            .trim()
            .parse()
            .map_err(|_| self.error_at(pos, &field, format!("{text:?} is not a number")))?;
        if !v.is_finite() {
            return Err(self.error_at(pos, &field, format!("{text:?} is not a finite number")));
        }
        Ok((v, pos))
    }

    fn float(&self, elem: Node<'a, 'i>, name: &str) -> Result<f64> {
        self.float_at(elem, name).map(|(v, _)| v)
    }

    /// An optional number: `default` when the attribute is absent, an error when it is there but bad.
    fn float_or(&self, elem: Node<'a, 'i>, name: &str, default: f64) -> Result<f64> {
        match elem.attribute(name) {
            None => Ok(default),
            Some(_) => self.float(elem, name),
        }
    }

    /// A non-negative pixel index (QTM writes integers; an integral decimal such as `1279.0` is accepted).
    fn index(&self, elem: Node<'a, 'i>, name: &str) -> Result<u32> {
        let (text, pos) = self.text(elem, name)?;
        let field = format!("{}.{name}", elem.tag_name().name());
        let t = text.trim();
        let v = match t.parse::<u32>() {
            Ok(v) => Some(v),
            Err(_) => t
                .parse::<f64>()
                .ok()
                .filter(|f| f.fract() == 0.0 && *f >= 0.0 && *f <= u32::MAX as f64)
                .map(|f| f as u32),
        };
        v.ok_or_else(|| {
            self.error_at(
                pos,
                &field,
                format!("{text:?} is not a pixel index (a whole number ≥ 0)"),
            )
        })
    }

    fn camera(&self, area: ImageArea) -> Result<Camera> {
        // Image rectangle, inclusive pixel indices on the sensor.
        let fov = self.element(area.element())?;
        let (left, top, right, bottom) = (
            self.index(fov, "left")?,
            self.index(fov, "top")?,
            self.index(fov, "right")?,
            self.index(fov, "bottom")?,
        );
        let fov_name = area.element();
        if right < left || bottom < top {
            return Err(self.error_at(
                fov.range().start,
                fov_name,
                format!("empty rectangle (left {left}, top {top}, right {right}, bottom {bottom})"),
            ));
        }
        let (width, height) = (right - left)
            .checked_add(1)
            .zip((bottom - top).checked_add(1))
            .ok_or_else(|| self.error_at(fov.range().start, fov_name, "rectangle too large"))?;

        // Intrinsics: subpixels → pixels of the image rectangle; distortion as written.
        let intr = self.element("intrinsic")?;
        let (fu, fu_pos) = self.float_at(intr, "focalLengthU")?;
        let (fv, fv_pos) = self.float_at(intr, "focalLengthV")?;
        for (v, pos, name) in [(fu, fu_pos, "focalLengthU"), (fv, fv_pos, "focalLengthV")] {
            if v <= 0.0 {
                return Err(self.error_at(pos, &format!("intrinsic.{name}"), format!("{v} must be positive")));
            }
        }
        let cx = self.float(intr, "centerPointU")? / SUBPIXELS - f64::from(left);
        let cy = self.float(intr, "centerPointV")? / SUBPIXELS - f64::from(top);
        let skew = self.float_or(intr, "skew", 0.0)?;
        if (skew / SUBPIXELS).abs() > MAX_SKEW_PX {
            let pos = intr
                .attribute_node("skew")
                .map_or(intr.range().start, |a| a.range().start);
            return Err(self.error_at(
                pos,
                "intrinsic.skew",
                format!("{skew} is not supported (the camera model has no skew)"),
            ));
        }
        let distortion = Distortion {
            k1: self.float(intr, "radialDistortion1")?,
            k2: self.float(intr, "radialDistortion2")?,
            k3: self.float_or(intr, "radialDistortion3", 0.0)?,
            p1: self.float(intr, "tangentalDistortion1")?,
            p2: self.float(intr, "tangentalDistortion2")?,
        };

        // Pose: rows of M are the camera's QTM axes (x right, y up, z back) in the world.
        let tf = self.element("transform")?;
        let centre = Vector3::new(self.float(tf, "x")?, self.float(tf, "y")?, self.float(tf, "z")?) / 1000.0;
        let mut m = Matrix3::zeros();
        for i in 0..3 {
            for j in 0..3 {
                m[(i, j)] = self.float(tf, &format!("r{}{}", i + 1, j + 1))?;
            }
        }
        let m = nearest_rotation(&m).ok_or_else(|| {
            self.error_at(
                tf.range().start,
                "transform.r11..r33",
                format!("not a rotation (orthonormal with det +1, to {ROTATION_TOLERANCE:e})"),
            )
        })?;
        let rotation = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)) * m;
        Ok(Camera {
            name: self
                .node
                .attribute("serial")
                .map_or_else(|| format!("cam{}", self.index), str::to_string),
            width,
            height,
            fx: fu / SUBPIXELS,
            fy: fv / SUBPIXELS,
            cx,
            cy,
            distortion,
            rotation,
            translation: -(rotation * centre),
        })
    }
}

/// The exact rotation nearest `m` when `m` is one to [`ROTATION_TOLERANCE`], else `None`.
fn nearest_rotation(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let ortho = (m * m.transpose() - Matrix3::identity()).abs().max();
    if !(ortho <= ROTATION_TOLERANCE && (m.determinant() - 1.0).abs() <= ROTATION_TOLERANCE) {
        return None;
    }
    let svd = m.svd(true, true);
    let r = svd.u? * svd.v_t?;
    (r.determinant() > 0.0).then_some(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point2, Point3};
    use std::path::PathBuf;

    fn fixture_path() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/two_cameras.qca")
    }

    fn fixture_text() -> String {
        std::fs::read_to_string(fixture_path()).unwrap()
    }

    fn bad(text: &str) -> String {
        parse(Path::new("bad.qca"), text).unwrap_err().to_string()
    }

    /// 1-based line of the first occurrence of `needle` in `text`.
    fn line_of(text: &str, needle: &str) -> usize {
        text[..text.find(needle).unwrap()].matches('\n').count() + 1
    }

    fn close(a: Point2<f64>, b: Point2<f64>, tol: f64) -> bool {
        (a - b).norm() < tol
    }

    #[test]
    fn fixture_keeps_the_two_usable_cameras_in_order() {
        let rig = load(&fixture_path()).unwrap();
        let names: Vec<_> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["10001", "10002"]);
        let (c0, c1) = (&rig.cameras[0], &rig.cameras[1]);
        assert_eq!((c0.width, c0.height), (1280, 1024));
        assert_eq!((c1.width, c1.height), (1024, 768));
        assert_eq!((c0.fx, c0.fy, c0.cx, c0.cy), (1000.0, 1000.0, 650.25, 500.75));
        assert_eq!((c1.fx, c1.fy, c1.cx, c1.cy), (800.0, 801.0, 536.5, 418.25));
        // Distortion as written, not divided by 64.
        let d = c1.distortion;
        assert_eq!((d.k1, d.k2, d.k3, d.p1, d.p2), (-0.12, 0.05, 0.0, 0.001, -0.0005));
        assert!((c0.centre() - Point3::new(0.0, -4.0, 1.0)).norm() < 1e-12);
        assert!((c1.centre() - Point3::new(4.0, 0.0, 1.5)).norm() < 1e-9);
        for c in &rig.cameras {
            let r = c.rotation;
            assert!((r * r.transpose() - Matrix3::identity()).abs().max() < 1e-12);
            assert!((r.determinant() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn camera_looking_along_y_projects_in_closed_form() {
        let cam = &load(&fixture_path()).unwrap().cameras[0];
        // QTM rows (x right, y up, z back) = (+x, +z, -y); half a turn about x gives OpenCV's (+x, -z, +y).
        let expected = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
        assert!((cam.rotation - expected).abs().max() < 1e-12);
        let pp = Point2::new(650.25, 500.75);
        // On the optical axis, 4 m in front: depth +4 and the principal point.
        let on_axis = Point3::new(0.0, 0.0, 1.0);
        assert!((cam.to_camera(&on_axis).z - 4.0).abs() < 1e-12);
        assert!(close(cam.project(&on_axis).unwrap(), pp, 1e-9));
        // 1 m to world +x (the right of a camera facing +y with z up) at 4 m: f/4 = 250 px right.
        let right = cam.project(&Point3::new(1.0, 0.0, 1.0)).unwrap();
        assert!(close(right, Point2::new(pp.x + 250.0, pp.y), 1e-9), "{right}");
        // 0.5 m above: higher in the image (smaller v) by f · 0.5 / 4 = 125 px.
        let above = cam.project(&Point3::new(0.0, 0.0, 1.5)).unwrap();
        assert!(close(above, Point2::new(pp.x, pp.y - 125.0), 1e-9), "{above}");
        // Behind the camera: no projection.
        assert!(cam.project(&Point3::new(0.0, -5.0, 1.0)).is_none());
    }

    #[test]
    fn pitched_cropped_distorted_camera_projects_in_closed_form() {
        let cam = &load(&fixture_path()).unwrap().cameras[1];
        let (s, c) = (0.5, 3f64.sqrt() / 2.0);
        let forward = Vector3::new(-c, 0.0, -s);
        let (right, up) = (Vector3::new(0.0, 1.0, 0.0), Vector3::new(-s, 0.0, c));
        let centre = Point3::new(4.0, 0.0, 1.5);
        // Principal point in the cropped marker image: (600.5 - 64, 450.25 - 32).
        let pp = Point2::new(536.5, 418.25);
        let on_axis = centre + 3.0 * forward;
        assert!((on_axis - Point3::new(4.0 - 3.0 * c, 0.0, 0.0)).norm() < 1e-12);
        assert!((cam.to_camera(&on_axis).z - 3.0).abs() < 1e-5);
        // The file's rotation is rounded to 6 decimals: allow 1e-3 px.
        assert!(close(cam.project(&on_axis).unwrap(), pp, 1e-3));
        // Normalised x = 1.2 / 3 to the camera's right (+y world): Brown–Conrady by hand with the file's
        // unscaled k1 = -0.12, k2 = 0.05, p1 = 0.001, p2 = -0.0005 (y = 0, so r² = x²).
        let x: f64 = 1.2 / 3.0;
        let r2 = x * x;
        let radial = 1.0 - 0.12 * r2 + 0.05 * r2 * r2;
        let (xd, yd) = (x * radial - 0.0005 * 3.0 * r2, 0.001 * r2);
        let expected = Point2::new(pp.x + 800.0 * xd, pp.y + 801.0 * yd);
        let got = cam.project(&(on_axis + 1.2 * right)).unwrap();
        assert!(close(got, expected, 1e-3), "{got} vs {expected}");
        assert!(cam.in_image(&got));
        // Pose2Sim's 1/64 scaling would put it about 6 px further right: the test tells them apart.
        assert!((800.0 * x * (1.0 - 0.12 / 64.0 * r2) + pp.x - got.x).abs() > 5.0);
        // Along the camera's up: higher in the image.
        let above = cam.project(&(on_axis + 0.3 * up)).unwrap();
        assert!(above.y < pp.y - 50.0 && (above.x - pp.x).abs() < 1.0, "{above}");
    }

    #[test]
    fn video_area_uses_the_video_rectangle() {
        let rig = parse_with(&fixture_path(), &fixture_text(), ImageArea::Video).unwrap();
        let c1 = &rig.cameras[1];
        assert_eq!((c1.width, c1.height, c1.cx, c1.cy), (1280, 1024, 600.5, 450.25));
    }

    #[test]
    fn rig_load_dispatches_on_the_file_name_and_round_trips_through_toml() {
        let dir = std::env::temp_dir().join(format!("trellis-qca-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let txt = dir.join("studio.QCA.txt");
        std::fs::write(&txt, fixture_text()).unwrap();
        let from_txt = Rig::load(&txt);
        let _ = std::fs::remove_dir_all(&dir);
        let rig = Rig::load(&fixture_path()).unwrap();
        assert_eq!(from_txt.unwrap(), rig);
        let back = Rig::from_toml(Path::new("r.toml"), &rig.to_toml()).unwrap();
        let points = [
            Point3::new(0.0, 0.0, 1.0),
            Point3::new(0.7, 0.4, 0.2),
            Point3::new(-0.5, 0.8, 1.6),
            Point3::new(1.4, -0.3, 0.0),
        ];
        for (a, b) in rig.cameras.iter().zip(&back.cameras) {
            assert_eq!((&a.name, a.width, a.height), (&b.name, b.width, b.height));
            for p in &points {
                let (ua, ub) = (a.project(p).unwrap(), b.project(p).unwrap());
                assert!((ua - ub).norm() < 1e-9, "{} {p}: {ua} vs {ub}", a.name);
            }
        }
        assert!(is_qca_path(Path::new("a/b.qca")) && !is_qca_path(Path::new("rig.toml")));
        assert!(!is_qca_path(Path::new("qca")) && !is_qca_path(Path::new("x.qca.toml")));
    }

    #[test]
    fn malformed_xml_names_the_file_and_line() {
        let text = fixture_text();
        let broken = text.replacen("</cameras>", "</camera>", 1);
        let e = bad(&broken);
        assert!(
            e.starts_with(&format!("bad.qca:{}: malformed XML", line_of(&text, "</cameras>"))),
            "{e}"
        );
        let truncated = &text[..text.find("<camera active=\"0\"").unwrap()];
        let e = bad(truncated);
        assert!(
            e.starts_with(&format!("bad.qca:{}: malformed XML", truncated.lines().count())),
            "{e}"
        );
        assert!(bad("").starts_with("bad.qca:1: malformed XML"));
        assert_eq!(e.lines().count(), 1);
    }

    #[test]
    fn missing_attribute_names_camera_and_attribute() {
        let text = fixture_text();
        let line = line_of(&text, "<transform x=\"4000");
        let e = bad(&text.replacen(" r12=\"1.000000\"", "", 1));
        assert_eq!(
            e,
            format!("bad.qca:{line}: camera[1] (serial 10002): transform.r12: missing attribute")
        );
        let e = bad(&text.replacen(" focalLengthV=\"64000.000000\"", "", 1));
        assert!(
            e.contains("camera[0] (serial 10001): intrinsic.focalLengthV: missing attribute"),
            "{e}"
        );
        let e = bad(&text.replacen(
            "<fov_marker left=\"64\" top=\"32\" right=\"1087\" bottom=\"799\"/>",
            "",
            1,
        ));
        assert!(
            e.contains("camera[1] (serial 10002): fov_marker: missing <fov_marker> element"),
            "{e}"
        );
        let e = bad(&text
            .replacen("<cameras>", "<cameras_>", 1)
            .replacen("</cameras>", "</cameras_>", 1));
        assert!(e.starts_with("bad.qca:3: no <cameras> element"), "{e}");
    }

    #[test]
    fn bad_rotations_are_rejected() {
        let text = fixture_text();
        let line = line_of(&text, "<transform x=\"0.000000\" y=\"-4000");
        let cases = [
            (" r11=\"1.000000\"", " r11=\"NaN\"", "not a finite number"),
            (" r11=\"1.000000\"", " r11=\"inf\"", "not a finite number"),
            (" r11=\"1.000000\"", " r11=\"1.1\"", "not a rotation"),
            // A reflection: orthonormal, det -1.
            (" r32=\"-1.000000\"", " r32=\"1.000000\"", "not a rotation"),
            (" r11=\"1.000000\"", " r11=\"one\"", "not a number"),
        ];
        for (from, to, msg) in cases {
            let e = bad(&text.replacen(from, to, 1));
            assert!(
                e.starts_with(&format!("bad.qca:{line}: camera[0] (serial 10001): transform.r")),
                "{e}"
            );
            assert!(e.contains(msg), "{e}");
        }
    }

    #[test]
    fn other_bad_values_are_rejected() {
        let text = fixture_text();
        let cases = [
            (
                "focalLengthU=\"64000.000000\"",
                "focalLengthU=\"0\"",
                "intrinsic.focalLengthU: 0 must be positive",
            ),
            (
                "centerPointV=\"32048.000000\"",
                "centerPointV=\"-nan\"",
                "intrinsic.centerPointV",
            ),
            (
                "skew=\"0.000000\"",
                "skew=\"3.5\"",
                "intrinsic.skew: 3.5 is not supported",
            ),
            (
                "right=\"1279\"",
                "right=\"-1\"",
                "fov_marker.right: \"-1\" is not a pixel index",
            ),
            ("bottom=\"1023\"", "bottom=\"10.5\"", "fov_marker.bottom"),
            (
                "<fov_marker left=\"0\"",
                "<fov_marker left=\"2000\"",
                "fov_marker: empty rectangle",
            ),
            (
                "active=\"1\"",
                "active=\"yes\"",
                "camera[0] (serial 10001): active: \"yes\" is not 0 or 1",
            ),
            ("y=\"-4000.000000\"", "y=\"1e999\"", "transform.y"),
        ];
        for (from, to, msg) in cases {
            let e = bad(&text.replacen(from, to, 1));
            assert!(e.starts_with("bad.qca:") && e.contains(msg), "{to}: {e}");
        }
        // An integral decimal pixel index is fine.
        assert!(parse(
            Path::new("ok.qca"),
            &text.replacen("right=\"1279\"", "right=\"1279.0\"", 1)
        )
        .is_ok());
    }

    #[test]
    fn a_file_without_usable_cameras_is_an_error() {
        let text = fixture_text().replace("active=\"1\"", "active=\"0\"");
        let e = bad(&text);
        assert!(e.contains("no active, calibrated camera"), "{e}");
        let e = bad("<?xml version=\"1.0\"?>\n<rig/>\n");
        assert!(e.starts_with("bad.qca:2: no <calibration> element"), "{e}");
    }

    #[test]
    fn a_calibration_nested_in_qtm_parameters_is_found() {
        let text = fixture_text();
        let body = &text[text.find("<calibration").unwrap()..];
        let nested = format!("<QTM_Parameters_Ver_1.25>\n<General/>\n{body}</QTM_Parameters_Ver_1.25>\n");
        let rig = parse(Path::new("params.xml"), &nested).unwrap();
        assert_eq!(rig, load(&fixture_path()).unwrap());
    }
}
