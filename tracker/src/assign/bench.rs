//! Deterministic synthetic inputs for benchmarking the solvers (and for their tests).
//!
//! The crate has no random-number dependency, so a SplitMix64 generator provides seeded,
//! platform-independent streams; the same seed always gives the same matrix, which makes
//! benchmark numbers comparable between runs and machines.

use super::matrix::CostMatrix;

/// SplitMix64 (Steele, Lea & Flood 2014): tiny, fast, and good enough for test inputs.
#[derive(Clone, Debug)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator started at `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let a = 1.0 - self.next_f64();
        let b = self.next_f64();
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

/// A dense `rows × cols` matrix of independent uniform `[0, 1)` costs.
pub fn dense_uniform(rows: usize, cols: usize, seed: u64) -> CostMatrix {
    let mut rng = SplitMix64::new(seed);
    CostMatrix::from_fn(rows, cols, |_, _| rng.next_f64())
}

/// A camera frame in the tracker's shape: `markers` rows × (`detections` + `markers`)
/// columns. Markers lie in a square sized for about one marker per 60 unit² (so neighbouring
/// gates sometimes overlap); each is detected with probability 0.85 at unit-σ noise, clutter
/// fills the remaining detections, and detection order is shuffled. Cost is the squared
/// distance inside a 3σ gate (infinite outside); row `r`'s own missed column
/// `detections + r` costs 12, other missed columns are infinite.
pub fn tracker_frame(markers: usize, detections: usize, seed: u64) -> CostMatrix {
    const GATE2: f64 = 9.0;
    const MISS: f64 = 12.0;
    let mut rng = SplitMix64::new(seed);
    let side = (60.0 * markers.max(1) as f64).sqrt();
    let pos: Vec<[f64; 2]> = (0..markers)
        .map(|_| [rng.next_f64() * side, rng.next_f64() * side])
        .collect();
    let mut dets: Vec<[f64; 2]> = Vec::with_capacity(detections);
    for p in &pos {
        if dets.len() < detections && rng.next_f64() < 0.85 {
            dets.push([p[0] + rng.normal(), p[1] + rng.normal()]);
        }
    }
    while dets.len() < detections {
        dets.push([rng.next_f64() * side, rng.next_f64() * side]);
    }
    for i in (1..dets.len()).rev() {
        dets.swap(i, rng.below(i + 1));
    }
    CostMatrix::from_fn(markers, detections + markers, |r, c| {
        if c < detections {
            let d2 = (pos[r][0] - dets[c][0]).powi(2) + (pos[r][1] - dets[c][1]).powi(2);
            if d2 < GATE2 {
                d2
            } else {
                f64::INFINITY
            }
        } else if c - detections == r {
            MISS
        } else {
            f64::INFINITY
        }
    })
}
