//! Wall-clock time per stage, as laps: each lap runs from the end of the previous one, so the
//! stages of a run add up to its whole wall-clock time (summary.json's `wall_ms_per_frame`
//! adds up to its `ms_per_frame`). Unlike [`crate::mht::StageTimes`] (seconds summed over
//! threads, which can exceed the wall-clock), a lap counts the time the caller waited.
use std::collections::BTreeMap;
use std::time::Instant;

/// Wall-clock seconds per stage, taken as consecutive laps.
#[derive(Clone, Debug, Default)]
pub struct Laps {
    last: Option<Instant>,
    secs: BTreeMap<&'static str, f64>,
}

impl Laps {
    /// Starts (or restarts) the clock: the next lap runs from now.
    pub fn start(&mut self) {
        self.last = Some(Instant::now());
    }

    /// Ends a lap of `stage`: the time since the previous lap (or [`Laps::start`]) is added to
    /// it, and the next lap starts now. Without a start, only starts the clock.
    pub fn lap(&mut self, stage: &'static str) {
        let now = Instant::now();
        if let Some(last) = self.last {
            *self.secs.entry(stage).or_default() += (now - last).as_secs_f64();
        }
        self.last = Some(now);
    }

    /// Adds `secs` to `stage` (time measured elsewhere).
    pub fn add(&mut self, stage: &'static str, secs: f64) {
        *self.secs.entry(stage).or_default() += secs;
    }

    /// Seconds per stage so far.
    pub fn secs(&self) -> &BTreeMap<&'static str, f64> {
        &self.secs
    }

    /// Total seconds over every stage.
    pub fn total(&self) -> f64 {
        self.secs.values().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    /// Laps are consecutive: they add up to the wall-clock between the start and the last lap
    /// (measured independently), and a stage lapped twice sums both.
    #[test]
    fn laps_add_up_to_the_wall_clock_between_start_and_last_lap() {
        let mut l = Laps::default();
        l.lap("ignored before a start");
        assert!(l.secs().is_empty());
        let t = Instant::now();
        l.start();
        std::thread::sleep(Duration::from_millis(5));
        l.lap("a");
        std::thread::sleep(Duration::from_millis(2));
        l.lap("b");
        std::thread::sleep(Duration::from_millis(3));
        l.lap("a");
        let wall = t.elapsed().as_secs_f64();
        assert!(l.secs()["a"] >= 0.008 && l.secs()["b"] >= 0.002);
        assert!(l.total() <= wall && l.total() > wall - 1e-3, "{} vs {wall}", l.total());
    }
}
