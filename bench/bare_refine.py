"""A refined solve that names no mesh: ``pm.solve("acrobot", guess="random:k", refine=True)``.

Since the typed options (issue 23), such a solve starts on the search's mesh (``ode``, 4 x 24;
``pmoc_rs.options.solve_discretization``); before, it ran on the paper's single polynomial
(``pmoc``, n = 64). This runs both on the same cold starts, side by side, and prints a table:

    python bench/bare_refine.py --seeds 1..20 --budget 120 --workers 2

(``--budget``: each solve's ``time_budget`` in seconds; the paper's mesh often uses all of it.)
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor

MESHES = {"bare (now: ode 4 x 24)": {}, "paper mesh (pmoc, n = 64)": {"method": "pmoc", "n": 64}}


def _one(job):
    import pmoc_rs as pm

    mesh, k, budget = job
    t0 = time.perf_counter()
    try:
        sol = pm.solve("acrobot", guess=f"random:{k}", refine=True, time_budget=budget, **MESHES[mesh])
        return {"mesh": mesh, "k": k, "certified": bool(sol.certified), "cost": float(sol.cost),
                "nodes": int(sol.t.size), "s": time.perf_counter() - t0,
                "stop": sol.refinement[-1].stop if sol.refinement else ""}
    except Exception as exc:  # noqa: BLE001 - a failed start is a row of the table
        return {"mesh": mesh, "k": k, "certified": False, "cost": None, "nodes": None,
                "s": time.perf_counter() - t0, "stop": f"{type(exc).__name__}: {exc}"[:80]}


def _seeds(text: str):
    a, _, b = text.partition("..")
    return list(range(int(a), int(b or a) + 1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="1..20", type=_seeds)
    ap.add_argument("--budget", default=120.0, type=float)
    ap.add_argument("--workers", default=2, type=int)
    ap.add_argument("--json", help="write every row to this file")
    args = ap.parse_args()
    jobs = [(m, k, args.budget) for m in MESHES for k in args.seeds]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as ex:
        rows = list(ex.map(_one, jobs))
    wall = time.perf_counter() - t0
    print(f"acrobot, guess random:{args.seeds[0]}..{args.seeds[-1]}, refine=True, time_budget {args.budget:g} s, "
          f"{args.workers} workers, {wall:.0f} s wall\n")
    print("| mesh | certified | distinct certified costs | median s | total s |\n|---|---|---|---|---|")
    for m in MESHES:
        mine = [r for r in rows if r["mesh"] == m]
        cert = [r for r in mine if r["certified"]]
        costs = sorted({round(r["cost"], 5) for r in cert})
        secs = sorted(r["s"] for r in mine)
        print(f"| {m} | {len(cert)}/{len(mine)} | {', '.join(f'{c:g}' for c in costs)} | "
              f"{secs[len(secs) // 2]:.1f} | {sum(secs):.0f} |")
    for r in rows:
        if not r["certified"]:
            print(f"uncertified: {r['mesh']}, random:{r['k']}: {r['stop']}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
