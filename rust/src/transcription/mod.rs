//! Transcriptions of the optimal control problem into a nonlinear program (docs/theory.md §4–5, §7).
//!
//! [`nlp::Nlp`] owns one NLP: its [`layout::Layout`], residuals, sparse Jacobian and exact
//! Lagrangian Hessian, evaluated by the point-wise AD kernels of [`local`].

pub mod layout;
pub mod local;
pub mod ode_kernel;
pub mod nlp;
pub mod dmoc;
pub mod simulate;
pub mod linearize;
pub mod weak_form;

pub use layout::{Block, DecisionLayout, Layout, NodeValues};

use crate::error::{check_finite, Result};
use crate::invalid;

/// The checks every transcription makes of its problem data: one entry per joint in each
/// boundary vector, finite values, a positive fixed `tf`, and design equalities over the
/// `n_design` design lengths.
#[allow(clippy::too_many_arguments)]
pub(crate) fn check_problem_data(
    n_links: usize,
    boundary: [(&str, &[f64]); 4],
    free_tf: bool,
    tf: f64,
    n_design: usize,
    equalities: &[(Vec<f64>, f64)],
) -> Result<()> {
    for (name, v) in boundary {
        if v.len() != n_links {
            return invalid!("{name} has {} entries, expected {n_links} (one per joint)", v.len());
        }
        check_finite(name, v)?;
    }
    if !(free_tf || tf.is_finite() && tf > 0.0) {
        return invalid!("fixed tf must be finite and positive, got {tf}");
    }
    for (c, rhs) in equalities {
        if c.len() != n_design {
            return invalid!("design equality has {} coefficients, expected {n_design}", c.len());
        }
        check_finite("design equality", c)?;
        check_finite("design equality rhs", &[*rhs])?;
    }
    Ok(())
}

/// What Ipopt needs of a transcribed NLP: values, sparse first derivatives, and the lower
/// triangle of the Lagrangian Hessian `sigma grad^2 J + sum_j lambda_j grad^2 c_j`, in the
/// fixed order of the structures. Implemented by [`Nlp`] and [`dmoc::DmocNlp`]; the bindings
/// are written once against it.
pub trait NlpEval: Send + Sync {
    fn objective(&self, z: &[f64]) -> Result<f64>;
    fn gradient(&self, z: &[f64]) -> Result<Vec<f64>>;
    fn constraints(&self, z: &[f64]) -> Result<Vec<f64>>;
    fn jacobian(&self, z: &[f64]) -> Result<Vec<f64>>;
    fn hessian(&self, z: &[f64], sigma: f64, lambda: &[f64]) -> Result<Vec<f64>>;
    fn jacobian_structure(&self) -> (&[usize], &[usize]);
    fn hessian_structure(&self) -> (&[usize], &[usize]);
}

/// A transcription as the bindings and Python see it: its NLP ([`NlpEval`]), its layout as data,
/// and its trajectory from a decision vector. One binding class is written against this.
pub trait Transcription: NlpEval {
    fn decision_layout(&self) -> DecisionLayout;
    /// The trajectory of `z` in the solution file's format.
    fn node_values(&self, z: &[f64]) -> Result<NodeValues>;
    /// `dq/dt` of the interpolant of `Q` at the nodes (N x d), whatever the velocity unknowns.
    fn q_derivative(&self, z: &[f64]) -> Result<Vec<f64>>;
    fn actuated_indices(&self) -> &[usize];
    /// Lower and upper bounds of every row (0 for equalities, infinite where unbounded).
    fn row_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let m = self.decision_layout().n_cons;
        (vec![0.0; m], vec![0.0; m])
    }
    /// The part of the objective at `z` that is a regularization, not the problem's cost (the
    /// force-rate penalty, `Spec::rate_weights`); 0 where there is none.
    fn regularization(&self, _z: &[f64]) -> Result<f64> {
        Ok(0.0)
    }
}

macro_rules! impl_nlp_eval {
    ($t:ty) => {
        impl NlpEval for $t {
            fn objective(&self, z: &[f64]) -> Result<f64> {
                <$t>::objective(self, z)
            }
            fn gradient(&self, z: &[f64]) -> Result<Vec<f64>> {
                <$t>::gradient(self, z)
            }
            fn constraints(&self, z: &[f64]) -> Result<Vec<f64>> {
                <$t>::constraints(self, z)
            }
            fn jacobian(&self, z: &[f64]) -> Result<Vec<f64>> {
                <$t>::jacobian(self, z)
            }
            fn hessian(&self, z: &[f64], sigma: f64, lambda: &[f64]) -> Result<Vec<f64>> {
                <$t>::hessian(self, z, sigma, lambda)
            }
            fn jacobian_structure(&self) -> (&[usize], &[usize]) {
                <$t>::jacobian_structure(self)
            }
            fn hessian_structure(&self) -> (&[usize], &[usize]) {
                <$t>::hessian_structure(self)
            }
        }
    };
}
impl_nlp_eval!(Nlp);
impl_nlp_eval!(dmoc::DmocNlp);

impl Transcription for Nlp {
    fn decision_layout(&self) -> DecisionLayout {
        Nlp::decision_layout(self)
    }
    fn node_values(&self, z: &[f64]) -> Result<NodeValues> {
        Nlp::node_values(self, z)
    }
    fn q_derivative(&self, z: &[f64]) -> Result<Vec<f64>> {
        Nlp::q_derivative(self, z)
    }
    fn actuated_indices(&self) -> &[usize] {
        Nlp::actuated_indices(self)
    }
    fn row_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        Nlp::row_bounds(self)
    }
    fn regularization(&self, z: &[f64]) -> Result<f64> {
        Nlp::regularization(self, z)
    }
}

impl Transcription for dmoc::DmocNlp {
    fn decision_layout(&self) -> DecisionLayout {
        dmoc::DmocNlp::decision_layout(self)
    }
    fn node_values(&self, z: &[f64]) -> Result<NodeValues> {
        dmoc::DmocNlp::node_values(self, z)
    }
    fn q_derivative(&self, _z: &[f64]) -> Result<Vec<f64>> {
        invalid!("dmoc has no velocity unknowns to initialize (its velocities are step differences)")
    }
    fn actuated_indices(&self) -> &[usize] {
        dmoc::DmocNlp::actuated_indices(self)
    }
}
pub use nlp::{HullBound, Method, Nlp, PathConstraint, PathKind, Sampled, SoftGoal, Spec, MAX_HULL_NODES};

#[cfg(test)]
mod tests;
#[cfg(test)]
pub(crate) mod testutil;
