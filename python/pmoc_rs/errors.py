"""The package's exceptions: one base, one class per kind of failure.

The classes are made by the Rust core (``rust/src/py/errors.rs``), which maps each variant of its
one error type to one of them, so Python never tells failures apart by their messages:

- :class:`PmocError`: the base of every error pmoc_rs raises on purpose.
- :class:`InvalidInput` (``PmocError``, ``ValueError``): bad input; the message names the
  argument and the offending value. Every check in the package raises it, so
  ``except ValueError`` keeps working.
- :class:`ConvergenceError` (``PmocError``, ``RuntimeError``): a numerical iteration (an
  eigenvalue sweep, a Newton polish or solve) did not converge.
- :class:`SingularMatrixError` (``ConvergenceError``): a matrix that must be invertible (a mass
  matrix, a Newton system) was singular.
"""

from pmoc_rs._core import ConvergenceError, InvalidInput, PmocError, SingularMatrixError

__all__ = ["PmocError", "InvalidInput", "ConvergenceError", "SingularMatrixError"]
