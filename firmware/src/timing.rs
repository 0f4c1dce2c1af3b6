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
        let mean = if self.count == 0 { 0 } else { div_u64_u32(self.sum_ns, self.count) };
        let sat = |v: u64| u32::try_from(v).unwrap_or(u32::MAX);
        TimingStats { count: self.count, mean_ns: sat(mean), max_ns: sat(self.max_ns) }
    }
}

/// `n / d` (`d > 0`; 0 gives `n`) with 32-bit divisions only: a `u64 /` is a call to
/// `__aeabi_uldivmod` on a Cortex-M4, whose code (~1 KB) this was the last user of.
/// The high word by `UDIV`; then the 64-by-32 division of the remainder and the low
/// word as two 32-by-16-bit digit steps, normalised (Knuth's algorithm D; Warren,
/// Hacker's Delight, `divlu`), each digit estimate corrected at most twice.
fn div_u64_u32(n: u64, d: u32) -> u64 {
    let d = d.max(1);
    let (hi, lo) = ((n >> 32) as u32, n as u32);
    let (q_hi, r) = (hi / d, hi % d);
    (u64::from(q_hi) << 32) | u64::from(div_64_32(r, lo, d))
}

/// `(u1 · 2^32 + u0) / v` for `u1 < v` (so the quotient fits a `u32`).
fn div_64_32(u1: u32, u0: u32, v: u32) -> u32 {
    const B: u64 = 1 << 16;
    let s = v.leading_zeros();
    let v = v << s;
    let (vn1, vn0) = (u64::from(v >> 16), u64::from(v & 0xFFFF));
    // The dividend shifted by `s` too: `un32` its top 32 bits, `un1`, `un0` the next
    // two 16-bit digits (`u1 < v` keeps the shifted top within 32 bits).
    let un32 = u64::from(if s == 0 { u1 } else { (u1 << s) | (u0 >> (32 - s)) });
    let un10 = u0 << s;
    let (un1, un0) = (u64::from(un10 >> 16), u64::from(un10 & 0xFFFF));
    // One digit of the quotient from a partial remainder `top` and the next digit.
    let digit = |top: u64, next: u64| -> u64 {
        // A 32-by-16-bit estimate (`top` is below 2^32: a UDIV), at most 2 too big.
        // (`vn1` is at least 2^15, `v` being normalised: the check never fails.)
        let mut q = u64::from((top as u32).checked_div(vn1 as u32).unwrap_or(u32::MAX));
        let mut rhat = top - q * vn1;
        while q >= B || q * vn0 > (rhat << 16) + next {
            q -= 1;
            rhat += vn1;
            if rhat >= B {
                break;
            }
        }
        q
    };
    let q1 = digit(un32, un1);
    // The partial remainder (below `v`, so below 2^32), then the second digit.
    let un21 = ((un32 << 16) + un1).wrapping_sub(q1 * u64::from(v)) & 0xFFFF_FFFF;
    let q0 = digit(un21, un0);
    ((q1 << 16) | q0) as u32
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
    fn the_division_is_exact() {
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let ds = [1, 2, 3, 7, 1_000, 1 << 16, (1 << 16) + 1, 1 << 31, u32::MAX - 1, u32::MAX];
        let ns = [0, 1, u64::MAX, u64::MAX - 1, 1 << 32, (1 << 32) - 1, 1 << 63];
        for &d in &ds {
            for &n in &ns {
                assert_eq!(div_u64_u32(n, d), n / u64::from(d), "{n} / {d}");
            }
        }
        // Quotients and remainders at their edges, for divisors around every shift.
        for shift in 0..32 {
            for d in [1u32 << shift, (1u32 << shift).wrapping_sub(1), (1u32 << shift) + 1, (1 << shift) | 0x8000] {
                let d = d.max(1);
                for q in [0u64, 1, 0xFFFF, 0x1_0000, 0xFFFF_FFFF, 0x1_0000_0000, u64::MAX / u64::from(d)] {
                    for r in [0, 1, u64::from(d) - 1] {
                        if let Some(n) = q.checked_mul(u64::from(d)).and_then(|n| n.checked_add(r)) {
                            assert_eq!(div_u64_u32(n, d), n / u64::from(d), "{n} / {d}");
                        }
                    }
                }
            }
        }
        for _ in 0..1_000_000 {
            let (n, d) = (next() >> (next() % 64), (next() >> (next() % 32)) as u32);
            let d = d.max(1);
            assert_eq!(div_u64_u32(n, d), n / u64::from(d), "{n} / {d}");
        }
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
