"""The ``limits`` route: input bounds removed (or widened), then tightened to the true ones."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs import homotopy
from pmoc_rs.homotopy import has_input_bounds, limits_copy, limits_factor
from pmoc_rs.records import Step

ROOT = Path(__file__).resolve().parents[1]
PENDULUM = ROOT / "examples" / "torque_limited_pendulum.toml"
CARTPOLE = ROOT / "examples" / "cartpole_swingup_limited.toml"


def test_problem_files_load_with_their_limits():
    p = pm.problems.load(PENDULUM)
    assert p.n_links == 1 and p.tf_bounds == (0.5, 30.0)
    assert np.allclose(p.u_bounds[0], [-2.0]) and np.allclose(p.u_bounds[1], [2.0])
    c = pm.problems.load(CARTPOLE)
    assert list(c.chain.actuated) == [True, False] and has_input_bounds(c)
    assert np.allclose(c.u_bounds[1][0], 10.0)


def test_limits_copy_widens_about_zero_or_the_midpoint_and_removes():
    p = replace(pm.problems.load(PENDULUM), u_bounds=(np.array([-2.0]), np.array([3.0])))
    lo, hi = limits_copy(p, 2.5).u_bounds
    assert np.allclose(lo, [-5.0]) and np.allclose(hi, [7.5])
    q = replace(p, u_bounds=(np.array([1.0]), np.array([3.0])))  # 0 outside: about the midpoint 2
    lo, hi = limits_copy(q, 2.0).u_bounds
    assert np.allclose(lo, [0.0]) and np.allclose(hi, [4.0])
    assert limits_copy(p, math.inf).u_bounds is None
    assert limits_copy(p, 1.0) is p
    with pytest.raises(ValueError, match=">= 1"):
        limits_copy(p, 0.5)


def test_limits_factor_is_where_the_bounds_just_hold_the_control():
    p = pm.problems.load(PENDULUM)
    sol = SimpleNamespace(u=np.array([[0.0], [3.0], [-5.0]]), tf=1.0,
                          u_at=lambda t: np.interp(t, [0.0, 0.5, 1.0], [0.0, 3.0, -5.0])[:, None])
    assert limits_factor(sol, p) == pytest.approx(2.5)
    small = SimpleNamespace(u=np.array([[0.5]]), tf=1.0, u_at=lambda t: 0.5 * np.ones((np.size(t), 1)))
    assert limits_factor(small, p) == 1.0


def test_limits_route_needs_finite_input_bounds():
    p = replace(pm.problems.load(PENDULUM), name="no-limits", u_bounds=None)
    with pytest.raises(ValueError, match="'no-limits' has no finite input bounds"):
        pm.route(p, "limits")
    inf = replace(p, name="inf-limits", u_bounds=(np.array([-np.inf]), np.array([np.inf])))
    with pytest.raises(ValueError, match="'inf-limits'"):
        pm.route(inf, "limits")
    with pytest.raises(ValueError, match="limits_start"):
        pm.route(PENDULUM, "limits", limits_start=1.0)
    with pytest.raises(ValueError, match="limits_step"):
        pm.route(PENDULUM, "limits", limits_step=0.0)


def test_limits_steps_tighten_monotonically_and_halve_on_failure():
    """The step control on a stand-in solver: a step certifies when the bound factor is within a
    factor 1.5 of the last certified one; the relaxed optimum needs 8 times the bound."""
    prob = pm.problems.load(PENDULUM)
    path, solved = [], []

    def fake(problem, factor, ok):
        u = 2.0 * 8.0 * np.array([[0.0], [1.0], [-0.5]]) if problem.u_bounds is None else np.zeros((3, 1))
        return SimpleNamespace(certified=ok, success=True, status="solve_succeeded", n=16, tf=1.0, u=u,
                               u_at=lambda t, u=u: np.interp(t, [0.0, 0.5, 1.0], u[:, 0])[:, None],
                               timings={"total_s": 1.0}, problem=problem)

    def run(p, g, n, seg, parameter, budget=None, extra=None):
        f = math.inf if p.u_bounds is None else float(p.u_bounds[1][0]) / 2.0
        last = next((r["parameter"] for r in reversed(path) if r["certified"]), None)
        last = 8.0 if last == math.inf else last  # the relaxed optimum needs 8 x the bound
        ok = last is None or f >= last / 1.5
        path.append(Step(parameter=parameter, certified=ok, time_s=1.0, extra={"factor": f}))
        solved.append(p)
        return fake(p, f, ok)

    c = homotopy._Context(prob=prob, run=run, mesh=lambda s: None, left=lambda: 100.0, n=16, segments=4, path=path,
                          t0=0.0, min_step=1e-2, step_budget=60.0, time_budget=600.0, max_nodes=2048)
    res = homotopy._limits_route(c, "linear", math.inf, 1.0)
    assert res.certified and res.solution.problem is prob  # ends on the true problem itself
    assert path[0]["parameter"] == math.inf and path[0]["needs"] == pytest.approx(8.0)
    accepted = [r["parameter"] for r in path if r["accepted"]]
    assert accepted[0] == math.inf and accepted[-1] == 1.0 and len(accepted) > 3
    assert all(b < a for a, b in zip(accepted, accepted[1:]))  # strictly tighter, every step
    assert any(not r["accepted"] for r in path)  # the whole way first failed, and was halved
    for r, p in zip(path, solved):  # each step's problem has the bounds its parameter says
        assert r["factor"] == pytest.approx(r["parameter"])


def test_limits_route_certifies_the_torque_limited_pendulum():
    res = pm.route(PENDULUM, "limits", method="ode", n=16, segments=4, guess="linear", time_budget=90)
    assert res.certified, (res.stop, res.path)
    sol = res.solution
    assert pm.verify(sol).certified
    u = sol.u_at(np.linspace(0.0, sol.tf, 20001))
    assert np.abs(u).max() <= 2.0 + 1e-6 and np.abs(sol.u).max() <= 2.0 + 1e-6
    assert sol.name == "torque-limited-pendulum"  # the true problem, not a relaxed copy
    params = [r["parameter"] for r in res.path if r["accepted"]]
    assert params[0] == math.inf and params[-1] == 1.0
    assert all(b < a for a, b in zip(params, params[1:]))


@pytest.mark.slow  # a 12-run search: ~35 s
def test_search_routes_an_input_bounded_problem_through_limits():
    from pmoc_rs.search import default_routes, run_specs

    p = pm.problems.load(PENDULUM)
    assert default_routes(p) == ("limits", "direct")
    assert default_routes(pm.problems.get("acrobot")) == ("direct",)
    assert default_routes(replace(p, u_bounds=None)) == ("direct",)
    specs = run_specs(4, routes=default_routes(p))
    assert [s["route"] for s in specs] == ["limits", "direct", "limits", "direct"]
    # replay_tol: the 28 s pumping motion replays off by ~8e-3 on [0, tf/2] from a 4e-8 residual
    # (docs/routes.md, "limits"); the certificate itself is the default one
    res = pm.search(p, starts=1, guesses=["linear"], workers=1, time_budget=120, run_budget=90, n=16,
                    replay_tol=1e-2)
    assert res.runs[0]["route"] == "limits"
    assert res.runs[0]["certified"], res.runs[0]["reason"]
    assert np.abs(res.best.u_at(np.linspace(0.0, res.best.tf, 20001))).max() <= 2.0 + 1e-6
