//! Realistic variation (issue 15.1): population subjects, start poses, drawn sensor values,
//! dropouts and exits, random rigs, what truth/ records of them, and bad ranges.
use mujoco_rs::prelude::*;
use nalgebra::{Point2, Point3, Vector3};
use std::path::{Path, PathBuf};
use trellis_model::subject::{Data, HUMANOID_XML};
use trellis_model::truth::Variation;
use trellis_model::{Label, Shape, ShapeKind, Subject};
use trellis_sim::choreography::{choreograph, DanceConfig};
use trellis_sim::population::{surface_distance, vary};
use trellis_sim::start::StartPose;
use trellis_sim::{simulate, Overrides, Scene};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `text` with each dotted `key = value` set: the line replaced inside its table, else added
/// under the table's header, else the table appended.
fn with(text: &str, sets: &[(&str, &str)]) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    for (path, value) in sets {
        let (table, key) = path.rsplit_once('.').unwrap_or(("", path));
        let header = format!("[{table}]");
        let start = if table.is_empty() {
            Some(0)
        } else {
            lines.iter().position(|l| l.trim() == header).map(|i| i + 1)
        };
        let Some(start) = start else {
            lines.push(header);
            lines.push(format!("{key} = {value}"));
            continue;
        };
        let end = (start..lines.len())
            .find(|&i| lines[i].starts_with('['))
            .unwrap_or(lines.len());
        let line = format!("{key} = {value}");
        match (start..end).find(|&i| lines[i].split('=').next().is_some_and(|k| k.trim() == key)) {
            Some(i) => lines[i] = line,
            None => lines.insert(start, line),
        }
    }
    lines.join("\n") + "\n"
}

fn paper_text(sets: &[(&str, &str)]) -> String {
    with(
        &std::fs::read_to_string(root().join("scenes/paper.toml")).unwrap(),
        sets,
    )
}

fn paper(sets: &[(&str, &str)]) -> Scene {
    Scene::from_toml(&root().join("scenes/paper.toml"), &paper_text(sets)).unwrap()
}

fn scene_error(sets: &[(&str, &str)]) -> String {
    match Scene::from_toml(Path::new("bad.toml"), &paper_text(sets)) {
        Ok(_) => panic!("{sets:?} was accepted"),
        Err(e) => e.to_string(),
    }
}

/// Standing height measured here, independently: top of the head to the soles, zero pose.
fn measured_height(s: &Subject) -> f64 {
    let mut d = s.data();
    s.set_pose(&mut d, &s.zero_pose(0.0, 0.0, 0.0));
    let sh = s.shapes(&d);
    let ext = |sh: &Shape| match sh.kind {
        ShapeKind::Sphere { radius } => radius,
        ShapeKind::Capsule { radius, half_length } => radius + half_length * sh.rotation[(2, 2)].abs(),
        ShapeKind::Ellipsoid { radii } => {
            let r = sh.rotation.row(2);
            ((r[0] * radii.x).powi(2) + (r[1] * radii.y).powi(2) + (r[2] * radii.z).powi(2)).sqrt()
        }
    };
    let top = sh.iter().map(|s| s.centre.z + ext(s)).fold(f64::NEG_INFINITY, f64::max);
    let bottom = sh.iter().map(|s| s.centre.z - ext(s)).fold(f64::INFINITY, f64::min);
    top - bottom
}

#[test]
fn statures_span_the_range_and_are_the_true_bodys_measured_height() {
    let scene = paper(&[("subject.stature_m", "[1.50, 1.95]"), ("subject.segment_pct", "4.0")]);
    let nominal = scene.build_subject().unwrap();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for seed in 1..=24 {
        let v = vary(&scene.subject, &nominal, seed).unwrap().expect("a varied subject");
        let r = &v.record;
        assert!((1.50..=1.95).contains(&r.stature_m), "seed {seed}: {}", r.stature_m);
        // The truth's MJCF, compiled again, is the drawn height within a millimetre.
        let truth = Subject::from_xml(v.xml.as_deref().unwrap(), &nominal.marker_names).unwrap();
        let h = measured_height(&truth);
        assert!((h - r.stature_m).abs() < 1e-3, "seed {seed}: {h} vs {}", r.stature_m);
        assert!((r.model_stature_m - measured_height(&nominal)).abs() < 1e-9);
        (lo, hi) = (lo.min(h), hi.max(h));
        // Segment factors within ±4%, left and right alike.
        for s in &r.segments {
            assert!((0.96..=1.04).contains(&s.factor), "{}: {}", s.body, s.factor);
            if let Some(other) = s.body.strip_prefix("l_") {
                let r_side = r.segments.iter().find(|x| x.body == format!("r_{other}")).unwrap();
                assert_eq!(s.factor, r_side.factor);
            }
        }
        assert!(r.segments.iter().any(|s| (s.factor - 1.0).abs() > 1e-3));
    }
    assert!(lo < 1.60 && hi > 1.85, "24 seeds span only {lo:.3}–{hi:.3} m");
}

#[test]
fn markers_slide_along_the_skin_within_their_distances() {
    let scene = paper(&[
        ("subject.markers", "\"fullbody\""),
        ("subject.skin_offset_mm", "10.0"),
        ("subject.misplaced_share", "0.2"),
        ("subject.misplaced_mm", "[20.0, 30.0]"),
        ("subject.segment_pct", "3.0"),
    ]);
    let nominal = scene.build_subject().unwrap();
    let (mut skin, mut misplaced, mut longest_skin) = (0, 0, 0.0f64);
    for seed in 1..=6 {
        let v = vary(&scene.subject, &nominal, seed).unwrap().unwrap();
        let s = &v.subject;
        let mut d = s.data();
        s.set_pose(&mut d, &s.zero_pose(0.0, 0.0, 0.0));
        let shapes = s.shapes(&d);
        let after = s.markers(&d);
        for (k, m) in v.record.markers.iter().enumerate() {
            // In the zero pose every body frame is the world's: the site before the move.
            let before = after[k] - Vector3::from(m.offset);
            let own: Vec<&Shape> = shapes.iter().filter(|x| x.body == s.marker_bodies[k]).collect();
            let dist = |p: &Point3<f64>| {
                own.iter()
                    .map(|x| surface_distance(x, p).0)
                    .fold(f64::INFINITY, f64::min)
            };
            let (d0, d1) = (dist(&before), dist(&after[k]));
            assert!((d0 - d1).abs() < 1e-5, "seed {seed} {}: {d0} → {d1}", m.name);
            let len = (after[k] - before).norm() * 1000.0;
            assert!((len - m.distance_mm).abs() < 1e-6);
            match m.kind.as_str() {
                "skin" => {
                    assert!(len <= 10.0 + 1e-6, "{}: {len} mm", m.name);
                    skin += 1;
                    longest_skin = longest_skin.max(len);
                }
                "misplaced" => {
                    assert!((20.0 - 1e-6..=30.0 + 1e-6).contains(&len), "{}: {len} mm", m.name);
                    misplaced += 1;
                }
                k => panic!("kind {k}"),
            }
        }
    }
    assert!(
        misplaced > 10 && skin > 150,
        "{misplaced} misplaced, {skin} on the skin"
    );
    assert!(longest_skin > 9.0, "{longest_skin}");
}

#[test]
fn observations_keep_the_nominal_subject_and_truth_records_the_varied_one() {
    let mut scene = paper(&[("subject.stature_m", "1.85"), ("subject.skin_offset_mm", "10.0")]);
    scene.duration = 0.2;
    let seq = simulate(&scene, &|_| {}).unwrap();
    assert_eq!(seq.subject_xml, HUMANOID_XML);
    let xml = seq.truth.subject_xml.as_deref().expect("truth/subject.xml");
    let truth = Subject::from_xml(xml, &seq.meta.markers).unwrap();
    assert!((measured_height(&truth) - 1.85).abs() < 1e-6);
    // The truth's markers are the varied body's at the true pose.
    let mut d = truth.data();
    for (q, ms) in seq.truth.poses.iter().zip(&seq.truth.markers) {
        truth.set_pose(&mut d, q);
        for (a, b) in truth.markers(&d).iter().zip(ms) {
            assert!((a - b).norm() < 1e-9);
        }
    }
    let v = seq.truth.variation.as_ref().unwrap();
    assert!(v.subject.is_some() && v.start.is_none() && v.sensor.is_none() && v.rig.is_none());
    // The folder round trip: both files written and read back.
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    trellis_model::Staging::new(&dir).unwrap().commit(&seq).unwrap();
    assert_eq!(
        std::fs::read_to_string(dir.join("observations/subject.xml")).unwrap(),
        HUMANOID_XML
    );
    let back = Variation::load(&dir.join("truth/variation.toml")).unwrap();
    assert_eq!(&back, v);
}

#[test]
fn the_paper_scenario_records_no_variation() {
    let mut scene = Scene::load(&root().join("scenes/paper.toml")).unwrap();
    scene.duration = 0.2;
    let seq = simulate(&scene, &|_| {}).unwrap();
    assert!(seq.truth.variation.is_none() && seq.truth.subject_xml.is_none());
    for name in ["paper.toml", "studio8.toml", "cmu-dance.toml"] {
        let s = Scene::load(&root().join("scenes").join(name)).unwrap();
        assert!(
            !s.subject.population() && s.events.is_off() && !s.sensor.ranges.any(),
            "{name}"
        );
    }
    // The realistic studio turns every variation on.
    let s = Scene::load(&root().join("scenes/studio-realistic.toml")).unwrap();
    assert!(s.subject.population() && !s.events.is_off() && s.sensor.ranges.any());
    assert!(matches!(s.rig, trellis_sim::scene::RigSpec::Random(_)));
    assert!(matches!(&s.motion, trellis_sim::scene::MotionSpec::Dance(d) if d.start == StartPose::Any));
}

fn arm_elevation_deg(s: &Subject, d: &Data, side: &str) -> f64 {
    let b = |n: &str| Point3::from(d.xpos()[s.model.name_to_id(MjtObjBase::mjOBJ_BODY, n).unwrap()]);
    let v = b(&format!("{side}_forearm")) - b(&format!("{side}_upper_arm"));
    // 0 = hanging straight down, 90 = horizontal.
    (-v.z / v.norm()).acos().to_degrees()
}

fn within_limits(s: &Subject, q: &[f64]) -> bool {
    s.joints
        .iter()
        .all(|j| q[j.qpos] >= j.range[0] - 1e-9 && q[j.qpos] <= j.range[1] + 1e-9)
}

#[test]
fn start_poses_are_what_they_say() {
    let s = Subject::humanoid("paper15").unwrap();
    let mut d = s.data();
    let open = |start: StartPose, seed: u64| {
        let cfg = DanceConfig {
            start,
            ..DanceConfig::default()
        };
        choreograph(&s, &cfg, 25.0, 0.8, seed)
    };
    for seed in 1..=3 {
        let a = open(StartPose::APose, seed);
        s.set_pose(&mut d, &a.frames[0]);
        let e = arm_elevation_deg(&s, &d, "l");
        assert!((e - 40.0).abs() < 3.0, "A-pose arm at {e}°");
        let t = open(StartPose::TPose, seed);
        for f in [0, 10] {
            s.set_pose(&mut d, &t.frames[f]);
            for side in ["l", "r"] {
                let e = arm_elevation_deg(&s, &d, side);
                assert!((e - 90.0).abs() < 3.0, "T-pose {side} arm at {e}°, frame {f}");
            }
        }
        let down = open(StartPose::ArmsDown, seed);
        s.set_pose(&mut d, &down.frames[0]);
        assert!(arm_elevation_deg(&s, &d, "l") < 10.0 && arm_elevation_deg(&s, &d, "r") < 10.0);
        for dance in [&a, &t, &down] {
            assert!(dance.frames.iter().all(|q| within_limits(&s, q)));
        }
        // Relaxed: both feet on the floor, weight on one leg (one knee bent), a trunk lean.
        let r = open(StartPose::Relaxed, seed);
        let q = &r.frames[0];
        assert!(within_limits(&s, q));
        s.set_pose(&mut d, q);
        let foot_low = |n: &str| {
            let b = s.model.name_to_id(MjtObjBase::mjOBJ_BODY, n).unwrap();
            s.shapes(&d)
                .iter()
                .filter(|x| x.body == b)
                .map(|x| x.lowest_z())
                .fold(f64::INFINITY, f64::min)
        };
        let (l, rr) = (foot_low("l_foot"), foot_low("r_foot"));
        assert!(l.abs() < 0.01 && rr.abs() < 0.01, "feet at {l:.4}, {rr:.4}");
        let joint = |n: &str| q[s.joint(n).unwrap().qpos].to_degrees();
        let (lk, rk) = (joint("l_knee"), joint("r_knee"));
        assert!(lk.max(rk) > 7.0 && lk.min(rk) < 1.0, "knees {lk:.1}, {rk:.1}");
        let lean = joint("abdomen_x").hypot(joint("abdomen_y"));
        assert!(lean > 0.5, "lean {lean}");
        assert_eq!(r.opening.kind, StartPose::Relaxed);
    }
}

#[test]
fn mid_motion_starts_inside_the_dance_and_any_draws_every_kind() {
    let s = Subject::humanoid("paper15").unwrap();
    let cfg = |start| DanceConfig {
        start,
        ..DanceConfig::default()
    };
    for seed in 1..=3 {
        let mid = choreograph(&s, &cfg(StartPose::MidMotion), 25.0, 1.0, seed);
        let skip = (mid.opening.skip * 25.0).round() as usize;
        assert!(mid.opening.skip >= 3.0 && mid.opening.skip <= 8.0);
        // The same dance, its first `skip` frames dropped, bit for bit.
        let full = choreograph(&s, &cfg(StartPose::APose), 25.0, 1.0 + skip as f64 / 25.0, seed);
        assert_eq!(mid.frames[..], full.frames[skip..]);
        // Not a calibration pose: far from each of them, and moving.
        let apart = |a: &[f64], b: &[f64]| {
            s.joints
                .iter()
                .map(|j| (a[j.qpos] - b[j.qpos]).abs().to_degrees())
                .fold(0.0, f64::max)
        };
        for pose in [StartPose::APose, StartPose::TPose, StartPose::ArmsDown] {
            let q = trellis_sim::start::Start::resolve(pose, seed, 1.0, &s).qpos(&s, 0.0, 0.0, 0.0);
            let far = apart(&mid.frames[0], &q);
            assert!(far > 10.0, "seed {seed}: {far:.1}° from the {}", pose.name());
        }
        let moving = (1..mid.frames.len())
            .map(|k| apart(&mid.frames[k], &mid.frames[0]))
            .fold(0.0, f64::max);
        assert!(moving > 5.0, "seed {seed}: {moving:.1}° in 1 s");
        assert!(mid.moves.iter().all(|m| m.end > 0.0));
    }
    let mut kinds: Vec<StartPose> = (1..=40)
        .map(|seed| trellis_sim::start::Start::resolve(StartPose::Any, seed, 1.0, &s).kind)
        .collect();
    kinds.sort_by_key(|k| k.name());
    kinds.dedup();
    assert_eq!(kinds.len(), 5, "{kinds:?}");
}

#[test]
fn bvh_playback_opens_in_the_start_pose_or_mid_motion() {
    let text = std::fs::read_to_string(root().join("scenes/cmu-dance.toml")).unwrap();
    let load = |start: &str| {
        let t = text.replace("kind = \"bvh\"\n", &format!("kind = \"bvh\"\n{start}\n"));
        let mut sc = Scene::from_toml(&root().join("scenes/cmu-dance.toml"), &t).unwrap();
        sc.duration = 1.5;
        sc
    };
    let t = simulate(&load("start = \"t-pose\""), &|_| {}).unwrap();
    let s = Subject::from_xml(&t.subject_xml, &t.meta.markers).unwrap();
    let mut d = s.data();
    s.set_pose(&mut d, &t.truth.poses[0]);
    assert!((arm_elevation_deg(&s, &d, "l") - 90.0).abs() < 3.0);
    assert_eq!(t.truth.variation.unwrap().start.unwrap().kind, "t-pose");
    // A place and a pose together; the pose twice is an error.
    let both = simulate(&load("start = [0.5, 0.0]\nstart_pose = \"arms-down\""), &|_| {}).unwrap();
    s.set_pose(&mut d, &both.truth.poses[0]);
    assert!(arm_elevation_deg(&s, &d, "l") < 10.0);
    let t2 = text.replace(
        "kind = \"bvh\"\n",
        "kind = \"bvh\"\nstart = \"t-pose\"\nstart_pose = \"relaxed\"\n",
    );
    let e = Scene::from_toml(Path::new("bad.toml"), &t2).unwrap_err().to_string();
    assert!(e.contains("bad.toml:") && e.contains("start pose once"), "{e}");
    // Mid-motion: no blend, the first frame is the motion's own (the A-pose run's frame after its blend).
    let mid = simulate(&load("start = \"mid-motion\""), &|_| {}).unwrap();
    let a = s.a_pose(0.0, 0.0, 0.0);
    let far = s
        .joints
        .iter()
        .map(|j| (mid.truth.poses[0][j.qpos] - a[j.qpos]).abs().to_degrees())
        .fold(0.0, f64::max);
    assert!(far > 10.0, "{far}");
}

#[test]
fn sensor_ranges_are_drawn_per_sequence_and_recorded() {
    let mut scene = paper(&[
        ("sensor.noise_px", "[0.3, 1.5]"),
        ("sensor.detect_prob", "[0.85, 0.99]"),
        ("sensor.false_alarms", "[0.0, 4.0]"),
        ("sensor.merge_radius_px", "[1.0, 3.0]"),
    ]);
    let drawn: Vec<_> = (1..=12).map(|seed| scene.sensor.drawn(seed)).collect();
    for d in &drawn {
        assert!((0.3..=1.5).contains(&d.noise_px) && (0.85..=0.99).contains(&d.detect_prob));
        assert!((0.0..=4.0).contains(&d.false_alarms) && (1.0..=3.0).contains(&d.merge_radius_px));
        assert!(!d.ranges.any());
    }
    assert!(drawn.windows(2).all(|w| w[0].noise_px != w[1].noise_px));
    // A command-line value fixes that field and leaves the others drawn.
    scene
        .apply(&Overrides {
            noise_px: Some(0.5),
            ..Overrides::default()
        })
        .unwrap();
    let d = scene.sensor.drawn(3);
    assert_eq!(d.noise_px, 0.5);
    assert_eq!(d.detect_prob, drawn[2].detect_prob);
    // Recorded in the truth.
    scene.duration = 0.4;
    scene.seed = 3;
    let seq = simulate(&scene, &|_| {}).unwrap();
    let v = seq.truth.variation.unwrap().sensor.unwrap();
    assert_eq!(v.noise_px, 0.5);
    assert_eq!(v.detect_prob, drawn[2].detect_prob);
}

/// A 4 s paper sequence at 25 fps with the given extra settings.
fn short(sets: &[(&str, &str)]) -> trellis_model::Sequence {
    let mut scene = paper(sets);
    scene.duration = 4.0;
    simulate(&scene, &|_| {}).unwrap()
}

#[test]
fn dropouts_silence_their_camera_and_nothing_else() {
    let plain = short(&[]);
    let seq = short(&[("events.dropouts", "{ per_minute = 30.0, seconds = [0.3, 1.0] }")]);
    let v = seq.truth.variation.as_ref().unwrap();
    assert!(!v.dropouts.is_empty() && v.exits.is_empty());
    let mut silenced = 0;
    for f in 0..seq.meta.frames {
        for c in 0..2 {
            let dropped = v.dropouts.iter().any(|i| i.camera == Some(c) && i.contains(f));
            let dets = &seq.observations.frames[f].cameras[c];
            if dropped {
                assert!(
                    dets.is_empty() && seq.truth.labels[f][c].is_empty(),
                    "frame {f} camera {c}"
                );
                assert!((0..seq.meta.markers.len()).all(|m| !seq.truth.visibility[f][m * 2 + c]));
                silenced += 1;
            } else {
                // The other camera-frames are those of the sequence without dropouts.
                assert_eq!(dets, &plain.observations.frames[f].cameras[c], "frame {f} camera {c}");
            }
        }
    }
    assert!(silenced > 5, "{silenced}");
    for i in &v.dropouts {
        assert_eq!(i.first_frame, (i.start_s * 25.0).ceil() as usize);
        assert!(i.end_s - i.start_s >= 0.3 - 1e-9 && i.end_s - i.start_s <= 1.0 + 1e-9);
    }
}

#[test]
fn during_an_exit_no_marker_is_seen_and_false_alarms_go_on() {
    let seq = short(&[
        ("events.exits", "{ per_minute = 60.0, seconds = [0.5, 1.0] }"),
        ("sensor.false_alarms", "3.0"),
    ]);
    let v = seq.truth.variation.as_ref().unwrap();
    assert!(!v.exits.is_empty() && v.dropouts.is_empty());
    let (mut inside, mut fa) = (0, 0);
    for f in 0..seq.meta.frames {
        if !v.exits.iter().any(|i| i.contains(f)) {
            continue;
        }
        inside += 1;
        assert!(seq.truth.visibility[f].iter().all(|v| !v), "frame {f}");
        for labels in &seq.truth.labels[f] {
            assert!(labels.iter().all(|l| *l == Label::FalseAlarm), "frame {f}");
            fa += labels.len();
        }
    }
    assert!(inside >= 12 && fa > inside, "{inside} frames, {fa} false alarms");
    // Occlusions hide the same way.
    let occ = short(&[("events.occlusions", "{ per_minute = 30.0, seconds = 0.5 }")]);
    let o = occ.truth.variation.as_ref().unwrap();
    assert!(!o.occlusions.is_empty());
    for i in &o.occlusions {
        for f in i.first_frame..i.end_frame {
            assert!(occ.truth.labels[f].iter().flatten().all(|l| *l == Label::FalseAlarm));
        }
    }
}

fn random_rig(seed: u64, extra: &[(&str, &str)]) -> (trellis_model::Rig, trellis_model::truth::RigVariation) {
    let mut sets = vec![("rig.kind", "\"random\""), ("rig.count", "8")];
    sets.extend_from_slice(extra);
    let text = paper_text(&sets)
        .lines()
        .filter(|l| {
            !["radius", "height", "image", "hfov_deg"]
                .iter()
                .any(|k| l.starts_with(k))
        })
        .collect::<Vec<_>>()
        .join("\n");
    let mut scene = Scene::from_toml(&root().join("scenes/paper.toml"), &text).unwrap();
    scene.seed = seed;
    let (rig, record) = scene.build_rig_drawn().unwrap();
    (rig, record.unwrap())
}

#[test]
fn random_rigs_are_realistic_and_every_camera_sees_the_centre() {
    let centre = Point3::new(0.0, 0.0, 1.0);
    let (mut portrait, mut landscape, mut partial, mut ceiling, mut tripod) = (0, 0, 0, 0, 0);
    let mut layouts = std::collections::BTreeSet::new();
    let corners: Vec<Point3<f64>> = (0..8)
        .map(|i| {
            Point3::new(
                if i & 1 == 0 { -1.5 } else { 1.5 },
                if i & 2 == 0 { -1.5 } else { 1.5 },
                if i & 4 == 0 { 0.0 } else { 2.0 },
            )
        })
        .collect();
    for seed in 1..=20 {
        let (rig, rec) = random_rig(seed, &[]);
        layouts.insert(rec.layout.clone());
        assert_eq!(rig.cameras.len(), 8);
        for (cam, r) in rig.cameras.iter().zip(&rec.cameras) {
            let uv = cam.project(&centre).expect("the centre is in front");
            assert!(cam.in_image(&uv), "seed {seed} {}: centre at {uv}", cam.name);
            assert!((uv - Point2::from(r.centre_px)).norm() < 1e-9);
            let c = cam.centre();
            let dist = (c.x - centre.x).hypot(c.y - centre.y);
            assert!((2.0 - 1e-9..=6.0 + 1e-9).contains(&dist), "distance {dist}");
            assert!((dist - r.distance_m).abs() < 1e-9 && (c.z - r.height_m).abs() < 1e-12);
            match r.mount.as_str() {
                "ceiling" => {
                    assert!((2.2..=3.5).contains(&c.z));
                    // Looking down: the optical axis points below the horizon.
                    assert!(cam.rotation.row(2)[2] < 0.0);
                    ceiling += 1;
                }
                "tripod" => {
                    assert!((1.2..=2.0).contains(&c.z));
                    tripod += 1;
                }
                m => panic!("{m}"),
            }
            let (long, short) = (cam.width.max(cam.height), cam.width.min(cam.height));
            assert!(
                (640..=2048).contains(&long) && (480..=1088).contains(&short),
                "{}×{}",
                cam.width,
                cam.height
            );
            if cam.height > cam.width {
                portrait += 1;
            } else {
                landscape += 1;
            }
            assert!((30.0..=80.0).contains(&r.fov_long_deg) && r.hfov_deg <= r.fov_long_deg + 1e-9);
            let d = &cam.distortion;
            assert_eq!([d.k1, d.k2, d.p1, d.p2, d.k3], r.distortion);
            assert!(d.k1 < 0.1 && d.k1 > -0.4 && d.p1.abs() <= 1e-3 && d.p2.abs() <= 1e-3);
            // undistort ∘ distort is the identity over the whole image.
            for i in 0..=8 {
                for j in 0..=8 {
                    let px = Point2::new(
                        -0.5 + cam.width as f64 * i as f64 / 8.0,
                        -0.5 + cam.height as f64 * j as f64 / 8.0,
                    );
                    let (x, y) = cam.normalised(&px);
                    let (xd, yd) = d.apply(x, y);
                    let back = Point2::new(cam.fx * xd + cam.cx, cam.fy * yd + cam.cy);
                    assert!((back - px).norm() < 1e-6, "{}: {px} → {back}", cam.name);
                }
            }
            if corners
                .iter()
                .any(|p| !cam.project(p).is_some_and(|uv| cam.in_image(&uv)))
            {
                partial += 1;
            }
        }
    }
    assert!(
        portrait > 10 && landscape > 80,
        "{portrait} portrait, {landscape} landscape"
    );
    assert!(ceiling > 40 && tripod > 40, "{ceiling} ceiling, {tripod} tripod");
    assert!(partial > 20, "only {partial} cameras see part of the volume");
    assert_eq!(layouts.len(), 2, "{layouts:?}");
}

#[test]
fn random_rigs_differ_between_seeds_and_repeat_for_one() {
    let (a, ra) = random_rig(5, &[]);
    let (b, rb) = random_rig(5, &[]);
    let (c, _) = random_rig(6, &[]);
    assert_eq!(a.to_toml(), b.to_toml());
    assert_eq!(ra, rb);
    assert_ne!(a.to_toml(), c.to_toml());
    // A rig seed of its own keeps the rig across sequences.
    let (d, _) = random_rig(7, &[("rig.seed", "5")]);
    assert_eq!(a.to_toml(), d.to_toml());
    // Layout, mount and orientation can be pinned; a file round trip keeps the lenses.
    let (w, rw) = random_rig(
        3,
        &[
            ("rig.layout", "\"wall\""),
            ("rig.mount", "\"tripod\""),
            ("rig.orientation", "\"portrait\""),
        ],
    );
    assert_eq!(rw.layout, "wall");
    assert!(rw
        .cameras
        .iter()
        .all(|c| c.mount == "tripod" && c.orientation == "portrait"));
    let back = trellis_model::Rig::from_toml(Path::new("r.toml"), &w.to_toml()).unwrap();
    assert_eq!(back.cameras.len(), 8);
    for (x, y) in w.cameras.iter().zip(&back.cameras) {
        assert_eq!(x.distortion, y.distortion);
        let p = Point3::new(0.3, -0.2, 1.2);
        assert!((x.project(&p).unwrap() - y.project(&p).unwrap()).norm() < 1e-6);
    }
    // --cameras sets the count.
    let text = paper_text(&[("rig.kind", "\"random\""), ("rig.count", "8")])
        .lines()
        .filter(|l| {
            !["radius", "height", "image", "hfov_deg"]
                .iter()
                .any(|k| l.starts_with(k))
        })
        .collect::<Vec<_>>()
        .join("\n");
    let mut scene = Scene::from_toml(Path::new("s.toml"), &text).unwrap();
    scene
        .apply(&Overrides {
            cameras: Some(3),
            ..Overrides::default()
        })
        .unwrap();
    assert_eq!(scene.build_rig().unwrap().cameras.len(), 3);
}

#[test]
fn a_drawn_camera_projects_as_its_record_says() {
    let (rig, rec) = random_rig(11, &[("rig.distortion", "true")]);
    let (cam, r) = (&rig.cameras[0], &rec.cameras[0]);
    // Placement: the recorded azimuth, distance and height around the volume centre.
    let az = r.azimuth_deg.to_radians();
    let expect = Point3::new(r.distance_m * az.cos(), r.distance_m * az.sin(), r.height_m);
    assert!((cam.centre() - expect).norm() < 1e-9);
    // Focal length from the lens's field of view across the long side.
    let long = cam.width.max(cam.height) as f64;
    assert!((cam.fx - 0.5 * long / (0.5 * r.fov_long_deg.to_radians()).tan()).abs() < 1e-9);
    assert_eq!(cam.fx, cam.fy);
    // A point on the optical axis lands on the principal point.
    let axis = cam.centre() + cam.rotation.row(2).transpose() * 3.0;
    let uv = cam.project(&axis).unwrap();
    assert!((uv - Point2::new(cam.cx, cam.cy)).norm() < 1e-9);
    // The volume centre by hand: camera frame, pinhole, Brown–Conrady (OpenCV), pixels.
    let p = cam.rotation * Vector3::new(0.0, 0.0, 1.0) + cam.translation;
    let (x, y) = (p.x / p.z, p.y / p.z);
    let [k1, k2, p1, p2, k3] = r.distortion;
    let r2 = x * x + y * y;
    let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
    let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
    let hand = Point2::new(cam.fx * xd + cam.cx, cam.fy * yd + cam.cy);
    assert!(
        (hand - Point2::from(r.centre_px)).norm() < 1e-9,
        "{hand} vs {:?}",
        r.centre_px
    );
    // The aim offset: the centre's direction in the camera frame is (tan yaw, tan pitch, 1)
    // turned by the roll about the optical axis.
    let [yaw, pitch, roll] = r.aim_offset_deg.map(f64::to_radians);
    let (c, s) = (roll.cos(), roll.sin());
    let (ax, ay) = (yaw.tan(), pitch.tan());
    assert!((x - (c * ax - s * ay)).abs() < 1e-9 && (y - (s * ax + c * ay)).abs() < 1e-9);
}

#[test]
fn impossible_ranges_name_the_file_line_and_field() {
    let line_of = |e: &str| e.split(':').nth(1).and_then(|l| l.trim().parse::<usize>().ok());
    let cases: [(&[(&str, &str)], &str); 9] = [
        (&[("subject.stature_m", "[1.9, 1.6]")], "subject.stature_m"),
        (&[("subject.stature_m", "-1.7")], "subject.stature_m"),
        (
            &[("subject.stature_m", "1.7"), ("subject.scale", "1.1")],
            "subject.stature_m",
        ),
        (
            &[("subject.segment_pct", "4"), ("subject.limb_length_pct", "2")],
            "subject.segment_pct",
        ),
        (
            &[("subject.misplaced_mm", "[30, 20]"), ("subject.misplaced_share", "0.1")],
            "subject.misplaced_mm",
        ),
        (&[("sensor.noise_px", "[1.5, 0.3]")], "sensor.noise_px"),
        (&[("sensor.detect_prob", "[0.9, 1.2]")], "sensor.detect_prob"),
        (
            &[("events.dropouts", "{ per_minute = 2.0, seconds = [2.0, 0.5] }")],
            "events.dropouts.seconds",
        ),
        (
            &[
                ("motion.start", "\"a-pose\""),
                ("events.exits", "{ per_minute = -1, seconds = 1 }"),
            ],
            "events.exits.per_minute",
        ),
    ];
    for (sets, field) in cases {
        let e = scene_error(sets);
        let text = paper_text(sets);
        let line = line_of(&e).unwrap_or_else(|| panic!("no line in `{e}`"));
        let key = field
            .rsplit('.')
            .nth(if field.starts_with("events") { 1 } else { 0 })
            .unwrap();
        assert!(e.starts_with("bad.toml:") && e.contains(field), "{e}");
        assert!(
            text.lines().nth(line - 1).unwrap().starts_with(key),
            "{e}: line {line} is `{}`",
            text.lines().nth(line - 1).unwrap()
        );
    }
    // A random rig with min above max.
    let text = paper_text(&[
        ("rig.kind", "\"random\""),
        ("rig.count", "4"),
        ("rig.distance_m", "[6, 2]"),
    ])
    .lines()
    .filter(|l| {
        !["radius", "height", "image", "hfov_deg"]
            .iter()
            .any(|k| l.starts_with(k))
    })
    .collect::<Vec<_>>()
    .join("\n");
    let e = Scene::from_toml(Path::new("bad.toml"), &text).unwrap_err().to_string();
    assert!(
        e.starts_with("bad.toml:") && e.contains("rig.distance_m") && e.contains("minimum 6 is above the maximum 2"),
        "{e}"
    );
    // An unknown start pose is a parse error with its line.
    let e = scene_error(&[("motion.start", "\"cartwheel\"")]);
    assert!(e.starts_with("bad.toml:") && e.contains("t-pose"), "{e}");
}

#[test]
fn the_image_detector_sees_no_marker_during_an_exit() {
    let mut scene = paper(&[
        ("sensor.detector", "\"image\""),
        ("events.exits", "{ per_minute = 120.0, seconds = 0.3 }"),
        ("events.dropouts", "{ per_minute = 120.0, seconds = 0.3 }"),
    ]);
    scene.duration = 1.2;
    let seq = simulate(&scene, &|_| {}).unwrap();
    let v = seq.truth.variation.as_ref().unwrap();
    assert!(!v.exits.is_empty() && !v.dropouts.is_empty());
    let mut seen_outside = 0;
    for f in 0..seq.meta.frames {
        let out = v.exits.iter().any(|i| i.contains(f));
        for (c, labels) in seq.truth.labels[f].iter().enumerate() {
            if v.dropouts.iter().any(|i| i.camera == Some(c) && i.contains(f)) {
                assert!(labels.is_empty());
            } else if out {
                assert!(labels.iter().all(|l| *l == Label::FalseAlarm), "frame {f}");
            } else {
                seen_outside += labels.iter().filter(|l| **l != Label::FalseAlarm).count();
            }
        }
    }
    assert!(seen_outside > 0);
}
