"""``pmoc paper``: the quick run writes its files with the expected columns, every run has a
status, certified results are ranked apart from uncertified ones, failures are recorded."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs import cli, paper
from pmoc_rs._ipopt import INTERRUPTED, STATUS_NAMES
from pmoc_rs.animate import animate_solution, joint_positions


#: Every status a solve can report: Ipopt's, from the one table the library keeps, and ours.
IPOPT_STATUSES = set(STATUS_NAMES.values()) | {INTERRUPTED}


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    code = cli.main(["paper", "--quick", "--quiet", "--out", str(out)])
    with open(out / "results.json") as fh:
        data = json.load(fh)
    return code, out, data


@pytest.mark.slow  # the quick paper run: ~40 s
def test_quick_writes_every_file(quick):
    code, out, data = quick
    assert code == 0
    for name in ("results.md", "results.json"):
        assert (out / name).stat().st_size > 0
    for p in paper.PAPER_PROBLEMS:
        for name in (f"fig-{p}.png", f"anim-{p}.gif", f"best-{p}.npz"):
            assert (out / name).stat().st_size > 0, name
        assert data["best"][p]["figure"] == f"fig-{p}.png"
    assert (out / "fig-acrobot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "anim-acrobot.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")


@pytest.mark.slow  # the quick paper run: ~40 s
def test_quick_has_the_search_column(quick):
    _, out, data = quick
    assert set(data["search"]) == set(paper.PAPER_PROBLEMS)
    for p, s in data["search"].items():
        assert s["n_runs"] == 1 and s["runs"][0]["method"] == "ode"
        assert s["certified"] == (s["certified_runs"] > 0)
        if s["certified"]:
            assert (out / f"search-best-{p}.npz").exists()
            assert pm.verify(out / f"search-best-{p}.npz").certified
    md = (out / "results.md").read_text()
    assert "certified (pmoc search)" in md and "## Certified (pmoc search)" in md


@pytest.mark.slow  # the quick paper run: ~40 s
def test_every_run_has_a_status_and_a_consistent_certificate(quick):
    _, _, data = quick
    cfg = data["meta"]["config"]
    expected = len(cfg["problems"]) * len(cfg["configs"]) * (1 + len(cfg["seeds"]))
    assert len(data["runs"]) == expected
    for r in data["runs"]:
        s = r["status"]
        assert s in IPOPT_STATUSES or s.startswith(("error: ", "skipped: ")), s
        assert isinstance(r["success"], bool)
        if s.startswith(("error", "skipped")):
            assert r["certified_result"] is False
            continue
        c = r["certificate"]
        for key in ("residual_rel", "replay_half", "boundary_error", "certified", "reasons"):
            assert key in c
        assert r["certified"] == c["certified"]
        assert r["certified_result"] == (r["success"] and c["certified"])
        if c["certified"]:
            assert c["residual_rel"] <= cfg["certify_tol"] and c["boundary_error"] <= 1e-8
        else:
            assert c["reasons"]
        assert r["wall_s"] > 0 and r["iterations"] >= 0
        assert r["success"] == (s in ("solve_succeeded", "solved_to_acceptable_level"))


@pytest.mark.slow  # the quick paper run: ~40 s
def test_results_md_has_the_expected_columns(quick):
    _, out, data = quick
    text = (out / "results.md").read_text()
    for col in ("| method | status | Ipopt it. | cost | tf |", "(l2, l3)", "wall s", "off-grid residual (rel)",
                "replay dev. [0, tf/2]", "boundary err.", "certified", "paper (SNOPT, N = 64)",
                "best certified cost", "median certified cost", "certified (refined)",
                "## What differs from the paper", "## Run times"):
        assert col in text, col
    for p in paper.PAPER_PROBLEMS:
        assert f"### {p}" in text and f"![{p}](fig-{p}.png)" in text
    # every run of the paper guesses appears with its status
    for r in data["runs"]:
        if r["phase"] == "paper":
            assert r["status"] in text


@pytest.mark.slow  # the quick paper run: ~40 s
def test_saved_best_solution_reverifies_to_the_reported_certificate(quick):
    _, out, data = quick
    b = data["best"]["acrobot"]
    cert = pm.verify(str(out / b["solution"]), n_check=data["meta"]["config"]["n_check"], replay=False)
    assert cert.residual_rel == pytest.approx(b["residual_rel"], rel=1e-6)
    assert cert.certified == b["certified"]


def _rec(cost, certified, success=True, seed=1):
    return {"problem": "acrobot", "config": "dae", "label": "DAE-EL", "method": "dae", "phase": "multistart",
            "guess": f"random:{seed}", "status": "solve_succeeded" if success else "maximum_iterations_exceeded",
            "success": success, "cost": cost, "tf": 3.0, "params": {}, "wall_s": 1.0, "iterations": 10,
            "certified": certified, "certified_result": success and certified,
            "certificate": {"residual_rel": 1e-8 if certified else 0.3, "certified": certified}}


def test_best_and_median_are_ranked_among_certified_runs_only():
    runs = [_rec(0.1, False, seed=1), _rec(2.0, True, seed=2), _rec(1.5, True, seed=3),
            _rec(0.01, True, success=False, seed=4), _rec(9.0, True, seed=5)]
    result = {"runs": runs, "meta": {"config": {"configs": ["dae"]}}}
    row = paper.report._table_multistart(result, "acrobot")[2]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == "4/5" and cells[3] == "3/5"
    assert cells[4].startswith("1.5 (random:3")  # not the cheaper uncertified 0.1 nor the unconverged 0.01
    assert cells[5] == "2"  # median of 2.0, 1.5, 9.0
    assert "0.1 UNCERTIFIED" in cells[6]
    picked, certified = paper.ranking._pick([(r, None, "") for r in runs])
    assert certified and picked[0]["cost"] == 1.5


def test_a_failing_run_is_recorded_and_the_others_continue(tmp_path, monkeypatch):
    real = pm.solve

    def flaky(problem, method="pmoc", **kw):
        if method == "dae":
            raise RuntimeError("synthetic failure")
        return real(problem, method=method, **kw)

    from pmoc_rs import api

    monkeypatch.setattr(api, "solve", flaky)  # the harness calls the public solve, pmoc_rs.api.solve
    cfg = paper.PaperConfig(problems=("acrobot",), configs=("pmoc-gauss", "dae"), n=8, seeds=(3,), max_iter=15,
                            max_wall_time=5.0, multistart_max_iter=15, multistart_max_wall_time=5.0,
                            refine_ns=(), refine_chain_budget_s=1.0, refine_budget_s=1.0, n_check=100,
                            gif=False, name="test", search_starts=0)
    data = paper.run_paper(str(tmp_path), config=cfg, log=None)
    by = {(r["config"], r["guess"]): r for r in data["runs"]}
    assert len(by) == 4
    for g in ("paper", "random:3"):
        assert by[("dae", g)]["status"] == "error: RuntimeError: synthetic failure"
        assert by[("pmoc-gauss", g)]["status"] in IPOPT_STATUSES
    assert "error: RuntimeError: synthetic failure" in (tmp_path / "results.md").read_text()


def test_budget_exhaustion_skips_runs_with_a_status(tmp_path):
    cfg = paper.PaperConfig(problems=("acrobot",), configs=("pmoc-gauss",), n=8, seeds=(1, 2), max_iter=10,
                            max_wall_time=5.0, multistart_budget_s=0.0, refine_ns=(), refine_budget_s=0.0,
                            n_check=100, gif=False, name="test", search_starts=0)
    data = paper.run_paper(str(tmp_path), config=cfg, log=None)
    ms = [r for r in data["runs"] if r["phase"] == "multistart"]
    assert len(ms) == 2 and all(r["status"].startswith("skipped: multi-start budget") for r in ms)


def test_bad_inputs(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert cli.main(["paper", "--out", str(f)]) == 2
    assert "not a directory" in capsys.readouterr().err
    with pytest.raises(ValueError, match="'nope'"):
        paper.run_paper(str(tmp_path), config=paper.PaperConfig(configs=("nope",)))
    with pytest.raises(ValueError, match="'acrobat'"):
        paper.run_paper(str(tmp_path), config=paper.PaperConfig(problems=("acrobat",)))


def test_joint_positions_closed_form():
    chain = pm.problems.get("3crobot").chain  # lengths (1, 0.5, 0.5)
    q = np.array([[0.0, 0.0, 0.0], [math.pi, 0.0, 0.0], [math.pi / 2, -math.pi / 2, math.pi / 2]])
    pts = joint_positions(chain, q)
    assert pts.shape == (3, 4, 2)
    np.testing.assert_allclose(pts[0, -1], [0.0, -2.0], atol=1e-15)
    np.testing.assert_allclose(pts[1, -1], [0.0, 2.0], atol=1e-15)
    # phi = (pi/2, 0, pi/2): right 1, down 0.5, right 0.5
    np.testing.assert_allclose(pts[2], [[0, 0], [1, 0], [1, -0.5], [1.5, -0.5]], atol=1e-15)
    with pytest.raises(ValueError, match="3 links"):
        joint_positions(chain, np.zeros((1, 2)))


def test_joint_positions_slide_a_prismatic_joint_along_the_rotated_link():
    """A P joint behind a rotated link slides along (cos phi, sin phi) (docs/problems.md): closed
    form, and the link ends agree with the certificate's independent NumPy loop."""
    from pmoc_rs.verify import link_ends

    chain = pm.Chain([1.0, 0.0, 0.5], [1.0, 1.0, 1.0], [0.5, 0.0, 0.25], [0.1, 0.1, 0.1], joint_types="RPR")
    q = np.array([[math.pi / 2, 0.3, 0.0]])  # link 0 points right (phi = pi/2), slide 0.3 along phi
    pts = joint_positions(chain, q)
    # The slide moves along (cos pi/2, sin pi/2) = (0, 1): up, not right.
    np.testing.assert_allclose(pts[0], [[0, 0], [1, 0.3], [1, 0.3], [1.5, 0.3]], atol=1e-15)
    rng = np.random.default_rng(0)
    qs = rng.uniform(-3, 3, (20, 3))
    pts, ends = joint_positions(chain, qs), link_ends(chain, qs)
    np.testing.assert_allclose(pts[:, 2:], ends[:, 1:], atol=1e-13)  # joint 2 is revolute, the tip
    # Point 1 is the start of link 1: the end of link 0 slid by q1 along (cos phi0, sin phi0).
    slide = qs[:, 1, None] * np.stack([np.cos(qs[:, 0]), np.sin(qs[:, 0])], axis=1)
    np.testing.assert_allclose(pts[:, 1], ends[:, 0] + slide, atol=1e-13)


def test_animation_has_the_requested_frames(tmp_path):
    from PIL import Image

    sol = pm.solve("acrobot", n=8, guess="linear", max_iter=5)
    path = animate_solution(sol, tmp_path / "a.gif", frames=5, dpi=20, size=3.0)
    with Image.open(path) as im:
        assert im.n_frames == 5 and im.size == (60, 60)
    with pytest.raises(ValueError, match="frames"):
        animate_solution(sol, tmp_path / "b.gif", frames=1)
    assert os.path.getsize(path) < 100_000
