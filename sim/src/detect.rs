//! The analytic detector: turns the visible markers of one camera-frame into noisy,
//! merged, shuffled 2D detections with Poisson false alarms, and keeps the truth of each.
use nalgebra::{Point2, Point3};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_distr::{Distribution, Normal, Poisson};
use trellis_model::{Camera, Label};

use crate::scene::SensorSpec;

/// The detections of one camera in one frame, with their truth, in the same (shuffled) order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraFrame {
    pub detections: Vec<Point2<f64>>,
    pub labels: Vec<Label>,
}

/// Simulates one camera-frame. `visible[m]` says whether marker `m` can be seen (in front,
/// in the image, not occluded); `markers` are world positions.
pub fn detect<R: Rng>(
    sensor: &SensorSpec,
    camera: &Camera,
    markers: &[Point3<f64>],
    visible: impl Fn(usize) -> bool,
    rng: &mut R,
) -> CameraFrame {
    // 1. Which visible markers make a blob at all.
    let mut blobs: Vec<(Point2<f64>, usize)> = Vec::with_capacity(markers.len());
    for (m, p) in markers.iter().enumerate() {
        if !visible(m) {
            continue;
        }
        let Some(uv) = camera.project(p) else { continue };
        if rng.gen::<f64>() < sensor.detect_prob {
            blobs.push((uv, m));
        }
    }
    // 2. Blobs closer than the merge radius become one detection (single linkage).
    let groups = merge_groups(&blobs, sensor.merge_radius_px);
    let noise = Normal::new(0.0, sensor.noise_px.max(0.0)).expect("noise is finite and non-negative");
    let (w, h) = (camera.width as f64, camera.height as f64);
    let clamp = |p: Point2<f64>| Point2::new(p.x.clamp(-0.5, w - 0.5 - 1e-9), p.y.clamp(-0.5, h - 0.5 - 1e-9));
    let mut out = CameraFrame::default();
    for g in groups {
        let mut c = Point2::origin();
        for &i in &g {
            c += blobs[i].0.coords;
        }
        let c = c / g.len() as f64;
        let noisy = Point2::new(c.x + noise.sample(rng), c.y + noise.sample(rng));
        out.detections.push(clamp(noisy));
        let mut ms: Vec<usize> = g.iter().map(|&i| blobs[i].1).collect();
        ms.sort_unstable();
        out.labels.push(Label::Markers(ms));
    }
    // 3. False alarms, uniform over the image.
    let n_fa = if sensor.false_alarms > 0.0 {
        Poisson::new(sensor.false_alarms)
            .expect("rate is positive and finite")
            .sample(rng) as usize
    } else {
        0
    };
    for _ in 0..n_fa {
        out.detections
            .push(Point2::new(rng.gen_range(-0.5..w - 0.5), rng.gen_range(-0.5..h - 0.5)));
        out.labels.push(Label::FalseAlarm);
    }
    // 4. Shuffle, so the order leaks nothing.
    let mut order: Vec<usize> = (0..out.detections.len()).collect();
    order.shuffle(rng);
    CameraFrame {
        detections: order.iter().map(|&i| out.detections[i]).collect(),
        labels: order.iter().map(|&i| out.labels[i].clone()).collect(),
    }
}

/// Groups of blob indices whose projections are chained within `radius` (union–find).
fn merge_groups(blobs: &[(Point2<f64>, usize)], radius: f64) -> Vec<Vec<usize>> {
    let n = blobs.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    let r2 = radius * radius;
    for i in 0..n {
        for j in i + 1..n {
            if (blobs[i].0 - blobs[j].0).norm_squared() < r2 {
                let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut slot = vec![usize::MAX; n];
    for i in 0..n {
        let r = root(&mut parent, i);
        if slot[r] == usize::MAX {
            slot[r] = groups.len();
            groups.push(Vec::new());
        }
        groups[slot[r]].push(i);
    }
    groups
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn camera() -> Camera {
        Camera::look_at(
            "c",
            Point3::new(5.0, 0.0, 1.0),
            Point3::new(0.0, 0.0, 1.0),
            640,
            480,
            1.0,
        )
    }

    fn sensor(noise: f64, pd: f64, fa: f64) -> SensorSpec {
        SensorSpec {
            noise_px: noise,
            detect_prob: pd,
            false_alarms: fa,
            merge_radius_px: 2.0,
            ..SensorSpec::default()
        }
    }

    /// Markers on a grid, far enough apart never to merge.
    fn grid() -> Vec<Point3<f64>> {
        (0..25)
            .map(|i| Point3::new(0.0, (i % 5) as f64 * 0.2 - 0.4, (i / 5) as f64 * 0.2 + 0.6))
            .collect()
    }

    #[test]
    fn false_alarm_counts_are_poisson() {
        let (lambda, n) = (1.7, 20_000);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let counts: Vec<f64> = (0..n)
            .map(|_| {
                detect(&sensor(1.0, 0.95, lambda), &camera(), &[], |_| true, &mut rng)
                    .detections
                    .len() as f64
            })
            .collect();
        let mean = counts.iter().sum::<f64>() / n as f64;
        let var = counts.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        // Standard errors: mean sqrt(λ/n) ≈ 0.009; variance ≈ sqrt((2λ² + λ)/n) ≈ 0.019. Allow ~5σ.
        assert!((mean - lambda).abs() < 0.05, "mean {mean}");
        assert!((var - lambda).abs() < 0.1, "variance {var}");
    }

    #[test]
    fn noise_sigma_is_recovered_from_residuals() {
        let sigma = 1.3;
        let cam = camera();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let markers = grid();
        let (mut ss, mut n) = (0.0, 0usize);
        for _ in 0..400 {
            let f = detect(&sensor(sigma, 1.0, 0.0), &cam, &markers, |_| true, &mut rng);
            for (d, l) in f.detections.iter().zip(&f.labels) {
                let Label::Markers(m) = l else {
                    panic!("no false alarms were asked for")
                };
                let r = d - cam.project(&markers[m[0]]).unwrap();
                ss += r.norm_squared();
                n += 2;
            }
        }
        let est = (ss / n as f64).sqrt();
        // 20,000 residuals: relative standard error of σ̂ ≈ 1/sqrt(2n) ≈ 0.5%.
        assert!((est - sigma).abs() < 0.03, "σ̂ = {est}");
    }

    #[test]
    fn detection_probability_and_occlusion_are_respected() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let markers = grid();
        let mut detected = 0usize;
        for _ in 0..400 {
            let f = detect(&sensor(0.5, 0.8, 0.0), &camera(), &markers, |m| m % 2 == 0, &mut rng);
            for l in &f.labels {
                let Label::Markers(m) = l else { unreachable!() };
                assert!(m.iter().all(|i| i % 2 == 0), "an occluded marker was detected");
                detected += 1;
            }
        }
        let rate = detected as f64 / (400.0 * 13.0);
        assert!((rate - 0.8).abs() < 0.02, "rate {rate}");
    }

    #[test]
    fn close_projections_merge_and_truth_lists_both() {
        let cam = camera();
        // 1 mm apart at 5 m is ≈ 0.1 px: they must merge; a third far away must not.
        let markers = [
            Point3::new(0.0, 0.0, 1.0),
            Point3::new(0.0, 0.001, 1.0),
            Point3::new(0.0, 0.5, 1.0),
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let f = detect(&sensor(0.0, 1.0, 0.0), &cam, &markers, |_| true, &mut rng);
        assert_eq!(f.detections.len(), 2);
        assert!(f.labels.contains(&Label::Markers(vec![0, 1])));
        assert!(f.labels.contains(&Label::Markers(vec![2])));
    }

    #[test]
    fn detection_order_is_uncorrelated_with_marker_order() {
        let markers = grid();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        // Spearman-like: correlation between detection index and marker index, over many frames.
        let (mut sx, mut sy, mut sxx, mut syy, mut sxy, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let mut first_is_zero = 0;
        let frames = 2000;
        for _ in 0..frames {
            let f = detect(&sensor(0.5, 1.0, 0.0), &camera(), &markers, |_| true, &mut rng);
            for (i, l) in f.labels.iter().enumerate() {
                let Label::Markers(m) = l else { unreachable!() };
                let (x, y) = (i as f64, m[0] as f64);
                sx += x;
                sy += y;
                sxx += x * x;
                syy += y * y;
                sxy += x * y;
                n += 1.0;
                if i == 0 && m[0] == 0 {
                    first_is_zero += 1;
                }
            }
        }
        let r =
            (sxy / n - sx / n * sy / n) / ((sxx / n - (sx / n).powi(2)).sqrt() * (syy / n - (sy / n).powi(2)).sqrt());
        // Under independence r ~ N(0, 1/n) with n = 50,000: |r| < 0.02 is > 4σ.
        assert!(r.abs() < 0.02, "correlation {r}");
        // Marker 0 comes first in about 1/25 of frames (80 expected, σ ≈ 8.8).
        assert!((40..130).contains(&first_is_zero), "{first_is_zero}");
    }
}
