//! The sensor model estimated from the data while tracking: the detection noise σ, the
//! detection probability λ_D of a visible marker and the false-alarm rate λ_FA per
//! camera-frame. A real system is not told these (they vary with exposure, marker wear,
//! lighting, reflections), and a tracker that assumes σ = 1 px when the cameras deliver 0.4 px
//! gates too wide, and one that assumes it when they deliver 2 px loses markers out of its
//! gates.
//!
//! Each quantity is a conjugate posterior with a prior of a given weight (the values the user
//! gives, or the defaults), fed by the tracker's best hypothesis frame by frame and forgetting
//! exponentially with a time constant in seconds, so it follows slow changes and one bad
//! frame moves it little:
//!
//! * σ² from the whitened residuals of the labelled detections at the solved pose, corrected
//!   for the degrees of freedom the pose fit took (E Σ r² = σ² (2n − p) for n detections and a
//!   p-dof pose), as a scaled inverse-χ² posterior;
//! * λ_D from the marker–camera pairs the model expects to be seen (soft visibility near 1):
//!   a Beta posterior over detected / expected;
//! * λ_FA from the detections the best hypothesis leaves unexplained: a Gamma posterior over
//!   counts per camera-frame.

/// The three numbers of the sensor model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorModel {
    /// Detection noise σ (px), per image axis.
    pub sigma_px: f64,
    /// λ_D: probability that a visible marker is detected.
    pub detect_prob: f64,
    /// λ_FA: expected false alarms per camera-frame.
    pub false_alarms: f64,
}

/// How the estimate weighs its prior and forgets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorEstimateConfig {
    /// Time constant (s) of the exponential forgetting.
    pub memory_s: f64,
    /// Weight of the prior σ, in residual degrees of freedom.
    pub sigma_prior_dof: f64,
    /// Weight of the prior λ_D, in expected detections.
    pub detect_prior_count: f64,
    /// Weight of the prior λ_FA, in camera-frames.
    pub false_alarm_prior_frames: f64,
    /// Bounds of the estimates (a frame of garbage must not set σ to 50 px).
    pub sigma_range_px: [f64; 2],
    /// Bounds of λ_D.
    pub detect_range: [f64; 2],
    /// Bounds of λ_FA.
    pub false_alarm_range: [f64; 2],
}

impl Default for SensorEstimateConfig {
    fn default() -> Self {
        SensorEstimateConfig {
            memory_s: 10.0,
            sigma_prior_dof: 40.0,
            detect_prior_count: 40.0,
            false_alarm_prior_frames: 20.0,
            sigma_range_px: [0.05, 10.0],
            detect_range: [0.5, 0.999],
            false_alarm_range: [0.01, 50.0],
        }
    }
}

/// What one frame of the best hypothesis says about the sensor.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SensorEvidence {
    /// Squared image residuals (px²) of the labelled detections at the solved pose.
    pub residuals_sq_px: Vec<f64>,
    /// Degrees of freedom the pose fit took from those residuals (the pose's dof, at most
    /// the residuals' count).
    pub fitted_dof: usize,
    /// Marker–camera pairs the model expected to be seen (soft visibility ≥ 0.95)…
    pub expected: usize,
    /// …and how many of them were.
    pub detected: usize,
    /// Detections left unexplained, summed over the cameras…
    pub unexplained: usize,
    /// …and the number of cameras (camera-frames this evidence covers).
    pub cameras: usize,
}

/// The running estimate.
#[derive(Clone, Debug)]
pub struct SensorEstimator {
    prior: SensorModel,
    cfg: SensorEstimateConfig,
    /// Forgetting factor per frame.
    keep: f64,
    // Decayed sufficient statistics.
    sq_sum: f64,
    dof: f64,
    expected: f64,
    detected: f64,
    unexplained: f64,
    camera_frames: f64,
}

impl SensorEstimator {
    /// Starts at `prior` (the user's values or the defaults), for a sequence at `fps`.
    pub fn new(prior: SensorModel, fps: f64, cfg: SensorEstimateConfig) -> SensorEstimator {
        SensorEstimator {
            prior,
            cfg,
            keep: (-1.0 / (cfg.memory_s * fps)).exp(),
            sq_sum: 0.0,
            dof: 0.0,
            expected: 0.0,
            detected: 0.0,
            unexplained: 0.0,
            camera_frames: 0.0,
        }
    }

    /// Takes one frame's evidence.
    pub fn add(&mut self, e: &SensorEvidence) {
        let k = self.keep;
        let n = 2 * e.residuals_sq_px.len();
        self.sq_sum = k * self.sq_sum + e.residuals_sq_px.iter().sum::<f64>();
        self.dof = k * self.dof + n.saturating_sub(e.fitted_dof) as f64;
        self.expected = k * self.expected + e.expected as f64;
        self.detected = k * self.detected + e.detected.min(e.expected) as f64;
        self.unexplained = k * self.unexplained + e.unexplained as f64;
        self.camera_frames = k * self.camera_frames + e.cameras as f64;
    }

    /// The posterior means (σ as the root of σ²'s), within the configured bounds.
    pub fn current(&self) -> SensorModel {
        let c = &self.cfg;
        let p = &self.prior;
        let nu0 = c.sigma_prior_dof;
        let s2 = (nu0 * p.sigma_px * p.sigma_px + self.sq_sum) / (nu0 + self.dof);
        let a0 = c.detect_prior_count * p.detect_prob;
        let b0 = c.detect_prior_count * (1.0 - p.detect_prob);
        let pd = (a0 + self.detected) / (a0 + b0 + self.expected);
        let fa = (c.false_alarm_prior_frames * p.false_alarms + self.unexplained)
            / (c.false_alarm_prior_frames + self.camera_frames);
        SensorModel {
            sigma_px: s2.sqrt().clamp(c.sigma_range_px[0], c.sigma_range_px[1]),
            detect_prob: pd.clamp(c.detect_range[0], c.detect_range[1]),
            false_alarms: fa.clamp(c.false_alarm_range[0], c.false_alarm_range[1]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testrng::{normal, rng};

    fn poisson(lambda: f64, r: &mut impl FnMut() -> f64) -> usize {
        let (l, mut k, mut p) = ((-lambda).exp(), 0, 1.0);
        loop {
            p *= r();
            if p <= l {
                return k;
            }
            k += 1;
        }
    }

    /// A sensor unlike the prior (σ 0.4 px against 1, λ_D 0.85 against 0.95, λ_FA 3 against 1)
    /// observed for 10 s at 50 fps: the estimate lands within a few percent of the truth —
    /// including σ, whose residuals come from a fit that took 30 dof of 80 (uncorrected, the
    /// estimate would be 20% low).
    #[test]
    fn the_estimate_finds_a_sensor_unlike_its_prior() {
        let prior = SensorModel {
            sigma_px: 1.0,
            detect_prob: 0.95,
            false_alarms: 1.0,
        };
        let truth = SensorModel {
            sigma_px: 0.4,
            detect_prob: 0.85,
            false_alarms: 3.0,
        };
        let mut est = SensorEstimator::new(prior, 50.0, SensorEstimateConfig::default());
        let mut r = rng(5);
        let (n_obs, dof) = (40, 30);
        for _ in 0..500 {
            // A least-squares fit of `dof` parameters leaves residuals with 2n − dof degrees
            // of freedom: simulate that exactly by drawing 2n − dof normals and spreading them.
            let free: f64 = (0..2 * n_obs - dof).map(|_| normal(&mut r).powi(2)).sum::<f64>();
            let sq = truth.sigma_px * truth.sigma_px * free / n_obs as f64;
            let expected = 60;
            let detected = (0..expected).filter(|_| r() < truth.detect_prob).count();
            let unexplained: usize = (0..4).map(|_| poisson(truth.false_alarms, &mut r)).sum();
            est.add(&SensorEvidence {
                residuals_sq_px: vec![sq; n_obs],
                fitted_dof: dof,
                expected,
                detected,
                unexplained,
                cameras: 4,
            });
        }
        let got = est.current();
        assert!(
            (got.sigma_px / truth.sigma_px - 1.0).abs() < 0.05,
            "σ {:.3}",
            got.sigma_px
        );
        assert!(
            (got.detect_prob - truth.detect_prob).abs() < 0.02,
            "λ_D {:.3}",
            got.detect_prob
        );
        assert!(
            (got.false_alarms / truth.false_alarms - 1.0).abs() < 0.08,
            "λ_FA {:.3}",
            got.false_alarms
        );
    }

    /// With no evidence the prior stands; one frame of garbage moves σ only a little and never
    /// beyond the bounds.
    #[test]
    fn the_prior_holds_until_evidence_comes() {
        let prior = SensorModel {
            sigma_px: 1.0,
            detect_prob: 0.95,
            false_alarms: 1.0,
        };
        let mut est = SensorEstimator::new(prior, 25.0, SensorEstimateConfig::default());
        assert_eq!(est.current(), prior);
        est.add(&SensorEvidence {
            residuals_sq_px: vec![400.0; 5],
            fitted_dof: 0,
            expected: 0,
            detected: 0,
            unexplained: 0,
            cameras: 2,
        });
        let s = est.current().sigma_px;
        assert!(s > 1.0 && s < 10.0, "σ {s}");
    }
}
