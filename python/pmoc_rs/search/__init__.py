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
import dataclasses
import math
import os
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, TextIO, Tuple, Union

import numpy as np

from pmoc_rs.errors import InvalidInput
from pmoc_rs._ipopt import INTERRUPTED, interrupt_requested, job
from pmoc_rs.problem import Problem
from pmoc_rs.options import SEARCH_TIME_BUDGET, SOLVE_DISCRETIZATION, Budget, Clock, search_discretization
from pmoc_rs.solution import Solution, load

from pmoc_rs.search.engine import Engine, FuturesEngine, InlineEngine
from pmoc_rs.search.result import SearchResult, _ProgressLine
from pmoc_rs.records import Run
from pmoc_rs.search.run import _blank_record, _json_record, run_start
from pmoc_rs.search.specs import (_IMPROVES, _MAX_CONTINUE_PASSES, _MIN_CONTINUE_S, BOUNDED_ROUTES, DEFAULT_METHODS,
                                  DEFAULT_REPLAY_TOL, DEFAULT_RUN_BUDGET, DEFAULT_SOLVE, run_specs)
from pmoc_rs.search.store import RunStore, _digest, _plain, problem_fingerprint

__all__ = ["search", "SearchResult", "RunStore", "run_specs", "DEFAULT_METHODS", "DEFAULT_SOLVE",
           "default_routes", "BOUNDED_ROUTES"]

# --------------------------------------------------------------------------------------------
# The search
# --------------------------------------------------------------------------------------------

def default_routes(problem: Problem) -> Tuple[str, ...]:
    """The routes of a search that names none: :data:`BOUNDED_ROUTES` for a problem with finite
    input bounds on an actuated joint whose forces all carry an effort weight, else
    ``("direct",)`` (a minimum-time problem's bounded forces without effort weight: the ``limits``
    route's relaxed problem would have no optimum)."""
    from pmoc_rs.homotopy import has_input_bounds, unpenalized_bounded_inputs

    if has_input_bounds(problem) and not unpenalized_bounded_inputs(problem):
        return BOUNDED_ROUTES
    return ("direct",)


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
           time_budget: Union[float, Budget] = SEARCH_TIME_BUDGET, run_budget: float = DEFAULT_RUN_BUDGET,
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
    time_budget : float or pmoc_rs.options.Budget
        Wall seconds for the whole search; each run gets ``min(run_budget, what is left)``. A
        :class:`~pmoc_rs.options.Budget` gives both (its ``run`` replaces ``run_budget``).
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
        ``segments``, ``grid``, ``metric``, Ipopt options); for a problem with finite input
        bounds ``n`` and ``segments`` default to :data:`~pmoc_rs.options.SEARCH_BOUNDED_DISCRETIZATION`
        (16 x 8) instead (None: the default).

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
    loose_budget = () if isinstance(time_budget, Budget) else (("time_budget", time_budget), ("run_budget", run_budget))
    for name, value in (*loose_budget, ("replay_tol", replay_tol)):
        _check_positive(name, value)
    the_budget = time_budget if isinstance(time_budget, Budget) else Budget(total=time_budget, run=run_budget)
    time_budget, run_budget = the_budget.total, the_budget.run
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
    # more, shorter segments where forces saturate (options.SEARCH_BOUNDED_DISCRETIZATION)
    mesh = search_discretization(prob)
    options = {**DEFAULT_SOLVE, "n": mesh.n, "segments": mesh.segments}
    options.update({k: v for k, v in solve_options.items() if not (k in ("n", "segments") and v is None)})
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
    run = _Search(prob=prob, specs=specs, options=options, keys=keys, search_key=search_key,
                  db=RunStore(store) if store is not None else None, budget=the_budget, t_start=t_start,
                  replay_tol=float(replay_tol), patience=patience, on_record=on_record,
                  show=_ProgressLine(progress, len(specs)))
    try:
        run.execute_all(_engines(workers, executor, scheduler, len(run.todo())))
    finally:
        run.close()
    return SearchResult(problem=prob.name, runs=run.runs(), best=run.best(), best_index=run.best_so_far()[0],
                        stop=run.stop, wall_s=time.perf_counter() - t_start,
                        store=None if store is None else os.fspath(store),
                        options={k: _plain(v) for k, v in options.items()}, continued=sorted(set(run.continued)))


#: Seconds to wait for a Dask scheduler before the address counts as bad input.
DASK_CONNECT_TIMEOUT = 20.0


def _engines(workers: Optional[int], executor: Optional[cf.Executor], scheduler: Optional[str],
             n_todo: int) -> Tuple[Engine, Engine]:
    """``(engine for many jobs, engine for one)``: this process when there is one worker (or one
    run), else the executor given, a Dask scheduler's, or a local process pool made on first use;
    a single job without an executor given runs in this process."""
    client = None
    if scheduler is not None:
        try:
            from distributed import Client
        except ImportError:
            raise InvalidInput("scheduler= needs the 'distributed' package (pip install 'pmoc-rs[cluster]')") from None
        try:
            client = Client(scheduler, timeout=f"{DASK_CONNECT_TIMEOUT:g}s")
        except (OSError, ValueError, TimeoutError) as exc:
            raise InvalidInput(f"cannot connect to the Dask scheduler {scheduler!r}: {exc}") from None
        executor = client.get_executor()
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    inline = InlineEngine()
    if executor is None and (n_workers == 1 or n_todo <= 1):
        return inline, inline
    many = FuturesEngine(executor, n_workers, client)
    return many, (many if executor is not None else inline)


class _Search:
    """One search's state while its runs execute: the records and solutions by run index, the
    patience cutoff, why it stopped; the engine calls back into it (:class:`engine.Controller`)."""

    def __init__(self, *, prob: Problem, specs: List[Dict[str, Any]], options: Dict[str, Any], keys: List[str],
                 search_key: str, db: Optional[RunStore], budget: Budget, t_start: float, replay_tol: float,
                 patience: Optional[int], on_record: Optional[Callable[[Dict[str, Any]], None]],
                 show: _ProgressLine) -> None:
        self.prob, self.specs, self.options, self.keys, self.search_key = prob, specs, options, keys, search_key
        self.db, self.run_budget, self.replay_tol = db, budget.run, replay_tol
        self.patience, self.on_record, self.show = patience, on_record, show
        self.records: Dict[int, Run] = {}
        self.blobs: Dict[int, Optional[bytes]] = {}
        self.cutoff = len(specs)  # runs with index >= cutoff are not part of the result (patience)
        self.stop = "all runs done"
        self.continued: List[int] = []
        self.engines: Tuple[Engine, ...] = ()
        if db is not None:
            for i in range(len(specs)):
                got = db.get(keys[i])
                if got is not None:
                    self.accept(i, got[0], got[1], from_store=True)
        # The search's clock: its budget less what the set-up and the store took.
        self.clock = Clock(deadline=time.time() + budget.total - (time.perf_counter() - t_start), total=budget.total)

    # The engine's controller -------------------------------------------------------------
    def interrupted(self) -> bool:
        return interrupt_requested()

    def overdue(self) -> bool:
        return self.clock.left() < -max(30.0, 0.1 * self.clock.total)

    def failed(self, i: int, exc: BaseException) -> Tuple[Run, Optional[bytes]]:
        return _json_record(_blank_record(self.specs[i], status="error", worker="?",
                                          reason=f"{type(exc).__name__}: {exc}", time_s=None)), None

    # Records -------------------------------------------------------------------------------
    def todo(self) -> List[int]:
        return [i for i in range(len(self.specs)) if i not in self.records and i < self.cutoff]

    def kept(self) -> List[Run]:
        return [r for j, r in self.records.items() if j < self.cutoff]

    def best_so_far(self) -> Tuple[Optional[int], Optional[float]]:
        cands = [(r.cost, i) for i, r in self.records.items() if i < self.cutoff and r.certified]
        if not cands:
            return None, None
        c, i = min(cands)
        return i, c

    def settle_patience(self) -> None:
        if self.patience is None:
            return
        best_c, last_improve = None, None
        i = 0
        while i < self.cutoff and i in self.records:
            r = self.records[i]
            if r.certified and (best_c is None or r.cost < best_c * (1 - _IMPROVES)):
                best_c, last_improve = r.cost, i
            if last_improve is not None and i - last_improve >= self.patience:
                self.cutoff = i + 1
                self.stop = "patience"
                return
            i += 1

    def accept(self, i: int, rec: Run, blob: Optional[bytes], from_store: bool = False) -> None:
        if from_store:
            rec = rec.with_(from_store=True)
        self.records[i], self.blobs[i] = rec, blob
        if self.db is not None and not from_store and rec.status not in (INTERRUPTED, "skipped"):
            self.db.put(self.keys[i], self.search_key, rec, blob)
        self.settle_patience()
        if self.on_record is not None:
            self.on_record(rec.to_dict())
        done = self.kept()
        self.show(len(done), sum(r.certified for r in done), self.best_so_far()[1], rec)

    def continue_done(self, i: int, rec: Run, blob: Optional[bytes]) -> None:
        """A continued run's result replaces its record when it certified or lowered the residual."""
        old = self.records[i]
        gained = bool(rec.certified) or (rec.residual is not None and old.residual is not None
                                         and rec.residual < old.residual)
        info = {"s": rec.time_s, "from_cost": old.cost, "from_residual": old.residual,
                "from_nodes": old.n_nodes, "gained": gained}
        if gained and blob is not None:
            self.accept(i, rec.with_(continued=info, time_s=(old.time_s or 0.0) + (rec.time_s or 0.0)), blob)
        else:
            self.records[i] = old.with_(continued=info)
        self.continued.append(i)

    # Execution -----------------------------------------------------------------------------
    def _jobs(self, picked: Sequence[Tuple[int, Optional[bytes], float]]) -> List[Any]:
        return [(i, run_start, (self.prob, self.specs[i], self.options, self.clock, budget, self.replay_tol, warm))
                for i, warm, budget in picked]

    def execute_all(self, engines: Tuple[Engine, Engine]) -> None:
        """Every run not in the store, then -- when none is certified -- the time left to the most
        promising runs (the lowest residuals with a solution), continued from where they stopped;
        a search that certified a run keeps its answer and returns the time."""
        self.engines = engines
        many, one = engines
        with job():
            todo = self.todo()
            (many if len(todo) > 1 else one).run(self._jobs([(i, None, self.run_budget) for i in todo]),
                                                 self.accept, self)
            for _ in range(_MAX_CONTINUE_PASSES):
                left = self.clock.left()
                if self.stop != "all runs done" or interrupt_requested() or left < _MIN_CONTINUE_S:
                    break
                if any(r.certified for r in self.kept()):
                    break
                cands = sorted((r.residual, j) for j, r in self.records.items()
                               if j < self.cutoff and self.blobs.get(j) is not None and r.residual is not None
                               and (r.continued or {}).get("gained", True))
                if not cands:
                    break
                inline = isinstance(many, InlineEngine)
                width = 1 if inline else max(1, min(getattr(many, "workers", 1), len(cands)))
                picked = [j for _, j in cands[:width]]
                jobs = self._jobs([(j, self.blobs[j], left / (1 if not inline else len(picked))) for j in picked])
                (many if len(jobs) > 1 else one).run(jobs, self.continue_done, self)
        if interrupt_requested() or any(r.status == INTERRUPTED for r in self.records.values()):
            self.stop = "interrupted"
        elif self.stop == "all runs done" and any(r.status == "skipped" for r in self.records.values()):
            self.stop = "time budget"

    def runs(self) -> List[Run]:
        return [self.records[i] for i in sorted(self.records) if i < self.cutoff]

    def best(self) -> Optional[Solution]:
        i, _ = self.best_so_far()
        if i is None or self.blobs.get(i) is None:
            return None
        return dataclasses.replace(load(self.blobs[i]), certified=True)

    def close(self) -> None:
        for e in {id(e): e for e in self.engines}.values():
            e.close()
        if self.db is not None:
            self.db.close()
        self.show.close()
