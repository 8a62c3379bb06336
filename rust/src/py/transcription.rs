//! Bindings of `crate::transcription`: the frozen class `NlpCore`, one crossing per Ipopt
//! callback, the GIL released in every evaluation.

use super::errors::{detach, to_py};
use super::mechanics::ChainCore;
use crate::error::Error;
use crate::mechanics::Design;
use crate::spectral::{GridKind, MetricKind};
use crate::transcription::{Method, Nlp, NlpEval, Spec};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

type Arr<'py> = Bound<'py, PyArray1<f64>>;

/// One transcribed NLP (see `pmoc_rs.solve`).
#[pyclass(frozen, name = "NlpCore", module = "pmoc_rs._core")]
pub struct NlpCore {
    inner: Nlp,
}

fn parse_method(method: &str, metric: &str, n: usize, points: Option<usize>) -> crate::Result<Method> {
    Ok(match method {
        "pmoc" => Method::Pmoc(MetricKind::parse(metric)?),
        "dae" => Method::Dae,
        "ode" => Method::Ode,
        "galerkin" => Method::Galerkin { points: points.unwrap_or((3 * n).div_ceil(2)) },
        other => {
            return Err(Error::InvalidArgument(format!(
                "unknown method {other:?}; valid methods: {}",
                Method::NAMES.join(", ")
            )))
        }
    })
}

pub(super) fn slice<'a>(a: &'a PyReadonlyArray1<'_, f64>, what: &str) -> PyResult<&'a [f64]> {
    a.as_slice().map_err(|_| to_py(Error::InvalidArgument(format!("{what} must be a contiguous float64 array"))))
}

#[pymethods]
impl NlpCore {
    #[new]
    #[pyo3(signature = (chain, design, method, metric, grid, n, q0, v0, qf, vf, free_tf, tf, equalities, quadrature_points=None, segments=None, effort_weights=None, time_weight=0.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        chain: PyRef<'_, ChainCore>,
        design: Vec<usize>,
        method: String,
        metric: String,
        grid: String,
        n: usize,
        q0: Vec<f64>,
        v0: Vec<f64>,
        qf: Vec<f64>,
        vf: Vec<f64>,
        free_tf: bool,
        tf: f64,
        equalities: Vec<(Vec<f64>, f64)>,
        quadrature_points: Option<usize>,
        segments: Option<Vec<f64>>,
        effort_weights: Option<Vec<f64>>,
        time_weight: f64,
    ) -> PyResult<NlpCore> {
        let chain = chain.inner.clone();
        let inner = detach(py, move || {
            let method = parse_method(&method, &metric, n, quadrature_points)?;
            let grid = GridKind::parse(&grid)?;
            let design = Design::new(&chain, design)?;
            let segments = segments.unwrap_or_else(|| vec![0.0, 1.0]);
            let effort_weights = effort_weights.unwrap_or_default();
            Nlp::new(Spec { chain, design, method, grid, n_nodes: n, q0, v0, qf, vf, free_tf, tf, equalities, segments, effort_weights, time_weight })
        })?;
        Ok(NlpCore { inner })
    }

    #[getter]
    fn n_vars(&self) -> usize {
        self.inner.layout().n_vars()
    }
    #[getter]
    fn n_cons(&self) -> usize {
        self.inner.layout().n_cons()
    }
    /// Offsets of the blocks of `z` and of the constraint rows.
    #[getter]
    fn layout<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let l = self.inner.layout();
        let d = PyDict::new(py);
        d.set_item("n_nodes", l.n_nodes)?;
        d.set_item("n_segments", l.n_segments)?;
        d.set_item("nodes_per_segment", l.nodes_per_segment)?;
        d.set_item("junctions", l.junctions())?;
        d.set_item("n_links", l.n_links)?;
        d.set_item("n_act", l.n_act)?;
        d.set_item("n_design", l.n_design)?;
        d.set_item("has_velocity", l.has_velocity)?;
        d.set_item("free_tf", l.free_tf)?;
        d.set_item("q", l.q())?;
        d.set_item("v", l.v())?;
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
    /// Segment bounds as fractions of tf.
    #[getter]
    fn segment_bounds(&self) -> Vec<f64> {
        self.inner.spec().segments.clone()
    }
    /// Every node's time as a fraction of tf (segment by segment).
    #[getter]
    fn node_fractions<'py>(&self, py: Python<'py>) -> Arr<'py> {
        self.inner.node_fractions().into_pyarray(py)
    }
    /// Nodal velocities (N*d, node-major) at z.
    fn velocities<'py>(&self, py: Python<'py>, z: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        let z = slice(&z, "z")?;
        Ok(detach(py, || self.inner.velocities(z))?.into_pyarray(py))
    }
    /// Grid nodes on [-1, 1] (one segment).
    #[getter]
    fn nodes<'py>(&self, py: Python<'py>) -> Arr<'py> {
        self.inner.grid().nodes().to_vec().into_pyarray(py)
    }
    /// Cost quadrature weights on [-1, 1].
    #[getter]
    fn cost_weights<'py>(&self, py: Python<'py>) -> Arr<'py> {
        self.inner.cost_weights().to_vec().into_pyarray(py)
    }
    /// `D_tau` on [-1, 1], flattened row-major (N*N).
    fn differentiation_matrix<'py>(&self, py: Python<'py>) -> Arr<'py> {
        self.inner.differentiation_matrix().data.clone().into_pyarray(py)
    }
    #[getter]
    fn actuated_indices(&self) -> Vec<usize> {
        self.inner.actuated_indices().to_vec()
    }
    #[getter]
    fn grid_kind(&self) -> &'static str {
        self.inner.spec().grid.name()
    }
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.spec().method.name()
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
    /// `(rows, cols)` of the Jacobian's non-zeros, as int64 arrays.
    fn jacobian_structure<'py>(&self, py: Python<'py>) -> (Idx<'py>, Idx<'py>) {
        structure(py, self.inner.jacobian_structure())
    }
    /// `(rows, cols)` of the lower triangle of the Lagrangian Hessian.
    fn hessian_structure<'py>(&self, py: Python<'py>) -> (Idx<'py>, Idx<'py>) {
        structure(py, self.inner.hessian_structure())
    }
}

pub(super) type Idx<'py> = Bound<'py, PyArray1<i64>>;

// One crossing per Ipopt callback for any `NlpEval`, the GIL released around the evaluation.

pub(super) fn eval_objective<N: NlpEval>(py: Python<'_>, nlp: &N, z: &PyReadonlyArray1<'_, f64>) -> PyResult<f64> {
    let z = slice(z, "z")?;
    detach(py, || nlp.objective(z))
}

pub(super) fn eval_vector<'py, N: NlpEval>(
    py: Python<'py>,
    nlp: &N,
    z: &PyReadonlyArray1<'py, f64>,
    f: fn(&N, &[f64]) -> crate::Result<Vec<f64>>,
) -> PyResult<Arr<'py>> {
    let z = slice(z, "z")?;
    Ok(detach(py, || f(nlp, z))?.into_pyarray(py))
}

pub(super) fn eval_hessian<'py, N: NlpEval>(
    py: Python<'py>,
    nlp: &N,
    z: &PyReadonlyArray1<'py, f64>,
    obj_factor: f64,
    lagrange: &PyReadonlyArray1<'py, f64>,
) -> PyResult<Arr<'py>> {
    let z = slice(z, "z")?;
    let lam = slice(lagrange, "lagrange")?;
    Ok(detach(py, || nlp.hessian(z, obj_factor, lam))?.into_pyarray(py))
}

pub(super) fn structure<'py>(py: Python<'py>, (rows, cols): (&[usize], &[usize])) -> (Idx<'py>, Idx<'py>) {
    let to_i64 = |v: &[usize]| v.iter().map(|&x| x as i64).collect::<Vec<i64>>().into_pyarray(py);
    (to_i64(rows), to_i64(cols))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<NlpCore>()?;
    Ok(())
}
