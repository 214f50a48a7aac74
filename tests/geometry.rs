//! The geometry module: polygon validation, exact predicates against
//! independent references, inflation, batched collision checks, and the
//! global routes against a brute-force fine-grid search.

use beliefplan::geometry::*;
use beliefplan::BeliefPlanError;
use nalgebra::DMatrix;
use rand::{rngs::SmallRng, Rng, SeedableRng};

fn rect(lo: Point, hi: Point) -> ConvexPolygon {
    ConvexPolygon::rectangle(lo, hi).unwrap()
}

#[test]
fn polygons_are_validated_and_normalised() {
    let err = |v: &[Point]| ConvexPolygon::new(v).unwrap_err().to_string();
    assert!(err(&[[0.0, 0.0], [1.0, 0.0]]).contains("at least 3"));
    assert!(err(&[[0.0, 0.0], [1.0, 0.0], [f64::NAN, 1.0]]).contains("non-finite"));
    assert!(err(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]).contains("zero area"));
    assert!(err(&[[0.0, 0.0], [2.0, 0.0], [1.0, 0.2], [1.0, 2.0]]).contains("not convex"));
    // A pentagram: every turn is left, but it winds twice.
    let star: Vec<Point> = (0..5).map(|i| i as f64 * 4.0 * std::f64::consts::PI / 5.0).map(|a| [a.cos(), a.sin()]).collect();
    assert!(err(&star).contains("not convex"), "{}", err(&star));
    // A bow-tie: its signed area is zero, the message says why.
    let bow = err(&[[3.0, 3.0], [4.0, 3.0], [3.0, 4.0], [4.0, 4.0]]);
    assert!(bow.contains("edges 1 and 3 cross"), "{bow}");
    let twice = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
    assert!(err(&twice).contains("winds"), "{}", err(&twice));
    let cw = ConvexPolygon::new(&[[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]]).unwrap();
    assert!(cw.area() > 0.0 && (cw.area() - 1.0).abs() < 1e-15);
    assert_eq!(ConvexPolygon::new(&[[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]).unwrap().vertices().len(), 3);
    assert!(ConvexPolygon::rectangle([0.0, 0.0], [0.0, 1.0]).unwrap_err().to_string().contains("min < max"));
}

#[test]
fn predicates_on_hand_made_cases() {
    let b = rect([1.0, 1.0], [2.0, 2.0]);
    assert!(b.contains([1.5, 1.5]) && b.contains([1.0, 1.5]) && !b.contains([0.9, 1.5]));
    assert!(!b.contains_strictly([1.0, 1.5]) && b.contains_strictly([1.5, 1.5]));
    assert!(b.segment_intersects([0.0, 1.5], [3.0, 1.5]));
    assert!(b.segment_intersects([0.0, 0.0], [3.0, 3.0]));
    assert!(b.segment_intersects([0.0, 3.0], [3.0, 0.0])); // through the corner (2, 1)... and (1, 2)
    assert!(!b.segment_intersects([0.0, 2.0], [0.9, 3.0]));
    assert!(b.segment_intersects([0.0, 3.0], [1.0, 2.0]), "touches the corner");
    assert!(b.segment_intersects([1.5, 1.5], [1.6, 1.6]), "wholly inside");
    assert!(!b.segment_intersects([3.0, 1.0], [4.0, 1.0]), "collinear with an edge but beyond it");
    assert!(b.segment_intersects([0.0, 1.0], [1.5, 1.0]), "collinear, overlapping the edge");
    assert!(!b.segment_enters([0.0, 1.0], [3.0, 1.0]), "along an edge only touches");
    assert!(!b.segment_enters([0.0, 3.0], [1.0, 2.0]) && b.segment_enters([0.0, 1.5], [1.2, 1.5]));
    assert!(b.segment_enters([1.5, 1.5], [1.5, 1.5]) && !b.segment_enters([1.0, 1.5], [1.0, 1.5]));
    assert_eq!(path_collisions(&[[0.0, 0.0], [0.0, 3.0], [3.0, 3.0]], std::slice::from_ref(&b)), vec![]);
    assert_eq!(path_collisions(&[[0.0, 0.0], [1.5, 1.5], [3.0, 3.0]], std::slice::from_ref(&b)), vec![(0, 0), (1, 0)]);
    assert_eq!(path_collisions(&[[1.5, 1.5]], std::slice::from_ref(&b)), vec![(0, 0)]);
    assert_eq!(point_inside([0.0, 0.0], &[b]), None);
}

fn cross(o: Point, a: Point, b: Point) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// An independent reference: an end inside, or a proper crossing of an edge (generic data).
fn reference_intersects(poly: &ConvexPolygon, a: Point, b: Point) -> bool {
    let v = poly.vertices();
    let inside = |p: Point| (0..v.len()).all(|i| cross(v[i], v[(i + 1) % v.len()], p) >= 0.0);
    inside(a)
        || inside(b)
        || (0..v.len()).any(|i| {
            let (c, d) = (v[i], v[(i + 1) % v.len()]);
            cross(c, d, a) * cross(c, d, b) <= 0.0 && cross(a, b, c) * cross(a, b, d) <= 0.0
        })
}

fn random_polygon(rng: &mut SmallRng) -> ConvexPolygon {
    let (cx, cy, r) = (rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), rng.random_range(0.3..1.5));
    let n = rng.random_range(3..9);
    let mut angles: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..std::f64::consts::TAU)).collect();
    angles.sort_by(f64::total_cmp);
    let v: Vec<Point> = angles.iter().map(|a| [cx + r * a.cos(), cy + r * a.sin()]).collect();
    ConvexPolygon::new(&v).unwrap_or_else(|_| rect([cx, cy], [cx + r, cy + r]))
}

#[test]
fn segment_test_matches_the_reference_on_random_cases() {
    let mut rng = SmallRng::seed_from_u64(7);
    let mut hits = 0;
    for _ in 0..20_000 {
        let poly = random_polygon(&mut rng);
        let a = [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)];
        let b = [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)];
        let got = poly.segment_intersects(a, b);
        assert_eq!(got, reference_intersects(&poly, a, b), "{poly:?} {a:?} {b:?}");
        hits += got as usize;
        assert_eq!(poly.contains(a), poly.distance(a) == 0.0);
    }
    assert!(hits > 1000 && hits < 19_000, "both outcomes exercised: {hits}");
}

#[test]
fn inflation_covers_the_margin_and_stays_close() {
    let mut rng = SmallRng::seed_from_u64(3);
    for _ in 0..50 {
        let poly = random_polygon(&mut rng);
        let (margin, arc) = (rng.random_range(0.05..0.5), std::f64::consts::FRAC_PI_4);
        let big = poly.inflate(margin, arc).unwrap();
        for v in big.vertices() {
            let d = poly.distance(*v);
            assert!(d >= margin * (1.0 - 1e-12) && d <= margin / (arc / 2.0).cos() * (1.0 + 1e-12), "vertex at {d}");
        }
        for _ in 0..500 {
            let p = [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)];
            if poly.distance(p) <= margin {
                assert!(big.contains(p), "a point within the margin is outside the inflated polygon");
            }
        }
    }
    assert!(rect([0.0, 0.0], [1.0, 1.0]).inflate(-1.0, 0.5).is_err());
    assert!(rect([0.0, 0.0], [1.0, 1.0]).inflate(0.1, 0.0).is_err());
}

#[test]
fn many_paths_are_checked_like_one() {
    let obstacles = vec![rect([1.0, -1.0], [1.2, 1.0]), rect([3.0, 0.5], [3.2, 3.0])];
    let paths = vec![vec![[0.0, 0.0], [2.0, 0.0]], vec![[0.0, 2.0], [2.0, 2.0], [4.0, 2.0]], vec![[0.0, 0.0]]];
    let all = paths_collisions(&paths, &obstacles);
    assert_eq!(all, vec![vec![(0, 0)], vec![(1, 1)], vec![]]);
    assert!(!path_is_free(&paths[0], &obstacles) && path_is_free(&paths[2], &obstacles));
}

/// Distance from a segment to a polygon (0 when they touch).
fn segment_distance(poly: &ConvexPolygon, a: Point, b: Point) -> f64 {
    if poly.segment_intersects(a, b) {
        return 0.0;
    }
    let v = poly.vertices();
    let ends = (0..v.len())
        .map(|i| point_segment_distance(a, v[i], v[(i + 1) % v.len()]).min(point_segment_distance(b, v[i], v[(i + 1) % v.len()])));
    let verts = v.iter().map(|&p| point_segment_distance(p, a, b));
    ends.chain(verts).fold(f64::INFINITY, f64::min)
}

/// The shortest route on a fine grid (cells h, 32 directions), every step at least
/// `margin` from every obstacle.
fn grid_shortest(start: Point, goal: Point, obstacles: &[ConvexPolygon], margin: f64, lo: Point, hi: Point, h: f64) -> Option<f64> {
    let (nx, ny) = (((hi[0] - lo[0]) / h).round() as i64, ((hi[1] - lo[1]) / h).round() as i64);
    let at = |i: i64, j: i64| [lo[0] + i as f64 * h, lo[1] + j as f64 * h];
    let cell = |p: Point| (((p[0] - lo[0]) / h).round() as i64, ((p[1] - lo[1]) / h).round() as i64);
    let mut dirs = Vec::new();
    for dx in -3i64..=3 {
        for dy in -3i64..=3 {
            let g = (1..=3).rev().find(|g| dx % g == 0 && dy % g == 0).unwrap_or(1);
            if (dx, dy) != (0, 0) && g == 1 {
                dirs.push((dx, dy));
            }
        }
    }
    let free = |a: Point, b: Point| obstacles.iter().all(|o| segment_distance(o, a, b) >= margin);
    let r = pathfinding::prelude::dijkstra(
        &cell(start),
        |&(i, j)| {
            dirs.iter()
                .map(move |&(dx, dy)| (i + dx, j + dy))
                .filter(|&(a, b)| a >= 0 && b >= 0 && a <= nx && b <= ny && free(at(i, j), at(a, b)))
                .map(move |(a, b)| ((a, b), ((((a - i) as f64).hypot((b - j) as f64)) * h * 1e9) as u64))
                .collect::<Vec<_>>()
        },
        |&c| c == cell(goal),
    );
    r.map(|(_, c)| c as f64 * 1e-9)
}

#[test]
fn shortest_route_matches_a_fine_grid_search() {
    let obstacles = vec![rect([1.0, -1.0], [1.4, 0.6]), ConvexPolygon::new(&[[2.2, 0.2], [3.0, -0.2], [2.8, 1.2]]).unwrap()];
    let (start, goal, margin, h) = ([0.0, 0.0], [4.0, 0.4], 0.2, 0.05);
    let settings = RouteSettings { margin, routes: 4, max_arc_angle: std::f64::consts::PI / 32.0, ..Default::default() };
    let r = global_routes(start, goal, &obstacles, &settings).unwrap();
    let grid = grid_shortest(start, goal, &obstacles, margin, [-1.0, -2.0], [5.0, 2.5], h).unwrap();
    let best = r.routes[0].length;
    // The grid's paths stay >= margin away, so they are no shorter than the true shortest; ours is
    // at most the small polygonal excess longer; the grid is at most its direction error (1.3 %) longer.
    assert!(best <= grid * 1.002, "ours {best} vs grid {grid}");
    assert!(grid <= best * 1.015 + 2.0 * h, "ours {best} vs grid {grid}");
    check_routes(&r, &obstacles, margin, start, goal);
    assert!(r.routes.len() >= 3, "above, below and between: {}", r.routes.len());
    assert!(r.time > 0.0 && r.memory_bytes > 0 && r.graph_nodes > 2 && r.graph_edges > 0 && !r.truncated);
}

/// Every route from start to goal, collision-free at the margin (batched check
/// and sampled distances), pairwise distinct classes, shortest first.
fn check_routes(r: &GlobalRoutes, obstacles: &[ConvexPolygon], margin: f64, start: Point, goal: Point) {
    for route in &r.routes {
        assert_eq!(route.points[0], start);
        assert_eq!(*route.points.last().unwrap(), goal);
        assert!(path_is_free(&route.points, obstacles));
        if r.start_exit.is_none() && r.goal_exit.is_none() {
            let exact: Vec<ConvexPolygon> = obstacles.iter().map(|o| o.inflate(margin, 1e-3).unwrap()).collect();
            assert!(path_is_free(&route.points, &exact), "inside the margin: {:?}", route.points);
            for w in route.points.windows(2) {
                assert!(obstacles.iter().all(|o| segment_distance(o, w[0], w[1]) >= margin * (1.0 - 1e-9)));
            }
        }
    }
    for (i, a) in r.routes.iter().enumerate() {
        for b in &r.routes[i + 1..] {
            assert_ne!(a.signature, b.signature);
            assert!(a.length <= b.length + 1e-9);
        }
    }
}

#[test]
fn random_maps_give_free_distinct_routes() {
    let mut rng = SmallRng::seed_from_u64(11);
    for _ in 0..20 {
        let obstacles: Vec<ConvexPolygon> = (0..6)
            .map(|_| {
                let (x, y) = (rng.random_range(1.5..8.0), rng.random_range(0.0..9.0));
                rect([x, y], [x + rng.random_range(0.2..1.5), y + rng.random_range(0.2..1.5)])
            })
            .collect();
        let (start, goal) = ([0.5, 5.0], [9.5, 5.0]);
        let r = global_routes(start, goal, &obstacles, &RouteSettings { margin: 0.15, routes: 3, ..Default::default() }).unwrap();
        check_routes(&r, &obstacles, 0.15, start, goal);
    }
}

#[test]
fn no_route_and_bad_ends_are_errors() {
    // A closed ring of walls around the goal.
    let ring = vec![
        rect([-2.0, -2.0], [2.0, -1.5]),
        rect([-2.0, 1.5], [2.0, 2.0]),
        rect([-2.0, -2.0], [-1.5, 2.0]),
        rect([1.5, -2.0], [2.0, 2.0]),
    ];
    let s = RouteSettings::default();
    let e = global_routes([5.0, 0.0], [0.0, 0.0], &ring, &s).unwrap_err();
    assert!(matches!(e, BeliefPlanError::NoRoute(_)) && e.to_string().contains("no collision-free route"), "{e}");
    let e = global_routes([1.7, 0.0], [5.0, 0.0], &ring, &s).unwrap_err();
    assert!(matches!(e, BeliefPlanError::NotFree { obstacle: 3, .. }) && e.to_string().contains("start"), "{e}");
    // Within the margin: joined to the nearest free point, or refused.
    let wall = vec![rect([1.0, -1.0], [1.2, 1.0])];
    let r = global_routes([0.95, 0.0], [3.0, 0.0], &wall, &s).unwrap();
    let exit = r.start_exit.unwrap();
    assert!((exit[0] - (1.0 - 0.1 * 1.001)).abs() < 1e-6 && exit[1].abs() < 1e-6, "{exit:?}");
    assert_eq!(r.routes[0].points[1], exit);
    assert!(path_is_free(&r.routes[0].points, &wall));
    let strict = RouteSettings { endpoints: EndpointPolicy::Error, ..Default::default() };
    assert!(global_routes([0.95, 0.0], [3.0, 0.0], &wall, &strict).unwrap_err().to_string().contains("within the margin"));
    assert!(global_routes([f64::NAN, 0.0], [3.0, 0.0], &wall, &s).is_err());
    // No obstacle: the straight line.
    let r = global_routes([0.0, 0.0], [3.0, 4.0], &[], &s).unwrap();
    assert_eq!(r.routes.len(), 1);
    assert!((r.routes[0].length - 5.0).abs() < 1e-12);
}

#[test]
fn settings_are_validated() {
    let bad = [
        RouteSettings { margin: -0.1, ..Default::default() },
        RouteSettings { routes: 0, ..Default::default() },
        RouteSettings { max_arc_angle: 2.0, ..Default::default() },
        RouteSettings { clearance_slack: 0.0, ..Default::default() },
        RouteSettings { max_length_ratio: 0.5, ..Default::default() },
        RouteSettings { max_expansions: 0, ..Default::default() },
    ];
    let names = ["margin", "routes", "max_arc_angle", "clearance_slack", "max_length_ratio", "max_expansions"];
    for (s, name) in bad.iter().zip(names) {
        assert!(s.validate().unwrap_err().to_string().contains(name));
    }
    assert!(RouteSettings::default().validate().is_ok());
}

#[test]
fn routes_become_even_points_and_bounded_controls() {
    let route = [[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]];
    let pts = resample(&route, 7).unwrap();
    assert_eq!(pts.len(), 8);
    assert_eq!(pts[0], [0.0, 0.0]);
    assert_eq!(pts[7], [3.0, 4.0]);
    for w in pts.windows(2) {
        let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
        assert!(d <= 1.0 + 1e-12, "spacing {d}"); // the corner step cuts it
    }
    let b = DMatrix::identity(2, 2);
    let c = route_controls(&pts, &b, Some(1.5)).unwrap();
    assert!(c.reachable && c.clipped == 0 && (c.max_control_norm - 1.0).abs() < 1e-12);
    let end: Vec<f64> = (0..2).map(|j| c.controls.column(j).sum()).collect();
    assert!((end[0] - 3.0).abs() < 1e-12 && (end[1] - 4.0).abs() < 1e-12);
    let c = route_controls(&pts, &b, Some(0.5)).unwrap();
    assert!(!c.reachable && c.clipped == 7 && c.required_steps == 14);
    assert!(c.controls.row_iter().all(|u| u.norm() <= 0.5 + 1e-12));
    let b2 = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 0.5]);
    let c = route_controls(&pts, &b2, None).unwrap();
    assert!(((&b2 * c.controls.row(0).transpose())[0] - 1.0).abs() < 1e-12);
    assert!(route_controls(&pts, &DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]), None).unwrap_err().to_string().contains("rank"));
    assert!(resample(&route, 0).is_err() && resample(&[], 3).is_err());
}
