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
        Meta::parse(path, &read_to_string(path)?)
    }

    /// Parses and checks `meta.toml` text; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Meta> {
        let meta: Meta = parse_toml(path, text)?;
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
        check_header(path, lines.next().map(|(_, h)| h))?;
        for (i, line) in lines {
            let Some((f, c, p)) = parse_row(path, i + 1, line, frames, cameras)? else {
                continue;
            };
            if !(p.x.is_finite() && p.y.is_finite()) {
                warnings.push(non_finite_warning(path, i + 1));
            }
            obs.frames[f].cameras[c].push(p);
        }
        Ok((obs, warnings))
    }
}

fn check_header(path: &Path, header: Option<&str>) -> Result<()> {
    match header {
        Some(h) if h.trim() == "frame,camera,x,y" => Ok(()),
        _ => Err(Error::parse(path, 1, "expected the header `frame,camera,x,y`")),
    }
}

fn non_finite_warning(path: &Path, n: usize) -> String {
    // Kept, so later detections keep their indices; the tracker ignores it.
    format!(
        "{}:{n}: a detection with non-finite coordinates will be ignored",
        path.display()
    )
}

/// One row of `detections.csv` (line `n`): frame, camera and point, or `None` for a blank line.
fn parse_row(
    path: &Path,
    n: usize,
    line: &str,
    frames: usize,
    cameras: usize,
) -> Result<Option<(usize, usize, Point2<f64>)>> {
    if line.trim().is_empty() {
        return Ok(None);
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
    Ok(Some((f, c, Point2::new(x, y))))
}

/// Warnings whose text is kept when reading a stream (the rest are only counted).
const MAX_WARNINGS: usize = 100;

/// `detections.csv` read frame by frame, so a tracker holds one frame of it at a time.
/// [`DetectionStream::open`] reads the file once first to check every line (bad input is
/// refused before any work) and to collect the warnings; rows grouped by frame (as Trellis
/// writes them) are then streamed, and a file whose frames come out of order is read whole.
pub struct DetectionStream {
    source: Source,
    /// Warnings about the file (the first hundred) and how many there were.
    pub warnings: Vec<String>,
    pub warned: usize,
}

enum Source {
    Stream {
        lines: std::io::Lines<std::io::BufReader<std::fs::File>>,
        path: std::path::PathBuf,
        line: usize,
        frames: usize,
        cameras: usize,
        next: usize,
        /// A row of a later frame, read ahead.
        pending: Option<(usize, usize, Point2<f64>)>,
    },
    Whole(std::vec::IntoIter<Frame>),
}

impl DetectionStream {
    /// Opens `path` for a sequence of `frames` frames and `cameras` cameras.
    pub fn open(path: &Path, frames: usize, cameras: usize) -> Result<DetectionStream> {
        use std::io::BufRead as _;
        let reader = || -> Result<_> {
            let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
            Ok(std::io::BufReader::new(f).lines())
        };
        let mut lines = reader()?;
        let line = |l: Option<std::io::Result<String>>| l.transpose().map_err(|e| Error::io(path, e));
        check_header(path, line(lines.next())?.as_deref())?;
        let (mut warnings, mut warned, mut last, mut ordered) = (Vec::new(), 0, 0, true);
        let mut n = 1;
        while let Some(text) = line(lines.next())? {
            n += 1;
            let Some((f, _, p)) = parse_row(path, n, &text, frames, cameras)? else {
                continue;
            };
            if !(p.x.is_finite() && p.y.is_finite()) {
                if warnings.len() < MAX_WARNINGS {
                    warnings.push(non_finite_warning(path, n));
                }
                warned += 1;
            }
            ordered &= f >= last;
            last = f;
        }
        if warned > warnings.len() {
            warnings.push(format!(
                "{}: … and {} more non-finite detections",
                path.display(),
                warned - warnings.len()
            ));
        }
        let source = if ordered {
            let mut lines = reader()?;
            lines.next();
            Source::Stream {
                lines,
                path: path.to_path_buf(),
                line: 1,
                frames,
                cameras,
                next: 0,
                pending: None,
            }
        } else {
            let (obs, _) = Observations::load(path, frames, cameras)?;
            Source::Whole(obs.frames.into_iter())
        };
        Ok(DetectionStream {
            source,
            warnings,
            warned,
        })
    }
}

impl Iterator for DetectionStream {
    type Item = Result<Frame>;

    /// The next frame's detections (one list per camera); `None` after the last frame.
    fn next(&mut self) -> Option<Result<Frame>> {
        let Source::Stream {
            lines,
            path,
            line,
            frames,
            cameras,
            next,
            pending,
        } = &mut self.source
        else {
            let Source::Whole(it) = &mut self.source else {
                unreachable!()
            };
            return it.next().map(Ok);
        };
        if *next >= *frames {
            return None;
        }
        let mut frame = Frame {
            cameras: vec![Vec::new(); *cameras],
        };
        loop {
            if let Some((f, c, p)) = *pending {
                if f != *next {
                    break;
                }
                frame.cameras[c].push(p);
                *pending = None;
            }
            let text = match lines.next() {
                None => break,
                Some(Err(e)) => return Some(Err(Error::io(path, e))),
                Some(Ok(t)) => t,
            };
            *line += 1;
            match parse_row(path, *line, &text, *frames, *cameras) {
                Err(e) => return Some(Err(e)),
                Ok(row) => *pending = row,
            }
        }
        *next += 1;
        Some(Ok(frame))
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
