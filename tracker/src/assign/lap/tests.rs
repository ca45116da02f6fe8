//! Tests of the rectangular LAP solver against brute force and its dual certificate.

use super::super::bench::SplitMix64;
use super::super::testutil::{assert_valid, enumerate_all, random_matrix};
use super::*;

/// Checks the dual certificate of optimality for the rectangular problem: feasibility
/// `u_i + v_j <= c_ij` on finite entries, `v <= 0`, tightness on assigned entries, `v = 0`
/// on unassigned columns. Together these prove no assignment is cheaper: for any `σ`,
/// `Σ c_iσ(i) >= Σ u_i + Σ v_σ(i) >= Σ u_i + Σ_j v_j = cost`.
fn assert_certificate(costs: &CostMatrix, sol: &LapSolution) {
    let (n, m) = (costs.rows(), costs.cols());
    let tol = 1e-9 * (1.0 + costs.check_entries());
    assert_eq!((sol.u.len(), sol.v.len()), (n, m));
    let mut assigned = vec![false; m];
    for (r, &c) in sol.assignment.row_to_col.iter().enumerate() {
        assigned[c] = true;
        let slack = costs.get(r, c) - sol.u[r] - sol.v[c];
        assert!(slack.abs() <= tol, "assigned ({r},{c}) not tight: {slack}");
    }
    for r in 0..n {
        for c in 0..m {
            let x = costs.get(r, c);
            if x.is_finite() {
                assert!(sol.u[r] + sol.v[c] <= x + tol, "dual infeasible at ({r},{c})");
            }
        }
    }
    for (c, (&v, &used)) in sol.v.iter().zip(&assigned).enumerate() {
        assert!(v <= tol, "v[{c}] = {v} > 0");
        if !used {
            assert_eq!(v, 0.0, "unassigned column {c} has v = {v}");
        }
    }
    let dual: f64 = sol.u.iter().sum::<f64>() + sol.v.iter().sum::<f64>();
    assert!(
        (dual - sol.assignment.cost).abs() <= tol * n.max(1) as f64,
        "duality gap {dual} vs {}",
        sol.assignment.cost
    );
}

fn random_shape(rng: &mut SplitMix64, max: usize) -> (usize, usize) {
    let rows = rng.below(max + 1);
    (rows, rows + rng.below(max + 1 - rows))
}

#[test]
fn matches_brute_force_on_random_matrices() {
    let mut rng = SplitMix64::new(1);
    let mut shapes: Vec<(usize, usize)> = (0..500).map(|_| random_shape(&mut rng, 8)).collect();
    shapes.extend(
        [(3, 7), (5, 8), (8, 8), (7, 8), (1, 8), (4, 4)]
            .iter()
            .flat_map(|&s| std::iter::repeat_n(s, 30)),
    );
    let (mut feasible, mut infeasible) = (0, 0);
    for (i, &(rows, cols)) in shapes.iter().enumerate() {
        let p = if i % 5 == 0 { 0.6 } else { 0.3 };
        let costs = random_matrix(&mut rng, rows, cols, p, false);
        let all = enumerate_all(&costs);
        match solve(&costs) {
            None => {
                assert!(all.is_empty(), "case {i} ({rows}×{cols}): solver says infeasible");
                infeasible += 1;
            }
            Some(sol) => {
                assert!(
                    !all.is_empty(),
                    "case {i}: solver found an assignment where none exists"
                );
                assert_valid(&costs, &sol.assignment);
                assert!(
                    (sol.assignment.cost - all[0].cost).abs() <= 1e-9,
                    "case {i}: not optimal"
                );
                if all.len() == 1 || all[1].cost - all[0].cost > 1e-9 {
                    assert_eq!(sol.assignment.row_to_col, all[0].row_to_col, "case {i}");
                }
                assert_certificate(&costs, &sol);
                feasible += 1;
            }
        }
    }
    assert!(
        feasible > 300 && infeasible > 30,
        "{feasible} feasible, {infeasible} infeasible"
    );
}

#[test]
fn integer_costs_give_the_lexicographically_smallest_optimum() {
    let mut rng = SplitMix64::new(2);
    let mut checked = 0;
    for _ in 0..400 {
        let (rows, cols) = random_shape(&mut rng, 7);
        let costs = random_matrix(&mut rng, rows, cols, 0.2, true);
        let all = enumerate_all(&costs);
        let got = solve(&costs);
        assert_eq!(got.is_none(), all.is_empty());
        if let Some(sol) = got {
            assert_eq!(sol.assignment, all[0], "{costs:?}");
            assert_certificate(&costs, &sol);
            checked += 1;
        }
    }
    assert!(checked > 250);
}

#[test]
fn duals_certify_optimality_on_larger_matrices() {
    let mut rng = SplitMix64::new(3);
    for i in 0..60 {
        let rows = 5 + rng.below(40);
        let cols = rows + rng.below(20);
        let costs = random_matrix(&mut rng, rows, cols, [0.0, 0.3, 0.7][i % 3], i % 4 == 0);
        if let Some(sol) = solve(&costs) {
            assert_valid(&costs, &sol.assignment);
            assert_certificate(&costs, &sol);
        }
    }
}

#[test]
fn detects_infeasibility() {
    let inf = f64::INFINITY;
    // A row with no finite entry.
    assert!(solve(&CostMatrix::new(2, 3, vec![1.0, 2.0, 3.0, inf, inf, inf])).is_none());
    // More rows than columns.
    assert!(solve(&CostMatrix::filled(3, 2, 1.0)).is_none());
    // Hall's condition fails: three rows share two columns, a fourth column is free.
    let hall = CostMatrix::from_fn(3, 4, |_, c| if c < 2 { 1.0 } else { inf });
    assert!(solve(&hall).is_none());
    // Everything forbidden.
    assert!(solve(&CostMatrix::filled(4, 6, inf)).is_none());
    // Feasible only through one specific perfect matching.
    let forced = CostMatrix::new(3, 3, vec![5.0, inf, inf, 1.0, 7.0, inf, 1.0, 1.0, 9.0]);
    let sol = solve(&forced).unwrap();
    assert_eq!(sol.assignment.row_to_col, vec![0, 1, 2]);
    assert_eq!(sol.assignment.cost, 21.0);
}

#[test]
fn trivial_shapes() {
    for cols in [0, 3] {
        let sol = solve(&CostMatrix::filled(0, cols, 1.0)).unwrap();
        assert_eq!(
            sol.assignment,
            Assignment {
                row_to_col: vec![],
                cost: 0.0
            }
        );
        assert_eq!(sol.v, vec![0.0; cols]);
    }
    let one = solve(&CostMatrix::new(1, 1, vec![-2.5])).unwrap();
    assert_eq!((one.assignment.row_to_col, one.assignment.cost), (vec![0], -2.5));
    assert!(solve(&CostMatrix::new(1, 1, vec![f64::INFINITY])).is_none());
}

#[test]
fn workspace_reuse_matches_fresh_solves() {
    let mut rng = SplitMix64::new(4);
    let mut ws = LapWorkspace::new();
    for _ in 0..200 {
        let (rows, cols) = random_shape(&mut rng, 12);
        let costs = random_matrix(&mut rng, rows, cols, 0.3, false);
        let fresh = solve(&costs);
        let reused = ws.solve(&costs);
        assert_eq!(reused, fresh.as_ref().map(|s| s.assignment.cost));
        if let Some(sol) = fresh {
            assert_eq!(ws.row_to_col(), &sol.assignment.row_to_col[..]);
            assert_eq!((ws.row_duals(), ws.col_duals()), (&sol.u[..], &sol.v[..]));
            for (r, &c) in sol.assignment.row_to_col.iter().enumerate() {
                assert_eq!(ws.col_owner(c), Some(r));
            }
        }
    }
}

#[test]
#[should_panic(expected = "finite or +inf")]
fn rejects_nan() {
    solve(&CostMatrix::new(1, 2, vec![0.0, f64::NAN]));
}
