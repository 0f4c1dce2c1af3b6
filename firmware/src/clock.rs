//! Time, as the board provides it: the [`Clock`] trait, and [`Timebase`], which extends
//! a board's 32-bit hardware counter to 64 bits and converts it to µs and ns without a
//! 64-bit division.

/// A monotonic clock and, where the board has one, a cycle counter.
pub trait Clock {
    /// Microseconds since an arbitrary start; never decreases.
    fn now_us(&mut self) -> u64;
    /// Nanoseconds on the same clock, at the board's resolution (for timing figures).
    fn now_ns(&mut self) -> u64 {
        self.now_us().saturating_mul(1000)
    }
    /// A free-running cycle (or instruction) counter, wrapping; 0 without one.
    fn cycles(&mut self) -> u32 {
        0
    }
}

/// Which way a hardware counter counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Up, wrapping from `u32::MAX` to 0 (the Cortex-M DWT cycle counter).
    Up,
    /// Down, reloaded from `u32::MAX` after 0 (a CMSDK timer reloaded from 0xFFFF_FFFF).
    Down,
}

/// A free-running 32-bit hardware counter of `TICKS_PER_US` ticks a microsecond,
/// extended to 64 bits by reading it often ([`Timebase::update`], at least once a wrap:
/// 172 s at 25 MHz, 25 s at 168 MHz), and kept in whole microseconds as it goes.
///
/// Why: `ticks / TICKS_PER_US` on a `u64` is a call to `__aeabi_uldivmod` on a
/// Cortex-M4 (no 64-bit divide instruction; a hundred instructions and more), and the
/// firmware reads the time in µs several times a loop. Here an update costs one 32-bit
/// division (`UDIV`) of the ticks elapsed since the last one, and reading µs or ns none:
/// `us() == ticks() / TICKS_PER_US` and `ns() == ticks() * 1000 / TICKS_PER_US`
/// (floored) hold exactly, always (tested against the division).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timebase<const TICKS_PER_US: u32> {
    direction: Direction,
    /// The counter's value at the last update.
    last_raw: u32,
    /// Ticks since [`Timebase::restart`].
    ticks: u64,
    /// `ticks / TICKS_PER_US`.
    us: u64,
    /// `ticks % TICKS_PER_US`.
    frac: u32,
}

impl<const TICKS_PER_US: u32> Timebase<TICKS_PER_US> {
    /// `ns()` multiplies `frac` (below `TICKS_PER_US`) by 1000 in a `u32`.
    const VALID: () = assert!(TICKS_PER_US > 0 && TICKS_PER_US <= u32::MAX / 1000);

    /// At 0 ticks, the counter last read 0 (`const`, for a board's static).
    #[must_use]
    pub const fn new(direction: Direction) -> Self {
        let () = Self::VALID;
        Self { direction, last_raw: 0, ticks: 0, us: 0, frac: 0 }
    }

    /// Counts from 0 again, from the counter's value `raw` now.
    pub fn restart(&mut self, raw: u32) {
        *self = Self { last_raw: raw, ..Self::new(self.direction) };
    }

    /// The counter reads `raw` now; at most one wrap (2^32 ticks) after the last update.
    pub fn update(&mut self, raw: u32) {
        let elapsed = match self.direction {
            Direction::Up => raw.wrapping_sub(self.last_raw),
            Direction::Down => self.last_raw.wrapping_sub(raw),
        };
        self.last_raw = raw;
        self.advance(elapsed);
    }

    /// Advances by `elapsed` ticks.
    fn advance(&mut self, elapsed: u32) {
        // 2^64 ticks are 23,000 years at 25 MHz: the sums never wrap in practice.
        self.ticks = self.ticks.wrapping_add(u64::from(elapsed));
        // `frac + elapsed % TICKS_PER_US < 2 * TICKS_PER_US`: no overflow (see VALID).
        let frac = self.frac + elapsed % TICKS_PER_US;
        let carry = frac >= TICKS_PER_US;
        self.frac = if carry { frac - TICKS_PER_US } else { frac };
        self.us = self.us.wrapping_add(u64::from(elapsed / TICKS_PER_US) + u64::from(carry));
    }

    /// Ticks since the restart.
    #[must_use]
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Whole microseconds since the restart: exactly `ticks() / TICKS_PER_US`.
    #[must_use]
    pub fn us(&self) -> u64 {
        self.us
    }

    /// Nanoseconds since the restart: exactly `ticks() * 1000 / TICKS_PER_US`, floored
    /// (saturating past `u64::MAX` ns, 584 years).
    #[must_use]
    pub fn ns(&self) -> u64 {
        self.us.saturating_mul(1000).saturating_add(u64::from(self.frac * 1000 / TICKS_PER_US))
    }
}

/// `seconds` in whole microseconds, rounded half up: exactly
/// `(f64::from(seconds) * 1e6 + 0.5) as u64` (0 for negative numbers and NaN,
/// `u64::MAX` past it), without `f64`, which is software on a Cortex-M4F (its
/// `__muldf3`, `__adddf3` and conversions, 1.5 KB of flash, for one call at
/// `Configure`). The `f32`'s 24-bit significand times 10⁶ is exact in a `u64`, and
/// so is the rounding shift (tested against the `f64` formula).
#[must_use]
pub fn us_of_seconds(seconds: f32) -> u64 {
    if !(seconds > 0.0) {
        return 0;
    }
    if seconds == f32::INFINITY {
        return u64::MAX;
    }
    let bits = seconds.to_bits();
    let biased = (bits >> 23) & 0xff;
    let fraction = u64::from(bits & 0x7f_ffff);
    // seconds = m · 2^e.
    let (m, e) = if biased == 0 { (fraction, -149) } else { (fraction | 1 << 23, biased as i32 - 150) };
    let x = m * 1_000_000;
    if e >= 0 {
        let e = e.unsigned_abs();
        if x.leading_zeros() < e { u64::MAX } else { x << e }
    } else {
        let s = e.unsigned_abs();
        if s >= 64 { 0 } else { (x + (1 << (s - 1))) >> s }
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn us_of_seconds_by_f64(seconds: f32) -> u64 {
        (f64::from(seconds) * 1e6 + 0.5) as u64
    }

    #[test]
    fn us_of_seconds_is_the_f64_formula() {
        // A stride through every float, every float within 1 % of 1 ms, 10 ms and
        // 100 ms, both signs, ±∞ and NaN.
        let near = |p: f32| (0.99 * p).to_bits()..=(1.01 * p).to_bits();
        let specials = [0, 1, 0x7f7f_ffff, 0x7f80_0000, 0x7fc0_0000];
        for b in (0..=u32::MAX).step_by(61).chain(near(0.001)).chain(near(0.01)).chain(near(0.1)).chain(specials) {
            let x = f32::from_bits(b);
            assert_eq!(us_of_seconds(x), us_of_seconds_by_f64(x), "{x:e} ({b:#x})");
            assert_eq!(us_of_seconds(-x), us_of_seconds_by_f64(-x), "{:e}", -x);
        }
        assert_eq!(us_of_seconds(0.01), 10_000);
        assert_eq!(us_of_seconds(0.1), 100_000);
    }

    /// A timebase at `ticks` already (the long runs the tests cannot wait for).
    fn at<const T: u32>(ticks: u64, direction: Direction) -> Timebase<T> {
        let mut tb = Timebase::<T>::new(direction);
        tb.ticks = ticks;
        tb.us = ticks / u64::from(T);
        tb.frac = (ticks % u64::from(T)) as u32;
        tb
    }

    fn exact<const T: u32>(tb: &Timebase<T>) {
        let t = tb.ticks();
        assert_eq!(tb.us(), t / u64::from(T), "us at {t} ticks");
        let ns = u128::from(t) * 1000 / u128::from(T);
        assert_eq!(u128::from(tb.ns()), ns.min(u128::from(u64::MAX)), "ns at {t} ticks");
    }

    /// A hardware counter read at the given steps, wrapping at 2^32, either way.
    fn run<const T: u32>(start_ticks: u64, start_raw: u32, direction: Direction, steps: &[u32]) {
        let mut tb = at::<T>(start_ticks, direction);
        tb.last_raw = start_raw;
        let mut raw = start_raw;
        let mut ticks = start_ticks;
        for &step in steps {
            raw = match direction {
                Direction::Up => raw.wrapping_add(step),
                Direction::Down => raw.wrapping_sub(step),
            };
            ticks += u64::from(step);
            tb.update(raw);
            assert_eq!(tb.ticks(), ticks);
            exact(&tb);
        }
    }

    #[test]
    fn edges_and_wraps_both_ways() {
        let steps = [0, 1, 24, 25, 26, 167, 168, 169, 999, u32::MAX, u32::MAX - 1, 1 << 31, 3, u32::MAX];
        for direction in [Direction::Up, Direction::Down] {
            for start_raw in [0, 1, u32::MAX, u32::MAX - 5, 1 << 31] {
                for start in [0, 24, 25, (1 << 32) - 1, 1 << 32, 1 << 53, u64::MAX / 2] {
                    run::<25>(start, start_raw, direction, &steps);
                    run::<168>(start, start_raw, direction, &steps);
                    run::<1>(start, start_raw, direction, &steps);
                    run::<4_294_967>(start, start_raw, direction, &steps);
                }
            }
        }
    }

    #[test]
    fn restart_counts_from_zero() {
        let mut tb = Timebase::<25>::new(Direction::Down);
        tb.update(12_345);
        tb.restart(1_000);
        assert_eq!((tb.ticks(), tb.us(), tb.ns()), (0, 0, 0));
        tb.update(1_000 - 51);
        assert_eq!((tb.ticks(), tb.us(), tb.ns()), (51, 2, 2_040));
    }

    #[test]
    fn every_remainder_at_a_high_count() {
        // Every value of `frac` and of the step's remainder, around 2^40 ticks.
        for frac in 0..168u64 {
            let steps: Vec<u32> = (0..400).collect();
            run::<168>((1 << 40) + frac, 7, Direction::Up, &steps);
        }
    }

    proptest! {
        #[test]
        fn matches_the_division(
            start in 0u64..(1 << 60),
            start_raw in any::<u32>(),
            down in any::<bool>(),
            steps in proptest::collection::vec(any::<u32>(), 1..64),
        ) {
            let direction = if down { Direction::Down } else { Direction::Up };
            run::<25>(start, start_raw, direction, &steps);
            run::<168>(start, start_raw, direction, &steps);
            run::<7>(start, start_raw, direction, &steps);
        }
    }
}
