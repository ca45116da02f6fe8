//! The simulation pipeline: scene → poses (choreography) → per frame MuJoCo kinematics,
//! Embree occlusion and the detector → observations plus the truth kept apart.
//!
//! Frames are simulated in parallel chunks, each frame with its own random stream (ChaCha
//! stream = frame number), so the output is bit-identical whatever the thread count.
//!
//! The detector is the scene's `[sensor] detector`: `analytic` ([`crate::detect`]) or `image`
//! ([`crate::image_detect`], which renders every camera-frame). [`simulate_with_images`] also
//! renders every camera-frame and hands the images to a sink as they are made: with the image
//! detector, the image it thresholded (noise and false alarms in); with the analytic one, the
//! clean render of all markers, which uses no random numbers, so the detections are the same
//! as without images.
use crate::choreography;
use crate::detect::{detect, CameraFrame};
use crate::image_detect::ImageDetector;
use crate::occlusion::Occluder;
use crate::render::{CameraImage, CameraRays, Rendered, Renderer};
use crate::scene::{Detector, MotionSpec, Scene};
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use trellis_model::detections::{CameraMeta, Frame, Meta, FORMAT, FORMAT_VERSION};
use trellis_model::{Error, Observations, Result, Rig, Sequence, Subject, Truth};

/// The subject as simulated when the scene asks for a mismatch: the scene's model perturbed
/// by its options (seeded); `None` when it matches the model exactly.
fn mismatched_subject(scene: &Scene, nominal: &Subject) -> Option<Subject> {
    let sub = &scene.subject;
    if sub.scale == 1.0 && sub.limb_length_pct == 0.0 && sub.marker_offset_mm == 0.0 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(scene.seed ^ MISMATCH_SALT);
    let limb_sd = sub.limb_length_pct / 100.0;
    let nb = nominal.model.ffi().nbody as usize;
    let limb: Vec<f64> = (0..nb)
        .map(|_| limb_sd * rng.sample::<f64, _>(rand_distr::StandardNormal))
        .collect();
    let mm = sub.marker_offset_mm / 1000.0;
    let offsets: Vec<nalgebra::Vector3<f64>> = (0..nominal.n_markers())
        .map(|_| nalgebra::Vector3::from_fn(|_, _| mm * rng.sample::<f64, _>(rand_distr::StandardNormal)))
        .collect();
    Some(nominal.perturbed(sub.scale, &limb, &offsets))
}

/// Salt of the subject-mismatch random stream.
const MISMATCH_SALT: u64 = 0x6d69_736d_6174_6368;
/// Salt that separates the detector's random streams from the choreography's.
const DETECT_SALT: u64 = 0x7472_656c_6c69_7331;
/// Frames per parallel work item: large enough to amortise the Embree device set-up.
const CHUNK: usize = 256;

/// Receives each rendered camera-frame, from worker threads, in no particular order.
pub type ImageSink<'a> = dyn Fn(&CameraImage<'_>) -> Result<()> + Sync + 'a;

/// Simulates a scene; `progress(n)` is called with the number of frames just finished.
pub fn simulate(scene: &Scene, progress: &(dyn Fn(usize) + Sync)) -> Result<Sequence> {
    simulate_inner(scene, None, progress)
}

/// [`simulate`], rendering every camera-frame and handing the images to `sink` (an error
/// from the sink stops the simulation and is returned).
pub fn simulate_with_images(
    scene: &Scene,
    sink: &ImageSink<'_>,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Sequence> {
    simulate_inner(scene, Some(sink), progress)
}

fn simulate_inner(scene: &Scene, sink: Option<&ImageSink<'_>>, progress: &(dyn Fn(usize) + Sync)) -> Result<Sequence> {
    let nominal = scene.build_subject()?;
    let perturbed = mismatched_subject(scene, &nominal);
    let subject = perturbed.as_ref().unwrap_or(&nominal);
    let rig = scene.build_rig()?;
    let n = scene.frames();
    let poses = match &scene.motion {
        MotionSpec::Dance(cfg) => choreography::generate(subject, cfg, scene.fps, scene.duration, scene.seed),
        MotionSpec::Bvh(cfg) => crate::bvh::play(subject, cfg, &scene.dir, scene.fps, scene.duration)?,
    };
    if poses.len() != n {
        return Err(Error::Model(format!(
            "the motion produced {} frames, expected {n}",
            poses.len()
        )));
    }
    // The per-pixel rays of every camera, once for all chunks, when anything is rendered.
    let rendering = sink.is_some() || scene.sensor.detector == Detector::Image;
    let rays: Vec<CameraRays> = if rendering {
        rig.cameras.iter().map(CameraRays::new).collect()
    } else {
        Vec::new()
    };
    let images = rendering.then_some(Images { rays: &rays, sink });
    let chunks: Vec<Vec<FrameOut>> = poses
        .par_chunks(CHUNK)
        .enumerate()
        .map(|(ci, chunk)| simulate_chunk(scene, subject, &rig, ci * CHUNK, chunk, images.as_ref(), progress))
        .collect::<Result<_>>()?;
    let mut observations = Observations {
        frames: Vec::with_capacity(n),
    };
    let mut truth = Truth::default();
    for f in chunks.into_iter().flatten() {
        observations.frames.push(Frame {
            cameras: f.cameras.iter().map(|c| c.detections.clone()).collect(),
        });
        truth.labels.push(f.cameras.into_iter().map(|c| c.labels).collect());
        truth.markers.push(f.markers);
        truth.visibility.push(f.visibility);
    }
    truth.poses = poses;
    let meta = Meta {
        format: FORMAT.into(),
        version: FORMAT_VERSION,
        fps: scene.fps,
        frames: n,
        subject: "subject.xml".into(),
        markers: subject.marker_names.clone(),
        cameras: rig
            .cameras
            .iter()
            .map(|c| CameraMeta {
                name: c.name.clone(),
                width: c.width,
                height: c.height,
            })
            .collect(),
    };
    let mut pose_names: Vec<String> = ["root_x", "root_y", "root_z", "root_qw", "root_qx", "root_qy", "root_qz"]
        .map(String::from)
        .into();
    pose_names.extend(subject.joints.iter().map(|j| j.name.clone()));
    Ok(Sequence {
        meta,
        rig,
        subject_xml: nominal.xml.clone(),
        pose_names,
        observations,
        truth,
    })
}

/// What a chunk needs to render: the cameras' rays and where the images go.
struct Images<'a> {
    rays: &'a [CameraRays],
    sink: Option<&'a ImageSink<'a>>,
}

/// A chunk's renderer, and per camera an image detector and a render buffer.
struct Imaging<'a> {
    images: &'a Images<'a>,
    renderer: Renderer,
    detectors: Vec<ImageDetector>,
    rendered: Vec<Rendered>,
}

impl Imaging<'_> {
    /// Hands the current frame's image of every camera to `sink`, cameras in parallel: the
    /// image detector's own, or (analytic detector) a clean render made here.
    fn emit(&mut self, detector: Detector, frame: usize, sink: &ImageSink<'_>) -> Result<()> {
        let (renderer, rays) = (&self.renderer, self.images.rays);
        let image = |camera: usize, intensity: &[u8], r: &Rendered| {
            sink(&CameraImage {
                frame,
                camera,
                width: r.width,
                height: r.height,
                intensity,
                depth: &r.depth,
            })
        };
        match detector {
            Detector::Analytic => self.rendered.par_iter_mut().enumerate().try_for_each(|(c, r)| {
                renderer.render_into(&rays[c], None, r);
                image(c, &r.intensity, r)
            }),
            Detector::Image => self.detectors.par_iter_mut().enumerate().try_for_each(|(c, d)| {
                let (intensity, r) = d.image();
                image(c, intensity, r)
            }),
        }
    }
}

struct FrameOut {
    cameras: Vec<CameraFrame>,
    markers: Vec<Point3<f64>>,
    visibility: Vec<bool>,
}

fn simulate_chunk(
    scene: &Scene,
    subject: &Subject,
    rig: &Rig,
    first: usize,
    poses: &[Vec<f64>],
    images: Option<&Images<'_>>,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<FrameOut>> {
    let embree = |e| Error::Model(format!("Embree: {e}"));
    let mut data = subject.data();
    subject.set_pose(&mut data, &poses[0]);
    let template = subject.shapes(&data);
    let mut occluder = Occluder::new(&template).map_err(embree)?;
    let mut imaging = match images {
        Some(images) => Some(Imaging {
            images,
            renderer: Renderer::new(&template, subject.n_markers(), scene.sensor.render_options()).map_err(embree)?,
            detectors: rig.cameras.iter().map(|_| ImageDetector::new()).collect(),
            rendered: rig.cameras.iter().map(|_| Rendered::default()).collect(),
        }),
        None => None,
    };
    let mut out = Vec::with_capacity(poses.len());
    for (k, q) in poses.iter().enumerate() {
        subject.set_pose(&mut data, q);
        let markers = subject.markers(&data);
        let shapes = subject.shapes(&data);
        occluder.update(&shapes);
        let visibility = occluder.visibility(&markers, &rig.cameras);
        let mut rng = ChaCha8Rng::seed_from_u64(scene.seed ^ DETECT_SALT);
        rng.set_stream((first + k) as u64);
        let nc = rig.cameras.len();
        let cameras = match imaging.as_mut() {
            None => rig
                .cameras
                .iter()
                .enumerate()
                .map(|(c, cam)| detect(&scene.sensor, cam, &markers, |m| visibility[m * nc + c], &mut rng))
                .collect(),
            Some(im) => {
                im.renderer.update(&shapes, &markers);
                let mut frames = Vec::with_capacity(nc);
                for (c, cam) in rig.cameras.iter().enumerate() {
                    frames.push(match scene.sensor.detector {
                        Detector::Analytic => {
                            detect(&scene.sensor, cam, &markers, |m| visibility[m * nc + c], &mut rng)
                        }
                        Detector::Image => {
                            im.detectors[c].detect(&scene.sensor, &im.renderer, &im.images.rays[c], &mut rng)
                        }
                    });
                }
                if let Some(sink) = im.images.sink {
                    im.emit(scene.sensor.detector, first + k, sink)?;
                }
                frames
            }
        };
        out.push(FrameOut {
            cameras,
            markers,
            visibility,
        });
        if k % 16 == 15 {
            progress(16);
        }
    }
    progress(poses.len() % 16);
    Ok(out)
}
