"""How one NLP's cost grows with the number of links and nodes (``chain-N`` presets, pmoc gauss).

Run::

    python bench/scaling.py                                   # links 2 3 5 8, n 32 64 128 256
    python bench/scaling.py --links 2 3 --nodes 32 64 --max-iter 20

Each case runs in its own subprocess (``--case LINKS N``) so that the peak resident memory
(``resource.getrusage(RUSAGE_SELF).ru_maxrss``, which sees the Rust and MUMPS allocations that
``tracemalloc`` does not) belongs to that case alone; the baseline (interpreter + numpy + pmoc_rs
+ cyipopt imported) is measured in the same subprocess before the NLP is built.

Per case: the NLP's size and Jacobian / Hessian non-zeros; an Ipopt run from the ``linear``
guess (``chain-N`` has no paper guess) capped at ``--max-iter`` iterations and ``--max-wall``
seconds, giving the wall time per iteration and the evaluation time (our callbacks) per iteration;
and best-of-``--calls`` per-call times of ``constraints`` (new point: includes the point-wise
AD), ``jacobian`` and ``hessian``. Cases whose predicted run time exceeds ``--skip-above``
seconds are skipped (the prediction extrapolates the previous, smaller ``n`` of the same chain
by the exponent measured so far). Finally least-squares exponents ``t ~ n^a`` (per chain) and
``t ~ d^b`` (per n) are fitted, to compare with the dense spectral blocks' expected
``O(n^2 d^2)`` non-zeros and ``O(n^3 d^2)`` flops of forming them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from typing import Any, Dict, List, Optional, Sequence

import numpy as np




from _common import provenance  # noqa: E402  (bench/ is on sys.path when run as a script)

def _maxrss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def run_case(links: int, n: int, max_iter: int, max_wall: float, calls: int) -> Dict[str, Any]:
    """One case in this process (the subprocess side)."""
    import cyipopt  # noqa: F401  (imported for the baseline)

    from pmoc_rs import problems
    from pmoc_rs._ipopt import run_ipopt
    from pmoc_rs.solve import build_core, initial_point, variable_bounds

    base = _maxrss_mb()
    problem = problems.get(f"chain-{links}")
    t0 = time.perf_counter()
    core = build_core(problem, "pmoc", n, "chebyshev-lobatto", "gauss")
    jr, _ = core.jacobian_structure()
    hr, _ = core.hessian_structure()
    setup = time.perf_counter() - t0
    z = initial_point(core, problem, problems.initial_guess(problem, "linear"))
    lb, ub = variable_bounds(core, problem)
    lam = np.random.default_rng(0).standard_normal(core.n_cons)

    def best(f) -> float:
        b = math.inf
        for _ in range(calls):
            t = time.perf_counter()
            f()
            b = min(b, time.perf_counter() - t)
        return b

    pts = iter([z + 1e-9 * k for k in range(calls + 1)])
    t_con = best(lambda: core.constraints(next(pts)))
    core.constraints(z)
    t_jac = best(lambda: core.jacobian(z))
    t_hess = best(lambda: core.hessian(z, 1.0, lam))
    res = run_ipopt(core, z, lb, ub, {"max_iter": max_iter, "max_wall_time": float(max_wall)})
    it = max(res.iterations, 1)
    return {"links": links, "n": n, "n_vars": int(core.n_vars), "n_cons": int(core.n_cons),
            "nnz_jac": len(jr), "nnz_hess": len(hr), "setup_s": setup, "status": res.status,
            "iterations": res.iterations, "ipopt_s": res.ipopt_s, "callbacks_s": res.callbacks_s,
            "per_iter_s": res.ipopt_s / it, "eval_per_iter_s": res.callbacks_s / it,
            "constraints_s": t_con, "jacobian_s": t_jac, "hessian_s": t_hess,
            "rss_base_mb": base, "rss_peak_mb": _maxrss_mb()}


def _fit(xs: Sequence[float], ys: Sequence[float]) -> float:
    """Least-squares exponent ``a`` of ``y ~ x^a`` (nan with fewer than 2 points)."""
    if len(xs) < 2:
        return float("nan")
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


METRICS = [("per_iter_s", "time/it"), ("eval_per_iter_s", "eval/it"), ("jacobian_s", "jacobian call"),
           ("hessian_s", "hessian call"), ("constraints_s", "constraints call"), ("nnz_jac", "nnz J"),
           ("nnz_hess", "nnz H"), ("rss_peak_mb", "peak RSS")]


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--links", nargs="+", type=int, default=[2, 3, 5, 8])
    ap.add_argument("--nodes", nargs="+", type=int, default=[32, 64, 128, 256])
    ap.add_argument("--max-iter", type=int, default=30)
    ap.add_argument("--max-wall", type=float, default=60.0, help="Ipopt max_wall_time per case")
    ap.add_argument("--skip-above", type=float, default=90.0, help="skip cases predicted slower (s)")
    ap.add_argument("--calls", type=int, default=5)
    ap.add_argument("--case", nargs=2, type=int, metavar=("LINKS", "N"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.case:
        print(json.dumps(run_case(args.case[0], args.case[1], args.max_iter, args.max_wall, args.calls)))
        return 0

    print(f"# chain-N (uniform unit rods, all joints actuated), pmoc gauss, chebyshev-lobatto; guess 'linear'; "
          f"Ipopt capped at {args.max_iter} iterations / {args.max_wall:g} s per case; per-call times best of "
          f"{args.calls}; one subprocess per case")
    print(f"# {provenance()}")
    rows: List[Dict[str, Any]] = []
    skipped: List[str] = []
    for d in args.links:
        prev: List[Dict[str, Any]] = []
        for n in args.nodes:
            if len(prev) >= 1:
                # Predict the wall time of this case from the previous ones.
                last = prev[-1]
                expo = 3.0 if len(prev) < 2 else max(1.0, _fit([r["n"] for r in prev], [r["wall_s"] for r in prev]))
                pred = last["wall_s"] * (n / last["n"]) ** expo
                if pred > args.skip_above:
                    skipped.append(f"chain-{d} n={n} (predicted {pred:.0f} s)")
                    continue
            cmd = [sys.executable, os.path.abspath(__file__), "--case", str(d), str(n), "--max-iter",
                   str(args.max_iter), "--max-wall", str(args.max_wall), "--calls", str(args.calls)]
            t0 = time.perf_counter()
            try:
                out = subprocess.run(cmd, capture_output=True, text=True, timeout=args.max_wall * 3 + 60)
            except subprocess.TimeoutExpired:
                skipped.append(f"chain-{d} n={n} (timed out)")
                continue
            wall = time.perf_counter() - t0
            if out.returncode != 0:
                print(out.stderr, file=sys.stderr)
                skipped.append(f"chain-{d} n={n} (failed, exit {out.returncode})")
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            r["wall_s"] = wall
            rows.append(r)
            prev.append(r)
            print(f"  chain-{d} n={n}: {r['iterations']} it ({r['status']}), {1e3 * r['per_iter_s']:.2f} ms/it, "
                  f"eval {1e3 * r['eval_per_iter_s']:.2f} ms/it, case wall {wall:.1f} s", file=sys.stderr, flush=True)
    print(f"# at the end: {provenance()}")
    print()
    print("| links d | n | vars | cons | nnz J | nnz H | Ipopt it. (status) | time/it [ms] | eval/it [ms] | "
          "eval share | constraints [ms] | jacobian [ms] | hessian [ms] | peak RSS [MB] (base) |")
    print("|" + "---|" * 14)
    for r in rows:
        print(f"| {r['links']} | {r['n']} | {r['n_vars']} | {r['n_cons']} | {r['nnz_jac']} | {r['nnz_hess']} | "
              f"{r['iterations']} ({r['status']}) | {1e3 * r['per_iter_s']:.2f} | {1e3 * r['eval_per_iter_s']:.2f} | "
              f"{100 * r['eval_per_iter_s'] / r['per_iter_s']:.0f} % | {1e3 * r['constraints_s']:.3f} | "
              f"{1e3 * r['jacobian_s']:.3f} | {1e3 * r['hessian_s']:.3f} | {r['rss_peak_mb']:.0f} ({r['rss_base_mb']:.0f}) |")
    if skipped:
        print()
        print("Skipped: " + "; ".join(skipped))
    print()
    print("Fitted exponents a in t ~ n^a, per chain (expected: nnz 2, forming dense blocks 3, "
          "dense KKT factorization up to 3):")
    print()
    print("| links d | " + " | ".join(lbl for _, lbl in METRICS) + " |")
    print("|---|" + "---|" * len(METRICS))
    for d in args.links:
        rs = [r for r in rows if r["links"] == d]
        print(f"| {d} | " + " | ".join(f"{_fit([r['n'] for r in rs], [r[k] for r in rs]):.2f}" for k, _ in METRICS) + " |")
    print()
    print("Fitted exponents b in t ~ d^b, per n (expected: nnz 2, forming dense blocks 2, point-wise AD 3):")
    print()
    print("| n | " + " | ".join(lbl for _, lbl in METRICS) + " |")
    print("|---|" + "---|" * len(METRICS))
    for n in args.nodes:
        rs = [r for r in rows if r["n"] == n]
        print(f"| {n} | " + " | ".join(f"{_fit([r['links'] for r in rs], [r[k] for r in rs]):.2f}" for k, _ in METRICS) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
