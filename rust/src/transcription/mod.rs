//! Transcriptions of the optimal control problem into a nonlinear program (MATH.md §4–5, §7).
//!
//! [`nlp::Nlp`] owns one NLP: its [`layout::Layout`], residuals, sparse Jacobian and exact
//! Lagrangian Hessian, evaluated by the point-wise AD kernels of [`local`].

pub mod layout;
pub mod local;
pub mod nlp;
pub mod dmoc;
pub mod simulate;

pub use layout::Layout;

use crate::error::Result;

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
pub use nlp::{Method, Nlp, Spec};

#[cfg(test)]
mod tests;
