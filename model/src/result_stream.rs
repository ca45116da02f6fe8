//! The result folder written as the frames are decided ([`ResultStream`]), so a tracker's
//! memory does not grow with the capture: `labels.csv`, `labels_online.csv` and `pose.csv`
//! line by line, byte for byte what [`crate::result::write_results`] writes; the poses and
//! each frame's C3D points are kept (the BVH and C3D writers need them all: a few hundred
//! bytes a frame) and `pose.bvh`, `markers.c3d`, `subject.xml` and `summary.json` written at
//! [`ResultStream::finish`]. Write it into a staging folder
//! ([`crate::StagedDir`]): until then the files are incomplete.
use crate::c3d_out::{self, C3dPoint};
use crate::error::{write_atomic, Error, Result};
use crate::result::{c3d_frame, pose_names, FrameResult, Summary};
use crate::rig::Rig;
use crate::subject::{Data, Subject};
use nalgebra::Point2;
use std::fmt::Write as _;
use std::io::{BufWriter, Write};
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
    poses: Vec<Option<Vec<f64>>>,
    points: Vec<Vec<C3dPoint>>,
    line: String,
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
            poses: Vec::new(),
            points: Vec::new(),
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
        self.points.push(points);
        self.poses.push(r.qpos.clone());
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
        self.labels.finish()?;
        self.online.finish()?;
        self.pose.finish()?;
        let bvh = crate::bvh_out::bvh(subject, &self.poses, fps);
        write_atomic(&self.dir.join("pose.bvh"), bvh.as_bytes())?;
        c3d_out::write(&self.dir.join("markers.c3d"), &self.markers, &self.points, fps)?;
        write_atomic(&self.dir.join("subject.xml"), subject.xml.as_bytes())?;
        let json = serde_json::to_string_pretty(summary).expect("summary serialises");
        write_atomic(&self.dir.join("summary.json"), json.as_bytes())
    }
}
