"""Refinement until the certificate passes (issue 7)."""

from __future__ import annotations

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


@pytest.mark.slow
def test_rejected_rounds_are_never_repeated_and_the_end_is_certified():
    # Measured (acrobot, tf <= 20, ode 24 x 4 from paper): round 4 reaches residual 2.2e-6 at
    # cost 0.35798; every finer mesh from it jumps to a cheaper branch (0.3307 split, 0.3278 p,
    # 0.3289 all split). The refinement used to repeat the same rejected split until its rounds
    # ran out; now it tries each way once, then follows the jump and certifies 0.3213915.
    from pmoc_rs.homotopy import horizon_copy

    p = horizon_copy(pm.problems.get("acrobot"), 20.0)
    sol = pm.solve(p, method="ode", n=24, segments=4, guess="paper", refine=True, time_budget=300,
                   max_nodes=2048, max_rounds=12)
    # The path is rounding-sensitive: on an AMD EPYC machine (2026-12-16) round 3 (24 x 18) was the
    # only rejected one, retried from round 2 by degree (36 x 13), and the refinement certified
    # 0.5022237 at 36 x 22. What must hold on every path: no rejected mesh is tried twice, every
    # retry says how it differs, and the end is certified.
    rounds = sol.refinement
    meshes = [(r["n"], r["segments"]) for r in rounds if r["rejected"]]
    assert meshes and len(meshes) == len(set(meshes))
    assert all(r.get("next") for r in rounds if r["rejected"])
    if len(meshes) >= 2:
        assert any("follow this round" in r.get("next", "") for r in rounds)
    assert sol.certified and pm.verify(sol).certified
    assert sol.cost == pytest.approx(0.3213915, rel=1e-5) or sol.cost == pytest.approx(0.5022237, rel=1e-5)
