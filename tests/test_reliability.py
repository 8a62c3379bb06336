"""Faults a user can cause, and what happens: a ValueError (exit 2) naming the bad value, an
interrupted Solution (exit 130), never a crash, an abort or a silent wrong answer."""

from __future__ import annotations

import io
import json
import signal
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs import cli
from pmoc_rs._ipopt import request_interrupt


@pytest.fixture(scope="module")
def small_solution():
    return pm.solve("acrobot", n=16, max_iter=5)


def _cli(*args):
    return [sys.executable, "-m", "pmoc_rs.cli", *args]


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------

def _damaged_files(tmp_path, sol):
    good = sol.to_bytes()
    files = {
        "empty": b"",
        "random": np.random.default_rng(0).bytes(300),
        "truncated": good[: len(good) // 2],
        "npy": b"\x93NUMPY" + b"\x00" * 100,
        "text": b"t,q,v,u\n1,2,3,4\n",
    }
    # A byte flipped inside the data of the q member: the CRC check catches it.
    info = zipfile.ZipFile(io.BytesIO(good)).getinfo("q.npy")
    off = info.header_offset
    start = off + 30 + int.from_bytes(good[off + 26:off + 28], "little") + int.from_bytes(good[off + 28:off + 30], "little")
    flipped = bytearray(good)
    flipped[start + info.compress_size - 5] ^= 0xFF
    files["flipped"] = bytes(flipped)
    # A valid zip of arrays that is not a solution.
    buf = io.BytesIO()
    np.savez(buf, a=np.arange(3))
    files["foreign"] = buf.getvalue()
    # An object (pickled) array.
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in np.load(io.BytesIO(good)).items()}, evil=np.array([{}], dtype=object))
    files["pickled"] = buf.getvalue()
    # Right keys, wrong shapes.
    arrays = dict(np.load(io.BytesIO(good)))
    arrays["q"] = arrays["q"][:3]
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    files["shapes"] = buf.getvalue()
    out = {}
    for name, data in files.items():
        p = tmp_path / f"{name}.npz"
        p.write_bytes(data)
        out[name] = p
    return out


def test_damaged_files_are_value_errors(tmp_path, small_solution):
    for name, path in _damaged_files(tmp_path, small_solution).items():
        with pytest.raises(ValueError) as info:
            pm.load(path)
        msg = str(info.value)
        assert str(path) in msg or "<bytes>" in msg, (name, msg)
        assert "allow_pickle" not in msg, (name, msg)  # never invite an unsafe load


def test_damaged_files_exit_2_in_verify(tmp_path, small_solution, capsys):
    for name, path in _damaged_files(tmp_path, small_solution).items():
        code = cli.main(["verify", str(path)])
        out, err = capsys.readouterr()
        assert code == 2, (name, out, err)
        assert err.count("\n") == 1 and "Traceback" not in err, (name, err)


def test_pickled_member_is_refused_not_loaded(tmp_path, small_solution):
    path = _damaged_files(tmp_path, small_solution)["pickled"]
    with pytest.raises(ValueError, match="pickled"):
        pm.load(path)


def test_bytes_round_trip(small_solution):
    back = pm.load(small_solution.to_bytes())
    assert np.array_equal(back.q, small_solution.q) and back.cost == small_solution.cost
    assert back.problem_data == small_solution.problem_data


# --------------------------------------------------------------------------------------------
# Solver options
# --------------------------------------------------------------------------------------------

def test_unknown_ipopt_option_is_bad_input():
    with pytest.raises(ValueError, match="foo_bar"):
        pm.solve("acrobot", n=16, foo_bar=3)


def test_unavailable_linear_solver_lists_the_available_ones():
    with pytest.raises(ValueError, match="ma57") as info:
        pm.solve("acrobot", n=16, linear_solver="ma57")
    assert "mumps" in str(info.value)
    # The process is fine afterwards.
    assert pm.solve("acrobot", n=16, max_iter=3).iterations == 3


def test_cli_bad_linear_solver_exits_2(capsys):
    code = cli.main(["solve", "acrobot", "-n", "16", "--quiet", "--ipopt", "linear_solver=ma57"])
    out, err = capsys.readouterr()
    assert code == 2 and "ma57" in err and "mumps" in err and "cost" not in out


# --------------------------------------------------------------------------------------------
# Memory
# --------------------------------------------------------------------------------------------

def test_huge_n_is_refused_before_allocating():
    with pytest.raises(ValueError, match=r"n = 100000 .* would fit: n <= \d+"):
        pm.solve("acrobot", n=100000)
    with pytest.raises(ValueError, match="segment"):
        pm.solve("acrobot", n=2000, segments=4000)


def test_memory_limit_names_what_fits():
    import importlib

    solve_mod = importlib.import_module("pmoc_rs.solve")
    with pytest.raises(ValueError) as info:
        pm.solve("acrobot", n=64, memory_limit=2e6)
    msg = str(info.value)
    fit = int(msg.split("n <= ")[1].split()[0])
    assert 4 <= fit < 64
    assert solve_mod.estimate_memory(pm.problems.get("acrobot"), "pmoc", fit, 1) <= 2e6


def test_cli_huge_n_exits_2_without_abort():
    r = subprocess.run(_cli("solve", "acrobot", "-n", "100000", "--quiet"), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2, r.stderr
    assert "would fit" in r.stderr and "memory allocation" not in r.stderr


# --------------------------------------------------------------------------------------------
# Interrupts
# --------------------------------------------------------------------------------------------

def test_request_interrupt_stops_at_the_next_iteration():
    seen = []

    def progress(rec):
        seen.append(rec["iter"])
        if rec["iter"] == 3:
            request_interrupt()

    sol = pm.solve("3crobot", n=32, guess="linear", progress=progress)
    assert sol.status == "interrupted" and not sol.success
    assert max(seen) == 3 and sol.iterations == 4  # the next iteration is the last
    assert np.all(np.isfinite(sol.q))
    # The next solve is not affected by the old interrupt.
    assert pm.solve("acrobot", n=16, max_iter=4).status == "maximum_iterations_exceeded"


def test_interrupt_stops_refinement_and_keeps_the_rounds():
    rounds = []

    def on_round(r):
        rounds.append(r)
        request_interrupt()

    sol = pm.solve("acrobot", n=16, segments=2, refine=True, time_budget=60, on_round=on_round)
    assert len(rounds) == 1 and sol.refinement[-1]["stop"] == "interrupted"
    assert sol.status == "interrupted" and not sol.success


def test_sigint_to_a_real_solve(tmp_path):
    out = tmp_path / "int.npz"
    proc = subprocess.Popen(_cli("solve", "3crobot", "-n", "64", "--guess", "linear", "--out", str(out),
                                 "--max-iter", "100000", "--json"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # Wait until Ipopt is iterating (progress lines on stderr), then Ctrl-C.
    t0 = time.time()
    line = ""
    while "iter" not in line and time.time() - t0 < 60:
        line = proc.stderr.readline()
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    stdout, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130
    d = json.loads(stdout)
    assert d["status"] == "interrupted" and d["success"] is False
    back = pm.load(out)
    assert back.status == "interrupted" and not back.success
    assert time.time() - t0 < 60


# --------------------------------------------------------------------------------------------
# Failures that say why
# --------------------------------------------------------------------------------------------

def test_failed_solve_summary_names_the_reason(capsys):
    code = cli.main(["solve", "acrobot", "-n", "16", "--max-iter", "3", "--quiet"])
    out, _ = capsys.readouterr()
    assert code == 1
    assert "why" in out and "--max-iter" in out


def test_refine_summary_has_totals_and_round_lines(capsys):
    code = cli.main(["solve", "acrobot", "-n", "16", "--segments", "2", "--refine", "--max-rounds", "1",
                     "--time-budget", "60"])
    out, err = capsys.readouterr()
    assert "in all" in out and "for the whole job" in out
    assert err.count("round 0:") == 1 and "round 1:" in err
    if code == 1:
        assert "why" in out


def test_rust_refuses_allocations_it_cannot_make():
    """Sizes that come from users are checked by a fallible reservation in Rust before any
    dense matrix is built: a ValueError, never an abort (which would kill the interpreter)."""
    from pmoc_rs import _core
    from pmoc_rs.solve import NlpSpec

    g = pm.Grid(200000)
    with pytest.raises(ValueError, match="differentiation matrix of n = 200000"):
        g.differentiation_matrix()
    with pytest.raises(ValueError, match="metric of n = 200000"):
        g.metric("gauss")
    p = pm.problems.get("acrobot")
    with pytest.raises(ValueError, match="NLP of n = 200000"):
        _core.NlpCore(NlpSpec(p.chain._core, (), "pmoc", "gauss", "chebyshev-lobatto", 200000, (0, 0), (0, 0),
                              (3.14, 0), (0, 0), True, 1.0))
