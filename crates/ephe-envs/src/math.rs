//! The transcendental functions of the tasks' dynamics, policies and rewards: polynomial
//! kernels with Cody-Waite range reduction, used by the scalar and the batched paths alike.
//!
//! Both paths call these same functions, with the same operations in the same order, so a
//! batched episode gives bit for bit the scalar episode's numbers (the tasks are chaotic
//! enough, a bouncing robot above all, that one ulp of difference in a `sin` grows into a
//! different episode). The kernels are branch-free, so they vectorise in the batched loops,
//! and use no fused operation, so they give the same bits on every instruction set.
//! Their accuracy against the platform's libm is tested below: within 2 ulp for `exp`,
//! `sin` and `cos`, 4 ulp (or 3e-16 absolute) for `tanh`.

/// 1.5 * 2^52: adding it rounds a double of magnitude below 2^51 to an integer, which then
/// sits in the low mantissa bits.
const SHIFT: f64 = 6_755_399_441_055_744.0;

/// Rounds to the nearest integer (ties to even) for |x| < 2^51; returns the rounded value
/// and the integer.
#[inline(always)]
fn round_int(x: f64) -> (f64, i64) {
    let t = x + SHIFT;
    let n = (t.to_bits() as i64).wrapping_sub(SHIFT.to_bits() as i64);
    (t - SHIFT, n)
}

/// 1/k! for k = 2..=13, highest first (Horner).
const EXP_TAYLOR: [f64; 12] = [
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
];

/// e^x for one lane: x = n ln 2 + r with |r| <= ln 2 / 2 (ln 2 split in a high part exact
/// under multiplication by n and a low part, as in fdlibm), the Taylor polynomial of e^r to
/// degree 13 (truncation below 1e-17), times 2^n built from its bits. Arguments are clamped
/// to [-708, 709], where the result is normal; NaN stays NaN.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000); // 6.93147180369123816490e-1
    const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76); // 1.90821492927058770002e-10
    let x = x.clamp(-708.0, 709.0);
    let (n, ni) = round_int(x * LOG2E);
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let mut p = EXP_TAYLOR[0];
    for c in &EXP_TAYLOR[1..] {
        p = p * r + c;
    }
    let p = 1.0 + r + r * r * p;
    let scale = f64::from_bits(((ni + 1023) as u64) << 52);
    p * scale
}

/// (-1)^k / (2k+1)! for k = 1..=8, highest first.
const SIN_TAYLOR: [f64; 8] = [
    1.0 / 355_687_428_096_000.0,
    -1.0 / 1_307_674_368_000.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 39_916_800.0,
    1.0 / 362_880.0,
    -1.0 / 5_040.0,
    1.0 / 120.0,
    -1.0 / 6.0,
];

/// (-1)^k / (2k)! for k = 2..=9, highest first.
const COS_TAYLOR: [f64; 8] = [
    -1.0 / 6_402_373_705_728_000.0,
    1.0 / 20_922_789_888_000.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 479_001_600.0,
    -1.0 / 3_628_800.0,
    1.0 / 40_320.0,
    -1.0 / 720.0,
    1.0 / 24.0,
];

/// (sin x, cos x) for one lane: x = n pi/2 + r with |r| <= pi/4 (pi/2 in three parts of 33
/// bits, Cody-Waite, exact for |n| < 2^20, i.e. |x| below about 1.6e6), Taylor polynomials of
/// sin r to degree 17 and cos r to degree 18 (truncation below 1e-19), and the quadrant.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    const FRAC_2_PI: f64 = std::f64::consts::FRAC_2_PI;
    const PIO2_1: f64 = f64::from_bits(0x3FF9_21FB_5440_0000); // 1.57079632673412561417
    const PIO2_2: f64 = f64::from_bits(0x3DD0_B461_1A60_0000); // 6.07710050630396597660e-11
    const PIO2_3: f64 = f64::from_bits(0x3BA3_198A_2E00_0000); // 2.02226624871116645580e-21
    let (n, ni) = round_int(x * FRAC_2_PI);
    let r = ((x - n * PIO2_1) - n * PIO2_2) - n * PIO2_3;
    let r2 = r * r;
    let mut s = SIN_TAYLOR[0];
    for c in &SIN_TAYLOR[1..] {
        s = s * r2 + c;
    }
    let s = r + r * r2 * s;
    let mut c = COS_TAYLOR[0];
    for k in &COS_TAYLOR[1..] {
        c = c * r2 + k;
    }
    let c = 1.0 - 0.5 * r2 + r2 * r2 * c;
    let q = ni & 3;
    let (sin, cos) = if q & 1 == 0 { (s, c) } else { (c, s) };
    let sin = if q & 2 == 0 { sin } else { -sin };
    let cos = if (q + 1) & 2 == 0 { cos } else { -cos };
    (sin, cos)
}

/// Odd Taylor coefficients of tanh, x^3 ... x^33 (from the Bernoulli numbers), highest first.
const TANH_TAYLOR: [f64; 16] = [
    4.294_911_078_273_806e-7,
    -1.059_726_832_010_465_4e-6,
    2.614_771_151_290_754_6e-6,
    -6.451_689_215_655_431e-6,
    1.591_890_506_932_896_4e-5,
    -3.927_832_388_331_683e-5,
    9.691_537_956_929_451e-5,
    -2.391_291_142_435_524_8e-4,
    5.900_274_409_455_86e-4,
    -1.455_834_387_051_318_3e-3,
    3.592_128_036_572_481e-3,
    -8.863_235_529_902_197e-3,
    2.186_948_853_615_520_3e-2,
    -5.396_825_396_825_397e-2,
    1.333_333_333_333_333_3e-1,
    -3.333_333_333_333_333e-1,
];

/// tanh x for one lane: its Taylor series to degree 33 for |x| < 0.5 (truncation below
/// 1e-17), else sign(x) (e - 1) / (e + 1) with e = e^(2|x|), the exponent capped at 40
/// (tanh = 1 in double precision beyond about 19).
#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    let ax = x.abs();
    let x2 = x * x;
    let mut p = TANH_TAYLOR[0];
    for c in &TANH_TAYLOR[1..] {
        p = p * x2 + c;
    }
    let small = x + x * x2 * p;
    let e = exp((2.0 * ax).min(40.0));
    let large = ((e - 1.0) / (e + 1.0)).copysign(x);
    if ax < 0.5 { small } else { large }
}

/// 1/(2k+1) for k = 1..=11, highest first: the series of atanh.
const ATANH_SERIES: [f64; 11] = [
    1.0 / 23.0,
    1.0 / 21.0,
    1.0 / 19.0,
    1.0 / 17.0,
    1.0 / 15.0,
    1.0 / 13.0,
    1.0 / 11.0,
    1.0 / 9.0,
    1.0 / 7.0,
    1.0 / 5.0,
    1.0 / 3.0,
];

/// ln x for one lane, x positive and normal: x = 2^e m with m in [sqrt(1/2), sqrt(2)),
/// ln m = 2 atanh(f) with f = (m - 1) / (m + 1), |f| <= 0.172, its series to degree 23
/// (truncation below 1e-20), plus e ln 2 in the two parts of [`exp`].
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76);
    const MANTISSA: u64 = (1 << 52) - 1;
    let bits = x.to_bits();
    let e = ((bits >> 52) & 0x7FF) as i64 - 1023;
    let m = f64::from_bits((bits & MANTISSA) | (1023 << 52));
    let big = m > std::f64::consts::SQRT_2;
    let m = if big { 0.5 * m } else { m };
    let e = (if big { e + 1 } else { e }) as f64;
    let f = (m - 1.0) / (m + 1.0);
    let f2 = f * f;
    let mut p = ATANH_SERIES[0];
    for c in &ATANH_SERIES[1..] {
        p = p * f2 + c;
    }
    let ln_m = 2.0 * f + 2.0 * f * f2 * p;
    e * LN2_HI + (ln_m + e * LN2_LO)
}

/// Two independent N(0, 1) draws from two uniforms, u1 in (0, 1] and u2 in [0, 1), by the
/// Box-Muller transform: r = sqrt(-2 ln u1), (r cos 2 pi u2, r sin 2 pi u2). Branch-free, so
/// the batched cart-pole draws its noise in SIMD lanes; the scalar cart-pole uses it too.
#[inline(always)]
pub fn normal_pair(u1: f64, u2: f64) -> (f64, f64) {
    let r = (-2.0 * ln(u1)).sqrt();
    let (s, c) = sin_cos(2.0 * std::f64::consts::PI * u2);
    (r * c, r * s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units in the last place (0 for equal values).
    fn ulps(a: f64, b: f64) -> u64 {
        if a == b {
            return 0;
        }
        let (a, b) = (a.to_bits() as i64, b.to_bits() as i64);
        a.abs_diff(b)
    }

    fn grid(lo: f64, hi: f64, n: usize) -> impl Iterator<Item = f64> {
        (0..=n).map(move |i| lo + (hi - lo) * i as f64 / n as f64)
    }

    #[test]
    fn exp_is_within_two_ulp_of_libm() {
        let worst = grid(-700.0, 700.0, 200_001)
            .chain(grid(-1.0, 1.0, 20_001))
            .map(|x| ulps(exp(x), x.exp()))
            .max()
            .unwrap();
        assert!(worst <= 2, "worst {worst} ulp");
        assert_eq!(exp(0.0), 1.0);
        assert!(exp(f64::NAN).is_nan());
        assert!(exp(-1e9) < 1e-300 && exp(-1e9) >= 0.0);
    }

    #[test]
    fn sin_cos_are_within_two_ulp_or_1e_17_of_libm() {
        for x in grid(-400.0, 400.0, 400_001).chain(grid(-1.0, 1.0, 20_001)) {
            let (s, c) = sin_cos(x);
            for (ours, libm) in [(s, x.sin()), (c, x.cos())] {
                // Near a zero of sin or cos the relative error is not meaningful; the
                // absolute error is what the dynamics feel.
                assert!(
                    ulps(ours, libm) <= 2 || (ours - libm).abs() < 1e-17,
                    "x = {x}: {ours} vs {libm}"
                );
            }
        }
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
    }

    #[test]
    fn ln_is_within_two_ulp_of_libm() {
        let worst = grid(1e-16_f64.ln(), 0.0, 200_000)
            .map(f64::exp)
            .chain(grid(0.5, 2.0, 100_000))
            .chain([f64::MIN_POSITIVE, 1.0, 2.0, 1e300])
            .map(|x| (x, ulps(ln(x), x.ln())))
            .max_by_key(|p| p.1)
            .unwrap();
        assert!(worst.1 <= 2, "worst {} ulp at {}", worst.1, worst.0);
        assert_eq!(ln(1.0), 0.0);
    }

    #[test]
    fn box_muller_draws_have_mean_0_and_variance_1() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(3);
        let n = 200_000;
        let (mut s1, mut s2, mut cross) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let (a, b) = normal_pair(1.0 - rng.random::<f64>(), rng.random::<f64>());
            s1 += a + b;
            s2 += a * a + b * b;
            cross += a * b;
        }
        let m = s1 / (2 * n) as f64;
        let v = s2 / (2 * n) as f64 - m * m;
        // Standard errors: 1/sqrt(2n) = 0.0016 for the mean, sqrt(2/(2n)) = 0.0022 for the
        // variance; 4 of them.
        assert!(m.abs() < 0.0064, "mean {m}");
        assert!((v - 1.0).abs() < 0.009, "variance {v}");
        assert!((cross / n as f64).abs() < 0.009, "the pair is correlated");
    }

    #[test]
    fn tanh_is_within_four_ulp_or_3e_16_of_libm() {
        for x in grid(-30.0, 30.0, 600_001).chain(grid(-0.6, 0.6, 60_001)) {
            let (ours, libm) = (tanh(x), x.tanh());
            assert!(
                ulps(ours, libm) <= 4 || (ours - libm).abs() < 3e-16,
                "x = {x}: {ours} vs {libm}"
            );
        }
        assert_eq!(tanh(0.0), 0.0);
        assert_eq!(tanh(50.0), 1.0);
        assert_eq!(tanh(-50.0), -1.0);
    }
}
