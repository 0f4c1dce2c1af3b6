//! The firmware on a Nucleo-F446RE (STM32F446RE, Cortex-M4F at 168 MHz), interrupt- and
//! timer-driven like the emulated board (one design on both, so that QEMU exercises it):
//!
//! - Link: USART2 on PA2 (TX) / PA3 (RX), which the board wires to its ST-LINK's
//!   virtual COM port (`/dev/ttyACM0` on Linux), 115200 baud 8N1; its RXNE and TXE
//!   interrupts move bytes to and from lock-free queues (`serial.rs`). With the feature
//!   `stm32f4-can`, bxCAN1 on PB8 (RX) / PB9 (TX) at 500 kbit/s instead, its FIFO 0 and
//!   TX-mailbox interrupts moving frames (`can.rs`; add a transceiver).
//! - Control period: TIM2 at 1 MHz, auto-reloading every `period_s` (`timer.rs`).
//! - Safety lines (embedded-hal pins): E-stop input PB0 (Arduino A3) with a pull-up,
//!   asserted *high*: wire a normally-closed E-stop chain from PB0 to GND, so that a
//!   pressed button or a broken wire stops the robot (for the bench, a jumper PB0–GND
//!   means "released"). Motion-enable output PA8 (D7), push-pull, high = drive enabled;
//!   fit an external pull-down so it stays low while the MCU is in reset. Status LED PA5
//!   (the green user LED LD2).
//! - Clock: the DWT cycle counter (168 cycles per µs), extended to 64 bits by polling;
//!   `Telemetry.step_cycles` is in CPU cycles.
//! - The independent watchdog (500 ms) is fed only while `Firmware::watchdog_may_feed`.
//! - Logs: defmt over RTT (probe-rs prints them). Panics: the handler below drives
//!   motion-enable low and logs where, then its `udf` lands in the HardFault handler,
//!   which waits for the watchdog's reset.
//!
//! Flash and run: `cargo run --release -p firmware --features board-stm32f4 --bin
//! rcm-stm32f4 --target thumbv7em-none-eabihf` (the runner in `.cargo/config.toml` is
//! probe-rs).
#![no_std]
#![no_main]
#![allow(unsafe_code)] // board code: the PAC in interrupt handlers, the fault handler

#[cfg(feature = "stm32f4-can")]
mod can;
mod key_page;
mod pins;
#[cfg(not(feature = "stm32f4-can"))]
mod serial;
mod timer;
#[path = "../shared/tip_record.rs"]
mod tip_record;

use core::sync::atomic::Ordering;

use cortex_m_rt::{ExceptionFrame, entry, exception};
use defmt_rtt as _;
use firmware::clock::{Direction, Timebase};
use firmware::{Clock, EStopPolarity, Firmware, SafetyLines};
use protocol::{BoardReport, DeviceMessage};
use stm32f4xx_hal::pac;
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::rcc::Config;
use stm32f4xx_hal::watchdog::IndependentWatchdog;

const SYSCLK_HZ: u32 = 168_000_000;

/// CPU cycles a microsecond.
const CYCLES_PER_US: u32 = SYSCLK_HZ / 1_000_000;

/// DWT cycles, extended past the 32-bit wrap (25 s at 168 MHz) by polling often, and
/// converted to µs and ns by a [`Timebase`] (no 64-bit division per read).
struct DwtClock(Timebase<CYCLES_PER_US>);

impl DwtClock {
    const fn new() -> Self {
        Self(Timebase::new(Direction::Up))
    }

    /// Reads the cycle counter.
    fn update(&mut self) -> &Timebase<CYCLES_PER_US> {
        self.0.update(cortex_m::peripheral::DWT::cycle_count());
        &self.0
    }
}

impl Clock for DwtClock {
    fn now_us(&mut self) -> u64 {
        self.update().us()
    }

    fn now_ns(&mut self) -> u64 {
        self.update().ns()
    }

    fn cycles(&mut self) -> u32 {
        cortex_m::peripheral::DWT::cycle_count()
    }
}

/// A fault: motion-enable (PA8) low at once, through the registers (the HAL's pin is
/// owned by the firmware), then wait for the watchdog's reset.
#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    // SAFETY: one write to GPIOA's bit set/reset register, which is atomic.
    unsafe { (*pac::GPIOA::ptr()).bsrr().write(|w| w.br8().set_bit()) };
    loop {
        cortex_m::asm::nop();
    }
}

/// A panic: motion-enable low, the place (and a plain message) logged, then `udf`, which
/// lands in the HardFault handler, as panic-probe's does. (panic-probe formatted the
/// `PanicInfo` with `core::fmt`: ~3 KB of flash.)
#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    // SAFETY: as in `HardFault`.
    unsafe { (*pac::GPIOA::ptr()).bsrr().write(|w| w.br8().set_bit()) };
    let (file, line) = info.location().map_or(("?", 0), |l| (l.file(), l.line()));
    let message = info.message().as_str().unwrap_or("(a formatted message)");
    defmt::error!("panic at {=str}:{=u32}: {=str}", file, line, message);
    cortex_m::asm::udf()
}

#[cfg(not(feature = "stm32f4-can"))]
type Board = Firmware<firmware::SerialLink<serial::Stream>, DwtClock, Estop, Enable, Led>;
#[cfg(feature = "stm32f4-can")]
type Board = Firmware<firmware::CanLink<can::Stream>, DwtClock, Estop, Enable, Led>;

/// PB0, the E-stop input.
type Estop = pins::GpiobIn<0>;
/// PA8, the motion-enable output.
type Enable = pins::GpioaOut<8>;
/// PA5, the status LED (LD2).
type Led = pins::GpioaOut<5>;

/// The link, built at compile time with the firmware.
#[cfg(not(feature = "stm32f4-can"))]
const fn link() -> firmware::SerialLink<serial::Stream> {
    // SAFETY: the main context's ends of the USART queues, for the firmware static only.
    firmware::SerialLink::new(unsafe { serial::stream() })
}

/// The link, built at compile time with the firmware.
#[cfg(feature = "stm32f4-can")]
const fn link() -> firmware::CanLink<can::Stream> {
    // SAFETY: the main context's ends of the CAN queues, for the firmware static only.
    firmware::CanLink::classic(unsafe { can::stream() })
}

/// The firmware, built where it stays: `Firmware::unstarted` is `const`, so this is the
/// static's initial value and the firmware is never on the stack, at any optimisation
/// level; `main` starts it in place.
static mut FIRMWARE: Board = Firmware::unstarted(
    link(),
    DwtClock::new(),
    SafetyLines::undriven(pins::GpiobIn, EStopPolarity::ActiveHigh, pins::GpioaOut, pins::GpioaOut),
);

/// The control loop. A link error is logged and the loop goes on (the protocol detects
/// what was lost).
fn run(fw: &mut Board, watchdog: &mut IndependentWatchdog, tim2_hz: u32) -> ! {
    if tip_record::tip_was_inside() {
        defmt::warn!("reset with the tip past the incision point: no new approach until power is cycled");
        fw.assume_tip_inside();
    }
    if fw.boot().is_err() {
        defmt::warn!("link error at boot");
    }
    defmt::info!("rcm firmware on Nucleo-F446RE, protocol {}", protocol::PROTOCOL_VERSION);
    let mut programmed_period_us = 0u64;
    let mut ticks_served = timer::TICKS.load(Ordering::Relaxed);
    loop {
        if fw.poll().is_err() {
            defmt::warn!("link error");
        }
        let period_us = fw.app().period_us().unwrap_or(0);
        if period_us != programmed_period_us {
            timer::set_control_period(period_us, tim2_hz);
            programmed_period_us = period_us;
            ticks_served = timer::TICKS.load(Ordering::Relaxed);
        }
        let ticks = timer::TICKS.load(Ordering::Relaxed);
        if ticks != ticks_served {
            timer::OVERRUNS.fetch_add(ticks.wrapping_sub(ticks_served) - 1, Ordering::Relaxed);
            ticks_served = ticks;
            if fw.tick().is_err() {
                defmt::warn!("link error");
            }
        }
        if fw.app().tip_inside() {
            tip_record::record_tip_inside();
        }
        if fw.watchdog_may_feed() {
            watchdog.feed();
        }
        if fw.take_shutdown_request() {
            // A real board keeps running: the report, and the session may start again.
            let report = DeviceMessage::Report(BoardReport {
                rx_overruns: rx_overruns(),
                tx_frames_dropped: tx_dropped(fw),
                control_overruns: timer::OVERRUNS.load(Ordering::Relaxed),
                auth_refused: fw.auth_refused(),
                period: fw.period_stats().stats(),
                ..BoardReport::default()
            });
            if fw.send(&report).is_err() {
                defmt::warn!("link error");
            }
        }
    }
}

#[cfg(not(feature = "stm32f4-can"))]
fn rx_overruns() -> u32 {
    serial::RX_OVERRUNS.load(Ordering::Relaxed)
}

#[cfg(feature = "stm32f4-can")]
fn rx_overruns() -> u32 {
    can::RX_OVERRUNS.load(Ordering::Relaxed)
}

#[cfg(not(feature = "stm32f4-can"))]
fn tx_dropped(fw: &mut Board) -> u32 {
    fw.link_mut().io_mut().dropped()
}

#[cfg(feature = "stm32f4-can")]
fn tx_dropped(fw: &mut Board) -> u32 {
    fw.link_mut().can_mut().dropped()
}

#[entry]
fn main() -> ! {
    let (Some(dp), Some(mut cp)) = (pac::Peripherals::take(), cortex_m::Peripherals::take()) else {
        panic!("peripherals taken twice");
    };
    // The Nucleo's ST-LINK feeds an 8 MHz clock to the HSE input (bypass mode).
    let mut rcc = dp.RCC.freeze(Config::hse(8.MHz()).bypass_hse_oscillator().sysclk(SYSCLK_HZ.Hz()));
    cp.DCB.enable_trace();
    cp.DWT.enable_cycle_counter();
    let gpioa = dp.GPIOA.split(&mut rcc);
    let gpiob = dp.GPIOB.split(&mut rcc);
    // Motion enable first, and low: nothing may move before the firmware says so. The
    // HAL sets the pins' modes; the firmware's pins (`pins.rs`) use them from then on.
    let mut enable = gpioa.pa8.into_push_pull_output();
    enable.set_low();
    let _ = gpiob.pb0.into_pull_up_input();
    let _ = gpioa.pa5.into_push_pull_output();
    let tim2_hz = timer::init(dp.TIM2, &mut rcc);
    let mut watchdog = IndependentWatchdog::new(dp.IWDG);
    watchdog.start(500.millis());
    #[cfg(not(feature = "stm32f4-can"))]
    serial::init(dp.USART2, gpioa.pa2, gpioa.pa3, &mut rcc);
    #[cfg(feature = "stm32f4-can")]
    can::init(dp.CAN1, gpiob.pb9, gpiob.pb8, &mut rcc);
    let key = key_page::read();
    if key.is_none() {
        defmt::warn!("no link key at {=u32:#x}: only EStop is taken", key_page::ADDRESS as u32);
    }
    let fw = &raw mut FIRMWARE;
    // SAFETY: the one reference to `FIRMWARE` ever made: `main` runs once and never
    // returns, and no interrupt handler touches it.
    let fw: &'static mut Board = unsafe { &mut *fw };
    fw.start(key);
    #[cfg(not(feature = "stm32f4-can"))]
    serial::unmask();
    #[cfg(feature = "stm32f4-can")]
    can::unmask();
    timer::unmask();
    run(fw, &mut watchdog, tim2_hz)
}
