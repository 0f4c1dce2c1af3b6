//! The CMSDK APB watchdog of mps2-an386 (0x4000_8000), clocked at 25 MHz. When its
//! counter first reaches zero it raises its interrupt, wired to the NMI, and reloads; if
//! the interrupt is still set the next time, it resets the board (QEMU resets the whole
//! machine, and the firmware boots again and sends `Ready`). Feeding clears the interrupt
//! and reloads. The main loop feeds it only when `Firmware::watchdog_may_feed` says the
//! loop, the link and the control step all made progress.

const BASE: usize = 0x4000_8000;
const LOAD: usize = 0x00;
const CTRL: usize = 0x08;
const INTCLR: usize = 0x0C;
const LOCK: usize = 0xC00;
const UNLOCK: u32 = 0x1ACC_E551;
/// Interrupt (and counter) enable, reset enable.
const CTRL_ON: u32 = 0b11;

/// Time to the NMI without a feed, s; the reset comes as long again later.
pub const TIMEOUT_S: f32 = 0.5;
const LOAD_TICKS: u32 = (TIMEOUT_S * 25e6) as u32;

fn write(offset: usize, value: u32) {
    crate::mmio::write(BASE + offset, value);
}

/// Starts the watchdog.
pub fn start() {
    write(LOCK, UNLOCK);
    write(LOAD, LOAD_TICKS);
    write(CTRL, CTRL_ON);
    write(LOCK, 0);
}

/// Feeds it: clears its interrupt and reloads the counter.
pub fn feed() {
    write(LOCK, UNLOCK);
    write(INTCLR, 1);
    write(LOCK, 0);
}
