//! Sweeps: every cell of cameras × frame rate × seed × tracker is simulated, tracked and
//! scored, in parallel and deterministically (each run depends only on its cell). Results are
//! one CSV row per run, a Markdown table and a JSON summary (mean and worst per cell), and a
//! sweep can be cut into shards (`k/n`) that run as an array job and are merged afterwards.
use crate::score::{score, Score};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use trellis_model::error::{write_atomic, Error, Result};
use trellis_model::result::write_results;
use trellis_model::ObservedSequence;
use trellis_model::Staging;
use trellis_sim::{simulate, Overrides, Scene};
use trellis_tracker::run::track_sequence;
use trellis_tracker::TrackerConfig;

/// The trackers a sweep compares.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackerKind {
    /// The MHT with the default I and J.
    Mht,
    /// The single-hypothesis baseline, I = J = 1.
    Sht,
}

impl TrackerKind {
    pub fn parse(s: &str) -> Option<TrackerKind> {
        match s.trim() {
            "mht" => Some(TrackerKind::Mht),
            "sht" => Some(TrackerKind::Sht),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            TrackerKind::Mht => "mht",
            TrackerKind::Sht => "sht",
        }
    }

    fn config(self) -> TrackerConfig {
        match self {
            TrackerKind::Mht => TrackerConfig::default(),
            TrackerKind::Sht => TrackerConfig::with_hypotheses(1, 1),
        }
    }
}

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

/// One run of a sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Run {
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
}

/// Simulates one sequence into `dir`.
fn simulate_into(spec: &SweepSpec, cameras: usize, fps: f64, seed: u64, dir: &Path) -> Result<()> {
    let mut scene = Scene::load(&spec.scene)?;
    scene.apply(&Overrides {
        seed: Some(seed),
        cameras: Some(cameras),
        fps: Some(fps),
        duration: spec.duration,
        ..Overrides::default()
    })?;
    let seq = simulate(&scene, &|_| {})?;
    Staging::new(dir)?.commit(&seq)
}

/// Tracks the sequence in `seq` into `res` with `kind`.
fn track_into(seq: &Path, res: &Path, kind: TrackerKind) -> Result<()> {
    let input = ObservedSequence::load(seq)?;
    let fps = input.meta.fps;
    let run = track_sequence(input, kind.config(), &|| {});
    write_results(res, &run.best, None, &run.subject, fps, &run.summary)
}

/// Runs the sweep (or its shard) in parallel; `work` is a scratch folder; `progress()` is
/// called after each run. Runs come back in cell order.
pub fn run_sweep(spec: &SweepSpec, work: &Path, progress: &(dyn Fn() + Sync)) -> Result<Vec<Run>> {
    let cells: Vec<(usize, (usize, f64, u64, TrackerKind))> = spec
        .cells()
        .into_iter()
        .enumerate()
        .filter(|(i, _)| spec.shard.is_none_or(|(k, n)| i % n == k - 1))
        .collect();
    cells
        .par_iter()
        .map(|&(i, (cameras, fps, seed, tracker))| {
            let seq = work.join(format!("seq-c{cameras}-f{fps}-s{seed}-{i}"));
            let res = work.join(format!("res-{i}"));
            simulate_into(spec, cameras, fps, seed, &seq)?;
            track_into(&seq, &res, tracker)?;
            let score = score(&res, &seq)?;
            let _ = std::fs::remove_dir_all(&seq);
            let _ = std::fs::remove_dir_all(&res);
            progress();
            Ok(Run {
                cameras,
                fps,
                seed,
                tracker,
                score,
            })
        })
        .collect()
}

const CSV_HEADER: &str = "cameras,fps,seed,tracker,detection_accuracy,frame_accuracy,marker_recall,false_alarm_rejection,label_swaps,marker_rmse_mm,joint_rmse_deg,frames,ms_per_frame,realtime_factor";

/// One row per run.
pub fn runs_csv(runs: &[Run]) -> String {
    let mut s = format!("{CSV_HEADER}\n");
    for r in runs {
        let c = &r.score;
        let _ = writeln!(
            s,
            "{},{},{},{},{:.6},{:.6},{:.6},{:.6},{},{:.3},{:.3},{},{:.4},{:.3}",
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
            c.ms_per_frame,
            c.realtime_factor
        );
    }
    s
}

/// Reads a `runs.csv` written by [`runs_csv`] (for merging shards).
pub fn read_runs_csv(path: &Path) -> Result<Vec<Run>> {
    let text = trellis_model::error::read_to_string(path)?;
    let mut lines = text.lines().enumerate();
    if lines.next().map(|(_, h)| h.trim()) != Some(CSV_HEADER) {
        return Err(Error::parse(path, 1, "not a Trellis runs.csv (unexpected header)"));
    }
    let mut out = Vec::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let bad = || Error::parse(path, i + 1, "malformed row");
        let v: Vec<&str> = line.split(',').collect();
        if v.len() != 14 {
            return Err(bad());
        }
        let f = |k: usize| v[k].parse::<f64>().map_err(|_| bad());
        let u = |k: usize| v[k].parse::<usize>().map_err(|_| bad());
        out.push(Run {
            cameras: u(0)?,
            fps: f(1)?,
            seed: v[2].parse().map_err(|_| bad())?,
            tracker: TrackerKind::parse(v[3]).ok_or_else(bad)?,
            score: Score {
                detection_accuracy: f(4)?,
                frame_accuracy: f(5)?,
                marker_recall: f(6)?,
                false_alarm_rejection: f(7)?,
                label_swaps: u(8)?,
                marker_rmse_mm: f(9)?,
                joint_rmse_deg: f(10)?,
                frames: u(11)?,
                ms_per_frame: f(12)?,
                realtime_factor: f(13)?,
            },
        });
    }
    Ok(out)
}

/// Mean and worst detection accuracy (and mean frame accuracy) of one cell over its seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellSummary {
    pub cameras: usize,
    pub fps: f64,
    pub tracker: TrackerKind,
    pub runs: usize,
    pub mean_detection_accuracy: f64,
    pub worst_detection_accuracy: f64,
    pub mean_frame_accuracy: f64,
    pub mean_ms_per_frame: f64,
}

pub fn summarise(runs: &[Run]) -> Vec<CellSummary> {
    let mut cells: BTreeMap<(usize, u64, TrackerKind), Vec<&Run>> = BTreeMap::new();
    for r in runs {
        cells
            .entry((r.cameras, r.fps.to_bits(), r.tracker))
            .or_default()
            .push(r);
    }
    cells
        .into_iter()
        .map(|((cameras, fps, tracker), rs)| {
            let n = rs.len() as f64;
            let mean = |f: &dyn Fn(&Run) -> f64| rs.iter().map(|r| f(r)).sum::<f64>() / n;
            CellSummary {
                cameras,
                fps: f64::from_bits(fps),
                tracker,
                runs: rs.len(),
                mean_detection_accuracy: mean(&|r| r.score.detection_accuracy),
                worst_detection_accuracy: rs
                    .iter()
                    .map(|r| r.score.detection_accuracy)
                    .fold(f64::INFINITY, f64::min),
                mean_frame_accuracy: mean(&|r| r.score.frame_accuracy),
                mean_ms_per_frame: mean(&|r| r.score.ms_per_frame),
            }
        })
        .collect()
}

pub fn summary_markdown(cells: &[CellSummary]) -> String {
    let mut s = String::from("| cameras | fps | tracker | runs | detection accuracy (mean) | (worst) | frame accuracy (mean) | ms/frame |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n");
    for c in cells {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.4} | {:.4} | {:.3} | {:.2} |",
            c.cameras,
            c.fps,
            c.tracker.name().to_uppercase(),
            c.runs,
            c.mean_detection_accuracy,
            c.worst_detection_accuracy,
            c.mean_frame_accuracy,
            c.mean_ms_per_frame
        );
    }
    s
}

/// Writes `runs.csv`, `summary.md` and `summary.json` into `out` (atomically, file by file).
pub fn write_tables(out: &Path, runs: &[Run]) -> Result<Vec<CellSummary>> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let cells = summarise(runs);
    write_atomic(&out.join("runs.csv"), runs_csv(runs).as_bytes())?;
    write_atomic(&out.join("summary.md"), summary_markdown(&cells).as_bytes())?;
    let json = serde_json::to_string_pretty(&cells).expect("summary serialises");
    write_atomic(&out.join("summary.json"), json.as_bytes())?;
    Ok(cells)
}

/// [`write_tables`], then the two figures, `accuracy_vs_cameras` and `heatmap`, as SVG and
/// (when the font is there, see [`crate::plot::font`]) PNG.
pub fn write_outputs(out: &Path, runs: &[Run]) -> Result<Vec<CellSummary>> {
    let cells = write_tables(out, runs)?;
    crate::plot::accuracy_vs_cameras(&out.join("accuracy_vs_cameras"), &cells)?;
    crate::plot::heatmap(&out.join("heatmap"), &cells)?;
    Ok(cells)
}

/// Compares a sweep's cells with a baseline `summary.json`: every baseline cell must be
/// present and its mean detection accuracy may drop by at most `tolerance`. Returns the
/// failures, one line each (empty when the check passes).
pub fn check(cells: &[CellSummary], baseline: &Path, tolerance: f64) -> Result<Vec<String>> {
    let text = trellis_model::error::read_to_string(baseline)?;
    let base: Vec<CellSummary> =
        serde_json::from_str(&text).map_err(|e| Error::parse(baseline, e.line(), e.to_string()))?;
    let mut failures = Vec::new();
    for b in &base {
        let key = |c: &CellSummary| (c.cameras, c.fps.to_bits(), c.tracker);
        match cells.iter().find(|c| key(c) == key(b)) {
            None => failures.push(format!(
                "cell {} cameras, {} fps, {}: missing from the sweep",
                b.cameras,
                b.fps,
                b.tracker.name()
            )),
            Some(c) if c.mean_detection_accuracy < b.mean_detection_accuracy - tolerance => failures.push(format!(
                "cell {} cameras, {} fps, {}: detection accuracy {:.4} < baseline {:.4} − {tolerance}",
                b.cameras,
                b.fps,
                b.tracker.name(),
                c.mean_detection_accuracy,
                b.mean_detection_accuracy
            )),
            Some(_) => {}
        }
    }
    Ok(failures)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(cameras: usize, seed: u64, acc: f64) -> Run {
        Run {
            cameras,
            fps: 25.0,
            seed,
            tracker: TrackerKind::Mht,
            score: Score {
                detection_accuracy: acc,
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
    fn csv_round_trip_and_summary() {
        let runs = vec![run(2, 1, 0.9), run(2, 2, 0.8), run(4, 1, 1.0)];
        let dir = std::env::temp_dir().join(format!("trellis-sweep-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("runs.csv");
        std::fs::write(&p, runs_csv(&runs)).unwrap();
        let back = read_runs_csv(&p).unwrap();
        assert_eq!(back.len(), 3);
        assert!((back[1].score.detection_accuracy - 0.8).abs() < 1e-9);
        let cells = summarise(&back);
        assert_eq!(cells.len(), 2);
        assert!((cells[0].mean_detection_accuracy - 0.85).abs() < 1e-9);
        assert!((cells[0].worst_detection_accuracy - 0.8).abs() < 1e-9);
        // A baseline 0.9 for the 2-camera cell: 0.85 fails with tolerance 0.01, passes with 0.1.
        let base = dir.join("base.json");
        let mut b = cells.clone();
        b[0].mean_detection_accuracy = 0.9;
        std::fs::write(&base, serde_json::to_string(&b).unwrap()).unwrap();
        assert_eq!(check(&cells, &base, 0.01).unwrap().len(), 1);
        assert!(check(&cells, &base, 0.1).unwrap().is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn shards_partition_the_cells() {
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
