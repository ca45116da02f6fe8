//! What a tracker may read: 2D detections per frame and camera (`detections.csv`) and the
//! sequence's metadata (`meta.toml`). A detection's index is its order within its frame and
//! camera; the order carries no information about which marker made it.
use crate::error::{parse_toml, read_to_string, write_atomic, Error, Result};
use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// Name and version of the sequence folder format.
pub const FORMAT: &str = "trellis-sequence";
pub const FORMAT_VERSION: u32 = 1;

/// The detections of one frame: one list per camera, in the rig's camera order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frame {
    pub cameras: Vec<Vec<Point2<f64>>>,
}

/// A whole sequence of detections.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observations {
    pub frames: Vec<Frame>,
}

/// Image size of one camera, as listed in `meta.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraMeta {
    pub name: String,
    pub width: u32,
    pub height: u32,
}

/// `observations/meta.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Meta {
    pub format: String,
    pub version: u32,
    pub fps: f64,
    pub frames: usize,
    /// The subject model file, relative to `observations/`.
    pub subject: String,
    pub markers: Vec<String>,
    #[serde(rename = "camera")]
    pub cameras: Vec<CameraMeta>,
}

impl Meta {
    pub fn load(path: &Path) -> Result<Meta> {
        let meta: Meta = parse_toml(path, &read_to_string(path)?)?;
        if meta.format != FORMAT {
            return Err(Error::invalid(
                path,
                "format",
                format!("expected `{FORMAT}`, found `{}`", meta.format),
            ));
        }
        if meta.version != FORMAT_VERSION {
            return Err(Error::invalid(
                path,
                "version",
                format!("this Trellis reads version {FORMAT_VERSION}, not {}", meta.version),
            ));
        }
        if !(meta.fps.is_finite() && meta.fps > 0.0) {
            return Err(Error::invalid(path, "fps", "must be a positive number"));
        }
        Ok(meta)
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let body = toml::to_string(self).expect("meta always serialises");
        write_atomic(path, format!("# Trellis sequence metadata\n{body}").as_bytes())
    }
}

impl Observations {
    /// `detections.csv`: header `frame,camera,x,y`, pixels, rows grouped by frame then camera.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("frame,camera,x,y\n");
        for (f, frame) in self.frames.iter().enumerate() {
            for (c, dets) in frame.cameras.iter().enumerate() {
                for p in dets {
                    let _ = writeln!(s, "{f},{c},{:.4},{:.4}", p.x, p.y);
                }
            }
        }
        s
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        write_atomic(path, self.to_csv().as_bytes())
    }

    /// Reads `detections.csv` for a sequence of `frames` frames and `cameras` cameras.
    /// Malformed lines are errors naming the line; non-finite coordinates are kept (so every
    /// detection keeps its index) and reported in the returned warnings.
    pub fn load(path: &Path, frames: usize, cameras: usize) -> Result<(Observations, Vec<String>)> {
        let text = read_to_string(path)?;
        Observations::parse(path, &text, frames, cameras)
    }

    pub fn parse(path: &Path, text: &str, frames: usize, cameras: usize) -> Result<(Observations, Vec<String>)> {
        let mut obs = Observations {
            frames: vec![
                Frame {
                    cameras: vec![Vec::new(); cameras]
                };
                frames
            ],
        };
        let mut warnings = Vec::new();
        let mut lines = text.lines().enumerate();
        match lines.next() {
            Some((_, h)) if h.trim() == "frame,camera,x,y" => {}
            _ => return Err(Error::parse(path, 1, "expected the header `frame,camera,x,y`")),
        }
        for (i, line) in lines {
            let n = i + 1;
            if line.trim().is_empty() {
                continue;
            }
            let mut it = line.split(',');
            let mut field = |name: &str| {
                it.next()
                    .map(str::trim)
                    .ok_or_else(|| Error::parse(path, n, format!("missing `{name}`")))
            };
            let (f, c, x, y) = (field("frame")?, field("camera")?, field("x")?, field("y")?);
            let f: usize = f
                .parse()
                .map_err(|_| Error::parse(path, n, format!("frame `{f}` is not a frame number")))?;
            let c: usize = c
                .parse()
                .map_err(|_| Error::parse(path, n, format!("camera `{c}` is not a camera number")))?;
            let x: f64 = x
                .parse()
                .map_err(|_| Error::parse(path, n, format!("x `{x}` is not a number")))?;
            let y: f64 = y
                .parse()
                .map_err(|_| Error::parse(path, n, format!("y `{y}` is not a number")))?;
            if f >= frames {
                return Err(Error::parse(
                    path,
                    n,
                    format!("frame {f} is past the sequence's {frames} frames"),
                ));
            }
            if c >= cameras {
                return Err(Error::parse(
                    path,
                    n,
                    format!("camera {c} is not in the rig ({cameras} cameras)"),
                ));
            }
            if !(x.is_finite() && y.is_finite()) {
                // Kept, so later detections keep their indices; the tracker ignores it.
                warnings.push(format!(
                    "{}:{n}: a detection with non-finite coordinates will be ignored",
                    path.display()
                ));
            }
            obs.frames[f].cameras[c].push(Point2::new(x, y));
        }
        Ok((obs, warnings))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    #[test]
    fn csv_round_trip_and_bad_lines() {
        let obs = Observations {
            frames: vec![
                Frame {
                    cameras: vec![vec![Point2::new(1.5, 2.25)], vec![]],
                },
                Frame {
                    cameras: vec![vec![], vec![Point2::new(3.0, 4.0), Point2::new(-0.5, 479.0)]],
                },
            ],
        };
        let p = PathBuf::from("d.csv");
        let (back, w) = Observations::parse(&p, &obs.to_csv(), 2, 2).unwrap();
        assert_eq!(back, obs);
        assert!(w.is_empty());
        let e = Observations::parse(&p, "frame,camera,x,y\n0,0,1,2\n0,zero,1,2\n", 2, 2)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("d.csv:3:"), "{e}");
        let (o, w) = Observations::parse(&p, "frame,camera,x,y\n0,0,NaN,2\n0,0,1,2\n", 1, 1).unwrap();
        assert_eq!(o.frames[0].cameras[0].len(), 2);
        assert!(o.frames[0].cameras[0][0].x.is_nan());
        assert_eq!(w.len(), 1);
        assert!(Observations::parse(&p, "frame,camera,x,y\n0,3,1,2\n", 1, 1).is_err());
        assert!(Observations::parse(&p, "", 1, 1).is_err());
    }
}
