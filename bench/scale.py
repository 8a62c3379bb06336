"""Speed at scale: per-node evaluation cost and per-iteration Ipopt cost, ours against CasADi on the same NLP.

Run (from the repository root)::

    python bench/scale.py                                  # acrobot, 3crobot; ode, pmoc, dae; the sizes below
    python bench/scale.py --links 3 --methods ode --nodes 1024 --single 32 64 --skip-casadi-above 1100
    python bench/scale.py --quick                          # a few seconds (the test suite runs it)

Cases. For every problem (``--links 2 3``: acrobot, 3crobot; or ``--problems NAME ...``) and
method (``--methods ode pmoc dae``): one polynomial of ``n`` nodes for each ``--single n``
(default 32, 64: the per-node comparison), and for each total ``--nodes N`` (default 64, 256,
1024, 1600) ``K = round(N / n)`` segments of ``n = --per-segment`` nodes (default 16), so that
large NLPs stay block sparse. Chebyshev-Lobatto grid, metric ``gauss`` (pmoc), start point our
``initial_point`` of guess ``"paper"``.

What is measured, per case (table 1, in microseconds per node, i.e. one call's time divided by
the total number of nodes ``N``):

- *Ours*: the ``NlpCore`` methods called directly from Python (the crossing is included, as it
  is inside Ipopt's callbacks): ``constraints(z)``, ``jacobian(z)``, ``hessian(z, sigma, lam)``,
  each at a point it has not seen (every call gets its own ``z``, the start point plus a
  perturbation of 1e-6, so the per-``z`` cache of the core never hits): the cost of a call
  from scratch. Columns "cached": ``jacobian``/``hessian`` right after ``constraints`` at the
  same ``z`` (what Ipopt does: it evaluates the constraints at a trial point before it asks for
  derivatives there), i.e. without the point-wise kernel of the constraints call.
- *CasADi*: the identical NLP in SX (``bench/vs_casadi.py:casadi_nlp``, checked entry by entry
  against ours by ``tests/test_bench_smoke.py``) given to ``casadi.nlpsol('ipopt')``; its own
  underlying functions ``nlp_g``, ``nlp_jac_g`` (which returns ``g`` too) and ``nlp_hess_l``
  (upper triangle) are called on the same numbers, with ``DM`` inputs built beforehand. CasADi
  has no cache: every call is from scratch. The Python crossing of one CasADi call (measured on
  a function of the same input size that returns one entry) is printed in the header; it is
  included in the CasADi columns, as ours is in ours.
- Best of ``--repeat`` calls for each, ours and CasADi's interleaved call by call (the machine
  is shared: both sides see the same load); the ratio ours / CasADi is of the same run. "check": the
  largest difference of ``g``, ``J`` and ``H`` between the two at the first point, relative to
  the largest entry (round-off: the two are the same NLP).
- CasADi's build time (``casadi_nlp`` + ``nlpsol``, which forms the symbolic Jacobian and
  Hessian) is reported; above ``--skip-casadi-above`` total nodes CasADi is not built (its
  build takes 10 to 70 s at 1024 nodes, most of it in nlpsol), and its columns say "skipped".

Table 2, per Ipopt iteration: one solve of each side from the same start point with the same
Ipopt options (``max_iter = --max-iter``, or ``--max-iter-large`` above ``--large`` nodes;
``tol 1e-8``, mumps, exact Hessian, ``print_timing_statistics yes`` written to a temporary
``output_file`` and parsed). Per iteration: wall time of the solve (ours: ``run_ipopt``'s
``ipopt_s``; CasADi: the solver call minus its final ``nlp_grad``), evaluation time (ours: every
callback timed in Python around the Rust call; CasADi: its ``t_wall_nlp_*`` statistics except
``nlp_grad``), evaluation share, the share of Ipopt's ``PDSystemSolverTotal`` (the KKT
factorizations and back solves, "KKT share", from Ipopt's own timing statistics: 3 decimals,
shown for solves of at least 0.2 s) and the non-evaluation share (``1 -`` evaluation share:
Ipopt and its linear algebra). The two sides use different Ipopt builds (cyipopt-wheels' and
CasADi's own; their versions and MUMPS versions are printed), so their linear-algebra times
differ by build too. "same iterates up to it.": the last iteration up to which both Ipopt
histories have the same objective and primal infeasibility (1e-6 relative; "all": the whole
solve). On hard starts (3crobot ode from the paper guess: from the first step) the two paths
part: the NLPs agree to round-off (1e-13), but the first KKT systems are nearly singular and
Ipopt amplifies the round-off (it does so with CasADi's functions inside our Ipopt build too),
so per-iteration times beyond that point are of different iterates (different line searches
and inertia corrections); table 1 is the like-for-like comparison.
``--no-ipopt`` leaves table 2 out.

``--threads T`` sets ``PMOC_THREADS`` (the Rust core's thread cap) for our side; CasADi's
functions run on one thread.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import ipopt_timers, provenance  # noqa: E402

PROBLEM_OF_LINKS = {2: "acrobot", 3: "3crobot"}
METHODS = ("ode", "pmoc", "dae")
GRID, METRIC = "chebyshev-lobatto", "gauss"


# --------------------------------------------------------------------------------------------
# Cases and set-up
# --------------------------------------------------------------------------------------------

def cases(single: Sequence[int], nodes: Sequence[int], per_segment: int) -> List[Tuple[int, int]]:
    """``(n, K)`` pairs: one polynomial for each ``single`` n, then ``K = round(N / per_segment)``
    segments of ``per_segment`` nodes for each total ``N`` (duplicates dropped, order kept)."""
    out: List[Tuple[int, int]] = [(int(n), 1) for n in single]
    for total in nodes:
        out.append((int(per_segment), max(1, int(round(total / per_segment)))))
    seen, uniq = set(), []
    for c in out:
        if c not in seen:
            seen.add(c)
            uniq.append(c)
    return uniq


def setup(name: str, method: str, n: int, k: int) -> Dict[str, Any]:
    """Our core, the problem, the start point (guess "paper"), variable and row bounds."""
    from pmoc_rs import problems as _problems
    from pmoc_rs.solve import build_core, constraint_bounds, initial_point, variable_bounds

    problem = _problems.get(name)
    t0 = time.perf_counter()
    core = build_core(problem, method, n, GRID, METRIC, segments=k)
    jst, hst = core.jacobian_structure(), core.hessian_structure()
    build = time.perf_counter() - t0
    z0 = initial_point(core, problem, _problems.initial_guess(problem, "paper"))
    lb, ub = variable_bounds(core, problem)
    cl, cu = constraint_bounds(core, problem)
    return {"problem": problem, "core": core, "z0": z0, "lb": lb, "ub": ub, "cl": cl, "cu": cu,
            "build": build, "nnz_j": len(jst[0]), "nnz_h": len(hst[0]), "jst": jst, "hst": hst}


def points(z0: np.ndarray, lb: np.ndarray, ub: np.ndarray, count: int, seed: int) -> List[np.ndarray]:
    """``count`` distinct points near ``z0`` (perturbation 1e-6 relative, inside the bounds)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        z = z0 + 1e-6 * np.maximum(1.0, np.abs(z0)) * rng.uniform(-1.0, 1.0, z0.size)
        out.append(np.ascontiguousarray(np.clip(z, lb, ub)))
    return out


def _best(f, args_list: Sequence[Tuple[Any, ...]], before=None) -> float:
    """Best wall time of ``f(*args)`` over the argument tuples (``before(*args)`` untimed first)."""
    best = math.inf
    for args in args_list:
        if before is not None:
            before(*args)
        t0 = time.perf_counter()
        f(*args)
        best = min(best, time.perf_counter() - t0)
    return best


# --------------------------------------------------------------------------------------------
# Per-call timings
# --------------------------------------------------------------------------------------------

def time_calls(s: Dict[str, Any], cas: Optional[Dict[str, Any]], repeat: int, lam: np.ndarray,
               sigma: float) -> Tuple[Dict[str, float], Optional[Dict[str, float]]]:
    """Best-of-``repeat`` call times, ours (new points; and cached) and CasADi's (``cas``: its
    nlpsol functions, or None), interleaved call by call so that both see the same machine load.
    Every timed call gets its own point (``points``), the same one on both sides."""
    core = s["core"]
    zs = points(s["z0"], s["lb"], s["ub"], 5 * repeat, seed=1)
    blocks = [zs[i * repeat:(i + 1) * repeat] for i in range(5)]
    ours = {k: math.inf for k in ("g", "j", "h", "j_cached", "h_cached")}
    theirs = {k: math.inf for k in ("g", "j", "h")}
    calls_o = {"g": core.constraints, "j": core.jacobian, "h": lambda z: core.hessian(z, sigma, lam)}
    calls_c: Dict[str, Any] = {}
    if cas is not None:
        import casadi as ca

        p, lam_dm, sig_dm = ca.DM(0, 1), ca.DM(lam), ca.DM(sigma)
        fg, fj, fh = cas["fns"]["nlp_g"], cas["fns"]["nlp_jac_g"], cas["fns"]["nlp_hess_l"]
        calls_c = {"g": lambda x: fg.call([x, p]), "j": lambda x: fj.call([x, p]),
                   "h": lambda x: fh.call([x, p, sig_dm, lam_dm])}
        dms = [[ca.DM(z) for z in blk] for blk in blocks[:3]]
        calls_c["g"](dms[0][0])  # warm-up
    core.constraints(s["z0"])  # warm-up (allocations, threads)

    def timed(f, x) -> float:
        t0 = time.perf_counter()
        f(x)
        return time.perf_counter() - t0

    for b, key in enumerate(("g", "j", "h")):
        for i in range(repeat):
            ours[key] = min(ours[key], timed(calls_o[key], blocks[b][i]))
            if calls_c:
                theirs[key] = min(theirs[key], timed(calls_c[key], dms[b][i]))
    for b, key in ((3, "j_cached"), (4, "h_cached")):
        for z in blocks[b]:
            core.constraints(z)
            ours[key] = min(ours[key], timed(calls_o[key[0]], z))
    return ours, (theirs if calls_c else None)


def casadi_build(s: Dict[str, Any], method: str, n: int, k: int, ipopt_opts: Dict[str, Any]) -> Dict[str, Any]:
    """``casadi_nlp`` + ``nlpsol`` (with the Ipopt options of the later solve) and its functions."""
    import casadi as ca
    import vs_casadi

    t0 = time.perf_counter()
    nlp = vs_casadi.casadi_nlp(s["problem"], method, n, GRID, METRIC, segments=k)
    solver = ca.nlpsol("solver", "ipopt", nlp, {"ipopt": dict(ipopt_opts), "print_time": False})
    t2 = time.perf_counter()
    fns = {name: solver.get_function(name) for name in ("nlp_g", "nlp_jac_g", "nlp_hess_l")}
    return {"solver": solver, "fns": fns, "build": t2 - t0,
            "nnz_j": fns["nlp_jac_g"].sparsity_out(1).nnz(), "nnz_h": fns["nlp_hess_l"].sparsity_out(0).nnz()}


def casadi_overhead(n_vars: int, repeat: int) -> float:
    """Best time of one Python call of a CasADi SX function of an ``n_vars`` input returning one entry."""
    import casadi as ca

    x = ca.SX.sym("x", n_vars)
    f = ca.Function("first", [x], [x[0]])
    xs = [(ca.DM(np.full(n_vars, float(i))),) for i in range(max(repeat, 5))]
    f.call([xs[0][0]])
    return _best(lambda a: f.call([a]), xs)


def check(s: Dict[str, Any], cas: Dict[str, Any], lam: np.ndarray, sigma: float) -> float:
    """Largest relative difference of g, J, H (ours vs CasADi) at the start point."""
    import casadi as ca
    import scipy.sparse as sp

    core, z = s["core"], s["z0"]
    nv, nc = int(core.n_vars), int(core.n_cons)
    p = ca.DM(0, 1)
    g_c = np.asarray(cas["fns"]["nlp_g"].call([ca.DM(z), p])[0]).ravel()
    j_c = cas["fns"]["nlp_jac_g"].call([ca.DM(z), p])[1].sparse()
    h_c = cas["fns"]["nlp_hess_l"].call([ca.DM(z), p, ca.DM(sigma), ca.DM(lam)])[0].sparse()
    g_o = np.asarray(core.constraints(z))
    r, c = (np.asarray(a) for a in s["jst"])
    j_o = sp.coo_matrix((np.asarray(core.jacobian(z)), (r, c)), shape=(nc, nv)).tocsr()
    r, c = (np.asarray(a) for a in s["hst"])
    h_o = sp.coo_matrix((np.asarray(core.hessian(z, sigma, lam)), (r, c)), shape=(nv, nv)).tocsr()
    h_o = h_o + sp.tril(h_o, -1).T                     # ours: lower triangle
    h_c = h_c + sp.triu(h_c, 1).T                      # CasADi: upper triangle

    def rel(a, b) -> float:
        diff = abs(a - b)
        m = diff.max() if sp.issparse(diff) else np.max(diff)
        top = abs(b).max() if sp.issparse(b) else np.max(np.abs(b))
        return float(m) / max(1.0, float(top))

    return max(rel(g_o, g_c), rel(j_o, j_c.tocsr()), rel(h_o, h_c.tocsr()))


# --------------------------------------------------------------------------------------------
# Ipopt
# --------------------------------------------------------------------------------------------

def parse_ipopt_file(path: str) -> Dict[str, Any]:
    """Wall times of Ipopt's timing statistics (``{name: seconds}``) and its version line."""
    out: Dict[str, Any] = {"version": "?"}
    try:
        with open(path) as fh:
            text = fh.read()
    except OSError:
        return out
    for line in text.splitlines():
        if line.startswith("This is Ipopt version"):
            out["version"] = line.strip().removeprefix("This is ").rstrip(".")
    out.update({name: wall for name, (_, _, wall) in ipopt_timers(text).items()})
    return out


class TimedCore:
    """``core`` with every evaluation timed and counted (what Ipopt's callbacks cost us)."""

    NAMES = ("objective", "gradient", "constraints", "jacobian", "hessian")

    def __init__(self, core: Any) -> None:
        self._c = core
        self.seconds = {k: 0.0 for k in self.NAMES}
        self.calls = {k: 0 for k in self.NAMES}
        for name in self.NAMES:
            setattr(self, name, self._timed(name, getattr(core, name)))

    def _timed(self, name: str, f):
        def call(*args):
            t0 = time.perf_counter()
            try:
                return f(*args)
            finally:
                self.seconds[name] += time.perf_counter() - t0
                self.calls[name] += 1
        return call

    def __getattr__(self, name: str) -> Any:
        return getattr(self._c, name)


def ipopt_options(max_iter: int, path: str) -> Dict[str, Any]:
    return {"tol": 1e-8, "max_iter": int(max_iter), "linear_solver": "mumps", "print_level": 0, "sb": "yes",
            "honor_original_bounds": "yes", "hessian_approximation": "exact",
            "print_timing_statistics": "yes", "output_file": path, "file_print_level": 5}


def solve_ours(s: Dict[str, Any], max_iter: int, path: str) -> Dict[str, Any]:
    from pmoc_rs._ipopt import run_ipopt

    tc = TimedCore(s["core"])
    res = run_ipopt(tc, s["z0"], s["lb"], s["ub"], ipopt_options(max_iter, path), cl=s["cl"], cu=s["cu"])
    it = max(int(res.iterations), 1)
    hist = [(h["obj"], h["inf_pr"]) for h in res.history]
    return {"iter": int(res.iterations), "status": res.status, "wall": res.ipopt_s, "eval": sum(tc.seconds.values()),
            "obj": float(res.obj), "calls": {k: v / it for k, v in tc.calls.items()}, "ipopt": parse_ipopt_file(path),
            "history": hist, "iters": [int(h["iter"]) for h in res.history]}


def solve_casadi(s: Dict[str, Any], cas: Dict[str, Any], path: str) -> Dict[str, Any]:
    """One solve with ``cas['solver']`` (built with ``ipopt_options(max_iter, path)``)."""
    solver = cas["solver"]
    t0 = time.perf_counter()
    sol = solver(x0=s["z0"], lbx=s["lb"], ubx=s["ub"], lbg=s["cl"], ubg=s["cu"])
    wall = time.perf_counter() - t0
    st = solver.stats()
    grad = float(st.get("t_wall_nlp_grad", 0.0))
    ev = sum(v for k, v in st.items() if k.startswith("t_wall_nlp_") and k != "t_wall_nlp_grad" and isinstance(v, float))
    it = max(int(st["iter_count"]), 1)
    calls = {"objective": st.get("n_call_nlp_f", 0) / it, "gradient": st.get("n_call_nlp_grad_f", 0) / it,
             "constraints": st.get("n_call_nlp_g", 0) / it, "jacobian": st.get("n_call_nlp_jac_g", 0) / it,
             "hessian": st.get("n_call_nlp_hess_l", 0) / it}
    its = st.get("iterations", {})
    hist = list(zip(its.get("obj", []), its.get("inf_pr", [])))
    return {"iter": int(st["iter_count"]), "status": st["return_status"], "wall": wall - grad, "eval": ev,
            "obj": float(sol["f"]), "calls": calls, "ipopt": parse_ipopt_file(path), "history": hist}


def same_path(a: Sequence[Tuple[float, float]], b: Sequence[Tuple[float, float]], iters: Sequence[int],
              rtol: float = 1e-6) -> str:
    """How far two Ipopt histories (per iteration callback: objective, primal infeasibility) agree
    to ``rtol``: "all", or the last iteration number (``iters``, of ``a``'s callbacks) before
    the first difference ("none" if the start differs)."""
    for i, ((fa, pa), (fb, pb)) in enumerate(zip(a, b)):
        if abs(fa - fb) > rtol * max(1.0, abs(fa)) or abs(pa - pb) > rtol * max(1.0, abs(pa)):
            return "none" if i == 0 else str(iters[i - 1])
    return "all" if len(a) == len(b) else str(iters[min(len(a), len(b)) - 1])


# --------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------

def _us(x: Optional[float], nodes: int) -> str:
    return "skipped" if x is None else f"{1e6 * x / nodes:.2f}"


def _ratio(a: Optional[float], b: Optional[float]) -> str:
    return "" if a is None or b is None or b <= 0 else f"{a / b:.2f}"


def _pct(x: Optional[float]) -> str:
    return "" if x is None else f"{100 * x:.0f} %"


def _kkt(r: Dict[str, Any]) -> Optional[float]:
    ip = r["ipopt"]
    tot, kkt = ip.get("OverallAlgorithm"), ip.get("PDSystemSolverTotal")
    if tot is None or kkt is None or tot < 0.2:
        return None
    return kkt / tot


def _load() -> Tuple[float, ...]:
    try:
        return tuple(os.getloadavg())
    except (OSError, AttributeError):
        return ()


def _row(cells: Sequence[Any]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def print_tables(rows: List[Dict[str, Any]], with_ipopt: bool) -> None:
    print()
    print("Table 1: one call per node [us] (call time / total nodes N), best of k; ours at a new point "
          "(no cache hit); 'cached': ours after constraints() at the same point")
    print()
    hdr = ["problem", "method", "n x K", "N", "vars", "cons", "nnz J ours / CasADi", "nnz H ours / CasADi",
           "g ours", "g CasADi", "g ratio", "J ours", "J CasADi", "J ratio", "H ours", "H CasADi", "H ratio",
           "J ours cached", "H ours cached", "build ours [s]", "build CasADi [s]", "check"]
    print(_row(hdr))
    print(_row(["---"] * len(hdr)))
    for r in rows:
        o, c, nn, cb = r["ours"], r.get("casadi"), r["N"], r.get("cas_build")
        cg, cj, ch = (None, None, None) if c is None else (c["g"], c["j"], c["h"])
        print(_row([
            r["name"], r["method"], f"{r['n']} x {r['K']}", nn, r["vars"], r["cons"],
            f"{r['nnz_j']} / {cb['nnz_j'] if cb else '-'}", f"{r['nnz_h']} / {cb['nnz_h'] if cb else '-'}",
            _us(o["g"], nn), _us(cg, nn), _ratio(o["g"], cg),
            _us(o["j"], nn), _us(cj, nn), _ratio(o["j"], cj),
            _us(o["h"], nn), _us(ch, nn), _ratio(o["h"], ch),
            _us(o["j_cached"], nn), _us(o["h_cached"], nn), f"{r['build']:.3f}",
            "skipped" if cb is None else f"{cb['build']:.1f}",
            "" if r.get("check") is None else f"{r['check']:.0e}",
        ]))
    if not with_ipopt:
        return
    print()
    print("Table 2: per Ipopt iteration (same start point, options and max_iter on both sides)")
    print()
    hdr = ["problem", "method", "n x K", "N", "it. ours / CasADi", "ms/it ours", "ms/it CasADi", "ratio",
           "eval ms/it ours", "eval ms/it CasADi", "eval share ours", "eval share CasADi",
           "KKT share ours", "KKT share CasADi", "non-eval share ours", "non-eval share CasADi",
           "g/J/H calls per it. ours", "g/J/H calls per it. CasADi", "objective ours / CasADi", "same iterates up to it."]
    print(_row(hdr))
    print(_row(["---"] * len(hdr)))

    def per(x, key):
        return None if x is None else 1e3 * x[key] / max(x["iter"], 1)

    def share(x):
        return None if x is None else x["eval"] / max(x["wall"], 1e-300)

    def calls(x):
        if x is None:
            return "skipped"
        k = x["calls"]
        return f"{k['constraints']:.1f}/{k['jacobian']:.1f}/{k['hessian']:.1f}"

    def fmt(x, spec=".1f"):
        return "skipped" if x is None else format(x, spec)

    for r in rows:
        o, c = r.get("ipopt_ours"), r.get("ipopt_casadi")
        if o is None:
            continue
        so, sc = share(o), share(c)
        print(_row([
            r["name"], r["method"], f"{r['n']} x {r['K']}", r["N"],
            f"{o['iter']} / {'skipped' if c is None else c['iter']}",
            fmt(per(o, "wall")), fmt(per(c, "wall")), _ratio(per(o, "wall"), per(c, "wall")),
            fmt(per(o, "eval")), fmt(per(c, "eval")), _pct(so), _pct(sc),
            _pct(_kkt(o)), _pct(None if c is None else _kkt(c)),
            _pct(None if so is None else 1 - so), _pct(None if sc is None else 1 - sc),
            calls(o), calls(c), f"{o['obj']:.6g} / {fmt(None if c is None else c['obj'], '.6g')}",
            "" if c is None else same_path(o["history"], c["history"], o["iters"]),
        ]))


# --------------------------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------------------------

def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--links", nargs="+", type=int, default=[2, 3], choices=sorted(PROBLEM_OF_LINKS),
                    help="2: acrobot, 3: 3crobot")
    ap.add_argument("--problems", nargs="+", default=None, help="problem names (instead of --links)")
    ap.add_argument("--nodes", nargs="+", type=int, default=[64, 256, 1024, 1600],
                    help="total node counts of the segmented cases")
    ap.add_argument("--per-segment", type=int, default=16, help="nodes per segment of the segmented cases")
    ap.add_argument("--single", nargs="*", type=int, default=[32, 64], help="single-polynomial node counts")
    ap.add_argument("--repeat", type=int, default=7, help="best of k calls")
    ap.add_argument("--skip-casadi-above", type=int, default=1100, help="no CasADi above this many total nodes")
    ap.add_argument("--max-iter", type=int, default=40)
    ap.add_argument("--max-iter-large", type=int, default=15, help="max_iter above --large total nodes")
    ap.add_argument("--large", type=int, default=1100)
    ap.add_argument("--threads", type=int, default=None, help="PMOC_THREADS for our side")
    ap.add_argument("--no-ipopt", action="store_true", help="per-call timings only (no table 2)")
    ap.add_argument("--no-casadi", action="store_true", help="ours only")
    ap.add_argument("--quick", action="store_true",
                    help="a few seconds: acrobot, n = 12 and 3 x 8 nodes, k = 2, 3 Ipopt iterations")
    args = ap.parse_args(argv)
    if args.quick:
        args.links, args.problems = [2], args.problems
        args.single, args.nodes, args.per_segment = [12], [24], 8
        args.repeat, args.max_iter, args.max_iter_large = 2, 3, 3
    if args.threads is not None:
        if args.threads < 1:
            ap.error("--threads must be >= 1")
        os.environ["PMOC_THREADS"] = str(args.threads)
    names = args.problems or [PROBLEM_OF_LINKS[d] for d in args.links]
    try:
        import casadi as ca
        cas_version = ca.__version__
    except ImportError:
        ca, cas_version = None, None
    use_casadi = ca is not None and not args.no_casadi

    import pmoc_rs

    print(f"# speed at scale: pmoc-rs ({os.path.dirname(pmoc_rs.__file__)}) vs "
          f"{'CasADi ' + cas_version + ' (SX, nlpsol ipopt)' if use_casadi else 'no CasADi (' + ('not installed' if ca is None else '--no-casadi') + ')'}; "
          f"grid {GRID}, metric {METRIC}, guess 'paper'; best of {args.repeat}; PMOC_THREADS="
          f"{os.environ.get('PMOC_THREADS', '(unset)')}, {os.cpu_count()} cores, load average "
          f"{' '.join(f'{x:.1f}' for x in _load())} at the start")
    print(f"# {provenance()}")
    if use_casadi:
        print(f"# CasADi above {args.skip_casadi_above} total nodes: skipped. Python crossing of one CasADi call "
              f"(1000 inputs, one output): {1e6 * casadi_overhead(1000, args.repeat):.1f} us")
    rng = np.random.default_rng(7)
    sigma = 0.7
    rows: List[Dict[str, Any]] = []
    ipopt_versions: Dict[str, str] = {}
    for name in names:
        for method in args.methods:
            for n, k in cases(args.single, args.nodes, args.per_segment):
                s = setup(name, method, n, k)
                core = s["core"]
                nn = n * k
                lam = rng.standard_normal(int(core.n_cons))
                row: Dict[str, Any] = {"name": name, "method": method, "n": n, "K": k, "N": nn,
                                       "vars": int(core.n_vars), "cons": int(core.n_cons),
                                       "nnz_j": s["nnz_j"], "nnz_h": s["nnz_h"], "build": s["build"]}
                max_iter = args.max_iter if nn <= args.large else args.max_iter_large
                with tempfile.TemporaryDirectory() as tmp:
                    cas = None
                    if use_casadi and nn <= args.skip_casadi_above:
                        opts = ipopt_options(max_iter, os.path.join(tmp, "casadi.txt"))
                        cas = casadi_build(s, method, n, k, opts)
                        row["cas_build"] = cas
                        row["check"] = check(s, cas, lam, sigma)
                    row["ours"], cas_t = time_calls(s, cas, args.repeat, lam, sigma)
                    if cas_t is not None:
                        row["casadi"] = cas_t
                    if not args.no_ipopt:
                        row["ipopt_ours"] = solve_ours(s, max_iter, os.path.join(tmp, "ours.txt"))
                        ipopt_versions["ours (cyipopt)"] = row["ipopt_ours"]["ipopt"]["version"]
                        if cas is not None:
                            row["ipopt_casadi"] = solve_casadi(s, cas, os.path.join(tmp, "casadi.txt"))
                            ipopt_versions["CasADi"] = row["ipopt_casadi"]["ipopt"]["version"]
                    if cas is not None:  # the functions are no longer needed (memory of large SX graphs)
                        row["cas_build"] = {k_: cas[k_] for k_ in ("build", "nnz_j", "nnz_h")}
                        del cas
                o = row["ours"]
                msg = (f"# done {name} {method} {n}x{k} (N={nn}): ours g/J/H {_us(o['g'], nn)}/{_us(o['j'], nn)}/"
                       f"{_us(o['h'], nn)} us/node")
                if "casadi" in row:
                    c = row["casadi"]
                    msg += (f", CasADi {_us(c['g'], nn)}/{_us(c['j'], nn)}/{_us(c['h'], nn)} "
                            f"(build {row['cas_build']['build']:.1f} s)")
                if "ipopt_ours" in row:
                    msg += f", Ipopt ours {1e3 * row['ipopt_ours']['wall'] / max(row['ipopt_ours']['iter'], 1):.1f} ms/it"
                if "ipopt_casadi" in row:
                    msg += f", CasADi {1e3 * row['ipopt_casadi']['wall'] / max(row['ipopt_casadi']['iter'], 1):.1f} ms/it"
                print(msg, flush=True)
                rows.append(row)
    print(f"# load average {' '.join(f'{x:.1f}' for x in _load())} at the end")
    if ipopt_versions:
        print("# Ipopt builds: " + "; ".join(f"{k}: {v}" for k, v in ipopt_versions.items()))
    print_tables(rows, not args.no_ipopt)
    return 0


if __name__ == "__main__":
    sys.exit(main())
