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

mod tight;

use super::kernels;
use super::matrix::{tie_tolerance, Assignment, CostMatrix};
pub(crate) use tight::{RowLists, RowListsRef, TightEdges};

/// "No row" / "no column".
pub(crate) const NONE: usize = usize::MAX;
/// Predecessor label for columns reached through the dummy-row hub.
const HUB: usize = usize::MAX - 1;
const INF: f64 = f64::INFINITY;

/// An optimal assignment with its dual variables.
#[derive(Clone, Debug, PartialEq)]
pub struct LapSolution {
    /// The assignment and its cost.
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
    colour: Vec<u32>,
    colour_base: u32,
    stack: Vec<(usize, usize)>,
    col_seen: Vec<u32>,
    col_parent: Vec<usize>,
    epoch: u32,
    queue: Vec<usize>,
}

impl LapWorkspace {
    /// An empty workspace (its buffers grow to the first problem).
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
        let f = &mut self.sp.frontier;
        if f.zeros.len() != m || f.open.len() != m {
            fill(&mut f.zeros, m, 0.0);
            fill(&mut f.open, m, f64::NEG_INFINITY);
        }
        for (r, row) in data.chunks_exact(m.max(1)).take(n).enumerate() {
            // The first cheapest column (`c − 0 − 0` is `c`, and every column counts).
            let (lo, j) = kernels::masked_min(row, 0.0, &self.sp.frontier.zeros, &self.sp.frontier.open);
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
        // Each column has at most one row, so no branch is needed. (Through slices: a store
        // through `self` could change the vectors' own fields as far as the compiler knows,
        // which made it reload them at every step.)
        let (row_active, col_active) = (&mut self.row_active[..n], &mut self.col_active[..m]);
        // Apart, the rows' flags are one vector operation per 32 rows.
        row_active.iter_mut().zip(&fixed[..n]).for_each(|(a, &f)| *a = !f);
        for (&c, &f) in from.row_to_col.iter().zip(fixed) {
            col_active[c] = !f;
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
        // A complete assignment of a square problem leaves no column unassigned.
        if self.rows == self.cols {
            return false;
        }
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

/// The tentative distances and predecessors of a search, over all columns. Columns that
/// take no part or are already scanned hold NaN, which every comparison rejects: the steps
/// need no branch and no index list, and vectorize.
#[derive(Clone, Debug, Default)]
struct Frontier {
    dist: Vec<f64>,
    pred: Vec<usize>,
    neg_v: Vec<f64>,
    /// The dummy rows' costs, and `−∞` everywhere (no column masked; see `kernels::masked_min`).
    zeros: Vec<f64>,
    open: Vec<f64>,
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
mod tests;
