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
