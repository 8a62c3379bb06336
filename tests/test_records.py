"""Records (pmoc_rs.records), the time budget (pmoc_rs.options.Budget) and a Solution holding its
Problem: the typed shapes of issue 23, and that they read back the way plain data did."""

from __future__ import annotations

import io
import json
import math
import pickle
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import pmoc_rs as pm
from pmoc_rs.options import ROUTE_BUDGET, SEARCH_BUDGET, Budget, Clock, as_budget
from pmoc_rs.records import Round, Run, Step

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
text = st.text(max_size=20)


@st.composite
def rounds(draw):
    return Round(round=draw(st.integers(0, 50)), n=draw(st.integers(4, 64)), segments=draw(st.integers(1, 64)),
                 n_nodes=draw(st.integers(4, 4096)), phases=draw(st.none() | st.integers(1, 9)),
                 switches=tuple(draw(st.lists(finite, max_size=4))), cost=draw(finite),
                 residual_rel=draw(finite), boundary_error=draw(finite), iterations=draw(st.integers(0, 3000)),
                 status=draw(text), success=draw(st.booleans()), certified=draw(st.booleans()),
                 time_s=draw(finite), rejected=draw(st.booleans()), stop=draw(st.none() | text),
                 next=draw(st.none() | text), cost_check=draw(st.none() | text))


@settings(max_examples=60, deadline=None)
@given(rounds())
def test_a_round_survives_json_and_pickle_and_reads_as_its_dict(r):
    d = r.to_dict()
    back = Round.from_dict(json.loads(json.dumps(d)))
    assert back == r and back.to_dict() == d
    assert pickle.loads(pickle.dumps(r)) == r
    assert dict(r) == d and set(r) == set(d) and len(r) == len(d)
    for key in d:
        assert r[key] == d[key] and r.get(key) == d[key]
    # Optional facts are absent until they happen, as they were for the dicts of older versions.
    assert ("stop" in r) == (r.stop is not None) and r.get("stop") == r.stop
    assert r.with_(stop="certified")["stop"] == "certified"


def test_records_keep_unknown_keys_and_refuse_what_is_not_an_object():
    r = Step.from_dict({"step": 2, "parameter": 0.5, "certified": True, "factor": 3.0})
    assert r.step == 2 and r.certified and r.extra == {"factor": 3.0}
    assert r["factor"] == 3.0 and r.to_dict()["factor"] == 3.0
    for bad in (5, "x", [1, 2], None):
        with pytest.raises(ValueError, match="must be an object"):
            Run.from_dict(bad)
    with pytest.raises(AttributeError):  # dataclasses.FrozenInstanceError
        r.step = 3
    with pytest.raises(KeyError):
        Round()["stop"]


def test_a_refined_solution_carries_round_records_through_its_file(tmp_path):
    p = pm.problems.get("pendulum")
    sol = pm.solve(p, method="ode", n=12, segments=2, guess="paper", refine=True, time_budget=Budget(60.0))
    assert sol.certified and sol.refinement and all(isinstance(r, Round) for r in sol.refinement)
    assert sol.refinement[-1].stop == "certified" and sol.refinement[-1]["stop"] == "certified"
    assert sol.problem is p and sol.name == "pendulum"
    sol.save(tmp_path / "s.npz")
    back = pm.load(tmp_path / "s.npz")
    assert [r.to_dict() for r in back.refinement] == [r.to_dict() for r in sol.refinement]
    assert back.problem.to_dict() == p.to_dict() and back.name == "pendulum"
    # The stored JSON is plain data: the keys of the rounds, as the format describes.
    raw = json.loads(str(np.load(io.BytesIO(sol.to_bytes()))["refinement_json"]))
    assert raw == [r.to_dict() for r in sol.refinement]


def test_a_solution_without_a_stored_problem_keeps_its_name(tmp_path):
    sol = pm.solve("pendulum", method="ode", n=10, guess="paper")
    arrays = dict(np.load(io.BytesIO(sol.to_bytes()), allow_pickle=False))
    arrays.pop("problem_json")
    np.savez(tmp_path / "old.npz", **arrays)
    old = pm.load(tmp_path / "old.npz")
    assert old.problem is None and old.name == "pendulum" and old.problem_data is None
    assert pm.verify(old).boundary_source == "preset"  # judged by the preset of that name
    with pytest.raises(ValueError, match="problem must be a pmoc_rs.Problem or a name"):
        pm.Solution(**{**{f: getattr(sol, f) for f in sol.__dataclass_fields__}, "problem": 3})
    arrays["refinement_json"] = np.array(json.dumps({"round": 0}))
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="refinement_json is not a list"):
        pm.load(tmp_path / "bad.npz")


def test_budget_checks_and_clock():
    assert as_budget(30, ROUTE_BUDGET) == Budget(total=30.0, run=ROUTE_BUDGET.run, step=ROUTE_BUDGET.step)
    b = Budget(10.0, run=2.0)
    assert as_budget(b, SEARCH_BUDGET) is b and as_budget(None, SEARCH_BUDGET) is SEARCH_BUDGET
    for bad in (0, -1.0, math.nan, "10", True, None):
        with pytest.raises(ValueError, match="time_budget must be a positive number"):
            Budget(bad)
    with pytest.raises(ValueError, match="time budget run"):
        Budget(10.0, run=0.0)
    c = Budget(5.0).clock()
    assert 4.0 < c.left() <= 5.0 and not c.expired() and c.cap(100.0) <= 5.0 and c.cap(0.1) == 1.0
    gone = Clock(deadline=time.time() - 1.0, total=5.0)
    assert gone.expired() and gone.cap(10.0) == 1.0 and gone.spent() > 5.0
    assert pickle.loads(pickle.dumps(c)) == c


def test_a_budget_object_bounds_a_search_and_its_runs():
    """``time_budget=Budget(total, run=...)``: its ``run`` is each run's budget (a run that is cut
    says so), the records are Run records, read by attribute and by key alike."""
    t0 = time.perf_counter()
    res = pm.search("acrobot", starts=2, guesses=["random:1", "random:2"], workers=1,
                    time_budget=Budget(total=20.0, run=3.0))
    wall = time.perf_counter() - t0
    assert wall < 20.0 + 15.0
    assert all(isinstance(r, Run) for r in res.runs) and len(res.runs) == 2
    for r in res.runs:
        assert r.time_s < 3.0 + 10.0  # the run budget, plus one Ipopt iteration and the checks
        assert r["guess"] == r.guess and r.to_dict()["index"] == r.index
    json.dumps(res.to_dict())  # plain data all the way down


def test_route_takes_a_budget_object():
    res = pm.route("pendulum", "soft-goal", n=12, segments=2, time_budget=Budget(total=60.0, step=20.0))
    assert all(isinstance(s, Step) for s in res.path) and res.path
    assert all(s.time_s <= 20.0 + 10.0 for s in res.path)
    with pytest.raises(ValueError, match="time_budget must be a positive number"):
        pm.route("pendulum", "soft-goal", time_budget=-1.0)


@pytest.mark.parametrize("stop, status", [("budget", "route stopped"), ("interrupted", "interrupted")])
def test_a_route_that_stops_short_is_an_outcome_not_an_error(monkeypatch, stop, status):
    """A run whose route ended before the true problem (out of budget: measured on Drake's acrobot
    with |u| <= 8, the limits route from random:1 after 42 s) was recorded as ``status = "error"``
    with a RuntimeError; it is ``"route stopped"`` (``"interrupted"`` when SIGINT ended it, so a
    resumed search reruns it) with the route's stop reason."""
    from pmoc_rs import homotopy
    from pmoc_rs.search.run import run_start

    monkeypatch.setattr(homotopy, "route", lambda *a, **k: homotopy.RouteResult("limits", None, False, [Step()], stop))
    rec, blob = run_start(pm.problems.get("pendulum"), {"index": 0, "guess": "linear", "method": "ode",
                                                        "route": "limits"},
                          {"refine": True}, Budget(30.0).clock(), 10.0, 1e-5)
    assert isinstance(rec, Run) and rec.status == status and blob is None
    assert rec.reason == f"route 'limits' did not reach the problem: {stop} (1 steps)"
