//! Batched mechanical quantities of a [`Chain`]: energy, momentum, mass matrix, forward dynamics,
//! and the blocks of the second-order derivatives (node-major arrays, `q[i*d + k]`).
//!
//! Euler–Lagrange with generalized forces `u` and viscous joint damping `B = diag(b)`
//! ([`Chain::damping`]): `d/dt Lv = Lq + u - B v`, i.e.
//! `M(q) q'' = u - B v + Lq - Lvq v` with `M = Lvv` (`(Lvq v)_k = sum_j d^2L/dv_k dq_j v_j`).

use crate::ad::upper_pairs;
use super::chain::{Chain, Design};
use super::derivatives::{batch_dims, check_out, second_order};
use crate::error::{check_finite, Error, Result};
use crate::linalg::cholesky_solve;
use crate::invalid;
use num_dual::{Dual64, HyperDual64};

/// Total energy `E = T + V` at every node (`out`: `N`).
pub fn energy(chain: &Chain, q: &[f64], v: &[f64], out: &mut [f64]) -> Result<()> {
    let (n, d, _) = batch_dims(chain, &Design::none(), q, v, &[])?;
    check_out("out", out.len(), n)?;
    for i in 0..n {
        let (t, pot) = chain.energies_t(&q[i * d..(i + 1) * d], &v[i * d..(i + 1) * d], chain.lengths());
        out[i] = t + pot;
    }
    Ok(())
}

/// `L` at every node (`out`: `N`).
pub fn lagrangian(chain: &Chain, q: &[f64], v: &[f64], out: &mut [f64]) -> Result<()> {
    let (n, d, _) = batch_dims(chain, &Design::none(), q, v, &[])?;
    check_out("out", out.len(), n)?;
    for i in 0..n {
        out[i] = chain.lagrangian(&q[i * d..(i + 1) * d], &v[i * d..(i + 1) * d]);
    }
    Ok(())
}

/// Generalized momentum `p = Lv` at every node (`out`: `N d`), one `Dual64` sweep per velocity.
pub fn momentum(chain: &Chain, q: &[f64], v: &[f64], out: &mut [f64]) -> Result<()> {
    let (n, d, _) = batch_dims(chain, &Design::none(), q, v, &[])?;
    check_out("out", out.len(), n * d)?;
    let l: Vec<Dual64> = chain.lengths().iter().map(|&x| Dual64::from(x)).collect();
    let mut qd = vec![Dual64::from(0.0); d];
    let mut vd = vec![Dual64::from(0.0); d];
    for i in 0..n {
        for k in 0..d {
            qd[k] = Dual64::from(q[i * d + k]);
            vd[k] = Dual64::from(v[i * d + k]);
        }
        for k in 0..d {
            vd[k].eps = 1.0;
            out[i * d + k] = chain.lagrangian_t(&qd, &vd, &l).eps;
            vd[k].eps = 0.0;
        }
    }
    Ok(())
}

/// Mass matrix `M(q) = Lvv` at every node (`q`: `N d`, `out`: `N d^2`, row-major, symmetric).
/// `L` is quadratic in `v`, so `Lvv` does not depend on `v`; it is taken at `v = 0`.
pub fn mass_matrix(chain: &Chain, q: &[f64], out: &mut [f64]) -> Result<()> {
    let d = chain.n_links();
    let zeros = vec![0.0; q.len()];
    let (n, _, _) = batch_dims(chain, &Design::none(), q, &zeros, &[])?;
    check_out("out", out.len(), n * d * d)?;
    let l: Vec<HyperDual64> = chain.lengths().iter().map(|&x| HyperDual64::from(x)).collect();
    let mut qd = vec![HyperDual64::from(0.0); d];
    let mut vd = vec![HyperDual64::from(0.0); d];
    for i in 0..n {
        for k in 0..d {
            qd[k] = HyperDual64::from(q[i * d + k]);
        }
        let m = &mut out[i * d * d..(i + 1) * d * d];
        upper_pairs(&mut vd, d, |vd| chain.lagrangian_t(&qd, vd, &l).eps1eps2, |a, b, r| {
            m[a * d + b] = r;
            m[b * d + a] = r;
        });
    }
    Ok(())
}

/// Forward dynamics `q'' = M^{-1} (u - B v + Lq - Lvq v)` at every node (`u`: `N d` generalized
/// forces at all joints, used as given; `B` the chain's damping; `out`: `N d`). A mass matrix that is not numerically positive
/// definite is `Err(Singular)` naming the node.
pub fn forward_dynamics(chain: &Chain, q: &[f64], v: &[f64], u: &[f64], out: &mut [f64]) -> Result<()> {
    let design = Design::none();
    let (n, d, _) = batch_dims(chain, &design, q, v, &[])?;
    check_out("u", u.len(), n * d)?;
    check_finite("u", u)?;
    check_out("out", out.len(), n * d)?;
    let ny = 2 * d;
    let mut lval = [0.0];
    let mut grad = vec![0.0; ny];
    let mut hess = vec![0.0; ny * ny];
    let mut mm = vec![0.0; d * d];
    let mut rhs = vec![0.0; d];
    let b = chain.damping();
    for i in 0..n {
        let qi = &q[i * d..(i + 1) * d];
        let vi = &v[i * d..(i + 1) * d];
        second_order(chain, &design, qi, vi, &[], &mut lval, &mut grad, &mut hess)?;
        for k in 0..d {
            let mut r = u[i * d + k] + grad[k];
            if b[k] != 0.0 {
                r -= b[k] * vi[k];
            }
            for j in 0..d {
                r -= hess[(d + k) * ny + j] * vi[j];
                mm[k * d + j] = hess[(d + k) * ny + d + j];
            }
            rhs[k] = r;
        }
        // Overflow (a huge v or u, a huge length) is bad input, not a singular mass matrix.
        if let Some(bad) = mm.iter().chain(&rhs).find(|x| !x.is_finite()) {
            return invalid!(
                "the forward dynamics at node {i} overflow ({bad} in the mass matrix or the forces at q = {qi:?}, v = {vi:?}): the state, the forces or the chain's numbers are too large"
            );
        }
        let a = cholesky_solve(&mm, d, &rhs).map_err(|e| match e {
            Error::Singular(m) => Error::Singular(format!("mass matrix at node {i}: {m}")),
            other => other,
        })?;
        out[i * d..(i + 1) * d].copy_from_slice(&a);
    }
    Ok(())
}

/// The blocks of the second-order derivatives of `L` at `N` nodes, split by variable group
/// (node-major; `Lqq` is `N d d`, `Lqp` is `N d n_p`, etc.).
#[derive(Clone, Debug, Default)]
pub struct Derivatives {
    pub n_nodes: usize,
    pub n_links: usize,
    pub n_design: usize,
    pub l: Vec<f64>,
    pub lq: Vec<f64>,
    pub lv: Vec<f64>,
    pub lp: Vec<f64>,
    pub lqq: Vec<f64>,
    pub lqv: Vec<f64>,
    pub lvv: Vec<f64>,
    pub lqp: Vec<f64>,
    pub lvp: Vec<f64>,
    pub lpp: Vec<f64>,
}

/// [`second_order`] split into blocks: `Lq, Lv, Lp` and `Lqq, Lqv (d/dq_a d/dv_b), Lvv, Lqp, Lvp, Lpp`.
pub fn derivatives(chain: &Chain, design: &Design, q: &[f64], v: &[f64], p: &[f64]) -> Result<Derivatives> {
    let (n, d, np) = batch_dims(chain, design, q, v, p)?;
    let ny = 2 * d + np;
    let mut l = vec![0.0; n];
    let mut g = vec![0.0; n * ny];
    let mut h = vec![0.0; n * ny * ny];
    second_order(chain, design, q, v, p, &mut l, &mut g, &mut h)?;
    let block = |r0: usize, nr: usize, c0: usize, nc: usize| -> Vec<f64> {
        let mut out = Vec::with_capacity(n * nr * nc);
        for i in 0..n {
            for r in 0..nr {
                for c in 0..nc {
                    out.push(h[i * ny * ny + (r0 + r) * ny + c0 + c]);
                }
            }
        }
        out
    };
    let gblock = |c0: usize, nc: usize| -> Vec<f64> {
        (0..n).flat_map(|i| g[i * ny + c0..i * ny + c0 + nc].to_vec()).collect()
    };
    Ok(Derivatives {
        n_nodes: n,
        n_links: d,
        n_design: np,
        lq: gblock(0, d),
        lv: gblock(d, d),
        lp: gblock(2 * d, np),
        lqq: block(0, d, 0, d),
        lqv: block(0, d, d, d),
        lvv: block(d, d, d, d),
        lqp: block(0, d, 2 * d, np),
        lvp: block(d, d, 2 * d, np),
        lpp: block(2 * d, np, 2 * d, np),
        l,
    })
}
