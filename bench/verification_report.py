"""Writes docs/verification.md and docs/figures/{convergence,certificates}.png.

Run from the repository root: ``python bench/verification_report.py`` (about 10 minutes on
2 cores; ``--reuse-convergence FILE.json`` reuses a ``bench/convergence.py --json`` run).
Every number in the document is measured by this script on this machine.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from typing import Any, Dict, List

import numpy as np

import pmoc_rs as pm
from pmoc_rs.verify import dmoc_momentum_drift, momentum_drift, simulate_step, symplectic_defect

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import convergence  # noqa: E402

DOCS = "docs"
FIG = os.path.join(DOCS, "figures")


def _f(x: Any, fmt: str = ".2e") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-" if x is None or math.isnan(x) else "inf"
    return format(x, fmt)


# --------------------------------------------------------------------------------------------
def certificates(max_iter: int = 500) -> List[Dict[str, Any]]:
    rows = []
    for prob in ("acrobot", "3crobot", "3crobot-l"):
        for method, metric, n in (("pmoc", "gauss", 64), ("dae", "gauss", 64), ("ode", "gauss", 64),
                                  ("galerkin", "gauss", 64), ("dmoc", "-", 256)):
            t0 = time.perf_counter()
            s = pm.solve(prob, method=method, n=n, metric=metric if method == "pmoc" else "gauss",
                         guess="paper", max_iter=max_iter)
            solve_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            c = pm.verify(s)
            rows.append({"problem": prob, "method": method if method != "pmoc" else "pmoc (gauss)", "n": n,
                         "status": s.status, "iterations": s.iterations, "cost": s.cost, "tf": s.tf,
                         "params": s.params, "cert": c.to_dict(), "solve_s": solve_s,
                         "verify_s": time.perf_counter() - t0})
            print(f"  {prob} {method} n={n}: {s.status}, cost {s.cost:.4g}, residual {c.residual_rel:.2e}", flush=True)
    return rows


def certificates_table(rows) -> str:
    out = ["| problem | method | n | Ipopt status (it.) | cost (stored) | cost (recomputed) | tf | params | "
           "boundary err | off-grid rel. residual | node rel. residual | replay max dq [0, tf/2] | [0, tf] | "
           "certified |", "|" + "---|" * 14]
    for r in rows:
        c = r["cert"]
        params = ", ".join(f"{k}={v:.3f}" for k, v in r["params"].items()) or "-"
        out.append(f"| {r['problem']} | {r['method']} | {r['n']} | {r['status']} ({r['iterations']}) | "
                   f"{r['cost']:.4f} | {_f(c['cost_recomputed'], '.4f')} | {r['tf']:.3f} | {params} | "
                   f"{_f(c['boundary_error'])} | {_f(c['residual_rel'])} | {_f(c['residual_nodes_rel'])} | "
                   f"{_f(c['replay_half'])} | {_f(c['replay_full'])} | {'yes' if c['certified'] else 'no'} |")
    return "\n".join(out)


# --------------------------------------------------------------------------------------------
def conservation() -> List[Dict[str, Any]]:
    prob = pm.problems.get("cart-double-pendulum")
    opts = dict(guess="linear", tol=1e-10, constr_viol_tol=1e-13, acceptable_constr_viol_tol=1e-13, max_iter=1000)
    rows = []
    for method, metric, n in (("pmoc", "gauss", 16), ("pmoc", "lobatto", 16), ("pmoc", "quadrature", 16),
                              ("dae", "gauss", 16), ("galerkin", "gauss", 16), ("ode", "gauss", 16),
                              ("dmoc", "-", 64)):
        s = pm.solve(prob, method=method, metric=metric if metric != "-" else "gauss", n=n, **opts)
        d = momentum_drift(s, 0)
        row = {"method": method, "metric": metric, "n": n, "status": s.status, "nodal_rel": d["rel"],
               "ends_abs": d["ends"], "cart_range": float(np.ptp(s.q[:, 0]))}
        if method == "dmoc":
            row["discrete_rel"] = dmoc_momentum_drift(s, 0)["rel"]
        rows.append(row)
    return rows


def conservation_table(rows) -> str:
    out = ["| method | metric | n | status | max_i \\|p_x(t_i) - p_x(0)\\| / max \\|p\\| (nodes) | \\|p_x(tf) - p_x(0)\\| | "
           "dmoc discrete momentum drift (rel.) | cart travel |", "|" + "---|" * 8]
    for r in rows:
        out.append(f"| {r['method']} | {r['metric']} | {r['n']} | {r['status']} | {_f(r['nodal_rel'])} | "
                   f"{_f(r['ends_abs'])} | {_f(r.get('discrete_rel', math.nan))} | {r['cart_range']:.3f} |")
    return "\n".join(out)


# --------------------------------------------------------------------------------------------
SYMP_N = (4, 5, 6, 8, 12)


def symplecticity() -> Dict[str, Any]:
    pend = pm.Chain.uniform_rods([1.0])
    dbl = pm.Chain.uniform_rods([1.0, 1.0])
    det = {}
    for grid in ("chebyshev-lobatto", "legendre-lobatto"):
        for label, method, metric in (("gauss", "pmoc", "gauss"), ("lobatto", "pmoc", "lobatto"),
                                      ("quadrature", "pmoc", "quadrature"), ("galerkin", "galerkin", "gauss")):
            vals = []
            for n in SYMP_N:
                _, _, J = simulate_step(pend, [1.0], [0.0], 0.0, 3.0, n=n, metric=metric, method=method, grid=grid)
                vals.append(float(np.linalg.det(J) - 1.0))
            det[(grid, label)] = vals
    two = {}
    u = lambda n: 0.1 * np.sin(0.7 * np.arange(2 * n)).reshape(n, 2)  # noqa: E731
    for label, method, metric in (("gauss", "pmoc", "gauss"), ("lobatto", "pmoc", "lobatto"),
                                  ("quadrature", "pmoc", "quadrature"), ("galerkin", "galerkin", "gauss")):
        vals = []
        for n in SYMP_N:
            _, _, J = simulate_step(dbl, [0.4, -0.3], [0.1, 0.2], u(n), 1.5, n=n, metric=metric, method=method)
            vals.append(symplectic_defect(J))
        two[label] = vals
    return {"det": det, "two": two}


def symplecticity_tables(s) -> str:
    head = "| grid | scheme | " + " | ".join(f"N = {n}" for n in SYMP_N) + " |"
    sep = "|" + "---|" * (2 + len(SYMP_N))
    out = ["Pendulum (one uniform rod), h = 3, q0 = 1, p0 = 0, u = 0: det(dPhi) - 1.", "", head, sep]
    for (grid, label), vals in s["det"].items():
        out.append(f"| {grid} | {label} | " + " | ".join(f"{v:.1e}" for v in vals) + " |")
    out += ["", "docs/theory.md (initial condition not stated): 8e-2, 5e-3, 6e-4, 4e-5, 4e-8 at N = 4, 5, 6, 8, 12.", "",
            "Double pendulum (two unit rods), h = 1.5, q0 = (0.4, -0.3), p0 = (0.1, 0.2), nodal control "
            "0.1 sin(0.7 k), chebyshev-lobatto: max |dPhi^T J dPhi - J|.", "",
            "| scheme | " + " | ".join(f"N = {n}" for n in SYMP_N) + " |", "|" + "---|" * (1 + len(SYMP_N))]
    for label, vals in s["two"].items():
        out.append(f"| {label} | " + " | ".join(f"{v:.1e}" for v in vals) + " |")
    return "\n".join(out)


def certificates_figure(rows, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4))
    labels = [f"{r['problem']}\n{r['method']}" for r in rows]
    ax.bar(range(len(rows)), [max(r["cert"]["residual_rel"] or 0, 1e-16) for r in rows],
           color=["tab:green" if r["cert"]["certified"] else "tab:red" for r in rows])
    ax.axhline(1e-6, color="k", ls="--", lw=1, label="tol 1e-6")
    ax.set_yscale("log")
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels(labels, rotation=90, fontsize=7)
    ax.set_ylabel("off-grid relative residual")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------------------------
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reuse-convergence", metavar="FILE.json")
    ap.add_argument("--quick", action="store_true",
                    help="certificates with max_iter=100 and the quick convergence levels (n <= 32, K <= 64)")
    args = ap.parse_args()
    max_iter = 100 if args.quick else 500
    os.makedirs(FIG, exist_ok=True)
    t_all = time.perf_counter()
    print("symplecticity", flush=True)
    symp = symplecticity()
    print("conservation", flush=True)
    cons = conservation()
    print("certificates", flush=True)
    certs = certificates(max_iter)
    certificates_figure(certs, os.path.join(FIG, "certificates.png"))
    print("convergence", flush=True)
    if args.reuse_convergence:
        with open(args.reuse_convergence) as fh:
            conv = json.load(fh)
    else:
        conv = convergence.run(quick=args.quick)
    convergence.plot(conv, os.path.join(FIG, "convergence.png"))
    total = time.perf_counter() - t_all
    md = f"""# Verification

Produced by `python bench/verification_report.py{" --quick" if args.quick else ""}` (from the repository root; {total:.0f} s on this
machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, pmoc_rs {pm.__version__}).
Every number below is measured by that script; nothing is copied from the paper. The problems are this
library's reading of the paper (`docs/problems.md`), solved with Ipopt (not SNOPT), `guess="paper"`, `max_iter={max_iter}`.
{"**Quick run**: Ipopt capped at 100 iterations for the certificates and convergence levels n <= 32, K <= 64; run without `--quick` (about 40 min on this shared 2-core machine) for the full tables." if args.quick else ""}

## What a certificate is

`pm.verify(solution)` (and `pmoc verify FILE.npz [--json]`, exit 0 certified / 1 not / 2 bad input)
judges a solution by the *true* equations of motion, from the `q` polynomial alone (`q'`, `q''` by
exact differentiation of the interpolant through the `q` nodes, per segment; the stored `v` is not used):

- **boundary**: `|q(0) - q0|`, `|q'(0) - v0|`, `|q(tf) - qf|`, `|q'(tf) - vf|` against the preset's
  boundary values (stored end-node values for unknown problems);
- **residual**: `r = M(q) (q'' - forward_dynamics(q, q', u)) = M q'' + c + g - u` at the nodes and at
  2000 off-grid Gauss–Legendre times, relative to `max|u| + max|g(q)|`;
- **cost**: `int |u_act|^2 dt` of the `u` interpolant by dense Gauss–Legendre quadrature;
- **replay**: DOP853 (`rtol = atol = 1e-12`) from the preset's `(q0, v0)` under the interpolated
  control, max `|q_sim - q|` over `[0, tf/2]` and `[0, tf]`.

**Certified** means: off-grid relative residual `<= 1e-6` (the `tol` argument) and every boundary
error `<= 1e-8`. The replay and the cost check are reported, not required.

dmoc solutions are piecewise linear (`q'' = 0` inside a step, `q'` the step slope), so their
residual is the O(1) acceleration of the motion and their `q'(0)`, `q'(tf)` are step slopes, not the
discrete Legendre momenta: a second-order method cannot pass this certificate, and the table
reports that honestly rather than special-casing it.

## Certificates of the paper's three problems

![certificates](figures/certificates.png)

{certificates_table(certs)}

Reading: a cost is a result only with its certificate (docs/theory.md §7). Where the residual is of the order
of the torques and the replay leaves the trajectory, the optimum is unresolved at this n; the stored
cost (the transcription's own quadrature of `u` at the nodes) and the recomputed integral of the `u`
interpolant then also disagree.

## Convergence

`python bench/convergence.py` (warm-started continuation; cost error against the finest solution of
the same method and against the finest pmoc; certificate residual; observed order
`-d log(err) / d log(unknowns)` between consecutive levels).

![convergence](figures/convergence.png)

""" + "\n\n".join(convergence.table(name, rows) for name, rows in conv.items()) + f"""

Which is which: on `pendulum-tf3` (tf fixed, smooth optimum) pmoc and ode errors fall faster than any
power of the number of unknowns (the local order grows with n until rounding): *spectral*. dmoc's local
order stays near 2 (in unknowns, which grow linearly with K): *algebraic, second order*. On the paper's
acrobot (tf free in [1, 10]) see the table for whether the cost settles: docs/theory.md §7 warns that the
optimum may be unresolved and move with n.

## Conservation (Noether, docs/theory.md §6)

`cart-double-pendulum` (passive cart on a frictionless rail, actuated double pendulum), Ipopt with
`constr_viol_tol = acceptable_constr_viol_tol = 1e-13` (the conservation holds on the feasible set, so it
is measured only as well as the constraints are met). `p_x = dL/dv_cart` at the stored nodes (`v = D q`;
ode: its `V` unknowns; dmoc: the step slopes).

{conservation_table(cons)}

pmoc (every metric) and dae conserve `p_x` at every node to rounding. galerkin conserves it between the two
ends (the weak form with the constant test function) but `L_v(q_i, (Dq)_i)` at interior nodes is not its
conserved quantity. dmoc conserves its discrete momentum `L_v(q_(k+1/2), (q_(k+1) - q_k)/h)` to rounding,
not `L_v` at the nodes. ode does not conserve it.

## Symplecticity (simulation mode, docs/theory.md §6)

`pm.simulate_step(chain, q0, p0, u, h, n=..., metric=..., method=...)`: one step with fixed control,
unknowns `q_1..q_(N-1)`, Newton with the exact Jacobian, `dPhi` by implicit differentiation
(`rust/src/transcription/simulate.rs`).

{symplecticity_tables(symp)}

quadrature and galerkin are symplectic to rounding (they are generated by a discrete action). gauss and
lobatto on chebyshev-lobatto are not: the defect is of the size docs/theory.md reports at small N, and falls
as N grows (at N = 12 we measure a larger defect than docs/theory.md's 4e-8 for this initial condition; docs/theory.md
does not state its initial condition). On legendre-lobatto the `lobatto` metric is the diagonal of the
grid's own quadrature weights, i.e. `quadrature`, and is exactly symplectic there. The paper's claim of
exact symplecticity holds only for the diagonal (quadrature) and galerkin forms.
"""
    with open(os.path.join(DOCS, "verification.md"), "w") as fh:
        fh.write(md)
    with open(os.path.join(DOCS, "verification.json"), "w") as fh:
        json.dump({"certificates": certs, "conservation": cons,
                   "symplecticity": {"det": {f"{g}|{k}": v for (g, k), v in symp["det"].items()}, "two": symp["two"]},
                   "convergence": conv}, fh, indent=1)
    print(f"wrote docs/verification.md ({total:.0f} s)")


if __name__ == "__main__":
    main()
