//! The batched derivative kernels of the forward dynamics `a(x)` of the `ode` transcription
//! (docs/theory.md §4, "Derivatives of the forward dynamics"), `x = (q, v, u_act, p)` per node as
//! in [`OdeNode`]. They use the structure of a chain's Lagrangian `L = v^T M(q, p) v / 2 - V(q, p)`
//! and of `M a = r` instead of differentiating through the linear solve:
//!
//! - values: `M` by polarization of the kinetic energy, `r = S u - B v + L_q - L_vq v` from `d`
//!   `Dual64` and `d` `HyperDual64` evaluations, one Cholesky factor per node (kept for the
//!   derivatives);
//! - Jacobian: `A = da/dx = M^{-1} G`, `G = d(r - M a)/dx` at frozen `a`, from one
//!   `HyperHyperDual64` sweep over the pairs of `y = (q, v, p)` with `eps3` along `(v, a, 0)`
//!   ([`second_and_third`]): `G_jb = L_{q_j b} - sum_c L_{v_j b c} w_c - [b = v_m] L_{v_j q_m} - B`;
//! - Hessian of `lambda . a`: with `mu = M^{-1} lambda`,
//!   `H = Psi - N^T A - A^T N`, `Psi` the Hessian of `mu . (L_q - L_vq v - L_vv a)` at frozen
//!   `(mu, a)` and `N = d(M mu)/dx` ([`adjoint_second`]); `u` enters `a` linearly, so its rows
//!   of `Psi` and columns of `N` are zero.
//!
//! Every function works on a batch of consecutive nodes with one workspace (no allocation per
//! node), so callers may split the nodes over threads; each node's result depends on that node
//! alone, hence results are bitwise independent of the split. The reference implementation
//! (AD through the solve, `OdeNode::jacobian` / `OdeNode::hessian`, test builds only) is kept and the tests
//! compare the two.

use super::local::OdeNode;
use crate::error::{Error, Result};
use crate::linalg::{cholesky_apply_in, cholesky_into};
use crate::mechanics::derivatives::{adjoint_second, second_and_third};
use num_dual::{Dual64, HyperDual64};

/// Runs `f(lo, hi)` on consecutive node ranges covering `0..n`, on up to
/// [`threads_for`](crate::linalg::threads_for)`(n, min_per)` threads (at least `min_per` nodes
/// each), and returns the ranges' results in node order. Each node's result depends on that node
/// alone, so the output is bitwise independent of the number of threads.
pub fn chunked<R: Send>(n: usize, min_per: usize, f: impl Fn(usize, usize) -> Result<R> + Sync) -> Result<Vec<R>> {
    let threads = crate::linalg::threads_for(n, min_per);
    if threads <= 1 {
        return Ok(vec![f(0, n)?]);
    }
    let chunk = n.div_ceil(threads);
    let f = &f;
    // The first chunk on the calling thread (one spawn fewer per call: a spawn costs ~10-20 us,
    // the whole call of a small NLP ~100 us); the chunks are the same, so are the results.
    std::thread::scope(|scope| {
        let handles: Vec<_> = (chunk..n)
            .step_by(chunk)
            .map(|lo| scope.spawn(move || f(lo, (lo + chunk).min(n))))
            .collect();
        let first = f(0, chunk.min(n));
        std::iter::once(first)
            .chain(handles.into_iter().map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))))
            .collect()
    })
}

impl OdeNode<'_> {
    /// `n_y = 2 d + n_p`: the inputs of `L` (no `u`).
    pub fn n_y(&self) -> usize {
        2 * self.d() + self.links.len()
    }

    /// The `x` index of input `b` of `y = (q, v, p)`.
    #[inline]
    fn x_of_y(&self, b: usize) -> usize {
        if b < 2 * self.d() {
            b
        } else {
            b + self.act.len()
        }
    }

    fn node_count(&self, xs: &[f64]) -> Result<usize> {
        let nx = self.n_x();
        if !xs.len().is_multiple_of(nx) {
            return crate::invalid!("xs has {} entries, not a multiple of n_x = {nx}", xs.len());
        }
        Ok(xs.len() / nx)
    }

    /// `a(x)` (`N d`) and the lower Cholesky factor of `M` (`N d^2`) at the nodes `xs` (`N n_x`).
    /// A mass matrix that is not positive definite is `Err(Singular)`.
    pub fn values_batch(&self, xs: &[f64], a: &mut [f64], chol: &mut [f64]) -> Result<()> {
        let (d, nx, na) = (self.d(), self.n_x(), self.act.len());
        let n = self.node_count(xs)?;
        let chain = self.chain;
        let mut len: Vec<f64> = chain.lengths().to_vec();
        let mut var = vec![false; d];
        for &i in self.links {
            var[i] = true;
        }
        let mut trig = vec![(0.0, 1.0); d];
        let mut e = vec![0.0; d];
        let mut m = vec![0.0; d * d];
        let mut kj = vec![0.0; d];
        let mut qd = vec![Dual64::from(0.0); d];
        let mut vd = vec![Dual64::from(0.0); d];
        let mut ld: Vec<Dual64> = vec![Dual64::from(0.0); d];
        let mut qh = vec![HyperDual64::from(0.0); d];
        let mut vh = vec![HyperDual64::from(0.0); d];
        let mut lh: Vec<HyperDual64> = vec![HyperDual64::from(0.0); d];
        let damping = chain.damping();
        for g in 0..n {
            let x = &xs[g * nx..(g + 1) * nx];
            let (q, v) = (&x[..d], &x[d..2 * d]);
            for (r, &i) in self.links.iter().enumerate() {
                len[i] = x[2 * d + na + r];
            }
            for i in 0..d {
                ld[i] = Dual64::from(len[i]);
                lh[i] = HyperDual64::from(len[i]);
            }
            chain.trig(q, &mut trig);
            // M by polarization of the kinetic energy (quadratic in the velocity).
            for j in 0..d {
                e[j] = 1.0;
                kj[j] = chain.energies_trig_t(q, &e, &len, &var, &trig).0;
                m[j * d + j] = 2.0 * kj[j];
                for k in 0..j {
                    e[k] = 1.0;
                    let kjk = chain.energies_trig_t(q, &e, &len, &var, &trig).0;
                    e[k] = 0.0;
                    m[j * d + k] = kjk - kj[j] - kj[k];
                    m[k * d + j] = m[j * d + k];
                }
                e[j] = 0.0;
            }
            // r = S u - B v + L_q - L_vq v.
            let r = &mut a[g * d..(g + 1) * d];
            r.iter_mut().for_each(|x| *x = 0.0);
            for (ia, &k) in self.act.iter().enumerate() {
                r[k] = x[2 * d + ia];
            }
            for k in 0..d {
                if damping[k] != 0.0 {
                    r[k] -= damping[k] * v[k];
                }
                qd[k] = Dual64::from(q[k]);
                vd[k] = Dual64::from(v[k]);
                qh[k] = HyperDual64::new(q[k], 0.0, v[k], 0.0);
                vh[k] = HyperDual64::from(v[k]);
            }
            for j in 0..d {
                qd[j].eps = 1.0;
                let (kin, pot) = chain.energies_trig_t(&qd, &vd, &ld, &var, &trig);
                qd[j].eps = 0.0;
                // (L_vq v)_j = d^2/de1 de2 L(q + e2 v, v + e1 e_j).
                vh[j].eps1 = 1.0;
                let (kh, ph) = chain.energies_trig_t(&qh, &vh, &lh, &var, &trig);
                vh[j].eps1 = 0.0;
                r[j] += (kin - pot).eps - (kh - ph).eps1eps2;
            }
            let l = &mut chol[g * d * d..(g + 1) * d * d];
            cholesky_into(&m, d, l).map_err(|e| match e {
                Error::Singular(msg) => Error::Singular(format!("mass matrix: {msg}")),
                other => other,
            })?;
            cholesky_apply_in(l, d, r);
        }
        Ok(())
    }

    /// Splits `xs` into `q`, `v` (`N d` each) and `p` (the first node's; `p` is the same at every
    /// node of an NLP).
    fn split_batch(&self, xs: &[f64], n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let (d, nx, na) = (self.d(), self.n_x(), self.act.len());
        let mut q = vec![0.0; n * d];
        let mut v = vec![0.0; n * d];
        for g in 0..n {
            q[g * d..(g + 1) * d].copy_from_slice(&xs[g * nx..g * nx + d]);
            v[g * d..(g + 1) * d].copy_from_slice(&xs[g * nx + d..g * nx + 2 * d]);
        }
        let p = if n > 0 { xs[2 * d + na..nx].to_vec() } else { vec![0.0; self.links.len()] };
        (q, v, p)
    }

    /// `da/dx` (`N d n_x`, row-major per node) from the values of [`OdeNode::values_batch`].
    pub fn jacobians_batch(&self, xs: &[f64], a: &[f64], chol: &[f64], jac: &mut [f64]) -> Result<()> {
        let (d, nx, ny) = (self.d(), self.n_x(), self.n_y());
        let n = self.node_count(xs)?;
        let design = crate::mechanics::chain::Design::new(self.chain, self.links.to_vec())?;
        let (q, v, p) = self.split_batch(xs, n);
        let mut w = vec![0.0; n * ny];
        for g in 0..n {
            w[g * ny..g * ny + d].copy_from_slice(&v[g * d..(g + 1) * d]);
            w[g * ny + d..g * ny + 2 * d].copy_from_slice(&a[g * d..(g + 1) * d]);
        }
        let mut lval = vec![0.0; n];
        let mut grad = vec![0.0; n * ny];
        let mut h = vec![0.0; n * ny * ny];
        let mut t = vec![0.0; n * ny * ny];
        second_and_third(self.chain, &design, &q, &v, &p, &w, &mut lval, &mut grad, &mut h, &mut t)?;
        let damping = self.chain.damping();
        let mut col = vec![0.0; d];
        for g in 0..n {
            let (hg, tg) = (&h[g * ny * ny..(g + 1) * ny * ny], &t[g * ny * ny..(g + 1) * ny * ny]);
            let jg = &mut jac[g * d * nx..(g + 1) * d * nx];
            jg.iter_mut().for_each(|x| *x = 0.0);
            for j in 0..d {
                for b in 0..ny {
                    let mut gv = hg[j * ny + b] - tg[(d + j) * ny + b];
                    if (d..2 * d).contains(&b) {
                        gv -= hg[(d + j) * ny + (b - d)];
                        if b - d == j {
                            gv -= damping[j];
                        }
                    }
                    jg[j * nx + self.x_of_y(b)] = gv;
                }
            }
            for (ia, &k) in self.act.iter().enumerate() {
                jg[k * nx + 2 * d + ia] = 1.0;
            }
            let l = &chol[g * d * d..(g + 1) * d * d];
            for c in 0..nx {
                for j in 0..d {
                    col[j] = jg[j * nx + c];
                }
                cholesky_apply_in(l, d, &mut col);
                for j in 0..d {
                    jg[j * nx + c] = col[j];
                }
            }
        }
        Ok(())
    }

    /// The Hessians over `x` of `lambda_g . a(x_g)` (`N n_x^2`, row-major per node; `lambda`:
    /// `N d`) from the values and Jacobians of the two functions above.
    pub fn hessians_batch(&self, xs: &[f64], a: &[f64], chol: &[f64], jac: &[f64], lambda: &[f64], hess: &mut [f64]) -> Result<()> {
        let (d, nx, ny) = (self.d(), self.n_x(), self.n_y());
        let n = self.node_count(xs)?;
        let design = crate::mechanics::chain::Design::new(self.chain, self.links.to_vec())?;
        let (q, v, p) = self.split_batch(xs, n);
        let mut mu = lambda[..n * d].to_vec();
        for g in 0..n {
            cholesky_apply_in(&chol[g * d * d..(g + 1) * d * d], d, &mut mu[g * d..(g + 1) * d]);
        }
        let mut psi = vec![0.0; n * ny * ny];
        let mut nm = vec![0.0; n * d * ny];
        adjoint_second(self.chain, &design, &q, &v, &p, &mu, a, &mut psi, &mut nm)?;
        let mut nx_row = vec![0.0; d * nx];
        for g in 0..n {
            let (pg, ng) = (&psi[g * ny * ny..(g + 1) * ny * ny], &nm[g * d * ny..(g + 1) * d * ny]);
            let ag = &jac[g * d * nx..(g + 1) * d * nx];
            let hg = &mut hess[g * nx * nx..(g + 1) * nx * nx];
            hg.iter_mut().for_each(|x| *x = 0.0);
            nx_row.iter_mut().for_each(|x| *x = 0.0);
            for k in 0..d {
                for b in 0..ny {
                    nx_row[k * nx + self.x_of_y(b)] = ng[k * ny + b];
                }
            }
            for ia in 0..ny {
                for ib in 0..ny {
                    hg[self.x_of_y(ia) * nx + self.x_of_y(ib)] = pg[ia * ny + ib];
                }
            }
            for r in 0..nx {
                for c in 0..=r {
                    let mut s = 0.0;
                    for k in 0..d {
                        s += nx_row[k * nx + r] * ag[k * nx + c] + ag[k * nx + r] * nx_row[k * nx + c];
                    }
                    hg[r * nx + c] -= s;
                    if c != r {
                        hg[c * nx + r] = hg[r * nx + c];
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mechanics::chain::{Chain, Joint};

    fn chains() -> Vec<(Chain, Vec<usize>)> {
        let rods = Chain::uniform_rods(vec![1.0, 0.8, 0.6], vec![false, true, true], 1.3, 9.81).unwrap();
        let general = Chain::new(
            vec![0.0, 1.0, 0.7],
            vec![2.0, 0.5, 0.3],
            vec![0.0, 0.4, 0.35],
            vec![0.0, 0.05, 0.02],
            vec![Joint::Prismatic, Joint::Revolute, Joint::Revolute],
            vec![true, false, true],
            9.81,
        )
        .unwrap()
        .with_damping(&[0.1, 0.0, 0.3])
        .unwrap();
        let acro = Chain::uniform_rods(vec![1.0, 1.0], vec![false, true], 1.0, 9.81).unwrap().with_damping(&[0.2, 0.05]).unwrap();
        vec![(rods.clone(), vec![]), (rods, vec![0, 2]), (general.clone(), vec![]), (general, vec![1]), (acro, vec![1])]
    }

    fn rel(a: &[f64], b: &[f64]) -> f64 {
        let scale = b.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
        a.iter().zip(b).fold(0.0_f64, |m, (x, y)| m.max((x - y).abs())) / scale
    }

    /// The fast kernels against AD through the solve (`OdeNode::jacobian` / `hessian`), at random
    /// states, for rods, a prismatic base with damping and design lengths.
    #[test]
    fn fast_kernels_match_ad_through_the_solve() {
        let mut seed = 7_u64;
        let mut rnd = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for (chain, links) in chains() {
            let act: Vec<usize> = (0..chain.n_links()).filter(|&k| chain.actuated()[k]).collect();
            let node = OdeNode { chain: &chain, links: &links, act: &act };
            let (d, nx) = (node.d(), node.n_x());
            let n = 5;
            let mut xs = vec![0.0; n * nx];
            let p: Vec<f64> = links.iter().map(|&i| chain.lengths()[i] * (1.0 + 0.2 * rnd())).collect();
            for g in 0..n {
                for c in 0..nx - links.len() {
                    xs[g * nx + c] = 2.0 * rnd();
                }
                xs[g * nx + nx - links.len()..(g + 1) * nx].copy_from_slice(&p);
            }
            let lambda: Vec<f64> = (0..n * d).map(|_| rnd()).collect();
            let (mut a, mut chol, mut jac, mut hess) = (vec![0.0; n * d], vec![0.0; n * d * d], vec![0.0; n * d * nx], vec![0.0; n * nx * nx]);
            node.values_batch(&xs, &mut a, &mut chol).unwrap();
            node.jacobians_batch(&xs, &a, &chol, &mut jac).unwrap();
            node.hessians_batch(&xs, &a, &chol, &jac, &lambda, &mut hess).unwrap();
            for g in 0..n {
                let x = &xs[g * nx..(g + 1) * nx];
                let (mut a0, mut j0, mut h0) = (vec![0.0; d], vec![0.0; d * nx], vec![0.0; nx * nx]);
                node.jacobian(x, &mut a0, &mut j0).unwrap();
                node.hessian(x, &lambda[g * d..(g + 1) * d], &mut h0).unwrap();
                let tag = format!("{:?} links {links:?} node {g}", chain.joints());
                assert!(rel(&a[g * d..(g + 1) * d], &a0) < 1e-12, "a: {tag}");
                assert!(rel(&jac[g * d * nx..(g + 1) * d * nx], &j0) < 1e-11, "jac: {tag}");
                assert!(rel(&hess[g * nx * nx..(g + 1) * nx * nx], &h0) < 1e-10, "hess: {tag}");
            }
            // A batch split anywhere gives bitwise the same per-node results.
            let (mut a2, mut c2, mut j2, mut h2) = (vec![0.0; n * d], vec![0.0; n * d * d], vec![0.0; n * d * nx], vec![0.0; n * nx * nx]);
            for (lo, hi) in [(0, 2), (2, 5)] {
                let xb = &xs[lo * nx..hi * nx];
                node.values_batch(xb, &mut a2[lo * d..hi * d], &mut c2[lo * d * d..hi * d * d]).unwrap();
                node.jacobians_batch(xb, &a2[lo * d..hi * d], &c2[lo * d * d..hi * d * d], &mut j2[lo * d * nx..hi * d * nx]).unwrap();
                node.hessians_batch(xb, &a2[lo * d..hi * d], &c2[lo * d * d..hi * d * d], &j2[lo * d * nx..hi * d * nx], &lambda[lo * d..hi * d], &mut h2[lo * nx * nx..hi * nx * nx]).unwrap();
            }
            assert_eq!((a2, j2, h2), (a.clone(), jac.clone(), hess.clone()));
        }
    }

    #[test]
    fn a_singular_mass_matrix_is_an_error_not_a_panic() {
        // A prismatic carriage of zero mass cannot be built (masses > 0); a NaN state is
        // rejected by the NLP before; here a huge state keeps M positive definite: values exist.
        let chain = Chain::uniform_rods(vec![1.0], vec![true], 1.0, 9.81).unwrap();
        let node = OdeNode { chain: &chain, links: &[], act: &[0] };
        let (mut a, mut c) = (vec![0.0; 1], vec![0.0; 1]);
        node.values_batch(&[0.3, 0.1, 0.2], &mut a, &mut c).unwrap();
        assert!((a[0] - 3.0 * (0.2 - 0.5 * 9.81 * 0.3f64.sin())).abs() < 1e-13);
        assert!(node.values_batch(&[0.3, 0.1], &mut a, &mut c).is_err());
    }
}

