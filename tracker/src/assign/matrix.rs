//! The cost matrix and assignment types shared by every solver in [`crate::assign`].
//!
//! Costs are `f64`, row-major, with `f64::INFINITY` marking a forbidden pairing (outside a
//! gate, or another marker's "missed" column). NaN and −∞ have no meaning as costs and are
//! rejected by the solvers' entry points.

use std::cmp::Ordering;

/// A dense, row-major `rows × cols` matrix of assignment costs; `f64::INFINITY` = forbidden.
#[derive(Clone, Debug, PartialEq)]
pub struct CostMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl CostMatrix {
    /// Wraps row-major `data`. Panics unless `data.len() == rows * cols`.
    pub fn new(rows: usize, cols: usize, data: Vec<f64>) -> Self {
        assert_eq!(
            data.len(),
            rows * cols,
            "CostMatrix::new: data has {} entries, expected {rows}×{cols}",
            data.len()
        );
        Self { rows, cols, data }
    }

    /// A matrix with every entry equal to `value` (e.g. `f64::INFINITY`, to be filled in).
    pub fn filled(rows: usize, cols: usize, value: f64) -> Self {
        Self::new(rows, cols, vec![value; rows * cols])
    }

    /// A matrix whose entry `(r, c)` is `f(r, c)`.
    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> f64) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for r in 0..rows {
            for c in 0..cols {
                data.push(f(r, c));
            }
        }
        Self { rows, cols, data }
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The row-major entries.
    pub fn data(&self) -> &[f64] {
        &self.data
    }

    /// Row `r` as a slice of `cols` entries.
    pub fn row(&self, r: usize) -> &[f64] {
        &self.data[r * self.cols..(r + 1) * self.cols]
    }

    /// Entry (r, c); panics outside the matrix.
    pub fn get(&self, r: usize, c: usize) -> f64 {
        assert!(
            r < self.rows && c < self.cols,
            "CostMatrix::get({r}, {c}) out of {}×{}",
            self.rows,
            self.cols
        );
        self.data[r * self.cols + c]
    }

    /// Sets entry (r, c); panics outside the matrix.
    pub fn set(&mut self, r: usize, c: usize, value: f64) {
        assert!(
            r < self.rows && c < self.cols,
            "CostMatrix::set({r}, {c}) out of {}×{}",
            self.rows,
            self.cols
        );
        self.data[r * self.cols + c] = value;
    }

    /// Whether `(r, c)` may be assigned (its cost is finite).
    pub fn is_allowed(&self, r: usize, c: usize) -> bool {
        self.get(r, c) < f64::INFINITY
    }

    /// The cost of `row_to_col`, summed in row order. Every solver reports costs through this
    /// one function, so the same assignment always gets bit-identical cost.
    pub fn assignment_cost(&self, row_to_col: &[usize]) -> f64 {
        assert_eq!(
            row_to_col.len(),
            self.rows,
            "assignment_cost: one column per row expected"
        );
        let rows = self.data.chunks_exact(self.cols.max(1));
        row_to_col.iter().zip(rows).fold(0.0, |acc, (&c, row)| acc + row[c])
    }

    /// Panics on NaN or −∞ entries; returns the largest magnitude of the finite entries (the
    /// scale that the solvers' tie tolerance is relative to).
    pub(crate) fn check_entries(&self) -> f64 {
        // Four lanes without branches, so that it vectorizes (the largest magnitude is the
        // same in any order).
        let (mut lanes, mut valid) = ([0.0_f64; 4], true);
        let mut visit = |lane: &mut f64, x: f64| {
            let size = x.abs();
            let finite = size < f64::INFINITY;
            let s = if finite { size } else { 0.0 };
            *lane = if s > *lane { s } else { *lane };
            valid &= finite | (x == f64::INFINITY);
        };
        let chunks = self.data.chunks_exact(4);
        for &x in chunks.remainder() {
            visit(&mut lanes[0], x);
        }
        for c in chunks {
            for (lane, &x) in lanes.iter_mut().zip(c) {
                visit(lane, x);
            }
        }
        let scale = lanes.iter().fold(0.0_f64, |a, &b| if b > a { b } else { a });
        if !valid {
            let x = self
                .data
                .iter()
                .find(|x| !(x.abs() < f64::INFINITY || **x == f64::INFINITY));
            panic!(
                "cost matrix entries must be finite or +inf, found {}",
                x.expect("invalid")
            );
        }
        scale
    }
}

/// Reduced costs within this (relative to the largest finite cost) of zero count as zero:
/// assignments whose costs differ by less than about `1e-10 × scale` are treated as tied and
/// ordered by `row_to_col`. Exactly representable costs (e.g. integers) are never affected.
pub(crate) fn tie_tolerance(scale: f64) -> f64 {
    1e-10 * scale
}

/// One assignment of every row to a distinct column.
#[derive(Clone, Debug, PartialEq)]
pub struct Assignment {
    /// `row_to_col[r]` is the column assigned to row `r`.
    pub row_to_col: Vec<usize>,
    /// Total cost, as computed by [`CostMatrix::assignment_cost`].
    pub cost: f64,
}

impl Assignment {
    /// The ranking every k-best list is sorted by: cost ascending, then `row_to_col`
    /// lexicographically (so tied costs come out in a fixed order).
    pub fn rank_cmp(&self, other: &Self) -> Ordering {
        self.cost
            .total_cmp(&other.cost)
            .then_with(|| self.row_to_col.cmp(&other.row_to_col))
    }
}
