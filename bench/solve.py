"""End-to-end solves and where the evaluation time goes.

Run::

    python bench/solve.py                      # acrobot, 3crobot; pmoc (gauss), n = 64
    python bench/solve.py --problems acrobot --repeat 5

Table 1 (``pm.solve``): wall time, Ipopt iterations, the share of Ipopt's wall time spent inside
our callbacks (``Solution.timings["callbacks_s"] / timings["ipopt_s"]``; goal <= 20 %).

Table 2 (per call, ``NlpCore`` methods at the solve's start point, best of ``--calls`` calls):
``constraints`` at a *new* point (this computes and caches the point-wise AD data
``F, dF/dx`` of every node, i.e. most of the Jacobian's work), ``constraints`` and ``jacobian`` at
the cached point, ``hessian`` (third-order AD at every node + the dense chain rule), ``objective``
and ``gradient``, plus the bare Python->Rust crossing (``n_vars`` getter) for scale. The
``callbacks per iteration`` line counts how often Ipopt called each one during the solve.
Timings are best-of-k: the machine (2 cores) is shared.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Dict, Optional, Sequence

import numpy as np

import pmoc_rs as pm
from pmoc_rs import problems as _problems
from pmoc_rs import _ipopt
from pmoc_rs.solve import build_core, initial_point




from _common import provenance  # noqa: E402  (bench/ is on sys.path when run as a script)

def _best_call(f, calls: int) -> float:
    best = float("inf")
    for _ in range(calls):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


class _Counting(_ipopt._Callbacks):
    """The library's callback object, counting calls per method (for the profile only)."""

    counts: Dict[str, int] = {}

    def _timed(self, f, *args):
        name = f.__name__
        _Counting.counts[name] = _Counting.counts.get(name, 0) + 1
        return super()._timed(f, *args)


def call_profile(name: str, method: str, n: int, calls: int) -> Dict[str, float]:
    """Best-of-``calls`` seconds per call of each ``NlpCore`` method at the paper start point."""
    problem = _problems.get(name)
    core = build_core(problem, method, n, "chebyshev-lobatto", "gauss")
    z = initial_point(core, problem, _problems.initial_guess(problem, "paper"))
    lam = np.random.default_rng(0).standard_normal(core.n_cons)
    zs = [z + 1e-9 * k for k in range(calls + 1)]
    it = iter(zs)
    out = {
        "build_core": _best_call(lambda: build_core(problem, method, n, "chebyshev-lobatto", "gauss"), calls),
        "constraints (new z)": _best_call(lambda: core.constraints(next(it)), calls),
    }
    core.constraints(z)
    out["constraints (cached)"] = _best_call(lambda: core.constraints(z), calls)
    out["jacobian (cached)"] = _best_call(lambda: core.jacobian(z), calls)
    out["hessian"] = _best_call(lambda: core.hessian(z, 1.0, lam), calls)
    out["objective"] = _best_call(lambda: core.objective(z), calls)
    out["gradient"] = _best_call(lambda: core.gradient(z), calls)
    out["crossing (n_vars getter)"] = _best_call(lambda: core.n_vars, calls)
    out["nnz jacobian"] = len(core.jacobian_structure()[0])
    out["nnz hessian"] = len(core.hessian_structure()[0])
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--problems", nargs="+", default=["acrobot", "3crobot"])
    ap.add_argument("--method", default="pmoc")
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=3, help="best of k solves (solves > --long s: once)")
    ap.add_argument("--long", type=float, default=5.0)
    ap.add_argument("--calls", type=int, default=30)
    args = ap.parse_args(argv)

    print(f"# pm.solve(problem, method={args.method!r}, metric='gauss', n={args.n}), guess 'paper', "
          f"Ipopt defaults (tol 1e-8, mumps); best of {args.repeat} (solves > {args.long:g} s: once)")
    print(f"# {provenance()}")
    print()
    print("| problem | status | Ipopt it. | cost | wall [s] | setup [s] | Ipopt [s] | callbacks [s] | callbacks share |")
    print("|---|---|---|---|---|---|---|---|---|")
    counts: Dict[str, Dict[str, float]] = {}
    for name in args.problems:
        best = None
        for r in range(args.repeat):
            sol = pm.solve(name, method=args.method, metric="gauss", n=args.n)
            if best is None or sol.timings["total_s"] < best.timings["total_s"]:
                best = sol
            if sol.timings["total_s"] > args.long:
                break
        t = best.timings
        print(f"| {name} | {best.status} | {best.iterations} | {best.cost:.6g} | {t['total_s']:.3f} | "
              f"{t['setup_s']:.3f} | {t['ipopt_s']:.3f} | {t['callbacks_s']:.3f} | "
              f"{100 * t['callbacks_s'] / t['ipopt_s']:.1f} % |", flush=True)
        # One more solve with counting callbacks (not timed) for the calls-per-iteration line.
        _Counting.counts = {}
        saved = _ipopt._Callbacks
        _ipopt._Callbacks = _Counting
        try:
            sol = pm.solve(name, method=args.method, metric="gauss", n=args.n)
        finally:
            _ipopt._Callbacks = saved
        counts[name] = {k: v / max(sol.iterations, 1) for k, v in _Counting.counts.items()}
    print()
    print("Callbacks per Ipopt iteration: " + "; ".join(
        f"{name}: " + ", ".join(f"{k} {v:.2f}" for k, v in sorted(c.items())) for name, c in counts.items()))
    print()
    profiles = {name: call_profile(name, args.method, args.n, args.calls) for name in args.problems}
    print(f"Per call, {args.method} n = {args.n}, best of {args.calls} calls [ms]:")
    print()
    print("| call | " + " | ".join(args.problems) + " |")
    print("|---|" + "---|" * len(args.problems))
    for key in next(iter(profiles.values())):
        vals = [profiles[p][key] for p in args.problems]
        if key.startswith("nnz"):
            print(f"| {key} | " + " | ".join(f"{int(v)}" for v in vals) + " |")
        else:
            print(f"| {key} | " + " | ".join(f"{1e3 * v:.3f}" for v in vals) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
