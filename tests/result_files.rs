//! The result folder's files for other programs, read by third-party readers: markers.c3d
//! (PyPI `c3d`) tells measured from filled exactly as labels.csv says, with the ray residual;
//! `--fill-gaps` fills; pose.bvh (PyPI `bvh`, and the simulator's own BVH forward
//! kinematics) reproduces MuJoCo's body positions of pose.csv.
mod common;
use common::{ok, simulate_paper, trellis};
use std::path::Path;
use std::process::Command;
use trellis_model::result::read_poses;
use trellis_model::{Rig, Subject};

/// The detections (camera, pixel) labelled with one marker in one frame.
type Seen = Vec<(usize, nalgebra::Point2<f64>)>;

fn python(script: &str, file: &Path) -> String {
    let o = Command::new("python3")
        .args(["-c", script, file.to_str().unwrap()])
        .output()
        .expect("python3 runs");
    assert!(o.status.success(), "python: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

/// Per frame, per marker: (x, y, z mm, residual, camera byte) as PyPI `c3d` reads them; and
/// the warnings it gave.
fn read_c3d(path: &Path) -> (Vec<Vec<[f64; 5]>>, Vec<String>) {
    let script = "import sys, warnings\n\
                  warnings.simplefilter('always')\n\
                  import c3d\n\
                  with warnings.catch_warnings(record=True) as w:\n\
                  \x20   warnings.simplefilter('always')\n\
                  \x20   r = c3d.Reader(open(sys.argv[1], 'rb'))\n\
                  \x20   frames = [p for _, p, _ in r.read_frames()]\n\
                  for m in w: print('WARNING', str(m.message).replace('\\n', ' '))\n\
                  for p in frames: print(' '.join('%r' % float(v) for v in p.flatten()))";
    let out = python(script, path);
    let (mut frames, mut warnings) = (Vec::new(), Vec::new());
    for line in out.lines() {
        if let Some(w) = line.strip_prefix("WARNING ") {
            warnings.push(w.to_string());
            continue;
        }
        let v: Vec<f64> = line.split_whitespace().map(|x| x.parse().unwrap()).collect();
        frames.push(v.chunks(5).map(|c| [c[0], c[1], c[2], c[3], c[4]]).collect());
    }
    (frames, warnings)
}

#[test]
fn c3d_gaps_follow_the_labels_and_bvh_reproduces_the_bodies() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |n: &str| tmp.path().join(n);
    let s = |n: &str| p(n).to_string_lossy().into_owned();
    simulate_paper(&p("seq"), "3", "5");
    ok(&trellis(&["track", &s("seq"), "--out", &s("res")]));
    ok(&trellis(&["track", &s("seq"), "--out", &s("filled"), "--fill-gaps"]));
    let res = p("res");
    let markers = trellis_model::Meta::load(&p("seq/observations/meta.toml"))
        .unwrap()
        .markers;
    let subject = Subject::load(&res.join("subject.xml"), &markers).unwrap();
    let poses = read_poses(&res.join("pose.csv"), subject.nq).unwrap();
    let n = markers.len();

    // Which (frame, marker) a detection was labelled with, from labels.csv; and its rays.
    let rig = Rig::load(&p("seq/observations/rig.toml")).unwrap();
    let dets = std::fs::read_to_string(p("seq/observations/detections.csv")).unwrap();
    let labels = std::fs::read_to_string(res.join("labels.csv")).unwrap();
    let mut rays: Vec<Vec<Seen>> = vec![vec![Vec::new(); n]; poses.len()];
    let mut index = std::collections::HashMap::new();
    for line in dets.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        let key = (c[0].to_string(), c[1].to_string());
        let k = index.entry(key.clone()).or_insert(Vec::new());
        k.push(nalgebra::Point2::new(c[2].parse().unwrap(), c[3].parse().unwrap()));
    }
    for line in labels.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        if let Some(m) = markers.iter().position(|x| x == c[3]) {
            let f: usize = c[0].parse().unwrap();
            let cam: usize = c[1].parse().unwrap();
            let d: usize = c[2].parse().unwrap();
            let uv = index[&(c[0].to_string(), c[1].to_string())][d];
            rays[f][m].push((cam, uv));
        }
    }

    let (c3d, warnings) = read_c3d(&res.join("markers.c3d"));
    // PyPI c3d notes a file without analog channels; nothing else.
    assert_eq!(warnings, ["No analog data found in file."], "{warnings:?}");
    assert_eq!(c3d.len(), poses.len());
    let (mut gaps, mut measured) = (0, 0);
    let mut data = subject.data();
    for (f, frame) in c3d.iter().enumerate() {
        let solved = poses[f].as_ref().map(|q| {
            subject.set_pose(&mut data, q);
            subject.markers(&data)
        });
        for (m, point) in frame.iter().enumerate() {
            let seen = &rays[f][m];
            match (&solved, seen.is_empty()) {
                (Some(ms), false) => {
                    measured += 1;
                    assert!(point[3] > 0.0, "frame {f} marker {m}: measured but {point:?}");
                    // The residual: the RMS distance (mm) from the solved marker to the rays
                    // of its detections, in steps of 0.25 mm, at most 31.75.
                    let ms2: f64 = seen
                        .iter()
                        .map(|(c, uv)| {
                            let cam = &rig.cameras[*c];
                            let d = (ms[m] - cam.centre()).cross(&cam.ray(uv)).norm() * 1000.0;
                            d * d
                        })
                        .sum::<f64>()
                        / seen.len() as f64;
                    let want = ms2.sqrt().clamp(0.25, 31.75);
                    assert!(
                        (point[3] - want).abs() <= 0.125 + 1e-6,
                        "frame {f} marker {m}: {} vs {want}",
                        point[3]
                    );
                    let want_mm = ms[m] * 1000.0;
                    assert!((point[0] - want_mm.x).abs() < 0.01 && (point[2] - want_mm.z).abs() < 0.01);
                    let mask: u32 = seen.iter().map(|(c, _)| 1u32 << c).fold(0, |a, b| a | b);
                    assert_eq!(point[4] as u32, mask, "frame {f} marker {m}: camera mask");
                }
                _ => {
                    gaps += 1;
                    assert_eq!(point[3], -1.0, "frame {f} marker {m}: no detection but {point:?}");
                }
            }
        }
    }
    assert!(gaps > 0 && measured > 5 * gaps, "{gaps} gaps, {measured} measured");

    // --fill-gaps: the same measured points, the rest of each solved frame modelled (0).
    let (filled, _) = read_c3d(&p("filled/markers.c3d"));
    for (f, (a, b)) in c3d.iter().zip(&filled).enumerate() {
        for (m, (pa, pb)) in a.iter().zip(b).enumerate() {
            if pa[3] >= 0.0 {
                assert_eq!(pa, pb, "frame {f} marker {m}");
            } else if poses[f].is_some() {
                assert_eq!(pb[3], 0.0, "frame {f} marker {m}: filled {pb:?}");
            } else {
                assert_eq!(pb[3], -1.0);
            }
        }
    }

    // pose.bvh through the simulator's BVH reader and forward kinematics (Y up, cm), against
    // MuJoCo's body positions for pose.csv.
    let bvh = trellis_sim::bvh::Bvh::load(&res.join("pose.bvh")).unwrap();
    assert_eq!(bvh.frames(), poses.len());
    assert!((bvh.frame_time - 0.04).abs() < 1e-9);
    let model = &subject.model;
    let body = |name: &str| {
        model
            .name_to_id(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, name)
            .unwrap_or_else(|| panic!("BVH joint {name} is no body"))
    };
    let bodies: Vec<usize> = bvh.joints.iter().map(|j| body(&j.name)).collect();
    assert_eq!(bodies.len(), model.body_parentid().len() - 1, "one joint per body");
    let mut worst = 0.0f64;
    for (f, q) in poses.iter().enumerate() {
        let Some(q) = q else { continue };
        subject.set_pose(&mut data, q);
        let world = trellis_sim::bvh::fk::forward(&bvh, &trellis_sim::bvh::SkeletonPose::of_frame(&bvh, f), 0.01);
        for (j, &b) in bodies.iter().enumerate() {
            let x = nalgebra::Point3::from(data.xpos()[b]);
            worst = worst.max((world.position[j] - x).norm());
        }
    }
    eprintln!("{measured} measured marker-frames, {gaps} gaps; BVH FK worst {worst:.2e} m off MuJoCo");
    assert!(worst < 1e-6, "BVH forward kinematics is {worst} m off MuJoCo's");

    // PyPI bvh: frames, frame time and joints.
    let script = "import sys\nfrom bvh import Bvh\nm = Bvh(open(sys.argv[1]).read())\n\
                  print(m.nframes, repr(m.frame_time))\nprint(' '.join(m.get_joints_names()))";
    let out = python(script, &res.join("pose.bvh"));
    let mut lines = out.lines();
    assert_eq!(lines.next().unwrap(), format!("{} 0.04", poses.len()));
    let names: Vec<&str> = lines.next().unwrap().split(' ').collect();
    let want: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, want);
    for b in ["pelvis", "torso", "head", "l_forearm", "r_foot"] {
        assert!(names.contains(&b), "{b} missing from {names:?}");
    }
}
