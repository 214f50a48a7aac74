//! Batched collision checks of polylines against a set of convex polygons:
//! every segment checked continuously (exactly), not only its end points.

use rayon::prelude::*;

use super::polygon::{ConvexPolygon, Point};
use crate::error::{BeliefPlanError, Result};

/// Index of the first polygon containing `p` (boundary included), if any.
pub fn point_inside(p: Point, polygons: &[ConvexPolygon]) -> Option<usize> {
    polygons.iter().position(|s| s.contains(p))
}

/// Checks that a path is finite; names the first bad point.
pub fn check_path(what: &str, path: &[Point]) -> Result<()> {
    match path.iter().position(|p| !(p[0].is_finite() && p[1].is_finite())) {
        Some(index) => Err(BeliefPlanError::NonFinite { what: what.into(), index }),
        None => Ok(()),
    }
}

/// (segment index t, polygon index) for every segment `path[t]-path[t+1]` that
/// touches a polygon (boundary included), in order of t then polygon; a path
/// of one point is checked as a point (segment index 0), an empty path has no
/// collisions.
pub fn path_collisions(path: &[Point], polygons: &[ConvexPolygon]) -> Vec<(usize, usize)> {
    if path.len() == 1 {
        return point_inside(path[0], polygons).map(|i| vec![(0, i)]).unwrap_or_default();
    }
    let mut hits = Vec::new();
    for (t, w) in path.windows(2).enumerate() {
        for (i, s) in polygons.iter().enumerate() {
            if s.segment_intersects(w[0], w[1]) {
                hits.push((t, i));
            }
        }
    }
    hits
}

/// [`path_collisions`] for many paths (in parallel).
pub fn paths_collisions(paths: &[Vec<Point>], polygons: &[ConvexPolygon]) -> Vec<Vec<(usize, usize)>> {
    paths.par_iter().map(|p| path_collisions(p, polygons)).collect()
}

/// True when no segment of the path touches any polygon.
pub fn path_is_free(path: &[Point], polygons: &[ConvexPolygon]) -> bool {
    if path.len() == 1 {
        return point_inside(path[0], polygons).is_none();
    }
    path.windows(2).all(|w| polygons.iter().all(|s| !s.segment_intersects(w[0], w[1])))
}
