//! C3D playback (`[motion] kind = "c3d"`) on the real Dance1 capture: the cameras see the
//! file's own markers (checked against the file read here and projected with the rig), gaps
//! are never seen, the fitted body stays on the markers, and bad settings name their field.
use nalgebra::{Point3, Vector3};
use std::path::{Path, PathBuf};
use trellis_model::truth::Label;
use trellis_sim::c3d_motion::{self, C3dConfig};
use trellis_sim::{simulate, Scene};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn dance1() -> PathBuf {
    root().join("tests/data/Dance1.c3d")
}

/// The file's points in metres (file axes), `None` in a gap, read with c3dio here.
fn read_points(path: &Path) -> (Vec<Vec<Option<Vector3<f64>>>>, f64) {
    let c3d = c3dio::C3d::load_path(path.to_path_buf()).unwrap();
    let p = &c3d.points;
    let frames = (0..p.rows())
        .map(|f| {
            (0..p.cols())
                .map(|m| {
                    let q = &p[f][m];
                    let v = Vector3::new(q.point[0] as f64, q.point[1] as f64, q.point[2] as f64) / 1000.0;
                    (q.residual >= 0.0 && v != Vector3::zeros()).then_some(v)
                })
                .collect()
        })
        .collect();
    (frames, p.frame_rate as f64)
}

/// A scene playing `file` at `fps` for `duration` s on `cameras` cameras, with an ideal
/// sensor (no noise, no misses, no false alarms, no merging) unless `sensor` says otherwise.
fn scene_text(file: &Path, fps: f64, duration: f64, cameras: usize, motion_extra: &str, sensor: &str) -> String {
    format!(
        r#"seed = 3
fps = {fps}
duration = {duration}
[subject]
markers = "fullbody"
[motion]
kind = "c3d"
file = "{}"
{motion_extra}
[rig]
kind = "ring"
count = {cameras}
radius = 4.5
height = 2.5
[sensor]
{sensor}
"#,
        file.display()
    )
}

const IDEAL: &str = "noise_px = 0.0\ndetect_prob = 1.0\nfalse_alarms = 0.0\nmerge_radius_px = 0.0";

#[test]
fn detections_are_the_files_markers_projected_by_the_rig() {
    let (file, rate) = read_points(&dance1());
    assert!((rate - 65.036).abs() < 0.01);
    let (fps, duration) = (50.0, 3.0);
    let text = scene_text(&dance1(), fps, duration, 4, "", IDEAL);
    let scene = Scene::from_toml(&root().join("scenes/test.toml"), &text).unwrap();
    let seq = simulate(&scene, &|_| {}).unwrap();
    let n = scene.frames();
    assert_eq!(seq.meta.markers.len(), 40);
    assert_eq!(seq.meta.markers[0], "Channel101");
    // Closed form: Dance1's vertical is +x, so (x, y, z) → (y, z, x); frame k at file time
    // k / 50 s, linearly interpolated; centred on the origin horizontally by the path's box.
    let at = |k: usize, m: usize| -> Vector3<f64> {
        let u = k as f64 / fps * rate;
        let i = u.floor() as usize;
        let a = u - i as f64;
        let p = file[i][m].unwrap() * (1.0 - a) + file[i + 1][m].unwrap() * a;
        Vector3::new(p.y, p.z, p.x)
    };
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for k in 0..n {
        for m in 0..40 {
            let p = at(k, m);
            for a in 0..2 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
    }
    let shift = Vector3::new(-(lo[0] + hi[0]) / 2.0, -(lo[1] + hi[1]) / 2.0, 0.0);
    let mut worst_3d: f64 = 0.0;
    let mut worst_px: f64 = 0.0;
    let mut detections = 0;
    for k in 0..n {
        for m in 0..40 {
            let want = Point3::from(at(k, m) + shift);
            worst_3d = worst_3d.max((seq.truth.markers[k][m] - want).norm());
        }
        for (c, cam) in seq.rig.cameras.iter().enumerate() {
            let dets = &seq.observations.frames[k].cameras[c];
            let labels = &seq.truth.labels[k][c];
            for (d, l) in dets.iter().zip(labels) {
                let Label::Markers(ms) = l else {
                    panic!("a false alarm with false_alarms = 0")
                };
                assert_eq!(ms.len(), 1, "merged with merge radius 0");
                let want = Point3::from(at(k, ms[0]) + shift);
                let uv = cam.project(&want).unwrap();
                worst_px = worst_px.max((uv - d).norm());
                detections += 1;
            }
            // Every marker the truth calls visible was detected once (detect_prob = 1).
            let visible = (0..40).filter(|&m| seq.truth.visibility[k][m * 4 + c]).count();
            assert_eq!(visible, dets.len(), "frame {k} camera {c}");
        }
    }
    assert!(worst_3d < 1e-5, "truth markers {worst_3d} m from the file's");
    assert!(worst_px < 1e-3, "detections {worst_px} px from the file's projections");
    // The body hides some markers but not most: between 40% and 95% of marker-camera pairs.
    let share = detections as f64 / (n * 40 * 4) as f64;
    assert!((0.4..0.95).contains(&share), "visible share {share}");
}

#[test]
fn gaps_are_never_seen_and_truth_stays_finite() {
    // Dance1 has no gaps: make some (residual −1 for one marker, zeros for another).
    let mut c3d = c3dio::C3d::load_path(dance1()).unwrap();
    for f in 100..140 {
        c3d.points[f][5].residual = -1.0;
    }
    for f in 200..210 {
        c3d.points[f][30].point = [0.0; 3];
    }
    let dir = tempfile::tempdir().unwrap();
    let gapped = dir.path().join("gapped.c3d");
    c3d.write_path(gapped.clone()).unwrap();
    let (file, rate) = read_points(&gapped);
    assert!(
        file[120][5].is_none() && file[205][30].is_none() && file[99][5].is_some(),
        "the writer kept the gaps"
    );
    let fps = 50.0;
    let text = scene_text(&gapped, fps, 6.0, 4, "", IDEAL);
    let scene = Scene::from_toml(&dir.path().join("scene.toml"), &text).unwrap();
    let seq = simulate(&scene, &|_| {}).unwrap();
    let mut gap_frames = 0;
    let mut seen_elsewhere = [0usize; 2];
    for k in 0..scene.frames() {
        let u = k as f64 / fps * rate;
        let (i, j) = (u.floor() as usize, u.ceil() as usize);
        for (g, m) in [5usize, 30].into_iter().enumerate() {
            let in_gap = file[i][m].is_none() || file[j][m].is_none();
            let vis = (0..4).any(|c| seq.truth.visibility[k][m * 4 + c]);
            let labelled = seq.truth.labels[k]
                .iter()
                .flatten()
                .any(|l| matches!(l, Label::Markers(ms) if ms.contains(&m)));
            assert_eq!(vis, labelled, "frame {k} marker {m}");
            if in_gap {
                gap_frames += 1;
                assert!(!vis, "marker {m} seen in its gap at frame {k}");
            } else if vis {
                seen_elsewhere[g] += 1;
            }
            assert!(seq.truth.markers[k][m].coords.iter().all(|v| v.is_finite()));
        }
    }
    // 40 file frames ≈ 31 scene frames (+1 either side), 10 ≈ 8 (+1).
    assert!((38..=46).contains(&gap_frames), "{gap_frames} gap frames");
    assert!(
        seen_elsewhere.iter().all(|&s| s > 100),
        "outside their gaps: {seen_elsewhere:?}"
    );
}

#[test]
fn the_fitted_body_stays_on_the_markers() {
    let text = std::fs::read_to_string(root().join("scenes/dance1.toml")).unwrap();
    let scene = Scene::from_toml(&root().join("scenes/dance1.toml"), &text).unwrap();
    let trellis_sim::scene::MotionSpec::C3d(cfg) = &scene.motion else {
        panic!("dance1 is C3D")
    };
    let model = scene.build_subject().unwrap();
    let play = c3d_motion::play(&model, cfg, &scene.path, &scene.dir, scene.fps, scene.frames(), None).unwrap();
    assert_eq!(play.placement.up, (0, 1), "Dance1's vertical is +x");
    // Distances of the file's markers from their fitted sites, over every frame and marker,
    // through MuJoCo's kinematics of the played poses.
    let mut d = play.fit_distances();
    d.sort_by(f64::total_cmp);
    let q = |p: f64| d[((d.len() - 1) as f64 * p) as usize];
    eprintln!(
        "fit: scale {:.3}, distances p50 {:.4} p90 {:.4} p99 {:.4} m",
        play.scale,
        q(0.5),
        q(0.9),
        q(0.99)
    );
    assert!(q(0.5) < 0.03, "median {} m", q(0.5));
    assert!(q(0.9) < 0.07, "90th percentile {} m", q(0.9));
    assert!((0.85..=1.15).contains(&play.scale));
    // The four highest markers of the first frame (the head band) ride on the head.
    let mut by_height: Vec<usize> = (0..40).collect();
    by_height.sort_by(|&a, &b| play.markers[0][b].z.total_cmp(&play.markers[0][a].z));
    for &m in &by_height[..4] {
        let body = play.subject.marker_bodies[m];
        let name = play
            .subject
            .model
            .id_to_name(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, body);
        assert_eq!(name, Some("head"), "marker {} rides on {name:?}", play.labels[m]);
    }
    // The body occludes: its surface is near the markers, not far away (the median marker
    // within 4 cm of the skin) and a marker is rarely deep inside it.
    let mut data = play.subject.data();
    let mut clear = Vec::new();
    for (qp, ms) in play.poses.iter().zip(&play.markers) {
        play.subject.set_pose(&mut data, qp);
        let shapes = play.subject.shapes(&data);
        for p in ms {
            clear.push(
                shapes
                    .iter()
                    .map(|s| s.point_clearance(p))
                    .fold(f64::INFINITY, f64::min),
            );
        }
    }
    clear.sort_by(f64::total_cmp);
    let c = |p: f64| clear[((clear.len() - 1) as f64 * p) as usize];
    eprintln!("clearance p10 {:.4} p50 {:.4} p90 {:.4}", c(0.1), c(0.5), c(0.9));
    assert!(
        c(0.5).abs() < 0.04 && c(0.1) > -0.03,
        "clearances p10 {} p50 {}",
        c(0.1),
        c(0.5)
    );
}

fn err_of<T>(r: trellis_model::Result<T>) -> String {
    r.err().expect("an error").to_string()
}

#[test]
fn a_mapped_marker_takes_the_site_name_and_bad_settings_name_their_field() {
    let dir = tempfile::tempdir().unwrap();
    let sc = dir.path().join("scene.toml");
    let run = |extra: &str, subject: &str| {
        let text = scene_text(&dance1(), 50.0, 1.0, 2, extra, IDEAL).replace("markers = \"fullbody\"", subject);
        Scene::from_toml(&sc, &text).and_then(|s| simulate(&s, &|_| {}))
    };
    let fb = "markers = \"fullbody\"";
    let seq = run("up = \"x\"\n[motion.map]\nChannel101 = \"LFHD\"", fb).unwrap();
    assert_eq!(seq.meta.markers[0], "LFHD");
    assert_eq!(seq.meta.markers[1], "Channel102");
    assert!(seq.subject_xml.contains("name=\"Channel102\"") && !seq.subject_xml.contains("Channel101"));
    let four =
        "[motion.map]\nChannel101 = \"LFHD\"\nChannel102 = \"RFHD\"\nChannel103 = \"LBHD\"\nChannel104 = \"RBHD\"";
    let seq = run(&format!("unmapped = \"drop\"\n{four}"), fb).unwrap();
    assert_eq!(seq.meta.markers, ["LFHD", "RFHD", "LBHD", "RBHD"]);
    // Fewer than four markers cannot place a body.
    let two = "unmapped = \"drop\"\n[motion.map]\nChannel101 = \"LFHD\"\nChannel102 = \"RFHD\"";
    assert!(err_of(run(two, fb)).contains("4 markers"));
    let err = |extra: &str, subject: &str| err_of(run(extra, subject));
    assert!(err("[motion.map]\nChannel101 = \"NOSE\"", fb).contains("motion.map.Channel101"));
    assert!(err("[motion.map]\nChannel999 = \"LFHD\"", fb).contains("motion.map.Channel999"));
    assert!(err("up = \"w\"", fb).contains("up must be"));
    assert!(err("", "markers = \"fullbody\"\nsegment_pct = 5").contains("subject.segment_pct"));
    assert!(err("from = 7.5", fb).contains("at most"));
    let missing = C3dConfig::new(dir.path().join("none.c3d"));
    let model = trellis_model::Subject::humanoid("fullbody").unwrap();
    let e = c3d_motion::play(&model, &missing, &sc, dir.path(), 50.0, 10, None)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("none.c3d"), "{e}");
}

#[test]
fn another_up_axis_and_unit_give_the_same_heights() {
    // Dance1 turned so that its vertical is −y, written in metres: the detected axis is −y,
    // and every marker's height and distance from the vertical through the path's centre are
    // those of the original (the placement differs by a turn about z at most).
    let mut c3d = c3dio::C3d::load_path(dance1()).unwrap();
    for f in 0..c3d.points.rows() {
        for m in 0..c3d.points.cols() {
            let [x, y, z] = c3d.points[f][m].point;
            c3d.points[f][m].point = [y / 1000.0, -x / 1000.0, z / 1000.0];
        }
    }
    c3d.points.units = ['m', ' ', ' ', ' '];
    let dir = tempfile::tempdir().unwrap();
    let turned = dir.path().join("turned.c3d");
    c3d.write_path(turned.clone()).unwrap();
    let run = |file: &Path| {
        let text = scene_text(file, 50.0, 2.0, 2, "", IDEAL);
        let scene = Scene::from_toml(&dir.path().join("scene.toml"), &text).unwrap();
        simulate(&scene, &|_| {}).unwrap()
    };
    let (a, b) = (run(&dance1()), run(&turned));
    let mut worst: f64 = 0.0;
    for (fa, fb) in a.truth.markers.iter().zip(&b.truth.markers) {
        for (p, q) in fa.iter().zip(fb) {
            worst = worst
                .max((p.z - q.z).abs())
                .max((p.xy().coords.norm() - q.xy().coords.norm()).abs());
        }
    }
    assert!(worst < 1e-5, "{worst} m");
    let f = c3d_motion::C3dFile::load(&turned).unwrap();
    assert_eq!(c3d_motion::detect_up(&f.frames), Some((1, -1)));
    assert!((f.frames[0][0].unwrap().y + 1.727).abs() < 0.01, "read in metres");
}
