//! Sine and cosine in `f32` only, for the rotation angles the controller and the
//! estimator take (a few radians at most).
//!
//! `libm`'s `sinf` and `cosf` evaluate their kernels in `f64` and reduce any argument
//! exactly (`rem_pio2f`, Payne–Hanek beyond 2^28): on the Cortex-M4F, whose FPU is
//! single precision, that is software `f64` and 10 KB of flash. These are Cephes'
//! `sinf`/`cosf`: the argument is reduced by the nearest multiple of π/4 with π/4 in
//! three parts (Cody–Waite, `f32`), then a degree-7 (sine) or degree-8 (cosine)
//! polynomial on [−π/4, π/4]. Every operation is an `f32` add or multiply (no fused
//! multiply–add), so the host and the board compute the same bits.
//!
//! Accuracy (tested against `libm` on the host, `tests` below): within 2 ulp, or 6e-8
//! absolute near a zero of the function, for |x| ≤ 8192 — every angle the crate
//! takes is under 10 rad. The reduction is exact while the multiple of π/4 is below
//! 2^16 (|x| < 51,471); beyond it the error grows with |x|, and from 2^16 rad on the
//! result is only guaranteed to be in [−1, 1] (an angle that large means nothing
//! here). NaN and infinities give NaN.

/// 4/π.
const FOUR_OVER_PI: f32 = 1.273_239_5;
/// π/4 ≈ `DP1 + DP2 + DP3` (Cephes' split); `DP1` and `DP2` have few enough bits that `k·DP1` and
/// `k·DP2` are exact for multiples `k` below 2^16.
const DP1: f32 = 0.785_156_25;
const DP2: f32 = 2.418_756_5e-4;
const DP3: f32 = 3.774_895e-8;
/// Above this |x| (rad) the reduction is no longer exact and the result is limited
/// to [−1, 1].
const EXACT_REDUCTION: f32 = 65_536.0;

/// `sin r` for |r| ≤ π/4.
#[inline(always)]
fn sin_kernel(r: f32) -> f32 {
    let z = r * r;
    ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * r + r
}

/// `cos r` for |r| ≤ π/4.
#[inline(always)]
fn cos_kernel(r: f32) -> f32 {
    let z = r * r;
    ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0
}

/// |x| reduced: `(r, q)` with |x| = q·π/2 + r, |r| ≤ π/4 (about), q mod 4.
#[inline(always)]
fn reduce(ax: f32) -> (f32, u32) {
    // The even multiple of π/4 nearest |x|/(π/4) from below, rounded up to even:
    // that is, the nearest multiple of π/2. Saturating (`as` does) for huge or NaN.
    let mut j = (ax * FOUR_OVER_PI) as u32;
    j = j.wrapping_add(j & 1);
    let y = j as f32;
    let r = ((ax - y * DP1) - y * DP2) - y * DP3;
    (r, (j >> 1) & 3)
}

/// `±1`-limited, for arguments beyond the exact reduction (see the module).
#[inline(always)]
fn bounded(ax: f32, v: f32) -> f32 {
    if !(ax > EXACT_REDUCTION) {
        v
    } else if v > 1.0 {
        1.0
    } else if v >= -1.0 {
        v
    } else {
        // Below −1, or NaN (an ∞ − ∞ in the kernel for |x| near `f32::MAX`).
        -1.0
    }
}

/// The sine of `x` (rad); see the module for its accuracy.
#[must_use]
pub fn sin(x: f32) -> f32 {
    let ax = x.abs();
    let (r, q) = reduce(ax);
    let v = if q & 1 == 0 { sin_kernel(r) } else { cos_kernel(r) };
    let v = if q & 2 == 0 { v } else { -v };
    let v = if x.is_sign_negative() { -v } else { v };
    if ax.is_finite() { bounded(ax, v) } else { f32::NAN }
}

/// The cosine of `x` (rad); see the module for its accuracy.
#[must_use]
pub fn cos(x: f32) -> f32 {
    let ax = x.abs();
    let (r, q) = reduce(ax);
    let v = if q & 1 == 0 { cos_kernel(r) } else { sin_kernel(r) };
    let v = if (q + 1) & 2 == 0 { v } else { -v };
    if ax.is_finite() { bounded(ax, v) } else { f32::NAN }
}

/// `(sin x, cos x)`, one reduction; the same bits as [`sin`] and [`cos`].
#[must_use]
pub fn sin_cos(x: f32) -> (f32, f32) {
    let ax = x.abs();
    let (r, q) = reduce(ax);
    let (s, c) = (sin_kernel(r), cos_kernel(r));
    let (s, c) = if q & 1 == 0 { (s, c) } else { (c, s) };
    let s = if q & 2 == 0 { s } else { -s };
    let s = if x.is_sign_negative() { -s } else { s };
    let c = if (q + 1) & 2 == 0 { c } else { -c };
    if ax.is_finite() { (bounded(ax, s), bounded(ax, c)) } else { (f32::NAN, f32::NAN) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Distance in units in the last place (of the reference), with an absolute floor
    /// of 6e-8 (half an ulp of 1) where the reference is near zero.
    fn err_ok(got: f32, want: f32, ulps: f32) -> bool {
        let d = (f64::from(got) - f64::from(want)).abs();
        let ulp = f64::from(want.abs().max(f32::MIN_POSITIVE)) * f64::from(f32::EPSILON);
        d <= f64::from(ulps) * ulp || d <= 6e-8
    }

    fn check(x: f32) {
        let (s, c) = sin_cos(x);
        assert!(err_ok(sin(x), libm::sinf(x), 2.0), "sin({x}) = {} vs {}", sin(x), libm::sinf(x));
        assert!(err_ok(cos(x), libm::cosf(x), 2.0), "cos({x}) = {} vs {}", cos(x), libm::cosf(x));
        assert_eq!(s.to_bits(), sin(x).to_bits(), "sin_cos({x}).0");
        assert_eq!(c.to_bits(), cos(x).to_bits(), "sin_cos({x}).1");
    }

    #[test]
    fn dense_over_the_used_range() {
        // Every 2^-12 rad over ±16 rad, and every float below 2^-10.
        let mut x = -16.0_f32;
        while x <= 16.0 {
            check(x);
            x += 1.0 / 4096.0;
        }
        let mut b = 0_u32;
        while f32::from_bits(b) < 1.0 / 1024.0 {
            check(f32::from_bits(b));
            check(-f32::from_bits(b));
            b += 997;
        }
    }

    #[test]
    fn special_values() {
        for x in [0.0_f32, -0.0] {
            assert_eq!(sin(x).to_bits(), x.to_bits());
            assert_eq!(cos(x), 1.0);
        }
        for x in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            assert!(sin(x).is_nan() && cos(x).is_nan());
            let (s, c) = sin_cos(x);
            assert!(s.is_nan() && c.is_nan());
        }
    }

    proptest! {
        #[test]
        fn within_two_ulp_to_8192(x in -8192.0_f32..8192.0) {
            check(x);
        }

        #[test]
        fn bounded_everywhere(x in proptest::num::f32::NORMAL | proptest::num::f32::SUBNORMAL) {
            let (s, c) = sin_cos(x);
            prop_assert!((-1.0..=1.0).contains(&s) && (-1.0..=1.0).contains(&c), "{x}: {s} {c}");
            prop_assert!((-1.0..=1.0).contains(&sin(x)) && (-1.0..=1.0).contains(&cos(x)));
        }
    }
}
