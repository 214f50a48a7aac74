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

/// exp(x) for x <= 0 (0 below -708, where the result would be subnormal),
/// to within about 2 ulp of the correctly rounded value; branch-free, so a
/// loop over it vectorises. For the weights' exp(l - max).
#[inline(always)]
pub fn exp_nonpositive(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000); // ln 2's leading 32 bits (fdlibm)
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76); // the rest
                                                               // Round x / ln 2 to an integer k by the 1.5 * 2^52 trick.
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let xc = if x < -708.0 { -708.0 } else { x };
    // t = 1.5 * 2^52 + k exactly: its low mantissa bits are 2^51 + k.
    let t = xc * LOG2E + SHIFTER;
    let kf = t - SHIFTER;
    // |r| <= ln 2 / 2 (+ round-off).
    let r = (xc - kf * LN2_HI) - kf * LN2_LO;
    // exp(r) by its Taylor series to r^13 (relative truncation < 1e-17 on |r| <= 0.35), Horner.
    let mut p = 1.0 / 6_227_020_800.0;
    p = p * r + 1.0 / 479_001_600.0;
    p = p * r + 1.0 / 39_916_800.0;
    p = p * r + 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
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
}
