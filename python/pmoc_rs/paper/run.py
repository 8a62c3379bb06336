"""Running the comparison (:func:`run_paper`): solves, multi-starts, refinement, the certified search column, then figures and the report."""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import asdict
from typing import Any, Dict, List, Optional, TextIO, Tuple

from pmoc_rs.errors import InvalidInput
from pmoc_rs.paper.config import PAPER_SNOPT, PaperConfig, _CONFIG
from pmoc_rs.paper.figures import _figures
from pmoc_rs.paper.records import _Log, _add_replay, _certify, _clock, _cost, _e, _fill, _g, _num, _record, _residual, _resolution
from pmoc_rs.paper.report import render_markdown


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
    rounds = _num([r.to_dict() for r in sol.refinement])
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
            raise InvalidInput(f"unknown configuration {key!r}; valid: {', '.join(_CONFIG)}")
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
