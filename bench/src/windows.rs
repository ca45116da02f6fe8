//! Accuracy over time: a run's detections cut into 0.5 s windows, so a score can say how soon
//! a tracker locks on and how long it stays wrong, which one sequence-wide share hides (a
//! tracker that is lost for 3 s of 20 still labels 85% of detections right).
//!
//! Window k holds the frames whose time f / fps lies in [0.5 k, 0.5 (k + 1)); the last window
//! may be shorter. A window's accuracy is the share of its detections (false alarms included)
//! that carry the right label; a window without detections counts as right (there was nothing
//! to label wrong), as the sequence-wide share does.

/// Window length (s).
pub const WINDOW_S: f64 = 0.5;
/// A window at or above this accuracy is locked on.
pub const LOCK_ACCURACY: f64 = 0.95;
/// A window below this accuracy is wrong.
pub const WRONG_ACCURACY: f64 = 0.90;

/// One window of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    /// Start time (s).
    pub start_s: f64,
    /// End time (s): the next window's start, or the sequence's end for the last one.
    pub end_s: f64,
    /// Share of the window's detections labelled right.
    pub accuracy: f64,
}

/// The window of frame `f` at `fps` (the small slack keeps f = 0.5 k · fps in window k
/// despite rounding, e.g. at 12.5 fps).
fn window_of(f: usize, fps: f64) -> usize {
    (f as f64 / fps / WINDOW_S + 1e-9).floor() as usize
}

/// Windows from per-frame counts: `right[f]` of `total[f]` detections labelled right.
pub fn windows(right: &[usize], total: &[usize], fps: f64) -> Vec<Window> {
    assert_eq!(right.len(), total.len(), "one count per frame");
    let frames = right.len();
    if frames == 0 || fps.is_nan() || fps <= 0.0 {
        return Vec::new();
    }
    let n = window_of(frames - 1, fps) + 1;
    let (mut r, mut t) = (vec![0usize; n], vec![0usize; n]);
    for f in 0..frames {
        let k = window_of(f, fps);
        r[k] += right[f];
        t[k] += total[f];
    }
    let end = frames as f64 / fps;
    (0..n)
        .map(|k| Window {
            start_s: k as f64 * WINDOW_S,
            end_s: ((k + 1) as f64 * WINDOW_S).min(end),
            accuracy: if t[k] == 0 { 1.0 } else { r[k] as f64 / t[k] as f64 },
        })
        .collect()
}

/// Time to lock on: the start of the first window at ≥ 95%, or `None` if none is.
pub fn lock_s(w: &[Window]) -> Option<f64> {
    w.iter().find(|w| w.accuracy >= LOCK_ACCURACY).map(|w| w.start_s)
}

/// The longest wrong spell (s): the longest run of consecutive windows below 90%, counted
/// from the lock-on window on, so that a slow start shows in [`lock_s`] and not twice; a run
/// that never locks on is counted over the whole sequence. A spell lasts from its first
/// window's start to its last window's end (the last window of a sequence may be short).
pub fn longest_wrong_s(w: &[Window]) -> f64 {
    let from = w.iter().position(|w| w.accuracy >= LOCK_ACCURACY).unwrap_or(0);
    let (mut best, mut start): (f64, Option<f64>) = (0.0, None);
    for x in &w[from..] {
        if x.accuracy < WRONG_ACCURACY {
            let s = *start.get_or_insert(x.start_s);
            best = best.max(x.end_s - s);
        } else {
            start = None;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Per-frame counts at 10 fps (5 frames per window) giving each window `right` of 20
    /// detections right (4 per frame).
    fn counts(per_window: &[usize], frames: usize) -> (Vec<usize>, Vec<usize>) {
        let mut right = Vec::new();
        for f in 0..frames {
            let r = per_window[f / 5];
            // Spread the window's right labels over its frames.
            let base = r / 5 + usize::from(f % 5 < r % 5);
            right.push(base);
        }
        (right, vec![4; frames])
    }

    #[test]
    fn windows_cut_time_not_frames() {
        // 12.5 fps: windows of 6.25 frames hold 7, 6, 6, 7 frames (frame 25 is t = 2.0 s).
        let w = windows(&[1; 26], &[1; 26], 12.5);
        assert_eq!(w.len(), 5);
        assert_eq!(w[4].start_s, 2.0);
        assert!((w[4].end_s - 26.0 / 12.5).abs() < 1e-12);
        assert!(w.iter().all(|w| w.accuracy == 1.0));
        // A window without detections counts as right.
        let w = windows(&[0, 0], &[0, 0], 10.0);
        assert_eq!(w[0].accuracy, 1.0);
    }

    #[test]
    fn lock_and_wrong_spells_in_closed_form() {
        // Windows: 10/20 = 0.50, 18/20 = 0.90, 19/20 = 0.95 (lock at 1.0 s), 17/20 = 0.85,
        // 16/20 = 0.80, 20/20, 15/20 = 0.75, 20/20; the last window holds 3 frames.
        let per = [10, 18, 19, 17, 16, 20, 15, 12];
        let (mut right, mut total) = counts(&per, 38);
        // The short last window: 3 frames, 12 detections, all right.
        for f in 35..38 {
            right[f] = 4;
            total[f] = 4;
        }
        let w = windows(&right, &total, 10.0);
        let acc: Vec<f64> = w.iter().map(|w| w.accuracy).collect();
        assert_eq!(acc, vec![0.5, 0.9, 0.95, 0.85, 0.8, 1.0, 0.75, 1.0]);
        assert_eq!(w[7].end_s, 3.8);
        assert_eq!(lock_s(&w), Some(1.0));
        // After lock-on: windows 3–4 (1.5 s to 2.5 s) and window 6; window 0 is before it.
        assert!((longest_wrong_s(&w) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn never_locking_counts_the_whole_sequence() {
        // Every window at 0.90: never locked, never wrong.
        let (r, t) = counts(&[18; 4], 20);
        let w = windows(&r, &t, 10.0);
        assert_eq!(lock_s(&w), None);
        assert_eq!(longest_wrong_s(&w), 0.0);
        // Every window at 0.5, the last one short (2 frames): wrong throughout, 1.7 s.
        let (r, t) = counts(&[10; 4], 17);
        let w = windows(&r, &t, 10.0);
        assert_eq!(lock_s(&w), None);
        assert!((longest_wrong_s(&w) - 1.7).abs() < 1e-12);
        // Locked from the start, then a wrong spell running to the end.
        let (r, t) = counts(&[20, 20, 10, 10], 20);
        let w = windows(&r, &t, 10.0);
        assert_eq!(lock_s(&w), Some(0.0));
        assert!((longest_wrong_s(&w) - 1.0).abs() < 1e-12);
    }
}
