//! `SqpSettings`: the Rust settings read and written by field name, with
//! Python's types; picklable and copyable. The fields are declared once, in
//! `crate::solver::settings`.

use pyo3::exceptions::{PyAttributeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use pyo3::IntoPyObjectExt;

use super::convert::to_py;
use crate::solver::settings::{SettingKind, SettingValue};
use crate::solver::SqpSettings;

/// SQP settings; every keyword is a field of the Rust `SqpSettings`.
#[pyclass(name = "SqpSettings", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PySqpSettings {
    pub(crate) inner: SqpSettings,
}

/// The ValueError of an unknown field name (it lists the fields).
fn unknown(name: &str) -> PyErr {
    PyValueError::new_err(format!("unknown SqpSettings field {name:?}; the fields are {}", SqpSettings::FIELDS.join(", ")))
}

/// A Python value as the kind of value field `name` takes (an unknown name
/// is a ValueError listing the fields).
fn to_setting(name: &str, v: &Bound<'_, PyAny>) -> PyResult<SettingValue> {
    let kind = SqpSettings::kind(name).ok_or_else(|| unknown(name))?;
    // True is an int to Python; as a count or a tolerance it is a mistake.
    let is_bool = v.is_instance_of::<pyo3::types::PyBool>();
    if is_bool && !matches!(kind, SettingKind::Bool) {
        return Err(PyValueError::new_err(format!("invalid SqpSettings.{name} = {}: a number is needed, not a bool", v.repr()?)));
    }
    let value = match kind {
        SettingKind::Int => v.extract::<u64>().map(SettingValue::Int),
        SettingKind::Float => v.extract::<f64>().map(SettingValue::Float),
        SettingKind::OptionalFloat if v.is_none() => Ok(SettingValue::Unset),
        SettingKind::OptionalFloat => v.extract::<f64>().map(SettingValue::Float),
        SettingKind::Bool => v.extract::<bool>().map(SettingValue::Bool),
        SettingKind::Text => v.extract::<String>().map(SettingValue::Text),
    };
    value
        .map_err(|e| PyValueError::new_err(format!("invalid SqpSettings.{name} = {}: {e}", v.repr().map_or("?".into(), |r| r.to_string()))))
}

fn to_python(py: Python<'_>, v: SettingValue) -> PyResult<Py<PyAny>> {
    match v {
        SettingValue::Int(i) => i.into_py_any(py),
        SettingValue::Float(x) => x.into_py_any(py),
        SettingValue::Bool(b) => b.into_py_any(py),
        SettingValue::Text(s) => s.into_py_any(py),
        SettingValue::Unset => Ok(py.None()),
    }
}

impl PySqpSettings {
    /// Sets one field, unvalidated; a value of the wrong type is a ValueError naming the field.
    fn set(&mut self, name: &str, v: &Bound<'_, PyAny>) -> PyResult<()> {
        let value = to_setting(name, v)?;
        self.inner.set(name, value).map_err(to_py)
    }

    /// Sets every `name: value` of `fields`, then validates; on error the settings are left as they were.
    fn set_all(&mut self, fields: &Bound<'_, PyDict>) -> PyResult<()> {
        let mut s = self.clone();
        for (k, v) in fields.iter() {
            let name: String = k.extract()?;
            s.set(&name, &v)?;
        }
        s.inner.validate().map_err(to_py)?;
        *self = s;
        Ok(())
    }
}

#[pymethods]
impl PySqpSettings {
    #[new]
    #[pyo3(signature = (**kwargs))]
    fn new(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut s = Self { inner: SqpSettings::default() };
        if let Some(kw) = kwargs {
            s.set_all(kw)?;
        }
        Ok(s)
    }
    fn __setattr__(&mut self, name: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let d = PyDict::new(value.py());
        d.set_item(name, value)?;
        self.set_all(&d)
    }
    fn __getattr__(&self, py: Python<'_>, name: &str) -> PyResult<Py<PyAny>> {
        let v = self.inner.get(name).ok_or_else(|| PyAttributeError::new_err(format!("SqpSettings has no field {name:?}")))?;
        to_python(py, v)
    }
    /// The field names.
    #[staticmethod]
    fn fields() -> Vec<&'static str> {
        SqpSettings::FIELDS.to_vec()
    }
    /// Field `name`'s documentation, with its default (ValueError for an unknown name).
    #[staticmethod]
    fn doc(name: &str) -> PyResult<String> {
        let (doc, default) = SqpSettings::doc(name).ok_or_else(|| unknown(name))?;
        let text: Vec<&str> = doc.lines().map(str::trim).collect();
        Ok(format!("{} Default: {default}.", text.join(" ").trim()))
    }
    /// `{field: value}` for every field.
    fn __getstate__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for name in SqpSettings::FIELDS {
            d.set_item(name, to_python(py, self.inner.get(name).expect("a declared field"))?)?;
        }
        Ok(d)
    }
    /// Restores the fields of `state` (validated).
    fn __setstate__(&mut self, state: &Bound<'_, PyDict>) -> PyResult<()> {
        self.set_all(state)
    }
    /// Pickles as `SqpSettings()` and its state.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let state = slf.borrow().__getstate__(py)?;
        PyTuple::new(py, [slf.get_type().into_any(), PyTuple::empty(py).into_any(), state.into_any()])
    }
    fn __copy__(&self) -> Self {
        self.clone()
    }
    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.clone()
    }
    fn __repr__(&self) -> String {
        let fields: Vec<String> =
            SqpSettings::FIELDS.iter().map(|name| format!("{name}={}", self.inner.get(name).expect("a declared field"))).collect();
        format!("SqpSettings({})", fields.join(", "))
    }
    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }
}
