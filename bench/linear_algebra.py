"""Ipopt's linear algebra (MUMPS) at 1000+ nodes: per-iteration time under sets of Ipopt options.

    python bench/linear_algebra.py [--problems NAME ...] [--sets NAME ...] [--max-iter 40] [--quick]

For every problem (a fixed start, Ipopt capped at ``--max-iter`` iterations; time per iteration
is the quantity) and every option set, one ``pm.solve`` back to back in this process, with
Ipopt's timing statistics and a detailed journal (``file_print_level = 6``) written to a
temporary file. From it: the Ipopt wall time, the time in the primal-dual system solver
(``PDSystemSolverTotal``: MUMPS's factorizations and solves, inertia corrections included), the
time in the NLP's callbacks (``Function Evaluations``), the number of MUMPS factorizations
(one ``INFO(9)`` line each, plus the repeats after MUMPS asked for more memory) and of
pivot-tolerance increases. Ratios are against the set
``ipopt`` (Ipopt's own defaults for every option this script varies, whatever the library's
defaults are) measured in the same run: ``speed-up = ipopt's / this set's``, > 1 is faster.
``same path``: the same number of iterations and the same final objective to 1e-9 (relative)
as ``ipopt``. The machine is shared: compare ratios within one run, not seconds across runs.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import ipopt_timers, provenance, run_child, same_path  # noqa: E402

import pmoc_rs as pm  # noqa: E402
import importlib  # noqa: E402

_solve = importlib.import_module("pmoc_rs.solve")  # the module (pm.solve is the function)


def five_link_obstacle() -> "pm.Problem":
    """The problem of ``examples/five_link_obstacle.py`` (5 rods of 0.4, keep-out circles)."""
    chain = pm.Chain.uniform_rods([0.4] * 5)
    center, radius = (0.4, -0.8), 0.2
    return pm.Problem(name="five-link-obstacle", chain=chain, q0=np.zeros(5), v0=np.zeros(5),
                      qf=np.array([np.pi / 2, 0, 0, 0, 0]), vf=np.zeros(5), tf_bounds=(3.0, 3.0),
                      path_constraints=tuple(pm.keep_out(k, center, radius) for k in range(1, 5)))


#: name -> (problem, pm.solve keyword arguments). Nodes = n x segments.
PROBLEMS: Dict[str, Any] = {
    "3crobot-ode-24x58": ("3crobot", dict(method="ode", n=24, segments=58, guess="paper")),
    "3crobot-ode-12x127": ("3crobot", dict(method="ode", n=12, segments=127, guess="paper")),
    "3crobot-ode-8x200": ("3crobot", dict(method="ode", n=8, segments=200, guess="paper")),
    "3crobot-pmoc-24x58": ("3crobot", dict(method="pmoc", n=24, segments=58, guess="paper")),
    "3crobot-dae-24x58": ("3crobot", dict(method="dae", n=24, segments=58, guess="paper")),
    "five-link-obstacle-dae-12x115": (five_link_obstacle, dict(method="dae", n=12, segments=115, guess="linear")),
    "acrobot-ode-24x4": ("acrobot", dict(method="ode", n=24, segments=4, guess="paper")),
}

#: Ipopt's own defaults (Ipopt 3.14) of the options the library may set by default: the set
#: ``ipopt`` passes exactly these, so it measures Ipopt's defaults whatever the library's are. Only
#: these are passed explicitly: Ipopt stores a numeric option as text with 6 significant digits
#: (``%g``), so passing e.g. ``perturb_dec_fact = 1/3`` is not its default (measured: a different path).
IPOPT_DEFAULTS: Dict[str, Any] = {
    "mumps_pivot_order": 7, "mumps_scaling": 77, "mumps_permuting_scaling": 7, "mumps_pivtol": 1e-6,
    "mumps_pivtolmax": 0.1, "mumps_mem_percent": 1000, "linear_system_scaling": "none",
    "neg_curv_test_tol": 0.0,
}

#: name -> options on top of Ipopt's defaults ("library": nothing set, i.e. what pm.solve does by default).
SETS: Dict[str, Optional[Dict[str, Any]]] = {
    "ipopt": {},
    "library": None,
    "order=amd": {"mumps_pivot_order": 0},
    "order=amf": {"mumps_pivot_order": 2},
    "order=scotch": {"mumps_pivot_order": 3},
    "order=pord": {"mumps_pivot_order": 4},
    "order=metis": {"mumps_pivot_order": 5},
    "order=qamd": {"mumps_pivot_order": 6},
    "scaling=0": {"mumps_scaling": 0},
    "permuting=0": {"mumps_permuting_scaling": 0},
    "scaling=0,permuting=0": {"mumps_scaling": 0, "mumps_permuting_scaling": 0},
    "pivtol=1e-8": {"mumps_pivtol": 1e-8},
    "pivtolmax=1e-4": {"mumps_pivtolmax": 1e-4},
    "pivtolmax=1e-2": {"mumps_pivtolmax": 1e-2},
    "mem=5": {"mumps_mem_percent": 5},
    "mem=20": {"mumps_mem_percent": 20},
    "mem=100": {"mumps_mem_percent": 100},
    "linscale=slack": {"linear_system_scaling": "slack-based"},
    "negcurv=1e-12": {"neg_curv_test_tol": 1e-12},
    "perturb_dec=0.6": {"perturb_dec_fact": 0.6},
    "perturb_inc=4": {"perturb_inc_fact": 4.0},
}

#: Ipopt's wall-time cap per run (a set that makes iterations very slow ends as maximum_walltime_exceeded).
MAX_WALL_S = 120.0

QUICK_PROBLEMS = ["acrobot-ode-24x4"]
QUICK_SETS = ["ipopt", "library", "pivtolmax=1e-4"]


def parse_journal(text: str) -> Dict[str, Any]:
    """Timers (wall seconds), iterations, factorizations and pivot-tolerance increases of one
    Ipopt journal (``file_print_level >= 6``, ``print_timing_statistics = yes``)."""
    timers = ipopt_timers(text)
    walls = {name: w for name, (_, _, w) in timers.items()}
    cpus = {name: u + s for name, (u, s, _) in timers.items()}
    syss = {name: s for name, (_, s, _) in timers.items()}
    m = re.search(r"Number of Iterations\.+:\s+(\d+)", text)
    used = re.search(r"MUMPS used permuting_scaling (\d+) and pivot_order (\d+)", text)
    return {"walls": walls, "cpu": cpus, "sys": syss, "iterations": int(m.group(1)) if m else None,
            "factorizations": text.count("Number of doubles for MUMPS to hold factorization"),
            "pivtol_increases": text.count("Increasing pivot tolerance"),
            "memory_retries": text.count("requires more memory, reallocating"),
            "used": f"{used.group(1)}/{used.group(2)}" if used else "?"}


def parse_mumps(text: str) -> Dict[str, Any]:
    """MUMPS's own statistics (``mumps_print_level = 2`` on stdout): per numerical factorization
    its wall time, operations in node elimination (``RINFOG(3)``) and delayed pivots."""
    def values(label: str) -> List[float]:
        return [float(v.replace("D", "E")) for v in re.findall(label + r"\s*=\s*([-\d.D+E]+)", text)]
    fact = values(r"Elapsed time in factorization driver")
    return {"factorizations": len(fact), "fact_s": sum(fact),
            "analysis_s": sum(values(r"Elapsed time in analysis driver")),
            "solve_s": sum(values(r"Elapsed time in solve driver")),
            "flops": sum(values(r"------\(3\)  Operations in node elimination")),
            "delayed": sum(values(r"INFOG\(13\)  Number of delayed pivots"))}


def options_of(name: str) -> Dict[str, Any]:
    extra = SETS[name]
    if extra is None:
        return {}
    lib = getattr(_solve, "LINEAR_SOLVER_OPTIONS", {})
    return {**{k: IPOPT_DEFAULTS[k] for k in lib}, **extra}


def _child(problem_name: str, set_name: str, max_iter: int) -> None:
    """One solve (in a child process, whose stdout carries MUMPS's statistics); prints RESULT json."""
    prob, kw = PROBLEMS[problem_name]
    prob = prob() if callable(prob) else prob
    fd, journal = tempfile.mkstemp(prefix="pmoc-la-", suffix=".txt")
    os.close(fd)
    try:
        sol = pm.solve(prob, **kw, max_iter=max_iter, max_wall_time=MAX_WALL_S, print_timing_statistics="yes", output_file=journal,
                       file_print_level=6, mumps_print_level=2, **options_of(set_name))
        with open(journal) as fh:
            j = parse_journal(fh.read())
    finally:
        os.unlink(journal)
    out = {"status": sol.status, "iterations": int(sol.iterations), "cost": float(sol.cost),
           "ipopt_s": float(sol.timings["ipopt_s"]), "journal": j}
    sys.stdout.flush()
    print("RESULT " + json.dumps(out), flush=True)


def run(problem_name: str, set_name: str, max_iter: int) -> Dict[str, Any]:
    """One solve in a fresh process (a clean heap for MUMPS and its output on a pipe)."""
    # The child imports the same pmoc_rs as this process.
    pkg_root = os.path.dirname(os.path.dirname(os.path.abspath(pm.__file__)))
    out, stdout = run_child(__file__, [problem_name, set_name, str(max_iter)], pkg_root, f"{problem_name} / {set_name}")
    j, mu = out.pop("journal"), parse_mumps(stdout)
    it = max(out["iterations"], 1)
    w, c = j["walls"], j["cpu"]
    return {"problem": problem_name, "set": set_name, **out,
            "per_it_ms": 1e3 * out["ipopt_s"] / it,
            "kkt_ms": 1e3 * w.get("PDSystemSolverTotal", float("nan")) / it,
            "kkt_cpu_ms": 1e3 * c.get("PDSystemSolverTotal", float("nan")) / it,
            "kkt_sys_ms": 1e3 * j["sys"].get("PDSystemSolverTotal", float("nan")) / it,
            "eval_ms": 1e3 * w.get("Function Evaluations", float("nan")) / it,
            "mumps_fact_ms": 1e3 * mu["fact_s"] / it, "mumps_solve_ms": 1e3 * mu["solve_s"] / it,
            "analysis_ms": 1e3 * mu["analysis_s"],
            "fact_per_it": mu["factorizations"] / it, "gflop_per_it": 1e-9 * mu["flops"] / it,
            "ms_per_fact": 1e3 * mu["fact_s"] / max(mu["factorizations"], 1),
            "delayed_per_fact": mu["delayed"] / max(mu["factorizations"], 1),
            "pivtol_increases": j["pivtol_increases"], "memory_retries": j["memory_retries"], "used": j["used"]}


def size_of(problem_name: str) -> str:
    prob, kw = PROBLEMS[problem_name]
    prob = prob() if callable(prob) else prob
    if isinstance(prob, str):
        prob = pm.problems.get(prob)
    core = _solve.build_core(prob, kw["method"], kw["n"], "chebyshev-lobatto", "gauss", None, kw["segments"], None)
    return f"{core.layout.n_nodes} nodes, {core.n_vars} unknowns, {core.n_cons} rows"


def table(rows: List[Dict[str, Any]]) -> str:
    out = ["| problem | option set | it. | same path | total/it [ms] | KKT solve/it [ms] | MUMPS fact./it [ms] "
           "| eval/it [ms] | fact./it | GFlop/it | ms/fact. | speed-up total | speed-up KKT | work ratio (GFlop) |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    base = {r["problem"]: r for r in rows if r["set"] == "ipopt"}
    for r in rows:
        b = base.get(r["problem"])
        same = "?" if b is None else ("yes" if same_path(r, b) else "no")
        ratio = (lambda k: "-") if b is None else (lambda k: f"{b[k] / r[k]:.2f}" if r[k] > 0 else "-")
        it = f"{r['iterations']}{'' if r['status'] == 'maximum_iterations_exceeded' else ' (' + r['status'] + ')'}"
        out.append(f"| {r['problem']} | {r['set']} | {it} | {same} | {r['per_it_ms']:.1f} | {r['kkt_ms']:.1f} | "
                   f"{r['mumps_fact_ms']:.1f} | {r['eval_ms']:.1f} | {r['fact_per_it']:.2f} | {r['gflop_per_it']:.2f} | "
                   f"{r['ms_per_fact']:.1f} | {ratio('per_it_ms')} | {ratio('kkt_ms')} | {ratio('gflop_per_it')} |")
    return "\n".join(out)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="+", choices=sorted(PROBLEMS), default=None)
    ap.add_argument("--sets", nargs="+", choices=list(SETS), default=None)
    ap.add_argument("--max-iter", type=int, default=40)
    ap.add_argument("--quick", action="store_true", help="acrobot only, three sets, 3 iterations (a smoke run)")
    ap.add_argument("--child", nargs=3, metavar=("PROBLEM", "SET", "MAX_ITER"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(args.child[0], args.child[1], int(args.child[2]))
        return 0
    problems = args.problems or (QUICK_PROBLEMS if args.quick else [p for p in PROBLEMS if p != "acrobot-ode-24x4"]
                                 + ["acrobot-ode-24x4"])
    sets = args.sets or (QUICK_SETS if args.quick else list(SETS))
    if "ipopt" not in sets:
        sets = ["ipopt"] + list(sets)
    max_iter = 3 if args.quick and args.max_iter == 40 else args.max_iter
    lib = {k: v for k, v in getattr(_solve, "LINEAR_SOLVER_OPTIONS", {}).items()}
    print(f"# Ipopt {max_iter} iterations at most per run; one run per (problem, option set), back to back; "
          f"library defaults: {lib or 'none'} (set 'ipopt' resets them to Ipopt's)")
    print(f"# {provenance()}; load average at start {os.getloadavg()[0]:.2f}")
    rows = []
    for p in problems:
        print(f"# {p}: {size_of(p)}", flush=True)
        for s in sets:
            r = run(p, s, max_iter)
            rows.append(r)
            print(f"#   {s:<22} {r['status']:<28} it {r['iterations']:>4} J {r['cost']:.12g} | "
                  f"{r['per_it_ms']:.1f} ms/it: KKT {r['kkt_ms']:.1f} (cpu {r['kkt_cpu_ms']:.1f}, of it sys {r['kkt_sys_ms']:.1f}; MUMPS fact. "
                  f"{r['mumps_fact_ms']:.1f}, solves {r['mumps_solve_ms']:.1f}, analysis {r['analysis_ms']:.0f} ms once), "
                  f"eval {r['eval_ms']:.1f} | {r['fact_per_it']:.2f} fact./it, {r['ms_per_fact']:.1f} ms and "
                  f"{r['delayed_per_fact']:.0f} delayed pivots per fact., pivtol raised {r['pivtol_increases']}x, "
                  f"memory retries {r['memory_retries']}, ICNTL(6)/(7) used {r['used']} | load {os.getloadavg()[0]:.1f}",
                  flush=True)
    print(f"# load average at end {os.getloadavg()[0]:.2f}")
    print()
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
