//! A uniform grid over axis-aligned boxes in the plane of two coordinates:
//! which boxes may meet a query box, without looking at the others. The
//! obstacle penalty keeps one over its ellipsoids' boxes of non-negligible
//! values, so a state or a segment looks only at the ellipsoids near it
//! (the house has 146, of which a segment meets a handful).

/// Boxes (their first two coordinates) bucketed by the grid cells they meet,
/// in compressed rows: cell c holds `items[starts[c]..starts[c + 1]]`.
#[derive(Debug, Clone)]
pub(crate) struct BoxGrid {
    origin: [f64; 2],
    cell: [f64; 2],
    dims: [usize; 2],
    starts: Vec<u32>,
    items: Vec<u32>,
    /// Each bucketed box's cell range (x0, x1, y0, y1), inclusive.
    ranges: Vec<[usize; 4]>,
    /// Boxes with an unbounded side: candidates of every query.
    unbounded: Vec<u32>,
}

impl BoxGrid {
    /// The grid of `count` boxes whose lows and highs in coordinates 0 and 1
    /// `corner(i)` gives as ([lo0, lo1], [hi0, hi1]); about four cells per box.
    pub fn build(count: usize, corner: impl Fn(usize) -> ([f64; 2], [f64; 2])) -> Self {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        let mut bounded = Vec::with_capacity(count);
        let mut unbounded = Vec::new();
        for i in 0..count {
            let (l, h) = corner(i);
            if l.iter().chain(&h).all(|v| v.is_finite()) {
                for d in 0..2 {
                    lo[d] = lo[d].min(l[d]);
                    hi[d] = hi[d].max(h[d]);
                }
                bounded.push(i);
            } else {
                unbounded.push(i as u32);
            }
        }
        let mut grid = Self {
            origin: lo,
            cell: [1.0; 2],
            dims: [1, 1],
            starts: vec![0, 0],
            items: Vec::new(),
            ranges: vec![[0; 4]; count],
            unbounded,
        };
        if bounded.is_empty() {
            return grid;
        }
        let extent = [(hi[0] - lo[0]).max(1e-12), (hi[1] - lo[1]).max(1e-12)];
        // About 4 cells per box, in the extent's aspect, at most 256 a side.
        let cells = (4 * bounded.len()) as f64;
        let nx = ((cells * extent[0] / extent[1]).sqrt().round() as usize).clamp(1, 256);
        let ny = ((cells / nx as f64).round() as usize).clamp(1, 256);
        grid.dims = [nx, ny];
        grid.cell = [extent[0] / nx as f64, extent[1] / ny as f64];
        let mut counts = vec![0u32; nx * ny];
        for &i in &bounded {
            let (l, h) = corner(i);
            let r = grid.cell_range(l, h).expect("a bounded box lies inside the grid");
            grid.ranges[i] = r;
            for y in r[2]..=r[3] {
                for x in r[0]..=r[1] {
                    counts[y * nx + x] += 1;
                }
            }
        }
        let mut starts = Vec::with_capacity(nx * ny + 1);
        starts.push(0u32);
        for c in &counts {
            starts.push(starts.last().expect("not empty") + c);
        }
        let mut fill = starts.clone();
        let mut items = vec![0u32; *starts.last().expect("not empty") as usize];
        for &i in &bounded {
            let r = grid.ranges[i];
            for y in r[2]..=r[3] {
                for x in r[0]..=r[1] {
                    let c = y * nx + x;
                    items[fill[c] as usize] = i as u32;
                    fill[c] += 1;
                }
            }
        }
        grid.starts = starts;
        grid.items = items;
        grid
    }

    /// The inclusive cell range a box meets, clamped to the grid; `None` when
    /// it misses the grid (or is not finite).
    fn cell_range(&self, lo: [f64; 2], hi: [f64; 2]) -> Option<[usize; 4]> {
        let mut r = [0usize; 4];
        for d in 0..2 {
            let (a, b) = ((lo[d] - self.origin[d]) / self.cell[d], (hi[d] - self.origin[d]) / self.cell[d]);
            let top = self.dims[d] as f64;
            if !(b >= 0.0 && a <= top) {
                return None;
            }
            r[2 * d] = a.max(0.0).floor().min(top - 1.0) as usize;
            r[2 * d + 1] = b.floor().min(top - 1.0).max(0.0) as usize;
        }
        Some(r)
    }

    /// Calls `f(i)` once for every box i that may meet the query box (a
    /// superset of those that do: the caller checks), until `f` returns true;
    /// returns whether it did.
    pub fn any(&self, lo: [f64; 2], hi: [f64; 2], mut f: impl FnMut(usize) -> bool) -> bool {
        for &i in &self.unbounded {
            if f(i as usize) {
                return true;
            }
        }
        let Some(q) = self.cell_range(lo, hi) else {
            return false;
        };
        let nx = self.dims[0];
        for y in q[2]..=q[3] {
            for x in q[0]..=q[1] {
                let c = y * nx + x;
                for &i in &self.items[self.starts[c] as usize..self.starts[c + 1] as usize] {
                    // Once per box: at the first cell of the query that holds it.
                    let r = self.ranges[i as usize];
                    if x == r[0].max(q[0]) && y == r[2].max(q[2]) && f(i as usize) {
                        return true;
                    }
                }
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every box that meets a query box is visited exactly once (against
    /// brute force over random boxes and queries, an unbounded box included).
    #[test]
    fn visits_each_meeting_box_once() {
        let mut seed = 7u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut boxes = Vec::new();
        for _ in 0..120 {
            let (x, y, w, h) = (next() * 10.0, next() * 6.0, next() * 1.5, next() * 0.8);
            boxes.push(([x, y], [x + w, y + h]));
        }
        boxes.push(([f64::NEG_INFINITY, 1.0], [2.0, 3.0]));
        let grid = BoxGrid::build(boxes.len(), |i| boxes[i]);
        for _ in 0..500 {
            let (x, y, w, h) = (next() * 14.0 - 2.0, next() * 10.0 - 2.0, next() * 2.0, next() * 2.0);
            let (lo, hi) = ([x, y], [x + w, y + h]);
            let mut seen = vec![0u32; boxes.len()];
            grid.any(lo, hi, |i| {
                seen[i] += 1;
                false
            });
            for (i, (bl, bh)) in boxes.iter().enumerate() {
                let meets = (0..2).all(|d| lo[d] <= bh[d] && hi[d] >= bl[d]);
                if meets {
                    assert_eq!(seen[i], 1, "box {i} meets the query and was visited {} times", seen[i]);
                } else {
                    assert!(seen[i] <= 1, "box {i} visited twice");
                }
            }
        }
        // Stopping early.
        let mut calls = 0;
        assert!(grid.any([0.0, 0.0], [10.0, 6.0], |_| {
            calls += 1;
            true
        }));
        assert_eq!(calls, 1);
    }
}
