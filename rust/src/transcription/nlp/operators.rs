//! Linear operators (identity, zero, dense) and the point sets where the Lagrangian is evaluated (the engine shared by every collocation-type row; docs/theory.md §5).

use super::*;

/// A linear operator that is the identity, zero, or dense.
#[derive(Clone, Debug)]
pub(super) enum Op {
    Identity,
    Zero,
    Dense(Mat),
}

impl Op {
    /// `op * x` for `x` an `(M x d)` matrix.
    pub(super) fn apply(&self, x: &Mat, rows: usize) -> Mat {
        match self {
            Op::Identity => x.clone(),
            Op::Zero => Mat::zeros(rows, x.cols),
            Op::Dense(m) => m.matmul(x),
        }
    }
    /// `op^T * x`.
    pub(super) fn apply_t(&self, x: &Mat, cols: usize) -> Mat {
        match self {
            Op::Identity => x.clone(),
            Op::Zero => Mat::zeros(cols, x.cols),
            Op::Dense(m) => m.matmul_tn(x),
        }
    }
    /// Adds `op * diag(dg)` (rows x M) into `out`.
    pub(super) fn add_times_diag(&self, dg: &[f64], out: &mut Mat) {
        match self {
            Op::Identity => {
                for (m, &g) in dg.iter().enumerate() {
                    out.data[m * out.cols + m] += g;
                }
            }
            Op::Zero => {}
            Op::Dense(a) => {
                for i in 0..a.rows {
                    let (ar, or) = (a.row(i), &mut out.data[i * out.cols..(i + 1) * out.cols]);
                    for m in 0..dg.len() {
                        or[m] += ar[m] * dg[m];
                    }
                }
            }
        }
    }
    /// `op * x` for a vector.
    pub(super) fn apply_vec(&self, x: &[f64], rows: usize) -> Vec<f64> {
        match self {
            Op::Identity => x.to_vec(),
            Op::Zero => vec![0.0; rows],
            Op::Dense(m) => m.matvec(x),
        }
    }
    /// `self * r` where `r` is `(M x N)` (`self` is `(rows x M)`); `Identity` means `r` itself.
    pub(super) fn right(&self, left: &Mat) -> Mat {
        match self {
            Op::Identity => left.clone(),
            Op::Zero => Mat::zeros(left.rows, left.cols),
            Op::Dense(r) => left.matmul(r),
        }
    }
    /// `self^T * left` where `self` is `(M x N)`.
    pub(super) fn left_t(&self, left: &Mat) -> Mat {
        match self {
            Op::Identity => left.clone(),
            Op::Zero => Mat::zeros(left.rows, left.cols),
            Op::Dense(r) => r.matmul_tn(left),
        }
    }
}

/// Points where `L` is evaluated: `q = R_q Q_seg`, `X = R_x Q_seg` on the nodes of one segment;
/// row block `r` (coordinate `k`: constraint `row_base + r d + k`) gets `Op_q F_q + Op_v F_v`
/// `+ alpha Op_u U_seg`, and with a damped chain `- sign Op_u D_tau Q_seg B` (`damp`).
#[derive(Clone, Debug)]
pub(super) struct PointSet {
    pub(super) n_pts: usize,
    pub(super) seg: usize,
    /// Segment length as a fraction of `tf`.
    pub(super) f: f64,
    pub(super) rq: Op,
    pub(super) rx: Mat,
    pub(super) op_q: Op,
    pub(super) op_v: Op,
    pub(super) op_u: Op,
    /// `Op_u D_tau` (n_rows x n) when the chain is damped and `U` enters these rows: the
    /// damping force `-B v` enters beside `u`, `alpha Op_u (-B v)` with `v = (2/(f s)) D_tau Q`,
    /// i.e. `-sign Op_u D_tau Q B`, linear in `Q` and free of `s` (docs/theory.md §4 "Damping").
    pub(super) damp: Option<Mat>,
    pub(super) row_base: usize,
    pub(super) n_rows: usize,
}
