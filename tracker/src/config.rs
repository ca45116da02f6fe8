//! Everything that shapes the tracker, in one nested [`TrackerConfig`]: the sizes of the
//! search (I, J, L), one group per model the stages share (association, solver, visibility,
//! motion), and the recovery mechanisms with their margins. Every default is defined once,
//! in the `Default` of the group that owns it.
//!
//! Each mechanism beyond the paper's tracker has its own switch. Today the tracker's callers
//! set them from I and J with [`TrackerConfig::with_hypotheses`] (a mechanism that needs
//! several hypotheses is off at I = 1 or J = 1), which is how the tracker used to decide them
//! itself. I = J = 1 with every switch on is to become the fair single-hypothesis baseline.
use crate::association::AssociationConfig;
use crate::calibrate::CalibrationConfig;
use crate::predict::MotionConfig;
use crate::solver::SolverConfig;
use crate::visibility::VisibilityModel;

/// Everything that shapes the tracker.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackerConfig {
    /// I: state hypotheses kept per frame. Setting it directly leaves the switches alone; see
    /// [`TrackerConfig::with_hypotheses`].
    pub states: usize,
    /// J: association hypotheses tried per state (and at least two in the relabelling of the
    /// chosen path). Setting it directly leaves the switches alone.
    pub hypotheses: usize,
    /// L: the fixed lag of the online output (frames): frame k − L is committed as frame k
    /// arrives.
    pub lag: usize,
    /// Branching margin (nats): a hypothesis tries its j-th association only when that costs
    /// (−log-likelihood at the prediction) at most this much more than its best, so J adapts
    /// to the ambiguity — one association when the next is e^−margin as likely or less.
    /// Infinite: always the J best (the paper).
    pub branch_margin: f64,
    /// Solve an association proposed by several hypotheses whose predictions agree (as
    /// [`crate::mht`]'s selection would merge their candidates) only once, from the one whose
    /// path and association score best, instead of solving each and merging after.
    pub collapse_duplicates: bool,
    /// Longest frame period (s) at which the studio pruning runs — the branching margin, the
    /// collapsed duplicates, the sequential suspicion and the wide gates only when something
    /// is amiss ([`TrackerConfig::at_frame_period`]). At 10 ms a frame the prediction is within
    /// millimetres and the pruning only leaves out work; at 40–80 ms it misses by centimetres,
    /// and the pruning cost the generalisation suite 1–6 points of detection accuracy at
    /// 12.5 fps (docs/speed.md). 0 turns the pruning off, ∞ on at any rate.
    pub pruning_max_period_s: f64,
    /// λ_FA and the χ² gate of the association.
    pub association: AssociationConfig,
    /// The pose solver: σ (px, which also forms Σ = σ² I in the association), iterations and
    /// tolerances. Its `visibility` is the tracker's own business (the second solve) and is
    /// normally `None`.
    pub solver: SolverConfig,
    /// λ_D and the soft visibility (blur width, own-part skip, floor) of the likelihood.
    pub visibility: VisibilityModel,
    /// The prediction's process noise, and whether the prior and the prediction covariance are
    /// used.
    pub motion: MotionConfig,
    /// Solve the I best candidates of each frame again with the likelihood's visibility terms
    /// (paper: reprojection alone), so they are scored at the pose their association describes.
    pub visibility_solve: bool,
    /// Relabel each frame of the chosen path between its neighbours on the path where that
    /// explains it better (two-sided smoothing, [`crate::mht`]'s `smooth`). It revises a frame
    /// in the light of the next; [`TrackerConfig::with_hypotheses`] turns it off at I = 1, the
    /// tracker that commits each frame once.
    pub smoothing: bool,
    /// The mechanisms that find a lost subject, limb or facing again, and their margins.
    pub recovery: RecoveryConfig,
    /// Fitting the subject's shape (stature, segments, marker placement) while tracking.
    pub shape: ShapeConfig,
}

impl Default for TrackerConfig {
    /// I = 8, J = 4, L = 10, every group's default and every switch on.
    fn default() -> Self {
        TrackerConfig::with_hypotheses(8, 4)
    }
}

impl TrackerConfig {
    /// The default configuration with I = `states` and J = `hypotheses`, the switches set from
    /// them as the tracker used to decide them itself: with one association per state (J = 1)
    /// no wide-gate re-association and no limb re-acquisition; with one state (I = 1) no
    /// other-facing slot and no smoothing. Everything else on.
    pub fn with_hypotheses(states: usize, hypotheses: usize) -> TrackerConfig {
        let mut cfg = TrackerConfig {
            states,
            hypotheses,
            lag: 10,
            branch_margin: 10.0,
            collapse_duplicates: true,
            // 50 fps and faster.
            pruning_max_period_s: 0.02,
            association: AssociationConfig::default(),
            solver: SolverConfig::default(),
            visibility: VisibilityModel::default(),
            motion: MotionConfig::default(),
            visibility_solve: true,
            smoothing: true,
            recovery: RecoveryConfig::default(),
            shape: ShapeConfig::default(),
        };
        cfg.set_hypotheses(states, hypotheses);
        cfg
    }

    /// The configuration a sequence at `fps` is tracked with: as it is when the frame period
    /// is at most [`TrackerConfig::pruning_max_period_s`]; otherwise without the studio
    /// pruning — every hypothesis tries its J best associations, each is solved, a limb is
    /// suspect when a marker is missing in any camera expecting it (or an unexplained detection
    /// lies in its reach) two frames running, and the wide gates run every frame.
    pub fn at_frame_period(mut self, fps: f64) -> TrackerConfig {
        if 1.0 / fps > self.pruning_max_period_s {
            self.branch_margin = f64::INFINITY;
            self.collapse_duplicates = false;
            self.recovery.sequential_suspicion = false;
            self.recovery.wide_when_amiss = false;
        }
        self
    }

    /// Sets I and J and the switches that depend on them (see
    /// [`TrackerConfig::with_hypotheses`]); the rest of the configuration stays.
    pub fn set_hypotheses(&mut self, states: usize, hypotheses: usize) {
        self.states = states;
        self.hypotheses = hypotheses;
        let several_states = states > 1;
        let several_associations = hypotheses > 1;
        self.recovery.wide_reassociation = several_associations;
        self.recovery.limb_reacquisition = several_associations;
        self.recovery.other_facing_slot = several_states;
        // With one state a periodic fresh start would replace the path on one frame's
        // evidence; the trellis is what weighs it.
        self.recovery.birth_every_s = if several_states { 1.0 } else { f64::INFINITY };
        self.smoothing = several_states;
    }
}

/// The recovery mechanisms — each with its own switch — and the margins (in nats of path
/// log-probability, or seconds) that decide when they act and what their candidates pay.
/// With every switch on at I = J = 1 this is to become the fair single-hypothesis baseline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecoveryConfig {
    /// The best hypothesis also proposes a wide-gate re-association each frame (association and
    /// solving alternated with shrinking spreads from its prediction), so a limb that drifted
    /// out of its gates can find its detections again.
    pub wide_reassociation: bool,
    /// Limbs that the best candidate leaves suspect (by [`RecoveryConfig::suspect_nats`] of
    /// evidence that a marker is lost) are re-seeded and refined on their own, paying
    /// [`RecoveryConfig::limb_jump_cost`].
    pub limb_reacquisition: bool,
    /// When the best path leaves more detections unexplained than false alarms account for,
    /// [`RecoveryConfig::partial_s`] running, its best candidate is re-seeded (as it is,
    /// and with the joints in the A-pose) and refined with wide gates.
    pub limb_refresh: bool,
    /// After a loss (the best path explained too little for [`RecoveryConfig::lost_s`],
    /// or [`RecoveryConfig::max_refreshes`] limb refreshes did not help) the subject is looked
    /// for afresh, as at start-up, competing with the paths that lost it.
    pub reinitialise: bool,
    /// One of the I slots stays with the best candidate facing more than 90° away from the
    /// leader, should none of the kept ones, so the reading facing backwards (which fits a
    /// symmetric marker set almost as well) is not crowded out before the motion decides. It
    /// takes a slot from the kept ones: at I = 1 it would replace the leader.
    pub other_facing_slot: bool,
    /// What a fresh start pays against the best path (nats).
    pub birth_cost: f64,
    /// While tracking, a fresh start also competes every this many seconds (∞: only after a
    /// loss), so that a wrong but complete reading — facing backwards, limbs swapped, the
    /// wrong depth — which explains as many detections as the right one and so never counts
    /// as lost, is replaced once a fresh start explains the data better.
    pub birth_every_s: f64,
    /// Frame period (s) from which the fresh start competes every frame instead: at 80 ms a
    /// frame a dancer's limb moves a decimetre between frames (the motion model's one-frame
    /// joint spread is 60 rad/s² · dt²/2 = 0.19 rad, against 0.05 at 40 ms), the prediction
    /// loses the subject far more often and a start-up per frame is affordable
    /// (docs/experiments.md: at 12.5 fps the 2-camera random rigs' worst run 0.86 → 0.94; at
    /// 25 fps a start every frame or two bought nothing and tripled the cost).
    pub birth_every_frame_from_s: f64,
    /// What a refreshed candidate pays against its parent's path (nats).
    pub refresh_cost: f64,
    /// −log of the probability that a limb leaves the Gaussian motion model in a frame: what a
    /// re-acquired limb pays on top of the motion prior of the rest of the body (nats).
    pub limb_jump_cost: f64,
    /// How far behind the leader (nats) the best candidate facing the other way may be and
    /// still take the other-facing slot.
    pub other_facing_margin: f64,
    /// How long (s) the best path must explain too little before the subject counts as lost
    /// (rounded up to whole frames, at least one).
    pub lost_s: f64,
    /// How long (s) a frame must run with too many unexplained detections before a limb
    /// refresh (whole frames, at least one).
    pub partial_s: f64,
    /// Suspicion as a sequential test (the per-marker CUSUM below) rather than the trigger
    /// "a marker missing in any camera expecting it, or an unexplained detection in reach, two
    /// frames running" — which with P_D = 0.95 over a few hundred marker–camera pairs fires on
    /// nearly every limb every frame.
    pub sequential_suspicion: bool,
    /// Threshold (nats) of the per-marker CUSUM of the log-likelihood ratio "lost" against
    /// "tracked" (misses in the cameras expecting the marker, unexplained detections in its
    /// limb's reach) past which the limb is suspect and re-acquired: ln 1000, evidence a
    /// thousand to one.
    pub suspect_nats: f64,
    /// Shortest time (s) a marker's run of evidence must span before its limb is suspect (and
    /// never less than two frames): one bad frame is not a lost limb.
    pub suspect_min_s: f64,
    /// Run the wide-gate re-association only when the previous frame's best path left
    /// something amiss — a limb's run of surprise, or its unexplained detections as false
    /// alarms, past [`RecoveryConfig::suspect_nats`] — instead of every frame.
    pub wide_when_amiss: bool,
    /// Limb refreshes without the best path explaining its detections again before the subject
    /// counts as lost.
    pub max_refreshes: usize,
}

impl RecoveryConfig {
    /// Whole frames at `fps` that span `seconds` (at least one): durations are configured in
    /// seconds so that the tracker reacts as fast at 100 fps as at 12.5.
    pub fn frames(seconds: f64, fps: f64) -> usize {
        // The small allowance keeps 0.12 s × 25 fps at 3 frames despite rounding.
        ((seconds * fps - 1e-9).ceil() as usize).max(1)
    }
}

impl Default for RecoveryConfig {
    fn default() -> Self {
        RecoveryConfig {
            wide_reassociation: true,
            limb_reacquisition: true,
            limb_refresh: true,
            reinitialise: true,
            other_facing_slot: true,
            birth_cost: 20.0,
            birth_every_s: 1.0,
            birth_every_frame_from_s: 0.06,
            refresh_cost: 10.0,
            limb_jump_cost: 10.0,
            other_facing_margin: 100.0,
            // Three frames at the paper's 25 fps.
            lost_s: 0.12,
            partial_s: 0.12,
            sequential_suspicion: true,
            suspect_nats: 6.9,
            suspect_min_s: 0.02,
            wide_when_amiss: true,
            max_refreshes: 3,
        }
    }
}

/// Fitting the subject's shape while tracking: the overall scale at start-up, then the whole
/// shape (scale, segment lengths, marker offsets) to labelled frames of the best path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShapeConfig {
    /// Fit the shape at all (off: the nominal model is taken as exact, as the paper does).
    pub enabled: bool,
    /// Fit the overall scale at the first start-up.
    pub startup_scale: bool,
    /// Seconds between the committed frames kept for the fit.
    pub sample_interval_s: f64,
    /// Frames kept before the first fit of the whole shape (then again at twice and four
    /// times as many).
    pub first_fit_samples: usize,
    /// Fewest labelled detections of a frame worth keeping (and of a start for its scale).
    pub min_detections: usize,
    /// Smallest share of a frame's detections its labels must explain to be kept.
    pub min_explained: f64,
    /// Std (m) of a marker's place that the nominal model leaves before the first fit (skin
    /// offsets and segment errors of a few percent): it widens the association's gates and
    /// the likelihood's spread until the shape is known.
    pub uncalibrated_sd_m: f64,
    /// The same after a fit of the whole shape (what a fitted rigid body cannot follow: skin
    /// and marker wobble).
    pub calibrated_sd_m: f64,
    /// The fit itself: the prior on how far people are from the model, robustness, rounds.
    pub fit: CalibrationConfig,
}

impl Default for ShapeConfig {
    fn default() -> Self {
        ShapeConfig {
            enabled: true,
            startup_scale: true,
            sample_interval_s: 0.1,
            first_fit_samples: 12,
            min_detections: 8,
            min_explained: 0.6,
            uncalibrated_sd_m: 0.015,
            calibrated_sd_m: 0.003,
            fit: CalibrationConfig::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The studio pruning stays at 50 fps and faster and goes below (20 ms is the default
    /// limit); at ∞ it stays at any rate, at 0 it goes at every rate; nothing else changes.
    #[test]
    fn pruning_follows_the_frame_period() {
        let pruned = |c: &TrackerConfig| {
            (
                c.branch_margin.is_finite(),
                c.collapse_duplicates,
                c.recovery.sequential_suspicion,
                c.recovery.wide_when_amiss,
            )
        };
        let d = TrackerConfig::default();
        assert_eq!(pruned(&d), (true, true, true, true));
        for (fps, on) in [
            (200.0, true),
            (100.0, true),
            (50.0, true),
            (49.0, false),
            (25.0, false),
            (12.5, false),
        ] {
            let c = d.clone().at_frame_period(fps);
            assert_eq!(pruned(&c), (on, on, on, on), "{fps} fps");
            assert_eq!(
                (c.states, c.hypotheses, c.recovery.birth_cost),
                (8, 4, d.recovery.birth_cost)
            );
        }
        let always = TrackerConfig {
            pruning_max_period_s: f64::INFINITY,
            ..d.clone()
        };
        assert_eq!(pruned(&always.at_frame_period(1.0)), (true, true, true, true));
        let never = TrackerConfig {
            pruning_max_period_s: 0.0,
            ..d
        };
        assert_eq!(pruned(&never.at_frame_period(1000.0)), (false, false, false, false));
    }

    /// The switches follow I and J exactly as the tracker's old implicit tests did
    /// (`hypotheses > 1`: wide re-association, limb re-acquisition; `states > 1`: the
    /// other-facing slot, smoothing), for any I and J; the rest is the default.
    #[test]
    fn switches_follow_i_and_j_as_the_old_implicit_tests() {
        for i in 0..4 {
            for j in 0..4 {
                let c = TrackerConfig::with_hypotheses(i, j);
                assert_eq!((c.states, c.hypotheses), (i, j));
                assert_eq!(c.recovery.wide_reassociation, j > 1, "I = {i}, J = {j}");
                assert_eq!(c.recovery.limb_reacquisition, j > 1);
                assert_eq!(c.recovery.other_facing_slot, i > 1);
                assert_eq!(c.smoothing, i > 1);
                assert!(c.recovery.limb_refresh && c.recovery.reinitialise && c.visibility_solve);
                assert!(c.motion.prior && c.motion.prediction_covariance);
                let mut d = TrackerConfig::default();
                d.set_hypotheses(i, j);
                assert_eq!(c, d);
            }
        }
        let d = TrackerConfig::default();
        assert_eq!((d.states, d.hypotheses, d.lag), (8, 4, 10));
        // With several hypotheses every switch is on.
        assert_eq!(d.recovery, RecoveryConfig::default());
        assert!(d.smoothing);
    }
}
