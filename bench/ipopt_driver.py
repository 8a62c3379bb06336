"""Per-iteration time of the same solves under the two Ipopt drivers and the two ``ode`` NLPs.

    python bench/ipopt_driver.py [--cases NAME ...] [--max-iter 40] [--repeat 1] [--quick]

Every case is one ``pm.solve`` capped at ``--max-iter`` Ipopt iterations (time per iteration is
the quantity), run in a fresh interpreter per (case, driver) with ``PMOC_IPOPT_DRIVER`` set:
``cyipopt`` (cyipopt's ``Problem``: its callbacks copy every Jacobian and Hessian value through a
Python index) against ``c`` (Ipopt's C interface called from Rust, ``_core.ipopt_solve``: the
values are written into Ipopt's arrays, the GIL released). The columns are Ipopt's own timers
(``print_timing_statistics``): wall time per iteration, the NLP evaluations per iteration and
their share, the KKT solves (``PDSystemSolverTotal``); ``same path``: the same iterations and
final objective to 1e-9 as the first row of the case. The ``ode`` cases run the default
velocity-unknown NLP (``Ode()``) and the condensed one (``ode-c``: ``Ode("eliminated")``), so
the table shows both changes of this build: ``ode`` + cyipopt is where the library stood. Best of ``--repeat`` runs per row (the machine is shared: compare within one run).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any, Dict, List, Optional, Sequence

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import ipopt_timers, provenance, run_child, same_path  # noqa: E402

#: name -> (problem, method ("ode-c": the condensed Ode("eliminated"); "ode": the default Ode(),
#: velocity unknowns), n, segments, guess).
CASES: Dict[str, tuple] = {
    "3crobot-ode-24x58": ("3crobot", "ode", 24, 58, "paper"),
    "3crobot-ode-c-24x58": ("3crobot", "ode-c", 24, 58, "paper"),
    "3crobot-pmoc-24x58": ("3crobot", "pmoc", 24, 58, "paper"),
    "3crobot-dae-24x58": ("3crobot", "dae", 24, 58, "paper"),
    "acrobot-ode-24x4": ("acrobot", "ode", 24, 4, "paper"),
    "acrobot-ode-c-24x4": ("acrobot", "ode-c", 24, 4, "paper"),
    "acrobot-ode-16x64": ("acrobot", "ode", 16, 64, "paper"),
    "acrobot-ode-c-16x64": ("acrobot", "ode-c", 16, 64, "paper"),
}
QUICK = ("acrobot-ode-24x4", "acrobot-ode-c-24x4")
DRIVERS = ("cyipopt", "c")


def child(case: str, max_iter: int) -> None:
    import contextlib
    import io

    import pmoc_rs as pm
    from pmoc_rs.methods import Ode

    problem, method, n, k, guess = CASES[case]
    meth: Any = Ode("eliminated") if method == "ode-c" else method
    buf = io.StringIO()
    # Ipopt prints from C: send fd 1 to a file and read it back.
    import tempfile
    with tempfile.TemporaryFile(mode="w+") as tmp:
        fd = os.dup(1)
        try:
            sys.stdout.flush()
            os.dup2(tmp.fileno(), 1)
            with contextlib.redirect_stdout(buf):
                sol = pm.solve(problem, method=meth, n=n, segments=k, guess=guess, max_iter=max_iter,
                               print_level=3, print_timing_statistics="yes")
            sys.stdout.flush()
        finally:
            os.dup2(fd, 1)
            os.close(fd)
        tmp.seek(0)
        text = tmp.read() + buf.getvalue()
    t = ipopt_timers(text)
    it = max(1, int(sol.iterations))
    wall = t["OverallAlgorithm"][2]
    ev = t["Function Evaluations"][2]
    kkt = t["PDSystemSolverTotal"][2]
    from pmoc_rs import _ipopt
    print("RESULT " + json.dumps({"iterations": int(sol.iterations), "cost": float(sol.cost), "ms_it": 1e3 * wall / it,
                                  "eval_ms_it": 1e3 * ev / it, "kkt_ms_it": 1e3 * kkt / it,
                                  "driver": _ipopt.driver()}))


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", choices=sorted(CASES), default=None)
    ap.add_argument("--max-iter", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="two acrobot cases, 3 iterations (a smoke run)")
    ap.add_argument("--child", nargs=2, metavar=("CASE", "MAX_ITER"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args.child[0], int(args.child[1]))
        return 0
    cases = list(QUICK) if args.quick else (args.cases or list(CASES))
    max_iter = 3 if args.quick else args.max_iter
    print(f"# pmoc-rs: Ipopt drivers and ode NLPs, {max_iter} iterations per run, best of {args.repeat}")
    print(f"# {provenance()}")
    rows: List[Dict[str, Any]] = []
    for case in cases:
        base = None
        for drv in DRIVERS:
            best = None
            for _ in range(max(1, args.repeat)):
                r, _out = run_child(__file__, [case, str(max_iter)], None, f"{case}/{drv}", env={"PMOC_IPOPT_DRIVER": drv})
                if best is None or r["ms_it"] < best["ms_it"]:
                    best = r
            assert best is not None
            if best["driver"] != drv:
                raise RuntimeError(f"{case}: asked for driver {drv}, the child used {best['driver']}")
            base = base or best
            best.update(case=case, drv=drv, same=same_path(best, base), ratio=base["ms_it"] / best["ms_it"])
            rows.append(best)
    print()
    print("| case | driver | it. | cost | same path | ms/it | eval ms/it | eval share | KKT ms/it | speed-up vs cyipopt |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['drv']} | {r['iterations']} | {r['cost']:.10g} | {'yes' if r['same'] else 'no'} | "
              f"{r['ms_it']:.1f} | {r['eval_ms_it']:.1f} | {100 * r['eval_ms_it'] / r['ms_it']:.0f} % | "
              f"{r['kkt_ms_it']:.1f} | {r['ratio']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
