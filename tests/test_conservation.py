"""Noether (docs/theory.md §6) on the cart-double-pendulum preset: the cart coordinate is cyclic and
unforced, so the horizontal momentum ``L_v[0]`` is conserved by every pmoc metric and dae at all
nodes, by galerkin between the two ends (its weak form with the constant test function), and by
dmoc as its discrete (midpoint) momentum. ode is measured, not required."""

from __future__ import annotations

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs.verify import dmoc_momentum_drift, momentum_drift

# Feasibility to 1e-12: conservation holds on the feasible set, so it is measured only as well as
# the constraints are met (Ipopt's default acceptable level would stop at 1e-2). 1e-13 is at the
# rounding floor of these rows: on an AMD EPYC machine (2026-12-16) pmoc-quadrature ended with
# error_in_step_computation and galerkin with restoration_failed after 300-700 iterations, while
# 1e-12 converges in 22 and 89 with momentum drifts of 1.5e-15 and 9.5e-16 (ends). The tight
# solve starts from a solve with Ipopt's defaults: from "linear" with the tight tolerances, Ipopt's
# path is rounding-sensitive (on an Intel Xeon machine, 2026-12-19, pmoc-quadrature went into
# restoration and stopped at 25.16 with error_in_step_computation on two builds; warm-started it
# converges in 4 iterations to the 1.7504239 of the default solve).
TIGHT = dict(tol=1e-10, constr_viol_tol=1e-12, acceptable_constr_viol_tol=1e-12, max_iter=1000)


def tight_solve(problem, **kw):
    """Ipopt's defaults from "linear", then the tight tolerances warm-started from there."""
    first = pm.solve(problem, guess="linear", **kw)
    return pm.solve(problem, guess=first, **kw, **TIGHT)


@pytest.fixture(scope="module")
def problem():
    p = pm.problems.get("cart-double-pendulum")
    assert p.chain.joint_types == "PRR" and not p.actuated[0]
    # The Lagrangian does not depend on the cart position.
    q = np.array([[0.0, 0.3, -0.2], [5.0, 0.3, -0.2]])
    v = np.array([[0.1, 0.2, 0.3]] * 2)
    d = p.chain.derivatives(q, v)
    assert np.allclose(d["Lq"][:, 0], 0.0, atol=1e-15) and np.allclose(d["Lv"][0], d["Lv"][1])
    return p


@pytest.mark.parametrize("method,metric", [("pmoc", "gauss"), ("pmoc", "lobatto"), ("pmoc", "quadrature"),
                                           ("dae", "gauss")])
def test_collocated_forms_conserve_momentum_at_every_node(problem, method, metric):
    s = tight_solve(problem, method=method, metric=metric, n=12)
    assert s.success, s.status
    drift = momentum_drift(s, 0)
    assert drift["rel"] <= 1e-10, drift
    # Not trivially: the pendulum's swing moves the cart.
    assert np.ptp(s.q[:, 0]) > 1e-2


def test_galerkin_conserves_momentum_between_the_ends(problem):
    s = tight_solve(problem, method="galerkin", n=12)
    assert s.success, s.status
    drift = momentum_drift(s, 0)
    scale = np.max(np.abs(s.chain.momentum(s.q, s.v)))
    assert drift["ends"] <= 1e-10 * scale, drift
    # (At the interior nodes L_v(q_i, (Dq)_i) is not the conserved quantity of the weak form.)


def test_dmoc_conserves_its_discrete_momentum(problem):
    s = tight_solve(problem, method="dmoc", n=24)
    assert s.success, s.status
    assert dmoc_momentum_drift(s, 0)["rel"] <= 1e-10


def test_ode_drift_is_measured(problem):
    """ode enforces the ODE at the nodes only: its nodal momentum drifts (0.96 relative measured
    at n = 12), orders of magnitude above the collocated forms' 1e-10. An independent recomputation
    of the drift from ``Chain.momentum`` at the nodes agrees with ``momentum_drift``."""
    s = tight_solve(problem, method="ode", n=12)
    assert s.success, s.status
    drift = momentum_drift(s, 0)
    p0 = np.asarray(s.chain.momentum(s.q, s.v))[:, 0]
    assert drift["rel"] > 1e-4, drift
    assert np.max(np.abs(p0 - p0[0])) > 1e-4 * np.max(np.abs(p0))
