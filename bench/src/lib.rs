//! Trellis bench: scores a tracker's labels and poses against the simulator's truth, and runs
//! sweeps over camera counts, frame rates and seeds, and suites of such cells over varied
//! scenes, with a regression check against a baseline.
pub mod check;
pub mod figures;
pub mod motion;
pub mod plot;
pub mod score;
pub mod suite;
pub mod summary;
pub mod sweep;
pub mod windows;
