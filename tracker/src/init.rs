//! Where is the subject? A coarse, truth-free estimate of the body centre from one frame, to
//! seed start-up and recovery: per camera, the median of its detections (robust to the
//! false alarms) is a ray through the body; two or more rays are triangulated by least
//! squares; a single camera takes the depth at which the subject's own A-pose height, stood
//! upright on the ray, would span the detections' spread along the image direction of the
//! vertical there (so a camera rolled, tilted or distorted is read right).
use nalgebra::{Matrix3, Point2, Point3, Vector3};
use trellis_model::camera::Camera;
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

/// Depth (m) along the ray `d` from `c` at which an upright segment of the body's vertical
/// extent `extent` (m), centred on the ray, projects as long as the detections' 10–90% spread
/// along its own image direction. The image length falls monotonically with depth, so a
/// bisection on log depth finds it.
fn single_view_depth(cam: &Camera, c: Point3<f64>, d: Vector3<f64>, dets: &[Point2<f64>], extent: f64) -> f64 {
    let half = Vector3::z() * (0.5 * extent);
    let segment = |depth: f64| {
        let p = c + d * depth;
        Some(cam.project(&(p + half))? - cam.project(&(p - half))?)
    };
    // The vertical's image direction, at a middling depth.
    let Some(dir) = segment((DEPTH_RANGE.0 * DEPTH_RANGE.1).sqrt()).and_then(|v| v.try_normalize(1e-12)) else {
        return (DEPTH_RANGE.0 * DEPTH_RANGE.1).sqrt();
    };
    let (lo, hi) = EXTENT_QUANTILES;
    let along: Vec<f64> = dets.iter().map(|p| p.coords.dot(&dir)).collect();
    let spread = (quantile(along.clone(), hi) - quantile(along, lo)).max(MIN_SPREAD_PX);
    let (mut near, mut far) = (DEPTH_RANGE.0.ln(), DEPTH_RANGE.1.ln());
    for _ in 0..40 {
        let mid = 0.5 * (near + far);
        // A segment that does not project (behind the camera) is taken as too near.
        match segment(mid.exp()) {
            Some(v) if v.norm() < spread => far = mid,
            _ => near = mid,
        }
    }
    (0.5 * (near + far)).exp()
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
        rays.push((cam, dets, cam.centre(), cam.ray(&uv)));
    }
    let (centre_z, extent) = a_pose_profile(subject);
    match rays.len() {
        0 => None,
        1 => {
            let (cam, dets, c, d) = rays[0];
            Some(c + d * single_view_depth(cam, c, d, dets, extent))
        }
        _ => {
            // argmin_p Σ |(I − d dᵀ)(p − c)|²
            let mut a = Matrix3::zeros();
            let mut b = Vector3::zeros();
            for (_, _, c, d) in &rays {
                let m = Matrix3::identity() - d * d.transpose();
                a += m;
                b += m * c.coords;
            }
            let p = a.try_inverse().map(|inv| inv * b)?;
            Some(Point3::new(p.x, p.y, centre_z))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One camera, upright or rolled 90° (a portrait sensor) and looking down: the subject
    /// standing 6 m away in the A-pose is found at its depth within 15% (the old reading of the
    /// image's y spread took a rolled camera's view of the body's width for its height and put
    /// it about three times too far).
    #[test]
    fn one_camera_finds_the_depth_whatever_its_roll() {
        let subject = Subject::humanoid("paper15").unwrap();
        let mut d = subject.data();
        let truth = Point3::new(0.0, 0.0, 0.0);
        subject.set_pose(&mut d, &subject.a_pose(truth.x, truth.y, 0.3));
        let markers = subject.markers(&d);
        for roll in [0.0, 90f64.to_radians()] {
            let pair = Rig::pair(6.0, 3.0, Point3::new(0.0, 0.0, 1.0), 640, 480, 60f64.to_radians());
            let mut cam = pair.cameras[0].clone();
            // Rolled about its optical axis: x_cam' = R_z (R X + t).
            let rz = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), roll).into_inner();
            cam.rotation = rz * cam.rotation;
            cam.translation = rz * cam.translation;
            let dets: Vec<Point2<f64>> = markers.iter().filter_map(|p| cam.project(p)).collect();
            let rig = Rig {
                cameras: vec![cam.clone()],
            };
            let centre = locate(&subject, &rig, &[dets]).unwrap();
            let (got, want) = ((centre - cam.centre()).norm(), (markers[0] - cam.centre()).norm());
            assert!(
                (got / want - 1.0).abs() < 0.15,
                "roll {:.0}°: depth {got:.2} m, the subject is {want:.2} m away",
                roll.to_degrees()
            );
        }
    }
}
