"""The ode Hessian's per-node blocks are spread over threads (``PMOC_THREADS`` caps them): the
result must not depend on the number of threads, bit for bit."""

import os

import numpy as np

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
