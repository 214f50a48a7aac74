//! Conversions between NumPy arrays and nalgebra / flat row-major data, and
//! the mapping of [`BeliefPlanError`] to Python exceptions.

use nalgebra::{DMatrix, DVector};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyKeyError, PyMemoryError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use crate::error::BeliefPlanError;

/// `QpSetup` (a failure inside Clarabel's setup) is a `RuntimeError`; every
/// other error is bad input, a `ValueError`.
pub(crate) fn to_py(e: BeliefPlanError) -> PyErr {
    match e {
        BeliefPlanError::QpSetup(_) => PyRuntimeError::new_err(e.to_string()),
        BeliefPlanError::OutOfMemory { .. } => PyMemoryError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// The lock's guard, whatever a panicking holder left (the data stays
/// consistent: every core call either completes or returns an error).
pub(crate) fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

pub(crate) fn read<T>(m: &std::sync::RwLock<T>) -> std::sync::RwLockReadGuard<'_, T> {
    m.read().unwrap_or_else(std::sync::PoisonError::into_inner)
}

pub(crate) fn write<T>(m: &std::sync::RwLock<T>) -> std::sync::RwLockWriteGuard<'_, T> {
    m.write().unwrap_or_else(std::sync::PoisonError::into_inner)
}

pub(crate) fn mat(a: &PyReadonlyArray2<'_, f64>) -> DMatrix<f64> {
    let v = a.as_array();
    DMatrix::from_fn(v.nrows(), v.ncols(), |i, j| v[(i, j)])
}

/// [`vecn`], refusing NaN and infinite entries with a ValueError naming `name`.
pub(crate) fn finite_vecn(name: &str, a: &PyReadonlyArray1<'_, f64>) -> PyResult<DVector<f64>> {
    let v = vecn(a);
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(PyValueError::new_err(format!("{name} must be finite, got {} at index {i}", v[i]))),
        None => Ok(v),
    }
}

/// [`rows`], refusing NaN and infinite entries with a ValueError naming `name`.
pub(crate) fn finite_rows(name: &str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<f64>> {
    let v = rows(a);
    let cols = a.as_array().ncols().max(1);
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(PyValueError::new_err(format!("{name} must be finite, got {} at row {}, column {}", v[i], i / cols, i % cols))),
        None => Ok(v),
    }
}

pub(crate) fn vecn(a: &PyReadonlyArray1<'_, f64>) -> DVector<f64> {
    DVector::from_iterator(a.as_array().len(), a.as_array().iter().copied())
}

/// The array's entries, row-major.
pub(crate) fn rows(a: &PyReadonlyArray2<'_, f64>) -> Vec<f64> {
    a.as_array().iter().copied().collect()
}

/// An (n, d) array of row-major `data` (n d entries, which the callers guarantee).
pub(crate) fn array2<'py>(py: Python<'py>, data: Vec<f64>, n: usize, d: usize) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_vec((n, d), data).expect("shape matches data").into_pyarray(py)
}

pub(crate) fn dmat_to_py<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    let (r, c) = m.shape();
    array2(py, (0..r).flat_map(|i| (0..c).map(move |j| m[(i, j)])).collect(), r, c)
}

/// `obj[key]` as `obj.key` for the typed results that used to be dicts: an
/// unknown key is a `KeyError`.
pub(crate) fn item_by_name<'py>(obj: &Bound<'py, PyAny>, key: &str) -> PyResult<Bound<'py, PyAny>> {
    if key.starts_with('_') {
        return Err(PyKeyError::new_err(key.to_string()));
    }
    obj.getattr(key).map_err(|_| PyKeyError::new_err(key.to_string()))
}
