//! Models written in Python (`PythonDynamics`, `PythonSensor`): adapters
//! that implement the core's [`Dynamics`] and [`InformationModel`] by calling
//! Python callables, and the error slots through which the bindings report
//! a callable's failure.
//!
//! The core runs the models with the GIL released; each callback attaches
//! (`Python::try_attach`) while its callable runs. The traits cannot return
//! errors: on an exception, an output of the wrong shape or a non-finite
//! value, the adapter keeps the first failure in its [`ErrorSlot`], writes
//! NaN into the outputs (the solver then stops with `numerical_error`, the
//! filter with a non-finite error) and calls no callable again until the slot
//! is cleared. Every binding entry point that runs models goes through
//! [`CallbackErrors::guard`]: it clears the slots, runs, and raises a stored
//! failure as a `ValueError` naming the callable, whose `__cause__` is the
//! exception the callable raised.

use std::fmt;
use std::sync::{Arc, Mutex};

use nalgebra::{DMatrix, DVector};
use numpy::{PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::{PyException, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyList, PyTuple};

use super::convert::{dmat_to_py, finite_vecn, lock, to_py};
use crate::models::angle::wrap_angle;
use crate::models::dynamics::check_psd;
use crate::models::{gaussian_log_density, project_psd, Dynamics, InformationModel};

/// The relative step of the central differences of W(x) in
/// [`PythonSensor`]'s `information_weight_gradient`: h = 1e-5 max(|x_m|, 1).
const GRADIENT_STEP: f64 = 1e-5;

/// The relative step of the central differences of phi(x) = trace(W(x) Sigma)
/// in [`PythonSensor`]'s `uncertainty_cost` (first and second differences:
/// the fourth root of the machine epsilon): h = 1e-4 max(|x_k|, 1).
const COST_STEP: f64 = 1e-4;

// ---------------------------------------------------------------- errors

/// What went wrong in a callable, and the exception it raised (if it did).
struct Failure {
    message: String,
    cause: Option<PyErr>,
}

impl Failure {
    fn new(message: String) -> Self {
        Self { message, cause: None }
    }

    /// `name raised Kind: text`, keeping the exception as the cause.
    fn raised(py: Python<'_>, name: &str, e: PyErr) -> Self {
        let kind = e.get_type(py).name().map(|n| n.to_string()).unwrap_or_else(|_| "an exception".into());
        let text = e.value(py).str().map(|s| s.to_string()).unwrap_or_default();
        let message = if text.is_empty() { format!("{name} raised {kind}") } else { format!("{name} raised {kind}: {text}") };
        Self { message, cause: Some(e) }
    }

    /// A `ValueError` with the message, caused by the callable's exception;
    /// KeyboardInterrupt, SystemExit and other non-`Exception`s are re-raised as they are.
    fn into_py_err(self, py: Python<'_>) -> PyErr {
        match self.cause {
            Some(cause) if !cause.is_instance_of::<PyException>(py) => cause,
            cause => {
                let e = PyValueError::new_err(self.message);
                e.set_cause(py, cause);
                e
            }
        }
    }
}

/// The first failure of one model's callables since the slot was last cleared.
#[derive(Default)]
pub(crate) struct ErrorSlot(Mutex<Option<Failure>>);

impl ErrorSlot {
    fn failed(&self) -> bool {
        lock(&self.0).is_some()
    }
    fn record(&self, failure: Failure) {
        let mut slot = lock(&self.0);
        if slot.is_none() {
            *slot = Some(failure);
        }
    }
    fn clear(&self) {
        *lock(&self.0) = None;
    }
    fn take(&self) -> Option<Failure> {
        lock(&self.0).take()
    }
}

/// The error slots of the Python models a binding object runs (none for
/// built-in models).
#[derive(Clone, Default)]
pub(crate) struct CallbackErrors(Vec<Arc<ErrorSlot>>);

impl CallbackErrors {
    /// The slots of those of `models` that are Python models.
    pub(crate) fn of(models: &[&Bound<'_, PyAny>]) -> Self {
        let mut slots = Vec::new();
        for m in models {
            if let Ok(d) = m.cast::<PyPythonDynamics>() {
                slots.push(d.get().inner.errors.clone());
            } else if let Ok(s) = m.cast::<PyPythonSensor>() {
                slots.push(s.get().inner.errors.clone());
            }
        }
        Self(slots)
    }

    /// Runs `f` with the slots cleared; a failure recorded meanwhile is raised
    /// (rather than `f`'s own error, which it caused).
    pub(crate) fn guard<T>(&self, py: Python<'_>, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
        if self.0.is_empty() {
            return f();
        }
        self.0.iter().for_each(|s| s.clear());
        let result = f();
        for s in &self.0 {
            if let Some(failure) = s.take() {
                return Err(failure.into_py_err(py));
            }
        }
        result
    }
}

/// Runs `f` attached to Python unless the model already failed, recording
/// its failure; false when the outputs are to be NaN.
fn attached(errors: &ErrorSlot, f: impl for<'py> FnOnce(Python<'py>) -> Result<(), Failure>) -> bool {
    if errors.failed() {
        return false;
    }
    match Python::try_attach(f) {
        Some(Ok(())) => true,
        Some(Err(failure)) => {
            errors.record(failure);
            false
        }
        None => {
            errors.record(Failure::new("a Python model was called while the interpreter is not available (shutting down)".into()));
            false
        }
    }
}

// ---------------------------------------------------------------- arrays

/// One of a model's callables, named for its errors ("PythonDynamics.step").
struct Callback {
    func: Py<PyAny>,
    name: &'static str,
}

impl Callback {
    fn new(obj: Bound<'_, PyAny>, name: &'static str) -> PyResult<Self> {
        if !obj.is_callable() {
            return Err(PyTypeError::new_err(format!("{name} must be callable, got {}", type_name(&obj))));
        }
        Ok(Self { func: obj.unbind(), name })
    }

    fn call<'py>(&self, py: Python<'py>, args: impl pyo3::call::PyCallArgs<'py>) -> Result<Bound<'py, PyAny>, Failure> {
        self.func.bind(py).call1(args).map_err(|e| Failure::raised(py, self.name, e))
    }
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
}

/// A shape as Python prints it: `(3,)`, `(2, 3)`.
fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(", ")),
    }
}

/// The multi-index of entry `i` (row-major) of an array of `shape`.
fn index_text(mut i: usize, shape: &[usize]) -> String {
    let mut ix = vec![0; shape.len()];
    for (k, &n) in shape.iter().enumerate().rev() {
        ix[k] = i % n.max(1);
        i /= n.max(1);
    }
    if let [single] = ix[..] {
        single.to_string()
    } else {
        shape_text(&ix)
    }
}

/// `numpy.asarray`, for callables that return lists or other dtypes.
static ASARRAY: PyOnceLock<Py<PyAny>> = PyOnceLock::new();

/// `value` as a float64 array (itself when it is one).
fn float_array<'py>(py: Python<'py>, value: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    if let Ok(a) = value.cast::<PyArrayDyn<f64>>() {
        return Ok(a.clone());
    }
    let converted = ASARRAY.import(py, "numpy", "asarray")?.call1((value, "float64"))?;
    Ok(converted.cast_into::<PyArrayDyn<f64>>()?)
}

/// The entries (row-major) of `value`, the output of callable `name` (`what`:
/// which of its outputs), checked to have `shape` and finite entries.
fn read_array(py: Python<'_>, name: &str, what: Option<&str>, value: &Bound<'_, PyAny>, shape: &[usize]) -> Result<Vec<f64>, Failure> {
    let of = what.map(|w| format!("{w} of ")).unwrap_or_default();
    if value.is_none() {
        let instead = what.map(|w| format!(" for {w}")).unwrap_or_default();
        return Err(Failure::new(format!("{name} returned None{instead}, expected an array of shape {}", shape_text(shape))));
    }
    let array = float_array(py, value).map_err(|e| {
        let text = e.value(py).str().map(|s| s.to_string()).unwrap_or_default();
        Failure::new(format!("{name} returned {of}a {} that is not an array of numbers ({text})", type_name(value)))
    })?;
    let ro = array.try_readonly().map_err(|e| Failure::new(format!("{name} returned {of}an array that cannot be read ({e})")))?;
    let view = ro.as_array();
    if view.shape() != shape {
        return Err(Failure::new(format!("{name} returned {of}shape {}, expected {}", shape_text(view.shape()), shape_text(shape))));
    }
    let data: Vec<f64> = view.iter().copied().collect();
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        let v = if data[i].is_nan() { "NaN".to_string() } else { data[i].to_string() };
        let within = what.map(|w| format!(" in {w}")).unwrap_or_default();
        return Err(Failure::new(format!("{name} returned {v}{within} at index {}", index_text(i, shape))));
    }
    Ok(data)
}

/// `m` from row-major `data` (m's shape).
fn fill_rows(m: &mut DMatrix<f64>, data: &[f64]) {
    let c = m.ncols();
    for (k, &v) in data.iter().enumerate() {
        m[(k / c, k % c)] = v;
    }
}

/// An (m, n) array of row-major `data`.
fn rows_array<'py>(py: Python<'py>, data: &[f64], m: usize, n: usize) -> Result<Bound<'py, PyArray2<f64>>, Failure> {
    PyArray1::from_slice(py, data).reshape([m, n]).map_err(|e| Failure::raised(py, "numpy reshape", e))
}

/// A constructor's matrix argument: an (n, n) array of finite numbers.
fn square_argument(py: Python<'_>, name: &str, value: &Bound<'_, PyAny>, n: usize) -> PyResult<DMatrix<f64>> {
    let array = float_array(py, value).map_err(|_| PyValueError::new_err(format!("{name} must be an ({n}, {n}) array of numbers")))?;
    let ro = array.try_readonly().map_err(|e| PyValueError::new_err(format!("{name} cannot be read ({e})")))?;
    let view = ro.as_array();
    if view.shape() != [n, n] {
        return Err(PyValueError::new_err(format!("{name} must have shape ({n}, {n}), got {}", shape_text(view.shape()))));
    }
    let m = DMatrix::from_fn(n, n, |i, j| view[[i, j]]);
    crate::error::check_finite(name, m.as_slice()).map_err(to_py)?;
    Ok(m)
}

/// Indices (of a state or an observation of dimension `n`) that are angles: distinct, below n.
fn check_angles(what: &str, angles: &[usize], n: usize) -> PyResult<()> {
    for (k, &i) in angles.iter().enumerate() {
        if i >= n || angles[..k].contains(&i) {
            return Err(PyValueError::new_err(format!("{what} angles must be distinct indices in 0..{}, got {angles:?}", n - 1)));
        }
    }
    Ok(())
}

fn check_dims(what: &str, dims: &[(&str, usize)]) -> PyResult<()> {
    match dims.iter().find(|(_, n)| *n == 0) {
        Some((name, _)) => Err(PyValueError::new_err(format!("{what} {name} must be >= 1"))),
        None => Ok(()),
    }
}

/// `x` of length `n` for a single-state method, or a ValueError.
fn state_argument(name: &str, x: &PyReadonlyArray1<'_, f64>, n: usize) -> PyResult<DVector<f64>> {
    let v = finite_vecn(name, x)?;
    if v.len() != n {
        return Err(PyValueError::new_err(format!("{name} must have length {n}, got {}", v.len())));
    }
    Ok(v)
}

// ---------------------------------------------------------------- dynamics

/// A motion model from Python callables: x' = step(x, u) + w, w ~ N(0, Q)
/// (G = I), with the user's Jacobians; the curvature is the trait's default
/// (central differences of the Jacobians).
pub(crate) struct PythonDynamics {
    nx: usize,
    nu: usize,
    step: Callback,
    jacobians: Callback,
    q: DMatrix<f64>,
    angles: Vec<usize>,
    errors: Arc<ErrorSlot>,
}

impl fmt::Debug for PythonDynamics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PythonDynamics").field("state_dim", &self.nx).field("control_dim", &self.nu).field("angles", &self.angles).finish()
    }
}

impl PythonDynamics {
    /// `out` (m x n_x, row-major) = step(X, U) for the m states `xs`
    /// (row-major) under the control `u` (a row of U each); NaN on failure.
    fn step_rows(&self, xs: &[f64], m: usize, u: &[f64], out: &mut [f64]) {
        let ok = attached(&self.errors, |py| {
            let x = rows_array(py, xs, m, self.nx)?;
            let us: Vec<f64> = (0..m).flat_map(|_| u.iter().copied()).collect();
            let value = self.step.call(py, (x, rows_array(py, &us, m, self.nu)?))?;
            out.copy_from_slice(&read_array(py, self.step.name, None, &value, &[m, self.nx])?);
            Ok(())
        });
        if !ok {
            out.fill(f64::NAN);
        }
    }
}

/// The two items of a (A, B) pair returned by `name`.
fn pair<'py>(name: &str, value: &Bound<'py, PyAny>) -> Result<(Bound<'py, PyAny>, Bound<'py, PyAny>), Failure> {
    let sequence = value.is_instance_of::<PyTuple>() || value.is_instance_of::<PyList>();
    if sequence && value.len().ok() == Some(2) {
        let py = value.py();
        let item = |i: usize| value.get_item(i).map_err(|e| Failure::raised(py, name, e));
        return Ok((item(0)?, item(1)?));
    }
    let what =
        if sequence { format!("a {} of {} items", type_name(value), value.len().unwrap_or(0)) } else { format!("a {}", type_name(value)) };
    Err(Failure::new(format!("{name} returned {what}, expected a pair (A, B)")))
}

impl Dynamics for PythonDynamics {
    fn state_dim(&self) -> usize {
        self.nx
    }
    fn control_dim(&self) -> usize {
        self.nu
    }
    fn noise_dim(&self) -> usize {
        self.nx
    }
    /// The vectorised callable with M = 1.
    fn step(&self, x: &DVector<f64>, u: &DVector<f64>, out: &mut DVector<f64>) {
        self.step_rows(x.as_slice(), 1, u.as_slice(), out.as_mut_slice());
    }
    fn jacobians(&self, x: &DVector<f64>, u: &DVector<f64>, a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
        let name = self.jacobians.name;
        let ok = attached(&self.errors, |py| {
            let value = self.jacobians.call(py, (PyArray1::from_slice(py, x.as_slice()), PyArray1::from_slice(py, u.as_slice())))?;
            let (va, vb) = pair(name, &value)?;
            let da = read_array(py, name, Some("A"), &va, &[self.nx, self.nx])?;
            let db = read_array(py, name, Some("B"), &vb, &[self.nx, self.nu])?;
            fill_rows(a, &da);
            fill_rows(b, &db);
            Ok(())
        });
        if !ok {
            a.fill(f64::NAN);
            b.fill(f64::NAN);
        }
    }
    fn noise_input(&self, _x: &DVector<f64>, _u: &DVector<f64>, g: &mut DMatrix<f64>) {
        g.fill_with_identity();
    }
    fn process_noise_covariance(&self) -> &DMatrix<f64> {
        &self.q
    }
    fn step_with_noise(&self, x: &DVector<f64>, u: &DVector<f64>, w: &DVector<f64>, out: &mut DVector<f64>) {
        self.step(x, u, out);
        *out += w;
    }
    /// One call of the vectorised callable for all particles, then + w.
    fn step_particles(&self, particles: &mut [f64], u: &DVector<f64>, w: &[f64]) {
        let m = particles.len() / self.nx;
        if m == 0 {
            return;
        }
        let mut out = vec![0.0; particles.len()];
        self.step_rows(particles, m, u.as_slice(), &mut out);
        for ((p, o), wi) in particles.iter_mut().zip(&out).zip(w) {
            *p = o + wi;
        }
    }
    fn steps_in_one_batch(&self) -> bool {
        true
    }
    fn angles(&self) -> &[usize] {
        &self.angles
    }
}

/// Two matrices for Python (the Jacobians A, B).
type MatrixPair<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// A motion model written in Python: `step(X, U) -> X'` vectorised over
/// rows (X (M, n_x), U (M, n_u)), `jacobians(x, u) -> (A, B)` for one state,
/// `process_noise` the (n_x, n_x) covariance Q of the additive noise on the
/// state, `angles` the state components that are headings. A callable that
/// raises, returns the wrong shape or NaN makes the call that ran it raise
/// ValueError naming it (see `beliefplan.models`).
#[pyclass(name = "PythonDynamics", module = "beliefplan._core", frozen)]
pub struct PyPythonDynamics {
    pub(crate) inner: Arc<PythonDynamics>,
}

#[pymethods]
impl PyPythonDynamics {
    #[new]
    #[pyo3(signature = (state_dim, control_dim, step, jacobians, process_noise, angles=Vec::new()))]
    #[pyo3(text_signature = "(state_dim, control_dim, step, jacobians, process_noise, angles=())")]
    fn new(
        py: Python<'_>,
        state_dim: usize,
        control_dim: usize,
        step: Bound<'_, PyAny>,
        jacobians: Bound<'_, PyAny>,
        process_noise: Bound<'_, PyAny>,
        angles: Vec<usize>,
    ) -> PyResult<Self> {
        check_dims("PythonDynamics", &[("state_dim", state_dim), ("control_dim", control_dim)])?;
        check_angles("PythonDynamics", &angles, state_dim)?;
        let q = square_argument(py, "PythonDynamics process_noise", &process_noise, state_dim)?;
        check_psd("PythonDynamics process_noise", &q).map_err(to_py)?;
        let inner = PythonDynamics {
            nx: state_dim,
            nu: control_dim,
            step: Callback::new(step, "PythonDynamics.step")?,
            jacobians: Callback::new(jacobians, "PythonDynamics.jacobians")?,
            q,
            angles,
            errors: Arc::default(),
        };
        Ok(Self { inner: Arc::new(inner) })
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.inner.nx
    }
    #[getter]
    fn control_dim(&self) -> usize {
        self.inner.nu
    }
    #[getter]
    fn angles(&self) -> Vec<usize> {
        self.inner.angles.clone()
    }
    #[getter]
    fn process_noise_covariance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        dmat_to_py(py, &self.inner.q)
    }
    /// The noiseless step f(x, u) of one state, through the callable (its checks included).
    fn step<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray1<'_, f64>,
        u: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (m, x, u) = (&self.inner, state_argument("x", &x, self.inner.nx)?, state_argument("u", &u, self.inner.nu)?);
        let mut out = DVector::zeros(m.nx);
        CallbackErrors(vec![m.errors.clone()]).guard(py, || {
            m.step(&x, &u, &mut out);
            Ok(())
        })?;
        Ok(PyArray1::from_slice(py, out.as_slice()))
    }
    /// (A, B) at (x, u), through the callable (its checks included).
    fn jacobians<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>, u: PyReadonlyArray1<'_, f64>) -> PyResult<MatrixPair<'py>> {
        let (m, x, u) = (&self.inner, state_argument("x", &x, self.inner.nx)?, state_argument("u", &u, self.inner.nu)?);
        let (mut a, mut b) = (DMatrix::zeros(m.nx, m.nx), DMatrix::zeros(m.nx, m.nu));
        CallbackErrors(vec![m.errors.clone()]).guard(py, || {
            m.jacobians(&x, &u, &mut a, &mut b);
            Ok(())
        })?;
        Ok((dmat_to_py(py, &a), dmat_to_py(py, &b)))
    }
    fn __repr__(&self) -> String {
        format!("PythonDynamics(state_dim={}, control_dim={}, angles={:?})", self.inner.nx, self.inner.nu, self.inner.angles)
    }
}

// ---------------------------------------------------------------- sensor

/// An observation model from Python callables: z = observe(x) + v,
/// v ~ N(0, noise_covariance(x)), with the user's H and designed weight R(x)
/// (default: the noise covariance itself, as the light-dark sensor's);
/// dW/dx by central differences of W(x); the residuals of the `angles`
/// components wrapped in the likelihood.
pub(crate) struct PythonSensor {
    nx: usize,
    nz: usize,
    observe: Callback,
    jacobian: Callback,
    noise_covariance: Callback,
    cost_weight: Option<Callback>,
    angles: Vec<usize>,
    /// The callables take (M, n_x) arrays of states and return one output a row.
    vectorized: bool,
    errors: Arc<ErrorSlot>,
}

impl fmt::Debug for PythonSensor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PythonSensor")
            .field("state_dim", &self.nx)
            .field("observation_dim", &self.nz)
            .field("angles", &self.angles)
            .finish()
    }
}

impl PythonSensor {
    /// `out` (row-major, of `shape`) = `f(x)`; NaN and false on failure.
    fn call_at(&self, f: &Callback, x: &[f64], shape: &[usize], out: &mut [f64]) -> bool {
        if self.vectorized {
            return self.call_rows(f, x, 1, shape, out);
        }
        let ok = attached(&self.errors, |py| {
            let value = f.call(py, (PyArray1::from_slice(py, x),))?;
            out.copy_from_slice(&read_array(py, f.name, None, &value, shape)?);
            Ok(())
        });
        if !ok {
            out.fill(f64::NAN);
        }
        ok
    }

    /// `out` (row-major, `m` blocks of `shape`) = `f` at the `m` states `xs`
    /// (row-major, m x n_x): one call of a vectorised callable ((m, n_x) ->
    /// (m, *shape)), else m calls; NaN and false on failure.
    fn call_rows(&self, f: &Callback, xs: &[f64], m: usize, shape: &[usize], out: &mut [f64]) -> bool {
        let nx = self.nx;
        if !self.vectorized {
            let size: usize = shape.iter().product();
            for (x, o) in xs.chunks_exact(nx).zip(out.chunks_exact_mut(size)).take(m) {
                if !self.call_at(f, x, shape, o) {
                    out.fill(f64::NAN);
                    return false;
                }
            }
            return true;
        }
        let ok = attached(&self.errors, |py| {
            let value = f.call(py, (rows_array(py, &xs[..m * nx], m, nx)?,))?;
            let full: Vec<usize> = std::iter::once(m).chain(shape.iter().copied()).collect();
            out.copy_from_slice(&read_array(py, f.name, None, &value, &full)?);
            Ok(())
        });
        if !ok {
            out.fill(f64::NAN);
        }
        ok
    }

    /// phi = trace(W(p) Sigma) at the `m` points `ps` (row-major), W = H^T R H
    /// as [`InformationModel::information_weight`] computes it (one call of
    /// each vectorised callable for all of them); false when a callable failed.
    fn phis(&self, ps: &[f64], m: usize, sigma: &DMatrix<f64>, out: &mut [f64]) -> bool {
        let (nx, nz) = (self.nx, self.nz);
        let (mut hs, mut rs) = (vec![0.0; m * nz * nx], vec![0.0; m * nz * nz]);
        let weight = self.cost_weight.as_ref().unwrap_or(&self.noise_covariance);
        if !self.call_rows(&self.jacobian, ps, m, &[nz, nx], &mut hs) || !self.call_rows(weight, ps, m, &[nz, nz], &mut rs) {
            return false;
        }
        let (mut h, mut r) = (DMatrix::zeros(nz, nx), DMatrix::zeros(nz, nz));
        for (i, o) in out.iter_mut().enumerate().take(m) {
            fill_rows(&mut h, &hs[i * nz * nx..(i + 1) * nz * nx]);
            fill_rows(&mut r, &rs[i * nz * nz..(i + 1) * nz * nz]);
            *o = (h.transpose() * &r * &h).dot(sigma);
        }
        true
    }

    fn matrix_at(&self, f: &Callback, x: &DVector<f64>, m: &mut DMatrix<f64>) -> bool {
        let mut data = vec![0.0; m.len()];
        let ok = self.call_at(f, x.as_slice(), &[m.nrows(), m.ncols()], &mut data);
        fill_rows(m, &data);
        ok
    }

    /// Records that the noise covariance at x is not positive definite.
    fn not_positive_definite(&self, x: &[f64]) {
        self.errors
            .record(Failure::new(format!("PythonSensor.noise_covariance returned a matrix that is not positive definite at x = {x:?}")));
    }
}

impl InformationModel for PythonSensor {
    fn state_dim(&self) -> usize {
        self.nx
    }
    fn observation_dim(&self) -> usize {
        self.nz
    }
    fn observe(&self, x: &DVector<f64>, z: &mut DVector<f64>) {
        self.call_at(&self.observe, x.as_slice(), &[self.nz], z.as_mut_slice());
    }
    fn observation_jacobian(&self, x: &DVector<f64>, h: &mut DMatrix<f64>) {
        self.matrix_at(&self.jacobian, x, h);
    }
    fn noise_covariance(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
        self.matrix_at(&self.noise_covariance, x, r);
    }
    /// The user's R(x), or the noise covariance (larger where the sensor is
    /// poor, as the light-dark sensor's designed weight).
    fn cost_weight(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
        self.matrix_at(self.cost_weight.as_ref().unwrap_or(&self.noise_covariance), x, r);
    }
    /// Central differences of W(x) = H^T R H, step 1e-5 max(|x_m|, 1).
    fn information_weight_gradient(&self, x: &DVector<f64>, dw: &mut [DMatrix<f64>]) {
        let n = self.nx;
        let (mut wp, mut wm) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
        let mut p = x.clone();
        for (k, d) in dw.iter_mut().enumerate().take(n) {
            let h = GRADIENT_STEP * x[k].abs().max(1.0);
            let (hi, lo) = (x[k] + h, x[k] - h);
            p[k] = hi;
            self.information_weight(&p, &mut wp);
            p[k] = lo;
            self.information_weight(&p, &mut wm);
            p[k] = x[k];
            d.copy_from(&((&wp - &wm) / (hi - lo)));
        }
    }
    /// phi(x) = trace(W(x) Sigma) with its gradient and the PSD projection of
    /// its Hessian, by central differences of phi (step 1e-4 max(|x_k|, 1);
    /// the mixed terms from the diagonal neighbours and x +- (h_k e_k + h_l e_l)):
    /// 1 + n (n + 1) evaluations of W, where differencing
    /// `information_weight_gradient` would take 1 + 2n (2n + 1). NaN when a
    /// callable failed.
    fn uncertainty_cost(&self, x: &DVector<f64>, sigma: &DMatrix<f64>, grad: &mut DVector<f64>, hess: &mut DMatrix<f64>) -> f64 {
        let n = self.nx;
        // Vectorised callables: every point's W in one call each, then the same differences.
        let mut batch = Vec::new();
        if self.vectorized {
            let h: Vec<f64> = x.iter().map(|v| COST_STEP * v.abs().max(1.0)).collect();
            let mut ps = Vec::with_capacity((1 + n * (n + 1)) * n);
            let mut push = |moves: &[(usize, f64)]| {
                let start = ps.len();
                ps.extend_from_slice(x.as_slice());
                for &(k, d) in moves {
                    ps[start + k] = x[k] + d;
                }
            };
            push(&[]);
            for (k, &hk) in h.iter().enumerate() {
                push(&[(k, hk)]);
                push(&[(k, -hk)]);
            }
            for k in 0..n {
                for l in 0..k {
                    push(&[(k, h[k]), (l, h[l])]);
                    push(&[(k, -h[k]), (l, -h[l])]);
                }
            }
            let m = ps.len() / n;
            batch = vec![f64::NAN; m];
            if !self.phis(&ps, m, sigma, &mut batch) {
                batch.fill(f64::NAN);
            }
        }
        let mut next = batch.into_iter();
        let mut w = DMatrix::zeros(n, n);
        let vectorized = self.vectorized;
        let mut phi = |p: &DVector<f64>| {
            if vectorized {
                // The points in the order they were pushed above.
                return next.next().unwrap_or(f64::NAN);
            }
            self.information_weight(p, &mut w);
            w.dot(sigma)
        };
        let f0 = phi(x);
        let h: Vec<f64> = x.iter().map(|v| COST_STEP * v.abs().max(1.0)).collect();
        let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
        let mut p = x.clone();
        for k in 0..n {
            p[k] = x[k] + h[k];
            fp[k] = phi(&p);
            p[k] = x[k] - h[k];
            fm[k] = phi(&p);
            p[k] = x[k];
            grad[k] = (fp[k] - fm[k]) / (2.0 * h[k]);
            hess[(k, k)] = (fp[k] - 2.0 * f0 + fm[k]) / (h[k] * h[k]);
        }
        for k in 0..n {
            for l in 0..k {
                p[k] = x[k] + h[k];
                p[l] = x[l] + h[l];
                let fpp = phi(&p);
                p[k] = x[k] - h[k];
                p[l] = x[l] - h[l];
                let fmm = phi(&p);
                p[k] = x[k];
                p[l] = x[l];
                let v = (fpp + fmm - fp[k] - fm[k] - fp[l] - fm[l] + 2.0 * f0) / (2.0 * h[k] * h[l]);
                hess[(k, l)] = v;
                hess[(l, k)] = v;
            }
        }
        if !(f0.is_finite() && grad.iter().chain(hess.iter()).all(|v| v.is_finite())) {
            grad.fill(f64::NAN);
            hess.fill(f64::NAN);
            return f64::NAN;
        }
        project_psd(hess);
        f0
    }
    /// trace(W(x) Sigma) from one evaluation of W (the value
    /// `uncertainty_cost` computes first, the same bits); NaN when a callable failed.
    fn uncertainty_value(&self, x: &DVector<f64>, sigma: &DMatrix<f64>, _grad: &mut DVector<f64>, _hess: &mut DMatrix<f64>) -> f64 {
        let n = self.nx;
        let mut w = DMatrix::zeros(n, n);
        self.information_weight(x, &mut w);
        let f0 = w.dot(sigma);
        if f0.is_finite() {
            f0
        } else {
            f64::NAN
        }
    }
    /// The Gaussian log-density of z - h(x), the `angles` components of the
    /// residual wrapped to (-pi, pi]; NaN when a callable failed.
    fn log_likelihood(&self, x: &DVector<f64>, z: &[f64]) -> f64 {
        let mut out = [0.0];
        self.log_likelihoods(x.as_slice(), z, &mut out);
        out[0]
    }
    /// From the block's observations and noise covariances: one call of
    /// `observe` and one of `noise_covariance` when they are vectorised, one
    /// a particle each otherwise.
    fn log_likelihoods(&self, particles: &[f64], z: &[f64], out: &mut [f64]) {
        let (nx, nz, m) = (self.nx, self.nz, out.len());
        let (mut zs, mut rs) = (vec![0.0; m * nz], vec![0.0; m * nz * nz]);
        if !self.call_rows(&self.observe, particles, m, &[nz], &mut zs)
            || !self.call_rows(&self.noise_covariance, particles, m, &[nz, nz], &mut rs)
        {
            out.fill(f64::NAN);
            return;
        }
        let mut res = vec![0.0; nz];
        for (i, o) in out.iter_mut().enumerate() {
            for (r, (a, b)) in res.iter_mut().zip(z.iter().zip(&zs[i * nz..(i + 1) * nz])) {
                *r = a - b;
            }
            for &j in &self.angles {
                res[j] = wrap_angle(res[j]);
            }
            // R is symmetric: its row-major entries are its column-major ones.
            let ll = gaussian_log_density(&mut res, &mut rs[i * nz * nz..(i + 1) * nz * nz], nz);
            *o = if ll == f64::NEG_INFINITY {
                self.not_positive_definite(&particles[i * nx..(i + 1) * nx]);
                f64::NAN
            } else {
                ll
            };
        }
    }
    fn single_threaded(&self) -> bool {
        true
    }
    /// h(x) + L xi (L L^T = R(x)), the `angles` components wrapped.
    fn sample_observation(&self, x: &DVector<f64>, xi: &[f64], z: &mut DVector<f64>) {
        let nz = self.nz;
        let mut r = DMatrix::zeros(nz, nz);
        self.observe(x, z);
        if !self.matrix_at(&self.noise_covariance, x, &mut r) || z.iter().any(|v| !v.is_finite()) {
            z.fill(f64::NAN);
            return;
        }
        let eig = r.symmetric_eigen();
        let l = &eig.eigenvectors * DMatrix::from_diagonal(&eig.eigenvalues.map(|v| v.max(0.0).sqrt()));
        *z += l * DVector::from_column_slice(xi);
        for &i in &self.angles {
            z[i] = wrap_angle(z[i]);
        }
    }
}

/// An observation model written in Python: `observe(x) -> z` (n_z,),
/// `jacobian(x) -> H` (n_z, n_x), `noise_covariance(x) -> R` (n_z, n_z,
/// symmetric positive definite), `cost_weight(x)` the designed weight R(x)
/// of W = H^T R H, larger where the sensor is poor (default: the noise
/// covariance), `angles` the components of z that are angles. dW/dx and the
/// cost's derivatives are central differences of W. With `vectorized`, each
/// callable takes an (M, n_x) array of states and returns its outputs
/// stacked, (M, n_z) or (M, n_z, n_x) or (M, n_z, n_z): the filter then
/// weighs a block of particles in one call of `observe` and one of
/// `noise_covariance`, and the planner evaluates W at a stage's difference
/// points in one call of `jacobian` and one of `cost_weight`. A callable that raises,
/// returns the wrong shape or NaN makes the call that ran it raise ValueError
/// naming it (see `beliefplan.models`).
#[pyclass(name = "PythonSensor", module = "beliefplan._core", frozen)]
pub struct PyPythonSensor {
    pub(crate) inner: Arc<PythonSensor>,
}

impl PyPythonSensor {
    /// `f` at x (checked), raising the callables' failure.
    fn at<'py, T>(&self, py: Python<'py>, x: &PyReadonlyArray1<'_, f64>, f: impl FnOnce(&PythonSensor, &DVector<f64>) -> T) -> PyResult<T> {
        let x = state_argument("x", x, self.inner.nx)?;
        CallbackErrors(vec![self.inner.errors.clone()]).guard(py, || Ok(f(&self.inner, &x)))
    }

    fn matrix<'py>(
        &self,
        py: Python<'py>,
        x: &PyReadonlyArray1<'_, f64>,
        (r, c): (usize, usize),
        f: impl FnOnce(&PythonSensor, &DVector<f64>, &mut DMatrix<f64>),
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let mut m = DMatrix::zeros(r, c);
        self.at(py, x, |s, x| f(s, x, &mut m))?;
        Ok(dmat_to_py(py, &m))
    }
}

#[pymethods]
impl PyPythonSensor {
    #[new]
    #[pyo3(signature = (state_dim, observation_dim, observe, jacobian, noise_covariance, cost_weight=None, angles=Vec::new(), vectorized=false))]
    #[pyo3(
        text_signature = "(state_dim, observation_dim, observe, jacobian, noise_covariance, cost_weight=None, angles=(), vectorized=False)"
    )]
    #[allow(clippy::too_many_arguments)]
    fn new(
        state_dim: usize,
        observation_dim: usize,
        observe: Bound<'_, PyAny>,
        jacobian: Bound<'_, PyAny>,
        noise_covariance: Bound<'_, PyAny>,
        cost_weight: Option<Bound<'_, PyAny>>,
        angles: Vec<usize>,
        vectorized: bool,
    ) -> PyResult<Self> {
        check_dims("PythonSensor", &[("state_dim", state_dim), ("observation_dim", observation_dim)])?;
        check_angles("PythonSensor", &angles, observation_dim)?;
        let inner = PythonSensor {
            nx: state_dim,
            nz: observation_dim,
            observe: Callback::new(observe, "PythonSensor.observe")?,
            jacobian: Callback::new(jacobian, "PythonSensor.jacobian")?,
            noise_covariance: Callback::new(noise_covariance, "PythonSensor.noise_covariance")?,
            cost_weight: cost_weight.filter(|c| !c.is_none()).map(|c| Callback::new(c, "PythonSensor.cost_weight")).transpose()?,
            angles,
            vectorized,
            errors: Arc::default(),
        };
        Ok(Self { inner: Arc::new(inner) })
    }
    #[getter]
    fn vectorized(&self) -> bool {
        self.inner.vectorized
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.inner.nx
    }
    #[getter]
    fn observation_dim(&self) -> usize {
        self.inner.nz
    }
    #[getter]
    fn angles(&self) -> Vec<usize> {
        self.inner.angles.clone()
    }
    /// h(x), through the callable (its checks included).
    fn observe<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let z = self.at(py, &x, |s, x| {
            let mut z = DVector::zeros(s.nz);
            s.observe(x, &mut z);
            z
        })?;
        Ok(PyArray1::from_slice(py, z.as_slice()))
    }
    /// H(x), through the callable.
    fn jacobian<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.matrix(py, &x, (self.inner.nz, self.inner.nx), |s, x, m| s.observation_jacobian(x, m))
    }
    /// The observation noise covariance at x, through the callable.
    fn noise_covariance<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.matrix(py, &x, (self.inner.nz, self.inner.nz), |s, x, m| s.noise_covariance(x, m))
    }
    /// The designed weight R(x) (the noise covariance by default).
    fn cost_weight<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.matrix(py, &x, (self.inner.nz, self.inner.nz), |s, x, m| s.cost_weight(x, m))
    }
    /// W(x) = H^T R H.
    fn information_weight<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.matrix(py, &x, (self.inner.nx, self.inner.nx), |s, x, m| s.information_weight(x, m))
    }
    /// log p(z | x) up to a constant (angle residuals wrapped).
    fn log_likelihood(&self, py: Python<'_>, x: PyReadonlyArray1<'_, f64>, z: PyReadonlyArray1<'_, f64>) -> PyResult<f64> {
        let z = state_argument("z", &z, self.inner.nz)?;
        self.at(py, &x, |s, x| s.log_likelihood(x, z.as_slice()))
    }
    fn __repr__(&self) -> String {
        let v = if self.inner.vectorized { ", vectorized=True" } else { "" };
        format!("PythonSensor(state_dim={}, observation_dim={}, angles={:?}{v})", self.inner.nx, self.inner.nz, self.inner.angles)
    }
}
