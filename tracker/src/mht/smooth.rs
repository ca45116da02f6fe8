//! Two-sided relabelling of the chosen path. The forward MHT decides frame k from frames up
//! to k (and keeps alternatives for a while), but once a path is chosen its neighbours pin
//! frame k's pose far better than the prediction did: the midpoint of frames k − 1 and k + 1
//! is off by only a·dt²/2. Each frame of the path is re-examined under that two-sided prior
//! — one step of coordinate ascent on the path's posterior — and takes a different
//! association only if it explains the frame better there. Most frames are left alone after
//! a cheap check that the neighbours' midpoint already agrees with the frame's labels.
use super::{Node, Spread, Tracker};
use crate::association::{best_associations, CameraAssociation};
use crate::solver::{PoseSolver, Prior};
use nalgebra::Point2;

/// Image distance (px) within which the midpoint's projection of a marker should find the
/// detection the frame gave it.
const AGREE_PX: f64 = 5.0;
/// Association spread (m) around the midpoint.
const MID_SPREAD: f64 = 0.02;

impl Tracker {
    /// The path of the current best hypothesis: per frame, the index of its node.
    pub(super) fn path_indices(&self) -> Vec<usize> {
        let mut out = vec![0; self.history.len()];
        let mut idx = 0;
        for k in (0..self.history.len()).rev() {
            let i = idx.min(self.history[k].len() - 1);
            out[k] = i;
            idx = self.history[k][i].parent.unwrap_or(0);
        }
        out
    }

    /// Frame `k`'s node re-examined between the poses of its neighbours on the path: a new
    /// (pose, association) when one explains the frame better under the two-sided prior.
    pub(super) fn relabel(
        &self,
        solver: &mut PoseSolver,
        k: usize,
        node: &Node,
        before: &[f64],
        after: &[f64],
    ) -> Option<(Vec<f64>, Vec<CameraAssociation>)> {
        let s = &self.subject;
        node.qpos.as_ref()?;
        let frame = &self.frames[k];
        let mut d = vec![0.0; s.nv];
        s.difference(before, after, &mut d);
        d.iter_mut().for_each(|v| *v *= 0.5);
        let mut mid = before.to_vec();
        s.integrate(&mut mid, &d);
        if self.agrees(solver, frame, &mid, &node.assoc) {
            return None;
        }
        let preds = self.predict_cameras(solver, &mid, Spread::Isotropic(MID_SPREAD));
        let mut assocs: Vec<Vec<CameraAssociation>> =
            best_associations(&preds, frame, &self.areas, &self.assoc_cfg, self.cfg.hypotheses.max(2))
                .into_iter()
                .map(|a| a.cameras)
                .collect();
        if !assocs.contains(&node.assoc) {
            assocs.push(node.assoc.clone());
        }
        let prior = Prior::diagonal(mid.clone(), &self.prediction_std());
        let mut best: Option<(f64, Vec<f64>, usize)> = None;
        for (i, a) in assocs.iter().enumerate() {
            let obs = Self::observations(frame, a);
            let sol = solver.solve(s, &self.rig.cameras, &obs, Some(&prior), &mid, &self.solver_cfg);
            let mut d = vec![0.0; s.nv];
            s.difference(&mid, &sol.qpos, &mut d);
            let score = self.log_likelihood(solver, &sol.qpos, frame, a) - prior.cost(&d);
            if best.as_ref().is_none_or(|b| score > b.0) {
                best = Some((score, sol.qpos, i));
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
                    own < AGREE_PX && !closer(&dets[*q], own)
                }
                (None, Some(u)) => !dets.iter().zip(&taken).any(|(z, &t)| !t && (z - u).norm() < AGREE_PX),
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
        let idx = t.path_indices();
        let node = |k: usize| t.history[k][idx[k]].clone();
        let (before, after) = (node(1).qpos.unwrap(), node(3).qpos.unwrap());
        let right = node(2);
        let mut solver = t.pool.get(&t.subject);
        assert!(t.relabel(&mut solver, 2, &right, &before, &after).is_none());
        // Swap the wrist's and the elbow's detections in camera 0.
        let names = &t.subject.marker_names;
        let (w, e) = (
            names.iter().position(|m| m == "LWRA").unwrap(),
            names.iter().position(|m| m == "LELB").unwrap(),
        );
        let mut wrong = right.clone();
        wrong.assoc[0].swap(w, e);
        assert!(wrong.assoc[0][w].is_some() && wrong.assoc[0][w] != right.assoc[0][w]);
        let (_, fixed) = t
            .relabel(&mut solver, 2, &wrong, &before, &after)
            .expect("the swap should be undone");
        assert_eq!(fixed, right.assoc);
    }
}
