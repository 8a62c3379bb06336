//! Node-wise derivative kernels of the chain Lagrangian, batched over `N` nodes.
//!
//! Layout: node-major arrays, `q[i*d + k]` (`d = n_links`); per node the variables are
//! `y = (q (d), v (d), p (n_p))` with `p` the design lengths ([`Design`]), `n_y = 2d + n_p`;
//! `p` is the same at every node. Hessians are `n_y x n_y`, row-major, per node.
//!
//! All derivatives are exact (forward-mode automatic differentiation with `num-dual` through the
//! one generic [`Chain::lagrangian_t`]):
//! - [`first_order`]: `Dual64`, one sweep per variable;
//! - [`second_order`]: `HyperDual64`, one sweep per pair `a <= b` gives `L_ab`, and the gradient
//!   from the diagonal sweeps;
//! - [`third_contracted`]: `HyperHyperDual64` with `eps1 = e_a`, `eps2 = e_b`, `eps3 = w`: its
//!   `eps1eps2eps3` part is `sum_c L_abc w_c`, the Hessian of `y -> grad L(y) . w`.
//!
//! - [`tip_second_order`]: a link's end point and its exact first and second derivatives over
//!   `(q, p)`, for path constraints on link tips.
//!
//! The only allocations are one workspace per call (not per node).

use super::chain::{Chain, Design};
use crate::ad::{upper_pairs, Inputs, Seed2};
use crate::error::{check_finite, Result};
use crate::invalid;
use num_dual::{Dual, Dual64, DualNum, HyperDual, HyperDual64, HyperHyperDual64};

/// Checked batch dimensions: `(n_nodes, d, n_p)`.
pub(crate) fn batch_dims(chain: &Chain, design: &Design, q: &[f64], v: &[f64], p: &[f64]) -> Result<(usize, usize, usize)> {
    let d = chain.n_links();
    if !q.len().is_multiple_of(d) {
        return invalid!("q has {} entries, not a multiple of n_links = {d}", q.len());
    }
    if v.len() != q.len() {
        return invalid!("v has {} entries, expected {} (as q)", v.len(), q.len());
    }
    if p.len() != design.len() {
        return invalid!("p has {} entries, expected {} (one per design link)", p.len(), design.len());
    }
    if let Some(&i) = design.links().iter().find(|&&i| i >= d) {
        return invalid!("design link {i} is out of range for a chain of {d} links");
    }
    check_finite("q", q)?;
    check_finite("v", v)?;
    check_finite("p", p)?;
    Ok((q.len() / d, d, p.len()))
}

pub(crate) fn check_out(what: &str, got: usize, want: usize) -> Result<()> {
    if got != want {
        return invalid!("{what} has {got} entries, expected {want}");
    }
    Ok(())
}

/// Per-call buffers of one number type: `q`, `v` and the lengths (with the design lengths in
/// place), so that variable `a` of `y` lives in exactly one slot.
struct Work<'c, T> {
    chain: &'c Chain,
    links: &'c [usize],
    d: usize,
    q: Vec<T>,
    v: Vec<T>,
    l: Vec<T>,
    trig: Vec<(f64, f64)>,
    var: Vec<bool>,
}

impl<'c, T: DualNum<Primitive = f64> + Copy> Work<'c, T> {
    fn new(chain: &'c Chain, design: &'c Design, p: &[f64]) -> Self {
        let d = chain.n_links();
        let mut l: Vec<T> = chain.lengths().iter().map(|&x| T::from(x)).collect();
        for (j, &i) in design.links().iter().enumerate() {
            l[i] = T::from(p[j]);
        }
        let mut var = vec![false; d];
        for &i in design.links() {
            var[i] = true;
        }
        Work { chain, links: design.links(), d, q: vec![T::from(0.0); d], v: vec![T::from(0.0); d], l, trig: vec![(0.0, 1.0); d], var }
    }

    /// Loads the real parts of one node.
    #[inline]
    fn load(&mut self, q: &[f64], v: &[f64]) {
        for k in 0..self.d {
            self.q[k] = T::from(q[k]);
            self.v[k] = T::from(v[k]);
        }
        self.chain.trig(q, &mut self.trig);
    }

    #[inline(always)]
    fn slot(&mut self, a: usize) -> &mut T {
        let d = self.d;
        if a < d {
            &mut self.q[a]
        } else if a < 2 * d {
            &mut self.v[a - d]
        } else {
            &mut self.l[self.links[a - 2 * d]]
        }
    }

    #[inline(always)]
    fn eval(&self) -> T {
        let (kin, pot) = self.chain.energies_trig_t(&self.q, &self.v, &self.l, &self.var, &self.trig);
        kin - pot
    }
}

impl<T: DualNum<Primitive = f64> + Copy + Seed2> Inputs for Work<'_, T> {
    type Num = T;
    #[inline(always)]
    fn input(&mut self, i: usize) -> &mut T {
        self.slot(i)
    }
}

/// The tip's inputs `y = (q, p)`: the Lagrangian workspace's slots without `v`.
struct TipInputs<'w, 'c> {
    w: &'w mut Work<'c, HyperDual64>,
}

impl Inputs for TipInputs<'_, '_> {
    type Num = HyperDual64;
    #[inline(always)]
    fn input(&mut self, i: usize) -> &mut HyperDual64 {
        let d = self.w.d;
        self.w.slot(if i < d { i } else { i + d })
    }
}

/// `L` and its gradient over `y` at every node (`out_l`: `N`, `out_grad`: `N n_y`); for
/// residuals, where the Hessian is not needed.
pub fn first_order(chain: &Chain, design: &Design, q: &[f64], v: &[f64], p: &[f64], out_l: &mut [f64], out_grad: &mut [f64]) -> Result<()> {
    let (n, d, n_p) = batch_dims(chain, design, q, v, p)?;
    let ny = 2 * d + n_p;
    check_out("out_l", out_l.len(), n)?;
    check_out("out_grad", out_grad.len(), n * ny)?;
    let mut w = Work::<Dual64>::new(chain, design, p);
    for i in 0..n {
        w.load(&q[i * d..(i + 1) * d], &v[i * d..(i + 1) * d]);
        let g = &mut out_grad[i * ny..(i + 1) * ny];
        for a in 0..ny {
            w.slot(a).eps = 1.0;
            let r = w.eval();
            w.slot(a).eps = 0.0;
            g[a] = r.eps;
            if a == 0 {
                out_l[i] = r.re;
            }
        }
    }
    Ok(())
}

/// `L`, gradient (`n_y`) and full Hessian (`n_y x n_y`, row-major) of `L` at every node.
/// `out_l`: `N`, `out_grad`: `N n_y`, `out_hess`: `N n_y^2`.
pub fn second_order(
    chain: &Chain,
    design: &Design,
    q: &[f64],
    v: &[f64],
    p: &[f64],
    out_l: &mut [f64],
    out_grad: &mut [f64],
    out_hess: &mut [f64],
) -> Result<()> {
    let (n, d, n_p) = batch_dims(chain, design, q, v, p)?;
    let ny = 2 * d + n_p;
    check_out("out_l", out_l.len(), n)?;
    check_out("out_grad", out_grad.len(), n * ny)?;
    check_out("out_hess", out_hess.len(), n * ny * ny)?;
    let mut w = Work::<HyperDual64>::new(chain, design, p);
    for i in 0..n {
        w.load(&q[i * d..(i + 1) * d], &v[i * d..(i + 1) * d]);
        let g = &mut out_grad[i * ny..(i + 1) * ny];
        let h = &mut out_hess[i * ny * ny..(i + 1) * ny * ny];
        let l = &mut out_l[i];
        upper_pairs(&mut w, ny, |w| w.eval(), |a, b, r| {
            h[a * ny + b] = r.eps1eps2;
            h[b * ny + a] = r.eps1eps2;
            if b == a {
                g[a] = r.eps1;
                if a == 0 {
                    *l = r.re;
                }
            }
        });
    }
    Ok(())
}

/// For directions `w_i` (`n_y` per node, node-major): the Hessian over `y` of
/// `y -> grad L(y) . w_i`, i.e. `H_ab = sum_c L_abc(y_i) w_ic`, `n_y x n_y` per node
/// (`out_hess`: `N n_y^2`). This is the per-node block of the NLP Lagrangian's Hessian
/// (docs/theory.md §5) with `w_i = (mu_i, nu_i, ...)`.
pub fn third_contracted(chain: &Chain, design: &Design, q: &[f64], v: &[f64], p: &[f64], w: &[f64], out_hess: &mut [f64]) -> Result<()> {
    let (n, d, n_p) = batch_dims(chain, design, q, v, p)?;
    let ny = 2 * d + n_p;
    check_out("w", w.len(), n * ny)?;
    check_finite("w", w)?;
    check_out("out_hess", out_hess.len(), n * ny * ny)?;
    let mut wk = Work::<HyperHyperDual64>::new(chain, design, p);
    for i in 0..n {
        wk.load(&q[i * d..(i + 1) * d], &v[i * d..(i + 1) * d]);
        let wi = &w[i * ny..(i + 1) * ny];
        for c in 0..ny {
            wk.slot(c).eps3 = wi[c];
        }
        let h = &mut out_hess[i * ny * ny..(i + 1) * ny * ny];
        upper_pairs(&mut wk, ny, |w| w.eval(), |a, b, r| {
            h[a * ny + b] = r.eps1eps2eps3;
            h[b * ny + a] = r.eps1eps2eps3;
        });
        // eps3 of the design slots persists across nodes in `l`: reset them.
        for c in 2 * d..ny {
            wk.slot(c).eps3 = 0.0;
        }
    }
    Ok(())
}

/// [`second_order`] and [`third_contracted`] in one pass, for the cost of the latter alone
/// (the `HyperHyperDual64` sweeps carry `L`, `L_a` and `L_ab` in their `re`, `eps1` and
/// `eps1eps2` parts). Same layouts as the two.
#[allow(clippy::too_many_arguments)]
pub fn second_and_third(
    chain: &Chain,
    design: &Design,
    q: &[f64],
    v: &[f64],
    p: &[f64],
    w: &[f64],
    out_l: &mut [f64],
    out_grad: &mut [f64],
    out_hess: &mut [f64],
    out_third: &mut [f64],
) -> Result<()> {
    let (n, d, n_p) = batch_dims(chain, design, q, v, p)?;
    let ny = 2 * d + n_p;
    check_out("w", w.len(), n * ny)?;
    check_finite("w", w)?;
    check_out("out_l", out_l.len(), n)?;
    check_out("out_grad", out_grad.len(), n * ny)?;
    check_out("out_hess", out_hess.len(), n * ny * ny)?;
    check_out("out_third", out_third.len(), n * ny * ny)?;
    let mut wk = Work::<HyperHyperDual64>::new(chain, design, p);
    for i in 0..n {
        wk.load(&q[i * d..(i + 1) * d], &v[i * d..(i + 1) * d]);
        let wi = &w[i * ny..(i + 1) * ny];
        for c in 0..ny {
            wk.slot(c).eps3 = wi[c];
        }
        let g = &mut out_grad[i * ny..(i + 1) * ny];
        let h = &mut out_hess[i * ny * ny..(i + 1) * ny * ny];
        let t = &mut out_third[i * ny * ny..(i + 1) * ny * ny];
        let l = &mut out_l[i];
        upper_pairs(&mut wk, ny, |w| w.eval(), |a, b, r| {
            h[a * ny + b] = r.eps1eps2;
            h[b * ny + a] = r.eps1eps2;
            t[a * ny + b] = r.eps1eps2eps3;
            t[b * ny + a] = r.eps1eps2eps3;
            if b == a {
                g[a] = r.eps1;
                if a == 0 {
                    *l = r.re;
                }
            }
        });
        for c in 2 * d..ny {
            wk.slot(c).eps3 = 0.0;
        }
    }
    Ok(())
}

/// The second-order adjoint data of the forward dynamics at `N` nodes (docs/theory.md §4,
/// "Derivatives of the forward dynamics"). For directions `mu` and accelerations `a` (`d` per
/// node, node-major, held fixed):
/// - `out_psi` (`N n_y^2`): the Hessian over `y = (q, v, p)` of
///   `psi(y) = mu . (L_q - L_vq v - L_vv a)`, the Euler–Lagrange residual at frozen `q'' = a`
///   weighted by `mu`;
/// - `out_n` (`N d n_y`, row-major per node): `N_kj = d (M(q, p) mu)_k / d y_j` (zero on the `v`
///   columns, since `M = L_vv` does not depend on `v`).
///
/// With `mu = M^{-1} lambda` and `A = da/dy` the Hessian of `lambda . a` over `y` is
/// `Psi - N^T A - A^T N`.
///
/// How: `N` and `D_mu M` (the derivative of `M` along `q' = mu`) by `Dual64` sweeps of `M`
/// (polarization of the kinetic energy, one sweep per `(q, p)` input). `psi` is quadratic in `v`,
/// `psi = v^T (D_mu M) v / 2 - v^T N_q v + (terms without v)`, so its `v`-`v` block is
/// `D_mu M - N_q - N_q^T` without a sweep. The other pairs (a `(q, p)` input with any input) by one
/// `HyperDual64` sweep each; inside it the two directional derivatives
/// `mu . L_q = d/de L(q + e mu, v)` (a nested `Dual`) and
/// `mu . (L_vq v + L_vv a) = d^2/de1 de2 L(q + e2 v, v + e1 mu + e2 a)` (a nested `HyperDual`).
/// One workspace per call; no allocation per node.
#[allow(clippy::too_many_arguments)]
pub fn adjoint_second(
    chain: &Chain,
    design: &Design,
    q: &[f64],
    v: &[f64],
    p: &[f64],
    mu: &[f64],
    a: &[f64],
    out_psi: &mut [f64],
    out_n: &mut [f64],
) -> Result<()> {
    let (n, d, n_p) = batch_dims(chain, design, q, v, p)?;
    let ny = 2 * d + n_p;
    check_out("mu", mu.len(), n * d)?;
    check_out("a", a.len(), n * d)?;
    check_finite("mu", mu)?;
    check_finite("a", a)?;
    check_out("out_psi", out_psi.len(), n * ny * ny)?;
    check_out("out_n", out_n.len(), n * d * ny)?;
    type O = HyperDual64;
    let zero = O::from(0.0);
    let mut w = Work::<O>::new(chain, design, p);
    let nl = w.l.len();
    let mut q1 = vec![Dual::<O>::from_re(zero); d];
    let mut v1 = vec![Dual::<O>::from_re(zero); d];
    let mut l1 = vec![Dual::<O>::from_re(zero); nl];
    let mut q2 = vec![HyperDual::<O>::from_re(zero); d];
    let mut v2 = vec![HyperDual::<O>::from_re(zero); d];
    let mut l2 = vec![HyperDual::<O>::from_re(zero); nl];
    // First-order buffers for M's derivatives: M(q + e dq, p + e dp) by polarization.
    let mut qm = vec![Dual64::from(0.0); d];
    let mut em = vec![Dual64::from(0.0); d];
    let mut lm = vec![Dual64::from(0.0); nl];
    let mut kj = vec![Dual64::from(0.0); d];
    let mut dm = vec![0.0; d * d];
    let is_v = |b: usize| (d..2 * d).contains(&b);
    for i in 0..n {
        w.load(&q[i * d..(i + 1) * d], &v[i * d..(i + 1) * d]);
        let (mi, ai) = (&mu[i * d..(i + 1) * d], &a[i * d..(i + 1) * d]);
        let psi = &mut out_psi[i * ny * ny..(i + 1) * ny * ny];
        let nm = &mut out_n[i * d * ny..(i + 1) * d * ny];
        nm.iter_mut().for_each(|x| *x = 0.0);
        // dM along one input direction (column `col` of y, or q along mu when `col == None`),
        // into `dm`; `M = kinetic energy's polarization` (quadratic in the velocity).
        let mut dmass = |col: Option<usize>, dm: &mut [f64]| {
            for k in 0..d {
                qm[k] = Dual64::new(q[i * d + k], if col.is_none() { mi[k] } else if col == Some(k) { 1.0 } else { 0.0 });
            }
            for j in 0..nl {
                lm[j] = Dual64::from(w.l[j].re);
            }
            if let Some(c) = col.filter(|&c| c >= 2 * d) {
                lm[w.links[c - 2 * d]].eps = 1.0;
            }
            for j in 0..d {
                em[j] = Dual64::from(1.0);
                kj[j] = chain.energies_trig_t(&qm, &em, &lm, &w.var, &w.trig).0;
                dm[j * d + j] = 2.0 * kj[j].eps;
                for k in 0..j {
                    em[k] = Dual64::from(1.0);
                    let kjk = chain.energies_trig_t(&qm, &em, &lm, &w.var, &w.trig).0;
                    em[k] = Dual64::from(0.0);
                    let x = (kjk - kj[j] - kj[k]).eps;
                    dm[j * d + k] = x;
                    dm[k * d + j] = x;
                }
                em[j] = Dual64::from(0.0);
            }
        };
        for c in (0..d).chain(2 * d..ny) {
            dmass(Some(c), &mut dm);
            for l in 0..d {
                nm[l * ny + c] = (0..d).map(|k| dm[l * d + k] * mi[k]).sum();
            }
        }
        // The v-v block: psi = v^T (D_mu M) v / 2 - v^T N_q v + (terms without v).
        dmass(None, &mut dm);
        for l in 0..d {
            for m in 0..d {
                psi[(d + l) * ny + d + m] = dm[l * d + m] - nm[l * ny + m] - nm[m * ny + l];
            }
        }
        // The pairs with a (q, p) input first: one hyper-dual sweep each.
        for ia in (0..d).chain(2 * d..ny) {
            w.slot(ia).eps1 = 1.0;
            for ib in 0..ny {
                if !is_v(ib) && ib < ia {
                    continue;
                }
                w.slot(ib).eps2 = 1.0;
                for j in 0..nl {
                    l1[j] = Dual::from_re(w.l[j]);
                    l2[j] = HyperDual::from_re(w.l[j]);
                }
                for k in 0..d {
                    q1[k] = Dual::new(w.q[k], O::from(mi[k]));
                    v1[k] = Dual::from_re(w.v[k]);
                    q2[k] = HyperDual::new(w.q[k], zero, w.v[k], zero);
                    v2[k] = HyperDual::new(w.v[k], O::from(mi[k]), O::from(ai[k]), zero);
                }
                let (k1, p1) = chain.energies_trig_t(&q1, &v1, &l1, &w.var, &w.trig);
                let (k2, p2) = chain.energies_trig_t(&q2, &v2, &l2, &w.var, &w.trig);
                let h = (k1 - p1).eps.eps1eps2 - (k2 - p2).eps1eps2.eps1eps2;
                psi[ia * ny + ib] = h;
                psi[ib * ny + ia] = h;
                w.slot(ib).eps2 = 0.0;
            }
            w.slot(ia).eps1 = 0.0;
        }
    }
    Ok(())
}

/// Link `link`'s end point `(x, y)`, its gradient and Hessian over `y = (q (d), p (n_p))` at every
/// node (`m = d + n_p`; `out_x`: `2 N` as `(x, y)` per node, `out_grad`: `2 N m`, `out_hess`:
/// `2 N m^2`, row-major per coordinate), exact by `HyperDual64` sweeps over the pairs `a <= b`
/// through [`Chain::tip_t`]. The tip does not depend on `v`.
pub fn tip_second_order(
    chain: &Chain,
    design: &Design,
    link: usize,
    q: &[f64],
    p: &[f64],
    out_x: &mut [f64],
    out_grad: &mut [f64],
    out_hess: &mut [f64],
) -> Result<()> {
    let (n, d, n_p) = batch_dims(chain, design, q, q, p)?;
    if link >= d {
        return invalid!("link {link} is out of range for a chain of {d} links");
    }
    let m = d + n_p;
    check_out("out_x", out_x.len(), 2 * n)?;
    check_out("out_grad", out_grad.len(), 2 * n * m)?;
    check_out("out_hess", out_hess.len(), 2 * n * m * m)?;
    // The Lagrangian's workspace; the tip's variables are `y = (q, p)`, i.e. its slots without `v`.
    let mut w = Work::<HyperDual64>::new(chain, design, p);
    let zero_v = vec![0.0; d];
    for i in 0..n {
        w.load(&q[i * d..(i + 1) * d], &zero_v);
        upper_pairs(&mut TipInputs { w: &mut w }, m, |t| chain.tip_t(&t.w.q, &t.w.l, link), |a, b, (x, y)| {
            for (c, r) in [x, y].iter().enumerate() {
                let h = &mut out_hess[(2 * i + c) * m * m..(2 * i + c + 1) * m * m];
                h[a * m + b] = r.eps1eps2;
                h[b * m + a] = r.eps1eps2;
                if b == a {
                    out_grad[(2 * i + c) * m + a] = r.eps1;
                    out_x[2 * i + c] = r.re;
                }
            }
        });
    }
    Ok(())
}
