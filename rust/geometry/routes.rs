//! A global start: the k best collision-free routes from a start point to a
//! goal point through the free space, in distinct homotopy classes.
//!
//! The obstacles are inflated by the margin (times 1 + `clearance_slack`) into
//! convex polygons ([`ConvexPolygon::inflate`]); the visibility graph joins
//! the start, the goal and every inflated vertex not inside another inflated
//! polygon by the segments that enter no inflated polygon and are tangent to
//! the polygons at their ends (the only segments a shortest path uses).
//!
//! **Distinct routes.** Each obstacle i gets a ray from its centroid straight
//! up (+y). A route's *signature* counts, per obstacle, its crossings of that
//! ray (+1 left to right, -1 right to left). Two routes with the same ends and
//! different signatures pass some obstacle on different sides (they are in
//! different homology classes of the plane minus the obstacles, hence not
//! homotopic). The search is Dijkstra's on the graph augmented with the
//! signature (`pathfinding::dijkstra_reach`, states (vertex, signature)):
//! the goal states pop in increasing length, each with a signature not seen
//! before, so the i-th popped goal state is the shortest route of the i-th
//! shortest class. Signature entries stay in {-1, 0, 1} (a route winding fully
//! around an obstacle is not offered), and classes longer than
//! `max_length_ratio` times the shortest are dropped.
//!
//! **Ends inside the margin.** A start or goal inside a true obstacle is an
//! error. One within the margin of an obstacle (inside an inflated polygon)
//! is, with [`EndpointPolicy::NearestFree`] (the default), joined by a straight
//! segment to the nearest point outside every inflated polygon (reported in
//! [`GlobalRoutes::start_exit`] / [`GlobalRoutes::goal_exit`]; that segment
//! is inside the margin but checked clear of the true obstacles); with
//! [`EndpointPolicy::Error`] it is an error.

use std::collections::HashMap;
use std::time::Instant;

use pathfinding::prelude::dijkstra_reach;

use super::collision::{check_path, point_inside};
use super::follow::dist;
use super::polygon::{ConvexPolygon, Point};
use crate::error::{BeliefPlanError, Result};

/// What to do with a start or goal within the margin of an obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EndpointPolicy {
    /// Go straight to the nearest free point first (the default).
    #[default]
    NearestFree,
    /// Refuse ([`BeliefPlanError::NotFree`]).
    Error,
}

/// Settings of [`global_routes`].
#[derive(Debug, Clone, PartialEq)]
pub struct RouteSettings {
    /// Clearance from the true obstacles (the scenario's margin). Default 0.1.
    pub margin: f64,
    /// k, the number of distinct routes wanted (fewer when fewer classes
    /// exist within `max_length_ratio`). Default 3.
    pub routes: usize,
    /// Largest arc per corner of the inflated polygons (radians, in (0, pi/2]);
    /// smaller is closer to the true disc inflation but gives more vertices.
    /// Default pi/4 (at most 8.2 % of the margin of extra clearance).
    pub max_arc_angle: f64,
    /// The graph's polygons are inflated by margin (1 + slack), so that routes
    /// that hug them stay strictly outside the margin. Default 1e-3.
    pub clearance_slack: f64,
    /// Routes longer than this times the shortest are dropped. Default 3.
    pub max_length_ratio: f64,
    /// Bound on the search's popped states (the search reports truncation
    /// when it stops there). Default 200 000.
    pub max_expansions: usize,
    /// Start or goal within the margin. Default [`EndpointPolicy::NearestFree`].
    pub endpoints: EndpointPolicy,
}

impl Default for RouteSettings {
    fn default() -> Self {
        Self {
            margin: 0.1,
            routes: 3,
            max_arc_angle: std::f64::consts::FRAC_PI_4,
            clearance_slack: 1e-3,
            max_length_ratio: 3.0,
            max_expansions: 200_000,
            endpoints: EndpointPolicy::NearestFree,
        }
    }
}

impl RouteSettings {
    /// Checks every field's range; the error names the field.
    pub fn validate(&self) -> Result<()> {
        use BeliefPlanError as E;
        if !(self.margin.is_finite() && self.margin >= 0.0) {
            return Err(E::param("margin", self.margin, "must be finite and >= 0"));
        }
        if self.routes == 0 {
            return Err(E::param("routes", self.routes, "must be >= 1"));
        }
        if !(self.max_arc_angle > 0.0 && self.max_arc_angle <= std::f64::consts::FRAC_PI_2) {
            return Err(E::param("max_arc_angle", self.max_arc_angle, "must be in (0, pi/2]"));
        }
        if !(self.clearance_slack.is_finite() && self.clearance_slack > 0.0 && self.clearance_slack < 1.0) {
            return Err(E::param("clearance_slack", self.clearance_slack, "must be in (0, 1)"));
        }
        if self.max_length_ratio.is_nan() || self.max_length_ratio < 1.0 {
            return Err(E::param("max_length_ratio", self.max_length_ratio, "must be >= 1 (inf allowed)"));
        }
        if self.max_expansions == 0 {
            return Err(E::param("max_expansions", self.max_expansions, "must be >= 1"));
        }
        Ok(())
    }
}

/// One route: a polyline from the start to the goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// The polyline, start first, goal last.
    pub points: Vec<Point>,
    /// Its length.
    pub length: f64,
    /// Signed crossings of each obstacle's upward ray (the class; module docs).
    pub signature: Vec<i8>,
}

/// The result of [`global_routes`].
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalRoutes {
    /// Shortest first, pairwise in distinct classes; at least one.
    pub routes: Vec<Route>,
    /// The free point the start was joined to, when it lay within the margin.
    pub start_exit: Option<Point>,
    /// The free point the goal was joined from, when it lay within the margin.
    pub goal_exit: Option<Point>,
    /// Vertices and (undirected) edges of the visibility graph.
    pub graph_nodes: usize,
    pub graph_edges: usize,
    /// States the search popped.
    pub expansions: usize,
    /// True when the search stopped at `max_expansions` (fewer routes than possible).
    pub truncated: bool,
    /// Wall time (seconds): graph, search and all.
    pub time: f64,
    /// Estimated bytes of the graph and the search's states at their largest.
    pub memory_bytes: usize,
}

type Crossings = Vec<(u32, i8)>;

struct Graph {
    nodes: Vec<Point>,
    /// Per node: (neighbour, integer cost, crossings of the obstacles' rays going there).
    adjacency: Vec<Vec<(u32, u64, Crossings)>>,
    edges: usize,
}

/// The k best distinct routes from `start` to `goal` around `obstacles` (module docs).
pub fn global_routes(start: Point, goal: Point, obstacles: &[ConvexPolygon], settings: &RouteSettings) -> Result<GlobalRoutes> {
    let clock = Instant::now();
    settings.validate()?;
    check_path("start", &[start])?;
    check_path("goal", &[goal])?;
    for (what, p) in [("start", start), ("goal", goal)] {
        if let Some(i) = point_inside(p, obstacles) {
            return Err(BeliefPlanError::NotFree { what: what.into(), x: p[0], y: p[1], obstacle: i, reason: "inside it".into() });
        }
    }
    let grown = settings.margin * (1.0 + settings.clearance_slack);
    let inflated = obstacles.iter().map(|o| o.inflate(grown, settings.max_arc_angle)).collect::<Result<Vec<_>>>()?;
    let start_exit = exit_point("start", start, obstacles, &inflated, settings)?;
    let goal_exit = exit_point("goal", goal, obstacles, &inflated, settings)?;
    let (a, b) = (start_exit.unwrap_or(start), goal_exit.unwrap_or(goal));
    let rays: Vec<Point> = obstacles.iter().map(|o| o.centroid()).collect();
    let graph = build_graph(a, b, &inflated, &rays);
    let search = search(&graph, rays.len(), settings);
    if search.routes.is_empty() {
        let why = if search.truncated { "the search stopped at max_expansions before reaching it" } else { "the goal is cut off" };
        return Err(BeliefPlanError::NoRoute(format!(
            "no collision-free route from {start:?} to {goal:?} at margin {}: {why}",
            settings.margin
        )));
    }
    let routes = search
        .routes
        .into_iter()
        .map(|(nodes, signature)| {
            let mut points: Vec<Point> = start_exit.map(|_| start).into_iter().collect();
            points.extend(nodes.iter().map(|&i| graph.nodes[i as usize]));
            points.extend(goal_exit.map(|_| goal));
            let length = points.windows(2).map(|w| dist(w[0], w[1])).sum();
            Route { points, length, signature }
        })
        .collect();
    let edge_bytes = graph.adjacency.iter().flatten().map(|(_, _, c)| 24 + 8 * c.len()).sum::<usize>();
    let memory_bytes = graph.nodes.len() * 40 + edge_bytes + search.stored_states * (2 * (24 + rays.len()) + 32);
    Ok(GlobalRoutes {
        routes,
        start_exit,
        goal_exit,
        graph_nodes: graph.nodes.len(),
        graph_edges: graph.edges,
        expansions: search.expansions,
        truncated: search.truncated,
        time: clock.elapsed().as_secs_f64(),
        memory_bytes,
    })
}

/// The nearest point outside every inflated polygon, when `p` is strictly inside one.
fn exit_point(what: &str, p: Point, obstacles: &[ConvexPolygon], inflated: &[ConvexPolygon], s: &RouteSettings) -> Result<Option<Point>> {
    let Some(i) = inflated.iter().position(|g| g.contains_strictly(p)) else { return Ok(None) };
    let not_free = |reason: String| BeliefPlanError::NotFree { what: what.into(), x: p[0], y: p[1], obstacle: i, reason };
    if s.endpoints == EndpointPolicy::Error {
        return Err(not_free(format!("within the margin {} of it", s.margin)));
    }
    let scale = inflated.iter().flat_map(|g| g.vertices()).fold(p[0].abs().max(p[1].abs()), |m, v| m.max(v[0].abs()).max(v[1].abs()));
    let nudge = 1e-9 * scale.max(1.0);
    let mut best: Option<(f64, Point)> = None;
    for c in exit_candidates(p, inflated, nudge) {
        if inflated.iter().any(|g| g.contains_strictly(c)) {
            continue;
        }
        let d = dist(p, c);
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, c));
        }
    }
    let Some((_, q)) = best else { return Err(not_free("no free point found around it".into())) };
    if let Some(j) = obstacles.iter().position(|o| o.segment_intersects(p, q)) {
        return Err(not_free(format!("the way out to the nearest free point {q:?} crosses obstacle {j}")));
    }
    Ok(Some(q))
}

/// Where the nearest free point can be: p's projection onto every edge, and the
/// crossings of every two edges, each nudged outward off its polygon.
fn exit_candidates(p: Point, inflated: &[ConvexPolygon], nudge: f64) -> Vec<Point> {
    let edges: Vec<(Point, Point, Point)> = inflated
        .iter()
        .flat_map(|g| {
            let v = g.vertices();
            (0..v.len()).map(move |k| {
                let (a, b) = (v[k], v[(k + 1) % v.len()]);
                let l = dist(a, b).max(f64::MIN_POSITIVE);
                (a, b, [(b[1] - a[1]) / l, -(b[0] - a[0]) / l])
            })
        })
        .collect();
    let mut out = Vec::new();
    for &(a, b, n) in &edges {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
        out.push([a[0] + t * dx + nudge * n[0], a[1] + t * dy + nudge * n[1]]);
    }
    for (i, &(a, b, n)) in edges.iter().enumerate() {
        for &(c, d, m) in &edges[i + 1..] {
            if let Some(x) = segment_crossing(a, b, c, d) {
                out.push([x[0] + nudge * (n[0] + m[0]), x[1] + nudge * (n[1] + m[1])]);
            }
        }
    }
    out
}

fn segment_crossing(a: Point, b: Point, c: Point, d: Point) -> Option<Point> {
    let (r, s) = ([b[0] - a[0], b[1] - a[1]], [d[0] - c[0], d[1] - c[1]]);
    let den = r[0] * s[1] - r[1] * s[0];
    if den == 0.0 {
        return None;
    }
    let q = [c[0] - a[0], c[1] - a[1]];
    let (t, u) = ((q[0] * s[1] - q[1] * s[0]) / den, (q[0] * r[1] - q[1] * r[0]) / den);
    ((0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u)).then(|| [a[0] + t * r[0], a[1] + t * r[1]])
}

/// Crossings of the upward rays from `rays` by the segment p -> q.
fn crossings(p: Point, q: Point, rays: &[Point]) -> Crossings {
    let mut out = Vec::new();
    for (i, r) in rays.iter().enumerate() {
        if (p[0] < r[0]) != (q[0] < r[0]) {
            let y = p[1] + (r[0] - p[0]) * (q[1] - p[1]) / (q[0] - p[0]);
            if y > r[1] {
                out.push((i as u32, if p[0] < r[0] { 1 } else { -1 }));
            }
        }
    }
    out
}

/// True when the line from polygon vertex k towards `w` supports the polygon there
/// (both neighbours of the vertex on one side).
fn tangent(poly: &ConvexPolygon, k: usize, w: Point) -> bool {
    let v = poly.vertices();
    let n = v.len();
    let (prev, here, next) = (v[(k + n - 1) % n], v[k], v[(k + 1) % n]);
    let (o1, o2) = (super::polygon::orient(here, w, prev), super::polygon::orient(here, w, next));
    !(o1 > 0.0 && o2 < 0.0 || o1 < 0.0 && o2 > 0.0)
}

fn build_graph(start: Point, goal: Point, inflated: &[ConvexPolygon], rays: &[Point]) -> Graph {
    // Nodes: start, goal, then the inflated vertices not strictly inside another polygon.
    let mut nodes = vec![start, goal];
    let mut owner: Vec<Option<(usize, usize)>> = vec![None, None];
    for (pi, g) in inflated.iter().enumerate() {
        for (k, &v) in g.vertices().iter().enumerate() {
            if !inflated.iter().enumerate().any(|(j, h)| j != pi && h.contains_strictly(v)) {
                nodes.push(v);
                owner.push(Some((pi, k)));
            }
        }
    }
    let scale = cost_scale(&nodes);
    let mut adjacency: Vec<Vec<(u32, u64, Crossings)>> = vec![Vec::new(); nodes.len()];
    let mut edges = 0;
    for i in 0..nodes.len() {
        for j in i + 1..nodes.len() {
            let (a, b) = (nodes[i], nodes[j]);
            if a == b {
                continue;
            }
            let supports = |o: Option<(usize, usize)>, w: Point| o.is_none_or(|(pi, k)| tangent(&inflated[pi], k, w));
            if !supports(owner[i], b) || !supports(owner[j], a) || inflated.iter().any(|g| g.segment_enters(a, b)) {
                continue;
            }
            let cost = (dist(a, b) * scale).round() as u64;
            let cross = crossings(a, b, rays);
            adjacency[j].push((i as u32, cost, cross.iter().map(|&(o, s)| (o, -s)).collect()));
            adjacency[i].push((j as u32, cost, cross));
            edges += 1;
        }
    }
    Graph { nodes, adjacency, edges }
}

/// Integer costs for the search: lengths in units of 1e-12 of the graph's extent.
fn cost_scale(nodes: &[Point]) -> f64 {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in nodes {
        lo = [lo[0].min(p[0]), lo[1].min(p[1])];
        hi = [hi[0].max(p[0]), hi[1].max(p[1])];
    }
    1e12 / dist(lo, hi).max(1e-300)
}

struct Search {
    routes: Vec<(Vec<u32>, Vec<i8>)>,
    expansions: usize,
    stored_states: usize,
    truncated: bool,
}

type State = (u32, Box<[i8]>);

/// Dijkstra on (vertex, signature): the goal states in increasing cost, one per class.
fn search(graph: &Graph, obstacles: usize, s: &RouteSettings) -> Search {
    let origin: State = (0, vec![0i8; obstacles].into_boxed_slice());
    let successors = |(node, sig): &State| -> Vec<(State, u64)> {
        if *node == 1 {
            return Vec::new(); // the goal ends a route
        }
        let mut out = Vec::with_capacity(graph.adjacency[*node as usize].len());
        'next: for (w, cost, cross) in &graph.adjacency[*node as usize] {
            let mut next = sig.clone();
            for &(o, d) in cross {
                let v = next[o as usize] + d;
                if v.abs() > 1 {
                    continue 'next;
                }
                next[o as usize] = v;
            }
            out.push(((*w, next), *cost));
        }
        out
    };
    let mut parents: HashMap<State, Option<State>> = HashMap::new();
    let (mut routes, mut expansions, mut truncated, mut first) = (Vec::new(), 0, false, None::<u64>);
    for item in dijkstra_reach(&origin, successors) {
        expansions += 1;
        if first.is_some_and(|c| item.total_cost as f64 > s.max_length_ratio * c as f64) {
            break;
        }
        let is_goal = item.node.0 == 1;
        parents.insert(item.node.clone(), item.parent);
        if is_goal {
            first.get_or_insert(item.total_cost);
            routes.push((trace(&parents, &item.node), item.node.1.to_vec()));
            if routes.len() == s.routes {
                break;
            }
        }
        if expansions >= s.max_expansions {
            truncated = true;
            break;
        }
    }
    Search { routes, expansions, stored_states: 2 * parents.len(), truncated }
}

fn trace(parents: &HashMap<State, Option<State>>, end: &State) -> Vec<u32> {
    let mut out = vec![end.0];
    let mut at = parents.get(end).cloned().flatten();
    while let Some(state) = at {
        out.push(state.0);
        at = parents.get(&state).cloned().flatten();
    }
    out.reverse();
    out
}
