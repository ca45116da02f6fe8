//! `pose.bvh`: the solved skeleton as a BVH file, for Blender, MotionBuilder and the like.
//!
//! One BVH joint per MuJoCo body below the world, in the model's tree; each OFFSET is the
//! body's position in its parent (the subject model's `pos`, so the calibrated lengths), and
//! each frame's rotation the body's orientation relative to its parent as MuJoCo's forward
//! kinematics gives it for the frame's qpos: `Zrotation Xrotation Yrotation`, degrees,
//! composed R = Rz·Rx·Ry, as BVH readers compose channels in the order listed. The root also
//! carries its position. A body whose joints do not all turn about its own origin (a hinge
//! with an anchor, or a slide) also carries position channels, since a fixed OFFSET cannot
//! follow it. So the file's forward kinematics reproduces MuJoCo's body positions exactly
//! (to the printed digits).
//!
//! BVH is Y up: Trellis's (x, y, z) is written as (x, z, −y), a rotation of −90° about x.
//! Lengths are centimetres, as in most BVH files (Blender: import with scale 0.01). Frames
//! before the subject was found repeat the first solved pose (the model's rest pose if none
//! was ever found), since BVH has no gaps.
use crate::subject::Subject;
use mujoco_rs::prelude::*;
use nalgebra::{Matrix3, Vector3};
use std::fmt::Write as _;
use std::io::Write;

/// Centimetres per metre.
const CM: f64 = 100.0;

/// Trellis (Z up) to BVH (Y up): (x, y, z) → (x, z, −y).
fn to_bvh() -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0)
}

/// Euler angles (a, b, c) in radians with R = Rz(a)·Rx(b)·Ry(c).
fn zxy(r: &Matrix3<f64>) -> [f64; 3] {
    let b = r[(2, 1)].clamp(-1.0, 1.0).asin();
    if r[(2, 1)].abs() > 1.0 - 1e-12 {
        // Gimbal lock: only a + c (or a − c) is defined; put it all in a.
        return [r[(1, 0)].atan2(r[(0, 0)]), b, 0.0];
    }
    [(-r[(0, 1)]).atan2(r[(1, 1)]), b, (-r[(2, 0)]).atan2(r[(2, 2)])]
}

/// `x` plus the multiple of 360° that brings it nearest `prev` (degrees), so angles do not
/// jump by a turn between frames.
fn unwrap(x: f64, prev: f64) -> f64 {
    x + 360.0 * ((prev - x) / 360.0).round()
}

/// The body tree: for each body (1..nbody) whether it carries position channels, and its
/// children, in model order.
struct Tree {
    parent: Vec<usize>,
    children: Vec<Vec<usize>>,
    moves: Vec<bool>,
    names: Vec<String>,
    /// The root body (the first child of the world).
    root: usize,
}

fn tree(subject: &Subject) -> Tree {
    let m = &subject.model;
    let nbody = m.body_parentid().len();
    let parent: Vec<usize> = m.body_parentid().iter().map(|&p| p as usize).collect();
    let mut children = vec![Vec::new(); nbody];
    for b in 1..nbody {
        children[parent[b]].push(b);
    }
    let mut moves = vec![false; nbody];
    for (j, t) in m.jnt_type().iter().enumerate() {
        let b = m.jnt_bodyid()[j] as usize;
        let anchored = m.jnt_pos()[j].iter().any(|v| *v != 0.0);
        if matches!(t, MjtJoint::mjJNT_SLIDE) || (matches!(t, MjtJoint::mjJNT_HINGE) && anchored) {
            moves[b] = true;
        }
    }
    let names = (0..nbody)
        .map(|b| {
            let n = m.id_to_name(MjtObjBase::mjOBJ_BODY, b).unwrap_or("");
            let n: String = n.chars().map(|c| if c.is_ascii_graphic() { c } else { '_' }).collect();
            if n.is_empty() {
                format!("body{b}")
            } else {
                n
            }
        })
        .collect();
    let root = children[0].first().copied().unwrap_or(1);
    Tree {
        parent,
        children,
        moves,
        names,
        root,
    }
}

/// The bodies in the order the file lists their joints (depth first).
fn order(t: &Tree, b: usize, out: &mut Vec<usize>) {
    out.push(b);
    for &c in &t.children[b] {
        order(t, c, out);
    }
}

fn hierarchy(t: &Tree, subject: &Subject, b: usize, depth: usize, s: &mut String) {
    let pad = "  ".repeat(depth);
    let c = to_bvh();
    let off = if b == t.root {
        Vector3::zeros()
    } else {
        c * Vector3::from(subject.model.body_pos()[b]) * CM
    };
    let kind = if b == t.root { "ROOT" } else { "JOINT" };
    let _ = writeln!(s, "{pad}{kind} {}", t.names[b]);
    let _ = writeln!(s, "{pad}{{");
    let _ = writeln!(s, "{pad}  OFFSET {:.6} {:.6} {:.6}", off.x, off.y, off.z);
    if b == t.root || t.moves[b] {
        let _ = writeln!(
            s,
            "{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
        );
    } else {
        let _ = writeln!(s, "{pad}  CHANNELS 3 Zrotation Xrotation Yrotation");
    }
    if t.children[b].is_empty() {
        // A leaf's End Site: the body's first geom centre doubled (the far end of a limb
        // segment), or 5 cm along the offset into the body, so the last bone has a length.
        let m = &subject.model;
        let geom = (0..m.geom_bodyid().len()).find(|&g| m.geom_bodyid()[g] as usize == b);
        let end = geom
            .map(|g| Vector3::from(m.geom_pos()[g]) * 2.0)
            .filter(|v| v.norm() > 1e-6)
            .unwrap_or_else(|| {
                let o = Vector3::from(m.body_pos()[b]);
                o.try_normalize(1e-9).unwrap_or(Vector3::z()) * 0.05
            });
        let e = c * end * CM;
        let _ = writeln!(s, "{pad}  End Site");
        let _ = writeln!(s, "{pad}  {{");
        let _ = writeln!(s, "{pad}    OFFSET {:.6} {:.6} {:.6}", e.x, e.y, e.z);
        let _ = writeln!(s, "{pad}  }}");
    }
    for &ch in &t.children[b] {
        hierarchy(t, subject, ch, depth + 1, s);
    }
    let _ = writeln!(s, "{pad}}}");
}

/// The BVH text of `poses` (one qpos per frame, `None` before the subject was found) at
/// `fps`.
pub fn bvh(subject: &Subject, poses: &[Option<Vec<f64>>], fps: f64) -> String {
    let mut out = Vec::new();
    let first = poses.iter().flatten().next().map(Vec::as_slice);
    write_bvh(&mut out, subject, poses.len(), first, poses.iter().cloned(), fps).expect("writing to memory");
    String::from_utf8(out).expect("BVH text is UTF-8")
}

/// [`bvh`] written to `out` as the `frames` poses come from `poses` (so they need not all be
/// held at once); `first` is the first solved pose (what frames without one show).
pub fn write_bvh(
    out: &mut impl Write,
    subject: &Subject,
    frames: usize,
    first: Option<&[f64]>,
    poses: impl Iterator<Item = Option<Vec<f64>>>,
    fps: f64,
) -> std::io::Result<()> {
    let t = tree(subject);
    let mut s = String::from("HIERARCHY\n");
    hierarchy(&t, subject, t.root, 0, &mut s);
    let mut bodies = Vec::new();
    order(&t, t.root, &mut bodies);
    let _ = writeln!(s, "MOTION\nFrames: {}\nFrame Time: {:.9}", frames, 1.0 / fps);
    out.write_all(s.as_bytes())?;
    let mut data = subject.data();
    let fallback: Vec<f64> = first.map_or_else(|| data.qpos().to_vec(), <[f64]>::to_vec);
    let c = to_bvh();
    let mut prev = vec![[0.0f64; 3]; t.parent.len()];
    for pose in poses {
        subject.set_pose(&mut data, pose.as_deref().unwrap_or(&fallback));
        let (xpos, xmat) = (data.xpos(), data.xmat());
        let rot = |b: usize| Matrix3::from_row_slice(&xmat[b]);
        let mut row: Vec<String> = Vec::with_capacity(6 * bodies.len());
        for &b in &bodies {
            let p = t.parent[b];
            let local = if b == t.root {
                rot(b)
            } else {
                rot(p).transpose() * rot(b)
            };
            if b == t.root || t.moves[b] {
                let d = Vector3::from(xpos[b]) - Vector3::from(xpos[p]);
                let local_t = if b == t.root { d } else { rot(p).transpose() * d };
                let v = c * local_t * CM;
                row.extend([v.x, v.y, v.z].iter().map(|x| format!("{x:.6}")));
            }
            let e = zxy(&(c * local * c.transpose()));
            let deg = [0, 1, 2].map(|k| unwrap(e[k].to_degrees(), prev[b][k]));
            prev[b] = deg;
            row.extend(deg.iter().map(|x| format!("{x:.6}")));
        }
        out.write_all(row.join(" ").as_bytes())?;
        out.write_all(b"\n")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn zxy_decomposition_recomposes() {
        let rz = |a: f64| Rotation3::from_axis_angle(&Vector3::z_axis(), a).into_inner();
        let rx = |a: f64| Rotation3::from_axis_angle(&Vector3::x_axis(), a).into_inner();
        let ry = |a: f64| Rotation3::from_axis_angle(&Vector3::y_axis(), a).into_inner();
        for (a, b, c) in [
            (0.3, -0.4, 2.9),
            (-2.0, 1.2, 0.1),
            (1.0, std::f64::consts::FRAC_PI_2, 0.5),
        ] {
            let r = rz(a) * rx(b) * ry(c);
            let e = zxy(&r);
            let back = rz(e[0]) * rx(e[1]) * ry(e[2]);
            assert!((back - r).abs().max() < 1e-9, "{a} {b} {c}: {e:?}");
        }
        assert_eq!(unwrap(-179.0, 179.0), 181.0);
    }
}
