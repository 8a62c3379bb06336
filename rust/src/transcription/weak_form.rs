//! The weak-form operators on the reference interval `[-1, 1]`, built once for the NLP
//! (`transcription::nlp`) and for simulation mode (`transcription::simulate`).
//!
//! Both discretize `int (L_q . w + L_v . w') dt` for test functions `w` in the nodal basis, with
//! `L` evaluated at points `(q, v) = (P_q Q, P_x Q)`: at the nodes for a metric (`P_q = I`,
//! `P_x = D_tau`, `Op_q = G_tau`, `Op_v = D_tau^T G_tau`), at `M` Gauss–Legendre points for
//! Galerkin (`P_q = A`, `P_x = A D_tau`, `Op_q = A^T W`, `Op_v = D_tau^T A^T W`; docs/theory.md
//! §3, §7). In physical time `t = (h/2)(tau + 1)` on a step or segment of length `h`,
//! `P_v = (2/h) P_x`, `Op_q` scales by `h/2` and `Op_v` is unchanged (the factors cancel).

use crate::error::Result;
use crate::invalid;
use crate::linalg::Mat;
use crate::quadrature;
use crate::recurrence::Legendre;
use crate::spectral::{Grid, MetricKind};

/// The operators of one weak form on `[-1, 1]` (module documentation).
#[derive(Clone, Debug)]
pub struct WeakForm {
    /// `P_q` (`None`: the identity, points = nodes).
    pub pq: Option<Mat>,
    /// `P_x = P_q D_tau`.
    pub px: Mat,
    pub op_q: Mat,
    pub op_v: Mat,
    /// Number of evaluation points.
    pub n_pts: usize,
}

impl WeakForm {
    /// The metric weak form: points = nodes, `Op_q = G_tau`, `Op_v = D_tau^T G_tau`.
    pub fn metric(grid: &Grid, metric: MetricKind) -> WeakForm {
        let dtau = grid.differentiation_matrix();
        let g = grid.metric(metric);
        let op_v = dtau.transpose().matmul(&g);
        WeakForm { pq: None, px: dtau, op_q: g, op_v, n_pts: grid.n_nodes() }
    }

    /// The Galerkin weak form with `points` Gauss–Legendre points.
    pub fn galerkin(grid: &Grid, points: usize) -> Result<WeakForm> {
        if points < 1 {
            return invalid!("quadrature_points = {points} must be >= 1");
        }
        let n = grid.n_nodes();
        let dtau = grid.differentiation_matrix();
        let rule = quadrature::gauss(&Legendre, points)?;
        let a = grid.interpolation_matrix(&rule.nodes)?;
        let px = a.matmul(&dtau);
        let mut atw = a.transpose();
        for i in 0..n {
            for m in 0..points {
                let x = atw.get(i, m) * rule.weights[m];
                atw.set(i, m, x);
            }
        }
        let op_v = dtau.transpose().matmul(&atw);
        Ok(WeakForm { pq: Some(a), px, op_q: atw, op_v, n_pts: points })
    }
}
