//! The firmware on QEMU's mps2-an386 (Cortex-M4F with FPU), interrupt- and timer-driven:
//!
//! - UART0's RX and TX interrupts move bytes between the UART and two lock-free queues
//!   (`uart.rs`); the main loop decodes and answers from them.
//! - Timer 0 fires every control period (`clock.rs`); the main loop runs the control
//!   step when it has fired (free-running), or the link watchdog (lockstep).
//! - The main loop sleeps (`wfi`) when there is nothing to do; SysTick wakes it every
//!   10 ms at least, to blink the LED, check the E-stop input and feed the watchdog.
//! - The CMSDK watchdog (`watchdog.rs`) is fed only while `Firmware::watchdog_may_feed`.
//!   Its first expiry raises the NMI, which drives motion-enable low and waits; the
//!   second resets the board.
//! - FPGAIO LED 0 is the status LED, LED 1 the motion-enable line (`fpgaio.rs`).
//! - defmt logs over semihosting; semihosting exit so that a test sees how it ended: 0
//!   after `Shutdown`, 1 after a panic or a HardFault.
//!
//! Run it with `host-sim hil --qemu`, or by hand:
//! `qemu-system-arm -machine mps2-an386 -cpu cortex-m4 -nographic -monitor none
//!  -semihosting-config enable=on,target=native -icount shift=0
//!  -chardev socket,id=u0,host=127.0.0.1,port=PORT,server=off,nodelay=on -serial chardev:u0
//!  -kernel target/thumbv7em-none-eabihf/release/rcm-mps2-an386 | defmt-print -e <same ELF>`.
//!
//! Under `-icount shift=0` one guest instruction is one nanosecond of virtual time and
//! SysTick runs at 25 MHz, so one SysTick tick is 40 instructions: `Telemetry.step_cycles`
//! is then the instruction count of the control step.
#![no_std]
#![no_main]
#![allow(unsafe_code)] // board code: registers, the vector table, the stack paint, handlers

mod clock;
mod fpgaio;
mod key_page;
mod mmio;
#[path = "../shared/tip_record.rs"]
mod tip_record;
mod uart;
mod watchdog;

use core::sync::atomic::Ordering;

use cortex_m::peripheral::NVIC;
use cortex_m_rt::{ExceptionFrame, entry, exception};
use cortex_m_semihosting::debug;
use defmt_semihosting as _;
use firmware::lines::fixed::Level;
use firmware::timing::Durations;
use firmware::{EStopPolarity, Firmware, SafetyLines, SerialLink};
use protocol::{BoardReport, DeviceMessage};

use clock::BoardClock;
use fpgaio::Led;

const RAM_START: usize = 0x2000_0000;
const PAINT: u32 = 0xCCCC_CCCC;

/// Ends the emulation with `status` (QEMU's exit code); waits if semihosting is off.
fn exit(status: debug::ExitStatus) -> ! {
    debug::exit(status);
    loop {
        cortex_m::asm::wfi();
    }
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    fpgaio::motion_off();
    exit(debug::EXIT_FAILURE)
}

/// The watchdog's first expiry: motion off, then wait for its reset.
#[exception]
unsafe fn NonMaskableInt() {
    fpgaio::motion_off();
    loop {
        cortex_m::asm::nop();
    }
}

/// Only wakes the main loop (see `clock.rs`).
#[exception]
fn SysTick() {}

/// Logs where, and the message when it is a plain string: formatting it (`Display` of
/// the `PanicInfo`) pulled in `core::fmt`'s machinery, ~3 KB of flash.
#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    fpgaio::motion_off();
    let (file, line) = info.location().map_or(("?", 0), |l| (l.file(), l.line()));
    let message = info.message().as_str().unwrap_or("(a formatted message)");
    defmt::error!("panic at {=str}:{=u32}: {=str}", file, line, message);
    exit(debug::EXIT_FAILURE)
}

/// A vector-table entry: a handler's address.
#[repr(transparent)]
#[allow(missing_debug_implementations)]
pub struct Vector(unsafe extern "C" fn());

unsafe extern "C" {
    fn DefaultHandler();
}

/// The device interrupts of mps2-an386 (QEMU's `hw/arm/mps2.c`): UART0 RX 0, TX 1,
/// timer 0 at 8; the rest go to the default handler.
#[unsafe(link_section = ".vector_table.interrupts")]
#[unsafe(no_mangle)]
pub static __INTERRUPTS: [Vector; 32] = {
    let mut v = [const { Vector(DefaultHandler) }; 32];
    v[uart::IRQ_RX as usize] = Vector(uart::on_rx);
    v[uart::IRQ_TX as usize] = Vector(uart::on_tx);
    v[clock::IRQ_TIMER0 as usize] = Vector(clock::on_timer0);
    v
};

/// An NVIC interrupt number.
#[derive(Clone, Copy)]
struct Irq(u16);

// SAFETY: the numbers are this board's device interrupts.
unsafe impl cortex_m::interrupt::InterruptNumber for Irq {
    fn number(self) -> u16 {
        self.0
    }
}

unsafe extern "C" {
    /// Top of the stack (initial SP), from the linker script (flip-link puts the stack
    /// at the start of RAM, below .data and .bss).
    static _stack_start: u32;
}

fn stack_top() -> usize {
    // Only the symbol's address is taken, never its value.
    core::ptr::addr_of!(_stack_start) as usize
}

/// Paints the unused stack below the current frame, so the deepest use can be found.
fn paint_stack() {
    let sp = cortex_m::register::msp::read() as usize;
    let mut p = RAM_START;
    while p + 256 < sp {
        // SAFETY: [RAM_START, sp − 256) is stack no frame uses yet.
        unsafe { core::ptr::write_volatile(p as *mut u32, PAINT) };
        p += 4;
    }
}

/// Bytes of stack used at the deepest point since the paint.
fn stack_used() -> u32 {
    let mut p = RAM_START;
    // SAFETY: reading the stack region, word by word.
    while p < stack_top() && unsafe { core::ptr::read_volatile(p as *const u32) } == PAINT {
        p += 4;
    }
    (stack_top() - p) as u32
}

#[cfg(any(feature = "inject-panic", feature = "inject-stall"))]
static TEST_COUNT: core::sync::atomic::AtomicU32 = core::sync::atomic::AtomicU32::new(0);

/// How long the loop keeps polling after the link was last active before it sleeps, µs
/// (lockstep only: a pose is due right after each twist, and waking from `wfi` for each
/// byte costs QEMU dearly; free-running, the loop sleeps at once, so that under
/// `-icount` the idle guest's virtual time keeps up with real time).
const ACTIVE_POLL_US: u64 = 2_000;

type Board = Firmware<SerialLink<uart::Stream>, BoardClock, Level, Led, Led>;

/// The firmware, built where it stays: `Firmware::unstarted` is `const`, so this is the
/// static's initial value and the firmware is never on the stack, at any optimisation
/// level; `main` starts it in place. (Its initial value is not all zero bytes, so it is
/// in `.data`, and its image takes flash: see docs/FIRMWARE.md.) The E-stop input: QEMU
/// models no input the host can drive (see `fpgaio.rs`).
static mut FIRMWARE: Board = Firmware::unstarted(
    // SAFETY: the main context's ends of the UART queues, taken here only.
    SerialLink::new(unsafe { uart::stream() }),
    BoardClock::new(),
    SafetyLines::undriven(
        Level(false),
        EStopPolarity::ActiveHigh,
        Led(fpgaio::MOTION_ENABLE_BIT),
        Led(fpgaio::STATUS_BIT),
    ),
);

/// After `Shutdown`: the board's `Report`, then the emulation ends. Not inlined: the
/// report's frames are not in the main loop's stack frame.
#[inline(never)]
fn shutdown(fw: &mut Board, control_overruns: u32, latency: &Durations) -> ! {
    let report = DeviceMessage::Report(BoardReport {
        stack_used_bytes: stack_used(),
        stack_size_bytes: (stack_top() - RAM_START) as u32,
        rx_overruns: uart::RX_OVERRUNS.load(Ordering::Relaxed),
        tx_frames_dropped: fw.link_mut().io_mut().dropped(),
        control_overruns,
        auth_refused: fw.auth_refused(),
        period: fw.period_stats().stats(),
        pose_to_twist: latency.stats(),
    });
    let _ = fw.send(&report);
    // Until the last byte has left the UART, for at most ~100 ms of instructions.
    for _ in 0..100_000_000u32 {
        if uart::tx_done() {
            break;
        }
        watchdog::feed();
    }
    defmt::info!("shutdown: stack used {} bytes", stack_used());
    exit(debug::EXIT_SUCCESS)
}

/// Starts the firmware with the key page's key. Not inlined: the key's bytes are not in
/// the main loop's stack frame, which is under every other.
#[inline(never)]
fn start(fw: &mut Board) {
    let key = key_page::read();
    if key.is_none() {
        defmt::warn!("no link key at {=u32:#x}: only EStop is taken", key_page::ADDRESS as u32);
    }
    fw.start(key);
}

#[entry]
fn main() -> ! {
    let Some(mut core) = cortex_m::Peripherals::take() else { exit(debug::EXIT_FAILURE) };
    fpgaio::motion_off();
    let fw = &raw mut FIRMWARE;
    // SAFETY: the one reference to `FIRMWARE` ever made: `main` runs once and never
    // returns, and no interrupt handler touches it.
    let fw: &'static mut Board = unsafe { &mut *fw };
    fw.clock_mut().start(&mut core.SYST);
    uart::init();
    start(fw);
    if tip_record::tip_was_inside() {
        defmt::warn!("reset with the tip past the incision point: no new approach until power is cycled");
        fw.assume_tip_inside();
    }
    paint_stack();
    // SAFETY: the handlers are installed in the vector table and their state is set up.
    unsafe {
        NVIC::unmask(Irq(uart::IRQ_RX));
        NVIC::unmask(Irq(uart::IRQ_TX));
        NVIC::unmask(Irq(clock::IRQ_TIMER0));
    }
    watchdog::start();
    defmt::info!("rcm firmware on mps2-an386, protocol {}", protocol::PROTOCOL_VERSION);
    let Ok(()) = fw.boot();

    let mut programmed_period_us = 0u64;
    let mut ticks_served = clock::TIMER_TICKS.load(Ordering::Relaxed);
    let mut control_overruns = 0u32;
    let mut latency = Durations::new();
    // A pose was answered: the last byte of the pose (raw clock) and the number of its
    // twist's frame, whose start the TX interrupt stamps.
    let mut twist_pending: Option<(u32, u32)> = None;
    // The last time a byte arrived or was queued, device µs: the loop polls, rather than
    // sleeps, for a while after (waking from `wfi` per byte costs QEMU dearly).
    let mut last_activity_us = 0u64;
    loop {
        let replies = fw.pose_replies();
        let rx_before = uart::RX_LAST_BYTE_RAW.load(Ordering::Relaxed);
        let Ok(()) = fw.poll();
        if fw.pose_replies() != replies {
            // The twist is the last frame queued; its start is stamped when it starts.
            let frame = uart::TX_FRAMES_QUEUED.load(Ordering::Relaxed);
            twist_pending = Some((uart::RX_AT_LAST_QUEUED.load(Ordering::Relaxed), frame));
        }
        if let Some((rx, frame)) = twist_pending
            && let Some(tx) = uart::frame_start_raw(frame)
        {
            latency.push(clock::ticks_ns(clock::elapsed(rx, tx)));
            twist_pending = None;
        }
        let now_us = firmware::Clock::now_us(fw.clock_mut());
        if uart::RX_LAST_BYTE_RAW.load(Ordering::Relaxed) != rx_before || !uart::tx_idle() {
            last_activity_us = now_us;
        }

        let period_us = fw.app().period_us().unwrap_or(0);
        if period_us != programmed_period_us {
            clock::set_control_period(period_us);
            programmed_period_us = period_us;
            ticks_served = clock::TIMER_TICKS.load(Ordering::Relaxed);
        }
        let ticks = clock::TIMER_TICKS.load(Ordering::Relaxed);
        if ticks != ticks_served {
            control_overruns = control_overruns.saturating_add(ticks.wrapping_sub(ticks_served) - 1);
            ticks_served = ticks;
            #[cfg(feature = "inject-stall")]
            let stalled =
                fw.app().state() == protocol::State::Running && TEST_COUNT.fetch_add(1, Ordering::Relaxed) > 200;
            #[cfg(not(feature = "inject-stall"))]
            let stalled = false;
            if !stalled {
                let Ok(()) = fw.tick();
            }
        }
        #[cfg(feature = "inject-panic")]
        if fw.app().state() == protocol::State::Running && TEST_COUNT.fetch_add(1, Ordering::Relaxed) > 5_000 {
            panic!("injected panic (feature inject-panic)");
        }
        if fw.app().tip_inside() {
            tip_record::record_tip_inside();
        }
        if fw.watchdog_may_feed() {
            watchdog::feed();
        }

        if fw.app().shutdown_requested() {
            shutdown(fw, control_overruns, &latency);
        }

        // Sleep until an interrupt, unless one has left work: checked with interrupts
        // masked, so none can slip in between the check and the `wfi` (a pending one
        // still wakes it).
        let lockstep = fw.app().supervision().is_none_or(|s| s.mode == protocol::Mode::Lockstep);
        if lockstep && now_us.saturating_sub(last_activity_us) < ACTIVE_POLL_US {
            continue;
        }
        cortex_m::interrupt::free(|_| {
            let rx_waiting = embedded_io::ReadReady::read_ready(fw.link_mut().io_mut()).unwrap_or(true);
            if !rx_waiting && clock::TIMER_TICKS.load(Ordering::Relaxed) == ticks_served {
                cortex_m::asm::wfi();
            }
        });
    }
}
