//! The one mapping from the core's `Error` to Python exceptions, and the panic guard.

use crate::error::Error;
use pyo3::exceptions::{PyException, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};

// One Python class per variant of the core's `Error` (as polars maps its errors), under one
// package base: `PmocError`; `InvalidInput(PmocError, ValueError)` for `InvalidArgument` (bad
// input stays a ValueError); `ConvergenceError(PmocError, RuntimeError)` for `NoConvergence`;
// `SingularMatrixError(ConvergenceError)` for `Singular`. The two with two bases are made by
// `type(name, bases, namespace)` once per interpreter.
static BASE: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static INVALID_INPUT: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static CONVERGENCE: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static SINGULAR: PyOnceLock<Py<PyType>> = PyOnceLock::new();

fn subclass<'py>(py: Python<'py>, name: &str, bases: Vec<Bound<'py, PyAny>>, doc: &str) -> PyResult<Py<PyType>> {
    let ns = PyDict::new(py);
    ns.set_item("__doc__", doc)?;
    ns.set_item("__module__", "pmoc_rs._core")?;
    let t = py.get_type::<PyType>().call1((name, PyTuple::new(py, bases)?, ns))?;
    Ok(t.cast_into::<PyType>()?.unbind())
}

fn base(py: Python<'_>) -> PyResult<&Py<PyType>> {
    BASE.get_or_try_init(py, || subclass(py, "PmocError", vec![py.get_type::<PyException>().into_any()], "The base of every error pmoc_rs raises on purpose."))
}

fn invalid_input(py: Python<'_>) -> PyResult<&Py<PyType>> {
    INVALID_INPUT.get_or_try_init(py, || {
        subclass(py, "InvalidInput", vec![base(py)?.bind(py).clone().into_any(), py.get_type::<PyValueError>().into_any()],
                 "Bad input: the message names the argument and the offending value (a ValueError).")
    })
}

fn convergence(py: Python<'_>) -> PyResult<&Py<PyType>> {
    CONVERGENCE.get_or_try_init(py, || {
        subclass(py, "ConvergenceError", vec![base(py)?.bind(py).clone().into_any(), py.get_type::<PyRuntimeError>().into_any()],
                 "A numerical iteration (eigenvalue sweep, Newton polish, Newton solve) did not converge.")
    })
}

fn singular(py: Python<'_>) -> PyResult<&Py<PyType>> {
    SINGULAR.get_or_try_init(py, || {
        subclass(py, "SingularMatrixError", vec![convergence(py)?.bind(py).clone().into_any()],
                 "A matrix that must be invertible (a mass matrix, a Newton system) was singular.")
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("PmocError", base(py)?.bind(py))?;
    m.add("InvalidInput", invalid_input(py)?.bind(py))?;
    m.add("ConvergenceError", convergence(py)?.bind(py))?;
    m.add("SingularMatrixError", singular(py)?.bind(py))?;
    Ok(())
}

/// Each variant to its class (see the classes above); the message is the variant's display.
pub fn to_py(e: Error) -> PyErr {
    Python::attach(|py| {
        let ty = match &e {
            Error::InvalidArgument(_) => invalid_input(py),
            Error::NoConvergence(_) => convergence(py),
            Error::Singular(_) => singular(py),
        };
        let msg = match e {
            Error::InvalidArgument(m) => m,
            other => other.to_string(),
        };
        match ty {
            Ok(t) => PyErr::from_type(t.bind(py).clone(), msg),
            Err(err) => err,
        }
    })
}

/// Runs `f` with the GIL released, turning a core `Err` into a Python exception and a panic
/// (a bug) into a RuntimeError instead of letting it unwind into Python.
pub fn detach<T: Send>(py: Python<'_>, f: impl FnOnce() -> crate::Result<T> + Send) -> PyResult<T> {
    let r = py.detach(|| std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
    match r {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(to_py(e)),
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            Err(PyRuntimeError::new_err(format!("internal error (a bug in pmoc_rs): {msg}")))
        }
    }
}
