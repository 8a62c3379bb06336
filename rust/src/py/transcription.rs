//! Bindings of `crate::transcription`: the frozen class `NlpCore`, one crossing per Ipopt
//! callback, the GIL released in every evaluation.

use super::errors::{detach, to_py};
use super::mechanics::ChainCore;
use crate::error::Error;
use crate::mechanics::Design;
use crate::spectral::{GridKind, MetricKind};
use crate::transcription::dmoc::{DmocNlp, DmocSpec};
use crate::transcription::{DecisionLayout, HullBound, Method, Nlp, NlpEval, PathConstraint, PathKind, Sampled, SoftGoal, Spec, Transcription};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

type Arr<'py> = Bound<'py, PyArray1<f64>>;

/// One transcribed NLP, any method (see `pmoc_rs.solve`): the collocation transcriptions by
/// the constructor, dmoc by `NlpCore.dmoc`; one class over the `Transcription` trait.
#[pyclass(frozen, name = "NlpCore", module = "pmoc_rs._core")]
pub struct NlpCore {
    inner: Box<dyn Transcription>,
    /// The transcription's layout as the Python object `NlpCore.layout` returns, built once.
    layout: Py<LayoutPy>,
}

fn parse_method(method: &str, metric: &str, n: usize, points: Option<usize>, velocities: bool) -> crate::Result<Method> {
    Ok(match method {
        "pmoc" => Method::Pmoc(MetricKind::parse(metric)?),
        "dae" => Method::Dae,
        "ode" if velocities => Method::Ode,
        "ode" => Method::OdeCondensed,
        "galerkin" => Method::Galerkin { points: points.unwrap_or((3 * n).div_ceil(2)) },
        other => {
            return Err(Error::InvalidArgument(format!(
                "unknown method {other:?}; valid methods: {}",
                Method::NAMES.join(", ")
            )))
        }
    })
}

/// The spec of one collocation NLP (`pmoc_rs.solve.NlpSpec`), read by attribute.
#[derive(FromPyObject)]
struct SpecArg<'py> {
    chain: PyRef<'py, ChainCore>,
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
    segments: Vec<f64>,
    effort_weights: Vec<f64>,
    time_weight: f64,
    phases: Vec<usize>,
    path: Vec<PathArg>,
    hull: Vec<HullArg>,
    soft_goal: Vec<(usize, f64)>,
    /// Force-rate penalty weights per actuated joint (empty: none).
    rate_weights: Vec<f64>,
    /// `ode` only: the velocities as unknowns (else eliminated, the condensed NLP).
    velocities: bool,
}

/// A path constraint (`pmoc_rs.PathConstraint`), read by attribute: kind `"tip"` (its `axis`,
/// `lower`, `upper`) or `"keep_out"` (its `center` and `radius`; the row is bounded by `[0, inf)`).
#[derive(FromPyObject)]
struct PathArg {
    link: usize,
    kind: String,
    axis: String,
    center: (f64, f64),
    radius: f64,
    lower: f64,
    upper: f64,
}

impl PathArg {
    fn parse(self) -> crate::Result<PathConstraint> {
        let (kind, lower, upper) = match (self.kind.as_str(), self.axis.as_str()) {
            ("tip", "x") => (PathKind::Tip { axis: 0 }, self.lower, self.upper),
            ("tip", "y") => (PathKind::Tip { axis: 1 }, self.lower, self.upper),
            ("tip", other) => return Err(Error::InvalidArgument(format!("tip bound axis must be \"x\" or \"y\", got {other:?}"))),
            ("keep_out", _) => (PathKind::KeepOut { center: [self.center.0, self.center.1], radius: self.radius }, 0.0, f64::INFINITY),
            (other, _) => return Err(Error::InvalidArgument(format!("unknown path constraint kind {other:?}; valid: tip, keep_out"))),
        };
        Ok(PathConstraint { link: self.link, kind, lower, upper })
    }
}

/// A hull bound (`pmoc_rs.solve.HullBound`), read by attribute.
#[derive(FromPyObject)]
struct HullArg {
    block: String,
    component: usize,
    lower: f64,
    upper: f64,
}

pub(super) fn slice<'a>(a: &'a PyReadonlyArray1<'_, f64>, what: &str) -> PyResult<&'a [f64]> {
    a.as_slice().map_err(|_| to_py(Error::InvalidArgument(format!("{what} must be a contiguous float64 array"))))
}

#[pymethods]
impl NlpCore {
    /// The NLP of `spec` (`pmoc_rs.solve.NlpSpec`, read attribute by attribute).
    #[new]
    fn new(py: Python<'_>, spec: SpecArg<'_>) -> PyResult<NlpCore> {
        let chain = spec.chain.inner.clone();
        let SpecArg { design, method, metric, grid, n, q0, v0, qf, vf, free_tf, tf, equalities, quadrature_points, segments, effort_weights, time_weight, phases, path, hull, soft_goal, rate_weights, velocities, .. } = spec;
        let inner = detach(py, move || {
            let method = parse_method(&method, &metric, n, quadrature_points, velocities)?;
            let grid = GridKind::parse(&grid)?;
            let design = Design::new(&chain, design)?;
            let path = path.into_iter().map(PathArg::parse).collect::<crate::Result<Vec<_>>>()?;
            let hull = hull
                .into_iter()
                .map(|h| Ok(HullBound { block: Sampled::parse(&h.block)?, component: h.component, lower: h.lower, upper: h.upper }))
                .collect::<crate::Result<Vec<_>>>()?;
            let soft_goal = soft_goal.into_iter().map(|(entry, weight)| SoftGoal { entry, weight }).collect();
            Nlp::new(Spec { chain, design, method, grid, n_nodes: n, q0, v0, qf, vf, free_tf, tf, equalities, segments, effort_weights, time_weight, phases, path, hull, soft_goal, rate_weights })
        })?;
        NlpCore::wrap(py, inner)
    }

    /// The DMOC NLP (method "dmoc") of `spec` (a `pmoc_rs.methods.NlpSpec`): `spec.n = K`
    /// uniform steps, one force per step; the spec's collocation fields (grid, segments, row
    /// blocks) do not apply and must be empty.
    #[staticmethod]
    fn dmoc(py: Python<'_>, spec: SpecArg<'_>) -> PyResult<NlpCore> {
        let chain = spec.chain.inner.clone();
        let SpecArg { design, n, q0, v0, qf, vf, free_tf, tf, equalities, phases, path, hull, soft_goal, rate_weights, .. } = spec;
        let inner = detach(py, move || {
            if !(phases.is_empty() && path.is_empty() && hull.is_empty() && soft_goal.is_empty() && rate_weights.iter().all(|&r| r == 0.0)) {
                return Err(Error::InvalidArgument("dmoc has no phases, path rows, hull rows, soft goal or force-rate penalty".into()));
            }
            let design = Design::new(&chain, design)?;
            DmocNlp::new(DmocSpec { chain, design, n_steps: n, q0, v0, qf, vf, free_tf, tf, equalities })
        })?;
        NlpCore::wrap(py, inner)
    }

    #[getter]
    fn n_vars(&self) -> usize {
        self.layout.get().n_vars
    }
    #[getter]
    fn n_cons(&self) -> usize {
        self.layout.get().n_cons
    }
    /// The decision vector's blocks and the rows, as a typed object.
    #[getter]
    fn layout(&self, py: Python<'_>) -> Py<LayoutPy> {
        self.layout.clone_ref(py)
    }
    /// The trajectory of `z` in the solution file's format: `(times (fractions of tf), q (rows*d),
    /// v (rows*d), u (rows*n_act), segment_bounds (fractions))`.
    fn node_values<'py>(&self, py: Python<'py>, z: PyReadonlyArray1<'py, f64>) -> PyResult<(Arr<'py>, Arr<'py>, Arr<'py>, Arr<'py>, Arr<'py>)> {
        let z = slice(&z, "z")?;
        let v = detach(py, || self.inner.node_values(z))?;
        Ok((v.times.into_pyarray(py), v.q.into_pyarray(py), v.v.into_pyarray(py), v.u.into_pyarray(py), v.segment_bounds.into_pyarray(py)))
    }
    /// `dq/dt` of the interpolant of `Q` at the nodes (N*d, node-major).
    fn q_derivative<'py>(&self, py: Python<'py>, z: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        eval_vector(py, &*self.inner, &z, |t, z| t.q_derivative(z))
    }
    #[getter]
    fn actuated_indices(&self) -> Vec<usize> {
        self.inner.actuated_indices().to_vec()
    }
    #[getter]
    fn grid_kind(&self) -> &'static str {
        self.layout.get().grid
    }
    #[getter]
    fn method(&self) -> &'static str {
        self.layout.get().method
    }

    fn objective(&self, py: Python<'_>, z: PyReadonlyArray1<'_, f64>) -> PyResult<f64> {
        eval_objective(py, &*self.inner, &z)
    }
    /// The regularization part of the objective at `z` (the force-rate penalty; 0 without one).
    fn regularization(&self, py: Python<'_>, z: PyReadonlyArray1<'_, f64>) -> PyResult<f64> {
        let z = slice(&z, "z")?;
        let inner = &*self.inner;
        detach(py, || inner.regularization(z))
    }
    fn gradient<'py>(&self, py: Python<'py>, z: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        eval_vector(py, &*self.inner, &z, |t, z| t.gradient(z))
    }
    fn constraints<'py>(&self, py: Python<'py>, z: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        eval_vector(py, &*self.inner, &z, |t, z| t.constraints(z))
    }
    fn jacobian<'py>(&self, py: Python<'py>, z: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        eval_vector(py, &*self.inner, &z, |t, z| t.jacobian(z))
    }
    fn hessian<'py>(&self, py: Python<'py>, z: PyReadonlyArray1<'py, f64>, obj_factor: f64, lagrange: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        eval_hessian(py, &*self.inner, &z, obj_factor, &lagrange)
    }
    /// `(lower, upper)` of every row: 0 for the equalities, the path constraints' and hull
    /// bounds' own (infinite where unbounded).
    fn row_bounds<'py>(&self, py: Python<'py>) -> (Arr<'py>, Arr<'py>) {
        let (lo, hi) = self.inner.row_bounds();
        (lo.into_pyarray(py), hi.into_pyarray(py))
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

impl NlpCore {
    /// The NLP (for the Ipopt driver, `py/ipopt.rs`).
    pub(super) fn transcription(&self) -> &dyn Transcription {
        &*self.inner
    }

    fn wrap<T: Transcription + 'static>(py: Python<'_>, inner: T) -> PyResult<NlpCore> {
        let layout = Py::new(py, LayoutPy::from(&inner.decision_layout()))?;
        Ok(NlpCore { inner: Box::new(inner), layout })
    }
}

/// One sampled block of the decision vector (`pmoc_rs._core.Block`).
#[pyclass(frozen, get_all, name = "Block", module = "pmoc_rs._core")]
#[derive(Clone)]
pub struct BlockPy {
    name: &'static str,
    offset: usize,
    rows: usize,
    width: usize,
    /// One past the last entry: the block is `z[offset:stop]`, shaped `(rows, width)`.
    stop: usize,
    /// The sample times as fractions of tf (one per row).
    times: Vec<f64>,
}

#[pymethods]
impl BlockPy {
    fn __repr__(&self) -> String {
        format!("Block({:?}, offset={}, rows={}, width={})", self.name, self.offset, self.rows, self.width)
    }
}

/// The decision-vector layout of one NLP (`pmoc_rs._core.Layout`, `NlpCore.layout`): the
/// sampled blocks by name, the offsets of `tf` and `p`, the row blocks.
#[pyclass(frozen, name = "Layout", module = "pmoc_rs._core")]
pub struct LayoutPy {
    #[pyo3(get)]
    method: &'static str,
    #[pyo3(get)]
    grid: &'static str,
    #[pyo3(get)]
    n_vars: usize,
    #[pyo3(get)]
    n_cons: usize,
    #[pyo3(get)]
    n_links: usize,
    #[pyo3(get)]
    n_act: usize,
    #[pyo3(get)]
    n_design: usize,
    /// Rows of the `q` block (nodes; dmoc: the K + 1 step times).
    #[pyo3(get)]
    n_nodes: usize,
    #[pyo3(get)]
    n_segments: usize,
    #[pyo3(get)]
    nodes_per_segment: usize,
    #[pyo3(get)]
    has_velocity: bool,
    #[pyo3(get)]
    free_tf: bool,
    /// Start of the `q`, `v` (None without velocity unknowns) and `u` blocks.
    #[pyo3(get)]
    q: usize,
    #[pyo3(get)]
    v: Option<usize>,
    #[pyo3(get)]
    u: usize,
    /// Index of `tf` (None when tf is fixed), start of the design lengths.
    #[pyo3(get)]
    tf: Option<usize>,
    #[pyo3(get)]
    p: usize,
    /// Start of the phase time scales `S` (None when the segment boundaries are fixed), their
    /// number, and the phase of every segment (empty when fixed).
    #[pyo3(get)]
    scale: Option<usize>,
    #[pyo3(get)]
    n_phases: usize,
    #[pyo3(get)]
    phases: Vec<usize>,
    /// First row of each row block, and the number of dynamics rows.
    #[pyo3(get)]
    n_dynamics: usize,
    #[pyo3(get)]
    junctions: usize,
    #[pyo3(get)]
    boundary: usize,
    #[pyo3(get)]
    equalities: usize,
    /// The durations row `sum_k f_k S_{phase(k)} - tf` (= n_cons when the boundaries are fixed).
    #[pyo3(get)]
    durations: usize,
    /// First path row and their number (constraint-major: row `path + j * n_nodes + g`), first
    /// Bernstein hull row and their number, and the segment of every hull row.
    #[pyo3(get)]
    path: usize,
    #[pyo3(get)]
    n_path: usize,
    #[pyo3(get)]
    hull: usize,
    #[pyo3(get)]
    n_hull: usize,
    #[pyo3(get)]
    hull_segments: Vec<usize>,
    #[pyo3(get)]
    segment_bounds: Vec<f64>,
    block_list: Vec<BlockPy>,
}

#[pymethods]
impl LayoutPy {
    /// The sampled blocks by name (`"q"`, `"v"` where velocities are unknowns, `"u"`).
    #[getter]
    fn blocks<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for b in &self.block_list {
            d.set_item(b.name, Py::new(py, b.clone())?)?;
        }
        Ok(d)
    }
    fn __repr__(&self) -> String {
        format!("Layout({}, n_vars={}, n_cons={}, blocks={:?})", self.method, self.n_vars, self.n_cons,
                self.block_list.iter().map(|b| b.name).collect::<Vec<_>>())
    }
}

impl From<&DecisionLayout> for LayoutPy {
    fn from(l: &DecisionLayout) -> LayoutPy {
        let start = |name: &str| l.block(name).map(|b| b.offset);
        LayoutPy {
            method: l.method,
            grid: l.grid,
            n_vars: l.n_vars,
            n_cons: l.n_cons,
            n_links: l.n_links,
            n_act: l.n_act,
            n_design: l.n_design,
            n_nodes: l.block("q").map(|b| b.rows).unwrap_or(0),
            n_segments: l.n_segments,
            nodes_per_segment: l.nodes_per_segment,
            has_velocity: l.block("v").is_some(),
            free_tf: l.tf.is_some(),
            q: start("q").unwrap_or(0),
            v: start("v"),
            u: start("u").unwrap_or(0),
            tf: l.tf,
            p: l.p,
            scale: l.scale,
            n_phases: l.n_phases,
            phases: l.phases.clone(),
            n_dynamics: l.rows.iter().find(|r| r.0 == "dynamics").map(|r| r.2).unwrap_or(0),
            junctions: l.row_start("junctions"),
            boundary: l.row_start("boundary"),
            equalities: l.row_start("equalities"),
            durations: l.row_start("durations"),
            path: l.row_start("path"),
            n_path: l.rows.iter().find(|r| r.0 == "path").map(|r| r.2).unwrap_or(0),
            hull: l.row_start("hull"),
            n_hull: l.rows.iter().find(|r| r.0 == "hull").map(|r| r.2).unwrap_or(0),
            hull_segments: l.hull_segments.clone(),
            segment_bounds: l.segment_bounds.clone(),
            block_list: l
                .blocks
                .iter()
                .map(|b| BlockPy { name: b.name, offset: b.offset, rows: b.rows, width: b.width, stop: b.stop(), times: b.times.clone() })
                .collect(),
        }
    }
}

type Idx<'py> = Bound<'py, PyArray1<i64>>;

// One crossing per Ipopt callback for any `NlpEval`, the GIL released around the evaluation.

fn eval_objective<N: NlpEval + ?Sized>(py: Python<'_>, nlp: &N, z: &PyReadonlyArray1<'_, f64>) -> PyResult<f64> {
    let z = slice(z, "z")?;
    detach(py, || nlp.objective(z))
}

fn eval_vector<'py, N: NlpEval + ?Sized>(
    py: Python<'py>,
    nlp: &N,
    z: &PyReadonlyArray1<'py, f64>,
    f: impl Fn(&N, &[f64]) -> crate::Result<Vec<f64>> + Send + Sync,
) -> PyResult<Arr<'py>> {
    let z = slice(z, "z")?;
    Ok(detach(py, || f(nlp, z))?.into_pyarray(py))
}

fn eval_hessian<'py, N: NlpEval + ?Sized>(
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

fn structure<'py>(py: Python<'py>, (rows, cols): (&[usize], &[usize])) -> (Idx<'py>, Idx<'py>) {
    let to_i64 = |v: &[usize]| v.iter().map(|&x| x as i64).collect::<Vec<i64>>().into_pyarray(py);
    (to_i64(rows), to_i64(cols))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<NlpCore>()?;
    m.add("MAX_HULL_NODES", crate::transcription::MAX_HULL_NODES)?;
    m.add_class::<LayoutPy>()?;
    m.add_class::<BlockPy>()?;
    Ok(())
}
