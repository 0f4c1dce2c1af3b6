//! Time on the emulated board, from two CMSDK APB timers (25 MHz, QEMU's `hw/arm/mps2.c`):
//!
//! - Timer 1 (0x4000_1000) is the clock: a 32-bit down counter reloaded from
//!   0xFFFF_FFFF, extended to 64 bits by polling. It wraps every 172 s and the main loop
//!   reads it at least every 10 ms, so no wrap is ever missed, and no interrupt adds to
//!   the count, so no read can race one (an interrupt-counted millisecond plus the
//!   current count did: a step now and then came out 1 ms long or 4 × 10^9 short). A
//!   10 ms SysTick wrapped too often: when QEMU's thread was descheduled for longer than
//!   a wrap, real time passed unseen and the clock lost it.
//! - Timer 0 (0x4000_0000, IRQ 8) is the control-period timer. It reloads itself in
//!   hardware every period, so late steps never move later ones (no drift): its
//!   interrupt only counts ticks for the main loop.
//! - SysTick's interrupt (every 10 ms) does nothing but wake the main loop.

use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use firmware::Clock;
use firmware::clock::{Direction, Timebase};

/// Input clock of SysTick and the APB timers, Hz.
pub const CLOCK_HZ: u32 = 25_000_000;
/// SysTick wakes the main loop this often, ticks (10 ms).
const WAKE_TICKS: u32 = 250_000;
/// Guest instructions per tick under `-icount shift=0` (1 ns each).
const INSTRUCTIONS_PER_TICK: u32 = 1_000_000_000 / CLOCK_HZ;
const NS_PER_TICK: u64 = 1_000_000_000 / CLOCK_HZ as u64;

const TIMER0: usize = 0x4000_0000;
const TIMER1: usize = 0x4000_1000;
const TIMER_CTRL: usize = 0x00;
const TIMER_VALUE: usize = 0x04;
const TIMER_RELOAD: usize = 0x08;
const TIMER_INTCLEAR: usize = 0x0C;
/// Enable.
const TIMER_RUN: u32 = 0b0001;
/// Enable, interrupt enable.
const TIMER_RUN_IRQ: u32 = 0b1001;
/// NVIC number of timer 0.
pub const IRQ_TIMER0: u16 = 8;

/// Control-timer periods elapsed since boot (wrapping), counted by its interrupt.
pub static TIMER_TICKS: AtomicU32 = AtomicU32::new(0);

/// The clock timer's raw value (counts down).
#[must_use]
pub fn raw() -> u32 {
    crate::mmio::read(TIMER1 + TIMER_VALUE)
}

/// Ticks from raw value `earlier` to `later` (less than one wrap, 172 s, apart).
#[must_use]
pub fn elapsed(earlier: u32, later: u32) -> u32 {
    earlier.wrapping_sub(later)
}

/// Ticks to ns.
#[must_use]
pub fn ticks_ns(ticks: u32) -> u64 {
    u64::from(ticks) * NS_PER_TICK
}

/// Ticks of the clock timer a microsecond.
const TICKS_PER_US: u32 = CLOCK_HZ / 1_000_000;

/// The board's clock: timer 1, extended and converted to µs by a [`Timebase`] (no
/// 64-bit division per read).
pub struct BoardClock(Timebase<TICKS_PER_US>);

impl BoardClock {
    /// The clock before [`BoardClock::start`] (`const`, for the firmware's static).
    pub const fn new() -> Self {
        Self(Timebase::new(Direction::Down))
    }

    /// Starts the clock timer, and SysTick as the loop's wake-up; the clock counts from 0.
    pub fn start(&mut self, syst: &mut SYST) {
        timer_write(TIMER1, TIMER_CTRL, 0);
        timer_write(TIMER1, TIMER_RELOAD, u32::MAX);
        timer_write(TIMER1, TIMER_VALUE, u32::MAX);
        timer_write(TIMER1, TIMER_CTRL, TIMER_RUN);
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(WAKE_TICKS - 1);
        syst.clear_current();
        syst.enable_counter();
        syst.enable_interrupt();
        self.0.restart(raw());
    }

    /// Reads the timer.
    fn update(&mut self) -> &Timebase<TICKS_PER_US> {
        self.0.update(raw());
        &self.0
    }
}

impl Clock for BoardClock {
    fn now_us(&mut self) -> u64 {
        self.update().us()
    }

    fn now_ns(&mut self) -> u64 {
        self.update().ticks() * NS_PER_TICK
    }

    /// Straight from the timer (counting down, so negated), with no conversion: a
    /// difference of two is the instructions between them, modulo 2^32.
    fn cycles(&mut self) -> u32 {
        0u32.wrapping_sub(raw()).wrapping_mul(INSTRUCTIONS_PER_TICK)
    }
}

fn timer_write(base: usize, offset: usize, value: u32) {
    crate::mmio::write(base + offset, value);
}

/// Runs timer 0 with a period of `period_us` (0: stops it).
pub fn set_control_period(period_us: u64) {
    timer_write(TIMER0, TIMER_CTRL, 0);
    if period_us == 0 {
        return;
    }
    let ticks = u32::try_from(period_us.saturating_mul(u64::from(TICKS_PER_US))).unwrap_or(u32::MAX);
    // The counter runs RELOAD, RELOAD − 1, …, 0 and interrupts on the way to the next
    // reload: RELOAD + 1 ticks a period.
    timer_write(TIMER0, TIMER_RELOAD, ticks.saturating_sub(1));
    timer_write(TIMER0, TIMER_VALUE, ticks.saturating_sub(1));
    timer_write(TIMER0, TIMER_INTCLEAR, 1);
    timer_write(TIMER0, TIMER_CTRL, TIMER_RUN_IRQ);
}

/// Timer 0 interrupt: one control period has passed.
pub extern "C" fn on_timer0() {
    timer_write(TIMER0, TIMER_INTCLEAR, 1);
    TIMER_TICKS.fetch_add(1, Ordering::Relaxed);
}
