//! The true obstacles of a planning problem as the planner's global start and
//! its collision test see them: convex polygons in the plane of two state
//! components, with the margin the routes keep.

use super::collision::path_is_free;
use super::polygon::{ConvexPolygon, Point};
use super::routes::RouteSettings;
use crate::error::{BeliefPlanError, Result};

/// Polygons over the state components `position` = (i, j), and the settings
/// of the global routes around them (their `margin` is the clearance kept).
#[derive(Debug, Clone)]
pub struct ObstacleMap {
    polygons: Vec<ConvexPolygon>,
    position: (usize, usize),
    routes: RouteSettings,
}

impl ObstacleMap {
    /// A map; `routes` validated (its `routes` count is replaced per solve by
    /// the solver's `global_routes` setting).
    pub fn new(polygons: Vec<ConvexPolygon>, position: (usize, usize), routes: RouteSettings) -> Result<Self> {
        routes.validate()?;
        if position.0 == position.1 {
            return Err(BeliefPlanError::param("obstacle map position", format!("{position:?}"), "needs two different state components"));
        }
        Ok(Self { polygons, position, routes })
    }

    pub fn polygons(&self) -> &[ConvexPolygon] {
        &self.polygons
    }
    pub fn position(&self) -> (usize, usize) {
        self.position
    }
    pub fn route_settings(&self) -> &RouteSettings {
        &self.routes
    }
    /// The planar point of a state.
    pub fn point(&self, state: &[f64]) -> Point {
        [state[self.position.0], state[self.position.1]]
    }

    /// Whether every segment of a state path (flat, rows of `state_dim`) is clear of every polygon.
    pub fn path_is_clear(&self, states: &[f64], state_dim: usize) -> bool {
        let path: Vec<Point> = states.chunks_exact(state_dim).map(|x| self.point(x)).collect();
        path_is_free(&path, &self.polygons)
    }
}
