//! Scoring a result folder against a sequence's truth (docs/bench.md, Metrics): label accuracy over all
//! detections (false alarms included; a merged blob is right if labelled with any marker in
//! it), marker recall, false-alarm rejection, frame accuracy, label swaps, accuracy over time
//! ([`crate::windows`]: time to lock on, longest wrong spell), 3D marker and joint angle RMSE,
//! and speed. Everything is read through the model's readers.
use crate::windows;
use nalgebra::Point3;
use serde::Serialize;
use std::collections::HashMap;
use std::path::Path;
use trellis_model::error::{Error, Result};
use trellis_model::result::{read_labels, read_poses, Summary};
use trellis_model::truth::{Label, Labels};
use trellis_model::ObservedSequence;

/// The scores of one run; shares are fractions in [0, 1]. The accuracy-over-time and true
/// marker fields are the bench's (runs.csv, summaries) and are left out of the JSON of
/// `trellis score --json`, whose keys stay as they were.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct Score {
    pub detection_accuracy: f64,
    pub frame_accuracy: f64,
    pub marker_recall: f64,
    pub false_alarm_rejection: f64,
    /// Runs of consecutive frames in which a marker's detection (in one camera) carries
    /// another marker's label, counted once per run.
    pub label_swaps: usize,
    /// The pose error in marker space: the observed (nominal) subject's markers at the true
    /// pose against the same at the solved pose, over the frames with a solved pose.
    pub marker_rmse_mm: f64,
    pub joint_rmse_deg: f64,
    pub frames: usize,
    /// Start (s) of the first 0.5 s window at ≥ 95% detection accuracy; `None` if no window
    /// reaches it ([`windows::lock_s`]).
    #[serde(skip_serializing, default)]
    pub lock_s: Option<f64>,
    /// Longest spell (s) of consecutive windows below 90%, from lock-on on
    /// ([`windows::longest_wrong_s`]).
    #[serde(skip_serializing, default)]
    pub longest_wrong_s: f64,
    /// 3D marker RMSE (mm) of the solved markers against the true ones (`truth/markers.csv`,
    /// the simulated subject's, so model mismatch counts), over the markers some camera saw in
    /// that frame, in frames with a solved pose; NaN when there are none.
    #[serde(skip_serializing, default)]
    pub rmse_seen_mm: f64,
    /// The same over every marker.
    #[serde(skip_serializing, default)]
    pub rmse_all_mm: f64,
    pub ms_per_frame: f64,
    pub realtime_factor: f64,
}

/// Per frame: detections labelled right and detections, over all cameras.
pub fn frame_counts(truth: &Labels<Label>, result: &Labels<Option<usize>>) -> (Vec<usize>, Vec<usize>) {
    truth
        .iter()
        .zip(result)
        .map(|(tc, rc)| {
            let pairs = tc.iter().zip(rc).flat_map(|(td, rd)| td.iter().zip(rd));
            pairs.fold((0, 0), |(r, n), (t, l)| (r + usize::from(is_right(t, *l)), n + 1))
        })
        .unzip()
}

/// Whether a detection made by `t` is right to carry `label`.
fn is_right(t: &Label, label: Option<usize>) -> bool {
    match t {
        Label::FalseAlarm => label.is_none(),
        Label::Markers(ms) => label.is_some_and(|r| ms.contains(&r)),
    }
}

/// Per frame, per marker: whether some camera's truth label contains it.
pub fn seen_markers(truth: &Labels<Label>, markers: usize) -> Vec<Vec<bool>> {
    truth
        .iter()
        .map(|cams| {
            let mut seen = vec![false; markers];
            for l in cams.iter().flatten() {
                if let Label::Markers(ms) = l {
                    ms.iter().filter(|&&m| m < markers).for_each(|&m| seen[m] = true);
                }
            }
            seen
        })
        .collect()
}

/// RMSE (in the points' unit) of `solved` against `truth` over the seen markers and over all
/// markers, skipping frames without a solution; NaN where nothing is counted.
pub fn marker_rmse(truth: &[Vec<Point3<f64>>], solved: &[Option<Vec<Point3<f64>>>], seen: &[Vec<bool>]) -> (f64, f64) {
    let (mut se_seen, mut n_seen, mut se_all, mut n_all) = (0.0, 0usize, 0.0, 0usize);
    for ((t, s), v) in truth.iter().zip(solved).zip(seen) {
        let Some(s) = s else { continue };
        for ((a, b), &vis) in t.iter().zip(s).zip(v) {
            let e = (a - b).norm_squared();
            se_all += e;
            n_all += 1;
            if vis {
                se_seen += e;
                n_seen += 1;
            }
        }
    }
    (rmse(se_seen, n_seen), rmse(se_all, n_all))
}

fn rmse(se: f64, n: usize) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        (se / n as f64).sqrt()
    }
}

/// Scores `resdir` against the truth of `seqdir`.
pub fn score(resdir: &Path, seqdir: &Path) -> Result<Score> {
    let seq = ObservedSequence::load(seqdir)?;
    let names = &seq.meta.markers;
    let frames = seq.meta.frames;
    let cameras = seq.meta.cameras.len();
    let truth_all = seq.load_truth(seqdir)?;
    let truth = &truth_all.labels;
    let res_path = resdir.join("labels.csv");
    let result = read_labels(&res_path, frames, cameras, names)?;
    fn count<T>(l: &[Vec<Vec<T>>]) -> usize {
        l.iter().flatten().map(Vec::len).sum()
    }
    let (n_result, n_truth) = (count(&result), count(truth));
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
    let (mut markers, mut recalled, mut fas, mut rejected) = (0usize, 0usize, 0usize, 0usize);
    // Per (camera, true marker): frame of the last swap, to count runs.
    let mut last_swap: HashMap<(usize, usize), usize> = HashMap::new();
    let mut swaps = 0;
    for (f, (tc, rc)) in truth.iter().zip(&result).enumerate() {
        for (c, (td, rd)) in tc.iter().zip(rc).enumerate() {
            for (t, r) in td.iter().zip(rd) {
                let ok = is_right(t, *r);
                match t {
                    Label::FalseAlarm => {
                        fas += 1;
                        rejected += ok as usize;
                    }
                    Label::Markers(ms) => {
                        markers += 1;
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
                    }
                }
            }
        }
    }
    let (right, total) = frame_counts(truth, &result);
    let share = |a: usize, b: usize| if b == 0 { 1.0 } else { a as f64 / b as f64 };
    let good_frames = right.iter().zip(&total).filter(|(r, t)| r == t).count();
    let win = windows::windows(&right, &total, seq.meta.fps);

    // Poses and 3D markers.
    let s = &seq.subject;
    let res_pose = read_poses(&resdir.join("pose.csv"), s.nq)?;
    if res_pose.len() != frames {
        return Err(Error::invalid(
            &resdir.join("pose.csv"),
            "frame",
            format!("{} rows, the sequence has {frames} frames", res_pose.len()),
        ));
    }
    let mut data = s.data();
    let (mut se_m, mut n_m, mut se_j, mut n_j) = (0.0, 0usize, 0.0, 0usize);
    let mut solved = Vec::with_capacity(frames);
    for (tq, rq) in truth_all.poses.iter().zip(&res_pose) {
        let Some(rq) = rq.as_ref().filter(|_| tq.len() == s.nq) else {
            solved.push(None);
            continue;
        };
        s.set_pose(&mut data, tq);
        let tm = s.markers(&data);
        s.set_pose(&mut data, rq);
        let rm = s.markers(&data);
        for (a, b) in tm.iter().zip(&rm) {
            se_m += (a - b).norm_squared();
            n_m += 1;
        }
        for j in &s.joints {
            se_j += (tq[j.qpos] - rq[j.qpos]).powi(2);
            n_j += 1;
        }
        solved.push(Some(rm));
    }
    let (rmse_seen, rmse_all) = marker_rmse(&truth_all.markers, &solved, &seen_markers(truth, names.len()));
    let summary = Summary::load(&resdir.join("summary.json")).ok();
    let ms = summary.map_or(f64::NAN, |s| s.ms_per_frame);
    Ok(Score {
        detection_accuracy: share(right.iter().sum(), total.iter().sum()),
        frame_accuracy: share(good_frames, frames),
        marker_recall: share(recalled, markers),
        false_alarm_rejection: share(rejected, fas),
        label_swaps: swaps,
        marker_rmse_mm: 1e3 * rmse(se_m, n_m),
        joint_rmse_deg: rmse(se_j, n_j).to_degrees(),
        frames,
        lock_s: windows::lock_s(&win),
        longest_wrong_s: windows::longest_wrong_s(&win),
        rmse_seen_mm: 1e3 * rmse_seen,
        rmse_all_mm: 1e3 * rmse_all,
        ms_per_frame: ms,
        realtime_factor: 1e3 / seq.meta.fps / ms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One camera at 10 fps, 4 markers each frame plus one false alarm; `wrong[f]` of the
    /// five detections of frame f carry a wrong label (the first ones).
    fn labels(wrong: &[usize]) -> (Labels<Label>, Labels<Option<usize>>) {
        let mut truth = Vec::new();
        let mut result = Vec::new();
        for &w in wrong {
            let mut t: Vec<Label> = (0..4).map(|m| Label::Markers(vec![m])).collect();
            t.push(Label::FalseAlarm);
            let r: Vec<Option<usize>> = (0..5)
                .map(|d| match (d < w, d) {
                    (false, 4) => None,
                    (false, d) => Some(d),
                    (true, 4) => Some(0),
                    (true, d) => Some((d + 1) % 4),
                })
                .collect();
            truth.push(vec![t]);
            result.push(vec![r]);
        }
        (truth, result)
    }

    #[test]
    fn lock_and_wrong_spell_from_labels() {
        // Windows of 5 frames × 5 detections = 25: 0 s all wrong in frames 0–4 (accuracy 0),
        // 0.5 s one wrong label (24/25 = 0.96: lock-on), 1.0 s and 1.5 s three wrong per
        // frame (10/25 = 0.4), 2.0 s right, 2.5 s one frame with 3 wrong (22/25 = 0.88).
        let mut wrong = vec![5; 5];
        wrong.extend([1, 0, 0, 0, 0]);
        wrong.extend([3; 10]);
        wrong.extend([0; 5]);
        wrong.extend([3, 0, 0, 0, 0]);
        let (truth, result) = labels(&wrong);
        let (right, total) = frame_counts(&truth, &result);
        assert_eq!(total, vec![5; 30]);
        assert_eq!(right[0], 0);
        assert_eq!(right[5], 4);
        let w = windows::windows(&right, &total, 10.0);
        let acc: Vec<f64> = w.iter().map(|w| w.accuracy).collect();
        assert_eq!(acc, vec![0.0, 0.96, 0.4, 0.4, 1.0, 0.88]);
        assert_eq!(windows::lock_s(&w), Some(0.5));
        assert!((windows::longest_wrong_s(&w) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn merged_blobs_and_false_alarms_count_as_in_the_share() {
        let truth = vec![vec![vec![Label::Markers(vec![0, 1]), Label::FalseAlarm]]];
        let result = vec![vec![vec![Some(1), Some(2)]]];
        assert_eq!(frame_counts(&truth, &result), (vec![1], vec![2]));
        let seen = seen_markers(&truth, 3);
        assert_eq!(seen, vec![vec![true, true, false]]);
    }

    #[test]
    fn rmse_over_seen_and_all_markers_by_hand() {
        let p = |x: f64, y: f64, z: f64| Point3::new(x, y, z);
        // Frame 0: errors 3, 4 (seen) and 12 (unseen); frame 1 has no solution; frame 2:
        // error 0 (seen) and 5 (unseen).
        let truth = vec![
            vec![p(0.0, 0.0, 0.0), p(1.0, 0.0, 0.0), p(0.0, 0.0, 0.0)],
            vec![p(9.0, 9.0, 9.0); 3],
            vec![p(1.0, 1.0, 1.0), p(0.0, 0.0, 0.0), p(0.0, 0.0, 0.0)],
        ];
        let solved = vec![
            Some(vec![p(3.0, 0.0, 0.0), p(1.0, 4.0, 0.0), p(0.0, 0.0, 12.0)]),
            None,
            Some(vec![p(1.0, 1.0, 1.0), p(3.0, 4.0, 0.0), p(0.0, 0.0, 0.0)]),
        ];
        let seen = vec![vec![true, true, false], vec![true; 3], vec![true, false, false]];
        let (s, a) = marker_rmse(&truth, &solved, &seen);
        // Seen: (9 + 16 + 0) / 3; all: (9 + 16 + 144 + 0 + 25 + 0) / 6.
        assert!((s - (25.0f64 / 3.0).sqrt()).abs() < 1e-12, "{s}");
        assert!((a - (194.0f64 / 6.0).sqrt()).abs() < 1e-12, "{a}");
        let (s, a) = marker_rmse(&truth[1..2], &solved[1..2], &seen[1..2]);
        assert!(s.is_nan() && a.is_nan());
    }
}
