"""pmoc-rs against CasADi on the same NLP: same rows, scaling, layout, start point, bounds, Ipopt.

Run::

    python bench/vs_casadi.py                 # acrobot, 3crobot, 3crobot-l; pmoc and dae; n = 64
    python bench/vs_casadi.py --problems acrobot --n 32 --repeat 3

What is compared (one run prints everything):

- *Ours*: ``pmoc_rs.solve.build_core`` (Rust ``NlpCore``) + its Jacobian/Hessian structures
  (setup), then ``pmoc_rs._ipopt.run_ipopt`` (cyipopt, exact Hessian from Rust).
- *CasADi*: the identical NLP written in CasADi SX (:func:`casadi_nlp`): the decision vector
  ``z = [Q (N d) | U (N n_act) | tf | p]`` node-major, rows of ``rust/src/transcription/nlp.rs``
  with its exact scalings (``pmoc``: ``(s/2) G_tau (L_q + u) + (D_tau^T G_tau - B) L_v``;
  ``dae``: ``D_tau L_v - (s/2)(L_q + u)``; boundary rows ``l(-1) q - q0``,
  ``l(-1) D_tau q - (s/2) v0``, ``l(1) q - qf``, ``l(1) D_tau q - (s/2) vf``; design equalities),
  cost ``(s/2) sum_i w_i |U_i|^2``. ``D_tau, G_tau, B, w, l(+-1)`` are taken from ``pm.Grid``; the
  Lagrangian is the uniform-rod chain of ``docs/problems.md`` written symbolically from the centre-of-mass
  positions (velocities by symbolic differentiation), design lengths (masses and inertias
  following them) included. CasADi's own AD gives the exact Hessian; ``casadi.nlpsol('ipopt')``.
- Same start point (our ``initial_point`` for guess ``"paper"``), same bounds, same Ipopt options
  (``tol``, ``max_iter``, ``linear_solver=mumps``, ``print_level=0``, ``honor_original_bounds=yes``).

Timings: setup (ours: build_core + structures; CasADi: symbolic construction + ``nlpsol``),
total solve wall time, evaluation time (ours: time inside the Rust callbacks including the
Python crossing, ``IpoptResult.callbacks_s``; CasADi: the sum of its ``t_wall_nlp_*`` stats,
which include ``nlp_grad``, its final multiplier computation). The optimum check compares the
objectives Ipopt reports (``obj_val`` / ``f``) and the final iterates.
Best of ``--repeat`` runs for each timing (the machine is shared); solves longer than
``--long`` seconds are run once.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

import pmoc_rs as pm
from pmoc_rs import problems as _problems
from pmoc_rs._ipopt import run_ipopt
from pmoc_rs.solve import build_core, initial_point, variable_bounds

PROBLEMS = ("acrobot", "3crobot", "3crobot-l")
METHODS = ("pmoc", "dae")


# --------------------------------------------------------------------------------------------
# The CasADi NLP
# --------------------------------------------------------------------------------------------



from _common import provenance  # noqa: E402  (bench/ is on sys.path when run as a script)

def rod_lagrangian(ca: Any, q: Any, v: Any, lengths: Sequence[Any], gravity: float = 1.0,
                   density: float = 1.0) -> Any:
    """``L = T - V`` of a chain of uniform slender rods (docs/problems.md), symbolically.

    ``phi_i = q_1 + ... + q_i``; centre of mass of link ``i``:
    ``x_i = sum_{j<i} l_j sin phi_j + (l_i/2) sin phi_i``, ``y_i = -sum_{j<i} l_j cos phi_j - (l_i/2) cos phi_i``;
    ``m_i = rho l_i``, ``I_i = m_i l_i^2 / 12``; velocities ``d com_i / dt = (d com_i / dq) v``
    (``casadi.jtimes``), ``T = sum m_i |com_i'|^2 / 2 + I_i (phi_i')^2 / 2``, ``V = sum m_i g y_i``.
    """
    d = q.shape[0]
    phi = [ca.sum1(q[: i + 1]) for i in range(d)]
    omega = [ca.sum1(v[: i + 1]) for i in range(d)]
    kin, pot = 0, 0
    for i in range(d):
        li = lengths[i]
        m = density * li
        inertia = m * li * li / 12.0
        x = sum(lengths[j] * ca.sin(phi[j]) for j in range(i)) + 0.5 * li * ca.sin(phi[i])
        y = -sum(lengths[j] * ca.cos(phi[j]) for j in range(i)) - 0.5 * li * ca.cos(phi[i])
        com = ca.vertcat(x, y)
        vel = ca.jtimes(com, q, v)
        kin = kin + 0.5 * m * ca.dot(vel, vel) + 0.5 * inertia * omega[i] ** 2
        pot = pot + m * gravity * y
    return kin - pot


def casadi_nlp(problem: Any, method: str, n: int, grid: str = "chebyshev-lobatto",
               metric: str = "gauss") -> Dict[str, Any]:
    """The NLP of ``NlpCore(problem, method, metric, grid, n)`` in CasADi SX: ``{'x', 'f', 'g'}``.

    Only uniform-rod chains without coordinate/torque bounds are supported (the paper's problems
    and ``chain-N``); ``method`` is ``"pmoc"`` or ``"dae"``.
    """
    import casadi as ca

    if method not in METHODS:
        raise ValueError(f"casadi_nlp supports methods {METHODS}, got {method!r}")
    chain = problem.chain
    density = chain.density
    if density is None:
        raise ValueError(f"casadi_nlp needs a uniform-rod chain, {problem.name!r} is not one")
    if problem.q_bounds is not None or problem.u_bounds is not None:
        raise ValueError("casadi_nlp does not model q_bounds / u_bounds")
    gr = pm.Grid(n, grid)
    dt = np.asarray(gr.differentiation_matrix())
    w = np.asarray(gr.quadrature_weights())
    l0 = np.asarray(gr.evaluation_row(-1.0))
    lf = np.asarray(gr.evaluation_row(1.0))
    d = int(chain.n_links)
    act = [k for k in range(d) if bool(chain.actuated[k])]
    na = len(act)
    design = list(problem.design)
    npar = len(design)
    free = bool(problem.free_tf)
    nv = n * d + n * na + int(free) + npar
    z = ca.SX.sym("z", nv)
    Q = ca.reshape(z[: n * d], d, n).T                      # (n x d), Q[i, k] = z[i d + k]
    U = ca.reshape(z[n * d: n * d + n * na], na, n).T       # (n x na)
    s = z[n * d + n * na] if free else float(problem.tf_bounds[0])
    p = z[n * d + n * na + int(free):]
    # One node's Lagrangian and its gradients, then all nodes through a map.
    qs, vs, ps = ca.SX.sym("q", d), ca.SX.sym("v", d), ca.SX.sym("p", npar)
    lengths: List[Any] = [float(x) for x in chain.lengths]
    for r, i in enumerate(design):
        lengths[i] = ps[r]
    lag = rod_lagrangian(ca, qs, vs, lengths, gravity=float(chain.gravity),
                         density=float(density))
    dl = ca.Function("dL", [qs, vs, ps], [ca.gradient(lag, qs), ca.gradient(lag, vs)])
    X = ca.mtimes(ca.DM(dt), Q)
    V = X * (2.0 / s)
    lq_t, lv_t = dl.map(n)(Q.T, V.T, ca.repmat(p, 1, n))   # (d x n) each
    LQ, LV = lq_t.T, lv_t.T
    cols = []
    for k in range(d):
        cols.append(U[:, act.index(k)] if k in act else ca.SX.zeros(n, 1))
    UF = ca.horzcat(*cols)
    if method == "pmoc":
        gt = np.asarray(gr.metric(metric))
        e = dt.T @ gt - np.asarray(gr.boundary_matrix())
        R = (s / 2) * ca.mtimes(ca.DM(gt), LQ + UF) + ca.mtimes(ca.DM(e), LV)
    else:
        R = ca.mtimes(ca.DM(dt), LV) - (s / 2) * (LQ + UF)
    rows = [ca.reshape(R.T, n * d, 1)]
    q0, v0, qf, vf = (np.asarray(a, float) for a in (problem.q0, problem.v0, problem.qf, problem.vf))
    l0d, lfd = ca.DM(l0 @ dt).T, ca.DM(lf @ dt).T
    rows.append((ca.mtimes(ca.DM(l0).T, Q) - ca.DM(q0).T).T)
    rows.append((ca.mtimes(l0d, Q) - (s / 2) * ca.DM(v0).T).T)
    rows.append((ca.mtimes(ca.DM(lf).T, Q) - ca.DM(qf).T).T)
    rows.append((ca.mtimes(lfd, Q) - (s / 2) * ca.DM(vf).T).T)
    for coef, rhs in problem.design_equalities:
        rows.append(ca.dot(ca.DM(list(coef)), p) - rhs)
    g = ca.vertcat(*rows)
    f = (s / 2) * ca.dot(ca.DM(w), ca.sum2(U * U))
    return {"x": z, "f": f, "g": g}


def ipopt_options(tol: float, max_iter: int) -> Dict[str, Any]:
    """The Ipopt options given to both solvers."""
    return {"tol": tol, "max_iter": max_iter, "linear_solver": "mumps", "print_level": 0,
            "honor_original_bounds": "yes", "sb": "yes", "hessian_approximation": "exact"}


# --------------------------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------------------------

def _best(f, k: int) -> Tuple[float, Any]:
    best, out = math.inf, None
    for _ in range(k):
        t0 = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t0)
    return best, out


def setup_point(name: str, method: str, n: int) -> Tuple[Any, np.ndarray, np.ndarray, np.ndarray]:
    """Problem, our start point (guess "paper") and bounds."""
    problem = _problems.get(name)
    guess = _problems.initial_guess(problem, "paper")
    core = build_core(problem, method, n, "chebyshev-lobatto", "gauss")
    z0 = initial_point(core, problem, guess)
    lb, ub = variable_bounds(core, problem)
    return problem, z0, lb, ub


def run_ours(problem: Any, method: str, n: int, z0, lb, ub, opts, repeat: int, long_s: float) -> Dict[str, Any]:
    def build():
        core = build_core(problem, method, n, "chebyshev-lobatto", "gauss")
        core.jacobian_structure()
        core.hessian_structure()
        return core

    setup, core = _best(build, repeat)
    runs = []
    for r in range(repeat):
        res = run_ipopt(core, z0, lb, ub, opts)
        runs.append(res)
        if res.ipopt_s > long_s:
            break
    best = min(runs, key=lambda x: x.ipopt_s)
    return {"setup": setup, "solve": best.ipopt_s, "eval": min(x.callbacks_s for x in runs),
            "iter": best.iterations, "status": best.status, "cost": best.obj,
            "x": best.x, "runs": len(runs)}


def run_casadi(problem: Any, method: str, n: int, z0, lb, ub, opts, repeat: int, long_s: float) -> Dict[str, Any]:
    import casadi as ca

    def build():
        nlp = casadi_nlp(problem, method, n)
        return ca.nlpsol("solver", "ipopt", nlp, {"ipopt": dict(opts), "print_time": False})

    setup, solver = _best(build, repeat)
    m = None
    runs = []
    for r in range(repeat):
        t0 = time.perf_counter()
        sol = solver(x0=z0, lbx=lb, ubx=ub, lbg=0, ubg=0)
        wall = time.perf_counter() - t0
        st = solver.stats()
        ev = sum(v for k, v in st.items() if k.startswith("t_wall_nlp_") and isinstance(v, float))
        runs.append({"solve": wall, "eval": ev, "iter": int(st["iter_count"]), "status": st["return_status"],
                     "cost": float(sol["f"]), "x": np.asarray(sol["x"]).ravel(),
                     "eval_keys": sorted(k for k in st if k.startswith("t_wall_nlp_"))})
        if wall > long_s:
            break
    best = min(runs, key=lambda x: x["solve"])
    best["eval"] = min(x["eval"] for x in runs)
    best["setup"] = setup
    best["runs"] = len(runs)
    return best


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--problems", nargs="+", default=list(PROBLEMS))
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--tol", type=float, default=1e-8)
    ap.add_argument("--max-iter", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=3, help="best of k (solves longer than --long run once)")
    ap.add_argument("--long", type=float, default=5.0)
    args = ap.parse_args(argv)
    import casadi as ca

    opts = ipopt_options(args.tol, args.max_iter)
    print(f"# pmoc-rs vs CasADi {ca.__version__} (SX, exact Hessian), n = {args.n}, "
          f"Ipopt tol = {args.tol:g}, max_iter = {args.max_iter}, mumps; best of {args.repeat} "
          f"(solves > {args.long:g} s: once)")
    print(f"# {provenance()}")
    results = []
    for name in args.problems:
        for method in args.methods:
            problem, z0, lb, ub = setup_point(name, method, args.n)
            ours = run_ours(problem, method, args.n, z0, lb, ub, opts, args.repeat, args.long)
            cas = run_casadi(problem, method, args.n, z0, lb, ub, opts, args.repeat, args.long)
            rel = abs(ours["cost"] - cas["cost"]) / max(abs(cas["cost"]), 1e-300)
            dz = float(np.max(np.abs(ours["x"] - cas["x"])))
            results.append((name, method, ours, cas, rel, dz))
            print(f"check {name:9s} {method:4s}: ours {ours['status']} it {ours['iter']} J {ours['cost']:.10g} | "
                  f"casadi {cas['status']} it {cas['iter']} J {cas['cost']:.10g} | rel dJ {rel:.1e} "
                  f"{'OK' if rel <= 1e-6 else 'DIFFERENT'} | max|dz| {dz:.1e}", flush=True)
    print(f"# CasADi evaluation stats summed: {', '.join(results[0][3]['eval_keys'])}")
    print()
    hdr = ("| problem | method | it. ours / CasADi | setup ours [s] | setup CasADi [s] | setup ratio | "
           "solve ours [s] | solve CasADi [s] | eval ours [s] | eval CasADi [s] | eval ratio | "
           "total ratio (setup+solve) |")
    print(hdr)
    print("|" + "|".join(["---"] * (hdr.count("|") - 1)) + "|")
    for name, method, o, c, rel, dz in results:
        tot_o, tot_c = o["setup"] + o["solve"], c["setup"] + c["solve"]
        print(f"| {name} | {method} | {o['iter']} / {c['iter']} | {o['setup']:.4f} | {c['setup']:.3f} | "
              f"{o['setup'] / c['setup']:.3f} | {o['solve']:.3f} | {c['solve']:.3f} | {o['eval']:.3f} | "
              f"{c['eval']:.3f} | {o['eval'] / c['eval']:.2f} | {tot_o / tot_c:.2f} |")
    print()
    print("| problem | method | eval/it ours [ms] | eval/it CasADi [ms] | non-eval/it ours [ms] | non-eval/it CasADi [ms] |")
    print("|---|---|---|---|---|---|")
    for name, method, o, c, rel, dz in results:
        io, ic = max(o["iter"], 1), max(c["iter"], 1)
        print(f"| {name} | {method} | {1e3 * o['eval'] / io:.2f} | {1e3 * c['eval'] / ic:.2f} | "
              f"{1e3 * (o['solve'] - o['eval']) / io:.2f} | {1e3 * (c['solve'] - c['eval']) / ic:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
