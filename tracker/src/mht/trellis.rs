//! The trellis of hypothesis paths: per frame, the retained nodes, each with a back-pointer
//! into the previous frame's list. The best path is the best (first) node of the last frame
//! followed back through its parents; it may revise earlier frames, which is the paper's
//! point. The fixed-lag output commits frame k − L of the best path as frame k arrives.
//! Generic over the node ([`Linked`]) so the tracker's own nodes and the public
//! [`Hypothesis`] view (the demo's figures) walk their paths the same way.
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
    frames: Vec<Vec<N>>,
}

impl<N> Default for Trellis<N> {
    fn default() -> Self {
        Trellis { frames: Vec::new() }
    }
}

impl<N> Trellis<N> {
    /// A trellis of the given frames (each best first).
    pub fn from_frames(frames: Vec<Vec<N>>) -> Trellis<N> {
        Trellis { frames }
    }

    /// Appends the next frame's nodes (best first).
    pub fn push(&mut self, nodes: Vec<N>) {
        self.frames.push(nodes);
    }

    /// Frames so far.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether no frame has arrived yet.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Every frame's nodes.
    pub fn frames(&self) -> &[Vec<N>] {
        &self.frames
    }

    /// The nodes of frame `k` (empty beyond the last frame).
    pub fn frame(&self, k: usize) -> &[N] {
        self.frames.get(k).map_or(&[], Vec::as_slice)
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
            frames: (self.frames.iter().enumerate())
                .map(|(k, nodes)| nodes.iter().map(|n| f(k, n)).collect())
                .collect(),
        }
    }

    /// The frame committed by the fixed-lag output with lag `lag` now that the latest frame
    /// has arrived: k − L, once there are more than L frames.
    pub fn committed_frame(&self, lag: usize) -> Option<usize> {
        self.frames.len().checked_sub(1 + lag)
    }
}

impl<N: Linked> Trellis<N> {
    /// The node index, for each frame from `first` to the last, of the current best path:
    /// the best node of the last frame followed back through its parents (a missing parent
    /// or an index past a frame's list stands for that frame's best or last node). Walks
    /// only the frames from the last back to `first`.
    pub fn best_path_from(&self, first: usize) -> Vec<usize> {
        let n = self.frames.len();
        let mut out = vec![0; n.saturating_sub(first)];
        let mut idx = 0;
        for k in (first..n).rev() {
            let nodes = &self.frames[k];
            let i = idx.min(nodes.len().saturating_sub(1));
            out[k - first] = i;
            idx = nodes.get(i).and_then(Linked::parent).unwrap_or(0);
        }
        out
    }

    /// The node index per frame of the current best path over the whole trellis.
    pub fn best_path_indices(&self) -> Vec<usize> {
        self.best_path_from(0)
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

    fn rng(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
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
}
