//! Trellis simulator: animates the humanoid with MuJoCo, ray-casts every marker against the
//! body with Embree, and produces occlusion-correct noisy 2D detections plus the exact truth.
pub mod bvh;
pub mod c3d_motion;
pub mod choreography;
pub mod detect;
pub mod draw;
pub mod events;
pub mod image_detect;
pub mod occlusion;
pub mod population;
pub mod random_rig;
pub mod render;
pub mod scene;
pub mod simulate;
pub mod start;

pub use scene::{Overrides, Scene};
pub use simulate::simulate;
