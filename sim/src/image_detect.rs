//! The image detector: detections made from rendered camera images, the way an optical
//! motion-capture camera makes them, so that merged blobs and partly hidden markers come from
//! the pixels rather than from rules.
//!
//! Per camera-frame, from the frame's random stream, in this order:
//!
//! 1. **Missed detections**: each marker is drawn with probability λ_D
//!    ([`SensorSpec::detect_prob`]); a marker not drawn is left out of the image (what is
//!    behind it shows), so its blob is missing.
//! 2. **Render** ([`crate::render`]): body, drawn markers, depth, marker footprints.
//! 3. **False alarms**: Poisson(λ_FA) spurious spots ([`SensorSpec::false_alarms`]), uniform
//!    over the image, drawn *into the image* as small bright discs (radius
//!    [`FALSE_ALARM_RADIUS_PX`], the markers' brightness) before thresholding, so the image
//!    and the detections agree. A spot that lands on a marker's blob merges with it (the
//!    blob is then labelled with the marker); one too close to the image edge may be cut.
//! 4. **Pixel noise**: Gaussian, σ = [`SensorSpec::pixel_noise`] gray levels, on every pixel,
//!    then rounding to 8 bits. The noise of a pixel is a function of the pixel's index and of
//!    one key drawn from the frame's stream ([`standard_normal`]: Box–Muller on a SplitMix64
//!    hash, so |z| ≤ [`NOISE_BOUND`]), hence the same whatever the thread count — and it
//!    need only be computed where it can matter: the detector adds it to the pixels that
//!    could end above the threshold, and to the rest only when the image is asked for
//!    ([`ImageDetector::image`]). The detections are the same either way.
//! 5. **Blobs**: pixels brighter than [`SensorSpec::threshold`], 8-connected components,
//!    components smaller than [`SensorSpec::min_blob_area`] pixels dropped; centroid =
//!    intensity-weighted mean of the pixel centres, weight = intensity − threshold (pixel
//!    (0, 0) is the centre of the top-left pixel).
//! 6. **Truth**: the markers whose footprints (sub-samples that hit them) lie in the blob's
//!    pixels, sorted; none → false alarm (a spurious spot, or noise).
//! 7. **Shuffle** the detections, as the analytic detector does.
//!
//! [`SensorSpec::noise_px`] and [`SensorSpec::merge_radius_px`] belong to the analytic detector
//! and are not used here: centroid error and merging come from the pixels. Nor is the
//! occlusion test: the truth's visibility is about the line of sight to a marker's *centre*,
//! so a marker whose centre is hidden but whose sphere shows in part makes a blob (labelled
//! with it) while its visibility says hidden — more detections per camera-frame than the
//! analytic detector makes from the same scene.
use crate::detect::CameraFrame;
use crate::render::{CameraRays, Footprint, Rendered, Renderer};
use crate::scene::SensorSpec;
use nalgebra::Point2;
use rand::seq::SliceRandom;
use rand::Rng;
use rand_distr::{Distribution, Poisson};
use rayon::prelude::*;
use trellis_model::Label;

/// Radius of a false-alarm spot (px): about a marker's size at 4–5 m on a 640-px, 60° camera.
pub const FALSE_ALARM_RADIUS_PX: f64 = 0.8;

/// Largest |z| that [`standard_normal`] returns: `sqrt(−2 ln 2⁻³²)`, rounded up.
pub const NOISE_BOUND: f64 = 6.67;

/// Pixels per parallel task when noise is added to a whole image.
const NOISE_CHUNK: usize = 16 * 1024;

/// A bright connected component of an image.
#[derive(Clone, Debug, PartialEq)]
pub struct Blob {
    /// Intensity-weighted centroid (px, pixel-centre convention).
    pub centroid: Point2<f64>,
    /// Pixels in the blob.
    pub area: usize,
    /// Markers whose footprints lie in the blob, sorted; empty for a false alarm.
    pub markers: Vec<usize>,
}

/// Connected-component labelling with reused buffers.
#[derive(Default)]
pub struct BlobFinder {
    /// Per pixel: 0, or 1 + the index of its component; all 0 between calls.
    labels: Vec<u32>,
    /// Every pixel labelled in this call, to reset `labels` cheaply.
    touched: Vec<u32>,
    stack: Vec<u32>,
}

struct Moments {
    area: usize,
    sw: f64,
    swx: f64,
    swy: f64,
}

impl BlobFinder {
    pub fn new() -> BlobFinder {
        BlobFinder::default()
    }

    /// The blobs of an 8-bit image (row-major, `width × height`): 8-connected pixels brighter
    /// than `threshold`, of at least `min_area` pixels, in raster order of their first pixel.
    /// `footprints` (pixel, marker) give each blob its markers. None if the image is not
    /// `width × height`.
    pub fn find(
        &mut self,
        image: &[u8],
        width: u32,
        height: u32,
        threshold: u8,
        min_area: usize,
        footprints: &[Footprint],
    ) -> Vec<Blob> {
        let (w, h) = (width as usize, height as usize);
        let n = w * h;
        if image.len() != n {
            return Vec::new();
        }
        if self.labels.len() != n {
            self.labels.clear();
            self.labels.resize(n, 0);
        }
        let mut moments: Vec<Moments> = Vec::new();
        for start in 0..n {
            if image[start] <= threshold || self.labels[start] != 0 {
                continue;
            }
            let label = moments.len() as u32 + 1;
            let mut m = Moments {
                area: 0,
                sw: 0.0,
                swx: 0.0,
                swy: 0.0,
            };
            self.labels[start] = label;
            self.touched.push(start as u32);
            self.stack.push(start as u32);
            while let Some(p) = self.stack.pop() {
                let p = p as usize;
                let (x, y) = (p % w, p / w);
                let wgt = (image[p] - threshold) as f64;
                m.area += 1;
                m.sw += wgt;
                m.swx += wgt * x as f64;
                m.swy += wgt * y as f64;
                for ny in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                    for nx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                        let q = ny * w + nx;
                        if image[q] > threshold && self.labels[q] == 0 {
                            self.labels[q] = label;
                            self.touched.push(q as u32);
                            self.stack.push(q as u32);
                        }
                    }
                }
            }
            moments.push(m);
        }
        let mut markers: Vec<Vec<usize>> = vec![Vec::new(); moments.len()];
        for f in footprints {
            if let Some(&l) = self.labels.get(f.pixel as usize) {
                if l != 0 {
                    markers[l as usize - 1].push(f.marker as usize);
                }
            }
        }
        for &p in &self.touched {
            self.labels[p as usize] = 0;
        }
        self.touched.clear();
        moments
            .into_iter()
            .zip(markers)
            .filter(|(m, _)| m.area >= min_area.max(1))
            .map(|(m, mut ms)| {
                ms.sort_unstable();
                ms.dedup();
                Blob {
                    centroid: Point2::new(m.swx / m.sw, m.swy / m.sw),
                    area: m.area,
                    markers: ms,
                }
            })
            .collect()
    }
}

/// Two independent standard normal deviates, for pixels `2 · pair` and `2 · pair + 1` under
/// `key`: Box–Muller on a SplitMix64 hash of both, bounded by [`NOISE_BOUND`].
pub fn normal_pair(key: u64, pair: u64) -> (f64, f64) {
    let mut z = key.wrapping_add(pair.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    let u1 = ((z >> 32) as f64 + 1.0) / 4_294_967_296.0; // (0, 1]
    let u2 = (z & 0xFFFF_FFFF) as f64 / 4_294_967_296.0; // [0, 1)
    let r = (-2.0 * u1.ln()).sqrt();
    // The angle needs no more than f32 precision (and f32 `sin_cos` is much the faster).
    let (sin, cos) = (std::f32::consts::TAU * u2 as f32).sin_cos();
    (r * cos as f64, r * sin as f64)
}

/// The standard normal deviate of pixel `pixel` under `key` (one of [`normal_pair`]).
pub fn standard_normal(key: u64, pixel: u64) -> f64 {
    let (a, b) = normal_pair(key, pixel / 2);
    if pixel.is_multiple_of(2) {
        a
    } else {
        b
    }
}

/// Gray level `v` plus `sigma · z`, rounded to 8 bits.
fn add_z(v: u8, sigma: f64, z: f64) -> u8 {
    (v as f64 + sigma * z + 0.5).clamp(0.0, 255.0) as u8
}

/// The least gray level that noise of σ = `sigma` could lift above `threshold` (bounded
/// noise: `v + NOISE_BOUND · σ`, rounded, must exceed the threshold).
fn crossing_floor(sigma: f64, threshold: u8) -> i32 {
    (threshold as f64 - NOISE_BOUND * sigma - 1.0).floor().max(-1.0) as i32 + 1
}

/// Draws a bright disc of `level` at each false-alarm spot (centre in px, radius
/// [`FALSE_ALARM_RADIUS_PX`], coverage from 4×4 sub-samples per pixel) into `image`.
pub fn draw_spots(image: &mut [u8], width: u32, height: u32, spots: &[Point2<f64>], level: f32) {
    let (w, h) = (width as usize, height as usize);
    if w == 0 || h == 0 || image.len() != w * h {
        return;
    }
    let r = FALSE_ALARM_RADIUS_PX;
    for c in spots {
        let (x0, x1) = (
            ((c.x - r).floor().max(0.0)) as usize,
            ((c.x + r).ceil().max(0.0) as usize).min(w - 1),
        );
        let (y0, y1) = (
            ((c.y - r).floor().max(0.0)) as usize,
            ((c.y + r).ceil().max(0.0) as usize).min(h - 1),
        );
        for y in y0..=y1 {
            for x in x0..=x1 {
                let mut hits = 0;
                for k in 0..16 {
                    let u = x as f64 - 0.375 + (k % 4) as f64 * 0.25;
                    let v = y as f64 - 0.375 + (k / 4) as f64 * 0.25;
                    hits += ((u - c.x).powi(2) + (v - c.y).powi(2) <= r * r) as u32;
                }
                if hits > 0 {
                    let cov = hits as f32 / 16.0;
                    let p = &mut image[y * w + x];
                    *p = (*p as f32 * (1.0 - cov) + level * cov + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
}

/// What the sensor records, whole: `clean` with the false-alarm spots drawn
/// ([`draw_spots`]), then noise of σ = `noise` gray levels under `key` on every pixel.
#[allow(clippy::too_many_arguments)]
pub fn expose(
    clean: &[u8],
    width: u32,
    height: u32,
    spots: &[Point2<f64>],
    level: f32,
    noise: f64,
    key: u64,
    out: &mut Vec<u8>,
) {
    let mut spotted = clean.to_vec();
    draw_spots(&mut spotted, width, height, spots, level);
    out.clear();
    out.extend_from_slice(&spotted);
    add_noise(&spotted, out, noise, key, |_| true);
}

/// Noise on the pixels of `spotted` that it could lift above `threshold`, into `out` (a copy
/// of `spotted` elsewhere): all the blob finder needs. [`complete_exposure`] adds the rest.
pub fn expose_near_threshold(spotted: &[u8], noise: f64, key: u64, threshold: u8, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(spotted);
    if noise <= 0.0 {
        return;
    }
    let floor = crossing_floor(noise, threshold);
    for (p, (o, &v)) in out.iter_mut().zip(spotted).enumerate() {
        if v as i32 >= floor {
            *o = add_z(v, noise, standard_normal(key, p as u64));
        }
    }
}

/// Adds to `image` (from [`expose_near_threshold`] with the same arguments) the noise of the
/// pixels it left out, giving [`expose`]'s image.
pub fn complete_exposure(spotted: &[u8], noise: f64, key: u64, threshold: u8, image: &mut [u8]) {
    let floor = crossing_floor(noise, threshold);
    add_noise(spotted, image, noise, key, |v| (v as i32) < floor);
}

/// `out[p] = spotted[p] + noise` for every pixel whose `spotted` value passes `which`, in
/// parallel (each pixel's noise depends only on `key` and its index).
fn add_noise(spotted: &[u8], out: &mut [u8], sigma: f64, key: u64, which: impl Fn(u8) -> bool + Sync) {
    if sigma <= 0.0 || spotted.len() != out.len() {
        return;
    }
    out.par_chunks_mut(NOISE_CHUNK)
        .zip(spotted.par_chunks(NOISE_CHUNK))
        .enumerate()
        .for_each(|(c, (o, s))| {
            // NOISE_CHUNK is even: pixel pairs do not straddle chunks.
            let first_pair = (c * NOISE_CHUNK / 2) as u64;
            for (k, (o, s)) in o.chunks_mut(2).zip(s.chunks(2)).enumerate() {
                let (a, b) = normal_pair(key, first_pair + k as u64);
                if which(s[0]) {
                    o[0] = add_z(s[0], sigma, a);
                }
                if s.len() > 1 && which(s[1]) {
                    o[1] = add_z(s[1], sigma, b);
                }
            }
        });
}

/// The image detector of one worker: reused buffers, and the last camera-frame's images.
#[derive(Default)]
pub struct ImageDetector {
    drawn: Vec<bool>,
    rendered: Rendered,
    /// The render with the false-alarm spots, before noise.
    spotted: Vec<u8>,
    /// The sensor image; noise so far only where it could cross the threshold.
    image: Vec<u8>,
    /// Noise still to add to the other pixels: (σ, key, threshold).
    pending: Option<(f64, u64, u8)>,
    finder: BlobFinder,
}

impl ImageDetector {
    pub fn new() -> ImageDetector {
        ImageDetector::default()
    }

    /// Simulates one camera-frame (see the module notes) from the renderer's current frame.
    pub fn detect<R: Rng>(
        &mut self,
        sensor: &SensorSpec,
        renderer: &Renderer,
        rays: &CameraRays,
        rng: &mut R,
    ) -> CameraFrame {
        self.detect_with(sensor, renderer, rays, false, rng)
    }

    /// [`ImageDetector::detect`]; with `hide_markers` no marker is drawn (the subject out of
    /// view, or every marker hidden), with the same random draws.
    pub fn detect_with<R: Rng>(
        &mut self,
        sensor: &SensorSpec,
        renderer: &Renderer,
        rays: &CameraRays,
        hide_markers: bool,
        rng: &mut R,
    ) -> CameraFrame {
        let n_markers = renderer.marker_count();
        self.drawn.clear();
        self.drawn
            .extend((0..n_markers).map(|_| rng.gen::<f64>() < sensor.detect_prob && !hide_markers));
        renderer.render_into(rays, Some(&self.drawn), &mut self.rendered);

        let cam = rays.camera();
        let (w, h) = (cam.width as f64, cam.height as f64);
        let n_fa = if sensor.false_alarms > 0.0 {
            Poisson::new(sensor.false_alarms).map_or(0, |p| p.sample(rng) as usize)
        } else {
            0
        };
        let spots: Vec<Point2<f64>> = (0..n_fa)
            .map(|_| Point2::new(rng.gen_range(-0.5..w - 0.5), rng.gen_range(-0.5..h - 0.5)))
            .collect();
        let key: u64 = rng.gen();
        let level = renderer.options().marker[1];
        self.spotted.clone_from(&self.rendered.intensity);
        draw_spots(&mut self.spotted, cam.width, cam.height, &spots, level);
        let (sigma, thr) = (sensor.pixel_noise, sensor.threshold);
        expose_near_threshold(&self.spotted, sigma, key, thr, &mut self.image);
        self.pending = Some((sigma, key, thr));

        let blobs = self.finder.find(
            &self.image,
            cam.width,
            cam.height,
            sensor.threshold,
            sensor.min_blob_area,
            &self.rendered.footprints,
        );
        let mut order: Vec<usize> = (0..blobs.len()).collect();
        order.shuffle(rng);
        let mut out = CameraFrame::default();
        for i in order {
            let b = &blobs[i];
            out.detections.push(b.centroid);
            out.labels.push(if b.markers.is_empty() {
                Label::FalseAlarm
            } else {
                Label::Markers(b.markers.clone())
            });
        }
        out
    }

    /// The image the last [`ImageDetector::detect`] thresholded, false-alarm spots and noise
    /// on every pixel (completed now if need be), with the clean render of that camera-frame
    /// (markers not drawn left out).
    pub fn image(&mut self) -> (&[u8], &Rendered) {
        if let Some((sigma, key, thr)) = self.pending.take() {
            complete_exposure(&self.spotted, sigma, key, thr, &mut self.image);
        }
        (&self.image, &self.rendered)
    }

    /// The clean render of the last camera-frame (markers not drawn left out).
    pub fn rendered(&self) -> &Rendered {
        &self.rendered
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn components_are_eight_connected_and_weighted_above_threshold() {
        // 6×4 image: a diagonal pair (one blob), a lone pixel, dark elsewhere.
        let (w, h) = (6u32, 4u32);
        let mut img = vec![10u8; 24];
        img[6 + 1] = 200; // (1, 1)
        img[2 * 6 + 2] = 150; // (2, 2), diagonal neighbour
        img[5] = 120; // (5, 0)
        let fp = [
            Footprint {
                pixel: 7,
                marker: 3,
                coverage: 1.0,
            },
            Footprint {
                pixel: 14,
                marker: 1,
                coverage: 0.5,
            },
        ];
        let blobs = BlobFinder::new().find(&img, w, h, 100, 1, &fp);
        assert_eq!(blobs.len(), 2);
        // Raster order of the first pixel: the lone pixel (5, 0) comes first.
        assert_eq!(blobs[0].centroid, Point2::new(5.0, 0.0));
        assert!(blobs[0].markers.is_empty());
        assert_eq!(blobs[1].area, 2);
        assert_eq!(blobs[1].markers, vec![1, 3]);
        // Weights 100 and 50.
        assert!((blobs[1].centroid.x - (100.0 + 2.0 * 50.0) / 150.0).abs() < 1e-12);
        // Minimum area, and reuse of the finder (labels reset between calls).
        let mut f = BlobFinder::new();
        assert_eq!(f.find(&img, w, h, 100, 2, &fp).len(), 1);
        assert_eq!(f.find(&img, w, h, 100, 2, &fp).len(), 1);
        assert!(f.find(&img, w, h, 250, 1, &fp).is_empty());
    }

    #[test]
    fn exposure_draws_spots_and_noise_is_reproducible() {
        let clean = vec![10u8; 40 * 30];
        let spots = [Point2::new(20.0, 15.0), Point2::new(-0.4, 29.4)];
        let (mut a, mut b) = (Vec::new(), Vec::new());
        expose(&clean, 40, 30, &spots, 250.0, 0.0, 1, &mut a);
        assert_eq!(a[15 * 40 + 20], 250);
        // The corner spot covers 11 of the 16 sub-samples of pixel (0, 29).
        assert_eq!(a[29 * 40], 175);
        let blobs = BlobFinder::new().find(&a, 40, 30, 100, 1, &[]);
        assert_eq!(blobs.len(), 2);
        assert!((blobs[0].centroid - spots[0]).norm() < 1e-9);
        expose(&clean, 40, 30, &[], 250.0, 3.0, 7, &mut a);
        expose(&clean, 40, 30, &[], 250.0, 3.0, 7, &mut b);
        assert_eq!(a, b);
        let mean = a.iter().map(|&v| v as f64).sum::<f64>() / a.len() as f64;
        let var = a.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / a.len() as f64;
        // 1200 pixels: σ̂ within ~5% of 3 (plus the rounding's 1/12).
        assert!(
            (mean - 10.0).abs() < 0.3 && (var.sqrt() - 3.0).abs() < 0.3,
            "{mean} {var}"
        );
        expose(&clean, 40, 30, &[], 250.0, 3.0, 8, &mut b);
        assert_ne!(a, b);
    }
}
