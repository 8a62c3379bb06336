//! Bindings of `crate::transcription::simulate` (`simulate_step`; dmoc is an `NlpCore`, see
//! `py::transcription`). No mathematics here.

use super::errors::detach;
use super::mechanics::ChainCore;
use super::transcription::slice;
use crate::error::Error;
use crate::spectral::{GridKind, MetricKind};
use crate::transcription::simulate::{self, Scheme};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;

type Arr<'py> = Bound<'py, PyArray1<f64>>;

/// One simulation step (docs/theory.md §6): returns `(nodes (N*d), q_h, p_h, jacobian (4 d^2), iterations, residual)`.
#[pyfunction]
#[pyo3(signature = (chain, q0, p0, u, h, n, grid, metric, method, quadrature_points=None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn simulate_step<'py>(
    py: Python<'py>,
    chain: PyRef<'py, ChainCore>,
    q0: Vec<f64>,
    p0: Vec<f64>,
    u: PyReadonlyArray1<'py, f64>,
    h: f64,
    n: usize,
    grid: String,
    metric: String,
    method: String,
    quadrature_points: Option<usize>,
) -> PyResult<(Arr<'py>, Arr<'py>, Arr<'py>, Arr<'py>, usize, f64)> {
    let u = slice(&u, "u")?;
    let chain = &chain.inner;
    let s = detach(py, || {
        let grid = GridKind::parse(&grid)?;
        let scheme = match method.as_str() {
            "pmoc" => Scheme::Pmoc(MetricKind::parse(&metric)?),
            "galerkin" => Scheme::Galerkin { points: quadrature_points.unwrap_or((3 * n).div_ceil(2)) },
            other => return Err(Error::InvalidArgument(format!("unknown simulation method {other:?}; valid: pmoc, galerkin"))),
        };
        simulate::simulate_step(chain, &q0, &p0, u, h, n, grid, scheme)
    })?;
    Ok((s.nodes.into_pyarray(py), s.q_h.into_pyarray(py), s.p_h.into_pyarray(py), s.jacobian.into_pyarray(py), s.iterations, s.residual))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simulate_step, m)?)?;
    Ok(())
}
