//! Bindings of [`crate::geometry`]: convex polygons, batched collision checks
//! and the global routes.

use nalgebra::DMatrix;
use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::error::BeliefPlanError;
use crate::geometry::{self, ConvexPolygon, EndpointPolicy, Point, RouteSettings};

fn err(e: BeliefPlanError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The rows of an (n, >= 2) array as planar points (its first two columns).
fn points(what: &str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<Point>> {
    let v = a.as_array();
    if v.ncols() < 2 {
        return Err(err(BeliefPlanError::shape(what, "(n, 2) or wider", format!("{:?}", a.shape()))));
    }
    let p: Vec<Point> = v.rows().into_iter().map(|r| [r[0], r[1]]).collect();
    geometry::check_path(what, &p).map_err(err)?;
    Ok(p)
}

fn point(what: &str, a: &PyReadonlyArray1<'_, f64>) -> PyResult<Point> {
    let v = a.as_array();
    if v.len() < 2 {
        return Err(err(BeliefPlanError::shape(what, "at least 2 entries", v.len())));
    }
    geometry::check_path(what, &[[v[0], v[1]]]).map_err(err)?;
    Ok([v[0], v[1]])
}

fn to_rows(p: &[Point]) -> Vec<Vec<f64>> {
    p.iter().map(|q| q.to_vec()).collect()
}

/// A validated convex polygon (counter-clockwise), with exact predicates.
#[pyclass(name = "ConvexPolygon", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyConvexPolygon {
    pub(crate) inner: ConvexPolygon,
}

#[pymethods]
impl PyConvexPolygon {
    #[new]
    fn new(vertices: PyReadonlyArray2<'_, f64>) -> PyResult<Self> {
        let v = points("polygon vertices", &vertices)?;
        Ok(Self { inner: ConvexPolygon::new(&v).map_err(err)? })
    }

    /// The vertices (counter-clockwise, consecutive duplicates removed), as a list of [x, y].
    #[getter]
    fn vertices(&self) -> Vec<Vec<f64>> {
        to_rows(self.inner.vertices())
    }

    fn contains(&self, point: PyReadonlyArray1<'_, f64>) -> PyResult<bool> {
        Ok(self.inner.contains(self::point("point", &point)?))
    }

    fn segment_intersects(&self, a: PyReadonlyArray1<'_, f64>, b: PyReadonlyArray1<'_, f64>) -> PyResult<bool> {
        Ok(self.inner.segment_intersects(point("a", &a)?, point("b", &b)?))
    }

    #[pyo3(signature = (margin, max_arc_angle=std::f64::consts::FRAC_PI_4))]
    fn inflate(&self, margin: f64, max_arc_angle: f64) -> PyResult<Self> {
        Ok(Self { inner: self.inner.inflate(margin, max_arc_angle).map_err(err)? })
    }

    fn __len__(&self) -> usize {
        self.inner.vertices().len()
    }

    fn __repr__(&self) -> String {
        format!("ConvexPolygon({:?})", self.inner.vertices())
    }
}

fn polygons(list: &Bound<'_, PyList>) -> PyResult<Vec<ConvexPolygon>> {
    list.iter().map(|o| Ok(o.cast::<PyConvexPolygon>()?.borrow().inner.clone())).collect()
}

/// (segment, polygon) index pairs of every segment of `path` that touches a polygon.
#[pyfunction]
fn path_collisions(py: Python<'_>, path: PyReadonlyArray2<'_, f64>, polygons: &Bound<'_, PyList>) -> PyResult<Vec<(usize, usize)>> {
    let (p, shapes) = (points("path", &path)?, self::polygons(polygons)?);
    Ok(py.detach(|| geometry::path_collisions(&p, &shapes)))
}

/// `path_collisions` of each path (in parallel).
#[pyfunction]
fn paths_collisions(
    py: Python<'_>,
    paths: Vec<PyReadonlyArray2<'_, f64>>,
    polygons: &Bound<'_, PyList>,
) -> PyResult<Vec<Vec<(usize, usize)>>> {
    let p = paths.iter().enumerate().map(|(i, a)| points(&format!("paths[{i}]"), a)).collect::<PyResult<Vec<_>>>()?;
    let shapes = self::polygons(polygons)?;
    Ok(py.detach(|| geometry::paths_collisions(&p, &shapes)))
}

/// Index of the first polygon containing `point` (boundary included), or None.
#[pyfunction]
fn point_inside(point: PyReadonlyArray1<'_, f64>, polygons: &Bound<'_, PyList>) -> PyResult<Option<usize>> {
    Ok(geometry::point_inside(self::point("point", &point)?, &self::polygons(polygons)?))
}

fn route_settings(kw: &Bound<'_, PyDict>) -> PyResult<RouteSettings> {
    let mut s = RouteSettings::default();
    for (k, v) in kw.iter() {
        match k.extract::<String>()?.as_str() {
            "margin" => s.margin = v.extract()?,
            "routes" => s.routes = v.extract()?,
            "max_arc_angle" => s.max_arc_angle = v.extract()?,
            "clearance_slack" => s.clearance_slack = v.extract()?,
            "max_length_ratio" => s.max_length_ratio = v.extract()?,
            "max_expansions" => s.max_expansions = v.extract()?,
            "endpoints" => {
                s.endpoints = match v.extract::<String>()?.as_str() {
                    "nearest-free" => EndpointPolicy::NearestFree,
                    "error" => EndpointPolicy::Error,
                    o => return Err(PyValueError::new_err(format!("endpoints must be 'nearest-free' or 'error', got {o:?}"))),
                }
            }
            o => return Err(PyValueError::new_err(format!("unknown route setting {o:?}"))),
        }
    }
    s.validate().map_err(err)?;
    Ok(s)
}

/// The k best distinct collision-free routes (see the Rust docs of `geometry::global_routes`);
/// with `horizon`, each is resampled into horizon + 1 points and followed by controls of
/// x' = x + B u (B 2 x n_u, identity by default) clipped to `u_max`.
#[pyfunction]
#[pyo3(signature = (start, goal, polygons, horizon=None, u_max=None, b=None, **settings))]
#[allow(clippy::too_many_arguments)]
fn global_routes<'py>(
    py: Python<'py>,
    start: PyReadonlyArray1<'_, f64>,
    goal: PyReadonlyArray1<'_, f64>,
    polygons: &Bound<'_, PyList>,
    horizon: Option<usize>,
    u_max: Option<f64>,
    b: Option<PyReadonlyArray2<'_, f64>>,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let (s, g) = (point("start", &start)?, point("goal", &goal)?);
    let shapes = self::polygons(polygons)?;
    let settings = match settings {
        Some(kw) => route_settings(kw)?,
        None => RouteSettings::default(),
    };
    let bm = b.map(|b| {
        let v = b.as_array();
        DMatrix::from_fn(v.nrows(), v.ncols(), |i, j| v[(i, j)])
    });
    let bm = bm.unwrap_or_else(|| DMatrix::identity(2, 2));
    let result = py.detach(|| geometry::global_routes(s, g, &shapes, &settings)).map_err(err)?;
    let out = PyDict::new(py);
    let routes = PyList::empty(py);
    for r in &result.routes {
        let d = PyDict::new(py);
        d.set_item("points", to_rows(&r.points))?;
        d.set_item("length", r.length)?;
        d.set_item("signature", r.signature.clone())?;
        if let Some(k) = horizon {
            let pts = geometry::resample(&r.points, k).map_err(err)?;
            let c = geometry::route_controls(&pts, &bm, u_max).map_err(err)?;
            let rows: Vec<Vec<f64>> = c.controls.row_iter().map(|u| u.iter().copied().collect()).collect();
            d.set_item("waypoints", to_rows(&pts))?;
            d.set_item("controls", rows)?;
            d.set_item("reachable", c.reachable)?;
            d.set_item("max_control_norm", c.max_control_norm)?;
            d.set_item("clipped", c.clipped)?;
            d.set_item("required_steps", c.required_steps)?;
        }
        routes.append(d)?;
    }
    out.set_item("routes", routes)?;
    out.set_item("start_exit", result.start_exit.map(|p| p.to_vec()))?;
    out.set_item("goal_exit", result.goal_exit.map(|p| p.to_vec()))?;
    out.set_item("graph_nodes", result.graph_nodes)?;
    out.set_item("graph_edges", result.graph_edges)?;
    out.set_item("expansions", result.expansions)?;
    out.set_item("truncated", result.truncated)?;
    out.set_item("time", result.time)?;
    out.set_item("memory_bytes", result.memory_bytes)?;
    Ok(out)
}

/// Adds this file's classes and functions to the module.
pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyConvexPolygon>()?;
    m.add_function(wrap_pyfunction!(path_collisions, m)?)?;
    m.add_function(wrap_pyfunction!(paths_collisions, m)?)?;
    m.add_function(wrap_pyfunction!(point_inside, m)?)?;
    m.add_function(wrap_pyfunction!(global_routes, m)?)?;
    Ok(())
}
