"""Certified optima of the paper's problems (issue 7): writes docs/certified.md.

For every problem (acrobot, 3crobot, 3crobot-l) and method (pmoc with the gauss metric, dae,
ode, galerkin): the paper's setting first (n = 64, one polynomial, guess "paper") and its
certificate; then refinement until certified (``pm.solve(..., refine=True)``), warm-started
from that n = 64 solution, on segments of ``--n-seg`` nodes (h-refinement of the segments whose
residual is largest), within a per-run budget. dmoc is not listed: its piecewise-linear
trajectory has no second derivative, so the polynomial certificate does not apply to it.

Usage:  python bench/certified.py [--budget SECONDS] [--out docs/certified.md] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import pmoc_rs as pm

METHODS = [("pmoc", "gauss"), ("dae", "gauss"), ("ode", "gauss"), ("galerkin", "gauss")]


def run(problem: str, method: str, metric: str, args) -> dict:
    t0 = time.perf_counter()
    base = pm.solve(problem, method=method, metric=metric, n=args.n, guess="paper", max_iter=args.max_iter)
    base_cert = pm.verify(base, tol=args.tol, replay=True)
    t_base = time.perf_counter() - t0
    t1 = time.perf_counter()
    ref = pm.solve(problem, method=method, metric=metric, n=args.n_seg, segments=args.segments, guess=base,
                   refine=True, certify_tol=args.tol, refine_strategy="h", max_rounds=args.rounds,
                   max_nodes=args.max_nodes, time_budget=args.budget, max_iter=args.max_iter)
    t_ref = time.perf_counter() - t1
    cert = pm.verify(ref, tol=args.tol, replay=True)
    k = 1 if ref.segment_bounds is None else ref.segment_bounds.size - 1
    return {
        "problem": problem, "method": method, "metric": metric if method == "pmoc" else "-",
        "base": {"status": base.status, "success": base.success, "iterations": base.iterations,
                 "cost": base.cost, "tf": base.tf, "params": base.params, "time_s": t_base,
                 "certificate": base_cert.to_dict()},
        "refined": {"status": ref.status, "success": ref.success, "certified": bool(ref.certified and cert.certified),
                    "cost": ref.cost, "tf": ref.tf, "params": ref.params, "segments": k, "n": ref.n,
                    "n_nodes": int(ref.t.size), "rounds": [r.to_dict() for r in ref.refinement], "time_s": t_ref,
                    "certificate": cert.to_dict()},
    }


def fmt(x, f=".4g"):
    return "n/a" if x is None else format(x, f)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/certified.md")
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--n-seg", type=int, default=24)
    ap.add_argument("--segments", type=int, default=4)
    ap.add_argument("--tol", type=float, default=1e-6)
    ap.add_argument("--budget", type=float, default=60.0, help="refinement wall time per run, s")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--max-nodes", type=int, default=1536)
    ap.add_argument("--max-iter", type=int, default=400)
    ap.add_argument("--quick", action="store_true", help="acrobot only, small budgets")
    args = ap.parse_args()
    problems = ["acrobot", "3crobot", "3crobot-l"]
    if args.quick:
        problems, args.budget, args.rounds = ["acrobot"], 60.0, 4
    rows = []
    t_all = time.perf_counter()
    for prob in problems:
        for method, metric in METHODS:
            r = run(prob, method, metric, args)
            rows.append(r)
            b, f = r["base"], r["refined"]
            print(f"{prob:10s} {method:8s} base cost {b['cost']:.6g} res {b['certificate']['residual_rel']:.2e} | "
                  f"refined cost {f['cost']:.6g} res {f['certificate']['residual_rel']:.2e} "
                  f"{f['segments']}x{f['n']} certified={f['certified']} {f['time_s']:.0f}s", flush=True)
    total = time.perf_counter() - t_all
    json_path = os.path.splitext(args.out)[0] + ".json"
    with open(json_path, "w") as fh:
        json.dump(rows, fh, indent=1, default=float)
    lines = [
        "# Certified optima",
        "",
        f"Produced by `python bench/{' '.join([os.path.basename(sys.argv[0])] + sys.argv[1:])}` "
        f"(every run in `{os.path.basename(json_path)}`); {platform.machine()}, {os.cpu_count()} cores, "
        f"total {total / 60:.1f} min.",
        "",
        "A cost is a result only with its certificate (`pm.verify`): the relative off-grid residual of",
        f"`M(q) q'' + c + g - u` must be <= {args.tol:g} and the boundary errors <= 1e-8. First the paper's",
        f"setting (n = {args.n}, one polynomial, guess `paper`, Ipopt max_iter {args.max_iter}); then",
        f"`pm.solve(..., refine=True, refine_strategy=\"h\")` warm-started from it on {args.segments} segments of",
        f"{args.n_seg} nodes, splitting the segments whose residual is largest, within {args.rounds} rounds,",
        f"{args.max_nodes} nodes and {args.budget:g} s per run. Replay: DOP853 under the interpolated control,",
        "largest deviation from the trajectory over [0, tf/2].",
        "",
        "| problem | method | n = 64 cost | n = 64 residual | n = 64 replay [0, tf/2] | certified cost | resolution | residual | replay [0, tf/2] | tf | lengths | rounds | time [s] | certified |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        b, f = r["base"], r["refined"]
        bc, fc = b["certificate"], f["certificate"]
        name = r["method"] + (f" ({r['metric']})" if r["method"] == "pmoc" else "")
        lengths = ", ".join(f"{k} = {v:.4f}" for k, v in f["params"].items()) or "-"
        base_cost = fmt(b["cost"], ".6g") + ("" if b["success"] else f" ({b['status']})")
        lines.append(
            f"| {r['problem']} | {name} | {base_cost} | {fmt(bc['residual_rel'], '.1e')} | {fmt(bc['replay_half'], '.1e')} | "
            f"{fmt(f['cost'], '.8g') if f['certified'] else 'not certified (' + fmt(f['cost'], '.6g') + ')'} | "
            f"{f['segments']} x {f['n']} = {f['n_nodes']} nodes | {fmt(fc['residual_rel'], '.1e')} | {fmt(fc['replay_half'], '.1e')} | "
            f"{fmt(f['tf'], '.4g')} | {lengths} | {len(f['rounds'])} | {f['time_s']:.1f} | {'yes' if f['certified'] else 'NO'} |")
    lines += ["", "## Do the n = 64 costs survive certification?", ""]
    for r in rows:
        b, f = r["base"], r["refined"]
        if not f["certified"]:
            lines.append(f"- {r['problem']}, {r['method']}: not certified within the budget "
                         f"(last residual {fmt(f['certificate']['residual_rel'], '.1e')}, stop: {f['rounds'][-1].get('stop', '?')}).")
            continue
        rel = (b["cost"] - f["cost"]) / f["cost"]
        lines.append(f"- {r['problem']}, {r['method']}: n = 64 cost {b['cost']:.6g} (residual "
                     f"{b['certificate']['residual_rel']:.1e}) vs certified {f['cost']:.8g}: the uncertified cost is "
                     f"{abs(rel) * 100:.1f}% {'lower' if rel < 0 else 'higher'}.")
    with open(args.out, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print(f"wrote {args.out} and {json_path} in {total:.0f} s")


if __name__ == "__main__":
    main()
