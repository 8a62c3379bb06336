"""Per Ipopt iteration: where the time of one solve goes, for one or several builds and thread counts.

    python bench/iteration.py                                   # 3crobot ode 24 x 58 from "paper", 40 it.
    python bench/iteration.py --build /tmp/old/python --build python --threads 1 2
    python bench/iteration.py --problem acrobot --method pmoc -n 16 --segments 4 --max-iter 10

Each (build, thread count) is one ``pm.solve(problem, method, n, segments, guess, max_iter,
print_timing_statistics="yes")`` in a fresh process whose ``PYTHONPATH`` starts with the build's
directory (``--build DIR``: a directory holding a ``pmoc_rs`` package, e.g. ``python/`` of a git
worktree of an older commit with its ``_core`` built in place; default: the ``pmoc_rs`` this
interpreter imports) and ``PMOC_THREADS`` set. From Ipopt's own timing statistics (its
``output_file``): wall seconds of the solve, of the function evaluations (and of the Lagrangian
Hessian, the constraint Jacobian and the constraints in it) and of ``PDSystemSolverTotal`` (the KKT
factorizations and solves). The table gives them per iteration, the evaluation share, and the
final objective (same path: the same cost to 1e-9 relative as the first row). Runs are back to back
on a shared machine: compare rows of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from typing import Any, Dict, List, Optional, Sequence

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import ipopt_timers, provenance, run_child, same_path  # noqa: E402

TIMERS = {"eval": "Function Evaluations", "hess": "Lagrangian Hessian", "jac": "Equality constraint Jacobian",
          "cons": "Equality constraints", "kkt": "PDSystemSolverTotal"}


def parse_timers(text: str) -> Dict[str, float]:
    """Wall seconds of the timers in :data:`TIMERS` from an Ipopt journal (nan where absent)."""
    timers = ipopt_timers(text)
    return {key: timers[name][2] if name in timers else float("nan") for key, name in TIMERS.items()}


def _child(args: argparse.Namespace) -> None:
    import pmoc_rs as pm

    fd, journal = tempfile.mkstemp(prefix="pmoc-it-", suffix=".txt")
    os.close(fd)
    try:
        sol = pm.solve(args.problem, method=args.method, n=args.n, segments=args.segments, guess=args.guess,
                       max_iter=args.max_iter, print_timing_statistics="yes", output_file=journal,
                       file_print_level=5)
        with open(journal) as fh:
            timers = parse_timers(fh.read())
    finally:
        os.unlink(journal)
    print("RESULT " + json.dumps({"iterations": int(sol.iterations), "cost": float(sol.cost), "status": sol.status,
                                  "ipopt_s": float(sol.timings["ipopt_s"]), "pmoc_rs": os.path.dirname(pm.__file__),
                                  **timers}), flush=True)


def run(build: Optional[str], threads: int, argv: List[str]) -> Dict[str, Any]:
    out, _ = run_child(__file__, argv, build, f"build {build or 'default'}, {threads} threads",
                       env={"PMOC_THREADS": str(threads)})
    return {"build": build or "default", "threads": threads, **out}


def table(rows: List[Dict[str, Any]]) -> str:
    out = ["| build | threads | it. | cost | same path | ms/it | eval ms/it | eval share | Hessian ms/it | "
           "Jacobian ms/it | constraints ms/it | KKT ms/it |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    base = rows[0]
    for r in rows:
        it = max(r["iterations"], 1)
        same = same_path(r, base)
        per = {k: 1e3 * r[k] / it for k in TIMERS}
        out.append(f"| {r['build']} | {r['threads']} | {r['iterations']} | {r['cost']:.12g} | {'yes' if same else 'no'} | "
                   f"{1e3 * r['ipopt_s'] / it:.1f} | {per['eval']:.1f} | {100 * r['eval'] / r['ipopt_s']:.0f} % | "
                   f"{per['hess']:.1f} | {per['jac']:.1f} | {per['cons']:.1f} | {per['kkt']:.1f} |")
    return "\n".join(out)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="3crobot")
    ap.add_argument("--method", default="ode")
    ap.add_argument("-n", type=int, default=24)
    ap.add_argument("--segments", type=int, default=58)
    ap.add_argument("--guess", default="paper")
    ap.add_argument("--max-iter", type=int, default=40)
    ap.add_argument("--build", action="append", default=None, help="a directory holding a pmoc_rs package (repeat)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(args)
        return 0
    for name, value in (("-n", args.n), ("--segments", args.segments), ("--max-iter", args.max_iter)):
        if value < 1:
            print(f"error: {name} must be at least 1, got {value}", file=sys.stderr)
            return 2
    if any(t < 1 for t in args.threads):
        print(f"error: --threads must be at least 1, got {args.threads}", file=sys.stderr)
        return 2
    child_argv = ["--problem", args.problem, "--method", args.method, "-n", str(args.n), "--segments",
                  str(args.segments), "--guess", args.guess, "--max-iter", str(args.max_iter)]
    print(f"# {args.problem} {args.method} {args.n} x {args.segments} from {args.guess!r}, max_iter {args.max_iter}; "
          f"{provenance()}; load average {os.getloadavg()[0]:.2f}")
    rows = []
    for build in args.build or [None]:
        for threads in args.threads:
            r = run(build, threads, child_argv)
            rows.append(r)
            print(f"#   {r['build']} ({r['pmoc_rs']}), {threads} thread(s): {r['status']}, {r['iterations']} it., "
                  f"{r['ipopt_s']:.2f} s", flush=True)
    print()
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
