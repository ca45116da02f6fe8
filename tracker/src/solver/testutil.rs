//! Helpers of the solver's tests: a seeded generator, random poses, projected observations.
use super::Observation;
pub use crate::testrng::rng;
use nalgebra::{Point3, Vector2};
use trellis_model::camera::Camera;
use trellis_model::subject::Subject;

/// Each marker's projection in each camera (camera by camera) that `keep(camera, marker)`
/// admits and that lies in front of the camera, moved by `offset` px.
pub fn projected(
    cameras: &[Camera],
    markers: &[Point3<f64>],
    keep: impl Fn(usize, usize) -> bool,
    offset: Vector2<f64>,
) -> Vec<Observation> {
    let mut obs = Vec::new();
    for (c, cam) in cameras.iter().enumerate() {
        for (m, p) in markers.iter().enumerate().filter(|&(m, _)| keep(c, m)) {
            if let Some(z) = cam.project(p) {
                obs.push(Observation {
                    marker: m,
                    camera: c,
                    z: z + offset,
                });
            }
        }
    }
    obs
}

pub fn random_pose(subject: &Subject, r: &mut impl FnMut() -> f64) -> Vec<f64> {
    let mut q = subject.a_pose(r() - 0.5, r() - 0.5, r() * std::f64::consts::TAU);
    for j in &subject.joints {
        // Within the middle of each range, away from the limits.
        let (lo, hi) = (j.range[0], j.range[1]);
        q[j.qpos] = lo + (0.2 + 0.6 * r()) * (hi - lo);
    }
    q
}
