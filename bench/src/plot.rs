//! Figures, each written twice: SVG (text, opens in any browser) and PNG (for the README, an
//! issue or a slide). Both come from one drawing routine per figure ([`Figure`]), so they
//! always show the same thing.
//!
//! PNG needs a font to rasterise text. plotters' `ab_glyph` feature does that in pure Rust
//! from a font registered at run time; the font is DejaVu Sans from Debian's
//! `fonts-dejavu-core` ([`FONT_PATH`], or the file named by `TRELLIS_FONT`; `scripts/setup.sh`
//! installs it). Without it PNGs are skipped, [`font`] says why, and the SVGs are still
//! written: their text is laid out with a rough width estimate (a browser draws it with its
//! own sans-serif anyway). For that, SVGs are drawn through [`SvgText`], and legends are drawn
//! by [`legend`] rather than plotters' series labels, whose layout would need the font.
//!
//! Every file is encoded in memory and written with `write_atomic`, so a failed run never
//! leaves a half-written figure.
use crate::summary::p10;
use crate::sweep::{CellSummary, Run, TrackerKind};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{register_font, FontStyle};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use trellis_model::error::{write_atomic, Error, Result};

/// Where Debian's `fonts-dejavu-core` puts the font the PNGs are drawn with.
pub const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
/// Environment variable naming another TrueType font file to use instead.
pub const FONT_ENV: &str = "TRELLIS_FONT";

/// What a figure's drawing routine returns.
pub type DrawResult = std::result::Result<(), Box<dyn std::error::Error + Send + Sync>>;

static FONT: OnceLock<std::result::Result<(), String>> = OnceLock::new();

/// Loads and registers the font once per process. `Err` says why PNGs cannot be drawn.
pub fn font() -> std::result::Result<(), &'static str> {
    FONT.get_or_init(load_font).as_ref().map(|_| ()).map_err(String::as_str)
}

fn load_font() -> std::result::Result<(), String> {
    let path = std::env::var_os(FONT_ENV).map_or_else(|| PathBuf::from(FONT_PATH), PathBuf::from);
    let leak = |p: &Path| std::fs::read(p).map(|b| &*Box::leak(b.into_boxed_slice()));
    let regular = leak(&path).map_err(|e| {
        format!(
            "no font at {} ({e}): figures are written as SVG only; install Debian's fonts-dejavu-core \
             (scripts/setup.sh does) for PNG",
            path.display()
        )
    })?;
    register_font("sans-serif", FontStyle::Normal, regular).map_err(|_| {
        format!(
            "{} is not a usable font: figures are written as SVG only",
            path.display()
        )
    })?;
    // The bold face beside it, if there is one (else bold text falls back to the regular face).
    if let Some(stem) = path.file_stem().and_then(|s| s.to_str()) {
        if let Ok(bold) = leak(&path.with_file_name(format!("{stem}-Bold.ttf"))) {
            let _ = register_font("sans-serif", FontStyle::Bold, bold);
        }
    }
    Ok(())
}

/// A figure: its size in pixels and one drawing routine for every backend.
pub trait Figure {
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static;
}

fn with_extension(stem: &Path, ext: &str) -> PathBuf {
    let mut s = stem.as_os_str().to_owned();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

/// Draws `fig` into `stem.svg` and, when the font is there, `stem.png`; returns the files
/// written.
pub fn write_figure<F: Figure>(stem: &Path, fig: &F) -> Result<Vec<PathBuf>> {
    let (w, h) = fig.size();
    let svg_path = with_extension(stem, "svg");
    let fail =
        |path: &Path, e: &dyn std::fmt::Display| Error::Model(format!("{}: drawing failed: {e}", path.display()));
    let mut svg = String::new();
    {
        let root = SvgText(SVGBackend::with_string(&mut svg, (w, h))).into_drawing_area();
        fig.draw(&root).map_err(|e| fail(&svg_path, &e))?;
        root.present().map_err(|e| fail(&svg_path, &e))?;
    }
    write_atomic(&svg_path, svg.as_bytes())?;
    let mut written = vec![svg_path];
    if font().is_ok() {
        let png_path = with_extension(stem, "png");
        let mut rgb = vec![0u8; w as usize * h as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
            fig.draw(&root).map_err(|e| fail(&png_path, &e))?;
            root.present().map_err(|e| fail(&png_path, &e))?;
        }
        write_atomic(&png_path, &encode_png(&png_path, w, h, &rgb)?)?;
        written.push(png_path);
    }
    Ok(written)
}

/// PNG bytes of an 8-bit RGB image.
fn encode_png(path: &Path, w: u32, h: u32, rgb: &[u8]) -> Result<Vec<u8>> {
    use image::ImageEncoder;
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::invalid(path, "png", e.to_string()))?;
    Ok(bytes)
}

/// The SVG backend, with text laid out by a rough estimate when no font is registered (with
/// `ab_glyph`, plotters measures text with the registered font only, and would fail).
pub struct SvgText<'a>(pub SVGBackend<'a>);

mod svg_text {
    use super::SvgText;
    use plotters_backend::{
        BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingBackend, DrawingErrorKind, FontFamily,
        FontTransform,
    };

    /// A text style whose layout falls back to an estimate (0.6 em per character).
    struct Estimated<'s, S>(&'s S);

    impl<S: BackendTextStyle> BackendTextStyle for Estimated<'_, S> {
        type FontError = S::FontError;
        fn color(&self) -> BackendColor {
            self.0.color()
        }
        fn size(&self) -> f64 {
            self.0.size()
        }
        fn transform(&self) -> FontTransform {
            self.0.transform()
        }
        fn style(&self) -> plotters_backend::FontStyle {
            self.0.style()
        }
        fn anchor(&self) -> plotters_backend::text_anchor::Pos {
            self.0.anchor()
        }
        fn family(&self) -> FontFamily<'_> {
            self.0.family()
        }
        fn layout_box(&self, text: &str) -> std::result::Result<((i32, i32), (i32, i32)), Self::FontError> {
            self.0.layout_box(text).or_else(|_| {
                let em = self.0.size() / 1.24;
                let w = (0.6 * em * text.chars().count() as f64).round() as i32;
                Ok(((0, 0), (w, em.round() as i32)))
            })
        }
        fn draw<E, F: FnMut(i32, i32, BackendColor) -> std::result::Result<(), E>>(
            &self,
            text: &str,
            pos: BackendCoord,
            draw: F,
        ) -> std::result::Result<std::result::Result<(), E>, Self::FontError> {
            self.0.draw(text, pos, draw)
        }
    }

    impl DrawingBackend for SvgText<'_> {
        type ErrorType = std::io::Error;
        fn get_size(&self) -> (u32, u32) {
            self.0.get_size()
        }
        fn ensure_prepared(&mut self) -> std::result::Result<(), DrawingErrorKind<std::io::Error>> {
            self.0.ensure_prepared()
        }
        fn present(&mut self) -> std::result::Result<(), DrawingErrorKind<std::io::Error>> {
            self.0.present()
        }
        fn draw_pixel(
            &mut self,
            point: BackendCoord,
            color: BackendColor,
        ) -> std::result::Result<(), DrawingErrorKind<std::io::Error>> {
            self.0.draw_pixel(point, color)
        }
        fn draw_line<S: BackendStyle>(
            &mut self,
            from: BackendCoord,
            to: BackendCoord,
            style: &S,
        ) -> std::result::Result<(), DrawingErrorKind<std::io::Error>> {
            self.0.draw_line(from, to, style)
        }
        fn draw_rect<S: BackendStyle>(
            &mut self,
            upper_left: BackendCoord,
            bottom_right: BackendCoord,
            style: &S,
            fill: bool,
        ) -> std::result::Result<(), DrawingErrorKind<std::io::Error>> {
            self.0.draw_rect(upper_left, bottom_right, style, fill)
        }
        fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
            &mut self,
            path: I,
            style: &S,
        ) -> std::result::Result<(), DrawingErrorKind<std::io::Error>> {
            self.0.draw_path(path, style)
        }
        fn draw_circle<S: BackendStyle>(
            &mut self,
            center: BackendCoord,
            radius: u32,
            style: &S,
            fill: bool,
        ) -> std::result::Result<(), DrawingErrorKind<std::io::Error>> {
            self.0.draw_circle(center, radius, style, fill)
        }
        fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
            &mut self,
            vert: I,
            style: &S,
        ) -> std::result::Result<(), DrawingErrorKind<std::io::Error>> {
            self.0.fill_polygon(vert, style)
        }
        fn draw_text<S: BackendTextStyle>(
            &mut self,
            text: &str,
            style: &S,
            pos: BackendCoord,
        ) -> std::result::Result<(), DrawingErrorKind<std::io::Error>> {
            self.0.draw_text(text, &Estimated(style), pos)
        }
        fn estimate_text_size<S: BackendTextStyle>(
            &self,
            text: &str,
            style: &S,
        ) -> std::result::Result<(u32, u32), DrawingErrorKind<std::io::Error>> {
            self.0.estimate_text_size(text, &Estimated(style))
        }
        fn blit_bitmap(
            &mut self,
            pos: BackendCoord,
            size: (u32, u32),
            src: &[u8],
        ) -> std::result::Result<(), DrawingErrorKind<std::io::Error>> {
            self.0.blit_bitmap(pos, size, src)
        }
    }
}

/// What a legend entry shows before its text.
#[derive(Clone, Copy)]
pub enum Swatch {
    Line(ShapeStyle),
    Dashed(ShapeStyle),
    /// A line with a dot on it (a series with point markers).
    LineDot(ShapeStyle),
    Circle(ShapeStyle),
    Cross(ShapeStyle),
    Patch(RGBAColor),
}

/// Which corner of `anchor` the legend box is placed at.
#[derive(Clone, Copy, PartialEq)]
pub enum Corner {
    TopLeft,
    /// The middle of the top edge.
    Top,
    TopRight,
    BottomLeft,
    BottomRight,
}

/// Draws a boxed legend with its `corner` at pixel `anchor` of `area`: the entries fill
/// `columns` columns, row by row.
pub fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    anchor: (i32, i32),
    corner: Corner,
    entries: &[(Swatch, String)],
    font_size: u32,
    columns: usize,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let style = ("sans-serif", font_size).into_font().color(&BLACK);
    let columns = columns.clamp(1, entries.len().max(1));
    let rows = entries.len().div_ceil(columns) as i32;
    let row = (font_size as f64 * 1.5).round() as i32;
    let (pad, swatch_w, gap) = (8, 30, 24);
    let mut col_w = vec![0; columns];
    for (i, (_, t)) in entries.iter().enumerate() {
        let w = area.estimate_text_size(t, &style)?.0 as i32 + swatch_w + pad;
        col_w[i % columns] = col_w[i % columns].max(w);
    }
    let w = pad * 2 + col_w.iter().sum::<i32>() + gap * (columns as i32 - 1);
    let h = pad * 2 + row * rows;
    let x0 = match corner {
        Corner::TopLeft | Corner::BottomLeft => anchor.0,
        Corner::Top => anchor.0 - w / 2,
        _ => anchor.0 - w,
    };
    let y0 = match corner {
        Corner::TopLeft | Corner::Top | Corner::TopRight => anchor.1,
        _ => anchor.1 - h,
    };
    area.draw(&Rectangle::new([(x0, y0), (x0 + w, y0 + h)], WHITE.mix(0.9).filled()))?;
    area.draw(&Rectangle::new([(x0, y0), (x0 + w, y0 + h)], BLACK.stroke_width(1)))?;
    for (i, (swatch, text)) in entries.iter().enumerate() {
        let (r, c) = ((i / columns) as i32, i % columns);
        let cy = y0 + pad + row * r + row / 2;
        let sx0 = x0 + pad + col_w[..c].iter().sum::<i32>() + gap * c as i32;
        let sx1 = sx0 + swatch_w;
        let mid = (sx0 + sx1) / 2;
        match *swatch {
            Swatch::Line(s) => area.draw(&PathElement::new(vec![(sx0, cy), (sx1, cy)], s))?,
            Swatch::LineDot(s) => {
                area.draw(&PathElement::new(vec![(sx0, cy), (sx1, cy)], s))?;
                let r = if s.stroke_width >= 3 { 5 } else { 3 };
                area.draw(&Circle::new((mid, cy), r, s.color.filled()))?;
            }
            Swatch::Dashed(s) => {
                for k in 0..3 {
                    let a = sx0 + k * 12;
                    area.draw(&PathElement::new(vec![(a, cy), ((a + 7).min(sx1), cy)], s))?;
                }
            }
            Swatch::Circle(s) => area.draw(&Circle::new((mid, cy), 6, s))?,
            Swatch::Cross(s) => area.draw(&Cross::new((mid, cy), 5, s))?,
            Swatch::Patch(c) => area.draw(&Rectangle::new([(sx0 + 4, cy - 7), (sx1 - 4, cy + 7)], c.filled()))?,
        }
        area.draw(&Text::new(
            text.clone(),
            (sx1 + pad, cy),
            style.clone().pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    Ok(())
}

/// Line colours, one per frame rate (distinct on white and for most colour-blind readers).
const SERIES: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Distinct values, in order.
fn distinct<T: PartialOrd + Copy>(mut v: Vec<T>) -> Vec<T> {
    v.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    v.dedup();
    v
}

/// Detection label accuracy against camera count: one line per frame rate and tracker (the MHT
/// bold, the single-hypothesis tracker thin and dashed).
pub struct AccuracyVsCameras<'a>(pub &'a [CellSummary]);

/// Writes `stem.svg` and `stem.png` (see [`write_figure`]) of [`AccuracyVsCameras`].
pub fn accuracy_vs_cameras(stem: &Path, cells: &[CellSummary]) -> Result<Vec<PathBuf>> {
    write_figure(stem, &AccuracyVsCameras(cells))
}

impl Figure for AccuracyVsCameras<'_> {
    fn size(&self) -> (u32, u32) {
        (900, 560)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let cells = self.0;
        let cams = distinct(cells.iter().map(|c| c.cameras).collect());
        let fps = distinct(cells.iter().map(|c| c.fps).collect());
        let lo = cells
            .iter()
            .map(|c| c.mean_detection_accuracy)
            .fold(1.0, f64::min)
            .min(0.9);
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(root)
            .caption("Detection label accuracy against camera count", ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(-0.5f64..(cams.len() as f64 - 0.5), (lo - 0.01)..1.001)?;
        chart
            .configure_mesh()
            .x_desc("cameras")
            .y_desc("detection accuracy (mean over seeds)")
            .x_labels(cams.len())
            .x_label_formatter(&|x| {
                cams.get(x.round().max(0.0) as usize)
                    .map_or(String::new(), |c| c.to_string())
            })
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        let mut entries = Vec::new();
        for (fi, &f) in fps.iter().enumerate() {
            for t in TrackerKind::all() {
                let pts: Vec<(f64, f64)> = cams
                    .iter()
                    .enumerate()
                    .filter_map(|(i, &c)| {
                        cells
                            .iter()
                            .find(|x| x.cameras == c && x.fps == f && x.tracker == t)
                            .map(|x| (i as f64, x.mean_detection_accuracy))
                    })
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                let colour = SERIES[fi % SERIES.len()].to_rgba();
                let style = if t == TrackerKind::Mht {
                    colour.stroke_width(3)
                } else {
                    colour.stroke_width(1)
                };
                let r = if t == TrackerKind::Mht { 5 } else { 3 };
                let swatch = if t == TrackerKind::Mht {
                    chart.draw_series(LineSeries::new(pts.clone(), style))?;
                    Swatch::LineDot(style)
                } else {
                    chart.draw_series(DashedLineSeries::new(pts.clone(), 8, 5, style))?;
                    Swatch::Dashed(style)
                };
                chart.draw_series(pts.iter().map(|&p| Circle::new(p, r, colour.filled())))?;
                entries.push((swatch, format!("{} {f} fps", t.name().to_uppercase())));
            }
        }
        let (xr, yr) = chart.plotting_area().get_pixel_range();
        legend(root, (xr.end - 12, yr.end - 12), Corner::BottomRight, &entries, 15, 1)?;
        Ok(())
    }
}

/// MHT mean detection accuracy per cameras × frame rate.
pub struct Heatmap<'a>(pub &'a [CellSummary]);

/// Writes `stem.svg` and `stem.png` of [`Heatmap`].
pub fn heatmap(stem: &Path, cells: &[CellSummary]) -> Result<Vec<PathBuf>> {
    write_figure(stem, &Heatmap(cells))
}

impl Figure for Heatmap<'_> {
    fn size(&self) -> (u32, u32) {
        (720, 520)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let mht: Vec<&CellSummary> = self.0.iter().filter(|c| c.tracker == TrackerKind::Mht).collect();
        let cams = distinct(mht.iter().map(|c| c.cameras).collect());
        let fps = distinct(mht.iter().map(|c| c.fps).collect());
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(root)
            .caption("MHT detection accuracy: cameras × frame rate", ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d(0f64..cams.len() as f64, 0f64..fps.len() as f64)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("cameras")
            .y_desc("fps")
            .x_labels(cams.len() * 2 + 1)
            .y_labels(fps.len() * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x - 0.5;
                if (i - i.round()).abs() < 1e-6 {
                    cams.get(i.round() as usize).map_or(String::new(), |c| c.to_string())
                } else {
                    String::new()
                }
            })
            .y_label_formatter(&|y| {
                let i = y - 0.5;
                if (i - i.round()).abs() < 1e-6 {
                    fps.get(i.round() as usize).map_or(String::new(), |f| f.to_string())
                } else {
                    String::new()
                }
            })
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .draw()?;
        for c in &mht {
            let (Some(x), Some(y)) = (
                cams.iter().position(|&v| v == c.cameras),
                fps.iter().position(|&v| v == c.fps),
            ) else {
                continue;
            };
            // 0.9 and below dark red, 1.0 bright green.
            let t = ((c.mean_detection_accuracy - 0.9) / 0.1).clamp(0.0, 1.0);
            let colour = RGBColor((200.0 * (1.0 - t)) as u8 + 30, (170.0 * t) as u8 + 40, 60);
            let (x, y) = (x as f64, y as f64);
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x, y), (x + 1.0, y + 1.0)],
                colour.filled(),
            )))?;
            chart.draw_series(std::iter::once(Text::new(
                format!("{:.3}", c.mean_detection_accuracy),
                (x + 0.5, y + 0.5),
                ("sans-serif", 16)
                    .into_font()
                    .color(&WHITE)
                    .pos(Pos::new(HPos::Center, VPos::Center)),
            )))?;
        }
        Ok(())
    }
}

/// What a [`Distribution`] figure shows per run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Metric {
    /// Detection accuracy; each cell's mean and p10 are marked.
    Detection,
    /// Time to lock on (s); a run that never locks on is drawn as a cross at its sequence's
    /// length (the penalty the summary counts); each cell's mean is marked.
    Lock,
}

impl Metric {
    fn value(self, r: &Run) -> f64 {
        match self {
            Metric::Detection => r.score.detection_accuracy,
            Metric::Lock => r.score.lock_s.unwrap_or(r.score.frames as f64 / r.fps),
        }
    }
}

/// Every run of every cell as a dot (the trackers side by side in each cameras × frame rate
/// column, spread sideways by seed), one panel per suite cell, with each cell's mean (black
/// bar) and, for detection accuracy, its p10 (red bar): the distribution, not only the mean.
pub struct Distribution<'a> {
    pub runs: &'a [Run],
    pub metric: Metric,
}

/// Width of one cameras × frame rate column, and of the left margin, in pixels.
const COLUMN_PX: u32 = 92;
const MARGIN_PX: u32 = 120;
const PANEL_PX: u32 = 380;

/// Writes `stem.svg` and `stem.png` of [`Distribution`].
pub fn distribution(stem: &Path, runs: &[Run], metric: Metric) -> Result<Vec<PathBuf>> {
    write_figure(stem, &Distribution { runs, metric })
}

impl Distribution<'_> {
    /// Suite cells in order of first appearance, each with its sorted cameras × frame rates.
    fn panels(&self) -> Vec<(&str, Vec<(usize, f64)>)> {
        let mut out: Vec<(&str, Vec<(usize, f64)>)> = Vec::new();
        for r in self.runs {
            let i = match out.iter().position(|(g, _)| *g == r.cell) {
                Some(i) => i,
                None => {
                    out.push((&r.cell, Vec::new()));
                    out.len() - 1
                }
            };
            if !out[i].1.contains(&(r.cameras, r.fps)) {
                out[i].1.push((r.cameras, r.fps));
            }
        }
        for (_, cols) in &mut out {
            cols.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
        }
        out
    }
}

impl Figure for Distribution<'_> {
    fn size(&self) -> (u32, u32) {
        let panels = self.panels();
        let widest = panels.iter().map(|(_, c)| c.len()).max().unwrap_or(1) as u32;
        (
            (MARGIN_PX + 40 + COLUMN_PX * widest).max(760),
            PANEL_PX * panels.len().max(1) as u32,
        )
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let panels = self.panels();
        let areas = root.split_evenly((panels.len().max(1), 1));
        let trackers: Vec<TrackerKind> = TrackerKind::all()
            .into_iter()
            .filter(|t| self.runs.iter().any(|r| r.tracker == *t))
            .collect();
        let what = match self.metric {
            Metric::Detection => "detection accuracy",
            Metric::Lock => "time to lock on (s)",
        };
        for ((group, cols), area) in panels.iter().zip(&areas) {
            let runs: Vec<&Run> = self.runs.iter().filter(|r| r.cell == *group).collect();
            let values: Vec<f64> = runs
                .iter()
                .map(|r| self.metric.value(r))
                .filter(|v| v.is_finite())
                .collect();
            let (y0, y1) = match self.metric {
                Metric::Detection => {
                    let lo = values.iter().copied().fold(0.9f64, f64::min);
                    (((lo - 0.005) * 20.0).floor() / 20.0, 1.002)
                }
                Metric::Lock => (0.0, values.iter().copied().fold(1.0f64, f64::max) * 1.05),
            };
            let caption = match (group.is_empty(), self.metric) {
                (true, Metric::Detection) => "Detection accuracy of every run".to_string(),
                (true, Metric::Lock) => "Time to lock on of every run".to_string(),
                (false, _) => format!("{group}: {what}"),
            };
            let n = cols.len().max(1);
            // The caption on the left and the legend on the right of a header row.
            area.draw(&Text::new(
                caption,
                (14, 10),
                ("sans-serif", 19).into_font().color(&BLACK),
            ))?;
            let mut chart = ChartBuilder::on(area)
                .margin(12)
                .margin_top(52)
                .x_label_area_size(46)
                .y_label_area_size(MARGIN_PX - 40)
                .build_cartesian_2d(0f64..n as f64, y0..y1)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(0)
                .y_desc(what)
                .label_style(("sans-serif", 14))
                .axis_desc_style(("sans-serif", 15))
                .light_line_style(WHITE.mix(0.0))
                .draw()?;
            let base = area.get_base_pixel();
            let label = ("sans-serif", 13).into_font().color(&BLACK);
            for (i, &(cameras, fps)) in cols.iter().enumerate() {
                let (x, y) = chart.backend_coord(&(i as f64 + 0.5, y0));
                let (x, y) = (x - base.0, y - base.1);
                let top = label.clone().pos(Pos::new(HPos::Center, VPos::Top));
                let noun = if cameras == 1 { "camera" } else { "cameras" };
                area.draw(&Text::new(format!("{cameras} {noun}"), (x, y + 6), top.clone()))?;
                area.draw(&Text::new(format!("{fps} fps"), (x, y + 22), top))?;
                if i > 0 {
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![(i as f64, y0), (i as f64, y1)],
                        BLACK.mix(0.15).stroke_width(1),
                    )))?;
                }
                let slot = 0.8 / trackers.len() as f64;
                for (ti, &t) in trackers.iter().enumerate() {
                    let x0 = i as f64 + 0.1 + slot * ti as f64;
                    let mid = x0 + slot / 2.0;
                    let colour = SERIES[TrackerKind::all().iter().position(|k| *k == t).unwrap_or(0) % SERIES.len()];
                    let here: Vec<&&Run> = runs
                        .iter()
                        .filter(|r| r.tracker == t && r.cameras == cameras && r.fps == fps)
                        .collect();
                    if here.is_empty() {
                        continue;
                    }
                    // The cell's bars first, its runs' dots over them.
                    // Runs from an older runs.csv have no lock-on time: nothing to draw.
                    let here: Vec<&&Run> = here.into_iter().filter(|r| self.metric.value(r).is_finite()).collect();
                    if here.is_empty() {
                        continue;
                    }
                    let vals: Vec<f64> = here.iter().map(|r| self.metric.value(r)).collect();
                    let mean = vals.iter().sum::<f64>() / vals.len() as f64;
                    let bar = |y: f64| vec![(x0 + slot * 0.1, y), (x0 + slot * 0.9, y)];
                    chart.draw_series(std::iter::once(PathElement::new(bar(mean), BLACK.stroke_width(2))))?;
                    if self.metric == Metric::Detection {
                        let p = p10(&vals);
                        chart.draw_series(std::iter::once(PathElement::new(bar(p), RED.stroke_width(2))))?;
                    }
                    for r in &here {
                        // A fixed spread by seed (golden-ratio steps), the same in every run.
                        let jitter = ((r.seed as f64 * 0.618_033_988_75).fract() - 0.5) * slot * 0.6;
                        let v = self.metric.value(r).clamp(y0, y1);
                        if self.metric == Metric::Lock && r.score.lock_s.is_none() {
                            chart.draw_series(std::iter::once(Cross::new(
                                (mid + jitter, v),
                                4,
                                colour.stroke_width(2),
                            )))?;
                        } else {
                            chart.draw_series(std::iter::once(Circle::new(
                                (mid + jitter, v),
                                4,
                                colour.mix(0.75).filled(),
                            )))?;
                        }
                    }
                }
            }
            let mut entries: Vec<(Swatch, String)> = trackers
                .iter()
                .map(|&t| {
                    let colour = SERIES[TrackerKind::all().iter().position(|k| *k == t).unwrap_or(0) % SERIES.len()];
                    (Swatch::Circle(colour.filled()), t.name().to_uppercase())
                })
                .collect();
            entries.push((Swatch::Line(BLACK.stroke_width(2)), "mean".into()));
            if self.metric == Metric::Detection {
                entries.push((Swatch::Line(RED.stroke_width(2)), "p10".into()));
            } else {
                entries.push((Swatch::Cross(BLACK.stroke_width(2)), "never locked".into()));
            }
            let (w, _) = area.dim_in_pixel();
            legend(area, (w as i32 - 12, 6), Corner::TopRight, &entries, 13, entries.len())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(cameras: usize, fps: f64, tracker: TrackerKind, acc: f64) -> CellSummary {
        CellSummary {
            cell: String::new(),
            cameras,
            fps,
            tracker,
            runs: 1,
            mean_detection_accuracy: acc,
            worst_detection_accuracy: acc,
            p10_detection_accuracy: acc,
            mean_frame_accuracy: acc,
            lock_s: 0.0,
            worst_lock_s: 0.0,
            never_locked: 0,
            longest_wrong_s: 0.0,
            mean_longest_wrong_s: 0.0,
            mean_rmse_seen_mm: 1.0,
            mean_rmse_all_mm: 1.0,
            mean_ms_per_frame: 1.0,
        }
    }

    /// Width and height from a PNG's IHDR chunk.
    pub(crate) fn png_size(bytes: &[u8]) -> Option<(u32, u32)> {
        let sig = b"\x89PNG\r\n\x1a\n";
        (bytes.len() > 24 && &bytes[..8] == sig && &bytes[12..16] == b"IHDR").then(|| {
            let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
            (be(16), be(20))
        })
    }

    #[test]
    fn figures_hold_every_series_and_cell() {
        let mut cells = Vec::new();
        for (i, c) in [1, 2, 4].into_iter().enumerate() {
            for f in [25.0, 50.0] {
                cells.push(cell(c, f, TrackerKind::Mht, 0.95 + 0.02 * i as f64));
                cells.push(cell(c, f, TrackerKind::Sht, 0.90 + 0.02 * i as f64));
            }
        }
        let dir = std::env::temp_dir().join(format!("trellis-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let a_files = accuracy_vs_cameras(&dir.join("a"), &cells).unwrap();
        let h_files = heatmap(&dir.join("h"), &cells).unwrap();
        let a = std::fs::read_to_string(dir.join("a.svg")).unwrap();
        let h = std::fs::read_to_string(dir.join("h.svg")).unwrap();
        assert!(a.starts_with("<svg") && h.starts_with("<svg"));
        for label in ["MHT 25 fps", "MHT 50 fps", "SHT 25 fps", "SHT 50 fps"] {
            assert!(a.contains(label), "legend lacks {label}");
        }
        // One value per MHT cell in the heat map; no SHT value there.
        let values: Vec<&str> = h.lines().map(str::trim).filter(|l| l.starts_with("0.9")).collect();
        assert_eq!(values.len(), 6, "{values:?}");
        assert!(!values.contains(&"0.910"), "an SHT value in the MHT heat map");
        // With the font, a PNG of the figure's size beside each SVG.
        if font().is_ok() {
            for (files, size) in [(&a_files, (900, 560)), (&h_files, (720, 520))] {
                assert_eq!(files.len(), 2, "{files:?}");
                let png = std::fs::read(&files[1]).unwrap();
                assert_eq!(png_size(&png), Some(size), "{}", files[1].display());
            }
        } else {
            assert_eq!(a_files.len(), 1);
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn distribution_draws_every_run_per_suite_cell() {
        use crate::score::Score;
        let mut runs = Vec::new();
        for (g, cell) in ["pair", "ring"].into_iter().enumerate() {
            for cameras in [2, 3] {
                for seed in 1..=3u64 {
                    for t in TrackerKind::all() {
                        runs.push(Run {
                            index: runs.len(),
                            cell: cell.into(),
                            cameras,
                            fps: 25.0,
                            seed,
                            tracker: t,
                            score: Score {
                                detection_accuracy: 0.9 + 0.01 * seed as f64 + 0.02 * g as f64,
                                frames: 100,
                                lock_s: (seed != 3).then_some(0.5),
                                ..Score::default()
                            },
                        });
                    }
                }
            }
        }
        let dir = std::env::temp_dir().join(format!("trellis-dist-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let files = distribution(&dir.join("d"), &runs, Metric::Detection).unwrap();
        distribution(&dir.join("l"), &runs, Metric::Lock).unwrap();
        let d = std::fs::read_to_string(dir.join("d.svg")).unwrap();
        let l = std::fs::read_to_string(dir.join("l.svg")).unwrap();
        assert!(d.contains("pair: detection accuracy") && d.contains("ring: detection accuracy"));
        assert!(d.contains("2 cameras") && d.contains("25 fps") && d.contains("p10"));
        // One dot per run, plus one legend dot per tracker in each of the two panels.
        let dots = d.matches("<circle").count();
        assert_eq!(dots, runs.len() + 2 * TrackerKind::all().len(), "{dots}");
        // Never-locked runs (seed 3) are crosses, not dots.
        let never = runs.iter().filter(|r| r.score.lock_s.is_none()).count();
        assert_eq!(
            l.matches("<circle").count(),
            runs.len() - never + 2 * TrackerKind::all().len()
        );
        assert!(l.contains("never locked"));
        if font().is_ok() {
            let png = std::fs::read(&files[1]).unwrap();
            assert_eq!(
                png_size(&png),
                Some(
                    Distribution {
                        runs: &runs,
                        metric: Metric::Detection
                    }
                    .size()
                )
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
