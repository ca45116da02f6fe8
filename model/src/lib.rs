//! Trellis model: the vocabulary every layer speaks, and nothing else — cameras and lens
//! distortion, rigs and their file formats (`rig.toml`, Qualisys `.qca`, the Pose2Sim/anipose calibration TOML), the subject (an MJCF
//! body with marker sets, and its body shapes), the sequence folder (observations and truth)
//! and the result folder, each with one reader and one writer, and the shared error type.
//! It depends on no other Trellis crate: the simulator, the tracker and the bench all build
//! on it, and none of them needs another's internals to read the others' files.
pub mod bvh_out;
pub mod c3d_out;
pub mod calibration_toml;
pub mod camera;
pub mod detections;
pub mod error;
pub mod mjcf;
pub mod qca;
pub mod result;
pub mod result_stream;
pub mod rig;
pub mod sequence;
pub mod shapes;
pub mod subject;
pub mod truth;

pub use camera::{Camera, Distortion};
pub use detections::{CameraMeta, DetectionStream, Frame, Meta, Observations};
pub use error::{Error, Result};
pub use result::{FrameResult, Summary};
pub use rig::Rig;
pub use sequence::{ObservedSequence, Sequence, StagedDir, Staging};
pub use shapes::{Shape, ShapeKind};
pub use subject::Subject;
pub use truth::{Label, Truth};
