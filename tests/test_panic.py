"""A panic inside the Rust core surfaces as RuntimeError and the process survives."""

import pytest

import pmoc_rs as pm
from pmoc_rs import _core


def test_panic_becomes_runtime_error_and_process_survives() -> None:
    with pytest.raises(RuntimeError, match="deliberate panic"):
        _core._panic_for_test()
    # Still alive and working.
    x, w = pm.quadrature.gauss(3)
    assert abs(w.sum() - 2.0) < 1e-15
    with pytest.raises(RuntimeError):
        _core._panic_for_test()
