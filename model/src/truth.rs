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
use crate::error::{read_to_string, write_atomic, Error, Result};
use nalgebra::Point3;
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
        write_atomic(&dir.join("visibility.csv"), s.as_bytes())
    }

    /// Reads the `truth/` folder `dir` of a sequence of `frames` frames, `cameras` cameras and
    /// marker names `markers`.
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
        Ok(Truth {
            labels,
            markers: pts,
            poses,
            visibility,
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
        };
        let pose_names: Vec<String> = ["p", "q"].map(String::from).into();
        t.save(&dir, &names(), &pose_names, 2).unwrap();
        let back = Truth::load(&dir, 2, 2, &names()).unwrap();
        assert_eq!(back, t);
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
