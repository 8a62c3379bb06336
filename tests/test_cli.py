"""The ``pmoc`` command line: exit codes, messages, JSON output."""

from __future__ import annotations

import io
import json
import subprocess
import sys

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs import cli

JSON_KEYS = ("problem", "method", "n", "grid", "metric", "guess", "status", "success",
             "iterations", "cost", "tf", "params", "wall_s", "eval_s")


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------------------------
# Bad input: exit 2 with a one-line message naming the value
# --------------------------------------------------------------------------------------------

def test_bad_problem_name(capsys):
    code, out, err = run(capsys, "solve", "acrobat")
    assert code == 2 and out == ""
    assert "'acrobat'" in err and "acrobot" in err
    assert err.count("\n") == 1


@pytest.mark.parametrize("n", ["abc", "0", "-3", "2.5"])
def test_bad_n(capsys, n):
    code, out, err = run(capsys, "solve", "acrobot", "-n", n)
    assert code == 2 and out == ""
    assert repr(n) in err and "-n" in err


@pytest.mark.parametrize("guess, named", [("bogus", "'bogus'"), ("random:-1", "'-1'"),
                                          ("random:x", "'x'"), ("missing.npz", "missing.npz")])
def test_bad_guess(capsys, guess, named):
    code, out, err = run(capsys, "solve", "acrobot", "--guess", guess, "--quiet")
    assert code == 2 and out == ""
    assert named in err and "random:SEED" in err
    assert err.count("\n") == 1


def test_bad_options(capsys):
    assert run(capsys, "solve", "acrobot", "--hessian", "sometimes")[0] == 2
    assert run(capsys, "solve", "acrobot", "--tol", "-1")[0] == 2
    assert run(capsys, "solve", "acrobot", "--ipopt", "novalue")[0] == 2
    assert run(capsys, "frobnicate")[0] == 2
    assert run(capsys)[0] == 2


def test_help_exits_zero(capsys):
    code, out, _ = run(capsys, "--help")
    assert code == 0 and "solve" in out and "verify" in out and "paper" in out
    code, out, _ = run(capsys, "solve", "--help")
    assert code == 0 and "--guess" in out and "--ipopt" in out


@pytest.mark.parametrize("argv", [["verify", "x.npz"], ["verify", "x.npz", "--json"]])
def test_verify_of_a_missing_file_is_bad_input(capsys, argv):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == "" and "x.npz" in err


def test_module_entry_point():
    """``python -m pmoc_rs.cli`` propagates the exit code."""
    r = subprocess.run([sys.executable, "-m", "pmoc_rs.cli", "solve", "nope"], capture_output=True, text=True)
    assert r.returncode == 2 and "'nope'" in r.stderr and r.stdout == ""


# --------------------------------------------------------------------------------------------
# Pieces that need no solver
# --------------------------------------------------------------------------------------------

def test_option_parsing():
    assert cli._key_value("max_iter=30") == ("max_iter", 30)
    assert cli._key_value("tol=1e-9") == ("tol", 1e-9)
    assert cli._key_value("mu_strategy=adaptive") == ("mu_strategy", "adaptive")
    args = cli.build_parser().parse_args(
        ["solve", "3crobot", "-n", "32", "--ipopt", "a=1", "b=x", "--ipopt", "c=2.5", "--max-iter", "7"])
    assert args.ipopt == [("a", 1), ("b", "x"), ("c", 2.5)]
    assert (args.problem, args.n, args.max_iter, args.method, args.guess) == ("3crobot", 32, 7, None, "paper")  # None: pm.solve picks (pmoc)


class _FakeTTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_lines():
    recs = [{"iter": i, "obj": 1.0 / (i + 1), "inf_pr": 1e-3, "inf_du": 2e-4} for i in range(25)]
    plain = io.StringIO()
    p = cli._Progress(plain)
    for r in recs:
        p(r)
    p.close()
    lines = plain.getvalue().splitlines()
    assert len(lines) == 3 and lines[0].startswith("iter     0") and "iter    20" in lines[2]
    assert "\r" not in plain.getvalue()
    tty = _FakeTTY()
    p = cli._Progress(tty)
    for r in recs:
        p(r)
    p.close()
    text = tty.getvalue()
    assert text.count("\r") == 25 and text.endswith("\n") and text.count("\n") == 1
    assert "obj 4.000e-02" in text  # iteration 24


# --------------------------------------------------------------------------------------------
# The solve path (needs pm.solve)
# --------------------------------------------------------------------------------------------

def test_solve_json(capsys, tmp_path):
    out_npz = tmp_path / "pend.npz"
    out_png = tmp_path / "pend.png"
    code, out, err = run(capsys, "solve", "pendulum", "-n", "16", "--guess", "linear", "--json",
                         "--quiet", "--max-iter", "200", "--out", str(out_npz), "--plot", str(out_png))
    assert code == 0, err
    assert out.count("\n") == 1
    d = json.loads(out)
    for key in JSON_KEYS:
        assert key in d, key
    assert d["problem"] == "pendulum" and d["n"] == 16 and d["guess"] == "linear" and d["success"] is True
    assert d["method"] == "pmoc" and d["grid"] == "chebyshev-lobatto" and d["metric"] == "gauss"
    assert 1.0 <= d["tf"] <= 10.0 and d["cost"] > 0 and d["params"] == {}
    sol = pm.load(out_npz)
    assert sol.cost == d["cost"] and sol.q.shape == (16, 1)
    np.testing.assert_allclose(sol.q_at(sol.tf), [np.pi], atol=1e-6)
    assert out_png.read_bytes()[:4] == b"\x89PNG"
    # warm start from the file, human summary, live progress on stderr
    code, out, err = run(capsys, "solve", "pendulum", "-n", "20", "--guess", str(out_npz))
    assert code == 0
    assert "pendulum" in out and "cost" in out
    assert "iter" in err


def test_solve_not_converged_exits_one(capsys):
    code, out, _ = run(capsys, "solve", "acrobot", "-n", "16", "--json", "--quiet", "--max-iter", "1")
    assert code == 1
    d = json.loads(out)
    assert d["success"] is False and d["iterations"] <= 1


def test_solve_bounds_everywhere_from_a_problem_file(capsys, tmp_path):
    """``--bounds everywhere`` reaches the solve (Bernstein rows, no overshoot between the nodes);
    a bad choice is exit 2."""
    chain = pm.Chain.uniform_rods([1.0], actuated=[True])
    prob = pm.Problem(name="pendulum-limited", chain=chain, q0=[0.0], v0=[0.0], qf=[np.pi], vf=[0.0],
                      tf_bounds=(0.5, 10.0), u_bounds=([-2.0], [2.0]), effort_weights=[0.0], time_weight=1.0)
    path = tmp_path / "p.toml"
    pm.problems.dump(prob, path)
    out_file = tmp_path / "s.npz"
    code, out, err = run(capsys, "solve", str(path), "--method", "ode", "-n", "12", "--segments", "6",
                         "--guess", "linear", "--bounds", "everywhere", "--refine", "--time-budget", "120",
                         "--max-rounds", "10", "--quiet", "--out", str(out_file))
    assert code == 0, out + err
    sol = pm.load(out_file)
    u = sol.u_at(np.linspace(0, sol.tf, 5001))[:, 0]
    assert np.max(np.abs(u)) <= 2.0 + 1e-9 and pm.verify(sol).certified
    code, out, err = run(capsys, "solve", str(path), "--bounds", "between")
    assert code == 2 and "between" in err
