"""The de-aliased Galerkin PMOC and hp segments (issue 7): agreement with pmoc(gauss) on a
resolved problem, junction conditions, block sparsity linear in the number of segments."""

from __future__ import annotations

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs.problem import Problem
from pmoc_rs.solve import build_core


def _fixed(name: str, tf: float) -> Problem:
    p = pm.problems.get(name)
    return Problem(name=f"{name}-tf{tf:g}", chain=p.chain, q0=p.q0, v0=p.v0, qf=p.qf, vf=p.vf,
                   tf_bounds=(tf, tf))


@pytest.fixture(scope="module")
def pendulum_runs():
    problem = _fixed("pendulum", 3.0)
    out, prev = {}, None
    for n in (8, 12, 16, 24):
        a = pm.solve(problem, method="pmoc", n=n, guess=prev or "linear")
        b = pm.solve(problem, method="galerkin", n=n, guess=a)
        assert a.success and b.success
        out[n] = (a.cost, b.cost)
        prev = a
    return out


def test_galerkin_agrees_with_pmoc_gauss_as_n_grows(pendulum_runs):
    gaps = [abs(a - b) for a, b in (pendulum_runs[n] for n in (8, 12, 16, 24))]
    # Measured: 2.2e-4, 1.9e-6, 2.1e-9, 8.5e-12 (spectral).
    assert gaps[0] > 1e-6
    assert all(g2 < g1 for g1, g2 in zip(gaps, gaps[1:]))
    assert gaps[-1] < 1e-10


def test_segmented_solve_matches_the_single_polynomial(pendulum_runs):
    problem = _fixed("pendulum", 3.0)
    single = pendulum_runs[24][0]
    for method in ("pmoc", "dae", "galerkin", "ode"):
        sol = pm.solve(problem, method=method, n=14, segments=3, guess="linear")
        assert sol.success, (method, sol.status)
        assert sol.segment_bounds is not None and sol.segment_bounds.shape == (4,)
        assert sol.q.shape == (42, 1)
        assert sol.cost == pytest.approx(single, rel=1e-6), method


def test_junctions_are_continuous_in_q_and_momentum():
    problem = _fixed("chain-2", 3.0)
    sol = pm.solve(problem, method="galerkin", n=12, segments=[0.0, 0.3, 0.7, 1.0], guess="linear")
    assert sol.success
    n = 12
    chain = sol.chain
    for j in (1, 2):
        left, right = j * n - 1, j * n  # last node of segment j-1, first of segment j
        assert sol.t[left] == pytest.approx(sol.t[right], abs=1e-14)
        np.testing.assert_allclose(sol.q[left], sol.q[right], atol=1e-12)
        np.testing.assert_allclose(chain.momentum(sol.q[left], sol.v[left]),
                                   chain.momentum(sol.q[right], sol.v[right]), atol=1e-10)


def test_segments_on_a_gauss_grid():
    problem = _fixed("pendulum", 3.0)
    sol = pm.solve(problem, method="pmoc", n=10, grid="legendre-gauss", segments=2, guess="linear")
    assert sol.success
    # No node sits on the junction; the polynomials still meet there.
    tj = sol.segment_bounds[1]
    assert not np.any(np.isclose(sol.t, tj))
    assert sol.q_at(tj - 1e-12)[0] == pytest.approx(sol.q_at(tj + 1e-12)[0], abs=1e-9)


@pytest.mark.parametrize("method", ["pmoc", "dae", "galerkin", "ode"])
def test_derivative_nonzeros_grow_linearly_in_the_number_of_segments(method):
    problem = pm.problems.get("acrobot")
    nnz = {}
    for k in (2, 4, 8):
        core = build_core(problem, method, 10, "chebyshev-lobatto", "gauss", None, k)
        nnz[k] = (len(core.jacobian_structure()[0]), len(core.hessian_structure()[0]))
    for which in (0, 1):
        r1 = nnz[4][which] / nnz[2][which]
        r2 = nnz[8][which] / nnz[4][which]
        assert 1.8 < r1 < 2.05 and 1.8 < r2 < 2.05, (method, which, nnz)


@pytest.mark.parametrize("segments,match", [(0, "segments must be >= 1"), ([0.0, 0.5], "ascend strictly"),
                                            ([0.0, 0.6, 0.4, 1.0], "ascend strictly"), ("2", "count or ascending"),
                                            (True, "count or ascending")])
def test_bad_segments(segments, match):
    with pytest.raises(ValueError, match=match):
        pm.solve("acrobot", n=8, segments=segments)
