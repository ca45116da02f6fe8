//! The BVH text format: a HIERARCHY of joints (ROOT, JOINT, End Site) with OFFSETs and
//! CHANNELS, then MOTION: `Frames:`, `Frame Time:` and one row of channel values per frame.
//!
//! The reader is token based (a `{` may share a line with its JOINT, as some exporters write)
//! but keeps the line of every token, so every error is `file:line: message`. Numbers may be
//! integers or floats (`0`, `-21`, `.0083333`, `1e-3`); lines may end in LF or CRLF, mixed.
//! Each frame must be exactly one line with one value per channel.
use std::path::{Path, PathBuf};
use trellis_model::error::{read_to_string, Error, Result};

/// One channel of a joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    fn from_name(s: &str) -> Option<Channel> {
        // Exporters differ in capitalisation (`Xrotation`, `XRotation`, `xrotation`).
        Some(match s.to_ascii_lowercase().as_str() {
            "xposition" => Channel::Xposition,
            "yposition" => Channel::Yposition,
            "zposition" => Channel::Zposition,
            "xrotation" => Channel::Xrotation,
            "yrotation" => Channel::Yrotation,
            "zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }

    /// The axis (0 = x, 1 = y, 2 = z).
    pub fn axis(self) -> usize {
        match self {
            Channel::Xposition | Channel::Xrotation => 0,
            Channel::Yposition | Channel::Yrotation => 1,
            Channel::Zposition | Channel::Zrotation => 2,
        }
    }

    pub fn is_rotation(self) -> bool {
        matches!(self, Channel::Xrotation | Channel::Yrotation | Channel::Zrotation)
    }
}

/// A joint of the file's skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    pub name: String,
    /// Index of the parent joint (`None` for the root). Parents come before their children.
    pub parent: Option<usize>,
    /// Offset from the parent joint in the parent's frame (file units, Y up).
    pub offset: [f64; 3],
    pub channels: Vec<Channel>,
    /// Index of the joint's first channel in a frame row.
    pub first_channel: usize,
    /// Offset of the `End Site` below this joint, if it has one.
    pub end_site: Option<[f64; 3]>,
}

/// A parsed BVH file.
#[derive(Clone, Debug, PartialEq)]
pub struct Bvh {
    /// The file (for error messages of later stages).
    pub path: PathBuf,
    pub joints: Vec<Joint>,
    /// Values per frame row (sum of the joints' channel counts).
    pub channels: usize,
    /// Seconds between frames.
    pub frame_time: f64,
    /// Channel values, `channels` per frame (rotations in degrees), frame after frame.
    pub values: Vec<f64>,
    /// Line of each frame's row in the file.
    pub frame_lines: Vec<usize>,
    /// Every rotation of the first row is written as a bare integer, as the CMU converter
    /// writes the T-pose it puts before the motion.
    pub integer_first_row: bool,
}

impl Bvh {
    /// Reads and parses a BVH file.
    pub fn load(path: &Path) -> Result<Bvh> {
        let text = read_to_string(path)?;
        Bvh::parse(path, &text)
    }

    /// Parses BVH text; `path` names the file in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Bvh> {
        Parser::new(path, text).bvh()
    }

    pub fn frames(&self) -> usize {
        self.frame_lines.len()
    }

    /// The channel values of frame `f`.
    pub fn frame(&self, f: usize) -> &[f64] {
        &self.values[f * self.channels..(f + 1) * self.channels]
    }

    /// Index of a joint by name.
    pub fn joint(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Length of the motion (s): `(frames − 1) × frame_time`.
    pub fn duration(&self) -> f64 {
        self.frames().saturating_sub(1) as f64 * self.frame_time
    }
}

struct Parser<'a> {
    path: &'a Path,
    /// The lines, without their line ending.
    lines: Vec<&'a str>,
    /// Current line (0-based) and byte position inside it.
    line: usize,
    col: usize,
}

impl<'a> Parser<'a> {
    fn new(path: &'a Path, text: &'a str) -> Parser<'a> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let lines = text.split('\n').map(|l| l.strip_suffix('\r').unwrap_or(l)).collect();
        Parser {
            path,
            lines,
            line: 0,
            col: 0,
        }
    }

    fn err(&self, line: usize, msg: impl Into<String>) -> Error {
        Error::parse(self.path, line + 1, msg)
    }

    /// The line an "unexpected end of file" is reported at: the last line with text.
    fn last_line(&self) -> usize {
        self.lines.iter().rposition(|l| !l.trim().is_empty()).unwrap_or(0)
    }

    /// The next whitespace-separated token and its line (0-based), or `None` at the end.
    fn token(&mut self) -> Option<(&'a str, usize)> {
        while self.line < self.lines.len() {
            let l = self.lines[self.line];
            let rest = &l[self.col..];
            let skip = rest.len() - rest.trim_start().len();
            let rest = &rest[skip..];
            if rest.is_empty() {
                self.line += 1;
                self.col = 0;
                continue;
            }
            let len = rest.find(char::is_whitespace).unwrap_or(rest.len());
            let start = self.col + skip;
            self.col = start + len;
            return Some((&l[start..start + len], self.line));
        }
        None
    }

    fn expect_token(&mut self, what: &str) -> Result<(&'a str, usize)> {
        match self.token() {
            Some(t) => Ok(t),
            None => Err(self.err(self.last_line(), format!("the file ends where {what} was expected"))),
        }
    }

    fn keyword(&mut self, kw: &str) -> Result<usize> {
        let (t, line) = self.expect_token(&format!("`{kw}`"))?;
        if t != kw {
            return Err(self.err(line, format!("expected `{kw}`, found `{}`", clip(t))));
        }
        Ok(line)
    }

    fn number(&mut self, what: &str) -> Result<f64> {
        let (t, line) = self.expect_token(what)?;
        parse_number(t).ok_or_else(|| self.err(line, format!("{what}: `{}` is not a number", clip(t))))
    }

    fn bvh(mut self) -> Result<Bvh> {
        self.keyword("HIERARCHY")?;
        let (t, line) = self.expect_token("`ROOT`")?;
        if t != "ROOT" {
            return Err(self.err(line, format!("expected `ROOT`, found `{}`", clip(t))));
        }
        let mut joints = Vec::new();
        let mut channels = 0;
        self.joint(None, &mut joints, &mut channels, 0)?;
        let (t, line) = self.expect_token("`MOTION`")?;
        match t {
            "MOTION" => {}
            "ROOT" => return Err(self.err(line, "more than one ROOT: only one skeleton per file is supported")),
            _ => return Err(self.err(line, format!("expected `MOTION`, found `{}`", clip(t)))),
        }
        // `Frames: N`
        let (t, line) = self.expect_token("`Frames:`")?;
        if t != "Frames:" {
            return Err(self.err(line, format!("expected `Frames:`, found `{}`", clip(t))));
        }
        let (t, line) = self.expect_token("the frame count")?;
        let frames: usize = t
            .parse()
            .map_err(|_| self.err(line, format!("`Frames:` must be a whole number, found `{}`", clip(t))))?;
        // `Frame Time: dt`
        let (t, line) = self.expect_token("`Frame Time:`")?;
        let (t2, line2) = self.expect_token("`Frame Time:`")?;
        if t != "Frame" || t2 != "Time:" || line2 != line {
            return Err(self.err(line, format!("expected `Frame Time:`, found `{}`", clip(t))));
        }
        let frame_time = self.number("`Frame Time:`")?;
        if frame_time <= 0.0 {
            return Err(self.err(line, format!("`Frame Time:` must be positive, found {frame_time}")));
        }
        // The rows: one line per frame, starting on the line after `Frame Time:`.
        if frames == 0 {
            return Err(self.err(line, "the file has no frames (`Frames: 0`)"));
        }
        let mut values = Vec::with_capacity(frames * channels);
        let mut frame_lines = Vec::with_capacity(frames);
        let mut integer_first_row = false;
        let rotation_columns: Vec<bool> = joints
            .iter()
            .flat_map(|j: &Joint| j.channels.iter().map(|c| c.is_rotation()))
            .collect();
        let mut l = self.line + 1;
        while l < self.lines.len() {
            let text = self.lines[l];
            if text.trim().is_empty() {
                l += 1;
                continue;
            }
            if frame_lines.len() == frames {
                return Err(self.err(l, format!("more frame rows than `Frames: {frames}` announces")));
            }
            let start = values.len();
            for t in text.split_whitespace() {
                let col = values.len() - start;
                if col == channels {
                    let n = text.split_whitespace().count();
                    return Err(self.err(
                        l,
                        format!("the row has {n} values, the hierarchy has {channels} channels"),
                    ));
                }
                match parse_number(t) {
                    Some(v) => values.push(v),
                    None => {
                        return Err(self.err(
                            l,
                            format!(
                                "frame {}, value {}: `{}` is not a number",
                                frame_lines.len() + 1,
                                col + 1,
                                clip(t)
                            ),
                        ))
                    }
                }
            }
            let got = values.len() - start;
            if got != channels {
                return Err(self.err(
                    l,
                    format!("the row has {got} values, the hierarchy has {channels} channels"),
                ));
            }
            if frame_lines.is_empty() {
                integer_first_row = text
                    .split_whitespace()
                    .zip(&rotation_columns)
                    .all(|(t, &rot)| !rot || t.parse::<i64>().is_ok());
            }
            frame_lines.push(l + 1);
            l += 1;
        }
        if frame_lines.len() < frames {
            return Err(self.err(
                self.last_line(),
                format!(
                    "the file ends after {} of the {frames} frames `Frames:` announces",
                    frame_lines.len()
                ),
            ));
        }
        Ok(Bvh {
            path: self.path.to_path_buf(),
            joints,
            channels,
            frame_time,
            values,
            frame_lines,
            integer_first_row,
        })
    }

    /// Parses a joint after its `ROOT`/`JOINT` keyword: name, `{`, OFFSET, CHANNELS, children, `}`.
    fn joint(
        &mut self,
        parent: Option<usize>,
        joints: &mut Vec<Joint>,
        channels: &mut usize,
        depth: usize,
    ) -> Result<()> {
        let (name, line) = self.expect_token("a joint name")?;
        if name == "{" {
            return Err(self.err(line, "a joint needs a name before `{`"));
        }
        if depth > 256 {
            return Err(self.err(line, "the hierarchy is nested too deeply"));
        }
        if joints.iter().any(|j: &Joint| j.name == name) {
            return Err(self.err(line, format!("joint `{}` is defined twice", clip(name))));
        }
        self.keyword("{")?;
        self.keyword("OFFSET")?;
        let offset = self.offset()?;
        self.keyword("CHANNELS")?;
        let (t, cl) = self.expect_token("the channel count")?;
        let n: usize = t
            .parse()
            .ok()
            .filter(|&n| n <= 6)
            .ok_or_else(|| self.err(cl, format!("the channel count must be 0 to 6, found `{}`", clip(t))))?;
        let mut chans = Vec::with_capacity(n);
        for _ in 0..n {
            let (t, cl) = self.expect_token("a channel name")?;
            let c = Channel::from_name(t).ok_or_else(|| {
                self.err(
                    cl,
                    format!(
                        "unknown channel `{}` (expected Xposition, Yposition, Zposition, Xrotation, Yrotation or Zrotation)",
                        clip(t)
                    ),
                )
            })?;
            if chans.contains(&c) {
                return Err(self.err(cl, format!("channel `{t}` is listed twice")));
            }
            chans.push(c);
        }
        let index = joints.len();
        joints.push(Joint {
            name: name.to_string(),
            parent,
            offset,
            channels: chans,
            first_channel: *channels,
            end_site: None,
        });
        *channels += n;
        loop {
            let (t, line) = self.expect_token("`JOINT`, `End Site` or `}`")?;
            match t {
                "}" => return Ok(()),
                "JOINT" => self.joint(Some(index), joints, channels, depth + 1)?,
                "End" => {
                    let (t, l2) = self.expect_token("`Site`")?;
                    if t != "Site" {
                        return Err(self.err(l2, format!("expected `End Site`, found `End {}`", clip(t))));
                    }
                    if joints[index].end_site.is_some() {
                        return Err(self.err(line, format!("joint `{name}` has two End Sites")));
                    }
                    self.keyword("{")?;
                    self.keyword("OFFSET")?;
                    let o = self.offset()?;
                    self.keyword("}")?;
                    joints[index].end_site = Some(o);
                }
                _ => {
                    return Err(self.err(
                        line,
                        format!(
                            "expected `JOINT`, `End Site` or `}}` in joint `{name}`, found `{}`",
                            clip(t)
                        ),
                    ))
                }
            }
        }
    }

    fn offset(&mut self) -> Result<[f64; 3]> {
        Ok([
            self.number("OFFSET x")?,
            self.number("OFFSET y")?,
            self.number("OFFSET z")?,
        ])
    }
}

/// A finite number (integer or float), or `None`.
fn parse_number(t: &str) -> Option<f64> {
    // Rust accepts "inf" and "nan", which no exporter writes on purpose.
    t.parse::<f64>().ok().filter(|v| v.is_finite())
}

/// A token shortened for an error message.
fn clip(t: &str) -> String {
    if t.chars().count() > 40 {
        format!("{}…", t.chars().take(40).collect::<String>())
    } else {
        t.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = "HIERARCHY\r\nROOT Hips\r\n{\r\n\tOFFSET 0 0 0\r\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\r\n\tJOINT Leg {\n\t\tOFFSET 1.5 -2 .5\r\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\r\n\t\tEnd Site\r\n\t\t{\r\n\t\t\tOFFSET 0 -3 0\r\n\t\t}\r\n\t}\r\n}\r\nMOTION\r\nFrames: 2\nFrame Time: .0083333\r\n0 1 2 0 0 0 0 0 0\r\n0.5 1.5 2.5 10 -20 30.25 1e1 0 -5\n";

    fn parse(text: &str) -> Result<Bvh> {
        Bvh::parse(Path::new("t.bvh"), text)
    }

    #[test]
    fn parses_hierarchy_and_motion_with_mixed_line_endings() {
        let b = parse(SMALL).unwrap();
        assert_eq!(b.joints.len(), 2);
        assert_eq!(b.channels, 9);
        assert_eq!(b.joints[1].parent, Some(0));
        assert_eq!(b.joints[1].offset, [1.5, -2.0, 0.5]);
        assert_eq!(
            b.joints[1].channels,
            vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation]
        );
        assert_eq!(b.joints[1].first_channel, 6);
        assert_eq!(b.joints[1].end_site, Some([0.0, -3.0, 0.0]));
        assert_eq!(b.frames(), 2);
        assert!((b.frame_time - 0.0083333).abs() < 1e-12);
        assert_eq!(b.frame(1), &[0.5, 1.5, 2.5, 10.0, -20.0, 30.25, 10.0, 0.0, -5.0]);
        assert_eq!(b.frame_lines, vec![18, 19]);
        assert!(b.integer_first_row);
        let floats = parse(&SMALL.replace("0 1 2 0 0 0 0 0 0", "0.5 1 2 0 0 0.0 0 0 0")).unwrap();
        assert!(!floats.integer_first_row);
        let positions = parse(&SMALL.replace("0 1 2 0 0 0 0 0 0", "0.5 1.5 2.5 0 0 0 0 0 0")).unwrap();
        assert!(positions.integer_first_row, "only the rotations count");
    }

    fn error(text: &str) -> String {
        parse(text).expect_err("the input is malformed").to_string()
    }

    #[test]
    fn malformed_input_names_the_file_and_line() {
        let bad_number = SMALL.replace("30.25", "3O.25");
        assert!(
            error(&bad_number).starts_with("t.bvh:19: frame 2, value 6: `3O.25`"),
            "{}",
            error(&bad_number)
        );
        let unknown = SMALL.replace("Zrotation Xrotation", "Zrotation Wrotation");
        assert!(
            error(&unknown).starts_with("t.bvh:8: unknown channel `Wrotation`"),
            "{}",
            error(&unknown)
        );
        let short = SMALL.replace("0 1 2 0 0 0 0 0 0", "0 1 2 0 0 0 0 0");
        assert!(
            error(&short).starts_with("t.bvh:18: the row has 8 values"),
            "{}",
            error(&short)
        );
        let long = SMALL.replace("0 1 2 0 0 0 0 0 0", "0 1 2 0 0 0 0 0 0 7");
        assert!(
            error(&long).starts_with("t.bvh:18: the row has 10 values"),
            "{}",
            error(&long)
        );
        let truncated = SMALL.replace("Frames: 2", "Frames: 3");
        assert!(
            error(&truncated).starts_with("t.bvh:19: the file ends after 2 of the 3 frames"),
            "{}",
            error(&truncated)
        );
        let cut = &SMALL[..SMALL.find("MOTION").unwrap() + 8];
        assert!(
            error(cut).starts_with("t.bvh:15: the file ends where `Frames:`"),
            "{}",
            error(cut)
        );
        let cut = &SMALL[..SMALL.find("\t\tEnd Site").unwrap()];
        assert!(
            error(cut).starts_with("t.bvh:8: the file ends where `JOINT`"),
            "{}",
            error(cut)
        );
        let extra = SMALL.replace("Frames: 2", "Frames: 1");
        assert!(
            error(&extra).starts_with("t.bvh:19: more frame rows"),
            "{}",
            error(&extra)
        );
        let offset = SMALL.replace("OFFSET 1.5 -2 .5", "OFFSET 1.5 -2");
        assert!(
            error(&offset).starts_with("t.bvh:8: OFFSET z: `CHANNELS` is not a number"),
            "{}",
            error(&offset)
        );
        let nan = SMALL.replace("1e1", "nan");
        assert!(error(&nan).starts_with("t.bvh:19:"), "{}", error(&nan));
        let time = SMALL.replace(".0083333", "0");
        assert!(
            error(&time).starts_with("t.bvh:17: `Frame Time:` must be positive"),
            "{}",
            error(&time)
        );
        assert!(
            error("").starts_with("t.bvh:1: the file ends where `HIERARCHY`"),
            "{}",
            error("")
        );
        assert!(error("HIERARCHY\nJOINT x").starts_with("t.bvh:2: expected `ROOT`"));
        let twice = SMALL.replace("JOINT Leg", "JOINT Hips");
        assert!(
            error(&twice).starts_with("t.bvh:6: joint `Hips` is defined twice"),
            "{}",
            error(&twice)
        );
        for e in [bad_number, unknown, short, truncated, extra] {
            assert_eq!(error(&e).lines().count(), 1);
        }
    }
}
