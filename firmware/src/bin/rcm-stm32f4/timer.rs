//! TIM2 as the control-period timer: 1 MHz, auto-reload every period, so a late step
//! never moves the later ones (no drift). Its update interrupt only counts ticks.

use core::sync::atomic::{AtomicU32, Ordering};

use stm32f4xx_hal::pac::{self, interrupt};
use stm32f4xx_hal::rcc::{Enable, Rcc, Reset};

/// Periods elapsed since boot (wrapping).
pub static TICKS: AtomicU32 = AtomicU32::new(0);
/// Periods that passed with no control step (the main loop was late).
pub static OVERRUNS: AtomicU32 = AtomicU32::new(0);

fn tim2() -> &'static pac::tim2::RegisterBlock {
    // SAFETY: TIM2 is used only here: by `set_control_period` in the main context, which
    // stops it first, and by its interrupt, which clears its flag.
    unsafe { &*pac::TIM2::ptr() }
}

/// Enables TIM2's clock; returns its input clock, Hz.
pub fn init(_tim2: pac::TIM2, rcc: &mut Rcc) -> u32 {
    pac::TIM2::enable(rcc);
    pac::TIM2::reset(rcc);
    rcc.clocks.timclk1().raw()
}

/// Unmasks TIM2's interrupt.
pub fn unmask() {
    // SAFETY: its handler is defined below and its state is set up.
    unsafe { cortex_m::peripheral::NVIC::unmask(pac::Interrupt::TIM2) };
}

/// Runs TIM2 with a period of `period_us` (0: stops it); `clock_hz` is its input clock.
pub fn set_control_period(period_us: u64, clock_hz: u32) {
    let t = tim2();
    t.cr1().modify(|_, w| w.cen().clear_bit());
    if period_us == 0 {
        return;
    }
    let arr = u32::try_from(period_us).unwrap_or(u32::MAX).saturating_sub(1);
    t.psc().write(|w| w.psc().set((clock_hz / 1_000_000).saturating_sub(1) as u16));
    t.arr().write(|w| w.arr().set(arr));
    // Load PSC and ARR now, without an interrupt for it.
    t.cr1().modify(|_, w| w.urs().set_bit());
    t.egr().write(|w| w.ug().set_bit());
    t.sr().write(|w| w.uif().clear_bit());
    t.dier().modify(|_, w| w.uie().set_bit());
    t.cr1().modify(|_, w| w.cen().set_bit());
}

#[interrupt]
fn TIM2() {
    tim2().sr().write(|w| w.uif().clear_bit());
    TICKS.fetch_add(1, Ordering::Relaxed);
}
