//! Things that go wrong in a real session (`[events]`): a camera that delivers nothing for a
//! stretch (a dropped network link, a camera rebooting), the subject out of every camera's
//! view for a moment, or every marker hidden at once.
//!
//! Each kind is a Poisson process (`per_minute`) with durations drawn from `seconds`; events
//! may overlap. Each kind has its own salted stream: the number of events, then per event its
//! start (uniform over the sequence), its length and (dropouts) its camera.
//!
//! Exits are not walked: the subject stays where the motion puts it and no camera sees any
//! marker for the stretch (false alarms go on). A ring of cameras around the volume sees
//! anywhere a subject can walk to and back in one or two seconds, so a physical exit would
//! need the subject to pass behind the cameras; what a tracker meets is the same either way —
//! every marker gone at once and back a moment later somewhere near where it left.
use crate::draw::{salt, stream, Draw};
use rand::Rng;
use rand_distr::{Distribution, Poisson};
use serde::Deserialize;
use trellis_model::truth::Interval;

/// One kind of event: how often and for how long.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventSpec {
    /// Expected events per minute of sequence (Poisson).
    pub per_minute: f64,
    /// Length of an event (s; a number or `[min, max]`).
    pub seconds: Draw,
}

impl EventSpec {
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if !(self.per_minute.is_finite() && (0.0..=600.0).contains(&self.per_minute)) {
            return Err((
                "per_minute",
                format!("must be between 0 and 600 (got {})", self.per_minute),
            ));
        }
        self.seconds.check(0.001, 3600.0, " s").map_err(|m| ("seconds", m))
    }
}

/// The scene's `[events]` table; every kind is off unless given.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventsSpec {
    /// A random camera delivers nothing (no detections, no false alarms) for a stretch.
    pub dropouts: Option<EventSpec>,
    /// The subject leaves every camera's view: no camera sees any marker (false alarms go on).
    pub exits: Option<EventSpec>,
    /// Total occlusion: every marker hidden from every camera, the subject in place.
    pub occlusions: Option<EventSpec>,
}

impl EventsSpec {
    pub fn is_off(&self) -> bool {
        self.dropouts.is_none() && self.exits.is_none() && self.occlusions.is_none()
    }
}

/// The drawn events of one sequence and per-frame look-ups.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Schedule {
    pub dropouts: Vec<Interval>,
    pub exits: Vec<Interval>,
    pub occlusions: Vec<Interval>,
    cameras: usize,
    /// Per frame: no marker can be seen (an exit or an occlusion).
    hidden: Vec<bool>,
    /// Per frame and camera (`frame * cameras + camera`): the camera delivers nothing.
    dropped: Vec<bool>,
}

fn draw(
    spec: Option<&EventSpec>,
    salt: u64,
    seed: u64,
    fps: f64,
    frames: usize,
    cameras: Option<usize>,
) -> Vec<Interval> {
    let Some(spec) = spec else { return Vec::new() };
    let duration = frames as f64 / fps;
    let mut r = stream(seed, salt, 0);
    let rate = spec.per_minute * duration / 60.0;
    let n = if rate > 0.0 {
        Poisson::new(rate).map_or(0, |p| p.sample(&mut r) as usize)
    } else {
        0
    };
    let mut out: Vec<Interval> = (0..n)
        .map(|_| {
            let start = r.gen_range(0.0..duration);
            let length = spec.seconds.sample(&mut r);
            let camera = cameras.map(|c| r.gen_range(0..c.max(1)));
            Interval::new(camera, start, start + length, fps, frames)
        })
        .collect();
    out.sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
    out
}

impl Schedule {
    /// Draws the events of a sequence of `frames` frames at `fps` seen by `cameras` cameras.
    pub fn new(spec: &EventsSpec, seed: u64, fps: f64, frames: usize, cameras: usize) -> Schedule {
        let dropouts = draw(spec.dropouts.as_ref(), salt::DROPOUTS, seed, fps, frames, Some(cameras));
        let exits = draw(spec.exits.as_ref(), salt::EXITS, seed, fps, frames, None);
        let occlusions = draw(spec.occlusions.as_ref(), salt::OCCLUSIONS, seed, fps, frames, None);
        let mut hidden = vec![false; frames];
        for i in exits.iter().chain(&occlusions) {
            hidden[i.first_frame..i.end_frame].fill(true);
        }
        let mut dropped = vec![false; frames * cameras];
        for i in &dropouts {
            let c = i.camera.unwrap_or(0);
            for f in i.first_frame..i.end_frame {
                dropped[f * cameras + c] = true;
            }
        }
        Schedule {
            dropouts,
            exits,
            occlusions,
            cameras,
            hidden,
            dropped,
        }
    }

    /// No events at all.
    pub fn none() -> Schedule {
        Schedule::default()
    }

    /// No marker can be seen in `frame`.
    pub fn hidden(&self, frame: usize) -> bool {
        self.hidden.get(frame).copied().unwrap_or(false)
    }

    /// Camera `camera` delivers nothing in `frame`.
    pub fn dropped(&self, frame: usize, camera: usize) -> bool {
        self.dropped
            .get(frame * self.cameras + camera)
            .copied()
            .unwrap_or(false)
    }
}
