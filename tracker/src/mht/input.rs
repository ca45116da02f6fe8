//! Detection bookkeeping: what the tracker was given and what it used. Non-finite and
//! off-image detections are left out (with a warning; they are labelled false alarms) and the
//! camera list is padded or trimmed to the rig; per frame and camera the log keeps which input
//! detection each used one was, so labels map back to the input, and the used detections
//! themselves, for relabelling the chosen path later.
use crate::association::CameraAssociation;
use nalgebra::Point2;
use trellis_model::rig::Rig;

/// Every frame's detections as the tracker used them, and the map back to the input.
#[derive(Clone, Debug, Default)]
pub(super) struct InputLog {
    /// The frame number of the first frame held (earlier ones were dropped, decided).
    first: usize,
    /// Per frame and camera, the input index of each detection the tracker used.
    used: Vec<Vec<Vec<usize>>>,
    /// Per frame and camera, the number of input detections.
    counts: Vec<Vec<usize>>,
    /// The used detections of every frame recorded with [`InputLog::keep`].
    frames: Vec<Vec<Vec<Point2<f64>>>>,
    /// The first [`MAX_WARNINGS`] warnings' texts.
    warnings: Vec<String>,
    /// Warnings given, including those whose text was not kept.
    warned: usize,
}

/// Warnings whose text is kept (the rest are counted): a camera that sends junk every frame
/// of an hour-long capture must not fill the memory with messages.
pub(super) const MAX_WARNINGS: usize = 100;

impl InputLog {
    /// The usable detections of the next frame (one list per camera of `rig`); records the
    /// index map and warns about what was left out.
    pub(super) fn sanitise(&mut self, rig: &Rig, frame: &[Vec<Point2<f64>>]) -> Vec<Vec<Point2<f64>>> {
        let k = self.first + self.used.len();
        let n = rig.cameras.len();
        if frame.len() != n {
            self.warn(format!(
                "frame {k}: {} camera lists for a rig of {n}; missing cameras treated as empty",
                frame.len()
            ));
        }
        let mut used = Vec::with_capacity(n);
        let mut counts = Vec::with_capacity(n);
        let mut out = Vec::with_capacity(n);
        for (c, cam) in rig.cameras.iter().enumerate() {
            let dets = frame.get(c).map(Vec::as_slice).unwrap_or(&[]);
            let idx: Vec<usize> = (0..dets.len())
                .filter(|&i| dets[i].x.is_finite() && dets[i].y.is_finite() && cam.in_image(&dets[i]))
                .collect();
            if idx.len() != dets.len() {
                self.warn(format!(
                    "frame {k}, camera {c}: ignored {} non-finite or off-image detections",
                    dets.len() - idx.len()
                ));
            }
            out.push(idx.iter().map(|&i| dets[i]).collect());
            counts.push(dets.len());
            used.push(idx);
        }
        self.used.push(used);
        self.counts.push(counts);
        out
    }

    /// Keeps the sanitised detections of the latest frame.
    pub(super) fn keep(&mut self, frame: Vec<Vec<Point2<f64>>>) {
        self.frames.push(frame);
    }

    /// The sanitised detections of frame `k`.
    pub(super) fn frame(&self, k: usize) -> &[Vec<Point2<f64>>] {
        &self.frames[k - self.first]
    }

    /// Drops what was kept of the frames before `k` (decided and written).
    pub(super) fn drop_before(&mut self, k: usize) {
        let n = k.saturating_sub(self.first).min(self.used.len());
        self.used.drain(..n);
        self.counts.drain(..n);
        self.frames.drain(..n.min(self.frames.len()));
        self.first += n;
    }

    /// Labels of an association of frame `k`, as input detection → marker per camera.
    pub(super) fn labels_of(&self, assoc: &[CameraAssociation], k: usize) -> Vec<Vec<Option<usize>>> {
        assoc
            .iter()
            .enumerate()
            .map(|(c, a)| {
                let k = k - self.first;
                let mut l = vec![None; self.counts[k][c]];
                for (m, d) in a.iter().enumerate() {
                    if let Some(q) = d {
                        l[self.used[k][c][*q]] = Some(m);
                    }
                }
                l
            })
            .collect()
    }

    fn warn(&mut self, text: String) {
        if self.warnings.len() < MAX_WARNINGS {
            self.warnings.push(text);
        }
        self.warned += 1;
    }

    /// Warnings about the input so far (the first [`MAX_WARNINGS`]).
    pub(super) fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// How many warnings were given.
    pub(super) fn warned(&self) -> usize {
        self.warned
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mht::testutil::rig;

    /// NaN and off-image detections are left out with a warning, a missing camera is empty,
    /// and labels land on the input indices (the left-out ones are false alarms).
    #[test]
    fn left_out_detections_are_false_alarms_at_their_input_index() {
        let mut log = InputLog::default();
        let p = |x, y| Point2::new(x, y);
        let frame = vec![vec![p(10.0, 10.0), p(f64::NAN, 3.0), p(-5.0, 20.0), p(600.0, 400.0)]];
        let used = log.sanitise(&rig(), &frame);
        assert_eq!(used, vec![vec![p(10.0, 10.0), p(600.0, 400.0)], vec![]]);
        assert_eq!(log.warnings().len(), 2, "{:?}", log.warnings());
        log.keep(used);
        // Marker 2 took used detection 1 (input 3), marker 0 used detection 0 (input 0).
        let labels = log.labels_of(&[vec![Some(0), None, Some(1)], vec![None; 3]], 0);
        assert_eq!(labels, vec![vec![Some(0), None, None, Some(2)], vec![]]);
        assert_eq!(log.frame(0)[0].len(), 2);
        // A clean frame of the right shape warns of nothing more.
        log.sanitise(&rig(), &[vec![p(1.0, 1.0)], vec![]]);
        assert_eq!(log.warnings().len(), 2);
    }
}
