"""Soft goals (``Problem.goal_weights``): exact derivatives, the penalty's limit, the certificate's
cost, files, bad input, and the ``soft-goal`` route."""

from dataclasses import replace

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs.homotopy import route, soft_goal_copy
from pmoc_rs.solve import build_core

from conftest import check_derivatives


@pytest.mark.parametrize("name,method", [("acrobot", "ode"), ("acrobot", "pmoc"), ("acrobot", "dae"),
                                         ("3crobot-l", "galerkin"), ("cart-double-pendulum", "pmoc")])
def test_soft_goal_derivatives_match_finite_differences(name, method):
    rng = np.random.default_rng(3)
    p = pm.problems.get(name)
    d = p.n_links
    w = rng.uniform(0.5, 3.0, 2 * d) * ~np.isnan(np.concatenate([p.qf, p.vf]))
    p = replace(p, goal_weights=w)
    core = build_core(p, method, 6, "chebyshev-lobatto", "gauss", None, 2, None)
    plain = build_core(replace(p, goal_weights=None), method, 6, "chebyshev-lobatto", "gauss", None, 2, None)
    assert core.n_cons == plain.n_cons  # a soft goal adds cost, not rows
    lay = core.layout
    z = 0.3 * rng.normal(size=core.n_vars)
    if lay.free_tf:
        z[lay.tf] = 4.0
    if lay.n_design:
        z[lay.p:lay.p + lay.n_design] = 0.5
    assert check_derivatives(core, z, rng.normal(size=core.n_cons)) > 1e-3


def test_penalty_times_miss_tends_to_the_hard_multipliers():
    """KKT: the soft optimum has ``w c_i = lambda_i + O(1/w)``, where ``lambda`` are the hard
    problem's final-value multipliers (Ipopt's Lagrangian ``f + lambda^T c``)."""
    p = replace(pm.problems.get("pendulum"), tf_bounds=(3.0, 3.0))
    hard = pm.solve(p, method="ode", n=24, segments=2, guess="linear", tol=1e-12)
    assert hard.success
    d = p.n_links
    lam = hard.multipliers["boundary"][2 * d:]
    errs = []
    for w in (1e3, 1e5):
        soft = pm.solve(replace(p, goal_weights=w), method="ode", n=24, segments=2, guess=hard, tol=1e-12)
        assert soft.success
        miss = np.concatenate([soft.q[-1] - p.qf, soft.v[-1] - p.vf])
        errs.append(np.max(np.abs(w * miss - lam)) / np.max(np.abs(lam)))
        assert soft.cost <= hard.cost + 1e-9  # the hard optimum is feasible for the soft problem
    assert errs[1] < 1e-3
    assert errs[1] < errs[0] / 30  # O(1/w): 100 times the weight, about 100 times closer


def test_certificate_counts_the_penalty_and_skips_soft_targets(tmp_path):
    p = replace(pm.problems.get("pendulum"), tf_bounds=(3.0, 3.0), goal_weights=[2.0, 0.5])
    sol = pm.solve(p, method="pmoc", n=20, segments=2, guess="linear", tol=1e-12)
    cert = pm.verify(sol)
    miss = np.array([sol.q[-1, 0] - np.pi, sol.v[-1, 0]])
    assert np.max(np.abs(miss)) > 1e-3  # a soft goal is missed, and that is not a boundary error
    assert cert.boundary["qf"] == 0.0 and cert.boundary["vf"] == 0.0
    assert cert.certified, cert.reasons
    effort = pm.verify(replace(sol, problem=replace(p, goal_weights=None))).cost_recomputed
    assert cert.cost_recomputed == pytest.approx(effort + 0.5 * (2.0 * miss[0] ** 2 + 0.5 * miss[1] ** 2), rel=1e-9)
    assert abs(cert.cost_error) < 1e-8
    f = tmp_path / "soft.npz"
    sol.save(f)
    again = pm.load(f)
    assert np.array_equal(again.problem.goal_weights, [2.0, 0.5])
    assert pm.verify(again).cost_recomputed == pytest.approx(cert.cost_recomputed, rel=1e-12)
    assert pm.Problem.from_dict(p.to_dict()).goal_weights.tolist() == [2.0, 0.5]


def test_soft_goal_bad_input_names_the_value():
    p = pm.problems.get("pendulum")
    with pytest.raises(ValueError, match="goal_weights needs 2 d = 2"):
        replace(p, goal_weights=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="finite and >= 0"):
        replace(p, goal_weights=[-1.0, 0.0])
    with pytest.raises(ValueError, match="finite and >= 0"):
        replace(p, goal_weights=[np.nan, 0.0])
    with pytest.raises(ValueError, match=r"free \(nan\) final values vf\[0\]"):
        replace(p, vf=[np.nan], goal_weights=[1.0, 1.0])
    with pytest.raises(ValueError, match="dmoc"):
        pm.solve(replace(p, goal_weights=1.0), method="dmoc", n=16)
    assert not replace(p, goal_weights=0.0).soft_goal and replace(p, goal_weights=[0.0, 1.0]).soft_goal


def test_problem_file_goal_weights(tmp_path):
    from pmoc_rs import problem_file

    text = problem_file.dumps(replace(pm.problems.get("acrobot"), goal_weights=[1, 2, 3, 4]))
    f = tmp_path / "p.toml"
    f.write_text(text)
    assert problem_file.load(f).goal_weights.tolist() == [1, 2, 3, 4]
    f.write_text(text.replace("goal_weights = [", "goal_weights = [true, "))
    with pytest.raises(ValueError, match="cost.goal_weights"):
        problem_file.load(f)


def test_rest_guess_stays_at_the_start():
    p = pm.problems.get("acrobot")
    g = pm.problems.initial_guess(p, "rest")
    t = np.linspace(0, g.tf, 7)
    assert g.tf == p.tf_bounds[1] and g.source == "rest"
    assert np.all(g.q(t) == p.q0) and np.all(g.v(t) == 0) and np.all(g.u(t) == 0)


def test_soft_goal_route_certifies_the_pendulum():
    """From rest, the weight grows in decades to 1e6 and then the hard goal: each step certified;
    it ends at the cheapest pendulum optimum known (0.169862, tests/test_homotopy.py)."""
    res = route("pendulum", "soft-goal", n=16, segments=4, time_budget=120, rho_end=1e4)
    assert res.certified, res.stop
    assert [r["certified"] for r in res.path if r.get("accepted")] and all(
        r["certified"] for r in res.path if r.get("accepted"))
    assert res.path[0]["parameter"] == 1.0 and "stage" not in res.path[0]
    # the closing goal stage: from where the last soft step ends (lam = 0), then the whole way
    closing = [r for r in res.path if r.get("stage") == "goal"]
    assert [r["parameter"] for r in closing] == [0.0, 1.0] and all(r["certified"] for r in closing)
    assert res.solution.name == "pendulum" and not res.solution.problem.soft_goal
    cert = pm.verify(res.solution)
    assert cert.certified and cert.boundary_error < 1e-8
    assert res.solution.cost == pytest.approx(0.169862, abs=2e-6)


def test_soft_goal_copy_keeps_free_entries_hard():
    p = pm.problems.get("cart-double-pendulum")
    s = soft_goal_copy(p, 10.0)
    target = np.concatenate([p.qf, p.vf])
    assert np.all(s.goal_weights[np.isnan(target)] == 0) and np.all(s.goal_weights[~np.isnan(target)] == 10.0)


def test_search_runs_the_soft_goal_route(tmp_path):
    """``pm.search(..., routes=["soft-goal"])`` (``pmoc search --routes soft-goal``): the route is
    one start among others; its run is certified, stored, and beats or ties the direct run."""
    res = pm.search("pendulum", guesses=["rest", "linear"], routes=["direct", "soft-goal"], workers=1,
                    store=tmp_path / "s.sqlite", time_budget=120, run_budget=60, n=16, segments=4)
    by = {(r["guess"], r["route"]): r for r in res.runs}
    soft = by[("rest", "soft-goal")]
    assert soft["certified"], soft
    assert res.best is not None and res.best.cost <= soft["cost"] + 1e-9
    assert res.best.cost == pytest.approx(0.169862, abs=2e-6)


def test_a_route_resumes_from_its_last_certified_step():
    """``RouteResult.last_step`` / ``last_parameter``: the last certified homotopy step, from which
    a route continues (what a route that ran out of budget hands back)."""
    first = route("pendulum", "soft-goal", n=16, segments=4, time_budget=120, rho_end=100.0)
    assert first.last_step is not None and first.last_step.certified
    assert first.last_parameter == pytest.approx(100.0)
    assert first.last_step.problem.goal_weights[0] == pytest.approx(100.0)
    more = route("pendulum", "soft-goal", n=16, segments=4, time_budget=120, guess=first.last_step,
                 rho_start=first.last_parameter, rho_end=1e4)
    assert more.certified and more.path[0]["parameter"] == pytest.approx(100.0)
    assert more.solution.cost == pytest.approx(0.169862, abs=2e-6)
