//! The regression check against a committed baseline (CI): every baseline cell must be in the
//! run, its mean detection accuracy may drop by at most a tolerance, and, where the baseline
//! gives a floor for the cell, its worst run may not fall below it. The floor guards the tail,
//! which a mean over a few seeds hides.
//!
//! A baseline is a JSON array of cells, as in `summary.json`, each optionally with
//! `floor_detection_accuracy`. [`baseline_json`] writes one from a run's cells with the floor at
//! the worst run minus a margin; a copied `summary.json` (no floors) checks means only.
use crate::summary::CellSummary;
use serde::{Deserialize, Serialize};
use std::path::Path;
use trellis_model::error::{Error, Result};

/// A baseline cell: the summary and its floor.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BaselineCell {
    #[serde(flatten)]
    pub cell: CellSummary,
    /// The worst run's detection accuracy may not fall below this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub floor_detection_accuracy: Option<f64>,
}

/// A baseline from `cells`: each cell's floor is its worst run's detection accuracy minus
/// `margin` (not below 0).
pub fn baseline_json(cells: &[CellSummary], margin: f64) -> String {
    let base: Vec<BaselineCell> = cells
        .iter()
        .map(|c| BaselineCell {
            cell: c.clone(),
            floor_detection_accuracy: Some((c.worst_detection_accuracy - margin).max(0.0)),
        })
        .collect();
    serde_json::to_string_pretty(&base).expect("baseline serialises")
}

/// `cell "name", 2 cameras, 25 fps, mht` (without the name for a plain sweep).
fn describe(c: &CellSummary) -> String {
    let name = if c.cell.is_empty() {
        String::new()
    } else {
        format!("\"{}\", ", c.cell)
    };
    format!("cell {name}{} cameras, {} fps, {}", c.cameras, c.fps, c.tracker.name())
}

/// Compares `cells` with the baseline file: returns the failures, one line each (empty when
/// the check passes).
pub fn check(cells: &[CellSummary], baseline: &Path, tolerance: f64) -> Result<Vec<String>> {
    let text = trellis_model::error::read_to_string(baseline)?;
    let base: Vec<BaselineCell> =
        serde_json::from_str(&text).map_err(|e| Error::parse(baseline, e.line(), e.to_string()))?;
    let key = |c: &CellSummary| (c.cell.clone(), c.cameras, c.fps.to_bits(), c.tracker);
    let mut failures = Vec::new();
    for b in &base {
        let Some(c) = cells.iter().find(|c| key(c) == key(&b.cell)) else {
            failures.push(format!("{}: missing from the run", describe(&b.cell)));
            continue;
        };
        let mean = b.cell.mean_detection_accuracy;
        // A NaN in the run fails; a NaN in the baseline checks nothing.
        let below = |v: f64, min: f64| v.is_nan() || v < min;
        if mean.is_finite() && below(c.mean_detection_accuracy, mean - tolerance) {
            failures.push(format!(
                "{}: mean detection accuracy {:.4} < baseline {mean:.4} − {tolerance}",
                describe(c),
                c.mean_detection_accuracy
            ));
        }
        if let Some(floor) = b.floor_detection_accuracy {
            if below(c.worst_detection_accuracy, floor) {
                failures.push(format!(
                    "{}: worst detection accuracy {:.4} < floor {floor:.4}",
                    describe(c),
                    c.worst_detection_accuracy
                ));
            }
        }
    }
    Ok(failures)
}

/// Cells of the run that the baseline does not name (not checked; worth a note).
pub fn unchecked(cells: &[CellSummary], baseline: &Path) -> Result<Vec<String>> {
    let text = trellis_model::error::read_to_string(baseline)?;
    let base: Vec<BaselineCell> =
        serde_json::from_str(&text).map_err(|e| Error::parse(baseline, e.line(), e.to_string()))?;
    let key = |c: &CellSummary| (c.cell.clone(), c.cameras, c.fps.to_bits(), c.tracker);
    Ok(cells
        .iter()
        .filter(|c| !base.iter().any(|b| key(&b.cell) == key(c)))
        .map(describe)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::TrackerKind;

    fn cell(name: &str, mean: f64, worst: f64) -> CellSummary {
        CellSummary {
            cell: name.into(),
            cameras: 2,
            fps: 25.0,
            tracker: TrackerKind::Mht,
            runs: 3,
            mean_detection_accuracy: mean,
            worst_detection_accuracy: worst,
            p10_detection_accuracy: worst,
            mean_frame_accuracy: 0.9,
            lock_s: 0.0,
            worst_lock_s: 0.5,
            never_locked: 0,
            longest_wrong_s: 0.0,
            mean_longest_wrong_s: 0.0,
            mean_rmse_seen_mm: f64::NAN,
            mean_rmse_all_mm: 3.0,
            mean_ms_per_frame: 5.0,
        }
    }

    #[test]
    fn means_and_floors_fail_and_pass() {
        let dir = std::env::temp_dir().join(format!("trellis-check-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let base = dir.join("base.json");
        std::fs::write(
            &base,
            baseline_json(&[cell("a", 0.99, 0.97), cell("b", 0.9, 0.8)], 0.02),
        )
        .unwrap();
        let run = [cell("a", 0.985, 0.96), cell("b", 0.9, 0.8)];
        assert!(check(&run, &base, 0.01).unwrap().is_empty());
        // Mean drop beyond the tolerance.
        let f = check(&[cell("a", 0.975, 0.97), cell("b", 0.9, 0.8)], &base, 0.01).unwrap();
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(f[0].contains("cell \"a\"") && f[0].contains("mean"), "{f:?}");
        // Worst below the floor (0.97 − 0.02), mean fine.
        let f = check(&[cell("a", 0.99, 0.94), cell("b", 0.9, 0.8)], &base, 0.01).unwrap();
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(f[0].contains("floor 0.9500"), "{f:?}");
        // A missing cell and a NaN mean both fail.
        let f = check(&[cell("a", f64::NAN, 0.97)], &base, 0.01).unwrap();
        assert_eq!(f.len(), 2, "{f:?}");
        assert_eq!(unchecked(&[cell("c", 1.0, 1.0)], &base).unwrap().len(), 1);
        // A copied summary.json (no floors, nulls) checks the means only.
        let summary = serde_json::to_string(&[cell("a", 0.99, 0.97)]).unwrap();
        std::fs::write(&base, summary).unwrap();
        assert!(check(&[cell("a", 0.99, 0.5)], &base, 0.01).unwrap().is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_committed_ci_baseline_reads_and_has_floors() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/ci-baseline.json");
        let base: Vec<BaselineCell> = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        assert!(!base.is_empty());
        for b in &base {
            assert!(!b.cell.cell.is_empty(), "a suite cell has a name");
            let floor = b.floor_detection_accuracy.expect("every cell has a floor");
            assert!(floor <= b.cell.worst_detection_accuracy && floor >= 0.0);
        }
    }

    #[test]
    fn the_committed_plain_sweep_baseline_still_reads() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/bench-baseline.json");
        let cells: Vec<CellSummary> = vec![];
        let f = check(&cells, &path, 0.01).unwrap();
        assert_eq!(f.len(), 4, "every cell missing: {f:?}");
    }
}
