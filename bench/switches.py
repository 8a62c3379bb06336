"""Optima with switches against their closed forms: the refinement with moving boundaries.

    python bench/switches.py [--methods ode,pmoc] [--bounds nodes,everywhere] [--budget 60]

Prints one row per (problem, method, bounds): certified, the cost, its error against the closed
form (relative), the stored ``cost_uncertainty``, nodes, rounds, switch rounds and seconds. The
problems: Breakwell (l = 0.1, 0.13: an arc on x <= l; l = 0.2: a touch point) and the double
integrator's minimum time (tf = 2), all from ``guess="linear"``, 4 equal segments of 8 nodes.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import pmoc_rs as pm  # noqa: E402
from test_switches import breakwell, breakwell_cost, double_integrator  # noqa: E402


def cases():
    for l in (0.1, 0.13, 0.2):
        yield f"breakwell l={l:g}", breakwell(l), breakwell_cost(l), "cost"
    yield "double integrator", double_integrator(), 2.0, "tf"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default="ode,pmoc")
    ap.add_argument("--bounds", default="nodes,everywhere")
    ap.add_argument("--budget", type=float, default=60.0)
    args = ap.parse_args(argv)
    head = (f"{'problem':<20} {'method':<6} {'bounds':<10} {'cert':<4} {'value':>16} {'rel. error':>10} "
            f"{'uncert.':>9} {'nodes':>5} {'rounds':>6} {'switch':>6} {'s':>6}")
    print(head)
    print("-" * len(head))
    for name, prob, exact, what in cases():
        for method in args.methods.split(","):
            for bounds in args.bounds.split(","):
                t0 = time.perf_counter()
                sol = pm.solve(prob, method=method, n=8, segments=4, guess="linear", refine=True,
                               time_budget=args.budget, bounds=bounds, print_level=0)
                dt = time.perf_counter() - t0
                value = sol.cost if what == "cost" else sol.tf
                switch = sum(1 for r in sol.refinement if str(r.get("next", "")).startswith("switches"))
                cu = "-" if sol.cost_uncertainty is None else f"{sol.cost_uncertainty:.1e}"
                print(f"{name:<20} {method:<6} {bounds:<10} {'yes' if sol.certified else 'no':<4} {value:>16.12f} "
                      f"{abs(value - exact) / abs(exact):>10.1e} {cu:>9} {sol.t.size:>5} {len(sol.refinement):>6} "
                      f"{switch:>6} {dt:>6.1f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
