//! A C3D writer for 3D points (no analog channels), written byte by byte from the format's
//! definition (C3D.org, "The C3D File Format User Guide") so that every parameter a reader
//! checks is there: a 512-byte header, the parameter section (POINT, ANALOG, TRIAL,
//! MANUFACTURER) and the frames, Intel byte order, floating point.
//!
//! Each point's fourth word carries the C3D validity convention: −1 is a gap (no
//! measurement; coordinates 0), otherwise the camera mask (high byte: bit k = camera k, the
//! first seven cameras) and the residual (low byte, in units of |POINT:SCALE| mm; 0 means a
//! modelled, not a measured, point).
use crate::error::{write_atomic, Error, Result};
use std::path::Path;

/// Millimetres per residual step: |POINT:SCALE|. Residuals range over 0.25 … 31.75 mm (127
/// steps, the largest a signed byte holds, so readers that take the byte as signed agree).
pub const RESIDUAL_STEP_MM: f64 = 0.25;

/// One marker in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct C3dPoint {
    /// Position (mm).
    pub mm: [f64; 3],
    /// `None`: a gap. `Some(r)`: valid, with residual `r` mm (0 = modelled).
    pub residual_mm: Option<f64>,
    /// Bit k: camera k measured it (cameras past the seventh are not recorded).
    pub cameras: u8,
}

impl C3dPoint {
    pub const GAP: C3dPoint = C3dPoint {
        mm: [0.0; 3],
        residual_mm: None,
        cameras: 0,
    };

    /// The fourth word's value: −1 for a gap, else camera mask · 256 + residual steps.
    fn fourth_word(&self) -> f32 {
        match self.residual_mm {
            None => -1.0,
            Some(r) => {
                let steps = if r > 0.0 {
                    (r / RESIDUAL_STEP_MM).round().clamp(1.0, 127.0) as u16
                } else {
                    0
                };
                ((u16::from(self.cameras & 0x7f) << 8) | steps) as f32
            }
        }
    }
}

/// The parameter section under construction.
struct Params {
    bytes: Vec<u8>,
}

/// A parameter's value.
enum Value<'a> {
    Int(&'a [i16]),
    Float(f32),
    /// Strings, padded with spaces to a common length (a 2-D character array).
    Strings(&'a [String]),
    Text(&'a str),
}

impl Params {
    fn group(&mut self, id: i8, name: &str, desc: &str) {
        self.bytes.push(name.len() as u8);
        self.bytes.push((-id) as u8);
        self.bytes.extend(name.as_bytes());
        let offset = 2 + 1 + desc.len();
        self.bytes.extend((offset as i16).to_le_bytes());
        self.bytes.push(desc.len() as u8);
        self.bytes.extend(desc.as_bytes());
    }

    fn param(&mut self, group: i8, name: &str, value: Value, desc: &str) {
        let (kind, dims, data): (i8, Vec<u8>, Vec<u8>) = match value {
            Value::Int(v) if v.len() == 1 => (2, vec![], v[0].to_le_bytes().to_vec()),
            Value::Int(v) => (2, vec![v.len() as u8], v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Value::Float(x) => (4, vec![], x.to_le_bytes().to_vec()),
            Value::Text(s) => (-1, vec![s.len() as u8], s.as_bytes().to_vec()),
            Value::Strings(v) => {
                let len = v.iter().map(String::len).max().unwrap_or(0).max(1);
                let data = v.iter().flat_map(|s| format!("{s:<len$}").into_bytes()).collect();
                (-1, vec![len as u8, v.len() as u8], data)
            }
        };
        self.bytes.push(name.len() as u8);
        self.bytes.push(group as u8);
        self.bytes.extend(name.as_bytes());
        let offset = 2 + 1 + 1 + dims.len() + data.len() + 1 + desc.len();
        self.bytes.extend((offset as i16).to_le_bytes());
        self.bytes.push(kind as u8);
        self.bytes.push(dims.len() as u8);
        self.bytes.extend(&dims);
        self.bytes.extend(&data);
        self.bytes.push(desc.len() as u8);
        self.bytes.extend(desc.as_bytes());
    }
}

/// Labels as C3D stores them: ASCII (others become `_`), at most 32 characters, upper case
/// kept as given.
fn ascii(s: &str) -> String {
    s.chars()
        .take(32)
        .map(|c| if c.is_ascii_graphic() { c } else { '_' })
        .collect()
}

/// The whole parameter section, padded to whole blocks, for a data start of `data_start`.
fn parameter_section(labels: &[String], frames: usize, fps: f64, data_start: u16) -> Vec<u8> {
    let mut p = Params {
        bytes: vec![0x01, 0x50, 0, 84],
    };
    let n = labels.len() as i16;
    let frames_u16 = frames.min(u16::MAX as usize) as u16;
    let labels: Vec<String> = labels.iter().map(|l| ascii(l)).collect();
    let descriptions: Vec<String> = labels.iter().map(|_| "Trellis solved marker".to_string()).collect();
    let (point, analog, trial, manufacturer) = (1, 2, 3, 4);
    p.group(point, "POINT", "3D point parameters");
    p.param(point, "USED", Value::Int(&[n]), "number of 3D points");
    p.param(point, "FRAMES", Value::Int(&[frames_u16 as i16]), "number of frames");
    p.param(
        point,
        "DATA_START",
        Value::Int(&[data_start as i16]),
        "first block of the 3D data",
    );
    p.param(
        point,
        "SCALE",
        Value::Float(-RESIDUAL_STEP_MM as f32),
        "negative: floating point",
    );
    p.param(point, "RATE", Value::Float(fps as f32), "frames per second");
    p.param(point, "UNITS", Value::Text("mm"), "units of the coordinates");
    p.param(point, "LABELS", Value::Strings(&labels), "marker names");
    p.param(point, "DESCRIPTIONS", Value::Strings(&descriptions), "");
    p.group(analog, "ANALOG", "analog data parameters");
    p.param(analog, "USED", Value::Int(&[0]), "no analog channels");
    p.param(analog, "RATE", Value::Float(0.0), "");
    p.group(trial, "TRIAL", "trial parameters");
    // The first and last frame as two 16-bit words (low, high), for files past 65535 frames.
    let last = frames.max(1) as u32;
    let end = [(last & 0xffff) as u16 as i16, (last >> 16) as u16 as i16];
    p.param(trial, "ACTUAL_START_FIELD", Value::Int(&[1, 0]), "first frame");
    p.param(trial, "ACTUAL_END_FIELD", Value::Int(&end), "last frame");
    p.group(manufacturer, "MANUFACTURER", "software that wrote the file");
    p.param(manufacturer, "COMPANY", Value::Text("Trellis"), "");
    p.param(manufacturer, "SOFTWARE", Value::Text("trellis track"), "");
    p.param(
        manufacturer,
        "VERSION_LABEL",
        Value::Text(env!("CARGO_PKG_VERSION")),
        "",
    );
    // The end: a record with no name.
    p.bytes.extend([0, 0]);
    let blocks = p.bytes.len().div_ceil(512);
    p.bytes.resize(blocks * 512, 0);
    p.bytes[2] = blocks as u8;
    p.bytes
}

/// Appends one frame's points as the data section stores them (x, y, z in mm and the fourth
/// word, four little-endian `f32` each; a gap's coordinates are 0).
pub fn encode_frame(frame: &[C3dPoint], out: &mut Vec<u8>) {
    for p in frame {
        let (xyz, w) = match p.residual_mm {
            None => ([0f32; 3], -1.0),
            Some(_) => (p.mm.map(|v| v as f32), p.fourth_word()),
        };
        for v in xyz.iter().chain([&w]) {
            out.extend(v.to_le_bytes());
        }
    }
}

/// The 512-byte header and the parameter section of a file of `frames` frames of `labels`'
/// points: what comes before the data [`encode_frame`] gives.
pub fn header(path: &Path, labels: &[String], frames: usize, fps: f64) -> Result<Vec<u8>> {
    if labels.len() > 255 {
        return Err(Error::Model(format!(
            "{}: C3D holds at most 255 labelled points here, not {}",
            path.display(),
            labels.len()
        )));
    }
    let n = labels.len();
    let blocks = parameter_section(labels, frames, fps, 0).len() / 512;
    let data_start = (2 + blocks) as u16;
    let params = parameter_section(labels, frames, fps, data_start);
    let mut out = vec![0u8; 512];
    let put16 = |out: &mut Vec<u8>, word: usize, v: u16| out[2 * word..2 * word + 2].copy_from_slice(&v.to_le_bytes());
    out[0] = 2;
    out[1] = 0x50;
    put16(&mut out, 1, n as u16);
    put16(&mut out, 2, 0);
    put16(&mut out, 3, 1);
    put16(&mut out, 4, frames.clamp(1, u16::MAX as usize) as u16);
    put16(&mut out, 5, 0);
    out[12..16].copy_from_slice(&(-RESIDUAL_STEP_MM as f32).to_le_bytes());
    put16(&mut out, 8, data_start);
    put16(&mut out, 9, 0);
    out[20..24].copy_from_slice(&(fps as f32).to_le_bytes());
    out.extend(params);
    Ok(out)
}

/// Zero bytes that pad a file of `len` bytes to whole 512-byte blocks.
pub fn padding(len: usize) -> usize {
    len.div_ceil(512) * 512 - len
}

/// Writes `frames` (each one point per label) as a C3D file, atomically.
pub fn write(path: &Path, labels: &[String], frames: &[Vec<C3dPoint>], fps: f64) -> Result<()> {
    let mut out = header(path, labels, frames.len(), fps)?;
    for frame in frames {
        debug_assert_eq!(frame.len(), labels.len());
        encode_frame(frame, &mut out);
    }
    out.resize(out.len() + padding(out.len()), 0);
    write_atomic(path, &out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fourth_word_encodes_gaps_cameras_and_residual_steps() {
        let mut p = C3dPoint {
            mm: [1.0, 2.0, 3.0],
            residual_mm: Some(2.6),
            cameras: 0b101,
        };
        // 2.6 mm = 10.4 steps → 10; cameras 5 → 5·256 + 10.
        assert_eq!(p.fourth_word(), 1290.0);
        p.residual_mm = Some(0.01);
        assert_eq!(p.fourth_word(), 1281.0, "a measured point is never 0 (modelled)");
        p.residual_mm = Some(0.0);
        assert_eq!(p.fourth_word(), 1280.0);
        p.residual_mm = Some(1000.0);
        assert_eq!(p.fourth_word(), 1280.0 + 127.0);
        assert_eq!(C3dPoint::GAP.fourth_word(), -1.0);
    }
}
