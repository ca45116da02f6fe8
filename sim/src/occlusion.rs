//! Marker occlusion: which markers each camera can see in a frame.
//!
//! A marker is visible from a camera when it projects in front of the camera and inside its
//! image, and the segment from the marker to the camera centre passes through none of the
//! body's shapes. The segment starts [`RAY_TNEAR`] (2 mm) along the ray, so a marker is not
//! hidden by the skin it sits on, but a ray that goes back through its own body part is. Results are row-major, marker × camera:
//! `visible[m * cameras.len() + c]`.
//!
//! Two implementations of the same rule:
//!
//! - [`Occluder`] casts Embree occlusion rays against the body: capsules as round linear
//!   curves, spheres as sphere points, ellipsoids as an instanced triangle mesh of the unit
//!   sphere. It owns its device and scene; per frame, [`Occluder::update`] moves the geometry
//!   and recommits, then [`Occluder::visibility`] answers all rays.
//! - [`analytic_visibility`] tests each segment exactly against each shape with
//!   [`Shape::clearance`] after bounding-sphere culling: the reference the Embree path is
//!   cross-checked against, and a fallback that needs no Embree.
//!
//! They can disagree only on rays that graze a surface: Embree works in `f32`, and the
//! ellipsoid mesh lies inside the true surface by at most [`MAX_CHORD_ERROR`].
//!
//! # Embree pitfalls worked around here
//!
//! - **Capsules lose their caps when segments look connected.** Without a flags buffer,
//!   Embree takes linear-curve segment `i + 1` as the continuation of segment `i` when its
//!   first index is `index[i] + 1`, and drops the round cap between them. Each capsule gets
//!   its own two vertices and the index buffer is `0, 2, 4, …`, so no segment has neighbours.
//! - **Packet queries need over-aligned masks.** `rtcOccluded8` loads the valid mask with an
//!   aligned 256-bit load and segfaults when the mask is only 16-byte aligned, which is all
//!   the crate's `ValidMaskN` guarantees (checked: 16 crashes, 32 works). Mask and rays live
//!   in one 64-byte-aligned struct, enough for `rtcOccluded16` too.
//! - **A marker must not be hidden by the skin under it.** Rays start at `tnear` = 2 mm (the
//!   analytic segment likewise), so a marker on or just above its surface — placement
//!   perturbations can bring one within millimetres, and `f32` rounding makes a ray leaving a
//!   surface hit it again — still sees the cameras on its side.
//! - **A fine ellipsoid mesh would be expensive to rebuild every frame.** The mesh of the
//!   unit sphere is built and committed once as its own scene; each ellipsoid is an instance
//!   of it whose affine transform `[R·diag(radii) | centre]` is all that changes per frame.
//!   Embree keeps the ray parameter `t` through instance transforms, so `tnear` and `tfar`
//!   mean the same distances inside the instance.
//! - **Worker threads.** The device is created with `threads=1`: the simulator gives each of
//!   its own worker threads an occluder, and an Embree pool per device would oversubscribe the
//!   cores. (On a 2-core machine the commit of this small scene, ~5 µs, cost the same with
//!   Embree's default pool.) The per-frame scene is `DYNAMIC` with `LOW` build quality.
//! - **Device creation changes the calling thread's float mode.** The crate sets the
//!   flush-to-zero and denormals-are-zero bits of MXCSR (Embree's performance advice), so
//!   `f64` subnormals are flushed on a thread that has built an [`Occluder`].
//!
//! Packets of one marker's rays to up to eight cameras measured about a quarter faster than
//! single rays (see `sim/benches/occlusion.rs`), so they are the default ([`QueryMode`]);
//! camera-major packets, 16-ray packets, ray streams and coherent-ray hints were no faster.
use embree3::{
    BufferUsage, BuildQuality, Config, Device, Format, Geometry, GeometryKind, IntersectContext, Ray, Ray8, Scene,
    SceneFlags, ValidMask, ValidMaskN,
};
use nalgebra::{Point3, Vector3};
use std::collections::HashMap;
use trellis_model::camera::Camera;
use trellis_model::shapes::{Shape, ShapeKind};

/// Where each ray starts along its direction from the marker (m).
pub const RAY_TNEAR: f64 = 0.002;

/// Largest distance (m) by which the ellipsoid mesh may lie inside the true surface.
pub const MAX_CHORD_ERROR: f64 = 0.0004;

/// Finest unit-sphere subdivision used for ellipsoids (20·4⁶ triangles).
const MAX_SUBDIVISION: u32 = 6;

/// Errors from building an [`Occluder`].
#[derive(Debug, thiserror::Error)]
pub enum OcclusionError {
    #[error("could not create the Embree device: {0}")]
    Device(embree3::Error),
    #[error("could not create the Embree {what}: {code}")]
    Embree { what: &'static str, code: embree3::Error },
}

/// True when `p` projects in front of the camera and inside its image.
pub fn in_view(camera: &Camera, p: &Point3<f64>) -> bool {
    camera.project(p).is_some_and(|uv| camera.in_image(&uv))
}

/// The occlusion segment for a marker and a camera centre: from `RAY_TNEAR` along the ray to
/// the centre, or `None` when the marker is within `RAY_TNEAR` of the centre (then nothing
/// can lie between them).
pub fn occlusion_segment(marker: &Point3<f64>, centre: &Point3<f64>) -> Option<(Point3<f64>, Point3<f64>)> {
    let d = centre - marker;
    let dist = d.norm();
    (dist > RAY_TNEAR).then(|| (marker + d * (RAY_TNEAR / dist), *centre))
}

/// True when the segment from `marker` (plus `RAY_TNEAR`) to `centre` enters any shape: the
/// exact test ([`Shape::clearance`] < 0), with bounding-sphere culling.
pub fn analytic_blocked(shapes: &[Shape], marker: &Point3<f64>, centre: &Point3<f64>) -> bool {
    BoundingSpheres::new(shapes).blocked(shapes, marker, centre)
}

/// Visibility of every marker from every camera by the exact analytic test, row-major
/// `visible[m * cameras.len() + c]`.
pub fn analytic_visibility(shapes: &[Shape], markers: &[Point3<f64>], cameras: &[Camera]) -> Vec<bool> {
    let mut out = Vec::new();
    analytic_visibility_into(shapes, markers, cameras, &mut out);
    out
}

/// [`analytic_visibility`] into a reused buffer (resized to `markers.len() * cameras.len()`).
pub fn analytic_visibility_into(shapes: &[Shape], markers: &[Point3<f64>], cameras: &[Camera], out: &mut Vec<bool>) {
    out.clear();
    let bounds = BoundingSpheres::new(shapes);
    let centres: Vec<Point3<f64>> = cameras.iter().map(Camera::centre).collect();
    for p in markers {
        for (cam, centre) in cameras.iter().zip(&centres) {
            out.push(in_view(cam, p) && !bounds.blocked(shapes, p, centre));
        }
    }
}

/// Lanes of the bounding-sphere cull.
const LANES: usize = 8;

/// The shapes' bounding spheres, structure-of-arrays and padded to whole `LANES` with spheres
/// nothing can enter, so that the cull runs in fixed-width chunks without bounds checks.
struct BoundingSpheres {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    r2: Vec<f64>,
}

impl BoundingSpheres {
    fn new(shapes: &[Shape]) -> BoundingSpheres {
        let n = shapes.len().div_ceil(LANES) * LANES;
        let pad = |v: Vec<f64>, with: f64| {
            let mut v = v;
            v.resize(n, with);
            v
        };
        BoundingSpheres {
            x: pad(shapes.iter().map(|s| s.centre.x).collect(), 0.0),
            y: pad(shapes.iter().map(|s| s.centre.y).collect(), 0.0),
            z: pad(shapes.iter().map(|s| s.centre.z).collect(), 0.0),
            r2: pad(shapes.iter().map(|s| s.bounding_radius().powi(2)).collect(), -1.0),
        }
    }

    /// The analytic test of one marker-camera segment.
    fn blocked(&self, shapes: &[Shape], marker: &Point3<f64>, centre: &Point3<f64>) -> bool {
        let Some((a, b)) = occlusion_segment(marker, centre) else {
            return false;
        };
        let e = b - a;
        let inv_ee = 1.0 / e.norm_squared();
        let chunks = self.x.chunks_exact(LANES).zip(self.y.chunks_exact(LANES));
        let chunks = chunks.zip(self.z.chunks_exact(LANES).zip(self.r2.chunks_exact(LANES)));
        for (chunk, ((x, y), (z, r2))) in chunks.enumerate() {
            // Squared distance from each bounding-sphere centre to the segment.
            let mut near = [false; LANES];
            for i in 0..LANES {
                let (wx, wy, wz) = (x[i] - a.x, y[i] - a.y, z[i] - a.z);
                let t = ((wx * e.x + wy * e.y + wz * e.z) * inv_ee).clamp(0.0, 1.0);
                let (dx, dy, dz) = (wx - e.x * t, wy - e.y * t, wz - e.z * t);
                near[i] = dx * dx + dy * dy + dz * dz < r2[i];
            }
            // Only a segment that enters the bounding sphere can enter the shape.
            for (i, _) in near.iter().enumerate().filter(|(_, &n)| n) {
                if shapes[chunk * LANES + i].clearance(&a, &b) < 0.0 {
                    return true;
                }
            }
        }
        false
    }
}

/// How [`Occluder::visibility`] hands rays to Embree. Both give the same answers; they
/// differ only in speed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum QueryMode {
    /// Packets of up to eight rays in marker-major order (one marker's rays to several
    /// cameras share an origin) through `rtcOccluded8`: the faster here.
    #[default]
    Packet8,
    /// One `rtcOccluded1` per ray.
    Single,
}

/// Which Embree primitive carries a shape.
#[derive(Clone, Copy, Debug)]
enum Slot {
    /// Segment `k` of the curve geometry (vertices `2k`, `2k + 1`).
    Capsule(usize),
    /// Point `k` of the sphere-point geometry.
    Sphere(usize),
    /// The instance geometry with this id.
    Ellipsoid(u32),
}

/// The body's shapes as Embree geometry attached to a scene: capsules as one round-linear-curve
/// geometry, spheres as one sphere-point geometry, ellipsoids as instances of unit-sphere
/// meshes. Shared by the [`Occluder`] and the renderer ([`crate::render::Renderer`]), each of
/// which owns its scene and adds what else it needs (the renderer: the markers).
pub(crate) struct BodyGeometry {
    /// Unit-sphere mesh scenes by subdivision level, instanced by the ellipsoids. Whoever
    /// owns this must drop the scene that instances them first.
    prototypes: Vec<(u32, Scene<'static>)>,
    /// Discriminant of every template shape, to check the shapes given to `update`.
    kinds: Vec<std::mem::Discriminant<ShapeKind>>,
    slots: Vec<Slot>,
    curves: Option<u32>,
    points: Option<u32>,
    /// Shape index of curve segment `k`, of sphere point `k`, and of each instance geometry id.
    capsule_shapes: Vec<usize>,
    sphere_shapes: Vec<usize>,
    ellipsoid_shapes: Vec<(u32, usize)>,
}

impl BodyGeometry {
    /// Attaches geometry for shapes like `template` to `scene` (not committed).
    pub(crate) fn attach(
        device: &Device,
        scene: &mut Scene<'static>,
        template: &[Shape],
    ) -> Result<BodyGeometry, OcclusionError> {
        let err = |what| move |code| OcclusionError::Embree { what, code };
        let mut slots = Vec::with_capacity(template.len());
        let (mut capsule_shapes, mut sphere_shapes) = (Vec::new(), Vec::new());
        for (i, s) in template.iter().enumerate() {
            slots.push(match s.kind {
                ShapeKind::Capsule { .. } => {
                    capsule_shapes.push(i);
                    Slot::Capsule(capsule_shapes.len() - 1)
                }
                ShapeKind::Sphere { .. } => {
                    sphere_shapes.push(i);
                    Slot::Sphere(sphere_shapes.len() - 1)
                }
                // The geometry id is filled in below.
                ShapeKind::Ellipsoid { .. } => Slot::Ellipsoid(u32::MAX),
            });
        }
        let (n_caps, n_spheres) = (capsule_shapes.len(), sphere_shapes.len());

        let mut curves = None;
        if n_caps > 0 {
            let mut g = device
                .create_geometry(GeometryKind::ROUND_LINEAR_CURVE)
                .map_err(err("curve geometry"))?;
            {
                let mut v = g
                    .set_new_buffer::<[f32; 4]>(BufferUsage::VERTEX, 0, Format::FLOAT4, 16, 2 * n_caps)
                    .map_err(err("curve vertex buffer"))?;
                write_capsules(template, &slots, &mut v);
            }
            {
                let mut idx = g
                    .set_new_buffer::<u32>(BufferUsage::INDEX, 0, Format::UINT, 4, n_caps)
                    .map_err(err("curve index buffer"))?;
                // 0, 2, 4, …: no segment continues another, so every capsule keeps both caps.
                for (k, i) in idx.iter_mut().enumerate() {
                    *i = 2 * k as u32;
                }
            }
            curves = Some(scene.attach_geometry(&g.commit()));
        }

        let mut points = None;
        if n_spheres > 0 {
            let mut g = device
                .create_geometry(GeometryKind::SPHERE_POINT)
                .map_err(err("sphere geometry"))?;
            {
                let mut v = g
                    .set_new_buffer::<[f32; 4]>(BufferUsage::VERTEX, 0, Format::FLOAT4, 16, n_spheres)
                    .map_err(err("sphere vertex buffer"))?;
                write_spheres(template, &slots, &mut v);
            }
            points = Some(scene.attach_geometry(&g.commit()));
        }

        let mut prototypes: Vec<(u32, Scene<'static>)> = Vec::new();
        let mut ellipsoid_shapes = Vec::new();
        let mut deviation = HashMap::new();
        for (i, (s, slot)) in template.iter().zip(slots.iter_mut()).enumerate() {
            let ShapeKind::Ellipsoid { radii } = s.kind else {
                continue;
            };
            let level = subdivision_for(radii.max(), &mut deviation);
            let proto = match prototypes.iter().position(|(l, _)| *l == level) {
                Some(k) => &prototypes[k].1,
                None => {
                    prototypes.push((level, unit_sphere_scene(device, level)?));
                    &prototypes[prototypes.len() - 1].1
                }
            };
            let mut g = device
                .create_geometry(GeometryKind::INSTANCE)
                .map_err(err("ellipsoid instance"))?;
            g.set_instanced_scene(proto);
            g.set_transform(0, &ellipsoid_transform(s));
            let id = scene.attach_geometry(&g.commit());
            *slot = Slot::Ellipsoid(id);
            ellipsoid_shapes.push((id, i));
        }

        Ok(BodyGeometry {
            prototypes,
            kinds: template.iter().map(|s| std::mem::discriminant(&s.kind)).collect(),
            slots,
            curves,
            points,
            capsule_shapes,
            sphere_shapes,
            ellipsoid_shapes,
        })
    }

    /// Moves the geometry in `scene` to `shapes` (the caller commits the scene).
    ///
    /// # Panics
    ///
    /// If `shapes` does not have the kinds of the template, in order (sizes may differ).
    pub(crate) fn update(&self, scene: &mut Scene<'static>, shapes: &[Shape]) {
        assert!(
            shapes.len() == self.kinds.len()
                && shapes
                    .iter()
                    .zip(&self.kinds)
                    .all(|(s, k)| std::mem::discriminant(&s.kind) == *k),
            "update: the shapes differ in number or kind from the template the Embree scene was built from"
        );
        let slots = &self.slots;
        let layout = "the occluder's own vertex buffer has the layout it was created with";
        if let Some(id) = self.curves {
            scene
                .with_geometry_buffer_mut::<[f32; 4], _>(id, BufferUsage::VERTEX, 0, |v| {
                    write_capsules(shapes, slots, v)
                })
                .expect(layout);
            scene.update_geometry_buffer(id, BufferUsage::VERTEX, 0);
            scene.commit_geometry(id);
        }
        if let Some(id) = self.points {
            scene
                .with_geometry_buffer_mut::<[f32; 4], _>(id, BufferUsage::VERTEX, 0, |v| {
                    write_spheres(shapes, slots, v)
                })
                .expect(layout);
            scene.update_geometry_buffer(id, BufferUsage::VERTEX, 0);
            scene.commit_geometry(id);
        }
        for (s, slot) in shapes.iter().zip(slots) {
            if let Slot::Ellipsoid(id) = *slot {
                scene.set_geometry_transform(id, 0, &ellipsoid_transform(s));
                scene.commit_geometry(id);
            }
        }
    }

    /// The index of the shape a ray hit, from the hit's geometry, primitive and first
    /// instance ids; `None` when the hit is not on the body.
    pub(crate) fn shape_of_hit(&self, geom_id: u32, prim_id: u32, inst_id: u32) -> Option<usize> {
        if inst_id != embree3::INVALID_ID {
            return self
                .ellipsoid_shapes
                .iter()
                .find(|(id, _)| *id == inst_id)
                .map(|&(_, s)| s);
        }
        if Some(geom_id) == self.curves {
            return self.capsule_shapes.get(prim_id as usize).copied();
        }
        if Some(geom_id) == self.points {
            return self.sphere_shapes.get(prim_id as usize).copied();
        }
        None
    }

    /// Number of triangles in the meshes that stand for ellipsoids (one per level used).
    pub(crate) fn mesh_triangles(&self) -> usize {
        self.prototypes.iter().map(|(l, _)| 20 << (2 * l)).sum()
    }
}

/// A value on a 64-byte boundary.
#[repr(C, align(64))]
pub(crate) struct Aligned64<T>(pub(crate) T);

/// Eight rays and their valid mask, aligned for `rtcOccluded8` (see the module notes).
struct Packet8 {
    rays: Aligned64<Ray8>,
    valid: Aligned64<ValidMaskN<8>>,
    /// Output index of each lane.
    index: [usize; 8],
    len: usize,
}

/// Embree occlusion for one body: a device, a scene holding the body's shapes, and reused
/// buffers. Build it once from the subject's shapes in any pose, then per frame call
/// [`Occluder::update`] with the posed shapes and [`Occluder::visibility`].
///
/// One occluder serves one thread; give each worker its own.
pub struct Occluder {
    // Field order is drop order: the scene before the prototypes it instances (in `body`).
    // (Each scene holds a reference to the device.)
    scene: Scene<'static>,
    body: BodyGeometry,
    ctx: IntersectContext,
    mode: QueryMode,
    centres: Vec<Point3<f64>>,
    packet: Box<Packet8>,
}

/// An Embree device for one worker thread: `threads=1` (see the module notes).
pub(crate) fn worker_device() -> Result<Device, OcclusionError> {
    Device::with_config(Config {
        threads: 1,
        ..Config::default()
    })
    .map_err(OcclusionError::Device)
}

impl Occluder {
    /// Builds the Embree scene for shapes like `shapes_template` (the subject's shapes in any
    /// pose). Later frames must pass shapes of the same kinds in the same order.
    pub fn new(shapes_template: &[Shape]) -> Result<Occluder, OcclusionError> {
        let device = worker_device()?;
        let mut scene = device
            .create_scene()
            .map_err(|code| OcclusionError::Embree { what: "scene", code })?;
        // Rebuilt every frame: the cheapest build of a dynamic scene.
        scene.set_build_quality(BuildQuality::LOW);
        scene.set_flags(SceneFlags::DYNAMIC);
        let body = BodyGeometry::attach(&device, &mut scene, shapes_template)?;
        scene.commit();

        Ok(Occluder {
            scene,
            body,
            ctx: IntersectContext::incoherent(),
            mode: QueryMode::default(),
            centres: Vec::new(),
            packet: Box::new(Packet8 {
                rays: Aligned64(Ray8::empty()),
                valid: Aligned64(ValidMaskN::new([ValidMask::Invalid; 8])),
                index: [0; 8],
                len: 0,
            }),
        })
    }

    /// Moves the geometry to `shapes` and recommits the scene.
    ///
    /// # Panics
    ///
    /// If `shapes` does not have the kinds of the template, in order (sizes may differ).
    pub fn update(&mut self, shapes: &[Shape]) {
        self.body.update(&mut self.scene, shapes);
        self.scene.commit();
    }
    /// Visibility of every marker from every camera against the shapes of the last
    /// [`Occluder::update`], row-major `visible[m * cameras.len() + c]`.
    pub fn visibility(&mut self, markers: &[Point3<f64>], cameras: &[Camera]) -> Vec<bool> {
        let mut out = Vec::new();
        self.visibility_into(markers, cameras, &mut out);
        out
    }

    /// [`Occluder::visibility`] into a reused buffer (resized to `markers.len() * cameras.len()`).
    pub fn visibility_into(&mut self, markers: &[Point3<f64>], cameras: &[Camera], out: &mut Vec<bool>) {
        let nc = cameras.len();
        out.clear();
        out.resize(markers.len() * nc, false);
        self.centres.clear();
        self.centres.extend(cameras.iter().map(Camera::centre));
        match self.mode {
            QueryMode::Packet8 => {
                for (m, p) in markers.iter().enumerate() {
                    for (c, cam) in cameras.iter().enumerate() {
                        if !in_view(cam, p) {
                            continue;
                        }
                        match ray_to(p, &self.centres[c]) {
                            Some(ray) => self.push_ray(ray, m * nc + c, out),
                            None => out[m * nc + c] = true,
                        }
                    }
                }
                self.flush_packet(out);
            }
            QueryMode::Single => {
                for (m, p) in markers.iter().enumerate() {
                    for (c, cam) in cameras.iter().enumerate() {
                        out[m * nc + c] = in_view(cam, p) && !self.blocked(p, &self.centres[c]);
                    }
                }
            }
        }
    }

    /// Number of triangles in the meshes that stand for ellipsoids (one per level used).
    pub fn mesh_triangles(&self) -> usize {
        self.body.mesh_triangles()
    }

    /// Selects single rays or eight-ray packets (the results are the same).
    pub fn set_query_mode(&mut self, mode: QueryMode) {
        self.mode = mode;
    }

    /// One occlusion ray from `marker` to `centre`.
    fn blocked(&self, marker: &Point3<f64>, centre: &Point3<f64>) -> bool {
        match ray_to(marker, centre) {
            Some(mut ray) => {
                // `occluded` only reads the context's flags and filter; a copy keeps `&self`.
                let mut ctx = self.ctx;
                self.scene.occluded(&mut ctx, &mut ray)
            }
            None => false,
        }
    }

    fn push_ray(&mut self, ray: Ray, index: usize, out: &mut [bool]) {
        let p = &mut *self.packet;
        let (i, rays) = (p.len, &mut p.rays.0);
        rays.org_x[i] = ray.org_x;
        rays.org_y[i] = ray.org_y;
        rays.org_z[i] = ray.org_z;
        rays.dir_x[i] = ray.dir_x;
        rays.dir_y[i] = ray.dir_y;
        rays.dir_z[i] = ray.dir_z;
        rays.tnear[i] = ray.tnear;
        rays.tfar[i] = ray.tfar;
        p.valid.0.lanes_mut()[i] = ValidMask::Valid;
        p.index[i] = index;
        p.len += 1;
        if p.len == 8 {
            self.flush_packet(out);
        }
    }

    fn flush_packet(&mut self, out: &mut [bool]) {
        let p = &mut *self.packet;
        if p.len == 0 {
            return;
        }
        self.scene.occluded8(&mut self.ctx, &mut p.rays.0, &p.valid.0);
        for i in 0..p.len {
            // Embree sets tfar to -inf on a hit.
            out[p.index[i]] = p.rays.0.tfar[i] != f32::NEG_INFINITY;
        }
        *p.valid.0.lanes_mut() = [ValidMask::Invalid; 8];
        p.len = 0;
    }
}

/// The Embree ray from a marker to a camera centre, `None` when they are within `RAY_TNEAR`.
fn ray_to(marker: &Point3<f64>, centre: &Point3<f64>) -> Option<Ray> {
    let d = centre - marker;
    let dist = d.norm();
    if dist <= RAY_TNEAR {
        return None;
    }
    let u = d / dist;
    Some(Ray::segment(
        [marker.x as f32, marker.y as f32, marker.z as f32],
        [u.x as f32, u.y as f32, u.z as f32],
        RAY_TNEAR as f32,
        dist as f32,
    ))
}

fn vertex(p: &Point3<f64>, r: f64) -> [f32; 4] {
    [p.x as f32, p.y as f32, p.z as f32, r as f32]
}

fn write_capsules(shapes: &[Shape], slots: &[Slot], v: &mut [[f32; 4]]) {
    for (s, slot) in shapes.iter().zip(slots) {
        if let (Slot::Capsule(k), ShapeKind::Capsule { radius, .. }) = (*slot, s.kind) {
            let (a, b) = s.axis();
            v[2 * k] = vertex(&a, radius);
            v[2 * k + 1] = vertex(&b, radius);
        }
    }
}

fn write_spheres(shapes: &[Shape], slots: &[Slot], v: &mut [[f32; 4]]) {
    for (s, slot) in shapes.iter().zip(slots) {
        if let (Slot::Sphere(k), ShapeKind::Sphere { radius }) = (*slot, s.kind) {
            v[k] = vertex(&s.centre, radius);
        }
    }
}

/// Column-major 4×4 affine map from the unit sphere to the ellipsoid: `[R·diag(radii) | c]`.
fn ellipsoid_transform(s: &Shape) -> [f32; 16] {
    let radii = match s.kind {
        ShapeKind::Ellipsoid { radii } => radii,
        _ => Vector3::repeat(1.0),
    };
    let mut m = [0f32; 16];
    for j in 0..3 {
        for i in 0..3 {
            m[4 * j + i] = (s.rotation[(i, j)] * radii[j]) as f32;
        }
    }
    m[12] = s.centre.x as f32;
    m[13] = s.centre.y as f32;
    m[14] = s.centre.z as f32;
    m[15] = 1.0;
    m
}

/// The coarsest subdivision whose mesh lies within `MAX_CHORD_ERROR` of an ellipsoid whose
/// largest radius is `r_max` (the affine map stretches unit-sphere deviations by at most
/// `r_max`). `cache` holds the unit-sphere deviation per level.
fn subdivision_for(r_max: f64, cache: &mut HashMap<u32, f64>) -> u32 {
    (0..=MAX_SUBDIVISION)
        .find(|&level| {
            let dev = *cache.entry(level).or_insert_with(|| {
                let (v, t) = icosphere(level);
                max_chord_deviation(&v, &t)
            });
            r_max * dev <= MAX_CHORD_ERROR
        })
        .unwrap_or(MAX_SUBDIVISION)
}

/// A committed scene holding the unit icosphere of `level`.
fn unit_sphere_scene(device: &Device, level: u32) -> Result<Scene<'static>, OcclusionError> {
    let err = |what| move |code| OcclusionError::Embree { what, code };
    let (verts, tris) = icosphere(level);
    let mut g = device
        .create_geometry(GeometryKind::TRIANGLE)
        .map_err(err("ellipsoid mesh"))?;
    {
        let mut v = g
            .set_new_buffer::<[f32; 3]>(BufferUsage::VERTEX, 0, Format::FLOAT3, 12, verts.len())
            .map_err(err("ellipsoid vertex buffer"))?;
        for (dst, p) in v.iter_mut().zip(&verts) {
            *dst = [p.x as f32, p.y as f32, p.z as f32];
        }
    }
    {
        let mut idx = g
            .set_new_buffer::<[u32; 3]>(BufferUsage::INDEX, 0, Format::UINT3, 12, tris.len())
            .map_err(err("ellipsoid index buffer"))?;
        idx.copy_from_slice(&tris);
    }
    let geometry: Geometry<'static> = g.commit();
    let mut scene = device.create_scene().map_err(err("ellipsoid scene"))?;
    scene.set_build_quality(BuildQuality::HIGH);
    scene.attach_geometry(&geometry);
    scene.commit();
    Ok(scene)
}

/// The icosahedron subdivided `level` times (each triangle into four), vertices projected to
/// the unit sphere; triangles wind counter-clockwise seen from outside.
pub(crate) fn icosphere(level: u32) -> (Vec<Vector3<f64>>, Vec<[u32; 3]>) {
    let phi = (1.0 + 5f64.sqrt()) / 2.0;
    let mut verts: Vec<Vector3<f64>> = [
        (-1.0, phi, 0.0),
        (1.0, phi, 0.0),
        (-1.0, -phi, 0.0),
        (1.0, -phi, 0.0),
        (0.0, -1.0, phi),
        (0.0, 1.0, phi),
        (0.0, -1.0, -phi),
        (0.0, 1.0, -phi),
        (phi, 0.0, -1.0),
        (phi, 0.0, 1.0),
        (-phi, 0.0, -1.0),
        (-phi, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vector3::new(x, y, z).normalize())
    .collect();
    let mut tris: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32, verts: &mut Vec<Vector3<f64>>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                verts.push((verts[a as usize] + verts[b as usize]).normalize());
                (verts.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(tris.len() * 4);
        for &[a, b, c] in &tris {
            let ab = midpoint(a, b, &mut verts);
            let bc = midpoint(b, c, &mut verts);
            let ca = midpoint(c, a, &mut verts);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        tris = next;
    }
    (verts, tris)
}

/// An upper bound on how far a mesh with vertices on the unit sphere lies inside it: per
/// triangle, one minus the distance of its plane from the centre.
pub(crate) fn max_chord_deviation(verts: &[Vector3<f64>], tris: &[[u32; 3]]) -> f64 {
    tris.iter()
        .map(|&[a, b, c]| {
            let (a, b, c) = (verts[a as usize], verts[b as usize], verts[c as usize]);
            let n = (b - a).cross(&(c - a)).normalize();
            1.0 - n.dot(&a).abs()
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    fn capsule(centre: Point3<f64>, radius: f64, half_length: f64) -> Shape {
        Shape {
            kind: ShapeKind::Capsule { radius, half_length },
            body: 0,
            centre,
            rotation: Matrix3::identity(),
        }
    }

    fn occluded(occ: &Occluder, a: Point3<f64>, b: Point3<f64>) -> bool {
        occ.blocked(&a, &b)
    }

    #[test]
    fn icosphere_is_closed_and_fine_enough() {
        let (v, t) = icosphere(3);
        assert_eq!(t.len(), 20 * 64);
        // Euler characteristic of a closed sphere: V - E + F = 2, E = 3F/2.
        assert_eq!(v.len() as i64 - (3 * t.len() / 2) as i64 + t.len() as i64, 2);
        let mut cache = HashMap::new();
        // The humanoid's chest (largest radius 0.17 m) needs level 4.
        let level = subdivision_for(0.17, &mut cache);
        assert!(0.17 * cache[&level] <= MAX_CHORD_ERROR);
        assert_eq!(level, 4);
        // Outward winding: every face normal points away from the centre.
        for &[a, b, c] in &t {
            let (a, b, c) = (v[a as usize], v[b as usize], v[c as usize]);
            assert!((b - a).cross(&(c - a)).dot(&(a + b + c)) > 0.0);
        }
    }

    #[test]
    fn capsules_keep_both_caps() {
        // Two capsules along z, one after the other: if Embree joined them, the caps between
        // them (and at the ends) would be missing.
        let shapes = [
            capsule(Point3::new(0.0, 0.0, 0.0), 0.05, 0.2),
            capsule(Point3::new(1.0, 0.0, 0.0), 0.05, 0.2),
        ];
        let occ = Occluder::new(&shapes).unwrap();
        for x in [0.0, 1.0] {
            // Through the top cap (z in (0.2, 0.25)), the bottom cap, and just above.
            assert!(occluded(&occ, Point3::new(x, -1.0, 0.24), Point3::new(x, 1.0, 0.24)));
            assert!(occluded(&occ, Point3::new(x, -1.0, -0.24), Point3::new(x, 1.0, -0.24)));
            assert!(!occluded(&occ, Point3::new(x, -1.0, 0.26), Point3::new(x, 1.0, 0.26)));
            // Along the axis from far above: hits the cap.
            assert!(occluded(&occ, Point3::new(x, 0.0, 1.0), Point3::new(x, 0.0, -1.0)));
        }
    }

    #[test]
    fn rays_starting_inside_a_shape_are_blocked() {
        let ellipsoid = Shape {
            kind: ShapeKind::Ellipsoid {
                radii: Vector3::new(0.1, 0.2, 0.3),
            },
            body: 0,
            centre: Point3::new(0.0, 3.0, 0.0),
            rotation: Matrix3::identity(),
        };
        let sphere = Shape {
            kind: ShapeKind::Sphere { radius: 0.1 },
            body: 0,
            centre: Point3::new(0.0, 6.0, 0.0),
            rotation: Matrix3::identity(),
        };
        let shapes = [capsule(Point3::origin(), 0.1, 0.3), ellipsoid, sphere];
        let occ = Occluder::new(&shapes).unwrap();
        for s in &shapes {
            let inside = s.centre + Vector3::new(0.02, 0.01, 0.05);
            let far = s.centre + Vector3::new(2.0, 0.5, 0.3);
            assert!(occluded(&occ, inside, far), "{:?}", s.kind);
            assert!(analytic_blocked(&shapes, &inside, &far));
        }
    }

    #[test]
    fn update_moves_every_kind() {
        let mut shapes = vec![
            capsule(Point3::origin(), 0.1, 0.3),
            Shape {
                kind: ShapeKind::Sphere { radius: 0.1 },
                body: 0,
                centre: Point3::new(0.0, 1.0, 0.0),
                rotation: Matrix3::identity(),
            },
            Shape {
                kind: ShapeKind::Ellipsoid {
                    radii: Vector3::new(0.1, 0.2, 0.3),
                },
                body: 0,
                centre: Point3::new(0.0, 2.0, 0.0),
                rotation: Matrix3::identity(),
            },
        ];
        let mut occ = Occluder::new(&shapes).unwrap();
        let ray = |occ: &Occluder, y: f64, z: f64| occluded(occ, Point3::new(-1.0, y, z), Point3::new(1.0, y, z));
        assert!(ray(&occ, 0.0, 0.0) && ray(&occ, 1.0, 0.0) && ray(&occ, 2.0, 0.0));
        for s in &mut shapes {
            s.centre.z += 5.0;
        }
        // Turn the ellipsoid so its long axis lies along y.
        shapes[2].rotation =
            *nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2).matrix();
        occ.update(&shapes);
        assert!(!ray(&occ, 0.0, 0.0) && !ray(&occ, 1.0, 0.0) && !ray(&occ, 2.0, 0.0));
        assert!(ray(&occ, 0.0, 5.0) && ray(&occ, 1.0, 5.0) && ray(&occ, 2.0, 5.0));
        // The turned ellipsoid reaches 0.29 m along y, no longer 0.29 m along z.
        assert!(ray(&occ, 2.29, 5.0) && !ray(&occ, 2.0, 5.29));
    }

    #[test]
    fn occluder_can_move_to_a_worker_thread() {
        fn send<T: Send>() {}
        send::<Occluder>();
    }

    #[test]
    #[should_panic(expected = "differ in number or kind")]
    fn update_with_other_shapes_panics() {
        let mut occ = Occluder::new(&[capsule(Point3::origin(), 0.1, 0.3)]).unwrap();
        occ.update(&[]);
    }
}
