//! What the developer examples share: the simulator's truth labels, and when a label is right.
//! (The tracker library itself never reads `truth/`.) Not every example uses every helper.
#![allow(dead_code)]
use std::collections::HashMap;
use std::path::Path;

/// (frame, camera, detection) → truth label (`FA` for a false alarm, `A+B` for a merged blob).
pub type Truth = HashMap<(usize, usize, usize), String>;

/// `SEQDIR/truth/labels.csv`.
pub fn truth_labels(dir: &Path) -> Truth {
    std::fs::read_to_string(dir.join("truth/labels.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (
                (v[0].parse().unwrap(), v[1].parse().unwrap(), v[2].parse().unwrap()),
                v[3].to_string(),
            )
        })
        .collect()
}

/// Whether the tracker's label `got` is right for the truth label `truth` (a merged blob is
/// right under either of its markers).
pub fn is_right(truth: &str, got: &str) -> bool {
    truth == got || (truth != "FA" && truth.split('+').any(|x| x == got))
}
