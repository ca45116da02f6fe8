//! The k best assignments by Murty's partitioning, with the speed-ups of Miller, Stone & Cox
//! (1997, "Optimizing Murty's ranked assignment method") and a few more.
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
//!   shortest path, `LapWorkspace::reaugment_from`) gives its optimum, instead of a full
//!   solve. The search reads the parent's stored solution in place; only a child it finds
//!   is copied.
//! * Children are not solved when created. Each gets a lower bound: the parent's cost plus
//!   the freed row's slack (its smallest reduced cost elsewhere) plus the cheapest way into
//!   the freed column, two distinct edges of the augmenting path. An expanded node keeps its
//!   children sorted by bound and only the cheapest unsolved one waits in the queue; a child
//!   is solved when its bound reaches the front, and most never are.
//! * The rows are partitioned in decreasing order of slack: the first children, which fix
//!   the fewest rows and so are the largest subproblems, are the ones least likely to be
//!   needed, and every later child fixes progressively more rows. A node reuses its
//!   parent's slack for each row its search left alone.
//! * Nothing dearer than needed is solved: the k cheapest nodes found so far bound the k-th
//!   assignment of the output, so a child bounded above that is dropped, and a search stops
//!   as soon as its distance passes it.
//! * Breaking ties (below) is left until a solved child reaches the front, keyed meanwhile
//!   by a lower bound of its cost, and then checks only what the search changed.
//! * No allocation per node: solutions, duals and lists live in flat arrays, in a workspace
//!   kept per thread.
//!
//! Ties: each subproblem's solution is its lexicographically smallest optimum, and the queue
//! orders by (cost, `row_to_col`), so the output is exactly the first k of all feasible
//! assignments sorted by cost and then `row_to_col` — the same list on every run, whichever
//! way it is computed (see [`super::components::k_best`]). Costs that agree to within about
//! `1e-10` of the largest finite entry count as tied; exactly representable sums (integer
//! costs, say) are ranked exactly.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::kernels;
use super::lap::{LapWorkspace, RowLists, RowListsRef, Solved, TightEdges};
use super::matrix::{tie_tolerance, Assignment, CostMatrix};

/// Up to `k` assignments of `costs`, the cheapest first, each distinct: exactly the first `k`
/// of all feasible assignments sorted by cost and then lexicographically by `row_to_col`
/// (fewer when fewer exist; none when the problem is infeasible or `rows > cols`), up to the
/// tie tolerance described in the module documentation. Panics on NaN or −∞ entries.
pub fn murty_k_best(costs: &CostMatrix, k: usize) -> Vec<Assignment> {
    with_workspace(|ws| murty_k_best_in(costs, k, ws))
}

thread_local! {
    static WORKSPACE: std::cell::RefCell<MurtyWorkspace> = std::cell::RefCell::default();
}

/// Runs `f` with this thread's workspace (a fresh one if that is in use), so that repeated
/// calls reuse its buffers instead of allocating them anew.
pub(crate) fn with_workspace<T>(f: impl FnOnce(&mut MurtyWorkspace) -> T) -> T {
    WORKSPACE.with(|cell| match cell.try_borrow_mut() {
        Ok(mut ws) => f(&mut ws),
        Err(_) => f(&mut MurtyWorkspace::default()),
    })
}

/// The buffers of [`murty_k_best`], kept by callers that rank many small matrices in a row.
#[derive(Default)]
pub(crate) struct MurtyWorkspace {
    lap: LapWorkspace,
    /// The node whose solution `lap` holds as stored (whichever rows it has fixed).
    loaded: Option<usize>,
    /// The matrix with the current subproblem's forbidden pairs set to infinity.
    work: Vec<f64>,
    finite: RowLists,
    /// Whether every entry is finite (tight edges are then looked for without `finite`).
    dense: bool,
    nodes: Vec<Node>,
    /// Per stored node, in node order: its assignment and duals (`n`, `n` and `m` entries)
    /// and which rows it fixes (`n`). Its forbidden pairs, the rows its re-augmentation
    /// scanned and its tight edges are runs of the next four.
    sol_cols: Vec<usize>,
    /// The row of each column (`m` per node).
    sol_owner: Vec<usize>,
    sol_u: Vec<f64>,
    sol_v: Vec<f64>,
    fixed: Vec<bool>,
    forbidden: Vec<(usize, usize)>,
    scanned: Vec<usize>,
    /// Row by row (`n + 1` offsets into the node's run of `tight_cols`).
    tight_start: Vec<usize>,
    tight_cols: Vec<usize>,
    expanded: Vec<Expanded>,
    /// The partition orders of the expanded nodes, concatenated.
    orders: Vec<usize>,
    /// The queued children of the expanded nodes, concatenated: per node, key (as
    /// [`ordered_bits`]) and position packed, in increasing order.
    children: Vec<u128>,
    expanded_slack: Vec<(f64, usize)>,
    queue: Vec<Entry>,
    /// Upper bounds of the costs of the `k` cheapest nodes stored so far (a max-heap).
    cheapest: BinaryHeap<TotalF64>,
    // Scratch for one expansion or child.
    pen: Vec<f64>,
    /// Per free row of the node being expanded: its slack, the row, the column attaining it;
    /// in partition order, and by row; and the sort keys of the order.
    ranked: Vec<(f64, usize, usize)>,
    slack_at: Vec<(f64, usize)>,
    sort_keys: Vec<u128>,
    /// Rows and columns the node being expanded was scanned on (all false in between).
    row_mark: Vec<bool>,
    col_mark: Vec<bool>,
    child_fixed: Vec<bool>,
    child_forbidden: Vec<(usize, usize)>,
}

/// [`murty_k_best`] with the caller's buffers.
pub(crate) fn murty_k_best_in(costs: &CostMatrix, k: usize, ws: &mut MurtyWorkspace) -> Vec<Assignment> {
    if k == 0 {
        return Vec::new();
    }
    let Some(cost) = ws.lap.solve(costs) else {
        return Vec::new();
    };
    let tol = tie_tolerance(ws.lap.scale());
    ws.start(costs, k);
    let (n, m) = (costs.rows(), costs.cols());
    let mut murty = Murty {
        costs,
        n,
        m,
        k,
        tol,
        // Bounds are lowered by this much so that rounding, or the tie tolerance letting an
        // optimum cost up to `tol` more per edge, never puts them above the true cost.
        margin: (n + m + 1) as f64 * tol,
        next_seq: 0,
        ws,
    };
    let root = murty.store(cost, cost, usize::MAX, usize::MAX);
    murty.keep_tight(root);
    murty.push(cost, Kind::Solved(root));
    murty.run()
}

/// A stored subproblem with an optimal solution; its arrays are in the workspace.
struct Node {
    /// The cost of its solution once settled, a lower bound of it before.
    cost: f64,
    /// The node it was re-augmented from.
    parent: usize,
    /// Its forbidden pairs: `forbidden[start..start + len]`.
    forbidden: (usize, usize),
    /// The rows and then the columns its re-augmentation scanned, `scanned[start..]`, as
    /// (start, rows, columns); `None` if that shifted every dual.
    scanned: Option<(usize, usize, usize)>,
    /// The expanded node it is a child of.
    parent_expanded: usize,
    /// Once settled: where its tight edges start in `tight_start` and `tight_cols`, and
    /// whether they have a cycle (it has tied optima).
    tight: (usize, usize),
    tied: bool,
}

/// A reported node, kept as the parent of its children.
struct Expanded {
    node: usize,
    /// Where the slack of each of its rows, and the column attaining it, start in
    /// `expanded_slack` (`n` entries).
    slack_at: usize,
    /// The free rows in partition order, `orders[start..start + len]`: child `pos` fixes
    /// `order[..pos]` and forbids `order[pos]`'s column.
    order: (usize, usize),
    /// Its children worth queueing, `children[next..end]` not yet in the queue: only the
    /// cheapest of those is, so the queue holds one entry per expanded node, not one per
    /// child.
    next: usize,
    end: usize,
}

#[derive(Clone, Copy)]
enum Kind {
    /// The cheapest child not yet solved of an expanded node; its key is a lower bound of
    /// its cost.
    Next(usize),
    /// A solved child whose optimum is not yet made the lexicographically smallest; its key
    /// is a lower bound of that one's cost.
    Unsettled(usize),
    /// A settled node; its key is its cost.
    Solved(usize),
}

/// A queue entry: `key` is the `f64` key as an integer of the same total order, and `seq`
/// (push order) breaks ties between bounds.
#[derive(Clone, Copy)]
struct Entry {
    key: u64,
    seq: usize,
    kind: Kind,
}

/// An `f64` ordered by `total_cmp`.
#[derive(Clone, Copy, PartialEq)]
struct TotalF64(f64);

impl Eq for TotalF64 {}

impl PartialOrd for TotalF64 {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for TotalF64 {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// The inverse of [`ordered_bits`].
fn from_ordered_bits(b: u64) -> f64 {
    f64::from_bits(if b >> 63 == 1 { b & !(1 << 63) } else { !b })
}

/// `x` as an integer that orders like `f64::total_cmp`.
fn ordered_bits(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 {
        !b
    } else {
        b | 1 << 63
    }
}

impl MurtyWorkspace {
    /// Empties the buffers for a run on `costs`, whose solution is in `lap`.
    fn start(&mut self, costs: &CostMatrix, k: usize) {
        let (n, m) = (costs.rows(), costs.cols());
        self.loaded = None;
        self.work.clear();
        self.work.extend_from_slice(costs.data());
        self.dense = costs.data().iter().all(|x| x.is_finite());
        if !self.dense {
            self.finite = RowLists::finite_entries(costs);
        }
        // Room for the nodes a run usually stores, so that the arrays rarely move.
        let nodes = 3 * k.min(1 << 12) + 8;
        self.nodes.clear();
        self.nodes.reserve(nodes);
        for (buf, len) in [
            (&mut self.sol_cols, n),
            (&mut self.scanned, n),
            (&mut self.sol_owner, m),
        ] {
            buf.clear();
            buf.reserve(nodes * len);
        }
        for (buf, len) in [(&mut self.sol_u, n), (&mut self.sol_v, m)] {
            buf.clear();
            buf.reserve(nodes * len);
        }
        self.fixed.clear();
        self.fixed.reserve(nodes * n);
        self.forbidden.clear();
        self.forbidden.reserve(nodes * 4);
        let expanded = k.min(1 << 12) + 1;
        self.tight_start.clear();
        self.tight_start.reserve(expanded * (n + 1));
        self.tight_cols.clear();
        self.tight_cols.reserve(expanded * 3 * n);
        self.expanded.clear();
        self.expanded.reserve(expanded);
        self.orders.clear();
        self.orders.reserve(expanded * n);
        self.children.clear();
        self.children.reserve(expanded * n);
        self.expanded_slack.clear();
        self.expanded_slack.reserve(expanded * n);
        self.queue.clear();
        self.queue.reserve(expanded * n / 2);
        self.cheapest.clear();
        self.cheapest.reserve(expanded + 1);
        self.child_fixed.clear();
        self.child_fixed.resize(n, false);
        self.child_forbidden.clear();
    }
}

struct Murty<'a> {
    ws: &'a mut MurtyWorkspace,
    costs: &'a CostMatrix,
    n: usize,
    m: usize,
    k: usize,
    tol: f64,
    margin: f64,
    next_seq: usize,
}

impl Murty<'_> {
    fn run(&mut self) -> Vec<Assignment> {
        let mut out = Vec::with_capacity(self.k.min(1 << 12));
        while let Some(item) = self.pop() {
            match item.kind {
                Kind::Next(parent) => {
                    let e = &mut self.ws.expanded[parent];
                    let pos = self.ws.children[e.next] as u64 as usize;
                    e.next += 1;
                    // A child dearer than the k-th cheapest node found cannot be reported,
                    // nor can the ones after it.
                    let worst = self.worst_needed();
                    if item.key > ordered_bits(worst) {
                        continue;
                    }
                    self.offer(parent, worst);
                    if let Some(node) = self.solve_child(parent, pos, worst) {
                        self.push(self.ws.nodes[node].cost, Kind::Unsettled(node));
                    }
                }
                Kind::Unsettled(node) => {
                    let cost = self.settle(node);
                    self.push(cost, Kind::Solved(node));
                }
                Kind::Solved(node) => {
                    out.push(Assignment {
                        row_to_col: self.cols(node).to_vec(),
                        cost: self.ws.nodes[node].cost,
                    });
                    if out.len() == self.k {
                        break;
                    }
                    self.expand(node);
                }
            }
        }
        // Already in order, except that costs within the tie tolerance may have come out
        // lexicographically rather than by their exact values.
        out.sort_by(Assignment::rank_cmp);
        out
    }

    /// An upper bound of the cost of the k-th cheapest node stored so far (infinite while
    /// fewer than `k`): the output is among the nodes at most this dear, so nothing dearer
    /// needs solving.
    fn worst_needed(&self) -> f64 {
        if self.ws.cheapest.len() < self.k {
            f64::INFINITY
        } else {
            self.ws.cheapest.peek().map_or(f64::INFINITY, |c| c.0)
        }
    }

    fn cols(&self, node: usize) -> &[usize] {
        &self.ws.sol_cols[node * self.n..(node + 1) * self.n]
    }

    /// Stores the solution in `lap` as a new node re-augmented from `parent` (a child of
    /// expanded node `parent_expanded`), with cost (or a lower bound) `cost` and an upper
    /// bound `most`, fixing the rows flagged in `child_fixed` and forbidding
    /// `child_forbidden`.
    fn store(&mut self, cost: f64, most: f64, parent: usize, parent_expanded: usize) -> usize {
        let ws = &mut *self.ws;
        let id = ws.nodes.len();
        ws.sol_cols.extend_from_slice(ws.lap.row_to_col());
        ws.sol_owner.extend_from_slice(ws.lap.col_owners());
        ws.sol_u.extend_from_slice(ws.lap.row_duals());
        ws.sol_v.extend_from_slice(ws.lap.col_duals());
        ws.fixed.extend_from_slice(&ws.child_fixed);
        let start = ws.forbidden.len();
        ws.forbidden.extend_from_slice(&ws.child_forbidden);
        let scanned = ws.lap.reaugmented().map(|(rows, cols)| {
            let s = ws.scanned.len();
            ws.scanned.extend_from_slice(rows);
            ws.scanned.extend_from_slice(cols);
            (s, rows.len(), cols.len())
        });
        ws.nodes.push(Node {
            cost,
            parent,
            parent_expanded,
            forbidden: (start, ws.child_forbidden.len()),
            scanned,
            tight: (usize::MAX, usize::MAX),
            tied: true,
        });
        ws.cheapest.push(TotalF64(most));
        if ws.cheapest.len() > self.k {
            ws.cheapest.pop();
        }
        id
    }

    /// Keeps the tight edges that `lap` listed for `node`, which its children start from.
    fn keep_tight(&mut self, node: usize) {
        let ws = &mut *self.ws;
        let tight = ws.lap.tight_rows();
        ws.nodes[node].tight = (ws.tight_start.len(), ws.tight_cols.len());
        ws.nodes[node].tied = ws.lap.tied();
        ws.tight_start.extend_from_slice(tight.start);
        ws.tight_cols.extend_from_slice(&tight.cols[..tight.start[self.n]]);
    }

    /// Loads `node`'s solution into `lap`, with the rows in `fixed` fixed.
    fn load(ws: &mut MurtyWorkspace, node: usize, n: usize, m: usize, fixed: &[bool]) {
        if ws.loaded == Some(node) {
            ws.lap.set_fixed(fixed);
        } else {
            ws.lap.load(
                &ws.sol_u[node * n..(node + 1) * n],
                &ws.sol_v[node * m..(node + 1) * m],
                &ws.sol_cols[node * n..(node + 1) * n],
                fixed,
            );
            ws.loaded = Some(node);
        }
    }

    /// Makes `node`'s solution the lexicographically smallest optimum of its subproblem
    /// (starting from its parent's tight edges) and its cost exact; returns the cost.
    fn settle(&mut self, node: usize) -> f64 {
        let (n, m) = (self.n, self.m);
        let ws = &mut *self.ws;
        let mut fixed = std::mem::take(&mut ws.child_fixed);
        fixed.copy_from_slice(&ws.fixed[node * n..(node + 1) * n]);
        Self::load(ws, node, n, m, &fixed);
        ws.child_fixed = fixed;
        let (fs, fl) = ws.nodes[node].forbidden;
        forbid(&mut ws.work, m, &ws.forbidden[fs..fs + fl]);
        let parent = &ws.nodes[ws.nodes[node].parent];
        let ((ts, tc), parent_tied) = (parent.tight, parent.tied);
        let before = RowListsRef {
            start: &ws.tight_start[ts..ts + n + 1],
            cols: &ws.tight_cols[tc..],
        };
        let rescan = ws.nodes[node].scanned.map(|(s, l, _)| &ws.scanned[s..s + l]);
        let source = if ws.dense {
            TightEdges::Dense
        } else {
            TightEdges::Among(&ws.finite)
        };
        ws.lap
            .canonicalize_from(&ws.work, self.tol, source, before, rescan, parent_tied);
        restore(&mut ws.work, self.costs, &ws.forbidden[fs..fs + fl]);
        // Without ties nothing moved.
        if ws.lap.tied() {
            ws.sol_cols[node * n..(node + 1) * n].copy_from_slice(ws.lap.row_to_col());
            ws.sol_owner[node * m..(node + 1) * m].copy_from_slice(ws.lap.col_owners());
        }
        let cost = self.costs.assignment_cost(ws.lap.row_to_col());
        ws.nodes[node].cost = cost;
        self.keep_tight(node);
        cost
    }

    /// Queues the children partitioning `node`'s subproblem minus its own assignment.
    ///
    /// Child `pos` forbids row `t = order[pos]` its column `c0` and fixes `order[..pos]`. Its
    /// first bound is the parent's cost plus `t`'s slack; children whose bound is already
    /// above the k-th cheapest node are not queued at all.
    fn expand(&mut self, node: usize) {
        let (n, m) = (self.n, self.m);
        let worst = self.worst_needed();
        let ws = &mut *self.ws;
        let (fs, fl) = ws.nodes[node].forbidden;
        forbid(&mut ws.work, m, &ws.forbidden[fs..fs + fl]);
        let cols = &ws.sol_cols[node * n..(node + 1) * n];
        let fixed = &ws.fixed[node * n..(node + 1) * n];
        let (u, v) = (&ws.sol_u[node * n..(node + 1) * n], &ws.sol_v[node * m..(node + 1) * m]);
        // pen[j]: −∞ on the columns a free row may take, +∞ on the others.
        ws.pen.clear();
        ws.pen.resize(m, f64::NEG_INFINITY);
        for r in (0..n).filter(|&r| fixed[r]) {
            ws.pen[cols[r]] = f64::INFINITY;
        }
        // A row that this node's search did not scan, with its column unchanged, has the
        // slack it had in the parent if the column attaining that is unscanned and still free:
        // its reduced costs are the parent's on unscanned columns and higher on scanned ones.
        let Node {
            parent,
            parent_expanded,
            scanned,
            ..
        } = ws.nodes[node];
        let known = scanned.filter(|_| parent_expanded != usize::MAX).map(|(s, lr, lc)| {
            ws.row_mark.resize(n, false);
            ws.col_mark.resize(m, false);
            ws.scanned[s..s + lr].iter().for_each(|&r| ws.row_mark[r] = true);
            ws.scanned[s + lr..s + lr + lc]
                .iter()
                .for_each(|&c| ws.col_mark[c] = true);
            let e = &ws.expanded[parent_expanded];
            (
                &ws.expanded_slack[e.slack_at..e.slack_at + n],
                &ws.sol_cols[parent * n..(parent + 1) * n],
            )
        });
        ws.sort_keys.clear();
        ws.slack_at.resize(n, (0.0, 0));
        for r in (0..n).filter(|&r| !fixed[r]) {
            let reuse = known.and_then(|(before, old_cols)| {
                let (s, at) = before[r];
                let still = s == f64::INFINITY || !ws.col_mark[at] && ws.pen[at] == f64::NEG_INFINITY;
                (!ws.row_mark[r] && old_cols[r] == cols[r] && still).then_some((s, at))
            });
            let (s, at) = match reuse {
                Some(known) => known,
                None => row_slack(&ws.work[r * m..(r + 1) * m], u[r], v, &mut ws.pen, cols[r]),
            };
            ws.slack_at[r] = (s, at);
            ws.sort_keys.push(u128::from(!ordered_bits(s)) << 64 | r as u128);
        }
        if let Some((s, lr, lc)) = scanned.filter(|_| known.is_some()) {
            ws.scanned[s..s + lr].iter().for_each(|&r| ws.row_mark[r] = false);
            ws.scanned[s + lr..s + lr + lc]
                .iter()
                .for_each(|&c| ws.col_mark[c] = false);
        }
        // Decreasing slack, then increasing row (a strict order, so unstable sorting is exact).
        ws.sort_keys.sort_unstable();
        ws.ranked.clear();
        ws.ranked.extend(ws.sort_keys.iter().map(|&key| {
            let r = key as u64 as usize;
            (ws.slack_at[r].0, r, ws.slack_at[r].1)
        }));
        let parent = ws.expanded.len();
        let start = ws.orders.len();
        ws.orders.extend(ws.ranked.iter().map(|&(_, r, _)| r));
        let slack_at = ws.expanded_slack.len();
        ws.expanded_slack.extend_from_slice(&ws.slack_at[..n]);
        ws.expanded.push(Expanded {
            node,
            slack_at,
            order: (start, ws.ranked.len()),
            next: 0,
            end: 0,
        });
        let cost = ws.nodes[node].cost;
        // How far above `cost` a child may be bounded and still matter.
        let room = worst - cost + self.margin;
        let first = ws.children.len();
        for pos in 0..ws.ranked.len() {
            let (mut s, t, at) = ws.ranked[pos];
            let c0 = cols[t];
            if s < f64::INFINITY && s <= room {
                // The slack over the columns still open: the same unless its best column went.
                if ws.pen[at] == f64::INFINITY {
                    s = row_slack(&ws.work[t * m..(t + 1) * m], u[t], v, &mut ws.pen, c0).0;
                }
                if s <= room {
                    let rest = &ws.orders[start + pos + 1..start + ws.ranked.len()];
                    let s = s + entry_slack(&ws.work, m, u, v, c0, rest);
                    if s <= room {
                        let key = cost + s.max(0.0) - self.margin;
                        ws.children.push(u128::from(ordered_bits(key)) << 64 | pos as u128);
                    }
                }
            }
            ws.pen[c0] = f64::INFINITY;
        }
        restore(&mut ws.work, self.costs, &ws.forbidden[fs..fs + fl]);
        ws.children[first..].sort_unstable();
        let e = ws.expanded.last_mut().expect("just pushed");
        (e.next, e.end) = (first, ws.children.len());
        self.offer(parent, worst);
    }

    /// Queues the next child of expanded node `parent`, if it has one not dearer than `worst`.
    fn offer(&mut self, parent: usize, worst: f64) {
        let ws = &mut *self.ws;
        let e = &ws.expanded[parent];
        if e.next < e.end {
            let key = from_ordered_bits((ws.children[e.next] >> 64) as u64);
            if key <= worst {
                push(
                    &mut ws.queue,
                    &ws.sol_cols,
                    self.n,
                    &mut self.next_seq,
                    key,
                    Kind::Next(parent),
                );
            }
        }
    }

    /// Solves child `pos` of expanded node `parent`, starting from the parent's solution, and
    /// stores it unsettled; `None` if it is infeasible or dearer than `worst`.
    fn solve_child(&mut self, parent: usize, pos: usize, worst: f64) -> Option<usize> {
        let (n, m) = (self.n, self.m);
        let ws = &mut *self.ws;
        let Expanded {
            node: p,
            order: (os, _),
            ..
        } = ws.expanded[parent];
        let order = &ws.orders[os..os + pos + 1];
        let t = order[pos];
        let c0 = ws.sol_cols[p * n + t];
        ws.child_fixed.copy_from_slice(&ws.fixed[p * n..(p + 1) * n]);
        for &r in &order[..pos] {
            ws.child_fixed[r] = true;
        }
        let (fs, fl) = ws.nodes[p].forbidden;
        ws.child_forbidden.clear();
        let inherited = ws.forbidden[fs..fs + fl].iter().filter(|&&(r, _)| !ws.child_fixed[r]);
        ws.child_forbidden.extend(inherited);
        ws.child_forbidden.push((t, c0));
        forbid(&mut ws.work, m, &ws.child_forbidden);
        // How much dearer than its parent the child may be and still matter.
        let limit = worst - ws.nodes[p].cost + self.margin;
        let from = Solved {
            u: &ws.sol_u[p * n..(p + 1) * n],
            v: &ws.sol_v[p * m..(p + 1) * m],
            row_to_col: &ws.sol_cols[p * n..(p + 1) * n],
            col_owner: &ws.sol_owner[p * m..(p + 1) * m],
        };
        let found = ws.lap.reaugment_from(&ws.work, from, &ws.child_fixed, t, limit);
        restore(&mut ws.work, self.costs, &ws.child_forbidden);
        if !found {
            return None;
        }
        let found = self.costs.assignment_cost(ws.lap.row_to_col());
        if found - self.margin > worst {
            return None;
        }
        let node = self.store(found - self.margin, found + self.margin, p, parent);
        self.ws.loaded = Some(node);
        Some(node)
    }

    fn push(&mut self, key: f64, kind: Kind) {
        push(
            &mut self.ws.queue,
            &self.ws.sol_cols,
            self.n,
            &mut self.next_seq,
            key,
            kind,
        );
    }

    /// Removes and returns the first entry of the queue.
    fn pop(&mut self) -> Option<Entry> {
        let ws = &mut *self.ws;
        let q = &mut ws.queue;
        let last = q.pop()?;
        if q.is_empty() {
            return Some(last);
        }
        let top = std::mem::replace(&mut q[0], last);
        let (mut i, len) = (0, q.len());
        loop {
            let (l, r) = (2 * i + 1, 2 * i + 2);
            if l >= len {
                break;
            }
            let mut c = l;
            if r < len && before(&q[r], &q[l], &ws.sol_cols, self.n) {
                c = r;
            }
            if !before(&q[c], &q[i], &ws.sol_cols, self.n) {
                break;
            }
            q.swap(i, c);
            i = c;
        }
        Some(top)
    }
}

/// Queue order: smaller key first; at equal keys bounds (pending and unsettled children)
/// come before settled nodes (their optimum may equal the key and be lexicographically
/// smaller), bounds in push order, settled nodes by `row_to_col`. A strict total order, so
/// the pops do not depend on how the heap is built.
#[inline]
fn before(a: &Entry, b: &Entry, sol_cols: &[usize], n: usize) -> bool {
    if a.key != b.key {
        return a.key < b.key;
    }
    match (a.kind, b.kind) {
        (Kind::Solved(x), Kind::Solved(y)) => sol_cols[x * n..(x + 1) * n] < sol_cols[y * n..(y + 1) * n],
        (Kind::Solved(_), _) => false,
        (_, Kind::Solved(_)) => true,
        _ => a.seq < b.seq,
    }
}

/// Adds an entry to the binary heap `q` (ordered by [`before`]).
fn push(q: &mut Vec<Entry>, sol_cols: &[usize], n: usize, seq: &mut usize, key: f64, kind: Kind) {
    q.push(Entry {
        key: ordered_bits(key),
        seq: *seq,
        kind,
    });
    *seq += 1;
    let mut i = q.len() - 1;
    while i > 0 {
        let parent = (i - 1) / 2;
        if !before(&q[i], &q[parent], sol_cols, n) {
            break;
        }
        q.swap(i, parent);
        i = parent;
    }
}

/// How much entering a child's freed column `c0` costs at least, in its parent's reduced
/// costs (`rest` holding the rows still free after the freed one): the child's optimum is
/// the parent's plus a shortest alternating path from the freed row to `c0` (all reduced
/// costs non-negative), which leaves that row by an edge other than the forbidden one (its
/// slack) and enters `c0` from a row still free or, at `−v[c0]`, from the dummy rows of the
/// unassigned columns: two distinct edges, so the two bounds add.
fn entry_slack(work: &[f64], m: usize, u: &[f64], v: &[f64], c0: usize, rest: &[usize]) -> f64 {
    let (col, vc) = (&work[c0..], v[c0]);
    let mut into = if m > u.len() { -vc } else { f64::INFINITY };
    for &i in rest {
        let x = col[i * m] - u[i] - vc;
        into = if x < into { x } else { into };
    }
    into
}

/// Smallest reduced cost `row[j] − u − v[j]` over the columns `j ≠ own` with `pen[j] = −∞`
/// (the others have `+∞`), and the first column attaining it: how much forbidding `own`
/// costs at least.
fn row_slack(row: &[f64], u: f64, v: &[f64], pen: &mut [f64], own: usize) -> (f64, usize) {
    let keep = std::mem::replace(&mut pen[own], f64::INFINITY);
    let best = kernels::masked_min(row, u, v, pen);
    pen[own] = keep;
    best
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
mod tests;
