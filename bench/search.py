"""Cold starts per method: how many certify, which optima, how long (pm.search).

    python bench/search.py [--problem acrobot] [--seeds 1..20] [--methods ode,pmoc] [--workers 2]
                           [--run-budget 60] [--out docs/search-acrobot.json]

One search per method over the guesses ``random:A..B`` (the default search settings otherwise:
n = 24 per segment, 4 segments to start, refine until certified, replay within 1e-5), all in the
same run on the same machine, and a table: certified fraction, distinct certified optima, best
cost, median and total time, with each method's ratios against the first method listed.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pmoc_rs as pm  # noqa: E402
from _common import provenance  # noqa: E402


def seeds(text: str):
    a, _, b = text.partition("..")
    return [f"random:{k}" for k in range(int(a), int(b or a) + 1)]


def optima(costs, rel=1e-6):
    out = []
    for c in sorted(costs):
        if not out or abs(c - out[-1]) > rel * abs(out[-1]):
            out.append(c)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="acrobot")
    ap.add_argument("--seeds", default="1..20")
    ap.add_argument("--methods", default="ode,pmoc")
    ap.add_argument("--routes", default="direct")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--run-budget", type=float, default=60.0)
    ap.add_argument("--out", default=None, help="write every record as JSON")
    args = ap.parse_args(argv)
    guesses = seeds(args.seeds)
    rows, records = [], {}
    for method in args.methods.split(","):
        for rt in args.routes.split(","):
            t0 = time.perf_counter()
            res = pm.search(args.problem, guesses=guesses, starts=len(guesses), methods=(method,), routes=(rt,),
                            workers=args.workers, run_budget=args.run_budget, time_budget=1e6)
            wall = time.perf_counter() - t0
            cert = [r for r in res.runs if r["certified"]]
            times = [r["time_s"] for r in res.runs if r["time_s"] is not None]
            rows.append({"method": method, "route": rt, "runs": len(res.runs), "certified": len(cert),
                         "optima": optima([r["cost"] for r in cert]),
                         "best": None if res.best is None else res.best.cost,
                         "best_from": None if res.best_index is None else res.runs[res.best_index]["guess"],
                         "median_s": statistics.median(times) if times else None, "wall_s": wall,
                         "uncertified": [f"{r['guess']}: {r['status']} {r['reason'][:60]}" for r in res.runs
                                         if not r["certified"]]})
            records[f"{method}/{rt}"] = [r.to_dict() for r in res.runs]
    base = rows[0]
    print(provenance())
    print(f"problem {args.problem}, guesses {args.seeds}, run budget {args.run_budget:g} s, "
          f"workers {args.workers or 'all cores'}")
    print()
    print("| method | route | certified | distinct certified optima | best (from) | median s/run | wall s | "
          f"certified vs {base['method']} | wall vs {base['method']} |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        best = "none" if r["best"] is None else f"{r['best']:.7f} ({r['best_from']})"
        ratio_c = (r["certified"] / base["certified"]) if base["certified"] else float("nan")
        print(f"| {r['method']} | {r['route']} | {r['certified']}/{r['runs']} | "
              f"{', '.join(f'{c:.6g}' for c in r['optima']) or '-'} | {best} | "
              f"{r['median_s']:.1f} | {r['wall_s']:.0f} | {ratio_c:.2f} | {r['wall_s'] / base['wall_s']:.2f} |")
    for r in rows:
        if r["uncertified"]:
            print(f"\n{r['method']}/{r['route']} uncertified: " + "; ".join(r["uncertified"]))
    if args.out:
        Path(args.out).write_text(json.dumps({"rows": rows, "runs": records}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
