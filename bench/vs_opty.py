"""opty's torque-limited pendulum swing-up against pmoc-rs on the same problem, side by side.

    python bench/vs_opty.py [--nodes 501] [--seeds 0 1 2] [--budget 120]

The problem of opty's gallery example "Fixed Duration Pendulum Swing Up": a pendulum with
inertia I = 1 about its pivot (m = 1, d = 1, g = 9.81), from hanging at rest to upright at rest
in tf = 10 s, |T| <= 2, J = integral T^2 dt (``examples/opty_pendulum_fixed_duration.toml``).

- opty (``pip install opty``; it imports cyipopt, which ``cyipopt-wheels`` provides): its
  ``Problem`` on ``--nodes`` nodes (backward Euler, opty's default), its ``obj`` the rectangle
  sum of T^2, from ``np.zeros`` and from the example's ``np.random.randn`` start (``--seeds``).
  Its result is then checked the way our certificate checks ours: the torque interpolated
  piecewise linearly (the shape of its discretization) and replayed through the true dynamics
  from the start over the whole horizon, and restarted from opty's own state on 16 intervals
  (the certificate's restarted replay); the cost recomputed by an accurate quadrature.
- pmoc-rs: ``pmoc search FILE --time-budget B`` (12 starts, 2 workers) and one
  ``pm.solve(FILE, guess="rest", refine=True)``.

Prints one table (cost, certified, wall time, replay error at tf) and the relative difference
of each opty cost to our certified one. opty is optional: without it only our rows print.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import provenance  # noqa: E402

import pmoc_rs as pm  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FILE = os.path.join(ROOT, "examples", "opty_pendulum_fixed_duration.toml")
TF, TMAX = 10.0, 2.0
STATUS = {0: "solve_succeeded", 1: "solved_to_acceptable_level", -1: "maximum_iterations_exceeded", 2: "infeasible_problem_detected"}


def _replay(t: np.ndarray, torque: np.ndarray, a: float, b: float, y0: List[float]) -> np.ndarray:
    """The true pendulum (theta'' = T - 9.81 sin theta) integrated on [a, b] from ``y0`` with
    opty's torque held piecewise linear; the state at ``b``."""
    from scipy.integrate import solve_ivp

    def f(s: float, y: np.ndarray) -> List[float]:
        return [y[1], float(np.interp(s, t, torque)) - 9.81 * np.sin(y[0])]

    return solve_ivp(f, (a, b), y0, rtol=1e-11, atol=1e-11, max_step=TF / len(t)).y[:, -1]


def replay_error(t: np.ndarray, theta: np.ndarray, torque: np.ndarray) -> float:
    """The whole horizon from (0, 0): max |(theta, omega)(tf) - (pi, 0)|."""
    return float(np.max(np.abs(_replay(t, torque, 0.0, TF, [0.0, 0.0]) - [np.pi, 0.0])))


def restarted_replay(t: np.ndarray, theta: np.ndarray, omega: np.ndarray, torque: np.ndarray, pieces: int = 16) -> float:
    """The certificate's restarted replay (docs/switches.md) of opty's result: on each of
    ``pieces`` equal intervals the true dynamics integrated from opty's own (theta, omega) at the
    interval's start, with its torque piecewise linear; the largest miss of its state at an end."""
    worst = 0.0
    edges = np.linspace(0.0, TF, pieces + 1)
    for a, b in zip(edges, edges[1:]):
        y0 = [float(np.interp(a, t, theta)), float(np.interp(a, t, omega))]
        end = np.array([np.interp(b, t, theta), np.interp(b, t, omega)])
        worst = max(worst, float(np.max(np.abs(_replay(t, torque, a, b, y0) - end))))
    return worst


def opty_runs(nodes: int, seeds: Sequence[int]) -> List[Dict[str, Any]]:
    try:
        import sympy as sm
        from opty import Problem, create_objective_function
    except ImportError:
        print("# opty is not installed (pip install opty): its rows are skipped")
        return []
    h = TF / (nodes - 1)
    t = sm.symbols("t")
    theta, omega, torque = sm.symbols("theta, omega, T", cls=sm.Function)
    states = (theta(t), omega(t))
    eom = sm.Matrix([theta(t).diff() - omega(t), 1.0 * omega(t).diff() + 9.81 * sm.sin(theta(t)) - torque(t)])
    obj, grad = create_objective_function(sm.Integral(torque(t) ** 2, t), states, (torque(t),), tuple(), nodes, h,
                                          time_symbol=t)
    cons = (theta(0.0), theta(TF) - np.pi, omega(0.0), omega(TF))
    out = []
    for start in ["zeros"] + [f"randn:{s}" for s in seeds]:
        t0 = time.perf_counter()
        prob = Problem(obj, grad, eom, states, nodes, h, instance_constraints=cons,
                       bounds={torque(t): (-TMAX, TMAX)}, time_symbol=t)
        prob.add_option("print_level", 0)
        n = prob.num_free
        x0 = np.zeros(n) if start == "zeros" else np.random.default_rng(int(start.split(":")[1])).standard_normal(n)
        x, info = prob.solve(x0)
        wall = time.perf_counter() - t0
        tt = np.linspace(0.0, TF, nodes)
        th, om, u = x[:nodes], x[nodes:2 * nodes], x[2 * nodes:3 * nodes]
        fine = np.linspace(0.0, TF, 20 * nodes + 1)
        cost_q = float(np.trapezoid(np.interp(fine, tt, u) ** 2, fine))
        out.append({"who": f"opty {nodes} nodes", "start": start, "status": STATUS.get(int(info["status"]), str(info["status"])),
                    "cost": float(info["obj_val"]), "cost_quadrature": cost_q, "wall": wall,
                    "replay": replay_error(tt, th, u), "restarted": restarted_replay(tt, th, om, u),
                    "certified": None})
    return out


def ours(budget: float) -> List[Dict[str, Any]]:
    out = []
    t0 = time.perf_counter()
    sol = pm.solve(FILE, guess="rest", refine=True, time_budget=budget)
    wall = time.perf_counter() - t0
    cert = pm.verify(sol)
    out.append({"who": "pmoc-rs pm.solve(refine=True)", "start": "rest", "status": sol.status, "cost": float(sol.cost),
                "cost_quadrature": float(cert.cost_recomputed), "wall": wall, "replay": max(cert.replay_final_q, cert.replay_final_v),
                "restarted": float(cert.replay_restarted),
                "certified": bool(cert.certified), "uncertainty": sol.cost_uncertainty})
    t0 = time.perf_counter()
    res = pm.search(FILE, time_budget=budget, store=None)
    wall = time.perf_counter() - t0
    best = res.best
    n_cert = sum(1 for r in res.runs if r["certified"])
    bc = pm.verify(best) if best is not None else None
    out.append({"who": "pmoc-rs pm.search (12 starts)", "start": "all", "status": f"{n_cert} of {len(res.runs)} certified",
                "cost": float(best.cost) if best is not None else float("nan"),
                "cost_quadrature": float(bc.cost_recomputed) if bc is not None else float("nan"),
                "wall": wall, "replay": max(bc.replay_final_q, bc.replay_final_v) if bc is not None else float("nan"),
                "restarted": float(bc.replay_restarted) if bc is not None else float("nan"),
                "certified": bc is not None and bool(bc.certified)})
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=501)
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--budget", type=float, default=120.0)
    args = ap.parse_args(argv)
    print(f"# opty's fixed-duration pendulum swing-up (tf = {TF}, |T| <= {TMAX}) against pmoc-rs; {provenance()}")
    rows = ours(args.budget) + opty_runs(args.nodes, args.seeds)
    ref = next((r["cost"] for r in rows if r["certified"]), None)
    print("| solver | start | status | cost | cost by accurate quadrature | rel. to our certified | replay miss at tf | restarted replay | certified | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        rel = "" if ref is None else f"{(r['cost'] - ref) / ref:+.2e}"
        cert = "-" if r["certified"] is None else ("yes" if r["certified"] else "no")
        print(f"| {r['who']} | {r['start']} | {r['status']} | {r['cost']:.9f} | {r['cost_quadrature']:.9f} | {rel} | "
              f"{r['replay']:.1e} | {r['restarted']:.1e} | {cert} | {r['wall']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
