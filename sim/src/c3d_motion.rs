//! C3D playback: a real capture's markers as a scene's motion (`[motion] kind = "c3d"`), so a
//! lab can sweep cameras over its own recording.
//!
//! The cameras see the file's own marker positions; the humanoid is only the body that hides
//! them. Steps, each below:
//!
//! 1. [`C3dFile::load`]: the points in metres (POINT:UNITS), a point with residual < 0 or at
//!    exactly (0, 0, 0) is a gap.
//! 2. [`Placement`]: the file's vertical axis (the scene's `up`, or detected: the axis along
//!    which the markers spread furthest in a frame, a standing person's height, pointing away
//!    from the end whose extreme is steadiest over the frames, the floor the feet come back
//!    to) turned onto +Z by a proper rotation; the path centred on the origin horizontally
//!    (`centre = false` keeps the file's origin); the file's own zero height is the floor.
//! 3. [`resample`]: the scene's frame k at file time `from + k / fps`, each marker linearly
//!    interpolated between its two neighbouring file frames, seen only when both are.
//! 4. [`Fitter`]: which body each marker rides on and where (a marker named as a site of the
//!    model, or mapped to one by `[motion.map]`, rides on that site's body; any other is found
//!    by fitting the standing humanoid, at 8 headings × 2 arm poses and then 13 scales, to the
//!    markers of the fullest frame by their distances from the body's surface, taking each
//!    marker's nearest segment, then twice refined by rigidity: the body in whose frame the
//!    marker moves least over the whole clip, at its mean position there), then per frame a
//!    damped Gauss–Newton fit of the joints to the markers through MuJoCo's kinematics and
//!    point Jacobians (`mj_kinematics`, `mj_jac`), warm-started from the neighbouring frame.
//!
//! The sequence's marker set is the file's markers, in the file's order, each named by the
//! site it maps to or else by its own label (`unmapped = "drop"` leaves unmapped ones out);
//! `observations/subject.xml` is the scene's model with a site added for every unmapped marker
//! where the fit put it (scaled back to the nominal model), so the tracker is given a model
//! for every label it is scored on. Truth in a gap frame is the fitted body's site, marked
//! unseen.
use mujoco_rs::prelude::*;
use nalgebra::{DMatrix, DVector, Matrix3, Point3, Vector3};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use trellis_model::error::{Error, Result};
use trellis_model::shapes::Shape;
use trellis_model::subject::Data;
use trellis_model::Subject;

/// How far (m) a marker's centre sits off the skin (the model's sites sit about 1 cm off).
const SKIN: f64 = 0.012;
/// Huber scale (m) of the fits: a marker further off than this pulls with constant force, so
/// one marker on the wrong segment cannot bend the body.
const HUBER: f64 = 0.03;
/// Weight (m per rad, m per m) of the pull toward the previous frame's pose.
const W_SMOOTH: f64 = 0.02;
/// Weight of the pull of every hinge toward zero.
const W_PRIOR: f64 = 0.005;
/// A body can carry a marker whose mean position in its frame is within this distance (m) of
/// its origin (a hand marker is about 0.3 m from the elbow).
const REACH: f64 = 0.45;
/// A marker this close to a surface (m), or inside it, is tested for occlusion from just
/// outside the body: the fitted body is a few centimetres off the real one.
const OUTSIDE: f64 = 0.006;

/// The file's vertical axis.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(try_from = "String")]
pub enum UpAxis {
    /// Detected from the markers ([`detect_up`]).
    #[default]
    Auto,
    /// Axis index (0 = x) and sign.
    Axis(usize, i8),
}

impl TryFrom<String> for UpAxis {
    type Error = String;
    fn try_from(s: String) -> std::result::Result<UpAxis, String> {
        let (sign, axis) = match s.strip_prefix('-') {
            Some(rest) => (-1, rest),
            None => (1, s.strip_prefix('+').unwrap_or(&s)),
        };
        match axis {
            "auto" if sign == 1 => Ok(UpAxis::Auto),
            "x" => Ok(UpAxis::Axis(0, sign)),
            "y" => Ok(UpAxis::Axis(1, sign)),
            "z" => Ok(UpAxis::Axis(2, sign)),
            _ => Err(format!(
                "up must be \"auto\", \"x\", \"y\", \"z\", \"-x\", \"-y\" or \"-z\", not \"{s}\""
            )),
        }
    }
}

impl UpAxis {
    pub fn name(self) -> String {
        match self {
            UpAxis::Auto => "auto".into(),
            UpAxis::Axis(a, s) => format!("{}{}", if s < 0 { "-" } else { "" }, ["x", "y", "z"][a]),
        }
    }
}

/// What to do with a file marker that is neither a site of the model nor in `[motion.map]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Unmapped {
    /// Seen by the cameras as a marker of its own (named by its label), on the segment the
    /// fit finds for it.
    #[default]
    Extra,
    /// Left out of the sequence (neither seen nor fitted).
    Drop,
}

/// Settings of C3D playback (a scene file's `[motion]` table with `kind = "c3d"`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct C3dConfig {
    /// The C3D file, relative to the scene.
    pub file: PathBuf,
    /// The file's vertical axis (default: detected).
    #[serde(default)]
    pub up: UpAxis,
    /// File label → site name of the model.
    #[serde(default)]
    pub map: BTreeMap<String, String>,
    #[serde(default)]
    pub unmapped: Unmapped,
    /// Seconds into the file where playback starts (0).
    #[serde(default)]
    pub from: f64,
    /// Centre the markers' path on the origin horizontally (true) or keep the file's origin.
    #[serde(default = "yes")]
    pub centre: bool,
}

fn yes() -> bool {
    true
}

impl C3dConfig {
    pub fn new(file: impl Into<PathBuf>) -> C3dConfig {
        C3dConfig {
            file: file.into(),
            up: UpAxis::Auto,
            map: BTreeMap::new(),
            unmapped: Unmapped::Extra,
            from: 0.0,
            centre: true,
        }
    }

    /// Checks the ranges; the message names the field.
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.file.as_os_str().is_empty() {
            return Err("file must name a C3D file".into());
        }
        if !(self.from.is_finite() && self.from >= 0.0) {
            return Err(format!("from must be ≥ 0 s (got {})", self.from));
        }
        if let Some((k, _)) = self.map.iter().find(|(_, v)| v.is_empty()) {
            return Err(format!("map.{k} must name a site of the model"));
        }
        Ok(())
    }
}

/// A C3D file's points: per file frame, per marker, the position in metres in the file's
/// axes, `None` in a gap.
#[derive(Clone, Debug)]
pub struct C3dFile {
    pub path: PathBuf,
    pub labels: Vec<String>,
    /// Frames per second (POINT:RATE).
    pub rate: f64,
    pub frames: Vec<Vec<Option<Point3<f64>>>>,
}

/// How far (m) from the origin a point may be.
const MAX_REACH: f64 = 1e5;

impl C3dFile {
    pub fn load(path: &Path) -> Result<C3dFile> {
        let c3d = c3dio::C3d::load_path(path.to_path_buf()).map_err(|e| {
            let e = format!("{e:?}");
            let short: String = e.chars().take(120).collect();
            Error::Model(format!("{}: not a readable C3D file ({short})", path.display()))
        })?;
        let p = &c3d.points;
        let units: String = p.units.iter().collect::<String>().trim().to_lowercase();
        let scale = match units.as_str() {
            "m" => 1.0,
            "cm" => 0.01,
            "mm" | "" => 0.001,
            other => {
                return Err(Error::invalid(
                    path,
                    "POINT:UNITS",
                    format!("unknown unit `{other}` (expected mm, cm or m)"),
                ))
            }
        };
        let rate = p.frame_rate as f64;
        if !(rate.is_finite() && rate > 0.0) {
            return Err(Error::invalid(
                path,
                "POINT:RATE",
                "the frame rate is missing or not positive",
            ));
        }
        if p.cols() == 0 || p.rows() < 2 {
            return Err(Error::invalid(
                path,
                "POINT:USED",
                "the file needs at least one marker and two frames",
            ));
        }
        let mut labels: Vec<String> = (0..p.cols())
            .map(|m| p.labels.get(m).map(|s| s.trim().to_string()).unwrap_or_default())
            .collect();
        for (m, l) in labels.iter_mut().enumerate() {
            if l.is_empty() {
                *l = format!("M{:03}", m + 1);
            }
        }
        for (m, l) in labels.iter().enumerate() {
            if labels[..m].contains(l) {
                return Err(Error::invalid(
                    path,
                    "POINT:LABELS",
                    format!("the label `{l}` is given twice"),
                ));
            }
        }
        let mut frames = Vec::with_capacity(p.rows());
        for f in 0..p.rows() {
            let mut row = Vec::with_capacity(p.cols());
            for m in 0..p.cols() {
                let q = &p[f][m];
                let x = Vector3::new(q.point[0] as f64, q.point[1] as f64, q.point[2] as f64) * scale;
                let gap = q.residual < 0.0 || x == Vector3::zeros() || !x.iter().all(|v| v.is_finite());
                if !gap && x.amax() > MAX_REACH {
                    return Err(Error::invalid(
                        path,
                        "POINT:DATA",
                        format!(
                            "frame {}, marker `{}` is more than {MAX_REACH} m from the origin",
                            f + 1,
                            labels[m]
                        ),
                    ));
                }
                row.push((!gap).then_some(Point3::from(x)));
            }
            frames.push(row);
        }
        Ok(C3dFile {
            path: path.to_path_buf(),
            labels,
            rate,
            frames,
        })
    }

    /// Length of the recording (s): first to last frame.
    pub fn duration(&self) -> f64 {
        (self.frames.len() - 1) as f64 / self.rate
    }
}

/// The file's vertical axis from its markers: the axis with the largest median per-frame
/// extent (a standing person is taller than wide), pointing away from the end whose extreme
/// moves least over the frames (the feet return to the floor; heads and hands move). `None`
/// with fewer than two markers in every frame.
pub fn detect_up(frames: &[Vec<Option<Point3<f64>>>]) -> Option<(usize, i8)> {
    let mut extent = [Vec::new(), Vec::new(), Vec::new()];
    let mut lows = [Vec::new(), Vec::new(), Vec::new()];
    let mut highs = [Vec::new(), Vec::new(), Vec::new()];
    for row in frames {
        let pts: Vec<&Point3<f64>> = row.iter().flatten().collect();
        if pts.len() < 2 {
            continue;
        }
        for a in 0..3 {
            let lo = pts.iter().map(|p| p[a]).fold(f64::INFINITY, f64::min);
            let hi = pts.iter().map(|p| p[a]).fold(f64::NEG_INFINITY, f64::max);
            extent[a].push(hi - lo);
            lows[a].push(lo);
            highs[a].push(hi);
        }
    }
    if extent[0].is_empty() {
        return None;
    }
    let axis = (0..3).max_by(|&a, &b| median(&extent[a]).total_cmp(&median(&extent[b])))?;
    let sign = if spread(&lows[axis]) <= spread(&highs[axis]) {
        1
    } else {
        -1
    };
    Some((axis, sign))
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

/// Interdecile range: robust to the odd frame where a marker flickers.
fn spread(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
    q(0.9) - q(0.1)
}

/// Where the file's world goes in the scene: `rotation · x + shift`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// The file's vertical axis (index, sign), as given or detected.
    pub up: (usize, i8),
    pub rotation: Matrix3<f64>,
    pub shift: Vector3<f64>,
}

impl Placement {
    /// The proper rotation taking the file's `up` onto +Z: the axes permuted cyclically so
    /// that `up` lands on Z (`x` up: (x, y, z) → (y, z, x)); for a negative `up`, the next
    /// axis' sign flips as well, so the determinant stays +1.
    pub fn rotation_for(up: (usize, i8)) -> Matrix3<f64> {
        let (a, s) = (up.0, up.1 as f64);
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        let mut r = Matrix3::zeros();
        r[(0, b)] = s;
        r[(1, c)] = 1.0;
        r[(2, a)] = s;
        r
    }

    pub fn apply(&self, x: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.rotation * x.coords + self.shift)
    }
}

/// The file's markers at the scene's frames `from + k / fps`, k < n (scene axes): linear
/// interpolation between the neighbouring file frames, `None` unless both are seen (a time
/// on a file frame takes that frame alone).
pub fn resample(
    file: &[Vec<Option<Point3<f64>>>],
    rate: f64,
    from: f64,
    fps: f64,
    n: usize,
) -> Vec<Vec<Option<Point3<f64>>>> {
    (0..n)
        .map(|k| {
            let u = (from + k as f64 / fps) * rate;
            let i = (u + 1e-9).floor() as usize;
            let a = u - i as f64;
            let row = &file[i.min(file.len() - 1)];
            if a <= 1e-9 || i + 1 >= file.len() {
                return row.clone();
            }
            row.iter()
                .zip(&file[i + 1])
                .map(|(p, q)| match (p, q) {
                    (Some(p), Some(q)) => Some(p + (q - p) * a),
                    _ => None,
                })
                .collect()
        })
        .collect()
}

/// A point fixed on a body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Attach {
    pub body: usize,
    pub local: Vector3<f64>,
}

impl Attach {
    fn world(&self, data: &Data) -> Point3<f64> {
        let r = Matrix3::from_row_slice(&data.xmat()[self.body]);
        Point3::from(Vector3::from(data.xpos()[self.body]) + r * self.local)
    }

    fn local_of(body: usize, data: &Data, p: &Point3<f64>) -> Vector3<f64> {
        let r = Matrix3::from_row_slice(&data.xmat()[body]);
        r.transpose() * (p.coords - Vector3::from(data.xpos()[body]))
    }
}

/// Fits the humanoid to marker positions (scene frame, metres).
pub struct Fitter<'a> {
    pub subject: &'a Subject,
    data: Data,
    /// Per marker, where it rides.
    pub attach: Vec<Attach>,
}

impl<'a> Fitter<'a> {
    pub fn new(subject: &'a Subject, attach: Vec<Attach>) -> Fitter<'a> {
        Fitter {
            subject,
            data: subject.data(),
            attach,
        }
    }

    pub fn set(&mut self, q: &[f64]) {
        self.subject.set_pose(&mut self.data, q);
    }

    /// World positions of the attachments at `q`.
    pub fn points(&mut self, q: &[f64]) -> Vec<Point3<f64>> {
        self.set(q);
        self.attach.iter().map(|a| a.world(&self.data)).collect()
    }

    /// The distance of `p` from the body's surface (signed, negative inside) and the body of
    /// the nearest shape, after [`Self::set`].
    fn nearest(shapes: &[Shape], p: &Point3<f64>) -> (f64, usize) {
        shapes
            .iter()
            .map(|s| (s.point_clearance(p), s.body))
            .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a })
    }

    /// Surface residuals of the markers (their distance from the skin less [`SKIN`], Huber
    /// weighted) plus the hinge prior, at `q`.
    fn surface_residuals(&mut self, q: &[f64], markers: &[Point3<f64>], r: &mut Vec<f64>) {
        self.set(q);
        let shapes = self.subject.shapes(&self.data);
        r.clear();
        for p in markers {
            let e = Self::nearest(&shapes, p).0 - SKIN;
            r.push(huber(e) * e);
        }
        for j in &self.subject.joints {
            r.push(W_PRIOR * q[j.qpos]);
        }
    }

    /// Fits `q` to the markers by their distances from the body's surface (no correspondence
    /// needed): damped Gauss–Newton with a finite-difference Jacobian; returns the cost.
    pub fn fit_surface(&mut self, q: &mut Vec<f64>, markers: &[Point3<f64>], iterations: usize) -> f64 {
        let nv = self.subject.nv;
        let (mut r, mut r_try) = (Vec::new(), Vec::new());
        self.surface_residuals(q, markers, &mut r);
        let mut cost = half_sq(&r);
        let mut mu = 1e-3;
        let h = 1e-6;
        for _ in 0..iterations {
            let m = r.len();
            let mut jac = DMatrix::zeros(m, nv);
            for d in 0..nv {
                let mut dq = vec![0.0; nv];
                dq[d] = h;
                let mut qd = q.clone();
                self.subject.integrate(&mut qd, &dq);
                self.surface_residuals(&qd, markers, &mut r_try);
                for i in 0..m {
                    jac[(i, d)] = (r_try[i] - r[i]) / h;
                }
            }
            match self.step(q, &jac, &r, &mut mu, cost, |f, qt, out| {
                f.surface_residuals(qt, markers, out)
            }) {
                Some(c) => {
                    let gain = cost - c;
                    cost = c;
                    self.surface_residuals(q, markers, &mut r);
                    if gain < 1e-10 {
                        break;
                    }
                }
                None => break,
            }
        }
        cost
    }

    /// One damped step from `q`: tries growing damping until the cost falls; the new cost, or
    /// `None` when no step helps.
    fn step(
        &mut self,
        q: &mut Vec<f64>,
        jac: &DMatrix<f64>,
        r: &[f64],
        mu: &mut f64,
        cost: f64,
        mut eval: impl FnMut(&mut Self, &[f64], &mut Vec<f64>),
    ) -> Option<f64> {
        let nv = self.subject.nv;
        let jt = jac.transpose();
        let g = &jt * DVector::from_column_slice(r);
        let hess = &jt * jac;
        let mut r_try = Vec::new();
        for _ in 0..10 {
            let a = &hess + DMatrix::identity(nv, nv) * *mu;
            let Some(ch) = a.cholesky() else {
                *mu *= 10.0;
                continue;
            };
            let dq = -ch.solve(&g);
            let mut q_try = q.clone();
            self.subject.integrate(&mut q_try, dq.as_slice());
            self.subject.clamp_to_limits(&mut q_try);
            eval(self, &q_try, &mut r_try);
            let c = half_sq(&r_try);
            if c < cost {
                *q = q_try;
                *mu = (*mu / 3.0).max(1e-9);
                return Some(c);
            }
            *mu *= 10.0;
        }
        None
    }

    /// Point residuals (attachment minus marker, Huber weighted, seen markers only), the pull
    /// toward `prev` and the hinge prior; with `jac`, their Jacobian (rows × nv, row-major).
    fn point_residuals(
        &mut self,
        q: &[f64],
        markers: &[Option<Point3<f64>>],
        prev: &[f64],
        r: &mut Vec<f64>,
        jac: Option<&mut Vec<f64>>,
    ) {
        let nv = self.subject.nv;
        self.set(q);
        let want = jac.is_some();
        if want {
            self.data.com_pos();
        }
        r.clear();
        let mut rows = Vec::new();
        for (a, x) in self.attach.iter().zip(markers) {
            let Some(x) = x else { continue };
            let p = a.world(&self.data);
            let e = p - x;
            let w = huber(e.norm());
            r.extend(e.iter().map(|v| w * v));
            if want {
                let j = self.data.jac(true, false, &[p.x, p.y, p.z], a.body).0;
                rows.extend(j.iter().map(|v| w * v));
            }
        }
        let mut d = vec![0.0; nv];
        self.subject.difference(prev, q, &mut d);
        for (k, v) in d.iter().enumerate() {
            r.push(W_SMOOTH * v);
            if want {
                let mut row = vec![0.0; nv];
                row[k] = W_SMOOTH;
                rows.extend(row);
            }
        }
        for j in &self.subject.joints {
            r.push(W_PRIOR * q[j.qpos]);
            if want {
                let mut row = vec![0.0; nv];
                row[j.dof] = W_PRIOR;
                rows.extend(row);
            }
        }
        if let Some(jac) = jac {
            *jac = rows;
        }
    }

    /// Fits `q` to one frame's markers from its current value, pulled toward `prev`.
    pub fn fit_points(&mut self, q: &mut Vec<f64>, markers: &[Option<Point3<f64>>], prev: &[f64], iterations: usize) {
        let nv = self.subject.nv;
        let (mut r, mut jac) = (Vec::new(), Vec::new());
        self.point_residuals(q, markers, prev, &mut r, Some(&mut jac));
        let mut cost = half_sq(&r);
        let mut mu = 1e-4;
        for _ in 0..iterations {
            let j = DMatrix::from_row_slice(r.len(), nv, &jac);
            match self.step(q, &j, &r, &mut mu, cost, |f, qt, out| {
                f.point_residuals(qt, markers, prev, out, None)
            }) {
                Some(c) => {
                    let gain = cost - c;
                    cost = c;
                    self.point_residuals(q, markers, prev, &mut r, Some(&mut jac));
                    if gain < 1e-12 {
                        break;
                    }
                }
                None => break,
            }
        }
        let n = (q[3] * q[3] + q[4] * q[4] + q[5] * q[5] + q[6] * q[6]).sqrt();
        q[3..7].iter_mut().for_each(|v| *v /= n);
    }

    /// Fits every frame, from `q_ref` at frame `r` outwards in both directions, each frame
    /// warm-started from (and pulled toward) its neighbour's solution.
    pub fn track(&mut self, frames: &[Vec<Option<Point3<f64>>>], r: usize, q_ref: &[f64]) -> Vec<Vec<f64>> {
        let mut out = vec![Vec::new(); frames.len()];
        let mut q = q_ref.to_vec();
        let prev = q.clone();
        self.fit_points(&mut q, &frames[r], &prev, 60);
        out[r] = q.clone();
        for k in r + 1..frames.len() {
            let prev = q.clone();
            self.fit_points(&mut q, &frames[k], &prev, 12);
            out[k] = q.clone();
        }
        q = out[r].clone();
        for k in (0..r).rev() {
            let prev = q.clone();
            self.fit_points(&mut q, &frames[k], &prev, 12);
            out[k] = q.clone();
        }
        out
    }

    /// Mean over seen markers of min(d, 0.1 m)², d the distance from its attachment.
    pub fn robust_cost(&mut self, frames: &[Vec<Option<Point3<f64>>>], poses: &[Vec<f64>]) -> f64 {
        let (mut sum, mut n) = (0.0, 0usize);
        for (row, q) in frames.iter().zip(poses) {
            let pts = self.points(q);
            for (p, x) in pts.iter().zip(row) {
                if let Some(x) = x {
                    sum += (p - x).norm().min(0.1).powi(2);
                    n += 1;
                }
            }
        }
        sum / n.max(1) as f64
    }

    /// Moves each marker in `free` to the candidate body in whose frame it moves least over
    /// the frames (RMS about its mean position there), at that mean position; the others keep
    /// their bodies and take their mean positions.
    pub fn refine(&mut self, frames: &[Vec<Option<Point3<f64>>>], poses: &[Vec<f64>], candidates: &[Vec<usize>]) {
        let nm = self.attach.len();
        // Per marker, per candidate: sum of local positions and of their squared norms.
        let mut sums: Vec<Vec<(Vector3<f64>, f64, usize)>> = candidates
            .iter()
            .map(|c| vec![(Vector3::zeros(), 0.0, 0); c.len()])
            .collect();
        for (row, q) in frames.iter().zip(poses) {
            self.set(q);
            for m in 0..nm {
                let Some(x) = row[m] else { continue };
                for (k, &b) in candidates[m].iter().enumerate() {
                    let l = Attach::local_of(b, &self.data, &x);
                    let s = &mut sums[m][k];
                    s.0 += l;
                    s.1 += l.norm_squared();
                    s.2 += 1;
                }
            }
        }
        for m in 0..nm {
            let best = sums[m]
                .iter()
                .enumerate()
                .filter(|(_, s)| s.2 > 0)
                .map(|(k, s)| {
                    let mean = s.0 / s.2 as f64;
                    (k, s.1 / s.2 as f64 - mean.norm_squared(), mean)
                })
                .filter(|(_, _, mean)| candidates[m].len() == 1 || mean.norm() <= REACH)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((k, _, mean)) = best {
                self.attach[m] = Attach {
                    body: candidates[m][k],
                    local: mean,
                };
            }
        }
    }
}

fn half_sq(r: &[f64]) -> f64 {
    0.5 * r.iter().map(|v| v * v).sum::<f64>()
}

/// Huber weight of a residual of size `e` (m): 1 within [`HUBER`], then √(HUBER / |e|), so
/// the squared residual grows linearly.
fn huber(e: f64) -> f64 {
    let a = e.abs();
    if a <= HUBER {
        1.0
    } else {
        (HUBER / a).sqrt()
    }
}

/// Where a marker is tested for occlusion: itself, or, when the fitted body swallows it (it
/// is within [`OUTSIDE`] of a surface or inside), pushed out along the nearest surfaces'
/// normals to [`OUTSIDE`] beyond them. The cameras still see the marker's own position.
pub fn outside(shapes: &[Shape], p: &Point3<f64>) -> Point3<f64> {
    let mut x = *p;
    for _ in 0..4 {
        let Some((s, c)) = shapes
            .iter()
            .map(|s| (s, s.point_clearance(&x)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
        else {
            return x;
        };
        if c >= OUTSIDE {
            return x;
        }
        let h = 1e-5;
        let g = Vector3::from_fn(|a, _| {
            let mut d = Vector3::zeros();
            d[a] = h;
            (s.point_clearance(&(x + d)) - s.point_clearance(&(x - d))) / (2.0 * h)
        });
        let Some(n) = g.try_normalize(1e-9) else { return x };
        x += n * (OUTSIDE + 1e-4 - c);
    }
    x
}

/// A played C3D file: the body that occludes and the markers the cameras see.
pub struct C3dPlayback {
    /// The simulated body: the scene's model scaled by [`Self::scale`], its markers (the
    /// sequence's marker set) where the fit put them.
    pub subject: Subject,
    /// The model written beside the observations: the scene's, unscaled, with a site for
    /// every unmapped marker.
    pub nominal: Subject,
    /// Per frame, the fitted qpos of `subject`.
    pub poses: Vec<Vec<f64>>,
    /// Per frame, per marker: the file's position (scene axes), or the fitted site in a gap.
    pub markers: Vec<Vec<Point3<f64>>>,
    /// Per frame, per marker: whether the file has it.
    pub seen: Vec<Vec<bool>>,
    /// Per sequence marker, its file label.
    pub labels: Vec<String>,
    pub scale: f64,
    pub placement: Placement,
}

impl C3dPlayback {
    /// Per frame, per marker: the distance (m) of the file's marker from its fitted site, for
    /// the markers seen.
    pub fn fit_distances(&self) -> Vec<f64> {
        let mut d = self.subject.data();
        let mut out = Vec::new();
        for ((q, ms), seen) in self.poses.iter().zip(&self.markers).zip(&self.seen) {
            self.subject.set_pose(&mut d, q);
            for ((s, m), &v) in self.subject.markers(&d).iter().zip(ms).zip(seen) {
                if v {
                    out.push((s - m).norm());
                }
            }
        }
        out
    }
}

/// Reads the scene's C3D file and plays `n` frames at `fps` on `model` (the scene's subject,
/// its marker set naming the sites markers may map to by name). `scale`: the body's scale,
/// fitted when `None`. Errors name the file (and the field of the scene, `scene`, for a bad
/// map entry).
pub fn play(
    model: &Subject,
    cfg: &C3dConfig,
    scene: &Path,
    scene_dir: &Path,
    fps: f64,
    n: usize,
    scale: Option<f64>,
) -> Result<C3dPlayback> {
    let file = C3dFile::load(&scene_dir.join(&cfg.file))?;
    let path = file.path.display().to_string();
    let available = file.duration();
    let last = cfg.from + n.saturating_sub(1) as f64 / fps;
    if last > available + 1e-9 {
        let max = ((available - cfg.from).max(0.0) * fps).floor() + 1.0;
        return Err(Error::Model(format!(
            "{path}: the recording lasts {available:.2} s; {n} frames at {fps} Hz from {} s need {last:.2} s: use a duration of at most {:.2} s",
            cfg.from,
            max / fps
        )));
    }
    // Which file markers are played, and as what.
    let site = |name: &str| model.model.name_to_id(MjtObjBase::mjOBJ_SITE, name);
    for (label, target) in &cfg.map {
        if !file.labels.contains(label) {
            return Err(Error::invalid(
                scene,
                format!("motion.map.{label}"),
                format!("{path} has no marker `{label}`"),
            ));
        }
        if site(target).is_none() {
            return Err(Error::invalid(
                scene,
                format!("motion.map.{label}"),
                format!("`{target}` is not a site of the model"),
            ));
        }
    }
    let mut played: Vec<(usize, String, Option<usize>)> = Vec::new();
    for (m, label) in file.labels.iter().enumerate() {
        let name = cfg.map.get(label).cloned().unwrap_or_else(|| label.clone());
        match site(&name) {
            Some(s) => played.push((m, name, Some(s))),
            None if cfg.unmapped == Unmapped::Extra => played.push((m, name, None)),
            None => {}
        }
    }
    for (k, (_, name, _)) in played.iter().enumerate() {
        if played[..k].iter().any(|p| &p.1 == name) {
            return Err(Error::invalid(
                scene,
                "motion.map",
                format!("two file markers map to `{name}`"),
            ));
        }
    }
    if played.is_empty() {
        return Err(Error::invalid(
            scene,
            "motion.unmapped",
            format!("no marker of {path} is played"),
        ));
    }
    // Placement.
    let up = match cfg.up {
        UpAxis::Axis(a, s) => (a, s),
        UpAxis::Auto => detect_up(&file.frames).ok_or_else(|| {
            Error::Model(format!(
                "{path}: no frame has two markers; cannot tell the vertical axis (set `up`)"
            ))
        })?,
    };
    let rotation = Placement::rotation_for(up);
    let mut placement = Placement {
        up,
        rotation,
        shift: Vector3::zeros(),
    };
    let raw = resample(&file.frames, file.rate, cfg.from, fps, n);
    let mut frames: Vec<Vec<Option<Point3<f64>>>> = raw
        .iter()
        .map(|row| {
            played
                .iter()
                .map(|(m, _, _)| row[*m].map(|p| placement.apply(&p)))
                .collect()
        })
        .collect();
    if cfg.centre {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in frames.iter().flatten().flatten() {
            for a in 0..2 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        if lo[0].is_finite() {
            let s = Vector3::new(-(lo[0] + hi[0]) / 2.0, -(lo[1] + hi[1]) / 2.0, 0.0);
            placement.shift = s;
            for p in frames.iter_mut().flatten().flatten() {
                *p += s;
            }
        }
    }
    // The reference frame: the first with the most markers.
    let counts: Vec<usize> = frames.iter().map(|r| r.iter().flatten().count()).collect();
    let most = *counts.iter().max().unwrap_or(&0);
    if most < 4 {
        return Err(Error::Model(format!(
            "{path}: no played frame has 4 markers; the body cannot be fitted"
        )));
    }
    let r = counts.iter().position(|&c| c == most).unwrap_or(0);
    let ref_pts: Vec<Point3<f64>> = frames[r].iter().flatten().copied().collect();
    let nbody = model.model.ffi().nbody as usize;
    let zeros = vec![0.0; nbody];
    let scaled = |s: f64| model.perturbed(s, &zeros, &[]);
    // Surface fit of the standing model: headings × arm poses at scale 1 (or the given one),
    // then the scale.
    let centroid = ref_pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / ref_pts.len() as f64;
    let mut best: Option<(f64, f64, Vec<f64>)> = None;
    let s0 = scale.unwrap_or(1.0);
    {
        let body = scaled(s0);
        let mut fitter = Fitter::new(&body, Vec::new());
        for h in 0..8 {
            let heading = h as f64 * std::f64::consts::FRAC_PI_4;
            for arms in [false, true] {
                let mut q = if arms {
                    body.a_pose(centroid.x, centroid.y, heading)
                } else {
                    body.zero_pose(centroid.x, centroid.y, heading)
                };
                let c = fitter.fit_surface(&mut q, &ref_pts, 30);
                if best.as_ref().is_none_or(|b| c < b.0) {
                    best = Some((c, s0, q));
                }
            }
        }
    }
    let (_, _, q_best) = best.clone().expect("at least one start");
    if scale.is_none() {
        for k in 0..13 {
            let s = 0.85 + 0.025 * k as f64;
            let body = scaled(s);
            let mut fitter = Fitter::new(&body, Vec::new());
            let mut q = q_best.clone();
            q[2] *= s / s0;
            let c = fitter.fit_surface(&mut q, &ref_pts, 15);
            if best.as_ref().is_none_or(|b| c < b.0) {
                best = Some((c, s, q));
            }
        }
    }
    let (_, s_surface, mut q_ref) = best.expect("at least one start");
    let body = scaled(s_surface);
    let mut fitter = Fitter::new(&body, Vec::new());
    fitter.fit_surface(&mut q_ref, &ref_pts, 30);
    // First attachments: a site's own place, or the nearest segment in the reference fit.
    fitter.set(&q_ref);
    let shapes = body.shapes(&fitter.data);
    let mut bodies: Vec<usize> = shapes.iter().map(|sh| sh.body).collect();
    bodies.sort_unstable();
    bodies.dedup();
    let mut attach = Vec::with_capacity(played.len());
    let mut candidates = Vec::with_capacity(played.len());
    for (k, (_, _, st)) in played.iter().enumerate() {
        match (st, frames[r][k]) {
            (Some(st), _) => {
                let b = body.model.site_bodyid()[*st] as usize;
                attach.push(Attach {
                    body: b,
                    local: Vector3::from(body.model.site_pos()[*st]),
                });
                candidates.push(vec![b]);
            }
            (None, Some(x)) => {
                let (_, b) = Fitter::nearest(&shapes, &x);
                attach.push(Attach {
                    body: b,
                    local: Attach::local_of(b, &fitter.data, &x),
                });
                candidates.push(bodies.clone());
            }
            // Not in the reference frame: placed by the refinement.
            (None, None) => {
                attach.push(Attach {
                    body: bodies[0],
                    local: Vector3::zeros(),
                });
                candidates.push(bodies.clone());
            }
        }
    }
    fitter.attach = attach;
    // Markers not placed yet take no part in the first tracking pass.
    let unplaced: Vec<bool> = played
        .iter()
        .enumerate()
        .map(|(k, p)| p.2.is_none() && frames[r][k].is_none())
        .collect();
    let masked: Vec<Vec<Option<Point3<f64>>>> = frames
        .iter()
        .map(|row| {
            row.iter()
                .zip(&unplaced)
                .map(|(p, &u)| if u { None } else { *p })
                .collect()
        })
        .collect();
    let mut poses = fitter.track(&masked, r, &q_ref);
    fitter.refine(&frames, &poses, &candidates);
    poses = fitter.track(&frames, r, &poses[r]);
    // The scale: the surface fit favours a stout body, so the scale is settled by how well
    // the body, attachments scaled along, follows the markers (every 4th frame).
    let mut s = s_surface;
    let mut attach = fitter.attach.clone();
    if scale.is_none() {
        let step = 4;
        let sub: Vec<Vec<Option<Point3<f64>>>> = frames.iter().step_by(step).cloned().collect();
        let mut best_cost = f64::INFINITY;
        for k in 0..13 {
            let sk = 0.85 + 0.025 * k as f64;
            let b = scaled(sk);
            let scaled_attach: Vec<Attach> = fitter
                .attach
                .iter()
                .map(|a| Attach {
                    body: a.body,
                    local: a.local * (sk / s_surface),
                })
                .collect();
            let mut f = Fitter::new(&b, scaled_attach);
            let mut q0 = poses[r].clone();
            q0[2] *= sk / s_surface;
            let ps = f.track(&sub, r / step, &q0);
            let cost = f.robust_cost(&sub, &ps);
            if cost < best_cost {
                best_cost = cost;
                s = sk;
                attach = f.attach.clone();
            }
        }
    }
    let body = scaled(s);
    let mut fitter = Fitter::new(&body, attach);
    let mut q0 = poses[r].clone();
    q0[2] *= s / s_surface;
    poses = fitter.track(&frames, r, &q0);
    fitter.refine(&frames, &poses, &candidates);
    poses = fitter.track(&frames, r, &poses[r]);
    // The subjects: sites for the unmapped markers on the nominal model, then the scaled body
    // with every marker where the fit put it.
    let names: Vec<String> = played.iter().map(|p| p.1.clone()).collect();
    let extra: Vec<(String, usize, Vector3<f64>)> = played
        .iter()
        .zip(&fitter.attach)
        .filter(|(p, _)| p.2.is_none())
        .map(|(p, a)| (p.1.clone(), a.body, a.local / s))
        .collect();
    let xml = with_sites(&model.xml, &model.model, &extra)?;
    let nominal = Subject::from_xml(&xml, &names)
        .map_err(|e| Error::Model(format!("{path}: the model with the file's markers: {e}")))?;
    let offsets: Vec<Vector3<f64>> = nominal
        .marker_sites
        .iter()
        .zip(&fitter.attach)
        .map(|(&st, a)| a.local - s * Vector3::from(nominal.model.site_pos()[st]))
        .collect();
    let subject = nominal.perturbed(s, &zeros, &offsets);
    let mut data = subject.data();
    let mut markers = Vec::with_capacity(n);
    let mut seen = Vec::with_capacity(n);
    for (row, q) in frames.iter().zip(&poses) {
        subject.set_pose(&mut data, q);
        let fitted = subject.markers(&data);
        markers.push(row.iter().zip(&fitted).map(|(p, f)| p.unwrap_or(*f)).collect());
        seen.push(row.iter().map(Option::is_some).collect());
    }
    Ok(C3dPlayback {
        subject,
        nominal,
        poses,
        markers,
        seen,
        labels: played.iter().map(|p| file.labels[p.0].clone()).collect(),
        scale: s,
        placement,
    })
}

/// `xml` with a `<site name=… pos=…/>` added as the first child of each named body.
fn with_sites(xml: &str, model: &MjModel, sites: &[(String, usize, Vector3<f64>)]) -> Result<String> {
    let doc = roxmltree::Document::parse(xml).map_err(|e| Error::Model(format!("the model's MJCF: {e}")))?;
    // Insertion points (byte offset after each body's opening tag) with the text to insert.
    let mut inserts: Vec<(usize, String)> = Vec::new();
    for (name, body, local) in sites {
        let body_name = model
            .id_to_name(MjtObjBase::mjOBJ_BODY, *body)
            .ok_or_else(|| Error::Model(format!("marker `{name}`: its body has no name in the model")))?;
        let node = doc
            .descendants()
            .find(|n| n.has_tag_name("body") && n.attribute("name") == Some(body_name))
            .ok_or_else(|| Error::Model(format!("marker `{name}`: body `{body_name}` not found in the MJCF")))?;
        let start = node.range().start;
        let open_end = xml[start..]
            .find('>')
            .map(|i| start + i + 1)
            .ok_or_else(|| Error::Model("the model's MJCF: unterminated tag".into()))?;
        if xml[..open_end].ends_with("/>") {
            return Err(Error::Model(format!("body `{body_name}` is empty in the MJCF")));
        }
        let esc = name.replace('&', "&amp;").replace('"', "&quot;").replace('<', "&lt;");
        inserts.push((
            open_end,
            format!(
                "\n<site name=\"{esc}\" pos=\"{:.6} {:.6} {:.6}\"/>",
                local.x, local.y, local.z
            ),
        ));
    }
    inserts.sort_by_key(|i| i.0);
    let mut out = String::with_capacity(xml.len() + 64 * inserts.len());
    let mut at = 0;
    for (pos, text) in inserts {
        out.push_str(&xml[at..pos]);
        out.push_str(&text);
        at = pos;
    }
    out.push_str(&xml[at..]);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotations_are_proper_and_put_up_on_z() {
        for a in 0..3 {
            for s in [1i8, -1] {
                let r = Placement::rotation_for((a, s));
                assert!((r.determinant() - 1.0).abs() < 1e-12);
                assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-12);
                let mut u = Vector3::zeros();
                u[a] = s as f64;
                assert!((r * u - Vector3::z()).norm() < 1e-12, "{a} {s}");
            }
        }
    }

    #[test]
    fn up_parses_names_and_signs() {
        let p = |s: &str| UpAxis::try_from(s.to_string());
        assert_eq!(p("y").unwrap(), UpAxis::Axis(1, 1));
        assert_eq!(p("-z").unwrap(), UpAxis::Axis(2, -1));
        assert_eq!(p("+x").unwrap(), UpAxis::Axis(0, 1));
        assert_eq!(p("auto").unwrap(), UpAxis::Auto);
        assert!(p("w").unwrap_err().contains("\"auto\""));
        assert!(p("-auto").is_err());
    }

    #[test]
    fn resampling_interpolates_and_drops_half_seen_pairs() {
        let f = |x: f64| Some(Point3::new(x, 0.0, 0.0));
        let file = vec![vec![f(0.0), f(1.0)], vec![f(10.0), None], vec![f(20.0), f(3.0)]];
        // File at 10 Hz, scene at 40 Hz: times 0, 0.025, 0.05, … .
        let out = resample(&file, 10.0, 0.0, 40.0, 9);
        assert_eq!(out[0], vec![f(0.0), f(1.0)]);
        assert!((out[1][0].unwrap().x - 2.5).abs() < 1e-12);
        assert_eq!(out[1][1], None);
        assert_eq!(out[4], vec![f(10.0), None]);
        assert!((out[6][0].unwrap().x - 15.0).abs() < 1e-12);
        assert_eq!(out[8], vec![f(20.0), f(3.0)]);
    }
}
