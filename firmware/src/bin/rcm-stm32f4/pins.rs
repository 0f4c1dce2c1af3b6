//! The safety lines' pins as zero-sized embedded-hal pins on the GPIO registers, so that
//! the firmware holding them is built in its static at compile time (the HAL's pins
//! cannot be made in a `const`). `main` configures them through the HAL first (mode,
//! pull-up) and drops the HAL's pins, which keeps the configuration; these only read
//! IDR and write BSRR afterwards.

use core::convert::Infallible;

use embedded_hal::digital::{ErrorType, InputPin, OutputPin};
use stm32f4xx_hal::pac;

/// A push-pull output of GPIOA, bit `N`.
pub struct GpioaOut<const N: u8>;

/// An input of GPIOB, bit `N`.
pub struct GpiobIn<const N: u8>;

fn gpioa() -> &'static pac::gpioa::RegisterBlock {
    // SAFETY: only BSRR is written through this (one atomic write per change, which
    // touches no other pin), here and in the HardFault handler.
    unsafe { &*pac::GPIOA::ptr() }
}

fn gpiob() -> &'static pac::gpiob::RegisterBlock {
    // SAFETY: only IDR is read through this, which has no side effect.
    unsafe { &*pac::GPIOB::ptr() }
}

impl<const N: u8> ErrorType for GpioaOut<N> {
    type Error = Infallible;
}

impl<const N: u8> OutputPin for GpioaOut<N> {
    fn set_low(&mut self) -> Result<(), Infallible> {
        gpioa().bsrr().write(|w| w.br(N).set_bit());
        Ok(())
    }
    fn set_high(&mut self) -> Result<(), Infallible> {
        gpioa().bsrr().write(|w| w.bs(N).set_bit());
        Ok(())
    }
}

impl<const N: u8> ErrorType for GpiobIn<N> {
    type Error = Infallible;
}

impl<const N: u8> InputPin for GpiobIn<N> {
    fn is_high(&mut self) -> Result<bool, Infallible> {
        Ok(gpiob().idr().read().idr(N).bit_is_set())
    }
    fn is_low(&mut self) -> Result<bool, Infallible> {
        Ok(gpiob().idr().read().idr(N).bit_is_clear())
    }
}
