//! Candidate extension (paper §3, steps 2–5): every retained hypothesis predicts, proposes
//! its J best associations and solves the pose for each (one solve job per association, and
//! for the best hypothesis the wide-gate re-association); then the leaders are solved again
//! with the likelihood's visibility terms while the best candidate's suspect limbs are
//! re-acquired. Proposals and solve jobs run in parallel and come back in a fixed order,
//! whatever the thread count.
use super::expected::Spread;
use super::monitor::Monitor;
use super::reacquire::TopCheck;
use super::scoring::{posterior, prior_cost};
use super::select::{best_candidate, poses_agree};
use super::trellis::Node;
use super::{observations, Candidate, Context, StageTimes};
use crate::association::{best_associations, CameraAssociation};
use crate::solver::{PoseSolver, Prior, SolverConfig};
use nalgebra::{DMatrix, Point2};
use rayon::prelude::*;
use std::time::Instant;

/// Spreads (m) of the best parent's wide-gate re-association, widest first: shorter than
/// start-up's `WIDE`, since it starts from a prediction.
const REACH: [f64; 3] = [0.2, 0.06, 0.02];
/// How much wider than the process noise the re-association's prior is when the motion prior
/// is off (a factor on the std).
const WEAK_PRIOR_FACTOR: f64 = 10.0;
/// Rejected steps per iteration in the solve with the visibility terms: their cost is kinked
/// where the nearest part changes, so runs of rejected steps are common and seldom end in a
/// gain (the result is kept only if it scores better anyway).
const VISIBILITY_SOLVE_REJECTIONS: usize = 2;

/// One hypothesis' proposal for the next frame: prediction, motion prior, J associations.
pub(super) struct Proposal {
    /// Index of the proposing hypothesis in the previous frame's list.
    pub parent: usize,
    pred: Vec<f64>,
    p_pred: DMatrix<f64>,
    /// The motion prior of the solves (`None` with the prior switched off).
    pub prior: Option<Prior>,
    assocs: Vec<Vec<CameraAssociation>>,
}

impl Proposal {
    /// The Gaussian motion prior around the prediction, whether or not the solves use it.
    pub(super) fn motion_prior(&self, ctx: &Context) -> Prior {
        self.prior
            .clone()
            .unwrap_or_else(|| ctx.noise.motion_prior(&self.pred, &self.p_pred))
    }
}

/// A solve job of a proposal: association `j` solved from the prediction, or the best
/// parent's wide-gate re-association.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Job {
    Association(usize),
    WideReassociation,
}

impl Context {
    /// What hypothesis `parent` proposes for the next frame, before any solving: its
    /// prediction and motion prior, and its J best associations. `None` before the subject
    /// was found.
    fn propose(
        &self,
        solver: &mut PoseSolver,
        parent: usize,
        node: &Node,
        frame: &[Vec<Point2<f64>>],
    ) -> (Option<Proposal>, StageTimes) {
        let mut times = StageTimes::default();
        let Some(last) = node.qpos.as_deref() else {
            return (None, times);
        };
        let s = &self.subject;
        let mut pred = vec![0.0; s.nq];
        self.predictor.predict(s, last, node.velocity.as_deref(), &mut pred);
        let p_pred = self.noise.predicted_covariance(node.info.as_ref());
        let spread = if self.cfg.motion.prediction_covariance {
            Spread::State(&p_pred)
        } else {
            Spread::None
        };
        let t = Instant::now();
        let preds = self.predict_cameras(solver, &pred, spread);
        times.visibility += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let assocs = best_associations(&preds, frame, &self.areas, &self.cfg.association, self.cfg.hypotheses);
        times.association += t.elapsed().as_secs_f64();
        let prior = self.cfg.motion.prior.then(|| self.noise.motion_prior(&pred, &p_pred));
        let proposal = Proposal {
            parent,
            pred,
            p_pred,
            prior,
            assocs: assocs.into_iter().map(|a| a.cameras).collect(),
        };
        (Some(proposal), times)
    }

    /// The candidate of one job of a proposal. With `again`, association `j` is solved from
    /// that pose with the visibility terms.
    fn solve_job(
        &self,
        solver: &mut PoseSolver,
        p: &Proposal,
        node: &Node,
        job: Job,
        frame: &[Vec<Point2<f64>>],
        again: Option<&[f64]>,
    ) -> (Candidate, StageTimes) {
        let mut times = StageTimes::default();
        let s = &self.subject;
        let last = node.qpos.as_deref().expect("proposals come from posed nodes");
        let pred = &p.pred;
        let prior = p.prior.as_ref();
        // The predicted covariance joins the posterior only when the prior was not in the solve.
        let pred_cov = if prior.is_none() { Some(&p.p_pred) } else { None };
        let Job::Association(j) = job else {
            let t = Instant::now();
            let wide: Vec<f64> = self.noise.std().iter().map(|v| v * WEAK_PRIOR_FACTOR).collect();
            let weak = Prior::diagonal(pred.clone(), &wide);
            let pr = prior.unwrap_or(&weak);
            let (q, assoc, information) = self.refine(solver, frame, pred.clone(), pr, &REACH, Spread::Isotropic);
            let prior_cost = if prior.is_some() {
                prior_cost(s, pr, &q, &[])
            } else {
                0.0
            };
            let lp = node.log_prob + self.log_likelihood(solver, &q, frame, &assoc) - prior_cost;
            let info = posterior(s.nv, information, pred_cov);
            times.solving += t.elapsed().as_secs_f64();
            // The correction is not motion: the path keeps its velocity.
            let cand = Candidate {
                qpos: q,
                info,
                velocity: node.velocity.clone(),
                assoc,
                log_prob: lp,
                parent: Some(p.parent),
                predicted: Some(pred.clone()),
                rank: (p.parent, p.assocs.len()),
            };
            return (cand, times);
        };
        let a = &p.assocs[j];
        let obs = observations(frame, a);
        let t = Instant::now();
        let sol = match again {
            None => solver.solve(s, &self.rig.cameras, &obs, prior, pred, &self.cfg.solver),
            Some(start) => solver.solve(s, &self.rig.cameras, &obs, prior, start, &self.visibility_solver()),
        };
        times.solving += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let mut lp = node.log_prob + self.log_likelihood(solver, &sol.qpos, frame, a);
        times.visibility += t.elapsed().as_secs_f64();
        if let Some(pr) = prior {
            lp -= prior_cost(s, pr, &sol.qpos, &[]);
        }
        let info = posterior(s.nv, sol.information, pred_cov);
        let mut v = vec![0.0; s.nv];
        s.difference(last, &sol.qpos, &mut v);
        self.hold_unseen_limbs(a, &mut v);
        let cand = Candidate {
            qpos: sol.qpos,
            info,
            velocity: Some(v),
            assoc: a.clone(),
            log_prob: lp,
            parent: Some(p.parent),
            predicted: Some(pred.clone()),
            rank: (p.parent, j),
        };
        (cand, times)
    }

    /// The solve jobs of a proposal: each of its associations, and for the best hypothesis
    /// the wide-gate re-association (if switched on).
    fn jobs_of(&self, p: &Proposal) -> Vec<Job> {
        let wide = p.parent == 0 && self.cfg.recovery.wide_reassociation;
        (0..p.assocs.len())
            .map(Job::Association)
            .chain(wide.then_some(Job::WideReassociation))
            .collect()
    }

    /// Every retained hypothesis (`prev`) extended by its solve jobs, then the leaders' second
    /// solve ([`Context::solve_again`], with the visibility solve on) while the best
    /// candidate's suspect limbs are re-acquired (with limb re-acquisition on, while the best
    /// path still explains the frames); with the limb checks that were made, and the time
    /// spent per stage.
    pub(super) fn extend_all(
        &self,
        prev: &[Node],
        frame: &[Vec<Point2<f64>>],
        monitor: &Monitor,
    ) -> (Vec<Candidate>, Option<TopCheck>, StageTimes) {
        let proposals: Vec<(Option<Proposal>, StageTimes)> = prev
            .par_iter()
            .enumerate()
            .map_init(
                || self.pool.get(&self.subject),
                |solver, (i, n)| self.propose(solver, i, n, frame),
            )
            .collect();
        let mut jobs: Vec<(&Proposal, Job)> = Vec::new();
        let mut times = StageTimes::default();
        for (p, t) in &proposals {
            times.add(t);
            if let Some(p) = p {
                jobs.extend(self.jobs_of(p).into_iter().map(|j| (p, j)));
            }
        }
        let mut solved: Vec<(Candidate, StageTimes)> = jobs
            .par_iter()
            .map_init(
                || self.pool.get(&self.subject),
                |solver, &(p, job)| self.solve_job(solver, p, &prev[p.parent], job, frame, None),
            )
            .collect();
        // Limbs the best candidate leaves suspect for a second frame are re-acquired, alongside
        // the leaders' second solves (the best before its second solve stands for the best).
        let top = (monitor.explaining() && self.cfg.recovery.limb_reacquisition)
            .then(|| best_candidate(solved.iter().map(|(c, _)| c)).cloned())
            .flatten();
        let (_, reacquired) = rayon::join(
            || {
                if self.cfg.visibility_solve {
                    self.solve_again(&mut solved, &jobs, prev, frame);
                }
            },
            || {
                top.map(|top| {
                    let t = Instant::now();
                    let checks = self.check_limbs(&mut self.pool.get(&self.subject), frame, &top.qpos, &top.assoc);
                    // The parent's motion prior, as its proposal built it.
                    let motion = top
                        .parent
                        .and_then(|i| proposals[i].0.as_ref())
                        .map(|p| p.motion_prior(self));
                    let fresh =
                        motion.map_or_else(Vec::new, |m| self.reacquire(frame, &top, &checks, prev, &m, monitor));
                    (fresh, (top.assoc, top.qpos, checks), t.elapsed().as_secs_f64())
                })
            },
        );
        let mut cands: Vec<Candidate> = solved
            .into_iter()
            .map(|(c, t)| {
                times.add(&t);
                c
            })
            .collect();
        let top_check = reacquired.map(|(fresh, check, secs)| {
            times.solving += secs;
            cands.extend(fresh);
            check
        });
        (cands, top_check, times)
    }

    /// The I best association candidates solved again from their poses with the likelihood's
    /// visibility terms ([`SolverConfig::visibility`]); each keeps the better-scoring pose. Only the
    /// leaders, because they are the ones that can survive, less those that repeat a better
    /// leader's association at an agreeing pose, because `select` merges them into it (seeds
    /// 1–20 and 1–40 at 12.5 fps: no change in accuracy beyond noise); from their own poses, because
    /// from the prediction the extra terms can pull a whole body round (tried: at 12.5 fps a
    /// sequence turned to face backwards). Collected in candidate order, whatever the thread
    /// count.
    fn solve_again(
        &self,
        solved: &mut [(Candidate, StageTimes)],
        jobs: &[(&Proposal, Job)],
        prev: &[Node],
        frame: &[Vec<Point2<f64>>],
    ) {
        let mut order: Vec<usize> = (0..solved.len())
            .filter(|&i| jobs[i].1 != Job::WideReassociation)
            .collect();
        order.sort_by(|&a, &b| solved[b].0.log_prob.total_cmp(&solved[a].0.log_prob).then(a.cmp(&b)));
        let s = &self.subject;
        let mut dq = vec![0.0; s.nv];
        let mut kept: Vec<usize> = Vec::with_capacity(self.cfg.states);
        for &i in order.iter().take(self.cfg.states) {
            let c = &solved[i].0;
            let merges = kept.iter().any(|&k| {
                let o = &solved[k].0;
                o.assoc == c.assoc && poses_agree(s, &o.qpos, &c.qpos, &mut dq)
            });
            if !merges {
                kept.push(i);
            }
        }
        let order = kept;
        let again: Vec<(usize, (Candidate, StageTimes))> = order
            .par_iter()
            .map_init(
                || self.pool.get(&self.subject),
                |solver, &i| {
                    let (p, job) = jobs[i];
                    let start = solved[i].0.qpos.clone();
                    (i, self.solve_job(solver, p, &prev[p.parent], job, frame, Some(&start)))
                },
            )
            .collect();
        for (i, (c, t)) in again {
            solved[i].1.add(&t);
            if c.log_prob > solved[i].0.log_prob {
                solved[i].0 = c;
            }
        }
    }

    /// The solver's configuration with the likelihood's visibility terms.
    fn visibility_solver(&self) -> SolverConfig {
        SolverConfig {
            visibility: Some(self.cfg.visibility),
            max_rejections: VISIBILITY_SOLVE_REJECTIONS,
            ..self.cfg.solver
        }
    }

    /// Zeroes the velocity of every limb `assoc` gives no detection: with no evidence of its
    /// motion, extrapolating the last velocity would carry a hidden limb (a leg swinging
    /// behind the other) ever further from where it reappears; holding it still is the better
    /// guess.
    fn hold_unseen_limbs(&self, assoc: &[CameraAssociation], velocity: &mut [f64]) {
        for limb in &self.limbs {
            if !limb.markers.iter().any(|&m| assoc.iter().any(|a| a[m].is_some())) {
                limb.dofs.iter().for_each(|&d| velocity[d] = 0.0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mht::testutil::{standing, tracked_with};
    use crate::TrackerConfig;

    /// A velocity is zeroed on exactly the dofs of the limbs without a detection in any camera.
    #[test]
    fn unseen_limbs_are_held_still_and_seen_ones_keep_their_velocity() {
        let t = tracked_with(&standing().1, 0, TrackerConfig::default());
        let ctx = &t.ctx;
        let n = ctx.subject.n_markers();
        // Two limbs with several markers: one unseen, the other seen by one marker in camera 1.
        let mut several = ctx.limbs.iter().filter(|l| l.markers.len() > 1);
        let (hidden, half) = (several.next().unwrap(), several.next().unwrap());
        let mut assoc: Vec<CameraAssociation> = vec![(0..n).map(Some).collect(); 2];
        for &m in hidden.markers.iter().chain(&half.markers) {
            assoc[0][m] = None;
            assoc[1][m] = None;
        }
        assoc[1][half.markers[0]] = Some(0);
        let mut v: Vec<f64> = (0..ctx.subject.nv).map(|d| 1.0 + d as f64).collect();
        ctx.hold_unseen_limbs(&assoc, &mut v);
        for (d, x) in v.iter().enumerate() {
            let expect = if hidden.dofs.contains(&d) { 0.0 } else { 1.0 + d as f64 };
            assert_eq!(*x, expect, "dof {d}");
        }
    }

    /// Candidates and their order do not depend on the thread count (bit for bit), and the
    /// jobs are each proposal's J associations plus, for the best parent only and only with
    /// the switch, the wide-gate re-association.
    #[test]
    fn extension_is_the_same_for_any_thread_count_and_has_the_switched_jobs() {
        let frame = standing().1;
        for wide in [true, false] {
            let mut cfg = TrackerConfig::default();
            cfg.recovery.wide_reassociation = wide;
            let (states, j) = (cfg.states, cfg.hypotheses);
            let t = tracked_with(&frame, 4, cfg);
            let prev = t.trellis.last();
            let run = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                pool.install(|| t.ctx.extend_all(prev, &frame, &t.monitor).0)
            };
            let (one, two) = (run(1), run(2));
            assert_eq!(one.len(), two.len());
            for (a, b) in one.iter().zip(&two) {
                assert_eq!(a.qpos, b.qpos);
                assert_eq!(a.log_prob.to_bits(), b.log_prob.to_bits());
                assert_eq!((a.rank, &a.assoc), (b.rank, &b.assoc));
            }
            // A still subject seen whole: every parent has its J associations (and nothing is
            // suspect, so nothing is re-acquired).
            assert!(prev.len() > 1 && prev.len() <= states);
            let wide_jobs: Vec<_> = one.iter().filter(|c| c.rank.1 == j).collect();
            assert_eq!(one.len(), prev.len() * j + wide_jobs.len());
            assert_eq!(wide_jobs.len(), usize::from(wide));
            assert!(wide_jobs.iter().all(|c| c.parent == Some(0)));
            for (i, c) in one.iter().filter(|c| c.rank.1 < j).enumerate() {
                assert_eq!(c.rank, (i / j, i % j));
            }
        }
    }
}
