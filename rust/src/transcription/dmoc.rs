//! DMOC, the paper's fixed-order foil (docs/theory.md §4; Ober-Blöbaum, Junge & Marsden, *Discrete
//! mechanics and optimal control: an analysis*, ESAIM: COCV 17 (2011) 322–352).
//!
//! `K` uniform steps of length `h = s / K` (`s = tf`), nodes `q_0 .. q_K`, one generalized force
//! `u_k` per step (constant on `[t_k, t_{k+1}]`). The midpoint discrete Lagrangian is
//! ```text
//! L_d(a, b) = h L((a + b)/2, (b - a)/h),     D1 L_d = (h/2) L_q - L_v,  D2 L_d = (h/2) L_q + L_v,
//! ```
//! and the midpoint forcing is `f_k^- = f_k^+ = (h/2) u_k`. Rows (`d` each):
//! - forced discrete Euler–Lagrange at the interior nodes `k = 1 .. K-1`:
//!   `D2 L_d(q_{k-1}, q_k) + D1 L_d(q_k, q_{k+1}) + (h/2)(u_{k-1} + u_k) = 0`;
//! - boundary, in the order of [`super::Layout`]: `q_0 - q0`;
//!   `L_v(q0, v0) + D1 L_d(q_0, q_1) + (h/2) u_0 = 0` (discrete Legendre transform
//!   `p_0 = -D1 L_d - f_0^-`); `q_K - qf`; `D2 L_d(q_{K-1}, q_K) + (h/2) u_{K-1} - L_v(qf, vf) = 0`
//!   (`p_K = D2 L_d + f_{K-1}^+`);
//! - design equalities `c . p = rhs`.
//!
//! The rows are in momentum units (not divided by `h`). Cost `J = sum_k h |u_{k,act}|^2`.
//!
//! Damping (docs/theory.md §4 "Damping"): a damped chain's force `-B v` joins the control in
//! the forcing, with the step's velocity `v_k = (q_{k+1} - q_k)/h`:
//! `f_k^- = f_k^+ = (h/2)(u_k - B v_k) = (h/2) u_k - (1/2) B (q_{k+1} - q_k)`. The damping part
//! is linear in `Q` and free of `h`: constant Jacobian entries `+-b_i/2`, no Hessian term.
//!
//! Decision vector (node-major): `z = [Q ((K+1) d) | U (K n_act) | tf (if free) | p (n_p)]`.
//!
//! Derivatives: every row is a sum of the partial gradients `(D1 L_d, D2 L_d)` of the step
//! functions `L_d(q_k, q_{k+1}, s, p)` plus linear forcing, so the Jacobian is the step
//! Hessians (`HyperDual64` sweeps through [`Chain::lagrangian_t`]) and the Lagrangian Hessian
//! is `sum_k` the third derivatives of `L_d` contracted with the step's multipliers
//! (`HyperHyperDual64`), exactly as for the collocation methods (docs/theory.md §5).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use num_dual::{DualNum, HyperDual64, HyperHyperDual64};

use super::layout::{Block, DecisionLayout, NodeValues};
use crate::ad::upper_pairs;
use crate::error::{check_finite, Result};
use crate::invalid;
use crate::mechanics::chain::{Chain, Design};

/// A scalar function of `n_x` variables written once over the number type.
pub trait ScalarFn {
    fn n_x(&self) -> usize;
    fn eval<T: DualNum<Primitive = f64> + Copy>(&self, x: &[T]) -> T;
}

/// Value, gradient (`n_x`) and Hessian (`n_x^2`, row-major) of `f` at `x` (`HyperDual64`).
pub fn grad_hess<F: ScalarFn>(f: &F, x: &[f64], g: &mut [f64], h: &mut [f64]) -> f64 {
    let nx = f.n_x();
    let mut xt: Vec<HyperDual64> = x.iter().map(|&v| HyperDual64::from(v)).collect();
    let mut val = 0.0;
    upper_pairs(&mut xt, nx, |x| f.eval(x), |a, b, r| {
        h[a * nx + b] = r.eps1eps2;
        h[b * nx + a] = r.eps1eps2;
        if a == b {
            g[a] = r.eps1;
            val = r.re;
        }
    });
    val
}

/// Hessian over `x` of `x -> grad f(x) . w`, i.e. `H_ab = sum_c f_abc w_c` (`HyperHyperDual64`).
pub fn hess_dir<F: ScalarFn>(f: &F, x: &[f64], w: &[f64], h: &mut [f64]) {
    let nx = f.n_x();
    let mut xt: Vec<HyperHyperDual64> =
        x.iter().zip(w).map(|(&v, &wc)| HyperHyperDual64::new(v, 0.0, 0.0, wc, 0.0, 0.0, 0.0, 0.0)).collect();
    upper_pairs(&mut xt, nx, |x| f.eval(x), |a, b, r| {
        h[a * nx + b] = r.eps1eps2eps3;
        h[b * nx + a] = r.eps1eps2eps3;
    });
}

/// Lengths of the chain with the design links replaced by `p`.
fn lengths_t<T: DualNum<Primitive = f64> + Copy>(chain: &Chain, links: &[usize], p: &[T]) -> Vec<T> {
    let mut l: Vec<T> = chain.lengths().iter().map(|&x| T::from(x)).collect();
    for (&i, &pi) in links.iter().zip(p) {
        l[i] = pi;
    }
    l
}

/// `L_d(a, b; s, p) = (s/K) L((a+b)/2, K (b-a)/s; p)` over `x = (a (d), b (d), s (if free), p)`.
pub struct StepLagrangian<'a> {
    pub chain: &'a Chain,
    pub links: &'a [usize],
    pub n_steps: usize,
    pub free_tf: bool,
    /// `tf` when it is fixed.
    pub tf: f64,
}

impl ScalarFn for StepLagrangian<'_> {
    fn n_x(&self) -> usize {
        2 * self.chain.n_links() + usize::from(self.free_tf) + self.links.len()
    }
    fn eval<T: DualNum<Primitive = f64> + Copy>(&self, x: &[T]) -> T {
        let d = self.chain.n_links();
        let s = if self.free_tf { x[2 * d] } else { T::from(self.tf) };
        let h = s / self.n_steps as f64;
        let (a, b) = (&x[..d], &x[d..2 * d]);
        let qm: Vec<T> = a.iter().zip(b).map(|(&ai, &bi)| (ai + bi) * 0.5).collect();
        let vm: Vec<T> = a.iter().zip(b).map(|(&ai, &bi)| (bi - ai) / h).collect();
        let p = &x[2 * d + usize::from(self.free_tf)..];
        h * self.chain.lagrangian_t(&qm, &vm, &lengths_t(self.chain, self.links, p))
    }
}

/// `L(q, v; p)` at a fixed `q` over `x = (v (d), p)`: its `v`-gradient is the continuous
/// momentum of the boundary conditions.
pub struct BoundaryLagrangian<'a> {
    pub chain: &'a Chain,
    pub links: &'a [usize],
    pub q: &'a [f64],
}

impl ScalarFn for BoundaryLagrangian<'_> {
    fn n_x(&self) -> usize {
        self.chain.n_links() + self.links.len()
    }
    fn eval<T: DualNum<Primitive = f64> + Copy>(&self, x: &[T]) -> T {
        let d = self.chain.n_links();
        let q: Vec<T> = self.q.iter().map(|&v| T::from(v)).collect();
        self.chain.lagrangian_t(&q, &x[..d], &lengths_t(self.chain, self.links, &x[d..]))
    }
}

/// Everything that defines one DMOC NLP.
#[derive(Clone, Debug)]
pub struct DmocSpec {
    pub chain: Chain,
    pub design: Design,
    /// Number of steps `K` (>= 2).
    pub n_steps: usize,
    pub q0: Vec<f64>,
    pub v0: Vec<f64>,
    pub qf: Vec<f64>,
    pub vf: Vec<f64>,
    pub free_tf: bool,
    /// The final time when it is fixed (ignored when free).
    pub tf: f64,
    pub equalities: Vec<(Vec<f64>, f64)>,
}

/// Offsets of the blocks of `z` and of the rows (module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct DmocLayout {
    pub n_steps: usize,
    pub n_links: usize,
    pub n_act: usize,
    pub n_design: usize,
    pub free_tf: bool,
    pub n_eq: usize,
}

impl DmocLayout {
    /// Number of nodes `K + 1`.
    pub fn n_nodes(&self) -> usize {
        self.n_steps + 1
    }
    pub fn u(&self) -> usize {
        self.n_nodes() * self.n_links
    }
    pub fn tf(&self) -> usize {
        self.u() + self.n_steps * self.n_act
    }
    pub fn p(&self) -> usize {
        self.tf() + usize::from(self.free_tf)
    }
    pub fn n_vars(&self) -> usize {
        self.p() + self.n_design
    }
    pub fn n_dynamics(&self) -> usize {
        (self.n_steps - 1) * self.n_links
    }
    pub fn boundary(&self) -> usize {
        self.n_dynamics()
    }
    pub fn equalities(&self) -> usize {
        self.boundary() + 4 * self.n_links
    }
    pub fn n_cons(&self) -> usize {
        self.equalities() + self.n_eq
    }
    #[inline]
    pub fn qi(&self, node: usize, k: usize) -> usize {
        node * self.n_links + k
    }
    #[inline]
    pub fn ui(&self, step: usize, a: usize) -> usize {
        self.u() + step * self.n_act + a
    }
    /// The row holding `D1 L_d` of step `k`, coordinate `i` (the DEL row of node `k`, or the
    /// initial Legendre row for `k = 0`).
    #[inline]
    pub fn row_a(&self, k: usize, i: usize) -> usize {
        if k == 0 {
            self.boundary() + self.n_links + i
        } else {
            (k - 1) * self.n_links + i
        }
    }
    /// The row holding `D2 L_d` of step `k` (the DEL row of node `k + 1`, or the final one).
    #[inline]
    pub fn row_b(&self, k: usize, i: usize) -> usize {
        if k + 1 == self.n_steps {
            self.boundary() + 3 * self.n_links + i
        } else {
            k * self.n_links + i
        }
    }
}

/// Per-`z` evaluation: per step `x`, gradient and Hessian of `L_d`; boundary momenta.
#[derive(Debug)]
struct Local {
    z: Vec<f64>,
    x: Vec<f64>,
    g: Vec<f64>,
    h: Vec<f64>,
    /// `(x, grad, hess)` of the boundary Lagrangian at `(q0, v0)` and `(qf, vf)`.
    b0: (Vec<f64>, Vec<f64>, Vec<f64>),
    bf: (Vec<f64>, Vec<f64>, Vec<f64>),
}

/// A sparse structure built from an emission walk: unique `(row, col)` pairs and, for every
/// emitted entry, the slot it adds into.
#[derive(Debug, Default)]
struct Sparse {
    rows: Vec<usize>,
    cols: Vec<usize>,
    slot: Vec<usize>,
}

impl Sparse {
    fn from_pairs(pairs: &[(usize, usize)]) -> Sparse {
        let mut map: HashMap<(usize, usize), usize> = HashMap::with_capacity(pairs.len());
        let mut s = Sparse::default();
        for &(r, c) in pairs {
            let next = s.rows.len();
            let k = *map.entry((r, c)).or_insert_with(|| {
                s.rows.push(r);
                s.cols.push(c);
                next
            });
            s.slot.push(k);
        }
        s
    }
    fn gather(&self, vals: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.rows.len()];
        for (&k, &v) in self.slot.iter().zip(vals) {
            out[k] += v;
        }
        out
    }
}

/// One DMOC NLP (module documentation for the rows, the layout and the cost).
pub struct DmocNlp {
    spec: DmocSpec,
    layout: DmocLayout,
    act: Vec<usize>,
    /// For each joint, `Some(a)` when it is the `a`-th actuated joint.
    act_of: Vec<Option<usize>>,
    jac: Sparse,
    hess: Sparse,
    cache: Mutex<Option<Arc<Local>>>,
}

impl DmocNlp {
    /// Checks the specification and builds the sparsity structures.
    pub fn new(spec: DmocSpec) -> Result<DmocNlp> {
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
        crate::linalg::check_alloc(
            &format!("the dmoc NLP of {} steps ({d} joints)", spec.n_steps),
            spec.n_steps.checked_mul(40 * (2 * d + 1) * (2 * d + 1)),
        )?;
        if spec.n_steps < 2 {
            return invalid!("n = {} steps is too small: dmoc needs at least 2 steps", spec.n_steps);
        }
        let act: Vec<usize> = (0..d).filter(|&k| spec.chain.actuated()[k]).collect();
        let mut act_of = vec![None; d];
        for (a, &k) in act.iter().enumerate() {
            act_of[k] = Some(a);
        }
        let layout = DmocLayout {
            n_steps: spec.n_steps,
            n_links: d,
            n_act: act.len(),
            n_design: n_p,
            free_tf: spec.free_tf,
            n_eq: spec.equalities.len(),
        };
        let mut nlp = DmocNlp { spec, layout, act, act_of, jac: Sparse::default(), hess: Sparse::default(), cache: Mutex::new(None) };
        let mut pairs = Vec::new();
        nlp.walk_jacobian(None, &mut |r, c, _| pairs.push((r, c)));
        nlp.jac = Sparse::from_pairs(&pairs);
        let mut pairs = Vec::new();
        nlp.walk_hessian(None, &mut |r, c, _| pairs.push((r, c)));
        nlp.hess = Sparse::from_pairs(&pairs);
        Ok(nlp)
    }

    pub fn layout(&self) -> &DmocLayout {
        &self.layout
    }
    pub fn spec(&self) -> &DmocSpec {
        &self.spec
    }
    pub fn actuated_indices(&self) -> &[usize] {
        &self.act
    }
    /// The `K + 1` uniform nodes on `[-1, 1]`.
    pub fn nodes(&self) -> Vec<f64> {
        let k = self.layout.n_steps as f64;
        (0..=self.layout.n_steps).map(|i| -1.0 + 2.0 * i as f64 / k).collect()
    }
    /// Cost weights on `[-1, 1]`, one per step: `J = (s/2) sum_k w_k |u_k|^2`, `w_k = 2/K`.
    pub fn cost_weights(&self) -> Vec<f64> {
        vec![2.0 / self.layout.n_steps as f64; self.layout.n_steps]
    }
    /// The layout as data: `q` at the `K + 1` step times `k / K`, `u` at the step midpoints
    /// `(k + 1/2) / K`; no velocity block; the steps are the segments.
    pub fn decision_layout(&self) -> DecisionLayout {
        let l = &self.layout;
        let k = l.n_steps;
        let step_times: Vec<f64> = (0..=k).map(|i| i as f64 / k as f64).collect();
        DecisionLayout {
            method: "dmoc",
            grid: "uniform",
            blocks: vec![
                Block { name: "q", offset: 0, rows: k + 1, width: l.n_links, times: step_times.clone() },
                Block { name: "u", offset: l.u(), rows: k, width: l.n_act, times: (0..k).map(|i| (i as f64 + 0.5) / k as f64).collect() },
            ],
            tf: l.free_tf.then(|| l.tf()),
            // No segments to move.
            scale: None,
            n_phases: 0,
            phases: vec![],
            p: l.p(),
            n_design: l.n_design,
            n_vars: l.n_vars(),
            n_links: l.n_links,
            n_act: l.n_act,
            n_segments: k,
            nodes_per_segment: 2,
            segment_bounds: step_times,
            rows: vec![
                ("dynamics", 0, l.n_dynamics()),
                ("junctions", l.boundary(), 0),
                ("boundary", l.boundary(), 4 * l.n_links),
                ("equalities", l.equalities(), l.n_eq),
            ],
            n_cons: l.n_cons(),
            hull_segments: vec![],
        }
    }
    /// The piecewise-linear trajectory as a segmented one: each step's two end times, `q` at them,
    /// `v = (q_{k+1} - q_k) / h` and `u = u_k` on both.
    pub fn node_values(&self, z: &[f64]) -> Result<NodeValues> {
        self.check_z(z)?;
        let l = &self.layout;
        let (k, d, na) = (l.n_steps, l.n_links, l.n_act);
        let h = self.s(z) / k as f64;
        let bounds: Vec<f64> = (0..=k).map(|i| if i == k { 1.0 } else { i as f64 / k as f64 }).collect();
        let (mut times, mut q, mut v, mut u) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for step in 0..k {
            let (a, b) = (&z[step * d..(step + 1) * d], &z[(step + 1) * d..(step + 2) * d]);
            let vel: Vec<f64> = a.iter().zip(b).map(|(x, y)| (y - x) / h).collect();
            let force = &z[l.ui(step, 0)..l.ui(step, 0) + na];
            times.extend([bounds[step], bounds[step + 1]]);
            q.extend_from_slice(a);
            q.extend_from_slice(b);
            for _ in 0..2 {
                v.extend_from_slice(&vel);
                u.extend_from_slice(force);
            }
        }
        Ok(NodeValues { times, q, v, u, segment_bounds: bounds })
    }
    pub fn jacobian_structure(&self) -> (&[usize], &[usize]) {
        (&self.jac.rows, &self.jac.cols)
    }
    pub fn hessian_structure(&self) -> (&[usize], &[usize]) {
        (&self.hess.rows, &self.hess.cols)
    }

    fn step_fn(&self) -> StepLagrangian<'_> {
        StepLagrangian {
            chain: &self.spec.chain,
            links: self.spec.design.links(),
            n_steps: self.layout.n_steps,
            free_tf: self.layout.free_tf,
            tf: self.spec.tf,
        }
    }
    fn boundary_fn<'a>(&'a self, q: &'a [f64]) -> BoundaryLagrangian<'a> {
        BoundaryLagrangian { chain: &self.spec.chain, links: self.spec.design.links(), q }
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
    /// The `z` index of local variable `c` of step `k`.
    fn zx(&self, k: usize, c: usize) -> usize {
        let l = &self.layout;
        let d = l.n_links;
        if c < d {
            l.qi(k, c)
        } else if c < 2 * d {
            l.qi(k + 1, c - d)
        } else if l.free_tf && c == 2 * d {
            l.tf()
        } else {
            l.p() + (c - 2 * d - usize::from(l.free_tf))
        }
    }

    fn local(&self, z: &[f64]) -> Result<Arc<Local>> {
        if let Some(c) = self.cache.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            if c.z == z {
                return Ok(c.clone());
            }
        }
        self.check_z(z)?;
        let s = self.s(z);
        if !(s > 0.0) {
            return invalid!("tf = {s} must be positive");
        }
        let l = &self.layout;
        let (d, k_steps) = (l.n_links, l.n_steps);
        let f = self.step_fn();
        let nx = f.n_x();
        let p = &z[l.p()..l.n_vars()];
        let (mut x, mut g, mut h) = (vec![0.0; k_steps * nx], vec![0.0; k_steps * nx], vec![0.0; k_steps * nx * nx]);
        for k in 0..k_steps {
            let xk = &mut x[k * nx..(k + 1) * nx];
            xk[..2 * d].copy_from_slice(&z[l.qi(k, 0)..l.qi(k + 2, 0)]);
            if l.free_tf {
                xk[2 * d] = s;
            }
            xk[nx - p.len()..].copy_from_slice(p);
            grad_hess(&f, &x[k * nx..(k + 1) * nx], &mut g[k * nx..(k + 1) * nx], &mut h[k * nx * nx..(k + 1) * nx * nx]);
        }
        let boundary = |q: &[f64], v: &[f64]| {
            let bfn = self.boundary_fn(q);
            let nb = bfn.n_x();
            let mut xb = v.to_vec();
            xb.extend_from_slice(p);
            let (mut gb, mut hb) = (vec![0.0; nb], vec![0.0; nb * nb]);
            grad_hess(&bfn, &xb, &mut gb, &mut hb);
            (xb, gb, hb)
        };
        let b0 = boundary(&self.spec.q0, &self.spec.v0);
        let bf = boundary(&self.spec.qf, &self.spec.vf);
        let local = Arc::new(Local { z: z.to_vec(), x, g, h, b0, bf });
        *self.cache.lock().unwrap_or_else(|e| e.into_inner()) = Some(local.clone());
        Ok(local)
    }

    /// `J = (s/K) sum_k sum_a U_ka^2`.
    pub fn objective(&self, z: &[f64]) -> Result<f64> {
        self.check_z(z)?;
        let l = &self.layout;
        let sum: f64 = z[l.u()..l.tf()].iter().map(|u| u * u).sum();
        Ok(self.s(z) / l.n_steps as f64 * sum)
    }

    pub fn gradient(&self, z: &[f64]) -> Result<Vec<f64>> {
        self.check_z(z)?;
        let l = &self.layout;
        let kf = l.n_steps as f64;
        let s = self.s(z);
        let mut g = vec![0.0; l.n_vars()];
        let mut sum = 0.0;
        for i in l.u()..l.tf() {
            g[i] = 2.0 * s * z[i] / kf;
            sum += z[i] * z[i];
        }
        if l.free_tf {
            g[l.tf()] = sum / kf;
        }
        Ok(g)
    }

    pub fn constraints(&self, z: &[f64]) -> Result<Vec<f64>> {
        let loc = self.local(z)?;
        let l = &self.layout;
        let (d, kn) = (l.n_links, l.n_steps);
        let nx = self.step_fn().n_x();
        let half_h = 0.5 * self.s(z) / kn as f64;
        let mut c = vec![0.0; l.n_cons()];
        for k in 0..kn {
            let g = &loc.g[k * nx..(k + 1) * nx];
            for i in 0..d {
                let mut force = self.act_of[i].map_or(0.0, |a| half_h * z[l.ui(k, a)]);
                let b = self.spec.chain.damping()[i];
                if b != 0.0 {
                    force -= 0.5 * b * (z[l.qi(k + 1, i)] - z[l.qi(k, i)]);
                }
                c[l.row_a(k, i)] += g[i] + force;
                c[l.row_b(k, i)] += g[d + i] + force;
            }
        }
        let b = l.boundary();
        for i in 0..d {
            c[b + i] = z[l.qi(0, i)] - self.spec.q0[i];
            c[b + d + i] += loc.b0.1[i];
            c[b + 2 * d + i] = z[l.qi(kn, i)] - self.spec.qf[i];
            c[b + 3 * d + i] -= loc.bf.1[i];
        }
        let p = &z[l.p()..l.n_vars()];
        for (e, (coef, rhs)) in self.spec.equalities.iter().enumerate() {
            c[l.equalities() + e] = crate::linalg::dot(coef, p) - rhs;
        }
        Ok(c)
    }

    /// Jacobian values in the order of [`DmocNlp::jacobian_structure`].
    pub fn jacobian(&self, z: &[f64]) -> Result<Vec<f64>> {
        let loc = self.local(z)?;
        let mut vals = Vec::with_capacity(self.jac.slot.len());
        self.walk_jacobian(Some((z, &loc)), &mut |_, _, v| vals.push(v));
        Ok(self.jac.gather(&vals))
    }

    /// Hessian of `sigma J + lambda . c` (lower triangle) in the order of
    /// [`DmocNlp::hessian_structure`].
    pub fn hessian(&self, z: &[f64], sigma: f64, lambda: &[f64]) -> Result<Vec<f64>> {
        self.check_z(z)?;
        if lambda.len() != self.layout.n_cons() {
            return invalid!("lambda has {} entries, expected {}", lambda.len(), self.layout.n_cons());
        }
        check_finite("lambda", lambda)?;
        check_finite("obj_factor", &[sigma])?;
        let loc = self.local(z)?;
        let mut vals = Vec::with_capacity(self.hess.slot.len());
        self.walk_hessian(Some((z, sigma, lambda, &loc)), &mut |_, _, v| vals.push(v));
        Ok(self.hess.gather(&vals))
    }

    /// The Jacobian entries in a fixed, data-independent order (values 0 without data).
    fn walk_jacobian(&self, data: Option<(&[f64], &Local)>, push: &mut dyn FnMut(usize, usize, f64)) {
        let l = &self.layout;
        let (d, kn, np) = (l.n_links, l.n_steps, l.n_design);
        let nx = self.step_fn().n_x();
        let kf = kn as f64;
        let half_h = data.map_or(0.0, |(z, _)| 0.5 * self.s(z) / kf);
        for k in 0..kn {
            for i in 0..d {
                for (row, hrow) in [(l.row_a(k, i), i), (l.row_b(k, i), d + i)] {
                    let b = self.spec.chain.damping()[i];
                    for c in 0..nx {
                        let mut v = data.map_or(0.0, |(_, loc)| loc.h[k * nx * nx + hrow * nx + c]);
                        // Damping forcing -(b_i/2)(q_{k+1,i} - q_{k,i}).
                        if b != 0.0 && data.is_some() && (c == i || c == d + i) {
                            v += if c == i { 0.5 * b } else { -0.5 * b };
                        }
                        push(row, self.zx(k, c), v);
                    }
                    if let Some(a) = self.act_of[i] {
                        push(row, l.ui(k, a), half_h);
                        if l.free_tf {
                            push(row, l.tf(), data.map_or(0.0, |(z, _)| 0.5 * z[l.ui(k, a)] / kf));
                        }
                    }
                }
            }
        }
        let b = l.boundary();
        for i in 0..d {
            push(b + i, l.qi(0, i), 1.0);
            push(b + 2 * d + i, l.qi(kn, i), 1.0);
            for r in 0..np {
                let nb = d + np;
                push(b + d + i, l.p() + r, data.map_or(0.0, |(_, loc)| loc.b0.2[i * nb + d + r]));
                push(b + 3 * d + i, l.p() + r, data.map_or(0.0, |(_, loc)| -loc.bf.2[i * nb + d + r]));
            }
        }
        for (e, (coef, _)) in self.spec.equalities.iter().enumerate() {
            for r in 0..np {
                push(l.equalities() + e, l.p() + r, coef[r]);
            }
        }
    }

    /// The lower-triangle Hessian entries in a fixed, data-independent order.
    fn walk_hessian(&self, data: Option<(&[f64], f64, &[f64], &Local)>, push: &mut dyn FnMut(usize, usize, f64)) {
        let l = &self.layout;
        let (d, kn, np) = (l.n_links, l.n_steps, l.n_design);
        let f = self.step_fn();
        let nx = f.n_x();
        let kf = kn as f64;
        let mut hw = vec![0.0; nx * nx];
        let mut w = vec![0.0; nx];
        for k in 0..kn {
            if let Some((_, _, lambda, loc)) = data {
                for i in 0..d {
                    w[i] = lambda[l.row_a(k, i)];
                    w[d + i] = lambda[l.row_b(k, i)];
                }
                hess_dir(&f, &loc.x[k * nx..(k + 1) * nx], &w, &mut hw);
            }
            for a in 0..nx {
                for c in 0..nx {
                    let (za, zc) = (self.zx(k, a), self.zx(k, c));
                    if za > zc || a == c {
                        push(za, zc, if data.is_some() { hw[a * nx + c] } else { 0.0 });
                    }
                }
            }
        }
        // U: the cost's diagonal and, with free tf, the (tf, U) cross terms of forcing and cost.
        for k in 0..kn {
            for (a, &i) in self.act.iter().enumerate() {
                let ui = l.ui(k, a);
                push(ui, ui, data.map_or(0.0, |(z, sigma, _, _)| 2.0 * sigma * self.s(z) / kf));
                if l.free_tf {
                    let v = data.map_or(0.0, |(z, sigma, lambda, _)| {
                        0.5 * (lambda[l.row_a(k, i)] + lambda[l.row_b(k, i)]) / kf + 2.0 * sigma * z[ui] / kf
                    });
                    push(l.tf(), ui, v);
                }
            }
        }
        // The boundary momenta's dependence on the design lengths.
        if np > 0 {
            let nb = d + np;
            let mut hb = vec![0.0; nb * nb];
            let mut hsum = vec![0.0; np * np];
            if let Some((_, _, lambda, loc)) = data {
                let b = l.boundary();
                for (sign, row0, q, xb) in [(1.0, b + d, &self.spec.q0, &loc.b0.0), (-1.0, b + 3 * d, &self.spec.qf, &loc.bf.0)] {
                    let mut wb = vec![0.0; nb];
                    wb[..d].copy_from_slice(&lambda[row0..row0 + d]);
                    hess_dir(&self.boundary_fn(q), xb, &wb, &mut hb);
                    for r in 0..np {
                        for t in 0..np {
                            hsum[r * np + t] += sign * hb[(d + r) * nb + d + t];
                        }
                    }
                }
            }
            for r in 0..np {
                for t in 0..=r {
                    push(l.p() + r, l.p() + t, hsum[r * np + t]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transcription::testutil::{check_derivatives, Lcg};

    fn spec(design: bool, free_tf: bool, k: usize) -> DmocSpec {
        let chain = Chain::uniform_rods(vec![1.0, 0.5, 0.5], vec![false, true, true], 1.0, 1.0).unwrap();
        let (design, eq) = if design {
            (Design::new(&chain, vec![1, 2]).unwrap(), vec![(vec![1.0, 1.0], 1.0)])
        } else {
            (Design::none(), vec![])
        };
        DmocSpec { chain, design, n_steps: k, q0: vec![0.1, -0.2, 0.3], v0: vec![0.2, 0.1, -0.3], qf: vec![3.0, 0.1, 0.0], vf: vec![-0.1, 0.4, 0.2], free_tf, tf: 2.5, equalities: eq }
    }

    fn random_z(nlp: &DmocNlp, rng: &mut Lcg) -> Vec<f64> {
        let l = nlp.layout();
        let mut z: Vec<f64> = (0..l.n_vars()).map(|_| rng.range(-1.0, 1.0)).collect();
        if l.free_tf {
            z[l.tf()] = rng.range(1.5, 3.0);
        }
        for r in 0..l.n_design {
            z[l.p() + r] = rng.range(0.3, 0.7);
        }
        z
    }

    fn check(nlp: &DmocNlp, seed: u64) {
        let mut rng = Lcg(seed);
        let nc = nlp.layout().n_cons();
        let z = random_z(nlp, &mut rng);
        let lambda: Vec<f64> = (0..nc).map(|_| rng.range(-1.0, 1.0)).collect();
        let sigma = rng.range(0.5, 2.0);
        check_derivatives(nlp, &z, &lambda, sigma, "dmoc");
    }

    #[test]
    fn derivatives_match_finite_differences() {
        for (s, &(design, free)) in [(false, false), (false, true), (true, true), (true, false)].iter().enumerate() {
            let nlp = DmocNlp::new(spec(design, free, 5)).unwrap();
            check(&nlp, 31 + s as u64);
        }
    }

    #[test]
    fn derivatives_with_damping_match_finite_differences() {
        for (s, &(design, free)) in [(false, false), (false, true), (true, true), (true, false)].iter().enumerate() {
            let mut sp = spec(design, free, 5);
            sp.chain = sp.chain.with_damping(&[0.6, 0.0, 0.45]).unwrap();
            let nlp = DmocNlp::new(sp).unwrap();
            check(&nlp, 71 + s as u64);
        }
    }

    /// The damped carriage `m x'' = u - b x'` (closed form): the forced DEL rows on the exact
    /// solution are `O(h^3)` (midpoint rule), far below the damping force's share `h b v` that
    /// an undamped DMOC would leave.
    #[test]
    fn rows_are_small_on_the_damped_carriage() {
        let (m, b, u, v0, tf, k) = (2.0, 1.5, 0.8, -0.6, 1.7, 200);
        let carriage = Chain::new(vec![0.0], vec![m], vec![0.0], vec![0.0], crate::mechanics::Joint::parse("P").unwrap(), vec![true], 1.0).unwrap();
        let vinf = u / b;
        let x = |t: f64| vinf * t + (v0 - vinf) * (m / b) * (1.0 - (-b * t / m).exp());
        let h = tf / k as f64;
        for damped in [true, false] {
            let chain = if damped { carriage.with_damping(&[b]).unwrap() } else { carriage.clone() };
            let sp = DmocSpec { chain, design: Design::none(), n_steps: k, q0: vec![0.0], v0: vec![v0], qf: vec![x(tf)], vf: vec![0.0], free_tf: false, tf, equalities: vec![] };
            let nlp = DmocNlp::new(sp).unwrap();
            let l = nlp.layout().clone();
            let mut z = vec![0.0; l.n_vars()];
            for j in 0..=k {
                z[l.qi(j, 0)] = x(j as f64 * h);
            }
            for j in 0..k {
                z[l.ui(j, 0)] = u;
            }
            let c = nlp.constraints(&z).unwrap();
            let worst = c[..l.n_dynamics()].iter().fold(0.0_f64, |a, r| a.max(r.abs()));
            if damped {
                assert!(worst < 10.0 * h.powi(3), "damped DMOC rows {worst:e} on the exact solution (h = {h})");
            } else {
                assert!(worst > 0.1 * h * b * vinf.abs(), "undamped DMOC rows vanish ({worst:e}) on a damped solution");
            }
        }
    }

    /// A discrete trajectory generated by the forced DEL itself (solved step by step with
    /// Newton on the exact step Hessian) satisfies every dynamics row to rounding.
    #[test]
    fn rows_vanish_on_a_discrete_trajectory() {
        let chain = Chain::uniform_rods(vec![1.0, 1.0], vec![false, true], 1.0, 1.0).unwrap();
        let k = 40;
        let tf = 2.0;
        let mut s = DmocSpec { chain, design: Design::none(), n_steps: k, q0: vec![0.3, -0.2], v0: vec![0.0; 2], qf: vec![0.0; 2], vf: vec![0.0; 2], free_tf: false, tf, equalities: vec![] };
        let nlp0 = DmocNlp::new(s.clone()).unwrap();
        let f = nlp0.step_fn();
        let u: Vec<f64> = (0..k).map(|j| 0.3 * (j as f64 / k as f64 * 3.0).sin()).collect();
        let hh = tf / k as f64;
        // Step 0 from the discrete Legendre transform, then the DEL: solve for q_{k+1}.
        let mut q = vec![s.q0.clone()];
        let mut p_prev = {
            let b = nlp0.boundary_fn(&s.q0);
            let (mut g, mut h) = (vec![0.0; 2], vec![0.0; 4]);
            grad_hess(&b, &s.v0, &mut g, &mut h);
            g
        };
        for j in 0..k {
            // Solve D1 L_d(q_j, x) + (h/2) u_j + p_prev = 0 for x, where p_prev = momentum at q_j.
            let qj = q[j].clone();
            let mut x = qj.clone();
            let force = [0.0, 0.5 * hh * u[j]];
            for _ in 0..30 {
                let xin = [qj[0], qj[1], x[0], x[1]];
                let (mut g, mut h) = (vec![0.0; 4], vec![0.0; 16]);
                grad_hess(&f, &xin, &mut g, &mut h);
                let r = [g[0] + force[0] + p_prev[0], g[1] + force[1] + p_prev[1]];
                let a = crate::linalg::Mat::from_fn(2, 2, |i, c| h[i * 4 + 2 + c]);
                let dx = crate::linalg::lu_solve(&a, &r).unwrap();
                x[0] -= dx[0];
                x[1] -= dx[1];
            }
            let xin = [qj[0], qj[1], x[0], x[1]];
            let (mut g, mut h) = (vec![0.0; 4], vec![0.0; 16]);
            grad_hess(&f, &xin, &mut g, &mut h);
            p_prev = vec![g[2] + force[0], g[3] + force[1]];
            q.push(x);
        }
        s.qf = q[k].clone();
        s.vf = {
            // v with L_v(qf, vf) = p_K: M(qf) vf = p_K.
            let mut m = vec![0.0; 4];
            crate::mechanics::mass_matrix(&s.chain, &s.qf, &mut m).unwrap();
            crate::linalg::cholesky_solve(&m, 2, &p_prev).unwrap()
        };
        let nlp = DmocNlp::new(s).unwrap();
        let l = nlp.layout().clone();
        let mut z = vec![0.0; l.n_vars()];
        for (j, qj) in q.iter().enumerate() {
            z[l.qi(j, 0)] = qj[0];
            z[l.qi(j, 1)] = qj[1];
        }
        for j in 0..k {
            z[l.ui(j, 0)] = u[j];
        }
        let c = nlp.constraints(&z).unwrap();
        let worst = c.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        assert!(worst < 1e-12, "max row {worst:e}");
        // Cost: sum_k h u_k^2.
        let want: f64 = u.iter().map(|x| hh * x * x).sum();
        assert!((nlp.objective(&z).unwrap() - want).abs() < 1e-14);
    }

    #[test]
    fn bad_specs_are_errors() {
        let mut s = spec(false, true, 1);
        assert!(matches!(DmocNlp::new(s.clone()), Err(crate::Error::InvalidArgument(m)) if m.contains("steps")));
        s.n_steps = 4;
        s.v0 = vec![0.0];
        assert!(matches!(DmocNlp::new(s.clone()), Err(crate::Error::InvalidArgument(m)) if m.contains("v0")));
        let nlp = DmocNlp::new(spec(false, true, 4)).unwrap();
        assert!(nlp.constraints(&[0.0; 2]).is_err());
        let mut z = vec![0.0; nlp.layout().n_vars()];
        z[nlp.layout().tf()] = -1.0;
        assert!(nlp.constraints(&z).is_err());
    }
}
