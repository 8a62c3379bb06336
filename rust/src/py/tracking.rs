//! Bindings of `crate::transcription::linearize` (the linearization behind `pmoc_rs.stabilize`).
//! No mathematics here.

use super::errors::detach;
use super::mechanics::ChainCore;
use crate::transcription::linearize;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;

type Arr<'py> = Bound<'py, PyArray1<f64>>;

/// `(a (N d), da/d(q, v, u) (N d 3d))` flat, node-major; `u` on every joint.
#[pyfunction]
fn dynamics_jacobian<'py>(
    py: Python<'py>,
    chain: PyRef<'py, ChainCore>,
    q: PyReadonlyArray1<'py, f64>,
    v: PyReadonlyArray1<'py, f64>,
    u: PyReadonlyArray1<'py, f64>,
) -> PyResult<(Arr<'py>, Arr<'py>)> {
    let (q, v, u) = (q.as_slice()?, v.as_slice()?, u.as_slice()?);
    let inner = &chain.inner;
    let (a, jac) = detach(py, || linearize::dynamics_jacobian(inner, q, v, u))?;
    Ok((a.into_pyarray(py), jac.into_pyarray(py)))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(dynamics_jacobian, m)?)?;
    Ok(())
}
