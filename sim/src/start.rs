//! How a sequence opens (`[motion] start`): the calibration poses real sessions begin with
//! (A-pose, T-pose, arms down, a relaxed stance with a lean) or none at all (mid-motion).
//!
//! A start is resolved once per sequence from its own seeded stream ([`salt::START`]), so the
//! choreography's own random choices are the same whichever start is chosen. The A-pose
//! is the subject's own ([`trellis_model::subject::A_POSE`]), exactly as before starts existed.
use crate::draw::{salt, stream};
use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};
use trellis_model::subject::A_POSE;
use trellis_model::Subject;

/// The kinds of start a scene can ask for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StartPose {
    /// The standard A-pose: arms 40° out, elbows slightly bent, feet slightly apart.
    #[default]
    APose,
    /// Arms straight out to the sides, horizontal.
    TPose,
    /// Arms hanging by the sides.
    ArmsDown,
    /// A relaxed stance: weight on one leg (the other knee bent, its hip dropped), arms
    /// loosely down, the trunk leaning (forward or back, and sideways) and the head following.
    Relaxed,
    /// No calibration pose: the first frame is in the middle of the motion.
    MidMotion,
    /// One of the five, drawn from the seed.
    Any,
}

impl StartPose {
    pub const CONCRETE: [StartPose; 5] = [
        StartPose::APose,
        StartPose::TPose,
        StartPose::ArmsDown,
        StartPose::Relaxed,
        StartPose::MidMotion,
    ];

    /// The name as written in a scene file.
    pub fn name(self) -> &'static str {
        match self {
            StartPose::APose => "a-pose",
            StartPose::TPose => "t-pose",
            StartPose::ArmsDown => "arms-down",
            StartPose::Relaxed => "relaxed",
            StartPose::MidMotion => "mid-motion",
            StartPose::Any => "any",
        }
    }
}

/// A resolved start: the kind (never `Any`) and, for a held pose, its joint angles.
#[derive(Clone, Debug, PartialEq)]
pub struct Start {
    pub kind: StartPose,
    /// Joint angles (degrees) by joint name; joints not listed are at zero. Empty for
    /// mid-motion. Joints the subject lacks are ignored.
    pub angles: Vec<(String, f64)>,
    /// Pelvis roll (degrees, positive raises the left hip).
    pub roll_deg: f64,
    /// Mid-motion, generated dance: seconds of dance skipped before the first frame (drawn
    /// here; the dance then moves it on to where the body is moving).
    pub skip: f64,
}

impl Start {
    /// The A-pose start (the default, and what a sequence opened with before starts existed).
    pub fn a_pose() -> Start {
        Start {
            kind: StartPose::APose,
            angles: A_POSE.iter().map(|(n, d)| (n.to_string(), *d)).collect(),
            roll_deg: 0.0,
            skip: 0.0,
        }
    }

    /// Resolves `kind` for the sequence of `seed`: draws the kind for `Any`, the relaxed
    /// stance's angles, the mid-motion skip (after a dance's `hold` seconds of A-pose).
    pub fn resolve(kind: StartPose, seed: u64, hold: f64, subject: &Subject) -> Start {
        let kind = match kind {
            StartPose::Any => {
                let mut r = stream(seed, salt::START, 0);
                StartPose::CONCRETE[r.gen_range(0..StartPose::CONCRETE.len())]
            }
            k => k,
        };
        let mut r = stream(seed, salt::START, 1);
        let still = |angles: &[(&str, f64)]| Start {
            kind,
            angles: angles.iter().map(|(n, d)| (n.to_string(), *d)).collect(),
            roll_deg: 0.0,
            skip: 0.0,
        };
        match kind {
            StartPose::APose | StartPose::Any => Start::a_pose(),
            StartPose::TPose => still(&[
                ("l_shoulder_abd", 90.0),
                ("r_shoulder_abd", 90.0),
                ("l_elbow", 3.0),
                ("r_elbow", 3.0),
                ("l_hip_abd", 4.0),
                ("r_hip_abd", 4.0),
            ]),
            StartPose::ArmsDown => still(&[
                ("l_shoulder_abd", 7.0),
                ("r_shoulder_abd", 7.0),
                ("l_elbow", 8.0),
                ("r_elbow", 8.0),
                ("l_hip_abd", 3.0),
                ("r_hip_abd", 3.0),
            ]),
            StartPose::Relaxed => relaxed(&mut r, subject),
            StartPose::MidMotion => Start {
                kind,
                angles: Vec::new(),
                roll_deg: 0.0,
                skip: hold.max(0.0) + r.gen_range(2.0..7.0),
            },
        }
    }

    /// The start pose as a qpos at (x, y) facing `heading` (the model's root height), hinges
    /// clamped into their limits.
    pub fn qpos(&self, subject: &Subject, x: f64, y: f64, heading: f64) -> Vec<f64> {
        let mut q = subject.zero_pose(x, y, 0.0);
        for (name, deg) in &self.angles {
            if let Some(j) = subject.joint(name) {
                q[j.qpos] = deg.to_radians();
            }
        }
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.roll_deg.to_radians());
        q[3..7].copy_from_slice(&[r.w, r.i, r.j, r.k]);
        subject.clamp_to_limits(&mut q);
        q
    }
}

/// The relaxed stance: weight on one leg, the free leg's hip and knee bent with a level sole,
/// its hip dropped until that foot just touches the floor; arms loosely down; a trunk lean.
fn relaxed<R: Rng>(r: &mut R, subject: &Subject) -> Start {
    let free_left = r.gen_bool(0.5);
    let (free, support) = if free_left { ("l", "r") } else { ("r", "l") };
    let hip_flex = r.gen_range(4.0..10.0);
    let knee = 2.0 * hip_flex + r.gen_range(0.0..6.0);
    let lean_fwd = r.gen_range(-4.0..8.0);
    let lean_side = r.gen_range(-6.0..6.0);
    let neck_y = -0.5 * lean_fwd + r.gen_range(-5.0..5.0);
    let neck_z = r.gen_range(-10.0..10.0);
    let mut angles: Vec<(String, f64)> = vec![
        ("abdomen_y".into(), lean_fwd),
        ("abdomen_x".into(), lean_side),
        ("neck_y".into(), neck_y),
        ("neck_x".into(), -0.5 * lean_side),
        ("neck_z".into(), neck_z),
    ];
    for side in ["l", "r"] {
        let (abd, flex, elbow) = (r.gen_range(8.0..14.0), r.gen_range(-5.0..10.0), r.gen_range(10.0..25.0));
        angles.push((joint(side, "shoulder_abd"), abd));
        angles.push((joint(side, "shoulder_flex"), flex));
        angles.push((joint(side, "elbow"), elbow));
    }
    let (free_abd, free_rot, support_abd) = (r.gen_range(2.0..6.0), r.gen_range(0.0..10.0), r.gen_range(2.0..5.0));
    angles.push((joint(free, "hip_abd"), free_abd));
    angles.push((joint(free, "hip_flex"), hip_flex));
    angles.push((joint(free, "hip_rot"), free_rot));
    angles.push((joint(free, "knee"), knee));
    // A level sole: the foot's pitch is −hip flexion + knee − ankle.
    angles.push((joint(free, "ankle"), knee - hip_flex));
    angles.push((joint(support, "hip_abd"), support_abd));
    let mut start = Start {
        kind: StartPose::Relaxed,
        angles,
        roll_deg: 0.0,
        skip: 0.0,
    };
    start.roll_deg = touching_roll(&start, subject, free_left);
    start
}

/// `l_hip_flex` from ("l", "hip_flex").
fn joint(side: &str, name: &str) -> String {
    format!("{side}_{name}")
}

/// The pelvis roll (degrees) that brings the free foot's lowest point 2 mm above the
/// supporting foot's (bisection; 0 if the model has no such feet).
fn touching_roll(start: &Start, subject: &Subject, free_left: bool) -> f64 {
    let body = |n: &str| subject.model.name_to_id(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, n);
    let (Some(lf), Some(rf)) = (body("l_foot"), body("r_foot")) else {
        return 0.0;
    };
    let (free, support) = if free_left { (lf, rf) } else { (rf, lf) };
    let mut data = subject.data();
    let mut gap = |roll: f64| {
        let s = Start {
            roll_deg: roll,
            ..start.clone()
        };
        subject.set_pose(&mut data, &s.qpos(subject, 0.0, 0.0, 0.0));
        let (mut zf, mut zs) = (f64::INFINITY, f64::INFINITY);
        for sh in subject.shapes(&data) {
            if sh.body == free {
                zf = zf.min(sh.lowest_z());
            } else if sh.body == support {
                zs = zs.min(sh.lowest_z());
            }
        }
        zf - zs - 0.002
    };
    // Dropping the free side (roll toward it) lowers the free foot.
    let sign = if free_left { -1.0 } else { 1.0 };
    let (mut lo, mut hi) = (0.0, 10.0);
    if gap(0.0) <= 0.0 {
        return 0.0;
    }
    if gap(sign * hi) > 0.0 {
        return sign * hi;
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if gap(sign * mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    sign * 0.5 * (lo + hi)
}
