//! Point-wise derivative kernels of the transcriptions, by forward-mode AD (num-dual) through the
//! one generic [`Chain::lagrangian_t`].
//!
//! **Collocation points** (`pmoc`, `dae`, `galerkin`). At one evaluation point the local
//! variables are `x = (q (d), X (d), s, p)` with `X` the reference-time derivative (`X = D_tau q`
//! at the point), `s = tf` (present only when `tf` is free) and `p` the design lengths; the
//! physical velocity is `v = 2 X / (f s)` (see below). The residual channels are
//! `F_q = alpha(s) L_q(q, v, p)` and `F_v = L_v(q, v, p)` with `alpha(s) = sign * f * s / 2`,
//! where `f` is the point's segment length as a fraction of `tf` (1 for one segment) and the
//! velocity is `v = 2 X / (f s)`.
//! [`Collocation::jacobian`] returns `F` and `dF/dx`; [`Collocation::hessian`] returns the Hessian
//! over `x` of `mu . F_q + nu . F_v = d/de L(q + e alpha(s) mu, v + e nu, p) |_{e=0}`, i.e. third
//! derivatives of `L` contracted with the multiplier direction (docs/theory.md §5).
//!
//! **ODE nodes** (`ode`). Local variables `x = (q (d), v (d), u_act (n_act), p)`; the function is
//! the forward dynamics `a(x) = M(q)^{-1} (u - B v + L_q - L_vq v)` (`B` the chain's damping). `M`, `L_q` and `L_vq v` are
//! obtained from `L` alone, using that a chain's `L` is a quadratic form in `v` minus a potential:
//! `M_jk = L(q, e_j + e_k) - L(q, e_j) - L(q, e_k) + L(q, 0)`,
//! `(M(q) v)_j = L(q, v + e_j) - L(q, v) - L(q, e_j) + L(q, 0)`, and `L_vq v = d/de (M(q + e v) v)`.
//! First derivatives by `Dual64` sweeps, the Hessian of `lambda . a` by `HyperDual64` sweeps
//! (with a nested `Dual` inside for `L_q`).

#[cfg(test)]
use crate::ad::try_upper_pairs;
use crate::error::{Error, Result};
use crate::mechanics::chain::{Chain, Design};
use crate::mechanics::derivatives::{first_order, second_order};
#[cfg(test)]
use num_dual::Dual64;
use num_dual::{Dual, DualNum, HyperDual64, HyperHyperDual64};

/// Lengths of the chain with the design links replaced by `p`.
fn lengths_t<T: DualNum<Primitive = f64> + Copy>(chain: &Chain, links: &[usize], p: &[T]) -> Vec<T> {
    let mut l: Vec<T> = chain.lengths().iter().map(|&x| T::from(x)).collect();
    for (&i, &pi) in links.iter().zip(p) {
        l[i] = pi;
    }
    l
}

/// Context of the collocation kernels.
pub struct Collocation<'a> {
    pub chain: &'a Chain,
    pub links: &'a [usize],
    /// `+1` for `pmoc`/`galerkin`, `-1` for `dae`.
    pub sign: f64,
    pub free_tf: bool,
}

impl Collocation<'_> {
    pub fn d(&self) -> usize {
        self.chain.n_links()
    }
    pub fn n_x(&self) -> usize {
        2 * self.d() + usize::from(self.free_tf) + self.links.len()
    }
    fn s_index(&self) -> Option<usize> {
        self.free_tf.then(|| 2 * self.d())
    }

    /// Values `(F_q, F_v)` at `m` points (`f`: `m x 2d`), from one gradient sweep of the
    /// mechanics kernel: `q`, `xv` are the points' `q` and `X` (`m x d`, node-major).
    #[allow(clippy::too_many_arguments)]
    pub fn values(&self, design: &Design, q: &[f64], xv: &[f64], s: f64, scale: f64, p: &[f64], f: &mut [f64]) -> Result<()> {
        let d = self.d();
        let m = q.len() / d;
        let ny = 2 * d + p.len();
        let c = 2.0 / (scale * s);
        let v: Vec<f64> = xv.iter().map(|x| x * c).collect();
        let mut l = vec![0.0; m];
        let mut grad = vec![0.0; m * ny];
        first_order(self.chain, design, q, &v, p, &mut l, &mut grad)?;
        let alpha = self.sign * 0.5 * scale * s;
        for i in 0..m {
            for k in 0..d {
                f[i * 2 * d + k] = alpha * grad[i * ny + k];
                f[i * 2 * d + d + k] = grad[i * ny + d + k];
            }
        }
        Ok(())
    }

    /// The Jacobian `dF/dx` (`m x 2d x n_x`, row-major per point) at `m` points, from the
    /// Hessian of `L` over `y = (q, v, p)` (mechanics kernel) and the chain rule through
    /// `v = 2 X / (f s)` and `alpha(s) = sign f s / 2`:
    /// `dF_q/dq = alpha L_qq`, `dF_q/dX = alpha L_qv c`, `dF_q/ds = alpha' L_q - alpha L_qv v / s`,
    /// `dF_v/dq = L_vq`, `dF_v/dX = L_vv c`, `dF_v/ds = -L_vv v / s`, `c = 2 / (f s)`.
    #[allow(clippy::too_many_arguments)]
    pub fn jacobian_batch(&self, design: &Design, q: &[f64], xv: &[f64], s: f64, scale: f64, p: &[f64], jac: &mut [f64]) -> Result<()> {
        let d = self.d();
        let m = q.len() / d;
        let np = p.len();
        let ny = 2 * d + np;
        let nx = self.n_x();
        let c = 2.0 / (scale * s);
        let v: Vec<f64> = xv.iter().map(|x| x * c).collect();
        let mut l = vec![0.0; m];
        let mut grad = vec![0.0; m * ny];
        let mut hess = vec![0.0; m * ny * ny];
        second_order(self.chain, design, q, &v, p, &mut l, &mut grad, &mut hess)?;
        let alpha = self.sign * 0.5 * scale * s;
        let dalpha = self.sign * 0.5 * scale;
        for i in 0..m {
            let h = |a: usize, b: usize| hess[i * ny * ny + a * ny + b];
            let vi = &v[i * d..(i + 1) * d];
            let out = &mut jac[i * 2 * d * nx..(i + 1) * 2 * d * nx];
            for k in 0..d {
                for (row, ya, scale_row) in [(k, k, alpha), (d + k, d + k, 1.0)] {
                    let r = &mut out[row * nx..(row + 1) * nx];
                    for l in 0..d {
                        r[l] = scale_row * h(ya, l);
                        r[d + l] = scale_row * h(ya, d + l) * c;
                    }
                    if self.free_tf {
                        let dv: f64 = (0..d).map(|l| h(ya, d + l) * vi[l]).sum::<f64>() / s;
                        r[2 * d] = -scale_row * dv + if row < d { dalpha * grad[i * ny + k] } else { 0.0 };
                    }
                    for pr in 0..np {
                        r[nx - np + pr] = scale_row * h(ya, 2 * d + pr);
                    }
                }
            }
        }
        Ok(())
    }

    /// Values `(F_q, F_v)` (2d) and the Jacobian `dF/dx` (2d x n_x, row-major) at one point, by
    /// `HyperDual64` sweeps with `s` among the variables (the reference for
    /// [`Collocation::jacobian_batch`] in the tests).
    /// `x` holds `(q, X, s?, p)`; `tf` is used when `tf` is fixed.
    pub fn jacobian(&self, x: &[f64], tf: f64, scale: f64, f: &mut [f64], jac: &mut [f64]) {
        let d = self.d();
        let nx = self.n_x();
        let si = self.s_index();
        let mut xt = vec![HyperDual64::from(0.0); nx];
        let mut q = vec![HyperDual64::from(0.0); d];
        let mut v = vec![HyperDual64::from(0.0); d];
        for b in 0..2 * d {
            for a in 0..nx {
                for (c, (t, &xv)) in xt.iter_mut().zip(x).enumerate() {
                    *t = HyperDual64::new(xv, if c == a { 1.0 } else { 0.0 }, 0.0, 0.0);
                }
                let s = match si {
                    Some(i) => xt[i],
                    None => HyperDual64::from(tf),
                };
                let p = &xt[nx - self.links.len()..];
                for k in 0..d {
                    q[k] = xt[k];
                    v[k] = xt[d + k] * (2.0 / scale) / s;
                }
                let e2 = HyperDual64::new(0.0, 0.0, 1.0, 0.0);
                if b < d {
                    q[b] += e2 * s * (0.5 * self.sign * scale);
                } else {
                    v[b - d] += e2;
                }
                let l = self.chain.lagrangian_t(&q, &v, &lengths_t(self.chain, self.links, p));
                if a == 0 {
                    f[b] = l.eps2;
                }
                jac[b * nx + a] = l.eps1eps2;
            }
        }
    }

    /// Hessian over `x` (n_x x n_x, row-major, symmetric) of `mu . F_q + nu . F_v` at one point.
    pub fn hessian(&self, x: &[f64], tf: f64, scale: f64, mu: &[f64], nu: &[f64], hess: &mut [f64]) {
        let d = self.d();
        let nx = self.n_x();
        let si = self.s_index();
        let mut xt = vec![HyperHyperDual64::from(0.0); nx];
        let mut q = vec![HyperHyperDual64::from(0.0); d];
        let mut v = vec![HyperHyperDual64::from(0.0); d];
        let e3 = HyperHyperDual64::new(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0);
        for a in 0..nx {
            for b in a..nx {
                for (c, (t, &xv)) in xt.iter_mut().zip(x).enumerate() {
                    let e1 = if c == a { 1.0 } else { 0.0 };
                    let e2 = if c == b { 1.0 } else { 0.0 };
                    *t = HyperHyperDual64::new(xv, e1, e2, 0.0, 0.0, 0.0, 0.0, 0.0);
                }
                let s = match si {
                    Some(i) => xt[i],
                    None => HyperHyperDual64::from(tf),
                };
                let alpha = s * (0.5 * self.sign * scale);
                let p = &xt[nx - self.links.len()..];
                for k in 0..d {
                    q[k] = xt[k] + e3 * alpha * mu[k];
                    v[k] = xt[d + k] * (2.0 / scale) / s + e3 * nu[k];
                }
                let l = self.chain.lagrangian_t(&q, &v, &lengths_t(self.chain, self.links, p));
                hess[a * nx + b] = l.eps1eps2eps3;
                hess[b * nx + a] = l.eps1eps2eps3;
            }
        }
    }
}

/// Context of the ODE kernels.
pub struct OdeNode<'a> {
    pub chain: &'a Chain,
    pub links: &'a [usize],
    /// Indices of the actuated joints.
    pub act: &'a [usize],
}

/// `L(q, v)` for a nested number type.
fn lag<T: DualNum<Primitive = f64> + Copy>(chain: &Chain, q: &[T], v: &[T], l: &[T]) -> T {
    chain.lagrangian_t(q, v, l)
}

/// Forward dynamics `M(q)^{-1} (u - B v + L_q - L_vq v)` written once over the number type
/// (`B = diag(b)` the chain's viscous damping, docs/theory.md §4 "Damping"): the reference form
/// of the `ode` rows' dynamics, differentiated by AD through the solve in the tests of the fast
/// kernels (`ode_kernel`), which compute the same derivatives from the structure `M a = r`.
pub fn accel_t<T: DualNum<Primitive = f64> + Copy>(chain: &Chain, q: &[T], v: &[T], u: &[T], len: &[T]) -> Result<Vec<T>> {
    let d = q.len();
    let zero = T::from(0.0);
    let mut e = vec![zero; d];
    let l0 = lag(chain, q, &e, len);
    let mut lj = vec![zero; d];
    for j in 0..d {
        e[j] = T::from(1.0);
        lj[j] = lag(chain, q, &e, len);
        e[j] = zero;
    }
    let mut m = vec![zero; d * d];
    for j in 0..d {
        m[j * d + j] = (lj[j] - l0) * 2.0;
        for k in 0..j {
            e[j] = T::from(1.0);
            e[k] = T::from(1.0);
            let ljk = lag(chain, q, &e, len);
            e[j] = zero;
            e[k] = zero;
            let mjk = ljk - lj[j] - lj[k] + l0;
            m[j * d + k] = mjk;
            m[k * d + j] = mjk;
        }
    }
    // b = u - B v + L_q - L_vq v, with a nested Dual in the direction of q.
    let dz = Dual::<T>::from_re(zero);
    let vd: Vec<Dual<T>> = v.iter().map(|&x| Dual::from_re(x)).collect();
    let ld: Vec<Dual<T>> = len.iter().map(|&x| Dual::from_re(x)).collect();
    let mut qd: Vec<Dual<T>> = q.iter().map(|&x| Dual::from_re(x)).collect();
    let mut b = u.to_vec();
    for (j, &bj) in chain.damping().iter().enumerate() {
        if bj != 0.0 {
            b[j] -= v[j] * bj;
        }
    }
    for j in 0..d {
        qd[j].eps = T::from(1.0);
        b[j] += lag(chain, &qd, &vd, &ld).eps;
        qd[j].eps = zero;
    }
    // (L_vq v)_j = d/de (M(q + e v) v)_j by polarization.
    let qv: Vec<Dual<T>> = q.iter().zip(v).map(|(&x, &y)| Dual::new(x, y)).collect();
    let mut ed = vec![dz; d];
    let l_0 = lag(chain, &qv, &ed, &ld);
    let l_v = lag(chain, &qv, &vd, &ld);
    let mut vpe = vd.clone();
    for j in 0..d {
        ed[j] = Dual::from_re(T::from(1.0));
        let l_e = lag(chain, &qv, &ed, &ld);
        ed[j] = dz;
        vpe[j].re += T::from(1.0);
        let l_ve = lag(chain, &qv, &vpe, &ld);
        vpe[j].re -= T::from(1.0);
        b[j] -= (l_ve - l_v - l_e + l_0).eps;
    }
    cholesky_solve_t(&m, d, &b)
}

/// Cholesky solve of a small SPD system over a dual number type.
fn cholesky_solve_t<T: DualNum<Primitive = f64> + Copy>(a: &[T], n: usize, b: &[T]) -> Result<Vec<T>> {
    let zero = T::from(0.0);
    let mut l = vec![zero; n * n];
    for j in 0..n {
        let mut dj = a[j * n + j];
        for k in 0..j {
            dj -= l[j * n + k] * l[j * n + k];
        }
        if !(dj.re() > 0.0) || !dj.re().is_finite() {
            return Err(Error::Singular(format!("mass matrix is not positive definite (pivot {j} = {:e})", dj.re())));
        }
        let dj = dj.sqrt();
        l[j * n + j] = dj;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = s / dj;
        }
    }
    let mut y = b.to_vec();
    for i in 0..n {
        for k in 0..i {
            let t = l[i * n + k] * y[k];
            y[i] -= t;
        }
        y[i] /= l[i * n + i];
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            let t = l[k * n + i] * y[k];
            y[i] -= t;
        }
        y[i] /= l[i * n + i];
    }
    Ok(y)
}

impl OdeNode<'_> {
    pub fn d(&self) -> usize {
        self.chain.n_links()
    }
    pub fn n_x(&self) -> usize {
        2 * self.d() + self.act.len() + self.links.len()
    }

    #[cfg(test)]
    fn split<'t, T: DualNum<Primitive = f64> + Copy>(&self, x: &'t [T]) -> (&'t [T], &'t [T], Vec<T>, Vec<T>) {
        let d = self.d();
        let na = self.act.len();
        let mut u = vec![T::from(0.0); d];
        for (a, &k) in self.act.iter().enumerate() {
            u[k] = x[2 * d + a];
        }
        let len = lengths_t(self.chain, self.links, &x[2 * d + na..]);
        (&x[..d], &x[d..2 * d], u, len)
    }

    /// `a(x)` (d) and `da/dx` (d x n_x, row-major), by AD through the solve: the reference the
    /// fast kernels of `ode_kernel` are tested against (test builds only).
    #[cfg(test)]
    pub fn jacobian(&self, x: &[f64], a_out: &mut [f64], jac: &mut [f64]) -> Result<()> {
        let nx = self.n_x();
        let d = self.d();
        let mut xt: Vec<Dual64> = x.iter().map(|&v| Dual64::from(v)).collect();
        for c in 0..nx {
            xt[c].eps = 1.0;
            let (q, v, u, len) = self.split(&xt);
            let acc = accel_t(self.chain, q, v, &u, &len)?;
            xt[c].eps = 0.0;
            for k in 0..d {
                a_out[k] = acc[k].re;
                jac[k * nx + c] = acc[k].eps;
            }
        }
        Ok(())
    }

    /// Hessian over `x` (n_x x n_x, row-major) of `lambda . a(x)`, by AD through the solve (the
    /// reference of `ode_kernel`'s tests; test builds only).
    #[cfg(test)]
    pub fn hessian(&self, x: &[f64], lambda: &[f64], hess: &mut [f64]) -> Result<()> {
        let nx = self.n_x();
        let mut xt: Vec<HyperDual64> = x.iter().map(|&v| HyperDual64::from(v)).collect();
        try_upper_pairs(
            &mut xt,
            nx,
            |xt| {
                let (q, v, u, len) = self.split(xt);
                accel_t(self.chain, q, v, &u, &len)
            },
            |a, b, acc| {
                let h: f64 = acc.iter().zip(lambda).map(|(ak, lk)| ak.eps1eps2 * lk).sum();
                hess[a * nx + b] = h;
                hess[b * nx + a] = h;
            },
        )
    }
}
