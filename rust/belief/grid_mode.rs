//! The mode of a weighted particle set from a binned Gaussian kernel density
//! estimate: O(N) in the particles (a few streaming passes) plus O(G) in the
//! grid, whatever N, and independent of the particles' order.
//!
//! 1. Pass one: per axis the weighted mean and variance, the minimum and the
//!    maximum.
//! 2. A fine histogram per axis (refined onto its central part when far
//!    outliers stretch it), whose cumulative weights give the quartiles (the
//!    robust scale min(std, IQR / 1.349)) and the 0.05 % and 99.95 %
//!    quantiles (the grid's extent, so that a few far outliers do not
//!    stretch it). Bandwidth per axis by Silverman's rule for a Gaussian
//!    kernel on the effective sample size.
//! 3. Linear binning of every particle onto a grid of nodes one bandwidth
//!    apart (at most [`max_nodes_per_axis`] per axis).
//! 4. Separable smoothing with the Gaussian kernel (truncated at 3.5
//!    bandwidths): the binned KDE at every node.
//! 5. The densest node, refined by a parabola through it and its neighbours
//!    along each axis. When the grid had to be capped (a spread wide against
//!    the bandwidth), a second, local grid at full resolution around that
//!    node, binned in one more pass.
//!
//! Every sum is over all particles, so the estimate keeps improving with N
//! (the bandwidth shrinks as N^(-1/(d+4))); a permutation of the particles
//! changes only the summation order (round-off).

/// Dimensions the grid serves; others keep the sampled estimator.
pub const MAX_GRID_DIM: usize = 3;

/// The most grid nodes along one axis in `dim` dimensions (about 2^15 nodes
/// in all for 2-D and 3-D).
pub fn max_nodes_per_axis(dim: usize) -> usize {
    match dim {
        1 => 4096,
        2 => 181,
        _ => 32,
    }
}

/// The most bins of the per-axis histograms (a quarter of the particles, at least 64).
const HISTOGRAM_BINS: usize = 1024;

fn histogram_bins(n: usize) -> usize {
    (n / 4).clamp(64, HISTOGRAM_BINS)
}
/// Grid spacing in bandwidths.
const SPACING: f64 = 1.0;
/// Kernel truncation in bandwidths.
const TRUNCATION: f64 = 3.5;
/// Margin of the grid beyond the quantile range, in bandwidths.
const MARGIN: f64 = 4.0;

/// Per-axis moments and range of pass one.
struct AxisStats {
    mean: f64,
    var: f64,
    min: f64,
    max: f64,
}

fn axis_stats(points: &[f64], weights: &[f64], dim: usize) -> Vec<AxisStats> {
    match dim {
        1 => axis_stats_d::<1>(points, weights),
        2 => axis_stats_d::<2>(points, weights),
        _ => axis_stats_d::<3>(points, weights),
    }
}

fn axis_stats_d<const D: usize>(points: &[f64], weights: &[f64]) -> Vec<AxisStats> {
    // Shifted by the first particle, so the variance does not cancel.
    let mut shift = [0.0; D];
    shift.copy_from_slice(&points[..D]);
    let (mut s1, mut s2, mut total) = ([0.0; D], [0.0; D], 0.0);
    let (mut lo, mut hi) = (shift, shift);
    for (x, &w) in points.chunks_exact(D).zip(weights) {
        total += w;
        for j in 0..D {
            let v = x[j] - shift[j];
            s1[j] += w * v;
            s2[j] += w * v * v;
            lo[j] = if x[j] < lo[j] { x[j] } else { lo[j] };
            hi[j] = if x[j] > hi[j] { x[j] } else { hi[j] };
        }
    }
    (0..D)
        .map(|j| {
            let m = s1[j] / total;
            AxisStats { mean: shift[j] + m, var: (s2[j] / total - m * m).max(0.0), min: lo[j], max: hi[j] }
        })
        .collect()
}

/// The weighted quantiles 0.05 %, 25 %, 75 % and 99.95 % of every axis, from
/// histograms of [`histogram_bins`] bins over [min, max] (one pass for all
/// axes); an axis whose central 99.9 % fills less than half of its
/// histogram (far outliers put the mass in a few bins) is histogrammed again
/// over those bins, while that range keeps shrinking by more than half.
/// Values outside a histogram's range count in its end bins.
fn axis_quantiles(points: &[f64], weights: &[f64], stats: &[AxisStats]) -> Vec<[f64; 4]> {
    let dim = stats.len();
    let bins = histogram_bins(weights.len());
    let mut hists = vec![vec![0.0; bins]; dim];
    let ranges: Vec<(f64, f64)> = stats.iter().map(|s| (s.min, s.max)).collect();
    match dim {
        1 => histograms_d::<1>(points, weights, &ranges, &mut hists),
        2 => histograms_d::<2>(points, weights, &ranges, &mut hists),
        _ => histograms_d::<3>(points, weights, &ranges, &mut hists),
    }
    let mut out = Vec::with_capacity(dim);
    for (j, hist) in hists.iter_mut().enumerate() {
        let (mut a, mut b) = ranges[j];
        for _ in 0..6 {
            let width = (b - a) / bins as f64;
            let (lo, hi) = (quantile(hist, a, width, 0.0005), quantile(hist, a, width, 0.9995));
            let (na, nb) = (a + ((lo - a) / width).floor() * width, a + (((hi - a) / width).floor() + 1.0) * width);
            if !(nb - na < 0.5 * (b - a)) || !(nb > na) {
                break;
            }
            (a, b) = (na, nb.min(b));
            hist.iter_mut().for_each(|h| *h = 0.0);
            let inv = bins as f64 / (b - a);
            for (x, &w) in points.iter().skip(j).step_by(dim).zip(weights) {
                hist[(((x - a) * inv).max(0.0) as usize).min(bins - 1)] += w;
            }
        }
        let width = (b - a) / bins as f64;
        out.push([0.0005, 0.25, 0.75, 0.9995].map(|p| quantile(hist, a, width, p)));
    }
    out
}

/// One pass: the histogram of every axis over its range (degenerate ranges left empty).
fn histograms_d<const D: usize>(points: &[f64], weights: &[f64], ranges: &[(f64, f64)], hists: &mut [Vec<f64>]) {
    let bins = hists[0].len();
    let (mut a, mut inv) = ([0.0; D], [0.0; D]);
    for j in 0..D {
        a[j] = ranges[j].0;
        inv[j] = if ranges[j].1 > ranges[j].0 { bins as f64 / (ranges[j].1 - ranges[j].0) } else { 0.0 };
    }
    for (x, &w) in points.chunks_exact(D).zip(weights) {
        for j in 0..D {
            let b = (((x[j] - a[j]) * inv[j]).max(0.0) as usize).min(bins - 1);
            hists[j][b] += w;
        }
    }
}

/// The weighted quantile `p` of a histogram starting at `start` with bins of
/// `width` (the weights sum to 1: the belief's are normalised).
fn quantile(hist: &[f64], start: f64, width: f64, p: f64) -> f64 {
    let target = p;
    let mut cum = 0.0;
    for (bin, &h) in hist.iter().enumerate() {
        if cum + h >= target && h > 0.0 {
            return start + (bin as f64 + ((target - cum) / h).clamp(0.0, 1.0)) * width;
        }
        cum += h;
    }
    start + hist.len() as f64 * width
}

/// The grid: origin, spacing and node count per axis.
struct Grid {
    origin: Vec<f64>,
    step: Vec<f64>,
    nodes: Vec<usize>,
    /// Kernel standard deviation in nodes, per axis.
    sigma: Vec<f64>,
}

impl Grid {
    fn len(&self) -> usize {
        self.nodes.iter().product()
    }

    /// Stride of axis j (axis 0 the slowest).
    fn stride(&self, j: usize) -> usize {
        self.nodes[j + 1..].iter().product()
    }
}

/// The mode of the particles (row-major `points`, `dim` per row) with
/// normalised `weights`, effective sample size `n_eff` and the rule's
/// bandwidth times `bandwidth_scale`; `None` for `dim` outside 1..=3 (or a
/// degenerate set: the caller falls back to another estimator).
pub fn grid_mode(points: &[f64], weights: &[f64], dim: usize, n_eff: f64, bandwidth_scale: f64) -> Option<Vec<f64>> {
    if dim == 0 || dim > MAX_GRID_DIM || points.len() < dim {
        return None;
    }
    let stats = axis_stats(points, weights, dim);
    let factor = bandwidth_scale * (4.0 / ((dim as f64 + 2.0) * n_eff.max(1.0))).powf(1.0 / (dim as f64 + 4.0));
    let cap = max_nodes_per_axis(dim);
    let mut grid = Grid { origin: Vec::new(), step: Vec::new(), nodes: Vec::new(), sigma: Vec::new() };
    let quantiles = axis_quantiles(points, weights, &stats);
    for (s, q) in stats.iter().zip(&quantiles) {
        let scale_floor = 1e-9 * s.mean.abs().max(1.0);
        let (lo, hi, scale) = if s.max > s.min {
            let iqr = (q[2] - q[1]) / 1.349;
            let sd = s.var.sqrt();
            let scale = if iqr > 0.0 { sd.min(iqr) } else { sd };
            (q[0], q[3], scale.max(scale_floor))
        } else {
            (s.min, s.max, scale_floor)
        };
        let h = factor * scale;
        let start = lo - MARGIN * h;
        let extent = (hi + MARGIN * h) - start;
        let nodes = ((extent / (SPACING * h)).ceil() as usize + 1).clamp(3, cap);
        let step = extent / (nodes - 1) as f64;
        grid.origin.push(start);
        grid.step.push(step);
        grid.nodes.push(nodes);
        grid.sigma.push(h / step);
    }
    let h: Vec<f64> = grid.sigma.iter().zip(&grid.step).map(|(s, d)| s * d).collect();
    let (coarse, _) = binned_mode(points, weights, &grid, MARGIN * 0.0)?;
    if grid.step.iter().zip(&h).all(|(d, h)| *d <= 1.01 * SPACING * h) {
        return Some(coarse);
    }
    // The grid was capped (a wide spread against the bandwidth): a second,
    // local grid at the full resolution around the coarse mode, wide enough
    // for the kernel of every node within two coarse steps of it.
    let mut fine = Grid { origin: Vec::new(), step: Vec::new(), nodes: Vec::new(), sigma: Vec::new() };
    for j in 0..dim {
        let half = 2.0 * grid.step[j] + MARGIN * h[j];
        let nodes = ((2.0 * half / (SPACING * h[j])).ceil() as usize + 1).clamp(3, 2 * cap);
        let step = 2.0 * half / (nodes - 1) as f64;
        fine.origin.push(coarse[j] - half);
        fine.step.push(step);
        fine.nodes.push(nodes);
        fine.sigma.push(h[j] / step);
    }
    binned_mode(points, weights, &fine, MARGIN).map(|(m, _)| m)
}

/// The densest node of the binned Gaussian KDE on `grid` (refined by a
/// parabola along each axis) and its density, among the nodes at least
/// `inner` bandwidths inside the grid's edges (whose kernels the grid holds
/// whole); `None` when no node has mass.
fn binned_mode(points: &[f64], weights: &[f64], grid: &Grid, inner: f64) -> Option<(Vec<f64>, f64)> {
    let dim = grid.nodes.len();
    let mut dens = vec![0.0; grid.len()];
    let strides: Vec<usize> = (0..dim).map(|j| grid.stride(j)).collect();
    match dim {
        1 => bin_d::<1>(points, weights, grid, &strides, &mut dens),
        2 => bin_d::<2>(points, weights, grid, &strides, &mut dens),
        _ => bin_d::<3>(points, weights, grid, &strides, &mut dens),
    }
    // Separable Gaussian smoothing.
    let mut tmp = vec![0.0; dens.len()];
    for (j, &stride) in strides.iter().enumerate() {
        smooth_axis(&dens, &mut tmp, &grid.nodes, stride, j, grid.sigma[j]);
        std::mem::swap(&mut dens, &mut tmp);
    }
    // The densest admissible node (the first of equals), refined along each axis.
    let margin: Vec<usize> = (0..dim).map(|j| ((inner * grid.sigma[j]).ceil() as usize).min((grid.nodes[j] - 1) / 2)).collect();
    let mut best = None;
    let mut top = 0.0;
    let mut coord = vec![0usize; dim];
    for (idx, &v) in dens.iter().enumerate() {
        if v > top && (0..dim).all(|j| coord[j] >= margin[j] && coord[j] + margin[j] < grid.nodes[j]) {
            top = v;
            best = Some(idx);
        }
        // The next node's coordinates (the last axis the fastest).
        for j in (0..dim).rev() {
            coord[j] += 1;
            if coord[j] < grid.nodes[j] {
                break;
            }
            coord[j] = 0;
        }
    }
    let best = best?;
    let mut mode = Vec::with_capacity(dim);
    for j in 0..dim {
        let i = (best / strides[j]) % grid.nodes[j];
        let mut offset = 0.0;
        if i > 0 && i + 1 < grid.nodes[j] {
            let (fm, fp) = (dens[best - strides[j]], dens[best + strides[j]]);
            let curv = fm - 2.0 * top + fp;
            if curv < 0.0 {
                offset = (0.5 * (fm - fp) / curv).clamp(-0.5, 0.5);
            }
        }
        mode.push(grid.origin[j] + (i as f64 + offset) * grid.step[j]);
    }
    Some((mode, top))
}

/// Linear binning of the particles onto `grid`'s nodes (those outside it skipped).
fn bin_d<const D: usize>(points: &[f64], weights: &[f64], grid: &Grid, strides: &[usize], dens: &mut [f64]) {
    let (mut origin, mut inv, mut last, mut stride) = ([0.0; D], [0.0; D], [0.0; D], [0usize; D]);
    for j in 0..D {
        origin[j] = grid.origin[j];
        inv[j] = 1.0 / grid.step[j];
        last[j] = (grid.nodes[j] - 1) as f64;
        stride[j] = strides[j];
    }
    'particles: for (x, &w) in points.chunks_exact(D).zip(weights) {
        let (mut base, mut frac) = (0usize, [0.0; D]);
        for j in 0..D {
            let p = (x[j] - origin[j]) * inv[j];
            if !(p >= 0.0 && p <= last[j]) {
                continue 'particles;
            }
            let i = (p as usize).min(last[j] as usize - 1);
            base += i * stride[j];
            frac[j] = p - i as f64;
        }
        for corner in 0..(1usize << D) {
            let mut idx = base;
            let mut wc = w;
            for j in 0..D {
                if (corner >> j) & 1 == 1 {
                    idx += stride[j];
                    wc *= frac[j];
                } else {
                    wc *= 1.0 - frac[j];
                }
            }
            dens[idx] += wc;
        }
    }
}

/// `out` = `input` convolved along axis `axis` (stride `stride`, `nodes` per
/// axis) with a Gaussian of standard deviation `sigma` nodes, truncated at
/// [`TRUNCATION`] of them (zero outside the grid).
fn smooth_axis(input: &[f64], out: &mut [f64], nodes: &[usize], stride: usize, axis: usize, sigma: f64) {
    let n = nodes[axis];
    let radius = ((TRUNCATION * sigma).ceil() as usize).min(n - 1);
    let taps: Vec<f64> = (0..=radius).map(|k| (-0.5 * (k as f64 / sigma).powi(2)).exp()).collect();
    // Each line along the axis is n blocks of `stride` contiguous values:
    // out block i = sum_k taps[|i - k|] in block k (an axpy per tap).
    for (line_in, line_out) in input.chunks_exact(n * stride).zip(out.chunks_exact_mut(n * stride)) {
        for i in 0..n {
            let dst = &mut line_out[i * stride..(i + 1) * stride];
            let lo = i.saturating_sub(radius);
            let hi = (i + radius).min(n - 1);
            let src = &line_in[i * stride..(i + 1) * stride];
            for (d, v) in dst.iter_mut().zip(src) {
                *d = taps[0] * v;
            }
            for k in (lo..=hi).filter(|&k| k != i) {
                let t = taps[k.abs_diff(i)];
                let src = &line_in[k * stride..(k + 1) * stride];
                for (d, v) in dst.iter_mut().zip(src) {
                    *d += t * v;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    fn gaussian(n: usize, seed: u64, mean: &[f64], sd: f64) -> Vec<f64> {
        let mut rng = StdRng::seed_from_u64(seed);
        let nd = Normal::new(0.0, sd).unwrap();
        (0..n).flat_map(|_| mean.iter().map(|m| m + nd.sample(&mut rng)).collect::<Vec<_>>()).collect()
    }

    #[test]
    fn the_mode_of_a_gaussian_in_one_to_three_dimensions() {
        for (dim, mean) in [(1, vec![0.7]), (2, vec![1.0, -2.0]), (3, vec![0.5, 2.0, -1.0])] {
            let n = 100_000;
            let p = gaussian(n, 3, &mean, 0.5);
            let w = vec![1.0 / n as f64; n];
            let m = grid_mode(&p, &w, dim, n as f64, 1.0).unwrap();
            // A KDE mode's error falls slowly with N (as N^(-2/(d+6))): about
            // 0.1 sd at N = 1e5 in 2-D, 0.15 sd in 3-D (benches/map_accuracy.py).
            for j in 0..dim {
                assert!((m[j] - mean[j]).abs() < 0.3 * 0.5, "dim {dim}: {m:?}");
            }
        }
    }

    #[test]
    fn the_heavier_of_two_modes_and_the_weights() {
        let n = 20_000;
        let mut p = gaussian(n / 2, 1, &[-3.0, 0.0], 0.3);
        p.extend(gaussian(n / 2, 2, &[3.0, 1.0], 0.3));
        let w: Vec<f64> = (0..n).map(|i| if i < n / 2 { 1.0 } else { 3.0 }).collect();
        let t: f64 = w.iter().sum();
        let w: Vec<f64> = w.iter().map(|v| v / t).collect();
        let m = grid_mode(&p, &w, 2, 15_000.0, 1.0).unwrap();
        assert!((m[0] - 3.0).abs() < 0.1 && (m[1] - 1.0).abs() < 0.1, "{m:?}");
    }

    #[test]
    fn a_permutation_changes_only_the_round_off() {
        let n = 5_000;
        let mut p = gaussian(n / 2, 4, &[1.75, 0.0], 0.25);
        p.extend(gaussian(n / 2, 5, &[2.0, 0.5], 0.25));
        let w = vec![1.0 / n as f64; n];
        let m = grid_mode(&p, &w, 2, n as f64, 1.0).unwrap();
        let mut rng = StdRng::seed_from_u64(9);
        let mut order: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        let q: Vec<f64> = order.iter().flat_map(|&i| [p[2 * i], p[2 * i + 1]]).collect();
        let m2 = grid_mode(&q, &w, 2, n as f64, 1.0).unwrap();
        for j in 0..2 {
            assert!((m[j] - m2[j]).abs() < 1e-9, "{m:?} vs {m2:?}");
        }
    }

    #[test]
    fn far_outliers_do_not_blur_the_grid() {
        let n = 50_000;
        let mut p = gaussian(n, 6, &[0.0, 0.0], 0.1);
        p[0] = 1e6;
        p[1] = -1e6;
        let w = vec![1.0 / n as f64; n];
        let m = grid_mode(&p, &w, 2, n as f64, 1.0).unwrap();
        assert!(m[0].abs() < 0.02 && m[1].abs() < 0.02, "{m:?}");
    }

    #[test]
    fn identical_particles_and_unsupported_dimensions() {
        let p = vec![1.0, 2.0, 1.0, 2.0, 1.0, 2.0];
        let w = vec![1.0 / 3.0; 3];
        let m = grid_mode(&p, &w, 2, 3.0, 1.0).unwrap();
        assert!((m[0] - 1.0).abs() < 1e-6 && (m[1] - 2.0).abs() < 1e-6, "{m:?}");
        assert!(grid_mode(&[0.0; 8], &[0.5, 0.5], 4, 2.0, 1.0).is_none());
    }
}
