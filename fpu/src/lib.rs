//! # rcm-fpu: the square root of the Cortex-M4F's FPU, safely
//!
//! Why this crate exists. `core` has no `f32::sqrt` without `std`, so a `no_std` crate
//! calls `libm::sqrtf`, and libm has no ARM implementation: on a Cortex-M4F it computes
//! the root in software (about 26 % of an insertion step). The M4F has `VSQRT.F32`,
//! which IEEE 754 requires to be correctly rounded, as libm's `sqrtf` is; so the
//! hardware gives the same bits as the host, and the firmware's twists stay
//! bit-identical to the simulator's.
//!
//! The one `unsafe` block of the controller's arithmetic is here, outside
//! `controller-core` (whose `forbid(unsafe_code)` stays): one instruction, on registers
//! only, reviewed below. Everywhere but a hard-float ARM target, [`sqrtf`] is
//! `libm::sqrtf`.
#![no_std]
#![deny(missing_docs)]
#![cfg_attr(not(all(target_arch = "arm", target_abi = "eabihf")), forbid(unsafe_code))]

// `vsqrt_f32(x)`: one `VSQRT.F32 s0, s0` and a return. A function in assembly, not
// `asm!` in a Rust function: rustc allows the `sreg` register class only with its
// `vfp2` feature, which implies double precision the M4F does not have. `.fpu
// fpv4-sp-d16` tells the assembler the M4F's FPU (single precision, 16 D registers).
// Under the hard-float AAPCS the argument and the result are in `s0`.
#[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
#[allow(unsafe_code)]
mod vsqrt {
    core::arch::global_asm!(
        ".section .text.rcm_fpu_vsqrt_f32,\"ax\",%progbits",
        ".global rcm_fpu_vsqrt_f32",
        ".type rcm_fpu_vsqrt_f32,%function",
        ".fpu fpv4-sp-d16",
        ".thumb_func",
        "rcm_fpu_vsqrt_f32:",
        "    vsqrt.f32 s0, s0",
        "    bx lr",
        ".size rcm_fpu_vsqrt_f32, . - rcm_fpu_vsqrt_f32",
    );
}

#[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
#[allow(unsafe_code)]
unsafe extern "C" {
    /// The assembly above. `safe`: it reads `s0`, writes `s0`, touches no memory and no
    /// other register, for every input bit pattern. It may set FPSCR's cumulative
    /// exception bits (IOC for a negative input, IXC when inexact), which nothing in
    /// this firmware reads. The `eabihf` ABI guarantees an FPU with single-precision
    /// registers (FPv4-SP on the M4F), so the instruction exists.
    safe fn rcm_fpu_vsqrt_f32(x: f32) -> f32;
}

/// The correctly rounded square root of `x` (IEEE 754 `squareRoot`): NaN for `x < 0`
/// or NaN, `−0` for `−0`, `+∞` for `+∞`. The FPU's `VSQRT.F32` on the target.
#[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
#[inline(always)]
#[must_use]
pub fn sqrtf(x: f32) -> f32 {
    rcm_fpu_vsqrt_f32(x)
}

/// The correctly rounded square root of `x`: `libm::sqrtf` off the target.
#[cfg(not(all(target_arch = "arm", target_abi = "eabihf")))]
#[inline(always)]
#[must_use]
pub fn sqrtf(x: f32) -> f32 {
    libm::sqrtf(x)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::sqrtf;
    use proptest::prelude::*;

    /// Correct rounding, checked against f64 (whose root of an f32 is exact enough to
    /// round once more to the nearest f32: 53 ≥ 2·24 + 2 bits).
    fn reference(x: f32) -> f32 {
        (f64::from(x)).sqrt() as f32
    }

    #[test]
    fn special_values() {
        assert_eq!(sqrtf(0.0).to_bits(), 0.0f32.to_bits());
        assert_eq!(sqrtf(-0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(sqrtf(f32::INFINITY), f32::INFINITY);
        assert!(sqrtf(-1.0).is_nan() && sqrtf(f32::NAN).is_nan());
        assert_eq!(sqrtf(4.0), 2.0);
        assert_eq!(sqrtf(f32::MIN_POSITIVE / 4.0), reference(f32::MIN_POSITIVE / 4.0), "subnormal");
    }

    proptest! {
        #[test]
        fn correctly_rounded(bits in 0u32..0x7f80_0000) {
            let x = f32::from_bits(bits);
            prop_assert_eq!(sqrtf(x).to_bits(), reference(x).to_bits());
        }
    }
}
