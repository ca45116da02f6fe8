//! The paper's figures (Ringer & Lasenby, ECCV 2002) drawn from one of our own MHT runs, for
//! `trellis demo`: what the cameras see at a frame where the hypotheses disagree, the three
//! best association hypotheses there, and the trellis of hypothesis paths around it. They
//! show the paper's point with our data: the tracker keeps alternatives it is unsure of, and
//! the one that is best at the end need not be the one that looked best at the time.
//!
//! The inputs are what the tracker exposes ([`Hypothesis`], from `Tracker::trellis`), the
//! observations, the rig and the subject model; nothing here reads the truth, except the
//! optional count of right labels printed under each hypothesis. The body's "shadow" is the
//! model's silhouette at a pose: each capsule, sphere and ellipsoid projects to a convex
//! region (the hull of projected surface points), filled grey — vector geometry, so the SVG
//! and PNG of a figure are the same drawing.
use crate::plot::{legend, write_figure, Corner, DrawResult, Figure, Swatch};
use nalgebra::{Point2, Point3, Vector3};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde::Serialize;
use std::path::{Path, PathBuf};
use trellis_model::camera::Camera;
use trellis_model::error::Result;
use trellis_model::shapes::{Shape, ShapeKind};
use trellis_model::subject::{Data, Subject};
use trellis_model::FrameResult;
use trellis_model::Label;
use trellis_model::Rig;
use trellis_tracker::{Hypothesis, Trellis};

/// Size (px) of the camera-views figure, SVG and PNG alike.
pub const CAMERA_VIEWS_SIZE: (u32, u32) = (1500, 900);
/// Size (px) of the three-hypotheses figure.
pub const HYPOTHESES_SIZE: (u32, u32) = (1650, 1180);
/// Size (px) of the trellis figure.
pub const TRELLIS_SIZE: (u32, u32) = (1400, 660);
/// How many of the best hypotheses the figures compare.
pub const TOP: usize = 3;

const SHADOW: RGBColor = RGBColor(200, 200, 200);
const OUTSIDE: RGBColor = RGBColor(236, 236, 236);
const DISPUTED: RGBColor = RGBColor(215, 25, 55);
const PREDICTED: RGBColor = RGBColor(60, 70, 200);
const LEFT: RGBColor = RGBColor(31, 119, 180);
const RIGHT: RGBColor = RGBColor(44, 150, 44);
const FALSE_ALARM: RGBColor = RGBColor(120, 120, 120);
const MERGED: RGBColor = RGBColor(40, 120, 220);
const FINAL: RGBColor = RGBColor(0, 0, 0);
const PARENT: RGBColor = RGBColor(110, 110, 110);
const CHOSEN: RGBColor = RGBColor(255, 238, 160);

/// A number's text with a real minus sign.
fn minus(s: &str) -> String {
    s.replace('-', "−")
}

/// Every frame's retained hypotheses of one run (`Tracker::trellis`), with the tracker's own
/// walk of the best path (`Trellis::best_path_indices`).
pub type Recording = Trellis<Hypothesis>;

/// The frame the figures show, and why.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Choice {
    pub frame: usize,
    /// Rank (0 = best) at that frame of the hypothesis on the final best path: above 0, the
    /// tracker later revised what looked best at the time.
    pub final_rank: usize,
    /// Log-probability of the second-best hypothesis relative to the best (≤ 0).
    pub gap: f64,
    /// Whether the final best path labels that frame otherwise than the single-hypothesis
    /// tracker did.
    pub differs_from_sht: bool,
}

/// Per camera, per detection: whether the first `top` hypotheses give it different labels.
pub fn disputed(hyps: &[Hypothesis], top: usize) -> Vec<Vec<bool>> {
    let top = &hyps[..hyps.len().min(top)];
    let Some(first) = top.first() else {
        return Vec::new();
    };
    first
        .labels
        .iter()
        .enumerate()
        .map(|(c, cam)| {
            (0..cam.len())
                .map(|d| top.iter().any(|h| h.labels[c].get(d) != first.labels[c].get(d)))
                .collect()
        })
        .collect()
}

/// Right labels among `labels` (per camera, per detection) against `truth` (a merged blob
/// is right if labelled with any marker in it), and how many there are.
pub fn right_labels(labels: &[Vec<Option<usize>>], truth: &[Vec<Label>]) -> (usize, usize) {
    let (mut right, mut total) = (0, 0);
    for (l, t) in labels.iter().zip(truth).flat_map(|(l, t)| l.iter().zip(t)) {
        total += 1;
        right += usize::from(match (l, t) {
            (None, Label::FalseAlarm) => true,
            (Some(m), Label::Markers(ms)) => ms.contains(m),
            _ => false,
        });
    }
    (right, total)
}

/// Picks a frame where the hypotheses disagree: at least two solved hypotheses with different
/// labels, at least `margin` frames from either end when the sequence allows. Preferred, in
/// order: the final best path labels it otherwise than the single-hypothesis tracker (`sht`);
/// the final best path went through a hypothesis that was not the best at the time (the
/// tracker revised the frame later); with `truth` (per frame, camera, detection), the
/// revision made the most labels right; three hypotheses to compare; the smallest
/// log-probability gap between the best two.
pub fn choose_frame(
    rec: &Recording,
    sht: Option<&[FrameResult]>,
    truth: Option<&[Vec<Vec<Label>>]>,
    margin: usize,
) -> Option<Choice> {
    let n = rec.len();
    let best = rec.best_path_indices();
    let range = if n > 2 * margin { margin..n - margin } else { 0..n };
    // (differs from the SHT, revised, labels the revision made right, three hypotheses, gap)
    type Preference = (bool, bool, i64, bool, f64);
    let mut out: Option<(Choice, Preference)> = None;
    for k in range {
        let hyps = rec.frame(k);
        if hyps.len() < 2 || hyps[..2].iter().any(|h| h.qpos.is_none()) || hyps[0].labels == hyps[1].labels {
            continue;
        }
        let final_rank = best[k];
        let differs = sht
            .and_then(|s| s.get(k))
            .is_some_and(|s| s.labels != hyps[final_rank].labels);
        let gain = truth.and_then(|t| t.get(k)).map_or(0, |t| {
            right_labels(&hyps[final_rank].labels, t).0 as i64 - right_labels(&hyps[0].labels, t).0 as i64
        });
        let gap = hyps[1].log_prob;
        let key = (differs, final_rank > 0, gain, hyps.len() >= TOP, gap);
        let better = out.as_ref().is_none_or(|(_, b)| {
            (key.0, key.1, key.2, key.3)
                .cmp(&(b.0, b.1, b.2, b.3))
                .then(key.4.total_cmp(&b.4))
                .is_gt()
        });
        if better {
            out = Some((
                Choice {
                    frame: k,
                    final_rank,
                    gap,
                    differs_from_sht: differs,
                },
                key,
            ));
        }
    }
    out.map(|(c, _)| c)
}

/// One frame as the tracker saw it, for the camera-views and hypotheses figures.
pub struct FrameScene<'a> {
    pub subject: &'a Subject,
    pub rig: &'a Rig,
    pub frame: usize,
    pub fps: f64,
    /// Per camera, the frame's detections (input order, as the hypotheses label them).
    pub detections: &'a [Vec<Point2<f64>>],
    /// The frame's hypotheses, best first.
    pub hypotheses: &'a [Hypothesis],
    /// Rank of the hypothesis on the final best path, if known.
    pub final_rank: Option<usize>,
    /// Per camera, per detection, what really made it (only to count right labels).
    pub truth: Option<&'a [Vec<Label>]>,
}

impl FrameScene<'_> {
    fn name(&self, label: Option<usize>) -> String {
        label.map_or_else(
            || "FA".to_string(),
            |m| {
                self.subject
                    .marker_names
                    .get(m)
                    .cloned()
                    .unwrap_or_else(|| m.to_string())
            },
        )
    }

    /// Right labels of hypothesis `h` (all cameras), if the truth is known.
    fn right(&self, h: &Hypothesis) -> Option<(usize, usize)> {
        self.truth.map(|t| right_labels(&h.labels, t))
    }
}

/// Unit-sphere directions sampled for silhouettes.
fn sphere_points() -> Vec<Vector3<f64>> {
    let mut v = vec![Vector3::z(), -Vector3::z()];
    for i in 1..12 {
        let th = std::f64::consts::PI * i as f64 / 12.0;
        for j in 0..24 {
            let ph = std::f64::consts::TAU * j as f64 / 24.0;
            v.push(Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()));
        }
    }
    v
}

/// Convex hull (counter-clockwise, Andrew's monotone chain).
fn hull(mut p: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut h: Vec<(f64, f64)> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = h.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
    }
    h
}

/// The image region of one shape: the hull of its projected surface points (`None` when any
/// part is behind the camera).
fn shape_outline(shape: &Shape, cam: &Camera, dirs: &[Vector3<f64>]) -> Option<Vec<(f64, f64)>> {
    let local: Vec<Vector3<f64>> = match shape.kind {
        ShapeKind::Sphere { radius } => dirs.iter().map(|d| d * radius).collect(),
        // The hull of the two end spheres is the capsule.
        ShapeKind::Capsule { radius, half_length } => dirs
            .iter()
            .flat_map(|d| [-1.0, 1.0].map(|s| d * radius + Vector3::z() * (s * half_length)))
            .collect(),
        ShapeKind::Ellipsoid { radii } => dirs.iter().map(|d| d.component_mul(&radii)).collect(),
    };
    let pts = local
        .iter()
        .map(|l| cam.project(&(shape.centre + shape.rotation * l)).map(|p| (p.x, p.y)))
        .collect::<Option<Vec<_>>>()?;
    Some(hull(pts))
}

/// A pose as one camera sees it: the silhouette polygons and each marker's projection.
#[derive(Clone, Debug, Default)]
struct Projected {
    shadow: Vec<Vec<(f64, f64)>>,
    markers: Vec<Option<(f64, f64)>>,
}

fn project_pose(subject: &Subject, data: &mut Data, cam: &Camera, qpos: &[f64], dirs: &[Vector3<f64>]) -> Projected {
    subject.set_pose(data, qpos);
    let shadow = subject
        .shapes(data)
        .iter()
        .filter_map(|s| shape_outline(s, cam, dirs))
        .collect();
    let markers = subject
        .markers(data)
        .iter()
        .map(|m: &Point3<f64>| cam.project(m).map(|p| (p.x, p.y)))
        .collect();
    Projected { shadow, markers }
}

/// Image rectangle `[x0, y0, x1, y1]` holding `pts` with a margin, widened to `aspect`
/// (width / height).
fn crop(pts: &[(f64, f64)], cam: &Camera, aspect: f64) -> [f64; 4] {
    let (w, h) = (cam.width as f64, cam.height as f64);
    let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for &(x, y) in pts.iter().filter(|p| p.0.is_finite() && p.1.is_finite()) {
        b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
    }
    if !b[0].is_finite() {
        b = [0.0, 0.0, w, h];
    }
    // Not much beyond the image, and at least a quarter of it across.
    let m = 36.0;
    let mut r = [
        (b[0] - m).max(-0.1 * w),
        (b[1] - m).max(-0.1 * h),
        (b[2] + m).min(1.1 * w),
        (b[3] + m).min(1.1 * h),
    ];
    let (cx, cy) = (0.5 * (r[0] + r[2]), 0.5 * (r[1] + r[3]));
    let (mut rw, mut rh) = ((r[2] - r[0]).max(0.25 * w), (r[3] - r[1]).max(0.25 * h));
    if rw / rh < aspect {
        rw = rh * aspect;
    } else {
        rh = rw / aspect;
    }
    r = [cx - rw / 2.0, cy - rh / 2.0, cx + rw / 2.0, cy + rh / 2.0];
    r
}

/// Skeleton lines between markers of the `paper15` set (others are drawn without lines).
const BONES: [(&str, &str); 16] = [
    ("HEAD", "LSHO"),
    ("HEAD", "RSHO"),
    ("LSHO", "RSHO"),
    ("LSHO", "LELB"),
    ("LELB", "LWRA"),
    ("RSHO", "RELB"),
    ("RELB", "RWRA"),
    ("LSHO", "LHIP"),
    ("RSHO", "RHIP"),
    ("LHIP", "RHIP"),
    ("LHIP", "LKNE"),
    ("LKNE", "LANK"),
    ("LANK", "LTOE"),
    ("RHIP", "RKNE"),
    ("RKNE", "RANK"),
    ("RANK", "RTOE"),
];

fn side_colour(name: &str) -> RGBColor {
    match name.as_bytes().first() {
        Some(b'L') => LEFT,
        Some(b'R') => RIGHT,
        _ => RGBColor(60, 60, 60),
    }
}

type ImageChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart in image pixels (y down) over `crop`, on `area`: grey outside the image, white
/// inside, and a thin frame.
fn image_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    crop: [f64; 4],
    cam: &Camera,
) -> std::result::Result<ImageChart<'a, DB>, Box<dyn std::error::Error + Send + Sync>>
where
    DB::ErrorType: 'static,
{
    let chart = ChartBuilder::on(area)
        .margin(1)
        .build_cartesian_2d(crop[0]..crop[2], -crop[3]..-crop[1])?;
    let (w, h) = (cam.width as f64, cam.height as f64);
    chart.plotting_area().draw(&Rectangle::new(
        [(crop[0], -crop[1]), (crop[2], -crop[3])],
        OUTSIDE.filled(),
    ))?;
    chart
        .plotting_area()
        .draw(&Rectangle::new([(0.0, 0.0), (w, -h)], WHITE.filled()))?;
    chart.plotting_area().draw(&Rectangle::new(
        [(0.0, 0.0), (w, -h)],
        RGBColor(150, 150, 150).stroke_width(1),
    ))?;
    Ok(chart)
}

fn draw_frame<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    area.draw(&Rectangle::new(
        [(0, 0), (w as i32 - 1, h as i32 - 1)],
        RGBColor(90, 90, 90).stroke_width(1),
    ))?;
    Ok(())
}

fn draw_shadow<DB: DrawingBackend>(chart: &ImageChart<DB>, p: &Projected) -> DrawResult
where
    DB::ErrorType: 'static,
{
    for poly in &p.shadow {
        let pts: Vec<(f64, f64)> = poly.iter().map(|&(x, y)| (x, -y)).collect();
        chart.plotting_area().draw(&Polygon::new(pts, SHADOW.filled()))?;
    }
    Ok(())
}

/// One text label to place beside a point (pixel coordinates of the backend).
struct Tag {
    at: (i32, i32),
    text: String,
    style: TextStyle<'static>,
}

/// Places each tag beside its point where it overlaps no earlier tag and no point (greedy,
/// eight candidate positions), and draws it on `area` (whose origin is the backend's).
fn place_tags<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, tags: &[Tag], points: &[(i32, i32)]) -> DrawResult
where
    DB::ErrorType: 'static,
{
    type Box2 = (i32, i32, i32, i32);
    let overlap = |a: Box2, b: Box2| {
        let w = (a.2.min(b.2) - a.0.max(b.0)).max(0);
        let h = (a.3.min(b.3) - a.1.max(b.1)).max(0);
        w * h
    };
    let base = area.get_base_pixel();
    let mut taken: Vec<Box2> = points.iter().map(|&(x, y)| (x - 11, y - 11, x + 11, y + 11)).collect();
    for t in tags {
        let (w, h) = area.estimate_text_size(&t.text, &t.style)?;
        let (w, h) = (w as i32, h as i32);
        let (x, y) = t.at;
        let offsets = [
            (12, -h / 2),
            (10, -h - 6),
            (10, 6),
            (-w - 12, -h / 2),
            (-w - 10, -h - 6),
            (-w - 10, 6),
            (-w / 2, -h - 12),
            (-w / 2, 12),
        ];
        let (mut best, mut best_cost) = ((x + 12, y - h / 2), i32::MAX);
        for (dx, dy) in offsets {
            let b = (x + dx, y + dy, x + dx + w, y + dy + h);
            let cost: i32 = taken.iter().map(|&o| overlap(b, o)).sum();
            if cost < best_cost {
                (best, best_cost) = ((b.0, b.1), cost);
            }
            if cost == 0 {
                break;
            }
        }
        taken.push((best.0, best.1, best.0 + w, best.1 + h));
        area.draw(&Text::new(
            t.text.clone(),
            (best.0 - base.0, best.1 - base.1),
            t.style.clone().pos(Pos::new(HPos::Left, VPos::Top)),
        ))?;
    }
    Ok(())
}

/// Geometry of one camera for the frame figures.
struct CameraPanel {
    cam: Camera,
    crop: [f64; 4],
    detections: Vec<(f64, f64)>,
    /// Per hypothesis (best first, up to [`TOP`]): solved pose and predicted pose.
    solved: Vec<Projected>,
    predicted: Vec<Option<Projected>>,
    disputed: Vec<bool>,
}

fn panels(scene: &FrameScene, aspect: f64) -> Vec<CameraPanel> {
    let dirs = sphere_points();
    let mut data = scene.subject.data();
    let top = &scene.hypotheses[..scene.hypotheses.len().min(TOP)];
    let disputed = disputed(scene.hypotheses, TOP);
    scene
        .rig
        .cameras
        .iter()
        .enumerate()
        .map(|(c, cam)| {
            let solved: Vec<Projected> = top
                .iter()
                .map(|h| {
                    h.qpos.as_deref().map_or_else(Projected::default, |q| {
                        project_pose(scene.subject, &mut data, cam, q, &dirs)
                    })
                })
                .collect();
            let predicted: Vec<Option<Projected>> = top
                .iter()
                .map(|h| {
                    h.predicted
                        .as_deref()
                        .map(|q| project_pose(scene.subject, &mut data, cam, q, &dirs))
                })
                .collect();
            let detections: Vec<(f64, f64)> = scene
                .detections
                .get(c)
                .map_or_else(Vec::new, |d| d.iter().map(|p| (p.x, p.y)).collect());
            // Frame the body: its silhouettes, the predicted markers and the detections any
            // hypothesis gives a marker.
            let mut pts: Vec<(f64, f64)> = solved.iter().flat_map(|p| p.shadow.iter().flatten().copied()).collect();
            pts.extend(
                predicted
                    .iter()
                    .flatten()
                    .flat_map(|p| p.markers.iter().flatten().copied()),
            );
            for (d, &p) in detections.iter().enumerate() {
                if top
                    .iter()
                    .any(|h| h.labels.get(c).and_then(|l| l.get(d)).is_some_and(Option::is_some))
                {
                    pts.push(p);
                }
            }
            CameraPanel {
                crop: crop(&pts, cam, aspect),
                cam: cam.clone(),
                detections,
                solved,
                predicted,
                disputed: disputed.get(c).cloned().unwrap_or_default(),
            }
        })
        .collect()
}

fn inside(crop: &[f64; 4], p: (f64, f64)) -> bool {
    p.0 >= crop[0] && p.0 <= crop[2] && p.1 >= crop[1] && p.1 <= crop[3]
}

/// Each camera's view at the frame: the detections as circles labelled with the best
/// hypothesis' markers, the markers predicted from its parent as crosses, the body's shadow at
/// its solved pose, and red rings where the best hypotheses label a detection differently.
pub struct CameraViews {
    title: String,
    panels: Vec<CameraPanel>,
    labels: Vec<Vec<String>>,
    captions: Vec<String>,
}

impl CameraViews {
    pub fn new(scene: &FrameScene) -> CameraViews {
        let n = scene.rig.cameras.len().max(1) as f64;
        let (w, h) = CAMERA_VIEWS_SIZE;
        let aspect = (w as f64 / n - 16.0) / (h as f64 - 200.0);
        let panels = panels(scene, aspect);
        let best = &scene.hypotheses[0];
        let labels: Vec<Vec<String>> = best
            .labels
            .iter()
            .map(|c| c.iter().map(|&l| scene.name(l)).collect())
            .collect();
        let n_disputed: usize = panels.iter().map(|p| p.disputed.iter().filter(|&&d| d).count()).sum();
        let n_dets: usize = panels.iter().map(|p| p.detections.len()).sum();
        let captions = panels
            .iter()
            .enumerate()
            .map(|(c, p)| {
                let fa = best.labels[c].iter().filter(|l| l.is_none()).count();
                let off = p.detections.iter().filter(|&&d| !inside(&p.crop, d)).count();
                let mut s = format!(
                    "{}: {} detections, {} labelled FA, {} disputed",
                    p.cam.name,
                    p.detections.len(),
                    fa,
                    p.disputed.iter().filter(|&&d| d).count()
                );
                if off > 0 {
                    s += &format!(" ({off} outside this crop)");
                }
                s
            })
            .collect();
        let title = format!(
            "Frame {} ({:.2} s): the {} best hypotheses label {} of {} detections differently",
            scene.frame,
            scene.frame as f64 / scene.fps,
            scene.hypotheses.len().min(TOP),
            n_disputed,
            n_dets
        );
        CameraViews {
            title,
            panels,
            labels,
            captions,
        }
    }
}

/// Fills `root` white, centres `title` in a band `band` px high at the top, and returns the
/// area below it.
fn titled<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    band: u32,
    size: u32,
) -> std::result::Result<DrawingArea<DB, Shift>, Box<dyn std::error::Error + Send + Sync>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (top, rest) = root.split_vertically(band);
    top.draw(&Text::new(
        title.to_string(),
        (top.dim_in_pixel().0 as i32 / 2, band as i32 / 2),
        ("sans-serif", size)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Center)),
    ))?;
    Ok(rest)
}

impl Figure for CameraViews {
    fn size(&self) -> (u32, u32) {
        CAMERA_VIEWS_SIZE
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let rest = titled(root, &self.title, 56, 24)?;
        let (body, foot) = rest.split_vertically(rest.dim_in_pixel().1 - 84);
        let cols = body.split_evenly((1, self.panels.len().max(1)));
        for ((area, p), (labels, caption)) in cols
            .iter()
            .zip(&self.panels)
            .zip(self.labels.iter().zip(&self.captions))
        {
            let area = area.margin(0, 8, 8, 8);
            let (cap, view) = area.split_vertically(30);
            cap.draw(&Text::new(
                caption.clone(),
                (4, 15),
                ("sans-serif", 17)
                    .into_font()
                    .color(&BLACK)
                    .pos(Pos::new(HPos::Left, VPos::Center)),
            ))?;
            let chart = image_chart(&view, p.crop, &p.cam)?;
            if let Some(s) = p.solved.first() {
                draw_shadow(&chart, s)?;
            }
            let plot = chart.plotting_area();
            if let Some(Some(pred)) = p.predicted.first() {
                for &(x, y) in pred.markers.iter().flatten() {
                    plot.draw(&Cross::new((x, -y), 6, PREDICTED.stroke_width(2)))?;
                }
            }
            let mut tags = Vec::new();
            let mut points = Vec::new();
            for (d, &(x, y)) in p.detections.iter().enumerate() {
                if !inside(&p.crop, (x, y)) {
                    continue;
                }
                let disputed = p.disputed.get(d).copied().unwrap_or(false);
                let label = labels.get(d).cloned().unwrap_or_default();
                let fa = label == "FA";
                plot.draw(&Circle::new((x, -y), 6, BLACK.stroke_width(2)))?;
                if disputed {
                    plot.draw(&Circle::new((x, -y), 12, DISPUTED.stroke_width(3)))?;
                }
                let colour = if disputed {
                    DISPUTED
                } else if fa {
                    FALSE_ALARM
                } else {
                    BLACK
                };
                let font = if disputed {
                    ("sans-serif", 16, FontStyle::Bold).into_font()
                } else {
                    ("sans-serif", 15).into_font()
                };
                let at = chart.backend_coord(&(x, -y));
                points.push(at);
                tags.push(Tag {
                    at,
                    text: label,
                    style: font.color(&colour),
                });
            }
            place_tags(root, &tags, &points)?;
            draw_frame(&view)?;
        }
        let entries = vec![
            (
                Swatch::Circle(BLACK.stroke_width(2)),
                "detection, labelled with the best hypothesis' marker (FA: false alarm)".to_string(),
            ),
            (
                Swatch::Cross(PREDICTED.stroke_width(2)),
                "markers predicted for the best hypothesis (from its parent)".to_string(),
            ),
            (
                Swatch::Patch(SHADOW.to_rgba()),
                "the body model's silhouette at the best hypothesis' solved pose".to_string(),
            ),
            (
                Swatch::Circle(DISPUTED.stroke_width(3)),
                format!("disputed: the {TOP} best hypotheses label it differently"),
            ),
        ];
        legend(&foot, (16, 10), Corner::TopLeft, &entries, 16, 2)?;
        Ok(())
    }
}

/// The best [`TOP`] association hypotheses side by side (columns), every camera a row: each
/// panel shows that hypothesis' labels, its solved pose (shadow and skeleton) and, in the
/// heading, its log-probability relative to the best; labels that differ from the best
/// hypothesis' are red.
pub struct TopHypotheses {
    title: String,
    panels: Vec<CameraPanel>,
    columns: Vec<Column>,
    /// Per marker, its name (for the skeleton lines).
    bones: Vec<(usize, usize)>,
    names: Vec<String>,
}

/// One hypothesis' column of [`TopHypotheses`].
struct Column {
    head: String,
    notes: String,
    /// Per camera, per detection: label, and whether it differs from the best hypothesis'.
    labels: Vec<Vec<(String, bool)>>,
}

impl TopHypotheses {
    pub fn new(scene: &FrameScene) -> TopHypotheses {
        let top = &scene.hypotheses[..scene.hypotheses.len().min(TOP)];
        let (w, h) = HYPOTHESES_SIZE;
        let rows = scene.rig.cameras.len().max(1) as f64;
        let aspect = (w as f64 / TOP as f64 - 16.0) / ((h as f64 - 170.0) / rows - 8.0);
        let panels = panels(scene, aspect);
        let best = &top[0];
        let columns = top
            .iter()
            .enumerate()
            .map(|(i, hyp)| {
                let head = if i == 0 {
                    "#1: the best at this frame".to_string()
                } else {
                    format!("#{}: Δ log p = {}", i + 1, minus(&format!("{:.2}", hyp.log_prob)))
                };
                let mut notes = Vec::new();
                if scene.final_rank == Some(i) {
                    notes.push("on the final best path".to_string());
                }
                if let Some((r, t)) = scene.right(hyp) {
                    notes.push(format!("{r} of {t} labels right (truth)"));
                }
                let labels = hyp
                    .labels
                    .iter()
                    .enumerate()
                    .map(|(c, ls)| {
                        ls.iter()
                            .enumerate()
                            .map(|(d, &l)| (scene.name(l), best.labels[c].get(d) != Some(&l)))
                            .collect()
                    })
                    .collect();
                Column {
                    head,
                    notes: notes.join(" · "),
                    labels,
                }
            })
            .collect();
        let names = scene.subject.marker_names.clone();
        let idx = |n: &str| names.iter().position(|m| m == n);
        let bones = BONES.iter().filter_map(|(a, b)| Some((idx(a)?, idx(b)?))).collect();
        let title = format!(
            "Frame {} ({:.2} s): the {} best association hypotheses (red: a label that differs from #1)",
            scene.frame,
            scene.frame as f64 / scene.fps,
            top.len()
        );
        TopHypotheses {
            title,
            panels,
            columns,
            bones,
            names,
        }
    }
}

impl Figure for TopHypotheses {
    fn size(&self) -> (u32, u32) {
        HYPOTHESES_SIZE
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let rest = titled(root, &self.title, 50, 23)?;
        let (heads, rest) = rest.split_vertically(52);
        let (body, foot) = rest.split_vertically(rest.dim_in_pixel().1 - 66);
        for (area, col) in heads.split_evenly((1, TOP)).iter().zip(&self.columns) {
            let x = area.dim_in_pixel().0 as i32 / 2;
            area.draw(&Text::new(
                col.head.clone(),
                (x, 14),
                ("sans-serif", 19, FontStyle::Bold)
                    .into_font()
                    .color(&BLACK)
                    .pos(Pos::new(HPos::Center, VPos::Center)),
            ))?;
            area.draw(&Text::new(
                col.notes.clone(),
                (x, 38),
                ("sans-serif", 16)
                    .into_font()
                    .color(&RGBColor(40, 40, 40))
                    .pos(Pos::new(HPos::Center, VPos::Center)),
            ))?;
        }
        let grid = body.split_evenly((self.panels.len().max(1), TOP));
        for (c, p) in self.panels.iter().enumerate() {
            for (i, col) in self.columns.iter().enumerate() {
                let area = grid[c * TOP + i].margin(4, 4, 8, 8);
                let chart = image_chart(&area, p.crop, &p.cam)?;
                let plot = chart.plotting_area();
                let solved = &p.solved[i];
                draw_shadow(&chart, solved)?;
                for &(a, b) in &self.bones {
                    if let (Some(Some(pa)), Some(Some(pb))) = (solved.markers.get(a), solved.markers.get(b)) {
                        let colour = side_colour(&self.names[a]).mix(0.8);
                        plot.draw(&PathElement::new(
                            vec![(pa.0, -pa.1), (pb.0, -pb.1)],
                            colour.stroke_width(2),
                        ))?;
                    }
                }
                let mut tags = Vec::new();
                let mut points = Vec::new();
                for (d, &(x, y)) in p.detections.iter().enumerate() {
                    if !inside(&p.crop, (x, y)) {
                        continue;
                    }
                    let (label, differs) = col.labels[c].get(d).cloned().unwrap_or_default();
                    let fa = label == "FA";
                    let colour = if differs {
                        DISPUTED
                    } else if fa {
                        FALSE_ALARM
                    } else {
                        side_colour(&label)
                    };
                    plot.draw(&Circle::new((x, -y), 5, colour.stroke_width(2)))?;
                    if differs {
                        plot.draw(&Circle::new((x, -y), 10, DISPUTED.stroke_width(2)))?;
                    }
                    let font = if differs {
                        ("sans-serif", 15, FontStyle::Bold).into_font()
                    } else {
                        ("sans-serif", 14).into_font()
                    };
                    let at = chart.backend_coord(&(x, -y));
                    points.push(at);
                    tags.push(Tag {
                        at,
                        text: label,
                        style: font.color(&colour),
                    });
                }
                place_tags(root, &tags, &points)?;
                area.draw(&Text::new(
                    p.cam.name.clone(),
                    (8, 6),
                    ("sans-serif", 15).into_font().color(&RGBColor(90, 90, 90)),
                ))?;
                draw_frame(&area)?;
            }
        }
        let entries = vec![
            (
                Swatch::Line(LEFT.stroke_width(2)),
                "left side (labels and skeleton)".to_string(),
            ),
            (Swatch::Line(RIGHT.stroke_width(2)), "right side".to_string()),
            (
                Swatch::Circle(DISPUTED.stroke_width(2)),
                "label differs from #1".to_string(),
            ),
            (
                Swatch::Patch(SHADOW.to_rgba()),
                "silhouette at the hypothesis' solved pose".to_string(),
            ),
        ];
        legend(
            &foot,
            (foot.dim_in_pixel().0 as i32 / 2, 10),
            Corner::Top,
            &entries,
            16,
            4,
        )?;
        Ok(())
    }
}

/// The trellis of hypothesis paths over a window of frames: x = frame, y = rank (best on
/// top), an edge from each hypothesis to its parent, the final best path bold, and dashed
/// edges for candidates that merged into a hypothesis with the same association (from their
/// parent to the hypothesis they merged into).
pub struct TrellisFigure {
    title: String,
    first: usize,
    frames: Vec<Vec<Hypothesis>>,
    best: Vec<usize>,
    chosen: usize,
    states: usize,
}

impl TrellisFigure {
    /// Frames `window` of `rec` around `chosen`.
    pub fn new(rec: &Recording, window: std::ops::Range<usize>, chosen: usize, fps: f64) -> TrellisFigure {
        let best = rec.best_path_indices();
        let window = window.start.min(rec.len())..window.end.min(rec.len());
        let frames = rec.frames()[window.clone()].to_vec();
        let states = frames.iter().map(Vec::len).max().unwrap_or(1).max(1);
        TrellisFigure {
            title: format!(
                "The trellis of hypothesis paths, frames {}–{} ({:.2}–{:.2} s)",
                window.start,
                window.end.saturating_sub(1),
                window.start as f64 / fps,
                window.end.saturating_sub(1) as f64 / fps
            ),
            first: window.start,
            best: best[window].to_vec(),
            frames,
            chosen,
            states,
        }
    }
}

impl Figure for TrellisFigure {
    fn size(&self) -> (u32, u32) {
        TRELLIS_SIZE
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let (plot_area, foot) = root.split_vertically(TRELLIS_SIZE.1 - 64);
        let n = self.frames.len();
        let (x0, x1) = (self.first as f64 - 0.6, (self.first + n) as f64 - 0.4);
        let ymax = self.states as f64;
        let mut chart = ChartBuilder::on(&plot_area)
            .caption(self.title.clone(), ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(46)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, -(ymax - 0.4)..0.6)?;
        let states = self.states;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(n + 1)
            .y_labels(2 * states + 1)
            .x_label_formatter(&|x| {
                if (x - x.round()).abs() < 1e-6 {
                    format!("{}", x.round() as i64)
                } else {
                    String::new()
                }
            })
            .y_label_formatter(&|y| {
                let r = -y;
                if (r - r.round()).abs() < 1e-6 && r.round() >= 0.0 && (r.round() as usize) < states {
                    format!("#{}", r.round() as usize + 1)
                } else {
                    String::new()
                }
            })
            .x_desc("frame")
            .y_desc("rank at its frame (below: log p − the frame's best)")
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .draw()?;
        let plot = chart.plotting_area();
        // The chosen frame.
        let c = self.chosen as f64;
        plot.draw(&Rectangle::new(
            [(c - 0.4, 0.55), (c + 0.4, -(ymax - 0.45))],
            CHOSEN.filled(),
        ))?;
        let pos = |k: usize, i: usize| ((self.first + k) as f64, -(i as f64));
        // Edges: to parents (thin), merged candidates (dashed), the final path (bold, last).
        for (k, hyps) in self.frames.iter().enumerate().skip(1) {
            for (i, h) in hyps.iter().enumerate() {
                for p in h.merged.iter().filter_map(|m| m.0) {
                    plot.draw(&DashedPathElement::new(
                        [pos(k - 1, p), pos(k, i)],
                        6,
                        6,
                        MERGED.mix(0.6).stroke_width(2),
                    ))?;
                }
                if let Some(p) = h.parent {
                    plot.draw(&PathElement::new(
                        vec![pos(k - 1, p), pos(k, i)],
                        PARENT.stroke_width(2),
                    ))?;
                }
            }
        }
        let path: Vec<(f64, f64)> = self.best.iter().enumerate().map(|(k, &i)| pos(k, i)).collect();
        plot.draw(&PathElement::new(path, FINAL.stroke_width(5)))?;
        // Nodes, shaded by log-probability relative to the frame's best, with its value.
        for (k, hyps) in self.frames.iter().enumerate() {
            for (i, h) in hyps.iter().enumerate() {
                let t = (-h.log_prob / 20.0).clamp(0.0, 1.0);
                let shade = RGBColor(
                    (40.0 + 200.0 * t) as u8,
                    (90.0 + 150.0 * t) as u8,
                    (160.0 + 85.0 * t) as u8,
                );
                let on_path = self.best[k] == i;
                plot.draw(&Circle::new(pos(k, i), 11, shade.filled()))?;
                plot.draw(&Circle::new(
                    pos(k, i),
                    11,
                    if on_path {
                        FINAL.stroke_width(3)
                    } else {
                        BLACK.stroke_width(1)
                    },
                ))?;
                let text = if i == 0 {
                    "0".to_string()
                } else {
                    minus(&format!("{:.1}", h.log_prob))
                };
                let style = ("sans-serif", 14).into_font().color(&RGBColor(50, 50, 50));
                let (w, h) = root.estimate_text_size(&text, &style)?;
                let (px, py) = chart.backend_coord(&pos(k, i));
                let (x, y) = (px - w as i32 / 2, py + 16);
                root.draw(&Rectangle::new(
                    [(x - 2, y - 1), (x + w as i32 + 2, y + h as i32 + 1)],
                    WHITE.mix(0.85).filled(),
                ))?;
                root.draw(&Text::new(text, (x, y), style.pos(Pos::new(HPos::Left, VPos::Top))))?;
            }
        }
        let entries = vec![
            (Swatch::Line(FINAL.stroke_width(5)), "final best path".to_string()),
            (
                Swatch::Line(PARENT.stroke_width(2)),
                "hypothesis and its parent".to_string(),
            ),
            (
                Swatch::Dashed(MERGED.mix(0.6).stroke_width(2)),
                "candidate that merged into it (same association)".to_string(),
            ),
            (
                Swatch::Patch(CHOSEN.to_rgba()),
                "the frame of the other figures".to_string(),
            ),
        ];
        legend(
            &foot,
            (foot.dim_in_pixel().0 as i32 / 2, 10),
            Corner::Top,
            &entries,
            16,
            4,
        )?;
        Ok(())
    }
}

/// Writes `stem.svg` (and `.png`) of [`CameraViews`].
pub fn camera_views(stem: &Path, scene: &FrameScene) -> Result<Vec<PathBuf>> {
    write_figure(stem, &CameraViews::new(scene))
}

/// Writes `stem.svg` (and `.png`) of [`TopHypotheses`].
pub fn top_hypotheses(stem: &Path, scene: &FrameScene) -> Result<Vec<PathBuf>> {
    write_figure(stem, &TopHypotheses::new(scene))
}

/// Writes `stem.svg` (and `.png`) of [`TrellisFigure`].
pub fn trellis(
    stem: &Path,
    rec: &Recording,
    window: std::ops::Range<usize>,
    chosen: usize,
    fps: f64,
) -> Result<Vec<PathBuf>> {
    write_figure(stem, &TrellisFigure::new(rec, window, chosen, fps))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hyp(parent: Option<usize>, labels: Vec<Vec<Option<usize>>>, log_prob: f64) -> Hypothesis {
        Hypothesis {
            parent,
            qpos: Some(vec![0.0]),
            predicted: None,
            labels,
            log_prob,
            merged: Vec::new(),
        }
    }

    #[test]
    fn hull_of_a_square_with_inner_points() {
        let h = hull(vec![
            (0.0, 0.0),
            (1.0, 0.0),
            (1.0, 1.0),
            (0.0, 1.0),
            (0.5, 0.5),
            (0.2, 0.7),
        ]);
        assert_eq!(h.len(), 4, "{h:?}");
        assert!(!h.contains(&(0.5, 0.5)));
    }

    #[test]
    fn the_best_path_follows_parents_and_the_choice_prefers_a_revised_close_frame() {
        let a = vec![vec![Some(0), Some(1)]];
        let b = vec![vec![Some(1), Some(0)]];
        // Frame 1: the later winner is #2 (a close call); frame 2: its child is the best.
        let rec = Recording::from_frames(vec![
            vec![hyp(None, a.clone(), 0.0)],
            vec![hyp(Some(0), a.clone(), 0.0), hyp(Some(0), b.clone(), -0.5)],
            vec![hyp(Some(1), b.clone(), 0.0), hyp(Some(0), a.clone(), -3.0)],
            vec![hyp(Some(0), b.clone(), 0.0), hyp(Some(1), a.clone(), -4.0)],
        ]);
        assert_eq!(rec.best_path_indices(), vec![0, 1, 0, 0]);
        let c = choose_frame(&rec, None, None, 0).unwrap();
        assert_eq!((c.frame, c.final_rank), (1, 1));
        assert_eq!(disputed(rec.frame(1), TOP), vec![vec![true, true]]);
        // A single-hypothesis run that labelled frame 3 otherwise is preferred over revision.
        let sht: Vec<FrameResult> = (0..4)
            .map(|k| FrameResult {
                qpos: None,
                labels: if k == 3 {
                    a.clone()
                } else {
                    rec.frame(k)[rec.best_path_indices()[k]].labels.clone()
                },
            })
            .collect();
        let c = choose_frame(&rec, Some(&sht), None, 0).unwrap();
        assert_eq!((c.frame, c.differs_from_sht), (3, true));
    }
}
