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
    let mut split = Split::default();
    split.run(costs);
    (0..split.len())
        .map(|i| Component {
            rows: split.rows(i).to_vec(),
            cols: split.cols(i).to_vec(),
        })
        .collect()
}

/// The components of a matrix as flat lists (component `i`'s rows are
/// `rows[row_start[i]..row_start[i + 1]]`, likewise its columns), with the buffers kept
/// between calls.
#[derive(Default)]
struct Split {
    parent: Vec<usize>,
    /// The component of each row, and of each column (`usize::MAX` for none).
    row_comp: Vec<usize>,
    col_comp: Vec<usize>,
    rows: Vec<usize>,
    row_start: Vec<usize>,
    cols: Vec<usize>,
    col_start: Vec<usize>,
}

impl Split {
    fn len(&self) -> usize {
        self.row_start.len() - 1
    }

    fn rows(&self, i: usize) -> &[usize] {
        &self.rows[self.row_start[i]..self.row_start[i + 1]]
    }

    fn cols(&self, i: usize) -> &[usize] {
        &self.cols[self.col_start[i]..self.col_start[i + 1]]
    }

    fn run(&mut self, costs: &CostMatrix) {
        let (n, m) = (costs.rows(), costs.cols());
        // Union-find over rows 0..n and columns n..n+m.
        let parent = &mut self.parent;
        parent.clear();
        parent.extend(0..n + m);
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
                    let (a, b) = (find(parent, r), find(parent, n + c));
                    if a != b {
                        // Keep the smaller index as root: a row's root is then a row.
                        parent[a.max(b)] = a.min(b);
                    }
                }
            }
        }
        // Components numbered by first row; rows and columns listed in increasing order.
        self.row_comp.clear();
        self.row_comp.resize(n, usize::MAX);
        let mut count = 0;
        for r in 0..n {
            let root = find(parent, r);
            if self.row_comp[root] == usize::MAX {
                self.row_comp[root] = count;
                count += 1;
            }
            self.row_comp[r] = self.row_comp[root];
        }
        self.col_comp.clear();
        self.col_comp.extend((0..m).map(|c| {
            let root = find(parent, n + c);
            if root < n {
                self.row_comp[root]
            } else {
                usize::MAX
            }
        }));
        group(&self.row_comp, count, &mut self.rows, &mut self.row_start);
        group(&self.col_comp, count, &mut self.cols, &mut self.col_start);
    }
}

/// Lists the indices of `of` by group (`usize::MAX`: none), each group in increasing order.
fn group(of: &[usize], count: usize, out: &mut Vec<usize>, start: &mut Vec<usize>) {
    start.clear();
    start.resize(count + 2, 0);
    for &g in of.iter().filter(|&&g| g != usize::MAX) {
        start[g + 2] += 1;
    }
    for g in 2..count + 2 {
        start[g] += start[g - 1];
    }
    out.clear();
    out.resize(start[count + 1], 0);
    for (i, &g) in of.iter().enumerate() {
        if g != usize::MAX {
            out[start[g + 1]] = i;
            start[g + 1] += 1;
        }
    }
    start.pop();
}

/// The `k` best assignments of `costs`, identical to [`murty_k_best`] on the whole matrix
/// (the first `k` of all feasible assignments by cost, then `row_to_col`), computed by
/// ranking each component separately and merging. Panics on NaN or −∞ entries.
pub fn k_best(costs: &CostMatrix, k: usize) -> Vec<Assignment> {
    costs.check_entries();
    SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut scratch) => k_best_in(costs, k, &mut scratch),
        Err(_) => k_best_in(costs, k, &mut Scratch::default()),
    })
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::default();
}

/// The buffers of [`k_best`], one set per thread.
#[derive(Default)]
struct Scratch {
    split: Split,
    lists: Lists,
    enumeration: Enumeration,
    comp_of_row: Vec<(usize, usize)>,
}

fn k_best_in(costs: &CostMatrix, k: usize, scratch: &mut Scratch) -> Vec<Assignment> {
    let Scratch {
        split,
        lists,
        enumeration,
        comp_of_row,
    } = scratch;
    split.run(costs);
    let count = split.len();
    if k == 0 || count <= 1 {
        return murty_k_best(costs, k);
    }
    if (0..count).any(|i| split.cols(i).len() < split.rows(i).len()) {
        return Vec::new();
    }
    lists.clear();
    let feasible = with_workspace(|ws| {
        for i in 0..count {
            let (rows, cols) = (split.rows(i), split.cols(i));
            let before = lists.cost.len();
            lists.start.push(before);
            lists.col_start.push(lists.cols.len());
            // Most components are a marker or two with a few choices each: listing all their
            // assignments is far cheaper than setting up Murty's method.
            if !enumeration.rank(costs, rows, cols, 8 * k.max(4), k, lists) {
                let sub = CostMatrix::from_fn(rows.len(), cols.len(), |r, c| costs.get(rows[r], cols[c]));
                for a in murty_k_best_in(&sub, k, ws) {
                    lists.cost.push(a.cost);
                    lists.cols.extend(a.row_to_col.iter().map(|&c| cols[c]));
                }
            }
            if lists.cost.len() == before {
                return false;
            }
        }
        true
    });
    if !feasible {
        return Vec::new();
    }
    lists.start.push(lists.cost.len());
    let cost_lists: Vec<&[f64]> = lists.start.windows(2).map(|w| &lists.cost[w[0]..w[1]]).collect();
    // Ties are broken by the whole row_to_col, compared over the rows of the components
    // combined so far. Each component's list is in (cost, row_to_col) order and keeps the
    // relative order of its rows and columns, so this is the order the merge requires.
    comp_of_row.clear();
    comp_of_row.resize(costs.rows(), (0, 0));
    for i in 0..count {
        for (local, &r) in split.rows(i).iter().enumerate() {
            comp_of_row[r] = (i, local);
        }
    }
    let col = |i: usize, idx: usize, local: usize| {
        let n = split.row_start[i + 1] - split.row_start[i];
        lists.cols[lists.col_start[i] + idx * n + local]
    };
    let tie = |a: &[usize], b: &[usize]| {
        for &(i, local) in comp_of_row.iter() {
            if i < a.len() {
                let (ca, cb) = (col(i, a[i], local), col(i, b[i], local));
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
            for (i, &idx) in tuple.iter().enumerate() {
                for (local, &r) in split.rows(i).iter().enumerate() {
                    row_to_col[r] = col(i, idx, local);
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

/// The ranked lists of all components, flat: component `ci`'s entries are
/// `cost[start[ci]..start[ci + 1]]`, and from `cols[col_start[ci]]` on, entry by entry, the
/// global column of each of its rows (so no assignment is allocated on its own).
#[derive(Default)]
struct Lists {
    cost: Vec<f64>,
    cols: Vec<usize>,
    start: Vec<usize>,
    col_start: Vec<usize>,
}

impl Lists {
    fn clear(&mut self) {
        self.cost.clear();
        self.cols.clear();
        self.start.clear();
        self.col_start.clear();
    }
}

/// Scratch for listing the assignments of small components.
#[derive(Default)]
struct Enumeration {
    /// Each row's allowed columns, flat (`options[opt_start[i]..opt_start[i + 1]]`).
    options: Vec<usize>,
    opt_start: Vec<usize>,
    used: Vec<bool>,
    partial: Vec<usize>,
    /// Every assignment found: its cost and its columns (one per row of the component).
    found_cost: Vec<f64>,
    found_cols: Vec<usize>,
    order: Vec<usize>,
}

impl Enumeration {
    /// Appends the (at most) `k` best assignments of the component of `costs` with these
    /// `rows` and `cols` to `lists`,
    /// ranked by cost and then columns, by listing them all, unless the product of its rows'
    /// numbers of allowed columns (a bound on their count) is above `limit`: then `false`.
    /// Costs are summed in row order, as the component's own matrix would sum them.
    fn rank(
        &mut self,
        costs: &CostMatrix,
        rows: &[usize],
        cols: &[usize],
        limit: usize,
        k: usize,
        lists: &mut Lists,
    ) -> bool {
        self.options.clear();
        self.opt_start.clear();
        let mut product = 1usize;
        for &r in rows {
            self.opt_start.push(self.options.len());
            let row = costs.row(r);
            self.options
                .extend(cols.iter().copied().filter(|&c| row[c] < f64::INFINITY));
            let count = self.options.len() - self.opt_start.last().copied().unwrap_or(0);
            match product.checked_mul(count).filter(|&p| p <= limit) {
                Some(p) => product = p,
                None => return false,
            }
        }
        self.opt_start.push(self.options.len());
        self.used.clear();
        self.used.resize(costs.cols(), false);
        self.partial.clear();
        self.found_cost.clear();
        self.found_cols.clear();
        self.extend(costs, rows, 0.0);
        let n = rows.len();
        let (cost, cols) = (&self.found_cost, &self.found_cols);
        self.order.clear();
        self.order.extend(0..cost.len());
        self.order.sort_unstable_by(|&a, &b| {
            cost[a]
                .total_cmp(&cost[b])
                .then_with(|| cols[a * n..(a + 1) * n].cmp(&cols[b * n..(b + 1) * n]))
        });
        for &a in self.order.iter().take(k) {
            lists.cost.push(cost[a]);
            lists.cols.extend_from_slice(&cols[a * n..(a + 1) * n]);
        }
        true
    }

    /// Completes `partial` (the columns of the first rows, costing `sum`) in every way.
    fn extend(&mut self, costs: &CostMatrix, rows: &[usize], sum: f64) {
        let depth = self.partial.len();
        if depth == rows.len() {
            self.found_cost.push(sum);
            self.found_cols.extend_from_slice(&self.partial);
            return;
        }
        let row = costs.row(rows[depth]);
        for e in self.opt_start[depth]..self.opt_start[depth + 1] {
            let c = self.options[e];
            if !self.used[c] {
                self.used[c] = true;
                self.partial.push(c);
                self.extend(costs, rows, sum + row[c]);
                self.partial.pop();
                self.used[c] = false;
            }
        }
    }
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
