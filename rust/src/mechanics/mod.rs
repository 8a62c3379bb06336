//! Mechanical systems: planar serial chains ([`Chain`], conventions in [`chain`]), the
//! node-wise derivative kernels of their Lagrangian ([`derivatives`]) and batched dynamics
//! ([`dynamics`]).
pub mod chain;
pub mod derivatives;
pub mod dynamics;

pub use chain::{Chain, Design, Joint};
pub use derivatives::{adjoint_second, first_order, second_and_third, second_order, third_contracted, tip_second_order};
pub use dynamics::{derivatives, energy, forward_dynamics, lagrangian, mass_matrix, momentum, Derivatives};

#[cfg(test)]
mod tests;
