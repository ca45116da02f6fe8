//! The labeller on synthetic frames: the subject's own markers in a moving pose, projected
//! into a ring of distorted cameras (every marker seen by every camera: no occlusion), in a
//! shuffled order, with optional noise and false alarms.
use super::*;
use trellis_model::Distortion;

/// A ring of `n` distorted cameras 4.5 m out, 2 m up, looking at (0, 0, 1).
fn rig(n: usize) -> Rig {
    let mut r = Rig::ring(
        n,
        4.5,
        2.0,
        nalgebra::Point3::new(0.0, 0.0, 1.0),
        640,
        480,
        60f64.to_radians(),
    );
    for c in &mut r.cameras {
        c.distortion = Distortion {
            k1: -0.12,
            k2: 0.03,
            p1: 0.001,
            p2: -0.0008,
            k3: 0.0,
        };
    }
    r
}

/// A dance of sorts at `t` seconds: the root circling 0.3 m from (x, y), turning at 1 rad/s
/// from `heading`, every joint swinging about the A-pose (0.4 rad, 0.7 Hz, its own phase),
/// within its limits.
fn pose(s: &Subject, t: f64, x: f64, y: f64, heading: f64) -> Vec<f64> {
    let mut q = s.a_pose(x + 0.3 * (0.5 * t).cos() - 0.3, y + 0.3 * (0.5 * t).sin(), heading + t);
    for (i, j) in s.joints.iter().enumerate() {
        q[j.qpos] += 0.4 * (std::f64::consts::TAU * 0.7 * t + i as f64).sin();
    }
    s.clamp_to_limits(&mut q);
    q
}

/// A tiny deterministic generator (xorshift) for the shuffles, noise and false alarms.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// One frame: per camera the detections (shuffled) and the marker each came from (`None`
/// for a false alarm).
type Frame = (Vec<Vec<Point2<f64>>>, Vec<Vec<Option<usize>>>);

fn frame(s: &Subject, rig: &Rig, q: &[f64], noise: f64, false_alarms: usize, rng: &mut Rng) -> Frame {
    let mut d = s.data();
    s.set_pose(&mut d, q);
    let markers = s.markers(&d);
    let (mut dets, mut truth) = (Vec::new(), Vec::new());
    for cam in &rig.cameras {
        let mut list: Vec<(Point2<f64>, Option<usize>)> = markers
            .iter()
            .enumerate()
            .filter_map(|(m, p)| cam.project(p).map(|u| (u, Some(m))))
            .map(|(u, m)| {
                (
                    u + nalgebra::Vector2::new(noise * rng.normal(), noise * rng.normal()),
                    m,
                )
            })
            .collect();
        for _ in 0..false_alarms {
            let u = Point2::new(rng.uniform() * 639.0, rng.uniform() * 479.0);
            list.push((u, None));
        }
        // Fisher–Yates, so that detection order says nothing.
        for i in (1..list.len()).rev() {
            let j = (rng.uniform() * (i + 1) as f64) as usize;
            list.swap(i, j.min(i));
        }
        assert!(
            list.iter().all(|(u, _)| cam.in_image(u)),
            "premise: every marker in view"
        );
        dets.push(list.iter().map(|x| x.0).collect());
        truth.push(list.iter().map(|x| x.1).collect());
    }
    (dets, truth)
}

/// Right labels over all detections (a false alarm is right when unlabelled).
fn score(out: &FrameResult, truth: &[Vec<Option<usize>>]) -> (usize, usize) {
    let mut ok = 0;
    let mut n = 0;
    for (o, t) in out.labels.iter().zip(truth) {
        assert_eq!(o.len(), t.len());
        ok += o.iter().zip(t).filter(|(a, b)| a == b).count();
        n += t.len();
    }
    (ok, n)
}

/// Runs `frames` frames at 25 fps; returns the labeller and (right, total) over all frames.
fn run(cameras: usize, frames: usize, noise: f64, fa: usize, heading: f64) -> (Labeller3d, usize, usize) {
    let s = Subject::humanoid("paper15").unwrap();
    let r = rig(cameras);
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    let fps = 25.0;
    let mut l = Labeller3d::new(
        Subject::humanoid("paper15").unwrap(),
        r.clone(),
        Labeller3dConfig {
            sigma_px: noise.max(0.5),
            ..Labeller3dConfig::default()
        },
        fps,
    );
    let (mut ok, mut n) = (0, 0);
    for k in 0..frames {
        let q = pose(&s, k as f64 / fps, 0.2, -0.1, heading);
        let (dets, truth) = frame(&s, &r, &q, noise, fa, &mut rng);
        let out = l.push(&dets);
        assert!(out.qpos.is_some(), "frame {k}: no pose");
        let (a, b) = score(&out, &truth);
        ok += a;
        n += b;
    }
    (l, ok, n)
}

/// Noise-free, every marker seen by six cameras, no false alarms: every detection labelled
/// right, every frame.
#[test]
fn noise_free_labelling_is_exact() {
    let (_, ok, n) = run(6, 50, 0.0, 0, 0.4);
    assert_eq!(ok, n, "{} of {n} detections wrong", n - ok);
}

/// Four cameras, σ = 1 px and a false alarm per camera-frame: at least 99% right.
#[test]
fn noise_and_false_alarms_still_label_at_least_99_percent() {
    let (_, ok, n) = run(4, 50, 1.0, 1, 1.1);
    let acc = ok as f64 / n as f64;
    assert!(acc >= 0.99, "accuracy {acc:.4}");
}

/// Start-up from the cloud alone finds the subject wherever it faces: the first frame is
/// labelled exactly and its pose has the right heading.
#[test]
fn start_up_finds_the_subject_at_any_heading() {
    let s = Subject::humanoid("paper15").unwrap();
    let r = rig(4);
    for (i, heading) in [0.3f64, 2.4, 4.0, 5.5].into_iter().enumerate() {
        let mut rng = Rng(11 + i as u64);
        let q = pose(&s, 0.0, 0.8, 0.5, heading);
        let (dets, truth) = frame(&s, &r, &q, 0.0, 1, &mut rng);
        let mut l = Labeller3d::new(
            Subject::humanoid("paper15").unwrap(),
            r.clone(),
            Labeller3dConfig::default(),
            25.0,
        );
        let out = l.push(&dets);
        let (ok, n) = score(&out, &truth);
        assert_eq!(ok, n, "heading {heading}: {} of {n} wrong", n - ok);
        let got = out.qpos.expect("found");
        let turn = (boot::heading(&got) - boot::heading(&q) + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        assert!(turn.abs() < 0.2, "heading {heading}: off by {turn} rad");
        assert!(
            (got[0] - q[0]).hypot(got[1] - q[1]) < 0.05,
            "heading {heading}: root off"
        );
    }
}

/// The subject leaves the view for 0.6 s: the labeller declares it lost (no pose, nothing
/// labelled, a warning) and finds it again from the cloud when it is back.
#[test]
fn a_lost_subject_is_found_again() {
    let s = Subject::humanoid("paper15").unwrap();
    let r = rig(4);
    let mut rng = Rng(99);
    let fps = 25.0;
    let mut l = Labeller3d::new(
        Subject::humanoid("paper15").unwrap(),
        r.clone(),
        Labeller3dConfig::default(),
        fps,
    );
    let mut after = (0, 0);
    for k in 0..70 {
        let q = pose(&s, k as f64 / fps, 0.0, 0.0, 1.0);
        let (mut dets, mut truth) = frame(&s, &r, &q, 0.5, 1, &mut rng);
        let gone = (25..40).contains(&k);
        if gone {
            // Only the false alarms are left.
            for (d, t) in dets.iter_mut().zip(truth.iter_mut()) {
                let keep: Vec<bool> = t.iter().map(Option::is_none).collect();
                *d = d.iter().zip(&keep).filter(|x| *x.1).map(|x| *x.0).collect();
                t.retain(Option::is_none);
            }
        }
        let out = l.push(&dets);
        if k == 39 {
            assert!(out.qpos.is_none(), "still a pose after 0.6 s without the subject");
        }
        if gone {
            assert!(
                out.labels.iter().flatten().all(Option::is_none),
                "frame {k}: labelled false alarms"
            );
        }
        if k >= 45 {
            let (a, b) = score(&out, &truth);
            after = (after.0 + a, after.1 + b);
        }
    }
    assert!(l.warnings().iter().any(|w| w.contains("lost")));
    assert!(
        after.0 as f64 >= 0.99 * after.1 as f64,
        "after the return: {}/{}",
        after.0,
        after.1
    );
}

/// Non-finite and off-image detections stay unlabelled with a warning, and a frame with a
/// camera list missing is read as that camera seeing nothing.
#[test]
fn bad_input_is_left_unlabelled_with_a_warning() {
    let s = Subject::humanoid("paper15").unwrap();
    let r = rig(4);
    let mut rng = Rng(5);
    let q = pose(&s, 0.0, 0.0, 0.0, 0.0);
    let (mut dets, mut truth) = frame(&s, &r, &q, 0.0, 0, &mut rng);
    dets[0].push(Point2::new(f64::NAN, 3.0));
    dets[1].push(Point2::new(-50.0, 3.0));
    truth[0].push(None);
    truth[1].push(None);
    let mut l = Labeller3d::new(
        Subject::humanoid("paper15").unwrap(),
        r.clone(),
        Labeller3dConfig::default(),
        25.0,
    );
    let out = l.push(&dets);
    let (ok, n) = score(&out, &truth);
    assert_eq!(ok, n);
    assert_eq!(l.warnings().len(), 2);
    let out = l.push(&dets[..3]);
    assert_eq!(out.labels.len(), 4);
    assert!(out.labels[3].is_empty());
    assert!(out.qpos.is_some());
}
