//! The crate's one error type. Everything a user can trigger is an `Err` before it reaches the
//! bindings; the bindings map each variant to one Python class (`py/errors.rs`): `InvalidArgument`
//! to `pmoc_rs.InvalidInput` (a `ValueError`; the message names the bad value), `NoConvergence` to
//! `pmoc_rs.ConvergenceError`, `Singular` to `pmoc_rs.SingularMatrixError`.

use std::fmt;

/// Errors of the numerical core.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// A bad input; the message names the argument and the offending value.
    InvalidArgument(String),
    /// An iteration (eigenvalue QL sweep, Newton polish, Newton solve) did not converge.
    NoConvergence(String),
    /// A matrix that must be invertible (a mass matrix, a Newton system) was singular.
    Singular(String),
}

/// Result alias used throughout the crate.
pub type Result<T> = std::result::Result<T, Error>;

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::InvalidArgument(m) => write!(f, "{m}"),
            Error::NoConvergence(m) => write!(f, "no convergence: {m}"),
            Error::Singular(m) => write!(f, "singular matrix: {m}"),
        }
    }
}

impl std::error::Error for Error {}

/// `Err(Error::InvalidArgument(format!(...)))`, for early returns in input checks.
#[macro_export]
macro_rules! invalid {
    ($($arg:tt)*) => {
        Err($crate::error::Error::InvalidArgument(format!($($arg)*)))
    };
}

/// Checks that every value is finite; the error names `what`, the index and the value.
pub fn check_finite(what: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|x| !x.is_finite()) {
        Some(i) => invalid!("{what}[{i}] = {} is not finite", values[i]),
        None => Ok(()),
    }
}
