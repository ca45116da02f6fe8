//! Trellis bench: scores a tracker's labels and poses against the simulator's truth, and runs
//! sweeps over camera counts, frame rates and seeds.
pub mod figures;
pub mod motion;
pub mod plot;
pub mod score;
pub mod sweep;
