//! The firmware on a Nucleo-F446RE (STM32F446RE, Cortex-M4F at 168 MHz).
//!
//! - Link: USART2 on PA2 (TX) / PA3 (RX), which the board wires to its ST-LINK's
//!   virtual COM port (`/dev/ttyACM0` on Linux), 115200 baud 8N1. With the feature
//!   `stm32f4-can`, bxCAN1 on PB8 (RX) / PB9 (TX) at 500 kbit/s instead (add a
//!   transceiver).
//! - Clock: the DWT cycle counter (168 cycles per µs), extended to 64 bits; the step's
//!   cost in `Telemetry.step_cycles` is in CPU cycles.
//! - The independent watchdog resets the MCU if the loop stalls for 500 ms.
//! - Logs: defmt over RTT (probe-rs prints them). Panics: panic-probe.
//!
//! Flash and run: `cargo run --release -p firmware --features board-stm32f4 --bin
//! rcm-stm32f4 --target thumbv7em-none-eabihf` (the runner in `.cargo/config.toml` is
//! probe-rs).
#![no_std]
#![no_main]

#[cfg(not(feature = "stm32f4-can"))]
use core::convert::Infallible;

use cortex_m_rt::entry;
use defmt_rtt as _;
use firmware::{Clock, Firmware};
use panic_probe as _;
use stm32f4xx_hal::pac;
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::rcc::Config;
use stm32f4xx_hal::watchdog::IndependentWatchdog;

const SYSCLK_HZ: u32 = 168_000_000;

/// DWT cycles, extended past the 32-bit wrap (25 s at 168 MHz) by polling often.
struct DwtClock {
    last: u32,
    high: u64,
}

impl DwtClock {
    fn cycles64(&mut self) -> u64 {
        let now = cortex_m::peripheral::DWT::cycle_count();
        if now < self.last {
            self.high += 1 << 32;
        }
        self.last = now;
        self.high | u64::from(now)
    }
}

impl Clock for DwtClock {
    fn now_us(&mut self) -> u64 {
        self.cycles64() / u64::from(SYSCLK_HZ / 1_000_000)
    }

    fn cycles(&mut self) -> u32 {
        cortex_m::peripheral::DWT::cycle_count()
    }
}

/// The HAL's serial port (embedded-hal-nb) seen as an `embedded-io` 0.7 byte stream,
/// polled. Receive errors (overrun, framing) drop the byte; the frame decoder's CRC
/// rejects the damaged frame.
#[cfg(not(feature = "stm32f4-can"))]
struct NbSerial<S> {
    port: S,
    peeked: Option<u8>,
}

#[cfg(not(feature = "stm32f4-can"))]
impl<S> embedded_io::ErrorType for NbSerial<S> {
    type Error = Infallible;
}

#[cfg(not(feature = "stm32f4-can"))]
impl<S: embedded_hal_nb::serial::Read<u8>> embedded_io::ReadReady for NbSerial<S> {
    fn read_ready(&mut self) -> Result<bool, Infallible> {
        if self.peeked.is_none() {
            self.peeked = self.port.read().ok();
        }
        Ok(self.peeked.is_some())
    }
}

#[cfg(not(feature = "stm32f4-can"))]
impl<S: embedded_hal_nb::serial::Read<u8>> embedded_io::Read for NbSerial<S> {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Infallible> {
        let mut n = 0;
        for slot in buf.iter_mut() {
            let Some(b) = self.peeked.take().or_else(|| self.port.read().ok()) else { break };
            *slot = b;
            n += 1;
        }
        Ok(n)
    }
}

#[cfg(not(feature = "stm32f4-can"))]
impl<S: embedded_hal_nb::serial::Write<u8>> embedded_io::Write for NbSerial<S> {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Infallible> {
        for &b in buf {
            let _ = nb::block!(self.port.write(b));
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), Infallible> {
        let _ = nb::block!(self.port.flush());
        Ok(())
    }
}

/// The control loop. A link error (a CAN receive overrun) loses frames, which the
/// protocol detects; it is logged and the loop goes on.
fn run<L: firmware::Link>(fw: &mut Firmware<L, DwtClock>, watchdog: &mut IndependentWatchdog) -> ! {
    if fw.boot().is_err() {
        defmt::warn!("link error at boot");
    }
    defmt::info!("rcm firmware on Nucleo-F446RE, protocol {}", protocol::PROTOCOL_VERSION);
    let mut next_tick_us = 0u64;
    loop {
        watchdog.feed();
        if fw.poll().is_err() {
            defmt::warn!("link error");
        }
        let now = fw.clock_mut().now_us();
        if let Some(period) = fw.app().period_us()
            && now >= next_tick_us
        {
            if fw.tick().is_err() {
                defmt::warn!("link error");
            }
            next_tick_us = now + period.max(1);
        }
    }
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
    let mut watchdog = IndependentWatchdog::new(dp.IWDG);
    watchdog.start(500.millis());
    let clock = DwtClock { last: 0, high: 0 };

    #[cfg(not(feature = "stm32f4-can"))]
    {
        let gpioa = dp.GPIOA.split(&mut rcc);
        let Ok(serial) = dp.USART2.serial((gpioa.pa2, gpioa.pa3), 115_200.bps(), &mut rcc) else {
            panic!("USART2 configuration");
        };
        let link = firmware::SerialLink::new(NbSerial { port: serial, peeked: None });
        let Some(fw) = cortex_m::singleton!(: Firmware<firmware::SerialLink<NbSerial<stm32f4xx_hal::serial::Serial<pac::USART2>>>, DwtClock> = Firmware::new(link, clock))
        else {
            panic!("firmware made twice");
        };
        run(fw, &mut watchdog)
    }
    #[cfg(feature = "stm32f4-can")]
    {
        use bxcan::filter::Mask32;
        let gpiob = dp.GPIOB.split(&mut rcc);
        let can = dp.CAN1.can((gpiob.pb9, gpiob.pb8), &mut rcc);
        // APB1 = 42 MHz: prescaler 6 → 7 MHz, 14 quanta (1 + 11 + 2): 500 kbit/s, 85.7 %.
        let mut can = bxcan::Can::builder(can).set_bit_timing(0x001a_0005).enable();
        can.modify_filters().enable_bank(0, bxcan::Fifo::Fifo0, Mask32::accept_all());
        let link = firmware::CanLink::classic(can);
        let Some(fw) = cortex_m::singleton!(: Firmware<firmware::CanLink<bxcan::Can<stm32f4xx_hal::can::Can<pac::CAN1>>>, DwtClock> = Firmware::new(link, clock))
        else {
            panic!("firmware made twice");
        };
        run(fw, &mut watchdog)
    }
}
