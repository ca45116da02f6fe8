//! Seeded choreography: dancer-like motion for the humanoid, one qpos per frame.
//!
//! A sequence opens with the subject standing in the standard A-pose (with a faint sway) at a
//! random place and heading — or in another start pose, or mid-dance ([`DanceConfig::start`],
//! [`crate::start`]) — then dances a random sequence of moves — spins, arm sweeps (also
//! behind the torso), one leg crossing behind the other, kicks, crouches, jumps, travel across
//! the floor (steps and chassés), torso bends and twists with head turns.
//!
//! How the motion is built, in three layers:
//!
//! 1. **Key poses** (`moves`): each move appends a few full-body key poses (every hinge, plus
//!    the pelvis heading, pitch and roll), designed inside the joint limits. All keys of the
//!    dance lie on one curve per channel, a monotone cubic Hermite (PCHIP-like, C1, never
//!    overshooting a key), so moves flow into each other and stay within the limits.
//!    Segment durations are nominal times over the tempo, stretched where a rough speed
//!    estimate says a marker would exceed the design cap. Some keys are measured with
//!    MuJoCo while they are designed: crouches are leaned until the centre of mass is over
//!    the feet, a lifted foot is set to hover (or a toe to touch) at a given height, and a
//!    jump's flight is predicted from its push so the legs are back under the body at rest
//!    when it lands.
//! 2. **Periodic components** (`layers`): travel adds a step cycle (feet placed on a C1 path
//!    under the hips, legs by two-link inverse kinematics, arm swing), moves on both feet get
//!    a groove (knee bounce on the beat, weight shift every two), all faded in and out; a
//!    faint sway runs on the trunk and head throughout.
//! 3. **Contact** (`contact`): the root is not animated directly. Each frame the soft-lowest
//!    point of the body is put on the floor (z = 0), the feet are anchored horizontally (a
//!    planted foot does not slide: steps carry the pelvis, spins pivot on the supporting
//!    foot), the pelvis flies ballistically when the legs push off faster than gravity can
//!    follow, and landings are absorbed by bending the legs. A soft wall and travel toward the
//!    middle keep the subject inside the capture volume.
//!
//! Everything random comes from one ChaCha8 stream seeded with the seed: the same arguments
//! give a bit-identical sequence.
mod contact;
mod layers;
mod moves;
mod pose;
mod spline;
pub mod stats;

pub use stats::{marker_trajectories, motion_stats, MotionStats};

use crate::start::{Start, StartPose};
use layers::Sway;
use pose::{a_pose_channels, rad, Limits, Pose, JOINT_NAMES, NCH, ROLL, YAW};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use trellis_model::Subject;

/// The moves the generator knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MoveKind {
    /// Pirouette on one foot (other foot at the knee) or on both feet, 180–720°.
    Spin,
    /// One or both arms sweeping through front, overhead, side and behind the torso.
    ArmSweep,
    /// One leg crossing behind the other (adduction, extension, knee bend): the occlusion case.
    LegCross,
    /// Front, side or back kick: knee chambered, then the leg extends fast.
    Kick,
    /// Knees and hips bend, pelvis lowered up to ~0.3 m, then rise.
    Crouch,
    /// Push-off, flight (straight, tuck, split or turning), landing in a plié.
    Jump,
    /// Steps forward or chassés sideways toward a point of the volume.
    Travel,
    /// Torso bends (forward, side, back) and twists, with head turns and rolls.
    Bend,
}

impl MoveKind {
    pub const ALL: [MoveKind; 8] = [
        MoveKind::Spin,
        MoveKind::ArmSweep,
        MoveKind::LegCross,
        MoveKind::Kick,
        MoveKind::Crouch,
        MoveKind::Jump,
        MoveKind::Travel,
        MoveKind::Bend,
    ];
}

/// Settings of the generator (a scene file's `[motion]` table).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct DanceConfig {
    /// Speed multiplier: nominal move durations are divided by it (default 1; 0.25–4).
    pub tempo: f64,
    /// Amplitude multiplier of every key pose's departure from a neutral stance, of the steps
    /// and of the jumps (default 1; 0–1.5).
    pub energy: f64,
    /// Moves to choose from (default: all).
    pub moves: Vec<MoveKind>,
    /// Half-size (m) of the square capture volume around the origin the root stays in
    /// (default 1.5; at least 0.5).
    pub volume_half_size: f64,
    /// Half-size (m) of the square the start position is drawn from (default 1.0; at most the
    /// volume's).
    pub start_half_size: f64,
    /// Seconds in the A-pose at the start (default 1.0).
    pub hold: f64,
    /// Amplitude (degrees) of the postural sway of trunk and head (default 0.4; 0 = none; ≤ 2).
    pub sway_deg: f64,
    /// How the sequence opens: `"a-pose"` (default), `"t-pose"`, `"arms-down"`, `"relaxed"`
    /// (weight on one leg, a trunk lean), held for `hold` seconds; `"mid-motion"` (no
    /// calibration pose: the first frame is 2–7 s into the dance after the hold, moved on by up
    /// to 2 s more to where the body is moving); or `"any"`
    /// (one of these five, drawn from the seed). The start has its own random stream: the
    /// dance itself is the same whichever start is chosen.
    pub start: StartPose,
}

impl Default for DanceConfig {
    fn default() -> Self {
        DanceConfig {
            tempo: 1.0,
            energy: 1.0,
            moves: MoveKind::ALL.to_vec(),
            volume_half_size: 1.5,
            start_half_size: 1.0,
            hold: 1.0,
            sway_deg: 0.4,
            start: StartPose::APose,
        }
    }
}

impl DanceConfig {
    /// Checks the ranges; the message names the field.
    pub fn check(&self) -> Result<(), String> {
        let ok = |v: f64, lo: f64, hi: f64| v.is_finite() && v >= lo && v <= hi;
        if !ok(self.tempo, 0.25, 4.0) {
            return Err(format!("tempo must be in [0.25, 4] (got {})", self.tempo));
        }
        if !ok(self.energy, 0.0, 1.5) {
            return Err(format!("energy must be in [0, 1.5] (got {})", self.energy));
        }
        if !ok(self.volume_half_size, 0.5, 100.0) {
            return Err(format!(
                "volume_half_size must be in [0.5, 100] m (got {})",
                self.volume_half_size
            ));
        }
        if !ok(self.start_half_size, 0.0, self.volume_half_size) {
            return Err(format!(
                "start_half_size must be in [0, volume_half_size] (got {})",
                self.start_half_size
            ));
        }
        if !ok(self.hold, 0.0, 1e6) {
            return Err(format!("hold must be ≥ 0 s (got {})", self.hold));
        }
        if !ok(self.sway_deg, 0.0, 2.0) {
            return Err(format!("sway_deg must be in [0, 2] (got {})", self.sway_deg));
        }
        Ok(())
    }
}

/// One move of a generated dance: its kind and time span (s), from the start of the
/// transition into it to its last key.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MoveSpan {
    pub kind: MoveKind,
    pub start: f64,
    pub end: f64,
}

/// A generated dance with what the generator knows about it.
#[derive(Clone, Debug, PartialEq)]
pub struct Dance {
    /// One qpos per frame; frame k at time k / fps.
    pub frames: Vec<Vec<f64>>,
    /// The moves, in time order (the last may run past the end).
    pub moves: Vec<MoveSpan>,
    /// Per frame: the body is in the air (no contact with the floor).
    pub airborne: Vec<bool>,
    /// Frames in which a hinge had to be clamped to its limit as a last resort (0 by design).
    pub clamped_frames: usize,
    /// Start position (x, y) on the floor and heading (rad) of the opening pose (of the
    /// skipped opening, for a mid-motion start).
    pub start: [f64; 3],
    /// The opening as resolved from [`DanceConfig::start`].
    pub opening: Start,
}

/// How far past the drawn skip (s) a mid-motion start looks for the body moving.
const MID_MOTION_SEARCH: f64 = 2.0;
/// A mid-motion start's first frame has a hinge turning at least this fast (rad/s, ~30°/s).
const MOVING: f64 = 0.5;

/// The first frame (at most `search`) from which some hinge turns faster than [`MOVING`].
fn moving_from(frames: &[Vec<f64>], lim: &Limits, fps: f64, search: usize) -> usize {
    let speed = |k: usize| {
        lim.qidx
            .iter()
            .flatten()
            .map(|&i| (frames[k + 1][i] - frames[k][i]).abs() * fps)
            .fold(0.0, f64::max)
    };
    (0..search.min(frames.len().saturating_sub(1)))
        .find(|&k| speed(k) > MOVING)
        .unwrap_or(0)
}

/// Channel values of a held start pose at `heading`.
fn start_channels(start: &Start, heading: f64) -> Pose {
    let mut q = [0.0; NCH];
    for (c, name) in JOINT_NAMES.iter().enumerate() {
        if let Some((_, deg)) = start.angles.iter().find(|(n, _)| n == name) {
            q[c] = rad(*deg);
        }
    }
    q[YAW] = heading;
    q[ROLL] = rad(start.roll_deg);
    q
}

/// The dance: `round(duration × fps)` qpos vectors, frame k at time k / fps.
///
/// Panics if `cfg` fails [`DanceConfig::check`] or `fps` is not positive.
pub fn generate(subject: &Subject, cfg: &DanceConfig, fps: f64, duration: f64, seed: u64) -> Vec<Vec<f64>> {
    choreograph(subject, cfg, fps, duration, seed).frames
}

/// [`generate`] with the move list and per-frame flags.
pub fn choreograph(subject: &Subject, cfg: &DanceConfig, fps: f64, duration: f64, seed: u64) -> Dance {
    if let Err(e) = cfg.check() {
        panic!("invalid dance configuration: {e}");
    }
    assert!(fps.is_finite() && fps > 0.0, "fps must be positive");
    let n = if duration.is_finite() && duration > 0.0 {
        (duration * fps).round() as usize
    } else {
        0
    };
    let mut opening = Start::resolve(cfg.start, seed, cfg.hold, subject);
    // A mid-motion start plays the dance from its opening and drops the first frames: at
    // least the drawn skip, then on to where the body is moving (a held key is still a
    // pose to calibrate from), looking up to `MID_MOTION_SEARCH` seconds further.
    let (skip, search) = match opening.kind {
        StartPose::MidMotion => (
            (opening.skip * fps).round() as usize,
            (MID_MOTION_SEARCH * fps).round() as usize,
        ),
        _ => (0, 0),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let h = cfg.start_half_size;
    let x0 = if h > 0.0 { rng.gen_range(-h..h) } else { 0.0 };
    let y0 = if h > 0.0 { rng.gen_range(-h..h) } else { 0.0 };
    let heading = rng.gen_range(0.0..std::f64::consts::TAU);
    let sway = Sway::new(&mut rng, rad(cfg.sway_deg));
    let lim = Limits::new(subject, rad(2.0));
    let start = match opening.kind {
        StartPose::APose | StartPose::MidMotion | StartPose::Any => a_pose_channels(subject, heading),
        _ => start_channels(&opening, heading),
    };
    let probe = pose::FootProbe::new(subject);
    let mut planner = moves::Planner::new(
        rng,
        cfg,
        lim.clone(),
        pose::leg_geometry(subject),
        probe,
        start,
        cfg.hold,
    );
    let mut body = contact::Body::new(subject, &lim, fps, cfg.volume_half_size, [x0, y0]);
    let mut frames = Vec::with_capacity(n);
    let mut airborne = Vec::with_capacity(n);
    let mut q = [0.0; NCH];
    let mut first_gait = 0;
    let mut first_groove = 0;
    let mut clamped = Vec::with_capacity(n + search);
    for k in 0..n + skip + search {
        let t = k as f64 / fps;
        while planner.spline.ready_until() < t {
            planner.plan(body.position());
        }
        planner.spline.eval(t, &mut q);
        while first_gait < planner.gaits.len() && planner.gaits[first_gait].t1 <= t {
            first_gait += 1;
        }
        for g in &planner.gaits[first_gait..] {
            g.apply(t, &mut q);
        }
        while first_groove < planner.grooves.len() && planner.grooves[first_groove].t1 <= t {
            first_groove += 1;
        }
        for g in &planner.grooves[first_groove..] {
            g.apply(t, &mut q);
        }
        sway.add(t, &mut q);
        let (qpos, info) = body.frame(t, &q);
        if k < skip {
            continue;
        }
        frames.push(qpos);
        airborne.push(info.airborne);
        clamped.push(info.clamped);
    }
    let first = if search > 0 {
        moving_from(&frames, &lim, fps, search)
    } else {
        0
    };
    frames.drain(..first);
    frames.truncate(n);
    airborne.drain(..first);
    airborne.truncate(n);
    let clamped_frames = clamped.iter().skip(first).take(n).filter(|&&c| c).count();
    let skip = skip + first;
    if opening.kind == StartPose::MidMotion {
        opening.skip = skip as f64 / fps;
    }
    let (t0, end) = (skip as f64 / fps, (n + skip) as f64 / fps);
    let moves = planner
        .spans
        .into_iter()
        .filter(|m| m.start < end && m.end > t0)
        .map(|m| MoveSpan {
            start: m.start - t0,
            end: m.end - t0,
            ..m
        })
        .collect();
    Dance {
        frames,
        moves,
        airborne,
        clamped_frames,
        start: [x0, y0, heading],
        opening,
    }
}
