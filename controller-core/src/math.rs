//! The few scalar operations whose cost or flash size the target notices, done the way
//! it can afford, with the bits the host computes.
//!
//! - Square roots go through [`rcm_fpu::sqrtf`]: the FPU's correctly rounded `VSQRT.F32`
//!   on the Cortex-M4F, libm's correctly rounded `sqrtf` on the host; the same bits.
//!   Vector norms use it through [`HwNorm`] instead of nalgebra's `norm()` (which is
//!   `sqrt(norm_squared())` through libm, so the bits are unchanged).
//! - [`clamp`], [`min`] and [`max`] are plain comparisons. `f32::clamp` asserts
//!   `min <= max` and its panic branch alone pulled 24 KB of float formatting into the
//!   firmware; `f32::min`/`max` have NaN rules the controller does not need. For finite
//!   inputs the results are those of the `core` functions.

use nalgebra::Vector3;

/// The correctly rounded square root (hardware on the target).
#[inline(always)]
#[must_use]
pub fn sqrtf(x: f32) -> f32 {
    rcm_fpu::sqrtf(x)
}

/// `x` limited to `[lo, hi]`; for finite `x` and `lo <= hi`, `x.clamp(lo, hi)`.
#[inline(always)]
#[must_use]
pub fn clamp(x: f32, lo: f32, hi: f32) -> f32 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// The smaller of two finite numbers (`a.min(b)`).
#[inline(always)]
#[must_use]
pub fn min(a: f32, b: f32) -> f32 {
    if b < a { b } else { a }
}

/// The larger of two finite numbers (`a.max(b)`).
#[inline(always)]
#[must_use]
pub fn max(a: f32, b: f32) -> f32 {
    if b > a { b } else { a }
}

/// Euclidean norm and normalisation through [`sqrtf`].
pub trait HwNorm {
    /// `‖v‖`, the same bits as nalgebra's `norm()`.
    fn hw_norm(&self) -> f32;
    /// `v/‖v‖`, the same bits as nalgebra's `normalize()`.
    #[must_use]
    fn hw_normalize(&self) -> Self;
}

impl HwNorm for Vector3<f32> {
    #[inline(always)]
    fn hw_norm(&self) -> f32 {
        sqrtf(self.norm_squared())
    }

    #[inline(always)]
    fn hw_normalize(&self) -> Self {
        self / self.hw_norm()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_results_as_core_for_finite_inputs() {
        let mut next = crate::test_rng::uniform(0x1234_5678);
        for _ in 0..10_000 {
            let (x, a, b) = (next() * 3.0, next(), next());
            let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
            assert_eq!(clamp(x, lo, hi).to_bits(), x.clamp(lo, hi).to_bits());
            assert_eq!(min(a, b).to_bits(), a.min(b).to_bits());
            assert_eq!(max(a, b).to_bits(), a.max(b).to_bits());
            let v = Vector3::new(next(), next(), next());
            assert_eq!(v.hw_norm().to_bits(), v.norm().to_bits());
            assert_eq!(v.hw_normalize(), v.normalize());
        }
    }
}
