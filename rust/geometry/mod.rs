//! Planar geometry in the core: convex polygons with exact predicates
//! ([`ConvexPolygon`]), batched continuous collision checks of paths
//! ([`path_collisions`], [`paths_collisions`]), inflation by a margin, and a
//! global start for the planner: the k best collision-free routes in distinct
//! homotopy classes ([`global_routes`]), resampled and turned into controls
//! ([`resample`], [`route_controls`]).
//!
//! The few predicates needed are written here on top of the `robust` crate's
//! exact orientation test rather than taken from `geo` or `parry2d` (each a
//! large dependency tree for four predicates); the graph search is the
//! `pathfinding` crate's Dijkstra.

mod collision;
mod follow;
mod map;
mod polygon;
mod routes;

pub use collision::{check_path, path_collisions, path_is_free, paths_collisions, point_inside};
pub use follow::{resample, route_controls, RouteControls};
pub use map::ObstacleMap;
pub use polygon::{orient, point_segment_distance, ConvexPolygon, Point};
pub use routes::{global_routes, EndpointPolicy, GlobalRoutes, Route, RouteSettings};
