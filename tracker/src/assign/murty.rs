//! The k best assignments by Murty's partitioning, with the speed-ups of Miller, Stone & Cox
//! (1997, "Optimizing Murty's ranked assignment method").
//!
//! A multiple hypothesis tracker needs not just the best data association of a frame but the
//! k best, each becoming a hypothesis. Murty's method keeps a set of disjoint subproblems
//! covering every assignment not yet reported, each defined by rows fixed to columns plus
//! forbidden pairs, and each knowing its own best assignment. Reporting the best of them and
//! splitting the rest of its subproblem into children ("row p₁ differs from the reported
//! assignment", "p₁ agrees, p₂ differs", …) yields the assignments in cost order, each once.
//!
//! The speed-ups:
//! * A child is solved from its parent's dual variables and assignment: its only change is
//!   the one newly forbidden pair, so removing that pair and re-augmenting the freed row (one
//!   shortest path, `LapWorkspace::reaugment`) gives its optimum, instead of a full solve.
//! * Children are not solved when created. Each enters the priority queue with a cheap lower
//!   bound (parent cost plus the smallest reduced cost of the freed row's other columns) and
//!   is solved only when that bound reaches the front; most are never solved at all.
//! * The rows are partitioned in decreasing order of that bound: the first children, which
//!   fix the fewest rows and so are the largest subproblems, are the ones least likely to be
//!   needed, and every later child fixes progressively more rows.
//!
//! Ties: each subproblem's solution is its lexicographically smallest optimum, and the queue
//! orders by (cost, `row_to_col`), so the output is exactly the first k of all feasible
//! assignments sorted by cost and then `row_to_col` — the same list on every run, whichever
//! way it is computed (see [`super::components::k_best`]). Costs that agree to within about
//! `1e-10` of the largest finite entry count as tied; exactly representable sums (integer
//! costs, say) are ranked exactly.

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;

use super::lap::{LapWorkspace, RowLists, TightEdges};
use super::matrix::{tie_tolerance, Assignment, CostMatrix};

/// Up to `k` assignments of `costs`, the cheapest first, each distinct: exactly the first `k`
/// of all feasible assignments sorted by cost and then lexicographically by `row_to_col`
/// (fewer when fewer exist; none when the problem is infeasible or `rows > cols`), up to the
/// tie tolerance described in the module documentation. Panics on NaN or −∞ entries.
pub fn murty_k_best(costs: &CostMatrix, k: usize) -> Vec<Assignment> {
    murty_k_best_in(costs, k, &mut LapWorkspace::new())
}

/// [`murty_k_best`] with the caller's solver buffers (for many small problems in a row).
pub(crate) fn murty_k_best_in(costs: &CostMatrix, k: usize, ws: &mut LapWorkspace) -> Vec<Assignment> {
    if k == 0 {
        return Vec::new();
    }
    let Some(cost) = ws.solve(costs) else {
        return Vec::new();
    };
    let scale = costs.check_entries();
    let tol = tie_tolerance(scale);
    let root = Node {
        cost,
        row_to_col: ws.row_to_col().to_vec(),
        u: ws.row_duals().to_vec(),
        v: ws.col_duals().to_vec(),
        fixed: vec![false; costs.rows()],
        forbidden: Vec::new(),
    };
    let mut murty = Murty {
        costs,
        finite: RowLists::finite_entries(costs),
        work: costs.data().to_vec(),
        ws,
        tol,
        // Bounds are lowered by this much so rounding never puts them above the true cost.
        margin: (costs.rows() as f64 + 1.0) * tol,
        expanded: Vec::new(),
        queue: BinaryHeap::new(),
        next_seq: 0,
    };
    murty.queue.push(Reverse(Queued {
        key: root.cost,
        entry: Entry::Solved(Box::new(root)),
    }));
    murty.run(k)
}

/// A subproblem with its best assignment and the duals that certify it.
struct Node {
    cost: f64,
    row_to_col: Vec<usize>,
    u: Vec<f64>,
    v: Vec<f64>,
    /// Rows held at their column in `row_to_col`.
    fixed: Vec<bool>,
    /// Pairs (row, column) excluded, for rows not fixed.
    forbidden: Vec<(usize, usize)>,
}

/// A reported node, kept as the parent of its children.
struct Expanded {
    node: Node,
    /// The free rows in partition order: child `pos` fixes `order[..pos]` and forbids
    /// `order[pos]`'s column.
    order: Vec<usize>,
}

enum Entry {
    /// A child not solved yet; its key is a lower bound of its cost.
    Pending { seq: u64, parent: usize, pos: usize },
    /// A solved subproblem; its key is its cost.
    Solved(Box<Node>),
}

struct Queued {
    key: f64,
    entry: Entry,
}

impl Ord for Queued {
    /// Smaller key first; at equal keys a pending child comes before solved ones (its optimum
    /// may equal the key and be lexicographically smaller), solved ones by `row_to_col`.
    fn cmp(&self, other: &Self) -> Ordering {
        self.key
            .total_cmp(&other.key)
            .then_with(|| match (&self.entry, &other.entry) {
                (Entry::Pending { seq: a, .. }, Entry::Pending { seq: b, .. }) => a.cmp(b),
                (Entry::Pending { .. }, Entry::Solved(_)) => Ordering::Less,
                (Entry::Solved(_), Entry::Pending { .. }) => Ordering::Greater,
                (Entry::Solved(a), Entry::Solved(b)) => a.row_to_col.cmp(&b.row_to_col),
            })
    }
}

impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl PartialEq for Queued {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Queued {}

struct Murty<'a> {
    ws: &'a mut LapWorkspace,
    costs: &'a CostMatrix,
    /// The finite entries of `costs`, row by row.
    finite: RowLists,
    /// `costs` with the current subproblem's forbidden pairs set to infinity (restored after).
    work: Vec<f64>,
    tol: f64,
    margin: f64,
    expanded: Vec<Expanded>,
    queue: BinaryHeap<Reverse<Queued>>,
    next_seq: u64,
}

impl Murty<'_> {
    fn run(&mut self, k: usize) -> Vec<Assignment> {
        let mut out = Vec::with_capacity(k);
        while let Some(Reverse(item)) = self.queue.pop() {
            match item.entry {
                Entry::Pending { parent, pos, .. } => {
                    if let Some(node) = self.solve_child(parent, pos) {
                        self.queue.push(Reverse(Queued {
                            key: node.cost,
                            entry: Entry::Solved(Box::new(node)),
                        }));
                    }
                }
                Entry::Solved(node) => {
                    out.push(Assignment {
                        row_to_col: node.row_to_col.clone(),
                        cost: node.cost,
                    });
                    if out.len() == k {
                        break;
                    }
                    self.expand(*node);
                }
            }
        }
        // Already in order, except that costs within the tie tolerance may have come out
        // lexicographically rather than by their exact values.
        out.sort_by(Assignment::rank_cmp);
        out
    }

    /// Smallest reduced cost of row `r` over the active columns other than its own: how much
    /// forbidding its column must at least cost.
    fn slack(&self, node: &Node, r: usize, active: &[bool]) -> f64 {
        let m = self.costs.cols();
        let own = node.row_to_col[r];
        let row = &self.work[r * m..(r + 1) * m];
        let mut best = f64::INFINITY;
        for &j in self.finite.row(r) {
            if active[j] && j != own {
                best = best.min(row[j] - node.u[r] - node.v[j]);
            }
        }
        best
    }

    /// Queues the children partitioning `node`'s subproblem minus its own assignment.
    fn expand(&mut self, node: Node) {
        let (n, m) = (self.costs.rows(), self.costs.cols());
        forbid(&mut self.work, m, &node.forbidden);
        let mut active = vec![true; m];
        for r in 0..n {
            if node.fixed[r] {
                active[node.row_to_col[r]] = false;
            }
        }
        let mut ranked: Vec<(f64, usize)> = (0..n)
            .filter(|&r| !node.fixed[r])
            .map(|r| (self.slack(&node, r, &active), r))
            .collect();
        ranked.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let order: Vec<usize> = ranked.into_iter().map(|(_, r)| r).collect();
        let parent = self.expanded.len();
        for (pos, &t) in order.iter().enumerate() {
            let slack = self.slack(&node, t, &active);
            if slack < f64::INFINITY {
                let seq = self.next_seq;
                self.next_seq += 1;
                let key = node.cost + slack.max(0.0) - self.margin;
                self.queue.push(Reverse(Queued {
                    key,
                    entry: Entry::Pending { seq, parent, pos },
                }));
            }
            active[node.row_to_col[t]] = false;
        }
        restore(&mut self.work, self.costs, &node.forbidden);
        self.expanded.push(Expanded { node, order });
    }

    /// Solves child `pos` of expanded node `parent`, starting from the parent's solution.
    fn solve_child(&mut self, parent: usize, pos: usize) -> Option<Node> {
        let Expanded { node: p, order } = &self.expanded[parent];
        let t = order[pos];
        let mut fixed = p.fixed.clone();
        for &r in &order[..pos] {
            fixed[r] = true;
        }
        let mut forbidden: Vec<(usize, usize)> = p.forbidden.iter().copied().filter(|&(r, _)| !fixed[r]).collect();
        forbidden.push((t, p.row_to_col[t]));
        self.ws.load(&p.u, &p.v, &p.row_to_col, &fixed);
        forbid(&mut self.work, self.costs.cols(), &forbidden);
        let feasible = self.ws.reaugment(&self.work, t);
        if feasible {
            self.ws
                .canonicalize(&self.work, self.tol, TightEdges::Among(&self.finite));
        }
        restore(&mut self.work, self.costs, &forbidden);
        if !feasible {
            return None;
        }
        let row_to_col = self.ws.row_to_col().to_vec();
        Some(Node {
            cost: self.costs.assignment_cost(&row_to_col),
            row_to_col,
            u: self.ws.row_duals().to_vec(),
            v: self.ws.col_duals().to_vec(),
            fixed,
            forbidden,
        })
    }
}

/// Sets the `pairs` of `work` (a copy of the cost matrix with `cols` columns) to infinity.
fn forbid(work: &mut [f64], cols: usize, pairs: &[(usize, usize)]) {
    for &(r, c) in pairs {
        work[r * cols + c] = f64::INFINITY;
    }
}

/// Restores the `pairs` of `work` from `costs`.
fn restore(work: &mut [f64], costs: &CostMatrix, pairs: &[(usize, usize)]) {
    for &(r, c) in pairs {
        work[r * costs.cols() + c] = costs.get(r, c);
    }
}

#[cfg(test)]
mod tests {
    use super::super::bench::{tracker_frame, SplitMix64};
    use super::super::testutil::{
        assert_distinct, assert_k_best, assert_valid, block_tracker, enumerate_all, random_matrix, reference_k_best,
    };
    use super::*;

    /// Against plain Murty (every subproblem solved from scratch) on matrices too large to
    /// enumerate: dense and sparse rectangles, tracker-shaped N × (Q + N) matrices (one missed
    /// column per marker, ∞ elsewhere, gates) and integer costs full of exact ties. Fails if a
    /// child's bound overestimates, a pruned child was needed, a re-augmentation or the
    /// tie-breaking goes wrong, or the list comes out in another order.
    #[test]
    fn matches_plain_murty_on_larger_and_tracker_shaped_matrices() {
        let mut rng = SplitMix64::new(16);
        let mut long_lists = 0;
        for i in 0..400 {
            let integer = i % 3 == 0;
            let costs = match i % 4 {
                0 => {
                    let rows = 1 + rng.below(14);
                    let (cols, p) = (rows + rng.below(8), [0.0, 0.0, 0.2, 0.5][rng.below(4)]);
                    random_matrix(&mut rng, rows, cols, p, integer)
                }
                1 => {
                    let (n, q, blocks) = (1 + rng.below(14), rng.below(18), 1 + rng.below(3));
                    let p_gate = 0.3 + 0.6 * rng.next_f64();
                    block_tracker(&mut rng, n, q, blocks, p_gate, integer)
                }
                2 => tracker_frame(2 + rng.below(16), rng.below(22), rng.next_u64()),
                _ => {
                    let rows = 2 + rng.below(9);
                    let cols = rows + rng.below(4);
                    random_matrix(&mut rng, rows, cols, 0.1, true)
                }
            };
            let k = [1, 2, 4, 10, 25, 60][i % 6];
            let want = reference_k_best(&costs, k);
            let got = murty_k_best(&costs, k);
            assert_eq!(got, want, "case {i} ({}×{}, k={k})", costs.rows(), costs.cols());
            long_lists += usize::from(got.len() >= 25);
        }
        assert!(long_lists > 60, "too few long lists ({long_lists})");
    }

    #[test]
    fn matches_full_enumeration_on_random_problems() {
        let mut rng = SplitMix64::new(11);
        let mut long_lists = 0;
        for i in 0..300 {
            let rows = rng.below(7);
            let cols = (rows + rng.below(10 - rows)).min(9);
            let costs = random_matrix(&mut rng, rows, cols, if i % 4 == 0 { 0.5 } else { 0.3 }, false);
            let all = enumerate_all(&costs);
            let k = [1, 2, 5, 17, 60, 1000][i % 6];
            let got = murty_k_best(&costs, k);
            assert_k_best(&got, &all, k, &format!("case {i} ({rows}×{cols}, k={k})"));
            assert_distinct(&got, "murty");
            got.iter().for_each(|a| assert_valid(&costs, a));
            long_lists += usize::from(got.len() >= 17);
        }
        assert!(long_lists > 60, "too few long lists ({long_lists})");
    }

    #[test]
    fn integer_ties_are_ranked_exactly_like_the_enumeration() {
        let mut rng = SplitMix64::new(12);
        for i in 0..250 {
            let rows = rng.below(7);
            let cols = (rows + rng.below(10 - rows)).min(9);
            let costs = random_matrix(&mut rng, rows, cols, 0.25, true);
            let all = enumerate_all(&costs);
            let k = [3, 10, 40, 200][i % 4];
            let got = murty_k_best(&costs, k);
            assert_eq!(got[..], all[..k.min(all.len())], "case {i}: {costs:?}");
        }
    }

    #[test]
    fn asking_for_more_than_exist_returns_all_of_them() {
        let mut rng = SplitMix64::new(13);
        for (rows, cols) in [(3, 3), (4, 4), (3, 7), (5, 8), (6, 6), (2, 9)] {
            for integer in [false, true] {
                let costs = random_matrix(&mut rng, rows, cols, 0.35, integer);
                let all = enumerate_all(&costs);
                let got = murty_k_best(&costs, all.len() + 7);
                assert_eq!(got.len(), all.len(), "{rows}×{cols}");
                assert_k_best(&got, &all, usize::MAX, "all");
                assert_distinct(&got, "all");
            }
        }
    }

    #[test]
    fn square_dense_problem_enumerates_every_permutation_in_order() {
        let mut rng = SplitMix64::new(14);
        let costs = random_matrix(&mut rng, 7, 7, 0.0, false);
        let all = enumerate_all(&costs);
        assert_eq!(all.len(), 5040);
        let got = murty_k_best(&costs, 10_000);
        assert_k_best(&got, &all, usize::MAX, "7×7");
        assert_distinct(&got, "7×7");
    }

    #[test]
    fn longer_lists_are_prefixes_of_each_other() {
        let mut rng = SplitMix64::new(15);
        for _ in 0..20 {
            let integer = rng.below(2) == 0;
            let costs = random_matrix(&mut rng, 12, 18, 0.4, integer);
            let long = murty_k_best(&costs, 80);
            for k in [1, 7, 33] {
                let short = murty_k_best(&costs, k);
                assert_eq!(short[..], long[..k.min(long.len())]);
            }
            assert_eq!(murty_k_best(&costs, 80), long, "not deterministic");
            assert!(long.windows(2).all(|w| w[0].rank_cmp(&w[1]) == Ordering::Less));
        }
    }

    #[test]
    fn edge_cases() {
        let inf = f64::INFINITY;
        let costs = CostMatrix::new(2, 2, vec![2.0, 1.0, 3.0, 4.0]);
        assert!(murty_k_best(&costs, 0).is_empty());
        assert!(murty_k_best(&CostMatrix::new(2, 2, vec![1.0, inf, 2.0, inf]), 5).is_empty());
        assert!(murty_k_best(&CostMatrix::filled(3, 2, 0.0), 5).is_empty());
        let empty = murty_k_best(&CostMatrix::filled(0, 4, 0.0), 5);
        assert_eq!(
            empty,
            vec![Assignment {
                row_to_col: vec![],
                cost: 0.0
            }]
        );
        let two = murty_k_best(&costs, 5);
        assert_eq!(
            two.iter().map(|a| a.row_to_col.clone()).collect::<Vec<_>>(),
            vec![vec![1, 0], vec![0, 1]]
        );
        // All costs equal: every assignment ties, so the order is purely lexicographic.
        let flat = murty_k_best(&CostMatrix::filled(2, 3, 1.0), 10);
        let order: Vec<Vec<usize>> = flat.iter().map(|a| a.row_to_col.clone()).collect();
        assert_eq!(
            order,
            vec![vec![0, 1], vec![0, 2], vec![1, 0], vec![1, 2], vec![2, 0], vec![2, 1]]
        );
    }
}
