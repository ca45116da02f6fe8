//! BVH playback: retargeting accuracy (a round trip through the humanoid's own skeleton, and
//! the real CMU dance within what its proportions allow), the opening blend, resampling,
//! malformed files, and the whole simulation of `scenes/cmu-dance.toml`.
use mujoco_rs::prelude::*;
use nalgebra::{Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use trellis_model::subject::Data;
use trellis_model::Subject;
use trellis_sim::bvh::fk::y_up_to_z_up;
use trellis_sim::bvh::{Bvh, BvhConfig, Clip, Playback, Retargeter, Scale};
use trellis_sim::choreography::{generate, DanceConfig};
use trellis_sim::{simulate, Overrides, Scene};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn excerpt() -> PathBuf {
    root().join("tests/data/cmu/05_01_excerpt.bvh")
}

/// Humanoid joint (a body origin, or the midpoint of a marker pair for the wrists) and the
/// BVH joint that drives it.
const PAIRS: [(&str, &str); 12] = [
    ("l_thigh", "LeftUpLeg"),
    ("r_thigh", "RightUpLeg"),
    ("l_shin", "LeftLeg"),
    ("r_shin", "RightLeg"),
    ("l_foot", "LeftFoot"),
    ("r_foot", "RightFoot"),
    ("l_upper_arm", "LeftArm"),
    ("r_upper_arm", "RightArm"),
    ("l_forearm", "LeftForeArm"),
    ("r_forearm", "RightForeArm"),
    ("LWR", "LeftHand"),
    ("RWR", "RightHand"),
];

/// World position of a humanoid joint, read from MuJoCo after `set_pose`.
fn humanoid_joint(subject: &Subject, data: &Data, name: &str) -> Point3<f64> {
    if let Some(b) = subject.model.name_to_id(MjtObjBase::mjOBJ_BODY, name) {
        return Point3::from(data.xpos()[b]);
    }
    let s = |n: &str| Point3::from(data.site_xpos()[subject.model.name_to_id(MjtObjBase::mjOBJ_SITE, n).unwrap()]);
    let (a, b) = (s(&format!("{name}A")), s(&format!("{name}B")));
    Point3::from((a.coords + b.coords) / 2.0)
}

fn quantile(v: &[f64], p: f64) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// Per joint pair, the distances between the humanoid's joint and the file's (scaled, placed)
/// over the frames after the blend.
fn joint_errors(subject: &Subject, bvh: &Bvh, r: &Retargeter, play: &Playback) -> Vec<Vec<f64>> {
    let mut d = subject.data();
    let mut out = vec![Vec::new(); PAIRS.len()];
    for k in (0..play.frames.len()).filter(|&k| play.weights[k] >= 1.0) {
        subject.set_pose(&mut d, &play.frames[k]);
        let w = r.world_at(play, play.times[k]);
        for (i, (h, b)) in PAIRS.iter().enumerate() {
            out[i].push((humanoid_joint(subject, &d, h) - w.position[bvh.joint(b).unwrap()]).norm());
        }
    }
    out
}

// ---------------------------------------------------------------------------------------
// The humanoid's own skeleton as a BVH file.

/// A joint of the written file: its humanoid body (or a fixed point on the parent body).
struct Out {
    name: &'static str,
    body: Option<&'static str>,
    parent: Option<usize>,
    /// Offset from the parent (Trellis frame, m) for fixed points.
    offset: Vector3<f64>,
    order: &'static str,
    end: Option<Vector3<f64>>,
}

fn site_local(subject: &Subject, name: &str) -> Vector3<f64> {
    Vector3::from(subject.model.site_pos()[subject.model.name_to_id(MjtObjBase::mjOBJ_SITE, name).unwrap()])
}

/// Euler angles (degrees) of `r` for the channel order: "ZYX" is Rz·Ry·Rx, "XYZ" is Rx·Ry·Rz.
fn euler(r: &Rotation3<f64>, order: &str) -> [f64; 3] {
    match order {
        "ZYX" => {
            let (x, y, z) = r.euler_angles();
            [z, y, x].map(f64::to_degrees)
        }
        "XYZ" => {
            // Rᵀ = Rz(−c)·Ry(−b)·Rx(−a) when R = Rx(a)·Ry(b)·Rz(c).
            let (x, y, z) = r.transpose().euler_angles();
            [-x, -y, -z].map(f64::to_degrees)
        }
        _ => unreachable!(),
    }
}

fn channel_names(order: &str) -> String {
    order
        .chars()
        .map(|c| format!("{c}rotation"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Writes `poses` of the humanoid as a BVH file with CMU joint names, Y up, in `unit`s per
/// metre, legs in ZYX order and arms in XYZ order, at `fps`.
fn humanoid_bvh(subject: &Subject, poses: &[Vec<f64>], fps: f64, unit: f64) -> String {
    let mut joints: Vec<Out> = Vec::new();
    let mut add = |j: Out| {
        joints.push(j);
        joints.len() - 1
    };
    let body = |name, parent, order| Out {
        name,
        body: Some(name_body(name)),
        parent: Some(parent),
        offset: Vector3::zeros(),
        order,
        end: None,
    };
    let hips = add(Out {
        name: "Hips",
        body: Some("pelvis"),
        parent: None,
        offset: Vector3::zeros(),
        order: "ZYX",
        end: None,
    });
    for (side, s) in [("Left", "L"), ("Right", "R")] {
        let up = add(body(leak(format!("{side}UpLeg")), hips, "ZYX"));
        let leg = add(body(leak(format!("{side}Leg")), up, "ZYX"));
        let foot = add(body(leak(format!("{side}Foot")), leg, "ZYX"));
        // The ball of the foot on the sole, under the toe marker (a BVH file's lowest foot
        // points stand on its floor).
        let toe = site_local(subject, &format!("{s}TOE"));
        let ball = Vector3::new(toe.x, toe.y, -0.08);
        add(Out {
            name: leak(format!("{side}ToeBase")),
            body: None,
            parent: Some(foot),
            offset: ball,
            order: "",
            end: Some(Vector3::new(0.04, 0.0, 0.0)),
        });
    }
    let chest = add(body("Spine1", hips, "ZYX"));
    add(Out {
        name: "Head",
        body: Some("head"),
        parent: Some(chest),
        offset: Vector3::zeros(),
        order: "ZYX",
        end: Some(Vector3::new(0.01, 0.0, 0.22)),
    });
    for (side, s) in [("Left", "L"), ("Right", "R")] {
        let arm = add(body(leak(format!("{side}Arm")), chest, "XYZ"));
        let fore = add(body(leak(format!("{side}ForeArm")), arm, "XYZ"));
        let wrist = (site_local(subject, &format!("{s}WRA")) + site_local(subject, &format!("{s}WRB"))) / 2.0;
        add(Out {
            name: leak(format!("{side}Hand")),
            body: None,
            parent: Some(fore),
            offset: wrist,
            order: "XYZ",
            end: Some(Vector3::new(0.0, 0.0, -0.1)),
        });
    }
    let id = |n: &str| subject.model.name_to_id(MjtObjBase::mjOBJ_BODY, n).unwrap();
    for q in subject.model.body_quat() {
        assert!(
            (q[0] - 1.0).abs() < 1e-12,
            "the writer assumes body frames aligned in the zero pose"
        );
    }
    // Trellis (Z up) → BVH (Y up).
    let m = y_up_to_z_up().inverse();
    let v = |p: Vector3<f64>| m * p * unit;
    let offset = |j: &Out| match j.body {
        Some(b) => Vector3::from(subject.model.body_pos()[id(b)]),
        None => j.offset,
    };
    let mut text = String::from("HIERARCHY\n");
    fn write(
        out: &mut String,
        joints: &[Out],
        i: usize,
        depth: usize,
        offset: &dyn Fn(&Out) -> Vector3<f64>,
        v: &dyn Fn(Vector3<f64>) -> Vector3<f64>,
    ) {
        let tab = "\t".repeat(depth);
        let j = &joints[i];
        let o = if j.parent.is_some() {
            v(offset(j))
        } else {
            Vector3::zeros()
        };
        let kw = if j.parent.is_none() { "ROOT" } else { "JOINT" };
        let _ = writeln!(
            out,
            "{tab}{kw} {}\n{tab}{{\n{tab}\tOFFSET {:.6} {:.6} {:.6}",
            j.name, o.x, o.y, o.z
        );
        let chans = match (j.parent, j.order) {
            (None, o) => format!("6 Xposition Yposition Zposition {}", channel_names(o)),
            (_, "") => "0".to_string(),
            (_, o) => format!("3 {}", channel_names(o)),
        };
        let _ = writeln!(out, "{tab}\tCHANNELS {chans}");
        for c in (0..joints.len()).filter(|&c| joints[c].parent == Some(i)) {
            write(out, joints, c, depth + 1, offset, v);
        }
        if let Some(e) = j.end {
            let e = v(e);
            let _ = writeln!(
                out,
                "{tab}\tEnd Site\n{tab}\t{{\n{tab}\t\tOFFSET {:.6} {:.6} {:.6}\n{tab}\t}}",
                e.x, e.y, e.z
            );
        }
        let _ = writeln!(out, "{tab}}}");
    }
    write(&mut text, &joints, hips, 0, &offset, &v);
    let _ = write!(text, "MOTION\nFrames: {}\nFrame Time: {:.9}\n", poses.len(), 1.0 / fps);
    let mut d = subject.data();
    // Depth-first order of the channels, as written.
    let mut order = Vec::new();
    fn visit(joints: &[Out], i: usize, order: &mut Vec<usize>) {
        order.push(i);
        for c in (0..joints.len()).filter(|&c| joints[c].parent == Some(i)) {
            visit(joints, c, order);
        }
    }
    visit(&joints, hips, &mut order);
    let mq = Rotation3::from(y_up_to_z_up());
    for q in poses {
        subject.set_pose(&mut d, q);
        let rot = |b: &str| Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(&d.xmat()[id(b)]));
        let mut row = Vec::new();
        for &i in &order {
            let j = &joints[i];
            match (j.parent, j.body) {
                (None, Some(b)) => {
                    let p = v(Vector3::from(d.xpos()[id(b)]));
                    row.extend([p.x, p.y, p.z]);
                    row.extend(euler(&(mq.inverse() * rot(b) * mq), j.order));
                }
                (Some(pa), Some(b)) => {
                    let parent = joints[pa].body.unwrap();
                    let local = mq.inverse() * rot(parent).inverse() * rot(b) * mq;
                    row.extend(euler(&local, j.order));
                }
                (_, None) if !j.order.is_empty() => row.extend([0.0; 3]),
                _ => {}
            }
        }
        let line: Vec<String> = row.iter().map(|x| format!("{x:.6}")).collect();
        let _ = writeln!(text, "{}", line.join(" "));
    }
    text
}

/// The humanoid body a CMU-named joint stands for.
fn name_body(name: &str) -> &'static str {
    match name {
        "LeftUpLeg" => "l_thigh",
        "LeftLeg" => "l_shin",
        "LeftFoot" => "l_foot",
        "RightUpLeg" => "r_thigh",
        "RightLeg" => "r_shin",
        "RightFoot" => "r_foot",
        "Spine1" => "torso",
        "LeftArm" => "l_upper_arm",
        "LeftForeArm" => "l_forearm",
        "RightArm" => "r_upper_arm",
        "RightForeArm" => "r_forearm",
        _ => unreachable!("{name}"),
    }
}

fn leak(s: String) -> &'static str {
    Box::leak(s.into_boxed_str())
}

/// (a) The humanoid's own dance, written as a BVH file (its own proportions, centimetres,
/// Y up, ZYX and XYZ channel orders, a zero-channel joint) and played back onto the humanoid:
/// with no limb-length differences the joints must come back where they were. Measured:
/// median 3 mm, p95 8 mm; the bound is median < 1 cm, p95 < 2 cm over all twelve
/// joints (the slack covers jumps: the playback lifts off only once the file's feet are 2 cm
/// up, and shoulder twists the file's arm does not show).
#[test]
fn round_trip_through_the_humanoid_s_own_skeleton() {
    let subject = Subject::humanoid("paper15").unwrap();
    let fps_file = 120.0;
    let dance = generate(&subject, &DanceConfig::default(), fps_file, 6.0, 7);
    let text = humanoid_bvh(&subject, &dance, fps_file, 100.0);
    let path = Path::new("humanoid.bvh");
    let bvh = Bvh::parse(path, &text).unwrap();
    assert!(!bvh.integer_first_row);
    let mut cfg = BvhConfig::new(path);
    cfg.from = 1.0; // past the dance's A-pose hold
    let mut r = Retargeter::new(&subject, &bvh, &cfg).unwrap();
    assert!(
        (r.scale - 0.01).abs() < 0.01 * 0.005,
        "scale {} (expected 0.01 m per cm)",
        r.scale
    );
    let play = r.play(25.0, 4.0).unwrap();
    assert_eq!(play.frames.len(), 100);
    let errors = joint_errors(&subject, &bvh, &r, &play);
    let all: Vec<f64> = errors.concat();
    let (med, p95) = (quantile(&all, 0.5), quantile(&all, 0.95));
    for (e, (h, _)) in errors.iter().zip(PAIRS) {
        eprintln!(
            "round trip {h:12} median {:.4} p95 {:.4} max {:.4} m",
            quantile(e, 0.5),
            quantile(e, 0.95),
            quantile(e, 1.0)
        );
    }
    eprintln!("round trip: all joints median {med:.4} m, p95 {p95:.4} m");
    assert!(med < 0.01 && p95 < 0.02, "median {med:.4} m, p95 {p95:.4} m");
    // And the retargeted poses are the dance's own, up to where the playback put it.
    let mut worst = 0.0f64;
    for k in (0..play.frames.len()).filter(|&k| play.weights[k] >= 1.0) {
        let f = (play.times[k] * fps_file).round() as usize;
        for joint in &subject.joints {
            if joint.name.contains("rot") || joint.name.starts_with("neck") {
                continue; // twists are not always observable from points
            }
            worst = worst.max((play.frames[k][joint.qpos] - dance[f][joint.qpos]).abs());
        }
    }
    eprintln!(
        "round trip: worst hinge difference (no twists) {:.2}°",
        worst.to_degrees()
    );
    assert!(worst.to_degrees() < 10.0, "{:.1}°", worst.to_degrees());
}

/// (b) The real dance. The CMU skeleton's proportions differ from the humanoid's: scaled to the
/// same standing height its legs are longer and its trunk (no thorax length in this
/// conversion) shorter, its upper arms longer and its forearms much shorter. A joint copying
/// the file's limb directions therefore sits away from the file's joint by what the
/// proportions allow: the offset of its limb's root (hip or shoulder) in the standing T-pose,
/// retargeted at the same scale, plus the length differences of the segments between. The
/// bound per joint is that + 3 cm for the median and + 6 cm for p95 (fit and floor contact).
/// And the limb directions, which retargeting copies, agree within 2° (median), 5° (p95).
#[test]
fn cmu_dance_follows_the_file_within_its_proportions() {
    let subject = Subject::humanoid("paper15").unwrap();
    let bvh = Bvh::load(&excerpt()).unwrap();
    assert!(
        bvh.integer_first_row,
        "the converter's T-pose is written with bare integers"
    );
    let mut r = Retargeter::new(&subject, &bvh, &BvhConfig::new(excerpt())).unwrap();
    assert_eq!(r.skip, 1);
    let play = r.play(25.0, 3.0).unwrap();
    let errors = joint_errors(&subject, &bvh, &r, &play);
    // The standing offsets: the T-pose itself, retargeted at the same scale.
    let mut tcfg = BvhConfig::new(excerpt());
    tcfg.skip_frames = Some(0);
    tcfg.blend = 0.0;
    tcfg.scale = Scale::Factor(r.scale);
    let mut rt = Retargeter::new(&subject, &bvh, &tcfg).unwrap();
    let tplay = rt.play(25.0, 0.04).unwrap();
    let standing: Vec<f64> = joint_errors(&subject, &bvh, &rt, &tplay).iter().map(|e| e[0]).collect();
    // Limb-length differences: thigh, shin, upper arm, forearm (humanoid − scaled file).
    let mut d = subject.data();
    subject.set_pose(&mut d, &subject.zero_pose(0.0, 0.0, 0.0));
    let t0 = rt.world_at(&tplay, tplay.times[0]);
    let dl = |i: usize, j: usize| {
        let h = (humanoid_joint(&subject, &d, PAIRS[j].0) - humanoid_joint(&subject, &d, PAIRS[i].0)).norm();
        let b = (t0.position[bvh.joint(PAIRS[j].1).unwrap()] - t0.position[bvh.joint(PAIRS[i].1).unwrap()]).norm();
        h - b
    };
    let mut bound = [0.0; 12];
    for side in 0..2 {
        let (thigh, shin, upper, fore) = (
            dl(side, 2 + side),
            dl(2 + side, 4 + side),
            dl(6 + side, 8 + side),
            dl(8 + side, 10 + side),
        );
        eprintln!("cmu side {side}: length differences thigh {thigh:+.3}, shin {shin:+.3}, upper arm {upper:+.3}, forearm {fore:+.3} m");
        bound[side] = standing[side];
        bound[2 + side] = standing[side] + thigh.abs();
        bound[4 + side] = standing[side] + thigh.abs() + shin.abs();
        bound[6 + side] = standing[6 + side];
        bound[8 + side] = standing[6 + side] + upper.abs();
        bound[10 + side] = standing[6 + side] + upper.abs() + fore.abs();
    }
    let mut all = Vec::new();
    for (i, (e, (h, _))) in errors.iter().zip(PAIRS).enumerate() {
        let (med, p95) = (quantile(e, 0.5), quantile(e, 0.95));
        eprintln!(
            "cmu {h:12} median {med:.3} p95 {p95:.3} max {:.3} m; standing offset {:.3}, allowed by proportions {:.3} m",
            quantile(e, 1.0),
            standing[i],
            bound[i]
        );
        assert!(standing[i] < 0.15, "{h}: standing offset {:.3} m", standing[i]);
        assert!(
            med < bound[i] + 0.03 && p95 < bound[i] + 0.06,
            "{h}: median {med:.3}, p95 {p95:.3}, allowed {:.3}",
            bound[i]
        );
        all.extend(e);
    }
    eprintln!(
        "cmu: all joints median {:.3} m, p95 {:.3} m (scale {:.4} m/unit)",
        quantile(&all, 0.5),
        quantile(&all, 0.95),
        r.scale
    );
    // Limb directions.
    let segs = [
        ("l_thigh", "l_shin", "LeftUpLeg", "LeftLeg"),
        ("l_shin", "l_foot", "LeftLeg", "LeftFoot"),
        ("l_upper_arm", "l_forearm", "LeftArm", "LeftForeArm"),
        ("l_forearm", "LWR", "LeftForeArm", "LeftHand"),
        ("r_thigh", "r_shin", "RightUpLeg", "RightLeg"),
        ("r_shin", "r_foot", "RightLeg", "RightFoot"),
        ("r_upper_arm", "r_forearm", "RightArm", "RightForeArm"),
        ("r_forearm", "RWR", "RightForeArm", "RightHand"),
    ];
    let mut angles = Vec::new();
    for k in (0..play.frames.len()).filter(|&k| play.weights[k] >= 1.0) {
        subject.set_pose(&mut d, &play.frames[k]);
        let w = r.world_at(&play, play.times[k]);
        for (ha, hb, ba, bb) in segs {
            let h = humanoid_joint(&subject, &d, hb) - humanoid_joint(&subject, &d, ha);
            let b = w.position[bvh.joint(bb).unwrap()] - w.position[bvh.joint(ba).unwrap()];
            angles.push(h.angle(&b).to_degrees());
        }
    }
    let (med, p95) = (quantile(&angles, 0.5), quantile(&angles, 0.95));
    eprintln!("cmu: limb directions median {med:.2}°, p95 {p95:.2}°");
    assert!(
        med < 2.0 && p95 < 5.0,
        "limb directions: median {med:.2}°, p95 {p95:.2}°"
    );
    // Upright, on the floor, moving forward as the file does.
    let lowest: Vec<f64> = play
        .frames
        .iter()
        .map(|q| {
            subject.set_pose(&mut d, q);
            subject
                .shapes(&d)
                .iter()
                .map(|s| s.lowest_z())
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    assert!(
        lowest.iter().all(|z| z.abs() < 0.03),
        "lowest point {:?}",
        quantile(&lowest, 0.0)
    );
    let travel = (play.frames[74][0] - play.frames[25][0]).hypot(play.frames[74][1] - play.frames[25][1]);
    assert!(
        travel > 1.0,
        "the dancer walks about 1 m/s in this excerpt (travelled {travel:.2} m in 2 s)"
    );
    assert!(play.frames.iter().all(|q| q.iter().all(|v| v.is_finite())));
    for q in &play.frames {
        for j in &subject.joints {
            assert!(
                q[j.qpos] >= j.range[0] - 1e-9 && q[j.qpos] <= j.range[1] + 1e-9,
                "{} out of its limits",
                j.name
            );
        }
    }
}

/// (c) The opening: frame 0 is the standard A-pose at the motion's first place and heading
/// (every marker within 1 cm), and the blend starts from rest and never moves a marker faster
/// than the motion itself does.
#[test]
fn blend_starts_at_the_a_pose_and_eases_into_the_motion() {
    let subject = Subject::humanoid("paper15").unwrap();
    let bvh = Bvh::load(&excerpt()).unwrap();
    let mut r = Retargeter::new(&subject, &bvh, &BvhConfig::new(excerpt())).unwrap();
    let play = r.play(25.0, 2.0).unwrap();
    let mut d = subject.data();
    let markers = |d: &mut Data, q: &[f64]| {
        subject.set_pose(d, q);
        subject.markers(d)
    };
    let a = markers(&mut d, &play.a_pose);
    let f0 = markers(&mut d, &play.frames[0]);
    let dev = a.iter().zip(&f0).map(|(p, q)| (p - q).norm()).fold(0.0, f64::max);
    assert!(dev < 0.01, "frame 0 is {dev:.4} m from the A-pose");
    // The A-pose stands where the motion starts and faces its way.
    let h = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        play.a_pose[3],
        play.a_pose[4],
        play.a_pose[5],
        play.a_pose[6],
    ));
    let start = r.world_at(&play, play.times[0]);
    let facing = trellis_sim::bvh::retarget::facing(&r.map, &start);
    let yaw = h.euler_angles().2;
    let turn = (yaw - facing + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    assert!(
        turn.abs() < 10f64.to_radians(),
        "A-pose faces {yaw:.2} rad, the motion {facing:.2} rad"
    );
    assert_eq!(play.weights[0], 0.0);
    assert!(play.weights[25..].iter().all(|&w| w == 1.0));
    assert!(play.weights.windows(2).all(|w| w[1] >= w[0]));
    // The motion's clock eases in: 0.5 s of it played when the 1 s blend ends.
    assert!((play.times[25] - 0.5).abs() < 1e-9 && play.times[0] == 0.0);
    // No marker moves more than 10 cm in a frame (4 m/s at 25 fps) anywhere, blend included.
    let mut steps = Vec::new();
    let mut prev = f0;
    for q in &play.frames[1..] {
        let m = markers(&mut d, q);
        steps.push(m.iter().zip(&prev).map(|(p, q)| (p - q).norm()).fold(0.0, f64::max));
        prev = m;
    }
    // steps[k - 1] is the largest marker move into frame k.
    let blend_max = steps[..25].iter().copied().fold(0.0, f64::max);
    let motion_max = steps[25..].iter().copied().fold(0.0, f64::max);
    eprintln!(
        "largest marker step per frame: first {:.4} m, blend {blend_max:.3} m, motion {motion_max:.3} m",
        steps[0]
    );
    assert!(
        steps[..3].iter().all(|&s| s < 0.01),
        "the blend starts from rest: {:?}",
        &steps[..3]
    );
    assert!(
        blend_max <= motion_max,
        "the blend moves faster ({blend_max:.3} m/frame) than the motion ({motion_max:.3})"
    );
}

/// (d) 120 Hz → 25 Hz: the excerpt's 360 motion frames (2.99 s) give 75 frames 0.04 s apart
/// (2.96 s), each the file's motion at its time; playback makes exactly round(duration × fps)
/// frames and refuses a duration the file cannot fill, naming the file.
#[test]
fn resampling_120_hz_to_25_hz() {
    let bvh = Bvh::load(&excerpt()).unwrap();
    assert_eq!(bvh.frames(), 361);
    assert!((bvh.frame_time - 0.0083333).abs() < 1e-12);
    let clip = Clip::from_bvh(&bvh, 1);
    assert!((clip.duration() - 359.0 * 0.0083333).abs() < 1e-9);
    let low = clip.resample(25.0);
    assert_eq!(low.poses.len(), 75);
    assert!((low.frame_time - 0.04).abs() < 1e-15);
    assert!((low.duration() - 2.96).abs() < 1e-9);
    // Frame 3 at 0.12 s lies at file frame 14.4: between 14 and 15.
    let hips = bvh.joint("Hips").unwrap();
    let (a, b) = (clip.poses[14].translation[hips], clip.poses[15].translation[hips]);
    let x = 0.12 / 0.0083333 - 14.0;
    assert!((low.poses[3].translation[hips] - a.lerp(&b, x)).norm() < 1e-9);
    assert_eq!(low.poses[0], clip.poses[0]);
    let subject = Subject::humanoid("paper15").unwrap();
    let mut r = Retargeter::new(&subject, &bvh, &BvhConfig::new(excerpt())).unwrap();
    let play = r.play(25.0, 3.0).unwrap();
    assert_eq!(play.frames.len(), 75);
    let e = r.play(25.0, 4.0).err().unwrap().to_string();
    assert!(
        e.starts_with(&excerpt().display().to_string()) && e.contains("at most 3.52 s"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1);
}

/// (e) Malformed files: one line naming the file and the line.
#[test]
fn malformed_bvh_names_the_file_and_line() {
    let text = std::fs::read_to_string(excerpt()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let check = |name: &str, bad: String, line: usize, what: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, bad).unwrap();
        let e = Bvh::load(&path)
            .err()
            .unwrap_or_else(|| panic!("{name} parsed"))
            .to_string();
        let prefix = format!("{}:{line}: ", path.display());
        assert!(e.starts_with(&prefix) && e.contains(what), "{name}: {e}");
        assert_eq!(e.lines().count(), 1, "{e}");
    };
    // A bad number in frame 3 (line 190).
    let lines: Vec<&str> = text.split('\n').collect();
    let mut bad = lines.clone();
    let row = bad[189].replacen("1.", "1,", 1);
    bad[189] = &row;
    check("number.bvh", bad.join("\n"), 190, "is not a number");
    // MOTION cut after 100 of the 361 frames.
    check(
        "truncated.bvh",
        lines[..287].join("\n"),
        287,
        "ends after 100 of the 361 frames",
    );
    // An unknown channel in LeftLeg's CHANNELS (line 17).
    check(
        "channel.bvh",
        text.replacen(
            "CHANNELS 3 Zrotation Yrotation Xrotation\r\n\t\t\t\tJOINT LeftFoot",
            "CHANNELS 3 Zrotation Yrotation Qrotation\r\n\t\t\t\tJOINT LeftFoot",
            1,
        ),
        17,
        "unknown channel `Qrotation`",
    );
    // A row one value short.
    let mut bad = lines.clone();
    let row = bad[200].trim_end().rsplit_once(' ').unwrap().0.to_string() + "\r";
    bad[200] = &row;
    check(
        "short.bvh",
        bad.join("\n"),
        201,
        "the row has 95 values, the hierarchy has 96 channels",
    );
    // The hierarchy cut inside a joint.
    check("cut.bvh", lines[..60].join("\n"), 60, "the file ends where");
    // A number that parses but throws the skeleton out of reach (frame 3, line 190).
    let mut bad = lines.clone();
    let row = bad[189].replacen("1.0316", "1e300", 1);
    bad[189] = &row;
    let path = dir.path().join("huge.bvh");
    std::fs::write(&path, bad.join("\n")).unwrap();
    let bvh = Bvh::load(&path).unwrap();
    let subject = Subject::humanoid("paper15").unwrap();
    let e = Retargeter::new(&subject, &bvh, &BvhConfig::new(&path))
        .err()
        .unwrap()
        .to_string();
    assert!(e.starts_with(&format!("{}:190: frame 3:", path.display())), "{e}");
    // A skeleton without the CMU names cannot be played.
    let renamed = text.replace("LeftUpLeg", "LeftThighBone");
    let path = dir.path().join("names.bvh");
    std::fs::write(&path, renamed).unwrap();
    let bvh = Bvh::load(&path).unwrap();
    let e = Retargeter::new(&subject, &bvh, &BvhConfig::new(&path))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.starts_with(&path.display().to_string()) && e.contains("`LeftUpLeg`"),
        "{e}"
    );
}

/// (f) `trellis simulate --scene scenes/cmu-dance.toml --duration 2`, through the library; and
/// `--motion FILE.bvh` on the paper's scene.
#[test]
fn cmu_dance_scene_simulates_end_to_end() {
    let mut scene = Scene::load(&root().join("scenes/cmu-dance.toml")).unwrap();
    scene
        .apply(&Overrides {
            duration: Some(2.0),
            ..Default::default()
        })
        .unwrap();
    let seq = simulate(&scene, &|_| {}).unwrap();
    assert_eq!(seq.meta.frames, 50);
    assert_eq!(seq.truth.poses.len(), 50);
    assert_eq!(seq.meta.markers.len(), 15);
    let detections: usize = seq
        .observations
        .frames
        .iter()
        .flat_map(|f| &f.cameras)
        .map(Vec::len)
        .sum();
    assert!(detections > 50 * 2 * 10, "{detections} detections");
    // The dancer stays in front of both cameras: most markers visible from some camera.
    let vis = seq.truth.visibility.iter().flatten().filter(|&&v| v).count();
    assert!(
        vis as f64 > 0.5 * (50 * 15 * 2) as f64,
        "{vis} visible marker-camera pairs"
    );

    let mut paper = Scene::load(&root().join("scenes/paper.toml")).unwrap();
    paper
        .apply(&Overrides {
            duration: Some(1.2),
            motion: Some(excerpt()),
            ..Default::default()
        })
        .unwrap();
    let seq2 = simulate(&paper, &|_| {}).unwrap();
    assert_eq!(seq2.truth.poses.len(), 30);
    // Same file, same defaults: the same motion (the path is centred, and the floor found,
    // over what is played, so only the root's place differs).
    for (a, b) in seq2.truth.poses.iter().zip(&seq.truth.poses) {
        assert!(a[3..].iter().zip(&b[3..]).all(|(x, y)| (x - y).abs() < 1e-6));
    }
    // Too long for the file: one line naming it.
    paper
        .apply(&Overrides {
            duration: Some(20.0),
            ..Default::default()
        })
        .unwrap();
    let e = simulate(&paper, &|_| {}).err().unwrap().to_string();
    assert!(e.contains("05_01_excerpt.bvh") && e.contains("at most"), "{e}");
    // A bad motion setting in a scene names the scene and the field.
    let text = std::fs::read_to_string(root().join("scenes/cmu-dance.toml"))
        .unwrap()
        .replace("blend = 1.0", "blend = -1.0");
    let e = Scene::from_toml(&root().join("scenes/x.toml"), &text)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("x.toml:11: motion: blend"), "{e}");
}
