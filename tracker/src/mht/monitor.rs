//! The loss and suspect monitor: after each frame, whether the best path still explains the
//! detections. Three counters decide recovery — frames running in which it explained too
//! little (the subject was lost: re-initialise), frames running in which it left more
//! detections unexplained than false alarms account for (a limb was lost: refresh it), and
//! refreshes that did not help (lost after all) — and per marker, a CUSUM of the best path's
//! evidence that it is lost (the limb checks' log-likelihood ratios, nats): a limb is suspect
//! once one of its markers' sums passes [`RecoveryConfig::suspect_nats`] in a run of at least
//! [`RecoveryConfig::suspect_min_s`] seconds (and a second frame). Without
//! [`RecoveryConfig::sequential_suspicion`] a limb is suspect when its check's trigger fired
//! on the previous frame's best path and fires again.
use super::reacquire::{poisson_at_least, LimbCheck};
use crate::config::RecoveryConfig;

/// The best path "explains too little" only in a frame with clearly more detections than
/// false alarms make: more than this many times the expected false alarms …
const POOR_FA_FACTOR: f64 = 2.0;
/// … plus this many detections …
const POOR_MIN_EXTRA: f64 = 3.0;
/// … when it assigns fewer than this fraction of them.
const POOR_FRACTION: f64 = 0.3;
/// Unexplained detections beyond the expected false alarms that make a frame "partial".
const PARTIAL_EXCESS: f64 = 2.0;

/// The monitor's counters, and the thresholds (from [`RecoveryConfig`]) they are held to.
#[derive(Clone, Debug)]
pub(super) struct Monitor {
    /// Consecutive frames in which the best path explained too little.
    poor: usize,
    /// Consecutive frames in which it left more detections unexplained than false alarms
    /// account for (a limb was lost).
    partial: usize,
    /// Limb refreshes since the best path last explained its detections.
    refreshes: usize,
    /// Per limb, per marker: the CUSUM S = max(0, S + ratio) and the frames of its current
    /// run above 0.
    suspect: Vec<Vec<(f64, usize)>>,
    /// Per limb, the consecutive frames the trigger fired (without the sequential test).
    flagged: Vec<usize>,
    sequential: bool,
    /// Frames since the last fresh start.
    since_start: usize,
    lost_frames: usize,
    partial_frames: usize,
    birth_frames: usize,
    max_refreshes: usize,
    suspect_nats: f64,
    /// Fewest frames a suspect run spans (from `suspect_min_s`, at least two).
    suspect_frames: usize,
    /// −ln of the chance (nats) of as many unexplained detections as the last frame left,
    /// were they all false alarms.
    unexplained_nats: f64,
}

impl Monitor {
    /// A monitor for a sequence at `fps` frames per second.
    pub(super) fn new(cfg: &RecoveryConfig, fps: f64) -> Monitor {
        Monitor {
            poor: 0,
            partial: 0,
            refreshes: 0,
            suspect: Vec::new(),
            flagged: Vec::new(),
            sequential: cfg.sequential_suspicion,
            since_start: 0,
            lost_frames: RecoveryConfig::frames(cfg.lost_s, fps),
            partial_frames: RecoveryConfig::frames(cfg.partial_s, fps),
            birth_frames: if !cfg.birth_every_s.is_finite() {
                usize::MAX
            } else if 1.0 / fps >= cfg.birth_every_frame_from_s {
                1
            } else {
                RecoveryConfig::frames(cfg.birth_every_s, fps)
            },
            max_refreshes: cfg.max_refreshes,
            suspect_nats: cfg.suspect_nats,
            suspect_frames: RecoveryConfig::frames(cfg.suspect_min_s, fps).max(2),
            unexplained_nats: 0.0,
        }
    }

    /// Counts a frame in which the best path assigned `assigned` of `total` detections, with
    /// `expected_fa` false alarms expected over all cameras.
    pub(super) fn explained(&mut self, total: usize, assigned: usize, expected_fa: f64) {
        self.since_start = self.since_start.saturating_add(1);
        let poor = total as f64 > POOR_FA_FACTOR * expected_fa + POOR_MIN_EXTRA
            && (assigned as f64) < POOR_FRACTION * total as f64;
        self.poor = if poor { self.poor + 1 } else { 0 };
        // Two more unexplained detections than false alarms usually make, three frames running.
        let unexplained = total - assigned;
        self.unexplained_nats = -poisson_at_least(expected_fa, unexplained).ln();
        let partial = unexplained as f64 >= expected_fa + PARTIAL_EXCESS;
        self.partial = if partial { self.partial + 1 } else { 0 };
        if !partial {
            self.refreshes = 0;
        }
    }

    /// Runs, per marker, the CUSUM of the best path's limb checks (`None`: the best path has
    /// no pose, and nothing is suspect).
    pub(super) fn suspects(&mut self, checks: Option<&[LimbCheck]>) {
        let Some(checks) = checks else {
            self.suspect.clear();
            self.flagged.clear();
            return;
        };
        self.flagged.resize(checks.len(), 0);
        for (n, c) in self.flagged.iter_mut().zip(checks) {
            *n = if c.suspect { *n + 1 } else { 0 };
        }
        self.suspect.resize(checks.len(), Vec::new());
        for (runs, c) in self.suspect.iter_mut().zip(checks) {
            runs.resize(c.evidence.len(), (0.0, 0));
            for (run, e) in runs.iter_mut().zip(&c.evidence) {
                *run = next(*run, *e);
            }
        }
    }

    /// Whether the last frame counted was explained: no more unexplained detections than
    /// false alarms make, nor too few assigned (see [`Monitor::explained`]).
    pub(super) fn explained_last(&self) -> bool {
        self.partial == 0 && self.poor == 0
    }

    /// Whether the best path still explains the frames (it has not explained too little for
    /// `lost_frames` running).
    pub(super) fn explaining(&self) -> bool {
        self.poor < self.lost_frames
    }

    /// Whether a limb looks lost while the subject is not: time for a refresh.
    pub(super) fn wants_refresh(&self) -> bool {
        self.partial >= self.partial_frames && self.explaining()
    }

    /// Whether the subject is lost: it explained too little for too long, or refreshing its
    /// limbs did not help.
    pub(super) fn lost(&self) -> bool {
        !self.explaining() || self.refreshes >= self.max_refreshes
    }

    /// A refresh was made.
    pub(super) fn refreshed(&mut self) {
        self.partial = 0;
        self.refreshes += 1;
    }

    /// The subject was looked for afresh.
    pub(super) fn restarted(&mut self) {
        self.poor = 0;
        self.refreshes = 0;
        self.since_start = 0;
    }

    /// A periodic fresh start was made (the loss counters run on).
    pub(super) fn born(&mut self) {
        self.since_start = 0;
    }

    /// Whether a periodic fresh start is due ([`RecoveryConfig::birth_every_s`]).
    pub(super) fn wants_birth(&self) -> bool {
        self.since_start >= self.birth_frames
    }

    /// Whether limb `l` is suspect given its `check` on this frame: for one of its markers
    /// the CUSUM was already running, and with this frame's evidence it passes the threshold
    /// in a run long enough (without the sequential test: the trigger fires on this frame and
    /// fired on the previous one).
    pub(super) fn is_suspect(&self, l: usize, check: &LimbCheck) -> bool {
        if !self.sequential {
            return check.suspect && self.flagged.get(l).is_some_and(|&n| n >= 1);
        }
        let Some(runs) = self.suspect.get(l) else {
            return false;
        };
        runs.iter().zip(&check.evidence).any(|(&run, &e)| {
            let (s, frames) = next(run, e);
            run.1 >= 1 && frames >= self.suspect_frames && s >= self.suspect_nats
        })
    }

    /// Whether the last frame's best path left something amiss: more unexplained detections
    /// than false alarms make but once in e^suspect_nats frames, or a marker whose CUSUM is
    /// past `suspect_nats` (however short its run).
    pub(super) fn anything_amiss(&self) -> bool {
        self.unexplained_nats >= self.suspect_nats || self.suspect.iter().flatten().any(|r| r.0 >= self.suspect_nats)
    }
}

/// One CUSUM step: the sum and its run's frames after evidence `e` (nats).
fn next((s, frames): (f64, usize), e: f64) -> (f64, usize) {
    let s = (s + e).max(0.0);
    (s, if s > 0.0 { frames + 1 } else { 0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(evidence: &[f64]) -> LimbCheck {
        LimbCheck {
            evidence: evidence.to_vec(),
            ..LimbCheck::default()
        }
    }

    /// Durations become whole frames: 0.12 s is 3 frames at 25 fps, 2 at 12.5 (1.5 rounded
    /// up), 12 at 100; never none.
    #[test]
    fn durations_round_up_to_whole_frames() {
        assert_eq!(RecoveryConfig::frames(0.12, 25.0), 3);
        assert_eq!(RecoveryConfig::frames(0.12, 12.5), 2);
        assert_eq!(RecoveryConfig::frames(0.12, 100.0), 12);
        assert_eq!(RecoveryConfig::frames(0.001, 25.0), 1);
    }

    /// A scripted run at 25 fps (two cameras, one false alarm each expected, 30 detections a frame):
    /// three poor frames make the subject lost; three partial ones ask for a refresh, three
    /// refreshes without recovery make it lost; a well-explained frame resets both.
    #[test]
    fn counters_follow_a_scripted_sequence() {
        let cfg = RecoveryConfig::default();
        let mut m = Monitor::new(&cfg, 25.0);
        let fa = 2.0;
        // Poor: fewer than 30% of 30 assigned (8 of 30); with few detections never poor.
        m.explained(30, 8, fa);
        m.explained(30, 8, fa);
        assert!(m.explaining() && !m.lost());
        m.explained(30, 8, fa);
        assert!(!m.explaining() && m.lost());
        assert!(!m.wants_refresh(), "partial too, but the subject is lost: no refresh");
        m.restarted();
        assert!(!m.lost());
        m.explained(6, 0, fa);
        m.explained(6, 0, fa);
        m.explained(6, 0, fa);
        assert!(m.explaining(), "6 detections ≤ 2·2 + 3: too few to call poor");
        // Partial: 4 unexplained ≥ 2 + 2 — three running ask for a refresh.
        let mut m = Monitor::new(&cfg, 25.0);
        for refresh in 1..=3 {
            m.explained(30, 26, fa);
            m.explained(30, 26, fa);
            assert!(!m.wants_refresh());
            m.explained(30, 26, fa);
            assert!(m.wants_refresh(), "refresh {refresh}");
            m.refreshed();
            assert!(!m.wants_refresh());
            assert_eq!(m.lost(), refresh == 3);
        }
        // A frame explained again (3 unexplained < 4) ends the spell of refreshes.
        m.explained(30, 27, fa);
        assert!(!m.lost() && !m.wants_refresh());
    }

    /// A periodic fresh start falls due every `birth_every_s` (25 frames at 25 fps, 20 at 20
    /// fps), and every frame from a frame period of `birth_every_frame_from_s` (60 ms: 12.5 and
    /// 10 fps), counted from the last start of either kind; it leaves the loss counters
    /// running, a start after a loss resets them; ∞ never falls due.
    #[test]
    fn periodic_births_fall_due_each_second_and_leave_the_loss_counters() {
        let cfg = RecoveryConfig::default();
        for (fps, due) in [(25.0, 25), (20.0, 20), (12.5, 1), (10.0, 1)] {
            let mut m = Monitor::new(&cfg, fps);
            for k in 1..=due {
                assert!(!m.wants_birth(), "{fps} fps: due after {k} frames?");
                m.explained(30, 30, 2.0);
            }
            assert!(m.wants_birth(), "{fps} fps: not due after {due} frames");
            m.born();
            assert!(!m.wants_birth());
        }
        let mut m = Monitor::new(&cfg, 25.0);
        m.explained(30, 8, 2.0);
        m.explained(30, 8, 2.0);
        m.born();
        m.explained(30, 8, 2.0);
        assert!(m.lost(), "a periodic start reset the loss counter");
        m.restarted();
        assert!(!m.lost());
        let never = RecoveryConfig {
            birth_every_s: f64::INFINITY,
            ..cfg
        };
        for fps in [25.0, 12.5] {
            let mut m = Monitor::new(&never, fps);
            (0..10_000).for_each(|_| m.explained(30, 30, 2.0));
            assert!(!m.wants_birth());
        }
    }

    /// A frame is explained when it leaves fewer than false alarms + 2 detections unexplained
    /// and assigns enough of them; one that does not, or a poor one, is not.
    #[test]
    fn the_last_frame_explained_or_not() {
        let mut m = Monitor::new(&RecoveryConfig::default(), 25.0);
        m.explained(30, 27, 2.0);
        assert!(m.explained_last(), "3 unexplained < 2 + 2");
        m.explained(30, 26, 2.0);
        assert!(!m.explained_last(), "4 unexplained ≥ 2 + 2");
        m.explained(30, 29, 2.0);
        assert!(m.explained_last());
        m.explained(30, 5, 2.0);
        assert!(!m.explained_last(), "a poor frame");
    }

    /// The CUSUM runs per marker (evidence for "lost" adds, against takes away, never
    /// below 0) and resets with the pose gone; a limb is suspect only when one marker's sum
    /// was running before this frame, its run spans `suspect_min_s` and the sum passes
    /// `suspect_nats`; "amiss" once any sum is past it or the unexplained detections are as
    /// unlikely as false alarms.
    #[test]
    fn cusum_per_marker_decides_suspects() {
        let cfg = RecoveryConfig {
            suspect_nats: 6.0,
            suspect_min_s: 0.03,
            ..RecoveryConfig::default()
        };
        // 100 fps: three frames span 0.03 s. Limb 0 has two markers, limb 1 one.
        let mut m = Monitor::new(&cfg, 100.0);
        m.suspects(Some(&[check(&[0.0, 0.0]), check(&[0.0])]));
        assert!(
            !m.is_suspect(0, &check(&[100.0, 0.0])),
            "never on a first frame of a run"
        );
        m.suspects(Some(&[check(&[100.0, -3.0]), check(&[2.0])]));
        assert!(!m.is_suspect(0, &check(&[1.0, 0.0])), "two frames span only 0.02 s");
        m.suspects(Some(&[check(&[1.0, 2.0]), check(&[3.0])]));
        assert_eq!(m.suspect[0], vec![(101.0, 2), (2.0, 1)]);
        assert!(m.is_suspect(0, &check(&[-90.0, 0.0])), "101 − 90 ≥ 6 in a third frame");
        assert!(!m.is_suspect(0, &check(&[-96.0, 3.0])), "marker 1: 2 + 3 < 6");
        assert!(m.is_suspect(1, &check(&[1.0])), "2 + 3 + 1 ≥ 6");
        assert!(!m.is_suspect(1, &check(&[0.5])));
        assert!(m.anything_amiss());
        m.suspects(Some(&[check(&[-200.0, -1.0]), check(&[-0.5])]));
        assert_eq!(m.suspect[0], vec![(0.0, 0), (1.0, 2)]);
        assert_eq!(m.suspect[1], vec![(4.5, 3)]);
        assert!(!m.anything_amiss(), "every sum below 6");
        // 30 detections, 2 false alarms expected: 6 unexplained are e^−4.1 rare, 8 e^−6.8.
        m.explained(30, 24, 2.0);
        assert!(!m.anything_amiss());
        m.explained(30, 22, 2.0);
        assert!(m.anything_amiss());
        m.suspects(None);
        assert!(!m.is_suspect(1, &check(&[100.0])) && m.suspect.is_empty());
        // 25 fps: 0.03 s is one frame, but a run needs two.
        let mut m = Monitor::new(&cfg, 25.0);
        m.suspects(Some(&[check(&[7.0])]));
        assert!(m.is_suspect(0, &check(&[0.1])));
    }

    /// Without the sequential test a limb is suspect when its trigger fires on this frame and
    /// fired on the previous one, whatever the evidence; the count resets when it does not
    /// fire, or the pose is gone.
    #[test]
    fn trigger_suspicion_needs_two_frames_running() {
        let cfg = RecoveryConfig {
            sequential_suspicion: false,
            ..RecoveryConfig::default()
        };
        let mut m = Monitor::new(&cfg, 25.0);
        let fired = |f: bool| LimbCheck {
            suspect: f,
            evidence: vec![-100.0],
            ..LimbCheck::default()
        };
        assert!(!m.is_suspect(0, &fired(true)), "a first frame");
        m.suspects(Some(&[fired(true), fired(false)]));
        assert!(m.is_suspect(0, &fired(true)) && !m.is_suspect(0, &fired(false)));
        assert!(!m.is_suspect(1, &fired(true)));
        m.suspects(Some(&[fired(false), fired(true)]));
        assert!(!m.is_suspect(0, &fired(true)) && m.is_suspect(1, &fired(true)));
        m.suspects(None);
        assert!(!m.is_suspect(1, &fired(true)));
    }
}
