//! Marker speed and acceleration percentiles, the realism yardstick for generated motion
//! (compare a real dance: `tests/data/Dance1.c3d`, 40 markers at 65 Hz, gives speed p50
//! 0.40, p95 1.40 m/s and acceleration p50 3.7, p95 14.8 m/s²).
use nalgebra::Point3;
use serde::Serialize;
use trellis_model::Subject;

/// Percentiles over all markers and frames: speeds (m/s) by central differences,
/// accelerations (m/s²) by second differences.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct MotionStats {
    pub speed_p50: f64,
    pub speed_p90: f64,
    pub speed_p95: f64,
    pub speed_p99: f64,
    pub accel_p50: f64,
    pub accel_p90: f64,
    pub accel_p95: f64,
}

/// Linearly interpolated percentile (`p` in 0..=100) of sorted values; NaN if empty.
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let x = (p / 100.0).clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x.fract());
    if i + 1 < sorted.len() {
        sorted[i] * (1.0 - f) + sorted[i + 1] * f
    } else {
        sorted[i]
    }
}

/// Statistics of marker trajectories `markers[frame][marker]` sampled at `fps`. Frames
/// whose neighbours lack a marker (fewer markers, or non-finite coordinates) are skipped
/// for that marker. Needs at least three frames for any value (NaN otherwise).
pub fn motion_stats(markers: &[Vec<Point3<f64>>], fps: f64) -> MotionStats {
    let mut speeds = Vec::new();
    let mut accels = Vec::new();
    let finite = |p: &Point3<f64>| p.coords.iter().all(|v| v.is_finite());
    for k in 1..markers.len().saturating_sub(1) {
        let (a, b, c) = (&markers[k - 1], &markers[k], &markers[k + 1]);
        let n = a.len().min(b.len()).min(c.len());
        for m in 0..n {
            if !(finite(&a[m]) && finite(&b[m]) && finite(&c[m])) {
                continue;
            }
            speeds.push((c[m] - a[m]).norm() * fps / 2.0);
            accels.push((c[m].coords - 2.0 * b[m].coords + a[m].coords).norm() * fps * fps);
        }
    }
    speeds.sort_by(f64::total_cmp);
    accels.sort_by(f64::total_cmp);
    MotionStats {
        speed_p50: percentile(&speeds, 50.0),
        speed_p90: percentile(&speeds, 90.0),
        speed_p95: percentile(&speeds, 95.0),
        speed_p99: percentile(&speeds, 99.0),
        accel_p50: percentile(&accels, 50.0),
        accel_p90: percentile(&accels, 90.0),
        accel_p95: percentile(&accels, 95.0),
    }
}

/// World marker positions of every frame of a qpos sequence (MuJoCo kinematics).
pub fn marker_trajectories(subject: &Subject, frames: &[Vec<f64>]) -> Vec<Vec<Point3<f64>>> {
    let mut data = subject.data();
    frames
        .iter()
        .map(|q| {
            subject.set_pose(&mut data, q);
            subject.markers(&data)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_circular_motion() {
        // A marker on a circle of radius 0.5 m at 2 rad/s: speed 1 m/s, acceleration 2 m/s².
        let fps = 200.0;
        let frames: Vec<Vec<Point3<f64>>> = (0..400)
            .map(|k| {
                let a = 2.0 * k as f64 / fps;
                vec![Point3::new(0.5 * a.cos(), 0.5 * a.sin(), 1.0)]
            })
            .collect();
        let s = motion_stats(&frames, fps);
        assert!(
            (s.speed_p50 - 1.0).abs() < 1e-3 && (s.speed_p99 - 1.0).abs() < 1e-3,
            "{s:?}"
        );
        assert!(
            (s.accel_p50 - 2.0).abs() < 1e-3 && (s.accel_p95 - 2.0).abs() < 1e-3,
            "{s:?}"
        );
        assert!(motion_stats(&frames[..2], fps).speed_p50.is_nan());
        assert_eq!(percentile(&[1.0, 2.0, 3.0], 50.0), 2.0);
        assert_eq!(percentile(&[1.0, 2.0], 75.0), 1.75);
    }
}
