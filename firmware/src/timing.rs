//! Timing figures a board measures about itself on its own clock: the control period in
//! free-running mode and the pose → twist latency. Pure accumulators (time is an
//! argument), so they are tested on the host and reported in `Report`.

use protocol::TimingStats;

/// Count, sum and maximum of durations, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Durations {
    count: u32,
    sum_ns: u64,
    max_ns: u64,
}

impl Durations {
    /// Nothing measured yet.
    #[must_use]
    pub const fn new() -> Self {
        Self { count: 0, sum_ns: 0, max_ns: 0 }
    }

    /// Adds one duration, ns.
    pub fn push(&mut self, ns: u64) {
        self.count = self.count.saturating_add(1);
        self.sum_ns = self.sum_ns.saturating_add(ns);
        self.max_ns = self.max_ns.max(ns);
    }

    /// How many were measured.
    #[must_use]
    pub fn count(&self) -> u32 {
        self.count
    }

    /// As sent in `Report` (saturated to `u32` ns, 4.29 s).
    #[must_use]
    pub fn stats(&self) -> TimingStats {
        let mean = if self.count == 0 { 0 } else { self.sum_ns / u64::from(self.count) };
        let sat = |v: u64| u32::try_from(v).unwrap_or(u32::MAX);
        TimingStats { count: self.count, mean_ns: sat(mean), max_ns: sat(self.max_ns) }
    }
}

/// The intervals between control-step starts: their mean and their largest deviation
/// from the nominal period.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PeriodStats {
    last_start_ns: Option<u64>,
    intervals: Durations,
    max_abs_error_ns: u64,
}

impl PeriodStats {
    /// Nothing measured yet.
    #[must_use]
    pub const fn new() -> Self {
        Self { last_start_ns: None, intervals: Durations::new(), max_abs_error_ns: 0 }
    }

    /// A control step started at `now_ns` for a nominal period of `period_ns`.
    pub fn step_started(&mut self, now_ns: u64, period_ns: u64) {
        if let Some(last) = self.last_start_ns {
            let interval = now_ns.saturating_sub(last);
            self.intervals.push(interval);
            self.max_abs_error_ns = self.max_abs_error_ns.max(interval.abs_diff(period_ns));
        }
        self.last_start_ns = Some(now_ns);
    }

    /// The next step starts a new series (after a pause in control: Stop, a latch).
    pub fn break_series(&mut self) {
        self.last_start_ns = None;
    }

    /// As sent in `Report`: `mean_ns` the mean interval, `max_ns` the largest
    /// |interval − period|.
    #[must_use]
    pub fn stats(&self) -> TimingStats {
        let mut s = self.intervals.stats();
        s.max_ns = u32::try_from(self.max_abs_error_ns).unwrap_or(u32::MAX);
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn period_mean_and_worst_deviation() {
        let mut p = PeriodStats::new();
        for start in [0, 1_000_000, 2_000_010, 2_999_990, 4_000_000] {
            p.step_started(start, 1_000_000);
        }
        let s = p.stats();
        assert_eq!((s.count, s.mean_ns, s.max_ns), (4, 1_000_000, 20));
        p.break_series();
        p.step_started(9_000_000, 1_000_000);
        assert_eq!(p.stats().count, 4, "a break starts a new series, no interval across it");
    }

    #[test]
    fn durations_saturate_instead_of_wrapping() {
        let mut d = Durations::new();
        assert_eq!(d.stats(), TimingStats::default());
        d.push(10);
        d.push(u64::MAX);
        let s = d.stats();
        assert_eq!((s.count, s.max_ns), (2, u32::MAX));
    }
}
