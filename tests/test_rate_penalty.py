"""The force-rate penalty for singular arcs (issue 21; docs/theory.md §7, singular arcs), the
state-only hull rows (``bounds="states"``) and the certificate's relative box-bound tolerance.

The penalty's derivatives are checked against finite differences in Rust (every transcription,
fixed and moving boundaries); here: what a solve reports with it, against an independent
integration of the solution's force, when the refinement turns it on, and bad input.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs.errors import InvalidInput
from pmoc_rs.problem_file import loads
from pmoc_rs.refine import RATE_KAPPA, SINGULAR_MIN_LENGTH, _singular_stretch, rate_weights
from pmoc_rs.solve import build_core, solve_once
from pmoc_rs.switching import Arc


def carriage(mass: float = 1.0, limit: float = 1.0, track: str = "") -> pm.Problem:
    """The double integrator m x'' = u, |u| <= limit, from x = -1 at rest to 0 at rest, minimum
    time (tf = 2 sqrt(m / limit)); ``track``: an extra [bounds] line."""
    return loads(f"""name = "carriage"
[chain]
joint_types = "P"
lengths = [1.0]
masses = [{mass!r}]
com = [0.0]
inertia = [0.0]
gravity = 0.0
[boundary]
q0 = [-1.0]
v0 = [0.0]
qf = [0.0]
vf = [0.0]
[time]
tf = [0.5, 40.0]
[bounds]
u = [[{-limit!r}], [{limit!r}]]
{track}
[cost]
effort_weights = [0.0]
time_weight = 1.0
""")


def rate_integral(sol: pm.Solution) -> float:
    """sum over the segments of int (du/dt)^2 dt, by finite differences of the stored interpolant
    (independent of the NLP's stiffness matrix)."""
    b = np.asarray(sol.segment_bounds, dtype=float)
    total = 0.0
    for lo, hi in zip(b, b[1:]):
        t = np.linspace(lo, hi, 4001)[1:-1]
        du = np.gradient(np.asarray(sol.u_at(t))[:, 0], t)
        total += float(np.sum(0.5 * (du[1:] ** 2 + du[:-1] ** 2) * np.diff(t)))
    return total


def test_a_penalized_solve_reports_the_problems_cost_and_the_penalty_apart() -> None:
    p = carriage()
    rho = 1e-3
    sol = solve_once(p, method="ode", n=12, segments=3, guess="linear", rate_weights=(rho,))
    assert sol.success
    # The cost is the problem's own (tf), not Ipopt's objective.
    assert sol.cost == pytest.approx(sol.tf, rel=1e-13)
    reg = sol.timings["regularization"]
    assert reg > 0.0
    assert reg == pytest.approx(rho * rate_integral(sol), rel=1e-4)
    # Without the penalty the same NLP has no regularization and a different (bang-bang) optimum.
    plain = solve_once(p, method="ode", n=12, segments=3, guess="linear")
    assert "regularization" not in plain.timings
    assert plain.tf <= sol.tf + 1e-9


def test_the_penalty_vanishes_on_a_bang_bang_optimum_with_phases_on_its_switch() -> None:
    """u constant on each phase: the penalty and its gradient are 0 there, so the phased optimum is
    the exact one, tf = 2, with or without it."""
    p = carriage()
    kw = dict(method="ode", n=8, segments=[0.0, 0.5, 1.0], phases=[0, 1], bound_relax_factor=0.0, tol=1e-12)
    sol = solve_once(p, guess="linear", **kw)
    pen = solve_once(p, guess=sol, rate_weights=(0.1,), **kw)
    assert pen.success and abs(pen.tf - 2.0) <= 1e-9
    assert pen.timings["regularization"] <= 1e-12


def test_rate_weights_are_checked() -> None:
    p = carriage()
    for bad in [(-1.0,), (1.0, 2.0), (float("nan"),)]:
        with pytest.raises(InvalidInput, match="rate_weights"):
            build_core(p, "ode", 8, rate_weights=bad)
    with pytest.raises(InvalidInput, match="dmoc"):
        build_core(p, "dmoc", 8, rate_weights=(1.0,))


def test_the_refinements_rule_for_the_penalty() -> None:
    p = carriage(limit=50.0)
    (w,) = rate_weights(p, 2.0)
    assert w == pytest.approx(RATE_KAPPA * 4.0 / 2500.0)
    # An effort weight, or no time weight: no penalty.
    assert rate_weights(dataclasses.replace(p, effort_weights=np.array([1.0])), 2.0) == ()
    assert rate_weights(dataclasses.replace(p, time_weight=0.0, effort_weights=np.array([1.0])), 2.0) == ()
    # Off the bounds between two arcs for 10 % of tf: a singular stretch; a 1 % jump is not.
    arc = lambda side, a, b: Arc("u", 0, side, 50.0 if side == "upper" else -50.0, a, b, 0.0, 0.0, 10)  # noqa: E731
    assert _singular_stretch(p, [arc("upper", 0.0, 0.5), arc("lower", 0.7, 2.0)], 2.0)
    assert not _singular_stretch(p, [arc("upper", 0.0, 0.99), arc("lower", 1.01, 2.0)], 2.0)
    assert SINGULAR_MIN_LENGTH * 2.0 <= 0.2


def test_states_bounds_keep_q_between_the_nodes_and_u_at_them() -> None:
    p = carriage(track="q = [[-1.5], [0.05]]")
    every = build_core(p, "ode", 8, segments=2, bounds="everywhere").layout.n_hull
    states = build_core(p, "ode", 8, segments=2, bounds="states").layout.n_hull
    q_only = build_core(dataclasses.replace(p, u_bounds=None), "ode", 8, segments=2, bounds="everywhere").layout.n_hull
    assert 0 < states == q_only < every


def test_box_bounds_are_certified_relative_to_their_size() -> None:
    """A 50 N carriage (mass 50: the same motion as the unit one): the certificate holds |u| <= 50
    to 1e-6 relative, i.e. 5e-5 N; tightening the bound by 2e-5 N passes, by 1e-4 N fails, and the
    violation is reported relative (2e-6 for 1e-4 N)."""
    p = carriage(mass=50.0, limit=50.0)
    sol = pm.solve(p, guess="linear", refine=True, time_budget=60)
    cert = pm.verify(sol, replay=False)
    assert cert.certified, cert.reasons
    assert abs(sol.tf - 2.0) <= 1e-7
    top = float(np.max(np.abs(sol.u_at(np.linspace(0.0, sol.tf, 20001)))))
    for delta, ok in [(2e-5, True), (1e-4, False)]:
        lim = top - delta
        tight = dataclasses.replace(sol, problem=dataclasses.replace(p, u_bounds=(np.array([-lim]), np.array([lim]))))
        c = pm.verify(tight, replay=False)
        assert c.certified is ok, (delta, c.reasons)
        assert c.bound_violation == pytest.approx(delta / lim, rel=0.05)
    assert math.isfinite(cert.bound_violation)


def test_states_bounds_cap_the_degree_in_a_refinement_as_everywhere_does() -> None:
    """A p-refinement with bounds="states" stops raising the degree at the hull rows' limit (24
    nodes per segment) instead of failing on it."""
    from pmoc_rs.options import Refinement

    p = carriage(track="q = [[-1.5], [0.05]]")
    sol = pm.solve(p, method="ode", n=22, segments=2, guess="linear", bounds="states",
                   refine=Refinement(strategy="p", max_rounds=3), time_budget=60)
    assert max(r["n"] for r in sol.refinement) <= 24


def test_non_numeric_rate_weights_are_bad_input() -> None:
    with pytest.raises(InvalidInput, match="rate_weights"):
        build_core(carriage(), "ode", 8, rate_weights=("a",))
