//! Tracking a whole loaded sequence: every frame through the MHT, the best path at the end,
//! the fixed-lag online output, and the run's summary (timing, per-stage cost, warnings); or
//! every frame through the 3D-first labeller ([`track_sequence_3d`]).
use crate::labeller3d::{Labeller3d, Labeller3dConfig};
use crate::mht::{Tracker, TrackerConfig};
use std::time::Instant;
use trellis_model::result::Summary;
use trellis_model::subject::Subject;
use trellis_model::FrameResult;
use trellis_model::ObservedSequence;

/// The outcome of [`track_sequence`].
pub struct TrackRun {
    /// The best path over the whole sequence (revising earlier frames).
    pub best: Vec<FrameResult>,
    /// Frame k − L committed as frame k arrived; the last L frames from the best path.
    pub online: Vec<FrameResult>,
    /// Timing and per-stage cost of the run (written as summary.json).
    pub summary: Summary,
    /// The subject tracked, given back.
    pub subject: Subject,
    /// Input problems worked around (from reading and from tracking).
    pub warnings: Vec<String>,
}

/// Tracks `seq` with `cfg`; `progress()` is called after each frame.
pub fn track_sequence(seq: ObservedSequence, cfg: TrackerConfig, progress: &dyn Fn()) -> TrackRun {
    track_sequence_with(seq, cfg, progress, &mut |_| {})
}

/// [`track_sequence`], handing the tracker to `inspect` after the last frame (to read its
/// trellis of hypotheses, say) before it is taken apart.
pub fn track_sequence_with(
    seq: ObservedSequence,
    cfg: TrackerConfig,
    progress: &dyn Fn(),
    inspect: &mut dyn FnMut(&Tracker),
) -> TrackRun {
    let ObservedSequence {
        meta,
        rig,
        subject,
        observations,
        mut warnings,
    } = seq;
    let (states, hypotheses) = (cfg.states, cfg.hypotheses);
    let mut tracker = Tracker::new(subject, rig, cfg, meta.fps);
    let mut online = Vec::with_capacity(meta.frames);
    let t = Instant::now();
    for frame in &observations.frames {
        if let Some(r) = tracker.push(&frame.cameras) {
            online.push(r);
        }
        progress();
    }
    inspect(&tracker);
    let relabelling = Instant::now();
    let best = tracker.best_path();
    online.extend(best.iter().skip(online.len()).cloned());
    let relabelling = relabelling.elapsed().as_secs_f64();
    let elapsed = t.elapsed().as_secs_f64();
    let stage = tracker.stage_times();
    let n = meta.frames.max(1) as f64;
    warnings.extend(tracker.warnings().iter().cloned());
    let mut summary = Summary {
        frames: meta.frames,
        ms_per_frame: 0.0,
        states,
        hypotheses,
        fps: meta.fps,
        stage_ms_per_frame: [
            ("association", stage.association),
            ("visibility", stage.visibility),
            ("solving", stage.solving),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), 1e3 * v / n))
        .collect(),
        warnings: warnings.len(),
        subject: tracker.subject_report(),
        wall_ms_per_frame: Default::default(),
    };
    // The wall-clock by stage; what no stage holds (progress, inspection) is `other`.
    let laps = tracker.wall_times();
    laps.secs().iter().for_each(|(k, v)| summary.add_wall(k, *v));
    summary.add_wall("relabelling", relabelling);
    summary.add_wall("other", (elapsed - laps.total() - relabelling).max(0.0));
    TrackRun {
        best,
        online,
        summary,
        subject: tracker.into_subject(),
        warnings,
    }
}

/// Tracks `seq` with the 3D-first labeller ([`crate::labeller3d`]); `progress()` is called
/// after each frame. The labeller commits each frame as it arrives and never revises one, so
/// `online` equals `best`. Its summary has `states` = `hypotheses` = 0 (it keeps no
/// hypotheses) and the stage times `reconstruction`, `labelling`, `solving`, `boot`
/// (start-up and re-labelling after loss) and `reacquisition` (of lost limbs).
pub fn track_sequence_3d(seq: ObservedSequence, cfg: Labeller3dConfig, progress: &dyn Fn()) -> TrackRun {
    let ObservedSequence {
        meta,
        rig,
        subject,
        observations,
        mut warnings,
    } = seq;
    let mut labeller = Labeller3d::new(subject, rig, cfg, meta.fps);
    let mut best = Vec::with_capacity(meta.frames);
    let t = Instant::now();
    for frame in &observations.frames {
        best.push(labeller.push(&frame.cameras));
        progress();
    }
    let elapsed = t.elapsed().as_secs_f64();
    let stage = labeller.stage_times();
    let n = meta.frames.max(1) as f64;
    warnings.extend(labeller.warnings().iter().cloned());
    let summary = Summary {
        frames: meta.frames,
        ms_per_frame: 1e3 * elapsed / n,
        states: 0,
        hypotheses: 0,
        fps: meta.fps,
        stage_ms_per_frame: [
            ("reconstruction", stage.reconstruction),
            ("labelling", stage.labelling),
            ("solving", stage.solving),
            ("boot", stage.boot),
            ("reacquisition", stage.reacquisition),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), 1e3 * v / n))
        .collect(),
        warnings: warnings.len(),
        subject: None,
        wall_ms_per_frame: [("labelling".to_string(), 1e3 * elapsed / n)].into_iter().collect(),
    };
    TrackRun {
        online: best.clone(),
        best,
        summary,
        subject: labeller.into_subject(),
        warnings,
    }
}
