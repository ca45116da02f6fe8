//! The performer's calibration, as a commercial pipeline's range-of-motion trial gives it, but
//! automatic: the labeller's own labelled frames are the trial. The fit itself is the MHT's
//! ([`crate::mht::shape::ShapeFit`] over [`crate::calibrate`]); the 3D labeller feeds it.
//!
//! * **start-up**: the first start-up is run with the body scaled to 0.9, 1 and 1.1 of the
//!   nominal model; from the best, the labelled frame gives a fit of the scale (lengths and
//!   markers held) and start-up runs again with it while the scale still moves. The nominal
//!   scale stands unless another explains the frame's points better by more than a fitted
//!   parameter of noise would (a likelihood-ratio test in nats of the labelling).
//! * **while tracking**: every labelled frame is offered to the fit, which keeps one every
//!   `sample_interval_s` and fits the whole shape (scale, segments, marker offsets, each
//!   kept by its nested likelihood-ratio test) at 12, 24 and 48 frames kept.
//!
//! After each fit the labeller's body is rebuilt from the nominal MJCF; the state keeps its
//! pose, which the next solve adapts.
use super::label::Labelling;
use super::{Fit, Labeller3d};
use crate::calibrate::BodyShape;
use crate::limbs::limbs;
use crate::reconstruct::Point3d;
use crate::solver::SolverPool;
use nalgebra::Point2;
use trellis_model::subject::Subject;

/// Scales of the current estimate tried at the first start-up: people differ from the model
/// by about that much.
const STARTUP_SCALES: [f64; 3] = [0.9, 1.0, 1.1];
/// Half the 99.9% point of χ² with one degree of freedom (nats): what another scale must gain
/// on the start-up frame over the current one to replace it.
const SCALE_TEST_NATS: f64 = 5.4;
/// Refits of the start-up scale at most, and the change (relative) below which it has settled.
const SCALE_REFITS: usize = 3;
const SCALE_SETTLED: f64 = 0.003;

impl Labeller3d {
    /// Rebuilds everything that depends on the body (same joints and markers).
    pub(super) fn set_subject(&mut self, subject: Subject) {
        self.twin = super::boot::twins(&subject);
        self.limbs = limbs(&subject);
        self.subject = subject;
        // Pooled solvers hold MuJoCo data of the old body.
        self.pool = SolverPool::default();
    }

    /// Log-likelihood (nats, up to a constant shared by every body on the same points) of a
    /// labelling: its cost is twice the negative log-likelihood.
    fn log_likelihood(labelling: &Labelling) -> f64 {
        -0.5 * labelling.cost
    }

    /// The first start-up with the scale search (see the module doc): the subject found with
    /// the body kept, or `None` (the body left as it was) when no scale explains the frame.
    pub(super) fn startup_shape(&mut self, frame: &[Vec<Point2<f64>>], points: &[Point3d]) -> Option<Fit> {
        let base = self.shape.shape().clone();
        let nominal = self.shape.nominal().clone();
        let mut tried: Vec<(f64, BodyShape, Fit)> = Vec::new();
        let try_shape = |this: &mut Labeller3d, shape: BodyShape, tried: &mut Vec<(f64, BodyShape, Fit)>| {
            this.set_subject(shape.apply(&nominal));
            if let Some(f) = this
                .boot(frame, points)
                .filter(|f| this.explains(&f.labelling, points.len()))
            {
                tried.push((Self::log_likelihood(&f.labelling), shape, f));
            }
        };
        for f in STARTUP_SCALES {
            let shape = BodyShape {
                scale: base.scale * f,
                ..base.clone()
            };
            try_shape(self, shape, &mut tried);
        }
        for _ in 0..SCALE_REFITS {
            let Some((_, shape, fit)) = tried.iter().max_by(|a, b| a.0.total_cmp(&b.0)) else {
                break;
            };
            let (shape, obs) = (shape.clone(), Self::observations(points, frame, &fit.labelling));
            let q = fit.qpos.clone();
            self.shape.set(shape);
            let Some(next) = self.shape.startup_scale(&self.rig, &q, obs) else {
                break;
            };
            if tried
                .iter()
                .any(|t| (next.scale / t.1.scale - 1.0).abs() < SCALE_SETTLED)
            {
                break;
            }
            try_shape(self, next, &mut tried);
        }
        let incumbent = tried.iter().find(|t| t.1 == base).map(|t| t.0);
        let best = tried.iter().map(|t| t.0).fold(f64::NEG_INFINITY, f64::max);
        if let Some(i) = incumbent.filter(|&i| best - i < SCALE_TEST_NATS) {
            tried.retain(|t| t.0 == i);
        }
        let Some((_, keep, fit)) = tried.into_iter().max_by(|a, b| a.0.total_cmp(&b.0)) else {
            self.shape.set(base.clone());
            self.set_subject(base.apply(&nominal));
            return None;
        };
        self.shape.set(keep.clone());
        self.set_subject(keep.compiled(&nominal));
        let obs = Self::observations(points, frame, &fit.labelling);
        self.spread_m = self.shape.spread_at(&self.subject, &self.rig, &fit.qpos, obs);
        self.shape.started();
        Some(fit)
    }

    /// Offers labelled frame `k` (its detections `frame`, points and fit) to the shape fit,
    /// and takes the rebuilt body when a fit was made. The detections a frame could have
    /// labelled are those its points joined (a marker one camera alone sees has no point).
    pub(super) fn offer_to_shape(&mut self, k: usize, frame: &[Vec<Point2<f64>>], points: &[Point3d], fit: &Fit) {
        let obs = Self::observations(points, frame, &fit.labelling);
        let detections = points.iter().map(|p| p.rays.len()).sum();
        if let Some((subject, spread)) = self
            .shape
            .offer(&self.rig, &self.subject, k, &fit.qpos, obs, detections)
        {
            if let Some(subject) = subject {
                self.set_subject(subject);
            }
            self.spread_m = spread;
        }
    }

    /// The fitted shape for `summary.json`; `None` when the shape fit is off.
    pub fn subject_report(&self) -> Option<trellis_model::result::SubjectReport> {
        self.cfg
            .shape
            .enabled
            .then(|| self.shape.report(&self.subject, self.spread_m))
    }

    /// The shape fitted to the subject so far, relative to the nominal model.
    pub fn body_shape(&self) -> &BodyShape {
        self.shape.shape()
    }

    /// The nominal model the labeller was given.
    pub fn nominal_subject(&self) -> &Subject {
        self.shape.nominal()
    }
}
