//! The subject: a MuJoCo skeleton (qpos is the state) with its markers (sites) and body
//! shapes. Forward kinematics is MuJoCo's own `mj_kinematics`.
use crate::error::{Error, Result};
use crate::shapes::{Shape, ShapeKind};
use mujoco_rs::prelude::*;
use nalgebra::{Matrix3, Point3, UnitQuaternion, Vector3};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// Built-in marker sets (`scenes/markersets.toml`).
pub const MARKER_SETS: &str = include_str!("../../scenes/markersets.toml");
/// The project's humanoid (`scenes/humanoid.xml`).
pub const HUMANOID_XML: &str = include_str!("../../scenes/humanoid.xml");

/// The MuJoCo arena (bytes) a subject's data gets. Trellis runs only kinematics and site
/// Jacobians, which use a few kB of it as a stack; MuJoCo sizes it for contacts and constraints
/// (15 MB for the humanoid) and clears it in every new data, and the shape fit makes one data
/// per trial body (8% of a paper-scene track's CPU went to that).
const KINEMATICS_ARENA_BYTES: i64 = 1 << 20;

pub type Data = MjData<Arc<MjModel>>;

/// Names of a built-in marker set, or `None` if there is no set of that name.
pub fn marker_set(name: &str) -> Option<Vec<String>> {
    let sets: BTreeMap<String, Vec<String>> = toml::from_str(MARKER_SETS).expect("built-in marker sets parse");
    sets.get(name).cloned()
}

/// Names of every built-in marker set.
pub fn marker_set_names() -> Vec<String> {
    let sets: BTreeMap<String, Vec<String>> = toml::from_str(MARKER_SETS).expect("built-in marker sets parse");
    sets.into_keys().collect()
}

/// A hinge (or slide) joint of the skeleton, below the free root.
#[derive(Clone, Debug)]
pub struct Joint {
    pub name: String,
    pub qpos: usize,
    pub dof: usize,
    /// Limits in radians.
    pub range: [f64; 2],
}

/// The skeleton and marker set the tracker is given (or the simulator animates).
#[derive(Clone)]
pub struct Subject {
    pub model: Arc<MjModel>,
    /// The MJCF text the model was compiled from (written beside observations).
    pub xml: String,
    pub marker_names: Vec<String>,
    pub marker_sites: Vec<usize>,
    pub marker_bodies: Vec<usize>,
    /// Joints other than the free root, in qpos order.
    pub joints: Vec<Joint>,
    /// (geom id, body id, kind) for every capsule, sphere and ellipsoid.
    pub geoms: Vec<(usize, usize, ShapeKind)>,
    pub nq: usize,
    pub nv: usize,
}

impl Subject {
    /// Loads an MJCF file; `markers` are site names.
    pub fn load(path: &Path, markers: &[String]) -> Result<Subject> {
        let xml = crate::error::read_to_string(path)?;
        Subject::from_xml(&xml, markers).map_err(|e| match e {
            Error::Model(m) => Error::Model(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// Compiles MJCF text; `markers` are site names.
    pub fn from_xml(xml: &str, markers: &[String]) -> Result<Subject> {
        let model =
            MjModel::from_xml_string(xml).map_err(|e| Error::Model(format!("MuJoCo could not load the model: {e}")))?;
        Subject::from_model(model, xml, markers)
    }

    /// Wraps a compiled model; `xml` is kept as the model's text (written beside observations).
    pub fn from_model(mut model: MjModel, xml: &str, markers: &[String]) -> Result<Subject> {
        // SAFETY: the arena is only ever used as MuJoCo's stack here (positions and site
        // Jacobians: a few kB); no count or address depends on its size.
        unsafe {
            let m = model.ffi_mut();
            m.narena = m.narena.min(KINEMATICS_ARENA_BYTES);
        }
        let model = Arc::new(model);
        let mut marker_sites = Vec::new();
        let mut marker_bodies = Vec::new();
        for m in markers {
            let id = model
                .name_to_id(MjtObjBase::mjOBJ_SITE, m)
                .ok_or_else(|| Error::Model(format!("marker `{m}` is not a site of the model")))?;
            marker_sites.push(id);
            marker_bodies.push(model.site_bodyid()[id] as usize);
        }
        if markers.is_empty() {
            return Err(Error::Model("the marker set is empty".into()));
        }
        let types = model.jnt_type();
        if types.first() != Some(&MjtJoint::mjJNT_FREE) {
            return Err(Error::Model(
                "the model's first joint must be a free joint (the root)".into(),
            ));
        }
        let mut joints = Vec::new();
        for (j, t) in types.iter().enumerate().skip(1) {
            if !matches!(t, MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE) {
                return Err(Error::Model("joints below the root must be hinges or slides".into()));
            }
            let name = model.id_to_name(MjtObjBase::mjOBJ_JOINT, j).unwrap_or("").to_string();
            let r = model.jnt_range()[j];
            joints.push(Joint {
                name,
                qpos: model.jnt_qposadr()[j] as usize,
                dof: model.jnt_dofadr()[j] as usize,
                range: r,
            });
        }
        let mut geoms = Vec::new();
        for g in 0..model.geom_type().len() {
            let s = model.geom_size()[g];
            let kind = match model.geom_type()[g] {
                MjtGeomBase::mjGEOM_SPHERE => ShapeKind::Sphere { radius: s[0] },
                MjtGeomBase::mjGEOM_CAPSULE => ShapeKind::Capsule {
                    radius: s[0],
                    half_length: s[1],
                },
                MjtGeomBase::mjGEOM_ELLIPSOID => ShapeKind::Ellipsoid {
                    radii: Vector3::new(s[0], s[1], s[2]),
                },
                _ => {
                    return Err(Error::Model(format!(
                        "geom {g}: only capsules, spheres and ellipsoids are supported"
                    )))
                }
            };
            geoms.push((g, model.geom_bodyid()[g] as usize, kind));
        }
        let (nq, nv) = (model.ffi().nq as usize, model.ffi().nv as usize);
        Ok(Subject {
            model,
            xml: xml.to_string(),
            marker_names: markers.to_vec(),
            marker_sites,
            marker_bodies,
            joints,
            geoms,
            nq,
            nv,
        })
    }

    /// The project's humanoid with a built-in marker set.
    pub fn humanoid(set: &str) -> Result<Subject> {
        let markers = marker_set(set).ok_or_else(|| {
            Error::Model(format!(
                "unknown marker set `{set}` (known: {})",
                marker_set_names().join(", ")
            ))
        })?;
        Subject::from_xml(HUMANOID_XML, &markers)
    }

    pub fn n_markers(&self) -> usize {
        self.marker_names.len()
    }

    /// A fresh MuJoCo data block (one per worker thread).
    /// Its kinematics are computed, so they always match its qpos (see [`Subject::set_pose`]).
    pub fn data(&self) -> Data {
        let mut d = MjData::new(self.model.clone());
        d.kinematics();
        d
    }

    /// Sets the pose and runs MuJoCo's forward kinematics (positions only), unless `data`
    /// already holds exactly this pose: the solver and the scoring often ask for the pose they
    /// just evaluated. Only this function writes qpos, so the kinematics match it.
    pub fn set_pose(&self, data: &mut Data, qpos: &[f64]) {
        // Skipped only when the data holds these very bits: −0.0 == 0.0, and kinematics of one
        // for the other would carry the last caller's signed zeros into this one's results.
        let same =
            data.qpos().len() == qpos.len() && data.qpos().iter().zip(qpos).all(|(a, b)| a.to_bits() == b.to_bits());
        if same {
            return;
        }
        data.qpos_mut().copy_from_slice(qpos);
        data.kinematics();
    }

    /// World positions of the markers, after [`Subject::set_pose`].
    pub fn markers(&self, data: &Data) -> Vec<Point3<f64>> {
        let mut out = Vec::with_capacity(self.marker_sites.len());
        self.markers_into(data, &mut out);
        out
    }

    /// [`Subject::markers`] into a caller's buffer (the pose solver's hot path).
    pub fn markers_into(&self, data: &Data, out: &mut Vec<Point3<f64>>) {
        let xs = data.site_xpos();
        out.clear();
        out.extend(self.marker_sites.iter().map(|&s| Point3::from(xs[s])));
    }

    /// Translational Jacobians of every marker with respect to the tangent of qpos, after
    /// [`Subject::set_pose`]: `out` holds `n_markers` blocks of 3 × nv, row-major. Runs
    /// `mj_comPos`, which `mj_jacSite` needs, and writes into caller-owned memory so the hot
    /// path does not allocate.
    pub fn marker_jacobians(&self, data: &mut Data, out: &mut [f64]) {
        let block = 3 * self.nv;
        assert!(out.len() >= block * self.n_markers(), "jacobian buffer too small");
        data.com_pos();
        for (k, &site) in self.marker_sites.iter().enumerate() {
            let jac = &mut out[k * block..(k + 1) * block];
            // SAFETY: model and data are valid and belong together; `jac` holds 3 × nv values,
            // as mj_jacSite writes; the site id was checked at load; jacr may be null.
            unsafe {
                mujoco_rs::mujoco_c::mj_jacSite(
                    self.model.ffi(),
                    data.ffi(),
                    jac.as_mut_ptr(),
                    std::ptr::null_mut(),
                    site as i32,
                )
            };
        }
    }

    /// `qpos ⊕ dq`: moves a pose along a tangent vector (MuJoCo's `mj_integratePos`).
    pub fn integrate(&self, qpos: &mut [f64], dq: &[f64]) {
        self.model.integrate_pos(qpos, dq, 1.0);
    }

    /// `b ⊖ a`: the tangent vector that carries `a` to `b` (MuJoCo's `mj_differentiatePos`).
    pub fn difference(&self, a: &[f64], b: &[f64], out: &mut [f64]) {
        self.model.differentiate_pos_into(1.0, a, b, out);
    }

    /// World placement of every body shape, after [`Subject::set_pose`].
    pub fn shapes(&self, data: &Data) -> Vec<Shape> {
        let mut out = Vec::with_capacity(self.geoms.len());
        self.shapes_into(data, &mut out);
        out
    }

    /// [`Subject::shapes`] into a caller's buffer (the pose solver's hot path).
    pub fn shapes_into(&self, data: &Data, out: &mut Vec<Shape>) {
        let (pos, mat) = (data.geom_xpos(), data.geom_xmat());
        out.clear();
        out.extend(self.geoms.iter().map(|&(g, body, kind)| Shape {
            kind,
            body,
            centre: Point3::from(pos[g]),
            rotation: Matrix3::from_row_slice(&mat[g]),
        }));
    }

    /// A copy whose body differs from this one, as a real subject differs from the model a
    /// tracker is given: every length scaled by `scale`, each body's segment (the offsets of
    /// its children, its geoms and its sites) lengthened by its own factor `1 + limb[b]`, and
    /// each marker moved by `offsets[m]` (m, in its body's frame). The MJCF text is kept, so
    /// the copy still writes the nominal model.
    pub fn perturbed(&self, scale: f64, limb: &[f64], offsets: &[Vector3<f64>]) -> Subject {
        let mut model: MjModel = (*self.model).clone();
        // SAFETY: only sizes and offsets change, never counts or addresses; all indices are
        // in range because they come from the model's own arrays.
        unsafe {
            let m = model.ffi_mut();
            let nbody = m.nbody as usize;
            let parent = std::slice::from_raw_parts(m.body_parentid, nbody);
            let body_pos = std::slice::from_raw_parts_mut(m.body_pos, 3 * nbody);
            for b in 1..nbody {
                let f = scale * (1.0 + limb.get(parent[b] as usize).copied().unwrap_or(0.0));
                body_pos[3 * b..3 * b + 3].iter_mut().for_each(|v| *v *= f);
            }
            let ngeom = m.ngeom as usize;
            let geom_body = std::slice::from_raw_parts(m.geom_bodyid, ngeom);
            let geom_pos = std::slice::from_raw_parts_mut(m.geom_pos, 3 * ngeom);
            let geom_size = std::slice::from_raw_parts_mut(m.geom_size, 3 * ngeom);
            let types = std::slice::from_raw_parts(m.geom_type, ngeom);
            for g in 0..ngeom {
                let f = 1.0 + limb.get(geom_body[g] as usize).copied().unwrap_or(0.0);
                geom_pos[3 * g..3 * g + 3].iter_mut().for_each(|v| *v *= scale * f);
                geom_size[3 * g..3 * g + 3].iter_mut().for_each(|v| *v *= scale);
                if types[g] == MjtGeomBase::mjGEOM_CAPSULE as i32 {
                    geom_size[3 * g + 1] *= f;
                }
            }
            let nsite = m.nsite as usize;
            let site_body = std::slice::from_raw_parts(m.site_bodyid, nsite);
            let site_pos = std::slice::from_raw_parts_mut(m.site_pos, 3 * nsite);
            for st in 0..nsite {
                let f = 1.0 + limb.get(site_body[st] as usize).copied().unwrap_or(0.0);
                site_pos[3 * st..3 * st + 3].iter_mut().for_each(|v| *v *= scale * f);
            }
            for (k, &st) in self.marker_sites.iter().enumerate() {
                if let Some(o) = offsets.get(k) {
                    for a in 0..3 {
                        site_pos[3 * st + a] += o[a];
                    }
                }
            }
        }
        Subject::from_model(model, &self.xml, &self.marker_names)
            .expect("a perturbed copy keeps its markers and joints")
    }

    /// Index of a joint by name.
    pub fn joint(&self, name: &str) -> Option<&Joint> {
        self.joints.iter().find(|j| j.name == name)
    }

    /// qpos of the model's zero pose with the root placed at (x, y) facing `heading` (rad,
    /// about world Z; 0 faces +x). The root height is the model's own.
    pub fn zero_pose(&self, x: f64, y: f64, heading: f64) -> Vec<f64> {
        let mut q = self.model.qpos0().to_vec();
        q[0] = x;
        q[1] = y;
        q[2] = self.model.body_pos()[1][2];
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading);
        q[3] = r.w;
        q[4] = r.i;
        q[5] = r.j;
        q[6] = r.k;
        q
    }

    /// The standard A-pose (arms 40° out, elbows slightly bent, feet slightly apart) at
    /// (x, y) facing `heading`. Joints the model lacks are ignored.
    pub fn a_pose(&self, x: f64, y: f64, heading: f64) -> Vec<f64> {
        let mut q = self.zero_pose(x, y, heading);
        for (name, deg) in A_POSE {
            if let Some(j) = self.joint(name) {
                q[j.qpos] = deg.to_radians();
            }
        }
        q
    }

    /// Clamps the hinge angles of `qpos` into their limits.
    pub fn clamp_to_limits(&self, qpos: &mut [f64]) {
        for j in &self.joints {
            qpos[j.qpos] = qpos[j.qpos].clamp(j.range[0], j.range[1]);
        }
    }
}

/// Joint angles (degrees) of the standard A-pose.
pub const A_POSE: [(&str, f64); 6] = [
    ("l_shoulder_abd", 40.0),
    ("r_shoulder_abd", 40.0),
    ("l_elbow", 10.0),
    ("r_elbow", 10.0),
    ("l_hip_abd", 5.0),
    ("r_hip_abd", 5.0),
];

#[cfg(test)]
mod tests {
    use super::*;

    /// After `set_pose` the data holds the very bits asked for, whatever it held before — a
    /// pose that differs only in a signed zero included — so what a solver computed before
    /// cannot show in what it computes next; and the same pose twice is the same kinematics.
    #[test]
    fn set_pose_leaves_exactly_the_pose_asked_for() {
        let s = Subject::humanoid("fullbody").unwrap();
        let mut q = s.a_pose(0.3, -0.2, 0.7);
        let j = s.joints.iter().find(|j| j.range[0] < 0.0 && j.range[1] > 0.0).unwrap();
        q[j.qpos] = -0.0;
        let mut d = s.data();
        s.set_pose(&mut d, &q);
        let before = s.markers(&d);
        q[j.qpos] = 0.0;
        s.set_pose(&mut d, &q);
        assert!(d.qpos().iter().zip(&q).all(|(a, b)| a.to_bits() == b.to_bits()));
        let mut fresh = s.data();
        s.set_pose(&mut fresh, &q);
        let bits = |ms: &[Point3<f64>]| {
            ms.iter()
                .flat_map(|p| p.iter().map(|x| x.to_bits()))
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&s.markers(&d)), bits(&s.markers(&fresh)));
        s.set_pose(&mut d, &q);
        assert_eq!(bits(&s.markers(&d)), bits(&s.markers(&fresh)));
        assert_eq!(before.len(), s.n_markers());
    }

    #[test]
    fn every_marker_sits_about_a_centimetre_off_its_body() {
        let s = Subject::humanoid("fullbody").unwrap();
        let p = Subject::humanoid("paper15").unwrap();
        assert!(s.n_markers() >= 38 && p.n_markers() == 15);
        for subj in [&s, &p] {
            let mut d = subj.data();
            subj.set_pose(&mut d, &subj.a_pose(0.0, 0.0, 0.0));
            let shapes = subj.shapes(&d);
            for (k, m) in subj.markers(&d).iter().enumerate() {
                let own = shapes
                    .iter()
                    .filter(|sh| sh.body == subj.marker_bodies[k])
                    .map(|sh| sh.point_clearance(m))
                    .fold(f64::INFINITY, f64::min);
                let any = shapes
                    .iter()
                    .map(|sh| sh.point_clearance(m))
                    .fold(f64::INFINITY, f64::min);
                let name = &subj.marker_names[k];
                assert!(any > 0.004, "{name} is inside the body ({any})");
                assert!(own < 0.03, "{name} is {own} m from its own body");
            }
        }
    }

    #[test]
    fn standing_subject_has_feet_on_the_floor_and_head_at_height() {
        let s = Subject::humanoid("paper15").unwrap();
        let mut d = s.data();
        s.set_pose(&mut d, &s.a_pose(1.0, 2.0, 0.5));
        let lowest = s
            .shapes(&d)
            .iter()
            .map(|sh| sh.lowest_z())
            .fold(f64::INFINITY, f64::min);
        let m = s.markers(&d);
        let head = m[s.marker_names.iter().position(|n| n == "HEAD").unwrap()];
        assert!(lowest.abs() < 0.01, "lowest point {lowest}");
        assert!(head.z > 1.65 && head.z < 1.80, "head at {}", head.z);
        assert!((head.x - 1.0).hypot(head.y - 2.0) < 0.1);
    }

    #[test]
    fn perturbation_scales_lengths_and_moves_markers() {
        let s = Subject::humanoid("paper15").unwrap();
        let q = s.zero_pose(0.0, 0.0, 0.0);
        let mut d = s.data();
        s.set_pose(&mut d, &q);
        let nominal = s.markers(&d);
        let nb = s.model.ffi().nbody as usize;
        // Uniform 10% larger: every marker-to-marker distance grows by exactly 10%.
        let big = s.perturbed(1.1, &vec![0.0; nb], &[]);
        let mut d2 = big.data();
        big.set_pose(&mut d2, &q);
        let scaled = big.markers(&d2);
        let (a, b) = (5, 11);
        let ratio = (scaled[a] - scaled[b]).norm() / (nominal[a] - nominal[b]).norm();
        assert!((ratio - 1.1).abs() < 1e-9, "{ratio}");
        // A 1 cm offset on one marker moves only that marker, by 1 cm.
        let mut off = vec![Vector3::zeros(); s.n_markers()];
        off[3] = Vector3::new(0.0, 0.01, 0.0);
        let moved = s.perturbed(1.0, &vec![0.0; nb], &off);
        let mut d3 = moved.data();
        moved.set_pose(&mut d3, &q);
        let m = moved.markers(&d3);
        assert!(((m[3] - nominal[3]).norm() - 0.01).abs() < 1e-12);
        assert!((m[4] - nominal[4]).norm() < 1e-12);
        assert_eq!(moved.xml, s.xml);
    }

    #[test]
    fn unknown_marker_is_an_error() {
        let e = Subject::from_xml(HUMANOID_XML, &["NOPE".to_string()])
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("NOPE"));
        assert!(Subject::humanoid("nosuchset").is_err());
    }
}
