//! The loss and suspect monitor: after each frame, whether the best path still explains the
//! detections. Three counters decide recovery — frames running in which it explained too
//! little (the subject was lost: re-initialise), frames running in which it left more
//! detections unexplained than false alarms account for (a limb was lost: refresh it), and
//! refreshes that did not help (lost after all) — and per marker, a CUSUM of the best path's
//! evidence that it is lost (the limb checks' log-likelihood ratios, nats): a limb is suspect
//! once one of its markers' sums passes [`RecoveryConfig::suspect_nats`] in a run of at least
//! [`RecoveryConfig::suspect_min_s`] seconds (and a second frame).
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
    lost_frames: usize,
    partial_frames: usize,
    max_refreshes: usize,
    suspect_nats: f64,
    /// Fewest frames a suspect run spans (from `suspect_min_s`, at least two).
    suspect_frames: usize,
    /// −ln of the chance (nats) of as many unexplained detections as the last frame left,
    /// were they all false alarms.
    unexplained_nats: f64,
}

impl Monitor {
    /// The monitor of a sequence at `dt` seconds per frame.
    pub(super) fn new(cfg: &RecoveryConfig, dt: f64) -> Monitor {
        Monitor {
            poor: 0,
            partial: 0,
            refreshes: 0,
            suspect: Vec::new(),
            lost_frames: cfg.lost_frames,
            partial_frames: cfg.partial_frames,
            max_refreshes: cfg.max_refreshes,
            suspect_nats: cfg.suspect_nats,
            // A frame stands for dt; the tolerance keeps 0.02 s at 100 fps two frames.
            suspect_frames: ((cfg.suspect_min_s / dt - 1e-6).ceil() as usize).max(2),
            unexplained_nats: 0.0,
        }
    }

    /// Counts a frame in which the best path assigned `assigned` of `total` detections, with
    /// `expected_fa` false alarms expected over all cameras.
    pub(super) fn explained(&mut self, total: usize, assigned: usize, expected_fa: f64) {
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
            return;
        };
        self.suspect.resize(checks.len(), Vec::new());
        for (runs, c) in self.suspect.iter_mut().zip(checks) {
            runs.resize(c.evidence.len(), (0.0, 0));
            for (run, e) in runs.iter_mut().zip(&c.evidence) {
                *run = next(*run, *e);
            }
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
    }

    /// Whether limb `l` is suspect given its `check` on this frame: for one of its markers
    /// the CUSUM was already running, and with this frame's evidence it passes the threshold
    /// in a run long enough.
    pub(super) fn is_suspect(&self, l: usize, check: &LimbCheck) -> bool {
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

    /// A scripted run (two cameras, one false alarm each expected, 30 detections a frame):
    /// three poor frames make the subject lost; three partial ones ask for a refresh, three
    /// refreshes without recovery make it lost; a well-explained frame resets both.
    #[test]
    fn counters_follow_a_scripted_sequence() {
        let cfg = RecoveryConfig::default();
        let mut m = Monitor::new(&cfg, 0.01);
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
        let mut m = Monitor::new(&cfg, 0.01);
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
        let mut m = Monitor::new(&cfg, 0.01);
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
        let mut m = Monitor::new(&cfg, 0.04);
        m.suspects(Some(&[check(&[7.0])]));
        assert!(m.is_suspect(0, &check(&[0.1])));
    }
}
