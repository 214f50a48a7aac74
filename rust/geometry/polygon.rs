//! Convex polygons: validation, exact predicates, inflation by a margin.
//!
//! Orientation tests use Shewchuk's adaptive-precision `orient2d` (the
//! `robust` crate), so point-in-polygon and segment-vs-polygon answers are
//! exact for the stored vertices (no tolerance decides a touching case).

use crate::error::{BeliefPlanError, Result};

/// A point of the plane.
pub type Point = [f64; 2];

/// Twice the signed area of the triangle (a, b, c), with its sign exact:
/// > 0 when c lies left of the directed line a -> b, 0 when collinear.
pub fn orient(a: Point, b: Point, c: Point) -> f64 {
    robust::orient2d(robust::Coord { x: a[0], y: a[1] }, robust::Coord { x: b[0], y: b[1] }, robust::Coord { x: c[0], y: c[1] })
}

/// A convex polygon, vertices counter-clockwise (reordered when given
/// clockwise), consecutive duplicates removed; with its bounding box.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPolygon {
    vertices: Vec<Point>,
    lo: Point,
    hi: Point,
}

/// Two non-adjacent edges (i, j) of the closed polygon `v` that cross
/// properly (each edge's ends strictly on both sides of the other).
fn crossing_edges(v: &[Point]) -> Option<(usize, usize)> {
    let n = v.len();
    for i in 0..n {
        let (a, b) = (v[i], v[(i + 1) % n]);
        for j in (i + 2)..n {
            if i == 0 && j == n - 1 {
                continue; // adjacent through vertex 0
            }
            let (c, d) = (v[j], v[(j + 1) % n]);
            if orient(a, b, c) * orient(a, b, d) < 0.0 && orient(c, d, a) * orient(c, d, b) < 0.0 {
                return Some((i, j));
            }
        }
    }
    None
}

impl ConvexPolygon {
    /// Validates and normalises: at least 3 distinct vertices, finite, non-zero
    /// area, convex (every vertex on or left of every edge, up to a relative
    /// 1e-12 of the squared size, the tolerance the Python check has), wound
    /// once (a star whose every turn is left is rejected).
    pub fn new(vertices: &[Point]) -> Result<Self> {
        let bad = |reason: &str| BeliefPlanError::param("polygon", format!("{} vertices", vertices.len()), reason);
        if let Some(i) = vertices.iter().position(|p| !(p[0].is_finite() && p[1].is_finite())) {
            return Err(BeliefPlanError::NonFinite { what: "polygon vertices".into(), index: i });
        }
        let mut v = dedup_cyclic(vertices);
        if v.len() < 3 {
            return Err(bad("a polygon needs at least 3 distinct vertices"));
        }
        if let Some((i, j)) = crossing_edges(&v) {
            return Err(bad(&format!(
                "polygon is not convex: its edges {i} and {j} cross (a bow-tie?): list the vertices in order around the boundary"
            )));
        }
        let area2 = signed_area2(&v);
        let (lo, hi) = bounds(&v);
        let size2 = (hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2);
        if !(size2.is_finite() && area2.is_finite()) {
            return Err(bad("the polygon's coordinates are too large (its extent squared overflows)"));
        }
        if area2.abs() <= 1e-12 * size2.max(f64::MIN_POSITIVE) || area2.abs() < 1e-12 {
            return Err(bad("polygon has zero area"));
        }
        if area2 < 0.0 {
            v.reverse();
        }
        let tol = 1e-12 * size2;
        let n = v.len();
        for i in 0..n {
            let (a, b) = (v[i], v[(i + 1) % n]);
            if v.iter().any(|&p| orient(a, b, p) < -tol) {
                return Err(bad("polygon is not convex (a vertex lies right of an edge)"));
            }
        }
        if (turning(&v) - std::f64::consts::TAU).abs() > std::f64::consts::PI {
            return Err(bad("polygon is not convex: its boundary winds around more than once"));
        }
        Ok(Self { vertices: v, lo, hi })
    }

    /// The axis-aligned rectangle lo <= x <= hi (lo < hi in both axes).
    pub fn rectangle(lo: Point, hi: Point) -> Result<Self> {
        if !(lo.iter().chain(hi.iter()).all(|v| v.is_finite())) {
            return Err(BeliefPlanError::NonFinite { what: "rectangle corners".into(), index: 0 });
        }
        if !(hi[0] > lo[0] && hi[1] > lo[1]) {
            return Err(BeliefPlanError::param("rectangle", format!("min {lo:?} max {hi:?}"), "needs min < max in both axes"));
        }
        Self::new(&[lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])
    }

    /// Convex by construction (inflation): no validation, duplicates dropped.
    fn trusted(vertices: Vec<Point>) -> Self {
        let v = dedup_cyclic(&vertices);
        let (lo, hi) = bounds(&v);
        Self { vertices: v, lo, hi }
    }

    /// The vertices, counter-clockwise.
    pub fn vertices(&self) -> &[Point] {
        &self.vertices
    }

    /// The bounding box (lower corner, upper corner).
    pub fn bounds(&self) -> (Point, Point) {
        (self.lo, self.hi)
    }

    /// The area.
    pub fn area(&self) -> f64 {
        0.5 * signed_area2(&self.vertices)
    }

    /// The vertex mean (an interior point).
    pub fn centroid(&self) -> Point {
        let n = self.vertices.len() as f64;
        let s = self.vertices.iter().fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
        [s[0] / n, s[1] / n]
    }

    fn edges(&self) -> impl Iterator<Item = (Point, Point)> + '_ {
        let n = self.vertices.len();
        (0..n).map(move |i| (self.vertices[i], self.vertices[(i + 1) % n]))
    }

    fn box_misses(&self, a: Point, b: Point) -> bool {
        a[0].max(b[0]) < self.lo[0] || a[0].min(b[0]) > self.hi[0] || a[1].max(b[1]) < self.lo[1] || a[1].min(b[1]) > self.hi[1]
    }

    /// True for a point inside or on the boundary (exact).
    pub fn contains(&self, p: Point) -> bool {
        !self.box_misses(p, p) && self.edges().all(|(a, b)| orient(a, b, p) >= 0.0)
    }

    /// True for a point strictly inside (exact).
    pub fn contains_strictly(&self, p: Point) -> bool {
        !self.box_misses(p, p) && self.edges().all(|(a, b)| orient(a, b, p) > 0.0)
    }

    /// True when the closed segment a-b touches the closed polygon (exact;
    /// separating axes: the polygon's edge normals and the segment's normal).
    pub fn segment_intersects(&self, a: Point, b: Point) -> bool {
        if self.box_misses(a, b) {
            return false;
        }
        if self.edges().any(|(c, d)| orient(c, d, a) < 0.0 && orient(c, d, b) < 0.0) {
            return false;
        }
        if a == b {
            return true;
        }
        let left = self.vertices.iter().all(|&v| orient(a, b, v) > 0.0);
        let right = self.vertices.iter().all(|&v| orient(a, b, v) < 0.0);
        !(left || right)
    }

    /// True when the closed segment a-b meets the polygon's interior (exact):
    /// a segment along an edge or through a vertex only touches it.
    pub fn segment_enters(&self, a: Point, b: Point) -> bool {
        if self.box_misses(a, b) {
            return false;
        }
        if self.edges().any(|(c, d)| orient(c, d, a) <= 0.0 && orient(c, d, b) <= 0.0) {
            return false;
        }
        if a == b {
            return true;
        }
        let left = self.vertices.iter().all(|&v| orient(a, b, v) >= 0.0);
        let right = self.vertices.iter().all(|&v| orient(a, b, v) <= 0.0);
        !(left || right)
    }

    /// Euclidean distance from a point to the polygon (0 inside).
    pub fn distance(&self, p: Point) -> f64 {
        if self.contains(p) {
            return 0.0;
        }
        self.edges().map(|(a, b)| point_segment_distance(p, a, b)).fold(f64::INFINITY, f64::min)
    }

    /// A convex polygon containing the Minkowski sum of this one with the disc
    /// of radius `margin` (the points within `margin` of it): each edge offset
    /// outward by `margin`, each corner's arc replaced by tangent edges, at most
    /// `max_arc_angle` of arc each (vertices at distance margin / cos(delta / 2)
    /// from the corner). Conservative, and at most margin (1 / cos(max_arc_angle / 2) - 1)
    /// larger than the true sum anywhere.
    pub fn inflate(&self, margin: f64, max_arc_angle: f64) -> Result<Self> {
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(BeliefPlanError::param("margin", margin, "must be finite and >= 0"));
        }
        if !(max_arc_angle > 0.0 && max_arc_angle <= std::f64::consts::FRAC_PI_2) {
            return Err(BeliefPlanError::param("max_arc_angle", max_arc_angle, "must be in (0, pi/2]"));
        }
        if margin == 0.0 {
            return Ok(self.clone());
        }
        let v = &self.vertices;
        let n = v.len();
        let normal_angle = |i: usize| {
            let (a, b) = (v[i], v[(i + 1) % n]);
            (-(b[0] - a[0])).atan2(b[1] - a[1]) // outward normal (dy, -dx) of a CCW edge
        };
        let mut out = Vec::with_capacity(4 * n);
        for (i, corner) in v.iter().enumerate() {
            let from = normal_angle((i + n - 1) % n);
            let mut sweep = normal_angle(i) - from;
            while sweep < 0.0 {
                sweep += std::f64::consts::TAU;
            }
            if sweep > std::f64::consts::PI {
                sweep = 0.0; // a collinear vertex (rounding gave a full turn)
            }
            let pieces = ((sweep / max_arc_angle).ceil() as usize).max(1);
            let delta = sweep / pieces as f64;
            let reach = margin / (0.5 * delta).cos();
            for j in 0..pieces {
                let phi = from + (j as f64 + 0.5) * delta;
                out.push([corner[0] + reach * phi.cos(), corner[1] + reach * phi.sin()]);
            }
        }
        Ok(Self::trusted(out))
    }
}

/// Distance from p to the segment a-b.
pub fn point_segment_distance(p: Point, a: Point, b: Point) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
    ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
}

fn dedup_cyclic(v: &[Point]) -> Vec<Point> {
    let mut out: Vec<Point> = Vec::with_capacity(v.len());
    for &p in v {
        if out.last() != Some(&p) {
            out.push(p);
        }
    }
    while out.len() > 1 && out.first() == out.last() {
        out.pop();
    }
    out
}

fn signed_area2(v: &[Point]) -> f64 {
    (1..v.len().saturating_sub(1)).map(|i| orient(v[0], v[i], v[i + 1])).sum()
}

fn bounds(v: &[Point]) -> (Point, Point) {
    v.iter().fold(([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]), |(lo, hi), p| {
        ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
    })
}

/// Sum of the exterior angles (2 pi for a simple convex polygon, 4 pi wound twice).
fn turning(v: &[Point]) -> f64 {
    let n = v.len();
    (0..n)
        .map(|i| {
            let (a, b, c) = (v[i], v[(i + 1) % n], v[(i + 2) % n]);
            let (d1, d2) = ([b[0] - a[0], b[1] - a[1]], [c[0] - b[0], c[1] - b[1]]);
            (d1[0] * d2[1] - d1[1] * d2[0]).atan2(d1[0] * d2[0] + d1[1] * d2[1])
        })
        .sum()
}
