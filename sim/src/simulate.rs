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
use crate::c3d_motion::{self, C3dPlayback};
use crate::choreography;
use crate::detect::{detect, CameraFrame};
use crate::events::Schedule;
use crate::image_detect::ImageDetector;
use crate::occlusion::Occluder;
use crate::population;
use crate::render::{CameraImage, CameraRays, Rendered, Renderer};
use crate::scene::SensorSpec;
use crate::scene::{Detector, MotionSpec, Scene};
use crate::start::{Start, StartPose};
use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use trellis_model::detections::{CameraMeta, Frame, Meta, FORMAT, FORMAT_VERSION};
use trellis_model::truth::{SensorVariation, StartVariation, Variation};
use trellis_model::{Error, Observations, Result, Rig, Sequence, Subject, Truth};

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
    let scene_model = scene.build_subject()?;
    let n = scene.frames();
    // C3D playback brings its own body and marker set (the file's markers).
    let playback: Option<C3dPlayback> = match &scene.motion {
        MotionSpec::C3d(cfg) => {
            let scale = (scene.subject.scale != 1.0).then_some(scene.subject.scale);
            Some(c3d_motion::play(
                &scene_model,
                cfg,
                &scene.path,
                &scene.dir,
                scene.fps,
                n,
                scale,
            )?)
        }
        _ => None,
    };
    let nominal = playback.as_ref().map_or(&scene_model, |p| &p.nominal);
    let varied = match playback {
        Some(_) => None,
        None => population::vary(&scene.subject, nominal, scene.seed)?,
    };
    let subject = match (&playback, &varied) {
        (Some(p), _) => &p.subject,
        (None, Some(v)) => &v.subject,
        (None, None) => nominal,
    };
    let (rig, rig_drawn) = scene.build_rig_drawn()?;
    let sensor = scene.sensor.drawn(scene.seed);
    let (poses, start, asked) = match &scene.motion {
        MotionSpec::Dance(cfg) => {
            let dance = choreography::choreograph(subject, cfg, scene.fps, scene.duration, scene.seed);
            (dance.frames, dance.opening, cfg.start)
        }
        MotionSpec::Bvh(cfg) => {
            let (frames, start) = crate::bvh::play(subject, cfg, &scene.dir, scene.fps, scene.duration, scene.seed)?;
            (frames, start, cfg.start_pose)
        }
        MotionSpec::C3d(_) => {
            let p = playback.as_ref().expect("played above");
            (p.poses.clone(), Start::a_pose(), StartPose::APose)
        }
    };
    let schedule = if scene.events.is_off() {
        Schedule::none()
    } else {
        Schedule::new(&scene.events, scene.seed, scene.fps, n, rig.cameras.len())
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
        .map(|(ci, chunk)| {
            let ctx = Context {
                scene,
                sensor: &sensor,
                schedule: &schedule,
                subject,
                rig: &rig,
                playback: playback.as_ref(),
            };
            simulate_chunk(&ctx, ci * CHUNK, chunk, images.as_ref(), progress)
        })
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
    let variation = Variation {
        subject: varied.as_ref().map(|v| v.record.clone()),
        start: (asked != StartPose::APose).then(|| start_record(&start, scene.fps)),
        sensor: scene.sensor.ranges.any().then_some(SensorVariation {
            noise_px: sensor.noise_px,
            detect_prob: sensor.detect_prob,
            false_alarms: sensor.false_alarms,
            merge_radius_px: sensor.merge_radius_px,
        }),
        dropouts: schedule.dropouts.clone(),
        exits: schedule.exits.clone(),
        occlusions: schedule.occlusions.clone(),
        rig: rig_drawn,
    };
    truth.variation = (!variation.is_empty()).then_some(variation);
    truth.subject_xml = varied.as_ref().and_then(|v| v.xml.clone());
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

/// What was drawn for the opening, for `truth/variation.toml`.
fn start_record(start: &Start, fps: f64) -> StartVariation {
    let mut angles_deg: std::collections::BTreeMap<String, f64> = start.angles.iter().cloned().collect();
    if start.roll_deg != 0.0 {
        angles_deg.insert("pelvis_roll".into(), start.roll_deg);
    }
    StartVariation {
        kind: start.kind.name().into(),
        skipped_s: (start.skip > 0.0).then(|| (start.skip * fps).round() / fps),
        angles_deg,
    }
}

/// What every chunk of a simulation shares.
struct Context<'a> {
    scene: &'a Scene,
    /// The sensor as drawn for this sequence.
    sensor: &'a SensorSpec,
    schedule: &'a Schedule,
    subject: &'a Subject,
    rig: &'a Rig,
    /// C3D playback: the markers the cameras see and where the file has them.
    playback: Option<&'a C3dPlayback>,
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
    ctx: &Context<'_>,
    first: usize,
    poses: &[Vec<f64>],
    images: Option<&Images<'_>>,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<FrameOut>> {
    let (scene, sensor, subject, rig) = (ctx.scene, ctx.sensor, ctx.subject, ctx.rig);
    let embree = |e| Error::Model(format!("Embree: {e}"));
    let mut data = subject.data();
    subject.set_pose(&mut data, &poses[0]);
    let template = subject.shapes(&data);
    let mut occluder = Occluder::new(&template).map_err(embree)?;
    let mut imaging = match images {
        Some(images) => Some(Imaging {
            images,
            renderer: Renderer::new(&template, subject.n_markers(), sensor.render_options()).map_err(embree)?,
            detectors: rig.cameras.iter().map(|_| ImageDetector::new()).collect(),
            rendered: rig.cameras.iter().map(|_| Rendered::default()).collect(),
        }),
        None => None,
    };
    let mut out = Vec::with_capacity(poses.len());
    let nc = rig.cameras.len();
    for (k, q) in poses.iter().enumerate() {
        let frame = first + k;
        subject.set_pose(&mut data, q);
        let shapes = subject.shapes(&data);
        occluder.update(&shapes);
        let (markers, mut visibility) = match ctx.playback {
            None => {
                let markers = subject.markers(&data);
                let visibility = occluder.visibility(&markers, &rig.cameras);
                (markers, visibility)
            }
            // The file's markers, tested for occlusion from outside the fitted body; a marker
            // in a gap is seen by no camera.
            Some(p) => {
                let markers = p.markers[frame].clone();
                let probes: Vec<Point3<f64>> = markers.iter().map(|m| c3d_motion::outside(&shapes, m)).collect();
                let mut visibility = occluder.visibility(&probes, &rig.cameras);
                for (m, &seen) in p.seen[frame].iter().enumerate() {
                    if !seen {
                        visibility[m * nc..(m + 1) * nc].fill(false);
                    }
                }
                (markers, visibility)
            }
        };
        // An exit or a total occlusion: no camera sees any marker (false alarms go on).
        let hidden = ctx.schedule.hidden(frame);
        if hidden {
            visibility.fill(false);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(scene.seed ^ DETECT_SALT);
        rng.set_stream(frame as u64);
        let mut cameras: Vec<CameraFrame> = match imaging.as_mut() {
            None => rig
                .cameras
                .iter()
                .enumerate()
                .map(|(c, cam)| detect(sensor, cam, &markers, |m| visibility[m * nc + c], &mut rng))
                .collect(),
            Some(im) => {
                im.renderer.update(&shapes, &markers);
                let mut frames = Vec::with_capacity(nc);
                for (c, cam) in rig.cameras.iter().enumerate() {
                    frames.push(match sensor.detector {
                        Detector::Analytic => detect(sensor, cam, &markers, |m| visibility[m * nc + c], &mut rng),
                        Detector::Image => {
                            im.detectors[c].detect_with(sensor, &im.renderer, &im.images.rays[c], hidden, &mut rng)
                        }
                    });
                }
                if let Some(sink) = im.images.sink {
                    im.emit(sensor.detector, frame, sink)?;
                }
                frames
            }
        };
        // A dropped camera delivers nothing; its detections were still made, so the other
        // cameras' random draws are those of a sequence without the dropout.
        for (c, cam) in cameras.iter_mut().enumerate() {
            if ctx.schedule.dropped(frame, c) {
                *cam = CameraFrame::default();
                for m in 0..markers.len() {
                    visibility[m * nc + c] = false;
                }
            }
        }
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
