//! Scoring a result folder against a sequence's truth (docs/bench.md, Metrics): label accuracy over all
//! detections (false alarms included; a merged blob is right if labelled with any marker in
//! it), marker recall, false-alarm rejection, frame accuracy, label swaps, 3D marker and joint
//! angle RMSE, and speed.
use serde::Serialize;
use std::collections::HashMap;
use std::path::Path;
use trellis_model::error::{Error, Result};
use trellis_model::result::{read_labels, Summary};
use trellis_model::truth::{read_frame_table, read_labels as read_truth_labels, Label};
use trellis_model::ObservedSequence;

/// The scores of one run; shares are fractions in [0, 1].
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct Score {
    pub detection_accuracy: f64,
    pub frame_accuracy: f64,
    pub marker_recall: f64,
    pub false_alarm_rejection: f64,
    /// Runs of consecutive frames in which a marker's detection (in one camera) carries
    /// another marker's label, counted once per run.
    pub label_swaps: usize,
    pub marker_rmse_mm: f64,
    pub joint_rmse_deg: f64,
    pub frames: usize,
    pub ms_per_frame: f64,
    pub realtime_factor: f64,
}

/// Scores `resdir` against the truth of `seqdir`.
pub fn score(resdir: &Path, seqdir: &Path) -> Result<Score> {
    let seq = ObservedSequence::load(seqdir)?;
    let names = &seq.meta.markers;
    let frames = seq.meta.frames;
    let cameras = seq.meta.cameras.len();
    let truth = read_truth_labels(&seqdir.join("truth/labels.csv"), frames, cameras, names)?;
    let res_path = resdir.join("labels.csv");
    let result = read_labels(&res_path, frames, cameras, names)?;
    fn count<T>(l: &[Vec<Vec<T>>]) -> usize {
        l.iter().flatten().map(Vec::len).sum()
    }
    let (n_result, n_truth) = (count(&result), count(&truth));
    for (f, (tc, rc)) in truth.iter().zip(&result).enumerate() {
        for (c, (t, r)) in tc.iter().zip(rc).enumerate() {
            if t.len() != r.len() || n_result != n_truth {
                return Err(Error::invalid(
                    &res_path,
                    "detection",
                    format!(
                        "labels {n_result} detections, the truth {n_truth} (frame {f}, camera {c}: {} against {})",
                        r.len(),
                        t.len()
                    ),
                ));
            }
        }
    }
    let (mut right, mut markers, mut recalled, mut fas, mut rejected) = (0usize, 0usize, 0usize, 0usize, 0usize);
    let mut bad_frames = vec![false; frames];
    // Per (camera, true marker): frame of the last swap, to count runs.
    let mut last_swap: HashMap<(usize, usize), usize> = HashMap::new();
    let mut swaps = 0;
    for (f, (tc, rc)) in truth.iter().zip(&result).enumerate() {
        for (c, (td, rd)) in tc.iter().zip(rc).enumerate() {
            for (t, r) in td.iter().zip(rd) {
                let ok = match t {
                    Label::FalseAlarm => {
                        fas += 1;
                        let ok = r.is_none();
                        rejected += ok as usize;
                        ok
                    }
                    Label::Markers(ms) => {
                        markers += 1;
                        let ok = r.is_some_and(|r| ms.contains(&r));
                        recalled += ok as usize;
                        if !ok && r.is_some() {
                            for &m in ms {
                                let key = (c, m);
                                if last_swap.get(&key).is_none_or(|&l| l + 1 < f) {
                                    swaps += 1;
                                }
                                last_swap.insert(key, f);
                            }
                        }
                        ok
                    }
                };
                right += ok as usize;
                if !ok {
                    bad_frames[f] = true;
                }
            }
        }
    }
    let share = |a: usize, b: usize| if b == 0 { 1.0 } else { a as f64 / b as f64 };

    // Poses and 3D markers.
    let (_, truth_pose) = read_frame_table(&seqdir.join("truth/pose.csv"))?;
    let (_, res_pose) = read_frame_table(&resdir.join("pose.csv"))?;
    if res_pose.len() != frames || truth_pose.len() != frames {
        return Err(Error::invalid(
            &resdir.join("pose.csv"),
            "frame",
            format!("{} rows, the sequence has {frames} frames", res_pose.len()),
        ));
    }
    let s = &seq.subject;
    let mut data = s.data();
    let (mut se_m, mut n_m, mut se_j, mut n_j) = (0.0, 0usize, 0.0, 0usize);
    for (tq, rq) in truth_pose.iter().zip(&res_pose) {
        if rq.iter().any(|v| !v.is_finite()) || rq.len() != s.nq || tq.len() != s.nq {
            continue;
        }
        s.set_pose(&mut data, tq);
        let tm = s.markers(&data);
        s.set_pose(&mut data, rq);
        for (a, b) in tm.iter().zip(s.markers(&data)) {
            se_m += (a - b).norm_squared();
            n_m += 1;
        }
        for j in &s.joints {
            se_j += (tq[j.qpos] - rq[j.qpos]).powi(2);
            n_j += 1;
        }
    }
    let rmse = |se: f64, n: usize| if n == 0 { f64::NAN } else { (se / n as f64).sqrt() };
    let summary = Summary::load(&resdir.join("summary.json")).ok();
    let ms = summary.map_or(f64::NAN, |s| s.ms_per_frame);
    Ok(Score {
        detection_accuracy: share(right, markers + fas),
        frame_accuracy: share(bad_frames.iter().filter(|b| !**b).count(), frames),
        marker_recall: share(recalled, markers),
        false_alarm_rejection: share(rejected, fas),
        label_swaps: swaps,
        marker_rmse_mm: 1e3 * rmse(se_m, n_m),
        joint_rmse_deg: rmse(se_j, n_j).to_degrees(),
        frames,
        ms_per_frame: ms,
        realtime_factor: 1e3 / seq.meta.fps / ms,
    })
}
