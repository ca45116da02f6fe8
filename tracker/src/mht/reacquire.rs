//! Limb re-acquisition. With two cameras a limb is often seen by one camera or none; its
//! estimate can then fold back, swap markers or drift, and once the detections return the
//! wrong pose is a local optimum the Gaussian motion prior defends: correcting it costs far
//! more prior than one frame of likelihood repays, so the right path is never proposed, or is
//! pruned at once. The motion model here is therefore a mixture — Gaussian, or with small
//! probability e^−jump the limb is anywhere ([`crate::config::RecoveryConfig::limb_jump_cost`])
//! — and a limb left *suspect* is re-seeded and refined with wide gates on its own markers
//! while the rest of the body stays put.
//!
//! Suspicion is a sequential test, not a trigger: with P_D = 0.95 over a few hundred
//! marker–camera pairs some camera always misses some marker, so one miss says nothing. Each
//! frame the check gives, per marker, the log-likelihood ratio (nats) of "lost" against
//! "tracked" for what the best path leaves it. Tracked, camera c misses it with probability
//! 1 − P_D(c); lost, the association finds it only by chance, with the same 1 − P_D(c) — so
//! a miss adds ln(P_D/(1 − P_D)) (2.9 nats at 0.95) and a detection takes as much away, and
//! the ratio is positive when the marker is missing in most of the cameras that expect it.
//! Unexplained detections in the limb's reach add the ratio of "false alarms there plus one
//! of the limb's detections" to "false alarms only" (Poisson). The monitor runs a CUSUM per
//! marker, S = max(0, S + ratio); past [`crate::config::RecoveryConfig::suspect_nats`], over
//! at least [`crate::config::RecoveryConfig::suspect_min_s`], the limb is re-acquired. The candidate pays the ordinary prior on every
//! other dof plus the jump, so it wins only when it explains the detections clearly better, and
//! a limb seen by one camera does not flip back and forth between its equally good depths.
use super::expected::Spread;
use super::monitor::Monitor;
use super::scoring::{posterior, prior_cost};
use super::{observations, Candidate, Context, Node};
use crate::association::{CameraAssociation, MAX_DETECT_PROB, MIN_FALSE_ALARMS};
use crate::solver::{Observation, PoseSolver, Prior};
use nalgebra::Point2;
use rayon::prelude::*;

/// Association spreads (m) on the limb's markers while it is refined, widest first.
const LIMB_WIDE: [f64; 4] = [0.25, 0.08, 0.03, 0.015];
/// Spread (m) on every other marker.
const STILL: f64 = 0.01;
/// Seeds that aim the limb at an unexplained detection, per limb.
const TARGETS: usize = 2;
/// How far (m) beyond its farthest marker a limb reaches for unexplained detections.
const REACH_SLACK: f64 = 0.05;
/// Nearest depth (m) in front of a camera at which a limb's root is checked.
const MIN_DEPTH: f64 = 0.1;
/// Detection probability above which a missing marker counts as expected.
const EXPECTED_PD: f64 = 0.5;
/// Stds of the re-acquisition prior around the seed: root position (m), other dofs (rad) …
const HOLD_LINEAR: f64 = 0.02;
const HOLD_ANGULAR: f64 = 0.03;
/// … the limb's own dofs (rad), and theirs while the seed is aimed at a detection (rad).
const LIMB_STD: f64 = 0.5;
const AIM_STD: f64 = 1.0;

/// The limb checks of a candidate, with the association and pose they were made at.
pub(super) type TopCheck = (Vec<CameraAssociation>, Vec<f64>, Vec<LimbCheck>);

/// An unexplained detection within a limb's reach.
#[derive(Clone, Copy, Debug)]
pub(super) struct Target {
    /// Image distance (px) from the marker's predicted position.
    dist: f64,
    marker: usize,
    camera: usize,
    detection: usize,
}

/// How a candidate leaves each limb.
#[derive(Clone, Debug, Default)]
pub(super) struct LimbCheck {
    /// Whether a marker is missing in a camera expecting it, or an unexplained detection lies
    /// in the limb's reach (the trigger without [`crate::config::RecoveryConfig::sequential_suspicion`]).
    pub suspect: bool,
    /// Per marker of the limb (in the limb's order), the log-likelihood ratio (nats) of "lost"
    /// against "tracked" of what the candidate leaves it.
    pub evidence: Vec<f64>,
    /// The unexplained detections in its reach, nearest its markers' predictions first.
    pub targets: Vec<Target>,
}

impl Context {
    /// Per limb: is it suspect under `assoc` at `qpos`, and which unexplained detections lie
    /// within its reach (a circle around its projected root of the limb's length, projected)?
    pub(super) fn check_limbs(
        &self,
        solver: &mut PoseSolver,
        frame: &[Vec<Point2<f64>>],
        qpos: &[f64],
        assoc: &[CameraAssociation],
    ) -> Vec<LimbCheck> {
        let preds = self.predict_cameras(solver, qpos, Spread::None);
        let markers = self.subject.markers(&solver.data);
        let xpos = solver.data.xpos();
        let explained: Vec<Vec<bool>> = assoc
            .iter()
            .zip(frame)
            .map(|(a, dets)| {
                let mut e = vec![false; dets.len()];
                a.iter().flatten().for_each(|&q| e[q] = true);
                e
            })
            .collect();
        self.limbs
            .iter()
            .map(|limb| {
                let root = nalgebra::Point3::from(xpos[limb.root]);
                let reach = limb
                    .markers
                    .iter()
                    .map(|&m| (markers[m] - root).norm())
                    .fold(0.0, f64::max)
                    + REACH_SLACK;
                let mut check = LimbCheck::default();
                // Per marker, the misses' log-likelihood ratio over the cameras expecting it.
                let mut evidence = vec![0.0; limb.markers.len()];
                // Unexplained detections in reach, and the false alarms expected there.
                let (mut unexplained, mut fa_in_reach) = (0usize, 0.0);
                for (c, cam) in self.rig.cameras.iter().enumerate() {
                    let depth = cam.to_camera(&root).z;
                    let Some(root_uv) = cam.project(&root).filter(|_| depth > MIN_DEPTH) else {
                        continue;
                    };
                    let r_px = cam.fx * reach / depth;
                    let in_reach = |z: &Point2<f64>| (z - root_uv).norm() < r_px;
                    fa_in_reach += self.cfg.association.false_alarms
                        * (std::f64::consts::PI * r_px * r_px / self.areas[c]).min(1.0);
                    unexplained += frame[c]
                        .iter()
                        .enumerate()
                        .filter(|(q, z)| !explained[c][*q] && in_reach(z))
                        .count();
                    for (i, &m) in limb.markers.iter().enumerate() {
                        let pd = preds[c].pd[m].min(MAX_DETECT_PROB);
                        let expected = pd >= EXPECTED_PD;
                        let weight = if expected { (pd / (1.0 - pd)).ln() } else { 0.0 };
                        if assoc[c][m].is_some() {
                            evidence[i] -= weight;
                            continue;
                        }
                        evidence[i] += weight;
                        check.suspect |= expected;
                        let from = preds[c].uv[m].unwrap_or(root_uv);
                        for (q, z) in frame[c].iter().enumerate() {
                            // An expected marker that went missing may have been taken by
                            // another label: any detection in reach is a target then.
                            if (expected || !explained[c][q]) && in_reach(z) {
                                check.suspect |= !explained[c][q];
                                check.targets.push(Target {
                                    dist: (z - from).norm(),
                                    marker: m,
                                    camera: c,
                                    detection: q,
                                });
                            }
                        }
                    }
                }
                // Poisson: λ false alarms in reach, or λ + 1 with one of the limb's detections.
                let lambda = fa_in_reach.max(MIN_FALSE_ALARMS);
                let crowded = unexplained as f64 * (1.0 + 1.0 / lambda).ln() - 1.0;
                check.evidence = evidence.into_iter().map(|e| e + crowded).collect();
                check.targets.sort_by(|a, b| a.dist.total_cmp(&b.dist));
                check
            })
            .collect()
    }

    /// Re-acquisition candidates for the limbs that `top` leaves suspect and that were
    /// already suspect on the previous frame's best path (`monitor`); `motion` is the motion
    /// prior of `top`'s parent.
    pub(super) fn reacquire(
        &self,
        frame: &[Vec<Point2<f64>>],
        top: &Candidate,
        checks: &[LimbCheck],
        prev: &[Node],
        motion: &Prior,
        monitor: &Monitor,
    ) -> Vec<Candidate> {
        let s = &self.subject;
        let (Some(parent), Some(pred)) = (top.parent, top.predicted.as_ref()) else {
            return Vec::new();
        };
        let Some(last) = prev[parent].qpos.as_deref() else {
            return Vec::new();
        };
        // (limb, seed kind): the A-pose limb, then aims at the nearest unexplained detections.
        let mut jobs: Vec<(usize, Option<Target>)> = Vec::new();
        for (l, check) in checks.iter().enumerate() {
            if !monitor.is_suspect(l, check) {
                continue;
            }
            jobs.push((l, None));
            let mut seen = Vec::new();
            for t in &check.targets {
                if seen.len() == TARGETS {
                    break;
                }
                if !seen.contains(&(t.camera, t.detection)) {
                    seen.push((t.camera, t.detection));
                    jobs.push((l, Some(*t)));
                }
            }
        }
        if jobs.is_empty() {
            return Vec::new();
        }
        let a_pose = s.a_pose(0.0, 0.0, 0.0);
        jobs.par_iter()
            .enumerate()
            .map_init(
                || self.pool.get(s),
                |solver, (i, &(l, target))| {
                    let limb = &self.limbs[l];
                    let mut std: Vec<f64> = (0..s.nv)
                        .map(|d| if d < 3 { HOLD_LINEAR } else { HOLD_ANGULAR })
                        .collect();
                    limb.dofs.iter().for_each(|&d| std[d] = LIMB_STD);
                    let mut seed = top.qpos.clone();
                    match target {
                        None => limb.qpos.iter().for_each(|&a| seed[a] = a_pose[a]),
                        Some(t) => {
                            // Aim the limb: the rest of the body's observations, plus this one.
                            let mut obs: Vec<Observation> = observations(frame, &top.assoc)
                                .into_iter()
                                .filter(|o| !limb.markers.contains(&o.marker))
                                .collect();
                            obs.push(Observation {
                                marker: t.marker,
                                camera: t.camera,
                                z: frame[t.camera][t.detection],
                            });
                            let mut loose = std.clone();
                            limb.dofs.iter().for_each(|&d| loose[d] = AIM_STD);
                            let prior = Prior::diagonal(seed.clone(), &loose);
                            seed = solver
                                .solve(s, &self.rig.cameras, &obs, Some(&prior), &seed, &self.cfg.solver)
                                .qpos;
                        }
                    }
                    let prior = Prior::diagonal(seed.clone(), &std);
                    let (q, assoc, information) =
                        self.refine(solver, frame, seed, &prior, &LIMB_WIDE, |v| Spread::Limb {
                            markers: &limb.markers,
                            spread: v,
                            still: STILL,
                        });
                    let ll = self.log_likelihood(solver, &q, frame, &assoc);
                    // The ordinary prior on every dof but the limb's, plus the jump.
                    let motion_cost = prior_cost(s, motion, &q, &limb.dofs);
                    let mut v = vec![0.0; s.nv];
                    s.difference(last, &q, &mut v);
                    limb.dofs.iter().for_each(|&k| v[k] = 0.0);
                    Candidate {
                        info: posterior(s.nv, information, None),
                        velocity: Some(v),
                        assoc,
                        log_prob: prev[parent].log_prob + ll - motion_cost - self.cfg.recovery.limb_jump_cost,
                        parent: Some(parent),
                        predicted: Some(pred.clone()),
                        rank: (usize::MAX - 2, i),
                        qpos: q,
                    }
                },
            )
            .collect()
    }
}

/// P(N ≥ k) for N Poisson with mean `lambda`, summed over the upper terms (no cancellation
/// when it is small).
pub(super) fn poisson_at_least(lambda: f64, k: usize) -> f64 {
    if k == 0 {
        return 1.0;
    }
    if lambda <= 0.0 {
        return f64::MIN_POSITIVE;
    }
    // ln of the k-th term, then the following ones by their ratio λ / j.
    let ln_fact: f64 = (1..=k).map(|j| (j as f64).ln()).sum();
    let mut term = (-lambda + k as f64 * lambda.ln() - ln_fact).exp();
    let mut sum = 0.0;
    let mut j = k;
    while term > 1e-17 * sum || j < k + 1 {
        sum += term;
        j += 1;
        term *= lambda / j as f64;
        if j > k + 1000 {
            break;
        }
    }
    sum.clamp(f64::MIN_POSITIVE, 1.0)
}

#[cfg(test)]
mod tests {
    use super::poisson_at_least;
    use crate::mht::testutil::{standing, tracked};

    /// The Poisson tail against 1 − CDF where that has no cancellation, and a tail far out
    /// against its leading term's closed form.
    #[test]
    fn poisson_tail_matches_the_cdf() {
        for &lambda in &[0.1f64, 0.8, 3.0, 12.0] {
            let mut cdf = 0.0;
            let mut pmf = (-lambda).exp();
            for k in 0..8usize {
                let tail = 1.0 - cdf;
                assert!(
                    (poisson_at_least(lambda, k) - tail).abs() < 1e-12,
                    "λ = {lambda}, k = {k}"
                );
                cdf += pmf;
                pmf *= lambda / (k + 1) as f64;
            }
        }
        // λ = 0.01, k = 10: e^−λ λ¹⁰/10! (1 + λ/11 + …).
        let lead = (-0.01f64).exp() * 0.01f64.powi(10) / 3_628_800.0;
        let got = poisson_at_least(0.01, 10);
        assert!((got / lead - 1.0).abs() < 1.0e-3, "{got} vs {lead}");
    }

    /// Recovery of a limb whose estimate went wrong (here, the wide-gate re-association of the
    /// best parent and the limb re-acquisition both propose the way back).
    #[test]
    fn a_folded_forearm_is_found_again() {
        let (_, frame) = standing();
        let mut t = tracked(&frame, 5);
        let s = &t.ctx.subject;
        let names = s.marker_names.clone();
        let wrist = names.iter().position(|m| m == "LWRA").unwrap();
        let elbow = s.joint("l_elbow").unwrap().qpos;
        let right = t.hypotheses(4)[0].labels.clone();
        // Every hypothesis now believes the left forearm folded back and still.
        for n in t.trellis.last_mut().unwrap() {
            if let Some(q) = n.qpos.as_mut() {
                q[elbow] = 150f64.to_radians();
            }
            n.velocity = None;
        }
        t.push(&frame);
        let lost = t.hypotheses(5)[0].labels.clone();
        assert!(
            (0..2).any(|c| lost[c] != right[c]),
            "premise: folding the forearm should cost the wrist its label"
        );
        for _ in 0..4 {
            t.push(&frame);
        }
        let found = &t.hypotheses(9)[0].labels;
        assert_eq!(
            found, &right,
            "the wrist ({}) should have its detections back",
            names[wrist]
        );
    }
}
