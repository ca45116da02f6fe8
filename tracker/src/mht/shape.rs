//! The subject's shape, fitted while tracking ([`crate::calibrate`] does the fit): a real
//! performer is a few percent taller or shorter than the nominal model, with segments and
//! marker placement of their own, and at σ ≈ 1 px that alone can cost most of the labels.
//!
//! Two moments:
//!
//! * **start-up**: the first fresh start's best candidate gives one labelled frame, from which
//!   the overall scale is fitted with the pose (lengths and markers held); the start-up is run
//!   again with the scaled body, a few times while the scale still moves;
//! * **while tracking**: the committed frames of the best path (frame k − L as frame k
//!   arrives, when it explains most of its detections) are kept every `sample_interval_s`, and
//!   at `first_fit_samples`, twice and four times that many the whole shape (scale, segments,
//!   marker offsets) is fitted to them.
//!
//! After a fit the tracker's body is rebuilt; the hypotheses keep their poses (the next solve
//! adapts them), and the calibrated body is what the results are written with.
use crate::calibrate::{calibrate, excess_spread, fit_shape, BodyShape, Sample, ShapeFitResult};
use crate::config::ShapeConfig;
use crate::solver::Observation;
use rayon::prelude::*;
use trellis_model::{Rig, Subject};

/// Fits of the whole shape made while tracking (at `first_fit_samples`, twice and four times).
const FITS: usize = 3;

/// The shape estimate and the labelled frames it is fitted to.
pub(crate) struct ShapeFit {
    cfg: ShapeConfig,
    nominal: Subject,
    shape: BodyShape,
    samples: Vec<Sample>,
    /// Frames between samples.
    every: usize,
    /// The frame of the last sample.
    last: Option<usize>,
    /// Fits done while tracking.
    fits: usize,
    /// Whether the start-up scale was fitted.
    started: bool,
}

impl ShapeFit {
    pub(crate) fn new(cfg: ShapeConfig, nominal: Subject, fps: f64) -> ShapeFit {
        ShapeFit {
            every: ((cfg.sample_interval_s * fps).round() as usize).max(1),
            shape: BodyShape::nominal(&nominal),
            nominal,
            cfg,
            samples: Vec::new(),
            last: None,
            fits: 0,
            started: false,
        }
    }

    /// The current estimate.
    pub(crate) fn shape(&self) -> &BodyShape {
        &self.shape
    }

    /// The nominal model the shape is relative to.
    pub(crate) fn nominal(&self) -> &Subject {
        &self.nominal
    }

    /// Fits of the whole shape made so far.
    pub(crate) fn fits(&self) -> usize {
        self.fits
    }

    /// The fitted shape for `summary.json`: `current` is the body tracked now (its stature is
    /// reported), `spread_m` what it still leaves of the markers' places.
    pub(crate) fn report(&self, current: &Subject, spread_m: f64) -> trellis_model::result::SubjectReport {
        let nominal = &self.nominal;
        let shape = &self.shape;
        let body = |b: usize| {
            nominal
                .model
                .id_to_name(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, b)
                .map_or_else(|| format!("body{b}"), str::to_string)
        };
        trellis_model::result::SubjectReport {
            scale: shape.scale,
            stature_m: crate::calibrate::standing_height(current),
            model_stature_m: crate::calibrate::standing_height(nominal),
            segments: shape
                .segments
                .iter()
                .enumerate()
                .filter(|(_, g)| **g != 0.0)
                .map(|(b, g)| (body(b), *g))
                .collect(),
            marker_offsets_mm: nominal
                .marker_names
                .iter()
                .zip(&shape.offsets)
                .map(|(n, o)| (n.clone(), 1e3 * o.norm()))
                .collect(),
            fits: self.fits(),
            model_spread_mm: 1e3 * spread_m,
        }
    }

    /// Whether the shape will not change again (off, or every fit made).
    pub(super) fn settled(&self) -> bool {
        !self.cfg.enabled || self.fits >= FITS
    }

    /// Whether the start-up scale should still be fitted.
    pub(crate) fn wants_startup(&self) -> bool {
        self.cfg.enabled && self.cfg.startup_scale && !self.started
    }

    /// The scale fitted to one labelled frame (pose `qpos`, detections `obs`), lengths and
    /// markers held at the current estimate; `None` when the frame has too few detections.
    pub(crate) fn startup_scale(&self, rig: &Rig, qpos: &[f64], obs: Vec<Observation>) -> Option<BodyShape> {
        if obs.len() < self.cfg.min_detections {
            return None;
        }
        let held = self.cfg.fit.scale_only();
        let mut one = [Sample {
            qpos: qpos.to_vec(),
            obs,
        }];
        Some(calibrate(&self.nominal, rig, &mut one, &self.shape, &held))
    }

    /// How far (m) the body model `subject` is off at one labelled frame (pose `qpos`,
    /// detections `obs`) beyond the detection noise, within the configured bounds.
    pub(crate) fn spread_at(&self, subject: &Subject, rig: &Rig, qpos: &[f64], obs: Vec<Observation>) -> f64 {
        let one = [Sample {
            qpos: qpos.to_vec(),
            obs,
        }];
        let s = excess_spread(subject, rig, &one, self.cfg.fit.sigma_px, subject.nv);
        s.clamp(self.cfg.calibrated_sd_m, self.cfg.uncalibrated_sd_m)
    }

    /// Takes `shape` as the estimate (after the start-up search).
    pub(crate) fn set(&mut self, shape: BodyShape) {
        self.shape = shape;
    }

    /// The start-up search is over.
    pub(crate) fn started(&mut self) {
        self.started = true;
    }

    /// Offers committed frame `k` (its pose and labelled detections, and how many detections
    /// it had, and `current`, the body tracked now); when a fit was due, returns the subject
    /// rebuilt (`None` when the body already fits: no shape beat it) and the spread (m) the
    /// body still leaves.
    pub(crate) fn offer(
        &mut self,
        rig: &Rig,
        current: &Subject,
        k: usize,
        qpos: &[f64],
        obs: Vec<Observation>,
        detections: usize,
    ) -> Option<(Option<Subject>, f64)> {
        if !self.cfg.enabled || self.fits >= FITS {
            return None;
        }
        if self.last.is_some_and(|l| k < l + self.every) {
            return None;
        }
        // Frames that explain few of their detections are poor evidence of the body.
        if obs.len() < self.cfg.min_detections || (obs.len() as f64) < self.cfg.min_explained * detections as f64 {
            return None;
        }
        self.last = Some(k);
        self.samples.push(Sample {
            qpos: qpos.to_vec(),
            obs,
        });
        let due = self.cfg.first_fit_samples << self.fits;
        if self.samples.len() < due {
            return None;
        }
        self.fits += 1;
        // Nested shapes — the scale, then the segments, then the markers — each kept only
        // when it explains the frames better than fitting noise would (a likelihood-ratio
        // test): an exact body keeps its shape, a taller one gets its scale.
        let mut best: Option<(ShapeFitResult, Vec<Sample>)> = None;
        let mut scale_only = None;
        // The three fits are independent: made side by side, compared in order.
        let fits: Vec<(ShapeFitResult, Vec<Sample>)> =
            [self.cfg.fit.scale_only(), self.cfg.fit.without_markers(), self.cfg.fit]
                .into_par_iter()
                .map(|cfg| {
                    let mut trial = self.samples.clone();
                    let fit = fit_shape(&self.nominal, rig, &mut trial, &self.shape, &cfg);
                    (fit, trial)
                })
                .collect();
        for (fit, trial) in fits {
            if fit.beats(best.as_ref().map(|b| &b.0)) {
                best = Some((fit, trial));
            } else if scale_only.is_none() {
                scale_only = Some(trial);
            }
        }
        // The body already fits: extra parameters would only fit the noise. What it leaves is
        // measured on the frames' poses as the scale fit solved them (least squares, so that
        // each pose took its nv dofs from the residuals; the tracker's own poses lean on the
        // motion prior and would read as a worse body).
        let Some((fit, samples)) = best else {
            let solved = scale_only.unwrap_or_else(|| self.samples.clone());
            let dof = solved.len() * current.nv + 1;
            let left = excess_spread(current, rig, &solved, self.cfg.fit.sigma_px, dof);
            return Some((None, left.clamp(self.cfg.calibrated_sd_m, self.cfg.uncalibrated_sd_m)));
        };
        self.samples = samples;
        self.shape = fit.shape.clone();
        let subject = self.shape.compiled(&self.nominal);
        let dof = self.samples.len() * subject.nv + fit.parameters;
        let left = excess_spread(&subject, rig, &self.samples, self.cfg.fit.sigma_px, dof);
        // What the fit leaves, and how well it knows the markers.
        let spread = left.hypot(fit.marker_sd_m);
        Some((
            Some(subject),
            spread.clamp(self.cfg.calibrated_sd_m, self.cfg.uncalibrated_sd_m),
        ))
    }
}
