//! Retargeting a BVH skeleton's motion onto the humanoid.
//!
//! The two skeletons differ in proportions (the CMU conversion's trunk is short: its thorax
//! has no length) and in joint structure (ball joints there, chains of hinges with limits
//! here), so the humanoid copies the *directions* of the file's limbs and the *orientations*
//! of its pelvis, chest and head, with its own segment lengths; only the mid-hip point copies
//! the file's (scaled) position. Per frame a damped Gauss–Newton fit over the humanoid's
//! tangent space (root 6, hinges 24) minimises
//!
//! - the mid-hip position error (the root's translation),
//! - for each limb segment (thigh, shin, foot to the ball, upper arm, forearm to the wrist)
//!   `w · ((b − a) − L·d)`, the humanoid's segment vector against its own length `L` along the
//!   file's unit direction `d`,
//! - the orientation errors of pelvis, torso and head against the file's `Hips`, `Spine1` and
//!   `Head` (the file's rest pose, all channels zero, is taken as upright, facing the way
//!   its hips' right-to-left line turned a quarter turn points, as the humanoid's zero pose),
//! - a weak pull of every hinge toward zero and toward the previous frame, which settles the
//!   twists no point shows (an arm held straight does not say how it is rotated),
//!
//! with every hinge clamped into its limits after each step and the previous frame's solution
//! as the start. The fit is exact to the file's directions where the humanoid's joints allow,
//! so the remaining joint-position differences are the proportions'.
//!
//! Feet and floor: the file's floor is its feet's usual lowest level; each frame the humanoid
//! is moved vertically so that the soft-lowest point of its body (as in the choreography)
//! sits as far above the floor as the file's feet do (0 when standing, the flight height in a
//! jump). The floor is the 5th percentile over the played frames of the feet's lowest point,
//! each foot point (ankle, ball, toe tip) counted from its own height in the standing
//! reference; the humanoid leaves the floor once the file's feet are 2 cm above it.
use super::fk::{forward, SkeletonPose, World};
use super::parse::Bvh;
use mujoco_rs::prelude::*;
use nalgebra::{DMatrix, DVector, Matrix3, Point3, UnitQuaternion, Vector3};
use trellis_model::error::{Error, Result};
use trellis_model::subject::Data;
use trellis_model::Subject;

/// Roles of the file's joints, and the names they go by (CMU's first).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Hips,
    Chest,
    Head,
    LHip,
    LKnee,
    LAnkle,
    LBall,
    RHip,
    RKnee,
    RAnkle,
    RBall,
    LShoulder,
    LElbow,
    LWrist,
    RShoulder,
    RElbow,
    RWrist,
}

impl Role {
    pub const ALL: [Role; 17] = [
        Role::Hips,
        Role::Chest,
        Role::Head,
        Role::LHip,
        Role::LKnee,
        Role::LAnkle,
        Role::LBall,
        Role::RHip,
        Role::RKnee,
        Role::RAnkle,
        Role::RBall,
        Role::LShoulder,
        Role::LElbow,
        Role::LWrist,
        Role::RShoulder,
        Role::RElbow,
        Role::RWrist,
    ];

    /// Joint names that fill the role, in order of preference: the CMU skeleton's first
    /// (`LeftArm` is the shoulder joint there; `LeftShoulder` is the clavicle).
    pub fn names(self) -> &'static [&'static str] {
        match self {
            Role::Hips => &["Hips", "hip", "Pelvis", "pelvis", "Root"],
            Role::Chest => &["Spine1", "Chest", "chest", "Spine2", "Spine"],
            Role::Head => &["Head", "head"],
            Role::LHip => &["LeftUpLeg", "LeftHip", "lThigh", "LThigh"],
            Role::LKnee => &["LeftLeg", "LeftKnee", "lShin", "LShin"],
            Role::LAnkle => &["LeftFoot", "LeftAnkle", "lFoot", "LFoot"],
            Role::LBall => &["LeftToeBase", "LeftToe", "LeftToes"],
            Role::RHip => &["RightUpLeg", "RightHip", "rThigh", "RThigh"],
            Role::RKnee => &["RightLeg", "RightKnee", "rShin", "RShin"],
            Role::RAnkle => &["RightFoot", "RightAnkle", "rFoot", "RFoot"],
            Role::RBall => &["RightToeBase", "RightToe", "RightToes"],
            Role::LShoulder => &["LeftArm", "LeftUpArm", "LeftUpperArm", "lShldr"],
            Role::LElbow => &["LeftForeArm", "LeftElbow", "LeftLowerArm", "lForeArm"],
            Role::LWrist => &["LeftHand", "LeftWrist", "lHand"],
            Role::RShoulder => &["RightArm", "RightUpArm", "RightUpperArm", "rShldr"],
            Role::RElbow => &["RightForeArm", "RightElbow", "RightLowerArm", "rForeArm"],
            Role::RWrist => &["RightHand", "RightWrist", "rHand"],
        }
    }
}

/// The file's joint for every role.
#[derive(Clone, Debug)]
pub struct JointMap {
    joints: [usize; Role::ALL.len()],
}

impl JointMap {
    /// Finds every role's joint; the error names the file and the missing joint.
    pub fn new(bvh: &Bvh) -> Result<JointMap> {
        let mut joints = [0; Role::ALL.len()];
        for (k, role) in Role::ALL.iter().enumerate() {
            let names = role.names();
            joints[k] =
                names.iter().find_map(|n| bvh.joint(n)).ok_or_else(|| {
                    Error::Model(format!(
                    "{}: the skeleton has no joint `{}` (nor {}); BVH playback expects the CMU skeleton's joint names",
                    bvh.path.display(),
                    names[0],
                    names[1..].iter().map(|n| format!("`{n}`")).collect::<Vec<_>>().join(", ")
                ))
                })?;
        }
        Ok(JointMap { joints })
    }

    pub fn get(&self, role: Role) -> usize {
        self.joints[role as usize]
    }
}

/// A point fixed on a body of the humanoid.
#[derive(Clone, Copy, Debug)]
struct BodyPoint {
    body: usize,
    local: Vector3<f64>,
}

impl BodyPoint {
    fn world(&self, data: &Data) -> Point3<f64> {
        let r = Matrix3::from_row_slice(&data.xmat()[self.body]);
        Point3::from(Vector3::from(data.xpos()[self.body]) + r * self.local)
    }
}

/// A limb segment: humanoid points `a → b` follow the file's joints `from → to`.
#[derive(Clone, Copy, Debug)]
struct Segment {
    a: BodyPoint,
    b: BodyPoint,
    from: Role,
    to: Role,
    length: f64,
    weight: f64,
}

/// What one frame of the file asks of the humanoid (scene frame, metres).
#[derive(Clone, Debug)]
pub struct Target {
    pub mid_hip: Point3<f64>,
    /// Unit direction of every segment.
    dirs: Vec<Vector3<f64>>,
    /// Orientations of pelvis, torso and head.
    rot: [UnitQuaternion<f64>; 3],
    /// How far the file's feet are above its floor (m, ≥ 0).
    pub lift: f64,
}

/// Residual weights: metres per metre for points, metres per radian for orientations.
const W_SEGMENT: f64 = 1.0;
/// The foot weighs less: the humanoid's foot has one hinge (no inversion, no tibial twist),
/// so a file's toe-out or rolled foot cannot be copied without turning the whole leg.
const W_FOOT: f64 = 0.5;
const W_ROT: [f64; 3] = [0.3, 0.3, 0.1];
const W_PRIOR: f64 = 0.01;
const W_SMOOTH: f64 = 0.03;
/// Scale (m) of the soft minimum over body heights (the choreography's).
const SOFT: f64 = 0.008;
/// The file's feet must rise this much (m) above their floor level before the humanoid
/// leaves the floor: foot roll and noise move the lowest joint by about a centimetre.
const LIFT_DEADBAND: f64 = 0.02;

/// The humanoid side: bodies, segments, and a MuJoCo data block for the fit.
pub struct Humanoid<'a> {
    pub subject: &'a Subject,
    data: Data,
    pelvis: usize,
    bodies: [usize; 3],
    hips: [BodyPoint; 2],
    segments: Vec<Segment>,
}

fn body(subject: &Subject, name: &str) -> Result<usize> {
    subject
        .model
        .name_to_id(MjtObjBase::mjOBJ_BODY, name)
        .ok_or_else(|| Error::Model(format!("BVH playback: the subject has no body `{name}`")))
}

fn site(subject: &Subject, name: &str) -> Result<(usize, Vector3<f64>)> {
    let id = subject
        .model
        .name_to_id(MjtObjBase::mjOBJ_SITE, name)
        .ok_or_else(|| Error::Model(format!("BVH playback: the subject has no site `{name}`")))?;
    Ok((
        subject.model.site_bodyid()[id] as usize,
        Vector3::from(subject.model.site_pos()[id]),
    ))
}

impl<'a> Humanoid<'a> {
    /// `ball_pitch`: how far (rad) the file's ankle-to-ball direction points below the
    /// horizontal when standing; the humanoid's ball point is placed to match.
    pub fn new(subject: &'a Subject, ball_pitch: f64) -> Result<Humanoid<'a>> {
        let b = |n: &str| body(subject, n);
        let origin = |body: usize| BodyPoint {
            body,
            local: Vector3::zeros(),
        };
        let mut segments = Vec::new();
        let mut hips = [origin(0); 2];
        for (k, side) in ["l", "r"].into_iter().enumerate() {
            let (thigh, shin, foot) = (
                b(&format!("{side}_thigh"))?,
                b(&format!("{side}_shin"))?,
                b(&format!("{side}_foot"))?,
            );
            let (upper, fore) = (b(&format!("{side}_upper_arm"))?, b(&format!("{side}_forearm"))?);
            hips[k] = origin(thigh);
            let up = side.to_uppercase();
            // Ball of the foot: as far forward as the toe marker, as far down as the file says.
            let (toe_body, toe) = site(subject, &format!("{up}TOE"))?;
            let reach = if toe_body == foot { toe.x.abs().max(0.05) } else { 0.12 };
            let ball = BodyPoint {
                body: foot,
                local: Vector3::new(reach * ball_pitch.cos(), 0.0, -reach * ball_pitch.sin()),
            };
            // Wrist: between the two wrist markers.
            let (wa_body, wa) = site(subject, &format!("{up}WRA"))?;
            let (wb_body, wb) = site(subject, &format!("{up}WRB"))?;
            if wa_body != fore || wb_body != fore {
                return Err(Error::Model(format!(
                    "BVH playback: the wrist sites must be on `{side}_forearm`"
                )));
            }
            let wrist = BodyPoint {
                body: fore,
                local: (wa + wb) / 2.0,
            };
            let (hip, knee, ankle, shoulder, elbow, wrist_role, ball_role) = if k == 0 {
                (
                    Role::LHip,
                    Role::LKnee,
                    Role::LAnkle,
                    Role::LShoulder,
                    Role::LElbow,
                    Role::LWrist,
                    Role::LBall,
                )
            } else {
                (
                    Role::RHip,
                    Role::RKnee,
                    Role::RAnkle,
                    Role::RShoulder,
                    Role::RElbow,
                    Role::RWrist,
                    Role::RBall,
                )
            };
            for (a, bp, from, to, weight) in [
                (origin(thigh), origin(shin), hip, knee, W_SEGMENT),
                (origin(shin), origin(foot), knee, ankle, W_SEGMENT),
                (origin(foot), ball, ankle, ball_role, W_FOOT),
                (origin(upper), origin(fore), shoulder, elbow, W_SEGMENT),
                (origin(fore), wrist, elbow, wrist_role, W_SEGMENT),
            ] {
                segments.push(Segment {
                    a,
                    b: bp,
                    from,
                    to,
                    length: 0.0,
                    weight,
                });
            }
        }
        let mut h = Humanoid {
            subject,
            data: subject.data(),
            pelvis: b("pelvis")?,
            bodies: [b("pelvis")?, b("torso")?, b("head")?],
            hips,
            segments,
        };
        // Segment lengths from the zero pose (the segments span one hinge at most, so their
        // lengths never change).
        let q0 = subject.zero_pose(0.0, 0.0, 0.0);
        subject.set_pose(&mut h.data, &q0);
        for s in &mut h.segments {
            s.length = (s.b.world(&h.data) - s.a.world(&h.data)).norm();
        }
        Ok(h)
    }

    /// Runs MuJoCo's kinematics for `q`.
    pub fn set(&mut self, q: &[f64]) {
        self.subject.set_pose(&mut self.data, q);
    }

    pub fn data(&self) -> &Data {
        &self.data
    }

    fn mid_hip(&self) -> Point3<f64> {
        Point3::from((self.hips[0].world(&self.data).coords + self.hips[1].world(&self.data).coords) / 2.0)
    }

    /// World position of a humanoid joint centre standing for `role` (after [`Self::set`]).
    pub fn joint_position(&self, role: Role) -> Option<Point3<f64>> {
        let seg = |to: Role| self.segments.iter().find(|s| s.to == to).map(|s| s.b.world(&self.data));
        let seg_from = |from: Role| {
            self.segments
                .iter()
                .find(|s| s.from == from)
                .map(|s| s.a.world(&self.data))
        };
        match role {
            Role::Hips => Some(self.mid_hip()),
            Role::Chest | Role::Head => None,
            r => seg(r).or_else(|| seg_from(r)),
        }
    }

    /// Soft-lowest height of the body (after [`Self::set`]).
    fn soft_lowest(&self) -> f64 {
        let lows: Vec<f64> = self.subject.shapes(&self.data).iter().map(|s| s.lowest_z()).collect();
        let zmin = lows.iter().copied().fold(f64::INFINITY, f64::min);
        let sum: f64 = lows.iter().map(|z| (-(z - zmin) / SOFT).exp()).sum();
        zmin - SOFT * sum.ln()
    }

    /// Moves `q` vertically so that the body's soft-lowest point is `lift` above the floor
    /// (the target sits ln 2 · SOFT below, so the true lowest point is within millimetres of
    /// it whether one or two feet are down, as in the choreography).
    pub fn ground(&mut self, q: &mut [f64], lift: f64) {
        self.set(q);
        let low = self.soft_lowest();
        q[2] += lift - SOFT * std::f64::consts::LN_2 - low;
    }

    /// Topmost point of the body and mean ankle height in the zero pose (for the scale).
    pub fn standing_extent(&mut self) -> (f64, f64) {
        let q0 = self.subject.zero_pose(0.0, 0.0, 0.0);
        self.set(&q0);
        let top = self
            .subject
            .shapes(&self.data)
            .iter()
            .map(|s| 2.0 * s.centre.z - s.lowest_z())
            .fold(f64::NEG_INFINITY, f64::max);
        let ankle = (self.joint_position(Role::LAnkle).map_or(0.0, |p| p.z)
            + self.joint_position(Role::RAnkle).map_or(0.0, |p| p.z))
            / 2.0;
        (top, ankle)
    }

    /// Mean hip-to-ankle length of the legs.
    pub fn leg_length(&self) -> f64 {
        let s = &self.segments;
        (s[0].length + s[1].length + s[5].length + s[6].length) / 2.0
    }

    /// The targets of one frame of the file (`world` already placed in the scene).
    pub fn target(&self, map: &JointMap, world: &World, rest_heading: f64, lift: f64) -> Target {
        let p = |r: Role| world.position[map.get(r)];
        let face = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rest_heading);
        let rot = |r: Role| world.rotation[map.get(r)] * face;
        Target {
            mid_hip: Point3::from((p(Role::LHip).coords + p(Role::RHip).coords) / 2.0),
            dirs: self
                .segments
                .iter()
                .map(|s| {
                    (p(s.to) - p(s.from))
                        .try_normalize(1e-12)
                        .unwrap_or_else(|| -Vector3::z())
                })
                .collect(),
            rot: [rot(Role::Hips), rot(Role::Chest), rot(Role::Head)],
            lift,
        }
    }

    /// A starting pose for a fit: the zero pose with the pelvis where the target puts it.
    pub fn initial(&mut self, t: &Target) -> Vec<f64> {
        let mut q = self.subject.zero_pose(0.0, 0.0, 0.0);
        let r = t.rot[0];
        q[3..7].copy_from_slice(&[r.w, r.i, r.j, r.k]);
        self.set(&q);
        let d = t.mid_hip - self.mid_hip();
        for k in 0..3 {
            q[k] += d[k];
        }
        q
    }

    /// Residuals (and, with `jac`, their Jacobian, row-major rows × nv) at the current pose.
    fn residuals(&mut self, q: &[f64], t: &Target, prev: Option<&[f64]>, r: &mut Vec<f64>, jac: Option<&mut Vec<f64>>) {
        let nv = self.subject.nv;
        self.set(q);
        let want_jac = jac.is_some();
        if want_jac {
            self.data.com_pos();
        }
        r.clear();
        let mut rows: Vec<f64> = Vec::new();
        let point_jac = |data: &Data, p: &BodyPoint, w: &Point3<f64>| -> Vec<f64> {
            data.jac(true, false, &[w.x, w.y, w.z], p.body).0
        };
        // Mid-hip.
        let (h0, h1) = (self.hips[0].world(&self.data), self.hips[1].world(&self.data));
        let mid = Point3::from((h0.coords + h1.coords) / 2.0);
        r.extend((mid - t.mid_hip).iter());
        if want_jac {
            let (j0, j1) = (
                point_jac(&self.data, &self.hips[0], &h0),
                point_jac(&self.data, &self.hips[1], &h1),
            );
            rows.extend(j0.iter().zip(&j1).map(|(a, b)| (a + b) / 2.0));
        }
        // Segments.
        for (s, d) in self.segments.iter().zip(&t.dirs) {
            let (a, b) = (s.a.world(&self.data), s.b.world(&self.data));
            let e = (b - a) - d * s.length;
            r.extend(e.iter().map(|v| s.weight * v));
            if want_jac {
                let (ja, jb) = (point_jac(&self.data, &s.a, &a), point_jac(&self.data, &s.b, &b));
                rows.extend(ja.iter().zip(&jb).map(|(x, y)| s.weight * (y - x)));
            }
        }
        // Orientations.
        for (k, &bid) in self.bodies.iter().enumerate() {
            let x = self.data.xquat()[bid];
            let qb = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(x[0], x[1], x[2], x[3]));
            let e = (qb * t.rot[k].inverse()).scaled_axis();
            r.extend(e.iter().map(|v| W_ROT[k] * v));
            if want_jac {
                let jr = self.data.jac_body(false, true, bid).1;
                rows.extend(jr.iter().map(|v| W_ROT[k] * v));
            }
        }
        // Priors on the hinges.
        for j in &self.subject.joints {
            r.push(W_PRIOR * q[j.qpos]);
            if let Some(p) = prev {
                r.push(W_SMOOTH * (q[j.qpos] - p[j.qpos]));
            }
            if want_jac {
                let mut row = vec![0.0; nv];
                row[j.dof] = W_PRIOR;
                rows.extend(&row);
                if prev.is_some() {
                    row[j.dof] = W_SMOOTH;
                    rows.extend(&row);
                }
            }
        }
        if let Some(jac) = jac {
            *jac = rows;
        }
    }

    /// Fits `q` to the target (damped Gauss–Newton, hinges clamped to their limits); returns
    /// the final cost (half the sum of squared residuals).
    pub fn fit(&mut self, q: &mut Vec<f64>, t: &Target, prev: Option<&[f64]>, iterations: usize) -> f64 {
        let nv = self.subject.nv;
        let (mut r, mut jac) = (Vec::new(), Vec::new());
        let mut r_try = Vec::new();
        let mut mu = 1e-4;
        self.residuals(q, t, prev, &mut r, Some(&mut jac));
        let mut cost = 0.5 * r.iter().map(|v| v * v).sum::<f64>();
        for _ in 0..iterations {
            let m = r.len();
            let j = DMatrix::from_row_slice(m, nv, &jac);
            let jt = j.transpose();
            let g = &jt * DVector::from_column_slice(&r);
            let h = &jt * &j;
            let mut improved = false;
            for _ in 0..8 {
                let a = &h + DMatrix::identity(nv, nv) * mu;
                let Some(ch) = a.cholesky() else {
                    mu *= 10.0;
                    continue;
                };
                let dq = -ch.solve(&g);
                let mut q_try = q.clone();
                self.subject.integrate(&mut q_try, dq.as_slice());
                self.subject.clamp_to_limits(&mut q_try);
                self.residuals(&q_try, t, prev, &mut r_try, None);
                let c = 0.5 * r_try.iter().map(|v| v * v).sum::<f64>();
                if c < cost {
                    let gain = cost - c;
                    *q = q_try;
                    cost = c;
                    mu = (mu / 3.0).max(1e-9);
                    improved = gain > 1e-12;
                    break;
                }
                mu *= 10.0;
            }
            if !improved {
                break;
            }
            self.residuals(q, t, prev, &mut r, Some(&mut jac));
        }
        // Unit quaternion hygiene for the root.
        let n = (q[3] * q[3] + q[4] * q[4] + q[5] * q[5] + q[6] * q[6]).sqrt();
        q[3..7].iter_mut().for_each(|v| *v /= n);
        cost
    }

    /// Root-mean-square length (m) of the segment errors `(b − a) − L·d` at `q`.
    pub fn segment_rms(&mut self, q: &[f64], t: &Target) -> f64 {
        self.set(q);
        let sum: f64 = self
            .segments
            .iter()
            .zip(&t.dirs)
            .map(|(s, d)| ((s.b.world(&self.data) - s.a.world(&self.data)) - d * s.length).norm_squared())
            .sum();
        (sum / self.segments.len() as f64).sqrt()
    }

    /// Pelvis heading (rad about world z; 0 faces +x) of a pose.
    pub fn heading(&mut self, q: &[f64]) -> f64 {
        self.set(q);
        let r = Matrix3::from_row_slice(&self.data.xmat()[self.pelvis]);
        let f = r.column(0);
        f.y.atan2(f.x)
    }
}

/// Heading (rad about world z) a BVH pose faces: the hips' left-to-right line turned a quarter
/// turn (forward = left × up).
pub fn facing(map: &JointMap, world: &World) -> f64 {
    let left = world.position[map.get(Role::LHip)] - world.position[map.get(Role::RHip)];
    let f = left.cross(&Vector3::z());
    f.y.atan2(f.x)
}

/// The lowest a foot point of the file gets, each point counted from its own standing
/// height: (per-point clearance in the standing reference, the foot points).
pub struct FootLevel {
    points: Vec<(usize, bool)>,
    clearance: Vec<f64>,
}

impl FootLevel {
    /// Ankles, balls and the balls' End Sites (toe tips) of both feet, with their heights
    /// above the lowest of them in the standing reference `world` (computed at scale 1),
    /// for worlds scaled by `scale`.
    pub fn new(bvh: &Bvh, map: &JointMap, reference: &World, scale: f64) -> FootLevel {
        let mut points = Vec::new();
        for r in [Role::LAnkle, Role::LBall, Role::RAnkle, Role::RBall] {
            points.push((map.get(r), false));
            if bvh.joints[map.get(r)].end_site.is_some() {
                points.push((map.get(r), true));
            }
        }
        let z: Vec<f64> = points.iter().map(|&p| Self::height(reference, p)).collect();
        let low = z.iter().copied().fold(f64::INFINITY, f64::min);
        FootLevel {
            points,
            clearance: z.iter().map(|v| scale * (v - low)).collect(),
        }
    }

    fn height(world: &World, (j, end): (usize, bool)) -> f64 {
        if end {
            world.end_site[j].map_or(world.position[j].z, |p| p.z)
        } else {
            world.position[j].z
        }
    }

    /// Height of the feet's lowest point over the floor they stand on, in `world`'s frame.
    pub fn level(&self, world: &World) -> f64 {
        self.points
            .iter()
            .zip(&self.clearance)
            .map(|(&p, c)| Self::height(world, p) - c)
            .fold(f64::INFINITY, f64::min)
    }

    pub fn lift(level_above_floor: f64) -> f64 {
        (level_above_floor - LIFT_DEADBAND).max(0.0)
    }
}

/// Forward kinematics of a clip pose, placed in the scene: rotated about z by `yaw`, then
/// moved by `shift`.
pub fn placed(bvh: &Bvh, pose: &SkeletonPose, scale: f64, yaw: f64, shift: Vector3<f64>) -> World {
    let mut w = forward(bvh, pose, scale);
    let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    for p in &mut w.position {
        *p = rz * *p + shift;
    }
    for p in w.end_site.iter_mut().flatten() {
        *p = rz * *p + shift;
    }
    for r in &mut w.rotation {
        *r = rz * *r;
    }
    w
}
