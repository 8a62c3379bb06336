"""Homotopy routes (pmoc_rs.homotopy): the actuated copy, and the goal route's end agreeing with
a direct solve where both reach the same optimum."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs.homotopy import actuated_copy, route
from pmoc_rs.search import run_specs
from pmoc_rs.records import Step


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


def _design_problem():
    chain = pm.Chain.uniform_rods([0.8, 0.8], actuated=[True, True])
    return pm.Problem(name="design-double-pendulum", chain=chain, q0=[0.0, 0.0], v0=[0.0, 0.0],
                      qf=[np.pi, 0.0], vf=[0.0, 0.0], tf_bounds=(1.0, 6.0), design=(0, 1),
                      design_bounds=((0.3, 1.3), (0.3, 1.3)), design_equalities=(((1.0, 1.0), 1.6),))


def test_design_points_meet_bounds_and_equalities():
    from pmoc_rs.homotopy import design_points

    pts = design_points(_design_problem(), 3)
    assert np.allclose(pts, [[0.55, 1.05], [0.8, 0.8], [1.05, 0.55]], atol=1e-12)
    p3 = pm.problems.get("3crobot-l")
    for x in design_points(p3, 4):
        assert abs(x.sum() - 1.0) < 1e-12 and np.all((x >= 0.05) & (x <= 0.95))
    # three lengths, one equality: the general (Sobol + projection) branch
    chain = pm.Chain.uniform_rods([1.0, 0.5, 0.5], actuated=[False, False, True])
    p = pm.Problem(name="x", chain=chain, q0=np.zeros(3), v0=np.zeros(3), qf=[np.pi, 0, 0], vf=np.zeros(3),
                   design=(0, 1, 2), design_bounds=((0.2, 1.5),) * 3, design_equalities=(((1.0, 1.0, 1.0), 2.0),))
    pts = design_points(p, 5)
    assert len(pts) == 5 and len({tuple(np.round(x, 9)) for x in pts}) == 5
    for x in pts:
        assert abs(x.sum() - 2.0) < 1e-9 and np.all((x >= 0.2) & (x <= 1.5))
    with pytest.raises(ValueError, match="no design lengths"):
        design_points(pm.problems.get("acrobot"), 3)
    with pytest.raises(ValueError, match="sweep"):
        design_points(p3, 0)


def test_fixed_design_copy_checks_the_point():
    from pmoc_rs.homotopy import fixed_design_copy

    p = pm.problems.get("3crobot-l")
    f = fixed_design_copy(p, [0.3, 0.7])
    assert f.design == () and np.allclose(f.chain.lengths, [1.0, 0.3, 0.7])
    assert np.allclose(f.chain.masses, [1.0, 0.3, 0.7])  # uniform rods: masses follow
    with pytest.raises(ValueError, match="equality"):
        fixed_design_copy(p, [0.3, 0.6])
    with pytest.raises(ValueError, match="outside its bounds"):
        fixed_design_copy(p, [0.01, 0.99])


@pytest.mark.slow
def test_design_route_frees_each_certified_fixed_design():
    from pmoc_rs.homotopy import fixed_design_copy

    prob = _design_problem()
    res = route(prob, "design", method="ode", n=24, segments=4, guess="linear", sweep=3, time_budget=240)
    assert res.certified, res.stop
    fixed = [r for r in res.path if r["design"] == "fixed"]
    free = [r for r in res.path if r["design"] == "free"]
    assert [r["parameter"] for r in fixed] == [pytest.approx([0.55, 1.05]), pytest.approx([0.8, 0.8]),
                                               pytest.approx([1.05, 0.55])]
    assert all(r["certified"] for r in fixed) and len(free) == 3
    # freeing the design from a fixed optimum never ends costlier than it
    for a, b in zip(fixed, free):
        assert b["cost"] <= a["cost"] * (1 + 1e-9)
    sol = res.solution
    l1, l2 = sol.params["l1"], sol.params["l2"]
    assert abs(l1 + l2 - 1.6) < 1e-9 and sol.cost == min(r["cost"] for r in free if r["certified"])
    assert pm.verify(sol).certified
    # independent check that the design is optimal: fixing it a little either way costs more
    for h in (-0.02, 0.02):
        near = pm.solve(fixed_design_copy(prob, [l1 + h, l2 - h]), method="ode", n=sol.n,
                        segments=list(sol.segment_bounds / sol.tf), guess=replace(sol.as_guess(), params=[]), refine=True,
                        time_budget=60)
        assert near.certified and near.cost > sol.cost


@pytest.mark.slow
def test_rescaled_motion_of_an_actuated_chain_is_exactly_feasible():
    from pmoc_rs.homotopy import rescaled

    prob = pm.problems.get("pendulum")
    chain2 = pm.Chain.uniform_rods([1.0, 0.7], actuated=[True, True])
    prob2 = pm.Problem(name="dp", chain=chain2, q0=[0.0, 0.0], v0=[0.0, 0.0], qf=[np.pi, 0.0], vf=[0.0, 0.0])
    for p in (prob, prob2):
        sol = pm.solve(p, method="ode", n=24, segments=4, guess="linear", refine=True, time_budget=60)
        assert sol.certified
        g = rescaled(sol, 0.6 * sol.tf, p)
        assert g.tf == pytest.approx(0.6 * sol.tf)
        # the scaled motion's dynamics defect is s^2 times the original's at the scaled time
        # (M q~'' + c + g - u~ = s^2 (M q'' + c + g - u)): a feasible motion stays feasible
        s = sol.tf / g.tf
        t = np.linspace(0.0, g.tf, 9)[1:-1]
        h = 1e-5

        def defect(q, v, u, tt, h):
            acc = (v(tt + h) - v(tt - h)) / (2 * h)
            return np.array([acc[i] - p.chain.forward_dynamics(q(tt)[i], v(tt)[i], u(tt[i:i + 1])[0])
                             for i in range(tt.size)])

        scaled = defect(g.q, g.v, g.u, t, h)
        orig = defect(sol.q_at, sol.v_at, sol.u_at, s * t, s * h)  # the same stencil, scaled
        assert np.allclose(scaled, s * s * orig, rtol=1e-5, atol=1e-9)
        assert np.allclose(g.q(np.array([0.0, g.tf])), [p.q0, p.qf], atol=1e-12)
        assert np.allclose(g.v(np.array([0.0, g.tf])), [p.v0, p.vf], atol=1e-9)


def test_horizon_route_tightens_the_final_time_to_the_problem():
    steps = []
    res = route("pendulum", "horizon", method="ode", n=24, segments=4, guess="linear", tf_start=16.0,
                time_budget=180, on_step=steps.append)
    assert res.certified and res.stop == "reached the true problem", res.stop
    bounds = [s["parameter"] for s in res.path if s["accepted"]]
    assert bounds[0] == 16.0 and bounds[-1] == 10.0 and bounds == sorted(bounds, reverse=True)
    assert all(s["tf"] <= s["parameter"] + 1e-9 for s in res.path)
    # a tighter horizon never makes the certified optimum of the same branch cheaper
    costs = [s["cost"] for s in res.path if s["accepted"]]
    assert all(b >= a * (1 - 1e-7) for a, b in zip(costs, costs[1:]))
    assert pm.verify(res.solution).certified and res.solution.tf <= 10.0 + 1e-12


def test_new_route_arguments_are_checked():
    with pytest.raises(ValueError, match="tf_start"):
        route("pendulum", "horizon", tf_start=-1.0)
    with pytest.raises(ValueError, match="no design lengths"):
        route("pendulum", "design")
    with pytest.raises(ValueError, match="equality"):
        route("3crobot-l", "design", designs=[[0.2, 0.2]])


def test_resolution_route_splits_every_segment_until_certified():
    # Measured: from one polynomial of 8 nodes the pendulum certifies at 16 x 8 nodes, at the
    # optimum the goal route also reaches; residuals fall with every split.
    res = route("pendulum", "resolution", method="ode", n=8, segments=1, guess="linear", time_budget=120)
    assert res.certified and res.stop == "reached the true problem"
    assert [s["parameter"] for s in res.path] == [1, 2, 4, 8, 16]
    assert [s["n_nodes"] for s in res.path] == [8, 16, 32, 64, 128]
    residuals = [s["residual"] for s in res.path]
    assert residuals == sorted(residuals, reverse=True) and residuals[-1] <= 1e-6 < residuals[-2]
    assert res.solution.cost == pytest.approx(0.16986163, rel=1e-6)
    assert pm.verify(res.solution).certified
    # out of nodes: stops and says so
    short = route("pendulum", "resolution", method="ode", n=8, segments=1, guess="linear", max_nodes=40,
                  time_budget=60)
    assert not short.certified and "max_nodes = 40" in short.stop and short.solution is None
    assert short.last_step is not None and short.last_parameter == 4.0


def test_bench_routes_prints_the_path(tmp_path, capsys):
    import importlib.util
    import os

    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench", "routes.py")
    spec = importlib.util.spec_from_file_location("bench_routes", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "end.npz"
    rc = mod.main(["pendulum", "resolution", "--n", "8", "--segments", "1", "--guess", "linear",
                   "--time-budget", "60", "--save", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "| 4 |  | 16 | 0.169862 |" in text and "certified True" in text
    assert pm.verify(pm.solution.load(out)).certified
    with pytest.raises(SystemExit):
        mod.main(["pendulum", "resolution", "--option", "novalue"])


def test_rescaled_node_values_match_its_interpolants_off_the_junctions():
    from pmoc_rs.homotopy import rescaled

    p = pm.problems.get("pendulum")
    sol = pm.solve(p, method="ode", n=12, segments=3, guess="linear", print_level=0)
    g = rescaled(sol, 0.8 * sol.tf, p)
    t = g.nodes["t"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(g.tf, rel=1e-14)
    inner = np.ones(t.size, bool)
    inner[11::12] = inner[12::12] = False  # the junction nodes (each twice)
    for name in ("q", "v", "u"):
        assert np.allclose(g.nodes[name][inner], getattr(g, name)(t[inner]), atol=1e-12), name


def test_lam_route_never_steps_past_the_true_problem():
    # A failed step to lam = 1 is halved from the last certified lam; it used to be retried at
    # lam + h / 2 > 1, a goal beyond the true one solved under the true problem's name.
    from types import SimpleNamespace

    from pmoc_rs.homotopy import _Context, _lam_route

    seen, path = [], []

    def run(p, g, n, seg, parameter, budget=None, extra=None):
        seen.append(parameter)
        ok = parameter < 1.0 or seen.count(1.0) > 2
        path.append(Step())
        return SimpleNamespace(certified=ok, success=True, status="solve_succeeded", n=8)

    for first in (0.25, 1.0):
        seen.clear()
        c = _Context(prob=None, run=run, mesh=lambda s: None, left=lambda: 100.0, n=8, segments=1, path=path,
                     t0=0.0, min_step=1e-2, step_budget=200.0, time_budget=600.0, max_nodes=1000)
        res = _lam_route("goal", c, lambda lam: lam, lambda last, p: last, None, first, 1e-3, "first step failed")
        assert max(seen) == 1.0 and res.certified and res.stop == "reached the true problem", seen


def test_goal_route_replays_a_certified_solution_of_another_start():
    from pmoc_rs.homotopy import _same_start

    prob = pm.problems.get("pendulum")
    sol = pm.solve(prob, method="ode", n=16, segments=2, guess="linear", refine=True, time_budget=30)
    assert sol.certified and _same_start(sol, prob)
    other = replace(prob, q0=np.array([0.3]))
    assert not _same_start(sol, other)
    longer = replace(prob, chain=pm.Chain.uniform_rods([1.2], actuated=[True]))
    assert not _same_start(sol, longer)


def test_route_argument_errors_name_the_value():
    with pytest.raises(ValueError, match="l2 = 0.01"):
        route("3crobot-l", "design", designs=[[0.01, 0.99]])
    with pytest.raises(ValueError, match="designs is empty"):
        route("3crobot-l", "design", designs=[])
    with pytest.raises(ValueError, match="no design lengths"):
        route("pendulum", "design", designs=[[]])
    with pytest.raises(ValueError, match="dmoc"):
        route("pendulum", "resolution", method="dmoc")
    with pytest.raises(ValueError, match="tf_start = 10"):
        route("pendulum", "horizon", tf_start=10.0)


def test_routes_are_classes_in_one_registry():
    """Each route is one class in ROUTES; a name with route()'s loose keywords and the instance
    with the same parameters follow the same path."""
    from pmoc_rs.homotopy import ROUTES, Actuation, Goal, Limits, Route, SoftGoal

    assert list(ROUTES) == ["direct", "actuation", "goal", "soft-goal", "horizon", "design", "resolution", "limits"]
    for name, cls in ROUTES.items():
        assert issubclass(cls, Route) and cls.name == name
    assert ROUTES["goal"].from_options(goal_step=0.5, w_start=3.0) == Goal(first_step=0.5)
    assert ROUTES["limits"].from_options(limits_start=4.0, limits_step=0.5) == Limits(start=4.0, step=0.5)
    assert SoftGoal().default_guess() == "rest" and Actuation().default_guess() == "paper"
    with pytest.raises(pm.InvalidInput, match="no finite input bounds"):
        route("acrobot", Limits())
    a = route("pendulum", "goal", method="ode", n=24, segments=4, guess="linear", time_budget=120, goal_step=0.5)
    b = route("pendulum", Goal(first_step=0.5), method="ode", n=24, segments=4, guess="linear", time_budget=120)
    assert [r["parameter"] for r in a.path] == [r["parameter"] for r in b.path]
    assert a.certified and b.certified and a.solution.cost == b.solution.cost and b.route == "goal"
