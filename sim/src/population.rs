//! Subjects from a population: the simulated body differs from the nominal model written to
//! `observations/subject.xml` as real subjects differ from the model a tracker is given.
//!
//! - **Stature** (`stature_m`): the standing height (top of the head to the soles, in the
//!   model's zero pose) is drawn; every length is scaled so that the varied body — segment
//!   factors included — measures exactly that height.
//! - **Proportions** (`segment_pct`): each segment (a body's children offsets, its geoms'
//!   lengths and its sites) is lengthened by a factor uniform in 1 ± pct/100, the same for a
//!   left and a right segment of the same name (`l_thigh` and `r_thigh`), since people differ
//!   much more from each other than from side to side. (`limb_length_pct` instead gives
//!   N(0, pct²) factors: alone, one per body as it always did; beside the keys here, one per
//!   segment name as above.)
//! - **Marker placement** (`skin_offset_mm`, `misplaced_share`, `misplaced_mm`): each marker
//!   slides *along the skin* — it keeps its distance from its body's surface — by a distance
//!   uniform over a disc of radius `skin_offset_mm` (the straight-line distance from where
//!   the model puts it), in a random direction; a marker drawn as misplaced (probability
//!   `misplaced_share`) slides `misplaced_mm` instead. A `marker_offset_mm` beside these adds
//!   its N(0, mm²) per axis on top (off the skin, as it always was).
//!
//! Without any of these keys, `scale`, `limb_length_pct` and `marker_offset_mm` simulate
//! exactly as before (same draws, [`Subject::perturbed`]); their draws are recorded too, but no
//! `truth/subject.xml`, since `perturbed` keeps a body's inertial frame (where MuJoCo places a
//! body's only geom, e.g. a foot) at its nominal place, which no MJCF can say.
//!
//! Every value comes from the subject's own salted streams (stature, segments, each marker),
//! and all of them are recorded ([`SubjectVariation`]) with the varied body's MJCF.
use crate::draw::{salt, stream};
use crate::scene::SubjectSpec;
use mujoco_rs::prelude::*;
use nalgebra::{Matrix3, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trellis_model::mjcf::{varied_subject, with_comment, BodyEdit};
use trellis_model::truth::{MarkerOffset, SegmentFactor, SubjectVariation};
use trellis_model::{Result, Shape, ShapeKind, Subject};

/// The simulated subject and its record.
pub struct Varied {
    pub subject: Subject,
    pub record: SubjectVariation,
    /// `truth/subject.xml`: the MJCF the subject was compiled from (population subjects; the
    /// original mismatch keys alone simulate [`Subject::perturbed`] as they always did, which
    /// has no exact MJCF, so none is written).
    pub xml: Option<String>,
}

/// Salt of the original subject-mismatch stream (`scale`, `limb_length_pct`, `marker_offset_mm`).
const MISMATCH_SALT: u64 = 0x6d69_736d_6174_6368;

/// Step (m) of the walk along the skin.
const STEP: f64 = 5e-4;

/// The subject as simulated, or `None` when it is the nominal model exactly.
pub fn vary(spec: &SubjectSpec, nominal: &Subject, seed: u64) -> Result<Option<Varied>> {
    if spec.population() {
        population(spec, nominal, seed).map(Some)
    } else if spec.scale != 1.0 || spec.limb_length_pct != 0.0 || spec.marker_offset_mm != 0.0 {
        let (limb, offsets) = mismatch(spec, nominal, seed);
        let kinds = vec!["none"; offsets.len()];
        let subject = nominal.perturbed(spec.scale, &limb, &offsets);
        let record = record(nominal, &subject, spec.scale, &limb, &offsets, &kinds);
        Ok(Some(Varied {
            subject,
            record,
            xml: None,
        }))
    } else {
        Ok(None)
    }
}

/// The original mismatch draws (one stream: N(0, pct²) per body, then N(0, mm²) per marker
/// axis), unchanged so that scenes using only these keys simulate as they always did.
fn mismatch(spec: &SubjectSpec, nominal: &Subject, seed: u64) -> (Vec<f64>, Vec<Vector3<f64>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ MISMATCH_SALT);
    let limb_sd = spec.limb_length_pct / 100.0;
    let nb = nominal.model.ffi().nbody as usize;
    let limb: Vec<f64> = (0..nb)
        .map(|_| limb_sd * rng.sample::<f64, _>(rand_distr::StandardNormal))
        .collect();
    let mm = spec.marker_offset_mm / 1000.0;
    let offsets = (0..nominal.n_markers())
        .map(|_| Vector3::from_fn(|_, _| mm * rng.sample::<f64, _>(rand_distr::StandardNormal)))
        .collect();
    (limb, offsets)
}

fn population(spec: &SubjectSpec, nominal: &Subject, seed: u64) -> Result<Varied> {
    let m = &nominal.model;
    let nb = m.ffi().nbody as usize;
    // Segment factors: one draw per segment name, shared by its left and right bodies.
    let mut limb = vec![0.0; nb];
    let mut seg_rng = stream(seed, salt::SUBJECT, 1);
    let mut drawn: Vec<(String, f64)> = Vec::new();
    for (b, l) in limb.iter_mut().enumerate().skip(1) {
        let name = m.id_to_name(MjtObjBase::mjOBJ_BODY, b).unwrap_or("");
        let key = name
            .strip_prefix("l_")
            .or_else(|| name.strip_prefix("r_"))
            .unwrap_or(name)
            .to_string();
        let key = if key.is_empty() { format!("#{b}") } else { key };
        let v = match drawn.iter().find(|(k, _)| *k == key) {
            Some(&(_, v)) => v,
            None => {
                let v = if spec.segment_pct > 0.0 {
                    let p = spec.segment_pct / 100.0;
                    seg_rng.gen_range(-p..=p)
                } else if spec.limb_length_pct > 0.0 {
                    spec.limb_length_pct / 100.0 * seg_rng.sample::<f64, _>(rand_distr::StandardNormal)
                } else {
                    0.0
                };
                drawn.push((key, v));
                v
            }
        };
        *l = v;
    }
    let body = |scale: f64, offsets: &[Vector3<f64>]| {
        let edit = BodyEdit {
            scale,
            limb: &limb,
            offsets,
        };
        varied_subject(nominal, &edit)
    };
    // Scale: the drawn stature over the height of the body with those proportions.
    let scale = match spec.stature_m {
        Some(d) => {
            let stature = d.sample(&mut stream(seed, salt::SUBJECT, 0));
            stature / standing_height(&body(1.0, &[])?)
        }
        None => spec.scale,
    };
    // Markers slide along the skin of the body as scaled.
    let sized = body(scale, &[])?;
    let mut data = sized.data();
    sized.set_pose(&mut data, &sized.zero_pose(0.0, 0.0, 0.0));
    let shapes = sized.shapes(&data);
    let sites = sized.markers(&data);
    let xmat = data.xmat();
    let mut offsets = Vec::with_capacity(sized.n_markers());
    let mut kinds = Vec::with_capacity(sized.n_markers());
    for (k, site) in sites.iter().enumerate() {
        let mut r = stream(seed, salt::SUBJECT, 16 + k as u64);
        let misplaced = r.gen::<f64>() < spec.misplaced_share;
        let (u, angle) = (r.gen::<f64>(), r.gen_range(0.0..std::f64::consts::TAU));
        let far = spec.misplaced_mm.sample(&mut r);
        let (length, kind) = if misplaced {
            (far / 1000.0, "misplaced")
        } else if spec.skin_offset_mm > 0.0 {
            (spec.skin_offset_mm / 1000.0 * u.sqrt(), "skin")
        } else {
            (0.0, "none")
        };
        let body = sized.marker_bodies[k];
        let own: Vec<Shape> = shapes.iter().filter(|s| s.body == body).copied().collect();
        let moved = slide(&own, site, length, angle, &mut r);
        let rot = Matrix3::from_row_slice(&xmat[body]);
        let mut o = rot.transpose() * (moved - site);
        if spec.marker_offset_mm > 0.0 {
            let sd = spec.marker_offset_mm / 1000.0;
            o += Vector3::from_fn(|_, _| sd * r.sample::<f64, _>(rand_distr::StandardNormal));
        }
        offsets.push(o);
        kinds.push(kind);
    }
    let mut subject = body(scale, &offsets)?;
    let record = record(nominal, &subject, scale, &limb, &offsets, &kinds);
    let comment = format!(
        "Trellis truth: the simulated subject, {:.4} m tall (the model: {:.4} m, scale {:.5}), with the segment factors and marker offsets of variation.toml. The tracker was given observations/subject.xml.",
        record.stature_m, record.model_stature_m, scale
    );
    subject.xml = with_comment(&subject.xml, &comment);
    let xml = subject.xml.clone();
    Ok(Varied {
        subject,
        record,
        xml: Some(xml),
    })
}

/// What was drawn, for `truth/variation.toml`.
fn record(
    nominal: &Subject,
    subject: &Subject,
    scale: f64,
    limb: &[f64],
    offsets: &[Vector3<f64>],
    kinds: &[&str],
) -> SubjectVariation {
    let m = &nominal.model;
    let name = |kind, id| m.id_to_name(kind, id).unwrap_or("").to_string();
    // The world's factor would only move the root's offset, which the free joint overrides.
    let segments = limb
        .iter()
        .enumerate()
        .skip(1)
        .map(|(b, l)| SegmentFactor {
            body: name(MjtObjBase::mjOBJ_BODY, b),
            factor: 1.0 + l,
        })
        .collect();
    let markers = offsets
        .iter()
        .enumerate()
        .map(|(k, o)| MarkerOffset {
            name: nominal.marker_names[k].clone(),
            body: name(MjtObjBase::mjOBJ_BODY, nominal.marker_bodies[k]),
            offset: [o.x, o.y, o.z],
            distance_mm: 1000.0 * o.norm(),
            kind: kinds[k].to_string(),
        })
        .collect();
    SubjectVariation {
        model_stature_m: standing_height(nominal),
        stature_m: standing_height(subject),
        scale,
        segments,
        markers,
    }
}

/// Standing height of a subject: from the soles to the top of the head in its zero pose.
pub fn standing_height(subject: &Subject) -> f64 {
    let mut data = subject.data();
    subject.set_pose(&mut data, &subject.zero_pose(0.0, 0.0, 0.0));
    let shapes = subject.shapes(&data);
    let top = shapes
        .iter()
        .map(|s| 2.0 * s.centre.z - s.lowest_z())
        .fold(f64::NEG_INFINITY, f64::max);
    let bottom = shapes.iter().map(Shape::lowest_z).fold(f64::INFINITY, f64::min);
    top - bottom
}

/// Signed distance of `p` from the surface of a shape (negative inside) and its gradient (the
/// outward unit normal of the level surface through `p`). Exact for spheres and capsules,
/// and for ellipsoids outside them (inside, the normalised-frame measure of
/// [`Shape::clearance`], which has the right sign).
pub fn surface_distance(shape: &Shape, p: &Point3<f64>) -> (f64, Vector3<f64>) {
    let unit = |v: Vector3<f64>| v.try_normalize(1e-15).unwrap_or_else(Vector3::z);
    match shape.kind {
        ShapeKind::Sphere { radius } => {
            let d = p - shape.centre;
            (d.norm() - radius, unit(d))
        }
        ShapeKind::Capsule { radius, .. } => {
            let (a, b) = shape.axis();
            let ab = b - a;
            let t = ((p - a).dot(&ab) / ab.norm_squared().max(1e-30)).clamp(0.0, 1.0);
            let d = p - (a + ab * t);
            (d.norm() - radius, unit(d))
        }
        ShapeKind::Ellipsoid { radii } => {
            // The closest point x = (a_i² y_i / (a_i² + t)) on the ellipsoid, t the root of
            // Σ (a_i y_i / (a_i² + t))² = 1 (decreasing in t > −min a_i²): bisection.
            let y = shape.rotation.transpose() * (p - shape.centre);
            let a2 = radii.component_mul(&radii);
            let f = |t: f64| (0..3).map(|i| (radii[i] * y[i] / (a2[i] + t)).powi(2)).sum::<f64>() - 1.0;
            if f(0.0) < 0.0 {
                // Inside (no marker is): the normalised-frame measure of `Shape::clearance`.
                let u = Vector3::from_fn(|i, _| y[i] / radii[i]);
                let n = Vector3::from_fn(|i, _| u[i] / radii[i]);
                return ((u.norm() - 1.0) * radii.min(), shape.rotation * unit(n));
            }
            let (mut lo, mut hi) = (0.0, y.norm() * radii.max());
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if mid <= lo || mid >= hi {
                    break;
                }
                if f(mid) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let t = 0.5 * (lo + hi);
            let x = Vector3::from_fn(|i, _| a2[i] * y[i] / (a2[i] + t));
            let d = y - x;
            // The outward normal at x is along (x_i / a_i²), which is d's direction outside.
            let n = unit(Vector3::from_fn(|i, _| x[i] / a2[i]));
            (d.norm(), shape.rotation * n)
        }
    }
}

/// Distance from the nearest of `shapes` (their union's surface) and that shape's normal.
pub fn union_distance(shapes: &[Shape], p: &Point3<f64>) -> (f64, Vector3<f64>) {
    shapes
        .iter()
        .map(|s| surface_distance(s, p))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or((0.0, Vector3::z()))
}

/// `p` moved back onto the surface at distance `d0` from the shapes (Newton steps).
fn onto(shapes: &[Shape], p: Point3<f64>, d0: f64) -> Point3<f64> {
    let mut q = p;
    for _ in 0..8 {
        let (d, n) = union_distance(shapes, &q);
        if (d - d0).abs() < 1e-12 {
            break;
        }
        q -= n * (d - d0);
    }
    q
}

/// Slides `p` along the surface at its own distance from `shapes` (the skin), starting in
/// the direction at `angle` in its tangent plane, until it is `length` away in a straight
/// line. Without shapes (a body with no geom) it moves straight, in a random direction.
fn slide<R: Rng>(shapes: &[Shape], p: &Point3<f64>, length: f64, angle: f64, rng: &mut R) -> Point3<f64> {
    if length <= 0.0 {
        return *p;
    }
    if shapes.is_empty() {
        let v = Vector3::from_fn(|_, _| rng.sample::<f64, _>(rand_distr::StandardNormal));
        return p + v.normalize() * length;
    }
    let (d0, n0) = union_distance(shapes, p);
    let helper = if n0.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let e1 = n0.cross(&helper).normalize();
    let e2 = n0.cross(&e1);
    let mut dir = e1 * angle.cos() + e2 * angle.sin();
    let mut at = *p;
    let step_to = |from: &Point3<f64>, dir: &Vector3<f64>, s: f64| onto(shapes, from + dir * s, d0);
    for _ in 0..4000 {
        let next = step_to(&at, &dir, STEP);
        if (next - p).norm() >= length {
            // The last step overshoots: bisect its length.
            let (mut lo, mut hi) = (0.0, STEP);
            for _ in 0..50 {
                let mid = 0.5 * (lo + hi);
                if (step_to(&at, &dir, mid) - p).norm() < length {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            return step_to(&at, &dir, hi);
        }
        // Carry the direction along: the step's direction, in the new tangent plane.
        let (_, n) = union_distance(shapes, &next);
        let d = next - at;
        dir = (d - n * n.dot(&d)).try_normalize(1e-15).unwrap_or(dir);
        at = next;
    }
    at
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipsoid_distance_is_exact_on_the_axes_and_off_them() {
        let e = Shape {
            kind: ShapeKind::Ellipsoid {
                radii: Vector3::new(0.1, 0.2, 0.3),
            },
            body: 0,
            centre: Point3::new(1.0, 0.0, 0.0),
            rotation: Matrix3::identity(),
        };
        let (d, n) = surface_distance(&e, &Point3::new(1.15, 0.0, 0.0));
        assert!((d - 0.05).abs() < 1e-12 && (n - Vector3::x()).norm() < 1e-9);
        let (d, _) = surface_distance(&e, &Point3::new(1.0, 0.0, 0.25));
        assert!(d < 0.0, "{d}");
        // Off the axes: no surface point (dense sampling) is closer than the exact distance.
        let p = Point3::new(1.12, 0.13, 0.2);
        let (d, _) = surface_distance(&e, &p);
        let mut best = f64::INFINITY;
        for i in 0..=400 {
            for j in 0..=400 {
                let (th, ph) = (
                    std::f64::consts::PI * i as f64 / 400.0,
                    std::f64::consts::TAU * j as f64 / 400.0,
                );
                let s = Point3::new(
                    1.0 + 0.1 * th.sin() * ph.cos(),
                    0.2 * th.sin() * ph.sin(),
                    0.3 * th.cos(),
                );
                best = best.min((s - p).norm());
            }
        }
        assert!(d <= best + 1e-12 && best - d < 1e-3, "{d} {best}");
    }
}
