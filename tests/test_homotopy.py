"""Homotopy routes (pmoc_rs.homotopy): the actuated copy, and the goal route's end agreeing with
a direct solve where both reach the same optimum."""

from __future__ import annotations

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs.homotopy import actuated_copy, route
from pmoc_rs.search import run_specs


def test_actuated_copy_weights_the_passive_joints():
    p = pm.problems.get("3crobot")
    c = actuated_copy(p, 25.0)
    assert c.chain.actuated.all() and c.chain == pm.Chain.uniform_rods([1.0, 0.5, 0.5], actuated=[True] * 3)
    assert c.effort_weights.tolist() == [25.0, 25.0, 1.0]
    assert np.array_equal(c.qf, p.qf) and c.preset == "3crobot"


def test_goal_route_reaches_a_certified_optimum_on_the_pendulum():
    # Measured: the goal route (from the linear guess replayed) ends at a cheaper certified
    # optimum (0.16986) than the direct solve from the same guess (0.23794).
    direct = pm.solve("pendulum", method="ode", n=24, segments=4, guess="linear", refine=True, time_budget=60)
    steps = []
    res = route("pendulum", "goal", method="ode", n=24, segments=4, guess="linear", time_budget=120,
                on_step=steps.append)
    assert res.certified and res.stop == "reached the true problem"
    assert [s["parameter"] for s in steps][0] == 0.0 and steps[-1]["parameter"] == 1.0
    assert all(s["certified"] == s["accepted"] for s in res.path)
    assert direct.certified and res.solution.cost <= direct.cost * (1 + 1e-9)
    assert res.solution.cost == pytest.approx(0.16986163, rel=1e-6)
    c = pm.verify(res.solution)
    assert c.certified and c.boundary_source == "problem" and c.boundary_error < 1e-8


def test_goal_route_start_is_dynamically_feasible():
    from pmoc_rs.homotopy import _feasible_start

    prob = pm.problems.get("3crobot")
    g, q_s, v_s = _feasible_start(prob, "paper")
    t = np.linspace(0.0, g.tf, 7)[1:-1]
    h = 1e-5
    q, v = g.q(t), g.v(t)
    acc = (g.v(t + h) - g.v(t - h)) / (2 * h)
    for i in range(t.size):
        want = prob.chain.forward_dynamics(q[i], v[i], g.u(t[i:i + 1])[0] * prob.actuated)
        assert np.allclose(acc[i], want, atol=1e-5)
    assert np.allclose(g.q(np.array([g.tf]))[0], q_s)


def test_bad_route_arguments():
    with pytest.raises(ValueError, match="rk"):
        route("pendulum", "rk")
    with pytest.raises(ValueError, match="w_end"):
        route("pendulum", "actuation", w_start=10.0, w_end=1.0)
    with pytest.raises(ValueError, match="routes"):
        run_specs(2, routes=("shortcut",))


def test_run_specs_cross_routes():
    specs = run_specs(4, routes=("direct", "goal"))
    assert [(s["guess"], s["route"]) for s in specs] == [("paper", "direct"), ("paper", "goal"),
                                                         ("linear", "direct"), ("linear", "goal")]
