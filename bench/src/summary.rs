//! Per-cell summaries of a sweep's or a suite's runs: a cell is (suite cell name, cameras,
//! frame rate, tracker) and its runs are the seeds. Detection accuracy is summarised by its
//! mean, worst and 10th percentile, so a regression in the tail shows even when the mean holds.
//!
//! - **p10** is the nearest-rank 10th percentile: the smallest run value such that at least
//!   10% of the runs are at or below it, i.e. the ⌈n / 10⌉-th smallest (the worst run for
//!   fewer than 11 runs).
//! - **lock-on** ([`crate::windows::lock_s`]): a run that never locks on counts as the length
//!   of its sequence (a penalty: it was not locked for all of it), and `never_locked` says
//!   how many did.
//! - RMSEs are averaged over the runs that have them (a run that never found the subject has
//!   none).
use crate::sweep::{Run, TrackerKind};
use serde::{Deserialize, Deserializer, Serialize};
use std::fmt::Write as _;

/// One cell of a sweep or suite. Non-finite numbers are written as `null` in JSON and read
/// back as NaN; fields missing from an older `summary.json` read as empty or NaN.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellSummary {
    /// The suite cell's name (empty for a plain sweep).
    #[serde(default)]
    pub cell: String,
    pub cameras: usize,
    pub fps: f64,
    pub tracker: TrackerKind,
    pub runs: usize,
    #[serde(deserialize_with = "nan_if_null")]
    pub mean_detection_accuracy: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub worst_detection_accuracy: f64,
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub p10_detection_accuracy: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub mean_frame_accuracy: f64,
    /// Mean time to lock on (s), never-locked runs counting as their sequence's length.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub lock_s: f64,
    /// The slowest run's time to lock on (s), counted the same way.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub worst_lock_s: f64,
    /// Runs that never reached a window at ≥ 95%.
    #[serde(default)]
    pub never_locked: usize,
    /// The longest wrong spell (s) of any run.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub longest_wrong_s: f64,
    /// The mean over runs of each run's longest wrong spell (s).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub mean_longest_wrong_s: f64,
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub mean_rmse_seen_mm: f64,
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub mean_rmse_all_mm: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub mean_ms_per_frame: f64,
}

fn nan() -> f64 {
    f64::NAN
}

fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The nearest-rank 10th percentile of `v` (see the module notes); NaN for no values.
pub fn p10(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[v.len().div_ceil(10) - 1]
}

/// The largest value; NaN if any is NaN (not measured, e.g. runs from an older runs.csv).
fn max_of(v: impl Iterator<Item = f64>) -> f64 {
    let mut m = f64::NEG_INFINITY;
    for x in v {
        if x.is_nan() {
            return f64::NAN;
        }
        m = m.max(x);
    }
    m
}

/// Mean of the finite values (NaN if there are none).
fn finite_mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// The cells of `runs`: grouped by suite cell in order of first appearance, then by cameras,
/// frame rate and tracker in increasing order.
pub fn summarise(runs: &[Run]) -> Vec<CellSummary> {
    let mut groups: Vec<&str> = Vec::new();
    for r in runs {
        if !groups.contains(&r.cell.as_str()) {
            groups.push(&r.cell);
        }
    }
    let mut keys: Vec<(usize, usize, u64, TrackerKind)> = runs
        .iter()
        .map(|r| {
            let g = groups.iter().position(|g| *g == r.cell).expect("listed");
            (g, r.cameras, r.fps.to_bits(), r.tracker)
        })
        .collect();
    // Positive frame rates order like their bit patterns.
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .map(|(g, cameras, fps, tracker)| {
            let rs: Vec<&Run> = runs
                .iter()
                .filter(|r| {
                    r.cell == groups[g] && r.cameras == cameras && r.fps.to_bits() == fps && r.tracker == tracker
                })
                .collect();
            summarise_cell(groups[g], &rs)
        })
        .collect()
}

/// The summary of one cell's runs (at least one).
fn summarise_cell(cell: &str, rs: &[&Run]) -> CellSummary {
    let n = rs.len() as f64;
    let mean = |f: &dyn Fn(&Run) -> f64| rs.iter().map(|r| f(r)).sum::<f64>() / n;
    let acc: Vec<f64> = rs.iter().map(|r| r.score.detection_accuracy).collect();
    let lock = |r: &Run| r.score.lock_s.unwrap_or(r.score.frames as f64 / r.fps);
    CellSummary {
        cell: cell.to_string(),
        cameras: rs[0].cameras,
        fps: rs[0].fps,
        tracker: rs[0].tracker,
        runs: rs.len(),
        mean_detection_accuracy: mean(&|r| r.score.detection_accuracy),
        worst_detection_accuracy: acc.iter().copied().fold(f64::INFINITY, f64::min),
        p10_detection_accuracy: p10(&acc),
        mean_frame_accuracy: mean(&|r| r.score.frame_accuracy),
        lock_s: mean(&lock),
        worst_lock_s: max_of(rs.iter().map(|r| lock(r))),
        never_locked: rs.iter().filter(|r| r.score.lock_s.is_none()).count(),
        longest_wrong_s: max_of(rs.iter().map(|r| r.score.longest_wrong_s)),
        mean_longest_wrong_s: mean(&|r| r.score.longest_wrong_s),
        mean_rmse_seen_mm: finite_mean(rs.iter().map(|r| r.score.rmse_seen_mm)),
        mean_rmse_all_mm: finite_mean(rs.iter().map(|r| r.score.rmse_all_mm)),
        mean_ms_per_frame: mean(&|r| r.score.ms_per_frame),
    }
}

/// A number for a table: `–` when not finite.
fn num(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "–".into()
    }
}

/// One table per suite cell (one for a plain sweep), a row per cameras × frame rate, the
/// trackers side by side: detection accuracy mean / worst / p10, frame accuracy, lock-on
/// mean / worst (and how many runs never locked on), the longest wrong spell, the marker
/// RMSEs on seen / all markers, and ms per frame.
pub fn summary_markdown(cells: &[CellSummary]) -> String {
    let mut s = String::new();
    let mut groups: Vec<&str> = Vec::new();
    for c in cells {
        if !groups.contains(&c.cell.as_str()) {
            groups.push(&c.cell);
        }
    }
    for g in groups {
        let in_group: Vec<&CellSummary> = cells.iter().filter(|c| c.cell == g).collect();
        let trackers: Vec<TrackerKind> = TrackerKind::all()
            .into_iter()
            .filter(|t| in_group.iter().any(|c| c.tracker == *t))
            .collect();
        let mut rows: Vec<(usize, f64)> = in_group.iter().map(|c| (c.cameras, c.fps)).collect();
        rows.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
        rows.dedup();
        if !s.is_empty() {
            s.push('\n');
        }
        if !g.is_empty() {
            let _ = writeln!(s, "### {g}\n");
        }
        // Up to three trackers side by side; more (an ablation) one row each.
        if trackers.len() > 3 {
            s.push_str("| cameras | fps | tracker | runs |");
            for col in COLUMNS {
                let _ = write!(s, " {col} |");
            }
            s.push_str("\n|");
            s.push_str(&" --- |".repeat(4 + COLUMNS.len()));
            s.push('\n');
            for &(cameras, fps) in &rows {
                for t in &trackers {
                    let Some(c) = in_group
                        .iter()
                        .find(|c| c.cameras == cameras && c.fps == fps && c.tracker == *t)
                    else {
                        continue;
                    };
                    let _ = write!(s, "| {cameras} | {fps} | {} | {} |", t.name(), c.runs);
                    for k in 0..COLUMNS.len() {
                        let _ = write!(s, " {} |", column(k, c));
                    }
                    s.push('\n');
                }
            }
            continue;
        }
        s.push_str("| cameras | fps | runs |");
        for col in COLUMNS {
            for t in &trackers {
                let _ = write!(s, " {} {col} |", t.name().to_uppercase());
            }
        }
        s.push_str("\n|");
        s.push_str(&" --- |".repeat(3 + COLUMNS.len() * trackers.len()));
        s.push('\n');
        for (cameras, fps) in rows {
            let of: Vec<Option<&&CellSummary>> = trackers
                .iter()
                .map(|t| {
                    in_group
                        .iter()
                        .find(|c| c.cameras == cameras && c.fps == fps && c.tracker == *t)
                })
                .collect();
            let runs: Vec<usize> = of.iter().flatten().map(|c| c.runs).collect();
            let runs = if runs.windows(2).all(|w| w[0] == w[1]) {
                runs[0].to_string()
            } else {
                runs.iter().map(usize::to_string).collect::<Vec<_>>().join(" / ")
            };
            let _ = write!(s, "| {cameras} | {fps} | {runs} |");
            for k in 0..COLUMNS.len() {
                for c in &of {
                    let _ = write!(s, " {} |", c.map_or(String::new(), |c| column(k, c)));
                }
            }
            s.push('\n');
        }
    }
    s
}

/// The summary tables' columns per tracker.
const COLUMNS: [&str; 6] = [
    "detection accuracy mean / worst / p10",
    "frame accuracy",
    "lock-on s mean / worst",
    "longest wrong s",
    "RMSE mm seen / all",
    "ms/frame",
];

/// Column `k` of [`COLUMNS`] for one cell.
fn column(k: usize, c: &CellSummary) -> String {
    match k {
        0 => format!(
            "{} / {} / {}",
            num(c.mean_detection_accuracy, 4),
            num(c.worst_detection_accuracy, 4),
            num(c.p10_detection_accuracy, 4)
        ),
        1 => num(c.mean_frame_accuracy, 3),
        2 => {
            let never = if c.never_locked > 0 {
                format!(" ({} never)", c.never_locked)
            } else {
                String::new()
            };
            format!("{} / {}{never}", num(c.lock_s, 2), num(c.worst_lock_s, 2))
        }
        3 => num(c.longest_wrong_s, 1),
        4 => format!("{} / {}", num(c.mean_rmse_seen_mm, 1), num(c.mean_rmse_all_mm, 1)),
        _ => num(c.mean_ms_per_frame, 2),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::score::Score;

    /// A deterministic spread of values in [0, 1) with ties.
    fn values(n: usize, seed: u64) -> Vec<f64> {
        let mut x = seed;
        (0..n)
            .map(|_| {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((x >> 33) % 50) as f64 / 50.0
            })
            .collect()
    }

    #[test]
    fn p10_is_the_nearest_rank_by_brute_force() {
        for n in 1..60 {
            let v = values(n, n as u64);
            // The smallest value with at least 10% of the values at or below it.
            let brute = v
                .iter()
                .copied()
                .filter(|&x| 10 * v.iter().filter(|&&y| y <= x).count() >= n)
                .fold(f64::INFINITY, f64::min);
            assert_eq!(p10(&v), brute, "n = {n}: {v:?}");
        }
        assert_eq!(p10(&[0.3, 0.1, 0.2]), 0.1);
        assert!(p10(&[]).is_nan());
    }

    fn run(cell: &str, seed: u64, acc: f64, lock: Option<f64>, wrong: f64) -> Run {
        Run {
            index: seed as usize,
            cell: cell.into(),
            cameras: 2,
            fps: 10.0,
            seed,
            tracker: TrackerKind::Mht,
            score: Score {
                detection_accuracy: acc,
                frames: 40,
                lock_s: lock,
                longest_wrong_s: wrong,
                rmse_seen_mm: if seed == 1 { f64::NAN } else { 2.0 },
                rmse_all_mm: 3.0,
                ..Score::default()
            },
        }
    }

    #[test]
    fn cells_keep_suite_order_and_penalise_never_locking() {
        let runs = vec![
            run("zeta", 1, 0.9, Some(0.5), 1.0),
            run("zeta", 2, 0.7, None, 2.5),
            run("alpha", 1, 1.0, Some(0.0), 0.0),
        ];
        let cells = summarise(&runs);
        assert_eq!(
            cells.iter().map(|c| c.cell.as_str()).collect::<Vec<_>>(),
            ["zeta", "alpha"]
        );
        let z = &cells[0];
        assert_eq!(z.runs, 2);
        assert!((z.mean_detection_accuracy - 0.8).abs() < 1e-12);
        assert_eq!(z.worst_detection_accuracy, 0.7);
        assert_eq!(z.p10_detection_accuracy, 0.7);
        // The never-locked run counts as its 4 s.
        assert!((z.lock_s - 2.25).abs() < 1e-12);
        assert_eq!(z.worst_lock_s, 4.0);
        assert_eq!(z.never_locked, 1);
        assert_eq!(z.longest_wrong_s, 2.5);
        assert!((z.mean_longest_wrong_s - 1.75).abs() < 1e-12);
        // The NaN RMSE is left out of the mean.
        assert_eq!(z.mean_rmse_seen_mm, 2.0);
        // JSON round trip, NaN as null.
        let mut cells = cells;
        cells[1].mean_rmse_seen_mm = f64::NAN;
        let json = serde_json::to_string(&cells).unwrap();
        assert!(json.contains("\"mean_rmse_seen_mm\":null"));
        let back: Vec<CellSummary> = serde_json::from_str(&json).unwrap();
        assert!(back[1].mean_rmse_seen_mm.is_nan());
        assert_eq!(back[0], cells[0]);
        let md = summary_markdown(&cells);
        assert!(md.contains("### zeta") && md.contains("### alpha"));
        assert!(md.contains("0.8000 / 0.7000 / 0.7000"), "{md}");
        assert!(md.contains("(1 never)"), "{md}");
    }
}
