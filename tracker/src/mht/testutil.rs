//! A tracker fed a subject standing still in front of two cameras (tests of the MHT's parts).
use super::Tracker;
use crate::TrackerConfig;
use nalgebra::{Point2, Point3};
use trellis_model::camera::Camera;
use trellis_model::rig::Rig;
use trellis_model::subject::Subject;

/// The standing pose, and the (noise-free, complete) detections of it in two cameras.
pub fn standing() -> (Vec<f64>, Vec<Vec<Point2<f64>>>) {
    let s = Subject::humanoid("paper15").unwrap();
    let q = s.a_pose(0.0, 0.0, 0.3);
    let mut data = s.data();
    let x = crate::solver::markers_at(&s, &mut data, &q);
    let frame = rig()
        .cameras
        .iter()
        .map(|c| x.iter().filter_map(|p| c.project(p)).collect())
        .collect();
    (q, frame)
}

pub fn rig() -> Rig {
    let target = Point3::new(0.0, 0.0, 1.0);
    let fov = 60f64.to_radians();
    Rig {
        cameras: vec![
            Camera::look_at("a", Point3::new(4.5, 0.0, 2.0), target, 640, 480, fov),
            Camera::look_at("b", Point3::new(0.0, 4.5, 2.0), target, 640, 480, fov),
        ],
    }
}

/// A tracker with the default configuration after `n` frames of `frame`.
pub fn tracked(frame: &[Vec<Point2<f64>>], n: usize) -> Tracker {
    tracked_with(frame, n, TrackerConfig::default())
}

/// A tracker with configuration `cfg` after `n` frames of `frame`.
pub fn tracked_with(frame: &[Vec<Point2<f64>>], n: usize, cfg: TrackerConfig) -> Tracker {
    let mut t = Tracker::new(Subject::humanoid("paper15").unwrap(), rig(), cfg, 25.0);
    for _ in 0..n {
        t.push(frame);
    }
    t
}
