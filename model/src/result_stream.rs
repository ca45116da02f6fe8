//! The result folder written as the frames are decided ([`ResultStream`]), so a tracker's
//! memory does not grow with the capture: `labels.csv`, `labels_online.csv` and `pose.csv`
//! line by line, byte for byte what [`crate::result::write_results`] writes; the poses and
//! each frame's C3D points are kept (the BVH and C3D writers need them all: a few hundred
//! bytes a frame) and `pose.bvh`, `markers.c3d`, `subject.xml` and `summary.json` written at
//! [`ResultStream::finish`]. Write it into a staging folder
//! ([`crate::StagedDir`]): until then the files are incomplete.
use crate::bvh_out;
use crate::c3d_out;
use crate::error::{write_atomic, Error, Result};
use crate::result::{c3d_frame, pose_names, FrameResult, Summary};
use crate::rig::Rig;
use crate::subject::{Data, Subject};
use nalgebra::Point2;
use std::fmt::Write as _;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

/// One CSV file written row by row.
struct Rows {
    path: PathBuf,
    out: BufWriter<std::fs::File>,
    frames: usize,
}

impl Rows {
    fn create(path: PathBuf, header: &str) -> Result<Rows> {
        let f = std::fs::File::create(&path).map_err(|e| Error::io(&path, e))?;
        let mut r = Rows {
            out: BufWriter::new(f),
            path,
            frames: 0,
        };
        r.write(header)?;
        Ok(r)
    }

    fn write(&mut self, s: &str) -> Result<()> {
        self.out.write_all(s.as_bytes()).map_err(|e| Error::io(&self.path, e))
    }

    fn finish(mut self) -> Result<()> {
        self.out.flush().map_err(|e| Error::io(&self.path, e))
    }
}

/// Appends frame `f`'s labels (`frame,camera,detection,label`).
fn label_rows(s: &mut String, f: usize, r: &FrameResult, markers: &[String]) {
    for (c, dets) in r.labels.iter().enumerate() {
        for (d, l) in dets.iter().enumerate() {
            let _ = writeln!(s, "{f},{c},{d},{}", l.map_or("FA", |m| markers[m].as_str()));
        }
    }
}

/// A result folder under construction, frame by frame.
pub struct ResultStream {
    dir: PathBuf,
    markers: Vec<String>,
    nq: usize,
    labels: Rows,
    online: Rows,
    pose: Rows,
    fill_gaps: bool,
    /// Each decided frame's C3D data (as the file stores it) and pose (a presence byte, then
    /// nq little-endian `f64`), spilled to files beside the results until [`Self::finish`]
    /// writes `markers.c3d` and `pose.bvh` from them: memory stays flat however long the take.
    c3d_data: Spill,
    pose_data: Spill,
    first_pose: Option<Vec<f64>>,
    bytes: Vec<u8>,
    line: String,
}

/// A scratch file written as the frames come and read back once.
struct Spill {
    path: PathBuf,
    out: BufWriter<std::fs::File>,
}

impl Spill {
    fn create(path: PathBuf) -> Result<Spill> {
        let f = std::fs::File::create(&path).map_err(|e| Error::io(&path, e))?;
        Ok(Spill {
            out: BufWriter::new(f),
            path,
        })
    }

    fn write(&mut self, b: &[u8]) -> Result<()> {
        self.out.write_all(b).map_err(|e| Error::io(&self.path, e))
    }

    /// Flushes the file and opens it for reading (it is removed when the reader is done).
    fn reader(mut self) -> Result<(PathBuf, BufReader<std::fs::File>)> {
        self.out.flush().map_err(|e| Error::io(&self.path, e))?;
        let f = std::fs::File::open(&self.path).map_err(|e| Error::io(&self.path, e))?;
        Ok((self.path, BufReader::new(f)))
    }
}

impl ResultStream {
    /// Starts the files in `dir` (created if missing) for `subject`'s markers and joints;
    /// `fill_gaps` as in [`crate::result::Measured`].
    pub fn create(dir: &Path, subject: &Subject, fill_gaps: bool) -> Result<ResultStream> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let header = "frame,camera,detection,label\n";
        let names = pose_names(subject);
        Ok(ResultStream {
            labels: Rows::create(dir.join("labels.csv"), header)?,
            online: Rows::create(dir.join("labels_online.csv"), header)?,
            pose: Rows::create(dir.join("pose.csv"), &format!("frame,{}\n", names.join(",")))?,
            dir: dir.to_path_buf(),
            markers: subject.marker_names.clone(),
            nq: names.len(),
            fill_gaps,
            c3d_data: Spill::create(dir.join(".markers.c3d.data"))?,
            pose_data: Spill::create(dir.join(".pose.bvh.data"))?,
            first_pose: None,
            bytes: Vec::new(),
            line: String::new(),
        })
    }

    /// The next frame of the best path (decided; in frame order), its solved markers
    /// computed with `subject` (the body the pose is of) and measured against the frame's
    /// detections `dets` (per camera of `rig`) for `markers.c3d`.
    pub fn best(
        &mut self,
        r: &FrameResult,
        subject: &Subject,
        data: &mut Data,
        rig: &Rig,
        dets: &[Vec<Point2<f64>>],
    ) -> Result<()> {
        let f = self.labels.frames;
        self.line.clear();
        label_rows(&mut self.line, f, r, &self.markers);
        self.labels.write(&self.line)?;
        self.labels.frames += 1;
        self.line.clear();
        let _ = write!(self.line, "{f}");
        match &r.qpos {
            Some(q) => q.iter().for_each(|v| {
                let _ = write!(self.line, ",{v:.9}");
            }),
            None => (0..self.nq).for_each(|_| self.line.push(',')),
        }
        self.line.push('\n');
        self.pose.write(&self.line)?;
        let solved = r.qpos.as_ref().map(|q| {
            subject.set_pose(data, q);
            subject.markers(data)
        });
        let n = self.markers.len();
        let points = c3d_frame(r, solved.as_deref(), n, rig, dets, self.fill_gaps);
        self.bytes.clear();
        c3d_out::encode_frame(&points, &mut self.bytes);
        self.c3d_data.write(&self.bytes)?;
        self.bytes.clear();
        self.bytes.push(r.qpos.is_some() as u8);
        if let Some(q) = &r.qpos {
            q.iter().for_each(|v| self.bytes.extend(v.to_le_bytes()));
            if self.first_pose.is_none() {
                self.first_pose = Some(q.clone());
            }
        }
        self.pose_data.write(&self.bytes)?;
        Ok(())
    }

    /// The next frame of the fixed-lag output (in frame order).
    pub fn online(&mut self, r: &FrameResult) -> Result<()> {
        let f = self.online.frames;
        self.line.clear();
        label_rows(&mut self.line, f, r, &self.markers);
        self.online.write(&self.line)?;
        self.online.frames += 1;
        Ok(())
    }

    /// Frames of the best path written so far.
    pub fn frames(&self) -> usize {
        self.labels.frames
    }

    /// Closes the CSV files and writes `pose.bvh`, `markers.c3d`, `subject.xml` (the body the
    /// poses are of) and `summary.json`.
    pub fn finish(self, subject: &Subject, fps: f64, summary: &Summary) -> Result<()> {
        let started = std::time::Instant::now();
        let frames = self.labels.frames;
        self.labels.finish()?;
        self.online.finish()?;
        self.pose.finish()?;
        // markers.c3d: the header (which counts the frames), the spilled data, the padding.
        let path = self.dir.join("markers.c3d");
        let (spill, mut data) = self.c3d_data.reader()?;
        let head = c3d_out::header(&path, &self.markers, frames, fps)?;
        let len = head.len() + frames * 16 * self.markers.len();
        let mut c3d = Rows::create(path.clone(), "")?;
        c3d.out.write_all(&head).map_err(|e| Error::io(&path, e))?;
        std::io::copy(&mut data, &mut c3d.out).map_err(|e| Error::io(&path, e))?;
        c3d.out
            .write_all(&vec![0u8; c3d_out::padding(len)])
            .map_err(|e| Error::io(&path, e))?;
        c3d.finish()?;
        let _ = std::fs::remove_file(spill);
        // pose.bvh from the spilled poses, one frame at a time.
        let nq = self.nq;
        let (spill, mut data) = self.pose_data.reader()?;
        let mut failed = None;
        let poses = std::iter::from_fn(|| {
            let mut flag = [0u8; 1];
            if let Err(e) = data.read_exact(&mut flag) {
                failed = Some(e);
                return None;
            }
            if flag[0] == 0 {
                return Some(None);
            }
            let mut q = vec![0u8; 8 * nq];
            if let Err(e) = data.read_exact(&mut q) {
                failed = Some(e);
                return None;
            }
            Some(Some(
                q.chunks_exact(8)
                    .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
                    .collect(),
            ))
        })
        .take(frames);
        let path = self.dir.join("pose.bvh");
        let mut bvh = Rows::create(path.clone(), "")?;
        bvh_out::write_bvh(&mut bvh.out, subject, frames, self.first_pose.as_deref(), poses, fps)
            .map_err(|e| Error::io(&path, e))?;
        if let Some(e) = failed {
            return Err(Error::io(&spill, e));
        }
        bvh.finish()?;
        let _ = std::fs::remove_file(spill);
        write_atomic(&self.dir.join("subject.xml"), subject.xml.as_bytes())?;
        crate::result::write_summary(&self.dir, summary, started)
    }
}
