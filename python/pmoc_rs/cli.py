"""The ``pmoc`` command line: a leaf that takes arguments and returns an exit code.

Exit status: 0 on success; 1 when the solver did not converge (``--json`` output still printed);
2 on bad input, with a one-line message on stderr naming the bad value (argparse's own errors
also exit 2).

Subcommands: ``solve``; ``verify`` (exit 0 when the certificate passes, 1 when it fails, 2 on
bad input); ``paper`` (the paper's comparison, :func:`pmoc_rs.paper.run_paper`; exit 0 when its files
were written, whatever the runs' statuses).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Callable, Dict, List, Optional, Sequence, TextIO

__all__ = ["main"]

EXIT_OK, EXIT_NOT_CONVERGED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

#: What a failed solve's status means, and what to try next.
_ADVICE = {
    "maximum_iterations_exceeded": "Ipopt ran out of iterations: raise --max-iter, or start elsewhere "
                                   "(--guess, or `pmoc search`)",
    "maximum_walltime_exceeded": "the time budget ran out: raise --time-budget, or use fewer nodes per segment",
    "maximum_cputime_exceeded": "the CPU-time limit ran out: raise it, or use fewer nodes per segment",
    "infeasible_problem_detected": "Ipopt found the constraints locally infeasible: try another --guess "
                                   "or `pmoc search`",
    "restoration_failed": "Ipopt's feasibility restoration failed: try another --guess, more --segments, "
                          "or `pmoc search`",
    "search_direction_becomes_too_small": "Ipopt stalled: try another --guess or `pmoc search`",
    "diverging_iterates": "the iterates diverged: try another --guess or bounds",
    "error_in_step_computation": "the linear algebra failed: try more --segments or another --guess",
    "invalid_number_detected": "a NaN or Inf appeared in an evaluation: try another --guess",
    "interrupted": "interrupted (SIGINT); the last iterate is reported",
}


def _failure_line(d: Dict[str, Any], refine: bool) -> Optional[str]:
    """One line saying why a job failed and what to try next (None when it did not fail)."""
    if d["status"] == "interrupted":
        return "  why        " + _ADVICE["interrupted"]
    if not d["success"]:
        return "  why        " + _ADVICE.get(d["status"], f"Ipopt ended with {d['status']}: try another --guess "
                                                          "or `pmoc search`")
    if refine and not d.get("certified"):
        last = (d.get("refinement") or [{}])[-1]
        return ("  why        converged, but the trajectory violates the equations of motion between the "
                f"nodes (residual {last.get('residual_rel', float('nan')):.2e}; {last.get('stop', '')}): raise "
                "--time-budget or --max-rounds, or try `pmoc search`")
    return None


class BadInput(Exception):
    """Raised by command handlers for input errors detected outside ``ValueError`` paths."""


# --------------------------------------------------------------------------------------------
# Argument types
# --------------------------------------------------------------------------------------------

def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return value


def _option_value(text: str) -> Any:
    """Ipopt option values: int if it parses as one, else float, else the string."""
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def _key_value(text: str):
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.strip(), _option_value(value.strip())


# --------------------------------------------------------------------------------------------
# Progress
# --------------------------------------------------------------------------------------------

class _Progress:
    """Per-iteration callback: a line rewritten in place on a TTY, else one line per 10 iterations."""

    def __init__(self, stream: TextIO, every: int = 10) -> None:
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.every = every
        self.dirty = False

    @staticmethod
    def _line(rec: Dict[str, Any]) -> str:
        def num(key: str) -> str:
            x = rec.get(key)
            return f"{x:.3e}" if isinstance(x, (int, float)) else "?"

        return f"iter {rec.get('iter', '?'):>5}  obj {num('obj')}  inf_pr {num('inf_pr')}  inf_du {num('inf_du')}"

    def __call__(self, rec: Dict[str, Any]) -> None:
        line = self._line(rec)
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K")
            self.dirty = True
        else:
            it = rec.get("iter", 0)
            if not isinstance(it, int) or it % self.every == 0:
                self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.dirty:
            self.stream.write("\n")
            self.stream.flush()
            self.dirty = False


# --------------------------------------------------------------------------------------------
# solve
# --------------------------------------------------------------------------------------------

def _add_refinement(p: argparse.ArgumentParser, R: Any, whose: str) -> None:
    """``--certify-tol``, ``--max-rounds``, ``--max-nodes`` with the defaults of the Refinement ``R``."""
    p.add_argument("--certify-tol", type=_positive_float, default=R.tol,
                   help="largest relative off-grid residual of a certified solution (default: %(default)s)")
    p.add_argument("--max-rounds", type=_positive_int, default=R.max_rounds,
                   help=f"refinement rounds of {whose} (default: %(default)s)")
    p.add_argument("--max-nodes", type=_positive_int, default=R.max_nodes,
                   help=f"most nodes {whose} may reach (default: %(default)s)")


def _add_solve(sub) -> None:
    from pmoc_rs.options import BOUNDS, SOLVE_DISCRETIZATION as D, SOLVE_REFINEMENT as R, SOLVE_TIME_BUDGET
    from pmoc_rs.options import SEARCH_BOUNDED_DISCRETIZATION as SB, SEARCH_DISCRETIZATION as S

    p = sub.add_parser("solve", help="solve a preset problem",
                       description="Solve a preset problem and print a summary (or JSON).")
    p.add_argument("problem", help="problem name (acrobot, 3crobot, 3crobot-l, pendulum, "
                                   "cart-double-pendulum, chain-N) or a problem file FILE.toml")
    p.add_argument("--method", default=None,
                   help=f"transcription (default: {D.method.name}; with --refine and none of --method, -n, --segments: "
                        f"the search's {S.method.name} on {S.segments} x {S.n} nodes, {SB.segments} x {SB.n} with input bounds)")
    p.add_argument("-n", type=_positive_int, default=None, help=f"number of nodes per segment (default: {D.n}; see --method)")
    p.add_argument("--grid", default=D.grid, help="node grid (default: %(default)s)")
    p.add_argument("--metric", default="gauss", help="metric (default: gauss)")
    p.add_argument("--guess", default="paper",
                   help="paper, linear, random:SEED, or a solution .npz (default: paper)")
    p.add_argument("--out", metavar="FILE.npz", help="write the solution file")
    p.add_argument("--plot", metavar="FILE.png", help="write a figure of the solution")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no per-iteration progress on stderr")
    p.add_argument("--hessian", choices=("exact", "limited-memory"), default=None,
                   help="Hessian of the Lagrangian (default: the solver's)")
    p.add_argument("--max-iter", type=_positive_int, default=None, help="Ipopt max_iter")
    p.add_argument("--tol", type=_positive_float, default=None, help="Ipopt tol")
    p.add_argument("--ipopt", type=_key_value, nargs="+", action="extend", default=[],
                   metavar="KEY=VALUE", help="further Ipopt options")
    p.add_argument("--segments", type=_positive_int, default=None, metavar="K",
                   help="K equal segments of n nodes each (hp; default: one polynomial; see --method)")
    p.add_argument("--bounds", choices=BOUNDS, default=D.bounds,
                   help="box bounds at the nodes, or on the whole polynomial (Bernstein hull; needs n <= 24; "
                        "what certifies bang-bang controls; default: %(default)s)")
    p.add_argument("--refine", action="store_true",
                   help="certify with pm.verify and refine until certified (exit 1 if the budget runs out)")
    _add_refinement(p, R, "a refinement")
    p.add_argument("--time-budget", type=_positive_float, default=SOLVE_TIME_BUDGET,
                   help="refinement wall-time budget in seconds (default: %(default)s)")
    p.set_defaults(handler=_cmd_solve)


def _summary(d: Dict[str, Any]) -> str:
    params = ", ".join(f"{k} = {v:.6g}" for k, v in d["params"].items() if v is not None)

    def g(x: Any, fmt: str) -> str:
        return "n/a" if x is None else format(x, fmt)

    lines = [
        f"{d['problem']}: {d['method']}, n = {d['n']}, grid {d['grid']}, metric {d['metric']}, guess {d['guess']}",
        f"  status     {d['status']} ({'converged' if d['success'] else 'NOT converged'}) after {d['iterations']} iterations",
        f"  cost       {g(d['cost'], '.10g')}",
        f"  tf         {g(d['tf'], '.10g')}",
    ]
    if params:
        lines.append(f"  params     {params}")
    if d.get("refinement"):
        t = d.get("timings") or {}
        total_it = sum(int(r["iterations"]) for r in d["refinement"])
        lines[1] = (f"  status     {d['status']} ({'converged' if d['success'] else 'NOT converged'}) after "
                    f"{d['iterations']} iterations in the returned round, {total_it} in all "
                    f"{len(d['refinement'])} rounds")
        lines.append(f"  wall       {g(t.get('refine_total_s'), '.3f')} s for the whole job "
                     f"(returned round {g(d['wall_s'], '.3f')} s)")
    else:
        lines.append(f"  wall       {g(d['wall_s'], '.3f')} s (callbacks {g(d['eval_s'], '.3f')} s)")
    for r in d.get("refinement") or []:
        lines.append(f"  round {r['round']:<4} n = {r['n']}, {r['segments']} segment(s): cost {g(r['cost'], '.10g')}, "
                     f"residual {g(r['residual_rel'], '.2e')}, {r['iterations']} it., {r['status']}"
                     + (f" -> {r['stop']}" if "stop" in r else ""))
    if d.get("certified") is not None:
        lines.append(f"  certified  {'yes' if d['certified'] else 'NO'}")
    return "\n".join(lines)


def _cmd_solve(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    import pmoc_rs as pm
    from pmoc_rs import problems

    problem = problems.resolve(args.problem)
    problems.parse_guess_spec(args.guess)  # bad spec: ValueError (exit 2) before any work
    options: Dict[str, Any] = dict(args.ipopt)
    if args.max_iter is not None:
        options["max_iter"] = args.max_iter
    if args.tol is not None:
        options["tol"] = args.tol
    if args.hessian is not None:
        options["hessian"] = args.hessian
    progress = None if args.quiet else _Progress(err)

    def round_line(r: Dict[str, Any]) -> None:
        if progress is not None:
            progress.close()
        err.write(f"round {r['round']}: {r['segments']} x {r['n']} nodes, cost {r['cost']:.10g}, residual "
                  f"{r['residual_rel']:.2e}, {r['iterations']} it., {r['status']}, "
                  f"{'certified' if r['certified'] else 'not certified'}, {r['time_s']:.1f} s\n")
        err.flush()

    try:
        refine: Dict[str, Any] = {}
        if args.refine:
            refine = {"refine": True, "certify_tol": args.certify_tol, "max_rounds": args.max_rounds,
                      "max_nodes": args.max_nodes, "time_budget": args.time_budget, "on_round": None if args.quiet else round_line}
        sol = pm.solve(problem, method=args.method, n=args.n, grid=args.grid, metric=args.metric,
                       guess=args.guess, progress=progress, segments=args.segments, bounds=args.bounds,
                       **refine, **options)
    except pm.ConvergenceError as exc:  # a numerical failure without a Solution to report
        err.write(f"pmoc solve: solver failed: {' '.join(str(exc).split())}\n")
        return EXIT_NOT_CONVERGED
    finally:
        if progress is not None:
            progress.close()
    if args.out:
        sol.save(args.out)
    if args.plot:
        from pmoc_rs.plotting import plot_solution

        plot_solution(sol, args.plot)
    summary = sol.to_dict()
    if args.json:
        out.write(json.dumps(summary) + "\n")
    else:
        out.write(_summary(summary) + "\n")
        why = _failure_line(summary, args.refine)
        if why:
            out.write(why + "\n")
        if args.out:
            out.write(f"  saved      {args.out}\n")
        if args.plot:
            out.write(f"  figure     {args.plot}\n")
    out.flush()
    if sol.status == "interrupted":
        return EXIT_INTERRUPTED
    if args.refine and not sol.certified:
        return EXIT_NOT_CONVERGED
    return EXIT_OK if sol.success else EXIT_NOT_CONVERGED


# --------------------------------------------------------------------------------------------
# verify, paper (registered; to be implemented)
# --------------------------------------------------------------------------------------------

def _add_verify(sub) -> None:
    from pmoc_rs.options import N_CHECK, SOLVE_REFINEMENT

    p = sub.add_parser("verify", help="certificate of a solution file",
                       description="Check a solution .npz against the true equations of motion "
                                   "(pmoc_rs.verify). Exit 0 when certified, 1 when not, 2 on bad input.")
    p.add_argument("file", metavar="FILE.npz")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--n-check", type=_positive_int, default=N_CHECK, help="off-grid check times (default: %(default)s)")
    p.add_argument("--tol", type=_positive_float, default=SOLVE_REFINEMENT.tol,
                   help="largest relative off-grid residual (default: %(default)s)")
    p.add_argument("--no-replay", action="store_true", help="skip the DOP853 replay")
    p.set_defaults(handler=_cmd_verify)


def _cmd_verify(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    import os

    from pmoc_rs.solution import load
    from pmoc_rs.verify import verify

    if not os.path.isfile(args.file):
        raise BadInput(f"no such solution file: {args.file!r}")
    cert = verify(load(args.file), n_check=args.n_check, tol=args.tol, replay=not args.no_replay)
    out.write((json.dumps(cert.to_dict()) if args.json else cert.summary()) + "\n")
    out.flush()
    return EXIT_OK if cert.certified else EXIT_NOT_CONVERGED


def _add_paper(sub) -> None:
    p = sub.add_parser("paper", help="reproduce the paper's comparison, certified",
                       description="Solve acrobot, 3crobot and 3crobot-l with every method from the paper "
                                   "guesses and random multi-starts, certify every run (pmoc_rs.verify), refine "
                                   "until certified within a budget, and write results.md, results.json, "
                                   "figures and GIFs into DIR (pmoc_rs.paper.run_paper).")
    p.add_argument("--out", metavar="DIR", default="paper-results", help="output directory (default: paper-results)")
    p.add_argument("--quick", action="store_true", help="reduced run (n = 16, 3 methods, 1 random start; < 2 min)")
    p.add_argument("--quiet", action="store_true", help="no per-run progress lines on stderr")
    p.set_defaults(handler=_cmd_paper)


def _cmd_paper(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    import os

    from pmoc_rs.paper import run_paper

    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise BadInput(f"--out {args.out!r} exists and is not a directory")
    run_paper(args.out, quick=args.quick, log=None if args.quiet else err)
    out.write(f"wrote {os.path.join(args.out, 'results.md')} and {os.path.join(args.out, 'results.json')}\n")
    out.flush()
    return EXIT_OK


# --------------------------------------------------------------------------------------------
# search
# --------------------------------------------------------------------------------------------

def _add_search(sub) -> None:
    from pmoc_rs.options import (BOUNDS, REPLAY_TOL, RUN_BUDGET, SEARCH_BOUNDED_DISCRETIZATION as DB, SEARCH_DISCRETIZATION as D,
                                 SEARCH_REFINEMENT as R, SEARCH_TIME_BUDGET)

    p = sub.add_parser("search", help="many starts in parallel; the best certified optimum",
                       description="Solve, refine and certify many starts (paper, linear, random:SEED) on a "
                                   "local process pool or a Dask cluster; keep every finished run in an SQLite "
                                   "store; report the cheapest certified run (pmoc_rs.search). Exit 0 when a "
                                   "certified optimum was found, 1 when none was, 2 on bad input, 130 when "
                                   "interrupted.")
    p.add_argument("problem", help="preset name (acrobot, 3crobot, 3crobot-l, ...) or a problem file .toml")
    p.add_argument("--starts", type=_positive_int, default=12, help="number of runs (default: 12)")
    p.add_argument("--seed", type=int, default=0, help="offset of the random:SEED guesses (default: 0)")
    p.add_argument("--guesses", default=None, metavar="LIST",
                   help="comma-separated guesses instead of the default sequence; random:A..B expands "
                        "to random:A, ..., random:B (e.g. random:1..20)")
    p.add_argument("--methods", default=",".join(_search_default_methods()),
                   help="comma-separated methods crossed with the guesses (default: %(default)s)")
    p.add_argument("--routes", default=None,
                   help="comma-separated: direct and/or homotopy routes "
                        f"{', '.join(r for r in _route_names() if r != 'direct')} (default: limits,direct "
                        "for a problem with finite input bounds, else direct)")
    p.add_argument("--workers", type=_positive_int, default=None, help="local processes (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="Dask scheduler (tcp://HOST:PORT or tls://HOST:PORT; TLS from Dask's own config)")
    p.add_argument("--store", metavar="FILE.sqlite", default=None,
                   help="SQLite store of finished runs; a rerun resumes from it "
                        "(default: pmoc-search/PROBLEM.sqlite under the working directory)")
    p.add_argument("--no-store", action="store_true", help="keep nothing on disk")
    p.add_argument("--time-budget", type=_positive_float, default=SEARCH_TIME_BUDGET,
                   help="wall seconds for the whole search; what the runs leave goes to the most promising "
                        "ones when none certified (default: %(default)s)")
    p.add_argument("--run-budget", type=_positive_float, default=RUN_BUDGET,
                   help="wall seconds per run (default: %(default)s)")
    p.add_argument("--patience", type=_positive_int, default=None,
                   help="stop once the best certified cost has not improved for this many runs")
    p.add_argument("-n", type=_positive_int, default=None,
                   help=f"nodes per segment (default: {D.n}; {DB.n} for a problem with finite input bounds)")
    p.add_argument("--segments", type=_positive_int, default=None,
                   help=f"starting segments (default: {D.segments}; {DB.segments} for a problem with finite input bounds)")
    _add_refinement(p, R, "a run's refinement")
    p.add_argument("--bounds", choices=BOUNDS, default=D.bounds,
                   help="box bounds at the nodes, or on the whole polynomial (as pmoc solve --bounds; "
                        "default: %(default)s)")
    p.add_argument("--replay-tol", type=_positive_float, default=REPLAY_TOL,
                   help="largest restarted-replay deviation of a certified run (default: %(default)s)")
    p.add_argument("--out", metavar="FILE.npz", help="write the best certified solution")
    p.add_argument("--plot", metavar="FILE.png", help="cost against tf of every run, and the best trajectory")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    p.add_argument("--ipopt", type=_key_value, nargs="+", action="extend", default=[],
                   metavar="KEY=VALUE", help="further Ipopt options")
    p.set_defaults(handler=_cmd_search)


def _expand_guesses(text: str) -> List[str]:
    """``"paper,random:1..3"`` -> ``["paper", "random:1", "random:2", "random:3"]``."""
    out: List[str] = []
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        if item.startswith("random:") and ".." in item:
            a, _, b = item[len("random:"):].partition("..")
            try:
                lo, hi = int(a), int(b)
            except ValueError:
                raise BadInput(f"--guesses: bad range {item!r} (expected random:A..B with integers A <= B)") from None
            if lo < 0 or hi < lo:
                raise BadInput(f"--guesses: bad range {item!r} (expected random:A..B with 0 <= A <= B)")
            out.extend(f"random:{k}" for k in range(lo, hi + 1))
        else:
            out.append(item)
    if not out:
        raise BadInput(f"--guesses {text!r} names no guess")
    return out


def _search_default_methods() -> Sequence[str]:
    from pmoc_rs.search import DEFAULT_METHODS

    return DEFAULT_METHODS


def _route_names() -> Sequence[str]:
    from pmoc_rs.homotopy import ROUTES

    return ROUTES


def _cmd_search(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    import os

    from pmoc_rs.search import _resolve_problem, search

    problem = _resolve_problem(args.problem)
    if args.seed < 0:
        raise BadInput(f"--seed must be non-negative, got {args.seed}")
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    guesses = None if args.guesses is None else _expand_guesses(args.guesses)
    if args.routes is None:
        from pmoc_rs.search import default_routes

        routes = list(default_routes(problem))
    else:
        routes = [r.strip() for r in args.routes.split(",") if r.strip()]
    starts = args.starts
    if guesses is not None and "--starts" not in (args.argv or []):
        starts = len(guesses) * len(methods) * len(routes)
    store = None
    if not args.no_store:
        store = args.store
        if store is None:
            os.makedirs("pmoc-search", exist_ok=True)
            store = os.path.join("pmoc-search", f"{problem.name}.sqlite")
    result = search(problem, starts=starts, seed=args.seed, guesses=guesses, routes=routes, workers=args.workers, scheduler=args.scheduler,
                    store=store, time_budget=args.time_budget, run_budget=args.run_budget, methods=methods,
                    patience=args.patience, replay_tol=args.replay_tol, progress=None if args.quiet else err,
                    n=args.n, segments=args.segments, certify_tol=args.certify_tol, max_rounds=args.max_rounds,
                    max_nodes=args.max_nodes, **({"bounds": args.bounds} if args.bounds != "nodes" else {}), **dict(args.ipopt))
    if args.out and result.best is not None:
        result.best.save(args.out)
    if args.plot:
        result.plot(args.plot)
    if args.json:
        d = result.to_dict()
        d["wall_s"] = result.wall_s
        out.write(json.dumps(d) + "\n")
    else:
        out.write(result.table() + "\n")
        if result.best is not None:
            out.write(f"certified  yes: cost {result.best.cost:.10g}, tf {result.best.tf:.6g} "
                      f"(run {result.best_index}, {result.best.method}, {result.best.t.size} nodes)\n")
        else:
            out.write("certified  NO: no run was certified; try more --starts, a larger --time-budget or "
                      "--run-budget, or other --methods\n")
        if store:
            out.write(f"  store      {store}\n")
        if args.out:
            out.write(f"  saved      {args.out}\n" if result.best is not None else "  saved      nothing (no certified run)\n")
        if args.plot:
            out.write(f"  figure     {args.plot}\n")
    out.flush()
    if result.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_OK if result.best is not None else EXIT_NOT_CONVERGED



def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid number: {text!r}") from None
    if not (value >= 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def _add_track(sub) -> None:
    from pmoc_rs import tracking

    p = sub.add_parser("track", help="stabilize a solution (time-varying LQR) and test it under perturbations",
                       description="Build the time-varying LQR of pmoc_rs.stabilize along a solution file and "
                                   "simulate the closed loop on the true dynamics from a perturbed start on a "
                                   "perturbed chain. Without --samples: every coordinate offset by +RAD, every "
                                   "mass and inertia scaled by 1 + FRACTION; with it: seeded draws within those "
                                   "sizes. Exit 0 when every sample ends within the tolerances at tf + SETTLE, "
                                   "1 otherwise, 2 on bad input.")
    p.add_argument("file", metavar="FILE.npz")
    p.add_argument("--perturb", type=_non_negative_float, default=0.0, metavar="RAD",
                   help="initial offset of every coordinate (default: 0)")
    p.add_argument("--mass-error", type=_non_negative_float, default=0.0, metavar="FRACTION",
                   help="relative error of every mass and inertia (default: 0)")
    p.add_argument("--samples", type=_positive_int, default=None, metavar="N",
                   help="N seeded draws within --perturb and --mass-error instead of the one corner case")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws (default: 0)")
    p.add_argument("--settle", type=_non_negative_float, default=tracking.DEFAULT_SETTLE, metavar="S",
                   help=f"seconds after tf at which the end state is judged (default: {tracking.DEFAULT_SETTLE:g})")
    p.add_argument("--tol-q", type=_positive_float, default=tracking.DEFAULT_TOL_Q,
                   help=f"largest final |q - q*| in rad (default: {tracking.DEFAULT_TOL_Q:g})")
    p.add_argument("--tol-v", type=_positive_float, default=tracking.DEFAULT_TOL_V,
                   help=f"largest final |v - v*| in rad/s (default: {tracking.DEFAULT_TOL_V:g})")
    p.add_argument("--open-loop", action="store_true", help="no controller: the solution's forces as they are")
    p.add_argument("--workers", type=_positive_int, default=None, help="processes (default: all cores)")
    p.add_argument("--plot", metavar="FILE.png", help="the sweep (final error against perturbation size); "
                   "with one sample, that run's tracking figure")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(handler=_cmd_track)


def _cmd_track(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    import os

    import numpy as np

    from pmoc_rs import tracking
    from pmoc_rs.solution import load

    if not os.path.isfile(args.file):
        raise BadInput(f"no such solution file: {args.file!r}")
    if args.mass_error >= 1:
        raise BadInput(f"--mass-error {args.mass_error!r} must be < 1 (masses stay positive)")
    if args.seed < 0:
        raise BadInput(f"--seed must be non-negative, got {args.seed}")
    sol = load(args.file)
    ctl = None if args.open_loop else tracking.stabilize(sol)
    t_end = sol.tf + args.settle
    res = tracking.robustness(sol, ctl, samples=args.samples, perturb=args.perturb, mass_error=args.mass_error,
                              seed=args.seed, t_end=t_end, tol_q=args.tol_q, tol_v=args.tol_v,
                              workers=args.workers, open_loop=args.open_loop)
    if args.plot:
        if args.samples is None:
            s = res.samples[0]
            x0 = np.concatenate([sol.q_at(0.0) + np.asarray(s.dq0), sol.v_at(0.0)])
            plant = tracking.perturbed_chain(sol.chain, np.asarray(s.mass_scale))
            tracking.simulate(sol, ctl, x0=x0, chain=plant, t_end=t_end).plot(args.plot)
        else:
            res.plot(args.plot)
    ok = sum(s.ok for s in res.samples)
    if args.json:
        d = res.to_dict()
        d.update(file=args.file, problem=sol.name, perturb=args.perturb, mass_error=args.mass_error,
                 seed=args.seed, settle=args.settle, controller="open loop" if ctl is None else "tvlqr")
        if ctl is not None:
            d["goal_gain"] = np.asarray(ctl.goal_gain).tolist()
        out.write(json.dumps(d) + "\n")
    else:
        worst_q = max(s.error_q for s in res.samples)
        worst_v = max(s.error_v for s in res.samples)
        mode = "open loop" if ctl is None else "closed loop (time-varying LQR, then the goal's LQR)"
        out.write(f"{sol.name}: {mode}, {len(res.samples)} sample(s), perturb {args.perturb:g} rad, "
                  f"mass error {args.mass_error:g}\n")
        out.write(f"  within tolerance  {ok} of {len(res.samples)} (|q - q*| <= {args.tol_q:g}, "
                  f"|v - v*| <= {args.tol_v:g} at t = {t_end:.4g})\n")
        out.write(f"  worst final       |q - q*| {worst_q:.3g}, |v - v*| {worst_v:.3g}\n")
        for s in res.samples:
            if not s.ok and s.status != "ok":
                out.write(f"  sample {s.index}: {s.status}\n")
                break
        out.write(f"  wall              {res.wall_s:.1f} s\n")
    out.flush()
    return EXIT_OK if res.all_ok else EXIT_NOT_CONVERGED


_SUBCOMMANDS: Sequence[Callable] = (_add_solve, _add_verify, _add_search, _add_paper, _add_track)


# --------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pmoc", description="Polynomial mechanics and optimal control.")
    from pmoc_rs import __version__

    parser.add_argument("--version", action="version", version=f"pmoc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in _SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Run ``pmoc`` with ``argv`` (default ``sys.argv[1:]``) and return the exit code.

    Argparse usage errors (unknown options, unparsable numbers) print their message and give 2;
    ``--help`` gives 0. Nothing here calls ``sys.exit``.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)
    except SystemExit as exc:  # argparse: --help/--version (0) or a usage error (2, message printed)
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    out, err = sys.stdout, sys.stderr
    try:
        return int(args.handler(args, out, err))
    except (ValueError, BadInput) as exc:
        message = " ".join(str(exc).split()) or type(exc).__name__
        err.write(f"pmoc {args.command}: error: {message}\n")
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    raise SystemExit(main())
