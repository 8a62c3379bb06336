"""pm.search / pmoc search: run order, determinism across engines, the store, budgets, Dask.

The engines compared here run the same pure function per start, so their records must agree
exactly (costs bitwise) apart from where and how long each run took.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs import cli
from pmoc_rs.search import RunStore, run_specs

VOLATILE = ("time_s", "worker", "from_store")


def comparable(runs):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in runs]


# --------------------------------------------------------------------------------------------
# Run specs and bad input
# --------------------------------------------------------------------------------------------

def test_run_specs_order():
    specs = run_specs(5, seed=10, methods=("ode", "pmoc"))
    assert [(s["guess"], s["method"]) for s in specs] == [
        ("paper", "ode"), ("paper", "pmoc"), ("linear", "ode"), ("linear", "pmoc"), ("random:11", "ode")]
    assert [s["index"] for s in specs] == list(range(5))
    assert [s["guess"] for s in run_specs(4)] == ["paper", "linear", "random:1", "random:2"]


@pytest.mark.parametrize("kwargs, word", [
    ({"starts": 0}, "starts"), ({"starts": 2.5}, "starts"), ({"seed": -1}, "seed"),
    ({"methods": ("rk4",)}, "rk4"), ({"methods": ()}, "methods"), ({"guesses": ["paper", "nope"]}, "nope"),
    ({"guesses": ["paper"], "starts": 2}, "starts"),
])
def test_run_specs_bad_input(kwargs, word):
    args = {"starts": 3, **kwargs}
    with pytest.raises(ValueError, match=word):
        run_specs(args.pop("starts"), **args)


@pytest.mark.parametrize("kwargs, word", [
    ({"time_budget": 0}, "time_budget"), ({"time_budget": float("nan")}, "time_budget"),
    ({"workers": 0}, "workers"), ({"patience": 0}, "patience"), ({"method": "ode"}, "methods"),
    ({"guess": "paper"}, "guesses"), ({"n": 10 ** 6}, "would fit"),
])
def test_search_bad_input(kwargs, word):
    with pytest.raises(ValueError, match=word):
        pm.search("pendulum", **{"starts": 2, "workers": 1, **kwargs})


def test_bad_store(tmp_path):
    bad = tmp_path / "junk.sqlite"
    bad.write_bytes(os.urandom(4096))
    with pytest.raises(ValueError, match="junk.sqlite"):
        pm.search("pendulum", starts=1, workers=1, store=bad)
    with pytest.raises(ValueError, match="does not exist"):
        pm.search("pendulum", starts=1, workers=1, store=tmp_path / "no" / "such.sqlite")


# --------------------------------------------------------------------------------------------
# Results, ranking, determinism
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def pendulum_serial():
    return pm.search("pendulum", starts=6, workers=1, time_budget=300)


def test_result_is_ranked_among_certified(pendulum_serial):
    r = pendulum_serial
    assert len(r.runs) == 6 and r.stop == "all runs done"
    cert = [x for x in r.runs if x["certified"]]
    assert cert, r.table()
    best = min(cert, key=lambda x: (x["cost"], x["index"]))
    assert r.best_index == best["index"] and r.best.cost == best["cost"]
    # The best is a real, certified solution: the certificate agrees when run again here.
    c = pm.verify(r.best)
    assert c.certified and c.residual_rel <= 1e-6 and r.best.certified
    for x in cert:
        assert x["success"] and x["residual"] <= 1e-6 and x["replay"] <= 1e-5
    text = r.table()
    assert f"{len(cert)} of 6 runs certified" in text and "*" in text


def test_pool_equals_serial(pendulum_serial):
    pooled = pm.search("pendulum", starts=6, workers=2, time_budget=300)
    assert comparable(pooled.runs) == comparable(pendulum_serial.runs)
    assert pooled.best_index == pendulum_serial.best_index
    assert np.array_equal(pooled.best.q, pendulum_serial.best.q)
    assert len({r["worker"] for r in pooled.runs}) >= 1


def test_patience_is_decided_in_run_order(pendulum_serial):
    # Every pendulum start reaches the same optimum: after the first certified run nothing
    # improves, so patience 2 keeps runs 0..2 whatever the engine.
    first = min(r["index"] for r in pendulum_serial.runs if r["certified"])
    for workers in (1, 2):
        r = pm.search("pendulum", starts=6, workers=workers, patience=2, time_budget=300)
        assert r.stop == "patience"
        assert [x["index"] for x in r.runs] == list(range(first + 3))
        assert comparable(r.runs) == comparable(pendulum_serial.runs[:first + 3])


def test_time_budget_skips_what_does_not_fit():
    r = pm.search("pendulum", starts=3, workers=1, time_budget=1.0)
    assert r.stop == "time budget"
    assert any(x["status"] == "skipped" for x in r.runs)


def test_plot_and_json(pendulum_serial, tmp_path):
    path = tmp_path / "search.png"
    pendulum_serial.plot(path)
    assert path.stat().st_size > 10_000
    d = json.loads(json.dumps(pendulum_serial.to_dict()))
    for key in ("problem", "certified", "cost", "tf", "params", "runs", "certified_runs", "wall_s"):
        assert key in d
    assert d["certified"] is True and len(d["runs"]) == 6


def test_a_failing_run_does_not_take_the_search_down():
    # max_iter=1: no run converges; every record says so, nothing is certified, nothing raises.
    r = pm.search("pendulum", starts=2, workers=1, max_iter=1, refine=False)
    assert r.best is None and r.certified_runs == []
    assert all(x["status"] == "maximum_iterations_exceeded" and "Ipopt" in x["reason"] for x in r.runs)


@pytest.mark.slow
def test_acrobot_finds_the_cheapest_known_optimum():
    # random:4 reaches 1.658479 (docs/theory.md's cheapest certified acrobot optimum).
    r = pm.search("acrobot", guesses=["random:2", "random:4"], starts=2, workers=2, time_budget=300)
    assert r.best is not None, r.table()
    assert abs(r.best.cost - 1.658479) < 1e-5 and r.best.tf == pytest.approx(10.0)
    c = pm.verify(r.best)
    assert c.certified and c.replay_half < 1e-5 and c.boundary_error < 1e-8


# --------------------------------------------------------------------------------------------
# The store: nothing lost, resume skips what is done
# --------------------------------------------------------------------------------------------

def test_store_resumes(tmp_path, pendulum_serial):
    store = tmp_path / "runs.sqlite"
    first = pm.search("pendulum", starts=3, workers=1, store=store)
    assert comparable(first.runs) == comparable(pendulum_serial.runs[:3])
    seen = []
    second = pm.search("pendulum", starts=6, workers=1, store=store, on_record=seen.append)
    assert [r.get("from_store", False) for r in second.runs] == [True] * 3 + [False] * 3
    assert comparable(second.runs) == comparable(pendulum_serial.runs)
    assert second.best.cost == pendulum_serial.best.cost
    with sqlite3.connect(store) as db:
        (count,) = db.execute("SELECT COUNT(*) FROM runs").fetchone()
        blobs = [row[0] for row in db.execute("SELECT solution FROM runs")]
    assert count == 6 and all(pm.load(bytes(b)).t.size > 0 for b in blobs)
    assert len(seen) == 6
    assert len(RunStore(store).records()) == 6
    # Other options are another search: nothing is reused.
    other = pm.search("pendulum", starts=2, workers=1, store=store, n=20)
    assert not any(r.get("from_store") for r in other.runs)


def _cli(*args):
    return [sys.executable, "-m", "pmoc_rs.cli", *args]


def _rows(path):
    try:
        with sqlite3.connect(path, timeout=1) as db:
            return db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
    except sqlite3.Error:
        return 0


@pytest.mark.slow
def test_killed_search_resumes_from_the_store(tmp_path):
    store = tmp_path / "killed.sqlite"
    proc = subprocess.Popen(_cli("search", "pendulum", "--starts", "40", "--workers", "1", "--store",
                                 str(store), "--quiet"), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while _rows(store) < 2 and time.time() - t0 < 120 and proc.poll() is None:
        time.sleep(0.05)
    proc.kill()  # SIGKILL: no cleanup at all
    proc.wait()
    kept = _rows(store)
    assert 2 <= kept < 40
    resumed = pm.search("pendulum", starts=40, workers=1, store=store)
    fresh = pm.search("pendulum", starts=40, workers=2)
    assert sum(bool(r.get("from_store")) for r in resumed.runs) == kept
    assert comparable(resumed.runs) == comparable(fresh.runs)


def test_sigint_stops_the_search_and_keeps_finished_runs(tmp_path):
    store = tmp_path / "int.sqlite"
    proc = subprocess.Popen(_cli("search", "acrobot", "--starts", "6", "--workers", "2", "--store", str(store),
                                 "--json", "--quiet"), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while _rows(store) < 1 and time.time() - t0 < 120 and proc.poll() is None:
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    d = json.loads(out)
    assert d["stop"] == "interrupted"
    finished = [r for r in d["runs"] if r["status"] not in ("interrupted",)]
    assert len(finished) >= 1 and _rows(store) == len([r for r in finished if r["status"] != "skipped"])
    assert time.time() - t0 < 100


# --------------------------------------------------------------------------------------------
# The command line
# --------------------------------------------------------------------------------------------

def test_cli_search_json(capsys, tmp_path, pendulum_serial):
    out_file = tmp_path / "best.npz"
    code = cli.main(["search", "pendulum", "--starts", "6", "--workers", "1", "--no-store", "--json", "--quiet",
                     "--out", str(out_file)])
    out, err = capsys.readouterr()
    assert code == 0 and err == ""
    d = json.loads(out)
    assert d["certified"] and d["cost"] == pendulum_serial.best.cost and d["certified_runs"] >= 1
    assert pm.load(out_file).cost == d["cost"]


@pytest.mark.parametrize("argv, word", [
    (["search", "acrobat"], "acrobat"), (["search", "pendulum", "--starts", "0"], "--starts"),
    (["search", "pendulum", "--methods", "rk4"], "rk4"), (["search", "pendulum", "--seed", "-2"], "--seed"),
    (["search", "pendulum", "--time-budget", "-1"], "--time-budget"),
    (["search", "pendulum", "--store", "/no/such/dir/x.sqlite"], "does not exist"),
])
def test_cli_search_bad_input(capsys, argv, word):
    code = cli.main(argv + ["--quiet"])
    out, err = capsys.readouterr()
    assert code == 2 and word in err


def test_cli_search_none_certified_exits_1(capsys):
    code = cli.main(["search", "pendulum", "--starts", "1", "--workers", "1", "--no-store", "--quiet",
                     "--ipopt", "max_iter=1"])
    out, _ = capsys.readouterr()
    assert code == 1 and "certified  NO" in out


# --------------------------------------------------------------------------------------------
# Dask distributed: a real LocalCluster with worker processes
# --------------------------------------------------------------------------------------------

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as c:
        yield c


@pytest.mark.cluster
def test_dask_executor_equals_serial(cluster, pendulum_serial):
    with distributed.Client(cluster) as client:
        r = pm.search("pendulum", starts=6, executor=client.get_executor())
    assert comparable(r.runs) == comparable(pendulum_serial.runs)
    assert all(x["worker"].startswith(("tcp://", "inproc://")) for x in r.runs)


@pytest.mark.cluster
def test_dask_scheduler_address(cluster, pendulum_serial):
    r = pm.search("pendulum", starts=6, scheduler=cluster.scheduler_address)
    assert comparable(r.runs) == comparable(pendulum_serial.runs)


@pytest.mark.cluster
def test_dask_bad_scheduler(monkeypatch):
    import importlib

    search_pkg = importlib.import_module("pmoc_rs.search")  # the package (pm.search is the function)
    monkeypatch.setattr(search_pkg, "DASK_CONNECT_TIMEOUT", 2.0)  # the default 20 s, shortened
    with pytest.raises(ValueError, match="tcp://127.0.0.1:9"):
        pm.search("pendulum", starts=1, scheduler="tcp://127.0.0.1:9")


@pytest.mark.cluster
@pytest.mark.slow  # a reference search and a killed worker: ~45 s
def test_dask_worker_killed_mid_search(cluster):
    """One worker is killed (SIGKILL) while runs are in flight: Dask reruns its task elsewhere
    (its nanny restarts the worker) and the result equals the local pool's."""
    guesses = ["random:2", "random:4", "random:7", "random:8"]
    reference = pm.search("acrobot", guesses=guesses, starts=4, workers=2, time_budget=600)
    killed = []
    with distributed.Client(cluster) as client:
        pids = client.run(os.getpid)

        def kill_one(record):
            if not killed:
                victim = sorted(pids.items())[0][1]
                os.kill(victim, signal.SIGKILL)
                killed.append(victim)

        r = pm.search("acrobot", guesses=guesses, starts=4, executor=client.get_executor(), time_budget=600,
                      on_record=kill_one)
    assert killed
    assert comparable(r.runs) == comparable(reference.runs)
    assert r.best.cost == reference.best.cost


def test_the_time_left_goes_to_the_most_promising_runs():
    """Every run cut by a 2 s run budget, nothing certified: the search gives the time left to the
    run with the lowest residual, continued from where it stopped, and it certifies the cheapest
    known acrobot optimum; the record and the table say so."""
    # One start: which of several starts has the lowest residual after 2 s depends on the load.
    r = pm.search("acrobot", guesses=["random:4"], workers=1, time_budget=90, run_budget=2.0)
    assert r.continued == [0], r.table()
    rec = r.runs_by_index()[0]
    info = rec["continued"]
    assert info["gained"] and info["from_residual"] > 1e-6 and rec["residual"] < 1e-6
    assert rec["certified"] and abs(rec["cost"] - 1.658478849) < 1e-6 and r.best_index == 0, r.table()
    assert rec["time_s"] > info["s"]  # the first attempt's time and the continuation's
    assert "the time left went to run 0" in r.table()
    assert r.to_dict()["continued"] == [0]


def test_a_certified_search_returns_the_time_left(pendulum_serial):
    assert pendulum_serial.best is not None and pendulum_serial.continued == []
    assert all("continued" not in rec for rec in pendulum_serial.runs)
