//! The nonlinear program of one transcription: objective, constraints, sparse Jacobian and the
//! exact Hessian of the Lagrangian, evaluated without any per-node work in Python.
//!
//! Reference time `tau in [-1, 1]`, `s = tf`, `D = (2/s) D_tau`, `G = (s/2) G_tau`. Rows:
//! - `pmoc` (metric `G_tau`, `E = D_tau^T G_tau - B`): `(s/2) G_tau (L_q + u) + E L_v = 0`
//!   (MATH.md §4, eq. fopt; unchanged).
//! - `dae`: `D_tau L_v - (s/2)(L_q + u) = 0`, MATH.md's `D L_v - L_q - u = 0` scaled by `s/2`
//!   (same feasible set; with `gauss`/`lobatto`, `pmoc = -G_tau dae`).
//! - `galerkin` (MATH.md §7): `(s/2) A^T W L_q(Aq, ADq) + D_tau^T A^T W L_v(Aq, ADq)
//!   + (s/2) G_tau u - [l(1)^T L_v(end) - l(-1)^T L_v(start)] = 0`, `A` the interpolation
//!   matrix to `M` Gauss–Legendre points with weights `W`.
//! - `ode`: `D_tau q - (s/2) V = 0`, `D_tau V - (s/2) a(q, V, u, p) = 0`, MATH.md's rows scaled by
//!   `s/2`.
//! - Boundary: `l(-1) q = q0`, `l(-1) D_tau q = (s/2) v0`, `l(1) q = qf`, `l(1) D_tau q = (s/2) vf`
//!   (`ode`: `l V = v`), so every boundary row is linear in `(q, s)`.
//! - Design equalities `c . p = rhs`.
//! Cost `J = (s/2) sum_i w_i sum_a U_ia^2`, `w` the grid's quadrature weights.
//!
//! All collocation-type methods share one engine (MATH.md §5): rows are sums over *point sets*
//! of `Op_q F_q + Op_v F_v`, `F = (alpha(s) L_q, L_v)` evaluated at points whose `(q, X)` are
//! linear images `(R_q Q, R_x Q)` of the nodal values, plus `alpha(s) Op_u U`.

use std::sync::{Arc, Mutex};

use super::layout::Layout;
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
            Op::Dense(m) => m.transpose().matmul(x),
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
            Op::Dense(r) => r.transpose().matmul(left),
        }
    }
}

/// Points where `L` is evaluated: `q = R_q Q`, `X = R_x Q`; rows get `Op_q F_q + Op_v F_v`.
#[derive(Clone, Debug)]
struct PointSet {
    n_pts: usize,
    rq: Op,
    rx: Mat,
    op_q: Op,
    op_v: Op,
}

/// Local data of one evaluation at `z`, shared by the constraint and Jacobian calls.
#[derive(Debug)]
struct Local {
    z: Vec<f64>,
    /// Per point set: local variables `x` (n_pts x n_x), values `F` (n_pts x 2d), `dF/dx`.
    sets: Vec<(Vec<f64>, Vec<f64>, Vec<f64>)>,
    /// ODE: per node `x`, `a`, `da/dx`.
    ode: Option<(Vec<f64>, Vec<f64>, Vec<f64>)>,
}

/// One transcribed NLP.
pub struct Nlp {
    spec: Spec,
    layout: Layout,
    act: Vec<usize>,
    grid: Grid,
    dtau: Mat,
    /// Cost weights on `[-1, 1]` (the grid's quadrature weights).
    w: Vec<f64>,
    l0: Vec<f64>,
    lf: Vec<f64>,
    l0d: Vec<f64>,
    lfd: Vec<f64>,
    sets: Vec<PointSet>,
    op_u: Op,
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
        for (name, v) in [("q0", &spec.q0), ("v0", &spec.v0), ("qf", &spec.qf), ("vf", &spec.vf)] {
            if v.len() != d {
                return invalid!("{name} has {} entries, expected {d} (one per joint)", v.len());
            }
            check_finite(name, v)?;
        }
        if !spec.free_tf && !(spec.tf.is_finite() && spec.tf > 0.0) {
            return invalid!("fixed tf must be finite and positive, got {}", spec.tf);
        }
        let n_p = spec.design.len();
        for (c, rhs) in &spec.equalities {
            if c.len() != n_p {
                return invalid!("design equality has {} coefficients, expected {n_p}", c.len());
            }
            check_finite("design equality", c)?;
            check_finite("design equality rhs", &[*rhs])?;
        }
        let n = spec.n_nodes;
        let min_nodes = 4;
        if n < min_nodes {
            return invalid!("n = {n} is too small: a transcription needs at least {min_nodes} nodes (4 boundary conditions per joint)");
        }
        let grid = Grid::new(n, spec.grid)?;
        let dtau = grid.differentiation_matrix();
        let w = grid.quadrature_weights();
        let l0 = grid.evaluation_row(-1.0)?;
        let lf = grid.evaluation_row(1.0)?;
        let l0d = dtau.matvec_t(&l0);
        let lfd = dtau.matvec_t(&lf);
        let act: Vec<usize> = (0..d).filter(|&k| spec.chain.actuated()[k]).collect();
        let colloc = |op_q: Op, op_v: Op| PointSet { n_pts: n, rq: Op::Identity, rx: dtau.clone(), op_q, op_v };
        let (sets, op_u, sign) = match spec.method {
            Method::Pmoc(metric) => {
                let g = grid.metric(metric);
                let e = dtau.transpose().matmul(&g).axpby(1.0, &grid.boundary_matrix(), -1.0);
                (vec![colloc(Op::Dense(g.clone()), Op::Dense(e))], Op::Dense(g), 1.0)
            }
            Method::Dae => (vec![colloc(Op::Identity, Op::Dense(dtau.clone()))], Op::Identity, -1.0),
            Method::Ode => (vec![], Op::Zero, 1.0),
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
                let interior = PointSet { n_pts: points, rq: Op::Dense(a), rx: ad, op_q: Op::Dense(atw), op_v: Op::Dense(dtatw) };
                let ends = Mat::from_fn(2, n, |r, j| if r == 0 { l0[j] } else { lf[j] });
                let ends_d = ends.matmul(&dtau);
                let bnd = Mat::from_fn(n, 2, |i, r| if r == 0 { l0[i] } else { -lf[i] });
                let boundary = PointSet { n_pts: 2, rq: Op::Dense(ends), rx: ends_d, op_q: Op::Zero, op_v: Op::Dense(bnd) };
                (vec![interior, boundary], Op::Dense(grid.metric(MetricKind::Gauss)), 1.0)
            }
        };
        let layout = Layout {
            n_nodes: n,
            n_links: d,
            n_act: act.len(),
            n_design: n_p,
            has_velocity: spec.method == Method::Ode,
            free_tf: spec.free_tf,
            n_eq: spec.equalities.len(),
        };
        let mut nlp = Nlp {
            spec,
            layout,
            act,
            grid,
            dtau,
            w,
            l0,
            lf,
            l0d,
            lfd,
            sets,
            op_u,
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
    /// `D_tau` of the grid (N x N).
    pub fn differentiation_matrix(&self) -> &Mat {
        &self.dtau
    }
    pub fn actuated_indices(&self) -> &[usize] {
        &self.act
    }
    /// Quadrature weights of the cost on `[-1, 1]`.
    pub fn cost_weights(&self) -> &[f64] {
        &self.w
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
    fn n(&self) -> usize {
        self.layout.n_nodes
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
    fn q_mat(&self, z: &[f64]) -> Mat {
        Mat::from_vec(self.n(), self.d(), z[..self.n() * self.d()].to_vec())
    }
    fn v_mat(&self, z: &[f64]) -> Mat {
        let v0 = self.layout.v();
        Mat::from_vec(self.n(), self.d(), z[v0..v0 + self.n() * self.d()].to_vec())
    }
    /// Generalized forces at every joint (N x d; zero on passive joints).
    fn u_full(&self, z: &[f64]) -> Mat {
        let mut u = Mat::zeros(self.n(), self.d());
        for i in 0..self.n() {
            for (a, &k) in self.act.iter().enumerate() {
                u.set(i, k, z[self.layout.ui(i, a)]);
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

    /// The local data at `z`, from the cache when `z` is the last point evaluated.
    fn local(&self, z: &[f64]) -> Result<Arc<Local>> {
        if let Some(c) = self.cache.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            if c.z == z {
                return Ok(c.clone());
            }
        }
        self.check_z(z)?;
        let (d, n) = (self.d(), self.n());
        let s = self.s(z);
        if !(s > 0.0) {
            return invalid!("tf = {s} must be positive");
        }
        let p = self.p(z);
        let qm = self.q_mat(z);
        let mut sets = Vec::with_capacity(self.sets.len());
        let col = self.colloc();
        let nx = col.n_x();
        for set in &self.sets {
            let qp = set.rq.apply(&qm, set.n_pts);
            let xp = set.rx.matmul(&qm);
            let mut xs = vec![0.0; set.n_pts * nx];
            let mut f = vec![0.0; set.n_pts * 2 * d];
            let mut jac = vec![0.0; set.n_pts * 2 * d * nx];
            for m in 0..set.n_pts {
                let x = &mut xs[m * nx..(m + 1) * nx];
                x[..d].copy_from_slice(qp.row(m));
                x[d..2 * d].copy_from_slice(xp.row(m));
                if self.layout.free_tf {
                    x[2 * d] = s;
                }
                x[nx - p.len()..].copy_from_slice(p);
                col.jacobian(x, s, &mut f[m * 2 * d..(m + 1) * 2 * d], &mut jac[m * 2 * d * nx..(m + 1) * 2 * d * nx]);
            }
            sets.push((xs, f, jac));
        }
        let ode = if self.spec.method == Method::Ode {
            let node = self.ode_node();
            let nx = node.n_x();
            let vm = self.v_mat(z);
            let mut xs = vec![0.0; n * nx];
            let mut a = vec![0.0; n * d];
            let mut jac = vec![0.0; n * d * nx];
            for i in 0..n {
                let x = &mut xs[i * nx..(i + 1) * nx];
                x[..d].copy_from_slice(qm.row(i));
                x[d..2 * d].copy_from_slice(vm.row(i));
                for a_ in 0..self.act.len() {
                    x[2 * d + a_] = z[self.layout.ui(i, a_)];
                }
                x[2 * d + self.act.len()..].copy_from_slice(p);
                node.jacobian(x, &mut a[i * d..(i + 1) * d], &mut jac[i * d * nx..(i + 1) * d * nx])?;
            }
            Some((xs, a, jac))
        } else {
            None
        };
        let local = Arc::new(Local { z: z.to_vec(), sets, ode });
        *self.cache.lock().unwrap_or_else(|e| e.into_inner()) = Some(local.clone());
        Ok(local)
    }

    /// `J = (s/2) sum_i w_i sum_a U_ia^2`.
    pub fn objective(&self, z: &[f64]) -> Result<f64> {
        self.check_z(z)?;
        let s = self.s(z);
        let mut j = 0.0;
        for i in 0..self.n() {
            for a in 0..self.act.len() {
                let u = z[self.layout.ui(i, a)];
                j += self.w[i] * u * u;
            }
        }
        Ok(0.5 * s * j)
    }

    pub fn gradient(&self, z: &[f64]) -> Result<Vec<f64>> {
        self.check_z(z)?;
        let s = self.s(z);
        let mut g = vec![0.0; self.layout.n_vars()];
        let mut sum = 0.0;
        for i in 0..self.n() {
            for a in 0..self.act.len() {
                let k = self.layout.ui(i, a);
                g[k] = s * self.w[i] * z[k];
                sum += self.w[i] * z[k] * z[k];
            }
        }
        if self.layout.free_tf {
            g[self.layout.tf()] = 0.5 * sum;
        }
        Ok(g)
    }

    pub fn constraints(&self, z: &[f64]) -> Result<Vec<f64>> {
        let loc = self.local(z)?;
        let (d, n) = (self.d(), self.n());
        let s = self.s(z);
        let mut c = vec![0.0; self.layout.n_cons()];
        let qm = self.q_mat(z);
        if let Some((_, a, _)) = &loc.ode {
            let vm = self.v_mat(z);
            let dq = self.dtau.matmul(&qm);
            let dv = self.dtau.matmul(&vm);
            for i in 0..n {
                for k in 0..d {
                    c[i * d + k] = dq.get(i, k) - 0.5 * s * vm.get(i, k);
                    c[n * d + i * d + k] = dv.get(i, k) - 0.5 * s * a[i * d + k];
                }
            }
        } else {
            let alpha = self.sign * 0.5 * s;
            let mut r = self.op_u.apply(&self.u_full(z), n).scale(alpha);
            for (set, (_, f, _)) in self.sets.iter().zip(&loc.sets) {
                let m = set.n_pts;
                let fq = Mat::from_fn(m, d, |i, k| f[i * 2 * d + k]);
                let fv = Mat::from_fn(m, d, |i, k| f[i * 2 * d + d + k]);
                r = r.axpby(1.0, &set.op_q.apply(&fq, n), 1.0).axpby(1.0, &set.op_v.apply(&fv, n), 1.0);
            }
            c[..n * d].copy_from_slice(&r.data);
        }
        let b = self.layout.boundary();
        let vel = if self.layout.has_velocity { self.v_mat(z) } else { Mat::zeros(0, 0) };
        for k in 0..d {
            let qk: Vec<f64> = (0..n).map(|i| qm.get(i, k)).collect();
            let (v0, vf) = if self.layout.has_velocity {
                let vk: Vec<f64> = (0..n).map(|i| vel.get(i, k)).collect();
                (dot(&self.l0, &vk) - self.spec.v0[k], dot(&self.lf, &vk) - self.spec.vf[k])
            } else {
                (dot(&self.l0d, &qk) - 0.5 * s * self.spec.v0[k], dot(&self.lfd, &qk) - 0.5 * s * self.spec.vf[k])
            };
            c[b + k] = dot(&self.l0, &qk) - self.spec.q0[k];
            c[b + d + k] = v0;
            c[b + 2 * d + k] = dot(&self.lf, &qk) - self.spec.qf[k];
            c[b + 3 * d + k] = vf;
        }
        let p = self.p(z);
        for (e, (coef, rhs)) in self.spec.equalities.iter().enumerate() {
            c[self.layout.equalities() + e] = dot(coef, p) - rhs;
        }
        Ok(c)
    }

    /// Jacobian values in the order of [`Nlp::jacobian_structure`].
    pub fn jacobian(&self, z: &[f64]) -> Result<Vec<f64>> {
        let loc = self.local(z)?;
        let (mut r, mut c, mut v) = (vec![], vec![], Vec::with_capacity(self.jac_rows.len()));
        self.emit_jacobian(Some((z, &loc)), &mut r, &mut c, &mut v);
        Ok(v)
    }

    /// The dense blocks of the collocation rows: `blocks[k][l]` (N x N) = d rows_k / d Q_l,
    /// the `s` column (N x d) and the `p` columns (per design parameter, N x d).
    fn colloc_blocks(&self, loc: &Local) -> (Vec<Vec<Mat>>, Mat, Vec<Mat>) {
        let (d, n) = (self.d(), self.n());
        let nx = self.colloc().n_x();
        let np = self.layout.n_design;
        let mut blocks = vec![vec![Mat::zeros(n, n); d]; d];
        let mut scol = Mat::zeros(n, d);
        let mut pcols = vec![Mat::zeros(n, d); np];
        for (set, (_, _, jac)) in self.sets.iter().zip(&loc.sets) {
            let m = set.n_pts;
            let dfdx = |pt: usize, row: usize, x: usize| jac[pt * 2 * d * nx + row * nx + x];
            for k in 0..d {
                for l in 0..d {
                    let a: Vec<f64> = (0..m).map(|pt| dfdx(pt, k, l)).collect();
                    let b: Vec<f64> = (0..m).map(|pt| dfdx(pt, k, d + l)).collect();
                    let c: Vec<f64> = (0..m).map(|pt| dfdx(pt, d + k, l)).collect();
                    let e: Vec<f64> = (0..m).map(|pt| dfdx(pt, d + k, d + l)).collect();
                    let mut p1 = Mat::zeros(n, m);
                    set.op_q.add_times_diag(&a, &mut p1);
                    set.op_v.add_times_diag(&c, &mut p1);
                    let mut p2 = Mat::zeros(n, m);
                    set.op_q.add_times_diag(&b, &mut p2);
                    set.op_v.add_times_diag(&e, &mut p2);
                    let blk = set.rq.right(&p1).axpby(1.0, &p2.matmul(&set.rx), 1.0);
                    blocks[k][l] = blocks[k][l].axpby(1.0, &blk, 1.0);
                }
                let mut cols: Vec<(usize, &mut Mat)> = Vec::new();
                if self.layout.free_tf {
                    cols.push((2 * d, &mut scol));
                }
                for (r, pc) in pcols.iter_mut().enumerate() {
                    cols.push((nx - np + r, pc));
                }
                for (x, target) in cols {
                    let gq: Vec<f64> = (0..m).map(|pt| dfdx(pt, k, x)).collect();
                    let gv: Vec<f64> = (0..m).map(|pt| dfdx(pt, d + k, x)).collect();
                    let col = set.op_q.apply_vec(&gq, n);
                    let colv = set.op_v.apply_vec(&gv, n);
                    for i in 0..n {
                        let t = target.get(i, k) + col[i] + colv[i];
                        target.set(i, k, t);
                    }
                }
            }
        }
        (blocks, scol, pcols)
    }

    /// Walks the Jacobian in its fixed order; with `data = None` it emits the structure (values 0).
    fn emit_jacobian(&self, data: Option<(&[f64], &Local)>, rows: &mut Vec<usize>, cols: &mut Vec<usize>, vals: &mut Vec<f64>) {
        let l = &self.layout;
        let (d, n, np) = (self.d(), self.n(), l.n_design);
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
            let zero = Vec::new();
            let (z, a, jac) = match data {
                Some((z, loc)) => {
                    let (_, a, jac) = loc.ode.as_ref().expect("ode data");
                    (z, a, jac)
                }
                None => (&zero[..], &zero, &zero),
            };
            for i in 0..n {
                for k in 0..d {
                    let row = i * d + k;
                    for j in 0..n {
                        push(row, l.qi(j, k), val(&|| self.dtau.get(i, j)));
                    }
                    push(row, l.vi(i, k), -0.5 * s);
                    if l.free_tf {
                        push(row, l.tf(), val(&|| -0.5 * z[l.vi(i, k)]));
                    }
                }
            }
            for i in 0..n {
                for k in 0..d {
                    let row = n * d + i * d + k;
                    let da = |x: usize| jac[i * d * nx + k * nx + x];
                    for m in 0..d {
                        push(row, l.qi(i, m), val(&|| -0.5 * s * da(m)));
                    }
                    for m in 0..d {
                        if m == k {
                            for j in 0..n {
                                push(row, l.vi(j, k), val(&|| self.dtau.get(i, j) - if j == i { 0.5 * s * da(d + k) } else { 0.0 }));
                            }
                        } else {
                            push(row, l.vi(i, m), val(&|| -0.5 * s * da(d + m)));
                        }
                    }
                    for a_ in 0..na {
                        push(row, l.ui(i, a_), val(&|| -0.5 * s * da(2 * d + a_)));
                    }
                    if l.free_tf {
                        push(row, l.tf(), val(&|| -0.5 * a[i * d + k]));
                    }
                    for r in 0..np {
                        push(row, l.p() + r, val(&|| -0.5 * s * da(2 * d + na + r)));
                    }
                }
            }
        } else {
            let blocks = data.map(|(_, loc)| self.colloc_blocks(loc));
            let alpha = self.sign * 0.5 * s;
            let u = data.map(|(z, _)| self.u_full(z));
            let ou = data.map(|_| self.op_u.apply(u.as_ref().unwrap(), n));
            for i in 0..n {
                for k in 0..d {
                    let row = i * d + k;
                    for j in 0..n {
                        for m in 0..d {
                            push(row, l.qi(j, m), val(&|| blocks.as_ref().unwrap().0[k][m].get(i, j)));
                        }
                    }
                    for (a_, _) in self.act.iter().enumerate().filter(|(_, &ka)| ka == k) {
                        match &self.op_u {
                            Op::Identity => push(row, l.ui(i, a_), alpha),
                            Op::Dense(g) => {
                                for j in 0..n {
                                    push(row, l.ui(j, a_), alpha * g.get(i, j));
                                }
                            }
                            Op::Zero => {}
                        }
                    }
                    if l.free_tf {
                        push(row, l.tf(), val(&|| blocks.as_ref().unwrap().1.get(i, k) + 0.5 * self.sign * ou.as_ref().unwrap().get(i, k)));
                    }
                    for r in 0..np {
                        push(row, l.p() + r, val(&|| blocks.as_ref().unwrap().2[r].get(i, k)));
                    }
                }
            }
        }
        let b = l.boundary();
        let (nz0, nzf) = (nonzeros(&self.l0), nonzeros(&self.lf));
        let (nz0d, nzfd) = (nonzeros(&self.l0d), nonzeros(&self.lfd));
        for k in 0..d {
            for (r, lrow, nz) in [(b + k, &self.l0, &nz0), (b + 2 * d + k, &self.lf, &nzf)] {
                for &j in nz {
                    push(r, l.qi(j, k), lrow[j]);
                }
            }
            for (r, lrow, lrowd, nz, nzd, target) in [
                (b + d + k, &self.l0, &self.l0d, &nz0, &nz0d, self.spec.v0[k]),
                (b + 3 * d + k, &self.lf, &self.lfd, &nzf, &nzfd, self.spec.vf[k]),
            ] {
                if l.has_velocity {
                    for &j in nz {
                        push(r, l.vi(j, k), lrow[j]);
                    }
                } else {
                    for &j in nzd {
                        push(r, l.qi(j, k), lrowd[j]);
                    }
                    if l.free_tf {
                        push(r, l.tf(), -0.5 * target);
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

    /// The dense symmetric Hessian of the collocation rows over the core variables
    /// `[Q (N d), s (if free), p]`, weighted by `lambda`.
    fn colloc_core_hessian(&self, z: &[f64], lambda: &[f64], loc: &Local) -> Mat {
        let (d, n) = (self.d(), self.n());
        let col = self.colloc();
        let nx = col.n_x();
        let np = self.layout.n_design;
        let free = usize::from(self.layout.free_tf);
        let nc = n * d + free + np;
        let s = self.s(z);
        let mut h = Mat::zeros(nc, nc);
        let lam = Mat::from_vec(n, d, lambda[..n * d].to_vec());
        // Extra (non-Q) local variables and where they go in the core.
        let extra: Vec<(usize, usize)> = (0..free + np).map(|e| (2 * d + e, n * d + e)).collect();
        for (set, (xs, _, _)) in self.sets.iter().zip(&loc.sets) {
            let m = set.n_pts;
            let mu = set.op_q.apply_t(&lam, m);
            let nu = set.op_v.apply_t(&lam, m);
            let mut hl = vec![0.0; m * nx * nx];
            for pt in 0..m {
                col.hessian(&xs[pt * nx..(pt + 1) * nx], s, mu.row(pt), nu.row(pt), &mut hl[pt * nx * nx..(pt + 1) * nx * nx]);
            }
            let hx = |pt: usize, a: usize, b: usize| hl[pt * nx * nx + a * nx + b];
            let rq_dense = match &set.rq {
                Op::Dense(r) => Some(r),
                _ => None,
            };
            for k in 0..d {
                for l in 0..d {
                    // t1 = diag(H_qq) Rq + diag(H_qX) Rx ; t2 = diag(H_Xq) Rq + diag(H_XX) Rx
                    let mut t1 = Mat::zeros(m, n);
                    let mut t2 = Mat::zeros(m, n);
                    for pt in 0..m {
                        let (hqq, hqx, hxq, hxx) = (hx(pt, k, l), hx(pt, k, d + l), hx(pt, d + k, l), hx(pt, d + k, d + l));
                        let rx = set.rx.row(pt);
                        let r1 = t1.row_mut(pt);
                        match rq_dense {
                            Some(r) => {
                                for j in 0..n {
                                    r1[j] = hqq * r.get(pt, j) + hqx * rx[j];
                                }
                            }
                            None => {
                                for j in 0..n {
                                    r1[j] = hqx * rx[j];
                                }
                                r1[pt] += hqq;
                            }
                        }
                        let r2 = t2.row_mut(pt);
                        match rq_dense {
                            Some(r) => {
                                for j in 0..n {
                                    r2[j] = hxq * r.get(pt, j) + hxx * rx[j];
                                }
                            }
                            None => {
                                for j in 0..n {
                                    r2[j] = hxx * rx[j];
                                }
                                r2[pt] += hxq;
                            }
                        }
                    }
                    let blk = set.rq.left_t(&t1).axpby(1.0, &set.rx.transpose().matmul(&t2), 1.0);
                    for i in 0..n {
                        for j in 0..n {
                            let (a, b) = (i * d + k, j * d + l);
                            h.data[a * nc + b] += blk.get(i, j);
                        }
                    }
                }
                // Q_k against the extra variables.
                for &(xe, ce) in &extra {
                    let gq: Vec<f64> = (0..m).map(|pt| hx(pt, k, xe)).collect();
                    let gx: Vec<f64> = (0..m).map(|pt| hx(pt, d + k, xe)).collect();
                    let v1 = match &set.rq {
                        Op::Dense(r) => r.matvec_t(&gq),
                        _ => gq.clone(),
                    };
                    let v2 = set.rx.matvec_t(&gx);
                    for i in 0..n {
                        let a = i * d + k;
                        let t = v1[i] + v2[i];
                        h.data[a * nc + ce] += t;
                        h.data[ce * nc + a] += t;
                    }
                }
            }
            for &(xa, ca) in &extra {
                for &(xb, cb) in &extra {
                    let t: f64 = (0..m).map(|pt| hx(pt, xa, xb)).sum();
                    h.data[ca * nc + cb] += t;
                }
            }
        }
        h
    }

    fn emit_hessian(&self, data: Option<(&[f64], f64, &[f64], &Local)>, rows: &mut Vec<usize>, cols: &mut Vec<usize>, vals: &mut Vec<f64>) {
        let l = &self.layout;
        let (d, n, np, na) = (self.d(), self.n(), l.n_design, self.act.len());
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
            let zidx = |i: usize, x: usize| {
                if x < d {
                    l.qi(i, x)
                } else if x < 2 * d {
                    l.vi(i, x - d)
                } else if x < 2 * d + na {
                    l.ui(i, x - 2 * d)
                } else {
                    l.p() + (x - nl)
                }
            };
            // Per node: -(s/2) Hess(lambda_dyn . a), and the cost on U.
            let mut hs: Vec<Vec<f64>> = Vec::new();
            if let Some((_, _, lambda, loc)) = data {
                let (xs, _, _) = loc.ode.as_ref().expect("ode data");
                for i in 0..n {
                    let mut hl = vec![0.0; nx * nx];
                    let lam = &lambda[n * d + i * d..n * d + (i + 1) * d];
                    // An Err here would mean a singular mass matrix at a point where the
                    // Jacobian already succeeded; it cannot happen, but never panic on it.
                    if node.hessian(&xs[i * nx..(i + 1) * nx], lam, &mut hl).is_err() {
                        hl.iter_mut().for_each(|x| *x = f64::NAN);
                    }
                    hs.push(hl);
                }
            }
            let hv = |i: usize, a: usize, b: usize| if data.is_some() { hs[i][a * nx + b] } else { 0.0 };
            for i in 0..n {
                for a in 0..nl {
                    for b in 0..=a {
                        let mut v = -0.5 * s * hv(i, a, b);
                        if a == b && a >= 2 * d {
                            v += sigma * s * self.w[i];
                        }
                        push(zidx(i, a), zidx(i, b), v);
                    }
                }
            }
            // The s row: -1/2 grad(lambda . a), -1/2 lambda_kin on V, cost sigma w U.
            if l.free_tf {
                let (z, lambda, jac) = match data {
                    Some((z, _, lambda, loc)) => (z, lambda, &loc.ode.as_ref().unwrap().2),
                    None => (&[][..], &[][..], &Vec::new()),
                };
                for i in 0..n {
                    for x in 0..nl {
                        let v = if data.is_some() {
                            let mut t: f64 = (0..d).map(|k| -0.5 * lambda[n * d + i * d + k] * jac[i * d * nx + k * nx + x]).sum();
                            if (d..2 * d).contains(&x) {
                                t -= 0.5 * lambda[i * d + (x - d)];
                            }
                            if x >= 2 * d {
                                t += sigma * self.w[i] * z[zidx(i, x)];
                            }
                            t
                        } else {
                            0.0
                        };
                        push(l.tf(), zidx(i, x), v);
                    }
                }
            }
            // The p rows.
            for r in 0..np {
                for i in 0..n {
                    for x in 0..nl {
                        push(l.p() + r, zidx(i, x), -0.5 * s * hv(i, nl + r, x));
                    }
                }
                if l.free_tf {
                    let v = match data {
                        Some((_, _, lambda, loc)) => {
                            let jac = &loc.ode.as_ref().unwrap().2;
                            (0..n).map(|i| (0..d).map(|k| -0.5 * lambda[n * d + i * d + k] * jac[i * d * nx + k * nx + nl + r]).sum::<f64>()).sum()
                        }
                        None => 0.0,
                    };
                    push(l.p() + r, l.tf(), v);
                }
                for t in 0..=r {
                    let v: f64 = (0..n).map(|i| -0.5 * s * hv(i, nl + r, nl + t)).sum();
                    push(l.p() + r, l.p() + t, v);
                }
            }
        } else {
            let free = usize::from(l.free_tf);
            let nc = n * d + free + np;
            let core = data.map(|(z, _, lambda, loc)| self.colloc_core_hessian(z, lambda, loc));
            let zc = |c: usize| if c < n * d { c } else if c < n * d + free { l.tf() } else { l.p() + (c - n * d - free) };
            let hc = |a: usize, b: usize| core.as_ref().map(|h| h.get(a, b)).unwrap_or(0.0);
            // Core rows that come before U in z: Q.
            for a in 0..n * d {
                for b in 0..=a {
                    push(zc(a), zc(b), hc(a, b));
                }
            }
            // U: the cost's diagonal.
            for i in 0..n {
                for a_ in 0..na {
                    push(l.ui(i, a_), l.ui(i, a_), sigma * s * self.w[i]);
                }
            }
            // Core rows after U: s and p, against Q, U and each other.
            let mu_u = data.map(|(z, _, lambda, _)| {
                let lam = Mat::from_vec(n, d, lambda[..n * d].to_vec());
                (self.op_u.apply_t(&lam, n), z)
            });
            for a in n * d..nc {
                for b in 0..n * d {
                    push(zc(a), zc(b), hc(a, b));
                }
                if l.free_tf && a == n * d {
                    for i in 0..n {
                        for (a_, &k) in self.act.iter().enumerate() {
                            let v = match &mu_u {
                                Some((mu, z)) => 0.5 * self.sign * mu.get(i, k) + sigma * self.w[i] * z[l.ui(i, a_)],
                                None => 0.0,
                            };
                            push(l.tf(), l.ui(i, a_), v);
                        }
                    }
                }
                for b in n * d..=a {
                    push(zc(a), zc(b), hc(a, b));
                }
            }
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    crate::linalg::dot(a, b)
}
