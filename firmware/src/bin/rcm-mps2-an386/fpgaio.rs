//! The FPGA's LEDs on mps2-an386 (FPGAIO LED0 register at 0x4002_8000, bits 0 and 1),
//! as embedded-hal output pins: LED 0 is the status LED, LED 1 stands for the
//! motion-enable line (a real board wires a drive enable there).
//!
//! QEMU's mps2 GPIO blocks are unimplemented and its FPGA buttons read a fixed 0, so the
//! host cannot assert an input pin here: the emulated board's E-stop input is a pin that
//! is always released, and its E-stop is tested over the link (the pin itself is tested
//! in process, through the same `Firmware`).

use core::convert::Infallible;

use embedded_hal::digital::{ErrorType, OutputPin};

const LED0: usize = 0x4002_8000;

/// One LED of the FPGAIO LED register.
pub struct Led(pub u32);

/// A read-modify-write of our own bit: the main context and the fault handlers are the
/// only writers, and a handler only clears.
fn set(bit: u32, on: bool) {
    let v = crate::mmio::read(LED0);
    crate::mmio::write(LED0, if on { v | (1 << bit) } else { v & !(1 << bit) });
}

/// Drives the motion-enable line low: for the panic, HardFault and NMI handlers.
pub fn motion_off() {
    set(MOTION_ENABLE_BIT, false);
}

/// The status LED's bit.
pub const STATUS_BIT: u32 = 0;
/// The motion-enable line's bit.
pub const MOTION_ENABLE_BIT: u32 = 1;

impl ErrorType for Led {
    type Error = Infallible;
}

impl OutputPin for Led {
    fn set_low(&mut self) -> Result<(), Infallible> {
        set(self.0, false);
        Ok(())
    }
    fn set_high(&mut self) -> Result<(), Infallible> {
        set(self.0, true);
        Ok(())
    }
}
