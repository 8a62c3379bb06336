"""opty's minimum-time double pendulum on a cart (examples/opty_double_pendulum_on_cart.toml): the
singular arc of its force, solved step by step with the phases placed by hand, with and without
the force-rate penalty (docs/switches.md, "Two more of opty's gallery problems").

    python bench/singular_arc.py [--wall 150]

What the refinement does not yet do by itself is the phase placement: the steps below put the
phase bounds where the printed arcs of the step before say the force switches (the times are the
measured ones of 2026-12-20, kept here so that the table can be reproduced). Steps:

1. ``pm.solve(FILE, guess="rest", refine=True, max_rounds=1)`` (16 x 14 nodes, 2.891144);
2. 6 phases on its switches (bounds at the nodes, Ipopt polished);
3. the same with 8 segments on the singular arc (29 x 16 nodes);
4. 7 phases (the short -50 arc after the first +50 arc on its own), without and with the force-rate
   penalty rho = 1e-8, tol 1e-10;
5. from 4 (penalized): the state bound |x| <= 5 on the whole interpolant (``bounds="states"``),
   tol 1e-10, then 1e-12 (and rho = 1e-9 at 1e-12, for the penalty's bias).

Prints one row per step: status, iterations, tf, the penalty's value, residual, worst bound
violation, certified, seconds.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from typing import Any, List, Optional, Sequence

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import provenance  # noqa: E402

import pmoc_rs as pm  # noqa: E402

S = importlib.import_module("pmoc_rs.solve")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FILE = os.path.join(ROOT, "examples", "opty_double_pendulum_on_cart.toml")


def mesh(tf: float, cuts: Sequence[float], per: Sequence[int]):
    """Segment bounds (fractions) and phases: phase p between cuts p-1 and p, per[p] equal segments."""
    c = [0.0] + [x / tf for x in cuts] + [1.0]
    bounds, phases = [0.0], []
    for p, (a, b) in enumerate(zip(c, c[1:])):
        bounds.extend(a + (b - a) * (i + 1) / per[p] for i in range(per[p]))
        phases.extend([p] * per[p])
    bounds[-1] = 1.0
    return bounds, phases


def step(name: str, sol: Any, cuts: Sequence[float], per: Sequence[int], wall: float, rho: Optional[float] = None,
         bounds: str = "nodes", tol: float = 1e-12) -> Any:
    b, ph = mesh(float(sol.tf), cuts, per)
    t0 = time.perf_counter()
    out = S.solve_once(sol.problem, method="ode", n=16, grid="chebyshev-lobatto", metric=None, guess=sol, segments=b,
                       phases=ph, bounds=bounds, rate_weights=() if rho is None else (rho,), max_wall_time=wall,
                       bound_relax_factor=0.0, tol=tol)
    row(name, out, time.perf_counter() - t0)
    return out


def row(name: str, sol: Any, secs: float) -> None:
    c = pm.verify(sol, replay=False)
    reg = sol.timings.get("regularization")
    print(f"| {name} | {sol.status} | {sol.iterations} | {sol.tf:.9f} | {'-' if reg is None else f'{reg:.2e}'} | "
          f"{c.residual_rel:.2e} | {c.bound_violation:.2e} | {'yes' if c.certified else 'no'} | {secs:.1f} |", flush=True)


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wall", type=float, default=150.0, help="Ipopt's wall-time limit per step (s)")
    a = ap.parse_args(argv)
    print(provenance())
    print("| step | status | it. | tf | penalty | residual | bound violation (rel.) | certified | s |")
    print("|---|---|---|---|---|---|---|---|---|")
    t0 = time.perf_counter()
    r1 = pm.solve(FILE, guess="rest", refine=True, max_rounds=1, time_budget=120)
    row("1. refined from rest, 16 x 14", r1, time.perf_counter() - t0)
    s2 = step("2. 6 phases, 15 x 16", r1, [0.1807, 0.4704, 1.1078, 2.0714, 2.729], [2, 3, 4, 5, 4, 1], a.wall)
    s3 = step("3. 6 phases, 29 x 16", s2, [0.1879, 0.488, 1.083, 2.0711, 2.7228], [2, 8, 5, 7, 5, 2], a.wall)
    cuts7, per7 = [0.18861, 0.2238, 0.47035, 1.08608, 2.07065, 2.71961], [2, 1, 7, 5, 7, 5, 2]
    step("4a. 7 phases, no penalty, tol 1e-10", s3, cuts7, per7, a.wall, tol=1e-10)
    s4 = step("4b. 7 phases, rho = 1e-8, tol 1e-10", s3, cuts7, per7, a.wall, rho=1e-8, tol=1e-10)
    at = list(np.cumsum(per7)[:-1])  # the phase bounds among the 30 segment bounds (seconds)
    cuts5 = [float(x) for x in np.asarray(s4.segment_bounds)[at]]
    s5 = step("5a. + bounds=\"states\", tol 1e-10", s4, cuts5, per7, a.wall, rho=1e-8, bounds="states", tol=1e-10)
    cuts6 = [float(x) for x in np.asarray(s5.segment_bounds)[at]]
    step("5b. the same, tol 1e-12", s5, cuts6, per7, a.wall, rho=1e-8, bounds="states")
    step("5c. rho = 1e-9, tol 1e-12", s5, cuts6, per7, a.wall, rho=1e-9, bounds="states")
    return 0


if __name__ == "__main__":
    sys.exit(main())
