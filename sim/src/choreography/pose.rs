//! The generator's pose vector ("channels"): every hinge of the humanoid by name, plus the
//! pelvis yaw (heading, unwrapped), pitch (forward lean) and roll. The root position is not
//! a channel: it follows from the feet (see `contact`).
use super::layers::LegGeometry;
use mujoco_rs::prelude::*;
use nalgebra::{UnitQuaternion, Vector3};
use trellis_model::subject::Data;
use trellis_model::Subject;

/// Hinge channels, in this order; the subject's qpos index is looked up by name.
pub(crate) const JOINT_NAMES: [&str; 24] = [
    "abdomen_x",
    "abdomen_y",
    "abdomen_z",
    "neck_x",
    "neck_y",
    "neck_z",
    "l_shoulder_abd",
    "l_shoulder_flex",
    "l_shoulder_rot",
    "l_elbow",
    "r_shoulder_abd",
    "r_shoulder_flex",
    "r_shoulder_rot",
    "r_elbow",
    "l_hip_abd",
    "l_hip_flex",
    "l_hip_rot",
    "l_knee",
    "l_ankle",
    "r_hip_abd",
    "r_hip_flex",
    "r_hip_rot",
    "r_knee",
    "r_ankle",
];
pub(crate) const N_JOINTS: usize = JOINT_NAMES.len();
/// Abdomen about x: positive tilts the chest toward the right (-y).
pub(crate) const ABD_X: usize = 0;
/// Abdomen about y: positive bends forward.
pub(crate) const ABD_Y: usize = 1;
/// Abdomen about z: positive twists the chest to the left.
pub(crate) const ABD_Z: usize = 2;
pub(crate) const NECK_X: usize = 3;
/// Positive nods forward.
pub(crate) const NECK_Y: usize = 4;
/// Positive looks left.
pub(crate) const NECK_Z: usize = 5;
/// Pelvis heading about world z (rad, unwrapped: spins accumulate).
pub(crate) const YAW: usize = 24;
/// Pelvis pitch: positive leans forward.
pub(crate) const PITCH: usize = 25;
/// Pelvis roll: positive raises the left hip.
pub(crate) const ROLL: usize = 26;
pub(crate) const NCH: usize = 27;

pub(crate) type Pose = [f64; NCH];

/// Offsets inside an arm block.
pub(crate) const SH_ABD: usize = 0;
pub(crate) const SH_FLEX: usize = 1;
pub(crate) const SH_ROT: usize = 2;
pub(crate) const ELBOW: usize = 3;
/// Offsets inside a leg block.
pub(crate) const HIP_ABD: usize = 0;
pub(crate) const HIP_FLEX: usize = 1;
pub(crate) const HIP_ROT: usize = 2;
pub(crate) const KNEE: usize = 3;
pub(crate) const ANKLE: usize = 4;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Side {
    L,
    R,
}

impl Side {
    /// +1 for left, -1 for right: the sign of "toward this side" for lateral channels.
    pub(crate) fn sign(self) -> f64 {
        match self {
            Side::L => 1.0,
            Side::R => -1.0,
        }
    }
    pub(crate) fn other(self) -> Side {
        match self {
            Side::L => Side::R,
            Side::R => Side::L,
        }
    }
    /// First channel of this side's arm block (abd, flex, rot, elbow).
    pub(crate) fn arm(self) -> usize {
        match self {
            Side::L => 6,
            Side::R => 10,
        }
    }
    /// First channel of this side's leg block (abd, flex, rot, knee, ankle).
    pub(crate) fn leg(self) -> usize {
        match self {
            Side::L => 14,
            Side::R => 19,
        }
    }
}

pub(crate) fn rad(deg: f64) -> f64 {
    deg.to_radians()
}

/// A pose under construction, in degrees for readability; `flat` legs get the ankle angle that
/// keeps the sole level (given pelvis pitch, hip flexion and knee) when the pose is finished.
#[derive(Clone, Copy, Debug)]
pub(crate) struct P {
    pub q: Pose,
    pub flat: [bool; 2],
}

fn side_index(s: Side) -> usize {
    match s {
        Side::L => 0,
        Side::R => 1,
    }
}

impl P {
    pub(crate) fn from_pose(q: Pose) -> P {
        P { q, flat: [false; 2] }
    }
    /// Arm angles (deg): abduction, flexion, external rotation, elbow flexion.
    pub(crate) fn arm(mut self, s: Side, abd: f64, flex: f64, rot: f64, elbow: f64) -> P {
        let a = s.arm();
        self.q[a + SH_ABD] = rad(abd);
        self.q[a + SH_FLEX] = rad(flex);
        self.q[a + SH_ROT] = rad(rot);
        self.q[a + ELBOW] = rad(elbow);
        self
    }
    pub(crate) fn arms(self, abd: f64, flex: f64, rot: f64, elbow: f64) -> P {
        self.arm(Side::L, abd, flex, rot, elbow)
            .arm(Side::R, abd, flex, rot, elbow)
    }
    /// Leg angles (deg) with the sole kept level.
    pub(crate) fn leg(mut self, s: Side, abd: f64, flex: f64, rot: f64, knee: f64) -> P {
        let l = s.leg();
        self.q[l + HIP_ABD] = rad(abd);
        self.q[l + HIP_FLEX] = rad(flex);
        self.q[l + HIP_ROT] = rad(rot);
        self.q[l + KNEE] = rad(knee);
        self.flat[side_index(s)] = true;
        self
    }
    /// Leg angles (deg) with an explicit ankle angle (positive: toes up).
    pub(crate) fn leg_ankle(mut self, s: Side, abd: f64, flex: f64, rot: f64, knee: f64, ankle: f64) -> P {
        self = self.leg(s, abd, flex, rot, knee);
        self.q[s.leg() + ANKLE] = rad(ankle);
        self.flat[side_index(s)] = false;
        self
    }
    /// Sets one channel (deg).
    pub(crate) fn set(mut self, ch: usize, deg: f64) -> P {
        self.q[ch] = rad(deg);
        self
    }
    /// Lateral channel toward side `s` (abdomen or neck tilt/twist, pelvis roll).
    pub(crate) fn toward(self, ch: usize, s: Side, deg: f64) -> P {
        // abdomen_x and neck_x tilt toward -y when positive; the rest are counter-clockwise.
        let sign = if ch == ABD_X || ch == NECK_X {
            -s.sign()
        } else {
            s.sign()
        };
        self.set(ch, sign * deg)
    }
    /// The finished pose: ankles of flat legs are solved.
    pub(crate) fn done(mut self) -> Pose {
        for s in [Side::L, Side::R] {
            if self.flat[side_index(s)] {
                let l = s.leg();
                self.q[l + ANKLE] = flat_ankle(self.q[PITCH], self.q[l + HIP_FLEX], self.q[l + KNEE]);
            }
        }
        self.q
    }
}

/// Ankle angle that keeps the sole level: the foot's pitch is pelvis pitch − hip flexion +
/// knee − ankle (all about the same lateral axis).
pub(crate) fn flat_ankle(pitch: f64, hip_flex: f64, knee: f64) -> f64 {
    pitch - hip_flex + knee
}

/// Per-channel bounds of designed poses: the joint limits shrunk by a margin (so the sway and
/// the gait layer stay inside), pelvis tilt within a plausible range, heading free.
#[derive(Clone, Debug)]
pub(crate) struct Limits {
    pub lo: Pose,
    pub hi: Pose,
    /// The subject's own limits (no margin), for the last-resort clamp.
    pub hard_lo: Pose,
    pub hard_hi: Pose,
    /// qpos index of each hinge channel, if the subject has that joint.
    pub qidx: [Option<usize>; N_JOINTS],
}

impl Limits {
    pub(crate) fn new(subject: &Subject, margin: f64) -> Limits {
        let mut lo = [f64::NEG_INFINITY; NCH];
        let mut hi = [f64::INFINITY; NCH];
        let mut qidx = [None; N_JOINTS];
        for (c, name) in JOINT_NAMES.iter().enumerate() {
            if let Some(j) = subject.joint(name) {
                qidx[c] = Some(j.qpos);
                lo[c] = j.range[0];
                hi[c] = j.range[1];
            }
        }
        let (hard_lo, hard_hi) = (lo, hi);
        for c in 0..N_JOINTS {
            if qidx[c].is_some() && hi[c] - lo[c] > 4.0 * margin {
                lo[c] += margin;
                hi[c] -= margin;
            }
        }
        lo[PITCH] = rad(-20.0);
        hi[PITCH] = rad(40.0);
        lo[ROLL] = rad(-20.0);
        hi[ROLL] = rad(20.0);
        Limits {
            lo,
            hi,
            hard_lo,
            hard_hi,
            qidx,
        }
    }

    pub(crate) fn clamp(&self, q: &mut Pose) {
        for ((v, lo), hi) in q.iter_mut().zip(&self.lo).zip(&self.hi) {
            *v = v.clamp(*lo, *hi);
        }
    }
}

/// Channel values of the subject's standard A-pose (heading set by the caller).
pub(crate) fn a_pose_channels(subject: &Subject, heading: f64) -> Pose {
    let mut q = [0.0; NCH];
    let a = subject.a_pose(0.0, 0.0, 0.0);
    for (c, name) in JOINT_NAMES.iter().enumerate() {
        if let Some(j) = subject.joint(name) {
            q[c] = a[j.qpos];
        }
    }
    q[YAW] = heading;
    q
}

/// Thigh and shin lengths of the subject's left leg (from its body offsets), or the
/// humanoid's defaults if the model has no such bodies.
pub(crate) fn leg_geometry(subject: &Subject) -> LegGeometry {
    let length = |body: &str, default: f64| {
        subject
            .model
            .name_to_id(MjtObjBase::mjOBJ_BODY, body)
            .map(|id| {
                let p = subject.model.body_pos()[id];
                (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
            })
            .filter(|l| *l > 0.05)
            .unwrap_or(default)
    };
    LegGeometry {
        thigh: length("l_shin", 0.42),
        shin: length("l_foot", 0.41),
    }
}

/// Writes the channels into a qpos with the root at the origin, clamping hinges to the
/// subject's limits as a last resort; returns whether any clamp was needed.
pub(crate) fn write_qpos(q: &Pose, lim: &Limits, qpos: &mut [f64]) -> bool {
    let mut clamped = false;
    for (c, idx) in lim.qidx.iter().enumerate() {
        if let Some(i) = *idx {
            let (lo, hi) = (lim.hard_lo[c], lim.hard_hi[c]);
            let v = q[c];
            if v < lo - 1e-12 || v > hi + 1e-12 {
                clamped = true;
            }
            qpos[i] = v.clamp(lo, hi);
        }
    }
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[YAW])
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), q[PITCH])
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), q[ROLL]);
    qpos[..3].fill(0.0);
    qpos[3] = r.w;
    qpos[4] = r.i;
    qpos[5] = r.j;
    qpos[6] = r.k;
    clamped
}

/// Measures key poses while they are designed: how far one foot is above the other.
pub(crate) struct FootProbe<'a> {
    subject: &'a Subject,
    data: Data,
    qpos: Vec<f64>,
    feet: [Option<usize>; 2],
}

impl<'a> FootProbe<'a> {
    pub(crate) fn new(subject: &'a Subject) -> FootProbe<'a> {
        let body = |n: &str| subject.model.name_to_id(MjtObjBase::mjOBJ_BODY, n);
        FootProbe {
            subject,
            data: subject.data(),
            qpos: subject.model.qpos0().to_vec(),
            feet: [body("l_foot"), body("r_foot")],
        }
    }

    /// Lowest point of the `free` foot minus that of the other foot (m); None if the model
    /// has no such feet.
    pub(crate) fn gap(&mut self, q: &Pose, lim: &Limits, free: Side) -> Option<f64> {
        let (f, s) = match free {
            Side::L => (self.feet[0]?, self.feet[1]?),
            Side::R => (self.feet[1]?, self.feet[0]?),
        };
        write_qpos(q, lim, &mut self.qpos);
        self.subject.set_pose(&mut self.data, &self.qpos);
        let (mut zf, mut zs) = (f64::INFINITY, f64::INFINITY);
        for sh in self.subject.shapes(&self.data) {
            if sh.body == f {
                zf = zf.min(sh.lowest_z());
            } else if sh.body == s {
                zs = zs.min(sh.lowest_z());
            }
        }
        (zf.is_finite() && zs.is_finite()).then_some(zf - zs)
    }

    /// Root height that puts the lowest point of the body on the floor.
    pub(crate) fn stand_height(&mut self, q: &Pose, lim: &Limits) -> f64 {
        write_qpos(q, lim, &mut self.qpos);
        self.subject.set_pose(&mut self.data, &self.qpos);
        -self
            .subject
            .shapes(&self.data)
            .iter()
            .map(|s| s.lowest_z())
            .fold(f64::INFINITY, f64::min)
    }

    /// How far (m) the centre of mass is ahead of the point the body stands on (the soft
    /// lowest contact points, as the contact model weighs them), along the heading.
    pub(crate) fn balance(&mut self, q: &Pose, lim: &Limits) -> f64 {
        write_qpos(q, lim, &mut self.qpos);
        self.subject.set_pose(&mut self.data, &self.qpos);
        let mass = self.subject.model.body_mass();
        let total: f64 = mass.iter().sum();
        let mut com = [0.0; 2];
        for (m, p) in mass.iter().zip(self.data.xipos()) {
            com[0] += m * p[0] / total;
            com[1] += m * p[1] / total;
        }
        let shapes = self.subject.shapes(&self.data);
        let low: Vec<(f64, f64, f64)> = shapes
            .iter()
            .flat_map(|sh| {
                let (a, b) = sh.axis();
                let r = sh.lowest_z() - a.z.min(b.z);
                [(a.x, a.y, a.z + r), (b.x, b.y, b.z + r)]
            })
            .collect();
        let zmin = low.iter().map(|c| c.2).fold(f64::INFINITY, f64::min);
        let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
        for &(x, y, z) in &low {
            let w = (-(z - zmin) / 0.008).exp();
            sx += w * x;
            sy += w * y;
            sw += w;
        }
        let (fx, fy) = (q[YAW].cos(), q[YAW].sin());
        (com[0] - sx / sw) * fx + (com[1] - sy / sw) * fy
    }
}
