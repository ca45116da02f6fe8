//! BVH playback: real motion capture (e.g. the CMU dances as BVH) retargeted onto the
//! humanoid, as a scene's `[motion] kind = "bvh"` or `trellis simulate --motion FILE.bvh`.
//!
//! - [`parse`]: the file format (any Euler order, position channels, LF or CRLF), with
//!   `file:line` errors.
//! - [`fk`]: forward kinematics of the file's own skeleton, converted from BVH's Y-up world
//!   to Trellis's Z-up one, `(x, y, z) → (x, −z, y)`; sampling the motion at any time
//!   (translations linearly, rotations by slerp).
//! - [`retarget`]: the humanoid copies the file's limb directions and its pelvis, chest and
//!   head orientations (a damped Gauss–Newton fit per frame, within the joint limits), stands
//!   on the floor as the file's feet do.
//!
//! A sequence opens like a generated dance: the standard A-pose (or the scene's start pose,
//! [`crate::start`]) at the place and heading of the motion's first frame, blended over
//! `blend` seconds into the motion; a mid-motion start has no blend at all. During the blend
//! the motion's clock eases in (it runs at speed t/blend, so it has played blend/2 seconds
//! when the blend ends) so neither the pose nor its velocity jumps.
//!
//! Scale: the file's lengths are in its own units (the CMU conversion's are not metres);
//! by default the file's skeleton is scaled so that its standing height (ankle to the top of
//! the head, in the standing reference) matches the subject's. `scale = "legs"` matches
//! hip-to-ankle lengths instead, or `scale = 0.056` gives metres per file unit.
pub mod fk;
pub mod parse;
pub mod retarget;

pub use fk::{Clip, SkeletonPose, World};
pub use parse::{Bvh, Channel, Joint};
pub use retarget::{JointMap, Role};

use crate::start::{Start, StartPose};
use nalgebra::{UnitQuaternion, Vector3};
use retarget::{facing, placed, FootLevel, Humanoid, Target};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use trellis_model::error::{Error, Result};
use trellis_model::Subject;

/// How the file's lengths become metres.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
#[serde(try_from = "ScaleSpec")]
pub enum Scale {
    /// The file's standing height (ankle to the top of the head) matches the subject's.
    #[default]
    Height,
    /// The file's mean hip-to-ankle leg length matches the subject's.
    Legs,
    /// Metres per file unit.
    Factor(f64),
}

#[derive(Deserialize)]
#[serde(untagged)]
enum ScaleSpec {
    Name(String),
    Factor(f64),
}

impl TryFrom<ScaleSpec> for Scale {
    type Error = String;
    fn try_from(s: ScaleSpec) -> std::result::Result<Scale, String> {
        match s {
            ScaleSpec::Name(n) if n == "height" => Ok(Scale::Height),
            ScaleSpec::Name(n) if n == "legs" => Ok(Scale::Legs),
            ScaleSpec::Name(n) => Err(format!(
                "scale must be \"height\", \"legs\" or metres per file unit, not \"{n}\""
            )),
            ScaleSpec::Factor(f) => Ok(Scale::Factor(f)),
        }
    }
}

/// Settings of BVH playback (a scene file's `[motion]` table with `kind = "bvh"`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(try_from = "BvhFile")]
pub struct BvhConfig {
    /// The BVH file, relative to the scene.
    pub file: PathBuf,
    /// How the file's lengths become metres (default: match the subject's standing height).
    pub scale: Scale,
    /// Seconds of blend from the A-pose into the motion (1.0).
    pub blend: f64,
    /// Seconds into the motion (after any skipped frames) where playback starts (0).
    pub from: f64,
    /// Where (x, y, m) the motion's first frame puts the pelvis; by default the motion's
    /// path is centred on the origin.
    pub start: Option<[f64; 2]>,
    /// Heading (degrees about z, 0 faces +x) of the first frame; by default the file's own.
    pub heading_deg: Option<f64>,
    /// Frames at the start of the file that are not motion; by default 1 if the first row is
    /// written with bare integers (the CMU converter's T-pose), else 0.
    pub skip_frames: Option<usize>,
    /// The pose the sequence opens in and blends from (a scene's `start = "t-pose"`, or
    /// `start_pose` beside a `start = [x, y]` place): as a dance's [`crate::choreography::DanceConfig::start`];
    /// `"mid-motion"` plays the motion from its first frame with no blend.
    pub start_pose: StartPose,
}

/// `[motion]` of a BVH scene as written: `start` is a place `[x, y]` or a start pose's name.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BvhFile {
    file: PathBuf,
    #[serde(default)]
    scale: Scale,
    #[serde(default = "default_blend")]
    blend: f64,
    #[serde(default)]
    from: f64,
    #[serde(default)]
    start: Option<PlaceOrPose>,
    #[serde(default)]
    start_pose: Option<StartPose>,
    #[serde(default)]
    heading_deg: Option<f64>,
    #[serde(default)]
    skip_frames: Option<usize>,
}

enum PlaceOrPose {
    Place([f64; 2]),
    Pose(StartPose),
}

impl<'de> Deserialize<'de> for PlaceOrPose {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<PlaceOrPose, D::Error> {
        use serde::de::{self, IntoDeserializer, SeqAccess, Visitor};
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = PlaceOrPose;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a place [x, y] (m) or a start pose (\"a-pose\", \"t-pose\", \"arms-down\", \"relaxed\", \"mid-motion\", \"any\")")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> std::result::Result<PlaceOrPose, E> {
                StartPose::deserialize(v.into_deserializer()).map(PlaceOrPose::Pose)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<PlaceOrPose, A::Error> {
                let x = seq.next_element()?.ok_or_else(|| de::Error::invalid_length(0, &self))?;
                let y = seq.next_element()?.ok_or_else(|| de::Error::invalid_length(1, &self))?;
                if seq.next_element::<f64>()?.is_some() {
                    return Err(de::Error::invalid_length(3, &self));
                }
                Ok(PlaceOrPose::Place([x, y]))
            }
        }
        d.deserialize_any(V)
    }
}

impl TryFrom<BvhFile> for BvhConfig {
    type Error = String;
    fn try_from(f: BvhFile) -> std::result::Result<BvhConfig, String> {
        let (start, pose) = match f.start {
            Some(PlaceOrPose::Place(p)) => (Some(p), None),
            Some(PlaceOrPose::Pose(p)) => (None, Some(p)),
            None => (None, None),
        };
        if pose.is_some() && f.start_pose.is_some() {
            return Err("give the start pose once: `start = \"…\"` or `start_pose = \"…\"`".into());
        }
        Ok(BvhConfig {
            file: f.file,
            scale: f.scale,
            blend: f.blend,
            from: f.from,
            start,
            heading_deg: f.heading_deg,
            skip_frames: f.skip_frames,
            start_pose: pose.or(f.start_pose).unwrap_or_default(),
        })
    }
}

/// How far (m) from the origin a joint may be.
const MAX_REACH: f64 = 1e5;

fn default_blend() -> f64 {
    1.0
}

impl BvhConfig {
    /// Playback of `file` with every other setting at its default.
    pub fn new(file: impl Into<PathBuf>) -> BvhConfig {
        BvhConfig {
            file: file.into(),
            scale: Scale::Height,
            blend: default_blend(),
            from: 0.0,
            start: None,
            heading_deg: None,
            skip_frames: None,
            start_pose: StartPose::APose,
        }
    }

    /// Checks the ranges; the message names the field.
    pub fn check(&self) -> std::result::Result<(), String> {
        if let Scale::Factor(f) = self.scale {
            if !(f.is_finite() && f > 0.0) {
                return Err(format!(
                    "scale must be a positive number of metres per file unit (got {f})"
                ));
            }
        }
        if !(self.blend.is_finite() && (0.0..=60.0).contains(&self.blend)) {
            return Err(format!("blend must be in [0, 60] s (got {})", self.blend));
        }
        if !(self.from.is_finite() && self.from >= 0.0) {
            return Err(format!("from must be ≥ 0 s (got {})", self.from));
        }
        if self.start.is_some_and(|s| s.iter().any(|v| !v.is_finite())) {
            return Err("start must be two finite numbers (m)".into());
        }
        if self.heading_deg.is_some_and(|h| !h.is_finite()) {
            return Err("heading_deg must be a finite number of degrees".into());
        }
        if self.file.as_os_str().is_empty() {
            return Err("file must name a BVH file".into());
        }
        Ok(())
    }
}

/// A retargeted motion, one qpos per output frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Playback {
    /// One qpos per frame; frame k at time k / fps.
    pub frames: Vec<Vec<f64>>,
    /// Per frame, the motion's clock (s from the clip's first frame, `from` included).
    pub times: Vec<f64>,
    /// Per frame, the weight of the motion against the A-pose (0 at the start, 1 after the blend).
    pub weights: Vec<f64>,
    /// Metres per file unit.
    pub scale: f64,
    /// The placement of the file's (Z-up, scaled) world in the scene: a turn about z, then a shift.
    pub yaw: f64,
    pub shift: Vector3<f64>,
    /// The opening pose (the A-pose unless the start says otherwise; empty for mid-motion).
    pub a_pose: Vec<f64>,
    /// Per frame, the root-mean-square error (m) of the humanoid's limb segments against its
    /// own lengths along the file's directions (0 where the joints can follow exactly).
    pub fit_rms: Vec<f64>,
}

/// Reads the scene's BVH file and retargets it: `round(duration × fps)` qpos vectors, opening
/// as `cfg.start_pose` resolves for `seed`; also returns the resolved start.
pub fn play(
    subject: &Subject,
    cfg: &BvhConfig,
    scene_dir: &Path,
    fps: f64,
    duration: f64,
    seed: u64,
) -> Result<(Vec<Vec<f64>>, Start)> {
    let bvh = Bvh::load(&scene_dir.join(&cfg.file))?;
    let mut start = Start::resolve(cfg.start_pose, seed, 0.0, subject);
    // Mid-motion plays the file from `from` without a blend; nothing is skipped.
    start.skip = 0.0;
    let frames = Retargeter::new(subject, &bvh, cfg)?
        .with_start(start.clone())
        .play(fps, duration)?
        .frames;
    Ok((frames, start))
}

/// The file, its skeleton's mapping onto the humanoid, and the scale.
pub struct Retargeter<'a> {
    pub bvh: &'a Bvh,
    pub cfg: BvhConfig,
    pub map: JointMap,
    /// The file's motion frames (after the skipped ones).
    pub clip: Clip,
    /// Frames of the file skipped before the motion.
    pub skip: usize,
    /// Metres per file unit.
    pub scale: f64,
    /// Heading of the file's rest pose (Z-up world).
    rest_heading: f64,
    feet: FootLevel,
    humanoid: Humanoid<'a>,
    /// The opening pose (the A-pose by default).
    start: Start,
}

impl<'a> Retargeter<'a> {
    pub fn new(subject: &'a Subject, bvh: &'a Bvh, cfg: &BvhConfig) -> Result<Retargeter<'a>> {
        cfg.check()
            .map_err(|m| Error::Model(format!("{}: {m}", bvh.path.display())))?;
        let map = JointMap::new(bvh)?;
        let auto_skip = usize::from(bvh.integer_first_row && bvh.frames() > 1);
        let skip = cfg.skip_frames.unwrap_or(auto_skip);
        if skip >= bvh.frames() {
            return Err(Error::Model(format!(
                "{}: skip_frames = {skip} leaves no motion (the file has {} frames)",
                bvh.path.display(),
                bvh.frames()
            )));
        }
        // The standing reference: the skipped first frame (a T-pose), else the rest pose.
        let reference = if skip > 0 {
            SkeletonPose::of_frame(bvh, 0)
        } else {
            SkeletonPose::rest(bvh)
        };
        let ref_world = fk::forward(bvh, &reference, 1.0);
        let rest_heading = facing(&map, &fk::forward(bvh, &SkeletonPose::rest(bvh), 1.0));
        let p = |r: Role| ref_world.position[map.get(r)];
        let mut pitch = 0.0;
        for (ankle, ball) in [(Role::LAnkle, Role::LBall), (Role::RAnkle, Role::RBall)] {
            let d = p(ball) - p(ankle);
            pitch += 0.5 * (-d.z).atan2(d.xy().norm());
        }
        let pitch = pitch.clamp(-45f64.to_radians(), 45f64.to_radians());
        let mut humanoid = Humanoid::new(subject, pitch)?;
        let bad = |what: &str| {
            Error::Model(format!(
                "{}: {what}: cannot scale the skeleton to the subject",
                bvh.path.display()
            ))
        };
        let scale = match cfg.scale {
            Scale::Factor(f) => f,
            Scale::Height => {
                let head = map.get(Role::Head);
                let top = ref_world.end_site[head].unwrap_or(ref_world.position[head]).z;
                let ankle = (p(Role::LAnkle).z + p(Role::RAnkle).z) / 2.0;
                let (h_top, h_ankle) = humanoid.standing_extent();
                let (h, b) = (h_top - h_ankle, top - ankle);
                if !b.is_finite() || b <= 0.0 {
                    return Err(bad("the head is not above the ankles in the standing reference"));
                }
                h / b
            }
            Scale::Legs => {
                let leg = |h: Role, k: Role, a: Role| (p(k) - p(h)).norm() + (p(a) - p(k)).norm();
                let b = (leg(Role::LHip, Role::LKnee, Role::LAnkle) + leg(Role::RHip, Role::RKnee, Role::RAnkle)) / 2.0;
                if !b.is_finite() || b <= 0.0 {
                    return Err(bad("the legs have no length"));
                }
                humanoid.leg_length() / b
            }
        };
        // Every frame must keep the skeleton within reach (a value like 1e300 parses).
        for f in 0..bvh.frames() {
            let w = fk::forward(bvh, &SkeletonPose::of_frame(bvh, f), scale);
            let far = |p: &nalgebra::Point3<f64>| !p.coords.iter().all(|v| v.abs() <= MAX_REACH);
            if w.position.iter().chain(w.end_site.iter().flatten()).any(far) {
                return Err(Error::parse(
                    &bvh.path,
                    bvh.frame_lines[f],
                    format!(
                        "frame {}: the values put the skeleton more than {MAX_REACH} m from the origin",
                        f + 1
                    ),
                ));
            }
        }
        let feet = FootLevel::new(bvh, &map, &ref_world, scale);
        Ok(Retargeter {
            bvh,
            cfg: cfg.clone(),
            map,
            clip: Clip::from_bvh(bvh, skip),
            skip,
            scale,
            rest_heading,
            feet,
            humanoid,
            start: Start::a_pose(),
        })
    }

    /// Opens the playback with `start` instead of the A-pose; mid-motion drops the blend.
    pub fn with_start(mut self, start: Start) -> Self {
        if start.kind == StartPose::MidMotion {
            self.cfg.blend = 0.0;
        }
        self.start = start;
        self
    }

    /// The motion clock of output frame k at `fps` (s from the clip's first frame) and the
    /// weight of the motion against the A-pose.
    pub fn clock(&self, k: usize, fps: f64) -> (f64, f64) {
        let t = k as f64 / fps;
        let b = self.cfg.blend;
        if b > 0.0 && t < b {
            let u = t / b;
            (self.cfg.from + t * t / (2.0 * b), u * u * (3.0 - 2.0 * u))
        } else {
            (self.cfg.from + t - b / 2.0, 1.0)
        }
    }

    /// The file's skeleton at clip time `t`, scaled and placed like `play`'s.
    pub fn world_at(&self, play: &Playback, t: f64) -> World {
        placed(self.bvh, &self.clip.sample(t), self.scale, play.yaw, play.shift)
    }

    /// Retargets `round(duration × fps)` frames at `fps`.
    pub fn play(&mut self, fps: f64, duration: f64) -> Result<Playback> {
        let path = self.bvh.path.display().to_string();
        if !(fps.is_finite() && fps > 0.0 && duration.is_finite() && duration >= 0.0) {
            return Err(Error::Model(format!(
                "{path}: playback needs a positive frame rate and duration"
            )));
        }
        let n = (duration * fps).round() as usize;
        let clocks: Vec<(f64, f64)> = (0..n).map(|k| self.clock(k, fps)).collect();
        let available = self.clip.duration();
        if let Some(&(last, _)) = clocks.last() {
            if last > available + 1e-9 {
                let mut max = n;
                while max > 0 && self.clock(max - 1, fps).0 > available + 1e-9 {
                    max -= 1;
                }
                return Err(Error::Model(format!(
                    "{path}: the motion lasts {available:.2} s (after {} skipped frame(s)); {duration} s at {fps} Hz with a {} s blend from {} s needs {:.2} s: use a duration of at most {:.2} s",
                    self.skip,
                    self.cfg.blend,
                    self.cfg.from,
                    last,
                    max as f64 / fps
                )));
            }
        }
        let mut play = Playback {
            frames: Vec::with_capacity(n),
            times: clocks.iter().map(|c| c.0).collect(),
            weights: clocks.iter().map(|c| c.1).collect(),
            scale: self.scale,
            yaw: 0.0,
            shift: Vector3::zeros(),
            a_pose: Vec::new(),
            fit_rms: Vec::with_capacity(n),
        };
        if n == 0 {
            return Ok(play);
        }
        // Placement: heading of the first frame, then the path's centre or the start point,
        // and the file's floor at z = 0.
        let poses: Vec<SkeletonPose> = play.times.iter().map(|&t| self.clip.sample(t)).collect();
        let raw: Vec<World> = poses.iter().map(|p| fk::forward(self.bvh, p, self.scale)).collect();
        play.yaw = match self.cfg.heading_deg {
            Some(h) => h.to_radians() - facing(&self.map, &raw[0]),
            None => 0.0,
        };
        let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), play.yaw);
        let mid = |w: &World| {
            let (l, r) = (
                w.position[self.map.get(Role::LHip)],
                w.position[self.map.get(Role::RHip)],
            );
            rz * Vector3::from((l.coords + r.coords) / 2.0)
        };
        let xy = match self.cfg.start {
            Some(s) => {
                let m = mid(&raw[0]);
                [s[0] - m.x, s[1] - m.y]
            }
            None => {
                let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
                for w in &raw {
                    let m = mid(w);
                    for a in 0..2 {
                        lo[a] = lo[a].min(m[a]);
                        hi[a] = hi[a].max(m[a]);
                    }
                }
                [-(lo[0] + hi[0]) / 2.0, -(lo[1] + hi[1]) / 2.0]
            }
        };
        let levels: Vec<f64> = raw.iter().map(|w| self.feet.level(w)).collect();
        let floor = percentile(&mut levels.clone(), 0.05);
        play.shift = Vector3::new(xy[0], xy[1], -floor);
        // The fit, frame after frame from the previous solution.
        let mut q: Vec<f64> = Vec::new();
        let mut motion: Vec<Vec<f64>> = Vec::with_capacity(n);
        let mut lifts = Vec::with_capacity(n);
        for (k, pose) in poses.iter().enumerate() {
            let w = placed(self.bvh, pose, self.scale, play.yaw, play.shift);
            let lift = FootLevel::lift(levels[k] - floor);
            let target: Target = self.humanoid.target(&self.map, &w, self.rest_heading, lift);
            if k == 0 {
                q = self.humanoid.initial(&target);
                self.humanoid.fit(&mut q, &target, None, 60);
            } else {
                let prev = q.clone();
                self.humanoid.fit(&mut q, &target, Some(&prev), 12);
            }
            play.fit_rms.push(self.humanoid.segment_rms(&q, &target));
            let mut grounded = q.clone();
            self.humanoid.ground(&mut grounded, lift);
            motion.push(grounded);
            lifts.push(lift);
        }
        // The opening pose where the motion starts, blended into it.
        let heading = self.humanoid.heading(&motion[0]);
        let subject = self.humanoid.subject;
        play.a_pose = match self.start.kind {
            StartPose::APose | StartPose::Any => subject.a_pose(motion[0][0], motion[0][1], heading),
            StartPose::MidMotion => Vec::new(),
            _ => self.start.qpos(subject, motion[0][0], motion[0][1], heading),
        };
        for (k, m) in motion.into_iter().enumerate() {
            let w = play.weights[k];
            if w >= 1.0 {
                play.frames.push(m);
                continue;
            }
            let mut b = self.blend(&play.a_pose, &m, w);
            self.humanoid.ground(&mut b, w * lifts[k]);
            play.frames.push(b);
        }
        Ok(play)
    }

    /// `a` → `b` by weight `w`: hinges and root position linearly, root rotation by slerp.
    fn blend(&self, a: &[f64], b: &[f64], w: f64) -> Vec<f64> {
        let mut q: Vec<f64> = a.iter().zip(b).map(|(x, y)| x + w * (y - x)).collect();
        let quat = |v: &[f64]| UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[3], v[4], v[5], v[6]));
        let r = fk::slerp(&quat(a), &quat(b), w);
        q[3..7].copy_from_slice(&[r.w, r.i, r.j, r.k]);
        q
    }

    /// The humanoid side (for its joint positions in tests).
    pub fn humanoid(&mut self) -> &mut Humanoid<'a> {
        &mut self.humanoid
    }
}

/// The `p`-quantile of `v` (sorted in place; `v` not empty).
fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * p).round() as usize;
    v[i]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_accepts_names_and_numbers_only() {
        #[derive(Deserialize)]
        struct T {
            scale: Scale,
        }
        let s = |t: &str| toml::from_str::<T>(t).map(|t| t.scale).map_err(|e| e.to_string());
        assert_eq!(s("scale = \"legs\"").unwrap(), Scale::Legs);
        assert_eq!(s("scale = 0.05").unwrap(), Scale::Factor(0.05));
        assert_eq!(s("scale = 1").unwrap(), Scale::Factor(1.0));
        assert!(s("scale = \"feet\"").unwrap_err().contains("\"height\", \"legs\""));
        let mut c = BvhConfig::new("a.bvh");
        assert!(c.check().is_ok());
        c.scale = Scale::Factor(-1.0);
        assert!(c.check().unwrap_err().contains("scale"));
        c.scale = Scale::Height;
        c.blend = f64::NAN;
        assert!(c.check().unwrap_err().contains("blend"));
    }
}
