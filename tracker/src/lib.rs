//! Trellis tracker: the multiple hypothesis tracker of Ringer & Lasenby (ECCV 2002) — the
//! library a user embeds with real camera data. It reads only what a real system has (the
//! detections, the rig and a nominal subject, as `trellis-model` types) and never sees truth.
#![warn(missing_docs)]
pub mod assign;
pub mod association;
pub mod calibrate;
pub mod config;
pub mod init;
pub mod kind;
pub mod labeller3d;
pub mod limbs;
pub mod mht;
pub mod predict;
pub mod reconstruct;
pub mod run;
pub mod sensor;
pub mod solver;
pub mod spd;
#[cfg(test)]
mod testrng;
pub mod timing;
pub mod visibility;

pub use config::{RecoveryConfig, ShapeConfig, TrackerConfig};
pub use kind::{Mechanism, TrackerKind};
pub use mht::{Hypothesis, Tracker, Trellis};
