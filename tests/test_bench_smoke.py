"""The benchmark's CasADi NLP is the library's NLP: values, Jacobian and Hessian agree at random points.

``bench/vs_casadi.py`` compares solve times of two implementations of *the same* NLP; this test
is what makes that claim checkable. CasADi is an optional (``bench``) dependency: without it the
test is skipped.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

ca = pytest.importorskip("casadi", reason="casadi is not installed (pip install 'pmoc-rs[bench]')")

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench"))
import vs_casadi  # noqa: E402

from pmoc_rs import problems  # noqa: E402
from pmoc_rs.solve import build_core  # noqa: E402


def _dense(core, rows_cols, vals, shape):
    out = np.zeros(shape)
    r, c = (np.asarray(x) for x in rows_cols)
    np.add.at(out, (r, c), np.asarray(vals))
    return out


@pytest.mark.parametrize("name", ["acrobot", "3crobot-l"])
@pytest.mark.parametrize("method", ["pmoc", "dae"])
def test_casadi_nlp_matches_nlpcore(name: str, method: str) -> None:
    n = 10
    problem = problems.get(name)
    core = build_core(problem, method, n, "chebyshev-lobatto", "gauss")
    nlp = vs_casadi.casadi_nlp(problem, method, n)
    assert nlp["x"].numel() == core.n_vars and nlp["g"].numel() == core.n_cons
    rng = np.random.default_rng(1)
    z = rng.uniform(-1.0, 1.0, core.n_vars)
    lay = core.layout
    z[lay.tf] = 3.3
    if lay.n_design:
        z[lay.p:lay.p + 2] = [0.3, 0.65]
    lam = rng.standard_normal(core.n_cons)
    sigma = 0.7
    x, lg, sg = nlp["x"], ca.SX.sym("lam", core.n_cons), ca.SX.sym("sigma")
    lagr = sg * nlp["f"] + ca.dot(lg, nlp["g"])
    fun = ca.Function("F", [x, lg, sg], [nlp["f"], nlp["g"], ca.jacobian(nlp["g"], x), ca.hessian(lagr, x)[0]])
    f, g, jac, hess = (np.asarray(ca.DM(v).full()) for v in fun(z, lam, sigma))
    c = np.asarray(core.constraints(z))
    scale = max(1.0, float(np.max(np.abs(c))))
    f = float(f.ravel()[0])
    assert abs(f - core.objective(z)) <= 1e-12 * max(1.0, abs(f))
    np.testing.assert_allclose(g.ravel(), c, rtol=0, atol=1e-12 * scale)
    j_ours = _dense(core, core.jacobian_structure(), core.jacobian(z), (core.n_cons, core.n_vars))
    np.testing.assert_allclose(jac, j_ours, rtol=0, atol=1e-11 * max(1.0, float(np.max(np.abs(jac)))))
    h_low = _dense(core, core.hessian_structure(), core.hessian(z, sigma, lam), (core.n_vars, core.n_vars))
    h_ours = h_low + np.tril(h_low, -1).T
    np.testing.assert_allclose(hess, h_ours, rtol=0, atol=1e-10 * max(1.0, float(np.max(np.abs(hess)))))


def test_casadi_nlp_rejects_general_chain() -> None:
    with pytest.raises(ValueError, match="uniform-rod"):
        vs_casadi.casadi_nlp(problems.get("cart-double-pendulum"), "pmoc", 8)
