"""Refinement until the certificate passes (issue 7)."""

from __future__ import annotations

import dataclasses

import subprocess
import sys

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs.problem import Problem
from pmoc_rs.refine import refine_discretization, segment_residuals


def _pendulum_tf3() -> Problem:
    p = pm.problems.get("pendulum")
    return Problem(name="pendulum", chain=p.chain, q0=p.q0, v0=p.v0, qf=p.qf, vf=p.vf, tf_bounds=(3.0, 3.0))


@pytest.fixture(scope="module")
def refined():
    return pm.solve(_pendulum_tf3(), n=8, guess="linear", refine=True, certify_tol=1e-6)


def test_refinement_ends_certified_and_records_every_round(refined):
    sol = refined
    assert sol.certified is True
    rounds = sol.refinement
    assert len(rounds) >= 2
    assert not rounds[0]["certified"] and rounds[0]["residual_rel"] > 1e-6
    assert rounds[-1]["certified"] and rounds[-1]["stop"] == "certified"
    assert rounds[-1]["residual_rel"] <= 1e-6
    assert [r["round"] for r in rounds] == list(range(len(rounds)))
    assert sol.guess == "linear"
    # An independent look at the result agrees.
    cert = pm.verify(sol, tol=1e-6)
    assert cert.certified, cert.summary()
    assert cert.replay_full < 1e-4


def test_refinement_survives_save_and_load(refined, tmp_path):
    path = tmp_path / "refined.npz"
    refined.save(path)
    back = pm.load(path)
    assert back.certified is True
    assert back.refinement == refined.refinement


def test_segment_residuals_match_the_certificate(refined):
    res = segment_residuals(refined)
    k = 1 if refined.segment_bounds is None else refined.segment_bounds.size - 1
    assert res.shape == (k,)
    assert np.max(res) == pytest.approx(pm.verify(refined, replay=False).residual_rel, rel=1e-12)


def test_budget_exhausted_is_reported_not_hidden():
    sol = pm.solve("acrobot", n=16, refine=True, max_rounds=1, max_iter=500)
    assert sol.certified is False
    assert len(sol.refinement) == 2
    assert sol.refinement[-1]["stop"].startswith("budget")
    # Out of budget, the result is the converged round with the smallest residual.
    converged = [r for r in sol.refinement if r["success"]]
    best = min(converged, key=lambda r: r["residual_rel"])
    assert pm.verify(sol, replay=False).residual_rel == pytest.approx(best["residual_rel"], rel=1e-12)
    assert sol.t.size == best["n_nodes"]


def test_refine_discretization_rules():
    # h: only the failing segments split.
    n, b = refine_discretization(20, [0.0, 0.5, 1.0], np.array([1e-9, 1e-3]), 1e-6, "h")
    assert n == 20 and b == [0.0, 0.5, 0.75, 1.0]
    # Nothing fails (the boundary or Ipopt did): every segment splits.
    n, b = refine_discretization(20, [0.0, 1.0], np.array([1e-9]), 1e-6, "h")
    assert b == [0.0, 0.5, 1.0]
    # p: n grows by half; auto starts with p for small n.
    assert refine_discretization(10, [0.0, 1.0], np.array([1.0]), 1e-6, "p") == (15, [0.0, 1.0])
    assert refine_discretization(8, [0.0, 1.0], np.array([1.0]), 1e-6, "auto") == (12, [0.0, 1.0])
    with pytest.raises(ValueError, match="unknown refinement strategy 'x'"):
        refine_discretization(8, [0.0, 1.0], np.array([1.0]), 1e-6, "x")


@pytest.mark.parametrize("kwargs,match", [({"certify_tol": 0.0}, "certify_tol"), ({"certify_tol": -1}, "certify_tol"),
                                          ({"max_rounds": -1}, "max_rounds"), ({"refine_strategy": "q"}, "strategy")])
def test_bad_refinement_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        pm.solve("acrobot", n=8, refine=True, **kwargs)


def test_cli_refine_exit_codes():
    ok = subprocess.run([sys.executable, "-m", "pmoc_rs.cli", "solve", "pendulum", "-n", "8", "--refine",
                         "--quiet", "--json"], capture_output=True, text=True, timeout=300)
    import json
    d = json.loads(ok.stdout)
    assert d["certified"] is True and d["refinement"][-1]["stop"] == "certified"
    assert ok.returncode == 0, ok.stderr
    short = subprocess.run([sys.executable, "-m", "pmoc_rs.cli", "solve", "acrobot", "-n", "12", "--refine",
                            "--max-rounds", "1", "--quiet"], capture_output=True, text=True, timeout=300)
    assert short.returncode == 1
    assert "certified  NO" in short.stdout


def test_retry_mesh_never_repeats_a_mesh_from_the_same_anchor():
    from pmoc_rs.refine import _mesh_key, _refined_mesh, _retry_mesh

    sol = pm.solve("pendulum", method="ode", n=8, segments=2, guess="linear")
    mesh = (8, [0.0, 0.5, 1.0])
    tried = set()
    ways = []
    while True:
        got = _retry_mesh(sol, mesh, tried, 1e-6, 2000, 10**9, 10**6)
        if got is None:
            break
        ways.append(got[0])
    # here every segment is unresolved, so splitting the worst ones splits them all: the third
    # way is the second's mesh and is not offered again
    h = _refined_mesh(sol, 8, [0.0, 0.5, 1.0], "h", 1e-6, 2000, 10**9)
    assert h == (8, [0.0, 0.25, 0.5, 0.75, 1.0])
    assert ways == ["p", "h"] and len(tried) == 2
    assert _refined_mesh(sol, 8, [0.0, 0.5, 1.0], "all", 1e-6, 2000, 10**9) == (8, [0.0, 0.25, 0.5, 0.75, 1.0])
    # a way whose mesh was the rejected round's own is skipped
    tried = {_mesh_key(*_refined_mesh(sol, 8, [0.0, 0.5, 1.0], "p", 1e-6, 2000, 10**9))}
    assert _retry_mesh(sol, mesh, tried, 1e-6, 2000, 10**9, 10**6)[0] == "h"
    # too big for max_nodes: not offered
    assert _retry_mesh(sol, mesh, set(), 1e-6, 2000, 10**9, 16) is None


def _flaky_refinement(monkeypatch, failing):
    """Acrobot, ode 24 x 4 from "random:4" (the search's path to 1.658479), refined, with the solves numbered ``failing`` (1-based)
    returned as Ipopt's wall-time exit; the refined solution and the meshes solved."""
    import pmoc_rs.refine as refine_mod
    from pmoc_rs.solve import solve_once as real

    calls = []

    def flaky(*args, **kwargs):
        sol = real(*args, **kwargs)
        calls.append((kwargs["n"], len(kwargs["segments"]) - 1))
        if len(calls) in failing:
            return dataclasses.replace(sol, success=False, status="maximum_wall_time_exceeded")
        return sol

    monkeypatch.setattr(refine_mod, "solve_once", flaky)
    sol = pm.solve("acrobot", method="ode", n=24, segments=4, guess="random:4", refine=True, time_budget=120,
                   max_nodes=2048, max_rounds=12)
    return sol, calls


@pytest.mark.slow
def test_rejected_rounds_are_never_repeated_and_the_end_is_certified(monkeypatch):
    # A round that does not converge is rejected and retried from the anchor (the best round) in a
    # way not tried from it yet. Which rounds of a real refinement fail depends on round-off (the
    # acrobot with tf <= 20 from "paper" had rejected rounds on two builds and none after the ode
    # kernels of 2026-12-19, where it certifies 4.956016 directly), so the failures are injected.
    # Rounds 2 (a split of round 1) and 3 fail: the next rounds retry from round 1 by degree (the
    # same segments, n 24 -> 36), then by splitting every segment, and the refinement goes on from
    # there to a certified end, no mesh solved twice.
    sol, calls = _flaky_refinement(monkeypatch, failing=(3, 4))
    rounds = sol.refinement
    assert [r["rejected"] for r in rounds[:5]] == [False, False, True, True, False], rounds
    assert [rounds[2]["next"], rounds[3]["next"]] == ["retry from round 1: p", "retry from round 1: all"]
    assert (rounds[3]["n"], rounds[3]["segments"]) == (36, rounds[1]["segments"])
    assert (rounds[4]["n"], rounds[4]["segments"]) == (24, 2 * rounds[1]["segments"])
    meshes = [(r["n"], r["segments"]) for r in rounds]
    assert len(set(meshes)) == len(meshes) and set(meshes) <= set(calls)  # (calls: + the cost check)
    assert sol.certified and pm.verify(sol).certified and rounds[-1]["stop"] == "certified"
    # Every way from round 1 fails (split, degree, all): the refinement stops and says so, and
    # returns the converged round with the smallest residual, not certified.
    sol, calls = _flaky_refinement(monkeypatch, failing=(3, 4, 5))
    rounds = sol.refinement
    assert [r["rejected"] for r in rounds] == [False, False, True, True, True]
    assert len({(r["n"], r["segments"]) for r in rounds}) == 5
    assert rounds[-1]["stop"].startswith("every retry from round 1 was rejected")
    assert not sol.certified and sol.t.size == rounds[1]["n_nodes"]


def test_stall_rule_on_the_measured_acrobot_rounds():
    """The stall rule (search runs): the acrobot's ``linear`` start (ode 24 x 4, measured rounds)
    stops at 912 nodes, where its residual's rate per doubling (2.4x) would need ~1e7 nodes;
    ``random:8``, pre-asymptotic up to 432 nodes and certified at 744, is let through; a residual
    that does not fall at all stops as soon as the nodes grew 8-fold."""
    from pmoc_rs.records import Round
    from pmoc_rs.refine import _stalled

    def rounds(rows):
        return [Round(n_nodes=n, residual_rel=r, success=True) for n, r in rows]

    linear = [(96, 3.28), (192, 1.09), (336, 0.473), (552, 0.549), (912, 0.184)]
    why = _stalled(rounds(linear), 1e-6, 1536)
    assert why is not None and why.startswith("stalled") and "at 912" in why
    assert _stalled(rounds(linear[:4]), 1e-6, 1536) is None  # 5.75x growth: too early to judge
    random8 = [(96, 1.98), (192, 0.633), (288, 0.279), (432, 0.185), (504, 2.96e-2), (672, 5.52e-4)]
    for k in range(1, len(random8) + 1):
        assert _stalled(rounds(random8[:k]), 1e-6, 1536) is None
    flat = [(96, 0.5), (192, 0.5), (384, 0.5), (768, 0.5)]
    assert "1x per doubling" in _stalled(rounds(flat), 1e-6, 1536)
    near = [(96, 3.0), (192, 1.0), (384, 1e-2), (768, 9e-4)]  # within 1e3 tol: keep refining
    assert _stalled(rounds(near), 1e-6, 1536) is None
