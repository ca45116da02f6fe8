//! Sweeps: every run (a scene with a camera count, frame rate and seed, tracked by one
//! tracker) is simulated, tracked and scored, in parallel and deterministically (each run
//! depends only on its job). A plain sweep is cameras × frame rates × seeds × trackers over
//! one scene; a suite ([`crate::suite`]) is a list of such cells over varied scenes; both
//! become the same [`Job`] list. Results are one CSV row per run, and the tables and figures
//! of [`write_outputs`]; a sweep can be cut into shards (`k/n`) that run as an array job and
//! are merged afterwards, and an output folder is built beside its target and renamed into
//! place ([`OutputDir`]).
use crate::score::{score, Score};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use trellis_model::error::{write_atomic, Error, Result};
use trellis_model::result::{write_results, Measured};
use trellis_model::ObservedSequence;
use trellis_model::{StagedDir, Staging};
use trellis_sim::{simulate, Overrides, Scene};

pub use crate::check::check;
pub use crate::summary::{summarise, summary_markdown, CellSummary};

/// The trackers a sweep compares (named, parsed and run by the tracker crate).
pub use trellis_tracker::TrackerKind;

/// What to sweep.
#[derive(Clone, Debug)]
pub struct SweepSpec {
    pub scene: PathBuf,
    pub cameras: Vec<usize>,
    pub fps: Vec<f64>,
    pub seeds: Vec<u64>,
    pub trackers: Vec<TrackerKind>,
    /// Overrides the scene's duration (s).
    pub duration: Option<f64>,
    /// Run only the runs whose index ≡ k − 1 (mod n).
    pub shard: Option<(usize, usize)>,
}

/// One run to do: a validated scene, the overrides that make this run of it, and a tracker.
#[derive(Clone, Debug)]
pub struct Job {
    /// Position in the whole sweep (before sharding), which orders merged shards.
    pub index: usize,
    /// The suite cell (empty for a plain sweep).
    pub cell: String,
    pub scene: Arc<Scene>,
    pub overrides: Overrides,
    pub tracker: TrackerKind,
}

/// One run of a sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Run {
    /// The job's index in the whole sweep.
    pub index: usize,
    /// The suite cell (empty for a plain sweep).
    pub cell: String,
    /// Cameras and frame rate of the simulated sequence.
    pub cameras: usize,
    pub fps: f64,
    pub seed: u64,
    pub tracker: TrackerKind,
    pub score: Score,
}

/// Parses `1..5` (inclusive) or `1,2,7`.
pub fn parse_seeds(s: &str) -> Option<Vec<u64>> {
    if let Some((a, b)) = s.split_once("..") {
        let (a, b): (u64, u64) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
        return (a <= b).then(|| (a..=b).collect());
    }
    s.split(',').map(|v| v.trim().parse().ok()).collect()
}

impl SweepSpec {
    /// Every run of the sweep, in a fixed order (the shard is applied by [`run_sweep`]).
    pub fn cells(&self) -> Vec<(usize, f64, u64, TrackerKind)> {
        let mut out = Vec::new();
        for &c in &self.cameras {
            for &f in &self.fps {
                for &s in &self.seeds {
                    for &t in &self.trackers {
                        out.push((c, f, s, t));
                    }
                }
            }
        }
        out
    }

    /// The sweep's jobs (all of them; [`shard`] picks a shard's). The scene is loaded and
    /// every override checked here, so bad input fails before anything runs.
    pub fn jobs(&self) -> Result<Vec<Job>> {
        let scene = Arc::new(Scene::load(&self.scene)?);
        self.cells()
            .into_iter()
            .enumerate()
            .map(|(index, (cameras, fps, seed, tracker))| {
                let overrides = Overrides {
                    seed: Some(seed),
                    cameras: Some(cameras),
                    fps: Some(fps),
                    duration: self.duration,
                    ..Overrides::default()
                };
                scene.as_ref().clone().apply(&overrides)?;
                Ok(Job {
                    index,
                    cell: String::new(),
                    scene: Arc::clone(&scene),
                    overrides,
                    tracker,
                })
            })
            .collect()
    }
}

/// The jobs of shard `k` of `n` (1-based): those whose index ≡ k − 1 (mod n).
pub fn shard(jobs: Vec<Job>, shard: Option<(usize, usize)>) -> Vec<Job> {
    match shard {
        None => jobs,
        Some((k, n)) => jobs.into_iter().filter(|j| j.index % n == k - 1).collect(),
    }
}

/// Simulates a job's sequence into `dir`; returns its camera count and frame rate.
fn simulate_into(job: &Job, dir: &Path) -> Result<(usize, f64)> {
    let mut scene = job.scene.as_ref().clone();
    scene.apply(&job.overrides)?;
    let seq = simulate(&scene, &|_| {})?;
    let shape = (seq.meta.cameras.len(), seq.meta.fps);
    Staging::new(dir)?.commit(&seq)?;
    Ok(shape)
}

/// Tracks the sequence in `seq` into `res` with `kind`.
fn track_into(seq: &Path, res: &Path, kind: TrackerKind) -> Result<()> {
    let input = ObservedSequence::load(seq)?;
    let (rig, observations) = (input.rig.clone(), input.observations.clone());
    let run = kind.track(input, &|| {});
    let measured = Measured {
        rig: &rig,
        observations: &observations,
        fill_gaps: false,
    };
    write_results(res, &run.best, None, &run.subject, &run.summary, measured)
}

/// The folder name of a job's sequence and result under `runs/` when they are kept:
/// `{index}-{cell}-{cameras}c-{fps}fps-s{seed}-{tracker}`.
pub fn run_folder_name(job: &Job, cameras: usize, fps: f64) -> String {
    let cell = if job.cell.is_empty() { "sweep" } else { &job.cell };
    let seed = job.overrides.seed.unwrap_or(job.scene.seed);
    format!(
        "{:04}-{cell}-{cameras}c-{fps}fps-s{seed}-{}",
        job.index,
        job.tracker.name()
    )
}

/// Runs `jobs` in parallel; `work` is a scratch folder; `progress()` is called after each
/// run. Runs come back in job order. With `keep`, each run's sequence and result stay in
/// `keep/{run_folder_name}/{seq,res}` (to look into a failure) instead of being deleted.
pub fn run_jobs(jobs: &[Job], work: &Path, keep: Option<&Path>, progress: &(dyn Fn() + Sync)) -> Result<Vec<Run>> {
    run_jobs_journaled(jobs, work, keep, None, progress)
}

/// [`run_jobs`], skipping the jobs `journal` holds from an interrupted attempt and recording
/// each run it finishes there (a skipped run's folder is not kept again).
pub fn run_jobs_journaled(
    jobs: &[Job],
    work: &Path,
    keep: Option<&Path>,
    journal: Option<&Journal>,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<Run>> {
    jobs.par_iter()
        .map(|job| {
            if let Some(run) = journal.and_then(|j| j.done(job)) {
                progress();
                return Ok(run);
            }
            let run = run_job(job, work, keep)?;
            if let Some(j) = journal {
                j.record(job, &run)?;
            }
            progress();
            Ok(run)
        })
        .collect()
}

/// A sweep's record of finished runs, `OUT.resume.csv` beside the output folder `OUT`: one
/// row per run (a key of the job — its index, cell, overrides, tracker and whole scene —
/// then the run as `runs.csv` writes it), appended as each run finishes. It outlives an
/// interrupted sweep, so the same command again skips the runs done; removed once the
/// output folder is in place. Rows of jobs that changed since (another scene, other
/// overrides) simply match no job.
pub struct Journal {
    path: PathBuf,
    done: std::collections::HashMap<u64, Run>,
    file: std::sync::Mutex<Option<std::fs::File>>,
}

const JOURNAL_HEADER: &str = "job";

impl Journal {
    /// The journal of the output folder `out`, with the runs an earlier attempt recorded.
    pub fn open(out: &Path) -> Result<Journal> {
        let name = out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "bench".into());
        let path = out.with_file_name(format!("{name}.resume.csv"));
        let mut done = std::collections::HashMap::new();
        if path.is_file() {
            let text = trellis_model::error::read_to_string(&path)?;
            let mut lines = text.lines();
            if lines.next() != Some(format!("{JOURNAL_HEADER},{CSV_HEADER}").as_str()) {
                return Err(Error::parse(
                    &path,
                    1,
                    "not a Trellis bench journal (unexpected header)",
                ));
            }
            for (i, line) in lines.enumerate() {
                // A row cut short by the interrupt is dropped (that run is done again).
                let parsed = line.split_once(',').and_then(|(key, row)| {
                    let key = u64::from_str_radix(key, 16).ok()?;
                    let (runs, _) = parse_runs_csv(&path, &format!("{CSV_HEADER}\n{row}\n")).ok()?;
                    Some((key, runs.into_iter().next()?))
                });
                match parsed {
                    Some((key, run)) => {
                        done.insert(key, run);
                    }
                    None if i + 2 == text.lines().count() => {}
                    None => return Err(Error::parse(&path, i + 2, "malformed journal row")),
                }
            }
        }
        Ok(Journal {
            path,
            done,
            file: std::sync::Mutex::new(None),
        })
    }

    /// Where the journal is.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Runs an earlier attempt finished.
    pub fn resumed(&self) -> usize {
        self.done.len()
    }

    /// The run of `job` if an earlier attempt finished it.
    fn done(&self, job: &Job) -> Option<Run> {
        self.done.get(&job_key(job)).cloned()
    }

    /// Appends the finished `run` of `job` (one write of a whole line, flushed).
    fn record(&self, job: &Job, run: &Run) -> Result<()> {
        use std::io::Write as _;
        let mut file = self.file.lock().unwrap_or_else(|e| e.into_inner());
        if file.is_none() {
            let fresh = !self.path.is_file();
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&self.path)
                .map_err(|e| Error::io(&self.path, e))?;
            if fresh {
                writeln!(f, "{JOURNAL_HEADER},{CSV_HEADER}").map_err(|e| Error::io(&self.path, e))?;
            }
            *file = Some(f);
        }
        let csv = runs_csv(std::slice::from_ref(run));
        let row = csv.lines().nth(1).unwrap_or_default();
        let f = file.as_mut().expect("opened above");
        f.write_all(format!("{:016x},{row}\n", job_key(job)).as_bytes())
            .and_then(|()| f.flush())
            .map_err(|e| Error::io(&self.path, e))
    }

    /// Removes the journal (the sweep's output is in place).
    pub fn finish(self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// A job's identity across attempts: FNV-1a of its index, cell, overrides, tracker and scene.
fn job_key(job: &Job) -> u64 {
    let text = format!(
        "{}|{}|{:?}|{}|{:?}",
        job.index,
        job.cell,
        job.overrides,
        job.tracker.name(),
        job.scene
    );
    text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Simulates, tracks and scores one job (see [`run_jobs`]).
fn run_job(job: &Job, work: &Path, keep: Option<&Path>) -> Result<Run> {
    let seq = work.join(format!("seq-{}", job.index));
    let res = work.join(format!("res-{}", job.index));
    let (cameras, fps) = simulate_into(job, &seq)?;
    track_into(&seq, &res, job.tracker)?;
    let score = score(&res, &seq)?;
    match keep {
        Some(dir) => {
            let to = dir.join(run_folder_name(job, cameras, fps));
            std::fs::create_dir_all(&to).map_err(|e| Error::io(&to, e))?;
            std::fs::rename(&seq, to.join("seq")).map_err(|e| Error::io(&to, e))?;
            std::fs::rename(&res, to.join("res")).map_err(|e| Error::io(&to, e))?;
        }
        None => {
            let _ = std::fs::remove_dir_all(&seq);
            let _ = std::fs::remove_dir_all(&res);
        }
    }
    Ok(Run {
        index: job.index,
        cell: job.cell.clone(),
        cameras,
        fps,
        seed: job.overrides.seed.unwrap_or(job.scene.seed),
        tracker: job.tracker,
        score,
    })
}

/// Runs the sweep (or its shard) in parallel; `work` is a scratch folder; `progress()` is
/// called after each run. Runs come back in cell order.
pub fn run_sweep(spec: &SweepSpec, work: &Path, progress: &(dyn Fn() + Sync)) -> Result<Vec<Run>> {
    let jobs = shard(spec.jobs()?, spec.shard);
    run_jobs(&jobs, work, None, progress)
}

/// The header of `runs.csv`; the timing columns come last, so `cut -d, -f1-18` gives the
/// part that is the same on every machine.
const CSV_HEADER: &str = "run,cell,cameras,fps,seed,tracker,detection_accuracy,frame_accuracy,marker_recall,false_alarm_rejection,label_swaps,marker_rmse_mm,joint_rmse_deg,frames,lock_s,longest_wrong_s,rmse_seen_mm,rmse_all_mm,ms_per_frame,realtime_factor";
/// The header before suites (still read, for merging older shards).
const CSV_HEADER_V1: &str = "cameras,fps,seed,tracker,detection_accuracy,frame_accuracy,marker_recall,false_alarm_rejection,label_swaps,marker_rmse_mm,joint_rmse_deg,frames,ms_per_frame,realtime_factor";

/// One row per run; a run that never locked on has an empty `lock_s`.
pub fn runs_csv(runs: &[Run]) -> String {
    let mut s = format!("{CSV_HEADER}\n");
    for r in runs {
        let c = &r.score;
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{:.6},{:.6},{:.6},{:.6},{},{:.3},{:.3},{},{},{:.1},{:.3},{:.3},{:.4},{:.3}",
            r.index,
            r.cell,
            r.cameras,
            r.fps,
            r.seed,
            r.tracker.name(),
            c.detection_accuracy,
            c.frame_accuracy,
            c.marker_recall,
            c.false_alarm_rejection,
            c.label_swaps,
            c.marker_rmse_mm,
            c.joint_rmse_deg,
            c.frames,
            c.lock_s.map_or(String::new(), |v| format!("{v:.1}")),
            c.longest_wrong_s,
            c.rmse_seen_mm,
            c.rmse_all_mm,
            c.ms_per_frame,
            c.realtime_factor
        );
    }
    s
}

/// Reads a `runs.csv` written by [`runs_csv`], or by the bench before suites (its runs get
/// an empty cell name, their row order as index, and NaN for lock-on, wrong spell and the
/// new RMSEs, which it did not measure).
pub fn read_runs_csv(path: &Path) -> Result<Vec<Run>> {
    Ok(read_csv(path)?.0)
}

/// [`read_runs_csv`], and whether the file is of the layout before suites.
fn read_csv(path: &Path) -> Result<(Vec<Run>, bool)> {
    parse_runs_csv(path, &trellis_model::error::read_to_string(path)?)
}

/// [`read_csv`] from text (`path` names it in errors).
fn parse_runs_csv(path: &Path, text: &str) -> Result<(Vec<Run>, bool)> {
    let mut lines = text.lines().enumerate();
    let v1 = match lines.next().map(|(_, h)| h.trim()) {
        Some(CSV_HEADER) => false,
        Some(CSV_HEADER_V1) => true,
        _ => return Err(Error::parse(path, 1, "not a Trellis runs.csv (unexpected header)")),
    };
    let mut out = Vec::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |col: &str| Error::parse(path, i + 1, format!("malformed row ({col})"));
        let mut v: Vec<&str> = line.split(',').collect();
        if v1 {
            if v.len() != 14 {
                return Err(bad("expected 14 fields"));
            }
            // Into the current layout: index and cell in front, the new metrics unknown (NaN;
            // an empty lock_s would mean "never locked on").
            v.splice(12..12, ["NaN", "NaN", "NaN", "NaN"]);
            v.splice(0..0, ["", ""]);
        } else if v.len() != 20 {
            return Err(bad("expected 20 fields"));
        }
        let names: Vec<&str> = CSV_HEADER.split(',').collect();
        let f = |k: usize| v[k].parse::<f64>().map_err(|_| bad(names[k]));
        let u = |k: usize| v[k].parse::<usize>().map_err(|_| bad(names[k]));
        out.push(Run {
            index: if v1 { out.len() } else { u(0)? },
            cell: v[1].to_string(),
            cameras: u(2)?,
            fps: f(3)?,
            seed: v[4].parse().map_err(|_| bad("seed"))?,
            tracker: TrackerKind::parse(v[5]).ok_or_else(|| bad("tracker"))?,
            score: Score {
                detection_accuracy: f(6)?,
                frame_accuracy: f(7)?,
                marker_recall: f(8)?,
                false_alarm_rejection: f(9)?,
                label_swaps: u(10)?,
                marker_rmse_mm: f(11)?,
                joint_rmse_deg: f(12)?,
                frames: u(13)?,
                lock_s: if v[14].is_empty() { None } else { Some(f(14)?) },
                longest_wrong_s: f(15)?,
                rmse_seen_mm: f(16)?,
                rmse_all_mm: f(17)?,
                ms_per_frame: f(18)?,
                realtime_factor: f(19)?,
            },
        });
    }
    Ok((out, v1))
}

/// Joins the runs of several `runs.csv` (shards) in sweep order (in the order given when a
/// file predates the `run` column); a run found twice (the same shard given twice) is an
/// error.
pub fn merge_runs(paths: &[PathBuf]) -> Result<Vec<Run>> {
    let (mut runs, mut any_v1) = (Vec::new(), false);
    for p in paths {
        let (rs, v1) = read_csv(p)?;
        any_v1 |= v1;
        runs.extend(rs.into_iter().map(|r| (p, r)));
    }
    let mut seen = std::collections::HashSet::new();
    for (p, r) in &runs {
        if !seen.insert((r.cell.clone(), r.cameras, r.fps.to_bits(), r.seed, r.tracker)) {
            return Err(Error::invalid(
                p,
                "run",
                format!(
                    "{}{} cameras, {} fps, seed {}, {} is in more than one runs.csv",
                    if r.cell.is_empty() {
                        String::new()
                    } else {
                        format!("cell \"{}\", ", r.cell)
                    },
                    r.cameras,
                    r.fps,
                    r.seed,
                    r.tracker.name()
                ),
            ));
        }
    }
    let mut runs: Vec<Run> = runs.into_iter().map(|(_, r)| r).collect();
    if !any_v1 {
        runs.sort_by_key(|r| r.index);
    }
    Ok(runs)
}

/// The runs as `runs.csv` holds them (scores rounded as written), so that a sweep's summary
/// and the summary of its merged shards are the same to the last digit.
pub fn as_written(runs: &[Run]) -> Vec<Run> {
    // Only a cell name with a comma (which a suite refuses) would not read back.
    parse_runs_csv(Path::new("runs.csv"), &runs_csv(runs)).map_or_else(|_| runs.to_vec(), |(back, _)| back)
}

/// Writes `runs.csv`, `summary.md` and `summary.json` into `out` (atomically, file by file).
pub fn write_tables(out: &Path, runs: &[Run]) -> Result<Vec<CellSummary>> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let runs = &as_written(runs);
    let cells = summarise(runs);
    write_atomic(&out.join("runs.csv"), runs_csv(runs).as_bytes())?;
    write_atomic(&out.join("summary.md"), summary_markdown(&cells).as_bytes())?;
    let json = serde_json::to_string_pretty(&cells).expect("summary serialises");
    write_atomic(&out.join("summary.json"), json.as_bytes())?;
    Ok(cells)
}

/// [`write_tables`], then the figures as SVG and (when the font is there, see
/// [`crate::plot::font`]) PNG: `detection_distribution` and `lock_distribution` (every run
/// of every cell) always, and `accuracy_vs_cameras` and `heatmap` (means) when the runs form
/// one group (a plain sweep, or a suite of one cell), since they would mix groups otherwise.
pub fn write_outputs(out: &Path, runs: &[Run]) -> Result<Vec<CellSummary>> {
    let cells = write_tables(out, runs)?;
    let runs = &as_written(runs);
    crate::plot::distribution(
        &out.join("detection_distribution"),
        runs,
        crate::plot::Metric::Detection,
    )?;
    crate::plot::distribution(&out.join("lock_distribution"), runs, crate::plot::Metric::Lock)?;
    if runs.windows(2).all(|w| w[0].cell == w[1].cell) {
        crate::plot::accuracy_vs_cameras(&out.join("accuracy_vs_cameras"), &cells)?;
        crate::plot::heatmap(&out.join("heatmap"), &cells)?;
    }
    Ok(cells)
}

/// An output folder under construction, beside its target (`.NAME.partial-PID`): renamed
/// into place by [`OutputDir::commit`], removed if dropped before (or by an interrupt, see
/// [`trellis_model::sequence::remove_staged`]), so a failed sweep leaves no output folder
/// and an earlier one intact.
pub struct OutputDir {
    dir: StagedDir,
}

impl OutputDir {
    /// Checks that `target` may be replaced (missing, empty, or an earlier bench output with
    /// a `runs.csv`) and creates the folder under construction.
    pub fn new(target: &Path) -> Result<OutputDir> {
        Ok(OutputDir {
            dir: StagedDir::new(target, "runs.csv", "a bench output folder")?,
        })
    }

    /// The folder under construction.
    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// Moves the folder into place (replacing an earlier output).
    pub fn commit(self) -> Result<()> {
        self.dir.commit()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(index: usize, cameras: usize, seed: u64, acc: f64) -> Run {
        Run {
            index,
            cell: "c".into(),
            cameras,
            fps: 25.0,
            seed,
            tracker: TrackerKind::Mht,
            score: Score {
                detection_accuracy: acc,
                lock_s: (seed == 1).then_some(0.5),
                longest_wrong_s: 1.5,
                rmse_seen_mm: 2.0,
                rmse_all_mm: f64::NAN,
                ..Score::default()
            },
        }
    }

    #[test]
    fn seeds_parse_as_ranges_and_lists() {
        assert_eq!(parse_seeds("1..5"), Some(vec![1, 2, 3, 4, 5]));
        assert_eq!(parse_seeds("3,1"), Some(vec![3, 1]));
        assert_eq!(parse_seeds("5..1"), None);
        assert_eq!(parse_seeds("x"), None);
    }

    #[test]
    fn csv_round_trip_summary_and_merge() {
        let runs = vec![run(0, 2, 1, 0.9), run(1, 2, 2, 0.8), run(2, 4, 1, 1.0)];
        let dir = tempdir("csv");
        let p = dir.join("runs.csv");
        std::fs::write(&p, runs_csv(&runs)).unwrap();
        let back = read_runs_csv(&p).unwrap();
        assert_eq!(back.len(), 3);
        assert_eq!(back[0].cell, "c");
        assert_eq!(back[0].score.lock_s, Some(0.5));
        assert_eq!(back[1].score.lock_s, None);
        assert!(back[1].score.rmse_all_mm.is_nan());
        assert!((back[1].score.detection_accuracy - 0.8).abs() < 1e-9);
        let cells = summarise(&back);
        assert_eq!(cells.len(), 2);
        assert!((cells[0].mean_detection_accuracy - 0.85).abs() < 1e-9);
        assert!((cells[0].worst_detection_accuracy - 0.8).abs() < 1e-9);
        // Shards merge back in sweep order, whatever order they are given in; twice is an error.
        let (a, b) = (dir.join("a.csv"), dir.join("b.csv"));
        std::fs::write(&a, runs_csv(&[runs[0].clone(), runs[2].clone()])).unwrap();
        std::fs::write(&b, runs_csv(&[runs[1].clone()])).unwrap();
        let merged = merge_runs(&[b.clone(), a.clone()]).unwrap();
        assert_eq!(merged.iter().map(|r| r.index).collect::<Vec<_>>(), [0, 1, 2]);
        assert!(merge_runs(&[a.clone(), a])
            .unwrap_err()
            .to_string()
            .contains("more than one"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn runs_csv_before_suites_still_reads() {
        let dir = tempdir("v1");
        let p = dir.join("runs.csv");
        let text = format!(
            "{CSV_HEADER_V1}\n1,12.5,1,mht,0.882187,0.480000,0.875523,0.942857,33,300.079,31.679,100,11.2893,7.086\n"
        );
        std::fs::write(&p, text).unwrap();
        let r = &read_runs_csv(&p).unwrap()[0];
        assert_eq!((r.cell.as_str(), r.cameras, r.fps, r.seed), ("", 1, 12.5, 1));
        assert_eq!(r.score.label_swaps, 33);
        assert_eq!(r.score.frames, 100);
        assert_eq!(r.score.ms_per_frame, 11.2893);
        assert!(r.score.lock_s.is_some_and(f64::is_nan), "unknown, not never");
        assert!(r.score.longest_wrong_s.is_nan());
        let c = &summarise(std::slice::from_ref(r))[0];
        assert_eq!(c.never_locked, 0);
        assert!(c.lock_s.is_nan() && c.worst_lock_s.is_nan() && c.longest_wrong_s.is_nan());
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn tempdir(what: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("trellis-sweep-{what}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn output_folder_appears_only_on_commit() {
        let dir = tempdir("out");
        let target = dir.join("o");
        {
            let o = OutputDir::new(&target).unwrap();
            std::fs::write(o.path().join("runs.csv"), "x").unwrap();
        }
        assert!(!target.exists(), "dropped without commit");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "nothing left beside it");
        let o = OutputDir::new(&target).unwrap();
        std::fs::write(o.path().join("runs.csv"), "1").unwrap();
        o.commit().unwrap();
        let o = OutputDir::new(&target).unwrap();
        std::fs::write(o.path().join("runs.csv"), "2").unwrap();
        o.commit().unwrap();
        assert_eq!(std::fs::read_to_string(target.join("runs.csv")).unwrap(), "2");
        // Not a bench folder: refused.
        std::fs::write(dir.join("f"), "").unwrap();
        assert!(OutputDir::new(&dir).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn shards_partition_the_jobs() {
        let spec = SweepSpec {
            scene: PathBuf::new(),
            cameras: vec![1, 2, 3],
            fps: vec![25.0, 50.0],
            seeds: vec![1, 2],
            trackers: vec![TrackerKind::Mht, TrackerKind::Sht],
            duration: None,
            shard: None,
        };
        let n = spec.cells().len();
        assert_eq!(n, 24);
        let in_shard = |k: usize| (0..n).filter(|i| i % 3 == k - 1).count();
        assert_eq!(in_shard(1) + in_shard(2) + in_shard(3), n);
    }
}
