//! Gauss, Gauss–Radau and Gauss–Lobatto rules for the weights of [`crate::recurrence`].
//!
//! General path (every family, in particular Jacobi):
//! 1. **Golub–Welsch** [GW69]: the nodes are the eigenvalues of the symmetric tridiagonal Jacobi
//!    matrix `J_n`, the weights `mu_0 v_{1j}^2` (`v_{1j}` the first component of the normalized
//!    eigenvector). [`tridiagonal_eigen`] is an implicit QL iteration with Wilkinson shifts
//!    (EISPACK `tql2`) that tracks only the first eigenvector components: O(n^2) work, O(n) memory.
//! 2. **Radau / Lobatto** [Golub 1973]: the same on the *modified* Jacobi matrix, whose last
//!    diagonal entry (Radau) or last diagonal and off-diagonal entries (Lobatto) are chosen so
//!    that the prescribed endpoint(s) are eigenvalues. With `r(x) = pi_{n-1}(x) / pi_{n-2}(x)`
//!    (monic; `r(+-1) = t_{n-1}(+-1) sqrt(b_{n-1})` with the closed-form endpoint ratios
//!    `t_k = p_k(+-1) / p_{k-1}(+-1)` of [`crate::recurrence::endpoint_ratio_sq`] in double-double):
//!    Radau at `a`: `a* = a - b_{n-1} / r(a)`; Lobatto at `a, b`:
//!    `a* = (a r(a) - b r(b)) / (r(a) - r(b))`, `b* = (a - a*) r(a)`.
//! 3. **Newton polish** of each free node on the characteristic polynomial of the (modified)
//!    matrix, written in the orthonormal basis,
//!    `g(x) = (x - a*) p_{n-1}(x) - (b* / sqrt(b_{n-1})) p_{n-2}(x)`, and the weights recomputed
//!    from the polished nodes as the Christoffel numbers `w = 1 / sum_k q_k(x)^2` (`q_k` the
//!    orthonormal polynomials of the modified matrix), with a first-order correction
//!    `w(x*) = w(x) (1 + (K'/K) dx)` for the sub-ulp remainder `dx = g/g'` of the last Newton
//!    step (near `+-1` the weights are sensitive to the node; `K = sum q_k^2`).
//!    Nodes with `|x| > 3/4` are polished in the offset `y = x -+ 1` from the nearer endpoint, with
//!    the anchored recurrence [`crate::recurrence::orthonormal_near_end`] (rounding errors
//!    proportional to `y`), so the weight is that of the root known to the relative accuracy of
//!    `y` (see [`polish`]). Measured against 40-digit mpmath references at `n <= 200`: weights
//!    within 6e-15 (relative) for Legendre, Jacobi(0.5, -0.3) Gauss, Radau and Lobatto.
//!
//! Closed forms and fast paths:
//! - **Chebyshev** (first kind): Gauss `x_j = -cos((2j+1) pi / (2n))`, `w = pi/n`;
//!   Lobatto `x_j = -cos(pi j/(n-1))`, `w = pi/(n-1)` (halved at the ends);
//!   Radau `x_j = -cos(2 pi j/(2n-1))`, `w_0 = pi/(2n-1)`, `w_j = 2 pi/(2n-1)` [Gautschi 2004; Canuto et al.
//!   2006, §2.2.3]. Cosines are evaluated as sines of centred angles, so the rules are exactly symmetric.
//! - **Legendre–Gauss**: Newton on Bonnet's recurrence (O(n) per node, 8 nodes at a time) from
//!   Tricomi's initial guess `x_k = (1 - (n-1)/(8n^3) - (39 - 28/sin^2 t_k)/(384 n^4)) cos t_k`,
//!   `t_k = pi (4k - 1)/(4n + 2)` [Tricomi 1950; Hale & Townsend 2013, eq. 2.9]; half the nodes,
//!   the rest by symmetry. Weights `2 / ((1 - x^2) P_n'(x)^2)` with the same sub-ulp correction
//!   `w(x*) = w(x) (1 + 2 x dx / (1 - x^2))`. Falls back to the general path if a check fails.
//! - **Legendre–Lobatto**: general path for the nodes, then Newton on `(1 - x^2) P_{n-1}'(x)`
//!   (derivative-based form: `dx = -(P_{n-2} - x P_{n-1}) / (n P_{n-1})`), weights
//!   `2 / (n (n-1) P_{n-1}(x)^2)` (stationary at the nodes, so no correction is needed).
//!
//! Conventions: nodes ascending, weights positive; symmetric weights give exactly symmetric rules
//! (`x_{n-1-j} = -x_j`). Gauss–Radau rules include the **left** endpoint `tau = -1`.
//! Exactness: Gauss degree `2n - 1`, Radau `2n - 2`, Lobatto `2n - 3`.
//!
//! [GW69] G. H. Golub, J. H. Welsch, Calculation of Gauss quadrature rules, Math. Comp. 23 (1969).
//! [Golub 1973] G. H. Golub, Some modified matrix eigenvalue problems, SIAM Review 15 (1973).

use crate::error::{Error, Result};
use crate::invalid;
use crate::recurrence::{endpoint_ratio_sq, legendre, orthonormal_near_end, Dd, EndTable, Family, Recurrence};
use std::f64::consts::PI;

/// A quadrature rule `\int f w ~ sum_j weights_j f(nodes_j)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Rule {
    pub nodes: Vec<f64>,
    pub weights: Vec<f64>,
}

impl Rule {
    /// `sum_j w_j f(x_j)`.
    /// ```
    /// let rule = pmoc_rs::quadrature::gauss(&pmoc_rs::recurrence::Legendre, 3)?;
    /// assert!((rule.integrate(|x| x.powi(4)) - 0.4).abs() < 1e-15);
    /// # Ok::<(), pmoc_rs::Error>(())
    /// ```
    pub fn integrate(&self, f: impl Fn(f64) -> f64) -> f64 {
        self.nodes.iter().zip(&self.weights).map(|(x, w)| w * f(*x)).sum()
    }

    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }
}

/// Which rule (for messages and the shared general path).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Gauss,
    Radau,
    Lobatto,
}

/// `n`-point Gauss rule for the weight of `rec` (`n >= 1`), exact for degree `<= 2n - 1`.
/// ```
/// let rule = pmoc_rs::quadrature::gauss(&pmoc_rs::recurrence::Legendre, 3)?;
/// assert!((rule.integrate(|x| x.powi(4)) - 0.4).abs() < 1e-15);
/// # Ok::<(), pmoc_rs::Error>(())
/// ```
pub fn gauss(rec: &impl Recurrence, n: usize) -> Result<Rule> {
    if n < 1 {
        return invalid!("n = {n}: a Gauss rule needs n >= 1 nodes");
    }
    match rec.family() {
        Family::Chebyshev => Ok(chebyshev_rule(Kind::Gauss, n)),
        Family::Legendre => match legendre_gauss_newton(n) {
            Some(rule) => Ok(rule),
            None => general(rec, n, Kind::Gauss),
        },
        Family::Jacobi { .. } => general(rec, n, Kind::Gauss),
    }
}

/// `n`-point Gauss–Lobatto rule (`n >= 2`, nodes include `-1` and `1`), exact for degree `<= 2n - 3`.
pub fn gauss_lobatto(rec: &impl Recurrence, n: usize) -> Result<Rule> {
    if n < 2 {
        return invalid!("n = {n}: a Gauss-Lobatto rule needs n >= 2 nodes (it contains both endpoints)");
    }
    match rec.family() {
        Family::Chebyshev => Ok(chebyshev_rule(Kind::Lobatto, n)),
        Family::Legendre => {
            let mut rule = general(rec, n, Kind::Lobatto)?;
            legendre_lobatto_polish(&mut rule);
            symmetrize(&mut rule);
            Ok(rule)
        }
        Family::Jacobi { .. } => general(rec, n, Kind::Lobatto),
    }
}

/// `n`-point Gauss–Radau rule (`n >= 1`) containing the left endpoint `tau = -1`, exact for
/// degree `<= 2n - 2`.
pub fn gauss_radau(rec: &impl Recurrence, n: usize) -> Result<Rule> {
    if n < 1 {
        return invalid!("n = {n}: a Gauss-Radau rule needs n >= 1 nodes");
    }
    match rec.family() {
        Family::Chebyshev => Ok(chebyshev_rule(Kind::Radau, n)),
        _ => general(rec, n, Kind::Radau),
    }
}

/// The raw Golub–Welsch rule of the Jacobi matrix `J_n` (no polish): nodes = eigenvalues,
/// weights `mu_0 v_1^2`. Exposed for tests and comparisons; [`gauss`] is more accurate.
pub fn golub_welsch(rec: &impl Recurrence, n: usize) -> Result<Rule> {
    if n < 1 {
        return invalid!("n = {n}: a Gauss rule needs n >= 1 nodes");
    }
    let (d, e) = jacobi_matrix(rec, n);
    eigen_rule(d, e, rec.mu0())
}

/// Diagonal and off-diagonal (`e[i]` couples `i` and `i+1`, `e[n-1] = 0`) of `J_n`.
fn jacobi_matrix(rec: &impl Recurrence, n: usize) -> (Vec<f64>, Vec<f64>) {
    let d: Vec<f64> = (0..n).map(|k| rec.a(k)).collect();
    let mut e: Vec<f64> = (1..n).map(|k| rec.b(k).sqrt()).collect();
    e.push(0.0);
    (d, e)
}

fn eigen_rule(mut d: Vec<f64>, mut e: Vec<f64>, mu0: f64) -> Result<Rule> {
    let n = d.len();
    let mut z = vec![0.0; n];
    z[0] = 1.0;
    tridiagonal_eigen(&mut d, &mut e, &mut z)?;
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by(|&i, &j| d[i].total_cmp(&d[j]));
    Ok(Rule { nodes: idx.iter().map(|&i| d[i]).collect(), weights: idx.iter().map(|&i| mu0 * z[i] * z[i]).collect() })
}

/// Eigenvalues of the symmetric tridiagonal matrix with diagonal `d` and off-diagonal `e`
/// (`e[i]` couples `i, i+1`; `e[n-1]` is workspace), and the first components of the
/// eigenvectors: on entry `z = (1, 0, ..., 0)`, on exit `z[j]` is the first component of the
/// normalized eigenvector of `d[j]`. Implicit QL with Wilkinson shifts [EISPACK tql2; Numerical
/// Recipes §11.3 `tqli`], applying each plane rotation to `z` only (Golub–Welsch), O(n^2).
pub fn tridiagonal_eigen(d: &mut [f64], e: &mut [f64], z: &mut [f64]) -> Result<()> {
    let n = d.len();
    assert!(e.len() == n && z.len() == n, "tridiagonal_eigen: lengths");
    if n == 0 {
        return Ok(());
    }
    e[n - 1] = 0.0;
    for l in 0..n {
        let mut iter = 0;
        loop {
            let mut m = l;
            while m + 1 < n {
                let dd = d[m].abs() + d[m + 1].abs();
                if e[m].abs() <= f64::EPSILON * dd {
                    break;
                }
                m += 1;
            }
            if m == l {
                break;
            }
            iter += 1;
            if iter > 60 {
                return Err(Error::NoConvergence(format!("tridiagonal QL: eigenvalue {l} of {n} after 60 sweeps")));
            }
            let mut g = (d[l + 1] - d[l]) / (2.0 * e[l]);
            let mut r = g.hypot(1.0);
            g = d[m] - d[l] + e[l] / (g + r.copysign(g));
            let (mut s, mut c, mut p) = (1.0, 1.0, 0.0);
            let mut i = m;
            let mut deflated = false;
            while i > l {
                i -= 1;
                let f = s * e[i];
                let b = c * e[i];
                r = f.hypot(g);
                e[i + 1] = r;
                if r == 0.0 {
                    d[i + 1] -= p;
                    e[m] = 0.0;
                    deflated = true;
                    break;
                }
                s = f / r;
                c = g / r;
                g = d[i + 1] - p;
                r = (d[i] - g) * s + 2.0 * c * b;
                p = s * r;
                d[i + 1] = g + p;
                g = c * r - b;
                let fz = z[i + 1];
                z[i + 1] = s * z[i] + c * fz;
                z[i] = c * z[i] - s * fz;
            }
            if deflated {
                continue;
            }
            d[l] -= p;
            e[l] = g;
            e[m] = 0.0;
        }
    }
    Ok(())
}

/// `|t_{n-1}(x0)|` in double-double, with `t_k = p_k(x0) / p_{k-1}(x0)` the closed-form endpoint
/// ratio of the orthonormal polynomials ([`endpoint_ratio_sq`]); `n >= 2`. The monic ratio is
/// `pi_{n-1}(x0) / pi_{n-2}(x0) = t_{n-1} sqrt(b_{n-1})`. (The continued fraction
/// `r_k = (x0 - a_{k-1}) - b_{k-1} / r_{k-1}` has a parabolic fixed point at `x0 = +-1`: its
/// rounding errors are not damped and grow with `n`, which cost 1e-12 in the Jacobi Radau/Lobatto
/// weights at `n = 200`.)
fn endpoint_ratio_abs(rec: &impl Recurrence, n: usize, x0: f64) -> Dd {
    endpoint_ratio_sq(rec, n - 1, x0).sqrt()
}

/// The general path: Golub–Welsch on the (modified) Jacobi matrix, Newton polish, Christoffel
/// weights; symmetric weights give symmetrized rules.
fn general(rec: &impl Recurrence, n: usize, kind: Kind) -> Result<Rule> {
    let mu0 = rec.mu0();
    // Trivial one-node rules.
    if n == 1 {
        let x = match kind {
            Kind::Gauss => rec.a(0),
            Kind::Radau => -1.0,
            Kind::Lobatto => unreachable!(),
        };
        return Ok(Rule { nodes: vec![x], weights: vec![mu0] });
    }
    let (mut d, mut e) = jacobi_matrix(rec, n);
    let b_last = rec.b(n - 1);
    // Modified last entries (a*, b*) of Golub (1973).
    let (a_star, b_star) = match kind {
        Kind::Gauss => (rec.a(n - 1), b_last),
        // a* = -1 - b_{n-1} / r(-1) = -1 + sqrt(b_{n-1}) / |t_{n-1}(-1)|.
        Kind::Radau => (-1.0 + b_last.sqrt() / endpoint_ratio_abs(rec, n, -1.0).to_f64(), b_last),
        // With r(-1) = -|t_a| s, r(1) = t_b s (s = sqrt(b_{n-1})), Golub's formulas become
        // a* = (t_b - |t_a|) / (t_b + |t_a|), b* = 2 |t_a| t_b s / (t_b + |t_a|) (no cancellation).
        Kind::Lobatto => {
            let (ta, tb) = (endpoint_ratio_abs(rec, n, -1.0), endpoint_ratio_abs(rec, n, 1.0));
            let den = tb.add_dd(ta);
            let a_star = tb.add_dd(Dd { hi: -ta.hi, lo: -ta.lo }).div(den).to_f64();
            let b_star = ta.mul(tb).mul_f(2.0 * b_last.sqrt()).div(den).to_f64();
            if !(b_star > 0.0) {
                return Err(Error::NoConvergence(format!("Lobatto modification gave b* = {b_star:e} <= 0 (n = {n})")));
            }
            (a_star, b_star)
        }
    };
    d[n - 1] = a_star;
    e[n - 2] = b_star.sqrt();
    let mut rule = eigen_rule(d, e, mu0)?;
    // Fixed endpoints are exact.
    let fixed_left = kind != Kind::Gauss;
    let fixed_right = kind == Kind::Lobatto;
    if fixed_left {
        rule.nodes[0] = -1.0;
    }
    if fixed_right {
        rule.nodes[n - 1] = 1.0;
    }
    polish(rec, &mut rule, a_star, b_star, fixed_left, fixed_right);
    if rec.is_symmetric() && kind != Kind::Radau {
        symmetrize(&mut rule);
    }
    Ok(rule)
}

/// Newton polish of the free nodes on `g(x) = (x - a*) p_{n-1} - c* p_{n-2}`
/// (`c* = b*/sqrt(b_{n-1})`), then Christoffel weights with the sub-ulp correction (module docs).
///
/// For `|x| > 1/2` the unknown is the offset `y = x - x0` from the nearer endpoint `x0 = +-1`
/// (exact by Sterbenz's lemma), and `g`, `K` are evaluated by the anchored recurrence
/// [`crate::recurrence::orthonormal_near_end`], whose rounding errors are proportional to `y`:
/// Newton then resolves `y` to its own relative accuracy. This matters for the weights: near
/// `x0` the Christoffel function varies like `|y|^(gamma + 1/2)` (`gamma` the exponent of the
/// weight at `x0`), so `d ln w / dx ~ (2 gamma + 1) / (2 |y|)`, which reaches `1e4` at
/// `n = 200`; a node known only to the ulp of `x` (1.1e-16) would cost ~1e-12 in its weight.
/// The node returned is `x0 + y` rounded once; the weight is that of the exact root.
///
/// A Newton step that would leave the node's neighbourhood (half the gap to a neighbour) is
/// refused and the Golub–Welsch value kept.
/// Nodes with `|x| > NEAR_END` are polished in the offset from the nearer endpoint ([`polish`]).
const NEAR_END: f64 = 0.75;

fn polish(rec: &impl Recurrence, rule: &mut Rule, a_star: f64, b_star: f64, fixed_left: bool, fixed_right: bool) {
    let n = rule.len();
    let sb: Vec<f64> = (0..n).map(|k| rec.b(k).sqrt()).collect(); // sb[0] = sqrt(mu0)
    let a: Vec<f64> = (0..n).map(|k| rec.a(k)).collect();
    let b_last = rec.b(n - 1);
    let c_star = b_star / b_last.sqrt();
    let q_scale = (b_last / b_star).sqrt();
    let ends = [EndTable::new(rec, n, -1.0), EndTable::new(rec, n, 1.0)];
    // Near an endpoint: returns (g, g', K, K') at x = x0 + y (derivatives in x).
    let eval_end = |table: &EndTable, y: f64| -> (f64, f64, f64, f64) {
        let (mut k, mut kd) = (0.0, 0.0);
        let (mut pl, mut dl, mut pm, mut dm) = (0.0, 0.0, 0.0, 0.0);
        orthonormal_near_end(table, n, y, |j, pj, dj| {
            if j + 1 < n {
                k += pj * pj;
                kd += 2.0 * pj * dj;
            }
            if j + 2 == n {
                pm = pj;
                dm = dj;
            }
            if j + 1 == n {
                pl = pj;
                dl = dj;
            }
        });
        let (q, qd) = (pl * q_scale, dl * q_scale);
        k += q * q;
        kd += 2.0 * q * qd;
        let s = (table.x0 - a_star) + y; // x - a*
        let g = s * pl - c_star * pm;
        let gd = s * dl + pl - c_star * dm;
        (g, gd, k, kd)
    };
    // Interior (|x| <= 1/2): the plain orthonormal recurrence.
    let eval_mid = |x: f64| -> (f64, f64, f64, f64) {
        let (mut p0, mut p1) = (0.0, 1.0 / sb[0]);
        let (mut d0, mut d1) = (0.0, 0.0);
        let (mut k, mut kd) = (p1 * p1, 0.0);
        for j in 0..n - 1 {
            // p1 = p_j; step to p_{j+1}
            let p2 = ((x - a[j]) * p1 - sb[j] * p0) / sb[j + 1];
            let d2 = ((x - a[j]) * d1 + p1 - sb[j] * d0) / sb[j + 1];
            p0 = p1;
            p1 = p2;
            d0 = d1;
            d1 = d2;
            if j + 1 < n - 1 {
                k += p1 * p1;
                kd += 2.0 * p1 * d1;
            }
        }
        // p1 = p_{n-1}, p0 = p_{n-2}
        let (q, qd) = (p1 * q_scale, d1 * q_scale);
        k += q * q;
        kd += 2.0 * q * qd;
        let g = (x - a_star) * p1 - c_star * p0;
        let gd = (x - a_star) * d1 + p1 - c_star * d0;
        (g, gd, k, kd)
    };
    let old = rule.nodes.clone();
    for j in 0..n {
        let x0 = old[j];
        let fixed = (j == 0 && fixed_left) || (j == n - 1 && fixed_right);
        // Unknown: x itself (interior) or y = x - end (near an end); `origin + t = x`.
        let (end, origin) = if x0.abs() > NEAR_END {
            let end = &ends[usize::from(x0 > 0.0)];
            (Some(end), end.x0)
        } else {
            (None, 0.0)
        };
        let eval = |t: f64| match end {
            Some(table) => eval_end(table, t),
            None => eval_mid(t),
        };
        let t0 = x0 - origin; // exact (Sterbenz) for |x0| > 1/2
        if fixed {
            rule.weights[j] = 1.0 / eval(t0).2;
            continue;
        }
        let lo = if j > 0 { 0.5 * (old[j] - old[j - 1]) } else { f64::INFINITY };
        let hi = if j + 1 < n { 0.5 * (old[j + 1] - old[j]) } else { f64::INFINITY };
        let radius = lo.min(hi);
        // Convergence relative to |t| (near an end, t = y is resolved to its relative accuracy).
        let scale = if end.is_some() { t0.abs() } else { t0.abs().max(1e-3) };
        let mut t = t0;
        for _ in 0..8 {
            let (g, gd, k, kd) = eval(t);
            let dt = g / gd;
            if !dt.is_finite() || (t - dt - t0).abs() > radius {
                break;
            }
            if dt.abs() <= 1e-14 * scale {
                rule.nodes[j] = origin + (t - dt);
                rule.weights[j] = (1.0 + kd / k * dt) / k;
                break;
            }
            t -= dt;
            rule.nodes[j] = origin + t;
            rule.weights[j] = 1.0 / eval(t).2;
        }
    }
}

/// Exact symmetry `x_{n-1-j} = -x_j`, `w_{n-1-j} = w_j` by averaging the mirrored pairs.
fn symmetrize(rule: &mut Rule) {
    let n = rule.len();
    for i in 0..n / 2 {
        let j = n - 1 - i;
        let x = 0.5 * (rule.nodes[j] - rule.nodes[i]);
        let w = 0.5 * (rule.weights[i] + rule.weights[j]);
        rule.nodes[i] = -x;
        rule.nodes[j] = x;
        rule.weights[i] = w;
        rule.weights[j] = w;
    }
    if n % 2 == 1 {
        rule.nodes[n / 2] = 0.0;
    }
}

/// Chebyshev (first kind) closed forms; see the module documentation.
fn chebyshev_rule(kind: Kind, n: usize) -> Rule {
    let nf = n as f64;
    match kind {
        // -cos((2j+1) pi/(2n)) = sin(pi (2j + 1 - n) / (2n))
        Kind::Gauss => Rule {
            nodes: (0..n).map(|j| (PI * (2.0 * j as f64 + 1.0 - nf) / (2.0 * nf)).sin()).collect(),
            weights: vec![PI / nf; n],
        },
        // -cos(pi j/(n-1)) = sin(pi (2j - (n-1)) / (2(n-1)))
        Kind::Lobatto => {
            let m = nf - 1.0;
            let nodes = (0..n).map(|j| (PI * (2.0 * j as f64 - m) / (2.0 * m)).sin()).collect();
            let mut weights = vec![PI / m; n];
            weights[0] *= 0.5;
            weights[n - 1] *= 0.5;
            Rule { nodes, weights }
        }
        // -cos(2 pi j/(2n-1)) = sin(pi (4j - (2n-1)) / (2(2n-1)))
        Kind::Radau => {
            let m = 2.0 * nf - 1.0;
            let nodes = (0..n).map(|j| (PI * (4.0 * j as f64 - m) / (2.0 * m)).sin()).collect();
            let mut weights = vec![2.0 * PI / m; n];
            weights[0] = PI / m;
            Rule { nodes, weights }
        }
    }
}

const LANES: usize = 8;

/// `(P_n(x_l), P_{n-1}(x_l))` for `LANES` points at once (independent chains, vectorizable).
#[inline(never)]
fn legendre_lanes(n: usize, x: &[f64; LANES], c1: &[f64], c2: &[f64]) -> ([f64; LANES], [f64; LANES]) {
    let mut pm1 = [1.0; LANES];
    let mut p = *x;
    for k in 1..n {
        let (a, b) = (c1[k], c2[k]);
        for l in 0..LANES {
            let t = a * x[l] * p[l] - b * pm1[l];
            pm1[l] = p[l];
            p[l] = t;
        }
    }
    (p, pm1)
}

/// As [`legendre_lanes`] for points in `(1/2, 1]`, by Reinsch's difference form with `y = x - 1`
/// (see [`crate::recurrence::legendre`]); `c1[k] = (2k+1)/(k+1)`, `c2[k] = k/(k+1)`.
#[inline(never)]
fn legendre_lanes_near_one(n: usize, x: &[f64; LANES], c1: &[f64], c2: &[f64]) -> ([f64; LANES], [f64; LANES]) {
    let mut y = [0.0; LANES];
    for l in 0..LANES {
        y[l] = x[l] - 1.0;
    }
    let mut pm1 = [1.0; LANES];
    let mut d = y; // P_1 - P_0
    let mut p = *x;
    for k in 1..n {
        let (a, b) = (c1[k], c2[k]);
        for l in 0..LANES {
            d[l] = a * y[l] * p[l] + b * d[l];
            pm1[l] = p[l];
            p[l] += d[l];
        }
    }
    (p, pm1)
}

/// Legendre–Gauss by Newton from Tricomi's guesses (module docs). `None` if any check fails.
fn legendre_gauss_newton(n: usize) -> Option<Rule> {
    let nf = n as f64;
    let half = n / 2;
    let mut nodes = vec![0.0; n];
    let mut weights = vec![0.0; n];
    // P_{k+1} = c1[k] x P_k - c2[k] P_{k-1}
    let c1: Vec<f64> = (0..n).map(|k| (2.0 * k as f64 + 1.0) / (k as f64 + 1.0)).collect();
    let c2: Vec<f64> = (0..n).map(|k| k as f64 / (k as f64 + 1.0)).collect();
    let tricomi = |k: usize| -> f64 {
        let t = PI * (4.0 * k as f64 - 1.0) / (4.0 * nf + 2.0);
        let s = t.sin();
        (1.0 - (nf - 1.0) / (8.0 * nf * nf * nf) - (39.0 - 28.0 / (s * s)) / (384.0 * nf.powi(4))) * t.cos()
    };
    let mut k0 = 0;
    while k0 < half {
        let mut x = [0.0; LANES];
        for (l, xl) in x.iter_mut().enumerate() {
            *xl = tricomi((k0 + l).min(half - 1) + 1);
        }
        let mut done = [false; LANES];
        let (mut xs, mut ws) = ([0.0; LANES], [0.0; LANES]);
        for _ in 0..10 {
            let (p, pm1) = if x.iter().all(|v| *v > 0.5) {
                legendre_lanes_near_one(n, &x, &c1, &c2)
            } else {
                legendre_lanes(n, &x, &c1, &c2)
            };
            let mut all = true;
            for l in 0..LANES {
                if done[l] {
                    continue;
                }
                let one_m_x2 = (1.0 - x[l]) * (1.0 + x[l]);
                let dp = nf * (pm1[l] - x[l] * p[l]) / one_m_x2; // P_n'
                let dx = p[l] / dp;
                if !dx.is_finite() {
                    return None;
                }
                if dx.abs() < 1e-14 {
                    done[l] = true;
                    xs[l] = x[l] - dx;
                    ws[l] = 2.0 / (one_m_x2 * dp * dp) * (1.0 + 2.0 * x[l] * dx / one_m_x2);
                } else {
                    x[l] -= dx;
                    all = false;
                }
            }
            if all {
                break;
            }
        }
        if !done.iter().all(|d| *d) {
            return None;
        }
        for l in 0..LANES.min(half - k0) {
            let k = k0 + l;
            nodes[n - 1 - k] = xs[l];
            nodes[k] = -xs[l];
            weights[n - 1 - k] = ws[l];
            weights[k] = ws[l];
        }
        k0 += LANES;
    }
    if n % 2 == 1 {
        // x = 0: P_n'(0) = n P_{n-1}(0)
        let (_, pm1, _) = legendre(n, 0.0);
        nodes[half] = 0.0;
        weights[half] = 2.0 / (nf * pm1).powi(2);
    }
    // Checks: strictly ascending, inside (-1, 1), positive finite weights.
    let ok = nodes.windows(2).all(|w| w[0] < w[1])
        && nodes.first().is_none_or(|x| *x > -1.0)
        && weights.iter().all(|w| w.is_finite() && *w > 0.0);
    ok.then_some(Rule { nodes, weights })
}

/// Legendre–Lobatto: Newton on `f = (1 - x^2) P_m'(x) = m (P_{m-1} - x P_m)`, `f' = -m (m+1) P_m`
/// (`m = n - 1`), and the stationary weights `2 / (m (m+1) P_m(x)^2)`.
fn legendre_lobatto_polish(rule: &mut Rule) {
    let n = rule.len();
    let m = n - 1;
    let mf = m as f64;
    let old = rule.nodes.clone();
    rule.weights[0] = 2.0 / (mf * (mf + 1.0));
    rule.weights[n - 1] = rule.weights[0];
    for j in 1..n - 1 {
        let radius = 0.5 * (old[j] - old[j - 1]).min(old[j + 1] - old[j]);
        let mut x = old[j];
        for _ in 0..8 {
            let (p, pm1, _) = legendre(m, x);
            let dx = -(pm1 - x * p) / ((mf + 1.0) * p);
            if !dx.is_finite() || (x - dx - old[j]).abs() > radius {
                break;
            }
            rule.weights[j] = 2.0 / (mf * (mf + 1.0) * p * p);
            x -= dx;
            rule.nodes[j] = x;
            if dx.abs() <= 1e-14 * x.abs().max(1e-3) {
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recurrence::{orthonormal, Chebyshev, Jacobi, Legendre};

    /// `\int_{-1}^1 (1-x)^a (1+x)^b x^k dx` via `x = 2t - 1` and Beta-function ratios:
    /// `mu_0 sum_j C(k,j) 2^j (-1)^(k-j) prod_{i<j} (b+1+i)/(a+b+2+i)`.
    /// Returns the moment and the sum of the absolute terms (its cancellation scale).
    fn jacobi_moment(a: f64, b: f64, k: usize) -> (f64, f64) {
        let mu0 = crate::recurrence::jacobi_mu0(a, b);
        let (mut sum, mut abs_sum) = (0.0, 0.0);
        let mut binom = 1.0;
        let mut ratio = 1.0;
        for j in 0..=k {
            let sign = if (k - j).is_multiple_of(2) { 1.0 } else { -1.0 };
            sum += binom * 2f64.powi(j as i32) * sign * ratio;
            abs_sum += binom * 2f64.powi(j as i32) * ratio;
            binom = binom * (k - j) as f64 / (j + 1) as f64;
            ratio *= (b + 1.0 + j as f64) / (a + b + 2.0 + j as f64);
        }
        (mu0 * sum, mu0 * abs_sum)
    }

    fn check_rule(rule: &Rule, n: usize) {
        assert_eq!(rule.len(), n);
        assert!(rule.nodes.windows(2).all(|w| w[0] < w[1]), "not ascending: {:?}", rule.nodes);
        assert!(rule.weights.iter().all(|w| *w > 0.0));
        assert!(rule.nodes.iter().all(|x| (-1.0..=1.0).contains(x)));
    }

    #[test]
    fn monomial_exactness_and_failure_one_degree_beyond() {
        let fams = [(0.0, 0.0), (-0.5, -0.5), (0.5, -0.3), (2.0, 1.5)];
        for &(a, b) in &fams {
            let j = Jacobi::new(a, b).unwrap();
            for n in 1usize..=7 {
                for (kind, deg) in [(Kind::Gauss, 2 * n - 1), (Kind::Radau, 2 * n - 2), (Kind::Lobatto, (2 * n).saturating_sub(3))] {
                    if kind == Kind::Lobatto && n < 2 {
                        continue;
                    }
                    let rule = match kind {
                        Kind::Gauss => gauss(&j, n),
                        Kind::Radau => gauss_radau(&j, n),
                        Kind::Lobatto => gauss_lobatto(&j, n),
                    }
                    .unwrap();
                    check_rule(&rule, n);
                    for k in 0..=deg {
                        let (exact, scale) = jacobi_moment(a, b, k);
                        let got = rule.integrate(|x| x.powi(k as i32));
                        assert!((got - exact).abs() < 1e-14 * scale, "{kind:?} n={n} ({a},{b}) x^{k}: {got} vs {exact}");
                    }
                    // Not exact one degree beyond (deg + 1 if odd symmetric cancels: use deg+1 or deg+2).
                    let bad = if a == b && kind != Kind::Radau && (deg + 1) % 2 == 1 { deg + 2 } else { deg + 1 };
                    let (exact, _) = jacobi_moment(a, b, bad);
                    let got = rule.integrate(|x| x.powi(bad as i32));
                    assert!((got - exact).abs() > 1e-6, "{kind:?} n={n}: unexpectedly exact at degree {bad}");
                }
            }
        }
    }

    #[test]
    fn orthonormal_exactness_at_larger_n() {
        // sum_i w_i p_j(x_i) p_k(x_i) = delta_jk for j + k <= deg (well-conditioned basis).
        let j = Jacobi::new(0.5, -0.3).unwrap();
        for n in [16, 40, 100] {
            let rule = gauss(&j, n).unwrap();
            let (p, _) = orthonormal(&j, 2 * n, &rule.nodes);
            for jj in [0, 1, n / 2, n - 1, n] {
                for kk in [0, 3, n - 1] {
                    if jj + kk > 2 * n - 1 {
                        continue;
                    }
                    let s: f64 = (0..n).map(|i| rule.weights[i] * p.get(i, jj) * p.get(i, kk)).sum();
                    let want = if jj == kk { 1.0 } else { 0.0 };
                    assert!((s - want).abs() < 1e-13, "n={n} <{jj},{kk}> = {s}");
                }
            }
            let s: f64 = rule.weights.iter().sum();
            assert!((s - j.mu0()).abs() < 1e-14 * j.mu0());
        }
    }

    #[test]
    fn legendre_fast_path_agrees_with_golub_welsch() {
        for n in 1..=120 {
            let fast = legendre_gauss_newton(n).expect("fast path");
            let gw = general(&Legendre, n, Kind::Gauss).unwrap();
            check_rule(&fast, n);
            for i in 0..n {
                assert!((fast.nodes[i] - gw.nodes[i]).abs() < 4e-16, "n={n} i={i}: {} vs {}", fast.nodes[i], gw.nodes[i]);
                let r = (fast.weights[i] - gw.weights[i]).abs() / gw.weights[i];
                // Both are within ~5e-15 of mpmath (tests/test_quadrature.py).
                assert!(r < 1e-14, "n={n} i={i}: weight rel {r:e}");
            }
            let s: f64 = fast.weights.iter().sum();
            assert!((s - 2.0).abs() < 4e-15, "n={n}: sum {s}");
        }
    }

    #[test]
    fn chebyshev_closed_forms_agree_with_golub_welsch() {
        let jc = Jacobi::new(-0.5, -0.5).unwrap();
        for n in 2..=40 {
            for kind in [Kind::Gauss, Kind::Radau, Kind::Lobatto] {
                let closed = chebyshev_rule(kind, n);
                let gw = general(&jc, n, kind).unwrap();
                check_rule(&closed, n);
                for i in 0..n {
                    assert!((closed.nodes[i] - gw.nodes[i]).abs() < 1e-14, "{kind:?} n={n} i={i}");
                    assert!((closed.weights[i] - gw.weights[i]).abs() < 1e-13, "{kind:?} n={n} i={i}");
                }
            }
        }
        let r = gauss(&Chebyshev, 5).unwrap();
        assert!((r.integrate(|x| x.powi(8)) - PI * 35.0 / 128.0).abs() < 1e-14);
    }

    #[test]
    fn endpoints_and_symmetry() {
        let lob = gauss_lobatto(&Legendre, 9).unwrap();
        assert_eq!((lob.nodes[0], lob.nodes[8]), (-1.0, 1.0));
        assert_eq!(lob.nodes[4], 0.0);
        for i in 0..9 {
            assert_eq!(lob.nodes[i], -lob.nodes[8 - i]);
            assert_eq!(lob.weights[i], lob.weights[8 - i]);
        }
        assert!((lob.weights[0] - 2.0 / 72.0).abs() < 1e-16);
        let rad = gauss_radau(&Legendre, 6).unwrap();
        assert_eq!(rad.nodes[0], -1.0);
        assert!((rad.weights[0] - 2.0 / 36.0).abs() < 1e-15);
        let g = gauss(&Legendre, 2).unwrap();
        assert!((g.nodes[1] - 1.0 / 3f64.sqrt()).abs() < 2e-16 && (g.weights[0] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn large_n_rules_hold_accuracy() {
        let n = 4096;
        let r = gauss(&Legendre, n).unwrap();
        check_rule(&r, n);
        let s: f64 = r.weights.iter().sum();
        assert!((s - 2.0).abs() < 1e-13, "sum {s}");
        // Every node is a root: |P_n(x)| / |P_n'(x)| tiny.
        for &x in r.nodes.iter().step_by(97) {
            let (p, pm1, _) = legendre(n, x);
            let dp = n as f64 * (pm1 - x * p) / ((1.0 - x) * (1.0 + x));
            assert!((p / dp).abs() < 1e-16, "x = {x}: step {}", p / dp);
        }
        // Legendre weights against the asymptotic w ~ pi/n * sqrt(1-x^2) in the middle.
        let mid = r.weights[n / 2];
        assert!((mid - PI / (n as f64 + 0.5)).abs() / mid < 1e-6);
        let lob = gauss_lobatto(&Legendre, 1025).unwrap();
        check_rule(&lob, 1025);
        assert!((lob.weights.iter().sum::<f64>() - 2.0).abs() < 1e-13);
        let j = Jacobi::new(0.5, -0.3).unwrap();
        let rj = gauss(&j, 1000).unwrap();
        check_rule(&rj, 1000);
        assert!((rj.weights.iter().sum::<f64>() - j.mu0()).abs() < 1e-13 * j.mu0());
    }

    #[test]
    fn legendre_radau_lobatto_general_path_against_closed_forms() {
        // Legendre-Radau at -1: w_0 = 2/n^2 and, for the free nodes, w = (1 - x) / (n^2 P_{n-1}(x)^2)
        // [A&S 25.4.31]; Lobatto via the general path only (no Legendre polish): w_end = 2/(n(n-1)).
        for n in [5, 40, 200] {
            let nf = n as f64;
            let r = gauss_radau(&Legendre, n).unwrap();
            assert!((r.weights[0] - 2.0 / (nf * nf)).abs() < 4e-16 * r.weights[0]);
            for i in 1..n {
                let x = r.nodes[i];
                let (p, pm1, _) = legendre(n - 1, x);
                let w = (1.0 - x) / (nf * nf * p * p);
                // The closed form is not stationary at the node: at the rounded node it is off by
                // |d ln w/dx| |x - x*| (4e-14 at n = 40 even in exact arithmetic), with
                // d ln w/dx = -1/(1-x) - 2 P'/P, P_m' = m (P_{m-1} - x P_m)/(1 - x^2).
                // The 40-digit references (tests/test_quadrature.py) bound the rule at 6e-15.
                let dp = (nf - 1.0) * (pm1 - x * p) / ((1.0 - x) * (1.0 + x));
                let sens = (1.0 / (1.0 - x) + 2.0 * dp / p).abs();
                let tol = 5e-15 + sens * 0.5 * f64::EPSILON * x.abs() * 1.5;
                assert!((r.weights[i] - w).abs() < tol * w, "n={n} i={i}: {} vs {w}", r.weights[i]);
            }
            let l = general(&Legendre, n, Kind::Lobatto).unwrap();
            let w_end = 2.0 / (nf * (nf - 1.0));
            assert!((l.weights[0] - w_end).abs() < 4e-16 * w_end && (l.weights[n - 1] - w_end).abs() < 4e-16 * w_end);
        }
    }

    #[test]
    fn bad_sizes_name_the_value() {
        assert!(gauss(&Legendre, 0).unwrap_err().to_string().contains("n = 0"));
        assert!(gauss_lobatto(&Legendre, 1).unwrap_err().to_string().contains("n = 1"));
        assert!(gauss_radau(&Chebyshev, 0).is_err());
        assert_eq!(gauss_radau(&Legendre, 1).unwrap(), Rule { nodes: vec![-1.0], weights: vec![2.0] });
    }
}
