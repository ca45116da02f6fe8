//! Splitting a cost matrix into independent components, and the k-best assignments of the
//! whole computed per component.
//!
//! A tracker camera's matrix is `N` markers (rows) × `Q` detections plus `N` "missed"
//! columns; row `r` may take its own missed column `Q + r` or a detection inside its gate,
//! and everything else is infinite. Markers far apart share no detection, so the bipartite
//! graph of finite entries falls apart into small connected components, and an assignment of
//! the whole is just an independent choice per component with the costs added. Ranking each
//! small component and merging the lists ([`super::merge`]) keeps every Murty run as small
//! as a component instead of the whole frame, whose k best are mostly recombinations of the
//! same local alternatives. The result is the same list, tie order included, as
//! [`murty_k_best`] on the whole matrix.

use std::cmp::Ordering;

use super::matrix::{Assignment, CostMatrix};
use super::merge::k_best_combinations_with;
use super::murty::{murty_k_best, murty_k_best_in, with_workspace};

/// A connected component of the bipartite graph of finite entries.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Component {
    /// Its rows, ascending.
    pub rows: Vec<usize>,
    /// Its columns, ascending (empty for a row with no finite entry).
    pub cols: Vec<usize>,
}

impl Component {
    /// The component's block of `costs` (its rows × its columns).
    pub fn submatrix(&self, costs: &CostMatrix) -> CostMatrix {
        CostMatrix::from_fn(self.rows.len(), self.cols.len(), |r, c| {
            costs.get(self.rows[r], self.cols[c])
        })
    }
}

/// The components containing at least one row, ordered by their first row. Columns with no
/// finite entry belong to none (no assignment can use them).
pub fn components(costs: &CostMatrix) -> Vec<Component> {
    let (n, m) = (costs.rows(), costs.cols());
    // Union-find over rows 0..n and columns n..n+m.
    let mut parent: Vec<usize> = (0..n + m).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    for r in 0..n {
        for (c, &cost) in costs.row(r).iter().enumerate() {
            if cost < f64::INFINITY {
                let (a, b) = (find(&mut parent, r), find(&mut parent, n + c));
                if a != b {
                    // Keep the smaller index as root: a row's root is then a row.
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
    }
    let mut slot = vec![usize::MAX; n];
    let mut out: Vec<Component> = Vec::new();
    for r in 0..n {
        let root = find(&mut parent, r);
        if slot[root] == usize::MAX {
            slot[root] = out.len();
            out.push(Component {
                rows: Vec::new(),
                cols: Vec::new(),
            });
        }
        out[slot[root]].rows.push(r);
    }
    for c in 0..m {
        let root = find(&mut parent, n + c);
        if root < n {
            out[slot[root]].cols.push(c);
        }
    }
    out
}

/// The `k` best assignments of `costs`, identical to [`murty_k_best`] on the whole matrix
/// (the first `k` of all feasible assignments by cost, then `row_to_col`), computed by
/// ranking each component separately and merging. Panics on NaN or −∞ entries.
pub fn k_best(costs: &CostMatrix, k: usize) -> Vec<Assignment> {
    costs.check_entries();
    let comps = components(costs);
    if k == 0 || comps.len() <= 1 {
        return murty_k_best(costs, k);
    }
    if comps.iter().any(|c| c.cols.len() < c.rows.len()) {
        return Vec::new();
    }
    let mut lists: Vec<Vec<Assignment>> = Vec::with_capacity(comps.len());
    let feasible = with_workspace(|ws| {
        for comp in &comps {
            let sub = comp.submatrix(costs);
            // Most components are a marker or two with a few choices each: listing all their
            // assignments is far cheaper than setting up Murty's method.
            let list = match enumerate_small(&sub, 8 * k.max(4)) {
                Some(mut all) => {
                    all.truncate(k);
                    all
                }
                None => murty_k_best_in(&sub, k, ws),
            };
            if list.is_empty() {
                return false;
            }
            lists.push(list);
        }
        true
    });
    if !feasible {
        return Vec::new();
    }
    let cost_lists: Vec<Vec<f64>> = lists.iter().map(|l| l.iter().map(|a| a.cost).collect()).collect();
    // Ties are broken by the whole row_to_col, compared over the rows of the components
    // combined so far. Each component's list is in (cost, row_to_col) order and keeps the
    // relative order of its rows and columns, so this is the order the merge requires.
    let mut comp_of_row = vec![(0, 0); costs.rows()];
    for (ci, comp) in comps.iter().enumerate() {
        for (local, &r) in comp.rows.iter().enumerate() {
            comp_of_row[r] = (ci, local);
        }
    }
    let tie = |a: &[usize], b: &[usize]| {
        for &(ci, local) in &comp_of_row {
            if ci < a.len() {
                let ca = lists[ci][a[ci]].row_to_col[local];
                let cb = lists[ci][b[ci]].row_to_col[local];
                if ca != cb {
                    return ca.cmp(&cb);
                }
            }
        }
        Ordering::Equal
    };
    let mut out: Vec<Assignment> = k_best_combinations_with(&cost_lists, k, tie)
        .into_iter()
        .map(|(_, tuple)| {
            let mut row_to_col = vec![0; costs.rows()];
            for ((comp, list), &idx) in comps.iter().zip(&lists).zip(&tuple) {
                for (local_row, &local_col) in list[idx].row_to_col.iter().enumerate() {
                    row_to_col[comp.rows[local_row]] = comp.cols[local_col];
                }
            }
            Assignment {
                cost: costs.assignment_cost(&row_to_col),
                row_to_col,
            }
        })
        .collect();
    // Report costs summed over the whole assignment in row order, as everywhere else;
    // re-sorting only matters if that rounding differs from the per-component sums.
    out.sort_by(Assignment::rank_cmp);
    out
}

/// Every assignment of `costs`, ranked by cost then `row_to_col`, when the product of the
/// rows' numbers of finite entries (a bound on their count) is at most `limit`.
fn enumerate_small(costs: &CostMatrix, limit: usize) -> Option<Vec<Assignment>> {
    let options: Vec<Vec<usize>> = (0..costs.rows())
        .map(|r| (0..costs.cols()).filter(|&c| costs.is_allowed(r, c)).collect())
        .collect();
    options.iter().try_fold(1usize, |product, o| {
        product.checked_mul(o.len()).filter(|&p| p <= limit)
    })?;
    fn extend(
        costs: &CostMatrix,
        options: &[Vec<usize>],
        partial: &mut Vec<usize>,
        used: &mut [bool],
        out: &mut Vec<Assignment>,
    ) {
        let Some(choices) = options.get(partial.len()) else {
            out.push(Assignment {
                cost: costs.assignment_cost(partial),
                row_to_col: partial.clone(),
            });
            return;
        };
        for &c in choices {
            if !used[c] {
                used[c] = true;
                partial.push(c);
                extend(costs, options, partial, used, out);
                partial.pop();
                used[c] = false;
            }
        }
    }
    let mut out = Vec::new();
    extend(
        costs,
        &options,
        &mut Vec::with_capacity(costs.rows()),
        &mut vec![false; costs.cols()],
        &mut out,
    );
    out.sort_by(Assignment::rank_cmp);
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::super::bench::{tracker_frame, SplitMix64};
    use super::super::testutil::{assert_distinct, assert_k_best, assert_valid, block_tracker, enumerate_all};
    use super::*;

    /// Checks `comps` against a plain graph search: they partition the rows and the columns
    /// having a finite entry, every finite entry stays inside one, and each is connected.
    fn assert_partition(costs: &CostMatrix, comps: &[Component]) {
        let (n, m) = (costs.rows(), costs.cols());
        let mut row_comp = vec![usize::MAX; n];
        let mut col_comp = vec![usize::MAX; m];
        for (i, comp) in comps.iter().enumerate() {
            assert!(comp.rows.windows(2).all(|w| w[0] < w[1]) && comp.cols.windows(2).all(|w| w[0] < w[1]));
            comp.rows
                .iter()
                .for_each(|&r| assert_eq!(std::mem::replace(&mut row_comp[r], i), usize::MAX));
            comp.cols
                .iter()
                .for_each(|&c| assert_eq!(std::mem::replace(&mut col_comp[c], i), usize::MAX));
        }
        assert!(row_comp.iter().all(|&i| i != usize::MAX), "a row is in no component");
        for (c, &comp) in col_comp.iter().enumerate() {
            let used = (0..n).any(|r| costs.is_allowed(r, c));
            assert_eq!(comp != usize::MAX, used, "column {c}");
        }
        for (r, &comp) in row_comp.iter().enumerate() {
            for (c, &other) in col_comp.iter().enumerate() {
                if costs.is_allowed(r, c) {
                    assert_eq!(comp, other, "entry ({r},{c}) crosses components");
                }
            }
        }
        for (i, comp) in comps.iter().enumerate() {
            // Flood fill from the first row over finite entries must reach the whole component.
            let (mut seen_r, mut seen_c) = (vec![false; n], vec![false; m]);
            let mut stack = vec![comp.rows[0]];
            seen_r[comp.rows[0]] = true;
            while let Some(r) = stack.pop() {
                for (c, seen) in seen_c.iter_mut().enumerate() {
                    if costs.is_allowed(r, c) && !*seen {
                        *seen = true;
                        for (r2, seen2) in seen_r.iter_mut().enumerate() {
                            if costs.is_allowed(r2, c) && !*seen2 {
                                *seen2 = true;
                                stack.push(r2);
                            }
                        }
                    }
                }
            }
            assert!(
                comp.rows.iter().all(|&r| seen_r[r]) && comp.cols.iter().all(|&c| seen_c[c]),
                "component {i}"
            );
        }
    }

    #[test]
    fn components_partition_the_graph_of_finite_entries() {
        let mut rng = SplitMix64::new(21);
        let mut multi = 0;
        for i in 0..200 {
            let n = 1 + rng.below(14);
            let q = rng.below(16);
            let blocks = 1 + rng.below(5);
            let costs = block_tracker(&mut rng, n, q, blocks, 0.5, i % 2 == 0);
            let comps = components(&costs);
            assert_partition(&costs, &comps);
            multi += usize::from(comps.len() > 1);
        }
        assert!(multi > 150);
        let frame = tracker_frame(15, 20, 5);
        assert_partition(&frame, &components(&frame));
    }

    #[test]
    fn k_best_equals_plain_murty_on_block_structured_tracker_matrices() {
        let mut rng = SplitMix64::new(22);
        for i in 0..200 {
            let n = 1 + rng.below(10);
            let q = rng.below(12);
            let integer = i % 2 == 0;
            let blocks = 1 + rng.below(4);
            let costs = block_tracker(&mut rng, n, q, blocks, 0.6, integer);
            let k = [1, 4, 10, 30, 100][i % 5];
            let want = murty_k_best(&costs, k);
            let got = k_best(&costs, k);
            assert_eq!(got, want, "case {i} (n={n}, q={q}, k={k})");
        }
        for seed in 0..10 {
            let frame = tracker_frame(15, 20, seed);
            assert_eq!(
                k_best(&frame, 10),
                murty_k_best(&frame, 10),
                "tracker_frame seed {seed}"
            );
        }
    }

    #[test]
    fn k_best_matches_full_enumeration() {
        let mut rng = SplitMix64::new(23);
        for i in 0..150 {
            let n = 1 + rng.below(6);
            let q = rng.below(5);
            let blocks = 1 + rng.below(3);
            let costs = block_tracker(&mut rng, n, q, blocks, 0.7, i % 3 == 0);
            let all = enumerate_all(&costs);
            let k = [2, 9, 50, 10_000][i % 4];
            let got = k_best(&costs, k);
            assert_k_best(&got, &all, k, &format!("case {i}"));
            assert_distinct(&got, "k_best");
            got.iter().for_each(|a| assert_valid(&costs, a));
        }
    }

    #[test]
    fn infeasible_component_makes_everything_infeasible() {
        let inf = f64::INFINITY;
        // Rows 0 and 1 both only fit column 0; row 2 is fine on its own.
        let costs = CostMatrix::new(3, 3, vec![1.0, inf, inf, 2.0, inf, inf, inf, inf, 0.5]);
        assert_eq!(components(&costs).len(), 2);
        assert!(k_best(&costs, 3).is_empty());
        // A row with no finite entry at all.
        let costs = CostMatrix::new(2, 2, vec![1.0, inf, inf, inf]);
        assert_eq!(
            components(&costs)[1],
            Component {
                rows: vec![1],
                cols: vec![]
            }
        );
        assert!(k_best(&costs, 3).is_empty());
        assert!(k_best(&CostMatrix::filled(0, 2, 0.0), 0).is_empty());
        assert_eq!(k_best(&CostMatrix::filled(0, 2, 0.0), 1).len(), 1);
    }
}
