//! The board's memory-mapped registers: the one place that dereferences their
//! addresses. Every address passed in is a 32-bit device register of mps2-an386 (a
//! constant of the module that owns the device), aligned and always mapped.

use core::ptr::{read_volatile, write_volatile};

/// Reads the register at `address`.
pub fn read(address: usize) -> u32 {
    // SAFETY: see the module doc: a device register, aligned, always mapped.
    unsafe { read_volatile(address as *const u32) }
}

/// Writes `value` to the register at `address`.
pub fn write(address: usize, value: u32) {
    // SAFETY: as for `read`.
    unsafe { write_volatile(address as *mut u32, value) }
}
