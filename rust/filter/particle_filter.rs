//! The bootstrap particle filter of the closed loop: predict through the
//! motion model with sampled process noise, weight by the observation
//! likelihood (log-weights), resample when the effective sample size drops.
//!
//! Reproducible: the filter owns a seeded RNG; the prediction draws its noise
//! in fixed chunks of particles, each from an RNG seeded by (filter draw,
//! chunk index), and every sum over the particles is taken per chunk and
//! combined in chunk order, so the result is the same with one thread or many.
//!
//! Speed: [`ParticleFilter::step`] runs prediction and weighting in one pass
//! over each chunk (copy, noise, step, log-likelihood, new log-weight and
//! its exponential while the chunk is in cache), then one more pass that
//! resamples (systematic: gathered straight from the unnormalised weights)
//! or normalises. The particles and weights are double-buffered (the filter
//! keeps the second buffers), so nothing N-sized is allocated or copied
//! besides the gather; a failed step swaps the old buffers back.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use rand::{rngs::SmallRng, rngs::StdRng, Rng, SeedableRng};
use rand_distr::StandardNormal;

use super::kernels::{exp_nonpositive, wide, Normal};
use super::resampling::{resample_indices_into, ResamplingScheme};
use crate::belief::map_estimate::dispatch_dim;
use crate::belief::pool::{map_chunks, piece, ChunksMut};
use crate::belief::ParticleBelief;
use crate::error::{check_finite, check_len, BeliefPlanError, Result};
use crate::models::angle::wrap_angle;
use crate::models::{Dynamics, InformationModel};

/// Particles per chunk of parallel work (and per RNG stream).
const CHUNK: usize = 4096;

/// Settings of the particle filter.
///
/// | field | default | meaning |
/// |---|---|---|
/// | `ess_threshold` | 0.5 | resample when ESS / N falls below it; in (0, 1], 1 resamples every step |
/// | `scheme` | systematic | resampling scheme |
/// | `roughening` | 0 | after resampling, jitter with std `roughening * spread_j * N^(-1/d)` per axis (Gordon et al.); 0 is off |
/// | `parallel_threshold` | 20000 | use rayon from this many particles on |
#[derive(Debug, Clone, PartialEq)]
pub struct FilterSettings {
    pub ess_threshold: f64,
    pub scheme: ResamplingScheme,
    pub roughening: f64,
    pub parallel_threshold: usize,
}

impl Default for FilterSettings {
    fn default() -> Self {
        Self { ess_threshold: 0.5, scheme: ResamplingScheme::Systematic, roughening: 0.0, parallel_threshold: 20_000 }
    }
}

impl FilterSettings {
    pub fn validate(&self) -> Result<()> {
        if !(self.ess_threshold > 0.0 && self.ess_threshold <= 1.0) {
            return Err(BeliefPlanError::param("ess_threshold", self.ess_threshold, "must be in (0, 1]"));
        }
        if !(self.roughening >= 0.0 && self.roughening.is_finite()) {
            return Err(BeliefPlanError::param("roughening", self.roughening, "must be finite and >= 0"));
        }
        Ok(())
    }
}

/// What one update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateReport {
    /// ESS / N after weighting, before any resampling.
    pub ess_fraction: f64,
    /// Whether the particles were resampled.
    pub resampled: bool,
    /// log of the average likelihood, log sum_i w_i p(z | x_i) (up to the Gaussian constant).
    pub log_evidence: f64,
}

/// The particle filter (owns its models and a seeded RNG).
#[derive(Debug, Clone)]
pub struct ParticleFilter {
    dynamics: Arc<dyn Dynamics>,
    sensor: Arc<dyn InformationModel>,
    settings: FilterSettings,
    rng: StdRng,
    /// L with L L^T = Q, row-major (noise_dim x noise_dim), and whether it is diagonal.
    factor: Vec<f64>,
    diagonal: bool,
    // Buffers kept between steps (no per-step allocation of N-sized arrays).
    indices: Vec<usize>,
    gather: Vec<f64>,
    /// The particles' second buffer: after a prediction, the particles before it.
    back: Vec<f64>,
    /// The weights' second buffers: the new log-weights, and exp(l - chunk max).
    log_w: Vec<f64>,
    exp_w: Vec<f64>,
    noise: Vec<f64>,
}

/// What one chunk of the weighting pass found.
#[derive(Debug, Clone, Copy)]
struct ChunkStats {
    /// The first particle (overall index) whose prediction is not finite.
    bad_particle: Option<usize>,
    /// The first particle whose log-likelihood is NaN or +inf.
    bad_likelihood: Option<usize>,
    /// The largest new log-weight of the chunk, and the sums of exp(l - max) and of its square.
    max: f64,
    sum: f64,
    sq: f64,
}

/// Resizes `v` to `len` values only when its length differs (its contents are
/// overwritten by the caller); a failed allocation is `OutOfMemory`, not an abort.
fn ensure_len(v: &mut Vec<f64>, len: usize) -> Result<()> {
    if v.len() != len {
        v.clear();
        v.try_reserve_exact(len)
            .map_err(|_| BeliefPlanError::OutOfMemory { what: "the particle filter's buffers".into(), bytes: len.saturating_mul(8) })?;
        v.resize(len, 0.0);
    }
    Ok(())
}

/// One chunk's prediction: noise drawn from the chunk's own stream, then the model's step.
struct Predictor<'a> {
    dynamics: &'a dyn Dynamics,
    u: DVector<f64>,
    factor: &'a [f64],
    diagonal: bool,
    dim: usize,
    noise_dim: usize,
    base: u64,
}

impl Predictor<'_> {
    /// The noise of chunk `index` (`count` particles) into `noise`: w = L xi per particle.
    fn draw(&self, index: usize, count: usize, noise: &mut Vec<f64>) {
        let nw = self.noise_dim;
        // A fast generator per chunk (Xoshiro256++), seeded from the filter's own stream.
        let mut rng = SmallRng::seed_from_u64(self.base ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let z = Normal::new();
        // Every value is overwritten: resized (zeroed) only when the length changes.
        if noise.len() != count * nw {
            noise.clear();
            noise.resize(count * nw, 0.0);
        }
        if self.diagonal {
            let mut diag = [0.0; 8];
            let mut long = Vec::new();
            let diag: &mut [f64] = if nw <= 8 {
                &mut diag[..nw]
            } else {
                long.resize(nw, 0.0);
                &mut long
            };
            for (j, l) in diag.iter_mut().enumerate() {
                *l = self.factor[j * nw + j];
            }
            dispatch_dim!(nw, diagonal_noise(nw, diag, &z, &mut rng, noise));
        } else {
            let mut xi = vec![0.0; nw];
            for wp in noise.chunks_exact_mut(nw) {
                for v in xi.iter_mut() {
                    *v = z.sample(&mut rng);
                }
                for (i, w) in wp.iter_mut().enumerate() {
                    *w = self.factor[i * nw..(i + 1) * nw].iter().zip(&xi).map(|(l, x)| l * x).sum();
                }
            }
        }
    }

    /// Wraps the model's angles; the first non-finite particle (overall index, chunk `index`).
    fn finish(&self, index: usize, chunk: &mut [f64]) -> Option<usize> {
        let d = self.dim;
        let angles = self.dynamics.angles();
        if !angles.is_empty() {
            for p in chunk.chunks_exact_mut(d) {
                for &i in angles {
                    p[i] = wrap_angle(p[i]);
                }
            }
        }
        // A branch-free scan first (it vectorises): v * 0 is a zero (no bits
        // set but the sign's) for a finite v, NaN for an infinite or NaN one;
        // the position only when there is one.
        if wide(
            #[inline(always)]
            || chunk.iter().fold(0u64, |bits, &v| bits | ((v * 0.0).to_bits() << 1)),
        ) == 0
        {
            return None;
        }
        chunk.iter().position(|v| !v.is_finite()).map(|k| index * CHUNK + k / d)
    }

    /// Chunk `index`: `dst` = f(`src`, u, w).
    fn chunk(&self, index: usize, src: &[f64], dst: &mut [f64], noise: &mut Vec<f64>) -> Option<usize> {
        dst.copy_from_slice(src);
        self.draw(index, dst.len() / self.dim, noise);
        self.dynamics.step_particles(dst, &self.u, noise);
        self.finish(index, dst)
    }
}

/// `noise` = L xi for a diagonal L (`diag`, NW entries; 0: `nw` at run time),
/// the draws taken particle by particle, component by component.
#[inline]
fn diagonal_noise<const NW: usize>(nw: usize, diag: &[f64], z: &Normal, rng: &mut SmallRng, noise: &mut [f64]) {
    let nw = if NW == 0 { nw } else { NW };
    let diag = &diag[..nw];
    for wp in noise.chunks_exact_mut(nw) {
        for (w, &l) in wp[..nw].iter_mut().zip(diag) {
            *w = l * z.sample(rng);
        }
    }
}

/// One chunk's weighting: new log-weights `out = lw + log p(z | x)`, and
/// `e = exp(out - chunk max)`.
fn weigh_chunk(
    sensor: &dyn InformationModel,
    z: &[f64],
    index: usize,
    particles: &[f64],
    lw: &[f64],
    out: &mut [f64],
    e: &mut [f64],
) -> ChunkStats {
    // The chunk's log-likelihoods in one call, into `out`, then the new log-weights in place.
    sensor.log_likelihoods(particles, z, out);
    wide(
        #[inline(always)]
        || weights_of_chunk(index, lw, out, e),
    )
}

/// [`weigh_chunk`] after the likelihoods (in `out`): inlined into [`wide`]'s body.
#[inline(always)]
fn weights_of_chunk(index: usize, lw: &[f64], out: &mut [f64], e: &mut [f64]) -> ChunkStats {
    // A NaN or +inf log-likelihood (not below +inf): a branch-free scan (it
    // vectorises), the position only when there is one.
    let is_bad = |ll: f64| !(ll < f64::INFINITY);
    let bad_likelihood = if out.iter().fold(false, |b, &ll| b | is_bad(ll)) {
        out.iter().position(|&ll| is_bad(ll)).map(|k| index * CHUNK + k)
    } else {
        None
    };
    let mut max = f64::NEG_INFINITY;
    for (o, &l) in out.iter_mut().zip(lw) {
        let v = l + *o;
        *o = v;
        max = if v > max { v } else { max };
    }
    let (mut sum, mut sq) = (0.0, 0.0);
    if max > f64::NEG_INFINITY && bad_likelihood.is_none() {
        for (ei, &o) in e.iter_mut().zip(out.iter()) {
            *ei = exp_nonpositive(o - max);
        }
        // Four lanes (a fixed order: the same sum on any thread).
        let (mut s, mut q) = ([0.0; 4], [0.0; 4]);
        let mut lanes = e.chunks_exact(4);
        for c in lanes.by_ref() {
            for j in 0..4 {
                s[j] += c[j];
                q[j] += c[j] * c[j];
            }
        }
        for &v in lanes.remainder() {
            s[0] += v;
            q[0] += v * v;
        }
        sum = (s[0] + s[1]) + (s[2] + s[3]);
        sq = (q[0] + q[1]) + (q[2] + q[3]);
    } else {
        e.fill(0.0);
    }
    ChunkStats { bad_particle: None, bad_likelihood, max, sum, sq }
}

/// Systematic resampling straight from unnormalised weights `e[i] * g[i / CHUNK]`
/// (total `total`, offset `u0`): gathers the chosen particles of `src` into `dst`.
fn systematic_gather<const D: usize>(dim: usize, src: &[f64], e: &[f64], g: &[f64], total: f64, u0: f64, dst: &mut [f64]) {
    let d = if D == 0 { dim } else { D };
    let n = e.len();
    let step = total / n as f64;
    // Output k takes the first particle i < n - 1 whose cumulative weight
    // exceeds t_k = (k + u0) step, else the last one. Walked particle by
    // particle (the cumulative sums and the points t_k the same numbers as an
    // output-major walk gives), chunk by chunk (one factor g per chunk).
    let mut out = dst.chunks_exact_mut(d);
    // The next output: its index as a float (exact), its point.
    let mut kf = 0.0;
    let mut t = u0 * step;
    let mut cum = 0.0;
    let last = n - 1;
    'walk: for (c, (es, ps)) in e[..last].chunks(CHUNK).zip(src.chunks(CHUNK * d)).enumerate() {
        let gc = g[c];
        for (&ei, p) in es.iter().zip(ps.chunks_exact(d)) {
            // 0 + e_0 g_0 is e_0 g_0 exactly (the weights are >= 0).
            cum += ei * gc;
            while t < cum {
                match out.next() {
                    Some(o) => o.copy_from_slice(&p[..d]),
                    None => break 'walk,
                }
                kf += 1.0;
                t = (kf + u0) * step;
            }
        }
    }
    let p = &src[last * d..(last + 1) * d];
    for o in out {
        o.copy_from_slice(p);
    }
}

/// `dst` = the particles of `src` at `indices`.
fn gather_d<const D: usize>(dim: usize, src: &[f64], indices: &[usize], dst: &mut [f64]) {
    let d = if D == 0 { dim } else { D };
    for (out, &i) in dst.chunks_exact_mut(d).zip(indices) {
        out.copy_from_slice(&src[i * d..(i + 1) * d]);
    }
}

impl ParticleFilter {
    pub fn new(dynamics: Arc<dyn Dynamics>, sensor: Arc<dyn InformationModel>, settings: FilterSettings, seed: u64) -> Result<Self> {
        settings.validate()?;
        if sensor.state_dim() != dynamics.state_dim() {
            return Err(BeliefPlanError::shape("sensor state dimension", dynamics.state_dim(), sensor.state_dim()));
        }
        let q = dynamics.process_noise_covariance();
        let nw = q.nrows();
        let diagonal = (0..nw).all(|i| (0..nw).all(|j| i == j || q[(i, j)] == 0.0));
        let noise_factor = if diagonal {
            DMatrix::from_diagonal(&q.diagonal().map(|v| v.max(0.0).sqrt()))
        } else {
            let eig = q.clone().symmetric_eigen();
            &eig.eigenvectors * DMatrix::from_diagonal(&eig.eigenvalues.map(|v| v.max(0.0).sqrt()))
        };
        let factor = (0..nw).flat_map(|i| (0..nw).map(move |j| (i, j))).map(|(i, j)| noise_factor[(i, j)]).collect();
        Ok(Self {
            dynamics,
            sensor,
            settings,
            rng: StdRng::seed_from_u64(seed),
            factor,
            diagonal,
            indices: Vec::new(),
            gather: Vec::new(),
            back: Vec::new(),
            log_w: Vec::new(),
            exp_w: Vec::new(),
            noise: Vec::new(),
        })
    }

    pub fn settings(&self) -> &FilterSettings {
        &self.settings
    }

    fn check_belief(&self, belief: &ParticleBelief) -> Result<()> {
        check_len("belief dimension", self.dynamics.state_dim(), belief.dim())
    }

    fn check_control(&self, belief: &ParticleBelief, u: &[f64]) -> Result<()> {
        self.check_belief(belief)?;
        check_len("control", self.dynamics.control_dim(), u.len())?;
        check_finite("control", u)
    }

    fn check_observation(&self, z: &[f64]) -> Result<()> {
        check_len("observation", self.sensor.observation_dim(), z.len())?;
        check_finite("observation", z)
    }

    /// The prediction's chunk worker, drawing its streams from the filter's RNG.
    fn predictor(&mut self, u: &[f64]) -> (Predictor<'_>, &mut Vec<f64>, &mut Vec<f64>) {
        let base: u64 = self.rng.random();
        let p = Predictor {
            dynamics: self.dynamics.as_ref(),
            u: DVector::from_column_slice(u),
            factor: &self.factor,
            diagonal: self.diagonal,
            dim: self.dynamics.state_dim(),
            noise_dim: self.dynamics.noise_dim(),
            base,
        };
        (p, &mut self.back, &mut self.noise)
    }

    /// Prediction: x_i <- f(x_i, u, w_i), w_i ~ N(0, Q), for every particle.
    /// The noise is drawn chunk by chunk (one RNG stream per chunk), the
    /// particles stepped per chunk, or in one call when the model asks for it
    /// ([`Dynamics::steps_in_one_batch`]): the same result either way.
    pub fn predict(&mut self, belief: &mut ParticleBelief, u: &[f64]) -> Result<()> {
        self.check_control(belief, u)?;
        let (d, n) = (belief.dim(), belief.len());
        let parallel = n >= self.settings.parallel_threshold;
        let one_batch = self.dynamics.steps_in_one_batch();
        let (pred, back, noise) = self.predictor(u);
        ensure_len(back, n * d)?;
        let src = belief.particles();
        let bad = if one_batch {
            // Every chunk's noise, then one call.
            let nw = pred.noise_dim;
            let mut all = std::mem::take(noise);
            all.clear();
            let mut part = Vec::new();
            for (index, c) in src.chunks(CHUNK * d).enumerate() {
                pred.draw(index, c.len() / d, &mut part);
                all.extend_from_slice(&part);
            }
            debug_assert_eq!(all.len(), n * nw);
            back.copy_from_slice(src);
            pred.dynamics.step_particles(back, &pred.u, &all);
            *noise = all;
            pred.finish(0, back)
        } else {
            // One noise buffer per worker, reused from chunk to chunk.
            let work = |noise: &mut Vec<f64>, (index, (dst, src)): (usize, (&mut [f64], &[f64]))| pred.chunk(index, src, dst, noise);
            let found: Vec<Option<usize>> = if parallel {
                let dst = ChunksMut::new(back, CHUNK * d);
                map_chunks(dst.count(), Vec::new, |c, noise| pred.chunk(c, piece(src, CHUNK * d, c), dst.take(c), noise))
            } else {
                back.chunks_mut(CHUNK * d).zip(src.chunks(CHUNK * d)).enumerate().map(|item| work(noise, item)).collect()
            };
            found.into_iter().flatten().next()
        };
        if let Some(index) = bad {
            // The belief still holds the old particles.
            return Err(BeliefPlanError::NonFinite {
                what: "predicted particles (the motion model diverged; the belief was left unchanged)".into(),
                index,
            });
        }
        // The back buffer now holds the particles before the prediction.
        belief.swap_particles(&mut self.back);
        Ok(())
    }

    /// Log-likelihood of `z` at every particle.
    pub fn log_likelihoods(&self, belief: &ParticleBelief, z: &[f64]) -> Result<Vec<f64>> {
        let mut out = Vec::new();
        self.log_likelihoods_into(belief, z, &mut out)?;
        Ok(out)
    }

    fn log_likelihoods_into(&self, belief: &ParticleBelief, z: &[f64], out: &mut Vec<f64>) -> Result<()> {
        self.check_belief(belief)?;
        self.check_observation(z)?;
        let d = belief.dim();
        let sensor = self.sensor.as_ref();
        out.clear();
        out.resize(belief.len(), 0.0);
        let work = |(xs, ls): (&[f64], &mut [f64])| sensor.log_likelihoods(xs, z, ls);
        if belief.len() >= self.settings.parallel_threshold && !sensor.single_threaded() {
            let (xs, outs) = (belief.particles(), ChunksMut::new(out, CHUNK));
            map_chunks(outs.count(), || (), |c, _| work((piece(xs, CHUNK * d, c), outs.take(c))));
        } else {
            belief.particles().chunks(CHUNK * d).zip(out.chunks_mut(CHUNK)).for_each(work);
        }
        Ok(())
    }

    /// Bayesian update with observation `z`, then resampling if ESS / N <
    /// `ess_threshold`. Depletion (every particle gives z zero likelihood, or a
    /// NaN likelihood) is `ParticleDepletion` and leaves the belief unchanged.
    pub fn update(&mut self, belief: &mut ParticleBelief, z: &[f64]) -> Result<UpdateReport> {
        self.check_belief(belief)?;
        self.check_observation(z)?;
        let n = belief.len();
        ensure_len(&mut self.log_w, n)?;
        ensure_len(&mut self.exp_w, n)?;
        let d = belief.dim();
        let sensor = self.sensor.as_ref();
        let parallel = n >= self.settings.parallel_threshold && !sensor.single_threaded();
        type Item<'s> = (usize, ((&'s [f64], &'s [f64]), (&'s mut [f64], &'s mut [f64])));
        let work = |(index, ((xs, lw), (out, e))): Item<'_>| weigh_chunk(sensor, z, index, xs, lw, out, e);
        let (xs, lw) = (belief.particles(), belief.log_weights());
        let stats: Vec<ChunkStats> = if parallel {
            let (lo, ex) = (ChunksMut::new(&mut self.log_w, CHUNK), ChunksMut::new(&mut self.exp_w, CHUNK));
            map_chunks(lo.count(), || (), |c, _| work((c, ((piece(xs, CHUNK * d, c), piece(lw, CHUNK, c)), (lo.take(c), ex.take(c))))))
        } else {
            xs.chunks(CHUNK * d)
                .zip(lw.chunks(CHUNK))
                .zip(self.log_w.chunks_mut(CHUNK).zip(self.exp_w.chunks_mut(CHUNK)))
                .enumerate()
                .map(work)
                .collect()
        };
        self.finish_update(belief, &stats)
    }

    /// The weights from the chunks' new log-weights (`self.log_w`) and
    /// exponentials (`self.exp_w`): the report, then resampling or the
    /// normalised weights installed. On error the belief's weights are untouched.
    fn finish_update(&mut self, belief: &mut ParticleBelief, stats: &[ChunkStats]) -> Result<UpdateReport> {
        if let Some(i) = stats.iter().find_map(|s| s.bad_likelihood) {
            return Err(BeliefPlanError::ParticleDepletion(format!("the likelihood of particle {i} is not a number")));
        }
        let max = stats.iter().map(|s| s.max).fold(f64::NEG_INFINITY, f64::max);
        if max == f64::NEG_INFINITY {
            return Err(BeliefPlanError::ParticleDepletion("every particle gives the observation zero likelihood".into()));
        }
        // Per chunk, exp(chunk max - max): the unnormalised weights are e_i g_c.
        let g: Vec<f64> = stats.iter().map(|s| if s.max > f64::NEG_INFINITY { (s.max - max).exp() } else { 0.0 }).collect();
        let total: f64 = stats.iter().zip(&g).map(|(s, g)| s.sum * g).sum();
        let squares: f64 = stats.iter().zip(&g).map(|(s, g)| s.sq * g * g).sum();
        let n = belief.len();
        let log_evidence = max + total.ln();
        let ess_fraction = (total * total / squares / n as f64).min(1.0);
        let resampled = ess_fraction < self.settings.ess_threshold;
        let parallel = n >= self.settings.parallel_threshold;
        let d = belief.dim();
        if resampled {
            ensure_len(&mut self.back, n * d)?;
            if self.settings.scheme == ResamplingScheme::Systematic {
                let u0: f64 = self.rng.random();
                dispatch_dim!(d, systematic_gather(d, belief.particles(), &self.exp_w, &g, total, u0, &mut self.back));
            } else {
                // The normalised weights, then the scheme's indices.
                let inv = 1.0 / total;
                let scale = |(c, e): (usize, &mut [f64])| e.iter_mut().for_each(|v| *v *= g[c] * inv);
                if parallel {
                    let ex = ChunksMut::new(&mut self.exp_w, CHUNK);
                    map_chunks(ex.count(), || (), |c, _| scale((c, ex.take(c))));
                } else {
                    self.exp_w.chunks_mut(CHUNK).enumerate().for_each(scale);
                }
                resample_indices_into(&self.exp_w, n, self.settings.scheme, &mut self.rng, &mut self.indices);
                dispatch_dim!(d, gather_d(d, belief.particles(), &self.indices, &mut self.back));
            }
            belief.swap_particles(&mut self.back);
            belief.set_equal_weights();
            self.roughen(belief);
        } else {
            let shift = max + total.ln();
            let inv = 1.0 / total;
            let normalise = |(c, (l, e)): (usize, (&mut [f64], &mut [f64]))| {
                let f = g[c] * inv;
                for (l, e) in l.iter_mut().zip(e.iter_mut()) {
                    *l -= shift;
                    *e *= f;
                }
            };
            if parallel {
                let (lo, ex) = (ChunksMut::new(&mut self.log_w, CHUNK), ChunksMut::new(&mut self.exp_w, CHUNK));
                map_chunks(lo.count(), || (), |c, _| normalise((c, (lo.take(c), ex.take(c)))));
            } else {
                self.log_w.chunks_mut(CHUNK).zip(self.exp_w.chunks_mut(CHUNK)).enumerate().for_each(normalise);
            }
            belief.swap_weights(&mut self.log_w, &mut self.exp_w);
        }
        Ok(UpdateReport { ess_fraction, resampled, log_evidence })
    }

    /// Resamples now (N particles, equal weights), then roughens if set.
    pub fn resample(&mut self, belief: &mut ParticleBelief) -> Result<()> {
        let n = belief.len();
        resample_indices_into(belief.weights(), n, self.settings.scheme, &mut self.rng, &mut self.indices);
        belief.resample_with_buffer(&self.indices, &mut self.gather)?;
        self.roughen(belief);
        Ok(())
    }

    /// Jitter after resampling (`roughening`; nothing when it is 0).
    fn roughen(&mut self, belief: &mut ParticleBelief) {
        if self.settings.roughening > 0.0 {
            let (d, n) = (belief.dim(), belief.len());
            let mut lo = vec![f64::INFINITY; d];
            let mut hi = vec![f64::NEG_INFINITY; d];
            for p in belief.particles().chunks_exact(d) {
                for j in 0..d {
                    lo[j] = lo[j].min(p[j]);
                    hi[j] = hi[j].max(p[j]);
                }
            }
            let scale = self.settings.roughening * (n as f64).powf(-1.0 / d as f64);
            let sd: Vec<f64> = (0..d).map(|j| scale * (hi[j] - lo[j])).collect();
            let rng = &mut self.rng;
            for p in belief.particles_mut().chunks_exact_mut(d) {
                for j in 0..d {
                    p[j] += sd[j] * rng.sample::<f64, _>(StandardNormal);
                }
            }
        }
    }

    /// predict(u), then update(z), in one pass over each chunk of particles
    /// (the same result as the two calls); on error the belief is left as it was.
    pub fn step(&mut self, belief: &mut ParticleBelief, u: &[f64], z: &[f64]) -> Result<UpdateReport> {
        // Check the observation before moving anything.
        self.check_observation(z)?;
        self.check_control(belief, u)?;
        if self.dynamics.steps_in_one_batch() {
            // The prediction in one call; `predict` keeps the old particles in
            // the back buffer, to swap back if the update fails (depletion).
            self.predict(belief, u)?;
            return match self.update(belief, z) {
                Ok(r) => Ok(r),
                Err(e) => {
                    belief.swap_particles(&mut self.back);
                    Err(e)
                }
            };
        }
        let (d, n) = (belief.dim(), belief.len());
        let sensor = Arc::clone(&self.sensor);
        let sensor = sensor.as_ref();
        let parallel = n >= self.settings.parallel_threshold && !sensor.single_threaded();
        let mut log_w = std::mem::take(&mut self.log_w);
        let mut exp_w = std::mem::take(&mut self.exp_w);
        ensure_len(&mut log_w, n)?;
        ensure_len(&mut exp_w, n)?;
        let (pred, back, noise) = self.predictor(u);
        ensure_len(back, n * d)?;
        type Item<'s> = (usize, (((&'s mut [f64], &'s [f64]), &'s [f64]), (&'s mut [f64], &'s mut [f64])));
        // One noise buffer per worker, reused from chunk to chunk.
        let work = |noise: &mut Vec<f64>, (index, (((dst, src), lw), (out, e))): Item<'_>| {
            let bad = pred.chunk(index, src, dst, noise);
            let mut s = weigh_chunk(sensor, z, index, dst, lw, out, e);
            s.bad_particle = bad;
            s
        };
        let (src, lw) = (belief.particles(), belief.log_weights());
        let stats: Vec<ChunkStats> = if parallel {
            let dst = ChunksMut::new(back, CHUNK * d);
            let (lo, ex) = (ChunksMut::new(&mut log_w, CHUNK), ChunksMut::new(&mut exp_w, CHUNK));
            map_chunks(dst.count(), Vec::new, |c, noise| {
                work(noise, (c, (((dst.take(c), piece(src, CHUNK * d, c)), piece(lw, CHUNK, c)), (lo.take(c), ex.take(c)))))
            })
        } else {
            back.chunks_mut(CHUNK * d)
                .zip(src.chunks(CHUNK * d))
                .zip(lw.chunks(CHUNK))
                .zip(log_w.chunks_mut(CHUNK).zip(exp_w.chunks_mut(CHUNK)))
                .enumerate()
                .map(|item| work(noise, item))
                .collect()
        };
        self.log_w = log_w;
        self.exp_w = exp_w;
        if let Some(index) = stats.iter().find_map(|s| s.bad_particle) {
            return Err(BeliefPlanError::NonFinite {
                what: "predicted particles (the motion model diverged; the belief was left unchanged)".into(),
                index,
            });
        }
        // The predicted particles in, the old ones kept in the back buffer.
        belief.swap_particles(&mut self.back);
        match self.finish_update(belief, &stats) {
            Ok(r) => Ok(r),
            Err(e) => {
                belief.swap_particles(&mut self.back);
                Err(e)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::GaussianMixture;
    use crate::models::LinearDynamics;

    /// Linear-Gaussian sensor z = x + v, v ~ N(0, r I): the Kalman filter is exact.
    #[derive(Debug)]
    struct Position {
        r: f64,
    }
    impl InformationModel for Position {
        fn state_dim(&self) -> usize {
            2
        }
        fn observation_dim(&self) -> usize {
            2
        }
        fn observe(&self, x: &DVector<f64>, z: &mut DVector<f64>) {
            z.copy_from(x);
        }
        fn observation_jacobian(&self, _x: &DVector<f64>, h: &mut DMatrix<f64>) {
            h.fill_with_identity();
        }
        fn noise_covariance(&self, _x: &DVector<f64>, r: &mut DMatrix<f64>) {
            r.fill_with_identity();
            *r *= self.r;
        }
        fn cost_weight(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
            self.noise_covariance(x, r)
        }
        fn information_weight_gradient(&self, _x: &DVector<f64>, dw: &mut [DMatrix<f64>]) {
            dw.iter_mut().for_each(|d| d.fill(0.0));
        }
    }

    fn filter(q: f64, r: f64, seed: u64, settings: FilterSettings) -> ParticleFilter {
        ParticleFilter::new(Arc::new(LinearDynamics::light_dark(q).unwrap()), Arc::new(Position { r }), settings, seed).unwrap()
    }

    #[test]
    fn gaussian_case_matches_the_kalman_filter() {
        // Prior N(m0, P0), x' = x + u + w (Q), z = x' + v (R): compare mean and covariance.
        let (q, r) = (0.04, 0.09);
        let m0 = DVector::from_vec(vec![1.0, -0.5]);
        let p0 = DMatrix::from_row_slice(2, 2, &[0.25, 0.05, 0.05, 0.16]);
        let mut b = GaussianMixture::new(vec![(1.0, m0.clone(), p0.clone())]).unwrap().sample(200_000, 4).unwrap();
        let mut f = filter(q, r, 5, FilterSettings::default());
        let u = [0.3, 0.1];
        let z = [1.5, -0.2];
        f.predict(&mut b, &u).unwrap();
        let report = f.update(&mut b, &z).unwrap();
        // Kalman.
        let mp = &m0 + DVector::from_column_slice(&u);
        let pp = &p0 + DMatrix::identity(2, 2) * q;
        let s = &pp + DMatrix::identity(2, 2) * r;
        let k = &pp * s.try_inverse().unwrap();
        let m = &mp + &k * (DVector::from_column_slice(&z) - &mp);
        let p = (DMatrix::identity(2, 2) - &k) * &pp;
        let (bm, bc) = (b.mean(), b.covariance());
        assert!((bm - &m).amax() < 0.01, "mean {} vs kalman {}", b.mean(), m);
        assert!((bc - &p).amax() < 0.01, "cov {} vs kalman {}", b.covariance(), p);
        assert!(report.ess_fraction > 0.0 && report.ess_fraction <= 1.0);
    }

    #[test]
    fn resamples_only_below_the_ess_threshold() {
        let mut b = GaussianMixture::light_dark().sample(2000, 1).unwrap();
        let mut f = filter(1e-4, 1.0, 2, FilterSettings::default());
        // A vague observation barely changes the weights: no resampling.
        let r1 = f.update(&mut b, &[1.9, 0.25]).unwrap();
        assert!(r1.ess_fraction > 0.5 && !r1.resampled);
        assert!(b.weights().iter().any(|&w| (w - 1.0 / 2000.0).abs() > 1e-9));
        // A sharp one collapses the ESS: resampled to equal weights.
        let mut f2 = filter(1e-4, 1e-3, 2, FilterSettings::default());
        let r2 = f2.update(&mut b, &[1.75, 0.0]).unwrap();
        assert!(r2.resampled && r2.ess_fraction < 0.5);
        assert!(b.weights().iter().all(|&w| (w - 1.0 / 2000.0).abs() < 1e-15));
        assert_eq!(b.len(), 2000);
        // ess_threshold = 1 resamples at every update.
        let mut f3 = filter(1e-4, 1.0, 2, FilterSettings { ess_threshold: 1.0, ..Default::default() });
        assert!(f3.update(&mut b, &[1.9, 0.25]).unwrap().resampled);
    }

    #[test]
    fn same_seed_same_particles_any_thread_count() {
        let run = |parallel_threshold: usize| {
            let mut b = GaussianMixture::light_dark().sample(30_000, 1).unwrap();
            let mut f = filter(0.01, 0.1, 77, FilterSettings { parallel_threshold, ..Default::default() });
            for t in 0..3 {
                f.step(&mut b, &[0.1, -0.1], &[1.9 + 0.1 * t as f64, 0.2]).unwrap();
            }
            b
        };
        let serial = run(usize::MAX);
        let parallel = run(1);
        assert_eq!(serial.particles(), parallel.particles());
        assert_eq!(serial.weights(), parallel.weights());
        // Inside pools of 1-4 threads (the passes' helpers that pool's).
        for threads in 1..=4 {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let b = pool.install(|| run(1));
            assert_eq!(serial.particles(), b.particles(), "threads {threads}");
            assert_eq!(serial.weights(), b.weights());
        }
        let other = {
            let mut b = GaussianMixture::light_dark().sample(30_000, 1).unwrap();
            let mut f = filter(0.01, 0.1, 78, FilterSettings::default());
            f.step(&mut b, &[0.1, -0.1], &[1.9, 0.2]).unwrap();
            b
        };
        assert_ne!(serial.particles(), other.particles());
    }

    #[test]
    fn step_is_predict_then_update_and_independent_of_threads_and_buffers() {
        // N not a multiple of the chunk; the fused step against the two calls,
        // on one thread and on many, with and without resampling, every scheme.
        let n = 2 * CHUNK + 1001;
        for scheme in
            [ResamplingScheme::Systematic, ResamplingScheme::Stratified, ResamplingScheme::Residual, ResamplingScheme::Multinomial]
        {
            for ess_threshold in [1.0, 1e-9] {
                let run = |parallel_threshold: usize, fused: bool| {
                    let mut b = GaussianMixture::light_dark().sample(n, 3).unwrap();
                    let settings = FilterSettings { parallel_threshold, ess_threshold, scheme, ..Default::default() };
                    let mut f = filter(0.01, 0.1, 11, settings);
                    for t in 0..3 {
                        let (u, z) = ([0.1, -0.05], [1.9 + 0.1 * t as f64, 0.2]);
                        if fused {
                            f.step(&mut b, &u, &z).unwrap();
                        } else {
                            f.predict(&mut b, &u).unwrap();
                            f.update(&mut b, &z).unwrap();
                        }
                    }
                    b
                };
                let reference = run(usize::MAX, false);
                for (threshold, fused) in [(usize::MAX, true), (1, true), (1, false)] {
                    let b = run(threshold, fused);
                    assert_eq!(b.particles(), reference.particles(), "{scheme:?} {ess_threshold} {threshold} {fused}");
                    assert_eq!(b.log_weights(), reference.log_weights());
                    assert_eq!(b.weights(), reference.weights());
                }
                // The weights are normalised and agree with the log-weights.
                assert!((reference.weights().iter().sum::<f64>() - 1.0).abs() < 1e-12);
                for (l, w) in reference.log_weights().iter().zip(reference.weights()) {
                    assert!((l.exp() - w).abs() <= 1e-12 * w.max(1e-300), "{l} {w}");
                }
            }
        }
    }

    #[test]
    fn the_weights_of_a_chunk_are_the_same_in_wide_registers() {
        // The weighting as compiled for the baseline against its AVX2 build (where the CPU has it), bit for bit.
        let mut rng = SmallRng::seed_from_u64(6);
        for len in [1, 3, 4, 1000, CHUNK] {
            let lw: Vec<f64> = (0..len).map(|_| -rng.random::<f64>() * 5.0 - 3.0).collect();
            let mut ll: Vec<f64> = (0..len).map(|_| -rng.random::<f64>() * 800.0).collect();
            ll[len / 2] = f64::NEG_INFINITY;
            let (mut out_a, mut out_b) = (ll.clone(), ll.clone());
            let (mut e_a, mut e_b) = (vec![0.0; len], vec![0.0; len]);
            let a = weights_of_chunk(2, &lw, &mut out_a, &mut e_a);
            let b = wide(|| weights_of_chunk(2, &lw, &mut out_b, &mut e_b));
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&e_a), bits(&e_b), "len {len}");
            assert_eq!(bits(&out_a), bits(&out_b));
            assert_eq!((a.max.to_bits(), a.sum.to_bits(), a.sq.to_bits()), (b.max.to_bits(), b.sum.to_bits(), b.sq.to_bits()));
            assert!(a.bad_likelihood.is_none() && b.bad_likelihood.is_none());
            // A NaN is found, at its place.
            ll[len - 1] = f64::NAN;
            let mut out = ll.clone();
            assert_eq!(wide(|| weights_of_chunk(2, &lw, &mut out, &mut e_b)).bad_likelihood, Some(2 * CHUNK + len - 1));
        }
    }

    #[test]
    fn the_particle_major_systematic_walk_is_the_output_major_one() {
        /// The gather as it was: output by output, the cumulative sum advanced as needed.
        fn output_major(d: usize, src: &[f64], e: &[f64], g: &[f64], total: f64, u0: f64, dst: &mut [f64]) {
            let n = e.len();
            let step = total / n as f64;
            let mut i = 0;
            let mut cum = e[0] * g[0];
            for (k, out) in dst.chunks_exact_mut(d).enumerate() {
                let t = (k as f64 + u0) * step;
                while t >= cum && i < n - 1 {
                    i += 1;
                    cum += e[i] * g[i / CHUNK];
                }
                out.copy_from_slice(&src[i * d..(i + 1) * d]);
            }
        }
        let mut rng = SmallRng::seed_from_u64(5);
        for (n, d, kind) in
            [(1, 2, 0), (2, 1, 0), (CHUNK, 2, 0), (2 * CHUNK + 77, 2, 0), (3 * CHUNK, 3, 1), (CHUNK + 1, 2, 2), (5000, 5, 3)]
        {
            let src: Vec<f64> = (0..n * d).map(|k| k as f64).collect();
            let mut e: Vec<f64> = (0..n)
                .map(|i| match kind {
                    0 => rng.random::<f64>(),
                    1 => (rng.random::<f64>() * 40.0 - 40.0).exp(),   // very uneven
                    2 => f64::from(i == n - 1),                       // all on the last one
                    _ => f64::from(i % 7 == 0) * rng.random::<f64>(), // zeros between
                })
                .collect();
            if e.iter().all(|&v| v == 0.0) {
                e[0] = 1.0;
            }
            let chunks = n.div_ceil(CHUNK);
            let g: Vec<f64> = (0..chunks).map(|c| if c == 0 { 1.0 } else { rng.random::<f64>() }).collect();
            let total: f64 = e.chunks(CHUNK).zip(&g).map(|(c, g)| c.iter().sum::<f64>() * g).sum();
            for u0 in [0.0, rng.random::<f64>(), 1.0 - f64::EPSILON] {
                let (mut a, mut b) = (vec![f64::NAN; n * d], vec![f64::NAN; n * d]);
                output_major(d, &src, &e, &g, total, u0, &mut a);
                dispatch_dim!(d, systematic_gather(d, &src, &e, &g, total, u0, &mut b));
                assert_eq!(a, b, "n {n} d {d} kind {kind} u0 {u0}");
            }
        }
    }

    #[test]
    fn the_predicted_noise_has_the_process_covariance() {
        // A correlated Q (not diagonal): the predicted cloud's covariance is P0 + Q.
        let q = DMatrix::from_row_slice(2, 2, &[0.04, 0.015, 0.015, 0.02]);
        let i = DMatrix::identity(2, 2);
        let dynamics = LinearDynamics::new(i.clone(), i.clone(), i.clone(), q.clone()).unwrap();
        let mut b = ParticleBelief::new(vec![0.5; 2 * 200_000], 2, None).unwrap();
        let mut f = ParticleFilter::new(Arc::new(dynamics), Arc::new(Position { r: 1.0 }), FilterSettings::default(), 21).unwrap();
        f.predict(&mut b, &[0.25, -0.5]).unwrap();
        let (m, c) = (b.mean(), b.covariance());
        assert!((m[0] - 0.75).abs() < 2e-3 && (m[1] - 0.0).abs() < 2e-3, "mean {m}");
        assert!((c - q).amax() < 1.5e-3, "covariance {}", b.covariance());
    }

    #[test]
    fn a_model_that_steps_in_one_batch_gets_one_call_and_the_same_particles() {
        /// Light-dark's motion model, stepped in one batch, counting the calls.
        #[derive(Debug)]
        struct OneBatch(LinearDynamics, std::sync::atomic::AtomicUsize);
        impl Dynamics for OneBatch {
            fn state_dim(&self) -> usize {
                2
            }
            fn control_dim(&self) -> usize {
                2
            }
            fn noise_dim(&self) -> usize {
                2
            }
            fn step(&self, x: &DVector<f64>, u: &DVector<f64>, out: &mut DVector<f64>) {
                self.0.step(x, u, out)
            }
            fn jacobians(&self, x: &DVector<f64>, u: &DVector<f64>, a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
                self.0.jacobians(x, u, a, b)
            }
            fn noise_input(&self, x: &DVector<f64>, u: &DVector<f64>, g: &mut DMatrix<f64>) {
                self.0.noise_input(x, u, g)
            }
            fn process_noise_covariance(&self) -> &DMatrix<f64> {
                self.0.process_noise_covariance()
            }
            fn step_particles(&self, particles: &mut [f64], u: &DVector<f64>, w: &[f64]) {
                self.1.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                self.0.step_particles(particles, u, w)
            }
            fn steps_in_one_batch(&self) -> bool {
                true
            }
        }
        let n = 3 * CHUNK + 17;
        let model = Arc::new(OneBatch(LinearDynamics::light_dark(0.01).unwrap(), Default::default()));
        let mut one = GaussianMixture::light_dark().sample(n, 1).unwrap();
        let mut chunked = one.clone();
        let settings = FilterSettings { parallel_threshold: 1, ..Default::default() };
        let mut f = ParticleFilter::new(model.clone(), Arc::new(Position { r: 0.1 }), settings.clone(), 7).unwrap();
        f.predict(&mut one, &[0.1, -0.2]).unwrap();
        f.predict(&mut one, &[0.1, -0.2]).unwrap();
        assert_eq!(model.1.load(std::sync::atomic::Ordering::Relaxed), 2, "one call per prediction");
        let mut g = filter(0.01, 0.1, 7, settings);
        g.predict(&mut chunked, &[0.1, -0.2]).unwrap();
        g.predict(&mut chunked, &[0.1, -0.2]).unwrap();
        assert_eq!(one.particles(), chunked.particles());
    }

    #[test]
    fn depletion_and_bad_observations_are_errors_and_leave_the_belief() {
        #[derive(Debug)]
        struct Never;
        impl InformationModel for Never {
            fn state_dim(&self) -> usize {
                2
            }
            fn observation_dim(&self) -> usize {
                2
            }
            fn observe(&self, x: &DVector<f64>, z: &mut DVector<f64>) {
                z.copy_from(x);
            }
            fn observation_jacobian(&self, _x: &DVector<f64>, h: &mut DMatrix<f64>) {
                h.fill_with_identity();
            }
            fn noise_covariance(&self, _x: &DVector<f64>, r: &mut DMatrix<f64>) {
                r.fill(0.0); // singular: zero likelihood everywhere off the particle
            }
            fn cost_weight(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
                self.noise_covariance(x, r)
            }
            fn information_weight_gradient(&self, _x: &DVector<f64>, dw: &mut [DMatrix<f64>]) {
                dw.iter_mut().for_each(|d| d.fill(0.0));
            }
        }
        let mut b = GaussianMixture::light_dark().sample(500, 1).unwrap();
        let before = b.clone();
        let mut f = ParticleFilter::new(Arc::new(LinearDynamics::light_dark(1e-4).unwrap()), Arc::new(Never), FilterSettings::default(), 1)
            .unwrap();
        assert!(matches!(f.step(&mut b, &[0.0, 0.0], &[1.0, 1.0]), Err(BeliefPlanError::ParticleDepletion(_))));
        assert_eq!(b.particles(), before.particles());
        let mut f = filter(1e-4, 0.1, 1, FilterSettings::default());
        assert!(matches!(f.update(&mut b, &[f64::NAN, 0.0]), Err(BeliefPlanError::NonFinite { .. })));
        assert!(matches!(f.update(&mut b, &[1.0]), Err(BeliefPlanError::Shape { .. })));
        assert!(f.predict(&mut b, &[f64::INFINITY, 0.0]).is_err());
        assert_eq!(b.weights(), before.weights());
        // An observation far out in the tail is not depletion: log-weights keep it finite.
        let r = f.update(&mut b, &[40.0, -30.0]).unwrap();
        assert!(r.log_evidence.is_finite() && b.weights().iter().all(|w| w.is_finite()));
    }

    #[test]
    fn a_diverging_prediction_names_its_first_particle_and_leaves_the_belief() {
        // x' = 1e308 x overflows where |x| > 1.8 (particles 5000 and 9000, chunks 1 and 2); no noise.
        let i = DMatrix::identity(2, 2);
        let dynamics = LinearDynamics::new(&i * 1e308, i.clone(), i.clone(), DMatrix::zeros(2, 2)).unwrap();
        let mut xs = vec![0.5; 2 * 10_000];
        xs[2 * 5000 + 1] = -10.0;
        xs[2 * 9000] = 3.0;
        let mut b = ParticleBelief::new(xs, 2, None).unwrap();
        let before = b.clone();
        for parallel_threshold in [usize::MAX, 1] {
            let settings = FilterSettings { parallel_threshold, ..Default::default() };
            let mut f = ParticleFilter::new(Arc::new(dynamics.clone()), Arc::new(Position { r: 1.0 }), settings, 3).unwrap();
            assert!(matches!(f.predict(&mut b, &[0.0, 0.0]), Err(BeliefPlanError::NonFinite { index: 5000, .. })));
            assert!(matches!(f.step(&mut b, &[0.0, 0.0], &[0.0, 0.0]), Err(BeliefPlanError::NonFinite { index: 5000, .. })));
            assert_eq!(b.particles(), before.particles());
        }
    }

    #[test]
    fn settings_are_validated_and_roughening_spreads_duplicates() {
        assert!(FilterSettings { ess_threshold: 0.0, ..Default::default() }.validate().is_err());
        assert!(FilterSettings { ess_threshold: 1.5, ..Default::default() }.validate().is_err());
        assert!(FilterSettings { roughening: -1.0, ..Default::default() }.validate().is_err());
        let mut b = GaussianMixture::light_dark().sample(1000, 1).unwrap();
        let mut f = filter(1e-4, 1e-4, 3, FilterSettings { roughening: 0.2, ..Default::default() });
        f.update(&mut b, &[1.75, 0.0]).unwrap();
        let mut xs: Vec<f64> = b.particles().chunks_exact(2).map(|p| p[0]).collect();
        xs.sort_by(|a, c| a.partial_cmp(c).unwrap());
        xs.dedup();
        assert!(xs.len() > 900, "roughening leaves no exact duplicates ({} distinct)", xs.len());
    }
}
