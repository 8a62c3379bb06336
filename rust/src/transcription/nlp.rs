//! The nonlinear program of one transcription: objective, constraints, sparse Jacobian and the
//! exact Hessian of the Lagrangian, evaluated without any per-node work in Python.
//!
//! Reference time `tau in [-1, 1]`, `s = tf`, `D = (2/s) D_tau`, `G = (s/2) G_tau`. Rows:
//! - `pmoc` (metric `G_tau`, `E = D_tau^T G_tau - B`): `(s/2) G_tau (L_q + u) + E L_v = 0`
//!   (docs/theory.md §4, eq. fopt; unchanged).
//! - `dae`: `D_tau L_v - (s/2)(L_q + u) = 0`, docs/theory.md's `D L_v - L_q - u = 0` scaled by `s/2`
//!   (same feasible set; with `gauss`/`lobatto`, `pmoc = -G_tau dae`).
//! - `galerkin` (docs/theory.md §7): `(s/2) A^T W L_q(Aq, ADq) + D_tau^T A^T W L_v(Aq, ADq)
//!   + (s/2) G_tau u - [l(1)^T L_v(end) - l(-1)^T L_v(start)] = 0`, `A` the interpolation
//!   matrix to `M` Gauss–Legendre points with weights `W`.
//! - `ode`: `D_tau q - (s/2) V = 0`, `D_tau V - (s/2) a(q, V, u, p) = 0`, docs/theory.md's rows scaled by
//!   `s/2`.
//! - Boundary: `l(-1) q = q0`, `l(-1) D_tau q = (s/2) v0`, `l(1) q = qf`, `l(1) D_tau q = (s/2) vf`
//!   (`ode`: `l V = v`), so every boundary row is linear in `(q, s)`.
//! - Design equalities `c . p = rhs`.
//! Cost `J = (s/2) sum_i w_i sum_a U_ia^2`, `w` the grid's quadrature weights.
//!
//! Segments (hp, docs/theory.md §7): `K` segments of `n` nodes each, segment `k` covering the fraction
//! `f_k` of `[0, tf]`; every row of a segment is the single-polynomial row with `s` replaced by
//! `f_k s`. Junction rows: continuity of `q`, and momentum matching
//! `L_v(end of k) - L_v(start of k+1) = 0` (`ode`: continuity of `V`). Jacobian and Hessian
//! blocks are per segment, so their size grows linearly in `K`.
//!
//! All collocation-type methods share one engine (docs/theory.md §5): rows are sums over *point sets*
//! of `Op_q F_q + Op_v F_v`, `F = (alpha(s) L_q, L_v)` evaluated at points whose `(q, X)` are
//! linear images `(R_q Q, R_x Q)` of the nodal values, plus `alpha(s) Op_u U`.

use std::sync::{Arc, Mutex, OnceLock};

use super::layout::{Block, DecisionLayout, Layout, NodeValues};
use super::local::{Collocation, OdeNode};
use crate::error::{check_finite, Result};
use crate::invalid;
use crate::linalg::Mat;
use crate::mechanics::chain::{Chain, Design};
use crate::quadrature;
use crate::recurrence::Legendre;
use crate::spectral::{Grid, GridKind, MetricKind};

/// The transcription (the option `method`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    Pmoc(MetricKind),
    Dae,
    Ode,
    /// De-aliased, exactly variational PMOC with `points` Gauss–Legendre points.
    Galerkin { points: usize },
}

impl Method {
    pub const NAMES: [&'static str; 4] = ["pmoc", "dae", "ode", "galerkin"];

    pub fn name(&self) -> &'static str {
        match self {
            Method::Pmoc(_) => "pmoc",
            Method::Dae => "dae",
            Method::Ode => "ode",
            Method::Galerkin { .. } => "galerkin",
        }
    }
}

/// Everything that defines one NLP.
#[derive(Clone, Debug)]
pub struct Spec {
    pub chain: Chain,
    pub design: Design,
    pub method: Method,
    pub grid: GridKind,
    pub n_nodes: usize,
    pub q0: Vec<f64>,
    pub v0: Vec<f64>,
    pub qf: Vec<f64>,
    pub vf: Vec<f64>,
    pub free_tf: bool,
    /// The final time when it is fixed (ignored when free).
    pub tf: f64,
    /// Linear equalities on the design lengths: `(coefficients, rhs)`.
    pub equalities: Vec<(Vec<f64>, f64)>,
    /// Segment bounds as fractions of `tf`: `[0, ..., 1]` (`[0, 1]` for one polynomial).
    pub segments: Vec<f64>,
    /// Cost weights `R_a >= 0`, one per actuated joint (empty: all 1):
    /// `J = integral sum_a R_a u_a^2 dt + time_weight * tf`.
    pub effort_weights: Vec<f64>,
    /// Weight of `tf` in the cost (`>= 0`; 0 for minimum effort).
    pub time_weight: f64,
}

/// A linear operator that is the identity, zero, or dense.
#[derive(Clone, Debug)]
enum Op {
    Identity,
    Zero,
    Dense(Mat),
}

impl Op {
    /// `op * x` for `x` an `(M x d)` matrix.
    fn apply(&self, x: &Mat, rows: usize) -> Mat {
        match self {
            Op::Identity => x.clone(),
            Op::Zero => Mat::zeros(rows, x.cols),
            Op::Dense(m) => m.matmul(x),
        }
    }
    /// `op^T * x`.
    fn apply_t(&self, x: &Mat, cols: usize) -> Mat {
        match self {
            Op::Identity => x.clone(),
            Op::Zero => Mat::zeros(cols, x.cols),
            Op::Dense(m) => m.matmul_tn(x),
        }
    }
    /// Adds `op * diag(dg)` (rows x M) into `out`.
    fn add_times_diag(&self, dg: &[f64], out: &mut Mat) {
        match self {
            Op::Identity => {
                for (m, &g) in dg.iter().enumerate() {
                    out.data[m * out.cols + m] += g;
                }
            }
            Op::Zero => {}
            Op::Dense(a) => {
                for i in 0..a.rows {
                    let (ar, or) = (a.row(i), &mut out.data[i * out.cols..(i + 1) * out.cols]);
                    for m in 0..dg.len() {
                        or[m] += ar[m] * dg[m];
                    }
                }
            }
        }
    }
    /// `op * x` for a vector.
    fn apply_vec(&self, x: &[f64], rows: usize) -> Vec<f64> {
        match self {
            Op::Identity => x.to_vec(),
            Op::Zero => vec![0.0; rows],
            Op::Dense(m) => m.matvec(x),
        }
    }
    /// `self * r` where `r` is `(M x N)` (`self` is `(rows x M)`); `Identity` means `r` itself.
    fn right(&self, left: &Mat) -> Mat {
        match self {
            Op::Identity => left.clone(),
            Op::Zero => Mat::zeros(left.rows, left.cols),
            Op::Dense(r) => left.matmul(r),
        }
    }
    /// `self^T * left` where `self` is `(M x N)`.
    fn left_t(&self, left: &Mat) -> Mat {
        match self {
            Op::Identity => left.clone(),
            Op::Zero => Mat::zeros(left.rows, left.cols),
            Op::Dense(r) => r.matmul_tn(left),
        }
    }
}

/// Points where `L` is evaluated: `q = R_q Q_seg`, `X = R_x Q_seg` on the nodes of one segment;
/// row block `r` (coordinate `k`: constraint `row_base + r d + k`) gets `Op_q F_q + Op_v F_v`
/// `+ alpha Op_u U_seg`.
#[derive(Clone, Debug)]
struct PointSet {
    n_pts: usize,
    seg: usize,
    /// Segment length as a fraction of `tf`.
    f: f64,
    rq: Op,
    rx: Mat,
    op_q: Op,
    op_v: Op,
    op_u: Op,
    row_base: usize,
    n_rows: usize,
}

/// Local data of one evaluation at `z`, shared by the constraint, Jacobian and Hessian calls.
#[derive(Debug)]
struct Local {
    z: Vec<f64>,
    /// Per point set: local variables `x` (n_pts x n_x) and values `F` (n_pts x 2d).
    sets: Vec<(Vec<f64>, Vec<f64>)>,
    /// Per point set `dF/dx` (n_pts x 2d x n_x), computed on the first Jacobian call at `z`
    /// (Ipopt evaluates the constraints several times per Jacobian).
    jac: OnceLock<Result<Vec<Vec<f64>>>>,
    /// ODE: per node `x`, `a`, `da/dx`.
    ode: Option<(Vec<f64>, Vec<f64>, Vec<f64>)>,
}

/// Accumulated Jacobian of one row block: per segment the `d x d` blocks (n_rows x n), and the
/// `s` and `p` columns (n_rows x d each).
struct RowGroup {
    row_base: usize,
    n_rows: usize,
    /// `(segment, blocks[k][l], op_u and f if the segment's U enters these rows)`.
    cols: Vec<(usize, Vec<Vec<Mat>>, Option<(Op, f64)>)>,
    s: Mat,
    p: Vec<Mat>,
}

/// One transcribed NLP.
pub struct Nlp {
    spec: Spec,
    layout: Layout,
    act: Vec<usize>,
    grid: Grid,
    dtau: Mat,
    /// Quadrature weights on `[-1, 1]` of one segment.
    w: Vec<f64>,
    /// Cost weight of every node: `f_seg w_i` (so `J = (s/2) sum_g wn_g |U_g|^2`).
    wn: Vec<f64>,
    /// Effort weights per actuated joint.
    r: Vec<f64>,
    /// Segment fractions `f_seg` and starts `b_seg` (fractions of `tf`).
    frac: Vec<f64>,
    l0: Vec<f64>,
    lf: Vec<f64>,
    l0d: Vec<f64>,
    lfd: Vec<f64>,
    sets: Vec<PointSet>,
    sign: f64,
    jac_rows: Vec<usize>,
    jac_cols: Vec<usize>,
    hess_rows: Vec<usize>,
    hess_cols: Vec<usize>,
    cache: Mutex<Option<Arc<Local>>>,
}

fn nonzeros(row: &[f64]) -> Vec<usize> {
    row.iter().enumerate().filter(|(_, x)| **x != 0.0).map(|(j, _)| j).collect()
}

impl Nlp {
    /// Checks the specification and builds the operators and the sparsity structures.
    pub fn new(spec: Spec) -> Result<Nlp> {
        let d = spec.chain.n_links();
        let n_p = spec.design.len();
        super::check_problem_data(
            d,
            [("q0", &spec.q0), ("v0", &spec.v0), ("qf", &spec.qf), ("vf", &spec.vf)],
            spec.free_tf,
            spec.tf,
            n_p,
            &spec.equalities,
        )?;
        let b = &spec.segments;
        check_finite("segment bounds", b)?;
        if b.len() < 2 || b[0] != 0.0 || b[b.len() - 1] != 1.0 || b.windows(2).any(|w| !(w[1] > w[0])) {
            return invalid!("segment bounds must ascend strictly from 0 to 1, got {b:?}");
        }
        let n_seg = b.len() - 1;
        let frac: Vec<f64> = b.windows(2).map(|w| w[1] - w[0]).collect();
        let n = spec.n_nodes;
        let min_nodes = 4;
        if n < min_nodes {
            return invalid!("n = {n} is too small: a transcription needs at least {min_nodes} nodes (4 boundary conditions per joint)");
        }
        // Dense per-segment operators and Jacobian/Hessian blocks: ~ K n^2 (3 d^2 + 8) values.
        let per = 3 * d * d + 8;
        crate::linalg::check_alloc(
            &format!("the NLP of n = {n} nodes x {n_seg} segment(s) ({d} joints)"),
            n.checked_mul(n).and_then(|x| x.checked_mul(n_seg)).and_then(|x| x.checked_mul(per)),
        )?;
        let grid = Grid::new(n, spec.grid)?;
        let dtau = grid.differentiation_matrix();
        let w = grid.quadrature_weights();
        let l0 = grid.evaluation_row(-1.0)?;
        let lf = grid.evaluation_row(1.0)?;
        let l0d = dtau.matvec_t(&l0);
        let lfd = dtau.matvec_t(&lf);
        let act: Vec<usize> = (0..d).filter(|&k| spec.chain.actuated()[k]).collect();
        let r: Vec<f64> = if spec.effort_weights.is_empty() { vec![1.0; act.len()] } else { spec.effort_weights.clone() };
        if r.len() != act.len() {
            return invalid!("effort_weights needs one weight per actuated joint ({}), got {}", act.len(), r.len());
        }
        if r.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
            return invalid!("effort_weights must be finite and >= 0, got {r:?}");
        }
        if !(spec.time_weight.is_finite() && spec.time_weight >= 0.0) {
            return invalid!("time_weight must be finite and >= 0, got {}", spec.time_weight);
        }
        let layout = Layout {
            n_nodes: n * n_seg,
            n_segments: n_seg,
            nodes_per_segment: n,
            n_links: d,
            n_act: act.len(),
            n_design: n_p,
            has_velocity: spec.method == Method::Ode,
            free_tf: spec.free_tf,
            n_eq: spec.equalities.len(),
        };
        let wn: Vec<f64> = frac.iter().flat_map(|&fk| w.iter().map(move |wi| wi * fk)).collect();
        // The segment operators of each method.
        let (seg_ops, sign): (Vec<(Op, Mat, Op, Op, Op, usize)>, f64) = match spec.method {
            Method::Pmoc(metric) => {
                let g = grid.metric(metric);
                let e = dtau.transpose().matmul(&g).axpby(1.0, &grid.boundary_matrix(), -1.0);
                (vec![(Op::Identity, dtau.clone(), Op::Dense(g.clone()), Op::Dense(e), Op::Dense(g), n)], 1.0)
            }
            Method::Dae => (vec![(Op::Identity, dtau.clone(), Op::Identity, Op::Dense(dtau.clone()), Op::Identity, n)], -1.0),
            Method::Ode => (vec![], 1.0),
            Method::Galerkin { points } => {
                if points < 1 {
                    return invalid!("quadrature_points = {points} must be >= 1");
                }
                let rule = quadrature::gauss(&Legendre, points)?;
                let a = grid.interpolation_matrix(&rule.nodes)?;
                let ad = a.matmul(&dtau);
                let mut atw = a.transpose();
                for i in 0..n {
                    for m in 0..points {
                        let x = atw.get(i, m) * rule.weights[m];
                        atw.set(i, m, x);
                    }
                }
                let dtatw = dtau.transpose().matmul(&atw);
                let ends = Mat::from_fn(2, n, |r, j| if r == 0 { l0[j] } else { lf[j] });
                let ends_d = ends.matmul(&dtau);
                let bnd = Mat::from_fn(n, 2, |i, r| if r == 0 { l0[i] } else { -lf[i] });
                (
                    vec![
                        (Op::Dense(a), ad, Op::Dense(atw), Op::Dense(dtatw), Op::Dense(grid.metric(MetricKind::Gauss)), points),
                        (Op::Dense(ends), ends_d, Op::Zero, Op::Dense(bnd), Op::Zero, 2),
                    ],
                    1.0,
                )
            }
        };
        let mut sets = Vec::new();
        for seg in 0..n_seg {
            for (rq, rx, op_q, op_v, op_u, n_pts) in &seg_ops {
                sets.push(PointSet {
                    n_pts: *n_pts,
                    seg,
                    f: frac[seg],
                    rq: rq.clone(),
                    rx: rx.clone(),
                    op_q: op_q.clone(),
                    op_v: op_v.clone(),
                    op_u: op_u.clone(),
                    row_base: seg * n * d,
                    n_rows: n,
                });
            }
        }
        if spec.method != Method::Ode {
            // Momentum matching at the junctions: L_v(end of seg j) - L_v(start of seg j+1) = 0.
            for j in 0..n_seg.saturating_sub(1) {
                let row_base = layout.junctions() + j * 2 * d + d;
                for (seg, lrow, sgn) in [(j, &lf, 1.0), (j + 1, &l0, -1.0)] {
                    let r = Mat::from_vec(1, n, lrow.clone());
                    sets.push(PointSet {
                        n_pts: 1,
                        seg,
                        f: frac[seg],
                        rx: r.matmul(&dtau),
                        rq: Op::Dense(r),
                        op_q: Op::Zero,
                        op_v: Op::Dense(Mat::from_vec(1, 1, vec![sgn])),
                        op_u: Op::Zero,
                        row_base,
                        n_rows: 1,
                    });
                }
            }
        }
        let mut nlp = Nlp {
            spec,
            layout,
            act,
            r,
            grid,
            dtau,
            w,
            wn,
            frac,
            l0,
            lf,
            l0d,
            lfd,
            sets,
            sign,
            jac_rows: vec![],
            jac_cols: vec![],
            hess_rows: vec![],
            hess_cols: vec![],
            cache: Mutex::new(None),
        };
        let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
        nlp.emit_jacobian(None, &mut r, &mut c, &mut v);
        nlp.jac_rows = r;
        nlp.jac_cols = c;
        let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
        nlp.emit_hessian(None, &mut r, &mut c, &mut v);
        nlp.hess_rows = r;
        nlp.hess_cols = c;
        Ok(nlp)
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }
    pub fn spec(&self) -> &Spec {
        &self.spec
    }
    pub fn grid(&self) -> &Grid {
        &self.grid
    }
    /// `D_tau` of one segment's grid (n x n).
    pub fn differentiation_matrix(&self) -> &Mat {
        &self.dtau
    }
    pub fn actuated_indices(&self) -> &[usize] {
        &self.act
    }
    /// Quadrature weights of the cost on `[-1, 1]` (one segment).
    pub fn cost_weights(&self) -> &[f64] {
        &self.w
    }
    /// Every node's time as a fraction of `tf`, segment by segment.
    pub fn node_fractions(&self) -> Vec<f64> {
        let b = &self.spec.segments;
        (0..self.layout.n_segments)
            .flat_map(|k| self.grid.nodes().iter().map(move |tau| b[k] + (b[k + 1] - b[k]) * (tau + 1.0) / 2.0))
            .collect()
    }
    /// Nodal velocities (N x d, node-major): `V` for `ode`, else `(2 / (f tf)) D_tau Q` per segment.
    pub fn velocities(&self, z: &[f64]) -> Result<Vec<f64>> {
        self.check_z(z)?;
        if self.layout.has_velocity {
            return Ok(z[self.layout.v()..self.layout.v() + self.layout.n_nodes * self.d()].to_vec());
        }
        self.q_derivative(z)
    }
    /// `(2 / (f tf)) D_tau Q` per segment (N x d): the derivative of the interpolant of `Q`.
    pub fn q_derivative(&self, z: &[f64]) -> Result<Vec<f64>> {
        self.check_z(z)?;
        let (d, n) = (self.d(), self.n());
        let s = self.s(z);
        let mut out = Vec::with_capacity(self.layout.n_nodes * d);
        for seg in 0..self.layout.n_segments {
            let q = self.seg_mat(z, 0, seg);
            out.extend(self.dtau.matmul(&q).scale(2.0 / (self.frac[seg] * s)).data);
        }
        debug_assert_eq!(out.len(), n * self.layout.n_segments * d);
        Ok(out)
    }
    /// The layout as data (see [`DecisionLayout`]).
    pub fn decision_layout(&self) -> DecisionLayout {
        let l = &self.layout;
        let times = self.node_fractions();
        let (nn, d) = (l.n_nodes, l.n_links);
        let mut blocks = vec![Block { name: "q", offset: l.q(), rows: nn, width: d, times: times.clone() }];
        if l.has_velocity {
            blocks.push(Block { name: "v", offset: l.v(), rows: nn, width: d, times: times.clone() });
        }
        blocks.push(Block { name: "u", offset: l.u(), rows: nn, width: l.n_act, times });
        DecisionLayout {
            method: self.spec.method.name(),
            grid: self.grid.kind().name(),
            blocks,
            tf: l.free_tf.then(|| l.tf()),
            p: l.p(),
            n_design: l.n_design,
            n_vars: l.n_vars(),
            n_links: d,
            n_act: l.n_act,
            n_segments: l.n_segments,
            nodes_per_segment: l.nodes_per_segment,
            segment_bounds: self.spec.segments.clone(),
            rows: vec![
                ("dynamics", 0, l.n_dynamics()),
                ("junctions", l.junctions(), l.boundary() - l.junctions()),
                ("boundary", l.boundary(), 4 * d),
                ("equalities", l.equalities(), l.n_eq),
            ],
            n_cons: l.n_cons(),
        }
    }
    /// The nodes' trajectory: times, `Q`, the velocities ([`Nlp::velocities`]) and `U`.
    pub fn node_values(&self, z: &[f64]) -> Result<NodeValues> {
        let l = &self.layout;
        let v = self.velocities(z)?;
        Ok(NodeValues {
            times: self.node_fractions(),
            q: z[l.q()..l.q() + l.n_nodes * l.n_links].to_vec(),
            v,
            u: z[l.u()..l.u() + l.n_nodes * l.n_act].to_vec(),
            segment_bounds: self.spec.segments.clone(),
        })
    }
    pub fn jacobian_structure(&self) -> (&[usize], &[usize]) {
        (&self.jac_rows, &self.jac_cols)
    }
    pub fn hessian_structure(&self) -> (&[usize], &[usize]) {
        (&self.hess_rows, &self.hess_cols)
    }

    fn d(&self) -> usize {
        self.layout.n_links
    }
    /// Nodes per segment.
    fn n(&self) -> usize {
        self.layout.nodes_per_segment
    }
    fn check_z(&self, z: &[f64]) -> Result<()> {
        if z.len() != self.layout.n_vars() {
            return invalid!("z has {} entries, expected {}", z.len(), self.layout.n_vars());
        }
        check_finite("z", z)
    }
    fn s(&self, z: &[f64]) -> f64 {
        if self.layout.free_tf {
            z[self.layout.tf()]
        } else {
            self.spec.tf
        }
    }
    fn p<'z>(&self, z: &'z [f64]) -> &'z [f64] {
        &z[self.layout.p()..self.layout.n_vars()]
    }
    /// One segment's block (`offset` = start of Q or V in z) as an n x d matrix.
    fn seg_mat(&self, z: &[f64], offset: usize, seg: usize) -> Mat {
        let (n, d) = (self.n(), self.d());
        let a = offset + seg * n * d;
        Mat::from_vec(n, d, z[a..a + n * d].to_vec())
    }
    /// One segment's generalized forces at every joint (n x d; zero on passive joints).
    fn u_seg(&self, z: &[f64], seg: usize) -> Mat {
        let n = self.n();
        let mut u = Mat::zeros(n, self.d());
        for i in 0..n {
            for (a, &k) in self.act.iter().enumerate() {
                u.set(i, k, z[self.layout.ui(seg * n + i, a)]);
            }
        }
        u
    }
    fn colloc(&self) -> Collocation<'_> {
        Collocation { chain: &self.spec.chain, links: self.spec.design.links(), sign: self.sign, free_tf: self.layout.free_tf }
    }
    fn ode_node(&self) -> OdeNode<'_> {
        OdeNode { chain: &self.spec.chain, links: self.spec.design.links(), act: &self.act }
    }
    fn seg_of(&self, node: usize) -> usize {
        node / self.n()
    }

    /// The `q` and `X` of a point set's points (`n_pts x d` each).
    fn set_points(&self, z: &[f64], set: &PointSet) -> (Mat, Mat) {
        let qm = self.seg_mat(z, 0, set.seg);
        (set.rq.apply(&qm, set.n_pts), set.rx.matmul(&qm))
    }

    /// `dF/dx` of every point set at `loc.z` (computed once per point).
    fn local_jac<'a>(&self, loc: &'a Local) -> Result<&'a Vec<Vec<f64>>> {
        let r = loc.jac.get_or_init(|| {
            let z = &loc.z;
            let (s, p) = (self.s(z), self.p(z));
            let col = self.colloc();
            let (d, nx) = (self.d(), col.n_x());
            self.sets
                .iter()
                .map(|set| {
                    let (qp, xp) = self.set_points(z, set);
                    let mut jac = vec![0.0; set.n_pts * 2 * d * nx];
                    col.jacobian_batch(&self.spec.design, &qp.data, &xp.data, s, set.f, p, &mut jac)?;
                    Ok(jac)
                })
                .collect()
        });
        r.as_ref().map_err(|e| e.clone())
    }

    /// The local data at `z`, from the cache when `z` is the last point evaluated.
    fn local(&self, z: &[f64]) -> Result<Arc<Local>> {
        if let Some(c) = self.cache.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            if c.z == z {
                return Ok(c.clone());
            }
        }
        self.check_z(z)?;
        let d = self.d();
        let s = self.s(z);
        if !(s > 0.0) {
            return invalid!("tf = {s} must be positive");
        }
        let p = self.p(z);
        let col = self.colloc();
        let nx = col.n_x();
        let mut sets = Vec::with_capacity(self.sets.len());
        for set in &self.sets {
            let (qp, xp) = self.set_points(z, set);
            let mut xs = vec![0.0; set.n_pts * nx];
            for m in 0..set.n_pts {
                let x = &mut xs[m * nx..(m + 1) * nx];
                x[..d].copy_from_slice(qp.row(m));
                x[d..2 * d].copy_from_slice(xp.row(m));
                if self.layout.free_tf {
                    x[2 * d] = s;
                }
                x[nx - p.len()..].copy_from_slice(p);
            }
            let mut f = vec![0.0; set.n_pts * 2 * d];
            col.values(&self.spec.design, &qp.data, &xp.data, s, set.f, p, &mut f)?;
            sets.push((xs, f));
        }
        let ode = if self.spec.method == Method::Ode {
            let node = self.ode_node();
            let nx = node.n_x();
            let nn = self.layout.n_nodes;
            let mut xs = vec![0.0; nn * nx];
            let mut a = vec![0.0; nn * d];
            let mut jac = vec![0.0; nn * d * nx];
            for g in 0..nn {
                let x = &mut xs[g * nx..(g + 1) * nx];
                for k in 0..d {
                    x[k] = z[self.layout.qi(g, k)];
                    x[d + k] = z[self.layout.vi(g, k)];
                }
                for a_ in 0..self.act.len() {
                    x[2 * d + a_] = z[self.layout.ui(g, a_)];
                }
                x[2 * d + self.act.len()..].copy_from_slice(p);
                node.jacobian(x, &mut a[g * d..(g + 1) * d], &mut jac[g * d * nx..(g + 1) * d * nx])?;
            }
            Some((xs, a, jac))
        } else {
            None
        };
        let local = Arc::new(Local { z: z.to_vec(), sets, jac: OnceLock::new(), ode });
        *self.cache.lock().unwrap_or_else(|e| e.into_inner()) = Some(local.clone());
        Ok(local)
    }

    /// `J = (s/2) sum_g wn_g sum_a R_a U_ga^2 + time_weight * s`.
    pub fn objective(&self, z: &[f64]) -> Result<f64> {
        self.check_z(z)?;
        let s = self.s(z);
        let mut j = 0.0;
        for g in 0..self.layout.n_nodes {
            for a in 0..self.act.len() {
                let u = z[self.layout.ui(g, a)];
                j += self.wn[g] * self.r[a] * u * u;
            }
        }
        Ok(0.5 * s * j + self.spec.time_weight * s)
    }

    pub fn gradient(&self, z: &[f64]) -> Result<Vec<f64>> {
        self.check_z(z)?;
        let s = self.s(z);
        let mut grad = vec![0.0; self.layout.n_vars()];
        let mut sum = 0.0;
        for g in 0..self.layout.n_nodes {
            for a in 0..self.act.len() {
                let k = self.layout.ui(g, a);
                grad[k] = s * self.wn[g] * self.r[a] * z[k];
                sum += self.wn[g] * self.r[a] * z[k] * z[k];
            }
        }
        if self.layout.free_tf {
            grad[self.layout.tf()] = 0.5 * sum + self.spec.time_weight;
        }
        Ok(grad)
    }

    pub fn constraints(&self, z: &[f64]) -> Result<Vec<f64>> {
        let loc = self.local(z)?;
        let l = &self.layout;
        let (d, n, nseg) = (self.d(), self.n(), l.n_segments);
        let s = self.s(z);
        let mut c = vec![0.0; l.n_cons()];
        if let Some((_, a, _)) = &loc.ode {
            let nn = l.n_nodes;
            for seg in 0..nseg {
                let (qm, vm) = (self.seg_mat(z, 0, seg), self.seg_mat(z, l.v(), seg));
                let (dq, dv) = (self.dtau.matmul(&qm), self.dtau.matmul(&vm));
                let h = 0.5 * s * self.frac[seg];
                for i in 0..n {
                    let g = seg * n + i;
                    for k in 0..d {
                        c[g * d + k] = dq.get(i, k) - h * vm.get(i, k);
                        c[nn * d + g * d + k] = dv.get(i, k) - h * a[g * d + k];
                    }
                }
            }
        } else {
            for (set, (_, f)) in self.sets.iter().zip(&loc.sets) {
                let m = set.n_pts;
                let fq = Mat::from_fn(m, d, |i, k| f[i * 2 * d + k]);
                let fv = Mat::from_fn(m, d, |i, k| f[i * 2 * d + d + k]);
                let alpha = self.sign * 0.5 * s * set.f;
                let r = set.op_q.apply(&fq, set.n_rows).axpby(1.0, &set.op_v.apply(&fv, set.n_rows), 1.0);
                let r = match set.op_u {
                    Op::Zero => r,
                    _ => r.axpby(1.0, &set.op_u.apply(&self.u_seg(z, set.seg), set.n_rows), alpha),
                };
                for (o, x) in c[set.row_base..set.row_base + set.n_rows * d].iter_mut().zip(&r.data) {
                    *o += x;
                }
            }
        }
        let col_k = |m: &Mat, k: usize| -> Vec<f64> { (0..n).map(|i| m.get(i, k)).collect() };
        // Junctions: continuity of q (and of V for ode; momentum rows come from the point sets).
        for j in 0..nseg - 1 {
            let (ql, qr) = (self.seg_mat(z, 0, j), self.seg_mat(z, 0, j + 1));
            let base = l.junctions() + j * 2 * d;
            for k in 0..d {
                c[base + k] = dot(&self.lf, &col_k(&ql, k)) - dot(&self.l0, &col_k(&qr, k));
                if l.has_velocity {
                    let (vl, vr) = (self.seg_mat(z, l.v(), j), self.seg_mat(z, l.v(), j + 1));
                    c[base + d + k] = dot(&self.lf, &col_k(&vl, k)) - dot(&self.l0, &col_k(&vr, k));
                }
            }
        }
        let b = l.boundary();
        let (q_first, q_last) = (self.seg_mat(z, 0, 0), self.seg_mat(z, 0, nseg - 1));
        let (f0, f1) = (self.frac[0], self.frac[nseg - 1]);
        for k in 0..d {
            let (q0k, qfk) = (col_k(&q_first, k), col_k(&q_last, k));
            let (v0, vf) = if l.has_velocity {
                let (v_first, v_last) = (self.seg_mat(z, l.v(), 0), self.seg_mat(z, l.v(), nseg - 1));
                (dot(&self.l0, &col_k(&v_first, k)) - self.spec.v0[k], dot(&self.lf, &col_k(&v_last, k)) - self.spec.vf[k])
            } else {
                (dot(&self.l0d, &q0k) - 0.5 * s * f0 * self.spec.v0[k], dot(&self.lfd, &qfk) - 0.5 * s * f1 * self.spec.vf[k])
            };
            c[b + k] = dot(&self.l0, &q0k) - self.spec.q0[k];
            c[b + d + k] = v0;
            c[b + 2 * d + k] = dot(&self.lf, &qfk) - self.spec.qf[k];
            c[b + 3 * d + k] = vf;
        }
        let p = self.p(z);
        for (e, (coef, rhs)) in self.spec.equalities.iter().enumerate() {
            c[l.equalities() + e] = dot(coef, p) - rhs;
        }
        Ok(c)
    }

    /// Jacobian values in the order of [`Nlp::jacobian_structure`].
    pub fn jacobian(&self, z: &[f64]) -> Result<Vec<f64>> {
        let loc = self.local(z)?;
        if self.spec.method != Method::Ode {
            self.local_jac(&loc)?;
        }
        let (mut r, mut c, mut v) = (vec![], vec![], Vec::with_capacity(self.jac_rows.len()));
        self.emit_jacobian(Some((z, &loc)), &mut r, &mut c, &mut v);
        Ok(v)
    }

    /// The row groups of the collocation sets, with (when `loc` is given) their dense blocks.
    fn row_groups(&self, jacs: Option<&Vec<Vec<f64>>>) -> Vec<RowGroup> {
        let (d, n) = (self.d(), self.n());
        let nx = self.colloc().n_x();
        let np = self.layout.n_design;
        let mut groups: Vec<RowGroup> = Vec::new();
        for (si, set) in self.sets.iter().enumerate() {
            let gi = match groups.iter().position(|g| g.row_base == set.row_base) {
                Some(i) => i,
                None => {
                    groups.push(RowGroup {
                        row_base: set.row_base,
                        n_rows: set.n_rows,
                        cols: vec![],
                        s: Mat::zeros(set.n_rows, d),
                        p: vec![Mat::zeros(set.n_rows, d); np],
                    });
                    groups.len() - 1
                }
            };
            let group = &mut groups[gi];
            let ci = match group.cols.iter().position(|c| c.0 == set.seg) {
                Some(i) => i,
                None => {
                    group.cols.push((set.seg, vec![vec![Mat::zeros(set.n_rows, n); d]; d], None));
                    group.cols.len() - 1
                }
            };
            if !matches!(set.op_u, Op::Zero) {
                group.cols[ci].2 = Some((set.op_u.clone(), set.f));
            }
            let Some(jacs) = jacs else { continue };
            let jac = &jacs[si];
            let m = set.n_pts;
            let dfdx = |pt: usize, row: usize, x: usize| jac[pt * 2 * d * nx + row * nx + x];
            for k in 0..d {
                for l in 0..d {
                    let a: Vec<f64> = (0..m).map(|pt| dfdx(pt, k, l)).collect();
                    let b: Vec<f64> = (0..m).map(|pt| dfdx(pt, k, d + l)).collect();
                    let c: Vec<f64> = (0..m).map(|pt| dfdx(pt, d + k, l)).collect();
                    let e: Vec<f64> = (0..m).map(|pt| dfdx(pt, d + k, d + l)).collect();
                    let mut p1 = Mat::zeros(set.n_rows, m);
                    set.op_q.add_times_diag(&a, &mut p1);
                    set.op_v.add_times_diag(&c, &mut p1);
                    let mut p2 = Mat::zeros(set.n_rows, m);
                    set.op_q.add_times_diag(&b, &mut p2);
                    set.op_v.add_times_diag(&e, &mut p2);
                    let blk = set.rq.right(&p1).axpby(1.0, &p2.matmul(&set.rx), 1.0);
                    let target = &mut group.cols[ci].1[k][l];
                    *target = target.axpby(1.0, &blk, 1.0);
                }
                let mut extra: Vec<(usize, &mut Mat)> = Vec::new();
                if self.layout.free_tf {
                    extra.push((2 * d, &mut group.s));
                }
                for (r, pc) in group.p.iter_mut().enumerate() {
                    extra.push((nx - np + r, pc));
                }
                for (x, target) in extra {
                    let gq: Vec<f64> = (0..m).map(|pt| dfdx(pt, k, x)).collect();
                    let gv: Vec<f64> = (0..m).map(|pt| dfdx(pt, d + k, x)).collect();
                    let col = set.op_q.apply_vec(&gq, set.n_rows);
                    let colv = set.op_v.apply_vec(&gv, set.n_rows);
                    for i in 0..set.n_rows {
                        let t = target.get(i, k) + col[i] + colv[i];
                        target.set(i, k, t);
                    }
                }
            }
        }
        groups
    }

    /// Walks the Jacobian in its fixed order; with `data = None` it emits the structure (values 0).
    fn emit_jacobian(&self, data: Option<(&[f64], &Local)>, rows: &mut Vec<usize>, cols: &mut Vec<usize>, vals: &mut Vec<f64>) {
        let l = &self.layout;
        let (d, n, np, nseg) = (self.d(), self.n(), l.n_design, l.n_segments);
        let s = data.map(|(z, _)| self.s(z)).unwrap_or(1.0);
        let mut push = |r: usize, c: usize, v: f64| {
            if data.is_none() {
                rows.push(r);
                cols.push(c);
            }
            vals.push(v);
        };
        let val = |f: &dyn Fn() -> f64| if data.is_some() { f() } else { 0.0 };
        if self.spec.method == Method::Ode {
            let node = self.ode_node();
            let nx = node.n_x();
            let na = self.act.len();
            let nn = l.n_nodes;
            let empty = Vec::new();
            let (z, a, jac) = match data {
                Some((z, loc)) => {
                    let (_, a, jac) = loc.ode.as_ref().expect("ode data");
                    (z, a, jac)
                }
                None => (&[][..], &empty, &empty),
            };
            for g in 0..nn {
                let (seg, i) = (self.seg_of(g), g % n);
                let h = 0.5 * s * self.frac[seg];
                for k in 0..d {
                    let row = g * d + k;
                    for j in 0..n {
                        push(row, l.qi(seg * n + j, k), val(&|| self.dtau.get(i, j)));
                    }
                    push(row, l.vi(g, k), -h);
                    if l.free_tf {
                        push(row, l.tf(), val(&|| -0.5 * self.frac[seg] * z[l.vi(g, k)]));
                    }
                }
            }
            for g in 0..nn {
                let (seg, i) = (self.seg_of(g), g % n);
                let h = 0.5 * s * self.frac[seg];
                for k in 0..d {
                    let row = nn * d + g * d + k;
                    let da = |x: usize| jac[g * d * nx + k * nx + x];
                    for m in 0..d {
                        push(row, l.qi(g, m), val(&|| -h * da(m)));
                    }
                    for m in 0..d {
                        if m == k {
                            for j in 0..n {
                                push(row, l.vi(seg * n + j, k), val(&|| self.dtau.get(i, j) - if j == i { h * da(d + k) } else { 0.0 }));
                            }
                        } else {
                            push(row, l.vi(g, m), val(&|| -h * da(d + m)));
                        }
                    }
                    for a_ in 0..na {
                        push(row, l.ui(g, a_), val(&|| -h * da(2 * d + a_)));
                    }
                    if l.free_tf {
                        push(row, l.tf(), val(&|| -0.5 * self.frac[seg] * a[g * d + k]));
                    }
                    for r in 0..np {
                        push(row, l.p() + r, val(&|| -h * da(2 * d + na + r)));
                    }
                }
            }
        } else {
            let jacs = match data {
                Some((_, loc)) => Some(self.local_jac(loc).expect("checked in jacobian()")),
                None => None,
            };
            let groups = self.row_groups(jacs);
            for group in &groups {
                for r in 0..group.n_rows {
                    for k in 0..d {
                        let row = group.row_base + r * d + k;
                        for (seg, blocks, op_u) in &group.cols {
                            for j in 0..n {
                                for m in 0..d {
                                    push(row, l.qi(seg * n + j, m), blocks[k][m].get(r, j));
                                }
                            }
                            let Some((op_u, f)) = op_u else { continue };
                            let alpha = self.sign * 0.5 * s * f;
                            for (a_, _) in self.act.iter().enumerate().filter(|(_, &ka)| ka == k) {
                                match op_u {
                                    Op::Identity => push(row, l.ui(seg * n + r, a_), alpha),
                                    Op::Dense(g) => {
                                        for j in 0..n {
                                            push(row, l.ui(seg * n + j, a_), alpha * g.get(r, j));
                                        }
                                    }
                                    Op::Zero => {}
                                }
                            }
                        }
                        if l.free_tf {
                            let v = val(&|| {
                                let z = data.unwrap().0;
                                let mut t = group.s.get(r, k);
                                for (seg, _, op_u) in &group.cols {
                                    if let Some((op_u, f)) = op_u {
                                        t += 0.5 * self.sign * f * op_u.apply(&self.u_seg(z, *seg), group.n_rows).get(r, k);
                                    }
                                }
                                t
                            });
                            push(row, l.tf(), v);
                        }
                        for pr in 0..np {
                            push(row, l.p() + pr, group.p[pr].get(r, k));
                        }
                    }
                }
            }
        }
        // Junctions: continuity of q (and V).
        let (nz0, nzf) = (nonzeros(&self.l0), nonzeros(&self.lf));
        for j in 0..nseg - 1 {
            let base = l.junctions() + j * 2 * d;
            for k in 0..d {
                for &i in &nzf {
                    push(base + k, l.qi(j * n + i, k), self.lf[i]);
                }
                for &i in &nz0 {
                    push(base + k, l.qi((j + 1) * n + i, k), -self.l0[i]);
                }
                if l.has_velocity {
                    for &i in &nzf {
                        push(base + d + k, l.vi(j * n + i, k), self.lf[i]);
                    }
                    for &i in &nz0 {
                        push(base + d + k, l.vi((j + 1) * n + i, k), -self.l0[i]);
                    }
                }
            }
        }
        let b = l.boundary();
        let (nz0d, nzfd) = (nonzeros(&self.l0d), nonzeros(&self.lfd));
        let (first, last) = (0, (nseg - 1) * n);
        for k in 0..d {
            for (r, lrow, nz, base) in [(b + k, &self.l0, &nz0, first), (b + 2 * d + k, &self.lf, &nzf, last)] {
                for &j in nz {
                    push(r, l.qi(base + j, k), lrow[j]);
                }
            }
            for (r, lrow, lrowd, nz, nzd, target, base, f) in [
                (b + d + k, &self.l0, &self.l0d, &nz0, &nz0d, self.spec.v0[k], first, self.frac[0]),
                (b + 3 * d + k, &self.lf, &self.lfd, &nzf, &nzfd, self.spec.vf[k], last, self.frac[nseg - 1]),
            ] {
                if l.has_velocity {
                    for &j in nz {
                        push(r, l.vi(base + j, k), lrow[j]);
                    }
                } else {
                    for &j in nzd {
                        push(r, l.qi(base + j, k), lrowd[j]);
                    }
                    if l.free_tf {
                        push(r, l.tf(), -0.5 * f * target);
                    }
                }
            }
        }
        for (e, (coef, _)) in self.spec.equalities.iter().enumerate() {
            for r in 0..np {
                push(l.equalities() + e, l.p() + r, coef[r]);
            }
        }
    }

    /// Hessian of `sigma J + lambda . c` (lower triangle) in the order of [`Nlp::hessian_structure`].
    pub fn hessian(&self, z: &[f64], sigma: f64, lambda: &[f64]) -> Result<Vec<f64>> {
        self.check_z(z)?;
        if lambda.len() != self.layout.n_cons() {
            return invalid!("lambda has {} entries, expected {}", lambda.len(), self.layout.n_cons());
        }
        check_finite("lambda", lambda)?;
        check_finite("obj_factor", &[sigma])?;
        let loc = self.local(z)?;
        let (mut r, mut c, mut v) = (vec![], vec![], Vec::with_capacity(self.hess_rows.len()));
        self.emit_hessian(Some((z, sigma, lambda, &loc)), &mut r, &mut c, &mut v);
        Ok(v)
    }

    /// The Hessian of the collocation rows, weighted by `lambda`: per segment the dense
    /// `(n d) x (n d)` block of `Q_seg`; the cross terms of every `Q` with the extra variables
    /// `e = [s (if free), p]` (`N d x n_e`); and the `n_e x n_e` block.
    fn colloc_hessian(&self, z: &[f64], lambda: &[f64], loc: &Local) -> (Vec<Mat>, Mat, Mat) {
        let (d, n) = (self.d(), self.n());
        let col = self.colloc();
        let nx = col.n_x();
        let ne = usize::from(self.layout.free_tf) + self.layout.n_design;
        let s = self.s(z);
        let nseg = self.layout.n_segments;
        let mut qq = vec![Mat::zeros(n * d, n * d); nseg];
        let mut qe = Mat::zeros(self.layout.n_nodes * d, ne);
        let mut ee = Mat::zeros(ne, ne);
        for (set, (xs, _)) in self.sets.iter().zip(&loc.sets) {
            let m = set.n_pts;
            let lam = Mat::from_vec(set.n_rows, d, lambda[set.row_base..set.row_base + set.n_rows * d].to_vec());
            let mu = set.op_q.apply_t(&lam, m);
            let nu = set.op_v.apply_t(&lam, m);
            let mut hl = vec![0.0; m * nx * nx];
            for pt in 0..m {
                col.hessian(&xs[pt * nx..(pt + 1) * nx], s, set.f, mu.row(pt), nu.row(pt), &mut hl[pt * nx * nx..(pt + 1) * nx * nx]);
            }
            let hx = |pt: usize, a: usize, b: usize| hl[pt * nx * nx + a * nx + b];
            let rq_dense = match &set.rq {
                Op::Dense(r) => Some(r),
                _ => None,
            };
            let block = &mut qq[set.seg];
            for k in 0..d {
                for l in 0..d {
                    // t1 = diag(H_qq) Rq + diag(H_qX) Rx ; t2 = diag(H_Xq) Rq + diag(H_XX) Rx
                    let mut t1 = Mat::zeros(m, n);
                    let mut t2 = Mat::zeros(m, n);
                    for pt in 0..m {
                        let (hqq, hqx, hxq, hxx) = (hx(pt, k, l), hx(pt, k, d + l), hx(pt, d + k, l), hx(pt, d + k, d + l));
                        let rx = set.rx.row(pt);
                        for (t, (hq, hxv)) in [(&mut t1, (hqq, hqx)), (&mut t2, (hxq, hxx))] {
                            let row = t.row_mut(pt);
                            match rq_dense {
                                Some(r) => {
                                    for j in 0..n {
                                        row[j] = hq * r.get(pt, j) + hxv * rx[j];
                                    }
                                }
                                None => {
                                    for j in 0..n {
                                        row[j] = hxv * rx[j];
                                    }
                                    row[pt] += hq;
                                }
                            }
                        }
                    }
                    let blk = set.rq.left_t(&t1).axpby(1.0, &set.rx.matmul_tn(&t2), 1.0);
                    for i in 0..n {
                        for j in 0..n {
                            block.data[(i * d + k) * n * d + j * d + l] += blk.get(i, j);
                        }
                    }
                }
                for e in 0..ne {
                    let xe = 2 * d + e;
                    let gq: Vec<f64> = (0..m).map(|pt| hx(pt, k, xe)).collect();
                    let gx: Vec<f64> = (0..m).map(|pt| hx(pt, d + k, xe)).collect();
                    let v1 = match &set.rq {
                        Op::Dense(r) => r.matvec_t(&gq),
                        _ => gq.clone(),
                    };
                    let v2 = set.rx.matvec_t(&gx);
                    for i in 0..n {
                        let a = (set.seg * n + i) * d + k;
                        let t = qe.get(a, e) + v1[i] + v2[i];
                        qe.set(a, e, t);
                    }
                }
            }
            for ea in 0..ne {
                for eb in 0..ne {
                    let t: f64 = (0..m).map(|pt| hx(pt, 2 * d + ea, 2 * d + eb)).sum();
                    let t = ee.get(ea, eb) + t;
                    ee.set(ea, eb, t);
                }
            }
        }
        (qq, qe, ee)
    }

    fn emit_hessian(&self, data: Option<(&[f64], f64, &[f64], &Local)>, rows: &mut Vec<usize>, cols: &mut Vec<usize>, vals: &mut Vec<f64>) {
        let l = &self.layout;
        let (d, n, np, na, nseg) = (self.d(), self.n(), l.n_design, self.act.len(), l.n_segments);
        let nn = l.n_nodes;
        let mut push = |r: usize, c: usize, v: f64| {
            debug_assert!(r >= c);
            if data.is_none() {
                rows.push(r);
                cols.push(c);
            }
            vals.push(v);
        };
        let (s, sigma) = data.map(|(z, sg, _, _)| (self.s(z), sg)).unwrap_or((1.0, 0.0));
        if self.spec.method == Method::Ode {
            let node = self.ode_node();
            let nx = node.n_x();
            let nl = 2 * d + na;
            let zidx = |g: usize, x: usize| {
                if x < d {
                    l.qi(g, x)
                } else if x < 2 * d {
                    l.vi(g, x - d)
                } else if x < 2 * d + na {
                    l.ui(g, x - 2 * d)
                } else {
                    l.p() + (x - nl)
                }
            };
            let mut hs: Vec<Vec<f64>> = Vec::new();
            if let Some((_, _, lambda, loc)) = data {
                let (xs, _, _) = loc.ode.as_ref().expect("ode data");
                hs = vec![vec![0.0; nx * nx]; nn];
                // One node's block: the Hessian of lambda . a(x) by hyper-dual sweeps through the
                // forward dynamics, ~10x a collocation node's cost; nodes are independent, so
                // they are spread over threads (each writes only its own blocks: deterministic).
                let block = |g: usize, hl: &mut Vec<f64>| {
                    let lam = &lambda[nn * d + g * d..nn * d + (g + 1) * d];
                    // An Err would mean a singular mass matrix where the Jacobian succeeded;
                    // never panic on it: Ipopt sees NaN and reports an invalid number.
                    if node.hessian(&xs[g * nx..(g + 1) * nx], lam, hl).is_err() {
                        hl.iter_mut().for_each(|x| *x = f64::NAN);
                    }
                };
                let threads = crate::linalg::threads_for(nn * nx * nx, 5000);
                if threads <= 1 {
                    for (g, hl) in hs.iter_mut().enumerate() {
                        block(g, hl);
                    }
                } else {
                    let chunk = nn.div_ceil(threads);
                    std::thread::scope(|scope| {
                        for (c, part) in hs.chunks_mut(chunk).enumerate() {
                            let block = &block;
                            scope.spawn(move || {
                                for (i, hl) in part.iter_mut().enumerate() {
                                    block(c * chunk + i, hl);
                                }
                            });
                        }
                    });
                }
            }
            let hv = |g: usize, a: usize, b: usize| if data.is_some() { hs[g][a * nx + b] } else { 0.0 };
            let hf = |g: usize| 0.5 * s * self.frac[self.seg_of(g)];
            for g in 0..nn {
                for a in 0..nl {
                    for b in 0..=a {
                        let mut v = -hf(g) * hv(g, a, b);
                        if a == b && a >= 2 * d {
                            v += sigma * s * self.wn[g] * self.r[a - 2 * d];
                        }
                        push(zidx(g, a), zidx(g, b), v);
                    }
                }
            }
            let (z, lambda, jac) = match data {
                Some((z, _, lambda, loc)) => (z, lambda, &loc.ode.as_ref().unwrap().2),
                None => (&[][..], &[][..], &Vec::new()),
            };
            if l.free_tf {
                for g in 0..nn {
                    let f = self.frac[self.seg_of(g)];
                    for x in 0..nl {
                        let v = if data.is_some() {
                            let mut t: f64 = (0..d).map(|k| -0.5 * f * lambda[nn * d + g * d + k] * jac[g * d * nx + k * nx + x]).sum();
                            if (d..2 * d).contains(&x) {
                                t -= 0.5 * f * lambda[g * d + (x - d)];
                            }
                            if x >= 2 * d {
                                t += sigma * self.wn[g] * self.r[x - 2 * d] * z[zidx(g, x)];
                            }
                            t
                        } else {
                            0.0
                        };
                        push(l.tf(), zidx(g, x), v);
                    }
                }
            }
            for r in 0..np {
                for g in 0..nn {
                    for x in 0..nl {
                        push(l.p() + r, zidx(g, x), -hf(g) * hv(g, nl + r, x));
                    }
                }
                if l.free_tf {
                    let v = if data.is_some() {
                        (0..nn)
                            .map(|g| {
                                let f = self.frac[self.seg_of(g)];
                                (0..d).map(|k| -0.5 * f * lambda[nn * d + g * d + k] * jac[g * d * nx + k * nx + nl + r]).sum::<f64>()
                            })
                            .sum()
                    } else {
                        0.0
                    };
                    push(l.p() + r, l.tf(), v);
                }
                for t in 0..=r {
                    let v: f64 = (0..nn).map(|g| -hf(g) * hv(g, nl + r, nl + t)).sum();
                    push(l.p() + r, l.p() + t, v);
                }
            }
        } else {
            let free = usize::from(l.free_tf);
            let ne = free + np;
            let hes = data.map(|(z, _, lambda, loc)| self.colloc_hessian(z, lambda, loc));
            // Q blocks per segment (lower triangle).
            for seg in 0..nseg {
                for a in 0..n * d {
                    for b in 0..=a {
                        let v = hes.as_ref().map(|h| h.0[seg].get(a, b)).unwrap_or(0.0);
                        push(seg * n * d + a, seg * n * d + b, v);
                    }
                }
            }
            for g in 0..nn {
                for a_ in 0..na {
                    push(l.ui(g, a_), l.ui(g, a_), sigma * s * self.wn[g] * self.r[a_]);
                }
            }
            // U-s: d/ds of alpha(s) Op_u U, and the cost.
            let mu_u: Option<Mat> = data.map(|(z, _, lambda, _)| {
                let mut m = Mat::zeros(nn, na);
                for set in self.sets.iter().filter(|s| !matches!(s.op_u, Op::Zero)) {
                    let lam = Mat::from_vec(set.n_rows, d, lambda[set.row_base..set.row_base + set.n_rows * d].to_vec());
                    let mu = set.op_u.apply_t(&lam, n);
                    for i in 0..n {
                        let g = set.seg * n + i;
                        for (a_, &k) in self.act.iter().enumerate() {
                            let t = m.get(g, a_) + 0.5 * self.sign * set.f * mu.get(i, k);
                            m.set(g, a_, t);
                        }
                    }
                }
                for g in 0..nn {
                    for a_ in 0..na {
                        let t = m.get(g, a_) + sigma * self.wn[g] * self.r[a_] * z[l.ui(g, a_)];
                        m.set(g, a_, t);
                    }
                }
                m
            });
            for e in 0..ne {
                let ze = if e < free { l.tf() } else { l.p() + (e - free) };
                for a in 0..nn * d {
                    push(ze, a, hes.as_ref().map(|h| h.1.get(a, e)).unwrap_or(0.0));
                }
                if e < free {
                    for g in 0..nn {
                        for a_ in 0..na {
                            push(l.tf(), l.ui(g, a_), mu_u.as_ref().map(|m| m.get(g, a_)).unwrap_or(0.0));
                        }
                    }
                }
                for e2 in 0..=e {
                    let ze2 = if e2 < free { l.tf() } else { l.p() + (e2 - free) };
                    push(ze, ze2, hes.as_ref().map(|h| h.2.get(e, e2)).unwrap_or(0.0));
                }
            }
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    crate::linalg::dot(a, b)
}
