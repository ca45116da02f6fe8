//! A tracking result folder: `labels.csv` (same header as the truth's, one marker name or
//! `FA` per detection), `labels_online.csv` (the fixed-lag output), `pose.csv` (solved qpos per
//! frame), `pose.bvh` (the solved skeleton, [`crate::bvh_out`]), `markers.c3d` (solved 3D
//! markers, the field's standard format, with gaps where no detection measured a marker) and
//! `summary.json`. One writer ([`write_results`], each file atomically) and the readers the
//! bench and the developer tools use.
use crate::c3d_out::{self, C3dPoint};
use crate::detections::Observations;
use crate::error::{read_to_string, write_atomic, Error, Result};
use crate::rig::Rig;
use crate::subject::Subject;
use crate::truth::{self, Label, Labels};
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

/// What a result's `markers.c3d` is measured against: the rig and the detections the
/// labels index, and whether the skeleton's estimate fills the gaps.
#[derive(Clone, Copy)]
pub struct Measured<'a> {
    pub rig: &'a Rig,
    pub observations: &'a Observations,
    /// Write the skeleton's estimate of an unmeasured marker as valid (residual 0, the C3D
    /// mark of a modelled point) instead of as a gap.
    pub fill_gaps: bool,
}

/// The C3D points of a result: per frame, per marker, valid exactly where a detection was
/// labelled with the marker (residual: the RMS distance, in mm, from the solved marker to
/// the rays of its labelled detections; camera mask: the cameras that saw it), else a gap
/// (−1), or the skeleton's estimate as a modelled point (residual 0) with `fill_gaps`.
/// Frames before the subject was found are gaps.
pub fn c3d_points(
    results: &[FrameResult],
    markers: &[Option<Vec<nalgebra::Point3<f64>>>],
    n: usize,
    measured: Measured,
) -> Vec<Vec<C3dPoint>> {
    let frames = &measured.observations.frames;
    results
        .iter()
        .zip(markers)
        .enumerate()
        .map(|(f, (r, ms))| {
            let dets = frames.get(f).map_or(&[][..], |fr| &fr.cameras[..]);
            c3d_frame(r, ms.as_deref(), n, measured.rig, dets, measured.fill_gaps)
        })
        .collect()
}

/// One frame of [`c3d_points`]: `r`'s labels of the frame's detections `dets` (per camera of
/// `rig`), `ms` the solved markers (`None`: all gaps).
pub fn c3d_frame(
    r: &FrameResult,
    ms: Option<&[nalgebra::Point3<f64>]>,
    n: usize,
    rig: &Rig,
    dets: &[Vec<nalgebra::Point2<f64>>],
    fill_gaps: bool,
) -> Vec<C3dPoint> {
    let Some(ms) = ms else {
        return vec![C3dPoint::GAP; n];
    };
    let mut sq = vec![0.0f64; n];
    let mut count = vec![0usize; n];
    let mut cams = vec![0u8; n];
    for (c, labels) in r.labels.iter().enumerate() {
        let (Some(cam), Some(dets)) = (rig.cameras.get(c), dets.get(c)) else {
            continue;
        };
        for (d, l) in labels.iter().enumerate() {
            let (Some(m), Some(uv)) = (l, dets.get(d)) else {
                continue;
            };
            if *m >= n || !(uv.x.is_finite() && uv.y.is_finite()) {
                continue;
            }
            let dist = (ms[*m] - cam.centre()).cross(&cam.ray(uv)).norm();
            sq[*m] += dist * dist;
            count[*m] += 1;
            if c < 7 {
                cams[*m] |= 1 << c;
            }
        }
    }
    (0..n)
        .map(|m| {
            let mm = [ms[m].x * 1000.0, ms[m].y * 1000.0, ms[m].z * 1000.0];
            let residual_mm = if count[m] > 0 {
                Some((sq[m] / count[m] as f64).sqrt() * 1000.0)
            } else if fill_gaps {
                Some(0.0)
            } else {
                None
            };
            C3dPoint {
                mm,
                residual_mm,
                cameras: cams[m],
            }
        })
        .collect()
}

/// Writes solved markers as a C3D file (floating point, millimetres), every solved frame's
/// markers valid (modelled, residual 0); frames without a solution are gaps. A tracking
/// result's markers go through [`c3d_points`] instead, which tells measured from filled.
pub fn write_c3d(
    path: &Path,
    markers: &[Option<Vec<nalgebra::Point3<f64>>>],
    names: &[String],
    fps: f64,
) -> Result<()> {
    let frames: Vec<Vec<C3dPoint>> = markers
        .iter()
        .map(|f| match f {
            None => vec![C3dPoint::GAP; names.len()],
            Some(ms) => ms
                .iter()
                .map(|p| C3dPoint {
                    mm: [p.x * 1000.0, p.y * 1000.0, p.z * 1000.0],
                    residual_mm: Some(0.0),
                    cameras: 0,
                })
                .collect(),
        })
        .collect();
    c3d_out::write(path, names, &frames, fps)
}

/// Checks that `dir` may receive a result: missing, empty, or an earlier result (it has a
/// `summary.json`), and not a sequence folder.
pub fn check_result_dir(dir: &Path) -> Result<()> {
    if dir.join("observations").exists() || dir.join("meta.toml").exists() {
        return Err(Error::invalid(
            dir,
            "--out",
            "is a sequence folder; write the result elsewhere",
        ));
    }
    if dir.exists() {
        let empty = std::fs::read_dir(dir).map(|mut d| d.next().is_none()).unwrap_or(false);
        if !dir.is_dir() || (!empty && !dir.join("summary.json").is_file()) {
            return Err(Error::invalid(
                dir,
                "--out",
                "exists and is not a Trellis result folder (no summary.json); choose another",
            ));
        }
    }
    Ok(())
}

/// Writes the whole result folder: the best path, the fixed-lag output as
/// `labels_online.csv` when given, `pose.csv` and `pose.bvh`, `markers.c3d` (gaps and
/// residuals from `measured`), and `subject.xml`, the subject the poses are of (the
/// tracker's calibrated body). Built in a folder beside `dir` and renamed into place, so a
/// failure leaves nothing; an earlier result there is replaced ([`check_result_dir`]).
pub fn write_results(
    dir: &Path,
    results: &[FrameResult],
    online: Option<&[FrameResult]>,
    subject: &Subject,
    summary: &Summary,
    measured: Measured,
) -> Result<()> {
    check_result_dir(dir)?;
    let staging = crate::StagedDir::new(dir, "summary.json", "a Trellis result folder")?;
    write_result_files(staging.path(), results, online, subject, summary, measured)?;
    staging.commit()
}

fn write_result_files(
    dir: &Path,
    results: &[FrameResult],
    online: Option<&[FrameResult]>,
    subject: &Subject,
    summary: &Summary,
    measured: Measured,
) -> Result<()> {
    let started = std::time::Instant::now();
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
    let poses: Vec<Option<Vec<f64>>> = results.iter().map(|r| r.qpos.clone()).collect();
    write_atomic(
        &dir.join("pose.bvh"),
        crate::bvh_out::bvh(subject, &poses, summary.fps).as_bytes(),
    )?;
    let markers = solved_markers(results, subject);
    let points = c3d_points(results, &markers, subject.n_markers(), measured);
    c3d_out::write(&dir.join("markers.c3d"), &subject.marker_names, &points, summary.fps)?;
    write_atomic(&dir.join("subject.xml"), subject.xml.as_bytes())?;
    write_summary(dir, summary, started)
}

/// Writes `summary.json`, its wall-clock counting the writing of the folder since `started`
/// as the stage `output` (all but the summary's own few bytes).
pub(crate) fn write_summary(dir: &Path, summary: &Summary, started: std::time::Instant) -> Result<()> {
    let mut summary = summary.clone();
    summary.add_wall("output", started.elapsed().as_secs_f64());
    let json = serde_json::to_string_pretty(&summary).expect("summary serialises");
    write_atomic(&dir.join("summary.json"), json.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use c3dio::prelude::*;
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
        // The frame without a solution is a gap (residual −1); solved ones are valid.
        assert!((0..3).all(|m| c3d.points[2][m].residual < 0.0));
        assert!((0..3).all(|m| c3d.points[3][m].residual >= 0.0));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
