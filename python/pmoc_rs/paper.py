"""Reproducing the paper's comparison honestly: every method, certified (``pmoc paper``).

:func:`run_paper` solves the paper's three problems (``acrobot``, ``3crobot``, ``3crobot-l``; this
library's pinned reading of them, ``docs/problems.md``) with every transcription at ``n = 64`` on the
default grid, from the ``paper`` guesses and from seeded random multi-starts, certifies every
solution with :func:`pmoc_rs.verify`, refines until certified within a time budget, and writes

``results.md``
    The tables (the paper's SNOPT numbers beside ours, labelled as such), the refinement, what
    differs from the paper and why that is likely, the budgets and the run times.
``results.json``
    Every run with all its fields and its certificate.
``fig-PROBLEM.png``, ``anim-PROBLEM.gif``, ``best-PROBLEM.npz``
    Per problem: the paper-style figure (control on top, trajectory below) of the best run, an
    animation of it, and its solution file (``pmoc verify`` reads it).

Honesty rules (``docs/theory.md`` §7)
------------------------------
Optimizers exploit discretization error on exactly these problems, so a cost is a result only
together with its certificate. Here a run is a *certified result* when Ipopt converged
(``success``) **and** :func:`~pmoc_rs.verify` passed (relative off-grid dynamics residual
``<= certify_tol`` and boundary errors ``<= 1e-8``). Best and median costs are taken over
certified results only; uncertified costs are shown, marked as such, never ranked with them.
Nothing here is tuned to match the paper: the guesses are the library's ``paper`` and
``random:SEED`` guesses, the problems its presets.

Budgets
-------
Each Ipopt solve gets ``max_iter`` and a wall-time cap (``max_wall_time``; a run that hits it
reports ``maximum_walltime_exceeded``, one that hits ``max_iter`` reports
``maximum_iterations_exceeded``, both with ``success = False``). Multi-starts and refinement each
have a phase budget; runs that do not start because a budget ran out are recorded with status
``"skipped: ..."``. A run that raises records ``"error: ..."`` and the others continue. The
DOP853 replay in the certificate is expensive on wild trajectories, so it is run for the
``paper``-guess runs that converged, the best run of each multi-start set, the refined end points
and the figure runs; elsewhere ``replay_half`` is ``None`` (the certificate does not need it).
"""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Dict, List, Optional, Sequence, TextIO, Tuple

import numpy as np

__all__ = ["run_paper", "PaperConfig", "PAPER_SNOPT", "CONFIGS", "PAPER_PROBLEMS"]

#: The paper's problems, in its order.
PAPER_PROBLEMS: Tuple[str, ...] = ("acrobot", "3crobot", "3crobot-l")

#: (key, method, metric, label) of every transcription compared; galerkin is our extra row.
CONFIGS: Tuple[Tuple[str, str, str, str], ...] = (
    ("pmoc-gauss", "pmoc", "gauss", "PMOC (metric gauss)"),
    ("pmoc-lobatto", "pmoc", "lobatto", "PMOC (metric lobatto)"),
    ("pmoc-quadrature", "pmoc", "quadrature", "PMOC (metric quadrature)"),
    ("dae", "dae", "gauss", "DAE-EL"),
    ("ode", "ode", "gauss", "ODE-EL"),
    ("galerkin", "galerkin", "gauss", "Galerkin (ours, extra; not in the paper)"),
)

#: What the paper reports (SNOPT, N = 64, "major iterations"; docs/problems.md), by problem and method.
PAPER_SNOPT: Dict[str, Dict[str, str]] = {
    "acrobot": {"pmoc": "218 it., cost 0.63", "dae": "no feasible solution", "ode": "688 it., cost 0.80"},
    "3crobot": {"pmoc": "498 it., cost 0.61", "dae": "singular basis", "ode": "> 1758 it., not converged"},
    "3crobot-l": {"pmoc": "358 it., cost 0.31, (l2, l3) ~ (0.3, 0.7)", "dae": "singular basis",
                  "ode": "> 1758 it., not converged"},
}


@dataclass(frozen=True)
class PaperConfig:
    """What :func:`run_paper` runs, and its budgets (defaults: the full run)."""

    problems: Tuple[str, ...] = PAPER_PROBLEMS
    configs: Tuple[str, ...] = tuple(c[0] for c in CONFIGS)
    n: int = 64
    seeds: Tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 8)
    max_iter: int = 1000
    max_wall_time: float = 45.0
    multistart_max_iter: int = 1000
    multistart_max_wall_time: float = 12.0
    multistart_budget_s: float = 720.0
    refine_ns: Tuple[int, ...] = (96, 128, 192, 256)
    refine_chain_budget_s: float = 60.0
    refine_budget_s: float = 600.0
    certify_tol: float = 1e-6
    n_check: int = 2000
    gif_frames: int = 60
    gif_dpi: int = 80
    gif: bool = True
    name: str = "full"
    #: The certified column: ``pm.search`` per problem over these methods (``search_starts = 0``: none).
    search_methods: Tuple[str, ...] = ("ode", "pmoc")
    search_starts: int = 16
    search_budget_s: float = 900.0
    search_run_budget_s: float = 60.0

    @classmethod
    def quick(cls) -> "PaperConfig":
        """A reduced run for CI: all three problems at ``n = 16``, three methods, one random start,
        short budgets, a tiny GIF."""
        return cls(configs=("pmoc-gauss", "dae", "ode"), n=16, seeds=(1,), max_iter=60, max_wall_time=5.0,
                   multistart_max_iter=60, multistart_max_wall_time=5.0, multistart_budget_s=20.0,
                   refine_ns=(24,), refine_chain_budget_s=3.0, refine_budget_s=7.0, n_check=400,
                   gif_frames=6, gif_dpi=30, name="quick", search_methods=("ode",), search_starts=1,
                   search_budget_s=20.0, search_run_budget_s=8.0)


_CONFIG = {c[0]: c for c in CONFIGS}


# --------------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------------

def _num(x: Any) -> Any:
    """JSON-able copy: numpy scalars to Python, non-finite floats to None."""
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _num(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_num(v) for v in x]
    if isinstance(x, np.ndarray):
        return _num(x.tolist())
    if x is None or isinstance(x, str):
        return x
    return str(x)


def _g(x: Optional[float], fmt: str = ".4g") -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _e(x: Optional[float]) -> str:
    return _g(x, ".1e")


def _clock(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    return f"{m}m{s:02d}s"


class _Log:
    def __init__(self, stream: Optional[TextIO]) -> None:
        self.stream, self.t0 = stream, time.perf_counter()

    def __call__(self, msg: str) -> None:
        if self.stream is not None:
            self.stream.write(f"[{_clock(time.perf_counter() - self.t0)}] {msg}\n")
            self.stream.flush()


# --------------------------------------------------------------------------------------------
# One run
# --------------------------------------------------------------------------------------------

def _certify(sol, cfg: PaperConfig, replay: bool) -> Dict[str, Any]:
    from pmoc_rs.verify import verify

    cert = verify(sol, n_check=cfg.n_check, tol=cfg.certify_tol, replay=replay)
    return _num(cert.to_dict())


def _record(problem: str, key: str, guess: str, n: int, phase: str) -> Dict[str, Any]:
    _, method, metric, label = _CONFIG[key]
    return {"problem": problem, "config": key, "label": label, "method": method,
            "metric": metric if method == "pmoc" else "-", "guess": guess, "n": n, "phase": phase,
            "status": "not run", "success": False, "iterations": None, "cost": None, "tf": None,
            "params": {}, "wall_s": None, "certificate": None, "certified": False,
            "certified_result": False, "error": None}


def _fill(rec: Dict[str, Any], sol, cert: Optional[Dict[str, Any]]) -> None:
    rec.update(status=sol.status, success=bool(sol.success), iterations=int(sol.iterations),
               cost=_num(sol.cost), tf=_num(sol.tf), params=_num(dict(sol.params)))
    if cert is not None:
        rec["certificate"] = cert
        rec["certified"] = bool(cert["certified"])
        rec["certified_result"] = bool(sol.success and cert["certified"])


def _run(problem: str, key: str, guess: Any, guess_name: str, n: int, cfg: PaperConfig, max_iter: int,
         wall: float, phase: str, log: _Log) -> Tuple[Dict[str, Any], Any]:
    """Solve and certify one case; exceptions become an ``"error: ..."`` status."""
    from pmoc_rs.api import solve

    _, method, metric, _ = _CONFIG[key]
    rec = _record(problem, key, guess_name, n, phase)
    sol = None
    t0 = time.perf_counter()
    try:
        sol = solve(problem, method=method, n=n, metric=metric, guess=guess, max_iter=int(max_iter),
                       max_wall_time=float(max(wall, 0.5)))
        rec["wall_s"] = time.perf_counter() - t0
        _fill(rec, sol, _certify(sol, cfg, replay=False))
    except Exception as exc:  # independent runs: record and continue
        rec["wall_s"] = time.perf_counter() - t0
        rec["status"] = f"error: {type(exc).__name__}: {' '.join(str(exc).split())[:300]}"
        rec["error"] = rec["status"]
        sol = None if rec["cost"] is None else sol
    cert = rec["certificate"] or {}
    log(f"{phase:<10} {problem:<10} {key:<16} {guess_name:<9} n={n:<4} {rec['status'][:40]:<28} "
        f"it={rec['iterations']} cost={_g(rec['cost'])} tf={_g(rec['tf'])} res={_e(cert.get('residual_rel'))} "
        f"{'CERTIFIED' if rec['certified_result'] else 'uncertified'} ({rec['wall_s']:.1f} s)")
    return rec, sol


def _add_replay(rec: Dict[str, Any], sol, cfg: PaperConfig) -> None:
    """Recompute the certificate with the DOP853 replay (adds ``replay_half`` etc.)."""
    if sol is None or (rec["certificate"] or {}).get("replay"):
        return
    t0 = time.perf_counter()
    try:
        cert = _certify(sol, cfg, replay=True)
    except Exception as exc:
        rec["replay_error"] = f"{type(exc).__name__}: {exc}"
        return
    rec["certificate"] = cert
    rec["certified"] = bool(cert["certified"])
    rec["certified_result"] = bool(rec["success"] and cert["certified"])
    rec["replay_s"] = time.perf_counter() - t0


# --------------------------------------------------------------------------------------------
# Refinement until certified
# --------------------------------------------------------------------------------------------

def _refine_lead(problem: str, key: str, start, cfg: PaperConfig, deadline: float, log: _Log
                 ) -> Tuple[Dict[str, Any], Any]:
    """``pm.solve(..., refine=True, certify_tol=...)`` (the library's refinement), warm-started."""
    from pmoc_rs.api import solve

    _, method, metric, _ = _CONFIG[key]
    left = float(max(1.0, deadline - time.perf_counter()))
    kw: Dict[str, Any] = {"refine": True, "max_iter": cfg.max_iter, "certify_tol": cfg.certify_tol,
                          "time_budget": left, "max_wall_time": float(min(cfg.max_wall_time, left))}
    t0 = time.perf_counter()
    sol = solve(problem, method=method, n=start.n, metric=metric, guess=start, **kw)
    rounds = _num(list(getattr(sol, "refinement", []) or []))
    cert = _certify(sol, cfg, replay=False)
    stops = [r.get("stop") for r in rounds if isinstance(r, dict) and r.get("stop")]
    final = {"n": int(sol.n), "n_nodes": int(sol.t.size),
             "segments": 1 if sol.segment_bounds is None else int(sol.segment_bounds.size - 1),
             "status": sol.status, "success": bool(sol.success), "iterations": int(sol.iterations),
             "cost": _num(sol.cost), "tf": _num(sol.tf), "params": _num(dict(sol.params)),
             "residual_rel": cert["residual_rel"], "boundary_error": cert["boundary_error"],
             "certified": bool(cert["certified"]), "library_certified": _num(getattr(sol, "certified", None)),
             "wall_s": time.perf_counter() - t0}
    ok = bool(sol.success and cert["certified"])
    log(f"refine     {problem:<10} {key:<16} {len(rounds)} rounds -> {_resolution(final)} {sol.status[:28]:<28} "
        f"cost={_g(sol.cost)} res={_e(cert['residual_rel'])} {'CERTIFIED' if ok else 'uncertified'} "
        f"({final['wall_s']:.1f} s)")
    return {"engine": "pm.solve(refine=True)", "rounds": rounds, "final": final, "certificate": cert,
            "stop": "certified" if ok else (stops[-1] if stops else None)}, sol


def _resolution(d: Dict[str, Any]) -> str:
    """``"n = 64"`` or ``"4 x 64 = 256 nodes"`` for a round or final record."""
    k = int(d.get("segments") or 1)
    return f"n = {d.get('n')}" if k == 1 else f"{k} x {d.get('n')} = {d.get('n_nodes')} nodes"


def _residual(rec: Dict[str, Any]) -> float:
    r = (rec.get("certificate") or {}).get("residual_rel")
    return math.inf if r is None else float(r)


def _cost(rec: Dict[str, Any]) -> float:
    return math.inf if rec.get("cost") is None else float(rec["cost"])


# --------------------------------------------------------------------------------------------
# The runner
# --------------------------------------------------------------------------------------------

def run_paper(out_dir: str, quick: bool = False, *, config: Optional[PaperConfig] = None,
              log: Optional[TextIO] = sys.stderr) -> Dict[str, Any]:
    """Run the paper's comparison and write ``results.md``, ``results.json``, figures and GIFs.

    Parameters
    ----------
    out_dir : str
        Output directory (created if needed).
    quick : bool
        The reduced CI run (:meth:`PaperConfig.quick`) instead of the full one.
    config : PaperConfig, optional
        Overrides ``quick`` with an explicit configuration.
    log : text stream, optional
        One progress line per run (``None``: silent).

    Returns
    -------
    dict
        The content of ``results.json`` (``"runs"``, ``"refinement"``, ``"best"``, ``"meta"``).
    """
    from pmoc_rs import _core, problems
    from pmoc_rs.search import search

    cfg = config if config is not None else (PaperConfig.quick() if quick else PaperConfig())
    for key in cfg.configs:
        if key not in _CONFIG:
            raise ValueError(f"unknown configuration {key!r}; valid: {', '.join(_CONFIG)}")
    for p in cfg.problems:
        problems.get(p)  # ValueError on an unknown name, before any work
    os.makedirs(out_dir, exist_ok=True)
    say = _Log(log)
    t_start = time.perf_counter()
    runs: List[Dict[str, Any]] = []
    sols: Dict[int, Any] = {}  # index in runs -> Solution (kept in memory for replays, figures)
    phase_s: Dict[str, float] = {}

    def keep(rec: Dict[str, Any], sol: Any) -> None:
        runs.append(rec)
        if sol is not None:
            sols[len(runs) - 1] = sol

    # 1. The paper guesses.
    t0 = time.perf_counter()
    say(f"pmoc paper ({cfg.name}): {len(cfg.problems)} problems x {len(cfg.configs)} methods, n = {cfg.n}")
    for p in cfg.problems:
        for key in cfg.configs:
            keep(*_run(p, key, "paper", "paper", cfg.n, cfg, cfg.max_iter, cfg.max_wall_time, "paper", say))
    phase_s["paper guesses"] = time.perf_counter() - t0

    # 2. Multi-starts (seed-major, so a budget cut leaves every case with the same seeds).
    t0 = time.perf_counter()
    deadline = t0 + cfg.multistart_budget_s
    for seed in cfg.seeds:
        for p in cfg.problems:
            for key in cfg.configs:
                g = f"random:{seed}"
                if time.perf_counter() > deadline:
                    rec = _record(p, key, g, cfg.n, "multistart")
                    rec["status"] = f"skipped: multi-start budget of {cfg.multistart_budget_s:.0f} s exhausted"
                    keep(rec, None)
                    continue
                keep(*_run(p, key, g, g, cfg.n, cfg, cfg.multistart_max_iter, cfg.multistart_max_wall_time,
                           "multistart", say))
    phase_s["multi-starts"] = time.perf_counter() - t0

    # 3. Refinement until certified, per (problem, method).
    t0 = time.perf_counter()
    refinement: List[Dict[str, Any]] = []
    refined_sols: Dict[Tuple[str, str], Any] = {}
    phase_deadline = t0 + cfg.refine_budget_s
    for p in cfg.problems:
        for key in cfg.configs:
            idx = [i for i, r in enumerate(runs) if r["problem"] == p and r["config"] == key]
            entry: Dict[str, Any] = {"problem": p, "config": key, "label": _CONFIG[key][3], "start": None,
                                     "engine": None, "rounds": [], "final": None, "certificate": None,
                                     "certified_cost": None, "certified_n": None, "certified_from": None,
                                     "note": "", "wall_s": 0.0}
            certified = [i for i in idx if runs[i]["certified_result"]]
            if certified:
                i = min(certified, key=lambda j: _cost(runs[j]))
                entry.update(certified_cost=runs[i]["cost"], certified_n=f"n = {runs[i]['n']}",
                             certified_from=f"{runs[i]['guess']} at n = {runs[i]['n']} (no refinement needed)",
                             note="certified without refinement")
                refinement.append(entry)
                continue
            converged = [i for i in idx if runs[i]["success"] and i in sols]
            if not converged:
                entry["note"] = f"no converged n = {cfg.n} run to refine"
                refinement.append(entry)
                continue
            i = min(converged, key=lambda j: (_residual(runs[j]), _cost(runs[j])))
            entry["start"] = {"run": i, "guess": runs[i]["guess"], "n": runs[i]["n"], "cost": runs[i]["cost"],
                              "residual_rel": _residual(runs[i])}
            now = time.perf_counter()
            if now > phase_deadline - 1.0:
                entry["note"] = f"skipped: refinement budget of {cfg.refine_budget_s:.0f} s exhausted"
                refinement.append(entry)
                continue
            chain_deadline = min(now + cfg.refine_chain_budget_s, phase_deadline)
            try:
                res, sol = _refine_lead(p, key, sols[i], cfg, chain_deadline, say)
                entry.update(res)
                if sol is not None:
                    refined_sols[(p, key)] = sol
                fin = entry.get("final") or {}
                if fin.get("certified") and fin.get("success"):
                    entry.update(certified_cost=fin["cost"], certified_n=_resolution(fin),
                                 certified_from=f"{runs[i]['guess']}, refined to {_resolution(fin)}",
                                 note="certified after refinement")
                else:
                    stop = entry.get("stop") or "budget or round limit reached"
                    entry["note"] = (f"not certified within the budget ({stop}); final residual "
                                     f"{_e(fin.get('residual_rel'))} at {_resolution(fin)}" if fin else
                                     f"not certified: no refinement round converged ({stop})")
            except Exception as exc:
                entry["note"] = f"error: {type(exc).__name__}: {' '.join(str(exc).split())[:300]}"
            entry["wall_s"] = time.perf_counter() - now
            refinement.append(entry)
    phase_s["refinement"] = time.perf_counter() - t0

    # 4. Replays where they inform: converged paper-guess runs, best of each multi-start set.
    t0 = time.perf_counter()
    for i, r in enumerate(runs):
        if r["phase"] == "paper" and r["success"]:
            _add_replay(r, sols.get(i), cfg)
    for p in cfg.problems:
        for key in cfg.configs:
            ms = [i for i, r in enumerate(runs) if r["problem"] == p and r["config"] == key
                  and r["phase"] == "multistart" and i in sols]
            cert = [i for i in ms if runs[i]["certified_result"]]
            if cert:  # the best certified multi-start (uncertified replays are slow and uninformative)
                pick = min(cert, key=lambda j: _cost(runs[j]))
                _add_replay(runs[pick], sols[pick], cfg)
    for entry in refinement:
        sol = refined_sols.get((entry["problem"], entry["config"]))
        if sol is not None:
            try:
                entry["certificate"] = _certify(sol, cfg, replay=True)
            except Exception as exc:
                entry["replay_error"] = f"{type(exc).__name__}: {exc}"
    phase_s["replays"] = time.perf_counter() - t0

    # 5. The certified column: a search per problem (pm.search: starts x methods, each refined
    #    and certified with the replay; ranked among certified runs only).
    t0 = time.perf_counter()
    searches: Dict[str, Any] = {}
    for p in cfg.problems if cfg.search_starts > 0 else ():
        res = search(p, starts=cfg.search_starts, methods=cfg.search_methods,
                        time_budget=cfg.search_budget_s, run_budget=cfg.search_run_budget_s)
        searches[p] = res.to_dict()
        say(f"search     {p:<10} {len(res.certified_runs)} of {len(res.runs)} runs certified; best "
            + ("none" if res.best is None else f"{res.best.cost:.10g} ({res.best.method})") + f"; {res.wall_s:.0f} s")
        if res.best is not None:
            res.best.save(os.path.join(out_dir, f"search-best-{p}.npz"))
    phase_s["search"] = time.perf_counter() - t0

    # 6. Best run per problem, figures, animations, solution files.
    t0 = time.perf_counter()
    best = _figures(out_dir, cfg, runs, sols, refinement, refined_sols, say)
    phase_s["figures and GIFs"] = time.perf_counter() - t0

    total = time.perf_counter() - t_start
    meta = {"config": _num(asdict(cfg)), "lead_refine": True, "phase_s": _num(phase_s), "total_s": total,
            "version": _core.__version__, "python": platform.python_version(), "machine": platform.machine(),
            "cpus": os.cpu_count(), "started": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(time.time() - total)),
            "command": "pmoc paper" + (" --quick" if cfg.name == "quick" else "") + f" --out {out_dir}"}
    result = {"meta": meta, "runs": _num(runs), "refinement": _num(refinement), "best": _num(best),
              "paper_snopt": PAPER_SNOPT, "search": _num(searches)}
    with open(os.path.join(out_dir, "results.json"), "w") as fh:
        json.dump(result, fh, indent=1)
    with open(os.path.join(out_dir, "results.md"), "w") as fh:
        fh.write(render_markdown(result))
    say(f"done in {_clock(total)}: {os.path.join(out_dir, 'results.md')}")
    return result


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------

def _candidates(p: str, runs, sols, refinement, refined_sols, keys: Sequence[str]):
    """(record-like dict, Solution, where) for every kept solution of problem ``p``."""
    out = []
    for i, r in enumerate(runs):
        if r["problem"] == p and r["config"] in keys and i in sols:
            out.append((r, sols[i], f"{r['guess']} at n = {r['n']}"))
    for e in refinement:
        sol = refined_sols.get((e["problem"], e["config"]))
        if e["problem"] == p and e["config"] in keys and sol is not None and e.get("final"):
            fin, cert = e["final"], e.get("certificate") or {}
            rec = {"config": e["config"], "label": e["label"], "success": fin["success"], "cost": fin["cost"],
                   "certificate": cert, "certified_result": bool(fin["success"] and cert.get("certified")),
                   "n": fin["n"]}
            out.append((rec, sol, f"refined from {e['start']['guess']} to {_resolution(fin)}"))
    return out


def _pick(cands):
    """Best certified result by cost; else the converged run with the smallest residual."""
    cert = [c for c in cands if c[0]["certified_result"]]
    if cert:
        return min(cert, key=lambda c: _cost(c[0])), True
    conv = [c for c in cands if c[0]["success"]] or cands
    if not conv:
        return None, False
    return min(conv, key=lambda c: (_residual(c[0]), _cost(c[0]))), False


def _heading(rec, sol, where: str, certified: bool) -> str:
    cert = rec.get("certificate") or {}
    tag = "CERTIFIED" if certified else f"UNCERTIFIED (off-grid residual {_e(cert.get('residual_rel'))})"
    params = ", ".join(f"{k} = {v:.3f}" for k, v in sol.params.items())
    return (f"{rec['label']}, {where}\ncost {sol.cost:.4g}, tf {sol.tf:.4g}" + (f", {params}" if params else "")
            + f"\n{tag}")


def _figures(out_dir: str, cfg: PaperConfig, runs, sols, refinement, refined_sols, say: _Log) -> Dict[str, Any]:
    from pmoc_rs.plotting import plot_paper_figure

    best: Dict[str, Any] = {}
    for p in cfg.problems:
        cands = _candidates(p, runs, sols, refinement, refined_sols, cfg.configs)
        chosen, certified = _pick(cands)
        if chosen is None:
            best[p] = {"note": "no solution to show (every run raised)"}
            continue
        rec, sol, where = chosen
        if not (rec.get("certificate") or {}).get("replay"):
            _add_replay(rec, sol, cfg) if "phase" in rec else None
        columns = [(sol, _heading(rec, sol, where, certified))]
        if p == "acrobot" and "ode" in cfg.configs and rec["config"] != "ode":  # the paper's fig. 2: PMOC | ODE-EL
            ode, ode_cert = _pick(_candidates(p, runs, sols, refinement, refined_sols, ("ode",)))
            if ode is not None:
                columns.append((ode[1], _heading(ode[0], ode[1], ode[2], ode_cert)))
        fig = os.path.join(out_dir, f"fig-{p}.png")
        entry = {"config": rec["config"], "label": rec["label"], "from": where, "certified": certified,
                 "converged": bool(rec["success"]),
                 "cost": _num(sol.cost), "tf": _num(sol.tf), "params": _num(dict(sol.params)), "n": sol.n,
                 "residual_rel": _num((rec.get("certificate") or {}).get("residual_rel")),
                 "figure": os.path.basename(fig), "columns": [c[1].split("\n")[0] for c in columns]}
        try:
            plot_paper_figure(columns, fig, title=f"{p} (this library's pinned model; Ipopt, not SNOPT)")
        except Exception as exc:
            entry["figure_error"] = f"{type(exc).__name__}: {exc}"
        npz = os.path.join(out_dir, f"best-{p}.npz")
        sol.save(npz)
        entry["solution"] = os.path.basename(npz)
        if cfg.gif:
            from pmoc_rs.animate import animate_solution

            gif = os.path.join(out_dir, f"anim-{p}.gif")
            try:
                animate_solution(sol, gif, frames=cfg.gif_frames, dpi=cfg.gif_dpi,
                                 title=f"{p}: {rec['label'].split(' (')[0]}, cost {sol.cost:.3g}, "
                                       f"tf {sol.tf:.3g}\n{'certified' if certified else 'UNCERTIFIED'}")
                entry["gif"] = os.path.basename(gif)
                entry["gif_bytes"] = os.path.getsize(gif)
            except Exception as exc:
                entry["gif_error"] = f"{type(exc).__name__}: {exc}"
        best[p] = entry
        say(f"figure     {p}: {rec['label']} ({where}), {'certified' if certified else 'UNCERTIFIED'}")
    return best


# --------------------------------------------------------------------------------------------
# results.md
# --------------------------------------------------------------------------------------------

def _paper_cell(problem: str, method: str) -> str:
    if method == "galerkin":
        return "— (not in the paper)"
    return PAPER_SNOPT.get(problem, {}).get(method, "—")


def _status_cell(r: Dict[str, Any]) -> str:
    s = r["status"]
    return s if r["success"] or s.startswith(("error", "skipped")) else f"{s} (not converged)"


def _lengths(params: Dict[str, Any]) -> str:
    if not params:
        return "—"
    return "(" + ", ".join(_g(v, ".3f") for v in params.values()) + ")"


def _yes(r: Dict[str, Any]) -> str:
    if r.get("certificate") is None:
        return "—"
    if r["certified_result"]:
        return "**yes**"
    if r["certified"]:
        return "no (certificate passes, Ipopt did not converge)"
    return "no"


def _table_paper(result: Dict[str, Any], p: str) -> List[str]:
    rows = [r for r in result["runs"] if r["problem"] == p and r["phase"] == "paper"]
    design = p == "3crobot-l"
    head = ["method", "status", "Ipopt it.", "cost", "tf"] + (["(l2, l3)"] if design else []) + \
        ["wall s", "off-grid residual (rel)", "replay dev. [0, tf/2]", "boundary err.", "certified",
         "paper (SNOPT, N = 64)"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        c = r["certificate"] or {}
        rep = _e(c.get("replay_half")) if c.get("replay") else "not run"
        cells = [r["label"], _status_cell(r), _g(r["iterations"], "d") if r["iterations"] is not None else "—",
                 _g(r["cost"]), _g(r["tf"])] + ([_lengths(r["params"])] if design else []) + \
            [_g(r["wall_s"], ".1f"), _e(c.get("residual_rel")), rep, _e(c.get("boundary_error")), _yes(r),
             _paper_cell(p, r["method"])]
        out.append("| " + " | ".join(cells) + " |")
    return out


def _median(xs: List[float]) -> Optional[float]:
    return statistics.median(xs) if xs else None


def _table_multistart(result: Dict[str, Any], p: str) -> List[str]:
    design = p == "3crobot-l"
    head = ["method", "runs", "converged", "certified", "best certified cost (seed, tf" +
            (", lengths" if design else "") + ")", "median certified cost",
            "best uncertified cost (seed, residual)", "median uncertified cost", "median wall s"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    keys = [k for k in result["meta"]["config"]["configs"]]
    for key in keys:
        rows = [r for r in result["runs"] if r["problem"] == p and r["config"] == key and r["phase"] == "multistart"]
        if not rows:
            continue
        ran = [r for r in rows if not r["status"].startswith("skipped")]
        conv = [r for r in ran if r["success"]]
        cert = [r for r in ran if r["certified_result"]]
        unc = [r for r in conv if not r["certified_result"] and r["cost"] is not None]
        if cert:
            b = min(cert, key=_cost)
            best_c = f"{_g(b['cost'])} ({b['guess']}, tf {_g(b['tf'])}" + (f", {_lengths(b['params'])}" if design else "") + ")"
        else:
            best_c = "none certified"
        if unc:
            b = min(unc, key=_cost)
            best_u = f"{_g(b['cost'])} UNCERTIFIED ({b['guess']}, res {_e(_residual(b))})"
        else:
            best_u = "—"
        walls = [r["wall_s"] for r in ran if r["wall_s"] is not None]
        label = rows[0]["label"]
        out.append("| " + " | ".join([
            label, f"{len(ran)}" + (f" (+{len(rows) - len(ran)} skipped)" if len(ran) < len(rows) else ""),
            f"{len(conv)}/{len(ran)}", f"{len(cert)}/{len(ran)}", best_c,
            _g(_median([r["cost"] for r in cert])) if cert else "—", best_u,
            (_g(_median([r["cost"] for r in unc])) + " UNCERTIFIED") if unc else "—",
            _g(_median(walls), ".1f")]) + " |")
    return out


def _table_refine(result: Dict[str, Any], p: str) -> List[str]:
    head = ["method", "certified (refined)", "tf", "replay dev. [0, tf/2]", "refined from",
            "rounds (resolution: status, cost, residual)", "time s"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for e in result["refinement"]:
        if e["problem"] != p:
            continue
        if e["certified_cost"] is not None:
            cell = f"**{_g(e['certified_cost'])}** at {e['certified_n']}"
        else:
            cell = "not certified: " + (e["note"] or "—")
        st = e.get("start")
        start = f"{st['guess']} (n = {st['n']}, cost {_g(st['cost'])}, res {_e(st['residual_rel'])})" if st else (
            e.get("certified_from") or "—")
        rounds = []
        for rd in e.get("rounds") or []:
            if isinstance(rd, dict) and "n" in rd:
                ok = "certified" if rd.get("success") and rd.get("certified") else (
                    "converged" if rd.get("success") else str(rd.get("status", "?")))
                res = _resolution(rd) if rd.get("n_nodes") else f"n = {rd['n']}"
                rounds.append(f"{res}: {ok}, {_g(rd.get('cost'))}, {_e(rd.get('residual_rel'))}")
            else:
                rounds.append(str(rd)[:80])
        fin, cert = e.get("final") or {}, e.get("certificate") or {}
        rep = _e(cert.get("replay_half")) if cert.get("replay") else "—"
        out.append("| " + " | ".join([e["label"], cell, _g(fin.get("tf")), rep, start, "; ".join(rounds) or "—",
                                       _g(e.get("wall_s"), ".1f")]) + " |")
    return out


def headline_table(result: Dict[str, Any]) -> List[str]:
    """One row per problem and method: the paper's number, ours from the paper guess, the
    multi-start best certified cost and the certified (refined) cost."""
    head = ["problem", "method", "paper (SNOPT)", "ours from paper guess (Ipopt)", "multi-start best certified",
            "certified (refined)", "certified (pmoc search)"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in result["meta"]["config"]["problems"]:
        for key in result["meta"]["config"]["configs"]:
            pr = [r for r in result["runs"] if r["problem"] == p and r["config"] == key and r["phase"] == "paper"]
            if not pr:
                continue
            r = pr[0]
            ours = (f"{'converged' if r['success'] else r['status']}, {r['iterations']} it., cost {_g(r['cost'])}"
                    f"{', ' + _lengths(r['params']) if r['params'] else ''}, "
                    f"{'certified' if r['certified_result'] else 'UNCERTIFIED'}"
                    if r["iterations"] is not None else r["status"])
            ms = [x for x in result["runs"] if x["problem"] == p and x["config"] == key and x["phase"] == "multistart"
                  and x["certified_result"]]
            ms_cell = _g(min(_cost(x) for x in ms)) if ms else "none certified"
            ref = [e for e in result["refinement"] if e["problem"] == p and e["config"] == key]
            ref_cell = "—"
            if ref:
                e = ref[0]
                ref_cell = (f"{_g(e['certified_cost'])} at {e['certified_n']}" if e["certified_cost"] is not None
                            else "not certified within budget")
            out.append("| " + " | ".join([p, r["label"], _paper_cell(p, r["method"]), ours, ms_cell, ref_cell,
                                          _search_cell(result, p, key)]) + " |")
    return out


def _search_section(result: Dict[str, Any]) -> List[str]:
    """The certified column's source: one search per problem (pm.search), its runs summarized."""
    cfg = result["meta"]["config"]
    if not result.get("search"):
        return []
    L = ["## Certified (pmoc search)", "",
         f"Per problem, `pm.search` with {cfg['search_starts']} runs over the guesses `paper`, `linear`, "
         f"`random:1...` crossed with the methods {', '.join(cfg['search_methods'])} (n = 24 per segment, 4 "
         f"segments to start, `refine=True`, {cfg['search_run_budget_s']:.0f} s per run, "
         f"{cfg['search_budget_s']:.0f} s per search); a run is certified when Ipopt converged, the "
         "certificate passed and the replay stays within 1e-5 on [0, tf/2]. Ranked among certified runs only.",
         "", "| problem | runs | certified | best certified | from | tf | nodes | stop |", "|---|---|---|---|---|---|---|---|"]
    for p, s in result["search"].items():
        b = s.get("best")
        L.append(f"| {p} | {s['n_runs']} | {s['certified_runs']} | "
                 + (f"{_g(s['cost'], '.10g')} | {b['guess']} ({b['method']}) | {_g(s['tf'])} | {b['n_nodes']}"
                    if b else "none | — | — | —") + f" | {s['stop']} |")
    return L


def _search_cell(result: Dict[str, Any], p: str, key: str) -> str:
    """The best certified cost of the search runs of this method (pmoc searches use metric gauss)."""
    s = (result.get("search") or {}).get(p)
    method, metric = _CONFIG[key][1], _CONFIG[key][2]
    if s is None or method not in result["meta"]["config"].get("search_methods", ()) or (
            method == "pmoc" and metric != "gauss"):
        return "not searched"
    runs = [r for r in s["runs"] if r["method"] == method]
    cert = [r for r in runs if r["certified"]]
    if not cert:
        return f"none of {len(runs)} runs certified"
    b = min(cert, key=lambda r: (r["cost"], r["index"]))
    return f"{_g(b['cost'], '.7g')} ({len(cert)} of {len(runs)} runs certified; best from {b['guess']})"


def _differences(result: Dict[str, Any]) -> List[str]:
    """Factual statements, generated from the runs, of where ours differ from the paper."""
    runs = [r for r in result["runs"] if r["phase"] == "paper"]
    lines = []

    def find(p: str, key: str) -> Optional[Dict[str, Any]]:
        for r in runs:
            if r["problem"] == p and r["config"] == key:
                return r
        return None

    for p in result["meta"]["config"]["problems"]:
        facts = []
        for key in result["meta"]["config"]["configs"]:
            r = find(p, key)
            if r is None or key == "galerkin":
                continue
            paper = _paper_cell(p, r["method"])
            c = r["certificate"] or {}
            what = (f"{'converged' if r['success'] else 'did not converge (' + r['status'] + ')'}"
                    + (f" in {r['iterations']} iterations, cost {_g(r['cost'])}, tf {_g(r['tf'])}"
                       if r["iterations"] is not None else "")
                    + (f", lengths {_lengths(r['params'])}" if r["params"] else "")
                    + (f", {'certified' if r['certified_result'] else 'not certified (off-grid residual ' + _e(c.get('residual_rel')) + ')'}"
                       if c else ""))
            facts.append(f"{r['label']}: paper {paper}; ours {what}.")
        lines.append(f"- **{p}**: " + " ".join(facts))
    n_all = len([r for r in result["runs"] if r["certificate"] is not None])
    n_cert = len([r for r in result["runs"] if r["certified_result"]])
    n_conv = len([r for r in result["runs"] if r["success"]])
    tf_hi = len([r for r in result["runs"] if r["success"] and r["tf"] is not None and r["tf"] > 9.99])
    lines.append(f"- Of {n_all} solves at n = {result['meta']['config']['n']} that returned a solution, "
                 f"{n_conv} converged and {n_cert} are certified results; {tf_hi} of the converged ones sit "
                 f"at the upper bound tf = 10.")
    for p in result["meta"]["config"]["problems"]:
        pm_conv = [r["metric"] for r in runs if r["problem"] == p and r["method"] == "pmoc" and r["success"]]
        pm_all = [r for r in runs if r["problem"] == p and r["method"] == "pmoc"]
        if pm_all:
            others = sorted({r["status"] for r in pm_all if not r["success"]})
            lines.append(f"- PMOC from the paper guess on {p}: converged with "
                         + (", ".join(f"metric {m}" for m in pm_conv) if pm_conv else "no metric")
                         + f" ({len(pm_conv)} of {len(pm_all)})"
                         + (f"; the others stopped with {', '.join(others)}" if others else "")
                         + "; converged or not, no n = %d PMOC run is certified." % result["meta"]["config"]["n"]
                         if not any(r["certified_result"] for r in pm_all) else ".")
        cert = [e for e in result["refinement"] if e["problem"] == p and e["certified_cost"] is not None]
        if cert:
            lines.append(f"- Certified costs on {p} (after refinement): " + "; ".join(
                f"{e['label']} {_g(e['certified_cost'])} at {e['certified_n']}, tf {_g((e.get('final') or {}).get('tf'))}"
                for e in cert) + f". The paper reports {_paper_cell(p, 'pmoc')} (PMOC) and "
                f"{_paper_cell(p, 'ode')} (ODE-EL); different certified costs are different local optima.")
    n_ref = len([e for e in result["refinement"] if e["certified_cost"] is not None])
    lines.append(f"- Refinement certified {n_ref} of {len(result['refinement'])} (problem, method) pairs "
                 f"within its budget.")
    return lines


_REASONS = """Likely reasons, in the order we would check them:

1. **Unresolved optima (docs/theory.md §7).** At n = 64 the optimizer exploits the aliasing between the
   collocated equations and the true dynamics: the certificate measures the true residual
   `M(q) q'' + c + g - u` between the nodes, and where it is of the order of the torques the cost
   is an artefact of the grid, not a cost of the swing-up. Such costs are typically *lower* than
   the resolved ones, and nothing suggests that the paper's costs were checked this way, so
   uncertified numbers (ours or the paper's) are not comparable.
2. **Our pinned model is a reading of the paper, not its data** (docs/problems.md: uniform slender rods
   of density 1, centres of mass at mid-link, `g = 1`, `tf` in `[1, 10]`). The paper does not
   give every parameter; different masses or inertias give different optimal costs and lengths.
3. **Ipopt versus SNOPT.** An interior-point method with the exact Hessian and an SQP method with
   a quasi-Newton Hessian take different paths and stop at different local optima; iteration
   counts ("major iterations" there, Ipopt iterations here) are comparable only in spirit. The
   paper's DAE-EL failures ("no feasible solution", "singular basis") are SNOPT basis failures
   that need not occur in Ipopt.
4. **The guesses.** Our `paper` guesses follow the paper's description with constants we chose
   (`pmoc_rs.problems`); the paper's own constants are not given.
5. **The metric.** The paper's appendix uses the Gauss–Lobatto metric; with `gauss` or `lobatto`
   PMOC has the feasible set of DAE-EL (scaled by `G`), with `quadrature` a different, exactly
   variational discretization, so the three PMOC rows may end at different optima.

No problem, guess or option was tuned to approach the paper's numbers."""


def render_markdown(result: Dict[str, Any]) -> str:
    """``results.md`` from the content of ``results.json``."""
    meta, cfg = result["meta"], result["meta"]["config"]
    L: List[str] = []
    L.append("# Reproducing the paper: PMOC versus DAE-EL and ODE-EL, certified")
    L.append("")
    L.append(f"Made by `{meta['command']}` (pmoc-rs {meta['version']}, Python {meta['python']}, "
             f"{meta['cpus']} CPUs, started {meta['started']}, total {_clock(meta['total_s'])}). "
             "Problems: this library's pinned reading of the paper (`docs/problems.md`), not the paper's "
             "own data. Solver: Ipopt (MUMPS, exact Hessian); the paper used SNOPT, whose numbers are "
             "shown beside ours, labelled as such.")
    L.append("")
    L.append("**A cost is a result only together with its certificate.** A run is *certified* here when "
             f"Ipopt converged and `pm.verify` passed: relative off-grid dynamics residual <= "
             f"{cfg['certify_tol']:.0e} (max over {cfg['n_check']} Gauss points of "
             "`|M q'' + c + g - u|` / (max|u| + max|g|)) and boundary errors <= 1e-8. The replay "
             "deviation (DOP853 of the true dynamics under the interpolated control, max |dq| over "
             "[0, tf/2]) is reported, not required. Uncertified costs are shown, marked, and never "
             "ranked with certified ones.")
    L.append("")
    L.append(f"Setup: n = {cfg['n']} nodes, chebyshev-lobatto grid; guesses `paper` and "
             f"`random:{cfg['seeds'][0]}..{cfg['seeds'][-1]}` ({len(cfg['seeds'])} multi-starts).")
    L.append(f"Budgets: paper-guess solves max_iter = {cfg['max_iter']}, max_wall_time = "
             f"{cfg['max_wall_time']:.0f} s; multi-start solves max_iter = {cfg['multistart_max_iter']}, "
             f"max_wall_time = {cfg['multistart_max_wall_time']:.0f} s, phase budget "
             f"{cfg['multistart_budget_s']:.0f} s; refinement "
             + ("by the library's `pm.solve(refine=True, certify_tol=%g)` (strategy `auto`: split the "
                "worst segments, warm-started, at most 6 rounds and 1024 nodes), started from the converged "
                "run with the smallest residual" % cfg["certify_tol"] if meta["lead_refine"] else
                "by our own loop (warm-started continuation in n = "
                + " -> ".join(str(x) for x in [cfg['n']] + list(cfg['refine_ns'])) + ", single polynomial; "
                "the library's `refine=True` was not available when this ran)")
             + f", {cfg['refine_chain_budget_s']:.0f} s per (problem, method), {cfg['refine_budget_s']:.0f} s in all. "
             "The budgets were chosen from timed trial runs so that the full run stays well under an hour "
             "on a shared 2-core machine; wall-time caps make the statuses of the slowest runs depend on "
             "the machine's load.")
    L.append("")
    L.append("## Headline")
    L.append("")
    L += headline_table(result)
    L.append("")
    L.append("## From the paper guesses (n = %d)" % cfg["n"])
    for p in cfg["problems"]:
        L.append("")
        L.append(f"### {p}")
        L.append("")
        L += _table_paper(result, p)
    L.append("")
    L.append("## Multi-starts (best and median among certified runs only)")
    for p in cfg["problems"]:
        L.append("")
        L.append(f"### {p}")
        L.append("")
        L += _table_multistart(result, p)
    L.append("")
    L.append("## Certified (refined)")
    L.append("")
    L.append("Per method: the best certified cost and the resolution that certified it. A method with a "
             "certified run at n = %d needs no refinement; otherwise its converged run with the smallest "
             "residual is refined until certified or out of budget." % cfg["n"])
    over = [e["wall_s"] for e in result["refinement"] if e.get("wall_s")]
    if meta["lead_refine"] and over and max(over) > cfg["refine_chain_budget_s"]:
        L.append("")
        L.append(f"The library's refinement checks its time budget between rounds, so a chain can overrun "
                 f"its {cfg['refine_chain_budget_s']:.0f} s by one round (longest here: {max(over):.0f} s); "
                 "the phase budget is checked before each chain.")
    for p in cfg["problems"]:
        L.append("")
        L.append(f"### {p}")
        L.append("")
        L += _table_refine(result, p)
    L.append("")
    L += _search_section(result)
    L.append("")
    L.append("## Figures")
    L.append("")
    for p in cfg["problems"]:
        b = result["best"].get(p, {})
        if "figure" not in b:
            L.append(f"- {p}: {b.get('note', 'no figure')}")
            continue
        L.append(f"- **{p}**: {b['label']} ({b['from']}), cost {_g(b['cost'])}, tf {_g(b['tf'])}"
                 + (f", lengths {_lengths(b['params'])}" if b["params"] else "")
                 + f", {'certified' if b['certified'] else 'UNCERTIFIED (residual ' + _e(b['residual_rel']) + ')'}"
                 + (" — the best certified result" if b["certified"] else
                    (" — no certified result exists; shown: the converged run with the smallest residual"
                     if b.get("converged") else " — no run converged; shown: the run with the smallest residual"))
                 + f". Figure `{b['figure']}`" + (f", animation `{b['gif']}`" if b.get("gif") else "")
                 + f", solution `{b['solution']}` (`pmoc verify {b['solution']}`).")
        L.append("")
        L.append(f"![{p}]({b['figure']})")
        L.append("")
    L.append("## What differs from the paper")
    L.append("")
    L += _differences(result)
    L.append("")
    L.append(_REASONS.replace("At n = 64", f"At n = {cfg['n']}"))
    L.append("")
    L.append("## Run times")
    L.append("")
    L.append("| phase | wall s |")
    L.append("|---|---|")
    for k, v in meta["phase_s"].items():
        L.append(f"| {k} | {_g(v, '.0f')} |")
    L.append(f"| total | {_g(meta['total_s'], '.0f')} |")
    L.append("")
    walls = [r["wall_s"] for r in result["runs"] if r["wall_s"] is not None]
    if walls:
        L.append(f"{len(walls)} solves, wall time per solve (including the certificate without replay): "
                 f"median {_g(statistics.median(walls), '.1f')} s, max {_g(max(walls), '.1f')} s. Every run, "
                 "with its full certificate, is in `results.json`.")
    L.append("")
    return "\n".join(L)
