//! Spectral grids on `[-1, 1]` and their operators (docs/theory.md §1–3): nodes, barycentric weights,
//! the differentiation matrix `D_tau`, interpolation rows `l(tau)`, the metric
//! `G_tau = A^T diag(w) A` (pullback of the Legendre inner product), the grid's interpolatory
//! quadrature weights and the boundary matrix `B = l(1)^T l(1) - l(-1)^T l(-1)`.
//!
//! Everything here is on the reference interval; the transcription scales with
//! `D = (2/tf) D_tau` and `G = (tf/2) G_tau`.
//!
//! Grids (ascending):
//! - `chebyshev-lobatto`: `tau_i = -cos(pi i/(N-1))` (barycentric weights: Berrut–Trefethen closed form);
//! - `chebyshev-gauss`: roots of `T_N` (closed form);
//! - `legendre-lobatto`: the Legendre–Gauss–Lobatto points (weights `(-1)^j sqrt(lambda_j)`);
//! - `legendre-gauss`: roots of `P_N` (weights `(-1)^j sqrt((1 - x_j^2) lambda_j)`).
//!
//! Every grid needs `N >= 2` nodes: the Lobatto kinds contain both endpoints, and for the Gauss
//! kinds one node would make the trajectory a constant and the `lobatto` metric undefined.

use crate::basis;
use crate::error::Result;
use crate::invalid;
use crate::linalg::Mat;
use crate::quadrature::{gauss, gauss_lobatto, Rule};
use crate::recurrence::{Chebyshev, Legendre};

/// The node families of docs/theory.md §1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GridKind {
    ChebyshevLobatto,
    ChebyshevGauss,
    LegendreLobatto,
    LegendreGauss,
}

impl GridKind {
    pub const ALL: [GridKind; 4] =
        [GridKind::ChebyshevLobatto, GridKind::ChebyshevGauss, GridKind::LegendreLobatto, GridKind::LegendreGauss];

    /// `"chebyshev-lobatto" | "chebyshev-gauss" | "legendre-lobatto" | "legendre-gauss"`; the
    /// error names the bad value and lists the valid names.
    pub fn parse(s: &str) -> Result<GridKind> {
        match GridKind::ALL.iter().find(|k| k.name() == s) {
            Some(k) => Ok(*k),
            None => invalid!(
                "unknown grid kind {s:?}; valid grid kinds are {:?}",
                GridKind::ALL.map(|k| k.name())
            ),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            GridKind::ChebyshevLobatto => "chebyshev-lobatto",
            GridKind::ChebyshevGauss => "chebyshev-gauss",
            GridKind::LegendreLobatto => "legendre-lobatto",
            GridKind::LegendreGauss => "legendre-gauss",
        }
    }

    /// Lobatto grids contain `tau = -1` and `tau = 1` as their first and last nodes.
    pub fn has_endpoints(&self) -> bool {
        matches!(self, GridKind::ChebyshevLobatto | GridKind::LegendreLobatto)
    }
}

/// The metric variants of docs/theory.md §3.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MetricKind {
    /// `N`-point Legendre–Gauss: exact for all `p, r` of degree `< N`.
    Gauss,
    /// `N`-point Legendre–Gauss–Lobatto: exact except `<P_{N-1}, P_{N-1}>`.
    Lobatto,
    /// `diag(w_grid)`, the grid's interpolatory weights (Clenshaw–Curtis on chebyshev-lobatto).
    Quadrature,
}

impl MetricKind {
    pub const ALL: [MetricKind; 3] = [MetricKind::Gauss, MetricKind::Lobatto, MetricKind::Quadrature];

    /// `"gauss" | "lobatto" | "quadrature"`; the error lists the valid names.
    pub fn parse(s: &str) -> Result<MetricKind> {
        match MetricKind::ALL.iter().find(|k| k.name() == s) {
            Some(k) => Ok(*k),
            None => invalid!(
                "unknown metric kind {s:?}; valid metric kinds are {:?}",
                MetricKind::ALL.map(|k| k.name())
            ),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            MetricKind::Gauss => "gauss",
            MetricKind::Lobatto => "lobatto",
            MetricKind::Quadrature => "quadrature",
        }
    }
}

/// A grid of `n_nodes` points on `[-1, 1]` with its barycentric weights.
#[derive(Clone, Debug)]
pub struct Grid {
    kind: GridKind,
    nodes: Vec<f64>,
    weights: Vec<f64>,
}

impl Grid {
    /// Builds the grid; `n_nodes >= 2` for every kind (see the module documentation).
    /// ```
    /// use pmoc_rs::spectral::{Grid, GridKind};
    /// let g = Grid::new(5, GridKind::ChebyshevLobatto)?;
    /// assert_eq!(g.nodes()[0], -1.0);
    /// // D applied to tau^2 gives 2 tau
    /// let f: Vec<f64> = g.nodes().iter().map(|t| t * t).collect();
    /// let df = g.differentiation_matrix().matvec(&f);
    /// assert!((df[4] - 2.0).abs() < 1e-13);
    /// # Ok::<(), pmoc_rs::Error>(())
    /// ```
    pub fn new(n_nodes: usize, kind: GridKind) -> Result<Grid> {
        if n_nodes < 2 {
            return invalid!("n_nodes = {n_nodes}: a {} grid needs n_nodes >= 2", kind.name());
        }
        let n = n_nodes;
        let (nodes, weights) = match kind {
            GridKind::ChebyshevLobatto => {
                let m = (n - 1) as f64;
                // -cos(pi i/(n-1)) as a sine of a centred angle: exactly antisymmetric.
                let nodes = (0..n).map(|i| (std::f64::consts::PI * (2.0 * i as f64 - m) / (2.0 * m)).sin()).collect();
                (nodes, basis::chebyshev_lobatto_weights(n))
            }
            GridKind::ChebyshevGauss => (gauss(&Chebyshev, n)?.nodes, basis::chebyshev_gauss_weights(n)),
            GridKind::LegendreLobatto => {
                let r = gauss_lobatto(&Legendre, n)?;
                let w = basis::weights_from_quadrature(&r.nodes, &r.weights, true);
                (r.nodes, w)
            }
            GridKind::LegendreGauss => {
                let r = gauss(&Legendre, n)?;
                let w = basis::weights_from_quadrature(&r.nodes, &r.weights, false);
                (r.nodes, w)
            }
        };
        Ok(Grid { kind, nodes, weights })
    }

    pub fn kind(&self) -> GridKind {
        self.kind
    }

    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }

    pub fn nodes(&self) -> &[f64] {
        &self.nodes
    }

    /// Barycentric weights, scaled to `max |w| = 1`, sign `(-1)^(n-1-j)`.
    pub fn barycentric_weights(&self) -> &[f64] {
        &self.weights
    }

    /// `D_tau` on `[-1, 1]`: exact for polynomials of degree `< n` (see [`basis::differentiation_matrix`]).
    pub fn differentiation_matrix(&self) -> Mat {
        basis::differentiation_matrix(&self.nodes, &self.weights)
    }

    /// `A(x)`: rows are the points `x` (any finite values; outside `[-1, 1]` it extrapolates).
    pub fn interpolation_matrix(&self, x: &[f64]) -> Result<Mat> {
        basis::interpolation_matrix(&self.nodes, &self.weights, x)
    }

    /// The Bernstein matrix of the nodes (see [`basis::bernstein_matrix`]).
    pub fn bernstein_matrix(&self) -> Result<Mat> {
        basis::bernstein_matrix(&self.nodes)
    }

    /// `l(tau)`, the row of Lagrange basis values at one point.
    pub fn evaluation_row(&self, tau: f64) -> Result<Vec<f64>> {
        if !tau.is_finite() {
            return invalid!("tau = {tau} is not finite");
        }
        let mut row = vec![0.0; self.n_nodes()];
        basis::interpolation_row_into(&self.nodes, &self.weights, tau, &mut row);
        Ok(row)
    }

    /// `G_tau = A^T diag(w) A` with `(x, w)` the `n`-point Legendre–Gauss (`gauss`) or
    /// Legendre–Gauss–Lobatto (`lobatto`) rule and `A = A(x)`; `quadrature` is
    /// `diag(quadrature_weights())` (docs/theory.md §3). Symmetric by construction.
    pub fn metric(&self, kind: MetricKind) -> Mat {
        let n = self.n_nodes();
        match kind {
            MetricKind::Quadrature => {
                let w = self.quadrature_weights();
                let mut g = Mat::zeros(n, n);
                for (i, wi) in w.iter().enumerate() {
                    g.set(i, i, *wi);
                }
                g
            }
            MetricKind::Gauss | MetricKind::Lobatto => {
                let rule = self.legendre_rule(kind);
                let a = self.interpolation_matrix(&rule.nodes).expect("rule nodes are finite");
                gram(&a, &rule.weights)
            }
        }
    }

    /// The grid's interpolatory quadrature weights `w_grid = G_gauss^T 1 = A(x)^T w` (`(x, w)` the
    /// `n`-point Legendre–Gauss rule): exact for degree `< n`; Clenshaw–Curtis on
    /// chebyshev-lobatto, the Gauss/Lobatto weights on the Legendre grids.
    pub fn quadrature_weights(&self) -> Vec<f64> {
        let rule = self.legendre_rule(MetricKind::Gauss);
        let a = self.interpolation_matrix(&rule.nodes).expect("rule nodes are finite");
        a.matvec_t(&rule.weights)
    }

    /// `B = l(1)^T l(1) - l(-1)^T l(-1)` (outer products of the end rows), so that
    /// `p^T B r = p(1) r(1) - p(-1) r(-1)`.
    pub fn boundary_matrix(&self) -> Mat {
        let l1 = self.evaluation_row(1.0).expect("finite");
        let l0 = self.evaluation_row(-1.0).expect("finite");
        let n = self.n_nodes();
        Mat::from_fn(n, n, |i, j| l1[i] * l1[j] - l0[i] * l0[j])
    }

    fn legendre_rule(&self, kind: MetricKind) -> Rule {
        let n = self.n_nodes();
        match kind {
            MetricKind::Lobatto => gauss_lobatto(&Legendre, n).expect("n >= 2"),
            _ => gauss(&Legendre, n).expect("n >= 2"),
        }
    }
}

/// `A^T diag(w) A`, accumulated over the rows of `A` on the upper triangle and mirrored.
fn gram(a: &Mat, w: &[f64]) -> Mat {
    let n = a.cols;
    let mut g = Mat::zeros(n, n);
    for m in 0..a.rows {
        let row = a.row(m);
        for j in 0..n {
            let c = w[m] * row[j];
            if c == 0.0 {
                continue;
            }
            let gj = &mut g.data[j * n..(j + 1) * n];
            for k in j..n {
                gj[k] += c * row[k];
            }
        }
    }
    for j in 0..n {
        for k in 0..j {
            g.data[j * n + k] = g.data[k * n + j];
        }
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::cholesky;
    use crate::recurrence::legendre;
    use std::f64::consts::PI;

    fn p_legendre(k: usize, x: f64) -> f64 {
        legendre(k, x).0
    }

    #[test]
    fn parse_and_names_round_trip() {
        for k in GridKind::ALL {
            assert_eq!(GridKind::parse(k.name()).unwrap(), k);
        }
        for k in MetricKind::ALL {
            assert_eq!(MetricKind::parse(k.name()).unwrap(), k);
        }
        let e = GridKind::parse("uniform").unwrap_err().to_string();
        assert!(e.contains("uniform") && e.contains("chebyshev-lobatto") && e.contains("legendre-gauss"), "{e}");
        let e = MetricKind::parse("L2").unwrap_err().to_string();
        assert!(e.contains("L2") && e.contains("quadrature"), "{e}");
        assert!(Grid::new(1, GridKind::LegendreGauss).unwrap_err().to_string().contains("n_nodes = 1"));
        assert!(GridKind::ChebyshevLobatto.has_endpoints() && !GridKind::LegendreGauss.has_endpoints());
    }

    #[test]
    fn differentiation_is_exact_below_degree_n() {
        for kind in GridKind::ALL {
            for n in [2usize, 5, 16, 64] {
                let g = Grid::new(n, kind).unwrap();
                let d = g.differentiation_matrix();
                for deg in [0, 1, n / 2, n - 1] {
                    // P_deg and its derivative P'_deg = deg (x P - P_{deg-1}) / (x^2 - 1) (interior) — use finite form:
                    let f: Vec<f64> = g.nodes().iter().map(|&x| p_legendre(deg, x)).collect();
                    let df = d.matvec(&f);
                    for (i, &x) in g.nodes().iter().enumerate() {
                        // derivative by the identity P'_k = sum_{j = k-1, k-3, ...} (2j + 1) P_j
                        let mut exact = 0.0;
                        let mut j = deg as i64 - 1;
                        while j >= 0 {
                            exact += (2 * j + 1) as f64 * p_legendre(j as usize, x);
                            j -= 2;
                        }
                        let tol = 1e-14 * (n * n) as f64 * (deg * deg).max(1) as f64;
                        assert!((df[i] - exact).abs() < tol, "{} n={n} deg={deg} i={i}: {} vs {exact}", kind.name(), df[i]);
                    }
                }
            }
        }
    }

    #[test]
    fn gauss_metric_is_spd_and_exact() {
        for kind in GridKind::ALL {
            let n = 12;
            let g = Grid::new(n, kind).unwrap();
            for mk in [MetricKind::Gauss, MetricKind::Lobatto] {
                let gm = g.metric(mk);
                for i in 0..n {
                    for j in 0..n {
                        assert_eq!(gm.get(i, j), gm.get(j, i));
                    }
                }
                assert!(cholesky(&gm.data, n).is_ok(), "{} {}", kind.name(), mk.name());
                // <P_j, P_k> = 2/(2j+1) delta_jk, except Lobatto at j = k = n-1.
                let vals: Vec<Vec<f64>> =
                    (0..n).map(|k| g.nodes().iter().map(|&x| p_legendre(k, x)).collect()).collect();
                for j in 0..n {
                    for k in 0..n {
                        let ip = crate::linalg::dot(&vals[j], &gm.matvec(&vals[k]));
                        let want = if j == k { 2.0 / (2 * j + 1) as f64 } else { 0.0 };
                        let err = (ip - want).abs();
                        if mk == MetricKind::Lobatto && j == n - 1 && k == n - 1 {
                            // LGL overestimates ||P_{n-1}||^2: 2/(n-1) instead of 2/(2n-1).
                            assert!((ip - 2.0 / (n - 1) as f64).abs() < 1e-12, "{ip}");
                        } else {
                            assert!(err < 1e-12, "{} {} <P{j},P{k}> = {ip}", kind.name(), mk.name());
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn integration_by_parts_holds_for_gauss_and_lobatto_only() {
        for kind in GridKind::ALL {
            for n in [4usize, 12, 40, 128] {
                let g = Grid::new(n, kind).unwrap();
                let d = g.differentiation_matrix();
                let b = g.boundary_matrix();
                for mk in MetricKind::ALL {
                    let gm = g.metric(mk);
                    let dtg = d.transpose().matmul(&gm);
                    let lhs = dtg.axpby(1.0, &gm.matmul(&d), 1.0);
                    let err = lhs.axpby(1.0, &b, -1.0).max_abs() / dtg.max_abs();
                    if mk == MetricKind::Quadrature && kind.name().starts_with("legendre") {
                        // On Legendre grids the grid's own rule is the Gauss / Lobatto rule, so
                        // `quadrature` coincides with `gauss` (legendre-gauss) or `lobatto`
                        // (legendre-lobatto) and integration by parts holds.
                        let same = if kind == GridKind::LegendreGauss { MetricKind::Gauss } else { MetricKind::Lobatto };
                        assert!(gm.axpby(1.0, &g.metric(same), -1.0).max_abs() < 1e-14);
                        assert!(err < 1e-12, "{} quadrature n={n}: {err:e}", kind.name());
                    } else if mk == MetricKind::Quadrature {
                        assert!(err > 1e-3, "{} n={n}: quadrature unexpectedly satisfies IBP ({err:e})", kind.name());
                    } else {
                        assert!(err < 1e-12, "{} {} n={n}: {err:e}", kind.name(), mk.name());
                    }
                }
            }
        }
    }

    #[test]
    fn quadrature_weights_are_clenshaw_curtis_and_gauss() {
        // Clenshaw–Curtis closed form (Trefethen, Spectral Methods in MATLAB, clencurt):
        // N = n-1, theta_j = pi j/N, w_j = c_j/N (1 - sum_k b_k cos(2 k theta_j)/(4k^2 - 1)).
        for n in [2usize, 3, 8, 17, 64] {
            let g = Grid::new(n, GridKind::ChebyshevLobatto).unwrap();
            let w = g.quadrature_weights();
            let nn = n - 1;
            for j in 0..n {
                let th = PI * j as f64 / nn as f64;
                let mut s = 0.0;
                for k in 1..=nn / 2 {
                    let bk = if 2 * k == nn { 1.0 } else { 2.0 };
                    s += bk * (2.0 * k as f64 * th).cos() / (4.0 * (k * k) as f64 - 1.0);
                }
                let cj = if j == 0 || j == nn { 1.0 } else { 2.0 };
                let cc = cj / nn as f64 * (1.0 - s);
                assert!((w[j] - cc).abs() < 1e-14, "n={n} j={j}: {} vs {cc}", w[j]);
            }
        }
        let lg = Grid::new(20, GridKind::LegendreGauss).unwrap();
        let r = gauss(&Legendre, 20).unwrap();
        let w = lg.quadrature_weights();
        assert!((0..20).all(|i| (w[i] - r.weights[i]).abs() < 1e-15));
        let ll = Grid::new(20, GridKind::LegendreLobatto).unwrap();
        let r = gauss_lobatto(&Legendre, 20).unwrap();
        let w = ll.quadrature_weights();
        assert!((0..20).all(|i| (w[i] - r.weights[i]).abs() < 1e-14));
    }

    #[test]
    fn boundary_rows() {
        let g = Grid::new(7, GridKind::LegendreLobatto).unwrap();
        let b = g.boundary_matrix();
        for i in 0..7 {
            for j in 0..7 {
                let want = if i == 6 && j == 6 { 1.0 } else if i == 0 && j == 0 { -1.0 } else { 0.0 };
                assert_eq!(b.get(i, j), want);
            }
        }
        // Gauss grid: l(1) reproduces p(1) for a polynomial of degree < n.
        let g = Grid::new(7, GridKind::ChebyshevGauss).unwrap();
        let f: Vec<f64> = g.nodes().iter().map(|&x| x.powi(6) - x).collect();
        let l1 = g.evaluation_row(1.0).unwrap();
        assert!((crate::linalg::dot(&l1, &f) - 0.0).abs() < 1e-13);
        let lm = g.evaluation_row(-1.0).unwrap();
        assert!((crate::linalg::dot(&lm, &f) - 2.0).abs() < 1e-13);
        assert!(g.evaluation_row(f64::NAN).is_err());
    }
}
