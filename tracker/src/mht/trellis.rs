//! The trellis of hypothesis paths: per frame, the retained nodes, each with a back-pointer
//! into the previous frame's list. The best path is the best (first) node of the last frame
//! followed back through its parents; it may revise earlier frames, which is the paper's
//! point. The fixed-lag output commits frame k − L of the best path as frame k arrives.
//! Generic over the node ([`Linked`]) so the tracker's own nodes and the public
//! [`Hypothesis`] view (the demo's figures) walk their paths the same way.
//!
//! Frames before [`Trellis::first`] may have been dropped (the tracker's fixed window, see
//! `Tracker::with_window`): every path through the retained frames has met by then
//! ([`Trellis::coalesced`]), so what was dropped is decided. Frame numbers stay absolute.
use crate::association::CameraAssociation;
use nalgebra::DMatrix;

/// A node of a trellis: it knows its parent's index in the previous frame's list.
pub trait Linked {
    /// Index of the node it extends in the previous frame's list (`None`: a path's first
    /// frame, where the best node of the previous frame stands in).
    fn parent(&self) -> Option<usize>;
}

/// Nodes per frame, best first, with back-pointers into the previous frame.
#[derive(Clone, Debug)]
pub struct Trellis<N> {
    /// The frame number of `frames[0]` (frames before it were dropped).
    first: usize,
    frames: Vec<Vec<N>>,
}

impl<N> Default for Trellis<N> {
    fn default() -> Self {
        Trellis {
            first: 0,
            frames: Default::default(),
        }
    }
}

impl<N> Trellis<N> {
    /// A trellis of the given frames (each best first).
    pub fn from_frames(frames: Vec<Vec<N>>) -> Trellis<N> {
        Trellis { first: 0, frames }
    }

    /// The first frame still held (0 unless frames were dropped).
    pub fn first(&self) -> usize {
        self.first
    }

    /// Drops the frames before `k` (they must be decided).
    pub(crate) fn drop_before(&mut self, k: usize) {
        let n = k.saturating_sub(self.first).min(self.frames.len());
        self.frames.drain(..n);
        self.first += n;
    }

    /// Appends the next frame's nodes (best first).
    pub fn push(&mut self, nodes: Vec<N>) {
        self.frames.push(nodes);
    }

    /// Frames so far (dropped ones included).
    pub fn len(&self) -> usize {
        self.first + self.frames.len()
    }

    /// Whether no frame has arrived yet.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Every held frame's nodes, from frame [`Trellis::first`] on.
    pub fn frames(&self) -> &[Vec<N>] {
        &self.frames
    }

    /// The nodes of frame `k` (empty beyond the last frame, and before the first held).
    pub fn frame(&self, k: usize) -> &[N] {
        k.checked_sub(self.first)
            .and_then(|i| self.frames.get(i))
            .map_or(&[], Vec::as_slice)
    }

    /// The latest frame's nodes (empty before the first frame).
    pub fn last(&self) -> &[N] {
        self.frames.last().map_or(&[], Vec::as_slice)
    }

    pub(crate) fn last_mut(&mut self) -> Option<&mut Vec<N>> {
        self.frames.last_mut()
    }

    /// The same trellis with every node mapped by `f(frame, node)`.
    pub fn map<M>(&self, mut f: impl FnMut(usize, &N) -> M) -> Trellis<M> {
        Trellis {
            first: self.first,
            frames: (self.frames.iter().enumerate())
                .map(|(i, nodes)| nodes.iter().map(|n| f(self.first + i, n)).collect())
                .collect(),
        }
    }

    /// The frame committed by the fixed-lag output with lag `lag` now that the latest frame
    /// has arrived: k − L, once there are more than L frames.
    pub fn committed_frame(&self, lag: usize) -> Option<usize> {
        self.len().checked_sub(1 + lag)
    }
}

impl<N: Linked> Trellis<N> {
    /// The node index, for each frame from `first` to the last, of the current best path:
    /// the best node of the last frame followed back through its parents (a missing parent
    /// or an index past a frame's list stands for that frame's best or last node). Walks
    /// only the frames from the last back to `first`.
    /// Panics if `first` was dropped.
    pub fn best_path_from(&self, first: usize) -> Vec<usize> {
        match self.len().checked_sub(1) {
            Some(last) if first <= last => self.path_to(last, 0, first),
            _ => Vec::new(),
        }
    }

    /// The node index, for each frame from `first` to `k`, of the path that ends at node
    /// `node` of frame `k` (the same fallbacks as [`Trellis::best_path_from`]).
    pub fn path_to(&self, k: usize, node: usize, first: usize) -> Vec<usize> {
        assert!(first >= self.first, "frame {first} was dropped");
        let mut out = vec![0; (k + 1).saturating_sub(first)];
        let mut idx = node;
        for f in (first..=k).rev() {
            let nodes = self.frame(f);
            let i = idx.min(nodes.len().saturating_sub(1));
            out[f - first] = i;
            idx = nodes.get(i).and_then(Linked::parent).unwrap_or(0);
        }
        out
    }

    /// The node index per frame of the current best path over the whole trellis (only while
    /// nothing was dropped: index `k` is frame `k`).
    pub fn best_path_indices(&self) -> Vec<usize> {
        self.best_path_from(0)
    }

    /// The latest frame where every node of the last frame has the same ancestor (among the
    /// held frames), and that ancestor's index: every later node descends from the current
    /// ones, so the path up to there is decided. `None` before the paths meet.
    pub fn coalesced(&self) -> Option<(usize, usize)> {
        let last = self.len().checked_sub(1)?;
        let mut set: Vec<usize> = (0..self.last().len().max(1)).collect();
        for f in (self.first..=last).rev() {
            let nodes = self.frame(f);
            let at: Vec<usize> = set.iter().map(|&i| i.min(nodes.len().saturating_sub(1))).collect();
            if at.iter().all(|&i| i == at[0]) {
                return Some((f, at[0]));
            }
            set = at
                .iter()
                .map(|&i| nodes.get(i).and_then(Linked::parent).unwrap_or(0))
                .collect();
            set.sort_unstable();
            set.dedup();
        }
        None
    }

    /// Keeps, of the last frame's nodes, those whose path passes through node `node` of frame
    /// `k` (N-scan pruning: what forces a decision when the paths have not met in the window).
    /// The best node always does when `node` is on the best path.
    pub(crate) fn keep_descendants_of(&mut self, k: usize, node: usize) {
        let Some(last) = self.len().checked_sub(1) else { return };
        let n = self.last().len();
        let keep: Vec<bool> = (0..n).map(|i| self.path_to(last, i, k)[0] == node).collect();
        if let Some(nodes) = self.frames.last_mut() {
            let mut it = keep.iter();
            nodes.retain(|_| *it.next().expect("one flag per node"));
        }
    }
}

/// The tracker's own node: one retained hypothesis of one frame.
#[derive(Clone, Debug)]
pub(crate) struct Node {
    pub parent: Option<usize>,
    /// Solved pose (`None` before the subject was found).
    pub qpos: Option<Vec<f64>>,
    /// Posterior information of the state (tangent space); kept for the latest frame only,
    /// and inverted to a covariance only when the node proposes (in parallel).
    pub info: Option<DMatrix<f64>>,
    /// Per camera, per marker: the detection (index among the sanitised ones) or `None`.
    pub assoc: Vec<CameraAssociation>,
    /// Path log-probability relative to the frame's best (0 for the best).
    pub log_prob: f64,
    /// Tangent velocity per frame along this path (`None` on a path's first frame, or where
    /// it was re-initialised).
    pub velocity: Option<Vec<f64>>,
    /// The pose predicted from the parent (`None` for a fresh start).
    pub predicted: Option<Vec<f64>>,
    /// Candidates with the same association that merged into this one: (parent, log_prob).
    pub merged: Vec<(Option<usize>, f64)>,
}

impl Linked for Node {
    fn parent(&self) -> Option<usize> {
        self.parent
    }
}

/// One retained hypothesis of one frame, for inspection (the demo's figures): the public
/// view of a node, its association turned into labels of the input detections.
#[derive(Clone, Debug)]
pub struct Hypothesis {
    /// Index of the hypothesis it extends in the previous frame's list.
    pub parent: Option<usize>,
    /// Solved pose (`None` before the subject was found).
    pub qpos: Option<Vec<f64>>,
    /// The pose predicted from the parent, before association (`None` for a fresh start).
    pub predicted: Option<Vec<f64>>,
    /// Per camera, per input detection: marker or `None` (false alarm).
    pub labels: Vec<Vec<Option<usize>>>,
    /// Path log-probability relative to the frame's best (0 for the best).
    pub log_prob: f64,
    /// Less likely candidates with the same association that merged into this one:
    /// (their parent, their log-probability on the same scale).
    pub merged: Vec<(Option<usize>, f64)>,
}

impl Linked for Hypothesis {
    fn parent(&self) -> Option<usize> {
        self.parent
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testrng::rng;

    /// A node of a hand-built trellis: its parent and its path score, the sum of the
    /// increments along its path (the tracker's scores are path scores too).
    #[derive(Clone, Debug)]
    struct Toy {
        parent: Option<usize>,
        score: f64,
    }

    impl Linked for Toy {
        fn parent(&self) -> Option<usize> {
            self.parent
        }
    }

    /// Random trellises, each frame sorted best first as the tracker keeps them: the best
    /// path equals the best complete path by brute force over every sequence of node indices
    /// (a sequence is a path when each node's parent is the previous index), and its tail
    /// from any frame is what `best_path_from` walks.
    #[test]
    fn best_path_is_the_best_complete_path_by_brute_force() {
        let mut r = rng(21);
        for _ in 0..200 {
            let frames = 1 + (r() * 5.0) as usize;
            let mut t: Trellis<Toy> = Trellis::default();
            for k in 0..frames {
                let n = 1 + (r() * 3.0) as usize;
                let prev: Vec<f64> = t.last().iter().map(|p| p.score).collect();
                let mut nodes: Vec<Toy> = (0..n)
                    .map(|_| {
                        let parent = (k > 0).then(|| (r() * prev.len() as f64) as usize);
                        let base = parent.map_or(0.0, |p| prev[p]);
                        Toy {
                            parent,
                            score: base - r() * 3.0,
                        }
                    })
                    .collect();
                nodes.sort_by(|a, b| b.score.total_cmp(&a.score));
                t.push(nodes);
            }
            // Brute force: every index sequence, kept if it is a path; the best ends highest.
            let sizes: Vec<usize> = t.frames().iter().map(Vec::len).collect();
            let mut best: Option<(f64, Vec<usize>)> = None;
            let mut idx = vec![0; frames];
            loop {
                let linked = (1..frames).all(|k| t.frame(k)[idx[k]].parent == Some(idx[k - 1]));
                let score = t.frame(frames - 1)[idx[frames - 1]].score;
                if linked && best.as_ref().is_none_or(|b| score > b.0) {
                    best = Some((score, idx.clone()));
                }
                // Next index sequence (odometer).
                let mut k = 0;
                while k < frames {
                    idx[k] += 1;
                    if idx[k] < sizes[k] {
                        break;
                    }
                    idx[k] = 0;
                    k += 1;
                }
                if k == frames {
                    break;
                }
            }
            let (_, expect) = best.expect("the best node of the last frame has a path");
            assert_eq!(t.best_path_indices(), expect);
            for first in 0..=frames {
                assert_eq!(t.best_path_from(first), expect[first..].to_vec());
            }
        }
    }

    /// A missing parent stands for the previous frame's best; an index past a frame's list
    /// for its last node; an empty frame (the tracker makes none) leads on to the previous
    /// frame's best.
    #[test]
    fn missing_parents_and_short_frames_fall_back_to_the_best() {
        let toy = |parent| Toy { parent, score: 0.0 };
        let t = Trellis::from_frames(vec![
            vec![toy(None), toy(None)],
            vec![toy(None), toy(Some(0))],
            vec![toy(Some(5))],
            vec![],
            vec![toy(Some(1))],
        ]);
        assert_eq!(t.best_path_indices(), vec![0, 1, 0, 0, 0]);
        assert!(Trellis::<Toy>::default().best_path_indices().is_empty());
    }

    /// The fixed-lag output commits frame k − L at frame k, nothing before frame L.
    #[test]
    fn the_committed_frame_lags_the_latest_by_l() {
        let mut t: Trellis<Toy> = Trellis::default();
        for k in 0..6usize {
            t.push(vec![Toy {
                parent: Some(0),
                score: 0.0,
            }]);
            assert_eq!(t.committed_frame(3), k.checked_sub(3), "frame {k}");
            assert_eq!(t.committed_frame(0), Some(k));
        }
        let m = t.map(|k, n| (k, n.parent));
        assert_eq!(m.frame(4), &[(4, Some(0))]);
        assert!(m.frame(9).is_empty());
    }

    /// `coalesced` is the latest frame where every last-frame node's path (walked by
    /// `path_to`) has the same node, by brute force; pruning keeps exactly the last-frame
    /// nodes whose path passes through the given node, in order; dropping frames keeps the
    /// frame numbers and the paths through the frames held.
    #[test]
    fn paths_meet_where_brute_force_says_and_pruning_keeps_the_descendants() {
        let mut r = rng(5);
        for _ in 0..300 {
            let frames = 1 + (r() * 6.0) as usize;
            let mut t: Trellis<Toy> = Trellis::default();
            for k in 0..frames {
                let n = 1 + (r() * 3.0) as usize;
                let prev = t.last().len();
                t.push(
                    (0..n)
                        .map(|_| Toy {
                            parent: (k > 0 && r() < 0.9).then(|| (r() * prev as f64) as usize),
                            score: 0.0,
                        })
                        .collect(),
                );
            }
            let last = frames - 1;
            let paths: Vec<Vec<usize>> = (0..t.last().len()).map(|i| t.path_to(last, i, 0)).collect();
            let brute = (0..frames)
                .rev()
                .find(|&f| paths.iter().all(|p| p[f] == paths[0][f]))
                .map(|f| (f, paths[0][f]));
            assert_eq!(t.coalesced(), brute);
            let f = (r() * frames as f64) as usize;
            let node = t.best_path_from(f)[0];
            let mut pruned = t.clone();
            pruned.keep_descendants_of(f, node);
            let kept: Vec<usize> = (0..paths.len()).filter(|&i| paths[i][f] == node).collect();
            assert!(kept.contains(&0), "the best node descends from the best path");
            assert_eq!(pruned.last().len(), kept.len());
            assert_eq!(pruned.coalesced().map(|c| c.0 >= f), Some(true));
            let mut dropped = t.clone();
            dropped.drop_before(f);
            assert_eq!((dropped.first(), dropped.len()), (f, frames));
            assert_eq!(dropped.best_path_from(f), t.best_path_from(f));
            assert!(dropped.frame(f.wrapping_sub(1)).is_empty());
            assert_eq!(dropped.committed_frame(0), Some(last));
        }
    }
}
