//! Tests of the choreography generator: determinism, joint limits, feet on the floor, the
//! opening A-pose, realism of marker speeds and accelerations, continuity, the move
//! vocabulary and the capture volume.
use nalgebra::{Point3, UnitQuaternion, Vector3};
use std::time::Instant;
use trellis_model::subject::Data;
use trellis_model::Subject;
use trellis_sim::choreography::{
    choreograph, generate, marker_trajectories, motion_stats, Dance, DanceConfig, MotionStats, MoveKind,
};

fn subject(set: &str) -> Subject {
    Subject::humanoid(set).unwrap()
}

fn lowest(subject: &Subject, data: &mut Data, q: &[f64]) -> f64 {
    subject.set_pose(data, q);
    subject
        .shapes(data)
        .iter()
        .map(|s| s.lowest_z())
        .fold(f64::INFINITY, f64::min)
}

fn kind_at(d: &Dance, t: f64) -> Option<MoveKind> {
    d.moves.iter().find(|m| m.start <= t && t < m.end).map(|m| m.kind)
}

/// Heading (rad) of a root quaternion (w-first): the yaw of its forward axis.
fn heading(q: &[f64]) -> f64 {
    let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[4], q[5], q[6]));
    let f = r * Vector3::x();
    f.y.atan2(f.x)
}

fn stats_line(s: &MotionStats) -> String {
    format!(
        "speed p50 {:.2} p90 {:.2} p95 {:.2} p99 {:.2} m/s, accel p50 {:.1} p90 {:.1} p95 {:.1} m/s²",
        s.speed_p50, s.speed_p90, s.speed_p95, s.speed_p99, s.accel_p50, s.accel_p90, s.accel_p95
    )
}

#[test]
fn same_seed_gives_bit_identical_frames_and_different_seeds_differ() {
    let s = subject("paper15");
    let cfg = DanceConfig::default();
    let a = generate(&s, &cfg, 100.0, 12.0, 7);
    let b = generate(&s, &cfg, 100.0, 12.0, 7);
    assert_eq!(a.len(), 1200);
    assert!(a
        .iter()
        .zip(&b)
        .all(|(x, y)| x.iter().zip(y).all(|(u, v)| u.to_bits() == v.to_bits())));
    let c = generate(&s, &cfg, 100.0, 12.0, 8);
    let differ = a
        .iter()
        .zip(&c)
        .filter(|(x, y)| x.iter().zip(y.iter()).any(|(u, v)| (u - v).abs() > 1e-3))
        .count();
    assert!(differ > 1100, "seeds 7 and 8 differ in only {differ} frames");
    // The frame count is round(duration × fps), every qpos has the model's length.
    assert_eq!(generate(&s, &cfg, 30.0, 2.49, 1).len(), 75);
    assert!(generate(&s, &cfg, 30.0, 0.0, 1).is_empty());
    assert!(a.iter().all(|q| q.len() == s.nq && q.iter().all(|v| v.is_finite())));
}

#[test]
fn every_frame_is_within_the_joint_limits_without_clamping() {
    let s = subject("paper15");
    for seed in [1, 2, 3, 4] {
        let d = choreograph(&s, &DanceConfig::default(), 50.0, 60.0, seed);
        assert_eq!(d.clamped_frames, 0, "seed {seed}: the design left the limits");
        for (k, q) in d.frames.iter().enumerate() {
            for j in &s.joints {
                let v = q[j.qpos];
                assert!(
                    v >= j.range[0] - 1e-9 && v <= j.range[1] + 1e-9,
                    "seed {seed} frame {k}: {} = {v}",
                    j.name
                );
            }
            let n = q[3..7].iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!((n - 1.0).abs() < 1e-9, "root quaternion not unit");
        }
    }
}

#[test]
fn feet_stay_on_the_floor_except_in_jumps() {
    let s = subject("paper15");
    let mut data = s.data();
    let mut flights = 0;
    for seed in [1, 2, 3, 4, 5] {
        let fps = 100.0;
        let d = choreograph(&s, &DanceConfig::default(), fps, 60.0, seed);
        let (mut lo, mut hi, mut hi_jump) = (f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for (k, q) in d.frames.iter().enumerate() {
            let l = lowest(&s, &mut data, q);
            lo = lo.min(l);
            if kind_at(&d, k as f64 / fps) == Some(MoveKind::Jump) {
                hi_jump = hi_jump.max(l);
            } else {
                hi = hi.max(l);
                assert!(
                    !d.airborne[k],
                    "seed {seed}: airborne outside a jump at {}",
                    k as f64 / fps
                );
            }
        }
        assert!(lo >= -0.02, "seed {seed}: a foot {lo} m below the floor");
        assert!(
            hi <= 0.03,
            "seed {seed}: lowest point {hi} m above the floor outside jumps"
        );
        if hi_jump > 0.05 {
            flights += 1;
        }
    }
    assert!(
        flights >= 3,
        "only {flights} of 5 dances had a jump that left the floor"
    );
}

#[test]
fn the_dance_opens_in_the_a_pose_at_a_random_place_and_heading() {
    let s = subject("fullbody");
    let cfg = DanceConfig::default();
    let mut data = s.data();
    let mut headings = Vec::new();
    for seed in 0..12 {
        let fps = 60.0;
        let d = choreograph(&s, &cfg, fps, 3.0, seed);
        let q0 = &d.frames[0];
        let (x, y, h) = (q0[0], q0[1], heading(q0));
        assert!(x.abs() <= 1.0 && y.abs() <= 1.0, "start ({x}, {y}) outside ±1 m");
        assert!((x - d.start[0]).abs() < 0.01 && (y - d.start[1]).abs() < 0.01);
        assert!((h - d.start[2]).sin().abs() < 1e-6 && (h - d.start[2]).cos() > 0.0);
        headings.push(h);
        s.set_pose(&mut data, &s.a_pose(x, y, h));
        let reference = s.markers(&data);
        let hold = (cfg.hold * fps) as usize;
        for q in &d.frames[..hold] {
            s.set_pose(&mut data, q);
            let worst = s
                .markers(&data)
                .iter()
                .zip(&reference)
                .map(|(a, b)| (a - b).norm())
                .fold(0.0, f64::max);
            assert!(
                worst < 0.02,
                "seed {seed}: a marker {worst} m from the A-pose during the hold"
            );
        }
        // After the hold it dances.
        s.set_pose(&mut data, d.frames.last().unwrap());
        let away = s
            .markers(&data)
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(away > 0.05, "seed {seed}: still in the A-pose at the end");
    }
    // Start places and headings spread over the square and the circle.
    let mut quadrants = [0; 4];
    let mut corners = [0; 4];
    for seed in 0..64 {
        let d = choreograph(&s, &cfg, 10.0, 0.1, seed);
        let q = &d.frames[0];
        quadrants[(heading(q).rem_euclid(std::f64::consts::TAU) / std::f64::consts::FRAC_PI_2) as usize % 4] += 1;
        corners[(q[0] > 0.0) as usize + 2 * (q[1] > 0.0) as usize] += 1;
    }
    assert!(quadrants.iter().all(|&n| n >= 6), "headings by quadrant {quadrants:?}");
    assert!(corners.iter().all(|&n| n >= 6), "start places by quadrant {corners:?}");
    assert!(headings.windows(2).any(|w| (w[0] - w[1]).abs() > 0.5));
}

#[test]
fn marker_speeds_and_accelerations_are_like_a_real_dancers() {
    let s = subject("fullbody");
    let cfg = DanceConfig::default();
    for seed in [1, 2, 3] {
        for fps in [100.0, 25.0] {
            let t = Instant::now();
            let d = choreograph(&s, &cfg, fps, 20.0, seed);
            let us = t.elapsed().as_secs_f64() * 1e6 / d.frames.len() as f64;
            let st = motion_stats(&marker_trajectories(&s, &d.frames), fps);
            println!(
                "seed {seed} at {fps} fps: {} ({us:.1} µs per generated frame)",
                stats_line(&st)
            );
            if fps == 100.0 {
                assert!(
                    (0.8..=2.5).contains(&st.speed_p95),
                    "seed {seed}: p95 speed {}",
                    st.speed_p95
                );
                assert!(
                    (7.0..=30.0).contains(&st.accel_p95),
                    "seed {seed}: p95 acceleration {}",
                    st.accel_p95
                );
            }
        }
    }
}

#[test]
fn no_marker_jumps_between_frames() {
    let s = subject("fullbody");
    for seed in [1, 2, 3, 4, 5, 6] {
        let fps = 100.0;
        let d = choreograph(&s, &DanceConfig::default(), fps, 60.0, seed);
        let m = marker_trajectories(&s, &d.frames);
        let mut worst = (0.0, 0, 0);
        for k in 1..m.len() {
            for (j, (a, b)) in m[k].iter().zip(&m[k - 1]).enumerate() {
                let v = (a - b).norm() * fps;
                if v > worst.0 {
                    worst = (v, k, j);
                }
            }
        }
        let (v, k, j) = worst;
        let t = k as f64 / fps;
        assert!(
            v < 6.0,
            "seed {seed}: {} moved at {v:.2} m/s at {t:.2} s ({:?})",
            s.marker_names[j],
            kind_at(&d, t)
        );
    }
}

#[test]
fn every_move_occurs_in_a_minute_and_the_moves_do_what_they_say() {
    let s = subject("fullbody");
    let l_ank = s.marker_names.iter().position(|n| n == "LANK").unwrap();
    let r_ank = s.marker_names.iter().position(|n| n == "RANK").unwrap();
    for seed in [1, 2, 3] {
        let fps = 50.0;
        let d = choreograph(&s, &DanceConfig::default(), fps, 60.0, seed);
        for kind in MoveKind::ALL {
            assert!(
                d.moves.iter().any(|m| m.kind == kind && m.end <= 60.0),
                "seed {seed}: no {kind:?}"
            );
        }
        for w in d.moves.windows(2) {
            assert!(w[0].end <= w[1].start + 1e-9 && w[0].start < w[0].end);
        }
        let m = marker_trajectories(&s, &d.frames);
        let frames = |a: f64, b: f64| ((a * fps).ceil() as usize)..((b * fps).floor() as usize).min(d.frames.len());
        for mv in d.moves.iter().filter(|m| m.end <= 60.0) {
            let r = frames(mv.start, mv.end);
            match mv.kind {
                MoveKind::Spin => {
                    // The heading turns by at least ~180° (unwrapped).
                    let mut turned: f64 = 0.0;
                    let mut total = 0.0;
                    for k in r.clone().skip(1) {
                        let dh = (heading(&d.frames[k]) - heading(&d.frames[k - 1]) + 3.0 * std::f64::consts::PI)
                            .rem_euclid(std::f64::consts::TAU)
                            - std::f64::consts::PI;
                        total += dh;
                        turned = turned.max(total.abs());
                    }
                    assert!(turned > 3.0, "seed {seed}: a spin turned only {turned} rad");
                }
                MoveKind::LegCross => {
                    // One ankle passes behind and beyond the other, in the pelvis's frame.
                    let crossed = r.clone().any(|k| {
                        let h = heading(&d.frames[k]);
                        let (f, l) = (
                            Vector3::new(h.cos(), h.sin(), 0.0),
                            Vector3::new(-h.sin(), h.cos(), 0.0),
                        );
                        let (a, b) = (m[k][l_ank].coords, m[k][r_ank].coords);
                        // Normally the left ankle is ~0.2 m left of the right one; crossed,
                        // their order swaps with one ankle well behind the other.
                        (a - b).dot(&l) < -0.01 && (a - b).dot(&f).abs() > 0.05
                    });
                    assert!(crossed, "seed {seed}: a leg cross at {:.1} s never crossed", mv.start);
                }
                MoveKind::Crouch => {
                    let z = |k: usize| d.frames[k][2];
                    let low = r.clone().map(z).fold(f64::INFINITY, f64::min);
                    assert!(
                        z(r.start) - low > 0.12,
                        "seed {seed}: a crouch lowered the pelvis by {}",
                        z(r.start) - low
                    );
                }
                MoveKind::Travel => {
                    let (a, b) = (&d.frames[r.start], &d.frames[r.end - 1]);
                    let dist = (a[0] - b[0]).hypot(a[1] - b[1]);
                    assert!(
                        dist > 0.3,
                        "seed {seed}: a travel at {:.2} s covered {dist} m",
                        mv.start
                    );
                }
                _ => {}
            }
        }
    }
}

#[test]
fn the_root_stays_inside_the_capture_volume() {
    let s = subject("paper15");
    for (seed, half) in [(1, 1.5), (2, 1.5), (3, 1.5), (4, 1.0), (5, 0.8)] {
        let cfg = DanceConfig {
            volume_half_size: half,
            start_half_size: half.min(1.0) * 0.8,
            ..Default::default()
        };
        let d = choreograph(&s, &cfg, 25.0, 120.0, seed);
        let worst = d.frames.iter().map(|q| q[0].abs().max(q[1].abs())).fold(0.0, f64::max);
        assert!(
            worst <= half,
            "seed {seed}: root {worst} m from the centre in a ±{half} m volume"
        );
    }
}

#[test]
fn the_configuration_reads_from_a_scene_table() {
    let cfg: DanceConfig = toml::from_str("tempo = 1.2\nmoves = [\"spin\", \"arm_sweep\"]\nhold = 0.5").unwrap();
    assert_eq!(cfg.tempo, 1.2);
    assert_eq!(cfg.moves, vec![MoveKind::Spin, MoveKind::ArmSweep]);
    assert_eq!(cfg.hold, 0.5);
    assert_eq!(cfg.volume_half_size, DanceConfig::default().volume_half_size);
    assert!(toml::from_str::<DanceConfig>("tempo = 1.0\nspeed = 2.0").is_err());
    assert!(toml::from_str::<DanceConfig>("moves = [\"moonwalk\"]").is_err());
    assert!(DanceConfig {
        tempo: 0.0,
        ..Default::default()
    }
    .check()
    .is_err());
    // As a scene's `[motion]` table, tagged with its kind.
    #[derive(serde::Deserialize)]
    #[serde(tag = "kind", rename_all = "lowercase")]
    enum Motion {
        Dance(DanceConfig),
    }
    let Motion::Dance(m) = toml::from_str("kind = \"dance\"\nenergy = 0.8").unwrap();
    assert_eq!(
        m,
        DanceConfig {
            energy: 0.8,
            ..Default::default()
        }
    );
    assert!(toml::from_str::<Motion>("kind = \"dance\"\nenergyy = 0.8").is_err());
    // Only the enabled moves are danced.
    let s = subject("paper15");
    let d = choreograph(&s, &cfg, 25.0, 30.0, 3);
    assert!(d
        .moves
        .iter()
        .all(|m| matches!(m.kind, MoveKind::Spin | MoveKind::ArmSweep)));
    assert!(d.moves.iter().any(|m| m.kind == MoveKind::Spin) && d.moves.iter().any(|m| m.kind == MoveKind::ArmSweep));
    // No moves at all: the subject keeps standing.
    let still = DanceConfig {
        moves: vec![],
        ..Default::default()
    };
    let d = choreograph(&s, &still, 25.0, 5.0, 3);
    let (a, b) = (&d.frames[0], d.frames.last().unwrap());
    assert!((a[0] - b[0]).abs() < 0.02 && (a[1] - b[1]).abs() < 0.02);
}

#[test]
fn tempo_and_energy_change_the_pace() {
    let s = subject("fullbody");
    let stats = |cfg: DanceConfig| {
        let d = choreograph(&s, &cfg, 50.0, 30.0, 4);
        motion_stats(&marker_trajectories(&s, &d.frames), 50.0)
    };
    let normal = stats(DanceConfig::default());
    let slow = stats(DanceConfig {
        tempo: 0.6,
        ..Default::default()
    });
    let calm = stats(DanceConfig {
        energy: 0.5,
        ..Default::default()
    });
    println!(
        "default: {}\ntempo 0.6: {}\nenergy 0.5: {}",
        stats_line(&normal),
        stats_line(&slow),
        stats_line(&calm)
    );
    assert!(slow.speed_p95 < 0.9 * normal.speed_p95);
    assert!(calm.speed_p95 < 0.9 * normal.speed_p95);
}

#[test]
fn motion_stats_of_a_known_trajectory() {
    // A marker on a circle of radius 0.5 m at 2 rad/s: speed 1 m/s, acceleration 2 m/s².
    let fps = 200.0;
    let frames: Vec<Vec<Point3<f64>>> = (0..400)
        .map(|k| {
            let a = 2.0 * k as f64 / fps;
            vec![
                Point3::new(0.5 * a.cos(), 0.5 * a.sin(), 1.0),
                Point3::new(0.0, 0.0, 0.0),
            ]
        })
        .collect();
    let s = motion_stats(&frames, fps);
    // Half the samples are the still marker.
    assert!(s.speed_p50 < 1.0 && (s.speed_p95 - 1.0).abs() < 1e-3, "{s:?}");
    assert!((s.accel_p95 - 2.0).abs() < 1e-3, "{s:?}");
}

#[test]
fn extreme_settings_still_give_valid_motion() {
    let s = subject("paper15");
    let mut data = s.data();
    for cfg in [
        DanceConfig {
            energy: 0.0,
            ..Default::default()
        },
        DanceConfig {
            energy: 1.5,
            ..Default::default()
        },
        DanceConfig {
            tempo: 4.0,
            ..Default::default()
        },
        DanceConfig {
            tempo: 0.25,
            hold: 0.0,
            ..Default::default()
        },
        DanceConfig {
            volume_half_size: 0.5,
            start_half_size: 0.0,
            sway_deg: 0.0,
            ..Default::default()
        },
    ] {
        for fps in [10.0, 240.0] {
            let d = choreograph(&s, &cfg, fps, 20.0, 11);
            assert_eq!(d.frames.len(), (20.0 * fps) as usize);
            for q in &d.frames {
                assert!(q.iter().all(|v| v.is_finite()), "{cfg:?}: non-finite qpos");
                let h = cfg.volume_half_size;
                assert!(q[0].abs() <= h && q[1].abs() <= h, "{cfg:?}: left the volume");
                let l = lowest(&s, &mut data, q);
                assert!(l > -0.02, "{cfg:?} at {fps} fps: a foot {l} m below the floor");
            }
            for j in &s.joints {
                assert!(d
                    .frames
                    .iter()
                    .all(|q| q[j.qpos] >= j.range[0] && q[j.qpos] <= j.range[1]));
            }
        }
    }
}

/// Many seeds, every check, and the statistics and timing (`--nocapture` prints them); about
/// 2.5 s in release, so it runs with the suite.
#[test]
fn many_seeds() {
    let s = subject("fullbody");
    let fps = 100.0;
    let mut data = s.data();
    let (mut worst, mut lo, mut hi, mut root, mut us) = (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64, 0.0);
    let (mut speeds, mut accels) = (Vec::new(), Vec::new());
    let mut travel = f64::INFINITY;
    let n = 40;
    for seed in 100..100 + n {
        let t = Instant::now();
        let d = choreograph(&s, &DanceConfig::default(), fps, 60.0, seed);
        us += t.elapsed().as_secs_f64() * 1e6 / d.frames.len() as f64 / n as f64;
        assert_eq!(d.clamped_frames, 0, "seed {seed}");
        for kind in MoveKind::ALL {
            assert!(d.moves.iter().any(|m| m.kind == kind), "seed {seed}: no {kind:?}");
        }
        for mv in d.moves.iter().filter(|m| m.kind == MoveKind::Travel && m.end < 60.0) {
            let (a, b) = (&d.frames[(mv.start * fps) as usize], &d.frames[(mv.end * fps) as usize]);
            travel = travel.min((a[0] - b[0]).hypot(a[1] - b[1]));
        }
        let m = marker_trajectories(&s, &d.frames);
        for (k, q) in d.frames.iter().enumerate() {
            let l = lowest(&s, &mut data, q);
            lo = lo.min(l);
            if kind_at(&d, k as f64 / fps) != Some(MoveKind::Jump) {
                hi = hi.max(l);
            }
            root = root.max(q[0].abs()).max(q[1].abs());
            if k > 0 {
                for (a, b) in m[k].iter().zip(&m[k - 1]) {
                    worst = worst.max((a - b).norm() * fps);
                }
            }
        }
        let st = motion_stats(&m[..2000], fps);
        speeds.push(st.speed_p95);
        accels.push(st.accel_p95);
    }
    speeds.sort_by(f64::total_cmp);
    accels.sort_by(f64::total_cmp);
    println!(
        "{n} dances of 60 s: fastest marker {worst:.2} m/s, lowest point {lo:.4} m, highest outside jumps {hi:.4} m, \
         root within ±{root:.2} m, shortest travel {travel:.2} m, {us:.1} µs per frame"
    );
    println!(
        "first 20 s at 100 fps: p95 speed {:.2}..{:.2} m/s, p95 acceleration {:.1}..{:.1} m/s²",
        speeds[0],
        speeds[speeds.len() - 1],
        accels[0],
        accels[accels.len() - 1]
    );
    assert!(worst < 6.0 && lo >= -0.02 && hi <= 0.03 && root <= 1.5 && travel > 0.3);
    assert!(speeds[0] >= 0.8 && speeds[speeds.len() - 1] <= 2.5);
    assert!(accels[0] >= 7.0 && accels[accels.len() - 1] <= 30.0);
}
