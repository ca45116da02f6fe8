//! Rectangular linear assignment by shortest augmenting paths (Jonker–Volgenant style, in the
//! rectangular form of Crouse 2016, "On implementing 2D rectangular assignment algorithms").
//!
//! Given an `n × m` cost matrix with `n <= m`, [`solve`] assigns every row to a distinct column
//! at minimum total cost, or reports `None` when forbidden (infinite) entries leave no complete
//! assignment. It is written for the tracker's per-camera matrices, which are `N × (Q + N)`
//! (markers × detections-plus-"missed" columns): solving the rectangular problem directly
//! avoids padding it to a square with `Q` dummy rows.
//!
//! The solver first gives each row whose cheapest column is still free that column, then
//! grows the assignment one row at a time; each row costs one Dijkstra search over reduced
//! costs `c_ij − u_i − v_j`, which the dual variables `u` (rows) and `v` (columns) keep
//! non-negative; a search step is one pass over a row, four columns at a time (`kernels`).
//! The duals are returned with the solution because they are a certificate of optimality
//! (`u_i + v_j <= c_ij` on every finite entry with equality on the assigned ones, `v_j <= 0`,
//! and `v_j = 0` on unassigned columns) and because they make re-solving after a small change
//! cheap: Murty's k-best method ([`super::murty`]) starts each subproblem from its
//! parent's duals and re-augments the single row the partition frees, instead of starting from
//! scratch. That re-augmentation is the same Dijkstra search with one extra node standing for
//! the implicit dummy rows of the square problem (see `LapWorkspace::reaugment_from`).
//!
//! Among several optimal assignments the solver returns the lexicographically smallest
//! `row_to_col` (a final pass over the zero-reduced-cost edges), so the answer is a function of
//! the matrix alone and k-best lists can break cost ties deterministically. The pass first
//! looks for a cycle of tight edges, without which the optimum is unique, and after a
//! re-augmentation it re-examines only the rows the search changed.
//!
//! [`LapWorkspace`] keeps every buffer between calls, so repeated solves do not allocate.

use super::kernels;
use super::matrix::{tie_tolerance, Assignment, CostMatrix};

/// "No row" / "no column".
pub(crate) const NONE: usize = usize::MAX;
/// Predecessor label for columns reached through the dummy-row hub.
const HUB: usize = usize::MAX - 1;
const INF: f64 = f64::INFINITY;

/// An optimal assignment with its dual variables.
#[derive(Clone, Debug, PartialEq)]
pub struct LapSolution {
    pub assignment: Assignment,
    /// Row duals `u`.
    pub u: Vec<f64>,
    /// Column duals `v` (`<= 0`, and `0` on unassigned columns).
    pub v: Vec<f64>,
}

/// Solves the rectangular assignment problem; `None` when no complete assignment exists
/// (including `rows > cols`). Panics on NaN or −∞ entries.
pub fn solve(costs: &CostMatrix) -> Option<LapSolution> {
    let mut ws = LapWorkspace::new();
    let cost = ws.solve(costs)?;
    Some(LapSolution {
        assignment: Assignment {
            row_to_col: ws.col4row,
            cost,
        },
        u: ws.u,
        v: ws.v,
    })
}

/// When a shortest-path search stops.
#[derive(Clone, Copy)]
enum Target {
    /// At the first unassigned column (growing the assignment by one row).
    AnyFree,
    /// At this column (re-augmenting a row whose column was taken away).
    Column(usize),
}

/// Which node a search step expands.
#[derive(Clone, Copy)]
enum Scan {
    Row(usize),
    Hub,
    Nothing,
}

/// Reusable state and scratch buffers of the solver. After a successful [`LapWorkspace::solve`]
/// the solution is readable through the accessors until the next call.
#[derive(Clone, Debug, Default)]
pub struct LapWorkspace {
    rows: usize,
    cols: usize,
    u: Vec<f64>,
    v: Vec<f64>,
    col4row: Vec<usize>,
    row4col: Vec<usize>,
    /// Rows and columns taking part (Murty subproblems switch off fixed ones).
    row_active: Vec<bool>,
    col_active: Vec<bool>,
    sp: Dijkstra,
    row_locked: Vec<bool>,
    /// Tight edges listed by the canonicalization pass, per row and (last) for the hub.
    tight: RowLists,
    /// The largest finite magnitude of the last matrix solved (what the tie tolerance scales).
    scale: f64,
    /// Whether the last canonicalization found a cycle of tight edges.
    tied: bool,
    /// Whether the last re-augmentation shifted every dual (see `normalize`).
    shifted: bool,
    /// Per row, the canonicalization that last searched it in full (`stamp` is the current one).
    row_stamp: Vec<u32>,
    stamp: u32,
    /// Depth-first search state of the cycle test: colour per node, and a stack.
    colour: Vec<u8>,
    stack: Vec<(usize, usize)>,
    col_seen: Vec<u32>,
    col_parent: Vec<usize>,
    epoch: u32,
    queue: Vec<usize>,
}

impl LapWorkspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// Solves `costs` and returns the optimal total cost, or `None` when no complete assignment
    /// exists (the workspace contents are then unspecified). Panics on NaN or −∞ entries.
    pub fn solve(&mut self, costs: &CostMatrix) -> Option<f64> {
        let scale = costs.check_entries();
        self.scale = scale;
        let (n, m) = (costs.rows(), costs.cols());
        self.reset(n, m);
        if n > m {
            return None;
        }
        let data = costs.data();
        // A row whose cheapest column no earlier row took takes it outright: with `u` that
        // cost and `v = 0`, every reduced cost stays non-negative. The others are augmented
        // one at a time.
        let mut later = std::mem::take(&mut self.queue);
        later.clear();
        for (r, row) in data.chunks_exact(m.max(1)).take(n).enumerate() {
            let mut best = (INF, NONE);
            for (j, &c) in row.iter().enumerate() {
                if c < best.0 {
                    best = (c, j);
                }
            }
            let (lo, j) = best;
            if j != NONE && self.row4col[j] == NONE {
                self.u[r] = lo;
                self.col4row[r] = j;
                self.row4col[j] = r;
            } else {
                later.push(r);
            }
        }
        for &r in &later {
            let (u, v, row4col, active) = (&self.u, &self.v, &self.row4col, &self.col_active);
            let Some((sink, min_val)) = self.sp.run(data, u, v, row4col, active, r, Target::AnyFree, INF) else {
                self.queue = later;
                return None;
            };
            self.update_duals(r, min_val);
            self.augment(r, sink);
        }
        self.queue = later;
        self.canonicalize(data, tie_tolerance(scale), TightEdges::Dense);
        Some(costs.assignment_cost(&self.col4row))
    }

    /// The column of each row in the last solution.
    pub fn row_to_col(&self) -> &[usize] {
        &self.col4row
    }

    /// The row of each column in the last solution (`usize::MAX` for none).
    pub(crate) fn col_owners(&self) -> &[usize] {
        &self.row4col
    }

    /// The row assigned to column `c` in the last solution, if any.
    pub fn col_owner(&self, c: usize) -> Option<usize> {
        Some(self.row4col[c]).filter(|&r| r != NONE)
    }

    /// The largest magnitude among the finite entries of the last matrix solved.
    pub(crate) fn scale(&self) -> f64 {
        self.scale
    }

    /// Row duals `u` of the last solution.
    pub fn row_duals(&self) -> &[f64] {
        &self.u
    }

    /// Column duals `v` of the last solution.
    pub fn col_duals(&self) -> &[f64] {
        &self.v
    }

    fn reset(&mut self, n: usize, m: usize) {
        self.resize(n, m);
        self.u.fill(0.0);
        self.v.fill(0.0);
        self.col4row.fill(NONE);
        self.row4col.fill(NONE);
        self.row_active.fill(true);
        self.col_active.fill(true);
    }

    /// Sizes the buffers for an `n × m` problem. Only a change of shape clears the scratch
    /// ones: each search writes `shortest` and `path` before reading them, canonicalization
    /// sets `row_locked`, and `col_seen` is stamped with a fresh epoch per search.
    fn resize(&mut self, n: usize, m: usize) {
        if (self.rows, self.cols) != (n, m) || self.sp.shortest.len() != m {
            fill(&mut self.u, n, 0.0);
            fill(&mut self.v, m, 0.0);
            fill(&mut self.col4row, n, NONE);
            fill(&mut self.row4col, m, NONE);
            fill(&mut self.row_active, n, true);
            fill(&mut self.col_active, m, true);
            fill(&mut self.sp.shortest, m, INF);
            fill(&mut self.sp.path, m, NONE);
            fill(&mut self.row_locked, n, false);
            fill(&mut self.col_parent, m, NONE);
            fill(&mut self.col_seen, m, 0);
            self.epoch = 0;
            fill(&mut self.row_stamp, n, 0);
            self.stamp = 0;
        }
        self.rows = n;
        self.cols = m;
    }

    /// Loads a solved problem (duals and assignment) as the start of a subproblem in which the
    /// rows flagged in `fixed_rows`, and their columns, no longer take part.
    pub(crate) fn load(&mut self, u: &[f64], v: &[f64], row_to_col: &[usize], fixed_rows: &[bool]) {
        let (n, m) = (row_to_col.len(), v.len());
        self.resize(n, m);
        self.u.copy_from_slice(u);
        self.v.copy_from_slice(v);
        self.col4row.copy_from_slice(row_to_col);
        self.row4col.fill(NONE);
        for (r, &c) in row_to_col.iter().enumerate() {
            self.row4col[c] = r;
        }
        self.set_fixed(fixed_rows);
    }

    /// Takes row `t`'s column `c0` away from the solved problem `from`, with the rows flagged
    /// in `fixed` (and their columns) no longer taking part, and finds the new optimum, which
    /// the workspace then holds. `data` must already forbid `(t, c0)`. Fails when there is
    /// none, or when it would cost more than `limit` above `from`'s (the search stops as soon
    /// as it knows, which is what makes hopeless Murty children cheap). `from` is only read,
    /// so a failed child costs its search and nothing else.
    ///
    /// Think of the rectangular problem as the square one with `m − n` dummy rows that cost
    /// zero everywhere, each holding one unassigned column (and `v = 0` there, so the dummies'
    /// duals are zero). Removing `(t, c0)` leaves one free row `t` and one free column `c0`, and
    /// everything else optimal, so one shortest path from `t` to `c0` gives the new optimum.
    /// The path may pass through a dummy: reaching any unassigned column lets its dummy move
    /// to any column `j` at reduced cost `−v_j`. All dummies are alike, so they are one "hub"
    /// node, expanded once. Without the hub the search would miss improvements such as another
    /// row moving into the freed `c0` while `t` takes an unassigned column.
    pub(crate) fn reaugment_from(&mut self, data: &[f64], from: Solved, fixed: &[bool], t: usize, limit: f64) -> bool {
        let (n, m) = (from.row_to_col.len(), from.v.len());
        self.resize(n, m);
        self.col_active.fill(true);
        for (r, (&c, &f)) in from.row_to_col.iter().zip(fixed).enumerate() {
            self.row_active[r] = !f;
            if f {
                self.col_active[c] = false;
            }
        }
        let c0 = from.row_to_col[t];
        // The search never asks who holds c0: reaching it ends the search.
        let found = self.sp.run(
            data,
            from.u,
            from.v,
            from.col_owner,
            &self.col_active,
            t,
            Target::Column(c0),
            limit,
        );
        let Some((sink, min_val)) = found else {
            return false;
        };
        self.u.copy_from_slice(from.u);
        self.v.copy_from_slice(from.v);
        self.col4row.copy_from_slice(from.row_to_col);
        self.row4col.copy_from_slice(from.col_owner);
        self.col4row[t] = NONE;
        self.row4col[c0] = NONE;
        self.update_duals(t, min_val);
        self.augment(t, sink);
        self.shifted = self.normalize();
        true
    }

    /// Dual update after a search that ended at distance `min_val`: keeps reduced costs
    /// non-negative and makes the new path's edges tight.
    fn update_duals(&mut self, start: usize, min_val: f64) {
        let sp = &self.sp;
        for &i in &sp.scanned_rows {
            if i == start {
                self.u[i] += min_val;
            } else {
                self.u[i] += min_val - sp.shortest[self.col4row[i]];
            }
        }
        for &j in &sp.scanned_cols {
            self.v[j] -= min_val - sp.shortest[j];
        }
    }

    /// Flips the alternating path ending at `sink` (found from row `start`).
    fn augment(&mut self, start: usize, sink: usize) {
        let mut j = sink;
        loop {
            let i = self.sp.path[j];
            if i == HUB {
                // A dummy row takes `j` (it becomes unassigned) and leaves `hub_entry`.
                self.row4col[j] = NONE;
                j = self.sp.hub_entry;
                continue;
            }
            self.row4col[j] = i;
            let prev = std::mem::replace(&mut self.col4row[i], j);
            if i == start {
                break;
            }
            j = prev;
        }
    }

    /// Shifts the duals (which leaves every reduced cost unchanged, up to rounding) so that the
    /// unassigned columns, which a re-augmentation leaves with one common dual, have `v = 0`
    /// again. Returns whether it shifted.
    fn normalize(&mut self) -> bool {
        let mut top = f64::NEG_INFINITY;
        for j in 0..self.cols {
            if self.col_active[j] && self.row4col[j] == NONE {
                top = top.max(self.v[j]);
            }
        }
        if top == f64::NEG_INFINITY {
            return false;
        }
        if top != 0.0 {
            self.v.iter_mut().for_each(|x| *x -= top);
            self.u.iter_mut().for_each(|x| *x += top);
        }
        for j in 0..self.cols {
            if self.col_active[j] && self.row4col[j] == NONE {
                self.v[j] = 0.0;
            }
        }
        top != 0.0
    }

    /// Turns the optimal assignment into the lexicographically smallest optimal one.
    ///
    /// The optimal assignments are exactly the complete matchings on tight edges (reduced cost
    /// within `tol` of zero; for the implicit dummy rows, columns with `v` within `tol` of
    /// zero). Row by row in ascending order, try each smaller tight column `j`; `j`'s holder
    /// must then reach the row's current column along an alternating path of tight edges that
    /// avoids the rows already settled. A search finds such a path or proves there is none.
    /// The duals do not change, so the tight edges are listed once up front.
    pub(crate) fn canonicalize(&mut self, data: &[f64], tol: f64, source: TightEdges) {
        self.list_tight_edges(data, tol, source);
        self.settle(None);
    }

    /// [`Self::canonicalize`] for a solution that one [`Self::reaugment_from`] made from another
    /// whose tight edges were `before` (as [`Self::tight_rows`] returned them), `rescan` being
    /// the rows that search scanned, or `None` if it shifted every dual. A row the search did
    /// not scan kept its dual, and the scanned columns' duals only fell, so none of its reduced
    /// costs fell: its tight edges are among its old ones, and only those are checked. The
    /// others are searched in full, and all rows when `normalize` shifted the duals (which
    /// rounds every reduced cost anew).
    pub(crate) fn canonicalize_from(
        &mut self,
        data: &[f64],
        tol: f64,
        source: TightEdges,
        before: RowListsRef,
        rescan: Option<&[usize]>,
        before_tied: bool,
    ) {
        let Some(rescan) = rescan else {
            self.canonicalize(data, tol, source);
            return;
        };
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.row_stamp.iter_mut().for_each(|s| *s = 0);
            self.stamp = 1;
        }
        for &r in rescan {
            self.row_stamp[r] = self.stamp;
        }
        let m = self.cols;
        let (u, v, col_active) = (&self.u, &self.v, &self.col_active);
        let out = &mut self.tight;
        out.start.clear();
        out.cols.clear();
        for r in 0..self.rows {
            out.start.push(out.cols.len());
            if !self.row_active[r] {
                continue;
            }
            let (row, u) = (&data[r * m..(r + 1) * m], u[r]);
            if self.row_stamp[r] == self.stamp {
                push_tight(out, row, u, v, col_active, tol, source, r);
            } else {
                let old = &before.cols[before.start[r]..before.start[r + 1]];
                out.cols.extend(
                    old.iter()
                        .copied()
                        .filter(|&k| row[k] - u - v[k] <= tol && col_active[k]),
                );
            }
        }
        push_hub(out, v, col_active, tol);
        // Without a cycle before, one now must pass through a row whose tight edges or
        // column the search changed (the others' arcs were all there before), or the hub.
        self.settle((!before_tied).then_some(rescan));
    }

    /// Whether the last canonicalization found ties (a cycle of tight edges; see
    /// [`Self::settle`]) — if not, the optimum was unique up to the tolerance.
    pub(crate) fn tied(&self) -> bool {
        self.tied
    }

    /// The rows and the columns the last [`Self::reaugment_from`] scanned (the only ones whose
    /// duals it changed), or `None` if it shifted every dual.
    pub(crate) fn reaugmented(&self) -> Option<(&[usize], &[usize])> {
        (!self.shifted).then_some((&self.sp.scanned_rows[..], &self.sp.scanned_cols[..]))
    }

    /// Makes the rows flagged in `fixed_rows`, and their columns, the ones not taking part
    /// (the others all do), for the loaded assignment.
    pub(crate) fn set_fixed(&mut self, fixed_rows: &[bool]) {
        self.col_active.fill(true);
        for (r, (&c, &fixed)) in self.col4row.iter().zip(fixed_rows).enumerate() {
            self.row_active[r] = !fixed;
            if fixed {
                self.col_active[c] = false;
            }
        }
    }

    /// The tight edges of each row of the last solution, own column included (valid after
    /// [`Self::canonicalize`] or [`Self::canonicalize_from`]).
    pub(crate) fn tight_rows(&self) -> RowListsRef<'_> {
        RowListsRef {
            start: &self.tight.start[..=self.rows],
            cols: &self.tight.cols,
        }
    }

    /// The search of [`Self::canonicalize`] over the listed tight edges. A move needs an
    /// alternating cycle of tight edges, which in the directed graph "row → holder of a tight
    /// column" is a cycle; without one (the rule unless costs tie) nothing can move, and one
    /// depth-first pass proves it instead of a search per tight edge.
    ///
    /// When every cycle is known to pass through one of `roots` (or the hub), the search
    /// starts from those only.
    fn settle(&mut self, roots: Option<&[usize]>) {
        self.tied = self.has_tight_cycle(roots);
        if !self.tied {
            return;
        }
        for r in 0..self.rows {
            self.row_locked[r] = !self.row_active[r];
        }
        for r in 0..self.rows {
            if self.row_locked[r] {
                continue;
            }
            let cur = self.col4row[r];
            for e in self.tight.start[r]..self.tight.start[r + 1] {
                let j = self.tight.cols[e];
                if j >= cur {
                    break;
                }
                let owner = self.row4col[j];
                if (owner == NONE || !self.row_locked[owner]) && self.reroute(r, j, cur) {
                    break;
                }
            }
            self.row_locked[r] = true;
        }
    }

    /// Whether the graph on rows and the hub (node `rows`), with an arc from each row to the
    /// holder of each of its other tight columns (the hub for an unassigned one) and from the
    /// hub to the holder of each hub-tight column, has a directed cycle.
    fn has_tight_cycle(&mut self, roots: Option<&[usize]>) -> bool {
        let n = self.rows;
        let graph = TightGraph {
            start: &self.tight.start[..n + 2],
            cols: &self.tight.cols,
            col4row: &self.col4row[..n],
            row4col: &self.row4col,
        };
        let colour = &mut self.colour;
        colour.clear();
        // Rows whose only tight edge is their own have no arc, so lie on no cycle; nor does
        // the hub when no column is free, since only free columns lead to it.
        colour.extend((0..n).map(|r| {
            let own = &graph.cols[graph.start[r]..graph.start[r + 1]];
            if own.len() > 1 || own.len() == 1 && own[0] != graph.col4row[r] {
                NEW
            } else {
                DONE
            }
        }));
        colour.push(if self.cols > n { NEW } else { DONE });
        match roots {
            Some(roots) => roots
                .iter()
                .chain(&[n])
                .any(|&root| graph.cycle_from(root, colour, &mut self.stack)),
            None => (0..=n).any(|root| graph.cycle_from(root, colour, &mut self.stack)),
        }
    }

    /// Lists the tight edges between active rows and columns in `tight` (rows, then the hub
    /// as row `rows`).
    fn list_tight_edges(&mut self, data: &[f64], tol: f64, source: TightEdges) {
        let m = self.cols;
        let (u, v, col_active) = (&self.u, &self.v, &self.col_active);
        let out = &mut self.tight;
        out.start.clear();
        out.cols.clear();
        for r in 0..self.rows {
            out.start.push(out.cols.len());
            if self.row_active[r] {
                push_tight(out, &data[r * m..(r + 1) * m], u[r], v, col_active, tol, source, r);
            }
        }
        push_hub(out, v, col_active, tol);
    }

    /// Moves row `r` from `cur` to the tight column `j` if `j`'s holder (a row, or a dummy when
    /// `j` is unassigned) can reach `cur` by tight alternating edges through unlocked rows.
    fn reroute(&mut self, r: usize, j: usize, cur: usize) -> bool {
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.col_seen.iter_mut().for_each(|s| *s = 0);
            self.epoch = 1;
        }
        let epoch = self.epoch;
        self.col_seen[j] = epoch;
        self.queue.clear();
        let owner = self.row4col[j];
        let mut hub_entry = NONE;
        if owner == NONE {
            hub_entry = j;
            self.queue.push(HUB);
        } else {
            self.queue.push(owner);
        }
        let mut head = 0;
        let mut found = false;
        'search: while head < self.queue.len() {
            let x = self.queue[head];
            head += 1;
            let node = if x == HUB { self.rows } else { x };
            for e in self.tight.start[node]..self.tight.start[node + 1] {
                let k = self.tight.cols[e];
                if self.col_seen[k] == epoch {
                    continue;
                }
                let holder = self.row4col[k];
                if holder != NONE && self.row_locked[holder] {
                    continue;
                }
                self.col_seen[k] = epoch;
                self.col_parent[k] = x;
                if k == cur {
                    found = true;
                    break 'search;
                }
                if holder != NONE {
                    self.queue.push(holder);
                } else if hub_entry == NONE {
                    hub_entry = k;
                    self.queue.push(HUB);
                }
            }
        }
        if !found {
            return false;
        }
        let mut k = cur;
        while k != j {
            let x = self.col_parent[k];
            if x == HUB {
                self.row4col[k] = NONE;
                k = hub_entry;
            } else {
                self.row4col[k] = x;
                k = std::mem::replace(&mut self.col4row[x], k);
            }
        }
        self.col4row[r] = j;
        self.row4col[j] = r;
        true
    }
}

/// Column lists per row, ascending (compressed rows): each row's finite entries (so scans of
/// a sparse matrix can skip the forbidden ones), or its tight edges.
#[derive(Clone, Debug, Default)]
pub(crate) struct RowLists {
    start: Vec<usize>,
    cols: Vec<usize>,
}

impl RowLists {
    /// The finite entries of `costs`.
    pub(crate) fn finite_entries(costs: &CostMatrix) -> Self {
        let mut lists = Self::default();
        for r in 0..costs.rows() {
            lists.start.push(lists.cols.len());
            lists.cols.extend(
                costs
                    .row(r)
                    .iter()
                    .enumerate()
                    .filter(|(_, &x)| x < INF)
                    .map(|(c, _)| c),
            );
        }
        lists.start.push(lists.cols.len());
        lists
    }

    pub(crate) fn row(&self, r: usize) -> &[usize] {
        &self.cols[self.start[r]..self.start[r + 1]]
    }
}

/// The scratch of one shortest-path search, apart from the solution it searches (which
/// [`LapWorkspace::reaugment_from`] only borrows).
#[derive(Clone, Debug, Default)]
struct Dijkstra {
    frontier: Frontier,
    /// Final distance and predecessor of each column scanned by the last search.
    shortest: Vec<f64>,
    path: Vec<usize>,
    scanned_rows: Vec<usize>,
    scanned_cols: Vec<usize>,
    /// The first unassigned column a re-augmenting search reached (whose dummy row the hub is).
    hub_entry: usize,
}

impl Dijkstra {
    /// Dijkstra over reduced costs `data − u − v` from row `start` (unassigned) to `target`,
    /// through the columns flagged in `active` (`row4col` giving each one's row); returns the
    /// column reached and its distance, or `None` when no path exists or it is longer than
    /// `limit`. On return, `shortest` and `path` hold the final distance and predecessor of
    /// every scanned column.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &mut self,
        data: &[f64],
        u: &[f64],
        v: &[f64],
        row4col: &[usize],
        active: &[bool],
        start: usize,
        target: Target,
        limit: f64,
    ) -> Option<(usize, f64)> {
        let m = v.len();
        self.frontier.reset(active, v);
        self.scanned_rows.clear();
        self.scanned_cols.clear();
        self.hub_entry = NONE;
        let mut min_val = 0.0;
        let mut scan = Scan::Row(start);
        loop {
            let (lowest, mut best) = match scan {
                Scan::Row(i) => self
                    .frontier
                    .relax_and_select(i, min_val - u[i], Some(&data[i * m..(i + 1) * m])),
                Scan::Hub => self.frontier.relax_and_select(HUB, min_val, None),
                Scan::Nothing => self.frontier.select(),
            };
            if best == NONE || lowest > limit {
                return None;
            }
            // Among equals, the column that ends the search.
            if let Target::Column(c0) = target {
                if self.frontier.dist[c0] == lowest {
                    best = c0;
                }
            }
            if let Scan::Row(i) = scan {
                self.scanned_rows.push(i);
            }
            min_val = lowest;
            let j = best;
            self.shortest[j] = lowest;
            self.path[j] = self.frontier.take(j);
            self.scanned_cols.push(j);
            let owner = row4col[j];
            scan = match target {
                Target::AnyFree if owner == NONE => return Some((j, min_val)),
                Target::Column(c0) if j == c0 => return Some((j, min_val)),
                _ if owner != NONE => Scan::Row(owner),
                // An unassigned column in a re-augmentation: its dummy row joins the search.
                _ if self.hub_entry == NONE => {
                    self.hub_entry = j;
                    Scan::Hub
                }
                _ => Scan::Nothing,
            };
        }
    }
}

/// A solved problem as [`LapWorkspace::reaugment_from`] starts from: duals, and the
/// assignment both ways (`col_owner[j]` the row of column `j`, or none).
#[derive(Clone, Copy)]
pub(crate) struct Solved<'a> {
    pub u: &'a [f64],
    pub v: &'a [f64],
    pub row_to_col: &'a [usize],
    pub col_owner: &'a [usize],
}

/// Colours of the depth-first search for cycles: not reached, on the current path, finished.
const NEW: u8 = 0;
const OPEN: u8 = 1;
const DONE: u8 = 2;

/// The graph of [`LapWorkspace::has_tight_cycle`], over the listed tight edges (rows, then
/// the hub as node `rows`).
struct TightGraph<'a> {
    start: &'a [usize],
    cols: &'a [usize],
    col4row: &'a [usize],
    row4col: &'a [usize],
}

impl TightGraph<'_> {
    /// Depth-first search from `root` unless already reached: whether it closes a cycle.
    fn cycle_from(&self, root: usize, colour: &mut [u8], stack: &mut Vec<(usize, usize)>) -> bool {
        let hub = self.col4row.len();
        if colour[root] != NEW {
            return false;
        }
        colour[root] = OPEN;
        stack.clear();
        stack.push((root, self.start[root]));
        while let Some(top) = stack.last_mut() {
            let (node, end) = (top.0, self.start[top.0 + 1]);
            let mut next = NONE;
            while top.1 < end {
                let j = self.cols[top.1];
                top.1 += 1;
                let holder = self.row4col[j];
                let target = if node == hub {
                    holder
                } else if j == self.col4row[node] {
                    continue;
                } else if holder == NONE {
                    hub
                } else {
                    holder
                };
                // A free column in the hub's list: the dummies swap among themselves.
                if target == NONE {
                    continue;
                }
                match colour[target] {
                    OPEN => return true,
                    NEW => {
                        next = target;
                        break;
                    }
                    _ => {}
                }
            }
            if next == NONE {
                colour[node] = DONE;
                stack.pop();
            } else {
                colour[next] = OPEN;
                stack.push((next, self.start[next]));
            }
        }
        false
    }
}

/// A borrowed [`RowLists`]: row `r` is `cols[start[r]..start[r + 1]]`.
#[derive(Clone, Copy)]
pub(crate) struct RowListsRef<'a> {
    pub start: &'a [usize],
    pub cols: &'a [usize],
}

/// Appends the tight edges of row `r` (entries `row`, dual `u`) to `out`.
#[allow(clippy::too_many_arguments)]
fn push_tight(
    out: &mut RowLists,
    row: &[f64],
    u: f64,
    v: &[f64],
    col_active: &[bool],
    tol: f64,
    source: TightEdges,
    r: usize,
) {
    match source {
        TightEdges::Dense => kernels::for_each_within(row, u, v, tol, |k| {
            if col_active[k] {
                out.cols.push(k);
            }
        }),
        TightEdges::Among(finite) => {
            for &k in finite.row(r) {
                if row[k] - u - v[k] <= tol && col_active[k] {
                    out.cols.push(k);
                }
            }
        }
    }
}

/// Closes the rows of `out` and appends the hub's list: the active columns with `v` within
/// `tol` of zero.
fn push_hub(out: &mut RowLists, v: &[f64], col_active: &[bool], tol: f64) {
    out.start.push(out.cols.len());
    out.cols.extend((0..v.len()).filter(|&k| col_active[k] && v[k] >= -tol));
    out.start.push(out.cols.len());
}

/// Which entries [`LapWorkspace::canonicalize`] tests for tightness.
#[derive(Clone, Copy)]
pub(crate) enum TightEdges<'a> {
    /// All of them.
    Dense,
    /// Only these (each row's finite entries).
    Among(&'a RowLists),
}

/// The tentative distances and predecessors of a search, over all columns. Columns that
/// take no part or are already scanned hold NaN, which every comparison rejects: the steps
/// need no branch and no index list, and vectorize.
#[derive(Clone, Debug, Default)]
struct Frontier {
    dist: Vec<f64>,
    pred: Vec<usize>,
    neg_v: Vec<f64>,
    /// The dummy rows' costs.
    zeros: Vec<f64>,
}

impl Frontier {
    /// Starts a search over the active columns.
    fn reset(&mut self, active: &[bool], v: &[f64]) {
        self.dist.clear();
        self.dist
            .extend(active.iter().map(|&on| if on { INF } else { f64::NAN }));
        // A predecessor is only read once its column has a finite distance, so was set.
        self.pred.resize(v.len(), NONE);
        self.neg_v.clear();
        self.neg_v.extend(v.iter().map(|&x| -x));
        if self.zeros.len() != v.len() {
            fill(&mut self.zeros, v.len(), 0.0);
        }
    }

    /// Marks column `j` scanned and returns its predecessor.
    fn take(&mut self, j: usize) -> usize {
        self.dist[j] = f64::NAN;
        self.pred[j]
    }

    /// One Dijkstra step: lowers each column's distance to `base + row[j] − v[j]` (`row`
    /// all zeros when `None`), recording `label` as predecessor, and returns the smallest
    /// distance with its column (the lowest among equals); `(INF, NONE)` if none is finite.
    #[inline(always)]
    fn relax_and_select(&mut self, label: usize, base: f64, row: Option<&[f64]>) -> (f64, usize) {
        let row = row.unwrap_or(&self.zeros);
        kernels::relax_select(&mut self.dist, &mut self.pred, row, &self.neg_v, base, label)
    }

    /// The smallest distance and its column, without relaxing anything.
    fn select(&self) -> (f64, usize) {
        let mut best = (INF, NONE);
        for (j, &t) in self.dist.iter().enumerate() {
            if t < best.0 {
                best = (t, j);
            }
        }
        best
    }
}

fn fill<T: Copy>(buf: &mut Vec<T>, len: usize, value: T) {
    buf.clear();
    buf.resize(len, value);
}

#[cfg(test)]
mod tests {
    use super::super::bench::SplitMix64;
    use super::super::testutil::{assert_valid, enumerate_all, random_matrix};
    use super::*;

    /// Checks the dual certificate of optimality for the rectangular problem: feasibility
    /// `u_i + v_j <= c_ij` on finite entries, `v <= 0`, tightness on assigned entries, `v = 0`
    /// on unassigned columns. Together these prove no assignment is cheaper: for any `σ`,
    /// `Σ c_iσ(i) >= Σ u_i + Σ v_σ(i) >= Σ u_i + Σ_j v_j = cost`.
    fn assert_certificate(costs: &CostMatrix, sol: &LapSolution) {
        let (n, m) = (costs.rows(), costs.cols());
        let tol = 1e-9 * (1.0 + costs.check_entries());
        assert_eq!((sol.u.len(), sol.v.len()), (n, m));
        let mut assigned = vec![false; m];
        for (r, &c) in sol.assignment.row_to_col.iter().enumerate() {
            assigned[c] = true;
            let slack = costs.get(r, c) - sol.u[r] - sol.v[c];
            assert!(slack.abs() <= tol, "assigned ({r},{c}) not tight: {slack}");
        }
        for r in 0..n {
            for c in 0..m {
                let x = costs.get(r, c);
                if x.is_finite() {
                    assert!(sol.u[r] + sol.v[c] <= x + tol, "dual infeasible at ({r},{c})");
                }
            }
        }
        for (c, (&v, &used)) in sol.v.iter().zip(&assigned).enumerate() {
            assert!(v <= tol, "v[{c}] = {v} > 0");
            if !used {
                assert_eq!(v, 0.0, "unassigned column {c} has v = {v}");
            }
        }
        let dual: f64 = sol.u.iter().sum::<f64>() + sol.v.iter().sum::<f64>();
        assert!(
            (dual - sol.assignment.cost).abs() <= tol * n.max(1) as f64,
            "duality gap {dual} vs {}",
            sol.assignment.cost
        );
    }

    fn random_shape(rng: &mut SplitMix64, max: usize) -> (usize, usize) {
        let rows = rng.below(max + 1);
        (rows, rows + rng.below(max + 1 - rows))
    }

    #[test]
    fn matches_brute_force_on_random_matrices() {
        let mut rng = SplitMix64::new(1);
        let mut shapes: Vec<(usize, usize)> = (0..500).map(|_| random_shape(&mut rng, 8)).collect();
        shapes.extend(
            [(3, 7), (5, 8), (8, 8), (7, 8), (1, 8), (4, 4)]
                .iter()
                .flat_map(|&s| std::iter::repeat_n(s, 30)),
        );
        let (mut feasible, mut infeasible) = (0, 0);
        for (i, &(rows, cols)) in shapes.iter().enumerate() {
            let p = if i % 5 == 0 { 0.6 } else { 0.3 };
            let costs = random_matrix(&mut rng, rows, cols, p, false);
            let all = enumerate_all(&costs);
            match solve(&costs) {
                None => {
                    assert!(all.is_empty(), "case {i} ({rows}×{cols}): solver says infeasible");
                    infeasible += 1;
                }
                Some(sol) => {
                    assert!(
                        !all.is_empty(),
                        "case {i}: solver found an assignment where none exists"
                    );
                    assert_valid(&costs, &sol.assignment);
                    assert!(
                        (sol.assignment.cost - all[0].cost).abs() <= 1e-9,
                        "case {i}: not optimal"
                    );
                    if all.len() == 1 || all[1].cost - all[0].cost > 1e-9 {
                        assert_eq!(sol.assignment.row_to_col, all[0].row_to_col, "case {i}");
                    }
                    assert_certificate(&costs, &sol);
                    feasible += 1;
                }
            }
        }
        assert!(
            feasible > 300 && infeasible > 30,
            "{feasible} feasible, {infeasible} infeasible"
        );
    }

    #[test]
    fn integer_costs_give_the_lexicographically_smallest_optimum() {
        let mut rng = SplitMix64::new(2);
        let mut checked = 0;
        for _ in 0..400 {
            let (rows, cols) = random_shape(&mut rng, 7);
            let costs = random_matrix(&mut rng, rows, cols, 0.2, true);
            let all = enumerate_all(&costs);
            let got = solve(&costs);
            assert_eq!(got.is_none(), all.is_empty());
            if let Some(sol) = got {
                assert_eq!(sol.assignment, all[0], "{costs:?}");
                assert_certificate(&costs, &sol);
                checked += 1;
            }
        }
        assert!(checked > 250);
    }

    #[test]
    fn duals_certify_optimality_on_larger_matrices() {
        let mut rng = SplitMix64::new(3);
        for i in 0..60 {
            let rows = 5 + rng.below(40);
            let cols = rows + rng.below(20);
            let costs = random_matrix(&mut rng, rows, cols, [0.0, 0.3, 0.7][i % 3], i % 4 == 0);
            if let Some(sol) = solve(&costs) {
                assert_valid(&costs, &sol.assignment);
                assert_certificate(&costs, &sol);
            }
        }
    }

    #[test]
    fn detects_infeasibility() {
        let inf = f64::INFINITY;
        // A row with no finite entry.
        assert!(solve(&CostMatrix::new(2, 3, vec![1.0, 2.0, 3.0, inf, inf, inf])).is_none());
        // More rows than columns.
        assert!(solve(&CostMatrix::filled(3, 2, 1.0)).is_none());
        // Hall's condition fails: three rows share two columns, a fourth column is free.
        let hall = CostMatrix::from_fn(3, 4, |_, c| if c < 2 { 1.0 } else { inf });
        assert!(solve(&hall).is_none());
        // Everything forbidden.
        assert!(solve(&CostMatrix::filled(4, 6, inf)).is_none());
        // Feasible only through one specific perfect matching.
        let forced = CostMatrix::new(3, 3, vec![5.0, inf, inf, 1.0, 7.0, inf, 1.0, 1.0, 9.0]);
        let sol = solve(&forced).unwrap();
        assert_eq!(sol.assignment.row_to_col, vec![0, 1, 2]);
        assert_eq!(sol.assignment.cost, 21.0);
    }

    #[test]
    fn trivial_shapes() {
        for cols in [0, 3] {
            let sol = solve(&CostMatrix::filled(0, cols, 1.0)).unwrap();
            assert_eq!(
                sol.assignment,
                Assignment {
                    row_to_col: vec![],
                    cost: 0.0
                }
            );
            assert_eq!(sol.v, vec![0.0; cols]);
        }
        let one = solve(&CostMatrix::new(1, 1, vec![-2.5])).unwrap();
        assert_eq!((one.assignment.row_to_col, one.assignment.cost), (vec![0], -2.5));
        assert!(solve(&CostMatrix::new(1, 1, vec![f64::INFINITY])).is_none());
    }

    #[test]
    fn workspace_reuse_matches_fresh_solves() {
        let mut rng = SplitMix64::new(4);
        let mut ws = LapWorkspace::new();
        for _ in 0..200 {
            let (rows, cols) = random_shape(&mut rng, 12);
            let costs = random_matrix(&mut rng, rows, cols, 0.3, false);
            let fresh = solve(&costs);
            let reused = ws.solve(&costs);
            assert_eq!(reused, fresh.as_ref().map(|s| s.assignment.cost));
            if let Some(sol) = fresh {
                assert_eq!(ws.row_to_col(), &sol.assignment.row_to_col[..]);
                assert_eq!((ws.row_duals(), ws.col_duals()), (&sol.u[..], &sol.v[..]));
                for (r, &c) in sol.assignment.row_to_col.iter().enumerate() {
                    assert_eq!(ws.col_owner(c), Some(r));
                }
            }
        }
    }

    #[test]
    #[should_panic(expected = "finite or +inf")]
    fn rejects_nan() {
        solve(&CostMatrix::new(1, 2, vec![0.0, f64::NAN]));
    }
}
