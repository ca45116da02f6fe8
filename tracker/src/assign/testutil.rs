//! Reference implementations and random inputs shared by the assignment tests.

use super::bench::SplitMix64;
use super::lap::solve;
use super::matrix::{Assignment, CostMatrix};

/// Every feasible assignment (injective, finite entries), sorted by cost then `row_to_col`.
pub fn enumerate_all(costs: &CostMatrix) -> Vec<Assignment> {
    fn rec(costs: &CostMatrix, used: &mut [bool], cur: &mut Vec<usize>, out: &mut Vec<Assignment>) {
        let r = cur.len();
        if r == costs.rows() {
            out.push(Assignment {
                row_to_col: cur.clone(),
                cost: costs.assignment_cost(cur),
            });
            return;
        }
        for c in 0..costs.cols() {
            if !used[c] && costs.is_allowed(r, c) {
                used[c] = true;
                cur.push(c);
                rec(costs, used, cur, out);
                cur.pop();
                used[c] = false;
            }
        }
    }
    let mut out = Vec::new();
    rec(costs, &mut vec![false; costs.cols()], &mut Vec::new(), &mut out);
    out.sort_by(Assignment::rank_cmp);
    out
}

/// A random matrix with each entry forbidden with probability `p_forbid`; finite entries are
/// uniform in `[-3, 7)`, or small integers (many exact ties) when `integer`.
pub fn random_matrix(rng: &mut SplitMix64, rows: usize, cols: usize, p_forbid: f64, integer: bool) -> CostMatrix {
    CostMatrix::from_fn(rows, cols, |_, _| {
        if rng.next_f64() < p_forbid {
            f64::INFINITY
        } else if integer {
            rng.below(4) as f64
        } else {
            rng.next_f64() * 10.0 - 3.0
        }
    })
}

/// A tracker-shaped `n × (q + n)` matrix with hidden block structure: markers and detections
/// are dealt into `blocks` groups, a marker sees each detection of its group with probability
/// `p_gate`, and its own missed column `q + r` always.
pub fn block_tracker(
    rng: &mut SplitMix64,
    n: usize,
    q: usize,
    blocks: usize,
    p_gate: f64,
    integer: bool,
) -> CostMatrix {
    let row_block: Vec<usize> = (0..n).map(|_| rng.below(blocks)).collect();
    let det_block: Vec<usize> = (0..q).map(|_| rng.below(blocks)).collect();
    let value = |rng: &mut SplitMix64| {
        if integer {
            rng.below(5) as f64
        } else {
            rng.next_f64() * 9.0
        }
    };
    CostMatrix::from_fn(n, q + n, |r, c| {
        if c < q {
            if det_block[c] == row_block[r] && rng.next_f64() < p_gate {
                value(rng)
            } else {
                f64::INFINITY
            }
        } else if c - q == r {
            if integer {
                4.0
            } else {
                5.0 + rng.next_f64()
            }
        } else {
            f64::INFINITY
        }
    })
}

/// Panics unless `a` is a valid assignment of `costs` with correctly reported cost.
pub fn assert_valid(costs: &CostMatrix, a: &Assignment) {
    assert_eq!(a.row_to_col.len(), costs.rows());
    let mut used = vec![false; costs.cols()];
    for (r, &c) in a.row_to_col.iter().enumerate() {
        assert!(c < costs.cols(), "row {r} -> column {c} out of range");
        assert!(!used[c], "column {c} used twice in {:?}", a.row_to_col);
        used[c] = true;
        assert!(costs.is_allowed(r, c), "row {r} -> forbidden column {c}");
    }
    assert_eq!(
        a.cost.to_bits(),
        costs.assignment_cost(&a.row_to_col).to_bits(),
        "reported cost mismatch"
    );
}

/// Asserts `got` is the k-best prefix of `all` (every feasible assignment, ranked): length
/// `min(k, all.len())`, costs within 1e-9 position by position, and identical assignments
/// wherever the cost is not tied (within 1e-9) with a neighbour in `all`.
pub fn assert_k_best(got: &[Assignment], all: &[Assignment], k: usize, what: &str) {
    assert_eq!(got.len(), k.min(all.len()), "{what}: length");
    for (i, (g, w)) in got.iter().zip(all).enumerate() {
        assert!(
            (g.cost - w.cost).abs() <= 1e-9,
            "{what}: cost #{i} {} vs {}",
            g.cost,
            w.cost
        );
        let tied = |j: usize| j < all.len() && (all[j].cost - w.cost).abs() <= 1e-9;
        let tied_before = i > 0 && tied(i - 1);
        if !tied_before && !tied(i + 1) {
            assert_eq!(g.row_to_col, w.row_to_col, "{what}: assignment #{i}");
        }
    }
}

/// Asserts no assignment occurs twice.
pub fn assert_distinct(list: &[Assignment], what: &str) {
    let mut seen: Vec<&Vec<usize>> = list.iter().map(|a| &a.row_to_col).collect();
    seen.sort();
    assert!(seen.windows(2).all(|w| w[0] != w[1]), "{what}: duplicate assignment");
}

/// Murty's method at its plainest, as a reference for the optimized one: every subproblem is
/// solved from scratch by [`solve`] on a copy of the matrix with its fixed rows forced and its
/// forbidden pairs set to infinity, children are created eagerly in row order, and the queue is
/// a list searched for its (cost, `row_to_col`) minimum. Since each subproblem reports its
/// lexicographically smallest optimum, the output is the first `k` feasible assignments by
/// (cost, `row_to_col`) whatever the partition order, as the optimized version promises.
pub fn reference_k_best(costs: &CostMatrix, k: usize) -> Vec<Assignment> {
    struct Sub {
        fixed: Vec<bool>,
        forbidden: Vec<(usize, usize)>,
        best: Assignment,
    }
    let (n, m) = (costs.rows(), costs.cols());
    let solve_sub = |fixed: &[bool], forced: &[usize], forbidden: &[(usize, usize)]| {
        let mut sub = costs.clone();
        for r in (0..n).filter(|&r| fixed[r]) {
            let c = forced[r];
            (0..m)
                .filter(|&c2| c2 != c)
                .for_each(|c2| sub.set(r, c2, f64::INFINITY));
            (0..n)
                .filter(|&r2| r2 != r)
                .for_each(|r2| sub.set(r2, c, f64::INFINITY));
        }
        forbidden.iter().for_each(|&(r, c)| sub.set(r, c, f64::INFINITY));
        let row_to_col = solve(&sub)?.assignment.row_to_col;
        Some(Assignment {
            cost: costs.assignment_cost(&row_to_col),
            row_to_col,
        })
    };
    let mut queue: Vec<Sub> = Vec::new();
    if let Some(best) = solve_sub(&vec![false; n], &vec![0; n], &[]) {
        queue.push(Sub {
            fixed: vec![false; n],
            forbidden: Vec::new(),
            best,
        });
    }
    let mut out = Vec::new();
    while out.len() < k && !queue.is_empty() {
        let i = (0..queue.len())
            .min_by(|&a, &b| queue[a].best.rank_cmp(&queue[b].best))
            .unwrap();
        let Sub {
            mut fixed,
            mut forbidden,
            best,
        } = queue.swap_remove(i);
        for r in 0..n {
            if fixed[r] {
                continue;
            }
            forbidden.push((r, best.row_to_col[r]));
            if let Some(child) = solve_sub(&fixed, &best.row_to_col, &forbidden) {
                queue.push(Sub {
                    fixed: fixed.clone(),
                    forbidden: forbidden.clone(),
                    best: child,
                });
            }
            // The next child keeps this row where it is, so its exclusions no longer matter.
            forbidden.retain(|&(r2, _)| r2 != r);
            fixed[r] = true;
        }
        out.push(best);
    }
    out
}
