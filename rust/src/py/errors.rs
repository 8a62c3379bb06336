//! The one mapping from the core's `Error` to Python exceptions, and the panic guard.

use crate::error::Error;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(_core, ConvergenceError, PyRuntimeError, "A numerical iteration did not converge.");

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ConvergenceError", m.py().get_type::<ConvergenceError>())?;
    Ok(())
}

/// `InvalidArgument` -> ValueError (the message names the bad value); the numerical failures
/// -> `ConvergenceError`.
pub fn to_py(e: Error) -> PyErr {
    match e {
        Error::InvalidArgument(m) => PyValueError::new_err(m),
        Error::NoConvergence(_) | Error::Singular(_) => ConvergenceError::new_err(e.to_string()),
    }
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
