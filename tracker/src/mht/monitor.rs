//! The loss and suspect monitor: after each frame, whether the best path still explains the
//! detections. Three counters decide recovery — frames running in which it explained too
//! little (the subject was lost: re-initialise), frames running in which it left more
//! detections unexplained than false alarms account for (a limb was lost: refresh it), and
//! refreshes that did not help (lost after all) — and per limb, the frames running the best
//! path left it suspect (re-acquire it on the second).
use super::reacquire::LimbCheck;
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
    /// Per limb, the consecutive frames the best path left it suspect.
    suspect: Vec<usize>,
    /// Frames since the last fresh start.
    since_start: usize,
    lost_frames: usize,
    partial_frames: usize,
    birth_frames: usize,
    max_refreshes: usize,
}

impl Monitor {
    /// A monitor for a sequence at `fps` frames per second.
    pub(super) fn new(cfg: &RecoveryConfig, fps: f64) -> Monitor {
        Monitor {
            poor: 0,
            partial: 0,
            refreshes: 0,
            suspect: Vec::new(),
            since_start: 0,
            lost_frames: RecoveryConfig::frames(cfg.lost_s, fps),
            partial_frames: RecoveryConfig::frames(cfg.partial_s, fps),
            birth_frames: if cfg.birth_every_s.is_finite() {
                RecoveryConfig::frames(cfg.birth_every_s, fps)
            } else {
                usize::MAX
            },
            max_refreshes: cfg.max_refreshes,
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
        let partial = (total - assigned) as f64 >= expected_fa + PARTIAL_EXCESS;
        self.partial = if partial { self.partial + 1 } else { 0 };
        if !partial {
            self.refreshes = 0;
        }
    }

    /// Counts, per limb, the consecutive frames the best path left it suspect (`None`: the
    /// best path has no pose, and nothing is suspect).
    pub(super) fn suspects(&mut self, checks: Option<&[LimbCheck]>) {
        let Some(checks) = checks else {
            self.suspect.clear();
            return;
        };
        self.suspect.resize(checks.len(), 0);
        for (n, c) in self.suspect.iter_mut().zip(checks) {
            *n = if c.suspect { *n + 1 } else { 0 };
        }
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

    /// Whether limb `l` was suspect on the previous frame's best path.
    pub(super) fn was_suspect(&self, l: usize) -> bool {
        self.suspect.get(l).copied().unwrap_or(0) >= 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(suspect: bool) -> LimbCheck {
        LimbCheck {
            suspect,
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

    /// A periodic fresh start falls due every `birth_every_s` (25 frames at 25 fps, 13 at
    /// 12.5), counted from the last start of either kind; it leaves the loss counters running,
    /// a start after a loss resets them; ∞ never falls due.
    #[test]
    fn periodic_births_fall_due_each_second_and_leave_the_loss_counters() {
        let cfg = RecoveryConfig::default();
        for (fps, due) in [(25.0, 25), (12.5, 13)] {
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
        let mut m = Monitor::new(&never, 25.0);
        (0..10_000).for_each(|_| m.explained(30, 30, 2.0));
        assert!(!m.wants_birth());
    }

    /// Suspect counters run per limb and reset when the limb is fine or the pose is gone.
    #[test]
    fn suspects_count_frames_running_per_limb() {
        let mut m = Monitor::new(&RecoveryConfig::default(), 25.0);
        assert!(!m.was_suspect(0));
        m.suspects(Some(&[check(true), check(false)]));
        assert!(m.was_suspect(0) && !m.was_suspect(1));
        m.suspects(Some(&[check(true), check(true)]));
        assert_eq!(m.suspect, vec![2, 1]);
        m.suspects(Some(&[check(false), check(true)]));
        assert_eq!(m.suspect, vec![0, 2]);
        m.suspects(None);
        assert!(!m.was_suspect(1) && m.suspect.is_empty());
    }
}
