//! Row blocks after the transcription's own rows, and the soft goal's objective terms
//! (docs/theory.md §4): path constraints on link end points, Bernstein hull rows (box bounds
//! between the nodes, `bounds="everywhere"`), and the terminal penalty of a soft goal.
//!
//! - **Path rows** (`Layout::path`, one per constraint and node, constraint-major): `h_j(q_g, p)`
//!   of the end point `x(q, p)` of link `link`, exact value, gradient and Hessian over `(q_g, p)`
//!   by [`tip_second_order`]. A tip bound's row is the coordinate `x_c`; a keep-out row is
//!   `|x - c|^2 - r^2 >= 0`, gradient `2 (x - c)^T grad x`, Hessian
//!   `2 (grad x^T grad x + sum_c (x - c)_c hess x_c)`.
//! - **Hull rows** (`Layout::hull`): on each segment the interpolant of a bounded nodal unknown is
//!   `sum_j c_j b_j` in the Bernstein basis of degree `n - 1`, `c = B f` (`Grid::bernstein_matrix`);
//!   `lo <= c_j <= hi` for every `j` keeps it inside `[lo, hi]` on the whole segment (the `b_j` are
//!   non-negative and sum to one). Linear rows with constant Jacobian, per bounded component, per
//!   segment, one per coefficient (the end coefficients of a grid with endpoints are node values,
//!   already bounded, and left out).
//! - **Soft goal** (no rows): `P = 1/2 sum_i w_i e_i^2` added to the cost, `e_i` the miss of final
//!   value `i` (`qf_k`, then `vf_k`): `e = l(1) Q_k - qf_k`; `ode`: `e = l(1) V_k - vf_k`; otherwise
//!   `e = (2 / f) l(1) D_tau Q_k / s - vf_k` with `f`, `s` the last segment's fraction and time
//!   scale, so `de/dQ = c / s`, `de/ds = -c Q / s^2`, `d2e/dQ ds = -c / s^2`, `d2e/ds2 = 2 c Q / s^3`
//!   (`c = (2/f) l(1)^T D_tau`). The final-value rows stay in the NLP (the caller gives them
//!   infinite bounds).
//!
//! The blocks' Hessian entries land on the transcription's own entries where those exist (a
//! path row's `(q_g, q_g)` pairs lie inside the dense blocks already there) and are appended
//! otherwise ([`Nlp::extra_hessian_slots`]), so the structure has no duplicate.

use super::*;
use crate::mechanics::tip_second_order;

/// Most nodes per segment for hull rows: the Bernstein matrix's condition grows like `2^n`
/// (4e6 at 24, 1e9 at 32), and its rows must stay accurate to well below the certificate's
/// bound tolerance.
pub const MAX_HULL_NODES: usize = 24;

/// What a path row bounds.
#[derive(Clone, Debug, PartialEq)]
pub enum PathKind {
    /// The end point's coordinate `axis` (0: x, 1: y).
    Tip { axis: usize },
    /// `|x - center|^2 - radius^2` (bounded below by 0 to keep out of the circle).
    KeepOut { center: [f64; 2], radius: f64 },
}

/// `lower <= h(q(t), p) <= upper` at every node, `h` of the end point of link `link` (0-based).
#[derive(Clone, Debug, PartialEq)]
pub struct PathConstraint {
    pub link: usize,
    pub kind: PathKind,
    pub lower: f64,
    pub upper: f64,
}

/// A sampled block of `z` (the hull rows' unknowns).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sampled {
    Q,
    V,
    U,
}

impl Sampled {
    pub fn parse(name: &str) -> Result<Sampled> {
        Ok(match name {
            "q" => Sampled::Q,
            "v" => Sampled::V,
            "u" => Sampled::U,
            other => return invalid!("unknown sampled block {other:?}; valid: q, v, u"),
        })
    }
}

/// `lower <= x(t) <= upper` between the nodes for component `component` of block `block`
/// (`U`: the index among the actuated joints).
#[derive(Clone, Debug, PartialEq)]
pub struct HullBound {
    pub block: Sampled,
    pub component: usize,
    pub lower: f64,
    pub upper: f64,
}

/// A weight on the miss of final value `entry` (`0..d`: `qf_k`, `d..2d`: `vf_k`).
#[derive(Clone, Debug, PartialEq)]
pub struct SoftGoal {
    pub entry: usize,
    pub weight: f64,
}

/// The hull rows' constant data, built once.
#[derive(Clone, Debug)]
pub(super) struct Hull {
    /// Bernstein rows kept (interior ones with endpoints), `keep x n`.
    b: Mat,
    /// Per hull bound: its offset and width in `z`.
    cols: Vec<(usize, usize)>,
}

/// Link `link`'s end points at every node: `x` (2N), `grad` (2N m), `hess` (2N m^2) over `(q_g, p)`.
struct Tips {
    link: usize,
    x: Vec<f64>,
    grad: Vec<f64>,
    hess: Vec<f64>,
}

/// One row's gradient (m) and Hessian (m x m) over `(q_g, p)` (its value: [`Nlp::block_rows`]).
#[derive(Debug)]
pub(super) struct RowTerm {
    grad: Vec<f64>,
    hess: Vec<f64>,
}

/// One soft goal entry at `z`: weight, miss `e`, `de/dz` by column, and the second derivatives
/// `(col a, col b, d2e)` that are not zero.
struct SoftTerm {
    weight: f64,
    e: f64,
    grad: Vec<(usize, f64)>,
    second: Vec<(usize, usize, f64)>,
}

fn check_bounds(what: &str, lower: f64, upper: f64) -> Result<()> {
    if lower.is_nan() || upper.is_nan() || lower > upper || lower == f64::INFINITY || upper == f64::NEG_INFINITY {
        return invalid!("{what}: bounds must satisfy lower <= upper (not NaN), got [{lower}, {upper}]");
    }
    Ok(())
}

impl Nlp {
    /// Checks the spec's row blocks (path constraints, hull bounds, soft goal) and builds the
    /// hull's Bernstein rows; returns `(path rows, hull, hull rows)`.
    pub(super) fn check_blocks(spec: &Spec, grid: &Grid, layout: &Layout) -> Result<(usize, Option<Hull>, usize)> {
        let d = layout.n_links;
        for (j, c) in spec.path.iter().enumerate() {
            if c.link >= d {
                return invalid!("path constraint {j}: link {} is out of range for a chain of {d} links", c.link);
            }
            check_bounds(&format!("path constraint {j}"), c.lower, c.upper)?;
            match &c.kind {
                PathKind::Tip { axis } if *axis > 1 => return invalid!("path constraint {j}: axis {axis} must be 0 (x) or 1 (y)"),
                PathKind::KeepOut { center, radius } if !(center.iter().all(|x| x.is_finite()) && radius.is_finite() && *radius > 0.0) => {
                    return invalid!("path constraint {j}: a keep-out circle needs a finite center and a positive radius, got {center:?}, {radius}")
                }
                _ => {}
            }
        }
        let mut seen = vec![false; 2 * d];
        for g in &spec.soft_goal {
            if g.entry >= 2 * d {
                return invalid!("soft goal entry {} is out of range (0..{}: qf then vf)", g.entry, 2 * d);
            }
            if !(g.weight.is_finite() && g.weight > 0.0) {
                return invalid!("soft goal weight of entry {} must be finite and positive, got {}", g.entry, g.weight);
            }
            if std::mem::replace(&mut seen[g.entry], true) {
                return invalid!("soft goal entry {} given twice", g.entry);
            }
        }
        let n_path = spec.path.len() * layout.n_nodes;
        if spec.hull.is_empty() {
            return Ok((n_path, None, 0));
        }
        let n = layout.nodes_per_segment;
        if n > MAX_HULL_NODES {
            return invalid!("bounds kept between the nodes (\"everywhere\" or \"states\") need at most {MAX_HULL_NODES} nodes per segment, got n = {n} (use more segments)");
        }
        let mut cols = Vec::new();
        for (i, h) in spec.hull.iter().enumerate() {
            let (offset, width) = match h.block {
                Sampled::Q => (layout.q(), d),
                Sampled::V if layout.has_velocity => (layout.v(), d),
                Sampled::V => return invalid!("hull bound {i} on v: method {:?} has no velocity unknowns", spec.method.name()),
                Sampled::U => (layout.u(), layout.n_act),
            };
            if h.component >= width {
                return invalid!("hull bound {i}: component {} is out of range for a block of width {width}", h.component);
            }
            check_bounds(&format!("hull bound {i}"), h.lower, h.upper)?;
            if !(h.lower.is_finite() || h.upper.is_finite()) {
                return invalid!("hull bound {i}: at least one of its bounds must be finite");
            }
            cols.push((offset, width));
        }
        let full = grid.bernstein_matrix()?;
        let keep: Vec<usize> = if grid.kind().has_endpoints() { (1..n - 1).collect() } else { (0..n).collect() };
        let b = Mat::from_fn(keep.len(), n, |r, j| full.get(keep[r], j));
        let rows = spec.hull.len() * layout.n_segments * keep.len();
        Ok((n_path, Some(Hull { b, cols }), rows))
    }

    /// Rows kept per hull bound and segment.
    fn hull_keep(&self) -> usize {
        self.hull.as_ref().map(|h| h.b.rows).unwrap_or(0)
    }

    /// The segment of every hull row (for the switching structure: a segment whose rows press
    /// while none of its nodes does holds a switch or a touch point inside it).
    pub fn hull_segments(&self) -> Vec<usize> {
        let (k, keep) = (self.layout.n_segments, self.hull_keep());
        (0..self.spec.hull.len()).flat_map(|_| (0..k).flat_map(move |seg| std::iter::repeat_n(seg, keep))).collect()
    }

    /// Lower and upper bounds of every row: 0 for the transcription's equalities, the path
    /// constraints' and hull bounds' own (infinite where unbounded).
    pub fn row_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let l = &self.layout;
        let (mut lo, mut hi) = (vec![0.0; l.n_cons()], vec![0.0; l.n_cons()]);
        let nn = l.n_nodes;
        for (j, c) in self.spec.path.iter().enumerate() {
            let r = l.path() + j * nn;
            lo[r..r + nn].fill(c.lower);
            hi[r..r + nn].fill(c.upper);
        }
        let per = l.n_segments * self.hull_keep();
        for (i, h) in self.spec.hull.iter().enumerate() {
            let r = l.hull() + i * per;
            lo[r..r + per].fill(h.lower);
            hi[r..r + per].fill(h.upper);
        }
        (lo, hi)
    }

    /// Per path constraint's link (in the order of first use): the tips' `(x (2N), grad (2N m),
    /// hess (2N m^2))` over `(q_g, p)`, `m = d + n_p`.
    fn tips(&self, z: &[f64]) -> Result<Vec<Tips>> {
        let l = &self.layout;
        let (nn, d) = (l.n_nodes, l.n_links);
        let m = d + l.n_design;
        let q = &z[l.q()..l.q() + nn * d];
        let mut out: Vec<Tips> = Vec::new();
        for c in &self.spec.path {
            if out.iter().any(|t| t.link == c.link) {
                continue;
            }
            // Nodes on threads (each node's derivatives depend on it alone: bitwise the same).
            let parts = chunked(nn, 64, |lo, hi| {
                let k = hi - lo;
                let (mut x, mut g, mut h) = (vec![0.0; 2 * k], vec![0.0; 2 * k * m], vec![0.0; 2 * k * m * m]);
                tip_second_order(&self.spec.chain, &self.spec.design, c.link, &q[lo * d..hi * d], self.p(z), &mut x, &mut g, &mut h)?;
                Ok((x, g, h))
            })?;
            let (mut x, mut g, mut h) = (Vec::new(), Vec::new(), Vec::new());
            for (a, b, cc) in parts {
                x.extend(a);
                g.extend(b);
                h.extend(cc);
            }
            out.push(Tips { link: c.link, x, grad: g, hess: h });
        }
        Ok(out)
    }

    /// Per path constraint and node: `grad h (m)` and `hess h (m x m)` at `z`.
    fn path_terms(&self, z: &[f64]) -> Result<Vec<Vec<RowTerm>>> {
        let l = &self.layout;
        let (nn, m) = (l.n_nodes, l.n_links + l.n_design);
        let tips = self.tips(z)?;
        Ok(self
            .spec
            .path
            .iter()
            .map(|c| {
                let Tips { x, grad: g, hess: h, .. } = tips.iter().find(|t| t.link == c.link).expect("every link's tips");
                (0..nn)
                    .map(|i| {
                        let gc = |k: usize| &g[(2 * i + k) * m..(2 * i + k + 1) * m];
                        let hc = |k: usize| &h[(2 * i + k) * m * m..(2 * i + k + 1) * m * m];
                        match &c.kind {
                            PathKind::Tip { axis } => RowTerm { grad: gc(*axis).to_vec(), hess: hc(*axis).to_vec() },
                            PathKind::KeepOut { center, .. } => {
                                let e = [x[2 * i] - center[0], x[2 * i + 1] - center[1]];
                                let grad: Vec<f64> = (0..m).map(|a| 2.0 * (e[0] * gc(0)[a] + e[1] * gc(1)[a])).collect();
                                let hess: Vec<f64> = (0..m * m)
                                    .map(|ab| {
                                        let (a, b) = (ab / m, ab % m);
                                        // grouped as 2 (grad^T grad + e . hess): the association of the
                                        // NumPy rows it replaced, so that the solves keep their paths
                                        2.0 * ((gc(0)[a] * gc(0)[b] + gc(1)[a] * gc(1)[b]) + (e[0] * hc(0)[ab] + e[1] * hc(1)[ab]))
                                    })
                                    .collect();
                                RowTerm { grad, hess }
                            }
                        }
                    })
                    .collect()
            })
            .collect())
    }

    /// The columns of node `g`'s path rows: `q_g` (d), then `p`.
    fn path_cols(&self, g: usize) -> Vec<usize> {
        let l = &self.layout;
        (0..l.n_links).map(|k| l.qi(g, k)).chain((0..l.n_design).map(|r| l.p() + r)).collect()
    }

    /// The path and hull rows' values, written into `c`.
    pub(super) fn block_rows(&self, z: &[f64], c: &mut [f64]) -> Result<()> {
        let l = &self.layout;
        let nn = l.n_nodes;
        if !self.spec.path.is_empty() {
            // Values only (the derivatives wait for the Jacobian): the end points in f64, the same
            // arithmetic as the real parts of the hyper-dual sweep of `path_terms`.
            let d = l.n_links;
            let mut lengths = self.spec.chain.lengths().to_vec();
            for (r, &i) in self.spec.design.links().iter().enumerate() {
                lengths[i] = self.p(z)[r];
            }
            for (j, con) in self.spec.path.iter().enumerate() {
                for g in 0..nn {
                    let (x, y) = self.spec.chain.tip_t(&z[l.qi(g, 0)..l.qi(g, 0) + d], &lengths, con.link);
                    c[l.path() + j * nn + g] = match &con.kind {
                        PathKind::Tip { axis: 0 } => x,
                        PathKind::Tip { .. } => y,
                        PathKind::KeepOut { center, radius } => {
                            let e = [x - center[0], y - center[1]];
                            e[0] * e[0] + e[1] * e[1] - radius * radius
                        }
                    };
                }
            }
        }
        self.hull_entries(|r, col, b| c[r] += b * z[col]);
        Ok(())
    }

    /// Every entry `(row, column, coefficient)` of the hull rows, row by row: the rows are linear,
    /// `c_r = sum coefficient z[column]`, so this walk gives both their values and their Jacobian.
    fn hull_entries(&self, mut f: impl FnMut(usize, usize, f64)) {
        let Some(hull) = &self.hull else { return };
        let (n, keep, l) = (self.n(), hull.b.rows, &self.layout);
        let mut r = l.hull();
        for ((offset, width), h) in hull.cols.iter().zip(&self.spec.hull) {
            for seg in 0..l.n_segments {
                for i in 0..keep {
                    for j in 0..n {
                        f(r, offset + (seg * n + j) * width + h.component, hull.b.get(i, j));
                    }
                    r += 1;
                }
            }
        }
    }

    /// The path rows' terms at `loc.z`, computed once per point (shared by its Jacobian and Hessian).
    fn path_cached<'a>(&self, loc: &'a Local) -> &'a Vec<Vec<RowTerm>> {
        loc.path.get_or_init(|| self.path_terms(&loc.z)).as_ref().expect("the end points of a checked z")
    }

    /// The path and hull rows' Jacobian, in emission order (`data = None`: the structure).
    pub(super) fn emit_block_jacobian<P: FnMut(usize, usize, f64)>(&self, data: Option<&Local>, push: &mut P) {
        let l = &self.layout;
        let nn = l.n_nodes;
        if !self.spec.path.is_empty() {
            let terms = data.map(|loc| self.path_cached(loc));
            for j in 0..self.spec.path.len() {
                for g in 0..nn {
                    for (a, col) in self.path_cols(g).into_iter().enumerate() {
                        push(l.path() + j * nn + g, col, terms.as_ref().map(|t| t[j][g].grad[a]).unwrap_or(0.0));
                    }
                }
            }
        }
        self.hull_entries(push);
    }

    /// Per soft goal entry its [`SoftTerm`] at `z` (`None`: the structure, values 0), over the
    /// columns of the last segment.
    fn soft_terms(&self, z: Option<&[f64]>) -> Vec<SoftTerm> {
        let l = &self.layout;
        let (d, n, nseg) = (l.n_links, self.n(), l.n_segments);
        let last = (nseg - 1) * n;
        let (nzf, nzfd) = (nonzeros(&self.lf), nonzeros(&self.lfd));
        self.spec
            .soft_goal
            .iter()
            .map(|g| {
                let k = g.entry % d;
                if g.entry < d || l.has_velocity {
                    // e = l(1) X_k - target, X = Q (qf) or V (vf of ode): linear.
                    let (start, target) = if g.entry < d { (l.q(), self.spec.qf[k]) } else { (l.v(), self.spec.vf[k]) };
                    let grad: Vec<(usize, f64)> = nzf.iter().map(|&j| (start + (last + j) * d + k, self.lf[j])).collect();
                    let e = z.map(|z| grad.iter().map(|&(c, a)| a * z[c]).sum::<f64>() - target).unwrap_or(0.0);
                    return SoftTerm { weight: g.weight, e, grad, second: vec![] };
                }
                // e = (2/f) lfd . Q_k / s - vf_k.
                let f = self.frac[nseg - 1];
                let c: Vec<(usize, f64)> = nzfd.iter().map(|&j| (l.qi(last + j, k), 2.0 / f * self.lfd[j])).collect();
                let s = z.map(|z| self.seg_s(z, nseg - 1)).unwrap_or(1.0);
                let a = z.map(|z| c.iter().map(|&(col, cj)| cj * z[col]).sum::<f64>()).unwrap_or(0.0);
                let e = if z.is_some() { a / s - self.spec.vf[k] } else { 0.0 };
                let mut grad: Vec<(usize, f64)> = c.iter().map(|&(col, cj)| (col, cj / s)).collect();
                let mut second = vec![];
                if let Some(sc) = self.s_col(nseg - 1) {
                    grad.push((sc, -a / (s * s)));
                    second.extend(c.iter().map(|&(col, cj)| (sc, col, -cj / (s * s))));
                    second.push((sc, sc, 2.0 * a / (s * s * s)));
                }
                SoftTerm { weight: g.weight, e, grad, second }
            })
            .collect()
    }

    /// The soft goal's penalty `P = 1/2 sum w e^2` (0 without a soft goal).
    pub(super) fn soft_objective(&self, z: &[f64]) -> f64 {
        self.soft_terms(Some(z)).iter().map(|t| 0.5 * t.weight * t.e * t.e).sum()
    }

    /// Adds `grad P` to `grad`.
    pub(super) fn soft_gradient(&self, z: &[f64], grad: &mut [f64]) {
        for t in self.soft_terms(Some(z)) {
            for (c, v) in t.grad {
                grad[c] += t.weight * t.e * v;
            }
        }
    }
}

/// One segment's force-rate term: `(segment, actuated joint, columns of U, K U, U^T K U)`.
type RateTerm = (usize, usize, Vec<usize>, Vec<f64>, f64);

impl Nlp {
    /// Per segment and rate-weighted actuated joint `a`: `(segment, a, columns of U, K U, U^T K U)`
    /// (`z = None`: zero values), the pieces of the rate penalty
    /// `rho_a (2 / (f_k s_k)) U^T K U` (`s_k` the segment's `s`, [`Nlp::seg_s`]).
    fn rate_terms(&self, z: Option<&[f64]>) -> Vec<RateTerm> {
        if self.rho.is_empty() {
            return vec![];
        }
        let n = self.n();
        let mut out = vec![];
        for seg in 0..self.layout.n_segments {
            for (a, &rho) in self.rho.iter().enumerate() {
                if rho == 0.0 {
                    continue;
                }
                let cols: Vec<usize> = (0..n).map(|i| self.layout.ui(seg * n + i, a)).collect();
                let (ku, ukv) = match z {
                    Some(z) => {
                        let u: Vec<f64> = cols.iter().map(|&c| z[c]).collect();
                        let ku = self.stiffness.matvec(&u);
                        let ukv = dot(&u, &ku);
                        (ku, ukv)
                    }
                    None => (vec![0.0; n], 0.0),
                };
                out.push((seg, a, cols, ku, ukv));
            }
        }
        out
    }

    /// The force-rate penalty `sum_k sum_a rho_a (2 / (f_k s_k)) U_ka^T K U_ka` (0 without one):
    /// `int (du/dt)^2 dt` over each segment, exact for the interpolant.
    pub(super) fn rate_objective(&self, z: &[f64]) -> f64 {
        self.rate_terms(Some(z)).iter().map(|(seg, a, _, _, ukv)| self.rho[*a] * 2.0 / (self.frac[*seg] * self.seg_s(z, *seg)) * ukv).sum()
    }

    /// Adds the gradient of [`Nlp::rate_objective`] to `grad`.
    pub(super) fn rate_gradient(&self, z: &[f64], grad: &mut [f64]) {
        for (seg, a, cols, ku, ukv) in self.rate_terms(Some(z)) {
            let (f, s) = (self.frac[seg], self.seg_s(z, seg));
            let c = self.rho[a] * 2.0 / f;
            for (&col, &k) in cols.iter().zip(&ku) {
                grad[col] += 2.0 * c / s * k;
            }
            if let Some(sc) = self.s_col(seg) {
                grad[sc] -= c / (s * s) * ukv;
            }
        }
    }

    /// The blocks' Hessian terms (lower triangle, `r >= c`) in emission order: the soft goal's
    /// `sigma sum w (grad e grad e^T + e hess e)`, the rate penalty's `sigma` times its Hessian
    /// (per segment the dense `U`-`U` block `(4 rho / (f s)) K`, the `(U, s)` column
    /// `-(4 rho / (f s^2)) K U` and `(s, s)` `(4 rho / (f s^3)) U^T K U`), then the path rows'
    /// `lambda hess h`. `data = None`: the structure.
    pub(super) fn emit_block_hessian<P: FnMut(usize, usize, f64)>(&self, data: Option<(&[f64], f64, &[f64], &Local)>, push: &mut P) {
        let low = |a: usize, b: usize, v: f64, push: &mut P| if a >= b { push(a, b, v) } else { push(b, a, v) };
        let sigma = data.map(|d| d.1).unwrap_or(0.0);
        for (seg, a, cols, ku, ukv) in self.rate_terms(data.map(|d| d.0)) {
            let (f, s) = (self.frac[seg], data.map(|d| self.seg_s(d.0, seg)).unwrap_or(1.0));
            let c = sigma * self.rho[a] * 4.0 / f;
            for i in 0..cols.len() {
                for j in 0..=i {
                    low(cols[i], cols[j], c / s * self.stiffness.get(i, j), push);
                }
            }
            if let Some(sc) = self.s_col(seg) {
                for (&col, &k) in cols.iter().zip(&ku) {
                    low(sc, col, -c / (s * s) * k, push);
                }
                push(sc, sc, c / (s * s * s) * ukv);
            }
        }
        for SoftTerm { weight: w, e, grad: ge, second } in self.soft_terms(data.map(|d| d.0)) {
            for (ia, &(ca, va)) in ge.iter().enumerate() {
                for &(cb, vb) in &ge[..=ia] {
                    low(ca, cb, sigma * w * va * vb, push);
                }
            }
            for (ca, cb, v) in second {
                low(ca, cb, sigma * w * e * v, push);
            }
        }
        if !self.spec.path.is_empty() {
            let l = &self.layout;
            let (nn, m) = (l.n_nodes, l.n_links + l.n_design);
            let terms = data.map(|(_, _, _, loc)| self.path_cached(loc));
            for j in 0..self.spec.path.len() {
                for g in 0..nn {
                    let cols = self.path_cols(g);
                    let lam = data.map(|(_, _, lambda, _)| lambda[l.path() + j * nn + g]).unwrap_or(0.0);
                    for a in 0..m {
                        for b in 0..=a {
                            push(cols[a], cols[b], terms.as_ref().map(|t| lam * t[j][g].hess[a * m + b]).unwrap_or(0.0));
                        }
                    }
                }
            }
        }
    }

    /// Where the blocks' Hessian terms go in the transcription's Hessian structure `(rows,
    /// cols)`: one position per emitted term, reusing an existing entry of the same pair and
    /// appending new ones (returned, to extend the structure).
    pub(super) fn extra_hessian_slots(&self, rows: &[usize], cols: &[usize]) -> (Vec<usize>, Vec<usize>, Vec<usize>) {
        let (mut er, mut ec) = (vec![], vec![]);
        self.emit_block_hessian(None, &mut |r, c, _| {
            er.push(r);
            ec.push(c);
        });
        if er.is_empty() {
            return (vec![], vec![], vec![]);
        }
        let mut at: std::collections::HashMap<(usize, usize), usize> = rows.iter().zip(cols).enumerate().map(|(k, (&r, &c))| ((r, c), k)).collect();
        let (mut new_r, mut new_c) = (vec![], vec![]);
        let pos = er
            .iter()
            .zip(&ec)
            .map(|(&r, &c)| {
                let next = rows.len() + new_r.len();
                *at.entry((r, c)).or_insert_with(|| {
                    new_r.push(r);
                    new_c.push(c);
                    next
                })
            })
            .collect();
        (pos, new_r, new_c)
    }
}
