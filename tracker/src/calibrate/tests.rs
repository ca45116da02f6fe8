use super::*;
use crate::testrng::{normal, rng};
use nalgebra::Point3;

/// Frames of a known body in varied poses seen by a ring of cameras, with σ = 0.5 px noise
/// and every marker labelled right.
fn frames(truth: &Subject, rig: &Rig, n: usize, r: &mut impl FnMut() -> f64) -> Vec<(Vec<f64>, Vec<Observation>)> {
    let mut d = truth.data();
    (0..n)
        .map(|_| {
            let mut q = truth.a_pose(r() - 0.5, r() - 0.5, r() * std::f64::consts::TAU);
            for j in &truth.joints {
                let (lo, hi) = (j.range[0], j.range[1]);
                let mid = 0.5 * (lo + hi);
                q[j.qpos] = (mid + 0.35 * (hi - lo) * (r() - 0.5)).clamp(lo, hi);
            }
            truth.set_pose(&mut d, &q);
            let markers = truth.markers(&d);
            let mut obs = Vec::new();
            for (c, cam) in rig.cameras.iter().enumerate() {
                for (m, p) in markers.iter().enumerate() {
                    if let Some(z) = cam.project(p).filter(|z| cam.in_image(z)) {
                        obs.push(Observation {
                            marker: m,
                            camera: c,
                            z: z + nalgebra::Vector2::new(0.5 * normal(r), 0.5 * normal(r)),
                        });
                    }
                }
            }
            (q, obs)
        })
        .collect()
}

/// A performer 6% taller than the model, with segments up to ±4% and markers up to 1 cm
/// off, seen in 30 frames by four cameras with 0.5 px noise: starting from the nominal
/// model (and poses solved for it, 4.5 px RMS), the fit leaves the reprojection error at
/// the noise level (2D RMS 0.5·√2 ≈ 0.71 px), puts every marker within 6 mm of the truth in
/// 3D (2.9 mm measured) and recovers the stature within 1% (0.4% measured: the top of the
/// head carries no marker).
#[test]
fn a_known_body_is_recovered_from_labelled_frames() {
    let nominal = Subject::humanoid("fullbody").unwrap();
    let mut r = rng(11);
    let layout = Layout::new(&nominal);
    let mut truth_shape = BodyShape::scaled(&nominal, 1.06);
    for &b in &layout.segments {
        truth_shape.segments[b] = 0.04 * (2.0 * r() - 1.0);
    }
    for o in &mut truth_shape.offsets {
        *o = Vector3::new(
            0.01 * (2.0 * r() - 1.0),
            0.01 * (2.0 * r() - 1.0),
            0.01 * (2.0 * r() - 1.0),
        );
    }
    let truth = truth_shape.apply(&nominal);
    let rig = Rig::ring(4, 4.0, 2.2, Point3::new(0.0, 0.0, 1.0), 1280, 960, 60f64.to_radians());
    let data = frames(&truth, &rig, 30, &mut r);
    // Start from the nominal body: poses solved for it from the true poses' neighbourhood.
    let mut samples: Vec<Sample> = data
        .iter()
        .map(|(q, obs)| Sample {
            qpos: q.clone(),
            obs: obs.clone(),
        })
        .collect();
    let mut solver = PoseSolver::new(&nominal);
    let cfg = CalibrationConfig {
        sigma_px: 0.5,
        rounds: 6,
        ..CalibrationConfig::default()
    };
    let scfg = SolverConfig {
        sigma_px: 0.5,
        ..SolverConfig::default()
    };
    let rms = |subject: &Subject, samples: &[Sample]| {
        let r = residuals(subject, &rig, samples, 1.0);
        (r.iter().map(|v| v * v).sum::<f64>() / (r.len() / 2) as f64).sqrt()
    };
    for s in &mut samples {
        s.qpos = solver.solve(&nominal, &rig.cameras, &s.obs, None, &s.qpos, &scfg).qpos;
    }
    let before = rms(&nominal, &samples);
    let shape = calibrate(&nominal, &rig, &mut samples, &BodyShape::nominal(&nominal), &cfg);
    let after = rms(&shape.apply(&nominal), &samples);
    assert!(before > 4.0, "premise: the nominal body misfits ({before:.2} px)");
    assert!(
        after < 0.8,
        "residual after calibration {after:.3} px (noise 0.5 px per axis)"
    );
    let (st, st_true) = (shape.stature(&nominal), truth_shape.stature(&nominal));
    assert!(
        (st / st_true - 1.0).abs() < 0.01,
        "stature {st:.4} m, truth {st_true:.4} m"
    );
    // The fitted body at its solved poses puts every marker where the true one was.
    let fitted = shape.apply(&nominal);
    let (mut dt, mut df) = (truth.data(), fitted.data());
    let mut worst: f64 = 0.0;
    for ((q, _), sample) in data.iter().zip(&samples) {
        truth.set_pose(&mut dt, q);
        fitted.set_pose(&mut df, &sample.qpos);
        for (x, y) in truth.markers(&dt).iter().zip(&fitted.markers(&df)) {
            worst = worst.max((x - y).norm());
        }
    }
    assert!(
        worst < 0.006,
        "worst 3D marker error of the fitted body {:.1} mm",
        1e3 * worst
    );
}

/// The spread estimate against known statistics: markers displaced by an isotropic
/// Gaussian of s = 8 mm per axis and seen with σ = 0.5 px, poses held at the truth (no
/// dofs fitted), give s within 15%; a tenth of the detections 30 px off (mislabelled)
/// move it by less than 20%; exact markers give (nearly) nothing.
#[test]
fn the_spread_is_the_markers_scatter_and_shrugs_off_mislabels() {
    let subject = Subject::humanoid("fullbody").unwrap();
    let rig = Rig::ring(4, 4.0, 2.2, Point3::new(0.0, 0.0, 1.0), 1280, 960, 60f64.to_radians());
    let mut r = rng(5);
    let mut d = subject.data();
    let mut make = |s_m: f64, outliers: f64| -> Vec<Sample> {
        (0..20)
            .map(|_| {
                let q = subject.a_pose(r() - 0.5, r() - 0.5, r() * std::f64::consts::TAU);
                subject.set_pose(&mut d, &q);
                let mut obs = Vec::new();
                for (m, p) in subject.markers(&d).iter().enumerate() {
                    let moved = p + Vector3::new(normal(&mut r), normal(&mut r), normal(&mut r)) * s_m;
                    for (c, cam) in rig.cameras.iter().enumerate() {
                        if let Some(z) = cam.project(&moved).filter(|z| cam.in_image(z)) {
                            let mut z = z + nalgebra::Vector2::new(0.5 * normal(&mut r), 0.5 * normal(&mut r));
                            if r() < outliers {
                                z.x += 30.0;
                            }
                            obs.push(Observation {
                                marker: m,
                                camera: c,
                                z,
                            });
                        }
                    }
                }
                Sample { qpos: q, obs }
            })
            .collect()
    };
    let clean = excess_spread(&subject, &rig, &make(0.008, 0.0), 0.5, 0);
    let mislabelled = excess_spread(&subject, &rig, &make(0.008, 0.1), 0.5, 0);
    let exact = excess_spread(&subject, &rig, &make(0.0, 0.0), 0.5, 0);
    assert!(
        (clean / 0.008 - 1.0).abs() < 0.15,
        "spread {:.2} mm, truth 8 mm",
        1e3 * clean
    );
    assert!(
        (mislabelled / clean - 1.0).abs() < 0.2,
        "with 10% mislabels {:.2} mm, without {:.2} mm",
        1e3 * mislabelled,
        1e3 * clean
    );
    assert!(exact < 0.002, "exact markers give {:.2} mm", 1e3 * exact);
}
