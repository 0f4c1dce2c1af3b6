//! Time, as the board provides it.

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
