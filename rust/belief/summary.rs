//! One streaming pass over a particle belief: everything the planner needs of
//! the particles besides their mode.
//!
//! A plan needs, of N particles, the MAP (the mode, [`super::grid_mode`]),
//! the scatter about it, and the effective sample size; the MAP's grid needs
//! each axis' range and spread. All of that follows from one pass of sums:
//! the total weight and the sum of squared weights, the first and second
//! moments about a shift point (the first particle, so that the second moment
//! does not cancel), and each axis' minimum and maximum. The scatter about
//! any point p is then S2 - d s1^T - s1 d^T + W d d^T with d = p - shift.
//!
//! The pass runs over fixed chunks of [`CHUNK`] particles, in parallel above
//! [`PARALLEL_MIN`] particles, and the chunks' sums are added in chunk order:
//! the result is the same bits whatever the thread count, and a permutation
//! of the particles changes only the round-off.

use super::pool::{map_chunks, piece};
use nalgebra::{DMatrix, DVector};

use super::map_estimate::dispatch_dim;
use super::particle_belief::ParticleBelief;
use crate::error::{check_finite, check_len, Result};
use crate::filter::kernels::wide512;

/// Particles per chunk of the pass.
pub const CHUNK: usize = 4096;
/// Chunk `c` (of [`CHUNK`] particles, the last one shorter) of row-major
/// `points` (`dim` per row) and their `weights`.
pub(crate) fn chunk<'a>(points: &'a [f64], weights: &'a [f64], dim: usize, c: usize) -> (&'a [f64], &'a [f64]) {
    (piece(points, CHUNK * dim, c), piece(weights, CHUNK, c))
}

/// From this many particles the chunks run in parallel.
pub const PARALLEL_MIN: usize = 32_768;

/// The sums of one pass over a belief (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct BeliefSummary {
    dim: usize,
    len: usize,
    shift: Vec<f64>,
    sums: Sums,
}

/// The weighted sums of a run of particles (a chunk, or all of them).
#[derive(Debug, Clone, PartialEq)]
struct Sums {
    total: f64,
    sum_sq: f64,
    first: Vec<f64>,
    /// Upper triangle, row-major d x d.
    second: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
}

impl Sums {
    /// Adds the sums of the particles that follow.
    fn add(&mut self, next: &Sums) {
        self.total += next.total;
        self.sum_sq += next.sum_sq;
        self.first.iter_mut().zip(&next.first).for_each(|(a, b)| *a += b);
        self.second.iter_mut().zip(&next.second).for_each(|(a, b)| *a += b);
        self.min.iter_mut().zip(&next.min).for_each(|(a, &b)| *a = a.min(b));
        self.max.iter_mut().zip(&next.max).for_each(|(a, &b)| *a = a.max(b));
    }
}

/// Independent accumulator sets of [`chunk_sums_d`]: consecutive particles
/// go to different sets, so the additions do not wait on one another.
const LANES: usize = 8;

/// The sums of one chunk; D = 0 means `dim` at run time (see `dispatch_dim`).
///
/// Particle i goes to a lane by its place in its step of [`LANES`], and each
/// accumulator is an array over the lanes (the lane the innermost index), so
/// that one vector instruction serves the eight lanes (two with AVX2);
/// compiled for AVX-512 or AVX2 where the CPU has it ([`wide512`]: the same
/// operations, the same bits).
fn chunk_sums_d<const D: usize>(dim: usize, points: &[f64], weights: &[f64], shift: &[f64]) -> Sums {
    if D == 0 {
        return chunk_sums_dynamic(dim, points, weights, shift);
    }
    wide512(
        #[inline(always)]
        || chunk_sums_lanes::<D>(points, weights, shift, Simd::best()),
    )
}

/// The instructions of the D = 2 steps.
/// Ordered by width: a CPU that runs one runs those before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Simd {
    /// The portable loop.
    Portable,
    /// [`steps_2d_avx2`].
    Avx2,
    /// [`steps_2d_avx512`].
    Avx512,
}

impl Simd {
    /// The widest this CPU has.
    fn best() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Simd::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Simd::Avx2;
            }
        }
        Simd::Portable
    }

    /// True when the CPU can run `self`.
    fn available(self) -> bool {
        self <= Self::best()
    }
}

/// The lanes' sums of one chunk; the D = 2 steps by `simd` (where the CPU
/// has it: checked here), the same bits as the portable loop.
#[inline(always)]
fn chunk_sums_lanes<const D: usize>(points: &[f64], weights: &[f64], shift: &[f64], simd: Simd) -> Sums {
    const L: usize = LANES;
    let mut sh = [0.0; 4];
    sh[..D].copy_from_slice(&shift[..D]);
    let (mut total, mut sum_sq) = ([0.0; L], [0.0; L]);
    let mut first = [[0.0; L]; 4];
    let mut second = [[0.0; L]; 16];
    let (mut min, mut max) = ([[0.0; L]; 4], [[0.0; L]; 4]);
    for j in 0..D {
        min[j] = [points[j]; L];
        max[j] = [points[j]; L];
    }
    let mut pts = points.chunks_exact(D * L);
    let mut ws = weights.chunks_exact(L);
    // Lane l of a step takes particle order[l] of its eight: for D = 2 the
    // order in which unpacking 4- or 8-wide loads gives x and y apart (and a
    // permutation the weights), the natural order otherwise.
    let order: [usize; L] = if D == 2 { [0, 4, 1, 5, 2, 6, 3, 7] } else { [0, 1, 2, 3, 4, 5, 6, 7] };
    #[cfg(target_arch = "x86_64")]
    if D == 2 && simd != Simd::Portable && simd.available() {
        let steps = weights.len() / L;
        let mut acc = [total, sum_sq, first[0], first[1], second[0], second[1], second[3], min[0], min[1], max[0], max[1]];
        let (p, w) = (&points[..2 * L * steps], &weights[..L * steps]);
        // SAFETY: the CPU has the instructions (checked just above); `p` holds
        // 2 L values and `w` L a step, for `steps` steps.
        unsafe {
            if simd == Simd::Avx512 {
                steps_2d_avx512(p, w, [sh[0], sh[1]], &mut acc)
            } else {
                steps_2d_avx2(p, w, [sh[0], sh[1]], &mut acc)
            }
        };
        [total, sum_sq, first[0], first[1], second[0], second[1], second[3], min[0], min[1], max[0], max[1]] = acc;
        (&mut pts).for_each(drop);
        (&mut ws).for_each(drop);
    }
    for (xs, w) in (&mut pts).zip(&mut ws) {
        let w: [f64; L] = std::array::from_fn(|l| w[order[l]]);
        let mut dev = [[0.0; L]; 4];
        for j in 0..D {
            for l in 0..L {
                let v = xs[order[l] * D + j];
                dev[j][l] = v - sh[j];
                min[j][l] = if v < min[j][l] { v } else { min[j][l] };
                max[j][l] = if v > max[j][l] { v } else { max[j][l] };
            }
        }
        for l in 0..L {
            total[l] += w[l];
            sum_sq[l] += w[l] * w[l];
        }
        for j in 0..D {
            for l in 0..L {
                let wj = w[l] * dev[j][l];
                first[j][l] += wj;
                for k in j..D {
                    second[j * D + k][l] += wj * dev[k][l];
                }
            }
        }
    }
    for (l, (x, &w)) in pts.remainder().chunks_exact(D).zip(ws.remainder()).enumerate() {
        total[l] += w;
        sum_sq[l] += w * w;
        for j in 0..D {
            let v = x[j];
            let dj = v - sh[j];
            min[j][l] = if v < min[j][l] { v } else { min[j][l] };
            max[j][l] = if v > max[j][l] { v } else { max[j][l] };
            let wj = w * dj;
            first[j][l] += wj;
            for k in j..D {
                second[j * D + k][l] += wj * (x[k] - sh[k]);
            }
        }
    }
    let mut out = Sums {
        total: 0.0,
        sum_sq: 0.0,
        first: vec![0.0; D],
        second: vec![0.0; D * D],
        min: (0..D).map(|j| min[j][0]).collect(),
        max: (0..D).map(|j| max[j][0]).collect(),
    };
    for l in 0..L {
        out.total += total[l];
        out.sum_sq += sum_sq[l];
        for j in 0..D {
            out.first[j] += first[j][l];
            out.min[j] = out.min[j].min(min[j][l]);
            out.max[j] = out.max[j].max(max[j][l]);
            for k in j..D {
                out.second[j * D + k] += second[j * D + k][l];
            }
        }
    }
    out
}

/// The steps of [`chunk_sums_lanes`] for D = 2 in AVX2 intrinsics, each
/// accumulator in two registers (lanes 0-3 and 4-7): four loads of eight
/// particles' coordinates unpacked into x and y (lanes in particle order
/// 0, 4, 1, 5 | 2, 6, 3, 7), the weights permuted alike, then the portable
/// loop's operations in its order (no fused multiply-add): the same bits.
/// `acc`: total, sum_sq, first x, first y, second xx, xy, yy, min x, min y,
/// max x, max y, each over the eight lanes.
///
/// # Safety
/// The CPU must have AVX2; `points` must hold twice as many values as
/// `weights` (whole steps of eight particles).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn steps_2d_avx2(points: &[f64], weights: &[f64], shift: [f64; 2], acc: &mut [[f64; LANES]; 11]) {
    use std::arch::x86_64::*;
    let mut r: [[__m256d; 2]; 11] = std::array::from_fn(|i| [_mm256_loadu_pd(acc[i].as_ptr()), _mm256_loadu_pd(acc[i].as_ptr().add(4))]);
    let (sx, sy) = (_mm256_set1_pd(shift[0]), _mm256_set1_pd(shift[1]));
    for (xs, ws) in points.chunks_exact(2 * LANES).zip(weights.chunks_exact(LANES)) {
        let p = xs.as_ptr();
        let (a0, a1, b0, b1) = (_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(4)), _mm256_loadu_pd(p.add(8)), _mm256_loadu_pd(p.add(12)));
        let x = [_mm256_unpacklo_pd(a0, b0), _mm256_unpacklo_pd(a1, b1)];
        let y = [_mm256_unpackhi_pd(a0, b0), _mm256_unpackhi_pd(a1, b1)];
        let (w0, w1) = (_mm256_loadu_pd(ws.as_ptr()), _mm256_loadu_pd(ws.as_ptr().add(4)));
        let (lo, hi) = (_mm256_unpacklo_pd(w0, w1), _mm256_unpackhi_pd(w0, w1));
        let w = [_mm256_permute2f128_pd::<0x20>(lo, hi), _mm256_permute2f128_pd::<0x31>(lo, hi)];
        for h in 0..2 {
            let (x, y, w) = (x[h], y[h], w[h]);
            // min(v, m) is v where v < m, else m: the portable loop's choice.
            r[7][h] = _mm256_min_pd(x, r[7][h]);
            r[8][h] = _mm256_min_pd(y, r[8][h]);
            r[9][h] = _mm256_max_pd(x, r[9][h]);
            r[10][h] = _mm256_max_pd(y, r[10][h]);
            let (dx, dy) = (_mm256_sub_pd(x, sx), _mm256_sub_pd(y, sy));
            r[0][h] = _mm256_add_pd(r[0][h], w);
            r[1][h] = _mm256_add_pd(r[1][h], _mm256_mul_pd(w, w));
            let wx = _mm256_mul_pd(w, dx);
            r[2][h] = _mm256_add_pd(r[2][h], wx);
            r[4][h] = _mm256_add_pd(r[4][h], _mm256_mul_pd(wx, dx));
            r[5][h] = _mm256_add_pd(r[5][h], _mm256_mul_pd(wx, dy));
            let wy = _mm256_mul_pd(w, dy);
            r[3][h] = _mm256_add_pd(r[3][h], wy);
            r[6][h] = _mm256_add_pd(r[6][h], _mm256_mul_pd(wy, dy));
        }
    }
    for (a, v) in acc.iter_mut().zip(r) {
        _mm256_storeu_pd(a.as_mut_ptr(), v[0]);
        _mm256_storeu_pd(a.as_mut_ptr().add(4), v[1]);
    }
}

/// [`steps_2d_avx2`] in AVX-512 intrinsics, an accumulator a register: two
/// loads of eight particles' coordinates unpacked into x and y (the same lane
/// order), the weights permuted alike, the same operations: the same bits.
///
/// # Safety
/// The CPU must have AVX-512F; `points` and `weights` as for [`steps_2d_avx2`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn steps_2d_avx512(points: &[f64], weights: &[f64], shift: [f64; 2], acc: &mut [[f64; LANES]; 11]) {
    use std::arch::x86_64::*;
    let mut r: [__m512d; 11] = std::array::from_fn(|i| _mm512_loadu_pd(acc[i].as_ptr()));
    let (sx, sy) = (_mm512_set1_pd(shift[0]), _mm512_set1_pd(shift[1]));
    let order = _mm512_setr_epi64(0, 4, 1, 5, 2, 6, 3, 7);
    for (xs, ws) in points.chunks_exact(2 * LANES).zip(weights.chunks_exact(LANES)) {
        let (a, b) = (_mm512_loadu_pd(xs.as_ptr()), _mm512_loadu_pd(xs.as_ptr().add(8)));
        let (x, y) = (_mm512_unpacklo_pd(a, b), _mm512_unpackhi_pd(a, b));
        let w = _mm512_permutexvar_pd(order, _mm512_loadu_pd(ws.as_ptr()));
        r[7] = _mm512_min_pd(x, r[7]);
        r[8] = _mm512_min_pd(y, r[8]);
        r[9] = _mm512_max_pd(x, r[9]);
        r[10] = _mm512_max_pd(y, r[10]);
        let (dx, dy) = (_mm512_sub_pd(x, sx), _mm512_sub_pd(y, sy));
        r[0] = _mm512_add_pd(r[0], w);
        r[1] = _mm512_add_pd(r[1], _mm512_mul_pd(w, w));
        let wx = _mm512_mul_pd(w, dx);
        r[2] = _mm512_add_pd(r[2], wx);
        r[4] = _mm512_add_pd(r[4], _mm512_mul_pd(wx, dx));
        r[5] = _mm512_add_pd(r[5], _mm512_mul_pd(wx, dy));
        let wy = _mm512_mul_pd(w, dy);
        r[3] = _mm512_add_pd(r[3], wy);
        r[6] = _mm512_add_pd(r[6], _mm512_mul_pd(wy, dy));
    }
    for (a, v) in acc.iter_mut().zip(r) {
        _mm512_storeu_pd(a.as_mut_ptr(), v);
    }
}

fn chunk_sums_dynamic(d: usize, points: &[f64], weights: &[f64], shift: &[f64]) -> Sums {
    let (mut total, mut sum_sq) = (0.0, 0.0);
    let mut first = vec![0.0; d];
    let mut second = vec![0.0; d * d];
    let mut min = points[..d].to_vec();
    let mut max = points[..d].to_vec();
    let mut dev = vec![0.0; d];
    for (x, &w) in points.chunks_exact(d).zip(weights) {
        total += w;
        sum_sq += w * w;
        for j in 0..d {
            let v = x[j];
            dev[j] = v - shift[j];
            min[j] = min[j].min(v);
            max[j] = max[j].max(v);
        }
        for j in 0..d {
            let wj = w * dev[j];
            first[j] += wj;
            for k in j..d {
                second[j * d + k] += wj * dev[k];
            }
        }
    }
    Sums { total, sum_sq, first, second, min, max }
}

impl BeliefSummary {
    /// The pass over `belief` (O(N d^2), parallel above [`PARALLEL_MIN`] particles).
    pub fn of(belief: &ParticleBelief) -> Self {
        Self::of_points(belief.particles(), belief.weights(), belief.dim())
    }

    /// The pass over row-major `points` (`dim` per row, at least one row) with `weights`.
    pub(crate) fn of_points(points: &[f64], weights: &[f64], dim: usize) -> Self {
        let shift = points[..dim].to_vec();
        let sums = |(p, w): (&[f64], &[f64])| dispatch_dim!(dim, chunk_sums_d(dim, p, w, &shift));
        let partials: Vec<Sums> = if weights.len() >= PARALLEL_MIN {
            // The chunks on the caller and the helpers that join (`map_chunks`),
            // the sums in chunk order.
            map_chunks(weights.len().div_ceil(CHUNK), || (), |c, _| sums(chunk(points, weights, dim, c)))
        } else {
            points.chunks(CHUNK * dim).zip(weights.chunks(CHUNK)).map(sums).collect()
        };
        let mut it = partials.into_iter();
        let mut sums = it.next().expect("at least one particle");
        for p in it {
            sums.add(&p);
        }
        Self { dim, len: weights.len(), shift, sums }
    }

    /// State dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: a summary is of at least one particle.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The sum of the weights (1 to round-off for a belief's normalised weights).
    pub fn total_weight(&self) -> f64 {
        self.sums.total
    }

    /// Effective sample size (sum w)^2 / sum w^2, in [1, N].
    pub fn effective_sample_size(&self) -> f64 {
        (self.sums.total * self.sums.total / self.sums.sum_sq).clamp(1.0, self.len as f64)
    }

    /// The smallest value of every component.
    pub fn min(&self) -> &[f64] {
        &self.sums.min
    }

    /// The largest value of every component.
    pub fn max(&self) -> &[f64] {
        &self.sums.max
    }

    /// Weighted mean.
    pub fn mean(&self) -> DVector<f64> {
        DVector::from_iterator(self.dim, (0..self.dim).map(|j| self.shift[j] + self.sums.first[j] / self.sums.total))
    }

    /// Weighted variance of component `j` about the mean (normalised by the total weight).
    pub fn variance(&self, j: usize) -> f64 {
        let m = self.sums.first[j] / self.sums.total;
        (self.sums.second[j * self.dim + j] / self.sums.total - m * m).max(0.0)
    }

    /// The weighted scatter about `point`, sum_i w_i (x^i - p)(x^i - p)^T, as
    /// [`ParticleBelief::scatter_about`] gives it (to round-off).
    pub fn scatter_about(&self, point: &DVector<f64>) -> Result<DMatrix<f64>> {
        let d = self.dim;
        check_len("scatter point", d, point.len())?;
        check_finite("scatter point", point.as_slice())?;
        let delta: Vec<f64> = (0..d).map(|j| point[j] - self.shift[j]).collect();
        let mut m = DMatrix::zeros(d, d);
        for j in 0..d {
            for k in j..d {
                let v = self.sums.second[j * d + k] - delta[j] * self.sums.first[k] - self.sums.first[j] * delta[k]
                    + self.sums.total * delta[j] * delta[k];
                m[(j, k)] = v;
                m[(k, j)] = v;
            }
        }
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    fn random_belief(n: usize, dim: usize, seed: u64) -> ParticleBelief {
        let mut rng = StdRng::seed_from_u64(seed);
        let p: Vec<f64> = (0..n * dim).map(|i| 3.0 + (i % dim) as f64 + rng.random::<f64>() * 2.0 - 1.0).collect();
        let w: Vec<f64> = (0..n).map(|_| 0.1 + rng.random::<f64>()).collect();
        ParticleBelief::new(p, dim, Some(w)).unwrap()
    }

    #[test]
    fn the_summary_gives_the_direct_passes() {
        for (n, dim) in [(1, 2), (7, 1), (5000, 2), (40_000, 3), (3000, 5)] {
            let b = random_belief(n, dim, 3);
            let s = BeliefSummary::of(&b);
            assert!((s.effective_sample_size() - b.effective_sample_size()).abs() <= 1e-9 * n as f64);
            let mean = b.mean();
            assert!((s.mean() - &mean).amax() < 1e-12);
            for p in [mean.clone(), DVector::from_element(dim, -7.0), DVector::from_column_slice(b.particle(n - 1))] {
                let direct = b.scatter_about(&p).unwrap();
                let fast = s.scatter_about(&p).unwrap();
                assert!((&direct - &fast).amax() <= 1e-10 * direct.amax().max(1.0), "n {n} dim {dim}: {direct} vs {fast}");
            }
            for j in 0..dim {
                let col = b.particles().iter().skip(j).step_by(dim);
                assert_eq!(s.min()[j], col.clone().cloned().fold(f64::INFINITY, f64::min));
                assert_eq!(s.max()[j], col.cloned().fold(f64::NEG_INFINITY, f64::max));
                assert!((s.variance(j) - b.covariance()[(j, j)]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn the_vector_steps_give_the_portable_loops_bits() {
        for simd in [Simd::Avx2, Simd::Avx512].into_iter().filter(|s| s.available()) {
            for n in [1, 3, 7, 8, 9, 15, 4096, 4099] {
                let b = random_belief(n, 2, n as u64);
                let (p, w) = (b.particles(), b.weights());
                let shift = [p[0], p[1]];
                let portable = chunk_sums_lanes::<2>(p, w, &shift, Simd::Portable);
                assert_eq!(chunk_sums_lanes::<2>(p, w, &shift, simd), portable, "{simd:?}, n = {n}");
                // Compiled for the wider registers too.
                assert_eq!(wide512(|| chunk_sums_lanes::<2>(p, w, &shift, Simd::Portable)), portable, "n = {n}");
            }
        }
    }

    #[test]
    fn the_same_bits_whatever_the_thread_count() {
        let b = random_belief(100_000, 2, 5);
        let here = BeliefSummary::of(&b);
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            assert_eq!(pool.install(|| BeliefSummary::of(&b)), here);
        }
    }

    #[test]
    fn bad_points_are_named() {
        let s = BeliefSummary::of(&random_belief(10, 2, 1));
        assert!(s.scatter_about(&DVector::zeros(3)).unwrap_err().to_string().contains("scatter point"));
        assert!(s.scatter_about(&DVector::from_vec(vec![f64::NAN, 0.0])).is_err());
    }
}
