//! Bindings of `crate::transcription::dmoc` (the frozen class `DmocCore`, the same interface as
//! `NlpCore`) and of `crate::transcription::simulate` (`simulate_step`). No mathematics here.

use super::errors::detach;
use super::mechanics::ChainCore;
use super::transcription::{eval_hessian, eval_objective, eval_vector, slice, structure, Idx};
use crate::error::Error;
use crate::mechanics::Design;
use crate::spectral::{GridKind, MetricKind};
use crate::transcription::dmoc::{DmocNlp, DmocSpec};
use crate::transcription::simulate::{self, Scheme};
use crate::transcription::NlpEval;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

type Arr<'py> = Bound<'py, PyArray1<f64>>;

/// The DMOC NLP (see `pmoc_rs.solve`, method "dmoc"): `n_nodes = K + 1`, one control per step.
#[pyclass(frozen, name = "DmocCore", module = "pmoc_rs._core")]
pub struct DmocCore {
    inner: DmocNlp,
}

#[pymethods]
impl DmocCore {
    #[new]
    #[pyo3(signature = (chain, design, n_steps, q0, v0, qf, vf, free_tf, tf, equalities))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        chain: PyRef<'_, ChainCore>,
        design: Vec<usize>,
        n_steps: usize,
        q0: Vec<f64>,
        v0: Vec<f64>,
        qf: Vec<f64>,
        vf: Vec<f64>,
        free_tf: bool,
        tf: f64,
        equalities: Vec<(Vec<f64>, f64)>,
    ) -> PyResult<DmocCore> {
        let chain = chain.inner.clone();
        let inner = detach(py, move || {
            let design = Design::new(&chain, design)?;
            DmocNlp::new(DmocSpec { chain, design, n_steps, q0, v0, qf, vf, free_tf, tf, equalities })
        })?;
        Ok(DmocCore { inner })
    }

    #[getter]
    fn n_vars(&self) -> usize {
        self.inner.layout().n_vars()
    }
    #[getter]
    fn n_cons(&self) -> usize {
        self.inner.layout().n_cons()
    }
    /// Offsets of the blocks of `z` and of the rows (the keys of `NlpCore.layout`, plus `n_steps`;
    /// `v` equals `u`: there is no velocity block).
    #[getter]
    fn layout<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let l = self.inner.layout();
        let d = PyDict::new(py);
        d.set_item("n_nodes", l.n_nodes())?;
        d.set_item("n_steps", l.n_steps)?;
        d.set_item("n_links", l.n_links)?;
        d.set_item("n_act", l.n_act)?;
        d.set_item("n_design", l.n_design)?;
        d.set_item("has_velocity", false)?;
        d.set_item("free_tf", l.free_tf)?;
        d.set_item("q", 0)?;
        d.set_item("v", l.u())?;
        d.set_item("u", l.u())?;
        d.set_item("tf", l.tf())?;
        d.set_item("p", l.p())?;
        d.set_item("n_vars", l.n_vars())?;
        d.set_item("n_dynamics", l.n_dynamics())?;
        d.set_item("boundary", l.boundary())?;
        d.set_item("equalities", l.equalities())?;
        d.set_item("n_cons", l.n_cons())?;
        Ok(d)
    }
    /// The `K + 1` uniform nodes on [-1, 1].
    #[getter]
    fn nodes<'py>(&self, py: Python<'py>) -> Arr<'py> {
        self.inner.nodes().into_pyarray(py)
    }
    /// Cost weights on [-1, 1], one per step (`2/K`).
    #[getter]
    fn cost_weights<'py>(&self, py: Python<'py>) -> Arr<'py> {
        self.inner.cost_weights().into_pyarray(py)
    }
    #[getter]
    fn actuated_indices(&self) -> Vec<usize> {
        self.inner.actuated_indices().to_vec()
    }
    #[getter]
    fn method(&self) -> &'static str {
        "dmoc"
    }
    fn objective(&self, py: Python<'_>, z: PyReadonlyArray1<'_, f64>) -> PyResult<f64> {
        eval_objective(py, &self.inner, &z)
    }
    fn gradient<'py>(&self, py: Python<'py>, z: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        eval_vector(py, &self.inner, &z, NlpEval::gradient)
    }
    fn constraints<'py>(&self, py: Python<'py>, z: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        eval_vector(py, &self.inner, &z, NlpEval::constraints)
    }
    fn jacobian<'py>(&self, py: Python<'py>, z: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        eval_vector(py, &self.inner, &z, NlpEval::jacobian)
    }
    fn hessian<'py>(&self, py: Python<'py>, z: PyReadonlyArray1<'py, f64>, obj_factor: f64, lagrange: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        eval_hessian(py, &self.inner, &z, obj_factor, &lagrange)
    }
    fn jacobian_structure<'py>(&self, py: Python<'py>) -> (Idx<'py>, Idx<'py>) {
        structure(py, self.inner.jacobian_structure())
    }
    fn hessian_structure<'py>(&self, py: Python<'py>) -> (Idx<'py>, Idx<'py>) {
        structure(py, self.inner.hessian_structure())
    }
}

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
    m.add_class::<DmocCore>()?;
    m.add_function(wrap_pyfunction!(simulate_step, m)?)?;
    Ok(())
}
