"""Many starts, in parallel, with nothing lost: the way to certified optima of non-convex problems.

The optimum a user gets from one solve depends on where Ipopt starts, and on the paper's problems
most starts end at a worse local optimum or at one the grid does not resolve. :func:`search`
runs many starts (the ``paper`` guess, ``linear``, seeded ``random:SEED`` perturbations, for one or
more methods), solves and refines each until its certificate passes (:func:`pmoc_rs.solve` with
``refine=True``), certifies the result once more with the replay (:func:`pmoc_rs.verify`), and
ranks *certified* runs only.

Notes
-----
Runs. Run ``i`` is the ``i``-th pair of the sequence ``(guess, method)`` taken guess-major over
``guesses = [paper, linear, random:seed+1, random:seed+2, ...]`` and ``methods``; ``starts`` says
how many runs. A run is *certified* when Ipopt converged in its returned round, the certificate
passed (relative off-grid residual ``<= certify_tol``, boundary errors ``<= 1e-8``), and the
replay of its control, restarted from the trajectory on every interval of at most ``tf/16``, stays
within ``replay_tol`` (default 1e-5) of it (the whole-horizon replay is reported, not required:
:func:`_replay_ok`).
A run whose residual passes but whose replay does not is refined once more with a ten times
tighter residual target before it is judged.

Determinism. Every run is a pure function of the problem, its spec and the options, so the same
seeds give the same records and the same best on any engine and any number of workers, as long as
no run is cut by a wall-time limit (wall time is the one input that depends on the machine; runs
cut by it say so in their ``status``). Early stopping (``patience``) is decided in run order, on
the longest prefix of runs that has finished, and runs past the stopping point are dropped from the
result even if they finished: the answer does not depend on which worker was faster.

Engines. ``workers=1`` runs in this process; otherwise a local process pool (``spawn``; each
worker imports the library and builds its own Rust core); or any
:class:`concurrent.futures.Executor` (e.g. ``distributed.Client(...).get_executor()``); or a Dask
scheduler address, which is opened with ``distributed.Client(address)`` so that Dask's own
security configuration applies (``tls://`` addresses with the certificates named in the
``distributed.comm.tls`` section of Dask's config; nothing here handles credentials). Problems and
solutions travel by pickle; a worker that dies is Dask's to replace (it reruns the task).

Store. With ``store=PATH`` every finished run goes at once into an SQLite file (stdlib
``sqlite3``, WAL journal): its record and its solution ``.npz``. A search that is killed or
interrupted and started again with the same store skips every run already there (keyed by a hash
of the problem, the run's spec and the options).

Interrupts. SIGINT stops the running solves at their next Ipopt iteration (pool workers are sent
SIGINT too), keeps every finished run, and returns the result with ``stop = "interrupted"``;
interrupted runs are not stored, so a resumed search reruns them.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import math
import multiprocessing
import os
import signal
import socket
import sqlite3
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, TextIO, Tuple, Union

import numpy as np

from pmoc_rs.errors import InvalidInput
from pmoc_rs._ipopt import INTERRUPTED, interrupt_requested, job
from pmoc_rs.problem import Problem
from pmoc_rs.options import (REPLAY_TOL, RUN_BUDGET, SEARCH_DISCRETIZATION, SEARCH_REFINEMENT,
                             SEARCH_TIME_BUDGET, SOLVE_DISCRETIZATION)
from pmoc_rs.solution import Solution, load

__all__ = ["search", "SearchResult", "RunStore", "run_specs", "DEFAULT_METHODS", "DEFAULT_SOLVE",
           "default_routes", "BOUNDED_ROUTES"]

#: Methods of the default search. Measured on the acrobot (n = 24, 4 segments, refine, 40 s a
#: run, starts paper, linear, random:1..12): ``ode`` certified 12 of 14, ``pmoc`` 4 of 14 and
#: never the cheapest optimum; see docs/search.md.
DEFAULT_METHODS: Tuple[str, ...] = (SEARCH_DISCRETIZATION.method.name,)

#: Routes of the default search of a problem with finite input bounds (``routes=None``):
#: ``limits`` (the bounds removed, then tightened: :mod:`pmoc_rs.homotopy`) crossed with the
#: same starts ``direct``, ``limits`` first. Measured (docs/routes.md, "limits"): on the
#: torque-limited pendulum (|u| <= 2) every direct start from ``linear`` ends
#: ``infeasible_problem_detected`` and the limits route certifies 9.229282 in 10 s; on the
#: cart-pole with |F| <= 10 both certify, limits the cheaper optimum (62.277 against 62.797). The
#: direct runs stay because they are cheaper where they work and reach other optima; problems
#: without input bounds keep ``("direct",)``.
BOUNDED_ROUTES: Tuple[str, ...] = ("limits", "direct")

#: The solve options of every run unless the caller overrides them.
DEFAULT_SOLVE: Dict[str, Any] = {"n": SEARCH_DISCRETIZATION.n, "segments": SEARCH_DISCRETIZATION.segments,
                                 "refine": True, "certify_tol": SEARCH_REFINEMENT.tol,
                                 "max_rounds": SEARCH_REFINEMENT.max_rounds, "max_nodes": SEARCH_REFINEMENT.max_nodes,
                                 "refine_stall": SEARCH_REFINEMENT.stall}

#: Largest restarted-replay deviation of a certified run (:func:`_replay_ok`). The replay
#: integrates the true dynamics under the control, so it amplifies any residual by the motion's
#: sensitivity; restarted from the trajectory every tf/16 it measures what the residual does
#: locally. 1e-5 keeps it a real check (an unresolved optimum replays off by O(1)); pass
#: ``replay_tol=1e-6`` for the stricter reading.
DEFAULT_REPLAY_TOL = REPLAY_TOL

#: Default seconds per run (each run also gets no more than what is left of ``time_budget``).
DEFAULT_RUN_BUDGET = RUN_BUDGET
#: A run that would start with less than this much of the search's time left is skipped.
_MIN_RUN_S = 2.0
#: Leftover time shorter than this is not given to continued runs (one refinement round of a
#: 3-link swing-up at ~600 nodes takes 5-10 s here).
_MIN_CONTINUE_S = 10.0
#: Passes of continued runs over the leftover time (a pass that certifies one ends them).
_MAX_CONTINUE_PASSES = 3
#: Relative improvement of the best certified cost that counts as an improvement (patience).
_IMPROVES = 1e-9
_SCHEMA = 1


# --------------------------------------------------------------------------------------------
# Run specs
# --------------------------------------------------------------------------------------------

def run_specs(starts: int, seed: int = 0, methods: Sequence[str] = DEFAULT_METHODS,
              guesses: Optional[Sequence[str]] = None,
              routes: Sequence[str] = ("direct",), first_guess: str = "paper") -> List[Dict[str, Any]]:
    """The first ``starts`` runs, in order: ``{"index", "guess", "method", "route"}`` each
    (guess-major, then method, then route).

    ``guesses`` default: ``first_guess`` (``paper``; the search passes ``rest`` for a problem
    without a paper guess of its own, whose ``paper`` would repeat ``linear``), ``linear``, then
    ``random:seed+1``, ``random:seed+2``, ...
    """
    if isinstance(starts, bool) or not isinstance(starts, (int, np.integer)) or starts < 1:
        raise InvalidInput(f"starts must be a positive integer, got {starts!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidInput(f"seed must be a non-negative integer, got {seed!r}")
    methods = list(methods)
    if not methods:
        raise InvalidInput("methods must name at least one method")
    from pmoc_rs.homotopy import ROUTES

    routes = list(routes)
    if not routes or any(r not in ROUTES for r in routes):
        raise InvalidInput(f"routes must be among {', '.join(ROUTES)}, got {routes!r}")
    from pmoc_rs.solve import METHODS

    for m in methods:
        if m not in METHODS:
            raise InvalidInput(f"unknown method {m!r}; valid: {', '.join(METHODS)}")
    if guesses is not None:
        from pmoc_rs.problems import parse_guess_spec

        pool = [str(g) for g in guesses]
        for g in pool:
            parse_guess_spec(g)
        if len(pool) * len(methods) * len(routes) < starts:
            raise InvalidInput(f"starts = {starts} is more than the {len(pool)} guesses x {len(methods)} methods "
                               f"x {len(routes)} routes given")
    else:
        per = -(-int(starts) // (len(methods) * len(routes)))
        pool = [first_guess, "linear"] + [f"random:{int(seed) + k}" for k in range(1, max(per - 1, 0) + 1)]
    specs = []
    for g in pool:
        for m in methods:
            for r in routes:
                if len(specs) < starts:
                    specs.append({"index": len(specs), "guess": g, "method": m, "route": r})
    return specs


# --------------------------------------------------------------------------------------------
# Keys and the store
# --------------------------------------------------------------------------------------------

def _plain(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return [_plain(v) for v in x.tolist()]
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in sorted(x.items())}
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return repr(float(x))  # exact, and nan/inf-safe
    return str(x)


def problem_fingerprint(problem: Problem) -> Dict[str, Any]:
    """Everything that defines ``problem`` (:meth:`Problem.to_dict`: chain, boundary values,
    bounds, cost weights, the preset that keys its ``paper`` guess), as plain data for keys."""
    return _plain(problem.to_dict())


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


class RunStore:
    """An SQLite file of finished runs: one row per run, its record (JSON) and solution (.npz bytes).

    Every :meth:`put` commits at once (WAL journal), so a process killed mid-search loses at most
    the runs still in flight.
    """

    def __init__(self, path: Union[str, "os.PathLike[str]"]) -> None:
        self.path = os.fspath(path)
        parent = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(parent):
            raise InvalidInput(f"store {self.path!r}: directory {parent!r} does not exist")
        try:
            self._db = sqlite3.connect(self.path, timeout=30.0)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("CREATE TABLE IF NOT EXISTS runs (key TEXT PRIMARY KEY, search TEXT NOT NULL, "
                             "idx INTEGER NOT NULL, record TEXT NOT NULL, solution BLOB, created REAL NOT NULL)")
            self._db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            self._db.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (str(_SCHEMA),))
            self._db.commit()
            (schema,) = self._db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()
        except sqlite3.DatabaseError as exc:
            raise InvalidInput(f"store {self.path!r} is not a usable SQLite file: {exc}") from None
        if schema != str(_SCHEMA):
            raise InvalidInput(f"store {self.path!r} has schema {schema}, this library writes {_SCHEMA}")

    def get(self, key: str) -> Optional[Tuple[Dict[str, Any], Optional[bytes]]]:
        row = self._db.execute("SELECT record, solution FROM runs WHERE key = ?", (key,)).fetchone()
        if row is None:
            return None
        return json.loads(row[0]), (bytes(row[1]) if row[1] is not None else None)

    def put(self, key: str, search_key: str, record: Dict[str, Any], solution: Optional[bytes]) -> None:
        self._db.execute("INSERT OR REPLACE INTO runs VALUES (?, ?, ?, ?, ?, ?)",
                         (key, search_key, int(record["index"]), json.dumps(record), solution, time.time()))
        self._db.commit()

    def records(self, search_key: Optional[str] = None) -> List[Dict[str, Any]]:
        q = "SELECT record FROM runs" + (" WHERE search = ?" if search_key else "") + " ORDER BY idx"
        return [json.loads(r[0]) for r in self._db.execute(q, (search_key,) if search_key else ())]

    def close(self) -> None:
        self._db.close()


# --------------------------------------------------------------------------------------------
# One run (executed on a worker)
# --------------------------------------------------------------------------------------------

def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError, AttributeError):
        return f"{socket.gethostname()}:{os.getpid()}"


def _blank_record(spec: Dict[str, Any], **fields: Any) -> Dict[str, Any]:
    """A run's record before (or without) a result: the spec, every field empty, then ``fields``."""
    rec: Dict[str, Any] = dict(spec)
    rec.update({"status": "", "success": False, "certified": False, "cost": None, "tf": None,
                "lengths": None, "params": {}, "residual": None, "replay": None, "replay_restarted": None, "n_nodes": None,
                "segments": None, "iterations": None, "time_s": 0.0, "worker": "", "reason": ""})
    rec.update(fields)
    return rec


def run_start(problem: Problem, spec: Dict[str, Any], options: Dict[str, Any], deadline: float,
              run_budget: float, replay_tol: float,
              warm: Optional[bytes] = None) -> Tuple[Dict[str, Any], Optional[bytes]]:
    """Solve, refine and certify one start; never raises (a failure is a record that says why).

    ``deadline`` is the search's end as a ``time.time()`` stamp; the run gets
    ``min(run_budget, deadline - now)`` seconds. Returns the record and the solution's ``.npz``.
    ``warm``: the ``.npz`` of where an earlier attempt of this run stopped; the run then
    continues from it, on its own mesh, directly on the problem (the search's leftover time).
    """
    from pmoc_rs.api import solve

    t0 = time.perf_counter()
    rec = _blank_record(spec, worker=_worker_name())
    left = deadline - time.time()
    if left < _MIN_RUN_S:
        rec.update(status="skipped", reason=f"time budget: {max(left, 0):.1f} s left at start")
        return rec, None
    opts = dict(options)
    opts["time_budget"] = float(min(run_budget, left))
    if warm is not None:
        spec = dict(spec, route="direct", guess=load(warm))
        opts.update(n=spec["guess"].n, segments=_fractions(spec["guess"]))
    certify_tol = float(opts.get("certify_tol", 1e-6))
    blob = None
    try:
        run_end = time.perf_counter() + opts["time_budget"]
        with job():
            if spec.get("route", "direct") == "direct":
                sol = solve(problem, method=spec["method"], guess=spec["guess"], **opts)
            else:
                sol = _via_route(problem, spec, opts)
            cert = _certify(sol, certify_tol, replay_tol)
            replay_ok = _replay_ok(cert)
            # Resolved by the residual but the replay drifts (the replay integrates the error over
            # [0, tf/2]): refine on, warm-started on the same mesh, with a tighter residual target.
            tighter = certify_tol
            while (opts.get("refine") and sol.success and _resolved(cert) and not replay_ok
                   and tighter > certify_tol * 0.5 and run_end - time.perf_counter() > _MIN_RUN_S):
                tighter *= 0.1
                more = dict(opts, certify_tol=tighter, time_budget=run_end - time.perf_counter(), n=sol.n,
                            segments=_fractions(sol))
                nxt = solve(problem, method=spec["method"], guess=sol, **more)
                if not nxt.success or nxt.status == INTERRUPTED:
                    break
                nxt.refinement = list(sol.refinement or []) + list(nxt.refinement or [])
                nxt.guess = sol.guess
                sol = nxt
                cert = _certify(sol, certify_tol, replay_tol)
                replay_ok = _replay_ok(cert)
        rounds = sol.refinement or []
        certified = bool(sol.success and cert.certified and replay_ok)
        if not replay_ok:
            cert.reasons[:] = [r for r in cert.reasons if not r.startswith(_RESTART_REASON)]
        reason = "; ".join(cert.reasons)
        if not sol.success:
            reason = f"Ipopt: {sol.status}" + (f"; {reason}" if reason else "")
        if cert.replay and cert.replay_status != "not run" and not replay_ok:
            reason += ("; " if reason else "") + f"restarted replay {cert.replay_restarted:.2e} > {replay_tol:.0e}"
        if rounds and "stop" in rounds[-1] and not certified:
            reason += ("; " if reason else "") + str(rounds[-1]["stop"])
        rec.update(status=sol.status, success=bool(sol.success), certified=certified,
                   cost=float(sol.cost), tf=float(sol.tf), lengths=[float(x) for x in sol.chain.lengths],
                   params=dict(sol.params), residual=float(cert.residual_rel), replay=float(cert.replay_half),
                   replay_restarted=float(cert.replay_restarted),
                   n_nodes=int(sol.t.size),
                   segments=1 if sol.segment_bounds is None else int(sol.segment_bounds.size - 1),
                   iterations=int(sum(r["iterations"] for r in rounds)) if rounds else int(sol.iterations),
                   reason=reason)
        blob = sol.to_bytes()
    except ValueError as exc:  # bad options: the same for every run; reported, not raised
        rec.update(status="bad input", reason=" ".join(str(exc).split()))
    except Exception as exc:  # noqa: BLE001 - a run never takes the search down
        rec.update(status="error", reason=f"{type(exc).__name__}: {' '.join(str(exc).split())}")
    rec["time_s"] = time.perf_counter() - t0
    return _json_record(rec), blob


def _fractions(sol: Solution) -> Optional[List[float]]:
    """``sol``'s segment bounds as fractions of its ``tf`` (None for one polynomial)."""
    if sol.segment_bounds is None:
        return None
    fractions = (sol.segment_bounds / sol.tf).tolist()
    fractions[0], fractions[-1] = 0.0, 1.0
    return fractions


def _via_route(problem: Problem, spec: Dict[str, Any], opts: Dict[str, Any]) -> Solution:
    """One run along a homotopy route (:mod:`pmoc_rs.homotopy`) within the run's budget; the
    route's last certified step on the true problem, or its last step when it did not get there
    (which then fails the certificate and says so)."""
    from pmoc_rs.homotopy import route

    kw = {k: v for k, v in opts.items() if k not in ("refine", "certify_tol", "time_budget", "n", "segments")}
    res = route(problem, spec["route"], method=spec["method"], guess=spec["guess"],
                n=opts.get("n", SEARCH_DISCRETIZATION.n), segments=opts.get("segments", SEARCH_DISCRETIZATION.segments),
                certify_tol=opts.get("certify_tol", SEARCH_REFINEMENT.tol),
                time_budget=opts["time_budget"], step_budget=opts["time_budget"], **kw)
    if res.solution is None:
        raise RuntimeError(f"route {spec['route']!r} did not reach the problem: {res.stop} "
                           f"({len(res.path)} steps)")
    return res.solution


#: How the certificate words a failed restarted replay.
_RESTART_REASON = "restarted replay"


def _resolved(cert: Any) -> bool:
    """The certificate passed but for the restarted replay (residual, boundary, bounds)."""
    return all(r.startswith(_RESTART_REASON) for r in cert.reasons)


def _replay_ok(cert: Any) -> bool:
    """The replay condition of a certified run: the replay restarted from the trajectory on every
    interval of at most tf/16 (``Certificate.replay_restarted``) within ``tol``. The whole-horizon
    replay is reported, not required: near an unstable equilibrium it grows like ``e^(lambda t)``
    whatever the residual (measured: the torque-limited pendulum's certified 28 s pumping motion,
    residual 5e-7, replays 7.3e-3 off on [0, tf/2] and 12.6 on [0, tf], restarted 8.8e-8; the
    acrobot's 2.118611 optimum: 1.4e-6 on [0, tf/2], restarted 2.3e-8)."""
    return bool(math.isfinite(cert.replay_restarted)
                and not any(r.startswith(_RESTART_REASON) for r in cert.reasons))


def _certify(sol: Solution, tol: float, replay_tol: float) -> Any:
    """The certificate, with the replay only where the residual passed: replaying an unresolved
    trajectory of a 3-link chain can take DOP853 minutes and tells nothing new (its replay is
    then reported as not run, ``nan``)."""
    from pmoc_rs.verify import certificate_of, verify

    cert = certificate_of(sol, tol)
    if sol.success and cert.certified:
        cert = verify(sol, tol=tol, replay=True, replay_tol=replay_tol)
    return cert


def _json_record(rec: Dict[str, Any]) -> Dict[str, Any]:
    def fix(x: Any) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: fix(v) for k, v in x.items()}
        if isinstance(x, list):
            return [fix(v) for v in x]
        return x

    return fix(rec)


# --------------------------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------------------------

@dataclass
class SearchResult:
    """What :func:`search` found.

    Attributes
    ----------
    problem : str
    runs : list of dict
        One record per run in run order: ``index, guess, method, route, status, success,
        certified, cost, tf, lengths, params, residual, replay, n_nodes, segments, iterations,
        time_s, worker, reason`` (and ``from_store`` when it was read back from the store).
    best : Solution or None
        The cheapest certified run's solution (ties: the earlier run), or None.
    best_index : int or None
    stop : str
        Why the search ended: ``"all runs done"``, ``"time budget"``, ``"patience"``, ``"interrupted"``.
    wall_s : float
    store : str or None
    """

    problem: str
    runs: List[Dict[str, Any]]
    best: Optional[Solution]
    best_index: Optional[int]
    stop: str
    wall_s: float
    store: Optional[str] = None
    options: Dict[str, Any] = field(default_factory=dict)
    #: Runs continued with the search's leftover time (none was certified after every run had
    #: its run budget); each such record carries ``continued`` (seconds, the cost, residual and
    #: nodes it continued from, whether it gained).
    continued: List[int] = field(default_factory=list)

    @property
    def certified_runs(self) -> List[Dict[str, Any]]:
        return [r for r in self.runs if r.get("certified")]

    @property
    def interrupted(self) -> bool:
        return self.stop == "interrupted"

    def to_dict(self, runs: bool = True) -> Dict[str, Any]:
        """A JSON-able summary (``pmoc search --json``)."""
        b = self.best
        return {
            "problem": self.problem, "certified": b is not None,
            "cost": None if b is None else float(b.cost), "tf": None if b is None else float(b.tf),
            "params": {} if b is None else dict(b.params), "best_index": self.best_index,
            "best": None if self.best_index is None else self.runs_by_index()[self.best_index],
            "runs": list(self.runs) if runs else len(self.runs), "n_runs": len(self.runs),
            "certified_runs": len(self.certified_runs), "stop": self.stop, "wall_s": self.wall_s,
            "store": self.store, "continued": list(self.continued),
        }

    def runs_by_index(self) -> Dict[int, Dict[str, Any]]:
        return {int(r["index"]): r for r in self.runs}

    def table(self) -> str:
        """One line per run (run order), the best marked with ``*``."""
        def g(x: Any, fmt: str) -> str:
            width = int("".join(ch for ch in fmt.split(".")[0] if ch.isdigit()) or 0)
            return "-".rjust(width) if x is None else format(x, fmt)

        head = (f"{'run':>4} {'guess':<12} {'method':<8} {'route':<9} {'status':<28} {'cert':<4} {'cost':>12} {'tf':>8} "
                f"{'residual':>9} {'replay':>9} {'nodes':>6} {'iter':>6} {'time_s':>7}  worker")
        lines = [head, "-" * len(head)]
        for r in self.runs:
            mark = "*" if r["index"] == self.best_index else " "
            lines.append(f"{r['index']:>3}{mark} {r['guess']:<12} {r['method']:<8} {r.get('route', 'direct'):<9} "
                         f"{str(r['status'])[:28]:<28} "
                         f"{'yes' if r['certified'] else 'no':<4} {g(r['cost'], '12.7g')} {g(r['tf'], '8.4g')} "
                         f"{g(r['residual'], '9.2e')} {g(r['replay'], '9.2e')} {g(r['n_nodes'], '6d')} "
                         f"{g(r['iterations'], '6d')} {g(r['time_s'], '7.1f')}  {r['worker']}")
        best = "none certified" if self.best is None else (
            f"best certified: run {self.best_index}, cost {self.best.cost:.10g}, tf {self.best.tf:.6g}")
        if self.continued:
            by = self.runs_by_index()
            def part(i: int) -> str:
                r, c = by[i], by[i]["continued"]
                if not c.get("gained"):
                    return f"run {i} ({c['s']:.0f} s, no gain: residual stays {c['from_residual']:.2e})"
                return (f"run {i} ({c['s']:.0f} s, residual {c['from_residual']:.2e} -> {r['residual']:.2e}"
                        f"{', certified' if r['certified'] else ''})")

            parts = [part(i) for i in self.continued if i in by and by[i].get("continued")]
            lines.append("nothing was certified within the run budgets; the time left went to " + ", ".join(parts))
        lines.append(f"{len(self.certified_runs)} of {len(self.runs)} runs certified; {best}; "
                     f"stop: {self.stop}; {self.wall_s:.1f} s")
        return "\n".join(lines)

    def plot(self, path: Union[str, "os.PathLike[str]"]) -> None:
        """Cost against tf of every run (certified filled, others hollow, the best starred),
        beside the best run's trajectory and control (:func:`pmoc_rs.plotting.plot_search`)."""
        from pmoc_rs.plotting import plot_search

        plot_search(self, path)


# --------------------------------------------------------------------------------------------
# Progress
# --------------------------------------------------------------------------------------------

class _ProgressLine:
    def __init__(self, stream: Optional[TextIO], total: int) -> None:
        self.stream = stream
        self.total = total
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())

    def __call__(self, done: int, certified: int, best: Optional[float], last: Dict[str, Any]) -> None:
        if self.stream is None:
            return
        b = "none" if best is None else f"{best:.10g}"
        line = (f"search: {done}/{self.total} runs done, {certified} certified, best certified cost {b} "
                f"(last: run {last['index']} {last['guess']} {last['method']}: "
                f"{'certified' if last['certified'] else last['status'] or 'not certified'})")
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.stream is not None and self.tty:
            self.stream.write("\n")
            self.stream.flush()


# --------------------------------------------------------------------------------------------
# The search
# --------------------------------------------------------------------------------------------

def default_routes(problem: Problem) -> Tuple[str, ...]:
    """The routes of a search that names none: :data:`BOUNDED_ROUTES` for a problem with finite
    input bounds on an actuated joint, else ``("direct",)``."""
    from pmoc_rs.homotopy import has_input_bounds

    return BOUNDED_ROUTES if has_input_bounds(problem) else ("direct",)


def _resolve_problem(problem: Union[Problem, str, "os.PathLike[str]"]) -> Problem:
    from pmoc_rs import problems

    return problems.resolve(problem)


def _check_positive(name: str, value: Any, integer: bool = False) -> None:
    ok = isinstance(value, (int, np.integer)) if integer else isinstance(value, (int, float, np.number))
    if isinstance(value, bool) or not ok or not (value > 0) or not math.isfinite(float(value)):
        kind = "a positive integer" if integer else "a positive number"
        raise InvalidInput(f"{name} must be {kind}, got {value!r}")


def search(problem: Union[Problem, str, "os.PathLike[str]"], *, starts: Optional[int] = None, seed: int = 0,
           workers: Optional[int] = None, executor: Optional[cf.Executor] = None,
           scheduler: Optional[str] = None, store: Union[None, str, "os.PathLike[str]"] = None,
           time_budget: float = SEARCH_TIME_BUDGET, run_budget: float = DEFAULT_RUN_BUDGET,
           methods: Sequence[str] = DEFAULT_METHODS, guesses: Optional[Sequence[str]] = None,
           routes: Optional[Sequence[str]] = None,
           patience: Optional[int] = None, replay_tol: float = DEFAULT_REPLAY_TOL,
           progress: Optional[TextIO] = None, on_record: Optional[Callable[[Dict[str, Any]], None]] = None,
           **solve_options: Any) -> SearchResult:
    """Many starts, each solved, refined and certified; the best certified run wins.

    Parameters
    ----------
    problem : Problem, preset name, or problem file path
    starts : int, optional
        Number of runs (default 12, or every given guess x method x route when ``guesses`` are
        given); the sequence is described in the module notes.
    seed : int
        Offset of the ``random:SEED`` guesses (``random:seed+1``, ...).
    workers : int, optional
        Local processes (default: all cores; 1 runs in this process).
    executor : concurrent.futures.Executor, optional
        Where to run (e.g. ``distributed.Client(...).get_executor()``); overrides ``workers``.
    scheduler : str, optional
        A Dask scheduler address (``tcp://HOST:PORT`` or ``tls://HOST:PORT``), opened with Dask's
        own security configuration.
    store : path, optional
        SQLite file that keeps every finished run; an existing store resumes the search.
    time_budget : float
        Wall seconds for the whole search; each run gets ``min(run_budget, what is left)``.
    run_budget : float
        Wall seconds per run (its refinement's ``time_budget``).
    methods : sequence of str
        Methods to cross with the guesses (default :data:`DEFAULT_METHODS`).
    guesses : sequence of str, optional
        Explicit guess specs instead of the default sequence.
    routes : sequence of str, optional
        ``"direct"`` (solve and refine) and/or homotopy routes of :mod:`pmoc_rs.homotopy`
        (``"goal"``, ``"actuation"``, ``"limits"``...), crossed with guesses and methods. Default
        (:func:`default_routes`): ``("limits", "direct")`` for a problem with finite input
        bounds, else ``("direct",)``.
    patience : int, optional
        Stop once the best certified cost has not improved for this many runs (in run order).
    replay_tol : float
        Largest replay deviation on ``[0, tf/2]`` of a certified run.
    progress : text stream, optional
        Where the live progress line goes (``None``: nowhere).
    on_record : callable, optional
        Called in this process with each run's record as it finishes.
    **solve_options
        Passed to :func:`pmoc_rs.solve` for every run, over :data:`DEFAULT_SOLVE` (e.g. ``n``,
        ``segments``, ``grid``, ``metric``, Ipopt options).

    Returns
    -------
    SearchResult
    """
    t_start = time.perf_counter()
    prob = _resolve_problem(problem)
    routes = default_routes(prob) if routes is None else tuple(routes)
    if starts is None:  # every given guess x method x route, else 12 runs
        starts = 12 if guesses is None else max(1, len(list(guesses)) * len(list(methods)) * len(list(routes)))
    # A problem without a paper guess of its own starts from rest with tf at its upper bound
    # instead (measured: the torque-limited pendulum's unbounded optimum from rest, cost 2.9532 at
    # tf = 30 with |u| <= 0.60, against 9.2293 or 18.33 from linear at n = 16 or 24).
    from pmoc_rs.problems import has_paper_guess

    specs = run_specs(starts, seed, methods, guesses, routes, "paper" if has_paper_guess(prob) else "rest")
    for name, value in (("time_budget", time_budget), ("run_budget", run_budget), ("replay_tol", replay_tol)):
        _check_positive(name, value)
    if patience is not None:
        _check_positive("patience", patience, integer=True)
    if workers is not None:
        _check_positive("workers", workers, integer=True)
    for key in ("method", "guess", "progress", "on_round", "time_budget"):
        if key in solve_options:
            raise InvalidInput(f"solve option {key!r} is set by the search itself; "
                               f"use {'methods' if key == 'method' else 'guesses' if key == 'guess' else key}")
    if executor is not None and scheduler is not None:
        raise InvalidInput("give executor or scheduler, not both")
    options = dict(DEFAULT_SOLVE)
    options.update(solve_options)
    if not options.get("refine", True):
        options = {k: v for k, v in options.items()
                   if k not in ("certify_tol", "max_rounds", "max_nodes", "refine_stall")}
    # One cheap check of the options before any work: a bad option is bad input, not N failed runs.
    from pmoc_rs.solve import check_memory, segment_fractions

    n = options.get("n", SOLVE_DISCRETIZATION.n)
    check_memory(prob, specs[0]["method"], int(n) if isinstance(n, (int, np.integer)) else 64,
                 len(segment_fractions(options.get("segments"))) - 1)

    fp = problem_fingerprint(prob)
    search_key = _digest({"problem": fp, "options": _plain(options), "replay_tol": repr(float(replay_tol))})
    keys = [_digest({"search": search_key, "guess": s["guess"], "method": s["method"], "route": s["route"]})
            for s in specs]
    db = RunStore(store) if store is not None else None

    records: Dict[int, Dict[str, Any]] = {}
    blobs: Dict[int, Optional[bytes]] = {}
    show = _ProgressLine(progress, len(specs))
    cutoff = [len(specs)]  # runs with index >= cutoff are not part of the result (patience)
    stop = ["all runs done"]

    def best_so_far() -> Tuple[Optional[int], Optional[float]]:
        cands = [(r["cost"], i) for i, r in records.items() if i < cutoff[0] and r["certified"]]
        if not cands:
            return None, None
        c, i = min(cands)
        return i, c

    def settle_patience() -> None:
        if patience is None:
            return
        best_c, last_improve = None, None
        i = 0
        while i < cutoff[0] and i in records:
            r = records[i]
            if r["certified"] and (best_c is None or r["cost"] < best_c * (1 - _IMPROVES)):
                best_c, last_improve = r["cost"], i
            if last_improve is not None and i - last_improve >= patience:
                cutoff[0] = i + 1
                stop[0] = "patience"
                return
            i += 1

    def accept(i: int, rec: Dict[str, Any], blob: Optional[bytes], from_store: bool = False) -> None:
        if from_store:
            rec = dict(rec, from_store=True)
        records[i], blobs[i] = rec, blob
        if db is not None and not from_store and rec["status"] not in (INTERRUPTED, "skipped"):
            db.put(keys[i], search_key, rec, blob)
        settle_patience()
        if on_record is not None:
            on_record(dict(rec))
        done = [r for j, r in records.items() if j < cutoff[0]]
        show(len(done), sum(r["certified"] for r in done), best_so_far()[1], rec)

    for i in range(len(specs)):
        if db is not None:
            got = db.get(keys[i])
            if got is not None:
                accept(i, got[0], got[1], from_store=True)
    deadline = time.time() + float(time_budget) - (time.perf_counter() - t_start)
    todo = [i for i in range(len(specs)) if i not in records and i < cutoff[0]]

    own_executor: Optional[cf.Executor] = None
    client = None
    if scheduler is not None:
        try:
            from distributed import Client
        except ImportError:
            raise InvalidInput("scheduler= needs the 'distributed' package (pip install 'pmoc-rs[cluster]')") from None
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, ValueError, TimeoutError) as exc:
            raise InvalidInput(f"cannot connect to the Dask scheduler {scheduler!r}: {exc}") from None
        executor = client.get_executor()
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    inline = executor is None and (n_workers == 1 or len(todo) <= 1)

    def execute(jobs: List[Tuple[int, Optional[bytes], float]], done_fn: Callable[..., None]) -> None:
        """Runs ``(index, warm start or None, run budget)`` jobs inline or on the executor, handing
        each result to ``done_fn(i, rec, blob)``; honours patience, SIGINT and the deadline."""
        nonlocal executor, own_executor
        if inline or len(jobs) <= 1 and executor is None:
            for i, warm, budget in jobs:
                if i >= cutoff[0]:
                    break
                if interrupt_requested():
                    stop[0] = "interrupted"
                    break
                done_fn(i, *run_start(prob, specs[i], options, deadline, budget, replay_tol, warm))
            return
        if executor is None:
            own_executor = cf.ProcessPoolExecutor(max_workers=min(n_workers, len(todo) or 1),
                                                  mp_context=_pool_context(), initializer=_pool_worker_init,
                                                  initargs=(max(1, (os.cpu_count() or 1) // n_workers),))
            executor = own_executor
        futures = {executor.submit(run_start, prob, specs[i], options, deadline, budget, replay_tol, warm): i
                   for i, warm, budget in jobs}
        pending = set(futures)
        while pending:
            done, pending = cf.wait(pending, timeout=0.25, return_when=cf.FIRST_COMPLETED)
            for fut in done:
                i = futures[fut]
                try:
                    rec, blob = fut.result()
                except cf.CancelledError:
                    continue
                except Exception as exc:  # noqa: BLE001 - a lost worker, unpicklable result
                    rec = _json_record(_blank_record(specs[i], status="error", worker="?",
                                                     reason=f"{type(exc).__name__}: {exc}", time_s=None))
                    blob = None
                done_fn(i, rec, blob)
            for fut in list(pending):
                if futures[fut] >= cutoff[0] and fut.cancel():
                    pending.discard(fut)
            if interrupt_requested() and stop[0] != "interrupted":
                stop[0] = "interrupted"
                for fut in list(pending):
                    if fut.cancel():
                        pending.discard(fut)
                if own_executor is not None:
                    _interrupt_children()
            if time.time() > deadline + max(30.0, 0.1 * float(time_budget)):
                stop[0] = "time budget"
                for fut in list(pending):
                    fut.cancel()
                break

    continued: List[int] = []

    def continue_done(i: int, rec: Dict[str, Any], blob: Optional[bytes]) -> None:
        """A continued run's result replaces its record when it certified or lowered the residual."""
        old = records[i]
        gained = bool(rec["certified"]) or (rec.get("residual") is not None and old.get("residual") is not None
                                            and rec["residual"] < old["residual"])
        info = {"s": rec.get("time_s"), "from_cost": old.get("cost"), "from_residual": old.get("residual"),
                "from_nodes": old.get("n_nodes"), "gained": gained}
        if gained and blob is not None:
            rec = dict(rec, continued=info, time_s=(old.get("time_s") or 0.0) + (rec.get("time_s") or 0.0))
            accept(i, rec, blob)
        else:
            records[i] = dict(old, continued=info)
        continued.append(i)

    with job():
        try:
            execute([(i, None, run_budget) for i in todo], accept)
            # The time left after every run: when nothing is certified, it goes to the most
            # promising runs (the lowest residuals with a solution), continued from where they
            # stopped; a search that certified a run keeps its answer and returns the time.
            for _ in range(_MAX_CONTINUE_PASSES):
                left = deadline - time.time()
                if stop[0] != "all runs done" or interrupt_requested() or left < _MIN_CONTINUE_S:
                    break
                if any(r["certified"] for j, r in records.items() if j < cutoff[0]):
                    break
                cands = sorted((records[j]["residual"], j) for j in records
                               if j < cutoff[0] and blobs.get(j) is not None and records[j].get("residual") is not None
                               and records[j].get("continued", {}).get("gained", True))
                if not cands:
                    break
                width = 1 if inline else max(1, min(n_workers, len(cands)))
                picked = [j for _, j in cands[:width]]
                execute([(j, blobs[j], left / (1 if not inline else len(picked))) for j in picked], continue_done)
        finally:
            if own_executor is not None:
                own_executor.shutdown(wait=True, cancel_futures=True)
            if client is not None:
                client.close()
    if interrupt_requested() or any(r["status"] == INTERRUPTED for r in records.values()):
        stop[0] = "interrupted"
    elif stop[0] == "all runs done" and any(r["status"] == "skipped" for r in records.values()):
        stop[0] = "time budget"

    runs = [records[i] for i in sorted(records) if i < cutoff[0]]
    best_index, _ = best_so_far()
    best = None
    if best_index is not None and blobs.get(best_index) is not None:
        best = load(blobs[best_index])
        best.certified = True
    if db is not None:
        db.close()
    show.close()
    return SearchResult(problem=prob.name, runs=runs, best=best, best_index=best_index, stop=stop[0],
                        wall_s=time.perf_counter() - t_start, store=None if store is None else os.fspath(store),
                        options={k: _plain(v) for k, v in options.items()},
                        continued=sorted(set(continued)))


def _pool_context() -> Any:
    """``fork`` where it is safe (POSIX, this process has one thread): workers start in
    milliseconds and scripts need no ``if __name__ == "__main__"`` guard; otherwise ``spawn``."""
    import threading

    if "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


def _pool_worker_init(threads: int = 1) -> None:
    """Pool workers ignore SIGINT between runs (a run installs its own handler that stops Ipopt),
    so a Ctrl-C never kills a worker and breaks the pool; and share the cores: each gets
    ``PMOC_THREADS = cores // workers`` for the Rust kernels unless the environment sets it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("PMOC_THREADS", str(int(threads)))


def _interrupt_children() -> None:
    """Forward SIGINT to this process's pool workers (a terminal's Ctrl-C reaches them anyway;
    ``kill -INT`` of the parent alone does not), so their Ipopt stops at the next iteration."""
    for child in multiprocessing.active_children():
        try:
            os.kill(child.pid, signal.SIGINT)
        except (OSError, TypeError):
            pass
