//! Scene files: what to simulate (subject, motion, rig, sensor, frame rate, duration, seed),
//! as TOML with every field checked, and the command-line overrides applied on top.
use crate::bvh::BvhConfig;
use crate::choreography::DanceConfig;
use nalgebra::Point3;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use trellis_model::error::{parse_toml, read_to_string, Error, Result};
use trellis_model::{Rig, Subject};

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Seed of every random choice (motion, detections, noise, false alarms).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Camera frame rate (Hz).
    pub fps: f64,
    /// Length of the sequence (s).
    pub duration: f64,
    pub subject: SubjectSpec,
    pub motion: MotionSpec,
    pub rig: RigSpec,
    #[serde(default)]
    pub sensor: SensorSpec,
    /// Folder of the scene file, for relative paths inside it.
    #[serde(skip)]
    pub dir: PathBuf,
    /// The scene file itself, for error messages.
    #[serde(skip)]
    pub path: PathBuf,
}

fn default_seed() -> u64 {
    1
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubjectSpec {
    /// MJCF file, relative to the scene; the built-in humanoid when absent.
    #[serde(default)]
    pub model: Option<PathBuf>,
    /// A built-in marker set name (`paper15`, `fullbody`) or a list of site names.
    pub markers: MarkerSpec,
    /// How the simulated subject differs from the model written to `observations/` (a real
    /// subject never matches the tracker's model exactly): every length scaled by `scale`…
    #[serde(default = "one")]
    pub scale: f64,
    /// …each body segment lengthened by its own N(0, (pct/100)²) factor…
    #[serde(default)]
    pub limb_length_pct: f64,
    /// …and each marker moved by N(0, mm²) per axis. All default to an exact match.
    #[serde(default)]
    pub marker_offset_mm: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
pub enum MarkerSpec {
    Set(String),
    Sites(Vec<String>),
}

#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum MotionSpec {
    /// The seeded choreography generator.
    Dance(DanceConfig),
    /// A BVH file retargeted onto the subject ([`crate::bvh`]).
    Bvh(BvhConfig),
}

fn default_image() -> [u32; 2] {
    [640, 480]
}
fn default_hfov() -> f64 {
    60.0
}

#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum RigSpec {
    /// `count` cameras evenly around a circle of `radius` at `height`, aimed at `target`.
    Ring {
        count: usize,
        radius: f64,
        height: f64,
        #[serde(default = "default_target")]
        target: [f64; 3],
        #[serde(default = "default_image")]
        image: [u32; 2],
        #[serde(default = "default_hfov")]
        hfov_deg: f64,
    },
    /// The paper's two cameras, 90° apart. With `--cameras N`: one camera for N = 1, a ring of
    /// N with the same radius, height and lens for N ≥ 3.
    Pair {
        /// 2, or 1 for only the first camera of the pair.
        #[serde(default = "default_pair_count")]
        count: usize,
        radius: f64,
        height: f64,
        #[serde(default = "default_target")]
        target: [f64; 3],
        #[serde(default = "default_image")]
        image: [u32; 2],
        #[serde(default = "default_hfov")]
        hfov_deg: f64,
    },
    /// A calibrated rig from a file (`rig.toml` format), relative to the scene.
    File { path: PathBuf },
}

fn default_pair_count() -> usize {
    2
}

fn default_target() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSpec {
    /// Standard deviation of centroid noise (px; analytic detector).
    pub noise_px: f64,
    /// Probability that a visible marker is detected.
    pub detect_prob: f64,
    /// Expected false alarms per camera-frame (Poisson, uniform over the image).
    pub false_alarms: f64,
    /// Projections closer than this merge into one detection (px; analytic detector).
    pub merge_radius_px: f64,
    /// Which detector makes the detections.
    pub detector: Detector,
    /// Radius of the rendered marker spheres (m; images and the image detector).
    pub marker_radius: f64,
    /// Pixels brighter than this gray level (0–255) make blobs (image detector).
    pub threshold: u8,
    /// Standard deviation of the Gaussian noise on every pixel (gray levels; image detector).
    pub pixel_noise: f64,
    /// Blobs with fewer pixels are dropped (image detector).
    pub min_blob_area: usize,
    /// Sub-samples per pixel side where markers are rendered (1 to 16).
    pub supersample: u32,
}

/// How detections are made from a camera-frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Detector {
    /// Projection of each visible marker plus Gaussian noise, merging within a radius
    /// ([`crate::detect`]).
    #[default]
    Analytic,
    /// Render the camera, threshold, connected components, weighted centroids
    /// ([`crate::image_detect`]).
    Image,
}

impl Default for SensorSpec {
    fn default() -> Self {
        SensorSpec {
            noise_px: 1.0,
            detect_prob: 0.95,
            false_alarms: 1.0,
            merge_radius_px: 2.0,
            detector: Detector::Analytic,
            marker_radius: 0.007,
            threshold: 90,
            pixel_noise: 2.0,
            min_blob_area: 1,
            supersample: 4,
        }
    }
}

impl SensorSpec {
    /// The renderer's options for this sensor.
    pub fn render_options(&self) -> crate::render::RenderOptions {
        crate::render::RenderOptions {
            marker_radius: self.marker_radius,
            supersample: self.supersample,
            ..Default::default()
        }
    }
}

/// Command-line overrides of a scene (`trellis simulate --seed … --cameras …`).
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    pub seed: Option<u64>,
    pub cameras: Option<usize>,
    pub fps: Option<f64>,
    pub duration: Option<f64>,
    pub false_alarms: Option<f64>,
    pub noise_px: Option<f64>,
    pub detect_prob: Option<f64>,
    pub rig: Option<PathBuf>,
    /// Play this BVH file (default settings) instead of the scene's motion.
    pub motion: Option<PathBuf>,
}

impl Scene {
    pub fn load(path: &Path) -> Result<Scene> {
        let text = read_to_string(path)?;
        Scene::from_toml(path, &text)
    }

    /// Parses a scene; `path` names it in errors and anchors its relative paths.
    pub fn from_toml(path: &Path, text: &str) -> Result<Scene> {
        let mut scene: Scene = parse_toml(path, text)?;
        scene.path = path.to_path_buf();
        scene.dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        scene.validate()?;
        Ok(scene)
    }

    /// Applies command-line overrides and validates the result.
    pub fn apply(&mut self, o: &Overrides) -> Result<()> {
        if let Some(v) = o.seed {
            self.seed = v;
        }
        if let Some(v) = o.fps {
            self.fps = v;
        }
        if let Some(v) = o.duration {
            self.duration = v;
        }
        if let Some(v) = o.false_alarms {
            self.sensor.false_alarms = v;
        }
        if let Some(v) = o.noise_px {
            self.sensor.noise_px = v;
        }
        if let Some(v) = o.detect_prob {
            self.sensor.detect_prob = v;
        }
        if let Some(p) = &o.rig {
            // A path on the command line is relative to the working directory.
            let p = std::path::absolute(p).unwrap_or_else(|_| p.clone());
            self.rig = RigSpec::File { path: p };
        }
        if let Some(p) = &o.motion {
            let p = std::path::absolute(p).unwrap_or_else(|_| p.clone());
            self.motion = MotionSpec::Bvh(BvhConfig::new(p));
        }
        if let Some(n) = o.cameras {
            self.set_camera_count(n)?;
        }
        self.validate()
    }

    fn set_camera_count(&mut self, n: usize) -> Result<()> {
        match &mut self.rig {
            RigSpec::Ring { count, .. } => *count = n,
            RigSpec::Pair {
                radius,
                height,
                target,
                image,
                hfov_deg,
                ..
            } if n >= 3 => {
                self.rig = RigSpec::Ring {
                    count: n,
                    radius: *radius,
                    height: *height,
                    target: *target,
                    image: *image,
                    hfov_deg: *hfov_deg,
                };
            }
            RigSpec::Pair { count, .. } => *count = n,
            RigSpec::File { .. } => {
                return Err(self.invalid(
                    "rig",
                    "--cameras sets the count of a generated rig (ring or pair), not of a rig file",
                ))
            }
        }
        Ok(())
    }

    fn invalid(&self, field: &str, msg: &str) -> Error {
        Error::invalid(&self.path, field, msg)
    }

    fn validate(&self) -> Result<()> {
        match &self.motion {
            MotionSpec::Dance(d) => d.check().map_err(|m| self.invalid("motion", &m))?,
            MotionSpec::Bvh(b) => b.check().map_err(|m| self.invalid("motion", &m))?,
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let sub = &self.subject;
        if !(sub.scale.is_finite() && (0.5..=2.0).contains(&sub.scale)) {
            return Err(self.invalid("subject.scale", "must be between 0.5 and 2"));
        }
        if !(sub.limb_length_pct.is_finite() && (0.0..=30.0).contains(&sub.limb_length_pct)) {
            return Err(self.invalid("subject.limb_length_pct", "must be between 0 and 30 (percent)"));
        }
        if !(sub.marker_offset_mm.is_finite() && (0.0..=50.0).contains(&sub.marker_offset_mm)) {
            return Err(self.invalid("subject.marker_offset_mm", "must be between 0 and 50 (mm)"));
        }
        if !positive(self.fps) {
            return Err(self.invalid("fps", "must be a positive number of frames per second"));
        }
        if !positive(self.duration) {
            return Err(self.invalid("duration", "must be a positive number of seconds"));
        }
        if (self.duration * self.fps).round() < 1.0 {
            return Err(self.invalid("duration", "is shorter than one frame"));
        }
        let s = &self.sensor;
        if !(s.noise_px.is_finite() && s.noise_px >= 0.0) {
            return Err(self.invalid("sensor.noise_px", "must be a number ≥ 0"));
        }
        if !(0.0..=1.0).contains(&s.detect_prob) {
            return Err(self.invalid("sensor.detect_prob", "must be a probability in [0, 1]"));
        }
        if !(s.false_alarms.is_finite() && s.false_alarms >= 0.0) {
            return Err(self.invalid("sensor.false_alarms", "must be a number ≥ 0"));
        }
        if !(s.merge_radius_px.is_finite() && s.merge_radius_px >= 0.0) {
            return Err(self.invalid("sensor.merge_radius_px", "must be a number ≥ 0"));
        }
        if !(s.marker_radius.is_finite() && s.marker_radius > 0.0) {
            return Err(self.invalid("sensor.marker_radius", "must be a positive radius (m)"));
        }
        if s.threshold == 0 || s.threshold == 255 {
            return Err(self.invalid("sensor.threshold", "must be a gray level from 1 to 254"));
        }
        if !(s.pixel_noise.is_finite() && s.pixel_noise >= 0.0) {
            return Err(self.invalid("sensor.pixel_noise", "must be a number ≥ 0 (gray levels)"));
        }
        if s.min_blob_area == 0 {
            return Err(self.invalid("sensor.min_blob_area", "must be at least 1 pixel"));
        }
        if !(1..=16).contains(&s.supersample) {
            return Err(self.invalid("sensor.supersample", "must be from 1 to 16 sub-samples per pixel side"));
        }
        match &self.rig {
            RigSpec::Ring {
                count,
                radius,
                height,
                target,
                image,
                hfov_deg,
            } => {
                if *count == 0 {
                    return Err(self.invalid("rig.count", "must be at least 1 camera"));
                }
                self.check_generated(*radius, *height, target, image, *hfov_deg)?;
            }
            RigSpec::Pair {
                count,
                radius,
                height,
                target,
                image,
                hfov_deg,
            } => {
                if !(1..=2).contains(count) {
                    return Err(self.invalid("rig.count", "a pair has 1 or 2 cameras (use a ring for more)"));
                }
                self.check_generated(*radius, *height, target, image, *hfov_deg)?
            }
            RigSpec::File { .. } => {}
        }
        Ok(())
    }

    fn check_generated(&self, radius: f64, height: f64, target: &[f64; 3], image: &[u32; 2], hfov: f64) -> Result<()> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(self.invalid("rig.radius", "must be a positive distance (m)"));
        }
        if !height.is_finite() || target.iter().any(|v| !v.is_finite()) {
            return Err(self.invalid("rig.height/target", "must be finite numbers"));
        }
        if image[0] == 0 || image[1] == 0 {
            return Err(self.invalid("rig.image", "must be a positive width and height"));
        }
        if !(hfov.is_finite() && hfov > 1.0 && hfov < 179.0) {
            return Err(self.invalid("rig.hfov_deg", "must be between 1 and 179 degrees"));
        }
        Ok(())
    }

    /// Number of frames: `round(duration × fps)`.
    pub fn frames(&self) -> usize {
        (self.duration * self.fps).round() as usize
    }

    /// Builds the rig the scene describes.
    pub fn build_rig(&self) -> Result<Rig> {
        match &self.rig {
            RigSpec::Ring {
                count,
                radius,
                height,
                target,
                image,
                hfov_deg,
            } => Ok(Rig::ring(
                *count,
                *radius,
                *height,
                Point3::from(*target),
                image[0],
                image[1],
                hfov_deg.to_radians(),
            )),
            RigSpec::Pair {
                count,
                radius,
                height,
                target,
                image,
                hfov_deg,
            } => {
                let mut rig = Rig::pair(
                    *radius,
                    *height,
                    Point3::from(*target),
                    image[0],
                    image[1],
                    hfov_deg.to_radians(),
                );
                rig.cameras.truncate(*count);
                Ok(rig)
            }
            RigSpec::File { path } => Rig::load(&self.dir.join(path)),
        }
    }

    /// The marker names the scene asks for.
    pub fn marker_names(&self) -> Result<Vec<String>> {
        match &self.subject.markers {
            MarkerSpec::Set(name) => trellis_model::subject::marker_set(name).ok_or_else(|| {
                let known = trellis_model::subject::marker_set_names().join(", ");
                self.invalid(
                    "subject.markers",
                    &format!("unknown marker set `{name}` (known: {known})"),
                )
            }),
            MarkerSpec::Sites(v) if v.is_empty() => Err(self.invalid("subject.markers", "the marker list is empty")),
            MarkerSpec::Sites(v) => Ok(v.clone()),
        }
    }

    /// Loads the subject (the built-in humanoid unless the scene names a model).
    pub fn build_subject(&self) -> Result<Subject> {
        let markers = self.marker_names()?;
        let subject = match &self.subject.model {
            Some(p) => Subject::load(&self.dir.join(p), &markers),
            None => Subject::from_xml(trellis_model::subject::HUMANOID_XML, &markers),
        };
        subject.map_err(|e| match e {
            Error::Model(m) => self.invalid("subject", &m),
            other => other,
        })
    }
}
