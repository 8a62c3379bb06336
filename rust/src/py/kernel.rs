//! Bindings of the spectral kernel (`recurrence`, `quadrature`, `basis`, `spectral`): the rule
//! functions, the frozen class `GridCore` (wrapped by `pmoc_rs.Grid`, python/pmoc_rs/grid.py),
//! the arbitrary-node barycentric helpers and a panic probe for the tests. No mathematics here;
//! every call goes through `detach`.

use super::errors::detach;
use crate::basis;
use crate::linalg::Mat;
use crate::quadrature::{self, Rule};
use crate::recurrence::Family;
use crate::spectral::{Grid, GridKind, MetricKind};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::prelude::*;

type Arr1<'py> = Bound<'py, PyArray1<f64>>;
type Arr2<'py> = Bound<'py, PyArray2<f64>>;

fn mat_to_py<'py>(py: Python<'py>, m: Mat) -> PyResult<Arr2<'py>> {
    let (r, c) = (m.rows, m.cols);
    m.data.into_pyarray(py).reshape([r, c])
}

fn rule_to_py<'py>(py: Python<'py>, r: Rule) -> (Arr1<'py>, Arr1<'py>) {
    (r.nodes.into_pyarray(py), r.weights.into_pyarray(py))
}

/// Gauss rule `(nodes, weights)`; `family` in legendre/chebyshev/jacobi.
#[pyfunction]
#[pyo3(signature = (n, family, alpha, beta))]
fn gauss<'py>(py: Python<'py>, n: usize, family: String, alpha: f64, beta: f64) -> PyResult<(Arr1<'py>, Arr1<'py>)> {
    let r = detach(py, || quadrature::gauss(&Family::parse(&family, alpha, beta)?, n))?;
    Ok(rule_to_py(py, r))
}

/// Gauss–Lobatto rule (both endpoints).
#[pyfunction]
#[pyo3(signature = (n, family, alpha, beta))]
fn gauss_lobatto<'py>(py: Python<'py>, n: usize, family: String, alpha: f64, beta: f64) -> PyResult<(Arr1<'py>, Arr1<'py>)> {
    let r = detach(py, || quadrature::gauss_lobatto(&Family::parse(&family, alpha, beta)?, n))?;
    Ok(rule_to_py(py, r))
}

/// Gauss–Radau rule including the left endpoint -1.
#[pyfunction]
#[pyo3(signature = (n, family, alpha, beta))]
fn gauss_radau<'py>(py: Python<'py>, n: usize, family: String, alpha: f64, beta: f64) -> PyResult<(Arr1<'py>, Arr1<'py>)> {
    let r = detach(py, || quadrature::gauss_radau(&Family::parse(&family, alpha, beta)?, n))?;
    Ok(rule_to_py(py, r))
}

/// Raw Golub–Welsch rule (no polish), for comparisons.
#[pyfunction]
#[pyo3(signature = (n, family, alpha, beta))]
fn golub_welsch<'py>(py: Python<'py>, n: usize, family: String, alpha: f64, beta: f64) -> PyResult<(Arr1<'py>, Arr1<'py>)> {
    let r = detach(py, || quadrature::golub_welsch(&Family::parse(&family, alpha, beta)?, n))?;
    Ok(rule_to_py(py, r))
}

/// Barycentric weights of arbitrary distinct nodes (scaled to max |w| = 1).
#[pyfunction]
fn barycentric_weights<'py>(py: Python<'py>, nodes: PyReadonlyArray1<'py, f64>) -> PyResult<Arr1<'py>> {
    let nodes = nodes.as_slice()?;
    let w = detach(py, || basis::barycentric_weights(nodes))?;
    Ok(w.into_pyarray(py))
}

/// Barycentric interpolation matrix from `nodes` (with `weights`) to the points `x`.
#[pyfunction]
fn interpolation_matrix<'py>(
    py: Python<'py>,
    nodes: PyReadonlyArray1<'py, f64>,
    weights: PyReadonlyArray1<'py, f64>,
    x: PyReadonlyArray1<'py, f64>,
) -> PyResult<Arr2<'py>> {
    let (nodes, weights, x) = (nodes.as_slice()?, weights.as_slice()?, x.as_slice()?);
    let m = detach(py, || {
        crate::linalg::check_alloc(&format!("the interpolation matrix of {} nodes at {} points", nodes.len(), x.len()), nodes.len().checked_mul(x.len()))?;
        basis::interpolation_matrix(nodes, weights, x)
    })?;
    mat_to_py(py, m)
}

/// The differentiation matrix on distinct `nodes` with their barycentric `weights`.
#[pyfunction]
fn differentiation_matrix<'py>(
    py: Python<'py>,
    nodes: PyReadonlyArray1<'py, f64>,
    weights: PyReadonlyArray1<'py, f64>,
) -> PyResult<Arr2<'py>> {
    let (nodes, weights) = (nodes.as_slice()?, weights.as_slice()?);
    let m = detach(py, || {
        if nodes.len() != weights.len() {
            return crate::invalid!("{} nodes but {} weights", nodes.len(), weights.len());
        }
        crate::error::check_finite("nodes", nodes)?;
        crate::error::check_finite("weights", weights)?;
        crate::linalg::check_alloc(&format!("the differentiation matrix of {} nodes", nodes.len()), nodes.len().checked_mul(nodes.len()))?;
        let mut sorted = nodes.to_vec();
        sorted.sort_by(f64::total_cmp);
        if sorted.windows(2).any(|w| w[0] == w[1]) || weights.contains(&0.0) {
            return crate::invalid!("the nodes must be distinct and the weights non-zero");
        }
        Ok(basis::differentiation_matrix(nodes, weights))
    })?;
    mat_to_py(py, m)
}

/// Panics inside `detach`, to test that a bug surfaces as RuntimeError (hidden; tests only).
#[pyfunction]
fn _panic_for_test(py: Python<'_>) -> PyResult<()> {
    detach(py, || -> crate::Result<()> { panic!("deliberate panic for the test suite") })
}

/// The Rust core of `pmoc_rs.Grid` (see its docstring).
#[pyclass(frozen, name = "GridCore", module = "pmoc_rs._core")]
pub struct GridCore {
    pub(crate) inner: Grid,
}

#[pymethods]
impl GridCore {
    #[new]
    fn new(py: Python<'_>, n_nodes: usize, kind: String) -> PyResult<GridCore> {
        let inner = detach(py, || Grid::new(n_nodes, GridKind::parse(&kind)?))?;
        Ok(GridCore { inner })
    }

    #[getter]
    fn n_nodes(&self) -> usize {
        self.inner.n_nodes()
    }

    #[getter]
    fn kind(&self) -> &'static str {
        self.inner.kind().name()
    }

    #[getter]
    fn has_endpoints(&self) -> bool {
        self.inner.kind().has_endpoints()
    }

    fn nodes<'py>(&self, py: Python<'py>) -> Arr1<'py> {
        self.inner.nodes().to_vec().into_pyarray(py)
    }

    fn barycentric_weights<'py>(&self, py: Python<'py>) -> Arr1<'py> {
        self.inner.barycentric_weights().to_vec().into_pyarray(py)
    }

    fn differentiation_matrix<'py>(&self, py: Python<'py>) -> PyResult<Arr2<'py>> {
        let n = self.inner.n_nodes();
        let m = detach(py, || {
            crate::linalg::check_alloc(&format!("the differentiation matrix of n = {n}"), n.checked_mul(n))?;
            Ok(self.inner.differentiation_matrix())
        })?;
        mat_to_py(py, m)
    }

    fn interpolation_matrix<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'py, f64>) -> PyResult<Arr2<'py>> {
        let x = x.as_slice()?;
        let n = self.inner.n_nodes();
        let m = detach(py, || {
            crate::linalg::check_alloc(&format!("the interpolation matrix of n = {n} at {} points", x.len()), n.checked_mul(x.len()))?;
            self.inner.interpolation_matrix(x)
        })?;
        mat_to_py(py, m)
    }

    fn bernstein_matrix<'py>(&self, py: Python<'py>) -> PyResult<Arr2<'py>> {
        let m = detach(py, || self.inner.bernstein_matrix())?;
        mat_to_py(py, m)
    }

    fn evaluation_row<'py>(&self, py: Python<'py>, tau: f64) -> PyResult<Arr1<'py>> {
        let r = detach(py, || self.inner.evaluation_row(tau))?;
        Ok(r.into_pyarray(py))
    }

    fn metric<'py>(&self, py: Python<'py>, kind: String) -> PyResult<Arr2<'py>> {
        let n = self.inner.n_nodes();
        let m = detach(py, || {
            crate::linalg::check_alloc(&format!("the metric of n = {n}"), n.checked_mul(n).and_then(|x| x.checked_mul(3)))?;
            Ok(self.inner.metric(MetricKind::parse(&kind)?))
        })?;
        mat_to_py(py, m)
    }

    fn quadrature_weights<'py>(&self, py: Python<'py>) -> PyResult<Arr1<'py>> {
        let w = detach(py, || Ok(self.inner.quadrature_weights()))?;
        Ok(w.into_pyarray(py))
    }

    fn boundary_matrix<'py>(&self, py: Python<'py>) -> PyResult<Arr2<'py>> {
        let n = self.inner.n_nodes();
        let m = detach(py, || {
            crate::linalg::check_alloc(&format!("the boundary matrix of n = {n}"), n.checked_mul(n))?;
            Ok(self.inner.boundary_matrix())
        })?;
        mat_to_py(py, m)
    }

    fn __repr__(&self) -> String {
        format!("GridCore({}, kind={:?})", self.inner.n_nodes(), self.inner.kind().name())
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(gauss, m)?)?;
    m.add_function(wrap_pyfunction!(gauss_lobatto, m)?)?;
    m.add_function(wrap_pyfunction!(gauss_radau, m)?)?;
    m.add_function(wrap_pyfunction!(golub_welsch, m)?)?;
    m.add_function(wrap_pyfunction!(barycentric_weights, m)?)?;
    m.add_function(wrap_pyfunction!(interpolation_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(differentiation_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_for_test, m)?)?;
    m.add_class::<GridCore>()?;
    Ok(())
}
