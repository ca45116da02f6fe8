//! Candidate extension (paper §3, steps 2–5): every retained hypothesis predicts, proposes
//! its J best associations and solves the pose for each (one solve job per association, and
//! for the best hypothesis the wide-gate re-association); then the leaders are solved again
//! with the likelihood's visibility terms while the best candidate's suspect limbs are
//! re-acquired. Proposals and solve jobs run in parallel and come back in a fixed order,
//! whatever the thread count.
//!
//! At 100 fps the prediction is within millimetres and most frames have one plausible
//! association, which every hypothesis proposes alike; solving it I × J times only to merge
//! the results is most of the cost. So J adapts to the ambiguity (an association is tried
//! only within [`crate::TrackerConfig::branch_margin`] nats of the hypothesis's best), an
//! association that several hypotheses propose from agreeing predictions is solved once
//! ([`crate::TrackerConfig::collapse_duplicates`]), and the wide-gate re-association runs
//! when the last frame left something amiss.
use super::expected::Spread;
use super::monitor::Monitor;
use super::reacquire::TopCheck;
use super::scoring::{posterior, prior_cost};
use super::select::{best_candidate, poses_agree};
use super::trellis::Node;
use super::{observations, Candidate, Context, StageTimes};
use crate::association::{best_associations, CameraAssociation};
use crate::solver::{PoseSolver, Prior, SolverConfig};
use crate::timing::Laps;
use nalgebra::{DMatrix, Point2};
use rayon::prelude::*;
use std::collections::HashMap;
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
    /// Each association's cost (nats, −log-likelihood at the prediction up to the frame's
    /// shared constant).
    costs: Vec<f64>,
}

impl Proposal {
    /// The Gaussian motion prior around the prediction, whether or not the solves use it.
    pub(super) fn motion_prior(&self, ctx: &Context) -> Prior {
        self.prior
            .clone()
            .unwrap_or_else(|| ctx.noise.motion_prior(&self.pred, &self.p_pred))
    }
}

/// A hypothesis' prediction and where it puts every marker in every camera (camera-major).
type Projected = (Vec<f64>, Vec<Option<Point2<f64>>>);

/// A solve job of a proposal: association `j` solved from the prediction, or the best
/// parent's wide-gate re-association.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Job {
    Association(usize),
    WideReassociation,
}

impl Context {
    /// What hypothesis `parent` proposes for the next frame from its prediction `pred`,
    /// before any solving: its motion prior and its J best associations.
    fn propose(
        &self,
        solver: &mut PoseSolver,
        parent: usize,
        node: &Node,
        pred: Vec<f64>,
        frame: &[Vec<Point2<f64>>],
    ) -> (Option<Proposal>, StageTimes) {
        let mut times = StageTimes::default();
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
        let mut assocs = best_associations(&preds, frame, &self.areas, &self.cfg.association, self.cfg.hypotheses);
        times.association += t.elapsed().as_secs_f64();
        // J adapts: only associations within the branching margin of the best.
        if let Some(best) = assocs.first().map(|a| a.cost) {
            assocs.retain(|a| a.cost - best <= self.cfg.branch_margin);
        }
        let prior = self.cfg.motion.prior.then(|| self.noise.motion_prior(&pred, &p_pred));
        let proposal = Proposal {
            parent,
            pred,
            p_pred,
            prior,
            costs: assocs.iter().map(|a| a.cost).collect(),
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

    /// The solve jobs of the proposals, in proposal order: each of their associations — less,
    /// with [`crate::TrackerConfig::collapse_duplicates`], those that a proposal with a better
    /// path score plus association score proposes too from an agreeing prediction (their
    /// candidates would merge in `select`) — and for the best hypothesis the wide-gate
    /// re-association (if switched on, and with `wide_when_amiss` only when `amiss`).
    fn jobs<'p>(&self, proposals: &[&'p Proposal], prev: &[Node], amiss: bool) -> Vec<(&'p Proposal, Job)> {
        let rec = &self.cfg.recovery;
        let wide = rec.wide_reassociation && (amiss || !rec.wide_when_amiss);
        let mut all: Vec<(usize, usize)> = proposals
            .iter()
            .enumerate()
            .flat_map(|(i, p)| (0..p.assocs.len()).map(move |j| (i, j)))
            .collect();
        if self.cfg.collapse_duplicates {
            let score = |&(i, j): &(usize, usize)| prev[proposals[i].parent].log_prob - proposals[i].costs[j];
            let mut order = all.clone();
            order.sort_by(|a, b| score(b).total_cmp(&score(a)).then(a.cmp(b)));
            let mut seen: HashMap<&[CameraAssociation], Vec<usize>> = HashMap::new();
            let mut dq = vec![0.0; self.subject.nv];
            let mut keep = Vec::with_capacity(order.len());
            for (i, j) in order {
                let p = proposals[i];
                let same = seen.entry(&p.assocs[j]).or_default();
                if !same
                    .iter()
                    .any(|&k| poses_agree(&self.subject, &proposals[k].pred, &p.pred, &mut dq))
                {
                    same.push(i);
                    keep.push((i, j));
                }
            }
            keep.sort_unstable();
            all = keep;
        }
        let mut jobs: Vec<(&Proposal, Job)> = Vec::with_capacity(all.len() + 1);
        for (i, p) in proposals.iter().enumerate() {
            jobs.extend(all.iter().filter(|a| a.0 == i).map(|&(_, j)| (*p, Job::Association(j))));
            if wide && p.parent == 0 {
                jobs.push((*p, Job::WideReassociation));
            }
        }
        jobs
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
        laps: &mut Laps,
    ) -> (Vec<Candidate>, Option<TopCheck>, StageTimes) {
        let preds = self.predictions(prev);
        let proposals: Vec<(Option<Proposal>, StageTimes)> = prev
            .par_iter()
            .zip(preds)
            .enumerate()
            .map_init(
                || self.pool.get(&self.subject),
                |solver, (i, (n, pred))| match pred {
                    Some(pred) => self.propose(solver, i, n, pred, frame),
                    None => (None, StageTimes::default()),
                },
            )
            .collect();
        let mut times = StageTimes::default();
        proposals.iter().for_each(|(_, t)| times.add(t));
        let posed: Vec<&Proposal> = proposals.iter().filter_map(|(p, _)| p.as_ref()).collect();
        let jobs = self.jobs(&posed, prev, monitor.anything_amiss());
        laps.lap("propose");
        let mut solved: Vec<(Candidate, StageTimes)> = jobs
            .par_iter()
            .map_init(
                || self.pool.get(&self.subject),
                |solver, &(p, job)| self.solve_job(solver, p, &prev[p.parent], job, frame, None),
            )
            .collect();
        laps.lap("solve");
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
        laps.lap("second solve, re-acquisition");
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

    /// Each hypothesis' prediction, or `None` for one that proposes nothing: before the
    /// subject was found, or (with `collapse_duplicates`) when a better hypothesis predicts
    /// every marker within σ (px) of where it does in every camera — at the detector's noise
    /// the two propose the same associations, which would be solved once anyway.
    fn predictions(&self, prev: &[Node]) -> Vec<Option<Vec<f64>>> {
        let s = &self.subject;
        let sigma = self.cfg.solver.sigma_px;
        let projected: Vec<Option<Projected>> = prev
            .par_iter()
            .map_init(
                || self.pool.get(s),
                |solver, node| {
                    let last = node.qpos.as_deref()?;
                    let mut pred = vec![0.0; s.nq];
                    self.predictor.predict(s, last, node.velocity.as_deref(), &mut pred);
                    if !self.cfg.collapse_duplicates {
                        return Some((pred, Vec::new()));
                    }
                    s.set_pose(&mut solver.data, &pred);
                    let markers = s.markers(&solver.data);
                    let uv = self
                        .rig
                        .cameras
                        .iter()
                        .flat_map(|c| markers.iter().map(|x| c.project(x)))
                        .collect();
                    Some((pred, uv))
                },
            )
            .collect();
        let same = |a: &[Option<Point2<f64>>], b: &[Option<Point2<f64>>]| {
            a.iter().zip(b).all(|(x, y)| match (x, y) {
                (Some(x), Some(y)) => (x - y).norm() <= sigma,
                (None, None) => true,
                _ => false,
            })
        };
        let mut kept: Vec<usize> = Vec::new();
        let mut out = Vec::with_capacity(prev.len());
        for (i, p) in projected.iter().enumerate() {
            let dup = self.cfg.collapse_duplicates
                && p.as_ref().is_some_and(|(_, uv)| {
                    kept.iter()
                        .any(|&k| projected[k].as_ref().is_some_and(|(_, o)| same(o, uv)))
                });
            if p.is_some() && !dup {
                kept.push(i);
            }
            out.push(p.as_ref().filter(|_| !dup).map(|(q, _)| q.clone()));
        }
        out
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

    /// The paper's branching: every association, solved for every hypothesis.
    fn unpruned(mut cfg: TrackerConfig) -> TrackerConfig {
        cfg.branch_margin = f64::INFINITY;
        cfg.collapse_duplicates = false;
        cfg.recovery.wide_when_amiss = false;
        cfg
    }

    /// Candidates and their order do not depend on the thread count (bit for bit), and
    /// without pruning the jobs are each proposal's J associations plus, for the best parent
    /// only and only with the switch, the wide-gate re-association.
    #[test]
    fn extension_is_the_same_for_any_thread_count_and_has_the_switched_jobs() {
        let frame = standing().1;
        for wide in [true, false] {
            let mut cfg = unpruned(TrackerConfig::default());
            cfg.recovery.wide_reassociation = wide;
            let (states, j) = (cfg.states, cfg.hypotheses);
            let t = tracked_with(&frame, 4, cfg);
            let prev = t.trellis.last();
            let run = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                pool.install(|| t.ctx.extend_all(prev, &frame, &t.monitor, &mut Laps::default()).0)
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

    /// Pruning only leaves jobs out: with the branching margin and collapsed duplicates every
    /// candidate is, bit for bit, the unpruned run's candidate of the same rank; within a
    /// margin of 0 each hypothesis tries one association; no two candidates share an
    /// association from agreeing predictions; and the best candidate is the unpruned best.
    #[test]
    fn pruned_extension_is_a_subset_with_the_same_best() {
        let frame = standing().1;
        // Second solves, the wide-gate job and re-acquisitions depend on which candidates lead.
        // The test tracker runs at 25 fps: the pruning is asked for at any frame period.
        let mut cfg = TrackerConfig {
            visibility_solve: false,
            pruning_max_period_s: f64::INFINITY,
            ..TrackerConfig::default()
        };
        cfg.recovery.wide_reassociation = false;
        cfg.recovery.limb_reacquisition = false;
        for margin in [0.0, 10.0] {
            let pruned = TrackerConfig {
                branch_margin: margin,
                ..cfg.clone()
            };
            let t = tracked_with(&frame, 4, pruned.clone());
            let prev = t.trellis.last();
            let got = t.ctx.extend_all(prev, &frame, &t.monitor, &mut Laps::default()).0;
            let mut t_all = tracked_with(&frame, 4, pruned);
            t_all.ctx.cfg = unpruned(cfg.clone());
            let all = t_all.ctx.extend_all(prev, &frame, &t.monitor, &mut Laps::default()).0;
            // Margin 0 leaves one association per hypothesis; 10 nats may leave all of them.
            assert!(got.len() < all.len() || margin > 0.0, "{} vs {}", got.len(), all.len());
            assert!(got.len() <= all.len());
            for c in &got {
                let twin = all.iter().find(|a| a.rank == c.rank).expect("same job unpruned");
                assert_eq!((&twin.qpos, twin.log_prob.to_bits()), (&c.qpos, c.log_prob.to_bits()));
                if margin == 0.0 && c.rank.1 < cfg.hypotheses {
                    assert_eq!(c.rank.1, 0, "margin 0: the best association only");
                }
            }
            let mut dq = vec![0.0; t.ctx.subject.nv];
            for (a, x) in got.iter().enumerate() {
                for y in &got[a + 1..] {
                    let (px, py) = (x.predicted.as_ref().unwrap(), y.predicted.as_ref().unwrap());
                    assert!(!(x.assoc == y.assoc && poses_agree(&t.ctx.subject, px, py, &mut dq)));
                }
            }
            let (b, ball) = (best_candidate(got.iter()).unwrap(), best_candidate(all.iter()).unwrap());
            assert_eq!(b.assoc, ball.assoc);
        }
    }
}
