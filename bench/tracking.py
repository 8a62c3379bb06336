"""Tracking measurements (the numbers of docs/tracking.md): sweep wall time, the cost of one closed-loop
simulation against a plain SciPy simulator that uses only the controller's nominal and gains, the
funnel of the acrobot's certified optimum (fraction of seeded perturbations that end at the goal),
and the torque margin that tracking a saturated optimum (the minimum-time cart-pole) needs.

    python bench/tracking.py [--only timing,funnel,weights,cartpole,damping] [--samples 20] [--workers 2]

Prints Markdown tables. The acrobot optimum is tests/data/acrobot-search-best.npz (`pmoc search
acrobot`, cost 1.658478849); the cart-pole's is solved here as examples/cartpole_min_time.py does.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

import pmoc_rs as pm
from pmoc_rs import tracking

ROOT = Path(__file__).resolve().parent.parent
ACROBOT = ROOT / "tests" / "data" / "acrobot-search-best.npz"


def _timing(workers: int) -> None:
    from scipy.integrate import solve_ivp

    sol = pm.load(ACROBOT)
    t0 = time.perf_counter()
    ctl = pm.stabilize(sol)
    t_stab = time.perf_counter() - t0
    heavy = tracking.perturbed_chain(sol.chain, 1.05)
    x0 = np.concatenate([sol.q_at(0.0) + 0.02, sol.v_at(0.0)])
    t0 = time.perf_counter()
    traj = pm.simulate(sol, ctl, x0=x0, chain=heavy)
    t_sim = time.perf_counter() - t0

    def rhs(t, x):
        u = ctl.u_nominal(t) - ctl.gain(t) @ (x - ctl.x_nominal(t))
        return np.concatenate([x[2:], heavy.forward_dynamics(x[:2], x[2:], u)])

    t0 = time.perf_counter()
    r = solve_ivp(rhs, (0.0, sol.tf + 3.0), x0, method="DOP853", rtol=tracking.RTOL, atol=tracking.ATOL)
    t_out = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = pm.robustness(sol, ctl, samples=100, perturb=0.02, mass_error=0.05, seed=0, workers=workers)
    t_sweep = time.perf_counter() - t0
    print("| what | wall | note |\n|---|---|---|")
    print(f"| `pm.stabilize` (acrobot, 17 segments) | {t_stab:.2f} s | Riccati by DOP853, gains interpolated "
          f"(accuracy {ctl.gain_accuracy:.1e}) |")
    print(f"| `pm.simulate`, closed loop to tf + 3 | {t_sim:.3f} s | {traj.t.size} steps, final |q - q*| "
          f"{traj.final_error[0]:.2e} |")
    print(f"| plain SciPy simulator (nominal and gains only) | {t_out:.3f} s | ratio {t_out / t_sim:.2f}x, "
          f"final |q - q*| {np.max(np.abs(r.y[:2, -1] - [math.pi, 0])):.2e} |")
    print(f"| 100-sample sweep (perturb 0.02, mass error 0.05), {workers} workers | {t_sweep:.1f} s | "
          f"{100 * res.fraction:.0f} % within tolerance |")


def _funnel(samples: int, workers: int) -> None:
    sol = pm.load(ACROBOT)
    ctl = pm.stabilize(sol)
    perturbs = (0.0, 0.01, 0.02, 0.05, 0.1)
    masses = (0.0, 0.01, 0.02, 0.05)
    print(f"fraction of {samples} seeded samples ending within 0.01 rad and 0.05 rad/s of the goal at tf + 3 "
          "(offsets uniform in [-p, p] per joint, mass and inertia factors uniform in [1 - e, 1 + e] per link)\n")
    print("| perturb p \\ mass error e | " + " | ".join(f"{e:g}" for e in masses) + " |")
    print("|---" * (len(masses) + 1) + "|")
    for p in perturbs:
        row = []
        for e in masses:
            if p == 0 and e == 0:
                row.append("1 (nominal)")
                continue
            res = pm.robustness(sol, ctl, samples=samples, perturb=p, mass_error=e, seed=1, workers=workers)
            row.append(f"{res.fraction:.2f}")
        print(f"| {p:g} | " + " | ".join(row) + " |")
    print("\ncorner cases (no draws): every q offset by +p, every mass and inertia scaled by 1 + e\n")
    print("| p | e | final max |q - q*| | ok |\n|---|---|---|---|")
    for p, e in ((0.02, 0.05), (0.05, 0.05), (0.1, 0.05), (0.02, -0.05), (0.2, 0.0)):
        res = pm.robustness(sol, ctl, perturb=p, mass_error=abs(e), workers=1) if e >= 0 else None
        if res is None:
            x0 = np.concatenate([sol.q_at(0.0) + p, sol.v_at(0.0)])
            traj = pm.simulate(sol, ctl, x0=x0, chain=tracking.perturbed_chain(sol.chain, 1 + e))
            eq, ok = traj.final_error[0], traj.final_error[0] <= 0.01 and traj.final_error[1] <= 0.05
        else:
            eq, ok = res.samples[0].error_q, res.samples[0].ok
        print(f"| {p:g} | {e:+g} | {eq:.2e} | {'yes' if ok else 'no'} |")
    print("\nuneven mass errors (link 1 factor, link 2 factor), no offset\n")
    print("| factors | status | final max |q - q*| |\n|---|---|---|")
    for sc in ((1.01, 0.99), (0.99, 1.01), (1.02, 0.98), (0.98, 1.02), (1.05, 0.95), (0.95, 1.05)):
        traj = pm.simulate(sol, ctl, chain=tracking.perturbed_chain(sol.chain, sc))
        print(f"| {sc} | {traj.status} | {traj.final_error[0]:.2e} |")


def _weights(samples: int, workers: int) -> None:
    sol = pm.load(ACROBOT)
    print(f"fraction of {samples} samples (no offset, mass error 0.02 per link) by weights Q = diag(a, a, b, b), R = r\n")
    print("| a | b | r | fraction | goal-case final |q - q*| |\n|---|---|---|---|---|")
    for a, b, r in ((10, 1, 1), (1, 1, 1), (100, 10, 1), (10, 1, 100), (1, 1, 100), (0.1, 0.1, 1)):
        ctl = pm.stabilize(sol, Q=[a, a, b, b], R=[r])
        res = pm.robustness(sol, ctl, samples=samples, mass_error=0.02, seed=1, workers=workers)
        corner = pm.robustness(sol, ctl, perturb=0.02, mass_error=0.05, workers=1)
        print(f"| {a:g} | {b:g} | {r:g} | {res.fraction:.2f} | {corner.samples[0].error_q:.2e} |")


def _cartpole() -> None:
    import dataclasses

    chain = pm.Chain([0.0, 1.0], [1.0, 1.0], [0.0, 0.5], [0.0, 1.0 / 12.0], joint_types="PR", actuated=[True, False])
    problem = pm.Problem(name="cartpole-min-time", chain=chain, q0=[0.0, 0.0], v0=[0.0, 0.0],
                         qf=[np.nan, np.pi], vf=[0.0, 0.0], tf_bounds=(0.5, 10.0),
                         u_bounds=([-5.0, -5.0], [5.0, 5.0]), effort_weights=[0.0], time_weight=1.0)
    t0 = time.perf_counter()
    sol = pm.solve(problem, method="ode", n=16, segments=8, guess="linear", bounds="everywhere", refine=True,
                   max_rounds=12, max_nodes=3000, time_budget=240)
    print(f"cart-pole minimum time: certified {sol.certified}, tf {sol.tf:.6g}, {sol.t.size} nodes, "
          f"{time.perf_counter() - t0:.0f} s\n")
    ctl0 = pm.stabilize(sol)
    slow = ctl0.goal_eigenvalues[np.argmax(ctl0.goal_eigenvalues.real)]
    print(f"goal LQR (Q = diag(10, 10, 1, 1), R = 1): slowest closed-loop eigenvalue {slow:.3g}\n")
    print("tracking with 0.02 rad / m on both coordinates and every mass 5 % heavier, the force clipped to "
          "|u| <= 5 (1 + margin); errors at tf + settle (cart x, pole angle)\n")
    print("| margin | settle | status | max \\|u\\| | final \\|x - x*\\| | final \\|theta - theta*\\| | "
          "final max \\|v - v*\\| | ok |\n|---|---|---|---|---|---|---|---|")
    for margin in (0.0, 0.02, 0.05, 0.1, 0.2, math.inf):
        lim = 5.0 * (1 + margin)
        s = dataclasses.replace(sol, problem=dataclasses.replace(sol.problem, u_bounds=([-lim, -lim], [lim, lim])))
        ctl = pm.stabilize(s)
        x0 = np.concatenate([s.q_at(0.0) + 0.02, s.v_at(0.0)])
        for settle in (3.0, 6.0):
            traj = pm.simulate(s, ctl, x0=x0, chain=tracking.perturbed_chain(s.chain, 1.05), t_end=s.tf + settle)
            e = traj.tracking_error()[-1] if traj.success else np.full(4, np.inf)
            ok = traj.success and np.max(np.abs(e[:2])) <= tracking.DEFAULT_TOL_Q and \
                np.max(np.abs(e[2:])) <= tracking.DEFAULT_TOL_V
            print(f"| {margin:g} | {settle:g} | {traj.status[:40]} | {np.max(np.abs(traj.u[:, 0])):.3g} | "
                  f"{abs(e[0]):.2e} | {abs(e[1]):.2e} | {np.max(np.abs(e[2:])):.2e} | {'yes' if ok else 'no'} |")


def _damping() -> None:
    sol = pm.load(ACROBOT)
    ctl = pm.stabilize(sol)
    print("the acrobot optimum (an undamped model) on plants with viscous damping b on both joints, no offset\n")
    print("| b | closed loop | final max \\|q - q*\\| | open loop final max \\|q - q_f\\| |\n|---|---|---|---|")
    for b in (0.001, 0.003, 0.01, 0.03, 0.1):
        plant = tracking.perturbed_chain(sol.chain, 1.0, damping=[b, b])
        closed = pm.simulate(sol, ctl, chain=plant)
        opened = pm.simulate(sol, None, chain=plant, t_end=sol.tf + 3.0)
        print(f"| {b:g} | {closed.status[:32]} | {closed.final_error[0]:.2e} | "
              f"{np.abs(opened.q[-1] - [math.pi, 0.0]).max():.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default="timing,funnel,weights,cartpole,damping")
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    parts = set(args.only.split(","))
    if "timing" in parts:
        _timing(args.workers)
        print()
    if "funnel" in parts:
        _funnel(args.samples, args.workers)
        print()
    if "weights" in parts:
        _weights(args.samples, args.workers)
        print()
    if "cartpole" in parts:
        _cartpole()
        print()
    if "damping" in parts:
        _damping()


if __name__ == "__main__":
    main()
