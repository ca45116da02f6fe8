//! Start-up and re-labelling after loss: the skeleton fitted to the point cloud alone, like
//! an ICP with the skeleton. The subject is assumed near a standard pose (the A-pose, and
//! after a loss also the last pose solved), standing over the cloud's median, facing any way:
//! every heading in 30° steps is refined by alternating gated Hungarian labelling (with a
//! shrinking isotropic spread, so the first rounds reach far) and pose solves on the labelled
//! points' rays. The fit whose final, tight labelling costs least wins; its twin facing the
//! other way (its points relabelled left for right) gets its chance too, as a symmetric marker
//! set fits a body turned round nearly as well.
use super::label::{self, Labelling, Predicted};
use super::{Fit, Labeller3d};
use crate::reconstruct::Point3d;
use crate::solver::{Observation, PoseSolver, Prior};
use nalgebra::{Point2, Point3};
use rayon::prelude::*;
use trellis_model::subject::Subject;

/// Spreads (m) of the alternating labelling and solving.
const WIDE: [f64; 5] = [0.25, 0.12, 0.06, 0.03, 0.015];
/// Headings tried (evenly spaced).
const HEADINGS: usize = 12;
/// Std (rad) of the joints about the seed pose; the root is free.
const JOINT_STD: f64 = 0.3;

/// Which marker a reading facing backwards calls each marker: the one-to-one matching of the
/// A-pose's markers to their places with the body turned half round about the vertical that
/// moves them least (in squared distance), e.g. LSHO → RSHO.
pub(super) fn twins(subject: &Subject) -> Vec<usize> {
    let mut d = subject.data();
    subject.set_pose(&mut d, &subject.a_pose(0.0, 0.0, 0.0));
    let m = subject.markers(&d);
    let n = m.len();
    let costs = crate::assign::CostMatrix::from_fn(n, n, |i, j| {
        (m[j] - Point3::new(-m[i].x, -m[i].y, m[i].z)).norm_squared()
    });
    crate::assign::solve(&costs).map_or_else(|| (0..n).collect(), |s| s.assignment.row_to_col)
}

/// Heading of a pose about the vertical (rad), from its root quaternion (w, x, y, z at 3..7).
pub(super) fn heading(q: &[f64]) -> f64 {
    2.0 * q[6].atan2(q[3])
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

impl Labeller3d {
    /// The subject found in the cloud `points`, or `None` when there are too few points.
    pub(super) fn boot(&self, frame: &[Vec<Point2<f64>>], points: &[Point3d]) -> Option<Fit> {
        if points.len() < self.cfg.min_points {
            return None;
        }
        let s = &self.subject;
        let x = median(points.iter().map(|p| p.position.x).collect());
        let y = median(points.iter().map(|p| p.position.y).collect());
        let mut std = vec![JOINT_STD; s.nv];
        std[..6].iter_mut().for_each(|v| *v = f64::INFINITY);
        let recent = self.recent.as_deref();
        let kinds = if recent.is_some() { 2 } else { 1 };
        let fits: Vec<Fit> = (0..HEADINGS * kinds)
            .into_par_iter()
            .map_init(
                || self.pool.get(s),
                |solver, i| {
                    let h = (i % HEADINGS) as f64 * std::f64::consts::TAU / HEADINGS as f64;
                    let mut seed = s.a_pose(x, y, h);
                    if let (Some(r), true) = (recent, i >= HEADINGS) {
                        seed[7..].copy_from_slice(&r[7..]);
                    }
                    let prior = Prior::diagonal(seed.clone(), &std);
                    self.icp(solver, frame, points, seed, &prior, &WIDE)
                },
            )
            .collect();
        let best = Self::cheapest(fits)?;
        // The twin: the best fit's points relabelled by `twin`, solved from the A-pose turned
        // round, and refined like the others.
        let mut solver = self.pool.get(s);
        let obs: Vec<Observation> = Self::observations(points, frame, &best.labelling)
            .into_iter()
            .map(|o| Observation {
                marker: self.twin[o.marker],
                ..o
            })
            .collect();
        let seed = s.a_pose(x, y, heading(&best.qpos) + std::f64::consts::PI);
        let prior = Prior::diagonal(seed.clone(), &std);
        let turned = solver
            .solve(s, &self.rig.cameras, &obs, Some(&prior), &seed, &self.solver_cfg)
            .qpos;
        let prior = Prior::diagonal(turned.clone(), &std);
        let twin = self.icp(&mut solver, frame, points, turned, &prior, &WIDE[2..]);
        Self::cheapest(vec![best, twin])
    }

    /// The fit of least labelling cost (the first among equals).
    fn cheapest(fits: Vec<Fit>) -> Option<Fit> {
        fits.into_iter()
            .reduce(|a, b| if b.labelling.cost < a.labelling.cost { b } else { a })
    }

    /// Alternates labelling with isotropic spreads `radii` (m) and pose solves under `prior`,
    /// from `seed`; then labels tightly (the model's placement error alone) and solves once
    /// more if that changed the labels. The fit's cost is the tight labelling's.
    fn icp(
        &self,
        solver: &mut PoseSolver,
        frame: &[Vec<Point2<f64>>],
        points: &[Point3d],
        seed: Vec<f64>,
        prior: &Prior,
        radii: &[f64],
    ) -> Fit {
        let s = &self.subject;
        let (gate, model) = (self.cfg.gate_chi2, self.cfg.model_std_m);
        let mut q = seed;
        let mut info = prior.information().clone();
        let mut labelling = Labelling::none(s.n_markers(), gate);
        let markers_at = |solver: &mut PoseSolver, q: &[f64]| {
            s.set_pose(&mut solver.data, q);
            s.markers(&solver.data)
        };
        let tight = radii.len();
        for (round, &r) in radii.iter().chain(std::iter::once(&0.0)).enumerate() {
            let pred = Predicted::isotropic(markers_at(solver, &q), r);
            let lab = label::label(&pred, points, model, gate);
            if round == tight && lab.point_of == labelling.point_of {
                labelling = lab;
                break;
            }
            if lab.labelled() < self.cfg.min_points {
                labelling = lab;
                break;
            }
            let obs = Self::observations(points, frame, &lab);
            let sol = solver.solve(s, &self.rig.cameras, &obs, Some(prior), &q, &self.solver_cfg);
            q = sol.qpos;
            info = sol.information.unwrap_or(info);
            labelling = lab;
            if round == tight {
                // The cost of the labelling at the pose solved from it.
                let pred = Predicted::isotropic(markers_at(solver, &q), 0.0);
                labelling = label::label(&pred, points, model, gate);
            }
        }
        Fit {
            qpos: q,
            info,
            labelling,
        }
    }
}
