//! Start-up and recovery of the whole subject or of its limbs: fresh paths found from one
//! frame's detections by alternating association (with shrinking isotropic spreads, so the
//! first rounds reach far) and pose solving. Start-up assumes the subject near the A-pose,
//! anywhere, facing any way, and also tries the best start's twin facing the other way; a
//! refresh re-seeds the best candidate when it leaves limbs unexplained.
use super::expected::Spread;
use super::scoring::posterior;
use super::select::{best_candidate, heading};
use super::{observations, Candidate, Context};
use crate::association::{best_associations, CameraAssociation};
use crate::solver::{Observation, PoseSolver, Prior};
use nalgebra::{DMatrix, Point2, Point3};
use rayon::prelude::*;
use std::f64::consts::{PI, TAU};
use trellis_model::subject::Subject;

/// Spreads (m) of the alternating association and solving that finds a lost subject or limb,
/// widest first.
pub(super) const WIDE: [f64; 5] = [0.25, 0.12, 0.06, 0.03, 0.015];
/// Headings tried at start-up (30° apart).
const HEADINGS: usize = 12;
/// Std (rad) of the start-up prior on the joints around the A-pose (the root is free).
const START_JOINT_STD: f64 = 0.3;
/// Shoulder abductions (degrees) of the standing poses a first start-up also seeds from, beside
/// the A-pose's 40°: arms hanging down, and the T-pose. People stand in any of them, and a
/// pose 0.6 rad from the seed is beyond the start-up prior's reach.
const OTHER_STANDING_ABDUCTIONS_DEG: [f64; 2] = [7.0, 90.0];
/// Stds of a refresh's prior around its seed: root position (m), root rotation (rad), joints
/// (rad).
const REFRESH_STD: [f64; 3] = [0.1, 0.2, 0.5];
/// Fewest observations worth a solve in the refinement (a root alone has six dofs; fewer
/// than four detections leave the pose to the prior anyway).
const MIN_OBSERVATIONS: usize = 4;

/// Which marker a reading facing backwards calls each marker: the one-to-one matching of the
/// A-pose's markers to their places with the body turned half round about the vertical that
/// moves them least (in squared distance), e.g. LSHO → RSHO and LTOE → RANK (and LANK → RTOE).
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

impl Context {
    /// Alternates association (with the spreads `spreads` given to `spread_of`) and pose
    /// solving under `prior`, from `seed`. Returns the pose, its association and the last
    /// information matrix (the prior's if no solve was made).
    pub(super) fn refine<'a>(
        &self,
        solver: &mut PoseSolver,
        frame: &[Vec<Point2<f64>>],
        seed: Vec<f64>,
        prior: &Prior,
        spreads: &[f64],
        spread_of: impl Fn(f64) -> Spread<'a>,
    ) -> (Vec<f64>, Vec<CameraAssociation>, Option<DMatrix<f64>>) {
        let s = &self.subject;
        let mut q = seed;
        let mut assoc = vec![vec![None; s.n_markers()]; frame.len()];
        let mut information = None;
        for &spread in spreads {
            let preds = self.predict_cameras(solver, &q, spread_of(spread));
            let Some(best) = best_associations(&preds, frame, &self.areas, &self.cfg.association, 1)
                .into_iter()
                .next()
            else {
                break;
            };
            assoc = best.cameras;
            let obs = observations(frame, &assoc);
            if obs.len() < MIN_OBSERVATIONS {
                break;
            }
            let sol = solver.solve(s, &self.rig.cameras, &obs, Some(prior), &q, &self.cfg.solver);
            q = sol.qpos;
            information = sol.information;
        }
        // Too few detections to solve even once: the pose stays the seed, known as well as the
        // prior says (not as badly as the information floor alone would say).
        let information = information.or_else(|| Some(prior.information().clone()));
        (q, assoc, information)
    }

    /// A fresh path from `seed`: wide-gate refinement under a diagonal prior of `std` around
    /// the seed, scored on this frame alone (plus `base`), with no velocity yet.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn start_from(
        &self,
        solver: &mut PoseSolver,
        frame: &[Vec<Point2<f64>>],
        seed: Vec<f64>,
        std: &[f64],
        base: f64,
        parent: Option<usize>,
        rank: (usize, usize),
    ) -> Candidate {
        let prior = Prior::diagonal(seed.clone(), std);
        let (q, assoc, information) = self.refine(solver, frame, seed, &prior, &WIDE, Spread::Isotropic);
        let ll = self.log_likelihood(solver, &q, frame, &assoc);
        let info = posterior(self.subject.nv, information, None);
        Candidate {
            qpos: q,
            info,
            velocity: None,
            assoc,
            log_prob: base + ll,
            parent,
            predicted: None,
            rank,
        }
    }

    /// Start-up and recovery without truth: the subject is assumed near the standard A-pose,
    /// anywhere, facing any way. Its centre is triangulated from the per-camera medians of the
    /// detections; every heading in 30° steps is refined by alternating association and pose
    /// solving with a shrinking prediction spread, in parallel (collected in heading order, so
    /// the result does not depend on the thread count); the distinct best become hypotheses.
    /// After a loss the joints of the `recent` pose (the best path's last) seed a second set of
    /// headings: a subject back in view a second later is nearer that pose than the A-pose.
    pub(super) fn initialise(
        &self,
        frame: &[Vec<Point2<f64>>],
        base: f64,
        parent: Option<usize>,
        recent: Option<&[f64]>,
    ) -> Vec<Candidate> {
        let s = &self.subject;
        let Some(centre) = crate::init::locate(s, &self.rig, frame) else {
            return Vec::new();
        };
        let mut std = vec![START_JOINT_STD; s.nv];
        std[..6].iter_mut().for_each(|v| *v = f64::INFINITY);
        // Seeds: the A-pose at every heading; after a loss the last pose's joints, else the
        // other standing poses, at every heading too.
        let shoulders: Vec<_> = ["l_shoulder_abd", "r_shoulder_abd"]
            .iter()
            .filter_map(|n| s.joint(n))
            .collect();
        let kinds = if recent.is_some() {
            2
        } else if shoulders.is_empty() {
            1
        } else {
            1 + OTHER_STANDING_ABDUCTIONS_DEG.len()
        };
        let mut fresh: Vec<Candidate> = (0..HEADINGS * kinds)
            .into_par_iter()
            .map_init(
                || self.pool.get(s),
                |solver, i| {
                    let heading = (i % HEADINGS) as f64 * TAU / HEADINGS as f64;
                    let mut seed = s.a_pose(centre.x, centre.y, heading);
                    let kind = i / HEADINGS;
                    match recent {
                        Some(r) if kind == 1 => seed[7..].copy_from_slice(&r[7..]),
                        None if kind >= 1 => {
                            let abd = OTHER_STANDING_ABDUCTIONS_DEG[kind - 1].to_radians();
                            for j in &shoulders {
                                seed[j.qpos] = abd.clamp(j.range[0], j.range[1]);
                            }
                        }
                        _ => {}
                    }
                    self.start_from(solver, frame, seed, &std, base, parent, (usize::MAX, i))
                },
            )
            .collect();
        // The best start's twin facing the other way: its detections relabelled by `twin` and
        // solved from the A-pose turned round. A pose far from the A-pose often converges only
        // to the reading facing backwards (a symmetric marker set fits it nearly as well); the
        // twin gives the right one its chance, and the motion then tells them apart.
        if let Some(best) = best_candidate(fresh.iter()) {
            let obs: Vec<Observation> = observations(frame, &best.assoc)
                .into_iter()
                .map(|o| Observation {
                    marker: self.twin[o.marker],
                    ..o
                })
                .collect();
            let seed = s.a_pose(centre.x, centre.y, heading(&best.qpos) + PI);
            let mut solver = self.pool.get(s);
            let prior = Prior::diagonal(seed.clone(), &std);
            let turned = solver
                .solve(s, &self.rig.cameras, &obs, Some(&prior), &seed, &self.cfg.solver)
                .qpos;
            let rank = (usize::MAX, HEADINGS * kinds);
            fresh.push(self.start_from(&mut solver, frame, turned, &std, base, parent, rank));
        }
        fresh
    }

    /// Recovery of lost limbs: when the best path leaves more detections unexplained than
    /// false alarms account for, the best candidate is re-seeded twice — as it is, and with
    /// its joints back in the A-pose — and refined with wide association gates, so limbs that
    /// drifted out of their gates can find their detections again.
    pub(super) fn refresh(&self, frame: &[Vec<Point2<f64>>], best: &Candidate, base: f64) -> Vec<Candidate> {
        let s = &self.subject;
        let mut std = vec![REFRESH_STD[2]; s.nv];
        std[..3].iter_mut().for_each(|v| *v = REFRESH_STD[0]);
        std[3..6].iter_mut().for_each(|v| *v = REFRESH_STD[1]);
        let (x, y) = (best.qpos[0], best.qpos[1]);
        let mut a_pose = s.a_pose(x, y, heading(&best.qpos));
        a_pose[..7].copy_from_slice(&best.qpos[..7]);
        [best.qpos.clone(), a_pose]
            .into_par_iter()
            .enumerate()
            .map_init(
                || self.pool.get(s),
                |solver, (i, seed)| self.start_from(solver, frame, seed, &std, base, best.parent, (usize::MAX - 1, i)),
            )
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mht::testutil::{standing, tracked};

    /// Turned round, the left toe stands where the right ankle was (and so on): the relabelling
    /// that the start-up's twin uses, derived from the A-pose alone.
    #[test]
    fn turning_round_maps_left_to_right_and_toes_to_ankles() {
        let s = Subject::humanoid("paper15").unwrap();
        let t = twins(&s);
        let name = |m: usize| s.marker_names[m].as_str();
        let id = |n: &str| s.marker_names.iter().position(|m| m == n).unwrap();
        for (a, b) in [
            ("HEAD", "HEAD"),
            ("LSHO", "RSHO"),
            ("LELB", "RELB"),
            ("LWRA", "RWRA"),
            ("LHIP", "RHIP"),
            ("LKNE", "RKNE"),
            ("LTOE", "RANK"),
            ("LANK", "RTOE"),
        ] {
            assert_eq!(name(t[id(a)]), b, "{a}");
            assert_eq!(name(t[id(b)]), a, "{b}");
        }
    }

    /// From nothing, start-up finds the standing subject: its best start labels every
    /// detection with its own marker (both cameras see all of them) and lands on the pose,
    /// and it offers the three standing poses at every heading and the twin (37 candidates,
    /// all fresh, with the given parent and base).
    #[test]
    fn start_up_finds_a_standing_subject_from_nothing() {
        let (q, frame) = standing();
        let t = tracked(&frame, 0);
        let ctx = &t.ctx;
        let fresh = ctx.initialise(&frame, -7.0, Some(3), None);
        assert_eq!(fresh.len(), HEADINGS * (1 + OTHER_STANDING_ABDUCTIONS_DEG.len()) + 1);
        assert!(fresh
            .iter()
            .all(|c| c.parent == Some(3) && c.velocity.is_none() && c.predicted.is_none()));
        let best = best_candidate(fresh.iter()).unwrap();
        let n = ctx.subject.n_markers();
        let right: Vec<CameraAssociation> = vec![(0..n).map(Some).collect(); 2];
        assert_eq!(best.assoc, right);
        let mut d = vec![0.0; ctx.subject.nv];
        ctx.subject.difference(&q, &best.qpos, &mut d);
        // Within 3° (0.05 rad) in every dof: the 15 markers leave a twist or two weakly fixed,
        // where the start seeded from another standing pose may settle 2° off.
        assert!(d.iter().all(|v| v.abs() < 0.05), "{d:?}");
        // The score is the base plus the frame's likelihood at the pose.
        let mut solver = ctx.pool.get(&ctx.subject);
        let ll = ctx.log_likelihood(&mut solver, &best.qpos, &frame, &best.assoc);
        assert_eq!(best.log_prob, -7.0 + ll);
        // Nothing to see, nothing to start from.
        assert!(ctx.initialise(&[vec![], vec![]], 0.0, None, None).is_empty());
    }

    /// A subject standing with its arms down or in the T-pose (shoulders 0.6 and 0.8 rad from
    /// the A-pose's) is found from nothing too: every detection gets its own marker.
    #[test]
    fn start_up_finds_arms_down_and_the_t_pose() {
        let s = Subject::humanoid("paper15").unwrap();
        for abd in [5f64, 88.0] {
            let mut q = s.a_pose(0.2, -0.1, 2.0);
            for name in ["l_shoulder_abd", "r_shoulder_abd"] {
                q[s.joint(name).unwrap().qpos] = abd.to_radians();
            }
            let mut data = s.data();
            let x = crate::solver::markers_at(&s, &mut data, &q);
            let frame: Vec<Vec<Point2<f64>>> = crate::mht::testutil::rig()
                .cameras
                .iter()
                .map(|c| x.iter().filter_map(|p| c.project(p)).collect())
                .collect();
            let t = tracked(&frame, 0);
            let fresh = t.ctx.initialise(&frame, 0.0, None, None);
            let best = best_candidate(fresh.iter()).unwrap();
            let right: Vec<CameraAssociation> = vec![(0..s.n_markers()).map(Some).collect(); 2];
            assert_eq!(best.assoc, right, "shoulders at {abd}°");
        }
    }

    /// A refresh of a candidate whose arm is bent far out finds the arm's detections again
    /// from the A-pose seed, keeping the candidate's parent.
    #[test]
    fn a_refresh_from_the_a_pose_puts_a_bent_arm_back() {
        let (q, frame) = standing();
        let t = tracked(&frame, 0);
        let ctx = &t.ctx;
        let s = &ctx.subject;
        let mut bent = q.clone();
        let shoulder = s.joint("l_shoulder_abd").unwrap();
        bent[shoulder.qpos] = shoulder.range[1];
        let n = s.n_markers();
        let wrong = Candidate {
            qpos: bent,
            info: DMatrix::zeros(s.nv, s.nv),
            velocity: None,
            assoc: vec![vec![None; n]; 2],
            log_prob: 0.0,
            parent: Some(1),
            predicted: None,
            rank: (0, 0),
        };
        let fresh = ctx.refresh(&frame, &wrong, -10.0);
        assert_eq!(fresh.len(), 2);
        assert!(fresh.iter().all(|c| c.parent == Some(1)));
        let right: Vec<CameraAssociation> = vec![(0..n).map(Some).collect(); 2];
        assert_eq!(fresh[1].assoc, right, "the A-pose seed should find every detection");
    }
}
