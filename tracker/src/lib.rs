//! Trellis tracker: the observation model (cameras, rigs, detections, subject) and the
//! multiple hypothesis tracker of Ringer & Lasenby (ECCV 2002). It never sees truth.
pub mod assign;
pub mod association;
pub mod camera;
pub mod error;
pub mod init;
pub mod input;
pub mod limbs;
pub mod mht;
pub mod observations;
pub mod predict;
pub mod qca;
pub mod results;
pub mod rig;
pub mod run;
pub mod shapes;
pub mod solver;
pub mod spd;
pub mod subject;
pub mod visibility;

pub use camera::{Camera, Distortion};
pub use error::{Error, Result};
pub use mht::{FrameResult, Hypothesis, Tracker, TrackerConfig};
pub use observations::{Frame, Meta, Observations};
pub use rig::Rig;
pub use shapes::{Shape, ShapeKind};
pub use subject::Subject;
