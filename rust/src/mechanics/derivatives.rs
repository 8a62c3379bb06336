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
use num_dual::{Dual64, DualNum, HyperDual64, HyperHyperDual64};

/// Checked batch dimensions: `(n_nodes, d, n_p)`.
pub(crate) fn batch_dims(chain: &Chain, design: &Design, q: &[f64], v: &[f64], p: &[f64]) -> Result<(usize, usize, usize)> {
    let d = chain.n_links();
    if q.len() % d != 0 {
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
