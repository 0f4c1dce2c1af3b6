//! The hardware safety lines, through `embedded-hal` 1.0's digital traits: an E-stop
//! input, a motion-enable output and a status LED.
//!
//! Why here and not in the board layer: what the lines do in each state is part of the
//! safety behaviour, so it is written once, next to the supervisor, and tested in
//! process with fake pins. A board only says which pin is which and which level means
//! "asserted".
//!
//! - **E-stop input.** Read at the start of every poll and tick. Asserted, it latches
//!   EStop in that same call (zero twist, and an `EStopInput` message to the host). The
//!   latch is left only when the input is released *and* `Reset` arrives. A read error
//!   counts as asserted: a line that cannot be read is not a line that says "go".
//! - **Motion-enable output.** The line a robot's brake release or drive enable hangs on.
//!   High only while the supervisor is Running with a fresh command (see
//!   [`crate::App::motion_allowed`]); driven low at construction (or, for a firmware
//!   built in its static, when it starts), and at the end of every
//!   poll and tick in any other case. A board also drives it low from its panic and
//!   fault handlers, and a pull-down resistor keeps it low while the MCU is in reset.
//! - **Status LED.** A blink code per state ([`led_on`]).

use embedded_hal::digital::{InputPin, OutputPin, PinState};
use protocol::State;

/// Which level of the E-stop input means "asserted".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EStopPolarity {
    /// High is asserted: a normally-closed chain to ground with a pull-up, so a broken
    /// wire asserts it (the fail-safe wiring).
    ActiveHigh,
    /// Low is asserted: a normally-open button to ground with a pull-up.
    ActiveLow,
}

/// The three lines a board gives the firmware.
#[derive(Debug)]
pub struct SafetyLines<E, M, S> {
    estop: E,
    polarity: EStopPolarity,
    motion_enable: M,
    status_led: S,
    /// Output writes that failed (the lines are re-driven on every call).
    pub output_errors: u32,
}

impl<E: InputPin, M: OutputPin, S: OutputPin> SafetyLines<E, M, S> {
    /// The lines; `motion_enable` is driven low at once.
    pub fn new(estop: E, polarity: EStopPolarity, motion_enable: M, status_led: S) -> Self {
        let mut lines = Self::undriven(estop, polarity, motion_enable, status_led);
        lines.set_motion_enable(false);
        lines
    }

    /// The lines, with nothing driven yet: `const`, for a firmware built in its static
    /// ([`crate::Firmware::unstarted`]), which drives `motion_enable` low when it
    /// starts ([`crate::Firmware::start`]). The board keeps the pin low until then.
    pub const fn undriven(estop: E, polarity: EStopPolarity, motion_enable: M, status_led: S) -> Self {
        Self { estop, polarity, motion_enable, status_led, output_errors: 0 }
    }

    /// Whether the E-stop input is asserted; a read error counts as asserted.
    pub fn estop_asserted(&mut self) -> bool {
        let high = match self.estop.is_high() {
            Ok(h) => h,
            Err(_) => return true,
        };
        match self.polarity {
            EStopPolarity::ActiveHigh => high,
            EStopPolarity::ActiveLow => !high,
        }
    }

    /// Drives the motion-enable output (high = motion allowed).
    pub fn set_motion_enable(&mut self, on: bool) {
        if self.motion_enable.set_state(PinState::from(on)).is_err() {
            self.output_errors = self.output_errors.saturating_add(1);
        }
    }

    /// Drives the status LED.
    pub fn set_led(&mut self, on: bool) {
        if self.status_led.set_state(PinState::from(on)).is_err() {
            self.output_errors = self.output_errors.saturating_add(1);
        }
    }

    /// The motion-enable pin (a test reads its level back).
    pub fn motion_enable_pin(&self) -> &M {
        &self.motion_enable
    }

    /// The pins back.
    pub fn release(self) -> (E, M, S) {
        (self.estop, self.motion_enable, self.status_led)
    }
}

/// The status LED's blink code: whether it is lit at `now_us` in `state`.
///
/// | state | pattern (period) |
/// |---|---|
/// | Idle | 50 ms flash every 2 s |
/// | Configured, Armed | 1 Hz, half on |
/// | Running | steady on |
/// | Hold | 4 Hz, half on |
/// | Done | two 100 ms flashes every 2 s |
/// | Retracted | three 100 ms flashes every 2 s |
/// | Paused | 0.5 Hz, half on |
/// | Fault | 10 Hz, half on |
/// | EStop | 10 Hz, 20 % on (short flicker) |
#[must_use]
pub fn led_on(state: State, now_us: u64) -> bool {
    // Every period divides 2 s, so the phase in each is the phase in 2 s, reduced: one
    // 64-bit remainder, with 32-bit divisions only (a `u64 %` is a call to
    // `__aeabi_uldivmod` on a Cortex-M4, and this runs on every poll).
    let in_2s = rem_u64(now_us, 2_000_000);
    let phase = |period_us: u32| {
        debug_assert!(2_000_000 % period_us == 0);
        in_2s % period_us
    };
    match state {
        State::Idle => phase(2_000_000) < 50_000,
        State::Configured | State::Armed => phase(1_000_000) < 500_000,
        State::Running => true,
        State::Hold => phase(250_000) < 125_000,
        State::Done => {
            let p = phase(2_000_000);
            p < 100_000 || (200_000..300_000).contains(&p)
        }
        State::Retracted => {
            let p = phase(2_000_000);
            p < 100_000 || (200_000..300_000).contains(&p) || (400_000..500_000).contains(&p)
        }
        State::Paused => phase(2_000_000) < 1_000_000,
        State::Fault => phase(100_000) < 50_000,
        State::EStop => phase(100_000) < 20_000,
    }
}

/// `x % m`, exactly, for `m` in `1..2^21`, with 32-bit divisions only (the Cortex-M4's
/// `UDIV`): `x` is folded in from the top, 32 bits then 11, 11 and 10, each step's
/// partial remainder (below `m`) shifted left by at most 11 bits, so below 2^32.
#[must_use]
fn rem_u64(x: u64, m: u32) -> u32 {
    debug_assert!(m > 0 && m < 1 << 21);
    let (hi, lo) = ((x >> 32) as u32, x as u32);
    let mut r = hi % m;
    r = ((r << 11) | (lo >> 21)) % m;
    r = ((r << 11) | ((lo >> 10) & 0x7FF)) % m;
    ((r << 10) | (lo & 0x3FF)) % m
}

/// Pins for a firmware without real lines (host simulation): an input at a fixed level
/// and an output that keeps its last level, both infallible.
pub mod fixed {
    use core::convert::Infallible;

    use embedded_hal::digital::{ErrorType, InputPin, OutputPin};

    /// An input that always reads `self.0` as its level (`true` = high).
    #[derive(Debug, Clone, Copy)]
    pub struct Level(pub bool);

    impl ErrorType for Level {
        type Error = Infallible;
    }

    impl InputPin for Level {
        fn is_high(&mut self) -> Result<bool, Infallible> {
            Ok(self.0)
        }
        fn is_low(&mut self) -> Result<bool, Infallible> {
            Ok(!self.0)
        }
    }

    /// An output that remembers its level.
    #[derive(Debug, Clone, Copy, Default)]
    pub struct Latch(pub bool);

    impl ErrorType for Latch {
        type Error = Infallible;
    }

    impl OutputPin for Latch {
        fn set_low(&mut self) -> Result<(), Infallible> {
            self.0 = false;
            Ok(())
        }
        fn set_high(&mut self) -> Result<(), Infallible> {
            self.0 = true;
            Ok(())
        }
    }

    /// The lines of a firmware with no hardware: E-stop released (active-high, input
    /// low), outputs that remember.
    #[must_use]
    pub fn released() -> super::SafetyLines<Level, Latch, Latch> {
        super::SafetyLines::new(Level(false), super::EStopPolarity::ActiveHigh, Latch(false), Latch(false))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_state_has_a_distinct_blink_code() {
        let states = [
            State::Idle,
            State::Configured,
            State::Running,
            State::Hold,
            State::Done,
            State::Fault,
            State::EStop,
            State::Retracted,
            State::Paused,
        ];
        // Sample 2 s at 10 ms: each pattern's on/off sequence.
        let codes: Vec<Vec<bool>> = states.iter().map(|s| (0..200).map(|k| led_on(*s, k * 10_000)).collect()).collect();
        for (i, a) in codes.iter().enumerate() {
            for b in &codes[i + 1..] {
                assert_ne!(a, b);
            }
        }
        assert_eq!(led_on(State::Armed, 123_456), led_on(State::Configured, 123_456));
        assert!(codes[2].iter().all(|on| *on), "Running is steady on");
    }

    #[test]
    fn the_64_bit_remainder_is_exact() {
        let exact = |x: u64, m: u32| (x % u64::from(m)) as u32;
        let moduli = [1, 2, 3, 7, 100_000, 250_000, 1_000_000, 2_000_000, (1 << 21) - 1];
        let mut xs: Vec<u64> = vec![0, 1, u64::MAX, u64::MAX - 1, 1 << 32, (1 << 32) - 1, 1 << 63];
        // Every bit and its neighbours, and a pseudo-random walk over the whole range.
        for b in 0..64 {
            xs.extend([1u64 << b, (1u64 << b).wrapping_sub(1), (1u64 << b) + 1]);
        }
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for _ in 0..100_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            xs.push(x);
            xs.push(x >> (x % 64));
        }
        for &x in &xs {
            for &m in &moduli {
                assert_eq!(rem_u64(x, m), exact(x, m), "{x} % {m}");
            }
        }
        // Around every multiple of 2 s in the first 10^4 of them, every µs near it.
        for k in 0..10_000u64 {
            for d in 0..3 {
                let x = (k * 2_000_000).wrapping_sub(1).wrapping_add(d);
                assert_eq!(rem_u64(x, 2_000_000), exact(x, 2_000_000));
            }
        }
    }

    #[test]
    fn the_blink_codes_are_the_plain_remainders() {
        // `led_on` as it was written with a 64-bit `%`, over 10 s in 1 ms steps and
        // at times near 2^32 and 2^64 µs.
        let reference = |state: State, now_us: u64| {
            let phase = |period_us: u64| now_us % period_us;
            match state {
                State::Idle => phase(2_000_000) < 50_000,
                State::Configured | State::Armed => phase(1_000_000) < 500_000,
                State::Running => true,
                State::Hold => phase(250_000) < 125_000,
                State::Done => {
                    let p = phase(2_000_000);
                    p < 100_000 || (200_000..300_000).contains(&p)
                }
                State::Retracted => {
                    let p = phase(2_000_000);
                    p < 100_000 || (200_000..300_000).contains(&p) || (400_000..500_000).contains(&p)
                }
                State::Paused => phase(2_000_000) < 1_000_000,
                State::Fault => phase(100_000) < 50_000,
                State::EStop => phase(100_000) < 20_000,
            }
        };
        let states = [
            State::Idle,
            State::Configured,
            State::Armed,
            State::Running,
            State::Hold,
            State::Done,
            State::Retracted,
            State::Fault,
            State::EStop,
            State::Paused,
        ];
        for base in [0u64, (1 << 32) - 5_000_000, u64::MAX - 10_000_000] {
            for k in 0..10_000u64 {
                let t = base + k * 1_000 + k % 7;
                for s in states {
                    assert_eq!(led_on(s, t), reference(s, t), "{s:?} at {t} us");
                }
            }
        }
    }

    #[test]
    fn polarity_and_read_errors() {
        struct Broken;
        impl embedded_hal::digital::ErrorType for Broken {
            type Error = embedded_hal::digital::ErrorKind;
        }
        impl InputPin for Broken {
            fn is_high(&mut self) -> Result<bool, Self::Error> {
                Err(embedded_hal::digital::ErrorKind::Other)
            }
            fn is_low(&mut self) -> Result<bool, Self::Error> {
                Err(embedded_hal::digital::ErrorKind::Other)
            }
        }
        use fixed::{Latch, Level};
        let mut l = SafetyLines::new(Level(true), EStopPolarity::ActiveHigh, Latch(true), Latch(false));
        assert!(l.estop_asserted());
        let (_, enable, _) = l.release();
        assert!(!enable.0, "motion enable is driven low on construction");
        let mut l = SafetyLines::new(Level(true), EStopPolarity::ActiveLow, Latch(false), Latch(false));
        assert!(!l.estop_asserted());
        let mut l = SafetyLines::new(Broken, EStopPolarity::ActiveLow, Latch(false), Latch(false));
        assert!(l.estop_asserted(), "an unreadable E-stop input is asserted");
    }
}
