//! Camera images: Embree primary rays through the pixels of a camera render the body and the
//! markers into an 8-bit grayscale image, a depth map and a per-pixel marker buffer — the
//! input of the image detector ([`crate::image_detect`]) and of `trellis simulate --images`.
//!
//! # What a pixel shows
//!
//! - **Nothing hit**: [`RenderOptions::background`] (gray 10); depth `+∞`.
//! - **The body** (the subject's capsules, spheres and ellipsoids, the same Embree geometry as
//!   the occlusion test): dim, `body[0] + (body[1] − body[0]) · cos θ` (gray 40 to 70), θ
//!   between the surface normal and the ray (a light at the camera). Normals are the exact
//!   ones of the shapes, not of the ellipsoid meshes, so the shading has no facets.
//! - **Markers**: spheres of [`RenderOptions::marker_radius`] (7 mm) at the marker positions,
//!   bright, `marker[0] + (marker[1] − marker[0]) · cos θ` (gray 225 to 250: retroreflective
//!   markers look almost flat).
//!
//! Every pixel gets one ray through its centre. The pixels that a marker's projection may
//! touch (a window around it, from a bound on its projected radius) are **supersampled**:
//! `S × S` stratified rays ([`RenderOptions::supersample`], 4), averaged. A marker's
//! image is then its coverage of each pixel, so blob centroids are sub-pixel and a marker
//! half behind a limb edge shows only its visible part. Elsewhere (body edges against the
//! background) pixels are point-sampled.
//!
//! # Outputs ([`Rendered`])
//!
//! - `intensity`: 8-bit gray, row-major, pixel `(x, y)` at `y * width + x`; pixel (0, 0) is
//!   the top-left pixel, whose centre is image point (0, 0).
//! - `depth`: `f32` metres along the optical axis (the camera-frame z) of the surface the ray
//!   through the pixel centre hits; **`+∞` where it hits nothing**.
//! - `marker`: per pixel, the marker that covers the largest share of it (most sub-samples;
//!   the lower index on a tie), or [`NO_MARKER`].
//! - `footprints`: every (pixel, marker, coverage) with coverage > 0, sorted by pixel then
//!   marker — the truth of which markers lit which pixels, also where two markers share one.
//!
//! # Speed and determinism
//!
//! The undistorted normalised coordinates of every pixel centre are computed once per camera
//! ([`CameraRays`]; distortion inversion is iterative and costly); the world ray direction is
//! `Rᵀ (x, y, 1)`, whose camera z is 1, so the hit distance `t` *is* the depth. Rays go to
//! Embree in packets of eight along a row (`rtcIntersect8`, with a 64-byte-aligned valid
//! mask, see [`crate::occlusion`]), bands of rows in parallel with rayon over one committed
//! scene shared read-only. Tiles of 8 × 8 pixels whose cone of rays (precomputed per camera)
//! meets no shape's bounding sphere and no drawn marker are filled with background without
//! tracing — most of the image, for one person seen whole. Every pixel depends only on the
//! scene and the camera, so the image
//! is the same whatever the thread count; each task sets the flush-to-zero and
//! denormals-are-zero modes Embree asks for, so no result depends on which thread ran it.
//!
//! Markers can be left out of one camera's image (`drawn`), as the image detector does for a
//! missed detection: a ray that hits a marker not drawn goes on from where it leaves that
//! sphere, so what is behind the marker shows.
use crate::occlusion::{worker_device, Aligned64, BodyGeometry, OcclusionError};
use embree3::{
    BufferUsage, BuildQuality, Format, GeometryKind, Hit8, IntersectContext, Ray, Ray8, RayHit, RayHit8, Scene,
    SceneFlags, ValidMask, ValidMaskN, INVALID_ID,
};
use nalgebra::{Point2, Point3, Vector3};
use rayon::prelude::*;
use std::path::Path;
use trellis_model::camera::Camera;
use trellis_model::error::{write_atomic, Error, Result};
use trellis_model::shapes::{Shape, ShapeKind};

/// The marker-buffer value of a pixel no marker covers.
pub const NO_MARKER: u32 = u32::MAX;

/// Rows per parallel task of the primary pass, and the height of a tile.
const BAND: usize = 8;
/// Width of a tile (one eight-ray packet per tile row).
const TILE: usize = 8;
/// Widening (rad) of the culling cones, far above `f32` rounding of the ray directions.
const CULL_MARGIN: f64 = 1e-4;
/// Supersampled pixels per parallel task.
const SUPER_CHUNK: usize = 32;

/// How the renderer draws.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// Radius of the marker spheres (m).
    pub marker_radius: f64,
    /// Sub-samples per pixel side near markers (1 = none).
    pub supersample: u32,
    /// Gray level where nothing is hit.
    pub background: f32,
    /// Gray levels of the body seen edge-on and face-on.
    pub body: [f32; 2],
    /// Gray levels of a marker at its rim and at its centre.
    pub marker: [f32; 2],
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            marker_radius: 0.007,
            supersample: 4,
            background: 10.0,
            body: [40.0, 70.0],
            marker: [225.0, 250.0],
        }
    }
}

/// One marker's share of one pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Footprint {
    /// Pixel index, `y * width + x`.
    pub pixel: u32,
    pub marker: u32,
    /// Share of the pixel's sub-samples that hit the marker, in (0, 1].
    pub coverage: f32,
}

/// A rendered camera-frame (see the module notes for each buffer).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Rendered {
    pub width: u32,
    pub height: u32,
    pub intensity: Vec<u8>,
    pub depth: Vec<f32>,
    pub marker: Vec<u32>,
    pub footprints: Vec<Footprint>,
}

impl Rendered {
    /// Index of pixel `(x, y)` in the buffers.
    pub fn index(&self, x: u32, y: u32) -> usize {
        y as usize * self.width as usize + x as usize
    }
}

/// One camera-frame's images as handed to an image sink and written to a sequence folder.
#[derive(Clone, Copy, Debug)]
pub struct CameraImage<'a> {
    pub frame: usize,
    pub camera: usize,
    pub width: u32,
    pub height: u32,
    /// 8-bit gray, row-major.
    pub intensity: &'a [u8],
    /// Metres along the optical axis, `+∞` for background, row-major.
    pub depth: &'a [f32],
}

/// A camera with the undistorted normalised coordinates of every pixel centre, computed once
/// (with [`Camera::normalised`], the inversion [`Camera::ray`] uses).
pub struct CameraRays {
    camera: Camera,
    /// `(x/z, y/z)` in the camera frame of the ray through each pixel centre, row-major.
    xy: Vec<[f32; 2]>,
    /// Per tile of `TILE × BAND` pixels (row-major), a cone holding its pixel-centre rays.
    cones: Vec<Cone>,
    tiles_x: usize,
    /// Camera-to-world rotation `Rᵀ`, row-major.
    to_world: [[f32; 3]; 3],
    origin: [f32; 3],
}

impl CameraRays {
    pub fn new(camera: &Camera) -> CameraRays {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut xy = vec![[0f32; 2]; w * h];
        xy.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, row)| {
            for (x, v) in row.iter_mut().enumerate() {
                // Without distortion the inversion is exact in one step.
                let (a, b) = if camera.distortion.is_zero() {
                    ((x as f64 - camera.cx) / camera.fx, (y as f64 - camera.cy) / camera.fy)
                } else {
                    camera.normalised(&Point2::new(x as f64, y as f64))
                };
                *v = [a as f32, b as f32];
            }
        });
        let (tiles_x, tiles_y) = (w.div_ceil(TILE), h.div_ceil(BAND));
        let cones = (0..tiles_x * tiles_y)
            .into_par_iter()
            .map(|t| {
                let (x0, y0) = ((t % tiles_x) * TILE, (t / tiles_x) * BAND);
                let dirs: Vec<Vector3<f64>> = (y0..(y0 + BAND).min(h))
                    .flat_map(|y| (x0..(x0 + TILE).min(w)).map(move |x| (x, y)))
                    .map(|(x, y)| {
                        let [a, b] = xy[y * w + x];
                        Vector3::new(a as f64, b as f64, 1.0).normalize()
                    })
                    .collect();
                Cone::around(&dirs)
            })
            .collect();
        let rt = camera.rotation.transpose();
        let to_world = std::array::from_fn(|i| std::array::from_fn(|j| rt[(i, j)] as f32));
        let c = camera.centre();
        CameraRays {
            camera: camera.clone(),
            cones,
            tiles_x,
            xy,
            to_world,
            origin: [c.x as f32, c.y as f32, c.z as f32],
        }
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// World direction `Rᵀ (x, y, 1)` (not unit: its camera-frame z is 1).
    #[inline]
    fn direction(&self, [x, y]: [f32; 2]) -> [f32; 3] {
        let m = &self.to_world;
        std::array::from_fn(|i| m[i][0] * x + m[i][1] * y + m[i][2])
    }

    /// Normalised coordinates at image point `(u, v)`, bilinear between pixel centres (the
    /// lens model is smooth at the scale of a pixel), exact for tiny images.
    fn xy_at(&self, u: f64, v: f64) -> [f32; 2] {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        if w < 2 || h < 2 {
            let (a, b) = self.camera.normalised(&Point2::new(u, v));
            return [a as f32, b as f32];
        }
        let x0 = (u.floor().max(0.0) as usize).min(w - 2);
        let y0 = (v.floor().max(0.0) as usize).min(h - 2);
        let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
        let at = |x: usize, y: usize| self.xy[y * w + x];
        let (a, b, c, d) = (at(x0, y0), at(x0 + 1, y0), at(x0, y0 + 1), at(x0 + 1, y0 + 1));
        std::array::from_fn(|k| {
            let top = a[k] + (b[k] - a[k]) * fx;
            let bottom = c[k] + (d[k] - c[k]) * fx;
            top + (bottom - top) * fy
        })
    }
}

/// A cone of directions from the camera centre (camera frame): unit axis and half-angle.
#[derive(Clone, Copy, Debug)]
struct Cone {
    axis: Vector3<f64>,
    cos: f64,
    sin: f64,
}

impl Cone {
    /// A cone holding the unit vectors `dirs` (not empty), widened by [`CULL_MARGIN`].
    fn around(dirs: &[Vector3<f64>]) -> Cone {
        let axis = dirs
            .iter()
            .sum::<Vector3<f64>>()
            .try_normalize(1e-12)
            .unwrap_or(Vector3::z());
        let half = dirs
            .iter()
            .map(|d| d.dot(&axis).clamp(-1.0, 1.0).acos())
            .fold(0.0, f64::max)
            + CULL_MARGIN;
        let half = half.min(std::f64::consts::PI);
        Cone {
            axis,
            cos: half.cos(),
            sin: half.sin(),
        }
    }

    /// True when a ray of this cone may hit `sphere`.
    fn meets(&self, sphere: &Cone) -> bool {
        // Angle between the axes at most the sum of the half-angles (each ≤ π/2 here, or the
        // sphere holds the camera and its cone has cos = −1).
        let cos_sum = self.cos * sphere.cos - self.sin * sphere.sin;
        sphere.cos <= -1.0 || self.axis.dot(&sphere.axis) >= cos_sum
    }
}

/// The cones, seen from the camera, of every sphere in `spheres` (camera frame: centre,
/// radius), and of one sphere holding them all; a sphere that holds the camera gets a cone
/// of all directions.
fn sphere_cones(spheres: impl Iterator<Item = (Vector3<f64>, f64)>) -> (Option<Cone>, Vec<Cone>) {
    let list: Vec<(Vector3<f64>, f64)> = spheres.collect();
    if list.is_empty() {
        return (None, Vec::new());
    }
    let cone = |c: &Vector3<f64>, r: f64| {
        let (d, r) = (c.norm(), r + 1e-4);
        if d <= r {
            return Cone {
                axis: Vector3::z(),
                cos: -1.0,
                sin: 0.0,
            };
        }
        let half = (r / d).asin() + CULL_MARGIN;
        Cone {
            axis: c / d,
            cos: half.cos(),
            sin: half.sin(),
        }
    };
    let centre = list.iter().map(|(c, _)| c).sum::<Vector3<f64>>() / list.len() as f64;
    let radius = list.iter().map(|(c, r)| (c - centre).norm() + r).fold(0.0, f64::max);
    (
        Some(cone(&centre, radius)),
        list.iter().map(|(c, r)| cone(c, *r)).collect(),
    )
}

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Surface {
    Nothing,
    Body(usize),
    Marker(usize),
}

/// A traced ray: hit distance (= depth) and surface.
#[derive(Clone, Copy, Debug)]
struct Sample {
    t: f32,
    surface: Surface,
}

/// Eight rays with hits and their valid mask, aligned for `rtcIntersect8`.
struct Packet {
    rays: Aligned64<RayHit8>,
    valid: Aligned64<ValidMaskN<8>>,
}

/// Renders camera images of one body and its markers: an Embree scene of the body's shapes
/// (shared construction with [`crate::occlusion::Occluder`]) plus one sphere per marker.
/// Build it once, then per frame [`Renderer::update`] and [`Renderer::render`] per camera
/// (any number of threads may render from one renderer at once).
pub struct Renderer {
    // Field order is drop order: the scene before the prototypes it instances (in `body`).
    scene: Scene<'static>,
    body: BodyGeometry,
    marker_geometry: Option<u32>,
    shapes: Vec<Shape>,
    markers: Vec<Point3<f64>>,
    options: RenderOptions,
}

impl Renderer {
    /// Builds the scene for shapes like `shapes_template` (the subject's shapes in any pose)
    /// and `n_markers` markers. Later frames must pass shapes of the same kinds in the same
    /// order and as many markers.
    pub fn new(
        shapes_template: &[Shape],
        n_markers: usize,
        options: RenderOptions,
    ) -> std::result::Result<Renderer, OcclusionError> {
        let device = worker_device()?;
        let err = |what| move |code| OcclusionError::Embree { what, code };
        let mut scene = device.create_scene().map_err(err("scene"))?;
        scene.set_build_quality(BuildQuality::LOW);
        scene.set_flags(SceneFlags::DYNAMIC);
        let body = BodyGeometry::attach(&device, &mut scene, shapes_template)?;
        let mut marker_geometry = None;
        if n_markers > 0 {
            let mut g = device
                .create_geometry(GeometryKind::SPHERE_POINT)
                .map_err(err("marker geometry"))?;
            {
                let mut v = g
                    .set_new_buffer::<[f32; 4]>(BufferUsage::VERTEX, 0, Format::FLOAT4, 16, n_markers)
                    .map_err(err("marker vertex buffer"))?;
                v.fill([0.0, 0.0, 0.0, options.marker_radius as f32]);
            }
            marker_geometry = Some(scene.attach_geometry(&g.commit()));
        }
        scene.commit();
        Ok(Renderer {
            scene,
            body,
            marker_geometry,
            shapes: shapes_template.to_vec(),
            markers: vec![Point3::origin(); n_markers],
            options,
        })
    }

    pub fn options(&self) -> &RenderOptions {
        &self.options
    }

    /// Number of markers the renderer was built for.
    pub fn marker_count(&self) -> usize {
        self.markers.len()
    }

    /// Moves the body to `shapes` and the markers to `markers`, and recommits the scene.
    ///
    /// # Panics
    ///
    /// If `shapes` does not have the kinds of the template, in order, or `markers` has another
    /// length than the renderer was built for.
    pub fn update(&mut self, shapes: &[Shape], markers: &[Point3<f64>]) {
        assert_eq!(
            markers.len(),
            self.markers.len(),
            "Renderer::update: the number of markers changed"
        );
        self.body.update(&mut self.scene, shapes);
        if let Some(id) = self.marker_geometry {
            let r = self.options.marker_radius as f32;
            self.scene
                .with_geometry_buffer_mut::<[f32; 4], _>(id, BufferUsage::VERTEX, 0, |v| {
                    for (dst, p) in v.iter_mut().zip(markers) {
                        *dst = [p.x as f32, p.y as f32, p.z as f32, r];
                    }
                })
                .expect("the renderer's own vertex buffer has the layout it was created with");
            self.scene.update_geometry_buffer(id, BufferUsage::VERTEX, 0);
            self.scene.commit_geometry(id);
        }
        self.scene.commit();
        self.shapes.copy_from_slice(shapes);
        self.markers.copy_from_slice(markers);
    }

    /// Renders one camera; `drawn[m]` false leaves marker `m` out (all drawn for `None`).
    pub fn render(&self, rays: &CameraRays, drawn: Option<&[bool]>) -> Rendered {
        let mut out = Rendered::default();
        self.render_into(rays, drawn, &mut out);
        out
    }

    /// [`Renderer::render`] into reused buffers.
    pub fn render_into(&self, rays: &CameraRays, drawn_mask: Option<&[bool]>, out: &mut Rendered) {
        self.render_impl(rays, drawn_mask, out, true)
    }

    /// The renderer, with or without culling of empty tiles (the same image either way).
    fn render_impl(&self, rays: &CameraRays, drawn_mask: Option<&[bool]>, out: &mut Rendered, cull: bool) {
        let cam = &rays.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        out.width = cam.width;
        out.height = cam.height;
        out.intensity.resize(w * h, 0);
        out.depth.resize(w * h, 0.0);
        out.marker.resize(w * h, NO_MARKER);
        out.footprints.clear();
        if w == 0 || h == 0 {
            return;
        }
        let drawn = |m: usize| drawn_mask.is_none_or(|d| d.get(m).copied().unwrap_or(true));

        // 1. One ray through every pixel centre, in packets of eight along each tile row;
        // tiles whose cone of rays meets no shape's or drawn marker's bounding sphere are
        // background without tracing (exactly what tracing would give).
        let to_cam = |p: &Point3<f64>| cam.to_camera(p);
        let r_marker = self.options.marker_radius;
        let (all, cones) = sphere_cones(
            self.shapes
                .iter()
                .map(|s| (to_cam(&s.centre), s.bounding_radius()))
                .chain(
                    self.markers
                        .iter()
                        .enumerate()
                        .filter(|(m, _)| drawn(*m))
                        .map(|(_, p)| (to_cam(p), r_marker)),
                ),
        );
        let visible = |tile: usize| {
            let t = &rays.cones[tile];
            !cull || (all.is_some_and(|a| t.meets(&a)) && cones.iter().any(|c| t.meets(c)))
        };
        let band = w * BAND;
        let background = to_gray(self.options.background);
        out.intensity
            .par_chunks_mut(band)
            .zip(out.depth.par_chunks_mut(band))
            .zip(out.marker.par_chunks_mut(band))
            .enumerate()
            .for_each(|(b, ((intensity, depth), marker))| {
                embree3::enable_ftz_and_daz();
                let mut tracer = Tracer::new(self, rays, &drawn);
                let first = b * band;
                let rows = intensity.len() / w;
                let mut dirs = [[0f32; 3]; 8];
                let mut samples = [Sample {
                    t: 0.0,
                    surface: Surface::Nothing,
                }; 8];
                for tx in 0..rays.tiles_x {
                    let (x0, x1) = (tx * TILE, (tx * TILE + TILE).min(w));
                    if !visible(b * rays.tiles_x + tx) {
                        for row in 0..rows {
                            let span = row * w + x0..row * w + x1;
                            intensity[span.clone()].fill(background);
                            depth[span.clone()].fill(f32::INFINITY);
                            marker[span].fill(NO_MARKER);
                        }
                        continue;
                    }
                    for row in 0..rows {
                        let start = row * w + x0;
                        let n = x1 - x0;
                        for (i, d) in dirs[..n].iter_mut().enumerate() {
                            *d = rays.direction(rays.xy[first + start + i]);
                        }
                        tracer.trace(&dirs[..n], &mut samples[..n]);
                        for i in 0..n {
                            let s = samples[i];
                            intensity[start + i] = to_gray(self.shade(&s, &dirs[i], &rays.origin));
                            depth[start + i] = if s.surface == Surface::Nothing {
                                f32::INFINITY
                            } else {
                                s.t
                            };
                            marker[start + i] = match s.surface {
                                Surface::Marker(m) => m as u32,
                                _ => NO_MARKER,
                            };
                        }
                    }
                }
            });

        // 2. Supersample the pixels each drawn marker's projection may touch.
        let windows = self.marker_windows(cam, &drawn);
        let s = self.options.supersample.max(1) as usize;
        let results: Vec<Vec<Supersampled>> = windows
            .par_chunks(SUPER_CHUNK)
            .map(|chunk| {
                embree3::enable_ftz_and_daz();
                let mut tracer = Tracer::new(self, rays, &drawn);
                chunk
                    .iter()
                    .map(|&p| self.supersample(&mut tracer, rays, p as usize % w, p as usize / w, s))
                    .collect()
            })
            .collect();
        for (&p, r) in windows.iter().zip(results.iter().flatten()) {
            let p = p as usize;
            out.intensity[p] = to_gray(r.intensity);
            out.marker[p] = r.dominant();
            for &(m, n) in &r.counts {
                out.footprints.push(Footprint {
                    pixel: p as u32,
                    marker: m,
                    coverage: n as f32 / (s * s) as f32,
                });
            }
        }
        // Pixels outside every window whose centre ray hit a marker (possible only if a
        // window bound was not conservative): whole-pixel footprints.
        for (p, &m) in out.marker.iter().enumerate() {
            if m != NO_MARKER && windows.binary_search(&(p as u32)).is_err() {
                out.footprints.push(Footprint {
                    pixel: p as u32,
                    marker: m,
                    coverage: 1.0,
                });
            }
        }
        out.footprints.sort_unstable_by_key(|f| (f.pixel, f.marker));
    }

    /// Sorted, deduplicated pixel indices near the projection of every drawn marker.
    fn marker_windows(&self, cam: &Camera, drawn: &impl Fn(usize) -> bool) -> Vec<u32> {
        let (w, h) = (cam.width as i64, cam.height as i64);
        let r = self.options.marker_radius;
        let f = cam.fx.abs().max(cam.fy.abs());
        let mut out = Vec::new();
        for (m, p) in self.markers.iter().enumerate() {
            if !drawn(m) {
                continue;
            }
            let pc = cam.to_camera(p);
            let dist = pc.norm();
            // Too close to the camera (or behind it) for a bounded window: point-sampled.
            if pc.z <= r * 1.01 || dist <= r * 1.01 {
                continue;
            }
            let Some(uv) = cam.project(p) else { continue };
            // Angular radius, stretched by the obliquity of the line of sight and by the lens.
            let (x, y) = (pc.x / pc.z, pc.y / pc.z);
            let tan_alpha = r / (dist * dist - r * r).sqrt();
            let obliquity = (dist / pc.z).powi(2);
            let j = cam.distortion.jacobian(x, y);
            let lens = (j[0][0].powi(2) + j[0][1].powi(2) + j[1][0].powi(2) + j[1][1].powi(2))
                .sqrt()
                .max(1.0);
            let half = f * tan_alpha * obliquity * lens * 1.1 + 1.0;
            if !half.is_finite() {
                continue;
            }
            let x0 = ((uv.x - half).ceil() as i64).max(0);
            let x1 = ((uv.x + half).floor() as i64).min(w - 1);
            let y0 = ((uv.y - half).ceil() as i64).max(0);
            let y1 = ((uv.y + half).floor() as i64).min(h - 1);
            for yy in y0..=y1 {
                for xx in x0..=x1 {
                    out.push((yy * w + xx) as u32);
                }
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// `s × s` stratified sub-pixel rays through pixel `(x, y)`.
    fn supersample(&self, tracer: &mut Tracer<'_>, rays: &CameraRays, x: usize, y: usize, s: usize) -> Supersampled {
        let mut sum = 0.0f32;
        let mut counts: Vec<(u32, u16)> = Vec::new();
        let step = 1.0 / s as f64;
        let mut dirs = [[0f32; 3]; 8];
        let mut samples = [Sample {
            t: 0.0,
            surface: Surface::Nothing,
        }; 8];
        let total = s * s;
        for start in (0..total).step_by(8) {
            let n = (total - start).min(8);
            for (i, d) in dirs[..n].iter_mut().enumerate() {
                let k = start + i;
                let u = x as f64 - 0.5 + ((k % s) as f64 + 0.5) * step;
                let v = y as f64 - 0.5 + ((k / s) as f64 + 0.5) * step;
                *d = rays.direction(rays.xy_at(u, v));
            }
            tracer.trace(&dirs[..n], &mut samples[..n]);
            for (smp, d) in samples[..n].iter().zip(&dirs) {
                sum += self.shade(smp, d, &rays.origin);
                if let Surface::Marker(m) = smp.surface {
                    match counts.iter_mut().find(|(id, _)| *id == m as u32) {
                        Some((_, c)) => *c += 1,
                        None => counts.push((m as u32, 1)),
                    }
                }
            }
        }
        counts.sort_unstable();
        Supersampled {
            intensity: sum / total as f32,
            counts,
        }
    }

    /// The gray level of a sample seen along `dir` from `origin`.
    fn shade(&self, s: &Sample, dir: &[f32; 3], origin: &[f32; 3]) -> f32 {
        let o = &self.options;
        let (range, normal) = match s.surface {
            Surface::Nothing => return o.background,
            Surface::Body(i) => (o.body, self.body_normal(i, hit_point(origin, dir, s.t))),
            Surface::Marker(m) => (o.marker, hit_point(origin, dir, s.t) - self.markers[m]),
        };
        let d = Vector3::new(dir[0] as f64, dir[1] as f64, dir[2] as f64);
        let cos = match (normal.try_normalize(1e-12), d.try_normalize(1e-12)) {
            (Some(n), Some(d)) => n.dot(&d).abs().min(1.0) as f32,
            _ => 1.0,
        };
        range[0] + (range[1] - range[0]) * cos
    }

    /// Outward normal (not unit) of body shape `i` at a point on its surface.
    fn body_normal(&self, i: usize, p: Point3<f64>) -> Vector3<f64> {
        let s = &self.shapes[i];
        match s.kind {
            ShapeKind::Sphere { .. } => p - s.centre,
            ShapeKind::Capsule { .. } => {
                let (a, b) = s.axis();
                let e = b - a;
                let t = ((p - a).dot(&e) / e.norm_squared().max(1e-300)).clamp(0.0, 1.0);
                p - (a + e * t)
            }
            ShapeKind::Ellipsoid { radii } => {
                // Gradient of |diag(1/r) Rᵀ (p − c)|²: R diag(1/r²) Rᵀ (p − c).
                let local = s.rotation.transpose() * (p - s.centre);
                s.rotation * local.component_div(&radii.component_mul(&radii))
            }
        }
    }
}

/// The point at distance `t` (in units of `dir`) along a ray.
fn hit_point(origin: &[f32; 3], dir: &[f32; 3], t: f32) -> Point3<f64> {
    Point3::new(
        origin[0] as f64 + dir[0] as f64 * t as f64,
        origin[1] as f64 + dir[1] as f64 * t as f64,
        origin[2] as f64 + dir[2] as f64 * t as f64,
    )
}

fn to_gray(v: f32) -> u8 {
    (v + 0.5).clamp(0.0, 255.0) as u8
}

/// One supersampled pixel: mean gray level and sub-samples per marker (sorted by marker).
struct Supersampled {
    intensity: f32,
    counts: Vec<(u32, u16)>,
}

impl Supersampled {
    fn dominant(&self) -> u32 {
        // `counts` is sorted by marker, so `max_by_key` on (count, reverse index) picks the
        // lower index on a tie.
        self.counts
            .iter()
            .max_by_key(|(m, c)| (*c, std::cmp::Reverse(*m)))
            .map_or(NO_MARKER, |(m, _)| *m)
    }
}

/// Per-thread tracing state: an intersection context and an aligned packet.
struct Tracer<'a> {
    renderer: &'a Renderer,
    origin: [f32; 3],
    drawn: &'a dyn Fn(usize) -> bool,
    ctx: IntersectContext,
    packet: Box<Packet>,
}

impl<'a> Tracer<'a> {
    fn new(renderer: &'a Renderer, rays: &CameraRays, drawn: &'a dyn Fn(usize) -> bool) -> Tracer<'a> {
        Tracer {
            renderer,
            origin: rays.origin,
            drawn,
            ctx: IntersectContext::coherent(),
            packet: Box::new(Packet {
                rays: Aligned64(RayHit8 {
                    ray: Ray8::empty(),
                    hit: Hit8::new(),
                }),
                valid: Aligned64(ValidMaskN::new([ValidMask::Invalid; 8])),
            }),
        }
    }

    /// Traces up to eight rays from the camera centre along `dirs`.
    fn trace(&mut self, dirs: &[[f32; 3]], out: &mut [Sample]) {
        let n = dirs.len().min(8);
        let p = &mut *self.packet;
        let (ray, hit) = (&mut p.rays.0.ray, &mut p.rays.0.hit);
        let lanes = p.valid.0.lanes_mut();
        for i in 0..8 {
            if i < n {
                ray.org_x[i] = self.origin[0];
                ray.org_y[i] = self.origin[1];
                ray.org_z[i] = self.origin[2];
                ray.dir_x[i] = dirs[i][0];
                ray.dir_y[i] = dirs[i][1];
                ray.dir_z[i] = dirs[i][2];
                ray.tnear[i] = 0.0;
                ray.tfar[i] = f32::INFINITY;
                ray.time[i] = 0.0;
                ray.mask[i] = u32::MAX;
                ray.flags[i] = 0;
                hit.geomID[i] = INVALID_ID;
                hit.instID[0][i] = INVALID_ID;
                lanes[i] = ValidMask::Valid;
            } else {
                lanes[i] = ValidMask::Invalid;
            }
        }
        self.renderer.scene.intersect8(&mut self.ctx, &mut p.rays.0, &p.valid.0);
        let (ray, hit) = (&p.rays.0.ray, &p.rays.0.hit);
        let (geom, prim, inst, tfar) = (hit.geomID, hit.primID, hit.instID[0], ray.tfar);
        for i in 0..n {
            let s = self.classify(geom[i], prim[i], inst[i], tfar[i]);
            out[i] = match s.surface {
                Surface::Marker(m) if !(self.drawn)(m) => self.continue_past(&dirs[i], m, s.t),
                _ => s,
            };
        }
    }

    fn classify(&self, geom: u32, prim: u32, inst: u32, t: f32) -> Sample {
        let r = self.renderer;
        if geom == INVALID_ID {
            return Sample {
                t,
                surface: Surface::Nothing,
            };
        }
        if inst == INVALID_ID && Some(geom) == r.marker_geometry {
            return Sample {
                t,
                surface: Surface::Marker(prim as usize),
            };
        }
        match r.body.shape_of_hit(geom, prim, inst) {
            Some(s) => Sample {
                t,
                surface: Surface::Body(s),
            },
            None => Sample {
                t,
                surface: Surface::Nothing,
            },
        }
    }

    /// The first drawn surface along `dir` beyond marker `m` (hit at `t`), which is not drawn.
    fn continue_past(&mut self, dir: &[f32; 3], mut m: usize, mut t: f32) -> Sample {
        // Each step leaves one sphere for good, so this ends; the bound guards against f32
        // rounding making a step stall.
        for _ in 0..2 * self.renderer.markers.len() + 4 {
            let exit = self.sphere_exit(dir, m).unwrap_or(t).max(t);
            let tnear = exit + 1e-6 * exit.abs().max(1.0);
            let mut rh = RayHit::from_ray(Ray::segment(self.origin, *dir, tnear, f32::INFINITY));
            self.renderer.scene.intersect(&mut self.ctx, &mut rh);
            let s = self.classify(rh.hit.geomID, rh.hit.primID, rh.hit.instID[0], rh.ray.tfar);
            match s.surface {
                Surface::Marker(k) if !(self.drawn)(k) => {
                    m = k;
                    t = s.t;
                }
                _ => return s,
            }
        }
        Sample {
            t,
            surface: Surface::Nothing,
        }
    }

    /// Where the ray along `dir` leaves marker `m`'s sphere (in units of `dir`).
    fn sphere_exit(&self, dir: &[f32; 3], m: usize) -> Option<f32> {
        let c = self.renderer.markers[m];
        let r = self.renderer.options.marker_radius;
        let o = Vector3::new(self.origin[0] as f64, self.origin[1] as f64, self.origin[2] as f64);
        let d = Vector3::new(dir[0] as f64, dir[1] as f64, dir[2] as f64);
        let oc = o - c.coords;
        let (a, b, cc) = (d.norm_squared(), d.dot(&oc), oc.norm_squared() - r * r);
        let disc = b * b - a * cc;
        (a > 0.0 && disc >= 0.0).then(|| ((-b + disc.sqrt()) / a) as f32)
    }
}

/// Writes one camera-frame's image and depth map under `dir` (a sequence folder's
/// `images/`): `cam{c}/{frame:06}.png` (8-bit gray) and `cam{c}/{frame:06}_depth.exr` (one
/// `f32` channel `Z`: metres along the optical axis, `+∞` where no surface was hit), camera and
/// frame counted from 0 as in `detections.csv`. Safe to call from several threads at once.
pub fn write_camera_image(dir: &Path, img: &CameraImage<'_>) -> Result<()> {
    let dir = dir.join(format!("cam{}", img.camera));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    write_png(
        &dir.join(format!("{:06}.png", img.frame)),
        img.width,
        img.height,
        img.intensity,
    )?;
    write_depth_exr(
        &dir.join(format!("{:06}_depth.exr", img.frame)),
        img.width,
        img.height,
        img.depth,
    )
}

/// Writes an 8-bit grayscale PNG atomically (temporary file, then rename).
pub fn write_png(path: &Path, width: u32, height: u32, intensity: &[u8]) -> Result<()> {
    use image::ImageEncoder;
    if intensity.len() != width as usize * height as usize {
        return Err(Error::invalid(
            path,
            "image",
            "the pixel buffer does not match the image size",
        ));
    }
    let mut bytes = Vec::new();
    let encoder = image::codecs::png::PngEncoder::new_with_quality(
        &mut bytes,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Adaptive,
    );
    encoder
        .write_image(intensity, width, height, image::ExtendedColorType::L8)
        .map_err(|e| Error::invalid(path, "png", e.to_string()))?;
    write_atomic(path, &bytes)
}

/// Writes a depth map as an OpenEXR file with one `f32` channel `Z` (ZIP-compressed scan
/// lines), atomically.
pub fn write_depth_exr(path: &Path, width: u32, height: u32, depth: &[f32]) -> Result<()> {
    use exr::prelude::{
        AnyChannel, AnyChannels, Encoding, FlatSamples, Layer, LayerAttributes, SmallVec, WritableImage,
    };
    if depth.len() != width as usize * height as usize {
        return Err(Error::invalid(
            path,
            "depth",
            "the depth buffer does not match the image size",
        ));
    }
    let channel = AnyChannel::new("Z", FlatSamples::F32(depth.to_vec()));
    let layer = Layer::new(
        (width as usize, height as usize),
        LayerAttributes::default(),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(SmallVec::from_vec(vec![channel])),
    );
    let mut bytes = std::io::Cursor::new(Vec::new());
    exr::prelude::Image::from_layer(layer)
        .write()
        .non_parallel()
        .to_buffered(&mut bytes)
        .map_err(|e| Error::invalid(path, "exr", e.to_string()))?;
    write_atomic(path, bytes.get_ref())
}

/// Reads an 8-bit grayscale PNG: width, height and row-major pixels.
pub fn read_png(path: &Path) -> Result<(u32, u32, Vec<u8>)> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .decode()
        .map_err(|e| Error::invalid(path, "png", e.to_string()))?;
    match img {
        image::DynamicImage::ImageLuma8(g) => Ok((g.width(), g.height(), g.into_raw())),
        other => Err(Error::invalid(
            path,
            "png",
            format!("expected 8-bit grayscale, found {:?}", other.color()),
        )),
    }
}

/// Reads the `Z` channel of an OpenEXR depth map: width, height and row-major depths.
pub fn read_depth_exr(path: &Path) -> Result<(u32, u32, Vec<f32>)> {
    let img = exr::prelude::read_first_flat_layer_from_file(path).map_err(|e| match e {
        exr::error::Error::Io(io) => Error::io(path, io),
        other => Error::invalid(path, "exr", other.to_string()),
    })?;
    let layer = &img.layer_data;
    let size = layer.size;
    let z = layer
        .channel_data
        .list
        .iter()
        .find(|c| c.name.to_string() == "Z")
        .ok_or_else(|| Error::invalid(path, "exr", "no channel `Z`"))?;
    let depth: Vec<f32> = z.sample_data.values_as_f32().collect();
    Ok((size.0 as u32, size.1 as u32, depth))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    fn camera() -> Camera {
        // Odd sizes: the centre pixel (32, 24) lies on the optical axis.
        Camera::look_at(
            "c",
            Point3::new(0.0, -3.0, 1.0),
            Point3::new(0.0, 0.0, 1.0),
            65,
            49,
            0.5,
        )
    }

    #[test]
    fn interpolated_directions_match_the_lens_model() {
        let mut cam = camera();
        cam.distortion.k1 = -0.2;
        cam.distortion.p1 = 0.001;
        let rays = CameraRays::new(&cam);
        for &(u, v) in &[(10.3, 20.7), (0.1, 0.2), (64.4, 48.4), (-0.4, 30.0), (31.5, 23.5)] {
            let [x, y] = rays.xy_at(u, v);
            let (ex, ey) = cam.normalised(&Point2::new(u, v));
            // f = 127 px: 1e-5 in normalised units is 1/800 px.
            assert!(
                (x as f64 - ex).abs() < 1e-5 && (y as f64 - ey).abs() < 1e-5,
                "({u}, {v})"
            );
        }
    }

    #[test]
    fn culling_empty_tiles_changes_nothing() {
        let mut cam = camera();
        cam.distortion.k1 = -0.1;
        let rays = CameraRays::new(&cam);
        let shapes = [
            Shape {
                kind: ShapeKind::Capsule {
                    radius: 0.05,
                    half_length: 0.3,
                },
                body: 0,
                centre: Point3::new(0.3, 0.0, 1.2),
                rotation: Matrix3::identity(),
            },
            Shape {
                kind: ShapeKind::Ellipsoid {
                    radii: Vector3::new(0.1, 0.15, 0.2),
                },
                body: 0,
                centre: Point3::new(-0.4, 1.0, 0.8),
                rotation: Matrix3::identity(),
            },
            // At the image's edge, partly out of view.
            Shape {
                kind: ShapeKind::Sphere { radius: 0.3 },
                body: 0,
                centre: Point3::new(1.0, 0.5, 1.0),
                rotation: Matrix3::identity(),
            },
        ];
        let markers = [
            Point3::new(0.0, -0.1, 1.0),
            Point3::new(0.22, -0.05, 1.3),
            Point3::new(-0.5, 0.9, 0.6),
        ];
        let mut r = Renderer::new(&shapes, 3, RenderOptions::default()).unwrap();
        r.update(&shapes, &markers);
        for drawn in [None, Some(&[true, false, true][..])] {
            let (mut culled, mut full) = (Rendered::default(), Rendered::default());
            r.render_impl(&rays, drawn, &mut culled, true);
            r.render_impl(&rays, drawn, &mut full, false);
            assert_eq!(culled, full);
            assert!(full.depth.iter().any(|d| d.is_finite()) && full.depth.iter().any(|d| d.is_infinite()));
        }
        // A camera inside a shape sees it everywhere, culled or not.
        let inside = [Shape {
            kind: ShapeKind::Sphere { radius: 5.0 },
            body: 0,
            centre: Point3::new(0.0, -3.0, 1.0),
            rotation: Matrix3::identity(),
        }];
        let mut r = Renderer::new(&inside, 0, RenderOptions::default()).unwrap();
        r.update(&inside, &[]);
        let img = r.render(&rays, None);
        assert!(img.depth.iter().all(|d| d.is_finite()));
    }

    #[test]
    fn dominant_marker_prefers_more_samples_then_the_lower_index() {
        let s = Supersampled {
            intensity: 0.0,
            counts: vec![(2, 3), (5, 3), (7, 1)],
        };
        assert_eq!(s.dominant(), 2);
        let s = Supersampled {
            intensity: 0.0,
            counts: vec![(2, 1), (5, 3)],
        };
        assert_eq!(s.dominant(), 5);
    }

    #[test]
    fn a_marker_not_drawn_shows_what_is_behind_it() {
        let cam = camera();
        let rays = CameraRays::new(&cam);
        let ball = Shape {
            kind: ShapeKind::Sphere { radius: 0.2 },
            body: 0,
            centre: Point3::new(0.0, 0.5, 1.0),
            rotation: Matrix3::identity(),
        };
        // Two markers in line with the camera, in front of the ball.
        let markers = [Point3::new(0.0, -0.5, 1.0), Point3::new(0.0, -0.3, 1.0)];
        let mut r = Renderer::new(
            &[ball],
            2,
            RenderOptions {
                marker_radius: 0.03,
                ..Default::default()
            },
        )
        .unwrap();
        r.update(&[ball], &markers);
        let centre = 24 * 65 + 32;
        let all = r.render(&rays, None);
        assert_eq!(all.marker[centre], 0);
        assert!((all.depth[centre] - 2.47).abs() < 1e-4, "{}", all.depth[centre]);
        let second = r.render(&rays, Some(&[false, true]));
        assert_eq!(second.marker[centre], 1);
        assert!((second.depth[centre] - 2.67).abs() < 1e-4, "{}", second.depth[centre]);
        let none = r.render(&rays, Some(&[false, false]));
        assert_eq!(none.marker[centre], NO_MARKER);
        assert!((none.depth[centre] - 3.3).abs() < 1e-4, "{}", none.depth[centre]);
        assert!(none.footprints.is_empty());
        assert!((40..=70).contains(&none.intensity[centre]));
    }
}
