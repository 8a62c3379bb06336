//! The pyo3 bindings: conversion, GIL release, exceptions. No mathematics lives here.
//!
//! Each submodule registers its own functions and classes in `register`.

use pyo3::prelude::*;

mod errors;
mod ipopt;
mod kernel;
mod mechanics;
mod tracking;
mod transcription;
mod verification;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    ipopt::register(m)?;
    kernel::register(m)?;
    mechanics::register(m)?;
    tracking::register(m)?;
    transcription::register(m)?;
    verification::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
