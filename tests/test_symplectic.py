"""Simulation mode (docs/theory.md §6): the flow map of one step and its Jacobian. quadrature and
galerkin are exactly symplectic; gauss and lobatto are not (their defect is measured, and it
shrinks as the step is resolved). The Jacobian is checked against finite differences and a
resolved step against the true flow (SciPy DOP853)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pmoc_rs as pm
from pmoc_rs.verify import simulate_step, symplectic_defect

GRIDS = ("chebyshev-lobatto", "legendre-lobatto")


def _double():
    return pm.Chain.uniform_rods([1.0, 1.0])


def _pendulum():
    return pm.Chain.uniform_rods([1.0])


def _u(n):
    return 0.1 * np.sin(0.7 * np.arange(2 * n)).reshape(n, 2)


@pytest.mark.parametrize("grid", GRIDS)
@pytest.mark.parametrize("scheme", [("pmoc", "quadrature"), ("galerkin", "gauss")])
def test_variational_schemes_are_symplectic(grid, scheme):
    method, metric = scheme
    for n, h in [(6, 1.5), (10, 2.0)]:
        _, _, J = simulate_step(_double(), [0.4, -0.3], [0.1, 0.2], _u(n), h, n=n, metric=metric, method=method,
                                grid=grid)
        assert symplectic_defect(J) <= 1e-10
        _, _, J1 = simulate_step(_pendulum(), [1.0], [0.0], 0.0, 3.0, n=n, metric=metric, method=method, grid=grid)
        assert abs(np.linalg.det(J1) - 1.0) <= 1e-10


@pytest.mark.parametrize("metric", ["gauss", "lobatto"])
def test_dense_metrics_are_not_exactly_symplectic(metric):
    # Pendulum, h = 3, chebyshev-lobatto: a measurable defect at N = 4 that falls as N grows.
    defects = []
    for n in (4, 6, 8, 12):
        _, _, J = simulate_step(_pendulum(), [1.0], [0.0], 0.0, 3.0, n=n, metric=metric)
        defects.append(abs(np.linalg.det(J) - 1.0))
    assert defects[0] > 1e-3
    assert defects[-1] < 1e-4 and defects[-1] < defects[0] * 1e-2
    # On legendre-lobatto the lobatto metric is diagonal (= quadrature): exactly symplectic there.
    _, _, J = simulate_step(_pendulum(), [1.0], [0.0], 0.0, 3.0, n=5, metric=metric, grid="legendre-lobatto")
    det = abs(np.linalg.det(J) - 1.0)
    assert (det < 1e-12) if metric == "lobatto" else (det > 1e-4)


@pytest.mark.parametrize("scheme", [("pmoc", "gauss"), ("pmoc", "quadrature"), ("galerkin", "gauss")])
def test_flow_jacobian_matches_finite_differences(scheme):
    method, metric = scheme
    x0 = np.array([0.4, -0.3, 0.1, 0.2])
    n = 7

    def flow(x):
        qh, ph, _ = simulate_step(_double(), x[:2], x[2:], _u(n), 0.8, n=n, metric=metric, method=method)
        return np.concatenate([qh, ph])

    _, _, J = simulate_step(_double(), x0[:2], x0[2:], _u(n), 0.8, n=n, metric=metric, method=method)
    eps = 1e-6
    fd = np.stack([(flow(x0 + eps * e) - flow(x0 - eps * e)) / (2 * eps) for e in np.eye(4)], axis=1)
    assert np.allclose(J, fd, atol=1e-7, rtol=1e-7)


def test_resolved_step_is_the_true_flow():
    chain = _double()
    q0, v0 = np.array([0.4, -0.3]), np.array([0.1, 0.2])
    p0 = chain.momentum(q0, v0)
    h, n = 1.0, 20
    qh, ph, _ = simulate_step(chain, q0, p0, 0.0, h, n=n, metric="gauss")

    def rhs(t, y):
        return np.concatenate([y[2:], chain.forward_dynamics(y[:2], y[2:], np.zeros(2))])

    r = solve_ivp(rhs, (0, h), np.concatenate([q0, v0]), method="DOP853", rtol=1e-13, atol=1e-13)
    assert np.allclose(qh, r.y[:2, -1], atol=1e-10)
    assert np.allclose(ph, chain.momentum(r.y[:2, -1], r.y[2:, -1]), atol=1e-10)


def test_bad_input():
    with pytest.raises(ValueError, match="end nodes"):
        simulate_step(_pendulum(), [1.0], [0.0], 0.0, 1.0, n=5, grid="legendre-gauss")
    with pytest.raises(ValueError, match="u has shape"):
        simulate_step(_double(), [0.0, 0.0], [0.0, 0.0], np.zeros((3, 2)), 1.0, n=5)
    with pytest.raises(ValueError, match="h = "):
        simulate_step(_pendulum(), [1.0], [0.0], 0.0, -1.0, n=5)
    with pytest.raises(ValueError, match="unknown simulation method"):
        simulate_step(_pendulum(), [1.0], [0.0], 0.0, 1.0, n=5, method="dae")
