"""Optima with switches (issue 21): the switching structure, moving segment boundaries, the
refinement that puts them on the switches, and the cost's uncertainty, against closed forms.

Closed forms (Bryson & Ho, *Applied Optimal Control*, 1975, §3.11; docs/switches.md):
- Breakwell: x'' = u, x(0) = 0, x'(0) = 1, x(1) = 0, x'(1) = -1, x <= l, J = int u^2 / 2.
  For l <= 1/6 the bound is active on [3 l, 1 - 3 l] and J = 4 / (9 l); for 1/6 <= l <= 1/4 it
  is touched at t = 1/2 only (u linear on each half, x(1/2) = l, x'(1/2) = 0: ``breakwell_cost``);
  for l >= 1/4 it is inactive and J = 2.
- Double integrator, minimum time: x'' = u, |u| <= 1, from x = -1 at rest to 0 at rest:
  bang-bang with the switch at t = 1, tf = 2.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import pmoc_rs as pm
from pmoc_rs.problem_file import loads
from pmoc_rs.switching import Arc, interior_switches, switch_mesh, switch_times

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

CARRIAGE = """
[chain]
joint_types = "P"
lengths = [1.0]
masses = [1.0]
com = [0.0]
inertia = [0.0]
gravity = 0.0
"""


def breakwell(l: float) -> pm.Problem:
    return loads(f"""name = "breakwell-{l:g}"
{CARRIAGE}
[boundary]
q0 = [0.0]
v0 = [1.0]
qf = [0.0]
vf = [-1.0]
[time]
tf = 1.0
[bounds]
q = [[-inf], [{l!r}]]
[cost]
effort_weights = [0.5]
""")


def breakwell_cost(l: float) -> float:
    """Bryson & Ho's closed form of the Breakwell problem's optimal cost."""
    if l <= 1.0 / 6.0:
        return 4.0 / (9.0 * l)
    if l <= 0.25:
        # The bound is touched at t = 1/2 only; by symmetry x'(1/2) = 0, and on [0, 1/2]
        # u = a + b t (the costate jumps at the touch point only): x(0) = 0, x'(0) = 1,
        # x(1/2) = l, x'(1/2) = 0 fix a and b; J = 2 int_0^1/2 u^2 / 2 exactly.
        h = 0.5
        # x = t + a t^2 / 2 + b t^3 / 6; x'(h) = 1 + a h + b h^2 / 2 = 0; x(h) = h + a h^2/2 + b h^3/6 = l
        m = np.array([[h, h * h / 2.0], [h * h / 2.0, h ** 3 / 6.0]])
        a, b = np.linalg.solve(m, [-1.0, l - h])
        return 2.0 * 0.5 * (a * a * h + a * b * h * h + b * b * h ** 3 / 3.0)
    return 2.0


def double_integrator() -> pm.Problem:
    return loads(f"""name = "double-integrator-min-time"
{CARRIAGE}
[boundary]
q0 = [-1.0]
v0 = [0.0]
qf = [0.0]
vf = [0.0]
[time]
tf = [0.5, 10.0]
[bounds]
u = [[-1.0], [1.0]]
[cost]
effort_weights = [0.0]
time_weight = 1.0
""")


def test_breakwell_closed_form_pieces_agree():
    # Independent check of the touch-point formula: continuity with the arc case at l = 1/6
    # and with the free case at l = 1/4.
    assert breakwell_cost(1.0 / 6.0 - 1e-12) == pytest.approx(breakwell_cost(1.0 / 6.0 + 1e-12), rel=1e-9)
    assert breakwell_cost(0.25 - 1e-12) == pytest.approx(2.0, rel=1e-9)


def test_arcs_of_a_bang_bang_solution_with_the_switch_on_a_junction():
    sol = pm.solve(double_integrator(), method="pmoc", n=8, segments=4, guess="linear", print_level=0)
    found = sol.arcs
    assert [(a.kind, a.side) for a in found] == [("u", "upper"), ("u", "lower")]
    assert found[0].start == 0.0 and found[1].end == pytest.approx(sol.tf)
    # The switch sits on the junction at tf / 2: its copies belong to the two arcs.
    assert found[0].end == pytest.approx(sol.tf / 2, abs=1e-12) == found[1].start
    assert interior_switches(found, sol.tf, sol.segment_bounds) == []


def test_arcs_of_a_switch_inside_a_segment_are_estimated_within_a_node_gap():
    sol = pm.solve(double_integrator(), method="ode", n=8, segments=[0.0, 0.4, 1.0], guess="linear", print_level=0)
    found = [a for a in sol.arcs if a.kind == "u"]
    assert {a.side for a in found} == {"upper", "lower"}
    inner = interior_switches(found, sol.tf, sol.segment_bounds)
    assert inner, "the switch inside the second segment is reported"
    # The true switch of this (unresolved) solution lies between the two arcs.
    up = next(a for a in found if a.side == "upper")
    lo = next(a for a in found if a.side == "lower")
    assert up.end < lo.start


def test_arcs_of_a_state_constrained_optimum():
    sol = pm.solve(breakwell(0.1), method="ode", n=8, segments=4, guess="linear", print_level=0)
    found = sol.arcs
    assert len(found) == 1 and found[0].kind == "q" and found[0].side == "upper"
    # Bryson-Ho: active on [0.3, 0.7]; this unresolved mesh (junctions 0.25, 0.5, 0.75) sees it
    # within a node gap of the ends.
    a = found[0]
    assert abs(a.start - 0.3) <= a.start_uncertainty + 0.03 and abs(a.end - 0.7) <= a.end_uncertainty + 0.03


def test_no_bounds_no_arcs_and_dicts_are_json():
    sol = pm.solve("pendulum", method="pmoc", n=12, guess="linear", print_level=0)
    assert sol.arcs == []
    sol = pm.solve(double_integrator(), method="pmoc", n=8, segments=2, guess="linear", print_level=0)
    import json

    json.dumps(sol.to_dict())
    assert all(isinstance(a, Arc) for a in sol.arcs)


def test_switch_mesh_puts_phase_boundaries_on_the_switches():
    found = [Arc("u", 0, "upper", 1.0, 0.0, 0.8, 0.0, 0.05, 5), Arc("u", 0, "lower", -1.0, 1.2, 2.0, 0.05, 0.0, 5)]
    bounds, phases = switch_mesh(found, 2.0, 4)
    assert switch_times(found, 2.0) == [0.8, 1.2]
    for x in (0.4, 0.6):
        assert any(abs(b - x) < 1e-15 for b in bounds)
    assert phases[0] == 0 and phases[-1] == 2 and len(phases) == len(bounds) - 1
    assert all(b - a in (0, 1) for a, b in zip(phases, phases[1:]))


# ------------------------------------------------------------------------------------------
# Moving boundaries through the Python wrappers (soft goal, hull rows, path rows), exact
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["ode", "pmoc", "dae", "galerkin"])
def test_wrapped_cores_with_moving_phases_have_exact_derivatives(method):
    from dataclasses import replace

    from conftest import check_derivatives
    from pmoc_rs.solve import build_core

    rng = np.random.default_rng(11)
    p = pm.problems.get("pendulum")
    p = replace(p, goal_weights=[0.0, 2.0], u_bounds=(np.array([-1.5]), np.array([1.5])),
                q_bounds=(np.array([-4.0]), np.array([4.0])))
    core = build_core(p, method, 6, "chebyshev-lobatto", "gauss", None, [0.0, 0.3, 0.55, 1.0], None,
                      "everywhere", phases=[0, 1, 1])
    lay = core.layout
    assert lay.n_hull == 2 * 3 * 4  # q and u, 3 segments, 4 interior Bernstein rows each
    assert lay.n_phases == 2 and lay.scale is not None
    z = 0.3 * rng.normal(size=core.n_vars)
    z[lay.tf] = 4.0
    z[lay.scale:lay.scale + 2] = [3.1, 4.6]
    assert check_derivatives(core, z, rng.normal(size=core.n_cons)) > 1e-3


def test_phases_are_checked_and_dmoc_refuses_them():
    with pytest.raises(ValueError, match="phases has 2 entries for 3 segment"):
        pm.solve(double_integrator(), method="ode", n=6, segments=3, phases=[0, 1])
    with pytest.raises(ValueError, match="rise by 0 or 1"):
        pm.solve(double_integrator(), method="ode", n=6, segments=3, phases=[0, 2, 2])
    with pytest.raises(ValueError, match="integers"):
        pm.solve(double_integrator(), method="ode", n=6, segments=2, phases=[0, 1.5])
    with pytest.raises(ValueError, match="dmoc"):
        pm.solve("pendulum", method="dmoc", n=6, phases=[0])


def test_moving_boundaries_land_on_the_switch():
    """A mesh whose middle junction starts at 0.8 tf: with phases the junction moves onto the
    bang-bang switch at t = 1 (tf = 2) and the minimum time is exact; fixed, it is not."""
    from pmoc_rs.solve import POLISH_OPTIONS

    fixed = pm.solve(double_integrator(), method="ode", n=8, segments=[0.0, 0.4, 1.0], guess="linear", print_level=0)
    moving = pm.solve(double_integrator(), method="ode", n=8, segments=[0.0, 0.4, 1.0], phases=[0, 1],
                      guess=fixed, bounds="everywhere", print_level=0, **POLISH_OPTIONS)
    assert fixed.success and moving.success
    assert abs(fixed.tf - 2.0) > 1e-3
    assert abs(moving.tf - 2.0) < 1e-10
    assert moving.segment_bounds[1] == pytest.approx(1.0, abs=1e-6)
    assert pm.verify(moving).certified


# ------------------------------------------------------------------------------------------
# The goals: closed forms through solve(refine=True)
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["ode", "pmoc"])
@pytest.mark.parametrize("bounds", ["nodes", "everywhere"])
@pytest.mark.parametrize("l", [0.1, 0.13, 0.2])
def test_breakwell_is_certified_at_its_closed_form(method, bounds, l):
    exact = breakwell_cost(l)
    sol = pm.solve(breakwell(l), method=method, n=8, segments=4, guess="linear", refine=True,
                   time_budget=60, bounds=bounds, print_level=0)
    assert sol.certified
    assert abs(sol.cost - exact) <= 1e-8 * exact
    # The estimate is honest: at least the true error, and it allows the digits claimed.
    assert sol.cost_uncertainty is not None
    assert abs(sol.cost - exact) <= max(10.0 * sol.cost_uncertainty, 1e-12 * exact)
    cert = pm.verify(sol)
    assert cert.cost_digits is not None and cert.cost_digits >= 8
    if l < 1.0 / 6.0:  # an arc on [3 l, 1 - 3 l]
        (arc,) = sol.arcs
        assert arc.kind == "q" and arc.side == "upper"
        assert arc.start == pytest.approx(3 * l, abs=1e-4) and arc.end == pytest.approx(1 - 3 * l, abs=1e-4)


@pytest.mark.parametrize("method", ["ode", "pmoc"])
@pytest.mark.parametrize("segments", [4, 3, [0.0, 0.4, 1.0]])
def test_double_integrator_minimum_time_is_exact(method, segments):
    sol = pm.solve(double_integrator(), method=method, n=8, segments=segments, guess="linear", refine=True,
                   time_budget=60, print_level=0)
    assert sol.certified
    assert abs(sol.tf - 2.0) <= 1e-10
    up, lo = sol.arcs
    assert (up.side, lo.side) == ("upper", "lower")
    assert up.end == pytest.approx(1.0, abs=1e-6) and lo.start == pytest.approx(1.0, abs=1e-6)


def test_the_uncertainty_and_arcs_travel_in_the_file_and_the_cli(tmp_path, capsys):
    import json

    from pmoc_rs.cli import main

    sol = pm.solve(breakwell(0.1), method="ode", n=8, segments=4, guess="linear", refine=True,
                   time_budget=60, print_level=0)
    path = tmp_path / "bw.npz"
    sol.save(path)
    back = pm.load(path)
    assert back.cost_uncertainty == sol.cost_uncertainty
    assert [a.to_dict() for a in back.arcs] == [a.to_dict() for a in sol.arcs]
    cert = pm.verify(back)
    assert cert.cost_uncertainty == sol.cost_uncertainty
    assert "significant digits" in cert.summary() and "switches" in cert.summary()
    capsys.readouterr()
    code = main(["verify", str(path), "--json"])
    data = json.loads(capsys.readouterr().out)
    assert code == 0 and data["cost_uncertainty"] == pytest.approx(sol.cost_uncertainty)
    assert data["arcs"][0]["kind"] == "q" and data["arcs"][0]["start"] == pytest.approx(0.3, abs=1e-4)


def test_a_cost_without_an_estimate_says_so():
    sol = pm.solve(breakwell(0.1), method="ode", n=8, segments=4, guess="linear", print_level=0)
    assert sol.cost_uncertainty is None
    cert = pm.verify(sol)
    assert math.isnan(cert.cost_uncertainty) and cert.cost_digits is None
    assert "not estimated" in cert.summary()
    with pytest.raises(ValueError, match="cost_uncertainty"):
        import dataclasses

        dataclasses.replace(sol, cost_uncertainty=-1.0)


# ------------------------------------------------------------------------------------------
# Long motions: the restarted replay; the search's first guess
# ------------------------------------------------------------------------------------------

def test_a_long_pumping_motion_passes_the_restarted_replay_not_the_whole_one():
    """The torque-limited pendulum's 28 s local optimum (from linear): resolved, but the replay
    from the start drifts by e^(3.1 t); restarted from the trajectory it stays within 1e-7. A
    control that does not belong to the trajectory fails the restarted replay."""
    import dataclasses
    from pathlib import Path

    p = pm.problems.load(Path(__file__).resolve().parents[1] / "examples" / "torque_limited_pendulum.toml")
    res = pm.route(p, "limits", method="ode", n=16, segments=4, guess="linear", time_budget=120)
    sol = res.solution
    assert res.certified and sol.tf > 20.0
    cert = pm.verify(sol)
    assert cert.replay_half > 1e-4  # the whole-horizon replay drifts
    assert cert.replay_restarted < 1e-6 and cert.certified
    wrong = dataclasses.replace(sol, u=sol.u * 1.001)
    bad = pm.verify(wrong)
    assert not bad.certified
    assert bad.replay_restarted > 10 * cert.replay_restarted


def test_the_search_starts_from_rest_without_a_paper_guess():
    from pmoc_rs.problems import has_paper_guess
    from pmoc_rs.search import run_specs

    assert has_paper_guess(pm.problems.get("acrobot"))
    assert not has_paper_guess(breakwell(0.1))
    specs = run_specs(4, routes=("direct",), methods=("ode",), first_guess="rest")
    assert [s["guess"] for s in specs] == ["rest", "linear", "random:1", "random:2"]
    assert run_specs(2, methods=("ode",))[0]["guess"] == "paper"


def test_a_touch_point_hidden_inside_a_segment_is_not_claimed_exact():
    """Breakwell l = 0.2 on 5 x 6 nodes with the bounds everywhere: the touch at t = 1/2 falls
    inside a segment, no node touches the bound (no arcs), and the result certifies 7e-3 above
    the optimum. The Bernstein rows of that segment press, so the uncertainty says so."""
    sol = pm.solve(breakwell(0.2), method="ode", n=6, segments=5, guess="linear", refine=True,
                   time_budget=60, bounds="everywhere", print_level=0)
    err = abs(sol.cost - breakwell_cost(0.2))
    assert sol.certified and err > 1e-3
    assert sol.cost_uncertainty is not None and sol.cost_uncertainty >= err


# --- the minimum-time 2-link arm: bang-bang on both joints, against a shooting solution ----------
ARM = pm.problems.load(EXAMPLES / "arm_min_time.toml")


def _arm_shooting():
    """The exact bang-bang motion of ``examples/arm_min_time.toml`` by shooting, independent of the
    library: Spong's closed-form two-link equations (no gravity, uniform rods of 1 m, 1 kg),
    u0 = +1 then -1 (switch ta), u1 = +1, -1, +1 (switches tb < tc), integrated by DOP853 at 1e-13;
    the four switch/end times solve the four end conditions q(tf) = (pi/2, 0), v(tf) = 0."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import fsolve

    ic, lc = 1.0 / 12.0, 0.5

    def rhs(_t, x, u):
        q, v = x[:2], x[2:]
        c2, h = math.cos(q[1]), lc * math.sin(q[1])
        m11, m12, m22 = 2 * ic + lc**2 + 1 + lc**2 + 2 * lc * c2, ic + lc**2 + lc * c2, ic + lc**2
        cv = np.array([-2 * h * v[0] * v[1] - h * v[1] ** 2, h * v[0] ** 2])
        return np.r_[v, np.linalg.solve([[m11, m12], [m12, m22]], np.asarray(u, float) - cv)]

    def miss(z):
        tb, ta, tc, tf = z
        x = np.zeros(4)
        for a, b, u in ((0.0, tb, (1, 1)), (tb, ta, (1, -1)), (ta, tc, (-1, -1)), (tc, tf, (-1, 1))):
            x = solve_ivp(rhs, (a, b), x, args=(u,), method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
        return x - np.array([math.pi / 2, 0.0, 0.0, 0.0])

    z = fsolve(miss, [0.78, 1.31, 2.19, 2.62], xtol=1e-14)
    assert np.max(np.abs(miss(z))) < 1e-12
    return z


@pytest.mark.parametrize("method", ["ode", "pmoc"])
def test_minimum_time_arm_is_certified_at_the_shooting_solution(method):
    """The switch round (its phases on the three jumps, read off 4 x 24 nodes) certifies, the time
    agrees with the shooting solution's to 1e-9 relative (measured 2.8e-10 ode, 3.7e-10 pmoc), the
    uncertainty covers the error, and the arcs' ends are the shooting switch times."""
    from pmoc_rs.options import SEARCH_REFINEMENT

    tb, ta, tc, tf = _arm_shooting()
    sol = pm.solve(ARM, method=method, n=24, segments=4, guess="linear", refine=SEARCH_REFINEMENT,
                   time_budget=60, print_level=0)
    assert sol.certified
    err = abs(sol.tf - tf)
    assert err <= 1e-9 * tf
    assert sol.cost_uncertainty is not None and err <= sol.cost_uncertainty <= 1e-7
    assert any(r["phases"] == 4 for r in sol.refinement)
    assert len(sol.arcs) == 5, [str(a) for a in sol.arcs]
    u0 = sorted((a for a in sol.arcs if a.joint == 0), key=lambda a: a.start)
    u1 = sorted((a for a in sol.arcs if a.joint == 1), key=lambda a: a.start)
    assert [a.side for a in u0] == ["upper", "lower"] and [a.side for a in u1] == ["upper", "lower", "upper"]
    np.testing.assert_allclose([u0[0].end, u0[1].start], [ta, ta], atol=1e-6)
    np.testing.assert_allclose([u1[0].end, u1[1].start, u1[1].end, u1[2].start], [tb, tb, tc, tc], atol=1e-6)


def test_a_jump_over_a_few_nodes_is_one_switch_at_the_crossing():
    """Opposite-side arcs of one force with at most JUMP_NODES nodes between them are one jump,
    put where the nodal values cross the bounds' middle; a longer transition keeps both ends."""
    from types import SimpleNamespace

    from pmoc_rs.switching import _jump_times

    t = np.linspace(0.0, 1.0, 21)
    u = np.where(t < 0.5, 1.0, -1.0)[:, None].copy()
    u[10, 0], u[11, 0] = 0.5, -0.5  # two nodes off the bounds: crossing at 0.525
    up = Arc("u", 0, "upper", 1.0, 0.0, 0.475, 0.0, 0.025, 10)
    lo = Arc("u", 0, "lower", -1.0, 0.6, 1.0, 0.025, 0.0, 9)
    sol = SimpleNamespace(t=t, u=u)
    assert _jump_times([up, lo], 1.0) == [0.475, 0.6]  # without the nodes: gap 0.125 > 2 (0.025 + 0.025)
    assert _jump_times([up, lo], 1.0, solution=sol) == [pytest.approx(0.525)]
    far = Arc("u", 0, "lower", -1.0, 0.775, 1.0, 0.025, 0.0, 5)  # 6 nodes between: a real transition
    assert _jump_times([up, far], 1.0, solution=sol) == [0.475, 0.775]


def test_minimum_time_problems_do_not_take_the_limits_route():
    """Without bounds, a force with no effort weight has no optimum to start the limits route from."""
    from pmoc_rs.homotopy import unpenalized_bounded_inputs
    from pmoc_rs.search import BOUNDED_ROUTES, default_routes

    assert unpenalized_bounded_inputs(ARM) == [0, 1]
    assert default_routes(ARM) == ("direct",)
    pendulum = pm.problems.load(EXAMPLES / "torque_limited_pendulum.toml")
    assert unpenalized_bounded_inputs(pendulum) == [] and default_routes(pendulum) == BOUNDED_ROUTES
    with pytest.raises(ValueError, match=r"joints \[1, 2\] carry no effort weight"):
        pm.route(ARM, "limits")


def test_search_certifies_the_minimum_time_arm():
    """`pmoc search examples/arm_min_time.toml` in small: two starts, both certified at tf*."""
    tf = _arm_shooting()[-1]
    from pmoc_rs.options import SEARCH_BOUNDED_DISCRETIZATION as SB

    res = pm.search(ARM, starts=2, workers=1, time_budget=60)
    assert res.best is not None and res.best.certified
    # 16 nodes per segment: measured 6.4e-9 off (2.4e-9 relative), its uncertainty 1.3e-8
    assert abs(res.best.tf - tf) <= min(1e-8 * tf, res.best.cost_uncertainty)
    # input bounds: the runs start on the bounded default mesh, unless n or segments are given
    assert (res.best.refinement[0]["n"], res.best.refinement[0]["segments"]) == (SB.n, SB.segments)
    assert (res.options["n"], res.options["segments"]) == (SB.n, SB.segments)
    res = pm.search(ARM, starts=1, workers=1, time_budget=10, n=24, max_rounds=0)
    assert (res.options["n"], res.options["segments"]) == (24, SB.segments)
    res = pm.search("pendulum", starts=1, workers=1, time_budget=10, max_rounds=0)
    sd = pm.options.SEARCH_DISCRETIZATION
    assert (res.options["n"], res.options["segments"]) == (sd.n, sd.segments)  # no input bounds


def test_a_split_lands_where_given_else_at_the_midpoint():
    from pmoc_rs.refine import refine_discretization

    n, b = refine_discretization(24, [0.0, 0.5, 1.0], np.array([1.0, 1.0]), 1e-6, "h", at=[0.2, math.nan])
    assert n == 24 and b == [0.0, 0.2, 0.5, 0.75, 1.0]
    assert refine_discretization(24, [0.0, 1.0], np.array([1.0]), 1e-6, "h")[1] == [0.0, 0.5, 1.0]


def test_the_worst_bound_violation_is_located_per_segment():
    """Breakwell (x <= 0.1) on 2 x 8 nodes with the bound at the nodes only: x overshoots between
    the nodes; the profile's per-segment maxima are the certificate's, located inside each segment
    where the interpolant is that far over the bound."""
    from pmoc_rs.verify import bound_violation_profile

    sol = pm.solve(breakwell(0.1), method="ode", n=8, segments=2, guess="linear", print_level=0)
    viol, when = bound_violation_profile(sol, at=True)
    assert np.any(viol > 1e-6)
    assert np.max(viol) == pytest.approx(pm.verify(sol, replay=False).bound_violation, rel=1e-12)
    assert np.array_equal(viol, bound_violation_profile(sol))
    b = np.asarray(sol.segment_bounds)
    for k in np.flatnonzero(viol > 0):
        assert b[k] <= when[k] <= b[k + 1]
        assert float(sol.q_at(np.array([when[k]]))[0, 0]) - 0.1 == pytest.approx(viol[k], rel=1e-9)
    assert np.all(np.isnan(when[viol == 0]))


def test_switch_rounds_leave_out_arcs_too_short_to_hold_a_phase():
    from pmoc_rs.refine import SWITCH_MIN_LENGTH, SWITCH_MIN_NODES, _phase_arcs

    long_ = Arc("u", 0, "upper", 1.0, 0.0, 0.5, 0.0, 0.01, 20)
    few = Arc("u", 0, "upper", 1.0, 1.0, 1.2, 0.01, 0.01, SWITCH_MIN_NODES - 1)
    brief = Arc("u", 0, "lower", -1.0, 1.5, 1.5 + 0.5 * SWITCH_MIN_LENGTH * 2.0, 0.01, 0.01, 12)
    assert _phase_arcs([long_, few, brief], 2.0) == [long_]


def test_the_open_problem_files_load_with_what_docs_switches_says():
    """The two input-bounded files docs/switches.md measures and has not certified (or not at the
    cheapest known cost): Drake's acrobot with |u| <= 8 and the minimum-time cart + double
    pendulum, |F| <= 50. The search's defaults for them: 16 x 8 nodes; limits + direct for the
    acrobot, direct only for the minimum-time problem (its force has no effort weight)."""
    from pmoc_rs.options import SEARCH_BOUNDED_DISCRETIZATION, search_discretization
    from pmoc_rs.search import BOUNDED_ROUTES, default_routes

    drake = pm.problems.load(EXAMPLES / "drake_acrobot_limited.toml")
    base = pm.problems.load(EXAMPLES / "drake_acrobot.toml")
    assert drake.u_bounds[1].tolist() == [math.inf, 8.0] and base.u_bounds is None
    assert drake.chain.damping.tolist() == base.chain.damping.tolist() == [0.1, 0.1]
    cdp = pm.problems.load(EXAMPLES / "cart_double_pendulum_min_time.toml")
    assert cdp.chain.joint_types == "PRR" and cdp.u_bounds[1][0] == 50.0
    assert cdp.time_weight == 1.0 and cdp.effort_weights.tolist() == [0.0] and cdp.tf_bounds == (0.5, 10.0)
    assert search_discretization(drake) == search_discretization(cdp) == SEARCH_BOUNDED_DISCRETIZATION
    assert default_routes(drake) == BOUNDED_ROUTES and default_routes(cdp) == ("direct",)


def test_optys_fixed_duration_pendulum_certifies_below_optys_cost() -> None:
    """opty's gallery problem (examples/opty_pendulum_fixed_duration.toml; bench/vs_opty.py runs
    opty on it): one refined solve from rest certifies 9.313946 (7 digits: cost_uncertainty
    5.9e-7; |T| <= 1.483: this optimum does not need the limit), below the 15.6416 opty's Ipopt
    reaches from its zero and random starts (another local optimum); a finer mesh and the
    certificate's own quadrature agree with it within that uncertainty."""
    p = pm.problems.load(EXAMPLES / "opty_pendulum_fixed_duration.toml")
    assert p.tf_bounds == (10.0, 10.0) and p.u_bounds[1].tolist() == [2.0]
    sol = pm.solve(p, guess="rest", refine=True, time_budget=60)
    cert = pm.verify(sol)
    assert cert.certified, cert.reasons
    assert sol.cost == pytest.approx(9.313946269, rel=1e-8)
    assert sol.cost < 15.6415536 * (1 - 0.3)
    assert np.max(np.abs(sol.u)) <= 2.0 + 1e-9
    assert abs(cert.cost_recomputed - sol.cost) <= max(sol.cost_uncertainty or 0.0, 1e-6)
    assert sol.cost_uncertainty is not None and sol.cost_uncertainty < 1e-6 * sol.cost
    fine = pm.solve(p, method="ode", n=24, segments=24, guess=sol, tol=1e-12)
    assert pm.verify(fine).certified
    assert abs(fine.cost - sol.cost) <= sol.cost_uncertainty  # 2.9e-7 measured, 5.9e-7 claimed


def _optys_cart_double_pendulum_lagrangian(q: np.ndarray, v: np.ndarray) -> float:
    """The Lagrangian of opty's "Upright a Double Pendulum" model, written from its Kane setup
    (plot_two_link_pendulum_on_a_cart.py): the cart at P1 = (x, 0), the links' 1 kg masses at
    their tips P2, P3 with 2 kg m^2 about them, 2 m links, absolute angles q2, q3 from the x axis
    (hanging: -pi/2), gravity 9.81 along -y. Ours: the angle from hanging, the second relative."""
    x, th1, ph2 = q
    xd, w1, wr = v
    q2, q3 = th1 - math.pi / 2, th1 - math.pi / 2 + ph2
    u2, u3 = w1, w1 + wr
    p2 = np.array([x + 2 * math.cos(q2), 2 * math.sin(q2)])
    v2 = np.array([xd - 2 * math.sin(q2) * u2, 2 * math.cos(q2) * u2])
    p3 = p2 + np.array([2 * math.cos(q3), 2 * math.sin(q3)])
    v3 = v2 + np.array([-2 * math.sin(q3) * u3, 2 * math.cos(q3) * u3])
    kinetic = 0.5 * xd**2 + 0.5 * v2 @ v2 + 0.5 * 2.0 * u2**2 + 0.5 * v3 @ v3 + 0.5 * 2.0 * u3**2
    return float(kinetic - 9.81 * (p2[1] + p3[1]))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-4.0, 4.0), min_size=6, max_size=6))
def test_optys_cart_double_pendulum_file_is_optys_model(x) -> None:
    """examples/opty_double_pendulum_on_cart.toml is opty's system: the same Lagrangian at any
    state (a model written independently from opty's bodies and points), the same limits, ends
    and cost (the cart's end position free, as opty leaves it)."""
    p = pm.problems.load(EXAMPLES / "opty_double_pendulum_on_cart.toml")
    q, v = np.asarray(x[:3]), np.asarray(x[3:])
    assert p.chain.lagrangian(q, v) == pytest.approx(_optys_cart_double_pendulum_lagrangian(q, v), rel=1e-12, abs=1e-12)
    assert p.u_bounds[1][0] == 50.0 and p.q_bounds[0][0] == -5.0 and p.q_bounds[1][0] == 5.0
    assert math.isnan(p.qf[0]) and p.qf[1] == pytest.approx(math.pi) and p.qf[2] == 0.0
    assert p.time_weight == 1.0 and p.effort_weights.tolist() == [0.0]


#: opty's stored solution of its "Variable Duration Pendulum Swing Up" (501 nodes,
#: pendulum_swing_up_variable_duration_501_nodes_solution.csv): h = 0.0130992325, tf = 6.5496,
#: its objective h sum T^2 = 23.0161068.
OPTY_VARIABLE_DURATION_COST = 23.0161068


@pytest.mark.slow
def test_optys_variable_duration_pendulum_certifies_below_optys_cost() -> None:
    """opty's free-duration torque-limited swing-up (examples/opty_pendulum_variable_duration.toml):
    the limits route from random:2 (the search's run that certifies, docs/switches.md) certifies
    12.32805263 at tf = 14.2545 in ~18 s, 46 % below what opty stores (another local optimum:
    longer horizons pump with less torque), with the limit kept."""
    p = pm.problems.load(EXAMPLES / "opty_pendulum_variable_duration.toml")
    assert p.tf_bounds == (0.5, 250.0) and p.u_bounds[1].tolist() == [2.0]
    r = pm.route(p, "limits", guess="random:2", method="ode", n=16, segments=8, time_budget=90)
    cert = pm.verify(r.solution)
    assert cert.certified, cert.reasons
    assert r.solution.cost == pytest.approx(12.32805263, rel=1e-7)
    assert r.solution.cost < OPTY_VARIABLE_DURATION_COST * (1 - 0.4)
    assert np.max(np.abs(r.solution.u)) <= 2.0 + 1e-9


@pytest.mark.slow
def test_optys_cart_double_pendulum_certifies_through_its_singular_arc() -> None:
    """opty's minimum-time double pendulum on a cart (examples/opty_double_pendulum_on_cart.toml):
    the force is off its bounds over a singular arc; the refinement from rest switches the force-rate
    penalty on after round 0, and certifies at 2.890538 (~68 s, 5 rounds, 6 phases) below the
    2.924255 opty stores, with a cost_uncertainty (4.7e-4, the penalty's value included) that
    covers the 2.890126760 bench/singular_arc.py certifies with phases placed by hand."""
    p = pm.problems.load(EXAMPLES / "opty_double_pendulum_on_cart.toml")
    sol = pm.solve(p, guess="rest", refine=True, time_budget=150)
    cert = pm.verify(sol)
    assert cert.certified, cert.reasons
    assert sol.cost < 2.924255
    assert sol.timings["regularization"] > 0.0
    assert sol.cost_uncertainty is not None and sol.cost_uncertainty >= sol.timings["regularization"]
    assert abs(sol.cost - 2.890126760) <= sol.cost_uncertainty
    assert sol.cost == pytest.approx(2.8905379707, rel=1e-4)  # measured 2.8905379707 twice
    assert np.max(np.abs(sol.u[:, 0])) <= 50.0 * (1 + 1e-6)
