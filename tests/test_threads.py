"""The ode nodes' values, Jacobians and Hessian blocks are spread over threads (``PMOC_THREADS``
caps them): the results must not depend on the number of threads, bit for bit."""


import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs.solve import build_core


def test_ode_hessian_is_the_same_on_any_number_of_threads(monkeypatch):
    core = build_core(pm.problems.get("3crobot-l"), "ode", 12, "chebyshev-lobatto", "gauss", None, 24, None)
    rng = np.random.default_rng(7)
    z = 0.2 * rng.normal(size=core.n_vars)
    z[core.layout.tf] = 6.0
    z[core.layout.p:core.layout.p + 2] = [0.3, 0.7]
    lam = rng.normal(size=core.n_cons)
    out = {}
    for t in ("1", "2", "3"):
        monkeypatch.setenv("PMOC_THREADS", t)
        out[t] = np.asarray(core.hessian(z, 0.8, lam))
    assert np.array_equal(out["1"], out["2"]) and np.array_equal(out["1"], out["3"])
    assert np.all(np.isfinite(out["1"])) and np.any(out["1"] != 0)
    monkeypatch.setenv("PMOC_THREADS", "not a number")  # ignored: the default
    assert np.array_equal(np.asarray(core.hessian(z, 0.8, lam)), out["1"])


@pytest.mark.parametrize("method,segments", [("ode", 40), ("pmoc", 40), ("dae", 40), ("pmoc", None), ("galerkin", 12)])
def test_values_jacobian_and_hessian_are_the_same_on_any_number_of_threads(monkeypatch, method, segments):
    """A fresh NLP per thread count, so that no cached point hides a difference; points of the
    collocation sets are split over threads across set boundaries, ode nodes by ranges."""
    out = {}
    for t in ("1", "2"):
        monkeypatch.setenv("PMOC_THREADS", t)
        n = 64 if segments is None else 16
        core = build_core(pm.problems.get("3crobot"), method, n, "chebyshev-lobatto", "gauss", None, segments, None)
        z = 0.2 * np.random.default_rng(8).normal(size=core.n_vars)
        z[core.layout.tf] = 6.0
        lam = np.random.default_rng(9).normal(size=core.n_cons)
        out[t] = [np.asarray(core.constraints(z)), np.asarray(core.jacobian(z)), np.asarray(core.hessian(z, 0.5, lam))]
    for a, b in zip(out["1"], out["2"]):
        assert np.array_equal(a, b)
    assert all(np.all(np.isfinite(a)) for a in out["1"])
