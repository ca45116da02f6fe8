//! From channel poses to qpos: where the root must be for the body to stand on the floor.
//!
//! Each frame the joint angles and the pelvis orientation are set with the root at the
//! origin and MuJoCo's kinematics is run once. Every shape gives "contact candidates" (the
//! two ends of a capsule's axis, a sphere's centre, an ellipsoid's lowest point) with the
//! height of the surface below them.
//!
//! - Height: a soft minimum (log-sum-exp, scale `SOFT`) of the candidates' heights puts the
//!   lowest point on the floor. Unlike a hard minimum it does not kink when the support
//!   passes from heel to toe or from one foot to the other.
//! - Flight: the centre of mass may not fall faster than gravity. When the legs extend so
//!   fast that standing on the floor would make it decelerate upward faster than g, the body
//!   leaves the floor and its centre of mass flies ballistically (Verlet, so the test is
//!   exactly "deceleration > g" at any frame rate; limbs moving in the air move the root
//!   the other way) until the feet come down to the floor again.
//! - Landing: the pelvis velocity at touchdown is absorbed by a critically damped dip below
//!   the standing height, which the legs make room for by bending (hips, knees and ankles
//!   together, so the soles stay level), solved per frame with a few secant steps.
//! - Horizontal: the candidates grip the floor with the same soft weights: the root moves by
//!   minus their weighted horizontal displacement relative to it, so a planted foot does not
//!   slide, a spin pivots on the supporting foot and steps carry the body forward. A grip
//!   builds up over `GRIP_TIME` after a candidate comes down, and lets go as soon as it
//!   rises away from the lowest candidate (a foot lifting off, a heel rolling up); the share
//!   of weight not gripping keeps the centre of mass moving at its horizontal velocity. So a
//!   foot put down while still moving slides briefly instead of yanking the body, and in the
//!   air (no grip at all) the centre of mass coasts.
//! - A soft wall keeps the root inside the capture volume.
use super::pose::{write_qpos, Limits, Pose, Side, ANKLE, HIP_FLEX, KNEE};
use trellis_model::subject::Data;
use trellis_model::{ShapeKind, Subject};

/// Scale (m) of the soft minimum over contact heights.
const SOFT: f64 = 0.008;
/// Gravity (m/s²).
const G: f64 = 9.81;
/// Natural frequency (1/s) of the landing dip.
const LANDING_OMEGA: f64 = 10.0;
/// Speed (m/s) at which a candidate rising from the floor has given up most of its grip.
const LIFT_SPEED: f64 = 0.1;
/// Time constant (s) of a candidate's grip on the floor.
const GRIP_TIME: f64 = 0.04;
/// The body leaves the floor only if the floor height decelerates upward this much (m/s²)
/// faster than gravity.
const TAKEOFF: f64 = 2.0;
/// Width (m) of the soft wall inside the volume edge, and its stiffness (1/s).
const WALL: f64 = 0.25;
const WALL_RATE: f64 = 5.0;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Vertical {
    Contact,
    Air,
    /// Touched down at `t0` with the body sinking at `rate` (m/s, < 0) relative to the floor height.
    Landing {
        t0: f64,
        rate: f64,
    },
}

/// Per-frame extras the tests and callers may want.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct FrameInfo {
    pub airborne: bool,
    pub clamped: bool,
}

pub(crate) struct Body<'a> {
    subject: &'a Subject,
    lim: &'a Limits,
    data: Data,
    qpos: Vec<f64>,
    dt: f64,
    half: f64,
    /// Contact candidates relative to the root: (x, y, height of the surface below).
    cand: Vec<[f64; 3]>,
    prev_cand: Vec<[f64; 3]>,
    weights: Vec<f64>,
    grip: Vec<f64>,
    first: bool,
    xy: [f64; 2],
    /// Horizontal velocity of the centre of mass.
    vcom: [f64; 2],
    z: f64,
    /// Centre of mass height in the last two frames.
    com_z: [f64; 2],
    /// Centre of mass relative to the root (this frame's pose, and the last frame's).
    com_rel: [f64; 3],
    com_rel_prev: [f64; 3],
    body_mass: Vec<f64>,
    total_mass: f64,
    base_prev: f64,
    state: Vertical,
    /// Leg bend (rad) of the landing dip in the previous frame (secant start).
    bend: f64,
}

impl<'a> Body<'a> {
    pub(crate) fn new(subject: &'a Subject, lim: &'a Limits, fps: f64, half: f64, start: [f64; 2]) -> Body<'a> {
        let data = subject.data();
        let qpos = subject.model.qpos0().to_vec();
        Body {
            subject,
            lim,
            data,
            qpos,
            dt: 1.0 / fps,
            half,
            cand: Vec::new(),
            prev_cand: Vec::new(),
            weights: Vec::new(),
            grip: Vec::new(),
            first: true,
            xy: start,
            vcom: [0.0; 2],
            z: 0.0,
            com_z: [0.0; 2],
            com_rel: [0.0; 3],
            com_rel_prev: [0.0; 3],
            body_mass: subject.model.body_mass().to_vec(),
            total_mass: subject.model.body_mass().iter().sum::<f64>().max(1e-9),
            base_prev: 0.0,
            state: Vertical::Contact,
            bend: 0.0,
        }
    }

    /// The root's current position on the floor.
    pub(crate) fn position(&self) -> [f64; 2] {
        self.xy
    }

    fn write_pose(&mut self, q: &Pose) -> bool {
        write_qpos(q, self.lim, &mut self.qpos)
    }

    /// Runs the kinematics for the current qpos and fills the contact candidates; returns
    /// their soft minimum height (relative to the root) and fills the soft weights.
    fn contacts(&mut self) -> f64 {
        self.data.qpos_mut().copy_from_slice(&self.qpos);
        self.data.kinematics();
        let (pos, mat) = (self.data.geom_xpos(), self.data.geom_xmat());
        self.cand.clear();
        for &(g, _, kind) in &self.subject.geoms {
            let (c, m) = (pos[g], mat[g]);
            match kind {
                ShapeKind::Sphere { radius } => self.cand.push([c[0], c[1], c[2] - radius]),
                ShapeKind::Capsule { radius, half_length } => {
                    // Axis = local z = third column of the row-major rotation.
                    let a = [m[2] * half_length, m[5] * half_length, m[8] * half_length];
                    self.cand.push([c[0] + a[0], c[1] + a[1], c[2] + a[2] - radius]);
                    self.cand.push([c[0] - a[0], c[1] - a[1], c[2] - a[2] - radius]);
                }
                ShapeKind::Ellipsoid { radii } => {
                    let r = [m[6] * radii.x, m[7] * radii.y, m[8] * radii.z];
                    let depth = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                    self.cand.push([c[0], c[1], c[2] - depth]);
                }
            }
        }
        let mut com = [0.0; 3];
        for (m, p) in self.body_mass.iter().zip(self.data.xipos()) {
            for k in 0..3 {
                com[k] += m * p[k];
            }
        }
        self.com_rel = com.map(|v| v / self.total_mass);
        let zmin = self.cand.iter().map(|p| p[2]).fold(f64::INFINITY, f64::min);
        self.weights.clear();
        let mut sum = 0.0;
        for p in &self.cand {
            let w = (-(p[2] - zmin) / SOFT).exp();
            self.weights.push(w);
            sum += w;
        }
        for w in &mut self.weights {
            *w /= sum;
        }
        zmin - SOFT * sum.ln()
    }

    /// Root height that puts the soft-lowest point on the floor. The target sits ln 2 · SOFT
    /// below zero, so the true lowest point is within about ±SOFT·ln 2 of the floor whether
    /// one, two or four candidates touch it.
    fn base_height(soft_min: f64) -> f64 {
        -SOFT * std::f64::consts::LN_2 - soft_min
    }

    /// Bends both legs by `bend` (hip +bend, knee +2·bend, ankle +bend: soles stay level).
    fn bent(q: &Pose, bend: f64, lim: &Limits) -> Pose {
        let mut b = *q;
        for s in [Side::L, Side::R] {
            let l = s.leg();
            b[l + HIP_FLEX] = (b[l + HIP_FLEX] + bend).min(lim.hi[l + HIP_FLEX]);
            b[l + KNEE] = (b[l + KNEE] + 2.0 * bend).min(lim.hi[l + KNEE]);
            b[l + ANKLE] = (b[l + ANKLE] + bend).min(lim.hi[l + ANKLE]);
        }
        b
    }

    /// The qpos of the frame at time `t` for the channel pose `q`.
    pub(crate) fn frame(&mut self, t: f64, q: &Pose) -> (Vec<f64>, FrameInfo) {
        let dt = self.dt;
        let mut clamped = self.write_pose(q);
        let base = Self::base_height(self.contacts());
        let mut z;
        if self.first {
            z = base;
            self.base_prev = base;
        } else {
            // Where gravity alone would take the centre of mass (Verlet), and the root height
            // that goes with it for this frame's pose.
            let fly = 2.0 * self.com_z[0] - self.com_z[1] - G * dt * dt - self.com_rel[2];
            match self.state {
                Vertical::Contact => {
                    if fly > base + TAKEOFF * dt * dt {
                        self.state = Vertical::Air;
                        z = fly;
                    } else {
                        z = base;
                    }
                }
                Vertical::Air => {
                    if fly > base {
                        z = fly;
                    } else {
                        let rate = (fly - self.z) / dt - (base - self.base_prev) / dt;
                        if rate < -1e-3 {
                            self.state = Vertical::Landing { t0: t - dt, rate };
                        } else {
                            self.state = Vertical::Contact;
                        }
                        z = base;
                    }
                }
                Vertical::Landing { .. } => z = base,
            }
            if let Vertical::Landing { t0, rate } = self.state {
                let tau = t - t0;
                let dip = rate * tau * (-LANDING_OMEGA * tau).exp();
                if tau * LANDING_OMEGA > 8.0 {
                    self.state = Vertical::Contact;
                    self.bend = 0.0;
                } else if dip < -1e-4 {
                    z = base + dip;
                    self.solve_bend(q, z);
                    clamped |= self.write_pose(&Self::bent(q, self.bend, self.lim));
                    let b = Self::base_height(self.contacts());
                    // If the legs could not bend far enough the feet stay on the floor.
                    z = z.max(b);
                } else {
                    self.bend = 0.0;
                }
            }
        }
        // Horizontal: gripping candidates carry the root; the rest keeps the centre of mass
        // moving at its velocity.
        let airborne = self.state == Vertical::Air;
        if self.first {
            self.grip = self.weights.clone();
        } else {
            // A candidate rising away from the lowest one is unloading (a foot lifting off, a
            // heel rolling up): it gives up its share of the grip.
            let low = (0..self.cand.len())
                .min_by(|&a, &b| self.cand[a][2].total_cmp(&self.cand[b][2]))
                .unwrap_or(0);
            let v_low = self.cand[low][2] - self.prev_cand[low][2];
            let mut sum = 0.0;
            for (i, w) in self.weights.iter_mut().enumerate() {
                let rise = (self.cand[i][2] - self.prev_cand[i][2] - v_low).max(0.0) / dt;
                *w *= (-rise / LIFT_SPEED).exp();
                sum += *w;
            }
            for w in &mut self.weights {
                *w /= sum;
            }
            let gain = 1.0 - (-dt / GRIP_TIME).exp();
            let mut d = [0.0; 2];
            let mut held = 0.0;
            for (i, w) in self.weights.iter().enumerate() {
                let g = &mut self.grip[i];
                *g = if airborne {
                    0.0
                } else if *w < *g {
                    *w
                } else {
                    *g + gain * (w - *g)
                };
                held += *g;
                d[0] += *g * (self.cand[i][0] - self.prev_cand[i][0]);
                d[1] += *g * (self.cand[i][1] - self.prev_cand[i][1]);
            }
            let free = (1.0 - held).max(0.0);
            let coast = [
                self.vcom[0] * dt - (self.com_rel[0] - self.com_rel_prev[0]),
                self.vcom[1] * dt - (self.com_rel[1] - self.com_rel_prev[1]),
            ];
            let mut next = [self.xy[0] - d[0] + free * coast[0], self.xy[1] - d[1] + free * coast[1]];
            for v in &mut next {
                let inner = self.half - WALL;
                let excess = v.abs() - inner;
                if excess > 0.0 {
                    *v -= v.signum() * WALL_RATE * excess * dt;
                }
            }
            for (k, v) in self.vcom.iter_mut().enumerate() {
                let com_now = next[k] + self.com_rel[k];
                let com_before = self.xy[k] + self.com_rel_prev[k];
                *v = (com_now - com_before) / dt;
            }
            self.xy = next;
        }
        let com_z = z + self.com_rel[2];
        self.com_z = if self.first { [com_z; 2] } else { [com_z, self.com_z[0]] };
        self.z = z;
        self.first = false;
        self.base_prev = base;
        self.com_rel_prev = self.com_rel;
        std::mem::swap(&mut self.cand, &mut self.prev_cand);
        let mut out = self.qpos.clone();
        out[0] = self.xy[0];
        out[1] = self.xy[1];
        out[2] = z;
        (out, FrameInfo { airborne, clamped })
    }

    /// Finds the leg bend that lowers the standing height to `target` (secant steps).
    fn solve_bend(&mut self, q: &Pose, target: f64) {
        let f = |body: &mut Self, b: f64| {
            body.write_pose(&Self::bent(q, b, body.lim));
            Self::base_height(body.contacts()) - target
        };
        let mut b0 = self.bend.max(0.0);
        let mut f0 = f(self, b0);
        let mut b1 = b0 + 0.05;
        for _ in 0..6 {
            let f1 = f(self, b1);
            if f1.abs() < 2e-4 || (f1 - f0).abs() < 1e-12 {
                break;
            }
            let b2 = (b1 - f1 * (b1 - b0) / (f1 - f0)).clamp(0.0, 1.0);
            (b0, f0, b1) = (b1, f1, b2);
        }
        self.bend = b1;
    }
}
