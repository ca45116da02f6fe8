//! Random studio rigs (`[rig] kind = "random"`): the cameras of a real studio are where the
//! room allowed, on a jittered ring or on the walls, on the ceiling looking down or on
//! tripods, with whatever sensors and lenses were bought — and aimed by hand, so some see
//! only part of the volume. Every camera still sees the volume's centre, and a ceiling camera
//! looks down.
//!
//! The rig-wide choices (layout, ring phase, walls) come from stream 0 of the rig's salted
//! seed, each camera's from its own stream, so a camera's draws do not depend on the others'.
use crate::draw::{salt, stream, Draw};
use nalgebra::{Matrix3, Point2, Point3, Rotation3, Vector3};
use rand::Rng;
use serde::Deserialize;
use std::f64::consts::TAU;
use trellis_model::truth::{RandomCamera, RigVariation};
use trellis_model::{Camera, Distortion, Rig};

/// Where the cameras stand.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// A ring around the volume, evenly spaced in azimuth with jitter, each at its own distance.
    Ring,
    /// On the walls of a rectangular room around the volume, evenly spaced along them with
    /// jitter.
    Wall,
    /// Ring or walls, drawn per rig.
    #[default]
    Any,
}

/// How a camera is mounted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mount {
    /// High up (`ceiling_height_m`), looking down into the volume.
    Ceiling,
    /// On a tripod (`tripod_height_m`).
    Tripod,
    /// Either, drawn per camera (even odds).
    #[default]
    Any,
}

/// Which way up the sensor is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Orientation {
    Landscape,
    Portrait,
    /// Drawn per camera: portrait one time in four.
    #[default]
    Any,
}

/// Real machine-vision sensor sizes (landscape) from 640×480 to 2048×1088: VGA, WVGA
/// (MT9V034), SVGA, XGA, 720p, SXGA− and SXGA, 1440×1080 (IMX273), 1080p (IMX174/249 crop),
/// 2048×1088 (CMV2000).
pub const SENSORS: [[u32; 2]; 10] = [
    [640, 480],
    [752, 480],
    [800, 600],
    [1024, 768],
    [1280, 720],
    [1280, 960],
    [1280, 1024],
    [1440, 1080],
    [1920, 1080],
    [2048, 1088],
];

/// `[rig]` with `kind = "random"`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomRigSpec {
    /// Number of cameras (`--cameras N` sets it).
    pub count: usize,
    /// `"ring"`, `"wall"` or `"any"` (default).
    #[serde(default)]
    pub layout: Layout,
    /// `"ceiling"`, `"tripod"` or `"any"` (default; per camera).
    #[serde(default)]
    pub mount: Mount,
    /// Horizontal distance (m) of a camera from the volume centre (default [2, 6]).
    #[serde(default = "default_distance")]
    pub distance_m: Draw,
    /// Height (m) of a ceiling camera (default [2.2, 3.5]).
    #[serde(default = "default_ceiling")]
    pub ceiling_height_m: Draw,
    /// Height (m) of a tripod camera (default [1.2, 2.0]).
    #[serde(default = "default_tripod")]
    pub tripod_height_m: Draw,
    /// `"landscape"`, `"portrait"` or `"any"` (default; portrait one camera in four).
    #[serde(default)]
    pub orientation: Orientation,
    /// Sensor sizes [width, height] (landscape) to draw from (default [`SENSORS`]).
    #[serde(default = "default_sensors")]
    pub resolutions: Vec<[u32; 2]>,
    /// Field of view (degrees) across the sensor's long side — the lens's horizontal field of
    /// view as catalogued; a portrait camera's image is narrower across (default [30, 80]).
    #[serde(default = "default_fov")]
    pub hfov_deg: Draw,
    /// Brown–Conrady lens distortion drawn in the ranges of real machine-vision lenses
    /// (default true); false gives ideal pinholes.
    #[serde(default = "yes")]
    pub distortion: bool,
    /// The volume centre (m): every camera sees it (default [0, 0, 1]).
    #[serde(default = "default_target")]
    pub target: [f64; 3],
    /// How far off the image centre the volume centre may appear, as a share of the image's
    /// half-width and half-height (default 0.6; 0 = every camera aimed at it exactly).
    #[serde(default = "default_aim")]
    pub aim_jitter: f64,
    /// Seed of the rig alone (default: the scene's seed, so every sequence has its own rig);
    /// set it to keep one rig across seeds.
    #[serde(default)]
    pub seed: Option<u64>,
}

fn default_distance() -> Draw {
    Draw::Uniform(2.0, 6.0)
}
fn default_ceiling() -> Draw {
    Draw::Uniform(2.2, 3.5)
}
fn default_tripod() -> Draw {
    Draw::Uniform(1.2, 2.0)
}
fn default_sensors() -> Vec<[u32; 2]> {
    SENSORS.to_vec()
}
fn default_fov() -> Draw {
    Draw::Uniform(30.0, 80.0)
}
fn yes() -> bool {
    true
}
fn default_target() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}
fn default_aim() -> f64 {
    0.6
}

impl RandomRigSpec {
    /// Checks the ranges; returns the field (under `rig.`) and the message of the first problem.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if !(1..=256).contains(&self.count) {
            return Err(("count", "must be from 1 to 256 cameras".into()));
        }
        self.distance_m.check(0.5, 100.0, " m").map_err(|m| ("distance_m", m))?;
        self.ceiling_height_m
            .check(0.1, 30.0, " m")
            .map_err(|m| ("ceiling_height_m", m))?;
        self.tripod_height_m
            .check(0.1, 30.0, " m")
            .map_err(|m| ("tripod_height_m", m))?;
        self.hfov_deg.check(10.0, 120.0, "°").map_err(|m| ("hfov_deg", m))?;
        if self.resolutions.is_empty() {
            return Err(("resolutions", "must list at least one [width, height]".into()));
        }
        if let Some(r) = self.resolutions.iter().find(|r| r[1] == 0 || r[0] < r[1]) {
            return Err((
                "resolutions",
                format!(
                    "{}×{}: give sensor sizes landscape, width ≥ height > 0 (orientation turns them)",
                    r[0], r[1]
                ),
            ));
        }
        if self.target.iter().any(|v| !v.is_finite()) {
            return Err(("target", "must be finite numbers".into()));
        }
        if !(self.aim_jitter.is_finite() && (0.0..=0.95).contains(&self.aim_jitter)) {
            return Err(("aim_jitter", "must be between 0 and 0.95".into()));
        }
        Ok(())
    }

    /// Draws the rig for `seed` (or the spec's own seed) and what was drawn.
    pub fn build(&self, seed: u64) -> (Rig, RigVariation) {
        let seed = self.seed.unwrap_or(seed);
        let target = Point3::from(self.target);
        let mut r = stream(seed, salt::RIG, 0);
        let layout = match self.layout {
            Layout::Any if r.gen_bool(0.5) => Layout::Wall,
            Layout::Any => Layout::Ring,
            l => l,
        };
        let phase = r.gen_range(0.0..TAU);
        let (dmin, dmax) = self.distance_m.bounds();
        let half_hi = (dmax / std::f64::consts::SQRT_2).max(dmin);
        let walls = [r.gen_range(dmin..=half_hi), r.gen_range(dmin..=half_hi)];
        let n = self.count;
        let mut record = RigVariation {
            seed,
            layout: match layout {
                Layout::Wall => "wall",
                _ => "ring",
            }
            .into(),
            walls_m: (layout == Layout::Wall).then_some(walls),
            walls_turn_deg: (layout == Layout::Wall).then_some(phase.to_degrees()),
            cameras: Vec::with_capacity(n),
        };
        let mut cameras = Vec::with_capacity(n);
        for i in 0..n {
            let mut r = stream(seed, salt::RIG, 1 + i as u64);
            let slot = (i as f64 + r.gen_range(-0.3..0.3)) / n as f64;
            let (azimuth, distance) = match layout {
                Layout::Wall => {
                    let p = on_walls(walls, slot);
                    let (c, s) = (phase.cos(), phase.sin());
                    let p = [c * p[0] - s * p[1], s * p[0] + c * p[1]];
                    let d = p[0].hypot(p[1]).clamp(dmin, dmax);
                    (p[1].atan2(p[0]), d)
                }
                _ => (phase + TAU * slot, self.distance_m.sample(&mut r)),
            };
            let ceiling = match self.mount {
                Mount::Ceiling => true,
                Mount::Tripod => false,
                Mount::Any => r.gen_bool(0.5),
            };
            let height = if ceiling {
                self.ceiling_height_m.sample(&mut r)
            } else {
                self.tripod_height_m.sample(&mut r)
            };
            let portrait = match self.orientation {
                Orientation::Landscape => false,
                Orientation::Portrait => true,
                Orientation::Any => r.gen_bool(0.25),
            };
            let sensor = self.resolutions[r.gen_range(0..self.resolutions.len())];
            let (w, h) = if portrait {
                (sensor[1], sensor[0])
            } else {
                (sensor[0], sensor[1])
            };
            let fov_long = self.hfov_deg.sample(&mut r);
            let position = Point3::new(
                target.x + distance * azimuth.cos(),
                target.y + distance * azimuth.sin(),
                height,
            );
            let f = 0.5 * w.max(h) as f64 / (0.5 * fov_long.to_radians()).tan();
            let cx = 0.5 * (w as f64 - 1.0) + r.gen_range(-0.01..0.01) * w as f64;
            let cy = 0.5 * (h as f64 - 1.0) + r.gen_range(-0.01..0.01) * h as f64;
            let wide = ((fov_long - 30.0) / 50.0).clamp(0.0, 1.0);
            let mut cam = Camera::look_at(format!("cam{i}"), position, target, w, h, 1.0);
            (cam.fx, cam.fy, cam.cx, cam.cy) = (f, f, cx, cy);
            cam.distortion = if self.distortion {
                lens(&mut r, &cam, wide)
            } else {
                Distortion::default()
            };
            let base = cam.rotation;
            // A ceiling camera is aimed down into the volume: the centre shows rather in the
            // upper part of its image.
            let eta_hi = if ceiling { 0.3 } else { 1.0 };
            let (xi, eta) = (r.gen_range(-1.0..1.0), r.gen_range(-1.0..eta_hi));
            let roll = r.gen_range(-3f64..3.0).to_radians();
            // Aim so that the centre appears at (ξ, η) × aim_jitter of the half-image; halve
            // the offset until it is inside with a margin (distortion moves it a little), and
            // in the end aim straight at it.
            let mut aim = [0.0; 3];
            for attempt in 0..=10 {
                let (share, roll) = if attempt < 10 {
                    (self.aim_jitter * 0.5f64.powi(attempt), roll)
                } else {
                    (0.0, 0.0)
                };
                let (x, y) = (xi * share * (0.5 * w as f64) / f, eta * share * (0.5 * h as f64) / f);
                let turn = Rotation3::rotation_between(&Vector3::z(), &Vector3::new(x, y, 1.0))
                    .unwrap_or_else(Rotation3::identity);
                let spin = Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
                let rot: Matrix3<f64> = spin.matrix() * turn.matrix() * base;
                cam.rotation = rot;
                cam.translation = -(rot * position.coords);
                aim = [x.atan().to_degrees(), y.atan().to_degrees(), roll.to_degrees()];
                let down = cam.rotation[(2, 2)] < -0.02;
                if sees_centre(&cam, &target) && (down || !ceiling || attempt == 10) {
                    break;
                }
            }
            let centre = cam.project(&target).unwrap_or(Point2::new(f64::NAN, f64::NAN));
            let hfov = 2.0 * (0.5 * w as f64 / f).atan().to_degrees();
            let d = cam.distortion;
            record.cameras.push(RandomCamera {
                name: cam.name.clone(),
                mount: if ceiling { "ceiling" } else { "tripod" }.into(),
                orientation: if portrait { "portrait" } else { "landscape" }.into(),
                width: w,
                height: h,
                fov_long_deg: fov_long,
                hfov_deg: hfov,
                azimuth_deg: azimuth.to_degrees().rem_euclid(360.0),
                distance_m: distance,
                height_m: height,
                aim_offset_deg: aim,
                centre_px: [centre.x, centre.y],
                distortion: [d.k1, d.k2, d.p1, d.p2, d.k3],
            });
            cameras.push(cam);
        }
        (Rig { cameras }, record)
    }
}

/// The point at `slot` (0–1, wrapping) along the walls of the rectangle ±half[0] × ±half[1].
fn on_walls(half: [f64; 2], slot: f64) -> [f64; 2] {
    let (a, b) = (half[0], half[1]);
    let edges = [2.0 * b, 2.0 * a, 2.0 * b, 2.0 * a];
    let mut s = slot.rem_euclid(1.0) * edges.iter().sum::<f64>();
    let starts = [[a, -b], [a, b], [-a, b], [-a, -b]];
    let dirs = [[0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]];
    for e in 0..4 {
        if s <= edges[e] || e == 3 {
            return [starts[e][0] + dirs[e][0] * s, starts[e][1] + dirs[e][1] * s];
        }
        s -= edges[e];
    }
    unreachable!()
}

/// True when the volume centre projects into the image, 5% of each side inside the edges.
fn sees_centre(cam: &Camera, target: &Point3<f64>) -> bool {
    let Some(uv) = cam.project(target) else { return false };
    let (w, h) = (cam.width as f64, cam.height as f64);
    uv.x > 0.05 * w && uv.x < 0.95 * w && uv.y > 0.05 * h && uv.y < 0.95 * h
}

/// A lens's Brown–Conrady coefficients in the ranges of calibrated machine-vision lenses:
/// barrel (k1 < 0) growing with the field of view (`wide` 0 at 30°, 1 at 80°), a partly
/// compensating k2, small k3 and decentring p1, p2 (OpenCV convention, normalised image
/// coordinates). Redrawn until the model is monotonic past the image corners, bends the
/// corners by at most 15% and inverts to within 1e-6 px there; ideal after 50 failures.
fn lens<R: Rng>(r: &mut R, cam: &Camera, wide: f64) -> Distortion {
    let (w, h) = (cam.width as f64, cam.height as f64);
    let corners = [(-0.5, -0.5), (w - 0.5, -0.5), (-0.5, h - 0.5), (w - 0.5, h - 0.5)];
    for _ in 0..50 {
        let d = Distortion {
            k1: r.gen_range(-(0.08 + 0.3 * wide)..0.05),
            k2: r.gen_range(-0.05..0.25),
            p1: r.gen_range(-1e-3..1e-3),
            p2: r.gen_range(-1e-3..1e-3),
            k3: r.gen_range(-0.05..0.05),
        };
        let mut c = cam.clone();
        c.distortion = d;
        let ok = corners.iter().all(|&(u, v)| {
            // The undistorted corner (normalised), its radius, and back.
            let (x, y) = c.normalised(&Point2::new(u, v));
            let r2 = x * x + y * y;
            let (xd, yd) = d.apply(x, y);
            let back = Point2::new(c.fx * xd + c.cx, c.fy * yd + c.cy);
            let bend = (xd.hypot(yd) / r2.sqrt() - 1.0).abs();
            d.is_monotonic_at(1.21 * r2) && bend <= 0.15 && (back - Point2::new(u, v)).norm() < 1e-6
        });
        if ok {
            return d;
        }
    }
    Distortion::default()
}
