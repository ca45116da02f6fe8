//! Scene files: what to simulate (subject, motion, rig, sensor, events, frame rate, duration,
//! seed), as TOML with every field checked, and the command-line overrides applied on top.
//!
//! With none of the variation keys set (population subjects, start poses, sensor ranges,
//! events, random rigs) a scene simulates exactly as it did before they existed. An error in
//! a field set in the file names the file, its line and the field.
use crate::bvh::BvhConfig;
use crate::c3d_motion::C3dConfig;
use crate::choreography::DanceConfig;
use crate::draw::{salt, stream, Draw};
use crate::events::EventsSpec;
use crate::random_rig::RandomRigSpec;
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
    /// Camera dropouts, exits and total occlusions (all off by default).
    #[serde(default)]
    pub events: EventsSpec,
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
    /// A subject from a population ([`crate::population`]): the standing height (m, a number
    /// or `[min, max]`, e.g. `[1.50, 1.95]`); every length is scaled so the body, segment
    /// factors included, is that tall. Conflicts with `scale` ≠ 1.
    #[serde(default)]
    pub stature_m: Option<Draw>,
    /// Each segment lengthened by a factor uniform in 1 ± pct/100, shared by a left and a right
    /// segment (0 = none; ≤ 15). Conflicts with `limb_length_pct` (its N(0, pct²) factors).
    #[serde(default)]
    pub segment_pct: f64,
    /// Each marker slides along the skin (keeping its distance from the body's surface) by a
    /// distance uniform over a disc of this radius (mm; 0 = none; ≤ 50).
    #[serde(default)]
    pub skin_offset_mm: f64,
    /// Share of markers (each independently, 0–1) placed `misplaced_mm` off along the skin.
    #[serde(default)]
    pub misplaced_share: f64,
    /// How far a misplaced marker is off (mm; a number or `[min, max]`; default [20, 30]).
    #[serde(default = "default_misplaced")]
    pub misplaced_mm: Draw,
}

fn one() -> f64 {
    1.0
}

fn default_misplaced() -> Draw {
    Draw::Uniform(20.0, 30.0)
}

impl SubjectSpec {
    /// True when a population key is set (then [`crate::population`] draws the subject).
    pub fn population(&self) -> bool {
        self.stature_m.is_some() || self.segment_pct > 0.0 || self.skin_offset_mm > 0.0 || self.misplaced_share > 0.0
    }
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
    /// A C3D file's markers, the humanoid fitted to them ([`crate::c3d_motion`]).
    C3d(C3dConfig),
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
    /// A random studio rig drawn from the seed ([`crate::random_rig`]).
    Random(RandomRigSpec),
}

fn default_pair_count() -> usize {
    2
}

fn default_target() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

/// The sensor. In a scene file `noise_px`, `detect_prob`, `false_alarms` and `merge_radius_px`
/// are each a number or a range `[min, max]`, drawn uniformly per sequence (see
/// [`SensorSpec::drawn`]); a range is kept in [`SensorSpec::ranges`] and the field holds its
/// middle until it is drawn.
#[derive(Clone, Debug, Deserialize)]
#[serde(from = "SensorFile")]
pub struct SensorSpec {
    /// Standard deviation of centroid noise (px; analytic detector).
    pub noise_px: f64,
    /// Probability that a visible marker is detected.
    pub detect_prob: f64,
    /// Expected false alarms per camera-frame (Poisson, uniform over the image).
    pub false_alarms: f64,
    /// Projections closer than this merge into one detection (px; analytic detector).
    pub merge_radius_px: f64,
    /// Ranges the four values above are drawn from, per sequence.
    pub ranges: SensorRanges,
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

/// `[min, max]` of each sensor value given as a range; `None` = the value is fixed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorRanges {
    pub noise_px: Option<[f64; 2]>,
    pub detect_prob: Option<[f64; 2]>,
    pub false_alarms: Option<[f64; 2]>,
    pub merge_radius_px: Option<[f64; 2]>,
}

impl SensorRanges {
    pub fn any(&self) -> bool {
        *self != SensorRanges::default()
    }
}

/// `[sensor]` as written.
#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct SensorFile {
    noise_px: Draw,
    detect_prob: Draw,
    false_alarms: Draw,
    merge_radius_px: Draw,
    detector: Detector,
    marker_radius: f64,
    threshold: u8,
    pixel_noise: f64,
    min_blob_area: usize,
    supersample: u32,
}

impl Default for SensorFile {
    fn default() -> Self {
        let s = SensorSpec::default();
        SensorFile {
            noise_px: s.noise_px.into(),
            detect_prob: s.detect_prob.into(),
            false_alarms: s.false_alarms.into(),
            merge_radius_px: s.merge_radius_px.into(),
            detector: s.detector,
            marker_radius: s.marker_radius,
            threshold: s.threshold,
            pixel_noise: s.pixel_noise,
            min_blob_area: s.min_blob_area,
            supersample: s.supersample,
        }
    }
}

impl From<SensorFile> for SensorSpec {
    fn from(f: SensorFile) -> SensorSpec {
        let range = |d: Draw| match d {
            Draw::Uniform(a, b) => Some([a, b]),
            Draw::Fixed(_) => None,
        };
        SensorSpec {
            noise_px: f.noise_px.mid(),
            detect_prob: f.detect_prob.mid(),
            false_alarms: f.false_alarms.mid(),
            merge_radius_px: f.merge_radius_px.mid(),
            ranges: SensorRanges {
                noise_px: range(f.noise_px),
                detect_prob: range(f.detect_prob),
                false_alarms: range(f.false_alarms),
                merge_radius_px: range(f.merge_radius_px),
            },
            detector: f.detector,
            marker_radius: f.marker_radius,
            threshold: f.threshold,
            pixel_noise: f.pixel_noise,
            min_blob_area: f.min_blob_area,
            supersample: f.supersample,
        }
    }
}

impl Default for SensorSpec {
    fn default() -> Self {
        SensorSpec {
            noise_px: 1.0,
            detect_prob: 0.95,
            false_alarms: 1.0,
            merge_radius_px: 2.0,
            ranges: SensorRanges::default(),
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
    /// The sensor of the sequence of `seed`: each value given as a range drawn uniformly from
    /// it (each from its own stream), the others as they are; no ranges left.
    pub fn drawn(&self, seed: u64) -> SensorSpec {
        let r = &self.ranges;
        let pick = |range: Option<[f64; 2]>, value: f64, k: u64| match range {
            Some([a, b]) => Draw::Uniform(a, b).sample(&mut stream(seed, salt::SENSOR, k)),
            None => value,
        };
        SensorSpec {
            noise_px: pick(r.noise_px, self.noise_px, 0),
            detect_prob: pick(r.detect_prob, self.detect_prob, 1),
            false_alarms: pick(r.false_alarms, self.false_alarms, 2),
            merge_radius_px: pick(r.merge_radius_px, self.merge_radius_px, 3),
            ranges: SensorRanges::default(),
            ..self.clone()
        }
    }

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
    /// Play this BVH or (by its `.c3d` extension) C3D file, default settings, instead of the
    /// scene's motion.
    pub motion: Option<PathBuf>,
}

impl Scene {
    pub fn load(path: &Path) -> Result<Scene> {
        let text = read_to_string(path)?;
        Scene::from_toml(path, &text)
    }

    /// Parses a scene; `path` names it in errors and anchors its relative paths. A bad value
    /// set in the file is reported as `file:line: field: message`.
    pub fn from_toml(path: &Path, text: &str) -> Result<Scene> {
        let mut scene: Scene = parse_toml(path, text)?;
        scene.path = path.to_path_buf();
        scene.dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        scene.validate().map_err(|e| match e {
            Error::Invalid { path, field, msg } => match field_line(text, &field) {
                Some(line) => Error::parse(&path, line, format!("{field}: {msg}")),
                None => Error::Invalid { path, field, msg },
            },
            other => other,
        })?;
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
            self.sensor.ranges.false_alarms = None;
        }
        if let Some(v) = o.noise_px {
            self.sensor.noise_px = v;
            self.sensor.ranges.noise_px = None;
        }
        if let Some(v) = o.detect_prob {
            self.sensor.detect_prob = v;
            self.sensor.ranges.detect_prob = None;
        }
        if let Some(p) = &o.rig {
            // A path on the command line is relative to the working directory.
            let p = std::path::absolute(p).unwrap_or_else(|_| p.clone());
            self.rig = RigSpec::File { path: p };
        }
        if let Some(p) = &o.motion {
            let p = std::path::absolute(p).unwrap_or_else(|_| p.clone());
            let c3d = p.extension().is_some_and(|e| e.eq_ignore_ascii_case("c3d"));
            self.motion = if c3d {
                MotionSpec::C3d(C3dConfig::new(p))
            } else {
                MotionSpec::Bvh(BvhConfig::new(p))
            };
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
            RigSpec::Random(r) => r.count = n,
            RigSpec::File { .. } => {
                return Err(self.invalid(
                    "rig",
                    "--cameras sets the count of a generated rig (ring, pair or random), not of a rig file",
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
            MotionSpec::C3d(c) => {
                c.check().map_err(|m| self.invalid("motion", &m))?;
                // The file's markers are the subject: nothing else may move them or reshape
                // the body (its scale is fitted to them unless `scale` is given).
                let s = &self.subject;
                for (field, set) in [
                    ("subject.limb_length_pct", s.limb_length_pct != 0.0),
                    ("subject.marker_offset_mm", s.marker_offset_mm != 0.0),
                    ("subject.stature_m", s.stature_m.is_some()),
                    ("subject.segment_pct", s.segment_pct != 0.0),
                    ("subject.skin_offset_mm", s.skin_offset_mm != 0.0),
                    ("subject.misplaced_share", s.misplaced_share != 0.0),
                ] {
                    if set {
                        return Err(self.invalid(
                            field,
                            "has no effect with C3D playback: the file's markers are the subject (leave it out)",
                        ));
                    }
                }
                if self.sensor.detector == Detector::Image {
                    return Err(self.invalid(
                        "sensor.detector",
                        "the image detector would render a C3D gap's marker at its fitted place; use \"analytic\" with C3D playback",
                    ));
                }
            }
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
        if let Some(d) = &sub.stature_m {
            d.check(1.0, 2.5, " m")
                .map_err(|m| self.invalid("subject.stature_m", &m))?;
            if sub.scale != 1.0 {
                return Err(self.invalid(
                    "subject.stature_m",
                    &format!(
                        "conflicts with scale = {}: the stature sets the scale; give one of them",
                        sub.scale
                    ),
                ));
            }
        }
        if !(sub.segment_pct.is_finite() && (0.0..=15.0).contains(&sub.segment_pct)) {
            return Err(self.invalid("subject.segment_pct", "must be between 0 and 15 (percent)"));
        }
        if sub.segment_pct > 0.0 && sub.limb_length_pct > 0.0 {
            return Err(self.invalid(
                "subject.segment_pct",
                "conflicts with limb_length_pct: both vary the segments; give one of them",
            ));
        }
        if !(sub.skin_offset_mm.is_finite() && (0.0..=50.0).contains(&sub.skin_offset_mm)) {
            return Err(self.invalid("subject.skin_offset_mm", "must be between 0 and 50 (mm)"));
        }
        if !(sub.misplaced_share.is_finite() && (0.0..=1.0).contains(&sub.misplaced_share)) {
            return Err(self.invalid("subject.misplaced_share", "must be a share between 0 and 1"));
        }
        sub.misplaced_mm
            .check(0.0, 100.0, " mm")
            .map_err(|m| self.invalid("subject.misplaced_mm", &m))?;
        for (name, spec) in [
            ("dropouts", &self.events.dropouts),
            ("exits", &self.events.exits),
            ("occlusions", &self.events.occlusions),
        ] {
            if let Some(e) = spec {
                e.check()
                    .map_err(|(f, m)| self.invalid(&format!("events.{name}.{f}"), &m))?;
            }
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
        let ranged = [
            ("sensor.noise_px", s.ranges.noise_px, 1e6, "px"),
            ("sensor.detect_prob", s.ranges.detect_prob, 1.0, ""),
            ("sensor.false_alarms", s.ranges.false_alarms, 1e6, " per camera-frame"),
            ("sensor.merge_radius_px", s.ranges.merge_radius_px, 1e6, " px"),
        ];
        for (field, range, hi, unit) in ranged {
            if let Some([a, b]) = range {
                Draw::Uniform(a, b)
                    .check(0.0, hi, unit)
                    .map_err(|m| self.invalid(field, &m))?;
            }
        }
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
            RigSpec::Random(r) => r.check().map_err(|(f, m)| self.invalid(&format!("rig.{f}"), &m))?,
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
        self.build_rig_drawn().map(|(rig, _)| rig)
    }

    /// [`Scene::build_rig`], with what a random rig drew.
    pub fn build_rig_drawn(&self) -> Result<(Rig, Option<trellis_model::truth::RigVariation>)> {
        if let RigSpec::Random(r) = &self.rig {
            let (rig, record) = r.build(self.seed);
            return Ok((rig, Some(record)));
        }
        let rig = match &self.rig {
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
            RigSpec::Random(_) => unreachable!("drawn above"),
        }?;
        Ok((rig, None))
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

/// The line (1-based) of `text` where the dotted `field` (`sensor.noise_px`,
/// `events.dropouts.seconds`) — or, failing that, the deepest table or key on its path — is
/// written; `None` when nothing of it is in the file.
pub fn field_line(text: &str, field: &str) -> Option<usize> {
    let parts: Vec<&str> = field.split('.').collect();
    let clean = |k: &str| k.trim().trim_matches('"').trim_matches('\'').to_string();
    let matched = |path: &[String]| path.len() <= parts.len() && path.iter().zip(&parts).all(|(a, b)| a == b);
    let mut table: Vec<String> = Vec::new();
    let mut best: Option<(usize, usize)> = None;
    let mut consider = |path: &[String], line: usize| {
        if matched(path) && best.is_none_or(|(depth, _)| path.len() > depth) {
            best = Some((path.len(), line));
        }
    };
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.starts_with('[') {
            let inner = line.trim_start_matches('[');
            let inner = inner.split(']').next().unwrap_or("");
            table = inner.split('.').map(clean).collect();
            consider(&table, i + 1);
        } else if let Some((key, _)) = line.split_once('=') {
            if key.trim_start().starts_with('#') {
                continue;
            }
            let mut path = table.clone();
            path.extend(key.split('.').map(clean));
            consider(&path, i + 1);
        }
    }
    best.filter(|&(depth, _)| depth > 0).map(|(_, line)| line)
}
