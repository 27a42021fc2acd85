//! `exp` for kernel exponents, computed with arithmetic only so that it runs four lanes at a time
//! in vector registers ([`super::kernel_sums`]): kernel evaluation is most of the GP's time
//! outside faer, and libm's `exp` is one call per pair.
//!
//! Cody–Waite reduction `x = k ln 2 + r`, `|r| <= ln 2 / 2`, then the degree-13 Taylor polynomial
//! of `e^r` (truncation below 5e-18 relative) and a multiplication by `2^k` built from its bits.
//! Within 2 ulp of `f64::exp` on `[-708, 709]` (tested). Below −708 the result is 0 (`e^-708` is
//! 3e-308, so this flushes only what would be subnormal); NaN stays NaN.

/// `ln 2` split so that `k * LN2_HI` is exact for `|k| < 2^11`.
pub(crate) const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
/// The rest of `ln 2`.
pub(crate) const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76);
/// 1.5 · 2^52: adding it rounds to the nearest integer, kept in the low mantissa bits.
pub(crate) const SHIFT: f64 = 6_755_399_441_055_744.0;
/// Below this the result is flushed to 0.
pub(crate) const MIN_ARG: f64 = -708.0;
/// Taylor coefficients of `e^r`, highest degree (13) first, for Horner's scheme.
pub(crate) const TAYLOR: [f64; 14] = [
    1.0 / 6_227_020_800.0,
    1.0 / 479_001_600.0,
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5_040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    0.5,
    1.0,
    1.0,
];

/// `e^x` for `x <= 709` (see the module docs); 0 below −708. The scalar reference of the
/// vector version in [`super::kernel_sums`].
pub fn exp(x: f64) -> f64 {
    // (not `max`: it would turn NaN into MIN_ARG)
    let xc = if x < MIN_ARG { MIN_ARG } else { x };
    let t = xc * std::f64::consts::LOG2_E + SHIFT;
    let k = t - SHIFT;
    let r = (xc - k * LN2_HI) - k * LN2_LO;
    let mut p = TAYLOR[0];
    for c in &TAYLOR[1..] {
        p = p * r + c;
    }
    // 2^k: the low bits of t hold k (two's complement); move k + 1023 into the exponent field.
    let scale = f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    let y = p * scale;
    if x < MIN_ARG {
        0.0
    } else {
        y
    }
}

#[cfg(test)]
mod tests {
    use super::exp;

    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    #[test]
    fn within_two_ulp_of_libm_over_the_range() {
        let mut worst = 0;
        let n = 2_000_000;
        for i in 0..=n {
            let x = -708.0 + 1417.0 * i as f64 / n as f64;
            worst = worst.max(ulps(exp(x), x.exp()));
        }
        for x in [0.0, -0.0, 1e-300, -1e-300, 0.5 * std::f64::consts::LN_2, -0.3465735902799726] {
            worst = worst.max(ulps(exp(x), x.exp()));
        }
        assert!(worst <= 2, "worst error {worst} ulp");
    }

    #[test]
    fn flushes_below_minus_708_and_keeps_nan() {
        assert_eq!(exp(-708.5), 0.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert!(exp(f64::NAN).is_nan());
        assert_eq!(exp(0.0), 1.0);
    }
}
