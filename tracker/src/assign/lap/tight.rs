//! Canonicalization: from an optimal assignment to the lexicographically smallest optimal
//! one, over the tight edges (see [`LapWorkspace::canonicalize`]).

use super::super::kernels;
use super::super::matrix::CostMatrix;
use super::{fill, LapWorkspace, HUB, INF, NONE};

impl LapWorkspace {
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
        push_hub(out, v, col_active, tol, self.rows);
        // Without a cycle before, one now must pass through a row whose tight edges or
        // column the search changed (the others' arcs were all there before), or the hub.
        self.settle((!before_tied).then_some(rescan));
    }

    /// Whether the last canonicalization found ties (a cycle of tight edges; see
    /// [`Self::settle`]) — if not, the optimum was unique up to the tolerance.
    pub(crate) fn tied(&self) -> bool {
        self.tied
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
            hub_open: self.cols > n,
        };
        // Colours are stamped with this search's base (values below it are unset), so that
        // only the nodes reached are coloured.
        self.colour_base = self.colour_base.wrapping_add(4);
        if self.colour_base < 4 || self.colour.len() != n + 1 {
            fill(&mut self.colour, n + 1, 0);
            self.colour_base = 4;
        }
        let colour = &mut Colours {
            val: &mut self.colour,
            base: self.colour_base,
        };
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
        push_hub(out, v, col_active, tol, self.rows);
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
    /// Whether any column is free (else nothing leads to the hub).
    hub_open: bool,
}

/// The colours of one cycle search: `base + colour`, anything below `base` not yet set.
struct Colours<'a> {
    val: &'a mut [u32],
    base: u32,
}

impl Colours<'_> {
    fn set(&mut self, node: usize, c: u8) {
        self.val[node] = self.base + u32::from(c);
    }
}

impl TightGraph<'_> {
    /// The colour of `node`, as set or else as it starts: rows whose only tight edge is their
    /// own have no arc, so lie on no cycle; nor does the hub when no column is free, since
    /// only free columns lead to it.
    fn colour(&self, colour: &Colours, node: usize) -> u8 {
        let c = colour.val[node];
        if c >= colour.base {
            return (c - colour.base) as u8;
        }
        let hub = self.col4row.len();
        let arcs = if node == hub {
            self.hub_open
        } else {
            let own = &self.cols[self.start[node]..self.start[node + 1]];
            own.len() > 1 || own.len() == 1 && own[0] != self.col4row[node]
        };
        if arcs {
            NEW
        } else {
            DONE
        }
    }

    /// Depth-first search from `root` unless already reached: whether it closes a cycle.
    fn cycle_from(&self, root: usize, colour: &mut Colours, stack: &mut Vec<(usize, usize)>) -> bool {
        let hub = self.col4row.len();
        if self.colour(colour, root) != NEW {
            return false;
        }
        colour.set(root, OPEN);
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
                match self.colour(colour, target) {
                    OPEN => return true,
                    NEW => {
                        next = target;
                        break;
                    }
                    _ => {}
                }
            }
            if next == NONE {
                colour.set(node, DONE);
                stack.pop();
            } else {
                colour.set(next, OPEN);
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
/// `tol` of zero. Empty for a square problem (`rows` rows): with every column assigned there
/// are no dummy rows, and the hub is neither searched nor on a cycle.
fn push_hub(out: &mut RowLists, v: &[f64], col_active: &[bool], tol: f64, rows: usize) {
    out.start.push(out.cols.len());
    if v.len() > rows {
        out.cols.extend((0..v.len()).filter(|&k| col_active[k] && v[k] >= -tol));
    }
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
