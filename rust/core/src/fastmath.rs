//! A branch-free exp that the compiler vectorizes: the softmax of the guidance loss
//! spends most of its time in exp, and libm's scalar call is several times slower.
//! Accurate to a few ulp on the range used (softmax arguments <= 0).

const LOG2E: f64 = std::f64::consts::LOG2_E;
/// ln 2 split in a high part with trailing zero bits and the remainder (Cody-Waite).
const LN2_HI: f64 = 6.931_471_803_691_238_2e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// 1.5 * 2^52: adding it rounds to an integer held in the low mantissa bits.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// e^x for x in [-708, 709] (clamped outside): 2^k * P(r) with |r| <= ln(2) / 2 and P
/// the Taylor polynomial of degree 13 (truncation error < 1e-17).
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    let x = x.clamp(-708.0, 709.0);
    let t = x * LOG2E + ROUND;
    let k = t - ROUND;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let mut p = 1.0 / 6_227_020_800.0;
    for c in [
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
    ] {
        p = p * r + c;
    }
    // 2^k from the integer in t's low bits: exponent field k + 1023.
    let bits = t.to_bits().wrapping_sub(ROUND.to_bits()).wrapping_add(1023) << 52;
    p * f64::from_bits(bits)
}

#[cfg(test)]
mod tests {
    #[test]
    fn matches_std_exp() {
        let mut worst: f64 = 0.0;
        let n = 200_000;
        for i in 0..=n {
            let x = -708.0 + 720.0 * i as f64 / n as f64;
            let (a, b) = (super::exp(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst < 1e-15, "worst relative error {worst:e}");
        assert_eq!(super::exp(0.0), 1.0);
        assert_eq!(super::exp(f64::NEG_INFINITY), (-708.0f64).exp().max(super::exp(-708.0)));
    }
}

const LOG2E_F32: f32 = std::f32::consts::LOG2_E;
/// ln 2 in f32 as a high part with trailing zero bits and the remainder (Cody-Waite).
const LN2_HI_F32: f32 = 0.693_145_751_953_125;
const LN2_LO_F32: f32 = 1.428_606_765_330_187e-6;
/// 1.5 * 2^23: adding it rounds to an integer held in the low mantissa bits.
const ROUND_F32: f32 = 12_582_912.0;

/// e^x in f32 for x in [-87, 88] (clamped outside), branch-free so that loops over
/// slices vectorize: 2^k * P(r), |r| <= ln(2) / 2, P the Taylor polynomial of degree 7
/// (truncation error < 1e-8, below f32's half ulp).
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let t = x * LOG2E_F32 + ROUND_F32;
    let k = t - ROUND_F32;
    let r = (x - k * LN2_HI_F32) - k * LN2_LO_F32;
    let mut p = 1.0 / 5_040.0;
    for c in [1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = p * r + c;
    }
    let bits = t.to_bits().wrapping_sub(ROUND_F32.to_bits()).wrapping_add(127) << 23;
    p * f32::from_bits(bits)
}
