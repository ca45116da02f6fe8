//! Two-sided relabelling of the chosen path. The forward MHT decides frame k from frames up
//! to k (and keeps alternatives for a while), but once a path is chosen its neighbours pin
//! frame k's pose far better than the prediction did: the midpoint of frames k − 1 and k + 1
//! is off by only a·dt²/2. Each frame of the path is re-examined under that two-sided prior
//! — one step of coordinate ascent on the path's posterior — and takes a different
//! association only if it explains the frame better there. Most frames are left alone after
//! a cheap check that the neighbours' midpoint already agrees with the frame's labels.
//! Switched by [`crate::TrackerConfig::smoothing`].
use super::expected::Spread;
use super::scoring::prior_cost;
use super::trellis::Node;
use super::{observations, Context, Tracker};
use crate::association::{best_associations, CameraAssociation};
use crate::solver::{PoseSolver, Prior};
use nalgebra::Point2;
use rayon::prelude::*;
use trellis_model::FrameResult;

/// Image distance, in detection-noise σ, within which the midpoint's projection of a marker
/// should find the detection the frame gave it (5 px at the paper's σ = 1 px).
const AGREE_SIGMAS: f64 = 5.0;
/// Association spread (m) around the midpoint.
const MID_SPREAD: f64 = 0.02;
/// Fewest associations tried around the midpoint (J if more).
const MIN_ASSOCIATIONS: usize = 2;

/// What frame k's relabelling depends on besides its detections: the body (its generation and
/// spread), the node's pose and labels, and its neighbours' poses on the path (absent where
/// the frame is not smoothed). Equal keys give equal results, so a frame is relabelled once whether it
/// is the fixed-lag output's, decided in the window, or read with the best path.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct RelabelKey {
    body: (usize, u64),
    before: Option<Vec<f64>>,
    node: Option<Vec<f64>>,
    assoc: Vec<CameraAssociation>,
    after: Option<Vec<f64>>,
}

impl Tracker {
    /// The [`RelabelKey`] of frame `k` on the path `idx`.
    pub(super) fn relabel_key(&self, k: usize, idx: &dyn Fn(usize) -> usize) -> RelabelKey {
        let node = &self.trellis.frame(k)[idx(k)];
        let smoothed = self.ctx.cfg.smoothing && k > 0 && k + 1 < self.trellis.len();
        let pose = |f: usize| smoothed.then(|| self.trellis.frame(f)[idx(f)].qpos.clone()).flatten();
        RelabelKey {
            body: (self.subject_generation, self.ctx.body_sd_m.to_bits()),
            before: pose(k.wrapping_sub(1)),
            node: node.qpos.clone(),
            assoc: node.assoc.clone(),
            after: pose(k + 1),
        }
    }

    /// [`Tracker::smoothed`], with its [`RelabelKey`]: taken from an earlier relabelling of
    /// the frame (for the fixed-lag output, or deciding it) made with the same key.
    pub(super) fn smoothed_again(
        &self,
        solver: &mut PoseSolver,
        k: usize,
        idx: &dyn Fn(usize) -> usize,
    ) -> (RelabelKey, FrameResult) {
        let key = self.relabel_key(k, idx);
        match self.relabelled.get(&k) {
            Some((known, r)) if *known == key => (key, r.clone()),
            _ => {
                let r = self.smoothed(solver, k, idx);
                (key, r)
            }
        }
    }

    /// Frame `k` of the path `idx` (node indices, by frame), relabelled between its
    /// neighbours on the path where that explains it better (with smoothing on).
    pub(super) fn smoothed(&self, solver: &mut PoseSolver, k: usize, idx: &dyn Fn(usize) -> usize) -> FrameResult {
        let node = &self.trellis.frame(k)[idx(k)];
        let pose = |f: usize| self.trellis.frame(f)[idx(f)].qpos.as_deref();
        if self.ctx.cfg.smoothing && k > 0 && k + 1 < self.trellis.len() {
            if let (Some(b), Some(a)) = (pose(k - 1), pose(k + 1)) {
                if let Some((q, assoc)) = self.ctx.relabel(solver, self.input.frame(k), node, b, a) {
                    return FrameResult {
                        qpos: Some(q),
                        labels: self.input.labels_of(&assoc, k),
                    };
                }
            }
        }
        FrameResult {
            qpos: node.qpos.clone(),
            labels: self.input.labels_of(&node.assoc, k),
        }
    }
}

impl Context {
    /// A node of the frame with detections `frame` re-examined between the poses of its
    /// neighbours on the path: a new (pose, association) when one explains the frame better
    /// under the two-sided prior.
    pub(super) fn relabel(
        &self,
        solver: &mut PoseSolver,
        frame: &[Vec<Point2<f64>>],
        node: &Node,
        before: &[f64],
        after: &[f64],
    ) -> Option<(Vec<f64>, Vec<CameraAssociation>)> {
        let s = &self.subject;
        node.qpos.as_ref()?;
        let mut d = vec![0.0; s.nv];
        s.difference(before, after, &mut d);
        d.iter_mut().for_each(|v| *v *= 0.5);
        let mut mid = before.to_vec();
        s.integrate(&mut mid, &d);
        if self.agrees(solver, frame, &mid, &node.assoc) {
            return None;
        }
        let preds = self.predict_cameras(solver, &mid, Spread::Isotropic(MID_SPREAD));
        let mut assocs: Vec<Vec<CameraAssociation>> = best_associations(
            &preds,
            frame,
            &self.areas,
            &self.cfg.association,
            self.cfg.hypotheses.max(MIN_ASSOCIATIONS),
        )
        .into_iter()
        .map(|a| a.cameras)
        .collect();
        if !assocs.contains(&node.assoc) {
            assocs.push(node.assoc.clone());
        }
        let prior = Prior::diagonal(mid.clone(), self.noise.std());
        // The candidates' solves are independent: spread over the cores (this stage runs
        // between frames, when nothing else does).
        let solved: Vec<(f64, Vec<f64>)> = assocs
            .par_iter()
            .map_init(
                || self.pool.get(s),
                |solver, a| {
                    let obs = observations(frame, a);
                    let sol = solver.solve(s, &self.rig.cameras, &obs, Some(&prior), &mid, &self.cfg.solver);
                    let cost = prior_cost(s, &prior, &sol.qpos, &[]);
                    (self.log_likelihood(solver, &sol.qpos, frame, a) - cost, sol.qpos)
                },
            )
            .collect();
        // The first of the best, as a loop in order would keep it.
        let mut best: Option<(f64, Vec<f64>, usize)> = None;
        for (i, (score, q)) in solved.into_iter().enumerate() {
            if best.as_ref().is_none_or(|b| score > b.0) {
                best = Some((score, q, i));
            }
        }
        let (_, q, i) = best?;
        (assocs[i] != node.assoc).then(|| (q, assocs.swap_remove(i)))
    }

    /// Does every marker's projection at `qpos` find the detection `assoc` gave it, with no
    /// marker `assoc` left out projecting nearer to it, and no unexplained detection sitting
    /// on a marker left out?
    fn agrees(
        &self,
        solver: &mut PoseSolver,
        frame: &[Vec<Point2<f64>>],
        qpos: &[f64],
        assoc: &[CameraAssociation],
    ) -> bool {
        let markers = crate::solver::markers_at(&self.subject, &mut solver.data, qpos);
        let agree_px = AGREE_SIGMAS * self.cfg.solver.sigma_px;
        self.rig.cameras.iter().zip(frame).zip(assoc).all(|((cam, dets), a)| {
            let mut taken = vec![false; dets.len()];
            a.iter().flatten().for_each(|&q| taken[q] = true);
            let uv: Vec<Option<Point2<f64>>> = markers.iter().map(|x| cam.project(x)).collect();
            // Markers left out that project nearer to a detection than its own marker does.
            let closer = |z: &Point2<f64>, own: f64| {
                a.iter()
                    .zip(&uv)
                    .any(|(d, u)| d.is_none() && u.is_some_and(|u| (z - u).norm() < own))
            };
            a.iter().zip(&uv).all(|(d, u)| match (d, u) {
                (_, None) => d.is_none(),
                (Some(q), Some(u)) => {
                    let own = (dets[*q] - u).norm();
                    own < agree_px && !closer(&dets[*q], own)
                }
                (None, Some(u)) => !dets.iter().zip(&taken).any(|(z, &t)| !t && (z - u).norm() < agree_px),
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::mht::testutil::{standing, tracked};

    #[test]
    fn a_swapped_label_between_right_neighbours_is_put_back_and_a_right_frame_left_alone() {
        let t = tracked(&standing().1, 5);
        let idx = t.trellis.best_path_indices();
        let node = |k: usize| t.trellis.frame(k)[idx[k]].clone();
        let (before, after) = (node(1).qpos.unwrap(), node(3).qpos.unwrap());
        let right = node(2);
        let ctx = &t.ctx;
        let frame = t.input.frame(2);
        let mut solver = ctx.pool.get(&ctx.subject);
        assert!(ctx.relabel(&mut solver, frame, &right, &before, &after).is_none());
        // Swap the wrist's and the elbow's detections in camera 0.
        let names = &ctx.subject.marker_names;
        let (w, e) = (
            names.iter().position(|m| m == "LWRA").unwrap(),
            names.iter().position(|m| m == "LELB").unwrap(),
        );
        let mut wrong = right.clone();
        wrong.assoc[0].swap(w, e);
        assert!(wrong.assoc[0][w].is_some() && wrong.assoc[0][w] != right.assoc[0][w]);
        let (_, fixed) = ctx
            .relabel(&mut solver, frame, &wrong, &before, &after)
            .expect("the swap should be undone");
        assert_eq!(fixed, right.assoc);
    }
}
