//! The sequence folder (format `trellis-sequence`, version 1): `observations/` — everything
//! a tracker may read (`meta.toml`, `rig.toml`, `subject.xml`, `detections.csv`) — and
//! `truth/` apart ([`crate::truth`]). One reader ([`ObservedSequence::load`], checked for
//! consistency: the rig, the metadata and the detections must agree) and one writer
//! ([`Staging`], built in a temporary folder beside the target and renamed into place, so a
//! failure leaves nothing).
//!
//! With `trellis simulate --images`, a third top-level folder `images/` holds the rendered
//! camera-frames (`images/cam{c}/{frame:06}.png` and `{frame:06}_depth.exr`); they are
//! neither observations (a tracker reads detections, not pixels) nor truth strictly, so they
//! sit apart from both. The simulator writes them into [`Staging::path`].
use crate::detections::{DetectionStream, Meta, Observations};
use crate::error::{write_atomic, Error, Result};
use crate::rig::Rig;
use crate::subject::Subject;
use crate::truth::Truth;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

/// The tracker's input, loaded from `SEQDIR/observations/`.
pub struct ObservedSequence {
    /// `meta.toml`.
    pub meta: Meta,
    /// `rig.toml`.
    pub rig: Rig,
    /// `subject.xml` with the marker set of `meta.toml`.
    pub subject: Subject,
    /// `detections.csv`.
    pub observations: Observations,
    /// Problems that were worked around (e.g. non-finite detections that will be ignored).
    pub warnings: Vec<String>,
}

impl ObservedSequence {
    /// Loads `dir/observations/` (or `dir` itself if it is the observations folder).
    pub fn load(dir: &Path) -> Result<ObservedSequence> {
        let (mut seq, path) = ObservedSequence::load_parts(dir)?;
        let (observations, warnings) = Observations::load(&path, seq.meta.frames, seq.meta.cameras.len())?;
        seq.observations = observations;
        seq.warnings = warnings;
        Ok(seq)
    }

    /// [`ObservedSequence::load`] with the detections left in the file, to be read frame by
    /// frame from the returned stream (every line is checked, and the file's warnings
    /// gathered, before this returns; `observations` stays empty and `warnings` holds the
    /// stream's).
    pub fn open(dir: &Path) -> Result<(ObservedSequence, DetectionStream)> {
        let (mut seq, path) = ObservedSequence::load_parts(dir)?;
        let stream = DetectionStream::open(&path, seq.meta.frames, seq.meta.cameras.len())?;
        seq.warnings = stream.warnings.clone();
        Ok((seq, stream))
    }

    /// Everything but the detections, and the path of `detections.csv`.
    fn load_parts(dir: &Path) -> Result<(ObservedSequence, PathBuf)> {
        let obs_dir = if dir.join("observations").is_dir() {
            dir.join("observations")
        } else {
            dir.to_path_buf()
        };
        let meta_path = obs_dir.join("meta.toml");
        if !meta_path.is_file() {
            return Err(Error::invalid(
                dir,
                "observations/meta.toml",
                "not found: is this a Trellis sequence folder?",
            ));
        }
        let meta = Meta::load(&meta_path)?;
        let rig_path = obs_dir.join("rig.toml");
        let rig = Rig::load(&rig_path)?;
        check_rig(&rig, &meta, &rig_path)?;
        let subject = Subject::load(&obs_dir.join(&meta.subject), &meta.markers)?;
        let seq = ObservedSequence {
            meta,
            rig,
            subject,
            observations: Observations::default(),
            warnings: Vec::new(),
        };
        Ok((seq, obs_dir.join("detections.csv")))
    }
}

/// Checks that `rig` (read from `path`) has the cameras `meta` lists: the same count and
/// image sizes.
fn check_rig(rig: &Rig, meta: &Meta, path: &Path) -> Result<()> {
    if rig.cameras.len() != meta.cameras.len() {
        return Err(Error::invalid(
            path,
            "camera",
            format!(
                "{} cameras, but meta.toml lists {}",
                rig.cameras.len(),
                meta.cameras.len()
            ),
        ));
    }
    for (i, (c, m)) in rig.cameras.iter().zip(&meta.cameras).enumerate() {
        if c.width != m.width || c.height != m.height {
            return Err(Error::invalid(
                path,
                format!("camera[{i}]"),
                format!(
                    "image {}×{} does not match meta.toml's {}×{}",
                    c.width, c.height, m.width, m.height
                ),
            ));
        }
    }
    Ok(())
}

/// A whole sequence in memory: what a tracker may read, and the truth.
pub struct Sequence {
    /// `observations/meta.toml`.
    pub meta: Meta,
    /// `observations/rig.toml`.
    pub rig: Rig,
    /// `observations/subject.xml`: the nominal subject model (MJCF).
    pub subject_xml: String,
    /// qpos column names (root position, root quaternion w-first, joints).
    pub pose_names: Vec<String>,
    /// `observations/detections.csv`.
    pub observations: Observations,
    /// `truth/`.
    pub truth: Truth,
}

impl ObservedSequence {
    /// Replaces the sequence's rig with the one in `path` (rig.toml or a Qualisys .qca):
    /// same camera count and image sizes as `meta.toml`, so the detections still fit.
    pub fn with_rig(mut self, path: &Path) -> Result<ObservedSequence> {
        let rig = Rig::load(path)?;
        check_rig(&rig, &self.meta, path)?;
        self.rig = rig;
        Ok(self)
    }

    /// Replaces the subject with the MJCF in `path` (a calibrated `subject.xml` written by
    /// `trellis track`, say), with the sequence's marker set.
    pub fn with_subject(mut self, path: &Path) -> Result<ObservedSequence> {
        self.subject = Subject::load(path, &self.meta.markers)?;
        Ok(self)
    }

    /// The sequence folder's `truth/`, read with this sequence's frames, cameras and markers.
    pub fn load_truth(&self, dir: &Path) -> Result<Truth> {
        Truth::load(
            &dir.join("truth"),
            self.meta.frames,
            self.meta.cameras.len(),
            &self.meta.markers,
        )
    }
}

/// Folders under construction in this process (for [`remove_staged`]), and whether an
/// interrupt has come (after which nothing is committed).
struct Registry {
    dirs: Vec<PathBuf>,
    interrupted: bool,
}

static STAGED: Mutex<Registry> = Mutex::new(Registry {
    dirs: Vec::new(),
    interrupted: false,
});

fn registry() -> MutexGuard<'static, Registry> {
    // A panic while holding the lock leaves the list usable.
    STAGED.lock().unwrap_or_else(|e| e.into_inner())
}

/// Removes every folder under construction and refuses any later commit: what an interrupt
/// handler calls before the process exits, so a Ctrl-C leaves neither an output folder nor a
/// hidden partial one. Safe to call again (the work may still be writing); returns how many
/// folders were still there.
pub fn remove_staged() -> usize {
    let mut reg = registry();
    reg.interrupted = true;
    let mut n = 0;
    for d in &reg.dirs {
        if d.exists() {
            n += 1;
            let _ = std::fs::remove_dir_all(d);
        }
    }
    n
}

/// Whether [`remove_staged`] has been called (an interrupt is being handled: work that fails
/// now fails because its folder was removed, and should leave the exit to the handler).
pub fn interrupted() -> bool {
    registry().interrupted
}

/// An output folder under construction beside its target (`.NAME.partial-PID`): renamed
/// into place by [`StagedDir::commit`], removed if dropped before or by [`remove_staged`],
/// so a failure or an interrupt leaves no output folder (and an earlier one intact).
pub struct StagedDir {
    tmp: PathBuf,
    target: PathBuf,
    done: bool,
}

impl StagedDir {
    /// Checks that `target` may be replaced — missing, empty, or holding `marker` (a file
    /// of the kind of folder written here, e.g. `observations/meta.toml`) — and creates the
    /// folder under construction. `what` names that kind in the error.
    pub fn new(target: &Path, marker: &str, what: &str) -> Result<StagedDir> {
        if target.exists() {
            let ours = target.join(marker).is_file();
            let empty = std::fs::read_dir(target)
                .map(|mut d| d.next().is_none())
                .unwrap_or(false);
            if !ours && !empty {
                return Err(Error::invalid(
                    target,
                    "--out",
                    format!("exists and is not {what} (no {marker}); choose another"),
                ));
            }
        }
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        let parent = target
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
        let mut reg = registry();
        if reg.interrupted {
            return Err(Error::Model("interrupted".into()));
        }
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
        reg.dirs.push(tmp.clone());
        Ok(StagedDir {
            tmp,
            target: target.to_path_buf(),
            done: false,
        })
    }

    /// The folder under construction.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// The folder it will become.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Moves the folder into place (replacing an earlier one); refused after an interrupt.
    pub fn commit(mut self) -> Result<()> {
        let mut reg = registry();
        if reg.interrupted {
            return Err(Error::Model("interrupted".into()));
        }
        let io = |e| Error::io(&self.target, e);
        if self.target.exists() {
            let old = self.tmp.with_extension("old");
            let _ = std::fs::remove_dir_all(&old);
            std::fs::rename(&self.target, &old).map_err(io)?;
            std::fs::rename(&self.tmp, &self.target).map_err(io)?;
            let _ = std::fs::remove_dir_all(&old);
        } else {
            std::fs::rename(&self.tmp, &self.target).map_err(io)?;
        }
        reg.dirs.retain(|d| d != &self.tmp);
        self.done = true;
        Ok(())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.done {
            let mut reg = registry();
            let _ = std::fs::remove_dir_all(&self.tmp);
            reg.dirs.retain(|d| d != &self.tmp);
        }
    }
}

/// A sequence folder under construction; dropped without [`Staging::commit`], it is removed.
pub struct Staging {
    dir: StagedDir,
}

impl Staging {
    /// Checks that `target` can be written (an existing Trellis sequence there is replaced on
    /// commit; any other non-empty folder is refused) and creates the temporary folder.
    pub fn new(target: &Path) -> Result<Staging> {
        let dir = StagedDir::new(target, "observations/meta.toml", "a Trellis sequence folder")?;
        for sub in ["observations", "truth"] {
            std::fs::create_dir_all(dir.path().join(sub)).map_err(|e| Error::io(target, e))?;
        }
        Ok(Staging { dir })
    }

    /// The folder under construction (for extra content such as `images/`).
    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// Writes the sequence into the temporary folder and moves it into place.
    pub fn commit(self, seq: &Sequence) -> Result<()> {
        write_into(self.dir.path(), seq)?;
        self.dir.commit()
    }

    /// Writes a sequence of observations only (imported data: there is no truth) and moves
    /// it into place.
    pub fn commit_observations(
        self,
        meta: &Meta,
        rig: &Rig,
        subject_xml: &str,
        observations: &Observations,
    ) -> Result<()> {
        let (tmp, target) = (self.dir.path(), self.dir.target());
        let obs = tmp.join("observations");
        meta.save(&obs.join("meta.toml"))?;
        rig.save(&obs.join("rig.toml"))?;
        write_atomic(&obs.join(&meta.subject), subject_xml.as_bytes())?;
        observations.save(&obs.join("detections.csv"))?;
        std::fs::remove_dir(tmp.join("truth")).map_err(|e| Error::io(target, e))?;
        self.dir.commit()
    }
}

fn write_into(dir: &Path, seq: &Sequence) -> Result<()> {
    let obs = dir.join("observations");
    seq.meta.save(&obs.join("meta.toml"))?;
    seq.rig.save(&obs.join("rig.toml"))?;
    write_atomic(&obs.join("subject.xml"), seq.subject_xml.as_bytes())?;
    seq.observations.save(&obs.join("detections.csv"))?;
    seq.truth.save(
        &dir.join("truth"),
        &seq.meta.markers,
        &seq.pose_names,
        seq.rig.cameras.len(),
    )
}
