"""Run one homotopy route and print its path (the rows of docs/routes.md).

    python bench/routes.py PROBLEM KIND [--method ode] [--n 16] [--segments 8] [--guess paper]
        [--time-budget 1500] [--step-budget 300] [--option NAME=VALUE ...] [--save FILE.npz]

Every step is printed as it finishes (one JSON line), then a Markdown table of the path and the
end. ``--option`` passes any other keyword of ``pmoc_rs.route`` (``tf_start=20``, ``sweep=3``,
``rho_start=1``, ``max_nodes=3000``, Ipopt options such as ``mu_init=1e-6``); values are read
as JSON where they parse, else kept as strings.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import pmoc_rs as pm
from pmoc_rs.homotopy import ROUTES

_COLUMNS = ("step", "stage", "parameter", "cost", "tf", "residual", "certified", "n_nodes", "iterations",
            "time_s", "status")


def _value(text: str):
    try:
        return json.loads(text)
    except ValueError:
        return text


def _options(pairs) -> dict:
    out = {}
    for item in pairs or []:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise SystemExit(f"--option needs NAME=VALUE, got {item!r}")
        out[name] = _value(value)
    return out


def _cell(x) -> str:
    if isinstance(x, float):
        return f"{x:.6g}"
    if isinstance(x, list):
        return "(" + ", ".join(_cell(v) for v in x) + ")"
    return "" if x is None else str(x)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem")
    ap.add_argument("kind", choices=ROUTES)
    ap.add_argument("--method", default="ode")
    ap.add_argument("--n", type=int, default=16)
    ap.add_argument("--segments", type=int, default=8)
    ap.add_argument("--guess", default=None)
    ap.add_argument("--time-budget", type=float, default=1500.0)
    ap.add_argument("--step-budget", type=float, default=300.0)
    ap.add_argument("--option", action="append", metavar="NAME=VALUE")
    ap.add_argument("--save", default=None, help="write the route's end (or its last certified step) here")
    args = ap.parse_args(argv)
    opts = _options(args.option)
    t0 = time.perf_counter()

    def show(rec):
        print(json.dumps({k: rec.get(k) for k in _COLUMNS}), flush=True)

    res = pm.route(args.problem, args.kind, method=args.method, n=args.n, segments=args.segments,
                   guess=args.guess, time_budget=args.time_budget, step_budget=args.step_budget,
                   on_step=show, **opts)
    print()
    print("| " + " | ".join(_COLUMNS) + " |")
    print("|" + "---|" * len(_COLUMNS))
    for rec in res.path:
        print("| " + " | ".join(_cell(rec.get(k)) for k in _COLUMNS) + " |")
    end = res.solution
    print(f"\n{args.problem} {args.kind}: certified {res.certified}; {res.stop}; "
          f"cost {end.cost:.10g}" if end is not None else f"\n{args.problem} {args.kind}: certified False; {res.stop}",
          f"({time.perf_counter() - t0:.0f} s)")
    keep = end if end is not None else res.last_step
    if args.save and keep is not None:
        keep.save(args.save)
    return 0 if res.certified else 1


if __name__ == "__main__":
    sys.exit(main())
