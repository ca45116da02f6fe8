//! The tests' seeded generator (xorshift64, uniform in [0, 1)) and a standard normal from it:
//! tests draw the same numbers on every machine and thread count.

/// Uniform draws in [0, 1) from `seed` (non-zero).
pub fn rng(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A standard normal draw (Box–Muller) from `r`.
pub fn normal(r: &mut impl FnMut() -> f64) -> f64 {
    (-2.0 * (1.0 - r()).ln()).sqrt() * (std::f64::consts::TAU * r()).cos()
}
