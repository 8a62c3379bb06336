"""Options as types (pmoc_rs.options): the defaults are written once — the signatures of
pm.solve, solve_refined, route, search and verify, and the command line's --help, all show the
fields of the named Discretization / Refinement instances — and the typed objects give the same
solves as the keywords."""

import argparse
import inspect
from pathlib import Path

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs import cli, options as O
from pmoc_rs.homotopy import route
from pmoc_rs.methods import Ode, Pmoc
from pmoc_rs.options import Discretization, Refinement
from pmoc_rs.refine import solve_refined
from pmoc_rs.search import DEFAULT_METHODS, DEFAULT_SOLVE, search
from pmoc_rs.verify import verify


def _defaults(f):
    return {k: p.default for k, p in inspect.signature(f).parameters.items() if p.default is not inspect.Parameter.empty}


def test_the_signatures_show_the_named_defaults():
    d, r = O.SOLVE_DISCRETIZATION, O.SOLVE_REFINEMENT
    s = _defaults(pm.solve)
    # method, n, segments: None, "not given" (options.solve_discretization picks them, below)
    assert (s["method"], s["n"], s["grid"], s["segments"], s["bounds"]) == (None, None, d.grid, None, d.bounds)
    assert (s["certify_tol"], s["refine_strategy"], s["max_rounds"], s["max_nodes"], s["refine_stall"]) == (
        r.tol, r.strategy, r.max_rounds, r.max_nodes, r.stall)
    assert s["time_budget"] == O.SOLVE_TIME_BUDGET
    s = _defaults(solve_refined)
    assert (s["certify_tol"], s["strategy"], s["max_rounds"], s["max_nodes"], s["n_check"]) == (
        r.tol, r.strategy, r.max_rounds, r.max_nodes, O.N_CHECK)
    s = _defaults(route)
    rd = O.ROUTE_DISCRETIZATION
    assert (s["method"], s["n"], s["segments"], s["time_budget"], s["step_budget"]) == (
        rd.method.name, rd.n, rd.segments, O.ROUTE_TIME_BUDGET, O.ROUTE_STEP_BUDGET)
    s = _defaults(search)
    sd, sr = O.SEARCH_DISCRETIZATION, O.SEARCH_REFINEMENT
    assert (s["time_budget"], s["run_budget"], s["replay_tol"]) == (O.SEARCH_TIME_BUDGET, O.RUN_BUDGET, O.REPLAY_TOL)
    assert DEFAULT_METHODS == (sd.method.name,)
    assert DEFAULT_SOLVE == {"n": sd.n, "segments": sd.segments, "refine": True, "certify_tol": sr.tol,
                             "max_rounds": sr.max_rounds, "max_nodes": sr.max_nodes, "refine_stall": sr.stall}
    assert sr.stall and not r.stall  # the search's runs stop when stalled, a single solve does not
    s = _defaults(verify)
    assert (s["n_check"], s["tol"]) == (O.N_CHECK, O.CERTIFY_TOL)


def _actions(command):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {a.dest: a for a in sub.choices[command]._actions}, sub.choices[command].format_help()


def test_the_command_line_shows_the_same_defaults():
    d, r = O.SOLVE_DISCRETIZATION, O.SOLVE_REFINEMENT
    acts, text = _actions("solve")
    want = {"method": None, "n": None, "grid": d.grid, "segments": None, "bounds": d.bounds,
            "certify_tol": r.tol, "max_rounds": r.max_rounds, "max_nodes": r.max_nodes,
            "time_budget": O.SOLVE_TIME_BUDGET}
    assert {k: acts[k].default for k in want} == want
    assert f"(default: {r.max_nodes})" in " ".join(text.split())
    sd, sb = O.SEARCH_DISCRETIZATION, O.SEARCH_BOUNDED_DISCRETIZATION
    assert (f"(default: {d.method.name}; with --refine and none of --method, -n, --segments: the search's "
            f"{sd.method.name} on {sd.segments} x {sd.n} nodes, {sb.segments} x {sb.n} with input bounds)") in " ".join(text.split())
    sd, sr = O.SEARCH_DISCRETIZATION, O.SEARCH_REFINEMENT
    acts, text = _actions("search")
    want = {"n": None, "segments": None, "certify_tol": sr.tol, "max_rounds": sr.max_rounds,
            "max_nodes": sr.max_nodes, "bounds": sd.bounds, "time_budget": O.SEARCH_TIME_BUDGET,
            "run_budget": O.RUN_BUDGET, "replay_tol": O.REPLAY_TOL}
    assert {k: acts[k].default for k in want} == want
    flat = " ".join(text.split())
    sb = O.SEARCH_BOUNDED_DISCRETIZATION
    assert f"(default: {sd.n}; {sb.n} for a problem with finite input bounds)" in flat
    assert f"(default: {sd.segments}; {sb.segments} for a problem with finite input bounds)" in flat
    assert f"(default: {O.RUN_BUDGET})" in flat and f"(default: {sr.max_nodes})" in flat
    acts, _ = _actions("verify")
    assert (acts["n_check"].default, acts["tol"].default) == (O.N_CHECK, O.CERTIFY_TOL)


def test_what_a_solve_that_names_no_mesh_gets():
    """Not refined: the paper's pmoc, n = 64, one polynomial. Refined and naming none of method, n,
    segments: the search's mesh for the problem (19 of 20 acrobot cold starts certified there, 5 of
    20 on the paper's mesh: options.solve_discretization). Naming any one keeps the rest the paper's."""
    acro = pm.problems.get("acrobot")
    limited = pm.problems.load(Path(__file__).parent.parent / "examples" / "torque_limited_pendulum.toml")
    d, sd, sb = O.SOLVE_DISCRETIZATION, O.SEARCH_DISCRETIZATION, O.SEARCH_BOUNDED_DISCRETIZATION
    assert O.solve_discretization(acro, False, None, None, None) == (d.method.name, d.n, None)
    assert O.solve_discretization(acro, True, None, None, None) == (sd.method, sd.n, sd.segments)
    assert O.solve_discretization(limited, True, None, None, None) == (sb.method, sb.n, sb.segments)
    assert O.solve_discretization(acro, True, None, 32, None) == (d.method.name, 32, None)
    assert O.solve_discretization(acro, True, "dae", None, None) == ("dae", d.n, None)
    plain = pm.solve("acrobot", max_iter=1)
    assert (plain.method, plain.n, plain.segment_bounds) == ("pmoc", 64, None)


@pytest.mark.parametrize("k", [2, 9])
def test_a_bare_refined_solve_certifies_a_cold_start(k):
    """The issue's case: ``pm.solve("acrobot", guess="random:k", refine=True)`` with nothing else
    (measured: random:1..19 certify, median 8.6 s; random:2 and random:9 take 5 s)."""
    sol = pm.solve("acrobot", guess=f"random:{k}", refine=True)
    assert sol.certified and sol.method == "ode" and sol.n == 24
    assert sol.cost == pytest.approx(2.1186113924, rel=1e-8)


def test_typed_objects_are_validated_and_frozen():
    assert Discretization("ode", n=24, segments=4).method == Ode()
    assert Discretization(segments=[0, 0.5, 1]).segments == (0.0, 0.5, 1.0)
    with pytest.raises(pm.InvalidInput, match="unknown grid 'uniform'"):
        Discretization(grid="uniform")
    with pytest.raises(pm.InvalidInput, match="n = 3 is too small"):
        Discretization(n=3)
    with pytest.raises(pm.InvalidInput, match="segment bounds must ascend"):
        Discretization(segments=[0, 0.7, 0.5, 1])
    with pytest.raises(pm.InvalidInput, match="max_nodes must be a non-negative integer, got 1.5"):
        Refinement(max_nodes=1.5)
    with pytest.raises(pm.InvalidInput, match="unknown refinement strategy 'x'"):
        Refinement(strategy="x")
    with pytest.raises(pm.InvalidInput, match="refine must be True, False or"):
        pm.solve("pendulum", refine="yes")
    with pytest.raises(AttributeError):
        O.SEARCH_DISCRETIZATION.n = 12  # frozen: the defaults cannot drift at run time


def test_the_typed_objects_give_the_keywords_solve():
    kw = pm.solve("pendulum", method="pmoc", metric="lobatto", n=12, segments=2, guess="linear", refine=True,
                  max_rounds=2, max_nodes=200)
    typed = pm.solve("pendulum", discretization=Discretization(Pmoc("lobatto"), n=12, segments=2), guess="linear",
                     refine=Refinement(max_rounds=2, max_nodes=200))
    assert (kw.method, kw.metric, kw.n) == (typed.method, typed.metric, typed.n) == ("pmoc", "lobatto", kw.n)
    assert kw.cost == typed.cost and np.array_equal(kw.q, typed.q)
    assert [r["n_nodes"] for r in kw.refinement] == [r["n_nodes"] for r in typed.refinement]
