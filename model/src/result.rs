//! A tracking result folder: `labels.csv` (same header as the truth's, one marker name or
//! `FA` per detection), `labels_online.csv` (the fixed-lag output), `pose.csv` (solved qpos per
//! frame), `markers.c3d` (solved 3D markers, the field's standard format) and
//! `summary.json`. One writer ([`write_results`], each file atomically) and the readers the
//! bench and the developer tools use.
use crate::error::{read_to_string, write_atomic, Error, Result};
use crate::subject::Subject;
use crate::truth::{self, Label, Labels};
use c3dio::prelude::*;
use std::path::Path;

/// A tracker's answer for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameResult {
    /// Solved qpos, or `None` before the subject was found.
    pub qpos: Option<Vec<f64>>,
    /// Per camera, per detection: the marker that made it, or `None` for a false alarm.
    pub labels: Vec<Vec<Option<usize>>>,
}

/// Timing and size of a tracking run (`summary.json`).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    /// Frames tracked.
    pub frames: usize,
    /// Wall-clock milliseconds per frame of everything the run did — start-up, tracking,
    /// refreshes, relabelling the best path, and from the command line also loading the
    /// sequence and writing the result — over the frames.
    pub ms_per_frame: f64,
    /// I: state hypotheses kept per frame.
    pub states: usize,
    /// J: association hypotheses per state.
    pub hypotheses: usize,
    /// The sequence's frame rate (Hz).
    pub fps: f64,
    /// CPU milliseconds per frame (summed over threads, so they may exceed the wall-clock)
    /// spent in association, visibility and pose solving.
    pub stage_ms_per_frame: std::collections::BTreeMap<String, f64>,
    /// `ms_per_frame` by stage (wall-clock ms per frame): they add up to it.
    #[serde(default)]
    pub wall_ms_per_frame: std::collections::BTreeMap<String, f64>,
    /// Input problems worked around.
    pub warnings: usize,
    /// The subject's shape as the tracker fitted it (absent when it did not fit one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub subject: Option<SubjectReport>,
}

/// The subject's shape fitted while tracking, against the nominal model.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SubjectReport {
    /// Overall scale of every length.
    pub scale: f64,
    /// Standing height of the fitted body (m).
    pub stature_m: f64,
    /// Standing height of the nominal model (m).
    pub model_stature_m: f64,
    /// Per body (by name), its segment's relative length change beyond the scale.
    pub segments: std::collections::BTreeMap<String, f64>,
    /// Per marker (by name), its offset (mm) from the nominal site.
    pub marker_offsets_mm: std::collections::BTreeMap<String, f64>,
    /// Fits of the whole shape made while tracking.
    pub fits: usize,
    /// What the fitted body still leaves of the markers' places (mm, 3D std).
    pub model_spread_mm: f64,
}

impl Summary {
    /// Adds `secs` of wall-clock over the whole run to `stage` and to `ms_per_frame`.
    pub fn add_wall(&mut self, stage: &str, secs: f64) {
        let ms = 1e3 * secs / self.frames.max(1) as f64;
        *self.wall_ms_per_frame.entry(stage.to_string()).or_default() += ms;
        self.ms_per_frame += ms;
    }

    /// Reads `summary.json`.
    pub fn load(path: &Path) -> Result<Summary> {
        serde_json::from_str(&read_to_string(path)?).map_err(|e| Error::parse(path, e.line(), e.to_string()))
    }
}

/// `labels.csv`: header `frame,camera,detection,label`, label = marker name or `FA`.
pub fn labels_csv(results: &[FrameResult], markers: &[String]) -> String {
    let labels: Labels<Option<usize>> = results.iter().map(|r| r.labels.clone()).collect();
    truth::labels_csv(&labels, |l| l.map_or("FA", |m| markers[m].as_str()).to_string())
}

/// Reads a result's `labels.csv` (one marker or `FA` per detection) for a sequence of
/// `frames` frames, `cameras` cameras and marker names `markers`.
pub fn read_labels(path: &Path, frames: usize, cameras: usize, markers: &[String]) -> Result<Labels<Option<usize>>> {
    let labels = truth::read_labels(path, frames, cameras, markers)?;
    labels
        .into_iter()
        .map(|cams| {
            cams.into_iter()
                .map(|dets| {
                    dets.into_iter()
                        .map(|l| match l {
                            Label::FalseAlarm => Ok(None),
                            Label::Markers(m) if m.len() == 1 => Ok(Some(m[0])),
                            Label::Markers(m) => Err(Error::invalid(
                                path,
                                "label",
                                format!(
                                    "`{}`: a result labels each detection with one marker",
                                    truth::label_text(&Label::Markers(m), markers)
                                ),
                            )),
                        })
                        .collect()
                })
                .collect()
        })
        .collect()
}

/// qpos column names: root position, root quaternion (w first), then the joints.
pub fn pose_names(subject: &Subject) -> Vec<String> {
    let mut names: Vec<String> = ["root_x", "root_y", "root_z", "root_qw", "root_qx", "root_qy", "root_qz"]
        .map(String::from)
        .into();
    names.extend(subject.joints.iter().map(|j| j.name.clone()));
    names
}

/// `pose.csv`: frame then qpos; empty cells before the subject was found.
pub fn pose_csv(results: &[FrameResult], subject: &Subject) -> String {
    truth::pose_csv(&pose_names(subject), results.iter().map(|r| r.qpos.clone()))
}

/// Reads a result's `pose.csv`: one row per frame, `None` where the subject was not found
/// (empty cells); every row must have `nq` values.
pub fn read_poses(path: &Path, nq: usize) -> Result<Vec<Option<Vec<f64>>>> {
    let (header, rows) = truth::read_frame_table(path)?;
    if header.len() != nq + 1 {
        return Err(Error::invalid(
            path,
            "header",
            format!(
                "{} columns, the subject has {nq} qpos values",
                header.len().saturating_sub(1)
            ),
        ));
    }
    Ok(rows
        .into_iter()
        .map(|r| r.iter().all(|v| v.is_finite()).then_some(r))
        .collect())
}

/// Solved 3D marker positions per frame (`None` before the subject was found).
pub fn solved_markers(results: &[FrameResult], subject: &Subject) -> Vec<Option<Vec<nalgebra::Point3<f64>>>> {
    let mut data = subject.data();
    results
        .iter()
        .map(|r| {
            r.qpos.as_ref().map(|q| {
                subject.set_pose(&mut data, q);
                subject.markers(&data)
            })
        })
        .collect()
}

/// Writes the solved markers as a C3D file (floating point, millimetres). Frames without a
/// solution (before the subject was first found) hold zeros, which C3D tools read as gaps.
pub fn write_c3d(
    path: &Path,
    markers: &[Option<Vec<nalgebra::Point3<f64>>>],
    names: &[String],
    fps: f64,
) -> Result<()> {
    let n = names.len();
    let mut cells = Vec::with_capacity(markers.len() * n);
    for frame in markers {
        for m in 0..n {
            let mut p = MarkerPoint::default();
            match frame {
                Some(ms) => {
                    let x = ms[m] * 1000.0;
                    p.point = [x.x as f32, x.y as f32, x.z as f32];
                    p.residual = 0.0;
                }
                None => p.residual = 0.0,
            }
            cells.push(p);
        }
    }
    let mut c3d = C3d::new();
    // The writer looks up every standard group by name.
    for (g, d) in [
        ("POINT", "3D points"),
        ("ANALOG", "analog data"),
        ("FORCE_PLATFORM", "force platforms"),
        ("EVENT", "events"),
        ("MANUFACTURER", "software"),
        ("SEG", "segments"),
    ] {
        c3d.parameters.insert_group(g, d.to_string());
    }
    c3d.points.points = grid::Grid::from_vec(cells, n.max(1));
    c3d.points.labels = names.iter().map(|s| s.chars().take(30).collect()).collect();
    c3d.points.descriptions = names.iter().map(|_| "Trellis solved marker".to_string()).collect();
    c3d.points.units = ['m', 'm', ' ', ' '];
    c3d.points.frame_rate = fps as f32;
    // Positive here; the writer stores −scale in the header to mean floating point.
    c3d.points.scale_factor = 1.0;
    // Readers take scale and rate from the POINT group; the writer does not add them itself.
    c3d.parameters.insert("POINT", "SCALE", Parameter::float(-1.0));
    c3d.parameters.insert("POINT", "RATE", Parameter::float(fps as f32));
    c3d.points.first_frame = 1;
    c3d.points.last_frame = markers.len().min(u16::MAX as usize) as u16;
    let tmp = path.with_extension("tmp.c3d");
    c3d.write_path(tmp.clone())
        .map_err(|e| Error::Model(format!("{}: writing C3D: {e:?}", path.display())))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Writes the whole result folder (created if missing): the best path, the fixed-lag
/// output as `labels_online.csv` when given, and `subject.xml`, the subject the poses are of
/// (the tracker's calibrated body).
pub fn write_results(
    dir: &Path,
    results: &[FrameResult],
    online: Option<&[FrameResult]>,
    subject: &Subject,
    fps: f64,
    summary: &Summary,
) -> Result<()> {
    let started = std::time::Instant::now();
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    write_atomic(
        &dir.join("labels.csv"),
        labels_csv(results, &subject.marker_names).as_bytes(),
    )?;
    if let Some(online) = online {
        write_atomic(
            &dir.join("labels_online.csv"),
            labels_csv(online, &subject.marker_names).as_bytes(),
        )?;
    }
    write_atomic(&dir.join("pose.csv"), pose_csv(results, subject).as_bytes())?;
    write_c3d(
        &dir.join("markers.c3d"),
        &solved_markers(results, subject),
        &subject.marker_names,
        fps,
    )?;
    write_atomic(&dir.join("subject.xml"), subject.xml.as_bytes())?;
    // The summary counts the writing too (all but its own few bytes).
    let mut summary = summary.clone();
    summary.add_wall("output", started.elapsed().as_secs_f64());
    let json = serde_json::to_string_pretty(&summary).expect("summary serialises");
    write_atomic(&dir.join("summary.json"), json.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn c3d_round_trips_through_the_reader() {
        let dir = std::env::temp_dir().join(format!("trellis-c3d-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.c3d");
        let names: Vec<String> = ["A", "B", "C"].map(String::from).into();
        let frames: Vec<Option<Vec<Point3<f64>>>> = (0..5)
            .map(|f| {
                (f != 2).then(|| {
                    (0..3)
                        .map(|m| Point3::new(f as f64 * 0.1, m as f64 * 0.2, 1.0))
                        .collect()
                })
            })
            .collect();
        write_c3d(&path, &frames, &names, 25.0).unwrap();
        let c3d = C3d::load_path(path.clone()).unwrap();
        assert_eq!(
            c3d.points
                .labels
                .iter()
                .map(|s| s.trim().to_string())
                .collect::<Vec<_>>(),
            names
        );
        assert_eq!(c3d.points.rows(), 5);
        assert!((c3d.points.frame_rate - 25.0).abs() < 1e-6);
        let p = c3d.points[3][1].point;
        assert!(
            (p[0] - 300.0).abs() < 1e-3 && (p[1] - 200.0).abs() < 1e-3 && (p[2] - 1000.0).abs() < 1e-3,
            "{p:?}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
