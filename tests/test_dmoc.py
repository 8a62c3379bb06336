"""DMOC (docs/theory.md §4): derivatives against finite differences through the Python binding, the
solution format, and second-order convergence of the cost on a fixed-tf swing-up."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs import _core
from pmoc_rs.problem import Problem
from pmoc_rs.solve import build_core

from conftest import check_derivatives


@pytest.mark.parametrize("name", ["acrobot", "3crobot-l"])
def test_derivatives_match_finite_differences(name):
    prob = pm.problems.get(name)
    core = build_core(prob, "dmoc", 5, "chebyshev-lobatto", "gauss")
    assert isinstance(core, _core.NlpCore) and core.method == "dmoc" and "v" not in core.layout.blocks
    lay = core.layout
    rng = np.random.default_rng(4)
    z = rng.uniform(-1, 1, lay.n_vars)
    z[lay.tf] = 2.5
    if lay.n_design:
        z[lay.p:] = [0.4, 0.6]
    assert check_derivatives(core, z, rng.uniform(-1, 1, lay.n_cons)) > 1e-3


def test_solution_is_the_piecewise_linear_trajectory():
    s = pm.solve("pendulum", method="dmoc", n=12, guess="linear")
    assert s.success and s.method == "dmoc" and s.grid == "uniform" and s.n == 12
    k = 12
    assert s.t.shape == (2 * k,) and s.segment_bounds.shape == (k + 1,)
    h = s.tf / k
    assert np.allclose(np.diff(s.segment_bounds), h)
    qn = np.concatenate([s.q[0::2], s.q[-1:]])
    assert np.allclose(s.v[0::2], np.diff(qn, axis=0) / h) and np.array_equal(s.v[0::2], s.v[1::2])
    assert np.array_equal(s.u[0::2], s.u[1::2])
    # Interpolation is piecewise linear; the cost is sum_k h u_k^2.
    mid = 0.5 * (s.segment_bounds[3] + s.segment_bounds[4])
    assert np.allclose(s.q_at(mid), 0.5 * (qn[3] + qn[4]))
    assert s.cost == pytest.approx(h * np.sum(s.u[0::2, 0] ** 2), rel=1e-12)
    # Boundary conditions: q exactly, velocities through the discrete Legendre transforms.
    assert abs(s.q[0, 0]) < 1e-12 and s.q[-1, 0] == pytest.approx(math.pi, abs=1e-9)


def test_segments_do_not_apply_to_dmoc():
    with pytest.raises(ValueError, match="segments"):
        pm.solve("pendulum", method="dmoc", n=8, segments=2)


def _fixed_tf_pendulum(tf: float = 3.0) -> Problem:
    p = pm.problems.get("pendulum")
    return Problem(name="pendulum-fixed-tf", chain=p.chain, q0=p.q0, v0=p.v0, qf=p.qf, vf=p.vf,
                   tf_bounds=(tf, tf))


def test_cost_converges_at_second_order():
    prob = _fixed_tf_pendulum()
    ref = pm.solve(prob, method="pmoc", n=32, guess="linear", tol=1e-13)
    assert pm.verify(ref, replay=False).certified
    errs = []
    guess = "linear"
    for k in (16, 32, 64):
        s = pm.solve(prob, method="dmoc", n=k, guess=guess, tol=1e-13)
        assert s.success
        errs.append(abs(s.cost - ref.cost))
        guess = s
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 1.8) & (orders < 2.2)), (errs, orders)
