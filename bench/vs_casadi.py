"""pmoc-rs against CasADi on the same NLP: same rows, scaling, layout, start point, bounds, Ipopt.

Run::

    python bench/vs_casadi.py                 # acrobot, 3crobot, 3crobot-l; pmoc and dae; n = 64
    python bench/vs_casadi.py --problems acrobot --n 32 --repeat 3
    python bench/vs_casadi.py --problems 3crobot --methods ode --n 16 --segments 8 --repeat 1

What is compared (one run prints everything):

- *Ours*: ``pmoc_rs.solve.build_core`` (Rust ``NlpCore``) + its Jacobian/Hessian structures
  (setup), then ``pmoc_rs._ipopt.run_ipopt`` (cyipopt, exact Hessian from Rust).
- *CasADi*: the identical NLP written in CasADi SX (:func:`casadi_nlp`): the decision vector
  ``z = [Q (N d) | V (N d, ode) | U (N n_act) | tf | p]`` node-major (``layout.rs``), rows of
  ``rust/src/transcription/nlp/`` with its exact scalings (``pmoc``:
  ``(s/2) G_tau (L_q + u) + (D_tau^T G_tau - B) L_v``; ``dae``: ``D_tau L_v - (s/2)(L_q + u)``;
  ``ode``: ``D_tau q - (s/2) V`` and ``D_tau V - (s/2) M^{-1}(u - B v + L_q - L_vq v)`` with
  ``casadi.solve`` on the symbolic mass matrix; boundary rows ``l(-1) q - q0``,
  ``l(-1) D_tau q - (s/2) v0``, ``l(1) q - qf``, ``l(1) D_tau q - (s/2) vf`` (``ode``:
  ``l V - v``); design equalities), cost ``(s/2) sum_i w_i |U_i|^2``; with ``--segments K``
  every segment's rows with ``s`` replaced by ``f_k s`` and the junction rows (continuity of
  ``q``, momentum matching; ``ode``: continuity of ``V``). ``D_tau, G_tau, B, w, l(+-1)`` are taken from ``pm.Grid``; the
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
import sys
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

import pmoc_rs as pm
from pmoc_rs import problems as _problems
from pmoc_rs._ipopt import run_ipopt
from pmoc_rs.solve import build_core, initial_point, variable_bounds

PROBLEMS = ("acrobot", "3crobot", "3crobot-l")
METHODS = ("pmoc", "dae")                 # the default comparison of main()
SUPPORTED_METHODS = ("pmoc", "dae", "ode")  # what casadi_nlp transcribes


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


def _segment_bounds(segments: Any) -> List[float]:
    """Segment bounds as fractions of ``tf`` (``None``/1: one polynomial, ``K``: ``K`` equal
    segments, or explicit bounds), exactly as ``build_core(..., segments=...)`` reads them."""
    from pmoc_rs.solve import segment_fractions

    return [float(x) for x in segment_fractions(segments)]


def casadi_nlp(problem: Any, method: str, n: int, grid: str = "chebyshev-lobatto",
               metric: str = "gauss", segments: Any = None, velocities: bool = True) -> Dict[str, Any]:
    """The NLP of ``build_core(problem, method, n, grid, metric, segments=segments)`` in CasADi SX:
    ``{'x', 'f', 'g'}``, with the layout of ``rust/src/transcription/layout.rs``.

    Decision vector (node-major blocks, nodes numbered segment by segment, ``K`` segments of ``n``
    nodes, ``N = K n``): ``z = [Q (N d) | V (N d, ode only) | U (N n_act) | tf (if free) | p]``
    (no phase scales: fixed segment boundaries). Rows, segment ``k`` covering the fraction
    ``f_k`` of ``[0, tf]``, ``h_k = (s/2) f_k``, ``v = 2 X / (f_k s)``, ``X = D_tau Q``:

    - ``pmoc``: ``h_k G_tau (L_q + u - B v) + E L_v`` (``E = D_tau^T G_tau - B_nd``);
      ``dae``: ``D_tau L_v - h_k (L_q + u - B v)``;
      ``ode``: kinematic rows ``D_tau Q - h_k V`` (all ``N d``), then dynamic rows
      ``D_tau V - h_k a(q, V, u, p)``, ``a = M(q)^{-1} (u - B v + L_q - L_vq v)`` with ``M``,
      ``L_q``, ``L_vq v`` by CasADi's AD of the symbolic Lagrangian and ``casadi.solve`` on the
      symbolic ``M``; that is ``velocities=True`` (the default ``pmoc_rs.methods.Ode()``). The
      condensed ``ode`` (``velocities=False``, ``Ode("eliminated")``) has no ``V``: its rows
      are the dynamic rows with ``V = D_tau Q / h_k`` (no kinematic rows), its junctions and
      boundary rows those of ``dae``'s layout with velocity continuity
      ``l(1) D_tau Q_j / h_j - l(-1) D_tau Q_{j+1} / h_{j+1}`` for the momentum rows;
    - junctions ``j = 0..K-2`` (``2d`` rows each): ``l(1) Q_j - l(-1) Q_{j+1}``, then momentum
      matching ``L_v(end of j) - L_v(start of j+1)`` (``ode``: ``l(1) V_j - l(-1) V_{j+1}``);
    - boundary: ``l(-1) Q_0 - q0``, ``l(-1) D_tau Q_0 - h_0 v0`` (``ode``: ``l(-1) V_0 - v0``),
      ``l(1) Q_{K-1} - qf``, ``l(1) D_tau Q_{K-1} - h_{K-1} vf`` (``ode``: ``l(1) V_{K-1} - vf``),
      free (nan) entries with target 0 (their rows are unbounded in the solve);
    - design equalities ``c . p - rhs``.

    Cost ``sum_g (s/2) f_{seg(g)} w_i sum_a R_a U_ga^2 + time_weight * s``.

    Only uniform-rod chains (the paper's problems and ``chain-N``), without path constraints or
    soft goals, with fixed segment boundaries. Box bounds are variable bounds (``lbx``/``ubx``),
    not part of these functions.
    """
    import casadi as ca

    if method not in SUPPORTED_METHODS:
        raise ValueError(f"casadi_nlp supports methods {SUPPORTED_METHODS}, got {method!r}")
    chain = problem.chain
    density = chain.density
    if density is None:
        raise ValueError(f"casadi_nlp needs a uniform-rod chain, {problem.name!r} is not one")
    if problem.q_bounds is not None or problem.u_bounds is not None:
        raise ValueError("casadi_nlp does not model q_bounds / u_bounds")
    if problem.path_constraints or problem.soft_goal:
        raise ValueError("casadi_nlp does not model path constraints or soft goals")
    bounds = _segment_bounds(segments)
    frac = np.diff(np.asarray(bounds))
    nseg = len(frac)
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
    has_v = method == "ode" and bool(velocities)
    nn = n * nseg
    nu0 = nn * d * (2 if has_v else 1)                       # start of U
    nv = nu0 + nn * na + int(free) + npar
    z = ca.SX.sym("z", nv)
    Q = ca.reshape(z[: nn * d], d, nn).T                     # (N x d), Q[g, k] = z[g d + k]
    V = ca.reshape(z[nn * d: 2 * nn * d], d, nn).T if has_v else None
    U = ca.reshape(z[nu0: nu0 + nn * na], na, nn).T          # (N x na)
    s = z[nu0 + nn * na] if free else float(problem.tf_bounds[0])
    p = z[nu0 + nn * na + int(free):]
    damping = np.asarray(chain.damping, dtype=float)
    # One node's Lagrangian and its derivatives, then all nodes through a map.
    qs, vs, ps = ca.SX.sym("q", d), ca.SX.sym("v", d), ca.SX.sym("p", npar)
    lengths: List[Any] = [float(x) for x in chain.lengths]
    for r, i in enumerate(design):
        lengths[i] = ps[r]
    lag = rod_lagrangian(ca, qs, vs, lengths, gravity=float(chain.gravity), density=float(density))
    lq, lv = ca.gradient(lag, qs), ca.gradient(lag, vs)
    cols = []
    for k in range(d):
        cols.append(U[:, act.index(k)] if k in act else ca.SX.zeros(nn, 1))
    UF = ca.horzcat(*cols)                                   # (N x d), zero on passive joints
    seg = [slice(k * n, (k + 1) * n) for k in range(nseg)]
    h = [(s / 2) * float(frac[k]) for k in range(nseg)]
    D = ca.DM(dt)
    node_major = lambda m: ca.reshape(m.T, m.numel(), 1)    # noqa: E731  (rows g d + k)
    rows: List[Any] = []
    if method == "ode":
        us = ca.SX.sym("u", d)
        mass = ca.jacobian(lv, vs)
        rhs = us - ca.DM(damping) * vs + lq - ca.jtimes(lv, qs, vs)
        acc = ca.Function("a", [qs, vs, us, ps], [ca.solve(mass, rhs)])
        if not has_v:  # condensed: V = D_tau Q / h_k
            V = ca.vertcat(*[ca.mtimes(D, Q[seg[k], :]) / h[k] for k in range(nseg)])
        A = acc.map(nn)(Q.T, V.T, UF.T, ca.repmat(p, 1, nn)).T   # (N x d)
        dyn = [ca.mtimes(D, V[seg[k], :]) - h[k] * A[seg[k], :] for k in range(nseg)]
        if has_v:
            rows += [node_major(ca.mtimes(D, Q[seg[k], :]) - h[k] * V[seg[k], :]) for k in range(nseg)]
        rows += [node_major(r) for r in dyn]
    else:
        dl = ca.Function("dL", [qs, vs, ps], [lq, lv])
        X = ca.vertcat(*[ca.mtimes(D, Q[seg[k], :]) for k in range(nseg)])
        Vn = ca.vertcat(*[X[seg[k], :] * (2.0 / (float(frac[k]) * s)) for k in range(nseg)])
        lq_t, lv_t = dl.map(nn)(Q.T, Vn.T, ca.repmat(p, 1, nn))   # (d x N) each
        LQ, LV = lq_t.T, lv_t.T
        F = UF - Vn @ ca.DM(np.diag(damping)) if damping.any() else UF   # u - B v
        if method == "pmoc":
            gt = np.asarray(gr.metric(metric))
            G, E = ca.DM(gt), ca.DM(dt.T @ gt - np.asarray(gr.boundary_matrix()))
            for k in range(nseg):
                rows.append(node_major(h[k] * ca.mtimes(G, LQ[seg[k], :] + F[seg[k], :])
                                       + ca.mtimes(E, LV[seg[k], :])))
        else:
            for k in range(nseg):
                rows.append(node_major(ca.mtimes(D, LV[seg[k], :]) - h[k] * (LQ[seg[k], :] + F[seg[k], :])))
    L0, LF = ca.DM(l0).T, ca.DM(lf).T                        # (1 x n) rows
    L0d, LFd = ca.DM(l0 @ dt).T, ca.DM(lf @ dt).T
    for j in range(nseg - 1):
        rows.append((ca.mtimes(LF, Q[seg[j], :]) - ca.mtimes(L0, Q[seg[j + 1], :])).T)
        if method == "ode":
            rows.append((ca.mtimes(LF, V[seg[j], :]) - ca.mtimes(L0, V[seg[j + 1], :])).T)
        else:
            # Momentum matching: L_v at each side's end point, v = 2 (l D_tau Q) / (f s).
            pts = []
            for k, row, rowd in ((j, LF, LFd), (j + 1, L0, L0d)):
                qe = ca.mtimes(row, Q[seg[k], :]).T
                ve = ca.mtimes(rowd, Q[seg[k], :]).T * (2.0 / (float(frac[k]) * s))
                pts.append(dl(qe, ve, p)[1])
            rows.append(pts[0] - pts[1])
    q0, v0, qf, vf = (np.nan_to_num(np.asarray(a, float), nan=0.0)
                      for a in (problem.q0, problem.v0, problem.qf, problem.vf))
    first, last = seg[0], seg[-1]
    rows.append((ca.mtimes(L0, Q[first, :]) - ca.DM(q0).T).T)
    if has_v:
        rows.append((ca.mtimes(L0, V[first, :]) - ca.DM(v0).T).T)
    else:
        rows.append((ca.mtimes(L0d, Q[first, :]) - h[0] * ca.DM(v0).T).T)
    rows.append((ca.mtimes(LF, Q[last, :]) - ca.DM(qf).T).T)
    if has_v:
        rows.append((ca.mtimes(LF, V[last, :]) - ca.DM(vf).T).T)
    else:
        rows.append((ca.mtimes(LFd, Q[last, :]) - h[-1] * ca.DM(vf).T).T)
    for coef, rhs in problem.design_equalities:
        rows.append(ca.dot(ca.DM(list(coef)), p) - rhs)
    g = ca.vertcat(*rows)
    wn = np.concatenate([float(fk) * w for fk in frac])                  # f_seg w_i per node
    reff = np.asarray(problem.effort_weights, dtype=float)
    if reff.size == 0:
        reff = np.ones(na)
    f = (s / 2) * ca.dot(ca.DM(wn), ca.mtimes(U * U, ca.DM(reff))) + float(problem.time_weight) * s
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


def setup_point(name: str, method: str, n: int, segments: Any = None) -> Tuple[Any, np.ndarray, np.ndarray, np.ndarray]:
    """Problem, our start point (guess "paper") and bounds."""
    problem = _problems.get(name)
    guess = _problems.initial_guess(problem, "paper")
    core = build_core(problem, method, n, "chebyshev-lobatto", "gauss", segments=segments)
    z0 = initial_point(core, problem, guess)
    lb, ub = variable_bounds(core, problem)
    return problem, z0, lb, ub


def run_ours(problem: Any, method: str, n: int, z0, lb, ub, opts, repeat: int, long_s: float,
             segments: Any = None) -> Dict[str, Any]:
    def build():
        core = build_core(problem, method, n, "chebyshev-lobatto", "gauss", segments=segments)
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


def run_casadi(problem: Any, method: str, n: int, z0, lb, ub, opts, repeat: int, long_s: float,
               segments: Any = None) -> Dict[str, Any]:
    import casadi as ca

    def build():
        nlp = casadi_nlp(problem, method, n, segments=segments)
        return ca.nlpsol("solver", "ipopt", nlp, {"ipopt": dict(opts), "print_time": False})

    setup, solver = _best(build, repeat)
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
    ap.add_argument("--n", type=int, default=64, help="nodes (per segment with --segments)")
    ap.add_argument("--segments", type=int, default=1, help="K equal segments of n nodes each")
    ap.add_argument("--tol", type=float, default=1e-8)
    ap.add_argument("--max-iter", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=3, help="best of k (solves longer than --long run once)")
    ap.add_argument("--long", type=float, default=5.0)
    args = ap.parse_args(argv)
    import casadi as ca

    opts = ipopt_options(args.tol, args.max_iter)
    bad = [m for m in args.methods if m not in SUPPORTED_METHODS]
    if bad:
        ap.error(f"--methods: {bad} not among {SUPPORTED_METHODS}")
    seg_note = f" x {args.segments} segments" if args.segments > 1 else ""
    print(f"# pmoc-rs vs CasADi {ca.__version__} (SX, exact Hessian), n = {args.n}{seg_note}, "
          f"Ipopt tol = {args.tol:g}, max_iter = {args.max_iter}, mumps; best of {args.repeat} "
          f"(solves > {args.long:g} s: once)")
    print(f"# {provenance()}")
    results = []
    for name in args.problems:
        for method in args.methods:
            problem, z0, lb, ub = setup_point(name, method, args.n, args.segments)
            ours = run_ours(problem, method, args.n, z0, lb, ub, opts, args.repeat, args.long, args.segments)
            cas = run_casadi(problem, method, args.n, z0, lb, ub, opts, args.repeat, args.long, args.segments)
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
