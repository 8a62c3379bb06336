"""The benchmark's CasADi NLP is the library's NLP: values, Jacobian and Hessian agree at random points.

``bench/vs_casadi.py`` compares solve times of two implementations of *the same* NLP; these
tests are what make that claim checkable (methods ``pmoc``, ``dae`` and ``ode``, one or several
segments). CasADi is an optional (``bench``) dependency: without it the tests are skipped.
"""

from __future__ import annotations

import dataclasses
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench"))
import vs_casadi  # noqa: E402  (imports casadi only when called)

import pmoc_rs as pm  # noqa: E402
from pmoc_rs import problems  # noqa: E402
from pmoc_rs.solve import build_core  # noqa: E402

try:
    import casadi  # noqa: F401

    HAS_CASADI = True
except ImportError:
    HAS_CASADI = False
needs_casadi = pytest.mark.skipif(not HAS_CASADI, reason="casadi is not installed (pip install 'pmoc-rs[bench]')")


def _dense(rows_cols, vals, shape):
    out = np.zeros(shape)
    r, c = (np.asarray(x) for x in rows_cols)
    np.add.at(out, (r, c), np.asarray(vals))
    return out


def _compare(problem, method: str, n: int, segments: int, seed: int = 1) -> None:
    """f, g, the Jacobian and the Lagrangian Hessian of ``casadi_nlp`` against ``NlpCore`` at a
    random point, to round-off relative to the largest entry."""
    import casadi as ca

    core = build_core(problem, method, n, "chebyshev-lobatto", "gauss", segments=segments)
    nlp = vs_casadi.casadi_nlp(problem, method, n, segments=segments)
    assert nlp["x"].numel() == core.n_vars and nlp["g"].numel() == core.n_cons
    rng = np.random.default_rng(seed)
    z = rng.uniform(-1.0, 1.0, core.n_vars)
    lay = core.layout
    if lay.free_tf:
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
    f = float(f.ravel()[0])
    assert abs(f - core.objective(z)) <= 1e-12 * max(1.0, abs(f))
    # ode: M(q)^{-1} at random q with a 0.3 link costs a few digits (observed <= 1e-13 relative)
    tol = 1e-10 if method == "ode" else 1e-12
    scale_g = max(1.0, float(np.max(np.abs(c))))
    np.testing.assert_allclose(g.ravel(), c, rtol=0, atol=tol * scale_g)
    j_ours = _dense(core.jacobian_structure(), core.jacobian(z), (core.n_cons, core.n_vars))
    np.testing.assert_allclose(jac, j_ours, rtol=0, atol=10 * tol * max(1.0, float(np.max(np.abs(jac)))))
    h_low = _dense(core.hessian_structure(), core.hessian(z, sigma, lam), (core.n_vars, core.n_vars))
    h_ours = h_low + np.tril(h_low, -1).T
    np.testing.assert_allclose(hess, h_ours, rtol=0, atol=1e-10 * max(1.0, float(np.max(np.abs(hess)))))


@needs_casadi
@pytest.mark.parametrize("segments", [1, 3])
@pytest.mark.parametrize("name", ["acrobot", "3crobot-l"])
@pytest.mark.parametrize("method", ["pmoc", "dae", "ode"])
def test_casadi_nlp_matches_nlpcore(name: str, method: str, segments: int) -> None:
    _compare(problems.get(name), method, 10 if segments == 1 else 6, segments)


@needs_casadi
@pytest.mark.parametrize("free_tf", [True, False])
@pytest.mark.parametrize("method", ["pmoc", "dae", "ode"])
def test_casadi_nlp_damping_weights_free_ends(method: str, free_tf: bool) -> None:
    """Viscous damping, effort and time weights, a passive middle joint, free (nan) final
    values, fixed or free tf, two segments."""
    chain = pm.Chain.uniform_rods([1.0, 0.7, 0.5], actuated=[True, False, True], damping=[0.1, 0.0, 0.3])
    prob = pm.Problem(name="damped-3", chain=chain, q0=[0, 0, 0], v0=[0, 0, 0], qf=[np.pi, np.nan, 0],
                      vf=[0, np.nan, 0], tf_bounds=(2.0, 5.0) if free_tf else (3.0, 3.0),
                      effort_weights=[1.0, 2.5], time_weight=0.3)
    assert prob.free_tf == free_tf
    _compare(prob, method, 7, 2, seed=2)


@needs_casadi
def test_casadi_nlp_rejects_general_chain() -> None:
    with pytest.raises(ValueError, match="uniform-rod"):
        vs_casadi.casadi_nlp(problems.get("cart-double-pendulum"), "pmoc", 8)
