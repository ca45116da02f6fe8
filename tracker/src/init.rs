//! Where is the subject? A coarse, truth-free estimate of the body centre from one frame, to
//! seed start-up and recovery: per camera, the median of its detections (robust to the
//! false alarms) is a ray through the body; two or more rays are triangulated by least
//! squares; a single camera takes the depth from the detections' vertical spread against the
//! subject's own A-pose height.
use nalgebra::{Matrix3, Point2, Point3, Vector3};
use trellis_model::rig::Rig;
use trellis_model::subject::Subject;

/// Fewest detections that make a camera's median a ray through the body.
const MIN_DETECTIONS: usize = 3;
/// The quantiles whose spread measures the body's vertical extent (10–90%).
const EXTENT_QUANTILES: (f64, f64) = (0.1, 0.9);
/// Depths (m) a single camera's estimate is held to.
const DEPTH_RANGE: (f64, f64) = (0.5, 50.0);
/// Smallest image extent (px) a single camera's depth is taken from.
const MIN_SPREAD_PX: f64 = 1.0;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Height of the A-pose's median marker and the 10–90% vertical extent of its markers.
fn a_pose_profile(subject: &Subject) -> (f64, f64) {
    let mut d = subject.data();
    subject.set_pose(&mut d, &subject.a_pose(0.0, 0.0, 0.0));
    let z: Vec<f64> = subject.markers(&d).iter().map(|p| p.z).collect();
    let (lo, hi) = EXTENT_QUANTILES;
    (median(z.clone()), quantile(z.clone(), hi) - quantile(z, lo))
}

/// The body centre (at the height of the A-pose's median marker), or `None` when no camera
/// has at least three detections.
pub fn locate(subject: &Subject, rig: &Rig, frame: &[Vec<Point2<f64>>]) -> Option<Point3<f64>> {
    let mut rays = Vec::new();
    for (cam, dets) in rig.cameras.iter().zip(frame) {
        if dets.len() < MIN_DETECTIONS {
            continue;
        }
        let uv = Point2::new(
            median(dets.iter().map(|p| p.x).collect()),
            median(dets.iter().map(|p| p.y).collect()),
        );
        let (lo, hi) = EXTENT_QUANTILES;
        let spread =
            quantile(dets.iter().map(|p| p.y).collect(), hi) - quantile(dets.iter().map(|p| p.y).collect(), lo);
        rays.push((cam.centre(), cam.ray(&uv), spread, cam.fy));
    }
    let (centre_z, extent) = a_pose_profile(subject);
    match rays.len() {
        0 => None,
        1 => {
            let (c, d, spread, f) = rays[0];
            let depth = (f * extent / spread.max(MIN_SPREAD_PX)).clamp(DEPTH_RANGE.0, DEPTH_RANGE.1);
            Some(c + d * depth)
        }
        _ => {
            // argmin_p Σ |(I − d dᵀ)(p − c)|²
            let mut a = Matrix3::zeros();
            let mut b = Vector3::zeros();
            for (c, d, _, _) in &rays {
                let m = Matrix3::identity() - d * d.transpose();
                a += m;
                b += m * c.coords;
            }
            let p = a.try_inverse().map(|inv| inv * b)?;
            Some(Point3::new(p.x, p.y, centre_z))
        }
    }
}
