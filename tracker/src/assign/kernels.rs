//! The inner loops of the assignment solvers, four columns at a time where the CPU has AVX2
//! (the workspace builds for the native CPU), otherwise one at a time.
//!
//! Both versions compute the same floating-point expressions in the same order and break
//! ties the same way (the lowest column among equal minima), so results do not depend on
//! which one runs. A column whose distance is NaN takes no part: every comparison with NaN
//! is false, so it is neither lowered nor selected, without a branch.

const NONE: usize = usize::MAX;

/// One Dijkstra step: lowers `dist[j]` to `base + row[j] + neg_v[j]` where that is smaller
/// (recording `label` in `pred[j]`) and returns the smallest `dist` with its column, the
/// lowest among equals; `(∞, NONE)` if none is finite. All slices have the same length.
#[inline]
pub(crate) fn relax_select(
    dist: &mut [f64],
    pred: &mut [usize],
    row: &[f64],
    neg_v: &[f64],
    base: f64,
    label: usize,
) -> (f64, usize) {
    let m = dist.len();
    assert!(pred.len() == m && row.len() == m && neg_v.len() == m);
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    {
        // SAFETY: the lengths were checked above and AVX2 is enabled at compile time.
        unsafe { avx2::relax_select(dist, pred, row, neg_v, base, label) }
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    {
        let mut best = (f64::INFINITY, NONE);
        for j in 0..m {
            relax_one(dist, pred, row, neg_v, base, label, j, &mut best);
        }
        best
    }
}

/// The scalar step of [`relax_select`] for column `j`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn relax_one(
    dist: &mut [f64],
    pred: &mut [usize],
    row: &[f64],
    neg_v: &[f64],
    base: f64,
    label: usize,
    j: usize,
    best: &mut (f64, usize),
) {
    let d = base + row[j] + neg_v[j];
    let t = dist[j];
    if d < t {
        dist[j] = d;
        pred[j] = label;
    }
    let t = dist[j];
    if t < best.0 {
        *best = (t, j);
    }
}

/// The smallest of `max(row[j] − u − v[j], pen[j])` (so `pen[j] = −∞` keeps column `j` and
/// `+∞` drops it) and the lowest column attaining it; `(∞, NONE)` if none is finite.
#[inline]
pub(crate) fn masked_min(row: &[f64], u: f64, v: &[f64], pen: &[f64]) -> (f64, usize) {
    let m = row.len();
    assert!(v.len() == m && pen.len() == m);
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    {
        // SAFETY: the lengths were checked above and AVX2 is enabled at compile time.
        unsafe { avx2::masked_min(row, u, v, pen) }
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    {
        let mut best = (f64::INFINITY, NONE);
        for j in 0..m {
            masked_one(row, u, v, pen, j, &mut best);
        }
        best
    }
}

#[inline(always)]
fn masked_one(row: &[f64], u: f64, v: &[f64], pen: &[f64], j: usize, best: &mut (f64, usize)) {
    let x = row[j] - u - v[j];
    let y = if x > pen[j] { x } else { pen[j] };
    if y < best.0 {
        *best = (y, j);
    }
}

/// Calls `found(j)`, in ascending order, for each column with `row[j] − u − v[j] <= tol`.
#[inline]
pub(crate) fn for_each_within(row: &[f64], u: f64, v: &[f64], tol: f64, mut found: impl FnMut(usize)) {
    let m = row.len();
    assert!(v.len() == m);
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    {
        // SAFETY: the lengths were checked above and AVX2 is enabled at compile time.
        unsafe { avx2::for_each_within(row, u, v, tol, &mut found) }
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    for j in 0..m {
        if row[j] - u - v[j] <= tol {
            found(j);
        }
    }
}

#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
mod avx2 {
    use super::{masked_one, relax_one, NONE};
    use std::arch::x86_64::*;

    /// The lane holding the smallest value, the lowest column among equals.
    #[inline(always)]
    unsafe fn reduce(lo: __m256d, at: __m256i, mut best: (f64, usize)) -> (f64, usize) {
        let (mut l, mut a) = ([0.0f64; 4], [0u64; 4]);
        _mm256_storeu_pd(l.as_mut_ptr(), lo);
        _mm256_storeu_si256(a.as_mut_ptr().cast(), at);
        for k in 0..4 {
            let (x, j) = (l[k], a[k] as usize);
            if x < best.0 || (x == best.0 && j < best.1) {
                best = (x, j);
            }
        }
        best
    }

    /// A plain unaligned store that the compiler cannot turn into a masked one: it folds
    /// "load, blend, store back" into `vmaskmovpd`, which is microcoded and several times
    /// slower on AMD's cores (Zen 3: it doubled the time of a Dijkstra step).
    #[inline(always)]
    unsafe fn store(p: *mut f64, x: __m256d) {
        std::arch::asm!("vmovupd [{p}], {x}", p = in(reg) p, x = in(ymm_reg) x, options(nostack, preserves_flags));
    }

    #[inline]
    pub(super) unsafe fn relax_select(
        dist: &mut [f64],
        pred: &mut [usize],
        row: &[f64],
        neg_v: &[f64],
        base: f64,
        label: usize,
    ) -> (f64, usize) {
        let m = dist.len();
        let full = m - m % 4;
        let (dp, pp, rp, np) = (dist.as_mut_ptr(), pred.as_mut_ptr(), row.as_ptr(), neg_v.as_ptr());
        let vbase = _mm256_set1_pd(base);
        let vlabel = _mm256_castsi256_pd(_mm256_set1_epi64x(label as i64));
        let mut lo = _mm256_set1_pd(f64::INFINITY);
        let mut at = _mm256_set1_epi64x(-1);
        let mut idx = _mm256_setr_epi64x(0, 1, 2, 3);
        let four = _mm256_set1_epi64x(4);
        let mut j = 0;
        while j < full {
            let d = _mm256_add_pd(
                _mm256_add_pd(vbase, _mm256_loadu_pd(rp.add(j))),
                _mm256_loadu_pd(np.add(j)),
            );
            let t = _mm256_loadu_pd(dp.add(j));
            let better = _mm256_cmp_pd::<_CMP_LT_OQ>(d, t);
            // `min` is `d < t ? d : t`, NaN `t` (an inactive column) included.
            let t = _mm256_min_pd(d, t);
            store(dp.add(j), t);
            let p = _mm256_loadu_pd(pp.add(j).cast());
            store(pp.add(j).cast(), _mm256_blendv_pd(p, vlabel, better));
            let lower = _mm256_cmp_pd::<_CMP_LT_OQ>(t, lo);
            lo = _mm256_min_pd(t, lo);
            at = _mm256_castpd_si256(_mm256_blendv_pd(
                _mm256_castsi256_pd(at),
                _mm256_castsi256_pd(idx),
                lower,
            ));
            idx = _mm256_add_epi64(idx, four);
            j += 4;
        }
        let mut best = reduce(lo, at, (f64::INFINITY, NONE));
        for j in full..m {
            relax_one(dist, pred, row, neg_v, base, label, j, &mut best);
        }
        best
    }

    #[inline]
    pub(super) unsafe fn masked_min(row: &[f64], u: f64, v: &[f64], pen: &[f64]) -> (f64, usize) {
        let m = row.len();
        let full = m - m % 4;
        let (rp, vp, pp) = (row.as_ptr(), v.as_ptr(), pen.as_ptr());
        let vu = _mm256_set1_pd(u);
        let mut lo = _mm256_set1_pd(f64::INFINITY);
        let mut at = _mm256_set1_epi64x(-1);
        let mut idx = _mm256_setr_epi64x(0, 1, 2, 3);
        let four = _mm256_set1_epi64x(4);
        let mut j = 0;
        while j < full {
            let x = _mm256_sub_pd(
                _mm256_sub_pd(_mm256_loadu_pd(rp.add(j)), vu),
                _mm256_loadu_pd(vp.add(j)),
            );
            let p = _mm256_loadu_pd(pp.add(j));
            // `max` is `x > p ? x : p` and `min` `y < lo ? y : lo`, as in `masked_one`.
            let y = _mm256_max_pd(x, p);
            let lower = _mm256_cmp_pd::<_CMP_LT_OQ>(y, lo);
            lo = _mm256_min_pd(y, lo);
            at = _mm256_castpd_si256(_mm256_blendv_pd(
                _mm256_castsi256_pd(at),
                _mm256_castsi256_pd(idx),
                lower,
            ));
            idx = _mm256_add_epi64(idx, four);
            j += 4;
        }
        let mut best = reduce(lo, at, (f64::INFINITY, NONE));
        for j in full..m {
            masked_one(row, u, v, pen, j, &mut best);
        }
        best
    }

    #[inline]
    pub(super) unsafe fn for_each_within(row: &[f64], u: f64, v: &[f64], tol: f64, found: &mut impl FnMut(usize)) {
        let m = row.len();
        let full = m - m % 4;
        let (rp, vp) = (row.as_ptr(), v.as_ptr());
        let (vu, vtol) = (_mm256_set1_pd(u), _mm256_set1_pd(tol));
        let mut j = 0;
        while j < full {
            let x = _mm256_sub_pd(
                _mm256_sub_pd(_mm256_loadu_pd(rp.add(j)), vu),
                _mm256_loadu_pd(vp.add(j)),
            );
            let mut bits = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(x, vtol));
            while bits != 0 {
                found(j + bits.trailing_zeros() as usize);
                bits &= bits - 1;
            }
            j += 4;
        }
        for j in full..m {
            if row[j] - u - v[j] <= tol {
                found(j);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::bench::SplitMix64;
    use super::*;

    /// The kernels against their one-column-at-a-time definitions, on lengths that leave
    /// every remainder, with NaN (inactive) columns, infinities and exact ties.
    #[test]
    fn kernels_match_their_scalar_definitions() {
        let mut rng = SplitMix64::new(5);
        let pick = |rng: &mut SplitMix64| match rng.below(8) {
            0 => f64::INFINITY,
            1 => 1.0,
            _ => rng.next_f64() * 4.0 - 1.0,
        };
        for m in 0..23 {
            for _ in 0..40 {
                let row: Vec<f64> = (0..m).map(|_| pick(&mut rng)).collect();
                let neg_v: Vec<f64> = (0..m).map(|_| -(rng.below(3) as f64) * 0.5).collect();
                let dist0: Vec<f64> = (0..m)
                    .map(|_| match rng.below(4) {
                        0 => f64::NAN,
                        1 => f64::INFINITY,
                        _ => rng.below(6) as f64 * 0.5,
                    })
                    .collect();
                let pred0: Vec<usize> = (0..m).map(|j| j + 100).collect();
                let base = rng.below(3) as f64 * 0.25;
                let (mut dist, mut pred) = (dist0.clone(), pred0.clone());
                let got = relax_select(&mut dist, &mut pred, &row, &neg_v, base, 7);
                let (mut want_d, mut want_p, mut want) = (dist0.clone(), pred0.clone(), (f64::INFINITY, NONE));
                for j in 0..m {
                    relax_one(&mut want_d, &mut want_p, &row, &neg_v, base, 7, j, &mut want);
                }
                assert_eq!(got, want);
                assert_eq!(pred, want_p);
                assert!(dist.iter().zip(&want_d).all(|(a, b)| a.to_bits() == b.to_bits()));

                let pen: Vec<f64> = (0..m)
                    .map(|_| {
                        if rng.below(3) == 0 {
                            f64::INFINITY
                        } else {
                            f64::NEG_INFINITY
                        }
                    })
                    .collect();
                let u = rng.below(3) as f64 * 0.5 - 0.5;
                let mut want = (f64::INFINITY, NONE);
                (0..m).for_each(|j| masked_one(&row, u, &neg_v, &pen, j, &mut want));
                assert_eq!(masked_min(&row, u, &neg_v, &pen), want);

                let mut got = Vec::new();
                for_each_within(&row, u, &neg_v, 0.25, |j| got.push(j));
                let want: Vec<usize> = (0..m).filter(|&j| row[j] - u - neg_v[j] <= 0.25).collect();
                assert_eq!(got, want);
            }
        }
    }
}
