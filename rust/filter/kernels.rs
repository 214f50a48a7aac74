//! The particle filter's inner kernels: standard normal draws by the
//! ziggurat, and an exponential for the weight update.
//!
//! Both are deterministic functions of their inputs (the draws of the RNG
//! they are given), so the filter's fixed chunks keep its result independent
//! of the thread count.

use std::sync::OnceLock;

use rand::{distr::Open01, Rng, RngCore};

/// The ziggurat's layers (Marsaglia and Tsang, 2000): 256 strips of equal area.
const LAYERS: usize = 256;
/// The right edge of the base strip.
const R: f64 = 3.654_152_885_361_009;
/// The area of each strip under exp(-x^2 / 2).
const V: f64 = 0.004_928_673_233_99;

/// Strip edges x_i (x_0 = V / f(R) the base strip's virtual width, x_256 = 0)
/// and the density f(x_i) at them.
struct Tables {
    x: [f64; LAYERS + 1],
    f: [f64; LAYERS + 1],
}

fn tables() -> &'static Tables {
    static T: OnceLock<Tables> = OnceLock::new();
    T.get_or_init(|| {
        let f = |x: f64| (-0.5 * x * x).exp();
        let mut x = [0.0; LAYERS + 1];
        x[0] = V / f(R);
        x[1] = R;
        for i in 1..LAYERS - 1 {
            x[i + 1] = (-2.0 * (V / x[i] + f(x[i])).ln()).sqrt();
        }
        x[LAYERS] = 0.0;
        let mut fx = [0.0; LAYERS + 1];
        for i in 0..=LAYERS {
            fx[i] = f(x[i]);
        }
        Tables { x, f: fx }
    })
}

/// A standard normal sampler: one 64-bit draw per value on the fast path
/// (about 99 % of draws), the low 8 bits choosing the strip, the high 52 the
/// position in it.
#[derive(Clone, Copy)]
pub struct Normal {
    t: &'static Tables,
}

impl Default for Normal {
    fn default() -> Self {
        Self::new()
    }
}

impl Normal {
    pub fn new() -> Self {
        Self { t: tables() }
    }

    /// One N(0, 1) draw.
    #[inline(always)]
    pub fn sample<R: RngCore + Clone>(&self, rng: &mut R) -> f64 {
        loop {
            let bits = rng.next_u64();
            let i = (bits & 0xff) as usize;
            // Uniform in [-1, 1): 52 bits in the mantissa of [2, 4), minus 3.
            let u = f64::from_bits((bits >> 12) | 0x4000_0000_0000_0000) - 3.0;
            let x = u * self.t.x[i];
            if x.abs() < self.t.x[i + 1] {
                return x;
            }
            // The slow path works on a copy of the generator, written back
            // after it: the generator's address never escapes the fast path,
            // so a caller's local generator stays in registers.
            let mut r = rng.clone();
            let v = self.slow(&mut r, i, u, x);
            *rng = r;
            if let Some(v) = v {
                return v;
            }
        }
    }

    /// The base strip's tail and the wedges (rare).
    #[cold]
    #[inline(never)]
    fn slow<R: RngCore + ?Sized>(&self, rng: &mut R, i: usize, u: f64, x: f64) -> Option<f64> {
        if i == 0 {
            // The tail beyond R (Marsaglia's method).
            loop {
                let a: f64 = rng.sample(Open01);
                let b: f64 = rng.sample(Open01);
                let xt = a.ln() / R;
                let y = b.ln();
                if -2.0 * y >= xt * xt {
                    return Some(if u < 0.0 { xt - R } else { R - xt });
                }
            }
        }
        let t = self.t;
        let uf: f64 = rng.random();
        if t.f[i + 1] + (t.f[i] - t.f[i + 1]) * uf < (-0.5 * x * x).exp() {
            Some(x)
        } else {
            None
        }
    }
}

/// Runs `f` compiled for AVX2 where the CPU has it (x86-64; detected once,
/// then a load and a branch per call), as it is elsewhere: the same IEEE
/// operations in wider registers (no fused multiply-add), so the same values
/// bit for bit. For the loops of a chunk; `f` is inlined into the AVX2 body.
#[inline(always)]
pub(crate) fn wide<T>(f: impl FnOnce() -> T) -> T {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn avx2<T>(f: impl FnOnce() -> T) -> T {
            f()
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            return unsafe { avx2(f) };
        }
    }
    f()
}

/// [`wide`], compiled for AVX-512 (F, DQ, VL, BW) where the CPU has it: the
/// same IEEE operations in still wider registers (no fused multiply-add).
#[inline(always)]
pub(crate) fn wide512<T>(f: impl FnOnce() -> T) -> T {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx512bw,avx2")]
        fn avx512<T>(f: impl FnOnce() -> T) -> T {
            f()
        }
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512dq")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512bw")
        {
            // SAFETY: the CPU has these features, checked just above.
            return unsafe { avx512(f) };
        }
    }
    wide(f)
}

/// ln 2's leading 32 bits (fdlibm's split: e ln2_hi is exact for |e| < 2^20).
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
/// ln 2 - LN2_HI.
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// 1.5 * 2^52: x + SHIFTER - SHIFTER rounds x to an integer (|x| < 2^51),
/// whose low mantissa bits x + SHIFTER keeps.
const SHIFTER: f64 = 6_755_399_441_055_744.0;

/// The polynomial with `coeffs` (highest degree first) at x, by Horner's
/// rule: p = c_0, then p = p x + c_k; unrolled where it is inlined.
#[inline(always)]
fn horner<const N: usize>(x: f64, coeffs: &[f64; N]) -> f64 {
    let mut p = coeffs[0];
    for &c in &coeffs[1..] {
        p = p * x + c;
    }
    p
}

/// exp(x) for x <= 0 (0 below -708, where the result would be subnormal),
/// to within about 2 ulp of the correctly rounded value; branch-free, so a
/// loop over it vectorises. For the weights' exp(l - max).
#[inline(always)]
pub fn exp_nonpositive(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    // Round x / ln 2 to an integer k by the 1.5 * 2^52 trick (SHIFTER).
    let xc = if x < -708.0 { -708.0 } else { x };
    // t = 1.5 * 2^52 + k exactly: its low mantissa bits are 2^51 + k.
    let t = xc * LOG2E + SHIFTER;
    let kf = t - SHIFTER;
    // |r| <= ln 2 / 2 (+ round-off).
    let r = (xc - kf * LN2_HI) - kf * LN2_LO;
    // exp(r) by its Taylor series to r^13 (relative truncation < 1e-17 on |r| <= 0.35), Horner.
    let p = horner(
        r,
        &[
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
        ],
    );
    // 2^k for k in [-1022, 0] by the exponent bits: (2^51 + k + 1023) << 52
    // keeps k + 1023 (in [1, 1023]), from t's bits without a float-to-int
    // conversion, so the lanes stay in vector registers.
    let scale = f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    let y = p * scale;
    if x < -708.0 {
        0.0
    } else {
        y
    }
}

/// ln(x) to within 3 ulp: for positive x (normal or subnormal), -inf
/// at 0, +inf at +inf, NaN below 0 or at NaN; branch-free (the special
/// cases are selects), so a loop over it vectorises. For the likelihoods'
/// log-variances. ln x = e ln 2 + 2 atanh(s), s = (m - 1) / (m + 1), with
/// x = 2^e m and m in [sqrt(1/2), sqrt(2)), so |s| <= 0.1716 and the atanh
/// series s (1 + s^2 / 3 + s^4 / 5 + ...) is within 1e-17 by its 12th term.
#[inline(always)]
pub fn ln_positive(x: f64) -> f64 {
    const TWO_54: f64 = 18_014_398_509_481_984.0;
    const TWO_52: f64 = 4_503_599_627_370_496.0;
    // Subnormals scaled into the normal range first (exactly).
    let small = x < f64::MIN_POSITIVE;
    let xs = if small { x * TWO_54 } else { x };
    let bits = xs.to_bits();
    // The biased exponent as a float without an integer conversion: 2^52 + e_b - 2^52.
    let eb = f64::from_bits(0x4330_0000_0000_0000 | (bits >> 52)) - TWO_52;
    let m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let big = m > std::f64::consts::SQRT_2;
    let m = if big { 0.5 * m } else { m };
    let e = eb - if small { 1023.0 + 54.0 } else { 1023.0 } + if big { 1.0 } else { 0.0 };
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let p = horner(
        s2,
        &[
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
            1.0,
        ],
    );
    // e ln 2_hi is exact (|e| < 2^11, ln 2_hi has 32 bits).
    let y = e * LN2_HI + (e * LN2_LO + 2.0 * s * p);
    if x > 0.0 && x < f64::INFINITY {
        y
    } else if x == 0.0 {
        f64::NEG_INFINITY
    } else if x == f64::INFINITY {
        f64::INFINITY
    } else {
        f64::NAN
    }
}

/// atan2(y, x) to within 3 ulp for finite arguments (NaN for two infinite
/// ones, where the library gives an odd multiple of pi / 4; the signs of
/// zeros as the C library takes them: atan2(+-0, -0) = +-pi, atan2(+-0, +0) =
/// +-0), NaN when either is NaN; branch-free (selects), so a loop over it
/// vectorises. For the bearings' likelihoods. The ratio t = min / max of
/// |y|, |x| in [0, 1] is reduced to |u| <= tan(pi / 8) (u = (t - 1) / (t + 1)
/// and pi / 4 added above tan(pi / 8), in one division of min -+ max), where the Taylor series of atan,
/// u (1 - u^2 / 3 + u^4 / 5 - ...), is within 6e-17 by its 21st term.
#[inline(always)]
pub fn atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
    const TAN_PI_8: f64 = 0.414_213_562_373_095_03;
    let (ax, ay) = (x.abs(), y.abs());
    let swap = ay > ax;
    let num = if swap { ax } else { ay };
    let den = if swap { ay } else { ax };
    // t > tan(pi / 8): u = (t - 1) / (t + 1) = (num - den) / (num + den), one division either way.
    let reduce = num > TAN_PI_8 * den;
    // Halved (exactly) where num + den would overflow.
    let h = if den > 0.25 * f64::MAX { 0.5 } else { 1.0 };
    let q = if reduce { (num * h - den * h) / (num * h + den * h) } else { num / den };
    let u = if den > 0.0 { q } else { 0.0 };
    let u2 = u * u;
    let p = horner(
        u2,
        &[
            1.0 / 41.0,
            -1.0 / 39.0,
            1.0 / 37.0,
            -1.0 / 35.0,
            1.0 / 33.0,
            -1.0 / 31.0,
            1.0 / 29.0,
            -1.0 / 27.0,
            1.0 / 25.0,
            -1.0 / 23.0,
            1.0 / 21.0,
            -1.0 / 19.0,
            1.0 / 17.0,
            -1.0 / 15.0,
            1.0 / 13.0,
            -1.0 / 11.0,
            1.0 / 9.0,
            -1.0 / 7.0,
            1.0 / 5.0,
            -1.0 / 3.0,
            1.0,
        ],
    );
    let a = if reduce { FRAC_PI_4 + u * p } else { u * p };
    let a = if swap { FRAC_PI_2 - a } else { a };
    let a = if x.is_sign_negative() { PI - a } else { a };
    let a = a.copysign(y);
    if x.is_nan() || y.is_nan() {
        f64::NAN
    } else {
        a
    }
}

/// The largest |x| [`sin_cos`] reduces accurately (its three-part pi / 2).
pub const SIN_COS_LIMIT: f64 = 1e5;

/// (sin x, cos x) to within 2 ulp of the library's (absolute 2^-53 near a zero) for |x| <=
/// [`SIN_COS_LIMIT`] (beyond it the reduction loses digits: callers take the
/// library's there); branch-free, so a loop over it vectorises. For the
/// particles' headings. x = k pi / 2 + r by a three-part pi / 2 (Cody and
/// Waite; k pi_1 and k pi_2 exact for |k| < 2^20), |r| <= pi / 4, where the
/// Taylor series of sin and cos are within 1e-19 by r^17 / 17! and
/// r^18 / 18!; the quadrant k mod 4 swaps and negates them.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    const PI2_1: f64 = 1.570_796_326_734_125_6; // pi / 2's leading 32 bits
    const PI2_2: f64 = 6.077_100_506_303_966e-11; // the next 32
    const PI2_3: f64 = 2.022_266_248_795_950_6e-21; // the rest
    let t = x * std::f64::consts::FRAC_2_PI + SHIFTER;
    let k = t - SHIFTER;
    let r = ((x - k * PI2_1) - k * PI2_2) - k * PI2_3;
    let r2 = r * r;
    // -1 / 17!, 1 / 15!, ..., 1 / 3!.
    let sp = horner(
        r2,
        &[
            -1.0 / 355_687_428_096_000.0,
            1.0 / 1_307_674_368_000.0,
            -1.0 / 6_227_020_800.0,
            1.0 / 39_916_800.0,
            -1.0 / 362_880.0,
            1.0 / 5_040.0,
            -1.0 / 120.0,
            1.0 / 6.0,
        ],
    );
    // The sign of r (sin(-0) = -0; sin r has r's sign for |r| <= pi / 4).
    let sin_r = (r - r * r2 * sp).copysign(r);
    // 1 / 18!, -1 / 16!, ..., 1 / 2!.
    let cp = horner(
        r2,
        &[
            1.0 / 6_402_373_705_728_000.0,
            -1.0 / 20_922_789_888_000.0,
            1.0 / 87_178_291_200.0,
            -1.0 / 479_001_600.0,
            1.0 / 3_628_800.0,
            -1.0 / 40_320.0,
            1.0 / 720.0,
            -1.0 / 24.0,
            0.5,
        ],
    );
    let cos_r = 1.0 - r2 * cp;
    // k mod 4 from t's low mantissa bits (t = 1.5 2^52 + k exactly).
    let q = t.to_bits();
    let (s, c) = if q & 1 == 1 { (cos_r, -sin_r) } else { (sin_r, cos_r) };
    let s = if q & 2 == 2 { -s } else { s };
    let c = if q & 2 == 2 { -c } else { c };
    (s, c)
}

/// `e` moved by a multiple of 2 pi into [-pi, pi] (either end for an odd
/// multiple of pi), branch-free: for residuals that enter squared (a
/// bearing's), where [`crate::models::angle::wrap_angle`]'s (-pi, pi] and
/// its exact remainder are not needed. Within half an ulp of the exact
/// remainder for |e| up to about 47 (k 2 pi_hi exact for |k| <= 7), an
/// absolute error below |e| 2^-52 up to 2^51, meaningless beyond: for
/// residuals of wrapped angles (a bearing's lies within 3 pi).
#[inline(always)]
pub fn wrap_residual(e: f64) -> f64 {
    const TAU_HI: f64 = std::f64::consts::TAU;
    const TAU_LO: f64 = 2.449_293_598_294_706_4e-16; // 2 pi - TAU_HI
    let k = (e * (1.0 / TAU_HI) + SHIFTER) - SHIFTER;
    (e - k * TAU_HI) - k * TAU_LO
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::SmallRng, SeedableRng};

    #[test]
    fn the_tables_close_at_zero() {
        let t = tables();
        // The recurrence lands near zero at the top strip: x_255 is small and f(x_255) near 1.
        assert!(t.x[LAYERS - 1] > 0.0 && t.x[LAYERS - 1] < 0.3, "{}", t.x[LAYERS - 1]);
        assert!(t.x.windows(2).skip(1).all(|w| w[0] > w[1]));
        assert!((t.x[2] - 3.449_278_298_560_964).abs() < 1e-12, "{}", t.x[2]);
    }

    #[test]
    fn normal_draws_have_the_standard_moments_and_tails() {
        let mut rng = SmallRng::seed_from_u64(3);
        let z = Normal::new();
        let n = 2_000_000;
        let (mut s1, mut s2, mut s3, mut s4, mut beyond2, mut beyond37) = (0.0, 0.0, 0.0, 0.0, 0usize, 0usize);
        for _ in 0..n {
            let x = z.sample(&mut rng);
            s1 += x;
            s2 += x * x;
            s3 += x * x * x;
            s4 += x * x * x * x;
            beyond2 += usize::from(x.abs() > 2.0);
            beyond37 += usize::from(x.abs() > 3.7);
        }
        let nf = n as f64;
        assert!((s1 / nf).abs() < 4.0 / nf.sqrt(), "mean {}", s1 / nf);
        assert!((s2 / nf - 1.0).abs() < 5.0 * (2.0 / nf).sqrt(), "variance {}", s2 / nf);
        assert!((s3 / nf).abs() < 5.0 * (15.0 / nf).sqrt(), "third moment {}", s3 / nf);
        assert!((s4 / nf - 3.0).abs() < 5.0 * (96.0 / nf).sqrt(), "fourth moment {}", s4 / nf);
        // P(|x| > 2) = 0.0455; P(|x| > 3.7) = 2.16e-4 (the tail beyond the base strip's edge R).
        let p2 = beyond2 as f64 / nf;
        assert!((p2 - 0.045_500).abs() < 5.0 * (0.0455f64 * 0.9545 / nf).sqrt(), "P(|x| > 2) = {p2}");
        let p37 = beyond37 as f64 / nf;
        assert!((p37 - 2.156e-4).abs() < 5.0 * (2.156e-4 / nf).sqrt(), "P(|x| > 3.7) = {p37}");
    }

    #[test]
    fn the_sampler_draws_the_stream_it_drew_on_the_generator_itself() {
        // The sampler as it was (the slow path on the caller's generator), against the copy-and-write-back one.
        let before = |z: &Normal, rng: &mut SmallRng| loop {
            let bits = rng.next_u64();
            let i = (bits & 0xff) as usize;
            let u = f64::from_bits((bits >> 12) | 0x4000_0000_0000_0000) - 3.0;
            let x = u * z.t.x[i];
            if x.abs() < z.t.x[i + 1] {
                return x;
            }
            if let Some(v) = z.slow(rng, i, u, x) {
                return v;
            }
        };
        let z = Normal::new();
        let (mut a, mut b) = (SmallRng::seed_from_u64(12), SmallRng::seed_from_u64(12));
        for _ in 0..300_000 {
            assert_eq!(z.sample(&mut a).to_bits(), before(&z, &mut b).to_bits());
        }
        assert_eq!(a.next_u64(), b.next_u64());
    }

    #[test]
    fn the_exponential_scales_by_the_bits_as_by_the_integer() {
        // 2^k from the shifted sum's bits is 2^k from k converted to an integer.
        const SHIFTER: f64 = 6_755_399_441_055_744.0;
        for k in 0..=300_000 {
            let x = -708.0 * k as f64 / 300_000.0;
            let t = x * std::f64::consts::LOG2_E + SHIFTER;
            let kf = t - SHIFTER;
            assert_eq!(t.to_bits().wrapping_add(1023) << 52, ((kf as i64 + 1023) as u64) << 52, "x = {x}");
        }
        assert!(exp_nonpositive(f64::NAN).is_nan());
    }

    #[test]
    fn the_exponential_matches_the_library_one() {
        let mut worst = 0.0f64;
        for k in 0..=200_000 {
            let x = -708.0 * (k as f64 / 200_000.0).powi(3);
            let (a, b) = (exp_nonpositive(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst < 4.0 * f64::EPSILON, "relative error {worst}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert_eq!(exp_nonpositive(-709.0), 0.0);
        assert_eq!(exp_nonpositive(f64::NEG_INFINITY), 0.0);
    }

    /// The largest |a - b| over the test points, in units of b's ulp (at least 2^-1074).
    fn ulps(a: f64, b: f64) -> f64 {
        if a == b {
            return 0.0;
        }
        let ulp = (f64::from_bits(b.abs().to_bits() + 1) - b.abs()).max(f64::from_bits(1));
        (a - b).abs() / ulp
    }

    #[test]
    fn ln_positive_is_the_log_to_three_ulp_with_its_special_values() {
        let mut rng = SmallRng::seed_from_u64(5);
        let mut worst = 0.0f64;
        for _ in 0..400_000 {
            // Log-uniform over the normal range, and near 1 (where ln is small).
            let e: f64 = rand::Rng::random_range(&mut rng, -1020.0..1020.0);
            for x in [2f64.powf(e), 1.0 + rand::Rng::random_range(&mut rng, -0.3..0.4)] {
                worst = worst.max(ulps(ln_positive(x), x.ln()));
            }
        }
        assert!(worst <= 3.0, "{worst} ulp");
        for x in [1.0, 2.0, 0.5, std::f64::consts::SQRT_2, f64::MIN_POSITIVE, f64::MAX, 1e-310, 5e-324, 0.9999999999999999] {
            assert!(ulps(ln_positive(x), x.ln()) <= 3.0, "ln({x:e}): {} vs {}", ln_positive(x), x.ln());
        }
        assert_eq!(ln_positive(1.0), 0.0);
        assert_eq!(ln_positive(0.0), f64::NEG_INFINITY);
        assert_eq!(ln_positive(f64::INFINITY), f64::INFINITY);
        assert!(ln_positive(-1.0).is_nan() && ln_positive(f64::NAN).is_nan() && ln_positive(-0.0) == f64::NEG_INFINITY);
    }

    #[test]
    fn atan2_is_the_librarys_to_three_ulp_with_its_signs_of_zero() {
        let mut rng = SmallRng::seed_from_u64(6);
        let mut worst = 0.0f64;
        for i in 0..400_000 {
            let scale = if i % 2 == 0 { 1.0 } else { 10f64.powi(rand::Rng::random_range(&mut rng, -300..300)) };
            let y = rand::Rng::random_range(&mut rng, -1.0..1.0) * scale;
            let x = rand::Rng::random_range(&mut rng, -1.0..1.0) * if i % 3 == 0 { scale } else { 1.0 };
            worst = worst.max(ulps(atan2(y, x), y.atan2(x)));
        }
        assert!(worst <= 3.0, "{worst} ulp");
        let special = [
            (0.0, 1.0),
            (-0.0, 1.0),
            (0.0, -1.0),
            (-0.0, -1.0),
            (1.0, 0.0),
            (-1.0, 0.0),
            (0.0, 0.0),
            (-0.0, 0.0),
            (0.0, -0.0),
            (-0.0, -0.0),
            (1.0, 1.0),
            (-1.0, -1.0),
            (1.0, -1.0),
            (3.0, 3.0),
            (1e-300, -1e300),
        ];
        for (y, x) in special {
            let (a, b) = (atan2(y, x), f64::atan2(y, x));
            assert!(ulps(a, b) <= 1.0 && a.is_sign_negative() == b.is_sign_negative(), "atan2({y}, {x}) = {a} vs {b}");
        }
        assert!(atan2(f64::NAN, 1.0).is_nan() && atan2(1.0, f64::NAN).is_nan());
        // Near the overflow threshold (the reduction's sum halved).
        for (y, x) in [(1e308, 1.7e308), (-1.7e308, 1.2e308), (f64::MAX, f64::MAX), (1.7e308, -1e308)] {
            assert!(ulps(atan2(y, x), f64::atan2(y, x)) <= 3.0, "atan2({y:e}, {x:e}) = {} vs {}", atan2(y, x), f64::atan2(y, x));
        }
    }

    #[test]
    fn wrap_residual_is_wrap_angle_up_to_the_end_of_the_interval() {
        let mut rng = SmallRng::seed_from_u64(7);
        for _ in 0..100_000 {
            let e: f64 = rand::Rng::random_range(&mut rng, -40.0..40.0);
            let (a, b) = (wrap_residual(e), crate::models::angle::wrap_angle(e));
            assert!(a.abs() <= std::f64::consts::PI + 1e-15);
            // The same angle: equal, or both at an end (+-pi).
            let d = (a - b).abs();
            assert!(d <= 4e-15 || (d - std::f64::consts::TAU).abs() <= 4e-15, "{e}: {a} vs {b}");
        }
    }

    #[test]
    fn sin_cos_is_the_librarys_to_two_ulp_within_its_limit() {
        let mut rng = SmallRng::seed_from_u64(8);
        let (mut worst_s, mut worst_c) = (0.0f64, 0.0f64);
        // Within 2 ulp, or 2^-53 absolute where the value is near a zero.
        let err = |a: f64, b: f64| ulps(a, b).min((a - b).abs() / f64::EPSILON * 2.0);
        for i in 0..400_000 {
            let x = if i % 2 == 0 {
                rand::Rng::random_range(&mut rng, -7.0..7.0)
            } else {
                rand::Rng::random_range(&mut rng, -SIN_COS_LIMIT..SIN_COS_LIMIT)
            };
            let (s, c) = sin_cos(x);
            let (sl, cl) = x.sin_cos();
            worst_s = worst_s.max(err(s, sl));
            worst_c = worst_c.max(err(c, cl));
        }
        assert!(worst_s <= 2.0 && worst_c <= 2.0, "sin {worst_s} ulp, cos {worst_c} ulp");
        for x in
            [0.0, -0.0, std::f64::consts::FRAC_PI_2, std::f64::consts::PI, -std::f64::consts::PI, 1e-300, 3.0 * std::f64::consts::FRAC_PI_4]
        {
            let ((s, c), (sl, cl)) = (sin_cos(x), x.sin_cos());
            assert!(err(s, sl) <= 2.0 && err(c, cl) <= 2.0, "sin_cos({x}) = ({s}, {c}) vs ({sl}, {cl})");
        }
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        assert!(sin_cos(-0.0).0 == 0.0 && sin_cos(-0.0).0.is_sign_negative());
        assert!(sin_cos(f64::NAN).0.is_nan());
    }
}
