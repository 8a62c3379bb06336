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
pub use nlp::{Method, Nlp, Spec};

#[cfg(test)]
mod tests;
