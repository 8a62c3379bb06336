"""How to solve: transcribe a :class:`~pmoc_rs.Problem` and hand it to Ipopt.

Notes
-----
The NLP (residuals, sparse Jacobian, exact Lagrangian Hessian) lives in Rust
(``pmoc_rs._core.NlpCore``); this module only builds the decision vector from a guess, sets the
bounds, runs Ipopt (:mod:`pmoc_rs._ipopt`) and packs the result into a
:class:`~pmoc_rs.Solution`. Decision vector (node-major blocks; offsets from ``core.layout``):
``z = [Q (N*d) | V (N*d, ode only) | U (N*n_act) | tf (if free) | p (design lengths)]``.

Methods (``docs/theory.md`` §4, §7): ``pmoc`` with ``metric`` in ``gauss``, ``lobatto``, ``quadrature``;
``dae``; ``ode``; ``galerkin`` (de-aliased, exactly variational PMOC at ``quadrature_points``
Gauss–Legendre points, default ``ceil(3n/2)``). ``metric`` is ignored by the other methods and
recorded as ``"-"``.
"""

from __future__ import annotations

import numbers
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Union

import numpy as np

from pmoc_rs.errors import InvalidInput
from pmoc_rs import _core
from pmoc_rs._ipopt import run_ipopt
from pmoc_rs.methods import (METHODS, METRICS, HullBound, Method, NlpSpec, _check_n, as_method, nlp_spec,
                             segment_fractions)
from pmoc_rs.options import BOUNDS, GRIDS, check_choice
from pmoc_rs.problem import Guess, Problem
from pmoc_rs.solution import Solution

__all__ = ["solve_once", "build_core", "NlpSpec", "HullBound", "nlp_spec", "segment_fractions", "METHODS", "METRICS", "GRIDS", "BOUNDS", "WARM_START_OPTIONS", "BOUNDED_OPTIONS",
           "POLISH_OPTIONS", "MIN_PHASE_SCALE", "check_phases"]

#: Ipopt options of a solve warm-started on the guess's own mesh (same method, grid, nodes and
#: segments: the start is the guess's node values, exactly), unless the caller sets them.
#: Ipopt's defaults push the start 1 % into the box (``bound_push = bound_frac = 0.01``): a final
#: time at its bound 10 moves to 9.9, which on a chaotic swing-up undoes the warm start; and the
#: barrier restarts at ``mu = 0.1``. Measured (3crobot, soft goal rho = 3, 992 nodes, from a
#: converged point of the same penalty with tf = 10): defaults wandered to cost 145 in 25 iterations (from 2.52); these options
#: re-converged to 2.5218 in 11 iterations, 4.6 s. On a new mesh (refinement rounds) the start is
#: an interpolant and the defaults stay for problems without inequalities: there these options
#: certified fewer acrobot cold starts (17 of random:1..20 against 19). With path constraints or
#: finite box bounds they apply to every warm start (new meshes too): measured on the 5-link reach
#: around a keep-out circle (r = 0.11, dae, 684 -> 792 nodes), the first refinement round with the
#: defaults went from cost 0.868 to 172 and hit its time cap; with these options every round
#: re-converged in 9-16 iterations and the reach certified in 39 s.
WARM_START_OPTIONS = {"bound_push": 1e-9, "bound_frac": 1e-9, "mu_init": 1e-6}

#: Ipopt options of a solve with finite box bounds, unless the caller sets them (path
#: constraints keep Ipopt's default: measured, the 5-link reach around a keep-out circle then
#: certifies at 0.9581081; with these options its refinement ended uncertified at 0.9673, the
#: circle grazed by 1.5e-6 between the nodes). Ipopt relaxes every bound by ``bound_relax_factor`` (1e-8 by default) and lets the nodes
#: of an active arc scatter inside that sliver; the interpolant between them then oscillates, and
#: its second derivative, amplified by ``n^4``, leaves the certificate's off-grid residual at
#: 1e-5..9e-4 even where the mesh is exactly right (measured: Breakwell, l = 0.1, ode and pmoc,
#: 8 and 16 nodes per segment with junctions at the switches 0.3 and 0.7). Without the relaxation
#: the same solves certify at residual <= 2e-12 and cost 4.4444444 + 3e-8 (``docs/switches.md``).
BOUNDED_OPTIONS = {"bound_relax_factor": 0.0}

#: Ipopt options of the polish solve of a mesh whose boundaries move onto the switches
#: (:mod:`pmoc_rs.refine`): the bounds kept exactly and the KKT conditions to 1e-12, so the cost is
#: the discrete optimum's to ~1e-12 (Breakwell: |J - 4/(9 l)| = 4e-13; the double integrator's
#: minimum time 2 + 2e-12).
POLISH_OPTIONS = {"bound_relax_factor": 0.0, "tol": 1e-12}

#: The smallest a phase of moving segment boundaries may shrink to, as a fraction of its nominal
#: duration (``phases=``; ``docs/theory.md``, moving segment boundaries).
MIN_PHASE_SCALE = 0.01


def _same_mesh(guess: Any, method: str, n: int, grid: str, segments: Any) -> bool:
    """Whether ``guess`` is a Solution on exactly the mesh about to be solved."""
    if not isinstance(guess, Solution) or guess.method != method or guess.grid != grid or guess.n != n:
        return False
    mine = segment_fractions(segments)
    if guess.segment_bounds is None:
        return len(mine) == 2
    theirs = np.asarray(guess.segment_bounds, dtype=float) / float(guess.tf)
    return theirs.size == len(mine) and bool(np.allclose(theirs, mine, rtol=0.0, atol=1e-12))

_INF = 1e20


def _guess_array(name: str, arr: np.ndarray, shape: tuple) -> np.ndarray:
    arr = np.asarray(arr, dtype=float)
    if arr.shape != shape:
        raise InvalidInput(f"guess {name} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InvalidInput(f"guess {name} is not finite at index {tuple(int(i) for i in bad)}: {arr[tuple(bad)]}")
    return arr


def _machine_memory() -> float:
    """Physical memory in bytes (POSIX sysconf), or 8 GiB where the system does not say."""
    import os

    try:
        return float(os.sysconf("SC_PAGE_SIZE")) * float(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 8.0 * 2.0 ** 30


#: Largest estimated NLP memory (bytes) a solve may build; default: half the machine's memory.
#: Set it (bytes) to allow more or less.
MEMORY_LIMIT: Optional[float] = None


def estimate_memory(problem: Problem, method: Union[str, Method], n: int, n_segments: int) -> float:
    """An upper estimate (bytes) of what the NLP and its factorization need
    (:meth:`pmoc_rs.methods.Method.estimate_memory`)."""
    return as_method(method).estimate_memory(problem, n, n_segments)


def check_memory(problem: Problem, method: Union[str, Method], n: int, n_segments: int,
                 limit: Optional[float] = None) -> None:
    """ValueError when :func:`estimate_memory` exceeds ``limit`` (default :data:`MEMORY_LIMIT`,
    else half the machine's memory), naming the largest ``n`` and segment count that fit."""
    lim = float(limit if limit is not None else (MEMORY_LIMIT or 0.5 * _machine_memory()))
    need = estimate_memory(problem, method, n, n_segments)
    if need <= lim:
        return
    n_fit = n
    while n_fit > 4 and estimate_memory(problem, method, n_fit, n_segments) > lim:
        n_fit = max(4, int(n_fit * 0.9))
    k_fit = max(1, int(lim // max(estimate_memory(problem, method, n, 1), 1.0)))
    hint = f"n <= {n_fit} with {n_segments} segment(s)"
    if as_method(method).supports_segments and estimate_memory(problem, method, n, 1) <= lim:
        hint += f", or at most {k_fit} segment(s) of n = {n}"
    raise InvalidInput(f"n = {n} with {n_segments} segment(s) needs about {need / 2**30:.3g} GiB for method "
                       f"{as_method(method).name!r}, above the limit of {lim / 2**30:.3g} GiB (solve's memory_limit, default half the machine's memory); would fit: {hint}")


def build_core(problem: Problem, method: Union[str, Method], n: int, grid: str = "chebyshev-lobatto",
               metric: Optional[str] = None, quadrature_points: Optional[int] = None,
               segments: Union[None, int, Sequence[float]] = None, memory_limit: Optional[float] = None,
               bounds: str = "nodes", phases: Optional[Sequence[int]] = None,
               rate_weights: Sequence[float] = ()) -> Any:
    """The Rust NLP for ``problem`` (validated arguments; too large a problem is a ValueError).
    ``method`` a :class:`~pmoc_rs.methods.Method` or its name (with the string conveniences
    ``metric`` and ``quadrature_points``); ``bounds="everywhere"`` adds the Bernstein hull rows
    (box bounds between the nodes, :func:`hull_bounds`), ``"states"`` those of ``q`` and ``v`` only; ``phases`` (one entry per segment,
    :func:`check_phases`) lets the phase boundaries move; ``rate_weights`` (one per actuated joint,
    or empty) adds the force-rate penalty (a regularization: :data:`pmoc_rs.refine.RATE_KAPPA`)."""
    meth = as_method(method, metric, quadrature_points)
    bounds = check_choice("bounds", bounds, BOUNDS)
    if memory_limit is not None and not (isinstance(memory_limit, (int, float)) and memory_limit > 0):
        raise InvalidInput(f"memory_limit must be a positive number of bytes, got {memory_limit!r}")
    n_segments = len(segment_fractions(segments)) - 1 if meth.supports_segments else 1
    check_memory(problem, meth, n, n_segments, memory_limit)
    hull = hull_bounds(problem, meth) if bounds in ("everywhere", "states") else []
    if bounds == "states":
        hull = [h for h in hull if h.block != "u"]
    meth.check(problem, phases, hull)
    if meth.supports_segments:
        phases = check_phases(phases, n_segments)
    # Their number and signs are checked where the penalty is built (the Rust NLP); here only that
    # they are numbers at all.
    try:
        rate_weights = tuple(float(x) for x in rate_weights)
    except (TypeError, ValueError):
        raise InvalidInput(f"rate_weights must be numbers, one weight >= 0 per actuated joint, got {rate_weights!r}") from None
    return meth.build(problem, n, grid, segments, phases, hull, rate_weights)


def check_phases(phases: Optional[Sequence[int]], n_segments: int) -> Optional[List[int]]:
    """``phases`` validated: one phase index per segment, starting at 0, each next one equal or
    one more (contiguous runs of segments); None stays None (fixed boundaries)."""
    if phases is None:
        return None
    if isinstance(phases, (str, bytes)) or not isinstance(phases, Sequence):
        raise InvalidInput(f"phases must be a sequence of phase indices, one per segment, got {phases!r}")
    out = []
    for x in phases:
        if isinstance(x, bool) or not isinstance(x, numbers.Integral):
            raise InvalidInput(f"phases must hold integers, got {x!r} in {list(phases)!r}")
        out.append(int(x))
    if len(out) != n_segments:
        raise InvalidInput(f"phases has {len(out)} entries for {n_segments} segment(s): {out}")
    if out[0] != 0 or any(b - a not in (0, 1) for a, b in zip(out, out[1:])):
        raise InvalidInput(f"phases must start at 0 and rise by 0 or 1 from one segment to the next, got {out}")
    return out


def hull_bounds(problem: Problem, method: Union[str, Method]) -> List[HullBound]:
    """The box bounds kept between the nodes by ``bounds="everywhere"``: every component of ``q``,
    ``v`` (``ode``) and ``u`` (actuated joints) with a finite bound, in that order."""
    act = np.flatnonzero(problem.chain.actuated)
    out = []
    for name in ("q", "v", "u") if as_method(method).velocity_unknowns(problem) else ("q", "u"):
        box = _box(problem, name, list(act))
        if box is None:
            continue
        for c, (lo, hi) in enumerate(zip(*box)):
            if np.isfinite(lo) or np.isfinite(hi):
                out.append(HullBound(name, c, float(lo), float(hi)))
    return out


def constraint_bounds(core: Any, problem: Problem) -> tuple:
    """``cl, cu`` of the rows: the core's own (0 for the equalities; the path constraints' and
    hull rows' bounds), and ``-inf, inf`` (Ipopt's 1e20) on the boundary rows of free (nan)
    boundary values and of soft goals, which then constrain nothing (their target, 0, is moot)."""
    cl, cu = (np.clip(np.asarray(a, dtype=float), -_INF, _INF) for a in core.row_bounds())
    b, d = int(core.layout.boundary), problem.n_links
    for j, key in enumerate(("q0", "v0", "qf", "vf")):
        free = np.flatnonzero(np.isnan(getattr(problem, key)))
        cl[b + j * d + free], cu[b + j * d + free] = -_INF, _INF
    soft = b + 2 * d + np.flatnonzero(problem.goal_weights > 0)
    cl[soft], cu[soft] = -_INF, _INF
    return cl, cu


def _box(problem: Problem, name: str, act: List[int]) -> Optional[tuple]:
    """The problem's box bounds ``(lower, upper)`` on the block ``name`` (``u``: actuated entries)."""
    box = {"q": problem.q_bounds, "v": problem.v_bounds, "u": problem.u_bounds}[name]
    if box is None:
        return None
    lo, hi = (np.asarray(x, dtype=float) for x in box)
    return (lo[act], hi[act]) if name == "u" else (lo, hi)


#: Largest number of nodes per segment for ``bounds="everywhere"`` (the Rust NLP's limit: the
#: Bernstein matrix's condition grows like ``2^n``, 4e6 at 24, 1e9 at 32).
MAX_HULL_NODES = int(_core.MAX_HULL_NODES)


def initial_point(core: Any, problem: Problem, guess: Guess) -> np.ndarray:
    """The decision vector of ``guess`` on ``core``'s layout: every sampled block (``q``, ``v``,
    ``u``) is the guess at that block's times; ``v`` without a guess velocity is the derivative
    of the interpolant of ``q``."""
    lay = core.layout
    lo, hi = problem.tf_bounds
    tf = float(np.clip(guess.tf, lo, hi))
    z = np.zeros(lay.n_vars)
    act = list(core.actuated_indices)
    z = _set_tf_and_params(z, lay, problem, tf, guess)
    if getattr(lay, "scale", None) is not None:
        z[lay.scale:lay.scale + lay.n_phases] = tf  # the nominal mesh: every phase at scale tf
    later = []
    for b in lay.blocks.values():
        f = getattr(guess, b.name)
        if f is None:  # only v may be missing
            later.append(b)
            continue
        times = tf * np.asarray(b.times)
        vals = _at_own_nodes(guess, b.name, times)
        if vals is None:
            vals = f(times)
        vals = _guess_array(b.name, vals, (b.rows, lay.n_links))
        z[b.offset:b.stop] = (vals[:, act] if b.name == "u" else vals).reshape(-1)
    for b in later:
        z[b.offset:b.stop] = core.q_derivative(z)
    return z


def _at_own_nodes(guess: Guess, name: str, times: np.ndarray) -> Optional[np.ndarray]:
    """The guess's node values of ``name`` when ``times`` are exactly its node times (a solution
    on the same mesh), else None: at a segment junction the node list holds each side's value,
    where an interpolant has one."""
    nodes = guess.nodes
    if not nodes or name not in nodes or nodes["t"].shape != times.shape:
        return None
    scale = max(1.0, float(np.max(np.abs(times)))) if times.size else 1.0
    if not np.allclose(nodes["t"], times, rtol=0.0, atol=1e-12 * scale):
        return None
    return nodes[name]


def _set_tf_and_params(z: np.ndarray, lay: Any, problem: Problem, tf: float,
                       guess: Guess) -> np.ndarray:
    """Writes ``tf`` (when free) and the guess's design lengths, clipped into their bounds."""
    if lay.free_tf:
        z[lay.tf] = tf
    p = _guess_array("params", guess.params, (lay.n_design,))
    if p.size:
        lower = np.array([b[0] for b in problem.design_bounds])
        upper = np.array([b[1] for b in problem.design_bounds])
        z[lay.p:lay.p + p.size] = np.clip(p, lower, upper)
    return z


def variable_bounds(core: Any, problem: Problem) -> tuple:
    """Lower and upper bounds on ``z`` (``+-1e20`` is Ipopt's infinity): the problem's box bounds on
    every row of the ``q``, ``v`` and ``u`` blocks, the ``tf`` bounds and the design bounds."""
    lay = core.layout
    lb = np.full(lay.n_vars, -_INF)
    ub = np.full(lay.n_vars, _INF)
    act = list(core.actuated_indices)
    for b in lay.blocks.values():
        box = _box(problem, b.name, act)
        if box is None:
            continue
        lo, hi = box
        lb[b.offset:b.stop] = np.tile(np.maximum(lo, -_INF), b.rows)
        ub[b.offset:b.stop] = np.tile(np.minimum(hi, _INF), b.rows)
    if lay.free_tf:
        lb[lay.tf], ub[lay.tf] = problem.tf_bounds
    for r, (a, b_) in enumerate(problem.design_bounds):
        lb[lay.p + r], ub[lay.p + r] = a, b_
    if getattr(lay, "scale", None) is not None:
        # Phase p's duration is S_p times its nominal share of tf: at least MIN_PHASE_SCALE of
        # it (at the smallest tf), at most all of the largest tf.
        frac = np.diff(np.asarray(lay.segment_bounds, dtype=float))
        share = np.bincount(np.asarray(lay.phases, dtype=np.int64), weights=frac, minlength=lay.n_phases)
        lo_tf, hi_tf = problem.tf_bounds
        lb[lay.scale:lay.scale + lay.n_phases] = MIN_PHASE_SCALE * lo_tf
        ub[lay.scale:lay.scale + lay.n_phases] = hi_tf / share
    return lb, ub


def unpack(core: Any, problem: Problem, z: np.ndarray) -> Dict[str, Any]:
    """Node values ``t, q, v, u`` (u at every joint) in the solution file's format, ``tf``, the
    design lengths and the segment bounds (None for one polynomial), from ``z``."""
    lay = core.layout
    d = lay.n_links
    tf = float(z[lay.tf]) if lay.free_tf else float(problem.tf_bounds[0])
    t, q, v, ua, bounds = (np.asarray(a, dtype=float) for a in core.node_values(np.ascontiguousarray(z)))
    m = t.size
    u = np.zeros((m, d))
    u[:, list(core.actuated_indices)] = ua.reshape(m, lay.n_act)
    return {"t": tf * t, "q": q.reshape(m, d), "v": v.reshape(m, d), "u": u, "tf": tf,
            "p": z[lay.p:lay.p + lay.n_design].copy(),
            "segment_bounds": None if bounds.size == 2 else tf * bounds, "grid": lay.grid}


def solve_once(problem: Union[Problem, str], method: str = "pmoc", n: int = 64,
               grid: str = "chebyshev-lobatto", metric: str = "gauss",
               guess: Union[str, Solution, Guess, Any] = "paper", *, hessian: str = "exact",
               quadrature_points: Optional[int] = None,
               segments: Union[None, int, Sequence[float]] = None,
               progress: Optional[Callable[[Dict[str, float]], None]] = None,
               memory_limit: Optional[float] = None, bounds: str = "nodes",
               phases: Optional[Sequence[int]] = None, rate_weights: Sequence[float] = (),
               **ipopt_options: Any) -> Solution:
    """One transcription solved once by Ipopt, no refinement: the layer below
    :mod:`pmoc_rs.refine`. The public :func:`pmoc_rs.solve` (``pmoc_rs.api``) documents every
    argument and composes this with the refinement. ``rate_weights`` (one per actuated joint)
    adds the force-rate penalty to what Ipopt minimizes; the Solution's ``cost`` is the
    problem's own cost without it, and ``timings["regularization"]`` its value."""
    from pmoc_rs._ipopt import job

    with job():  # SIGINT stops Ipopt at its next iteration; status "interrupted"
        return _solve_once(problem, method, n, grid, metric, guess, hessian, quadrature_points, segments,
                           progress, ipopt_options, memory_limit, bounds, phases, rate_weights)


def _solve_once(problem: Union[Problem, str], method: str, n: int, grid: str, metric: str, guess: Any,
                hessian: str, quadrature_points: Optional[int], segments: Any,
                progress: Optional[Callable[[Dict[str, float]], None]],
                ipopt_options: Dict[str, Any], memory_limit: Optional[float] = None,
                bounds: str = "nodes", phases: Optional[Sequence[int]] = None,
                rate_weights: Sequence[float] = ()) -> Solution:
    t_start = time.perf_counter()
    if not isinstance(problem, Problem):
        from pmoc_rs import problems as _problems
        problem = _problems.resolve(problem)
    meth = as_method(method, metric, quadrature_points)
    grid = check_choice("grid", grid, GRIDS)
    n = _check_n(n)
    if isinstance(guess, Guess):
        g, guess_name = guess, guess.source or "guess"
    else:
        from pmoc_rs import problems as _problems
        g = _problems.initial_guess(problem, guess)
        guess_name = guess if isinstance(guess, str) else (g.source or "solution")
    core = build_core(problem, meth, n, grid, None, None, segments, memory_limit, bounds, phases, rate_weights)
    z0 = initial_point(core, problem, g)
    lb, ub = variable_bounds(core, problem)
    setup_s = time.perf_counter() - t_start
    if not np.all(np.isfinite(z0)):
        raise InvalidInput("the initial point is not finite (the guess or the problem data overflow); "
                           "check the problem's numbers or try guess='linear'")
    try:
        c0 = np.asarray(core.constraints(z0), dtype=float)
    except _core.ConvergenceError as exc:
        raise InvalidInput(f"the problem cannot be evaluated at the initial point ({exc}): degenerate chain "
                           "data (lengths, masses, inertias, gravity)") from None
    if not (np.all(np.isfinite(c0)) and np.isfinite(float(core.objective(z0)))):
        # Ipopt's MUMPS was seen to crash (SIGSEGV) on NaN constraints at the starting point.
        raise InvalidInput(f"the constraints are not finite at the initial point (first bad row "
                           f"{int(np.flatnonzero(~np.isfinite(c0))[0]) if not np.all(np.isfinite(c0)) else -1}): "
                           "the problem's numbers overflow (lengths, boundary values, tf bounds?)")
    cl, cu = constraint_bounds(core, problem)
    # A warm start of a problem with inequalities (path rows, finite box bounds on the core's
    # blocks) carries their active set, which Ipopt's default barrier restart (mu = 0.1, the start
    # pushed 1 % into the box) throws away: keep the start on any mesh then.
    bounded = bool(hull_bounds(problem, meth))
    inequalities = bool(problem.path_constraints) or bounded
    # A Guess carrying node values at exactly this mesh's times (a time-scaled solution) is a warm
    # start on its own mesh too.
    tf0 = float(np.clip(g.tf, *problem.tf_bounds))
    on_nodes = isinstance(guess, Guess) and all(
        _at_own_nodes(guess, b.name, tf0 * np.asarray(b.times)) is not None for b in core.layout.blocks.values())
    if _same_mesh(guess, meth.name, n, grid, segments) or on_nodes or (isinstance(guess, Solution) and inequalities):
        ipopt_options = {**WARM_START_OPTIONS, **ipopt_options}
    if bounded:
        ipopt_options = {**BOUNDED_OPTIONS, **ipopt_options}
    res = run_ipopt(core, z0, lb, ub, ipopt_options, hessian=hessian, progress=progress, cl=cl, cu=cu)
    out = unpack(core, problem, res.x)
    lengths = np.asarray(problem.chain.lengths, dtype=float).copy()
    lengths[list(problem.design)] = out["p"]
    chain = problem.chain.with_lengths(lengths) if len(problem.design) else problem.chain
    lay = core.layout
    nd = lay.n_dynamics
    mult = {"dynamics": res.mult_g[:nd], "junctions": res.mult_g[nd:lay.boundary],
            "boundary": res.mult_g[lay.boundary:lay.equalities],
            "equalities": res.mult_g[lay.equalities:lay.path],
            "path": res.mult_g[lay.path:lay.path + lay.n_path], "hull": res.mult_g[lay.hull:lay.hull + lay.n_hull],
            "lower": res.mult_x_L, "upper": res.mult_x_U}
    if lay.n_hull:
        # Per segment, the largest Bernstein-row multiplier.
        per = np.zeros(lay.n_segments)
        np.maximum.at(per, np.asarray(lay.hull_segments, dtype=np.int64), np.abs(mult["hull"]))
        mult["hull_segments"] = per
    # Per node and joint, the box bounds' multipliers (upper minus lower: > 0 pressing on the
    # upper bound), for the switching structure (pmoc_rs.switching).
    if meth.collocation:
        act = list(core.actuated_indices)
        signed = res.mult_x_U - res.mult_x_L
        for b in lay.blocks.values():
            m = np.zeros((b.rows, lay.n_links))
            vals = signed[b.offset:b.stop].reshape(b.rows, b.width)
            if b.name == "u":
                m[:, act] = vals
            else:
                m[:] = vals
            mult[f"{b.name}_bound"] = m
    total = time.perf_counter() - t_start
    regularization = float(core.regularization(res.x)) if any(rate_weights) else 0.0
    return Solution(
        problem=problem, method=meth.name, grid=out.get("grid", grid), metric=meth.metric,
        n=n, t=out["t"], q=out["q"], v=out["v"], u=out["u"], tf=out["tf"],
        params={f"l{i + 1}": float(x) for i, x in zip(problem.design, out["p"])}, chain=chain,
        cost=float(core.objective(res.x)) - regularization, iterations=res.iterations, status=res.status,
        success=res.success,
        timings={"total_s": total, "setup_s": setup_s, "ipopt_s": res.ipopt_s, "callbacks_s": res.callbacks_s,
                 **({"regularization": regularization} if any(rate_weights) else {})},
        multipliers=mult, guess=str(guess_name), segment_bounds=out["segment_bounds"],
        history=res.history)
