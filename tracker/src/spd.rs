//! Small dense symmetric positive-definite solves, in place on caller-owned column-major
//! buffers: the pose solver factors a 30 × 30 normal matrix several times per solve, dozens of
//! solves per frame, and with these its LM loop allocates nothing (the factorisation itself is
//! as fast as nalgebra's; the copies and allocations around it were the waste).

/// Factors the n × n symmetric matrix whose lower triangle is in `a` (column-major) as L Lᵀ,
/// writing L over that lower triangle; the strict upper triangle is neither read nor written.
/// `false` if the matrix is not (numerically) positive definite.
pub fn cholesky_in_place(a: &mut [f64], n: usize) -> bool {
    assert!(a.len() >= n * n, "matrix buffer too small");
    for j in 0..n {
        let (done, rest) = a.split_at_mut(j * n);
        let col = &mut rest[j..n];
        // Column j of L: a[j.., j] − Σ_k L[j.., k] L[j, k], one earlier column at a time.
        for k in 0..j {
            let ljk = done[k * n + j];
            if ljk != 0.0 {
                col.iter_mut()
                    .zip(&done[k * n + j..k * n + n])
                    .for_each(|(x, l)| *x -= l * ljk);
            }
        }
        let d = col[0];
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let s = d.sqrt();
        col[0] = s;
        let inv = 1.0 / s;
        col[1..].iter_mut().for_each(|x| *x *= inv);
    }
    true
}

/// Solves L Lᵀ x = b in place (`b` becomes x) with the factor from [`cholesky_in_place`].
pub fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    // L y = b, column by column.
    for j in 0..n {
        let col = &l[j * n..(j + 1) * n];
        b[j] /= col[j];
        let yj = b[j];
        b[j + 1..n]
            .iter_mut()
            .zip(&col[j + 1..])
            .for_each(|(x, l)| *x -= l * yj);
    }
    // Lᵀ x = y, from the last row up: row j of Lᵀ is column j of L.
    for j in (0..n).rev() {
        let col = &l[j * n..(j + 1) * n];
        let dot: f64 = b[j + 1..n].iter().zip(&col[j + 1..]).map(|(x, l)| x * l).sum();
        b[j] = (b[j] - dot) / col[j];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    fn random_spd(n: usize, seed: u64, sparse: bool) -> DMatrix<f64> {
        let mut s = seed;
        let mut r = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let b = DMatrix::from_fn(n, n + 2, |i, j| if sparse && (i + j) % 3 == 0 { 0.0 } else { r() });
        &b * b.transpose() + DMatrix::identity(n, n) * 1e-3
    }

    /// Against nalgebra's factorisation and a direct check of A x = b, on dense and sparse
    /// matrices of the sizes the solver sees.
    #[test]
    fn matches_nalgebra_and_solves() {
        for (case, n) in [1usize, 2, 5, 12, 30, 31].into_iter().enumerate() {
            for sparse in [false, true] {
                let a = random_spd(n, case as u64 + 11, sparse);
                let mut buf = a.as_slice().to_vec();
                // The strict upper triangle must not be read: poison it.
                for j in 0..n {
                    for i in 0..j {
                        buf[j * n + i] = f64::NAN;
                    }
                }
                assert!(cholesky_in_place(&mut buf, n));
                let reference = a.clone().cholesky().unwrap().l();
                for j in 0..n {
                    for i in j..n {
                        let (x, y) = (buf[j * n + i], reference[(i, j)]);
                        assert!((x - y).abs() < 1e-10 * (1.0 + y.abs()), "n {n} L[{i},{j}] {x} vs {y}");
                    }
                }
                let b = DVector::from_fn(n, |i, _| (i as f64 * 0.7).sin());
                let mut x = b.as_slice().to_vec();
                cholesky_solve(&buf, n, &mut x);
                let residual = (&a * DVector::from_vec(x) - &b).amax();
                assert!(residual < 1e-8, "n {n}: residual {residual}");
            }
        }
    }

    #[test]
    fn refuses_indefinite_and_nan() {
        let mut a = vec![1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky_in_place(&mut a, 2));
        let mut a = vec![f64::NAN, 0.0, 0.0, 1.0];
        assert!(!cholesky_in_place(&mut a, 2));
        let mut a = vec![0.0];
        assert!(!cholesky_in_place(&mut a, 1));
    }
}
