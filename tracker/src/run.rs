//! Tracking a whole loaded sequence: every frame through the MHT, the best path at the end,
//! the fixed-lag online output, and the run's summary (timing, per-stage cost, warnings); or
//! every frame through the 3D-first labeller ([`track_sequence_3d`]).
use crate::labeller3d::{Labeller3d, Labeller3dConfig};
use crate::mht::{Tracker, TrackerConfig};
use crate::timing::Laps;
use nalgebra::Point2;
use std::collections::VecDeque;
use std::time::Instant;
use trellis_model::result::Summary;
use trellis_model::result_stream::ResultStream;
use trellis_model::subject::Subject;
use trellis_model::FrameResult;
use trellis_model::ObservedSequence;
use trellis_model::{DetectionStream, Result, Rig};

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
    warnings.extend(tracker.warnings());
    let mut outside = Laps::default();
    outside.add("relabelling", relabelling);
    let summary = mht_summary(&tracker, meta.frames, meta.fps, elapsed, warnings.len(), &outside);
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
/// (start-up and re-labelling after loss) and `reacquisition` (of lost limbs). The subject
/// given back, and `summary.subject`, are the performer as the labeller calibrated them.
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
    warnings.extend(labeller.warnings().iter().cloned());
    let summary = labeller_summary(&labeller, meta.frames, meta.fps, elapsed, warnings.len());
    TrackRun {
        online: best.clone(),
        best,
        summary,
        subject: labeller.into_subject(),
        warnings,
    }
}

/// The trellis window of [`track_stream`] (s): the most of the capture the MHT holds. The
/// paths of the default tracker meet within a few frames, so this is only ever reached when
/// they have not met for that long (then the frame is decided by pruning, see
/// [`Tracker::with_window`]).
pub const WINDOW_S: f64 = 10.0;

/// What [`track_stream`] and [`track_stream_3d`] give back; the results are in the stream.
pub struct StreamRun {
    /// Timing and per-stage cost of the run (written as summary.json by `finish`).
    pub summary: Summary,
    /// The subject tracked (the body the poses are of).
    pub subject: Subject,
    /// Input problems worked around (the first ones; `summary.warnings` counts them all).
    pub warnings: Vec<String>,
}

/// [`track_sequence`] reading the detections frame by frame from `detections` and writing
/// each frame to `out` once decided (within `window_s` seconds, see [`Tracker::with_window`]),
/// so memory does not grow with the capture; the files are the same as [`track_sequence`]'s
/// written whole. `seq` is the sequence as [`ObservedSequence::open`] gives it.
pub fn track_stream(
    seq: ObservedSequence,
    detections: DetectionStream,
    cfg: TrackerConfig,
    window_s: f64,
    out: &mut ResultStream,
    progress: &dyn Fn(),
) -> Result<StreamRun> {
    let ObservedSequence {
        meta,
        rig,
        subject,
        mut warnings,
        ..
    } = seq;
    let warned_in = detections.warned;
    let lag = cfg.lag;
    let window = ((window_s * meta.fps).ceil() as usize).max(1);
    let mut tracker = Tracker::new(subject, rig.clone(), cfg, meta.fps).with_window(window);
    // The last decided frames, for the fixed-lag output's tail at the end.
    let mut recent: VecDeque<(usize, FrameResult)> = VecDeque::new();
    // The detections of the frames not yet decided (markers.c3d measures against them).
    let mut undecided: VecDeque<Vec<Vec<Point2<f64>>>> = VecDeque::new();
    let mut online = 0;
    let t = Instant::now();
    // Reading, writing and the final relabelling are timed around the tracker's own laps;
    // the progress bar falls to `other`.
    let mut outside = Laps::default();
    outside.start();
    for frame in detections {
        let frame = frame?;
        outside.lap("read");
        let pushed = tracker.push(&frame.cameras);
        outside.start();
        if let Some(r) = pushed {
            out.online(&r)?;
            online += 1;
        }
        undecided.push_back(frame.cameras);
        write_decided(&mut tracker, &rig, out, &mut undecided, &mut recent, lag + 1)?;
        outside.lap("write");
        progress();
        outside.start();
    }
    let first_rest = out.frames();
    let rest = tracker.rest_of_best_path();
    outside.lap("relabelling");
    {
        let mut data = tracker.subject().data();
        for (r, dets) in rest.iter().zip(&undecided) {
            out.best(r, tracker.subject(), &mut data, &rig, dets)?;
        }
    }
    // The fixed-lag output's last L frames are the best path's.
    for f in online..tracker.frames() {
        match f.checked_sub(first_rest) {
            Some(i) => out.online(&rest[i])?,
            None => {
                let (_, r) = recent.iter().find(|(k, _)| *k == f).expect("kept for the tail");
                out.online(r)?;
            }
        }
    }
    outside.lap("write");
    let elapsed = t.elapsed().as_secs_f64();
    warnings.extend(tracker.warnings());
    let summary = mht_summary(
        &tracker,
        meta.frames,
        meta.fps,
        elapsed,
        warned_in + tracker.warning_count(),
        &outside,
    );
    Ok(StreamRun {
        summary,
        subject: tracker.into_subject(),
        warnings,
    })
}

/// Writes the frames the tracker decided, keeping the last `keep` for the online tail.
fn write_decided(
    tracker: &mut Tracker,
    rig: &Rig,
    out: &mut ResultStream,
    undecided: &mut VecDeque<Vec<Vec<Point2<f64>>>>,
    recent: &mut VecDeque<(usize, FrameResult)>,
    keep: usize,
) -> Result<()> {
    let decided = tracker.take_decided();
    if decided.is_empty() {
        return Ok(());
    }
    let mut data = tracker.subject().data();
    for r in decided {
        let dets = undecided.pop_front().expect("a decided frame was read");
        out.best(&r, tracker.subject(), &mut data, rig, &dets)?;
        recent.push_back((out.frames() - 1, r));
        if recent.len() > keep {
            recent.pop_front();
        }
    }
    Ok(())
}

/// [`track_sequence_3d`] reading the detections frame by frame and writing each frame to
/// `out` as it is labelled (the labeller never revises one).
pub fn track_stream_3d(
    seq: ObservedSequence,
    detections: DetectionStream,
    cfg: Labeller3dConfig,
    out: &mut ResultStream,
    progress: &dyn Fn(),
) -> Result<StreamRun> {
    let ObservedSequence {
        meta,
        rig,
        subject,
        mut warnings,
        ..
    } = seq;
    let warned_in = detections.warned;
    let mut labeller = Labeller3d::new(subject, rig.clone(), cfg, meta.fps);
    let t = Instant::now();
    for frame in detections {
        let frame = frame?;
        let r = labeller.push(&frame.cameras);
        // The subject may have been calibrated at this frame: its own data.
        let mut data = labeller.subject().data();
        out.best(&r, labeller.subject(), &mut data, &rig, &frame.cameras)?;
        out.online(&r)?;
        progress();
    }
    let elapsed = t.elapsed().as_secs_f64();
    let input_warnings = labeller.warnings().len();
    warnings.extend(labeller.warnings().iter().cloned());
    let summary = labeller_summary(&labeller, meta.frames, meta.fps, elapsed, warned_in + input_warnings);
    Ok(StreamRun {
        summary,
        subject: labeller.into_subject(),
        warnings,
    })
}

/// summary.json of an MHT run of `frames` frames at `fps` that took `elapsed` s: ms per frame,
/// I and J, the stages' CPU time per frame, the warnings counted and the fitted subject.
fn mht_summary(tracker: &Tracker, frames: usize, fps: f64, elapsed: f64, warnings: usize, outside: &Laps) -> Summary {
    let (stage, n) = (tracker.stage_times(), frames.max(1) as f64);
    let mut summary = Summary {
        frames,
        ms_per_frame: 0.0,
        states: tracker.config().states,
        hypotheses: tracker.config().hypotheses,
        fps,
        stage_ms_per_frame: [
            ("association", stage.association),
            ("visibility", stage.visibility),
            ("solving", stage.solving),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), 1e3 * v / n))
        .collect(),
        warnings,
        subject: tracker.subject_report(),
        wall_ms_per_frame: Default::default(),
    };
    // The wall-clock by stage: the tracker's own laps, those timed around it (reading,
    // writing, relabelling), and what none holds (the progress bar) as `other`.
    let (inside, outside_total) = (tracker.wall_times(), outside.total());
    for (k, v) in inside.secs().iter().chain(outside.secs()) {
        summary.add_wall(k, *v);
    }
    summary.add_wall("other", (elapsed - inside.total() - outside_total).max(0.0));
    summary
}

/// [`mht_summary`] for the 3D-first labeller: `states` = `hypotheses` = 0 (it keeps none).
fn labeller_summary(labeller: &Labeller3d, frames: usize, fps: f64, elapsed: f64, warnings: usize) -> Summary {
    let (stage, n) = (labeller.stage_times(), frames.max(1) as f64);
    Summary {
        frames,
        ms_per_frame: 1e3 * elapsed / n,
        states: 0,
        hypotheses: 0,
        fps,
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
        wall_ms_per_frame: [("labelling".to_string(), 1e3 * elapsed / n)].into_iter().collect(),
        warnings,
        subject: labeller.subject_report(),
    }
}
