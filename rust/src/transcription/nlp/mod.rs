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
//!
//! Cost `J = (s/2) sum_i w_i sum_a R_a U_ia^2 + time_weight * s`, `w` the grid's quadrature weights.
//!
//! Damping (docs/theory.md §4 "Damping"): a damped chain's force `-B v` enters every weak form
//! where `u` does, `alpha(s) Op_u (u - B v)` with the nodal velocity `v = (2/(f s)) D_tau Q`
//! (`pmoc`, `dae`, `galerkin`), i.e. the extra term `-sign Op_u D_tau Q B`: linear in `Q`,
//! independent of `s` (the factors `s/2` and `2/s` cancel), so it adds constant `Q` entries to
//! the Jacobian (inside the dense blocks already there) and nothing to the Hessian. `ode` gets it
//! through the forward dynamics `a(q, V, u)`.
//!
//! Segments (hp, docs/theory.md §7): `K` segments of `n` nodes each, segment `k` covering the fraction
//! `f_k` of `[0, tf]`; every row of a segment is the single-polynomial row with `s` replaced by
//! `f_k s`. Junction rows: continuity of `q`, and momentum matching
//! `L_v(end of k) - L_v(start of k+1) = 0` (`ode`: continuity of `V`). Jacobian and Hessian
//! blocks are per segment, so their size grows linearly in `K`.
//!
//! Moving segment boundaries (`Spec::phases` non-empty; docs/theory.md §7): segment `k` belongs
//! to phase `phase(k)` (`phases[0] = 0`, each next entry the previous one or one more) and phase
//! `p` has a time-scale unknown `S_p > 0` in `z` (after `tf`, before `p`: [`Layout::scale`]).
//! Segment `k` lasts `f_k S_{phase(k)}` and **every row of segment `k` is the row above with `s`
//! replaced by `S_{phase(k)}`** (the dynamics rows of its point sets or `ode` nodes, its side of a
//! momentum junction, and the boundary velocity rows: first / last segment). The Collocation
//! kernel then always carries `s` among its local variables (its `free_tf` flag), and the
//! Jacobian/Hessian entries that go to the `tf` column for fixed boundaries go to the segment's
//! phase column. Cost: `J = sum_g (S_{phase(seg(g))}/2) wn_g sum_a R_a U_ga^2 + time_weight * T`,
//! and one extra row after the design equalities, `durations`: `sum_k f_k S_{phase(k)} - T = 0`,
//! `T` the `tf` unknown when free, else `spec.tf` (so `tf` enters only this row and the cost's
//! time term). With every `S_p = tf` the NLP is the fixed-boundary one. No row depends on two
//! phase scales jointly (a momentum junction between two phases is a sum of one-side terms), so
//! the Hessian has no `(S_p, S_q)` entry for `p != q`, and `(Q, S_p)`, `(U, S_p)` entries only for
//! the segments of phase `p`.
//!
//! All collocation-type methods share one engine (docs/theory.md §5): rows are sums over *point sets*
//! of `Op_q F_q + Op_v F_v`, `F = (alpha(s) L_q, L_v)` evaluated at points whose `(q, X)` are
//! linear images `(R_q Q, R_x Q)` of the nodal values, plus `alpha(s) Op_u U`.

use std::sync::{Arc, Mutex, OnceLock};

use super::layout::{Block, DecisionLayout, Layout, NodeValues};
use super::weak_form::WeakForm;

mod blocks;
mod cache;
mod hessian;
mod jacobian;
mod ode;
mod ode_condensed;
mod operators;
mod rows;

pub use blocks::{HullBound, PathConstraint, PathKind, Sampled, SoftGoal, MAX_HULL_NODES};
use blocks::Hull;
use cache::Local;
use operators::{Op, PointSet};
use super::local::{Collocation, OdeNode};
use super::ode_kernel::chunked;
use crate::error::{check_finite, Error, Result};
use crate::invalid;
use crate::linalg::Mat;
use crate::mechanics::chain::{Chain, Design};
use crate::spectral::{Grid, GridKind, MetricKind};

/// The transcription (the option `method`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    Pmoc(MetricKind),
    Dae,
    /// `ode` with the nodal velocities `V` as unknowns (and kinematic rows `D_tau Q = h V`).
    Ode,
    /// `ode` with the velocities eliminated, `V = D_tau Q / h` (`ode_condensed`): the same
    /// feasible set and optimum on a third fewer unknowns.
    OdeCondensed,
    /// De-aliased, exactly variational PMOC with `points` Gauss–Legendre points.
    Galerkin { points: usize },
}

impl Method {
    /// Whether the rows are the forward dynamics at the nodes (either `ode`).
    pub fn is_ode(&self) -> bool {
        matches!(self, Method::Ode | Method::OdeCondensed)
    }

    pub const NAMES: [&'static str; 4] = ["pmoc", "dae", "ode", "galerkin"];

    pub fn name(&self) -> &'static str {
        match self {
            Method::Pmoc(_) => "pmoc",
            Method::Dae => "dae",
            Method::Ode | Method::OdeCondensed => "ode",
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
    /// Segment bounds as fractions of `tf`: `[0, ..., 1]` (`[0, 1]` for one polynomial); with
    /// `phases`, the nominal fractions `f_k` (the bounds at `S_p = tf`).
    pub segments: Vec<f64>,
    /// Cost weights `R_a >= 0`, one per actuated joint (empty: all 1):
    /// `J = integral sum_a R_a u_a^2 dt + time_weight * tf`.
    pub effort_weights: Vec<f64>,
    /// Weight of `tf` in the cost (`>= 0`; 0 for minimum effort).
    pub time_weight: f64,
    /// The phase of every segment when the segment boundaries move (empty: they are the fixed
    /// fractions `segments` of `tf`). One entry per segment, `phases[0] = 0`, each next entry
    /// equal to the previous one or one more; phase `p` gets a time scale unknown `S_p` and
    /// segment `k` lasts `f_k S_{phases[k]}` (see the module doc).
    pub phases: Vec<usize>,
    /// Path constraints on link end points, imposed at every node (rows after `durations`).
    pub path: Vec<PathConstraint>,
    /// Box bounds kept between the nodes by Bernstein hull rows (after the path rows).
    pub hull: Vec<HullBound>,
    /// Soft final values: a penalty in the cost instead of a hard goal (no rows of its own).
    pub soft_goal: Vec<SoftGoal>,
    /// Weights `rho_a >= 0` of a force-rate penalty, one per actuated joint (empty: none): the
    /// cost gains `sum_a rho_a sum_k int_{segment k} (du_a/dt)^2 dt`, each segment on its own (no
    /// term across a junction). A regularization for singular arcs (docs/theory.md §7).
    pub rate_weights: Vec<f64>,
}

/// One transcribed NLP.
pub struct Nlp {
    spec: Spec,
    layout: Layout,
    act: Vec<usize>,
    grid: Grid,
    dtau: Mat,
    /// `D_tau^2` (the condensed `ode`'s rows).
    dtau2: Mat,
    /// Quadrature weights on `[-1, 1]` of one segment.
    w: Vec<f64>,
    /// Cost weight of every node: `f_seg w_i` (so `J = (s/2) sum_g wn_g |U_g|^2`).
    wn: Vec<f64>,
    /// Effort weights per actuated joint.
    r: Vec<f64>,
    /// Force-rate weights per actuated joint (empty: no rate penalty) and the segment's exact
    /// stiffness `K_ij = int_{-1}^{1} l_i'(tau) l_j'(tau) dtau` (n x n; empty without the penalty).
    rho: Vec<f64>,
    stiffness: Mat,
    /// Segment fractions `f_seg` (of `tf`).
    frac: Vec<f64>,
    /// The phase of every segment (empty: the boundaries are fixed).
    phase: Vec<usize>,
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
    /// The hull rows' Bernstein data (None without hull bounds).
    hull: Option<Hull>,
    /// Number of Hessian entries of the transcription's own walk, and where each term of the
    /// blocks' walk ([`Nlp::emit_block_hessian`]) is added.
    n_core_hess: usize,
    block_hess_pos: Vec<usize>,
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
        let ph = &spec.phases;
        if !ph.is_empty() {
            if ph.len() != n_seg {
                return invalid!("phases needs one entry per segment ({n_seg}), got {} ({ph:?})", ph.len());
            }
            if ph[0] != 0 {
                return invalid!("phases must start at 0, got phases[0] = {} ({ph:?})", ph[0]);
            }
            if let Some(k) = (1..n_seg).find(|&k| ph[k] != ph[k - 1] && ph[k] != ph[k - 1] + 1) {
                return invalid!(
                    "phases must be contiguous runs 0, 1, 2, ... (each entry the previous one or one more), got phases[{k}] = {} after {} ({ph:?})",
                    ph[k],
                    ph[k - 1]
                );
            }
        }
        let n_phases = ph.last().map(|&x| x + 1).unwrap_or(0);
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
        let rho: Vec<f64> = spec.rate_weights.clone();
        if !rho.is_empty() && rho.len() != act.len() {
            return invalid!("rate_weights needs one weight per actuated joint ({}), got {}", act.len(), rho.len());
        }
        if rho.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
            return invalid!("rate_weights must be finite and >= 0, got {rho:?}");
        }
        let rho = if rho.iter().any(|&x| x > 0.0) { rho } else { vec![] };
        let stiffness = if rho.is_empty() { Mat::zeros(0, 0) } else { segment_stiffness(&grid, &dtau)? };
        if !(spec.time_weight.is_finite() && spec.time_weight >= 0.0) {
            return invalid!("time_weight must be finite and >= 0, got {}", spec.time_weight);
        }
        let mut layout = Layout {
            n_nodes: n * n_seg,
            n_segments: n_seg,
            nodes_per_segment: n,
            n_links: d,
            n_act: act.len(),
            n_design: n_p,
            has_velocity: spec.method == Method::Ode,
            free_tf: spec.free_tf,
            n_eq: spec.equalities.len(),
            n_phases,
            n_path: 0,
            n_hull: 0,
        };
        let (n_path, hull, n_hull) = Nlp::check_blocks(&spec, &grid, &layout)?;
        layout.n_path = n_path;
        layout.n_hull = n_hull;
        let wn: Vec<f64> = frac.iter().flat_map(|&fk| w.iter().map(move |wi| wi * fk)).collect();
        // The segment operators of each method.
        // Per point set of a segment: (R_q, R_x, Op_q, Op_v, Op_u, number of points).
        type SetOps = (Op, Mat, Op, Op, Op, usize);
        let (seg_ops, sign): (Vec<SetOps>, f64) = match spec.method {
            Method::Pmoc(metric) => {
                // E = D_tau^T G_tau - B: the weak form's Op_v with the boundary term.
                let wf = WeakForm::metric(&grid, metric);
                let e = wf.op_v.axpby(1.0, &grid.boundary_matrix(), -1.0);
                (vec![(Op::Identity, wf.px, Op::Dense(wf.op_q.clone()), Op::Dense(e), Op::Dense(wf.op_q), n)], 1.0)
            }
            Method::Dae => (vec![(Op::Identity, dtau.clone(), Op::Identity, Op::Dense(dtau.clone()), Op::Identity, n)], -1.0),
            Method::Ode | Method::OdeCondensed => (vec![], 1.0),
            Method::Galerkin { points } => {
                let wf = WeakForm::galerkin(&grid, points)?;
                let (a, ad, atw, dtatw) = (wf.pq.expect("galerkin points"), wf.px, wf.op_q, wf.op_v);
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
        let damped = spec.chain.is_damped();
        let mut sets = Vec::new();
        for seg in 0..n_seg {
            for (rq, rx, op_q, op_v, op_u, n_pts) in &seg_ops {
                let damp = match op_u {
                    Op::Zero => None,
                    _ if !damped => None,
                    Op::Identity => Some(dtau.clone()),
                    Op::Dense(g) => Some(g.matmul(&dtau)),
                };
                sets.push(PointSet {
                    damp,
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
        if !spec.method.is_ode() {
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
                        damp: None,
                        row_base,
                        n_rows: 1,
                    });
                }
            }
        }
        let phase = spec.phases.clone();
        let mut nlp = Nlp {
            spec,
            layout,
            act,
            r,
            rho,
            stiffness,
            grid,
            dtau2: dtau.matmul(&dtau),
            dtau,
            w,
            wn,
            phase,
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
            hull,
            n_core_hess: 0,
            block_hess_pos: vec![],
            cache: Mutex::new(None),
        };
        let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
        nlp.emit_jacobian(None, &mut r, &mut c, &mut v);
        nlp.jac_rows = r;
        nlp.jac_cols = c;
        let (mut r, mut c, mut v) = (vec![], vec![], vec![]);
        nlp.emit_hessian(None, &mut r, &mut c, &mut v);
        nlp.n_core_hess = r.len();
        let (pos, extra_r, extra_c) = nlp.extra_hessian_slots(&r, &c);
        r.extend(extra_r);
        c.extend(extra_c);
        nlp.block_hess_pos = pos;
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
    /// Every node's time as a fraction of `tf`, segment by segment (the nominal fractions
    /// `segments` when the boundaries move).
    pub fn node_fractions(&self) -> Vec<f64> {
        self.fractions_in(&self.spec.segments)
    }
    /// Every node's time as a fraction, for the segment bounds `b`.
    fn fractions_in(&self, b: &[f64]) -> Vec<f64> {
        (0..self.layout.n_segments)
            .flat_map(|k| self.grid.nodes().iter().map(move |tau| b[k] + (b[k + 1] - b[k]) * (tau + 1.0) / 2.0))
            .collect()
    }
    /// The segment bounds at `z` as fractions of the total `T_z = sum_k f_k S_{phase(k)}` (the
    /// nominal `segments` when the boundaries are fixed).
    pub fn segment_bounds(&self, z: &[f64]) -> Result<Vec<f64>> {
        self.check_z(z)?;
        if !self.moving() {
            return Ok(self.spec.segments.clone());
        }
        self.check_scales(z)?;
        let nseg = self.layout.n_segments;
        let mut b = vec![0.0; nseg + 1];
        for k in 0..nseg {
            b[k + 1] = b[k] + self.frac[k] * self.seg_s(z, k);
        }
        let total = b[nseg];
        for x in b.iter_mut() {
            *x /= total;
        }
        b[nseg] = 1.0;
        Ok(b)
    }
    /// Nodal velocities (N x d, node-major): `V` for `ode`, else `(2 / (f tf)) D_tau Q` per segment
    /// (`f S_p` for `f tf` when the boundaries move).
    pub fn velocities(&self, z: &[f64]) -> Result<Vec<f64>> {
        self.check_z(z)?;
        if self.layout.has_velocity {
            return Ok(z[self.layout.v()..self.layout.v() + self.layout.n_nodes * self.d()].to_vec());
        }
        self.q_derivative(z)
    }
    /// `(2 / (f tf)) D_tau Q` per segment (N x d): the derivative of the interpolant of `Q`
    /// (`tf` replaced by the segment's phase scale `S_p` when the boundaries move).
    pub fn q_derivative(&self, z: &[f64]) -> Result<Vec<f64>> {
        self.check_z(z)?;
        self.check_scales(z)?;
        let (d, n) = (self.d(), self.n());
        let mut out = Vec::with_capacity(self.layout.n_nodes * d);
        for seg in 0..self.layout.n_segments {
            let q = self.seg_mat(z, 0, seg);
            out.extend(self.dtau.matmul(&q).scale(2.0 / (self.frac[seg] * self.seg_s(z, seg))).data);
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
            scale: self.moving().then(|| l.scale()),
            n_phases: l.n_phases,
            phases: self.phase.clone(),
            p: l.p(),
            n_design: l.n_design,
            n_vars: l.n_vars(),
            n_links: d,
            n_act: l.n_act,
            n_segments: l.n_segments,
            nodes_per_segment: l.nodes_per_segment,
            segment_bounds: self.spec.segments.clone(),
            rows: {
                let mut rows = vec![
                    ("dynamics", 0, l.n_dynamics()),
                    ("junctions", l.junctions(), l.boundary() - l.junctions()),
                    ("boundary", l.boundary(), 4 * d),
                    ("equalities", l.equalities(), l.n_eq),
                ];
                if self.moving() {
                    rows.push(("durations", l.durations(), 1));
                }
                rows.push(("path", l.path(), l.n_path));
                rows.push(("hull", l.hull(), l.n_hull));
                rows
            },
            n_cons: l.n_cons(),
            hull_segments: self.hull_segments(),
        }
    }
    /// The nodes' trajectory: times, `Q`, the velocities ([`Nlp::velocities`]) and `U`. When the
    /// boundaries move, the times and the segment bounds are the actual ones at `z`, as
    /// fractions of `T_z = sum_k f_k S_{phase(k)}` ([`Nlp::segment_bounds`]).
    pub fn node_values(&self, z: &[f64]) -> Result<NodeValues> {
        let l = &self.layout;
        let bounds = self.segment_bounds(z)?;
        let v = self.velocities(z)?;
        Ok(NodeValues {
            times: self.fractions_in(&bounds),
            q: z[l.q()..l.q() + l.n_nodes * l.n_links].to_vec(),
            v,
            u: z[l.u()..l.u() + l.n_nodes * l.n_act].to_vec(),
            segment_bounds: bounds,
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
    /// `tf`: the unknown when free, else the constant.
    fn s(&self, z: &[f64]) -> f64 {
        if self.layout.free_tf {
            z[self.layout.tf()]
        } else {
            self.spec.tf
        }
    }
    /// Whether the segment boundaries move (phase time scales among the unknowns).
    fn moving(&self) -> bool {
        self.layout.n_phases > 0
    }
    /// The `s` of segment `seg`'s rows: its phase scale `S_{phase(seg)}` when the boundaries
    /// move, else `tf`.
    fn seg_s(&self, z: &[f64], seg: usize) -> f64 {
        if self.moving() {
            z[self.layout.scale() + self.phase[seg]]
        } else {
            self.s(z)
        }
    }
    /// The column of `z` that is segment `seg`'s `s` (None: a constant, fixed `tf`).
    fn s_col(&self, seg: usize) -> Option<usize> {
        if self.moving() {
            Some(self.layout.scale() + self.phase[seg])
        } else {
            self.layout.free_tf.then(|| self.layout.tf())
        }
    }
    /// The columns of the segments' `s` unknowns ("slots"): `S_0 .. S_{P-1}` when the boundaries
    /// move, `[tf]` when `tf` is free, else none; segment `seg` uses slot [`Nlp::slot_of`].
    fn s_slots(&self) -> Vec<usize> {
        if self.moving() {
            (0..self.layout.n_phases).map(|p| self.layout.scale() + p).collect()
        } else if self.layout.free_tf {
            vec![self.layout.tf()]
        } else {
            vec![]
        }
    }
    fn slot_of(&self, seg: usize) -> usize {
        if self.moving() {
            self.phase[seg]
        } else {
            0
        }
    }
    /// Rejects a `z` with some phase scale `S_p <= 0` (nothing to check when the boundaries are fixed).
    fn check_scales(&self, z: &[f64]) -> Result<()> {
        for p in 0..self.layout.n_phases {
            let sp = z[self.layout.scale() + p];
            if !(sp > 0.0) {
                return invalid!("the time scale S_{p} = {sp} of phase {p} must be positive");
            }
        }
        Ok(())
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
        // With moving boundaries every set's `s` is an unknown (its phase scale), even at fixed tf.
        Collocation { chain: &self.spec.chain, links: self.spec.design.links(), sign: self.sign, free_tf: self.layout.free_tf || self.moving() }
    }
    /// Where each point set's points start when all sets' points are numbered one after the
    /// other (`sets.len() + 1` prefix sums of `n_pts`; the last is the total): the numbering the
    /// point kernels are spread over threads by.
    fn point_offsets(&self) -> Vec<usize> {
        let mut offs = Vec::with_capacity(self.sets.len() + 1);
        offs.push(0);
        for set in &self.sets {
            offs.push(offs[offs.len() - 1] + set.n_pts);
        }
        offs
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
}

/// `K_ij = int_{-1}^{1} l_i'(tau) l_j'(tau) dtau` of the grid's Lagrange basis, exact: `p'` of an
/// interpolant `p` is the interpolant of `D_tau p` (degree `n - 2`), so `l_j'(x) = sum_i
/// l_i(x) D_ij`, integrated by the `n`-point Gauss–Legendre rule (exact to degree `2n - 1`).
fn segment_stiffness(grid: &Grid, dtau: &Mat) -> Result<Mat> {
    let n = grid.nodes().len();
    let rule = crate::quadrature::gauss(&crate::recurrence::Legendre, n)?;
    let mut k = Mat::zeros(n, n);
    for (&x, &wx) in rule.nodes.iter().zip(&rule.weights) {
        let e = grid.evaluation_row(x)?;
        let de = dtau.matvec_t(&e); // de_j = sum_i e_i D_ij = l_j'(x)
        for i in 0..n {
            for j in 0..n {
                let t = k.get(i, j) + wx * de[i] * de[j];
                k.set(i, j, t);
            }
        }
    }
    Ok(k)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    crate::linalg::dot(a, b)
}
