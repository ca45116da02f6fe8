//! Data association: which detection belongs to which marker.
//!
//! Each camera frame gives a cost matrix of markers (rows) × detections plus one "missed"
//! column per marker; the multiple hypothesis tracker needs the k cheapest ways to assign
//! every marker a distinct column, and then the best combinations across cameras.
//!
//! * [`lap`] — the optimal assignment of a rectangular matrix (shortest augmenting paths),
//!   with dual variables that certify it and let related problems be re-solved cheaply.
//! * [`murty`] — the k best assignments (Murty's partitioning with Miller–Stone–Cox speed-ups).
//! * [`components`](mod@components) — splitting a matrix into independent blocks; [`k_best`] ranks each block
//!   separately and merges, with the same result as [`murty_k_best`] on the whole.
//! * [`merge`] — the J best combinations of several sorted lists (one per camera).
//! * [`bench`](mod@bench) — seeded synthetic matrices for benchmarks.
//!
//! Costs are `f64` with `f64::INFINITY` for forbidden pairs. All k-best lists are ordered by
//! cost and then lexicographically by `row_to_col`, so results never depend on run or path.

pub mod bench;
pub mod components;
mod kernels;
pub mod lap;
mod matrix;
pub mod merge;
pub mod murty;
#[cfg(test)]
mod testutil;

pub use components::{components, k_best, Component};
pub use lap::{solve, LapSolution, LapWorkspace};
pub use matrix::{Assignment, CostMatrix};
pub use merge::k_best_combinations;
pub use murty::murty_k_best;
