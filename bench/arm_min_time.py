"""The minimum-time two-link arm side by side: pmoc-rs against CasADi's textbook transcription.

    python bench/arm_min_time.py [--intervals 50,100,200,400]

Both solve ``examples/arm_min_time.toml`` (uniform rods of 1 m and 1 kg, no gravity, |u| <= 1,
rest to rest from (0, 0) to (pi/2, 0), J = tf) with Ipopt, and both are compared with a shooting
solution of the bang-bang structure (SciPy alone, ``tests/test_switches.py``). CasADi: ``Opti``,
multiple shooting with one RK4 step per interval and piecewise-constant controls on N equal
intervals of tf/N (CasADi's race-car example; its switches fall inside intervals). pmoc-rs:
``pm.solve(refine=True)`` from ``linear`` on 4 x 24 ode nodes, the switches found and moved onto.
Prints tf, its error against the shooting time, Ipopt iterations and wall seconds per row.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import pmoc_rs as pm  # noqa: E402
from test_switches import _arm_shooting  # noqa: E402


def casadi_arm(n_int: int):
    """(tf, iterations, seconds) of the RK4 multiple-shooting transcription on ``n_int`` intervals."""
    import casadi as ca

    lc, ic = 0.5, 1.0 / 12.0

    def f(x, u):
        q2, v1, v2 = x[1], x[2], x[3]
        c2, h = ca.cos(q2), lc * ca.sin(q2)
        m11, m12, m22 = 2 * ic + 2 * lc**2 + 1 + 2 * lc * c2, ic + lc**2 + lc * c2, ic + lc**2
        r1 = u[0] + 2 * h * v1 * v2 + h * v2**2
        r2 = u[1] - h * v1**2
        det = m11 * m22 - m12**2
        return ca.vertcat(v1, v2, (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det)

    opti = ca.Opti()
    x = opti.variable(4, n_int + 1)
    u = opti.variable(2, n_int)
    tf = opti.variable()
    dt = tf / n_int
    for k in range(n_int):
        xk, uk = x[:, k], u[:, k]
        k1 = f(xk, uk)
        k2 = f(xk + dt / 2 * k1, uk)
        k3 = f(xk + dt / 2 * k2, uk)
        k4 = f(xk + dt * k3, uk)
        opti.subject_to(x[:, k + 1] == xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
    opti.subject_to(opti.bounded(-1, u, 1))
    opti.subject_to(x[:, 0] == 0)
    opti.subject_to(x[:, -1] == ca.DM([np.pi / 2, 0, 0, 0]))
    opti.subject_to(opti.bounded(0.5, tf, 10))
    opti.minimize(tf)
    # the same start as pmoc-rs's "linear": q straight in tf = 5, u = 0
    s = np.linspace(0, 1, n_int + 1)
    opti.set_initial(tf, 5.0)
    opti.set_initial(x[0, :], np.pi / 2 * s)
    opti.set_initial(x[2, :], np.pi / 2 / 5.0)
    opti.set_initial(u, 0.0)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-8})
    t0 = time.perf_counter()
    sol = opti.solve()
    return float(sol.value(tf)), int(sol.stats()["iter_count"]), time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--intervals", default="50,100,200,400")
    args = ap.parse_args(argv)
    tf_star = float(_arm_shooting()[-1])
    prob = pm.problems.load(ROOT / "examples" / "arm_min_time.toml")
    head = f"{'transcription':<36} {'certified':<9} {'tf':>14} {'|tf - tf*|':>10} {'uncert.':>8} {'iter':>5} {'s':>6}"
    print(f"shooting (SciPy DOP853, 1e-13): tf* = {tf_star:.10f}")
    print(head)
    print("-" * len(head))
    rows = []
    for method in ("ode", "pmoc"):
        t0 = time.perf_counter()
        sol = pm.solve(prob, method=method, n=24, segments=4, guess="linear", refine=True, time_budget=120,
                       print_level=0)
        wall = time.perf_counter() - t0
        it = sol.total_iterations
        unc = "-" if sol.cost_uncertainty is None else f"{sol.cost_uncertainty:.1e}"
        rows.append((f"pmoc-rs {method}, {sol.t.size} nodes", "yes" if sol.certified else "no", sol.tf, unc, it, wall))
    try:
        for n_int in (int(x) for x in args.intervals.split(",")):
            tf, it, wall = casadi_arm(n_int)
            rows.append((f"CasADi RK4 shooting, N = {n_int}", "-", tf, "-", it, wall))
    except ImportError:
        print("(casadi not installed: pip install casadi)")
    for name, cert, tf, unc, it, wall in rows:
        print(f"{name:<36} {cert:<9} {tf:>14.10f} {abs(tf - tf_star):>10.1e} {unc:>8} {it:>5} {wall:>6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
