//! Tests of the k-best lists against full enumeration and a plain Murty.

use super::super::bench::{tracker_frame, SplitMix64};
use super::super::testutil::{
    assert_distinct, assert_k_best, assert_valid, block_tracker, enumerate_all, random_matrix, reference_k_best,
};
use super::*;

/// Against plain Murty (every subproblem solved from scratch) on matrices too large to
/// enumerate: dense and sparse rectangles, tracker-shaped N × (Q + N) matrices (one missed
/// column per marker, ∞ elsewhere, gates) and integer costs full of exact ties. Fails if a
/// child's bound overestimates, a pruned child was needed, a re-augmentation or the
/// tie-breaking goes wrong, or the list comes out in another order.
#[test]
fn matches_plain_murty_on_larger_and_tracker_shaped_matrices() {
    let mut rng = SplitMix64::new(16);
    let mut long_lists = 0;
    for i in 0..400 {
        let integer = i % 3 == 0;
        let costs = match i % 4 {
            0 => {
                let rows = 1 + rng.below(14);
                let (cols, p) = (rows + rng.below(8), [0.0, 0.0, 0.2, 0.5][rng.below(4)]);
                random_matrix(&mut rng, rows, cols, p, integer)
            }
            1 => {
                let (n, q, blocks) = (1 + rng.below(14), rng.below(18), 1 + rng.below(3));
                let p_gate = 0.3 + 0.6 * rng.next_f64();
                block_tracker(&mut rng, n, q, blocks, p_gate, integer)
            }
            2 => tracker_frame(2 + rng.below(16), rng.below(22), rng.next_u64()),
            _ => {
                let rows = 2 + rng.below(9);
                let cols = rows + rng.below(4);
                random_matrix(&mut rng, rows, cols, 0.1, true)
            }
        };
        let k = [1, 2, 4, 10, 25, 60][i % 6];
        let want = reference_k_best(&costs, k);
        let got = murty_k_best(&costs, k);
        assert_eq!(got, want, "case {i} ({}×{}, k={k})", costs.rows(), costs.cols());
        long_lists += usize::from(got.len() >= 25);
    }
    assert!(long_lists > 60, "too few long lists ({long_lists})");
}

#[test]
fn matches_full_enumeration_on_random_problems() {
    let mut rng = SplitMix64::new(11);
    let mut long_lists = 0;
    for i in 0..300 {
        let rows = rng.below(7);
        let cols = (rows + rng.below(10 - rows)).min(9);
        let costs = random_matrix(&mut rng, rows, cols, if i % 4 == 0 { 0.5 } else { 0.3 }, false);
        let all = enumerate_all(&costs);
        let k = [1, 2, 5, 17, 60, 1000][i % 6];
        let got = murty_k_best(&costs, k);
        assert_k_best(&got, &all, k, &format!("case {i} ({rows}×{cols}, k={k})"));
        assert_distinct(&got, "murty");
        got.iter().for_each(|a| assert_valid(&costs, a));
        long_lists += usize::from(got.len() >= 17);
    }
    assert!(long_lists > 60, "too few long lists ({long_lists})");
}

/// The thread's workspace, reused across matrices of changing shapes and densities,
/// against a fresh one per call. Fails if any buffer carries state from one run into the
/// next (marks not cleared, scratch sized for another shape, a stale loaded node).
#[test]
fn reused_workspace_gives_the_same_lists_as_fresh_ones() {
    let mut rng = SplitMix64::new(17);
    for i in 0..120 {
        let rows = 1 + rng.below(16);
        let cols = rows + rng.below(9);
        let costs = match i % 3 {
            0 => random_matrix(&mut rng, rows, cols, 0.0, false),
            1 => random_matrix(&mut rng, rows, cols, 0.4, i % 2 == 0),
            _ => tracker_frame(rows, cols - rows, rng.next_u64()),
        };
        let k = [1, 3, 25, 70][i % 4];
        let fresh = murty_k_best_in(&costs, k, &mut MurtyWorkspace::default());
        assert_eq!(murty_k_best(&costs, k), fresh, "case {i} ({rows}×{cols}, k={k})");
    }
}

#[test]
fn integer_ties_are_ranked_exactly_like_the_enumeration() {
    let mut rng = SplitMix64::new(12);
    for i in 0..250 {
        let rows = rng.below(7);
        let cols = (rows + rng.below(10 - rows)).min(9);
        let costs = random_matrix(&mut rng, rows, cols, 0.25, true);
        let all = enumerate_all(&costs);
        let k = [3, 10, 40, 200][i % 4];
        let got = murty_k_best(&costs, k);
        assert_eq!(got[..], all[..k.min(all.len())], "case {i}: {costs:?}");
    }
}

#[test]
fn asking_for_more_than_exist_returns_all_of_them() {
    let mut rng = SplitMix64::new(13);
    for (rows, cols) in [(3, 3), (4, 4), (3, 7), (5, 8), (6, 6), (2, 9)] {
        for integer in [false, true] {
            let costs = random_matrix(&mut rng, rows, cols, 0.35, integer);
            let all = enumerate_all(&costs);
            let got = murty_k_best(&costs, all.len() + 7);
            assert_eq!(got.len(), all.len(), "{rows}×{cols}");
            assert_k_best(&got, &all, usize::MAX, "all");
            assert_distinct(&got, "all");
        }
    }
}

#[test]
fn square_dense_problem_enumerates_every_permutation_in_order() {
    let mut rng = SplitMix64::new(14);
    let costs = random_matrix(&mut rng, 7, 7, 0.0, false);
    let all = enumerate_all(&costs);
    assert_eq!(all.len(), 5040);
    let got = murty_k_best(&costs, 10_000);
    assert_k_best(&got, &all, usize::MAX, "7×7");
    assert_distinct(&got, "7×7");
}

#[test]
fn longer_lists_are_prefixes_of_each_other() {
    let mut rng = SplitMix64::new(15);
    for _ in 0..20 {
        let integer = rng.below(2) == 0;
        let costs = random_matrix(&mut rng, 12, 18, 0.4, integer);
        let long = murty_k_best(&costs, 80);
        for k in [1, 7, 33] {
            let short = murty_k_best(&costs, k);
            assert_eq!(short[..], long[..k.min(long.len())]);
        }
        assert_eq!(murty_k_best(&costs, 80), long, "not deterministic");
        assert!(long.windows(2).all(|w| w[0].rank_cmp(&w[1]) == Ordering::Less));
    }
}

#[test]
fn edge_cases() {
    let inf = f64::INFINITY;
    let costs = CostMatrix::new(2, 2, vec![2.0, 1.0, 3.0, 4.0]);
    assert!(murty_k_best(&costs, 0).is_empty());
    assert!(murty_k_best(&CostMatrix::new(2, 2, vec![1.0, inf, 2.0, inf]), 5).is_empty());
    assert!(murty_k_best(&CostMatrix::filled(3, 2, 0.0), 5).is_empty());
    let empty = murty_k_best(&CostMatrix::filled(0, 4, 0.0), 5);
    assert_eq!(
        empty,
        vec![Assignment {
            row_to_col: vec![],
            cost: 0.0
        }]
    );
    let two = murty_k_best(&costs, 5);
    assert_eq!(
        two.iter().map(|a| a.row_to_col.clone()).collect::<Vec<_>>(),
        vec![vec![1, 0], vec![0, 1]]
    );
    // All costs equal: every assignment ties, so the order is purely lexicographic.
    let flat = murty_k_best(&CostMatrix::filled(2, 3, 1.0), 10);
    let order: Vec<Vec<usize>> = flat.iter().map(|a| a.row_to_col.clone()).collect();
    assert_eq!(
        order,
        vec![vec![0, 1], vec![0, 2], vec![1, 0], vec![1, 2], vec![2, 0], vec![2, 1]]
    );
}
