//! A sequence's `truth/` folder: what made each detection, the true pose and 3D markers, and
//! which markers each camera could see. Written by the simulator, read by the bench; a
//! tracker never reads it.
//!
//! | file | columns |
//! | --- | --- |
//! | `labels.csv` | `frame,camera,detection,label`: a marker name, names joined by `+` for a merged blob, or `FA` |
//! | `markers.csv` | `frame,marker,x,y,z` (m, world frame) |
//! | `pose.csv` | `frame,<qpos names>` (see [`crate::result::pose_names`]) |
//! | `visibility.csv` | `frame,camera,<marker names>` (1 = visible) |
//!
//! With realistic variation (a population subject, start poses, drawn sensor values, camera
//! dropouts, exits and occlusions, a random rig) two more files record every value that was
//! drawn; they are written only when something varies, so an idealised sequence's folder is
//! the same as before they existed:
//!
//! | file | contents |
//! | --- | --- |
//! | `subject.xml` | the simulated body's MJCF: the nominal model (still `observations/subject.xml`) with its lengths and marker sites as simulated |
//! | `variation.toml` | [`Variation`]: stature, scale, segment factors, marker offsets, start pose, sensor values, dropout/exit/occlusion intervals, the random rig's draws |
//!
//! A marker hidden by an exit or an occlusion, or seen by a camera during its dropout, is
//! not visible in `visibility.csv`: the file says which markers each camera delivered a
//! chance to detect.
use crate::error::{parse_toml, read_to_string, write_atomic, Error, Result};
use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// What made a detection.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Label {
    /// Nothing on the subject: a false alarm.
    FalseAlarm,
    /// Indices of the markers whose blobs merged into this detection (one unless merged).
    Markers(Vec<usize>),
}

/// Labels per frame, per camera, per detection (in the detections' order).
pub type Labels<T> = Vec<Vec<Vec<T>>>;

/// The exact truth of a sequence, never shown to a tracker.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Truth {
    /// Per frame, per camera, per detection (same order as the observations).
    pub labels: Labels<Label>,
    /// Per frame, the world position of every marker.
    pub markers: Vec<Vec<Point3<f64>>>,
    /// Per frame, the true qpos.
    pub poses: Vec<Vec<f64>>,
    /// Per frame, visibility of marker m from camera c at `m * cameras + c`.
    pub visibility: Vec<Vec<bool>>,
    /// What was drawn for this sequence (`variation.toml`); `None` for an idealised one.
    pub variation: Option<Variation>,
    /// The simulated body's MJCF (`subject.xml`) when it differs from the nominal model.
    pub subject_xml: Option<String>,
}

/// Everything the simulator drew for one sequence (`truth/variation.toml`). Each part is
/// present only when that part varied; lengths in m unless the name says otherwise.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variation {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub subject: Option<SubjectVariation>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<StartVariation>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor: Option<SensorVariation>,
    /// Cameras that delivered nothing (no detections, no false alarms) for a stretch.
    #[serde(default, rename = "dropout", skip_serializing_if = "Vec::is_empty")]
    pub dropouts: Vec<Interval>,
    /// Stretches in which the subject was out of every camera's view (no marker seen; false
    /// alarms went on).
    #[serde(default, rename = "exit", skip_serializing_if = "Vec::is_empty")]
    pub exits: Vec<Interval>,
    /// Stretches in which every marker was hidden with the subject in place.
    #[serde(default, rename = "occlusion", skip_serializing_if = "Vec::is_empty")]
    pub occlusions: Vec<Interval>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rig: Option<RigVariation>,
}

/// The simulated subject against the nominal model.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubjectVariation {
    /// Standing height of the nominal model (top of the head to the soles, zero pose).
    pub model_stature_m: f64,
    /// Standing height of the simulated body.
    pub stature_m: f64,
    /// Factor on every length.
    pub scale: f64,
    /// Per body (MJCF order), the factor on its segment (the offsets of its children, its
    /// geoms' lengths and its sites), on top of `scale`; 1 = the model's proportions.
    #[serde(default, rename = "segment", skip_serializing_if = "Vec::is_empty")]
    pub segments: Vec<SegmentFactor>,
    /// Per marker (marker set order), how its site was moved.
    #[serde(default, rename = "marker", skip_serializing_if = "Vec::is_empty")]
    pub markers: Vec<MarkerOffset>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentFactor {
    pub body: String,
    pub factor: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerOffset {
    pub name: String,
    /// The body that carries the marker.
    pub body: String,
    /// The site's displacement in its body's frame (after scaling and segment factors).
    pub offset: [f64; 3],
    /// Straight-line length of `offset` (mm).
    pub distance_mm: f64,
    /// `"skin"` (moved along the skin), `"misplaced"` (moved along the skin by the misplaced
    /// distance), `"none"`; a `marker_offset_mm` noise is included in `offset` either way.
    pub kind: String,
}

/// The opening of the motion.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartVariation {
    /// `"a-pose"`, `"t-pose"`, `"arms-down"`, `"relaxed"` or `"mid-motion"`.
    pub kind: String,
    /// Mid-motion: seconds of motion skipped before the first frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub skipped_s: Option<f64>,
    /// The start pose's joint angles (degrees) that differ from the zero pose.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub angles_deg: BTreeMap<String, f64>,
}

/// The sensor values of the sequence (drawn or as given).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorVariation {
    pub noise_px: f64,
    pub detect_prob: f64,
    pub false_alarms: f64,
    pub merge_radius_px: f64,
}

/// A stretch of frames: frame k is inside when `start_s ≤ k / fps < end_s`, i.e. frames
/// `first_frame..end_frame` (end excluded, at most the sequence's length).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Interval {
    /// The camera (rig order) for a dropout; absent for exits and occlusions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<usize>,
    pub start_s: f64,
    pub end_s: f64,
    pub first_frame: usize,
    pub end_frame: usize,
}

impl Interval {
    /// The interval `[start_s, end_s)` on a sequence of `frames` frames at `fps`.
    pub fn new(camera: Option<usize>, start_s: f64, end_s: f64, fps: f64, frames: usize) -> Interval {
        let frame = |t: f64| ((t * fps).ceil().max(0.0) as usize).min(frames);
        Interval {
            camera,
            start_s,
            end_s,
            first_frame: frame(start_s),
            end_frame: frame(end_s),
        }
    }

    pub fn contains(&self, frame: usize) -> bool {
        (self.first_frame..self.end_frame).contains(&frame)
    }
}

/// What a random rig drew (the cameras themselves are `observations/rig.toml`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigVariation {
    /// The seed the rig was drawn from.
    pub seed: u64,
    /// `"ring"` or `"wall"`.
    pub layout: String,
    /// Wall layout: half-sizes (x, y) of the rectangle the cameras are on, and its turn (deg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub walls_m: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub walls_turn_deg: Option<f64>,
    #[serde(default, rename = "camera", skip_serializing_if = "Vec::is_empty")]
    pub cameras: Vec<RandomCamera>,
}

/// One camera of a random rig as drawn.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomCamera {
    pub name: String,
    /// `"ceiling"` or `"tripod"`.
    pub mount: String,
    /// `"landscape"` or `"portrait"`.
    pub orientation: String,
    pub width: u32,
    pub height: u32,
    /// Field of view across the sensor's long side (the lens's, landscape).
    pub fov_long_deg: f64,
    /// Horizontal field of view of the image as mounted (across its width).
    pub hfov_deg: f64,
    /// Direction of the camera from the volume centre (deg about z, 0 = +x).
    pub azimuth_deg: f64,
    /// Horizontal distance from the volume centre.
    pub distance_m: f64,
    pub height_m: f64,
    /// Turn of the optical axis away from the volume centre: yaw and pitch in the camera's
    /// frame, and roll about the axis (deg).
    pub aim_offset_deg: [f64; 3],
    /// Where the volume centre appears in the image (px).
    pub centre_px: [f64; 2],
    /// Brown–Conrady k1, k2, p1, p2, k3 (OpenCV order; zeros without distortion).
    pub distortion: [f64; 5],
}

impl Variation {
    /// True when nothing varied (nothing to write).
    pub fn is_empty(&self) -> bool {
        *self == Variation::default()
    }

    /// `variation.toml` text.
    pub fn to_toml(&self) -> String {
        let body = toml::to_string(self).expect("a variation always serialises");
        format!("# Trellis truth: every value drawn for this sequence (lengths in m, angles in degrees).\n\n{body}")
    }

    /// Reads `variation.toml`.
    pub fn load(path: &Path) -> Result<Variation> {
        parse_toml(path, &read_to_string(path)?)
    }
}

/// The label of a detection as written in `labels.csv`: marker names joined by `+`, or `FA`.
pub fn label_text(label: &Label, markers: &[String]) -> String {
    match label {
        Label::FalseAlarm => "FA".into(),
        Label::Markers(ms) => ms.iter().map(|&m| markers[m].as_str()).collect::<Vec<_>>().join("+"),
    }
}

/// `labels.csv` text (header `frame,camera,detection,label`) of any labelling, given how each
/// label is written.
pub fn labels_csv<T>(labels: &Labels<T>, text: impl Fn(&T) -> String) -> String {
    let mut s = String::from("frame,camera,detection,label\n");
    for (f, cams) in labels.iter().enumerate() {
        for (c, dets) in cams.iter().enumerate() {
            for (d, l) in dets.iter().enumerate() {
                let _ = writeln!(s, "{f},{c},{d},{}", text(l));
            }
        }
    }
    s
}

/// Reads a `labels.csv` (the truth's or a result's) of a sequence of `frames` frames and
/// `cameras` cameras with marker names `markers`. Every (frame, camera) must list its
/// detections 0, 1, … once each.
pub fn read_labels(path: &Path, frames: usize, cameras: usize, markers: &[String]) -> Result<Labels<Label>> {
    let text = read_to_string(path)?;
    parse_labels(path, &text, frames, cameras, markers)
}

/// [`read_labels`] from text (`path` names the source in errors).
pub fn parse_labels(
    path: &Path,
    text: &str,
    frames: usize,
    cameras: usize,
    markers: &[String],
) -> Result<Labels<Label>> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim() == "frame,camera,detection,label" => {}
        _ => {
            return Err(Error::parse(
                path,
                1,
                "expected the header `frame,camera,detection,label`",
            ))
        }
    }
    let mut out: Labels<Option<Label>> = vec![vec![Vec::new(); cameras]; frames];
    for (i, line) in lines {
        let n = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let v: Vec<&str> = line.split(',').map(str::trim).collect();
        if v.len() != 4 {
            return Err(Error::parse(path, n, "expected 4 fields"));
        }
        let num = |s: &str, what: &str| {
            s.parse::<usize>()
                .map_err(|_| Error::parse(path, n, format!("{what} `{s}` is not a number")))
        };
        let (f, c, d) = (num(v[0], "frame")?, num(v[1], "camera")?, num(v[2], "detection")?);
        if f >= frames {
            return Err(Error::invalid(
                path,
                "frame",
                format!("has frame {f} but the sequence has {frames} frames"),
            ));
        }
        if c >= cameras {
            return Err(Error::parse(
                path,
                n,
                format!("camera {c} is not in the rig ({cameras} cameras)"),
            ));
        }
        let label = if v[3] == "FA" {
            Label::FalseAlarm
        } else {
            let ms = v[3]
                .split('+')
                .map(|name| {
                    markers
                        .iter()
                        .position(|m| m == name)
                        .ok_or_else(|| Error::invalid(path, "label", format!("unknown marker name `{name}`")))
                })
                .collect::<Result<Vec<_>>>()?;
            Label::Markers(ms)
        };
        let slot = &mut out[f][c];
        if slot.len() <= d {
            slot.resize(d + 1, None);
        }
        if slot[d].replace(label).is_some() {
            return Err(Error::parse(
                path,
                n,
                format!("frame {f}, camera {c}, detection {d} is labelled twice"),
            ));
        }
    }
    out.into_iter()
        .enumerate()
        .map(|(f, cams)| {
            cams.into_iter()
                .enumerate()
                .map(|(c, dets)| {
                    dets.into_iter()
                        .enumerate()
                        .map(|(d, l)| {
                            l.ok_or_else(|| {
                                Error::invalid(
                                    path,
                                    "detection",
                                    format!("no label for frame {f}, camera {c}, detection {d}"),
                                )
                            })
                        })
                        .collect()
                })
                .collect()
        })
        .collect()
}

/// A `frame,<columns…>` table of numbers (`pose.csv`): the column names and one row per
/// line, in file order; empty or unreadable cells are NaN.
pub fn read_frame_table(path: &Path) -> Result<(Vec<String>, Vec<Vec<f64>>)> {
    let text = read_to_string(path)?;
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap_or("").split(',').map(String::from).collect();
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let v: Vec<f64> = line
            .split(',')
            .skip(1)
            .map(|s| s.trim().parse().unwrap_or(f64::NAN))
            .collect();
        if v.len() + 1 != header.len() {
            return Err(Error::parse(path, i + 2, format!("expected {} fields", header.len())));
        }
        rows.push(v);
    }
    Ok((header, rows))
}

/// `pose.csv` text: `frame` then the named qpos columns; `None` rows are left empty.
pub fn pose_csv(names: &[String], poses: impl Iterator<Item = Option<Vec<f64>>>) -> String {
    let mut s = format!("frame,{}\n", names.join(","));
    for (f, q) in poses.enumerate() {
        let _ = write!(s, "{f}");
        match q {
            Some(q) => q.iter().for_each(|v| {
                let _ = write!(s, ",{v:.9}");
            }),
            None => (0..names.len()).for_each(|_| s.push(',')),
        }
        s.push('\n');
    }
    s
}

impl Truth {
    /// Writes `labels.csv`, `markers.csv`, `pose.csv` and `visibility.csv` into `dir`, each
    /// atomically.
    pub fn save(&self, dir: &Path, markers: &[String], pose_names: &[String], cameras: usize) -> Result<()> {
        write_atomic(
            &dir.join("labels.csv"),
            labels_csv(&self.labels, |l| label_text(l, markers)).as_bytes(),
        )?;
        let mut s = String::from("frame,marker,x,y,z\n");
        for (f, ms) in self.markers.iter().enumerate() {
            for (m, p) in ms.iter().enumerate() {
                let _ = writeln!(s, "{f},{},{:.6},{:.6},{:.6}", markers[m], p.x, p.y, p.z);
            }
        }
        write_atomic(&dir.join("markers.csv"), s.as_bytes())?;
        let poses = pose_csv(pose_names, self.poses.iter().cloned().map(Some));
        write_atomic(&dir.join("pose.csv"), poses.as_bytes())?;
        let mut s = format!("frame,camera,{}\n", markers.join(","));
        for (f, vis) in self.visibility.iter().enumerate() {
            for c in 0..cameras {
                let _ = write!(s, "{f},{c}");
                for m in 0..markers.len() {
                    s.push_str(if vis[m * cameras + c] { ",1" } else { ",0" });
                }
                s.push('\n');
            }
        }
        write_atomic(&dir.join("visibility.csv"), s.as_bytes())?;
        if let Some(v) = self.variation.as_ref().filter(|v| !v.is_empty()) {
            write_atomic(&dir.join("variation.toml"), v.to_toml().as_bytes())?;
        }
        if let Some(xml) = &self.subject_xml {
            write_atomic(&dir.join("subject.xml"), xml.as_bytes())?;
        }
        Ok(())
    }

    /// Reads the `truth/` folder `dir` of a sequence of `frames` frames, `cameras` cameras and
    /// marker names `markers` (`variation.toml` and `subject.xml` when they are there).
    pub fn load(dir: &Path, frames: usize, cameras: usize, markers: &[String]) -> Result<Truth> {
        let labels = read_labels(&dir.join("labels.csv"), frames, cameras, markers)?;
        let pose_path = dir.join("pose.csv");
        let (_, poses) = read_frame_table(&pose_path)?;
        if poses.len() != frames {
            return Err(Error::invalid(
                &pose_path,
                "frame",
                format!("{} rows, the sequence has {frames} frames", poses.len()),
            ));
        }
        let markers_path = dir.join("markers.csv");
        let text = read_to_string(&markers_path)?;
        let mut pts = vec![vec![Point3::origin(); markers.len()]; frames];
        for (i, line) in text.lines().enumerate().skip(1) {
            let v: Vec<&str> = line.split(',').map(str::trim).collect();
            let bad = || Error::parse(&markers_path, i + 1, "expected `frame,marker,x,y,z`");
            if v.len() != 5 {
                return Err(bad());
            }
            let f: usize = v[0].parse().map_err(|_| bad())?;
            let m = markers.iter().position(|n| n == v[1]).ok_or_else(bad)?;
            let xyz: Vec<f64> = v[2..]
                .iter()
                .map(|s| s.parse())
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| bad())?;
            *pts.get_mut(f).and_then(|r| r.get_mut(m)).ok_or_else(bad)? = Point3::new(xyz[0], xyz[1], xyz[2]);
        }
        let vis_path = dir.join("visibility.csv");
        let text = read_to_string(&vis_path)?;
        let mut visibility = vec![vec![false; markers.len() * cameras]; frames];
        for (i, line) in text.lines().enumerate().skip(1) {
            let v: Vec<&str> = line.split(',').map(str::trim).collect();
            let bad = || Error::parse(&vis_path, i + 1, "expected `frame,camera,<0 or 1 per marker>`");
            if v.len() != markers.len() + 2 {
                return Err(bad());
            }
            let f: usize = v[0].parse().map_err(|_| bad())?;
            let c: usize = v[1].parse().map_err(|_| bad())?;
            if f >= frames || c >= cameras {
                return Err(bad());
            }
            for (m, s) in v[2..].iter().enumerate() {
                visibility[f][m * cameras + c] = *s == "1";
            }
        }
        let var_path = dir.join("variation.toml");
        let variation = if var_path.is_file() {
            Some(Variation::load(&var_path)?)
        } else {
            None
        };
        let xml_path = dir.join("subject.xml");
        let subject_xml = if xml_path.is_file() {
            Some(read_to_string(&xml_path)?)
        } else {
            None
        };
        Ok(Truth {
            labels,
            markers: pts,
            poses,
            visibility,
            variation,
            subject_xml,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn names() -> Vec<String> {
        ["A", "B", "C"].map(String::from).into()
    }

    #[test]
    fn truth_round_trips_through_its_folder() {
        let dir = std::env::temp_dir().join(format!("trellis-truth-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let t = Truth {
            labels: vec![
                vec![vec![Label::Markers(vec![0, 2]), Label::FalseAlarm], vec![]],
                vec![vec![], vec![Label::Markers(vec![1])]],
            ],
            markers: vec![vec![Point3::new(0.25, -1.5, 1.0); 3]; 2],
            poses: vec![vec![0.5, 0.25], vec![-1.0, 2.0]],
            visibility: vec![vec![true, false, false, true, true, true]; 2],
            ..Truth::default()
        };
        let pose_names: Vec<String> = ["p", "q"].map(String::from).into();
        t.save(&dir, &names(), &pose_names, 2).unwrap();
        assert!(!dir.join("variation.toml").exists() && !dir.join("subject.xml").exists());
        let back = Truth::load(&dir, 2, 2, &names()).unwrap();
        assert_eq!(back, t);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn variation_round_trips_and_is_written_only_when_something_varied() {
        let dir = std::env::temp_dir().join(format!("trellis-variation-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut angles = BTreeMap::new();
        angles.insert("l_shoulder_abd".to_string(), 90.0);
        let v = Variation {
            subject: Some(SubjectVariation {
                model_stature_m: 1.735,
                stature_m: 1.8123456789,
                scale: 1.0445,
                segments: vec![SegmentFactor {
                    body: "pelvis".into(),
                    factor: 0.97,
                }],
                markers: vec![MarkerOffset {
                    name: "A".into(),
                    body: "pelvis".into(),
                    offset: [0.001, -0.002, 0.0],
                    distance_mm: 2.236,
                    kind: "skin".into(),
                }],
            }),
            start: Some(StartVariation {
                kind: "t-pose".into(),
                skipped_s: None,
                angles_deg: angles,
            }),
            sensor: Some(SensorVariation {
                noise_px: 0.7,
                detect_prob: 0.9,
                false_alarms: 2.5,
                merge_radius_px: 1.5,
            }),
            dropouts: vec![Interval::new(Some(1), 0.5, 1.25, 4.0, 8)],
            exits: vec![Interval::new(None, 1.0, 9.0, 4.0, 8)],
            occlusions: vec![],
            rig: Some(RigVariation {
                seed: 3,
                layout: "wall".into(),
                walls_m: Some([3.0, 4.0]),
                walls_turn_deg: Some(12.0),
                cameras: vec![RandomCamera {
                    name: "cam0".into(),
                    mount: "ceiling".into(),
                    orientation: "portrait".into(),
                    width: 480,
                    height: 640,
                    distortion: [-0.2, 0.05, 0.0, 0.001, 0.0],
                    ..RandomCamera::default()
                }],
            }),
        };
        // [0.5, 1.25) s at 4 fps: frames 2, 3, 4; [1, 9) s: frames 4..8 (the end is clipped).
        assert_eq!((v.dropouts[0].first_frame, v.dropouts[0].end_frame), (2, 5));
        assert_eq!((v.exits[0].first_frame, v.exits[0].end_frame), (4, 8));
        let t = Truth {
            labels: vec![vec![vec![]]; 8],
            markers: vec![vec![Point3::origin()]; 8],
            poses: vec![vec![0.0]; 8],
            visibility: vec![vec![false]; 8],
            variation: Some(v),
            subject_xml: Some("<mujoco/>".into()),
        };
        let one: Vec<String> = vec!["A".into()];
        t.save(&dir, &one, &one, 1).unwrap();
        let back = Truth::load(&dir, 8, 1, &one).unwrap();
        assert_eq!(back, t);
        let e = Variation::load(&dir.join("missing.toml")).unwrap_err().to_string();
        assert!(e.contains("missing.toml"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn bad_label_files_name_the_line_or_field() {
        let p = PathBuf::from("l.csv");
        let ok = "frame,camera,detection,label\n0,0,0,A\n0,0,1,FA\n";
        assert_eq!(
            parse_labels(&p, ok, 1, 1, &names()).unwrap(),
            vec![vec![vec![Label::Markers(vec![0]), Label::FalseAlarm]]]
        );
        let err = |t: &str| parse_labels(&p, t, 1, 1, &names()).unwrap_err().to_string();
        assert!(err("frame,camera,detection,label\n0,0,0,Z\n").contains("unknown marker name `Z`"));
        assert!(err("frame,camera,detection,label\n0,0,1,A\n").contains("no label for frame 0, camera 0, detection 0"));
        assert!(err("frame,camera,detection,label\n0,0,0,A\n0,0,0,B\n").starts_with("l.csv:3:"));
        assert!(err("frame,camera,detection,label\n3,0,0,A\n").contains("has frame 3"));
        assert!(err("frame,camera,label\n").starts_with("l.csv:1:"));
    }
}
