//! The nodal (Lagrange) basis through barycentric weights [Berrut & Trefethen 2004].
//!
//! For distinct nodes `x_0..x_{n-1}` the barycentric weights are
//! `w_j = 1 / prod_{k != j} (x_j - x_k)` up to a common factor, and the interpolant of nodal
//! values `f_j` is (the "second, true" barycentric formula)
//!
//! ```text
//! p(x) = sum_j (w_j / (x - x_j)) f_j  /  sum_j (w_j / (x - x_j)),
//! ```
//!
//! which is exact at the nodes (a target equal to a node gives the unit row) and backward stable
//! for well-conditioned nodes [Higham 2004]. The differentiation matrix is
//! `D_ij = (w_j / w_i) / (x_i - x_j)` (`i != j`), `D_ii = -sum_{j != i} D_ij` (the negative-sum
//! trick, exact on constants) [Berrut & Trefethen 2004, eq. 9.4; Baltensperger & Trummer 2003].
//!
//! Weights are scaled so that `max_j |w_j| = 1` (only ratios matter); the sign convention is that
//! of the product formula for ascending nodes, `sign(w_j) = (-1)^(n-1-j)`.
//! Closed forms ([`chebyshev_lobatto_weights`], [`chebyshev_gauss_weights`],
//! [`weights_from_quadrature`]) avoid the O(n^2) product; the general product is accumulated with
//! binary-exponent bookkeeping so nothing overflows or underflows before the final scaling.
//!
//! References: J.-P. Berrut, L. N. Trefethen, Barycentric Lagrange interpolation, SIAM Review 46
//! (2004) 501–517; N. J. Higham, The numerical stability of barycentric Lagrange interpolation,
//! IMA J. Numer. Anal. 24 (2004) 547–556; H. Wang, D. Huybrechs, S. Vandewalle, Explicit
//! barycentric weights for polynomial interpolation in the roots or extrema of classical
//! orthogonal polynomials, Math. Comp. 83 (2014) 2893–2914.

use crate::error::{check_finite, Result};
use crate::invalid;
use crate::linalg::Mat;
use std::f64::consts::PI;

/// Barycentric weights of arbitrary distinct finite nodes (any order), by the product formula
/// with exponent bookkeeping; scaled to `max |w_j| = 1`. Errors on fewer than one node,
/// non-finite or repeated nodes (naming them).
pub fn barycentric_weights(nodes: &[f64]) -> Result<Vec<f64>> {
    let n = nodes.len();
    if n == 0 {
        return invalid!("nodes is empty: barycentric weights need at least one node");
    }
    check_finite("nodes", nodes)?;
    // Scale differences by 4 / (interval length) (the capacity of an interval is length/4), so
    // products stay O(1)-ish; exponents are tracked anyway.
    let (lo, hi) = nodes.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    let scale = if hi > lo { 4.0 / (hi - lo) } else { 1.0 };
    let mut mant = vec![0.0; n];
    let mut expo = vec![0i64; n];
    for j in 0..n {
        let (mut p, mut e) = (1.0f64, 0i64);
        for k in 0..n {
            if k == j {
                continue;
            }
            let d = (nodes[j] - nodes[k]) * scale;
            if d == 0.0 {
                return invalid!("nodes[{j}] = nodes[{k}] = {}: nodes must be distinct", nodes[j]);
            }
            p *= d;
            let a = p.abs();
            if !(1e-150..=1e150).contains(&a) {
                let (m, ex) = frexp(p);
                p = m;
                e += ex as i64;
            }
        }
        let (m, ex) = frexp(1.0 / p);
        mant[j] = m;
        expo[j] = ex as i64 - e;
    }
    let emax = *expo.iter().max().unwrap();
    let mut w: Vec<f64> = (0..n).map(|j| mant[j] * exp2i(expo[j] - emax)).collect();
    normalize(&mut w);
    Ok(w)
}

/// `x = m 2^e` with `1/2 <= |m| < 1` (x finite, nonzero).
fn frexp(x: f64) -> (f64, i32) {
    let bits = x.to_bits();
    let raw = ((bits >> 52) & 0x7ff) as i32;
    if raw == 0 {
        // subnormal: scale up first
        let (m, e) = frexp(x * 2f64.powi(64));
        return (m, e - 64);
    }
    let e = raw - 1022;
    let m = f64::from_bits((bits & !(0x7ffu64 << 52)) | (1022u64 << 52));
    (m, e)
}

/// `2^k` for any integer `k` (0 on underflow, inf on overflow).
fn exp2i(k: i64) -> f64 {
    if k < -1100 {
        0.0
    } else if k > 1100 {
        f64::INFINITY
    } else {
        2f64.powi(k as i32)
    }
}

/// Scales to `max |w| = 1`.
fn normalize(w: &mut [f64]) {
    let m = w.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if m > 0.0 {
        for x in w.iter_mut() {
            *x /= m;
        }
    }
}

/// `(-1)^(n-1-j)`: the product-formula sign for ascending nodes.
#[inline]
fn sign(n: usize, j: usize) -> f64 {
    if (n - 1 - j).is_multiple_of(2) {
        1.0
    } else {
        -1.0
    }
}

/// Chebyshev–Lobatto points `-cos(pi j/(n-1))`: `w_j = (-1)^j delta_j`, `delta = 1/2` at the
/// ends [Berrut & Trefethen 2004, eq. 5.4]; `n >= 2`.
pub fn chebyshev_lobatto_weights(n: usize) -> Vec<f64> {
    let mut w: Vec<f64> = (0..n).map(|j| sign(n, j) * if j == 0 || j == n - 1 { 0.5 } else { 1.0 }).collect();
    normalize(&mut w);
    w
}

/// Chebyshev–Gauss points (roots of `T_n`), ascending: `w_j = (-1)^j sin((2j+1) pi/(2n))`
/// [Berrut & Trefethen 2004, eq. 5.3].
pub fn chebyshev_gauss_weights(n: usize) -> Vec<f64> {
    let mut w: Vec<f64> = (0..n).map(|j| sign(n, j) * (PI * (2 * j + 1) as f64 / (2 * n) as f64).sin()).collect();
    normalize(&mut w);
    w
}

/// Barycentric weights of Gauss or Lobatto points of a Legendre rule from its quadrature weights
/// `lambda_j` [Wang, Huybrechs & Vandewalle 2014]: Gauss `w_j = (-1)^j sqrt((1 - x_j^2) lambda_j)`;
/// Lobatto `w_j = (-1)^j sqrt(lambda_j)`.
pub fn weights_from_quadrature(nodes: &[f64], lambda: &[f64], lobatto: bool) -> Vec<f64> {
    let n = nodes.len();
    let mut w: Vec<f64> = (0..n)
        .map(|j| {
            let x = nodes[j];
            let s = if lobatto { lambda[j] } else { (1.0 - x) * (1.0 + x) * lambda[j] };
            sign(n, j) * s.sqrt()
        })
        .collect();
    normalize(&mut w);
    w
}

/// The barycentric interpolation matrix `A` from nodal values to the points `x`
/// (`A[(i, j)] = l_j(x_i)`); a point equal to a node gives the unit row. Errors on length
/// mismatch and on non-finite points (naming them).
pub fn interpolation_matrix(nodes: &[f64], weights: &[f64], x: &[f64]) -> Result<Mat> {
    let n = nodes.len();
    if weights.len() != n {
        return invalid!("weights has length {} but nodes has length {n}", weights.len());
    }
    if n == 0 {
        return invalid!("nodes is empty");
    }
    check_finite("nodes", nodes)?;
    check_finite("weights", weights)?;
    check_finite("x", x)?;
    let mut a = Mat::zeros(x.len(), n);
    for (i, &xi) in x.iter().enumerate() {
        interpolation_row_into(nodes, weights, xi, a.row_mut(i));
    }
    Ok(a)
}

/// One row of [`interpolation_matrix`] (no input checks; `x` finite).
pub(crate) fn interpolation_row_into(nodes: &[f64], weights: &[f64], x: f64, row: &mut [f64]) {
    let mut sum = 0.0;
    for j in 0..nodes.len() {
        let d = x - nodes[j];
        let t = weights[j] / d;
        if d == 0.0 || !t.is_finite() {
            row.iter_mut().for_each(|r| *r = 0.0);
            row[j] = 1.0;
            return;
        }
        row[j] = t;
        sum += t;
    }
    for r in row.iter_mut() {
        *r /= sum;
    }
}

/// The Bernstein matrix `B` of `nodes` on `[-1, 1]`: `c = B f` are the coefficients of the
/// interpolant of the nodal values `f` in the Bernstein basis of degree `n - 1`,
/// `p(tau) = sum_j c_j C(n-1, j) x^j (1 - x)^(n-1-j)` with `x = (tau + 1) / 2`. The basis is
/// non-negative and sums to one, so `min_j c_j <= p(tau) <= max_j c_j` on all of `[-1, 1]`
/// (bounds on the coefficients bound the polynomial between the nodes; docs/theory.md §4).
/// `B` is the inverse of the Bernstein-Vandermonde matrix, by LU with partial pivoting; its
/// condition grows like `2^n` (about 4e6 at n = 24), so callers keep `n` small.
pub fn bernstein_matrix(nodes: &[f64]) -> Result<Mat> {
    let n = nodes.len();
    if n == 0 {
        return invalid!("nodes is empty");
    }
    check_finite("nodes", nodes)?;
    if let Some(bad) = nodes.iter().find(|t| !(-1.0..=1.0).contains(*t)) {
        return invalid!("node {bad} is outside [-1, 1]");
    }
    let m = n - 1;
    let mut binom = vec![1.0f64; n];
    for j in 1..n {
        binom[j] = binom[j - 1] * (m + 1 - j) as f64 / j as f64;
    }
    let v = Mat::from_fn(n, n, |i, j| {
        let x = 0.5 * (nodes[i] + 1.0);
        binom[j] * x.powi(j as i32) * (1.0 - x).powi((m - j) as i32)
    });
    let mut b = Mat::zeros(n, n);
    let mut e = vec![0.0; n];
    for i in 0..n {
        e.iter_mut().for_each(|x| *x = 0.0);
        e[i] = 1.0;
        let col = crate::linalg::lu_solve(&v, &e)?;
        for (j, c) in col.into_iter().enumerate() {
            b.set(j, i, c);
        }
    }
    Ok(b)
}

/// The differentiation matrix on the nodes: `(D f)_i = p'(x_i)` for the interpolant `p`
/// (exact for degree `< n`); off-diagonal `(w_j / w_i) / (x_i - x_j)`, diagonal by the
/// negative-sum rule.
pub fn differentiation_matrix(nodes: &[f64], weights: &[f64]) -> Mat {
    let n = nodes.len();
    let mut d = Mat::zeros(n, n);
    for i in 0..n {
        let row = d.row_mut(i);
        let mut diag = 0.0;
        for j in 0..n {
            if j != i {
                let v = weights[j] / weights[i] / (nodes[i] - nodes[j]);
                row[j] = v;
                diag -= v;
            }
        }
        row[i] = diag;
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quadrature::{gauss, gauss_lobatto};
    use crate::recurrence::{Chebyshev, Legendre};

    fn ratio_err(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn bernstein_matrix_recovers_coefficients_and_bounds_the_interpolant() {
        for n in [2usize, 5, 12, 20] {
            let nodes: Vec<f64> = (0..n).map(|j| -(PI * j as f64 / (n - 1) as f64).cos()).collect();
            let w = barycentric_weights(&nodes).unwrap();
            let b = bernstein_matrix(&nodes).unwrap();
            // A polynomial given by Bernstein coefficients, sampled at the nodes, comes back.
            let c: Vec<f64> = (0..n).map(|j| ((j * 7 + 3) % 5) as f64 - 2.0).collect();
            let m = n - 1;
            let eval = |tau: f64| -> f64 {
                let x = 0.5 * (tau + 1.0);
                let mut binom = 1.0;
                let mut s = 0.0;
                for (j, cj) in c.iter().enumerate() {
                    if j > 0 {
                        binom *= (m + 1 - j) as f64 / j as f64;
                    }
                    s += cj * binom * x.powi(j as i32) * (1.0 - x).powi((m - j) as i32);
                }
                s
            };
            let f: Vec<f64> = nodes.iter().map(|&t| eval(t)).collect();
            let back = b.matvec(&f);
            assert!(ratio_err(&back, &c) < 1e-9 * 2f64.powi(n as i32), "n = {n}: {back:?}");
            // The interpolant stays inside the coefficients' hull.
            let xs: Vec<f64> = (0..401).map(|k| -1.0 + k as f64 / 200.0).collect();
            let p = interpolation_matrix(&nodes, &w, &xs).unwrap().matvec(&f);
            let (lo, hi) = back.iter().fold((f64::MAX, f64::MIN), |(a, z), &x| (a.min(x), z.max(x)));
            assert!(p.iter().all(|&y| y >= lo - 1e-9 && y <= hi + 1e-9));
        }
        assert!(bernstein_matrix(&[0.0, 2.0]).is_err());
        assert!(bernstein_matrix(&[]).is_err());
    }

    #[test]
    fn closed_forms_match_the_product_formula() {
        for n in [2usize, 3, 8, 33, 100] {
            let cl: Vec<f64> = (0..n).map(|j| -(PI * j as f64 / (n - 1) as f64).cos()).collect();
            let e = ratio_err(&barycentric_weights(&cl).unwrap(), &chebyshev_lobatto_weights(n));
            assert!(e < 1e-12, "cheb-lobatto n={n}: {e:e}");
            let cg = gauss(&Chebyshev, n).unwrap();
            let e = ratio_err(&barycentric_weights(&cg.nodes).unwrap(), &chebyshev_gauss_weights(n));
            assert!(e < 1e-12, "cheb-gauss n={n}: {e:e}");
            let lg = gauss(&Legendre, n).unwrap();
            let e = ratio_err(&barycentric_weights(&lg.nodes).unwrap(), &weights_from_quadrature(&lg.nodes, &lg.weights, false));
            assert!(e < 1e-12, "leg-gauss n={n}: {e:e}");
            let ll = gauss_lobatto(&Legendre, n).unwrap();
            let e = ratio_err(&barycentric_weights(&ll.nodes).unwrap(), &weights_from_quadrature(&ll.nodes, &ll.weights, true));
            assert!(e < 1e-12, "leg-lobatto n={n}: {e:e}");
        }
    }

    #[test]
    fn product_formula_survives_n_4096_and_rejects_bad_nodes() {
        let n = 4096;
        let lg = gauss(&Legendre, n).unwrap();
        let w = barycentric_weights(&lg.nodes).unwrap();
        assert!(w.iter().all(|x| x.is_finite() && *x != 0.0));
        let e = ratio_err(&w, &weights_from_quadrature(&lg.nodes, &lg.weights, false));
        assert!(e < 1e-10, "{e:e}");
        // Equispaced: the true ratios span 2^-n; the largest are finite and the ends underflow only
        // because they are below 2^-1074 relative to the middle.
        let eq: Vec<f64> = (0..200).map(|j| j as f64).collect();
        let w = barycentric_weights(&eq).unwrap();
        // w_j ∝ (-1)^j C(199, j)
        let c = |j: usize| (0..j).fold(1.0, |acc, i| acc * (199 - i) as f64 / (i + 1) as f64);
        for j in [0usize, 1, 50, 99] {
            let want = c(j) / c(99);
            assert!((w[j].abs() - want).abs() <= 1e-12 * want, "{j}: {} vs {want}", w[j]);
        }
        assert!(barycentric_weights(&[0.0, 1.0, 0.0]).unwrap_err().to_string().contains("distinct"));
        assert!(barycentric_weights(&[0.0, f64::NAN]).unwrap_err().to_string().contains("NaN"));
        assert!(barycentric_weights(&[]).is_err());
    }

    #[test]
    fn interpolation_is_exact_on_polynomials_and_at_nodes() {
        let n = 9;
        let nodes: Vec<f64> = (0..n).map(|j| -(PI * j as f64 / (n - 1) as f64).cos()).collect();
        let w = chebyshev_lobatto_weights(n);
        let p = |x: f64| 1.0 - 2.0 * x + 0.5 * x.powi(5) - x.powi(8);
        let dp = |x: f64| -2.0 + 2.5 * x.powi(4) - 8.0 * x.powi(7);
        let f: Vec<f64> = nodes.iter().map(|&x| p(x)).collect();
        let xs = [-1.0, -0.77, 0.0, 0.123, 0.999, 1.0, 1.3, nodes[3]];
        let a = interpolation_matrix(&nodes, &w, &xs).unwrap();
        let v = a.matvec(&f);
        for (i, &x) in xs.iter().enumerate() {
            assert!((v[i] - p(x)).abs() < 1e-13, "x = {x}: {} vs {}", v[i], p(x));
        }
        assert_eq!(a.row(7).iter().filter(|r| **r != 0.0).count(), 1);
        assert_eq!(a.get(7, 3), 1.0);
        let d = differentiation_matrix(&nodes, &w);
        let df = d.matvec(&f);
        for i in 0..n {
            assert!((df[i] - dp(nodes[i])).abs() < 1e-12, "{i}");
        }
        // Degree n is not reproduced (the test can fail).
        let g: Vec<f64> = nodes.iter().map(|&x| x.powi(n as i32)).collect();
        let dg = d.matvec(&g);
        assert!((0..n).any(|i| (dg[i] - n as f64 * nodes[i].powi(n as i32 - 1)).abs() > 1e-3));
        assert!(interpolation_matrix(&nodes, &w, &[f64::INFINITY]).unwrap_err().to_string().contains("x[0] = inf"));
        assert!(interpolation_matrix(&nodes, &w[..3], &[0.0]).is_err());
    }
}
