//! Selection (paper §3, the end of each frame): the candidates sorted by path score with a
//! total order (the score, then the candidate's rank, so the result never depends on the
//! order they were made in or the thread count); a candidate with the same association as a
//! better one and a pose that agrees with it merges into it; the I best distinct ones
//! survive, one slot perhaps kept for the best one facing the other way; scores are shifted
//! so the best is 0.
use super::{Candidate, Node};
use std::collections::HashMap;
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use trellis_model::subject::Subject;

/// Largest joint (or root rotation) difference (rad) at which two candidates with the same
/// association merge. The root position is left out: the association fixes it.
pub(super) const MERGE_RAD: f64 = 0.15;

/// Do two poses agree closely enough for equal associations to be one hypothesis (every
/// joint and the root's rotation within [`MERGE_RAD`])? `dq` is scratch of length nv.
pub(super) fn poses_agree(s: &Subject, a: &[f64], b: &[f64], dq: &mut [f64]) -> bool {
    s.difference(a, b, dq);
    dq[3..].iter().all(|v| v.abs() < MERGE_RAD)
}

/// The best-scoring candidate (the earlier rank among equals).
pub(super) fn best_candidate<'a>(cands: impl Iterator<Item = &'a Candidate>) -> Option<&'a Candidate> {
    cands.max_by(|a, b| a.log_prob.total_cmp(&b.log_prob).then(b.rank.cmp(&a.rank)))
}

/// Heading of a pose about the vertical (rad), from its root quaternion (w, x, y, z at 3..7).
pub(super) fn heading(q: &[f64]) -> f64 {
    2.0 * q[6].atan2(q[3])
}

/// Whether two poses face more than 90° apart.
pub(super) fn opposed(a: &[f64], b: &[f64]) -> bool {
    let turn = (heading(a) - heading(b) + PI).rem_euclid(TAU) - PI;
    turn.abs() > FRAC_PI_2
}

impl Candidate {
    /// The node a surviving candidate becomes.
    fn into_node(self) -> Node {
        Node {
            parent: self.parent,
            qpos: Some(self.qpos),
            info: Some(self.info),
            assoc: self.assoc,
            log_prob: self.log_prob,
            velocity: self.velocity,
            predicted: self.predicted,
            merged: Vec::new(),
        }
    }
}

/// The next frame's nodes from `cands`: sorted by score (total order, rank tie-break), equal
/// associations at agreeing poses merged into the better, the `keep` best kept. With
/// `other_facing` (a margin, nats) the best candidate facing more than 90° away from the
/// leader, within that margin of it, takes the last slot if none of the kept ones faces so —
/// never the leader's own: with one slot there is no other to keep.
pub(super) fn select(s: &Subject, mut cands: Vec<Candidate>, keep: usize, other_facing: Option<f64>) -> Vec<Node> {
    let other_facing = other_facing.filter(|_| keep > 1);
    cands.retain(|c| c.log_prob.is_finite());
    cands.sort_by(|a, b| b.log_prob.total_cmp(&a.log_prob).then(a.rank.cmp(&b.rank)));
    // Association → indices in `out` of the nodes with it.
    let mut seen: HashMap<Vec<crate::association::CameraAssociation>, Vec<usize>> = HashMap::new();
    let mut out: Vec<Node> = Vec::new();
    let mut other_mode: Option<Candidate> = None;
    let mut dq = vec![0.0; s.nv];
    for c in cands {
        // Equal associations are one hypothesis only if their poses agree too: with a limb
        // that no camera sees, two pasts can explain a frame alike and still hold the limb
        // in different places, and merging them would throw the right place away.
        let same = seen.get(&c.assoc).and_then(|nodes| {
            nodes.iter().copied().find(|&i| {
                let q = out[i].qpos.as_deref().expect("kept nodes have a pose");
                poses_agree(s, q, &c.qpos, &mut dq)
            })
        });
        if let Some(i) = same {
            out[i].merged.push((c.parent, c.log_prob));
        } else if out.len() < keep {
            seen.entry(c.assoc.clone()).or_default().push(out.len());
            out.push(c.into_node());
        } else if let (None, Some(margin)) = (&other_mode, other_facing) {
            // The best candidate facing the other way, should the kept ones all face alike.
            let top = out[0].qpos.as_deref().expect("kept nodes have a pose");
            if opposed(&c.qpos, top) && c.log_prob >= out[0].log_prob - margin {
                other_mode = Some(c);
            }
        }
    }
    // A subject read facing backwards explains a symmetric marker set almost as well as the
    // right reading, until the motion tells them apart: one slot stays with the best
    // hypothesis of the other facing, so that reading is not crowded out by the leader's
    // own variants before the motion decides.
    if let Some(c) = other_mode {
        fn pose(n: &Node) -> &[f64] {
            n.qpos.as_deref().expect("kept nodes have a pose")
        }
        if !out.iter().any(|n| opposed(pose(n), pose(&out[0]))) {
            out.pop();
            out.push(c.into_node());
        }
    }
    // Keep scores small: the offset is shared by all paths.
    if let Some(top) = out.first().map(|n| n.log_prob) {
        for n in &mut out {
            n.log_prob -= top;
            n.merged.iter_mut().for_each(|m| m.1 -= top);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testrng::rng;
    use nalgebra::DMatrix;

    fn candidate(qpos: Vec<f64>, assoc: usize, log_prob: f64, rank: (usize, usize)) -> Candidate {
        Candidate {
            qpos,
            info: DMatrix::zeros(1, 1),
            velocity: None,
            assoc: vec![vec![Some(assoc)]],
            log_prob,
            parent: Some(rank.0),
            predicted: None,
            rank,
        }
    }

    /// The reference: for every candidate, by brute force over all the better ones (in score
    /// order, ties by rank), whether it survives, merges (into which survivor) or is dropped.
    /// A candidate merges into the first better survivor with its association and an agreeing
    /// pose (a joint within MERGE_RAD on every dof, tested dof by dof here), survives if fewer
    /// than `keep` better ones survived, and is dropped otherwise.
    fn reference(s: &Subject, cands: &[Candidate], keep: usize) -> Vec<(usize, Vec<usize>)> {
        let better =
            |a: &Candidate, b: &Candidate| a.log_prob > b.log_prob || (a.log_prob == b.log_prob && a.rank < b.rank);
        let agree = |a: &[f64], b: &[f64]| {
            let mut d = vec![0.0; s.nv];
            s.difference(a, b, &mut d);
            (3..s.nv).all(|k| d[k].abs() < MERGE_RAD)
        };
        let n = cands.len();
        let mut order: Vec<usize> = (0..n).filter(|&i| cands[i].log_prob.is_finite()).collect();
        // Selection sort by `better`: quadratic, but plainly the order intended.
        for a in 0..order.len() {
            for b in a + 1..order.len() {
                if better(&cands[order[b]], &cands[order[a]]) {
                    order.swap(a, b);
                }
            }
        }
        let mut survivors: Vec<(usize, Vec<usize>)> = Vec::new();
        for &i in &order {
            let c = &cands[i];
            let into = survivors
                .iter()
                .position(|(k, _)| cands[*k].assoc == c.assoc && agree(&cands[*k].qpos, &c.qpos));
            match into {
                Some(p) => survivors[p].1.push(i),
                None if survivors.len() < keep => survivors.push((i, Vec::new())),
                None => {}
            }
        }
        survivors
    }

    /// Random candidates (a few associations, poses spread around the merge radius, ties and
    /// non-finite scores among them) against the reference; the scores come back shifted so
    /// the best is 0.
    #[test]
    fn selection_and_merging_equal_a_brute_force_reference() {
        let s = Subject::humanoid("paper15").unwrap();
        let elbow = s.joint("l_elbow").unwrap().qpos;
        let mut r = rng(5);
        let mut merges = 0;
        for _ in 0..300 {
            let n = 1 + (r() * 12.0) as usize;
            let keep = 1 + (r() * 4.0) as usize;
            let cands: Vec<Candidate> = (0..n)
                .map(|i| {
                    let mut q = s.a_pose(r(), r(), 0.3);
                    q[elbow] += (r() * 4.0).floor() * 0.1;
                    let lp = match (r() * 10.0) as usize {
                        0 => f64::NEG_INFINITY,
                        1 => f64::NAN,
                        2 | 3 => -1.0,
                        _ => -r() * 5.0,
                    };
                    candidate(q, (r() * 3.0) as usize, lp, ((r() * 3.0) as usize, i))
                })
                .collect();
            let expect = reference(&s, &cands, keep);
            let got = select(&s, cands.clone(), keep, None);
            assert_eq!(got.len(), expect.len());
            let top = expect.first().map_or(0.0, |(k, _)| cands[*k].log_prob);
            for (node, (k, merged)) in got.iter().zip(&expect) {
                let c = &cands[*k];
                assert_eq!(node.qpos.as_ref(), Some(&c.qpos));
                assert_eq!(node.log_prob, c.log_prob - top);
                let m: Vec<(Option<usize>, f64)> = merged
                    .iter()
                    .map(|&i| (cands[i].parent, cands[i].log_prob - top))
                    .collect();
                assert_eq!(node.merged, m);
                merges += merged.len();
            }
        }
        assert!(merges > 100, "premise: merging should happen often ({merges})");
    }

    /// The other-facing slot: the best candidate facing the other way within the margin takes
    /// the last slot when every kept one faces the leader's way; not beyond the margin, not
    /// when one kept already faces the other way, and not with the switch off.
    #[test]
    fn the_other_facing_slot_keeps_the_best_opposed_candidate() {
        let s = Subject::humanoid("paper15").unwrap();
        let elbow = s.joint("l_elbow").unwrap().qpos;
        let facing = |heading: f64, bend: f64| {
            let mut q = s.a_pose(0.0, 0.0, heading);
            q[elbow] += bend;
            q
        };
        let ahead: Vec<Candidate> = (0..4)
            .map(|i| candidate(facing(0.2, 0.3 * i as f64), i, -(i as f64), (0, i)))
            .collect();
        let behind = |lp: f64| candidate(facing(0.2 + PI, 0.0), 9, lp, (1, 0));
        let kept = |nodes: &[Node]| -> Vec<usize> { nodes.iter().map(|n| n.assoc[0][0].unwrap()).collect() };
        let mut cands = ahead.clone();
        cands.push(behind(-50.0));
        assert_eq!(kept(&select(&s, cands.clone(), 3, Some(100.0))), vec![0, 1, 9]);
        assert_eq!(kept(&select(&s, cands.clone(), 3, None)), vec![0, 1, 2]);
        assert_eq!(kept(&select(&s, cands.clone(), 3, Some(40.0))), vec![0, 1, 2]);
        // One kept candidate already faces the other way: the slot is not needed.
        let mut cands = ahead.clone();
        cands[2] = candidate(facing(0.2 - 2.0, 0.0), 2, -2.0, (0, 2));
        cands.push(behind(-50.0));
        assert_eq!(kept(&select(&s, cands, 3, Some(100.0))), vec![0, 1, 2]);
        // 100° apart is opposed, 80° is not.
        assert!(opposed(&facing(0.0, 0.0), &facing(100f64.to_radians(), 0.0)));
        assert!(!opposed(&facing(3.0, 0.0), &facing(3.0 + 80f64.to_radians(), 0.0)));
    }
}
