//! The firmware on QEMU's mps2-an386 (Cortex-M4F with FPU): the application over UART0,
//! a SysTick clock, defmt logs over semihosting, and semihosting exit so that a test
//! sees how it ended: 0 after `Shutdown`, 1 after a panic or a HardFault.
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
#![allow(unsafe_code)] // board code: registers, the stack paint, exception handlers

mod uart;

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::{ExceptionFrame, entry, exception};
use cortex_m_semihosting::debug;
use defmt_semihosting as _;
use firmware::{Clock, Firmware, SerialLink};
use protocol::DeviceMessage;

/// SysTick input clock of the board, Hz.
const SYSTICK_HZ: u32 = 25_000_000;
/// SysTick is a 24-bit down counter.
const SYSTICK_MASK: u32 = 0x00FF_FFFF;
/// Guest instructions per SysTick tick under `-icount shift=0` (1 ns each).
const INSTRUCTIONS_PER_TICK: u32 = 1_000_000_000 / SYSTICK_HZ;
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
    exit(debug::EXIT_FAILURE)
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    defmt::error!("panic: {}", defmt::Display2Format(info));
    exit(debug::EXIT_FAILURE)
}

/// The free-running 24-bit SysTick, extended to 64 bits by polling: each read adds the
/// ticks since the previous read (modulo 2^24). One register read per call and no
/// interrupt, so no read can race a wrap (an interrupt-counted millisecond plus the
/// current count did: a step now and then came out 1 ms long or 4 × 10^9 short). The
/// main loop reads it far more often than the 0.67 s the counter takes to wrap.
struct BoardClock {
    last: u32,
    ticks: u64,
}

impl BoardClock {
    fn ticks(&mut self) -> u64 {
        let current = cortex_m::peripheral::SYST::get_current() & SYSTICK_MASK;
        // A down counter: elapsed = previous − current (mod 2^24).
        self.ticks += u64::from(self.last.wrapping_sub(current) & SYSTICK_MASK);
        self.last = current;
        self.ticks
    }
}

impl Clock for BoardClock {
    fn now_us(&mut self) -> u64 {
        self.ticks() / u64::from(SYSTICK_HZ / 1_000_000)
    }

    fn cycles(&mut self) -> u32 {
        (self.ticks() as u32).wrapping_mul(INSTRUCTIONS_PER_TICK)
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

#[cfg(feature = "inject-panic")]
use core::sync::atomic::{AtomicU32, Ordering};

#[cfg(feature = "inject-panic")]
static POSES: AtomicU32 = AtomicU32::new(0);

#[entry]
fn main() -> ! {
    let Some(mut core) = cortex_m::Peripherals::take() else { exit(debug::EXIT_FAILURE) };
    core.SYST.set_clock_source(SystClkSource::Core);
    core.SYST.set_reload(SYSTICK_MASK);
    core.SYST.clear_current();
    core.SYST.enable_counter();
    let clock = BoardClock { last: cortex_m::peripheral::SYST::get_current() & SYSTICK_MASK, ticks: 0 };

    // In a static, not in main's frame: the stack measures what the control loop uses.
    let Some(fw) = cortex_m::singleton!(: Firmware<SerialLink<uart::Uart>, BoardClock> =
        Firmware::new(SerialLink::new(uart::Uart::uart0()), clock))
    else {
        exit(debug::EXIT_FAILURE)
    };
    paint_stack();
    defmt::info!("rcm firmware on mps2-an386, protocol {}", protocol::PROTOCOL_VERSION);
    let Ok(()) = fw.boot();
    let mut next_tick_us = 0u64;
    loop {
        let Ok(()) = fw.poll();
        #[cfg(feature = "inject-panic")]
        if fw.app().state() == protocol::State::Running && POSES.fetch_add(1, Ordering::Relaxed) > 5_000 {
            panic!("injected panic (feature inject-panic)");
        }
        let now = fw.clock_mut().now_us();
        if let Some(period) = fw.app().period_us()
            && now >= next_tick_us
        {
            let Ok(()) = fw.tick();
            next_tick_us = now + period.max(1);
        }
        if fw.app().shutdown_requested() {
            let report = DeviceMessage::Report {
                stack_used_bytes: stack_used(),
                stack_size_bytes: (stack_top() - RAM_START) as u32,
            };
            let _ = firmware::Link::send(fw.link_mut(), &report);
            let _ = embedded_io::Write::flush(fw.link_mut().io_mut());
            defmt::info!("shutdown: stack used {} bytes", stack_used());
            exit(debug::EXIT_SUCCESS);
        }
    }
}
