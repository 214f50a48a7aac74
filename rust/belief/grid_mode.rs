//! The mode of a weighted particle set from a binned Gaussian kernel density
//! estimate: one streaming pass over the particles (after the
//! [`BeliefSummary`] pass the plan makes anyway) plus O(G) in the grid,
//! whatever N, and independent of the particles' order and of the thread
//! count.
//!
//! 1. The grid from the summary: per axis the range [min, max] (cut to
//!    8 standard deviations about the mean) widened by
//!    4 bandwidths, nodes one rule-of-thumb bandwidth
//!    (Silverman's, on the standard deviation and the effective sample size)
//!    apart, at most [`max_nodes_per_axis`] per axis.
//! 2. Binning of every particle onto the nodes, in fixed point (each share of
//!    a weight rounded to 2^-51 of the total): integer sums, so the bins are
//!    the same bits in any order and on any number of threads, and the pass
//!    splits over the threads without a reduction in floating point. Below
//!    [`LINEAR_BELOW`] particles the bins are linear (each weight shared
//!    among the nodes of its cell), where the grid is coarse; above, each
//!    weight goes to its nearest node, a third of the instructions.
//! 3. The robust scale per axis, min(std, IQR / 1.349), from the quartiles of
//!    the grid's marginals, and the bandwidth from it. Where that bandwidth
//!    is finer than the grid (heavy tails, far outliers: the IQR is much
//!    smaller than the standard deviation), the grid is laid again over the
//!    marginals' 0.05 % to 99.95 % range and binned again, while that range
//!    keeps shrinking by more than half.
//! 4. Separable smoothing with the Gaussian kernel (truncated at
//!    3.5 bandwidths): the binned KDE at every node.
//! 5. The densest node, refined by a parabola through it and its neighbours
//!    along each axis. When the grid had to be capped (a spread wide against
//!    the bandwidth), a second, local grid at full resolution around that
//!    node, binned in one more pass.
//!
//! Every sum is over all particles, so the estimate keeps improving with N
//! (the bandwidth shrinks as N^(-1/(d+4))).

use super::pool::share_chunks;
use super::summary::{chunk, BeliefSummary, CHUNK, PARALLEL_MIN};
use crate::filter::kernels::wide512;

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

/// Grid spacing in bandwidths.
const SPACING: f64 = 1.0;
/// The coarsest spacing, in bandwidths, a grid may keep: the first grid is
/// spaced by the bandwidth of the standard deviation, which the robust scale
/// may undercut a little without another pass.
const COARSEST: f64 = 1.5;
/// Kernel truncation in bandwidths.
const TRUNCATION: f64 = 3.5;
/// Margin of the grid beyond the particles' range, in bandwidths.
const MARGIN: f64 = 4.0;
/// The first grid's half-width about the mean, in standard deviations.
const RANGE_SD: f64 = 8.0;
/// Fixed-point scale of the bins: a weight share w becomes round(w 2^51 / W).
const FIXED_POINT: f64 = 2_251_799_813_685_248.0;
/// Below this many particles the bins are linear (a particle's weight shared
/// among its cell's nodes): the grid is coarse there (the bandwidth is wide)
/// and the nodes' rounding would be seen in the mode; above, nearest-node bins
/// cost a third of the instructions and their rounding averages out.
pub const LINEAR_BELOW: usize = PARALLEL_MIN;
/// Rounds of narrowing the grid onto the marginals' central range.
const NARROWING_ROUNDS: usize = 6;

/// The grid: origin, spacing and node count per axis.
#[derive(Debug, Clone)]
struct Grid {
    origin: Vec<f64>,
    step: Vec<f64>,
    nodes: Vec<usize>,
}

impl Grid {
    fn len(&self) -> usize {
        self.nodes.iter().product()
    }

    /// Stride of axis j (axis 0 the slowest).
    fn stride(&self, j: usize) -> usize {
        self.nodes[j + 1..].iter().product()
    }

    fn dim(&self) -> usize {
        self.nodes.len()
    }

    /// Nodes `spacing` apart (at most `cap`, at least 3) over [lo, hi].
    fn push_axis(&mut self, lo: f64, hi: f64, spacing: f64, cap: usize) {
        let extent = (hi - lo).max(0.0);
        let nodes = ((extent / spacing).ceil() as usize + 1).clamp(3, cap);
        let step = if extent > 0.0 { extent / (nodes - 1) as f64 } else { spacing };
        let origin = if extent > 0.0 { lo } else { lo - step * ((nodes - 1) / 2) as f64 };
        self.origin.push(origin);
        self.step.push(step);
        self.nodes.push(nodes);
    }

    /// True when every value in [min_j, max_j] falls on a node of axis j,
    /// by the binning's own arithmetic (monotone in the value, so the ends
    /// decide).
    fn covers(&self, min: &[f64], max: &[f64]) -> bool {
        (0..self.dim()).all(|j| {
            let inv = 1.0 / self.step[j];
            let (lo, hi) = ((min[j] - self.origin[j]) * inv, (max[j] - self.origin[j]) * inv);
            lo >= 0.0 && hi < self.nodes[j] as f64 - 0.5
        })
    }

    fn empty() -> Self {
        Self { origin: Vec::new(), step: Vec::new(), nodes: Vec::new() }
    }
}

/// The mode of the particles (row-major `points`, `summary.dim()` per row,
/// normalised or not `weights`) summarised by `summary`, with the rule's
/// bandwidth times `bandwidth_scale`; `None` for a dimension outside 1..=3
/// or a set without mass (the caller falls back to another estimator).
pub fn grid_mode(points: &[f64], weights: &[f64], summary: &BeliefSummary, bandwidth_scale: f64) -> Option<Vec<f64>> {
    let dim = summary.dim();
    if dim == 0 || dim > MAX_GRID_DIM || points.len() < dim || !(bandwidth_scale > 0.0) {
        return None;
    }
    let n_eff = summary.effective_sample_size();
    let factor = bandwidth_scale * (4.0 / ((dim as f64 + 2.0) * n_eff.max(1.0))).powf(1.0 / (dim as f64 + 4.0));
    let cap = max_nodes_per_axis(dim);
    let mean = summary.mean();
    let sd: Vec<f64> = (0..dim).map(|j| summary.variance(j).sqrt()).collect();
    let floor: Vec<f64> = (0..dim).map(|j| 1e-9 * mean[j].abs().max(1.0)).collect();
    // The first grid, from the summary alone.
    let mut grid = Grid::empty();
    for j in 0..dim {
        let h = factor * sd[j].max(floor[j]);
        let lo = summary.min()[j].max(mean[j] - RANGE_SD * sd[j]);
        let hi = summary.max()[j].min(mean[j] + RANGE_SD * sd[j]);
        grid.push_axis(lo - MARGIN * h, hi + MARGIN * h, SPACING * h, cap);
    }
    let mut bins = bin(points, weights, summary.total_weight(), &grid, grid.covers(summary.min(), summary.max()));
    let mut h = vec![0.0; dim];
    for _ in 0..NARROWING_ROUNDS {
        let q = marginal_quantiles(&bins, &grid);
        let mut narrower = Grid::empty();
        let mut shrinks = false;
        for j in 0..dim {
            let iqr = (q[j][2] - q[j][1]) / 1.349;
            let scale = if iqr > 0.0 { sd[j].min(iqr) } else { sd[j] };
            h[j] = factor * scale.max(floor[j]);
            // A bandwidth finer than the grid, or quartiles the grid does not
            // resolve: lay the grid again over the central range.
            let resolved = iqr >= 2.0 * grid.step[j] || sd[j] == 0.0;
            let coarse = !resolved || grid.step[j] > COARSEST * h[j];
            // Unresolved quartiles: the finest grid over the central range.
            let pad = if resolved { MARGIN * h[j] } else { 2.0 * grid.step[j] };
            let (lo, hi) = (q[j][0] - pad, q[j][3] + pad);
            let spacing = if resolved { SPACING * h[j] } else { (hi - lo) / (cap - 1) as f64 };
            let old = (grid.nodes[j] - 1) as f64 * grid.step[j];
            if coarse && hi - lo < 0.5 * old {
                shrinks = true;
                narrower.push_axis(lo, hi, spacing, cap);
            } else {
                narrower.origin.push(grid.origin[j]);
                narrower.step.push(grid.step[j]);
                narrower.nodes.push(grid.nodes[j]);
            }
        }
        if !shrinks {
            break;
        }
        grid = narrower;
        bins = bin(points, weights, summary.total_weight(), &grid, grid.covers(summary.min(), summary.max()));
    }
    // An axis on which every particle agrees has its mode exactly there
    // (nearest-node binning would put it on the nearest node).
    let exact = |mut m: Vec<f64>| {
        for (j, v) in m.iter_mut().enumerate() {
            if summary.min()[j] == summary.max()[j] {
                *v = summary.min()[j];
            }
        }
        m
    };
    let (coarse, _) = smoothed_mode(bins, &grid, &h, 0.0)?;
    if grid.step.iter().zip(&h).all(|(d, h)| *d <= COARSEST * h) {
        return Some(exact(coarse));
    }
    // The grid was capped (a wide spread against the bandwidth): a second,
    // local grid at the full resolution around the coarse mode, wide enough
    // for the kernel of every node within two coarse steps of it.
    let mut fine = Grid::empty();
    for j in 0..dim {
        let half = 2.0 * grid.step[j] + MARGIN * h[j];
        fine.push_axis(coarse[j] - half, coarse[j] + half, SPACING * h[j], 2 * cap);
    }
    let bins = bin(points, weights, summary.total_weight(), &fine, fine.covers(summary.min(), summary.max()));
    smoothed_mode(bins, &fine, &h, MARGIN).map(|(m, _)| exact(m))
}

/// The particles binned onto `grid`'s nearest nodes (those outside it
/// skipped; `covers` says none is), in fixed point of their `total` weight; in parallel above
/// [`PARALLEL_MIN`] particles, exact either way.
fn bin(points: &[f64], weights: &[f64], total: f64, grid: &Grid, covers: bool) -> Vec<f64> {
    let dim = grid.dim();
    let scale = FIXED_POINT / total;
    let strides: Vec<usize> = (0..dim).map(|j| grid.stride(j)).collect();
    let linear = weights.len() < LINEAR_BELOW;
    let run = |p: &[f64], w: &[f64], acc: &mut [u64]| match (dim, covers, linear) {
        (1, true, false) => bin_d::<1, false>(p, w, grid, &strides, scale, acc),
        (1, false, false) => bin_d::<1, true>(p, w, grid, &strides, scale, acc),
        (2, true, false) => bin_d::<2, false>(p, w, grid, &strides, scale, acc),
        (2, false, false) => bin_d::<2, true>(p, w, grid, &strides, scale, acc),
        (_, true, false) => bin_d::<3, false>(p, w, grid, &strides, scale, acc),
        (_, false, false) => bin_d::<3, true>(p, w, grid, &strides, scale, acc),
        (1, true, true) => bin_linear_d::<1, false>(p, w, grid, &strides, scale, acc),
        (1, false, true) => bin_linear_d::<1, true>(p, w, grid, &strides, scale, acc),
        (2, true, true) => bin_linear_d::<2, false>(p, w, grid, &strides, scale, acc),
        (2, false, true) => bin_linear_d::<2, true>(p, w, grid, &strides, scale, acc),
        (_, true, true) => bin_linear_d::<3, false>(p, w, grid, &strides, scale, acc),
        (_, false, true) => bin_linear_d::<3, true>(p, w, grid, &strides, scale, acc),
    };
    let n = weights.len();
    let acc = if n < PARALLEL_MIN {
        let mut acc = vec![0u64; grid.len()];
        run(points, weights, &mut acc);
        acc
    } else {
        // An accumulator for the caller and for each helper that joins
        // (`share_chunks`): integer sums, the same bits whoever bins which chunk.
        let accs = share_chunks(
            n.div_ceil(CHUNK),
            || vec![0u64; grid.len()],
            |c, acc| {
                let (p, w) = chunk(points, weights, dim, c);
                run(p, w, acc);
            },
        );
        let mut it = accs.into_iter();
        let mut acc = it.next().expect("at least one chunk");
        for b in it {
            acc.iter_mut().zip(&b).for_each(|(a, b)| *a = a.wrapping_add(*b));
        }
        acc
    };
    // Every bin is below 2^52: exact through i64.
    acc.into_iter().map(|v| v as i64 as f64 / FIXED_POINT).collect()
}

/// Particles per block of [`bin_d`]: their nodes and shares first (a loop
/// that vectorises), then the additions.
const BLOCK: usize = 256;

/// Nearest-node binning; with `CHECK`, particles outside the grid are skipped
/// (without, the grid must hold every particle). A block's node indices are
/// computed in floating point, round(p_j) stride_j summed exactly (integers
/// far below 2^52), and its weight shares in fixed point, in a loop compiled
/// for AVX2 where the CPU has it; a skipped particle adds a zero share.
fn bin_d<const D: usize, const CHECK: bool>(points: &[f64], weights: &[f64], grid: &Grid, strides: &[usize], scale: f64, acc: &mut [u64]) {
    let (mut origin, mut inv, mut end, mut stride) = ([0.0; D], [0.0; D], [0.0; D], [0.0; D]);
    for j in 0..D {
        origin[j] = grid.origin[j];
        inv[j] = 1.0 / grid.step[j];
        end[j] = grid.nodes[j] as f64 - 0.5;
        stride[j] = strides[j] as f64;
    }
    // The last node, a bound every index is held to (so the additions need no check).
    let last = (acc.len() - 1) as f64;
    wide512(
        #[inline(always)]
        || {
            let (mut idx, mut share) = ([0u64; BLOCK], [0u64; BLOCK]);
            for (xs, ws) in points.chunks(D * BLOCK).zip(weights.chunks(BLOCK)) {
                let n = ws.len();
                for k in 0..n {
                    let mut at = 0.0;
                    let mut inside = true;
                    for j in 0..D {
                        let p = (xs[k * D + j] - origin[j]) * inv[j];
                        if CHECK {
                            inside &= p >= -0.5 && p < end[j];
                        }
                        // Unchecked, the grid holds every particle: p >= 0.
                        let p = if CHECK { p.max(0.0) } else { p };
                        at += round(p) * stride[j];
                    }
                    // A particle outside adds a zero share to node 0.
                    let keep = !CHECK || inside;
                    idx[k] = if keep { fixed(at.max(0.0).min(last)) } else { 0 };
                    share[k] = if keep { fixed(ws[k] * scale) } else { 0 };
                }
                for (&i, &s) in idx[..n].iter().zip(&share[..n]) {
                    // SAFETY: i <= last = acc.len() - 1: every index is held to [0, last] above.
                    let a = unsafe { acc.get_unchecked_mut(i as usize) };
                    *a = a.wrapping_add(s);
                }
            }
        },
    );
}

/// round(v) (to nearest, ties to even) for 0 <= v < 2^51, as a float.
#[inline(always)]
fn round(v: f64) -> f64 {
    const TWO_52: f64 = 4_503_599_627_370_496.0;
    (v + TWO_52) - TWO_52
}

/// Linear binning: each particle's weight shared among the 2^D nodes of its
/// cell in proportion to its position (so a mode between nodes is not moved
/// onto one); with `CHECK`, particles outside the grid are skipped.
fn bin_linear_d<const D: usize, const CHECK: bool>(
    points: &[f64],
    weights: &[f64],
    grid: &Grid,
    strides: &[usize],
    scale: f64,
    acc: &mut [u64],
) {
    let (mut origin, mut inv, mut end, mut stride) = ([0.0; D], [0.0; D], [0.0; D], [0.0; D]);
    for j in 0..D {
        origin[j] = grid.origin[j];
        inv[j] = 1.0 / grid.step[j];
        end[j] = (grid.nodes[j] - 1) as f64;
        stride[j] = strides[j] as f64;
    }
    // Each corner's offset from its cell's lower node, and the last lower
    // node a cell can have (every index is held to it, so the additions need
    // no check).
    let corners = 1usize << D;
    let offset: Vec<usize> = (0..corners).map(|c| (0..D).filter(|&j| (c >> j) & 1 == 1).map(|j| strides[j]).sum()).collect();
    let last = (acc.len() - 1 - offset[corners - 1]) as f64;
    wide512(
        #[inline(always)]
        || {
            let mut base = [0u64; BLOCK];
            let mut share = [[0u64; BLOCK]; 8];
            for (xs, ws) in points.chunks(D * BLOCK).zip(weights.chunks(BLOCK)) {
                let n = ws.len();
                for k in 0..n {
                    let mut at = 0.0;
                    let mut frac = [0.0; D];
                    let mut inside = true;
                    for j in 0..D {
                        let p = (xs[k * D + j] - origin[j]) * inv[j];
                        if CHECK {
                            inside &= p >= 0.0 && p <= end[j];
                        }
                        // The cell's lower node: round(p - 1/2), kept below the last node
                        // (a value on a node may take either neighbouring cell).
                        let i = round((p - 0.5).max(0.0)).min(end[j] - 1.0);
                        at += i * stride[j];
                        frac[j] = (p - i).clamp(0.0, 1.0);
                    }
                    let keep = !CHECK || inside;
                    base[k] = if keep { fixed(at.max(0.0).min(last)) } else { 0 };
                    let ws = if keep { ws[k] * scale } else { 0.0 };
                    for (c, sh) in share.iter_mut().enumerate().take(corners) {
                        let mut wc = ws;
                        for (j, &f) in frac.iter().enumerate() {
                            wc *= if (c >> j) & 1 == 1 { f } else { 1.0 - f };
                        }
                        sh[k] = fixed(wc);
                    }
                }
                for (c, &off) in offset.iter().enumerate() {
                    for (&b, &s) in base[..n].iter().zip(&share[c][..n]) {
                        // SAFETY: b + off <= last + off[last corner] = acc.len() - 1:
                        // every lower node is held to [0, last] above.
                        let a = unsafe { acc.get_unchecked_mut(b as usize + off) };
                        *a = a.wrapping_add(s);
                    }
                }
            }
        },
    );
}

/// round(v) for 0 <= v <= 2^51, without a branch: v + 2^52 has the integer
/// in its mantissa (ulp 1 on [2^52, 2^53)).
#[inline(always)]
fn fixed(v: f64) -> u64 {
    const TWO_52: f64 = 4_503_599_627_370_496.0;
    (v + TWO_52).to_bits().wrapping_sub(TWO_52.to_bits())
}

/// Per axis the quantiles 0.05 %, 25 %, 75 % and 99.95 % of the grid's
/// marginal, each node's mass spread over its half-steps.
fn marginal_quantiles(bins: &[f64], grid: &Grid) -> Vec<[f64; 4]> {
    let dim = grid.dim();
    (0..dim)
        .map(|j| {
            let (n, stride) = (grid.nodes[j], grid.stride(j));
            // The bins are multiples of 2^-51 summing to 1: every partial sum
            // is exact, in any order (so the sums run in eight lanes).
            let mut m = vec![0.0; n];
            for line in bins.chunks_exact(n * stride) {
                if stride == 1 {
                    m.iter_mut().zip(line).for_each(|(mi, v)| *mi += v);
                    continue;
                }
                for (mi, block) in m.iter_mut().zip(line.chunks_exact(stride)) {
                    let mut lanes = [0.0; 8];
                    let mut parts = block.chunks_exact(8);
                    for part in &mut parts {
                        lanes.iter_mut().zip(part).for_each(|(a, v)| *a += v);
                    }
                    *mi += lanes.iter().sum::<f64>() + parts.remainder().iter().sum::<f64>();
                }
            }
            let total: f64 = m.iter().sum();
            [0.0005, 0.25, 0.75, 0.9995].map(|p| {
                let target = p * total;
                let mut cum = 0.0;
                for (i, &v) in m.iter().enumerate() {
                    if cum + v >= target && v > 0.0 {
                        let pos = i as f64 - 0.5 + ((target - cum) / v).clamp(0.0, 1.0);
                        return grid.origin[j] + pos * grid.step[j];
                    }
                    cum += v;
                }
                grid.origin[j] + (n - 1) as f64 * grid.step[j]
            })
        })
        .collect()
}

/// The densest node of the binned Gaussian KDE (bandwidths `h`) on `grid`
/// (refined by a parabola along each axis) and its density, among the nodes
/// at least `inner` bandwidths inside the grid's edges (whose kernels the
/// grid holds whole); `None` when no node has mass.
fn smoothed_mode(mut dens: Vec<f64>, grid: &Grid, h: &[f64], inner: f64) -> Option<(Vec<f64>, f64)> {
    let dim = grid.dim();
    let strides: Vec<usize> = (0..dim).map(|j| grid.stride(j)).collect();
    let sigma: Vec<f64> = (0..dim).map(|j| h[j] / grid.step[j]).collect();
    // Separable Gaussian smoothing.
    let mut tmp = vec![0.0; dens.len()];
    for (j, &stride) in strides.iter().enumerate() {
        smooth_axis(&dens, &mut tmp, &grid.nodes, stride, j, sigma[j]);
        std::mem::swap(&mut dens, &mut tmp);
    }
    // The densest admissible node (the first of equals), refined along each axis.
    let margin: Vec<usize> = (0..dim).map(|j| ((inner * sigma[j]).ceil() as usize).min((grid.nodes[j] - 1) / 2)).collect();
    let mut best = None;
    let mut top = 0.0;
    if margin.iter().all(|&m| m == 0) {
        // Every node admissible: the largest value (max is exact in any
        // order, so it runs in eight lanes), then its first node.
        let mut lanes = [0.0f64; 8];
        let mut parts = dens.chunks_exact(8);
        for part in &mut parts {
            lanes.iter_mut().zip(part).for_each(|(a, &v)| *a = if v > *a { v } else { *a });
        }
        let largest = parts.remainder().iter().chain(&lanes).fold(0.0f64, |a, &v| if v > a { v } else { a });
        if largest > 0.0 {
            top = largest;
            best = dens.iter().position(|&v| v == largest);
        }
    } else {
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

/// `out` = `input` convolved along axis `axis` (stride `stride`, `nodes` per
/// axis) with a Gaussian of standard deviation `sigma` nodes, truncated at
/// [`TRUNCATION`] of them (zero outside the grid).
///
/// Register-blocked: [`STRIP`] outputs at a time, each the sum over the taps
/// in one order (from the lowest offset up) kept in registers (an axpy per
/// tap would load and store every output once a tap; a strip of one vector
/// would wait on its one chain of additions); compiled for AVX2 where the
/// CPU has it. Along the last axis (contiguous lines) each line is first
/// copied into a zero-padded buffer, so that every output sums over all taps.
fn smooth_axis(input: &[f64], out: &mut [f64], nodes: &[usize], stride: usize, axis: usize, sigma: f64) {
    const W: usize = STRIP;
    let n = nodes[axis];
    let radius = ((TRUNCATION * sigma).ceil() as usize).min(n - 1);
    let taps: Vec<f64> = (0..=radius).map(|k| (-0.5 * (k as f64 / sigma).powi(2)).exp()).collect();
    // Tap of offset d - radius, d in 0..=2 radius.
    let full: Vec<f64> = (0..=2 * radius).map(|d| taps[d.abs_diff(radius)]).collect();
    if stride == 1 {
        // out[i] = sum over d of full[d] pad[i + d], pad = line shifted by radius.
        let mut pad = vec![0.0; n + 2 * radius + W];
        wide512(
            #[inline(always)]
            || {
                for (line_in, line_out) in input.chunks_exact(n).zip(out.chunks_exact_mut(n)) {
                    pad[radius..radius + n].copy_from_slice(line_in);
                    for i0 in (0..n).step_by(W) {
                        let acc = strip_sum::<W>(&full, |d| &pad[i0 + d..i0 + d + W]);
                        let m = (n - i0).min(W);
                        line_out[i0..i0 + m].copy_from_slice(&acc[..m]);
                    }
                }
            },
        );
        return;
    }
    // Each line along the axis is n blocks of `stride` contiguous values:
    // out block i = sum over k of taps[|i - k|] in block k, |i - k| <= radius.
    wide512(
        #[inline(always)]
        || {
            for (line_in, line_out) in input.chunks_exact(n * stride).zip(out.chunks_exact_mut(n * stride)) {
                for i in 0..n {
                    let (lo, hi) = (i.saturating_sub(radius), (i + radius).min(n - 1));
                    let t = &full[lo + radius - i..=hi + radius - i];
                    let dst = &mut line_out[i * stride..(i + 1) * stride];
                    let src = |c: usize, d: usize| (lo + d) * stride + c;
                    // Strips of STRIP, then of 4, then single outputs.
                    let (wide_end, narrow_end) = (stride / W * W, stride / 4 * 4);
                    for c0 in (0..wide_end).step_by(W) {
                        dst[c0..c0 + W].copy_from_slice(&strip_sum::<W>(t, |d| &line_in[src(c0, d)..src(c0, d) + W]));
                    }
                    for c0 in (wide_end..narrow_end).step_by(4) {
                        dst[c0..c0 + 4].copy_from_slice(&strip_sum::<4>(t, |d| &line_in[src(c0, d)..src(c0, d) + 4]));
                    }
                    for c in narrow_end..stride {
                        dst[c] = strip_sum::<1>(t, |d| &line_in[src(c, d)..src(c, d) + 1])[0];
                    }
                }
            }
        },
    );
}

/// Outputs a strip of the smoothing computes at once (eight AVX2 vectors).
const STRIP: usize = 32;

/// sum over d (ascending) of taps[d] src(d), element-wise over a strip of `S`.
#[inline(always)]
fn strip_sum<'a, const S: usize>(taps: &[f64], src: impl Fn(usize) -> &'a [f64]) -> [f64; S] {
    let mut acc = [0.0; S];
    for (d, &t) in taps.iter().enumerate() {
        let s: &[f64; S] = src(d).try_into().expect("a strip");
        for l in 0..S {
            acc[l] += t * s[l];
        }
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    fn mode(p: &[f64], w: &[f64], dim: usize) -> Option<Vec<f64>> {
        grid_mode(p, w, &BeliefSummary::of_points(p, w, dim), 1.0)
    }

    fn gaussian(n: usize, seed: u64, mean: &[f64], sd: f64) -> Vec<f64> {
        let mut rng = StdRng::seed_from_u64(seed);
        let nd = Normal::new(0.0, sd).unwrap();
        (0..n).flat_map(|_| mean.iter().map(|m| m + nd.sample(&mut rng)).collect::<Vec<_>>()).collect()
    }

    #[test]
    fn the_smoothing_is_the_literal_truncated_convolution() {
        let mut rng = StdRng::seed_from_u64(5);
        for nodes in [vec![7usize], vec![3, 9], vec![13, 6], vec![4, 5, 11], vec![9, 1, 3]] {
            let len: usize = nodes.iter().product();
            let input: Vec<f64> = (0..len).map(|_| if rng.random::<f64>() < 0.3 { 0.0 } else { rng.random() }).collect();
            for axis in 0..nodes.len() {
                let stride: usize = nodes[axis + 1..].iter().product();
                for sigma in [0.3, 1.0, 1.7] {
                    let mut out = vec![f64::NAN; len];
                    smooth_axis(&input, &mut out, &nodes, stride, axis, sigma);
                    let n = nodes[axis];
                    let radius = ((TRUNCATION * sigma).ceil() as usize).min(n - 1);
                    for (idx, &o) in out.iter().enumerate() {
                        let i = (idx / stride) % n;
                        let base = idx - i * stride;
                        let want: f64 = (0..n)
                            .filter(|k| k.abs_diff(i) <= radius)
                            .map(|k| (-0.5 * (k.abs_diff(i) as f64 / sigma).powi(2)).exp() * input[base + k * stride])
                            .sum();
                        assert!(
                            (o - want).abs() <= 1e-14 * (1.0 + want.abs()),
                            "{nodes:?} axis {axis} sigma {sigma} node {idx}: {o} vs {want}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn fixed_point_rounds_to_the_nearest_integer() {
        for (v, r) in [(0.0, 0), (0.4, 0), (0.6, 1), (2.0, 2), (1e10 + 0.3, 10_000_000_000), (FIXED_POINT, 1u64 << 51)] {
            assert_eq!(fixed(v), r, "{v}");
        }
    }

    #[test]
    fn the_same_bits_whatever_the_thread_count() {
        let n = 100_000;
        let mut p = gaussian(n / 2, 7, &[1.75, 0.0], 0.25);
        p.extend(gaussian(n / 2, 8, &[2.6, 1.0], 0.25));
        let w: Vec<f64> = (0..n).map(|i| 1.0 + (i % 7) as f64).collect();
        let here = mode(&p, &w, 2).unwrap();
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            assert_eq!(pool.install(|| mode(&p, &w, 2)).unwrap(), here);
        }
    }

    #[test]
    fn the_mode_of_a_gaussian_in_one_to_three_dimensions() {
        for (dim, mean) in [(1, vec![0.7]), (2, vec![1.0, -2.0]), (3, vec![0.5, 2.0, -1.0])] {
            let n = 100_000;
            let p = gaussian(n, 3, &mean, 0.5);
            let w = vec![1.0 / n as f64; n];
            let m = mode(&p, &w, dim).unwrap();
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
        let m = mode(&p, &w, 2).unwrap();
        assert!((m[0] - 3.0).abs() < 0.1 && (m[1] - 1.0).abs() < 0.1, "{m:?}");
    }

    #[test]
    fn a_permutation_changes_only_the_round_off() {
        let n = 5_000;
        let mut p = gaussian(n / 2, 4, &[1.75, 0.0], 0.25);
        p.extend(gaussian(n / 2, 5, &[2.0, 0.5], 0.25));
        let w = vec![1.0 / n as f64; n];
        let m = mode(&p, &w, 2).unwrap();
        let mut rng = StdRng::seed_from_u64(9);
        let mut order: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        let q: Vec<f64> = order.iter().flat_map(|&i| [p[2 * i], p[2 * i + 1]]).collect();
        let m2 = mode(&q, &w, 2).unwrap();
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
        let m = mode(&p, &w, 2).unwrap();
        assert!(m[0].abs() < 0.02 && m[1].abs() < 0.02, "{m:?}");
    }

    #[test]
    fn identical_particles_and_unsupported_dimensions() {
        let p = vec![1.0, 2.0, 1.0, 2.0, 1.0, 2.0];
        let w = vec![1.0 / 3.0; 3];
        let m = mode(&p, &w, 2).unwrap();
        assert!((m[0] - 1.0).abs() < 1e-6 && (m[1] - 2.0).abs() < 1e-6, "{m:?}");
        assert!(mode(&[0.0; 8], &[0.5, 0.5], 4).is_none());
    }
}
