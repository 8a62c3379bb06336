//! Mechanical systems.
pub mod chain;
