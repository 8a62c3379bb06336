//! # pmoc_rs — the numerical core of PMOC
//!
//! Polynomial mechanics and optimal control: a pseudo-spectral discretization of the
//! Lagrange–d'Alembert principle (see `docs/theory.md` in the project, and the paper).
//!
//! Conventions used throughout:
//! - Reference time `tau` in `[-1, 1]`; physical time `t = tf (tau + 1) / 2`.
//! - Nodes ascending; nodal vectors are indexed by node first.
//! - Matrices are [`linalg::Mat`] (dense, row-major).
//! - `q` are joint coordinates (theta_1 absolute from the downward vertical, then relative
//!   angles; prismatic joints are displacements along the link's direction), `v = dq/dt`, `u`
//!   generalized forces (zero on passive joints).
//!
//! Dependencies point one way: `recurrence -> quadrature -> basis -> spectral -> transcription
//! <- mechanics`; nothing depends on `py`.

pub mod error;
pub mod linalg;
pub mod ad;
#[cfg(test)]
pub(crate) mod fd;

pub mod recurrence;
pub mod quadrature;
pub mod basis;
pub mod spectral;

pub mod mechanics;

pub mod transcription;

#[cfg(feature = "python")]
mod py;

pub use error::{Error, Result};
