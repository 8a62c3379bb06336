"""Convergence in the number of unknowns: pmoc (gauss), ode and dmoc, warm-started continuation.

Run: ``python bench/convergence.py [--quick] [--json FILE] [--plot FILE.png]``. Prints one table per
problem: cost, cost error against the finest solution of the same method and against the finest
pmoc, the certificate's off-grid relative residual (``pm.verify``, no replay), and observed
orders ``-d log(err) / d log(n_vars)`` between consecutive levels.

Problems: the paper's ``acrobot`` (tf free in [1, 10]: its optimum may be unresolved and move with
n, docs/theory.md §7) and ``pendulum-tf3`` (the pendulum swing-up with tf fixed at 3: smooth and well
resolved), where spectral (pmoc, ode) and algebraic (dmoc, order 2) convergence can be told apart.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any, Dict, List

import numpy as np

import pmoc_rs as pm
from pmoc_rs.problem import Problem
from pmoc_rs.solve import build_core

SPECTRAL_N = (8, 12, 16, 24, 32, 48, 64, 96, 128)
DMOC_K = (16, 32, 64, 128, 256, 512, 1024)


def pendulum_tf3() -> Problem:
    p = pm.problems.get("pendulum")
    return Problem(name="pendulum-tf3", chain=p.chain, q0=p.q0, v0=p.v0, qf=p.qf, vf=p.vf, tf_bounds=(3.0, 3.0),
                   description="pendulum swing-up with tf fixed at 3")


def _n_vars(problem: Problem, method: str, n: int) -> int:
    return int(build_core(problem, method, n, "chebyshev-lobatto", "gauss").n_vars)


def run_method(problem: Problem, method: str, levels, max_iter: int, start: Any = None,
               chain: bool = True) -> List[Dict[str, Any]]:
    """Continuation over ``levels``; ``start`` is the first guess (default: the problem's), and
    with ``chain`` each level is warm-started from the previous converged one, else every level
    starts from ``start``."""
    rows = []
    guess: Any = start if start is not None else ("paper" if problem.name == "acrobot" else "linear")
    first = guess
    last_ok = None
    for n in levels:
        t0 = time.perf_counter()
        s = pm.solve(problem, method=method, n=n, guess=guess, tol=1e-10, max_iter=max_iter)
        wall = time.perf_counter() - t0
        c = pm.verify(s, replay=False, n_check=2000)
        rows.append({"method": method, "n": n, "n_vars": _n_vars(problem, method, n), "cost": s.cost,
                     "tf": s.tf, "status": s.status, "success": s.success, "iterations": s.iterations,
                     "residual_rel": c.residual_rel, "cost_recomputed": c.cost_recomputed, "wall_s": wall})
        print(f"  {problem.name} {method} n={n}: {s.status} ({s.iterations} it., {wall:.1f} s), cost {s.cost:.8g}, "
              f"residual {c.residual_rel:.2e}", file=sys.stderr, flush=True)
        if s.success:
            last_ok = s
            guess = s if chain else first
    run_method.last_ok = last_ok  # type: ignore[attr-defined]
    return rows


def _orders(nv: np.ndarray, err: np.ndarray) -> List[float]:
    out = [math.nan]
    for i in range(1, len(err)):
        a, b = err[i - 1], err[i]
        out.append(-math.log(b / a) / math.log(nv[i] / nv[i - 1]) if a > 0 and b > 0 else math.nan)
    return out


def analyse(rows: List[Dict[str, Any]]) -> None:
    """Adds ``err_self`` (vs the finest converged level of the same method), ``err_pmoc`` (vs the
    finest converged pmoc) and the observed orders, in place."""
    by = {}
    for r in rows:
        by.setdefault(r["method"], []).append(r)
    def finest(rs):
        ok = [r for r in rs if r["success"]]
        return ok[-1]["cost"] if ok else math.nan
    ref_pmoc = finest(by.get("pmoc", []))
    for m, rs in by.items():
        ref = finest(rs)
        nv = np.array([r["n_vars"] for r in rs], float)
        for key, target in (("err_self", ref), ("err_pmoc", ref_pmoc)):
            err = np.array([abs(r["cost"] - target) for r in rs])
            if key == "err_self":
                err[-1] = math.nan  # the reference itself
            for r, e in zip(rs, err):
                r[key] = float(e)
            for r, o in zip(rs, _orders(nv, err)):
                r["order_" + key[4:]] = o
        for r, o in zip(rs, _orders(nv, np.array([r["residual_rel"] for r in rs]))):
            r["order_residual"] = o


def table(name: str, rows: List[Dict[str, Any]]) -> str:
    def f(x, fmt=".2e"):
        return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)

    lines = [f"### {name}", "",
             "| method | n | unknowns | status | cost | tf | err vs finest (same) | order | err vs finest pmoc | order | off-grid rel. residual | order |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['method']} | {r['n']} | {r['n_vars']} | {r['status']} | {r['cost']:.10g} | {r['tf']:.5g} | "
                     f"{f(r['err_self'])} | {f(r['order_self'], '.2f')} | {f(r['err_pmoc'])} | {f(r['order_pmoc'], '.2f')} | "
                     f"{f(r['residual_rel'])} | {f(r['order_residual'], '.2f')} |")
    return "\n".join(lines)


def plot(results: Dict[str, List[Dict[str, Any]]], path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 2, figsize=(11, 4.2 * len(results)), squeeze=False)
    for row, (name, rows) in enumerate(results.items()):
        for m, mk in (("pmoc", "o-"), ("ode", "s-"), ("dmoc", "^-")):
            rs = [r for r in rows if r["method"] == m]
            if not rs:
                continue
            nv = [r["n_vars"] for r in rs]
            axes[row, 0].loglog(nv, [r["err_pmoc"] if r["err_pmoc"] > 0 else np.nan for r in rs], mk, label=f"{m} vs finest pmoc")
            axes[row, 0].loglog(nv, [r["err_self"] if r["err_self"] > 0 else np.nan for r in rs], mk, alpha=0.4, label=f"{m} vs own finest")
            axes[row, 1].loglog(nv, [r["residual_rel"] for r in rs], mk, label=m)
        axes[row, 0].set_title(f"{name}: cost error")
        axes[row, 1].set_title(f"{name}: certificate off-grid relative residual")
        for ax in axes[row]:
            ax.set_xlabel("number of unknowns")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(quick: bool = False) -> Dict[str, List[Dict[str, Any]]]:
    spectral = SPECTRAL_N[:5] if quick else SPECTRAL_N
    dmoc = DMOC_K[:3] if quick else DMOC_K
    results = {}
    for name, prob, it in (("acrobot (tf free in [1, 10])", pm.problems.get("acrobot"), 600),
                           ("pendulum-tf3 (tf fixed at 3)", pendulum_tf3(), 300)):
        rows = []
        for m in ("pmoc", "ode"):
            rows += run_method(prob, m, spectral, it)
            if m == "pmoc":
                finest_pmoc = run_method.last_ok  # type: ignore[attr-defined]
        # dmoc: every K starts from the finest converged pmoc trajectory (chaining dmoc levels
        # from the paper guess wandered off to ever worse optima: 5.8, 4.8, 183, 676, 1e8).
        rows += run_method(prob, "dmoc", dmoc, it, start=finest_pmoc, chain=False)
        analyse(rows)
        results[name] = rows
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=None)
    ap.add_argument("--plot", default=None)
    args = ap.parse_args()
    t0 = time.perf_counter()
    results = run(args.quick)
    for name, rows in results.items():
        print(table(name, rows))
        print()
    print(f"total {time.perf_counter() - t0:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)
    if args.plot:
        plot(results, args.plot)


if __name__ == "__main__":
    main()
