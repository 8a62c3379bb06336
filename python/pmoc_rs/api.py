"""The public entry points, composed above the layers (problem -> solution -> solve -> verify ->
refine -> search -> paper / cli): :func:`solve` is one solve (:func:`pmoc_rs.solve.solve_once`)
or, with ``refine=True``, the refinement loop of :mod:`pmoc_rs.refine` around it."""

from __future__ import annotations

from typing import Any, Callable, Dict, Optional, Sequence, Union

from pmoc_rs import problems as _problems
from pmoc_rs.methods import Method
from pmoc_rs.options import (SOLVE_DISCRETIZATION, SOLVE_REFINEMENT, SOLVE_TIME_BUDGET, Budget, Discretization,
                             Refinement, resolve, solve_discretization)
from pmoc_rs.problem import Guess, Problem
from pmoc_rs.refine import solve_refined
from pmoc_rs.solution import Solution
from pmoc_rs.solve import solve_once

__all__ = ["solve"]


_D, _R = SOLVE_DISCRETIZATION, SOLVE_REFINEMENT


def solve(problem: Union[Problem, str], method: Union[str, Method, None] = None, n: Optional[int] = None,
          grid: str = _D.grid, metric: str = "gauss",
          guess: Union[str, Solution, Guess, Any] = "paper", *, hessian: str = "exact",
          quadrature_points: Optional[int] = None,
          segments: Union[None, int, Sequence[float]] = None,
          progress: Optional[Callable[[Dict[str, float]], None]] = None,
          refine: Union[bool, Refinement] = False, certify_tol: float = _R.tol, refine_strategy: str = _R.strategy,
          max_rounds: int = _R.max_rounds, max_nodes: int = _R.max_nodes, refine_stall: bool = _R.stall,
          time_budget: Union[float, Budget] = SOLVE_TIME_BUDGET,
          on_round: Optional[Callable[[Dict[str, Any]], None]] = None,
          memory_limit: Optional[float] = None, bounds: str = _D.bounds,
          phases: Optional[Sequence[int]] = None, discretization: Optional[Discretization] = None,
          **ipopt_options: Any) -> Solution:
    """Transcribe ``problem`` and solve it with Ipopt.

    Parameters
    ----------
    problem : Problem or str
        A problem, or the name of a preset (:func:`pmoc_rs.problems.get`).
    method, n, segments : the discretization; what is not given is the paper's (``"pmoc"``,
        ``n = 64``, one polynomial), except that a refined solve (``refine=True``) that gives none
        of the three starts on the search's mesh: ``ode`` on 4 segments of 24 nodes (8 of 16 with
        finite input bounds), where acrobot cold starts certify 19 of 20 instead of 5 of 20
        (:func:`pmoc_rs.options.solve_discretization`).
    method : {"pmoc", "dae", "ode", "galerkin", "dmoc"} or :class:`pmoc_rs.methods.Method`
        A name of the registry :data:`pmoc_rs.methods.METHODS`, or an instance carrying its own
        options (``Pmoc(metric="lobatto")``, ``Galerkin(points=40)``; then ``metric`` and
        ``quadrature_points`` are not needed).
        ``dmoc`` is the fixed-order midpoint foil; its ``n`` is the number of uniform steps.
    n : int
        Number of grid nodes (>= 4), per segment.
    grid : {"chebyshev-lobatto", "chebyshev-gauss", "legendre-lobatto", "legendre-gauss"}
    metric : {"gauss", "lobatto", "quadrature"}
        The metric of ``pmoc`` (``docs/theory.md`` §3); ignored (recorded as ``"-"``) by other methods.
    guess : "paper", "linear", "random:SEED", a Solution, a solution ``.npz`` path, or a Guess
        The initial guess; solutions are interpolated onto the new grid (warm start).
    hessian : {"exact", "limited-memory"}
    quadrature_points : int, optional
        Gauss–Legendre points of ``galerkin`` (default ``ceil(3n/2)``).
    segments : int or sequence of float, optional
        ``K`` equal segments, or their bounds as fractions of ``tf`` (``[0, ..., 1]``): an hp
        discretization with ``q`` continuous and momentum matched at the junctions.
    progress : callable, optional
        Called once per Ipopt iteration with ``{"iter", "obj", "inf_pr", "inf_du", "mu"}``.
    refine : bool or :class:`pmoc_rs.options.Refinement`
        Solve, certify (:func:`pmoc_rs.verify`), and while the relative off-grid residual
        exceeds ``certify_tol``, refine (``refine_strategy``: ``"auto"``, ``"h"`` splits the worst
        segments, ``"p"`` raises ``n``) and solve again warm-started, within ``max_rounds``,
        ``max_nodes`` and ``time_budget`` seconds (a number or a :class:`pmoc_rs.options.Budget`;
        :mod:`pmoc_rs.refine`). The result's
        ``certified`` and ``refinement`` say how it ended. ``refine_stall=True`` also stops a
        refinement whose residual, at the rate it fell per doubling of the nodes, would not reach
        ``certify_tol`` within ``max_nodes`` (the search's runs do). A ``Refinement(tol, strategy,
        max_rounds, max_nodes, stall)`` turns refinement on with its own fields instead of the keywords.
    memory_limit : float, optional
        Largest estimated memory (bytes) of the NLP and its factorization (default: half the
        machine's memory); above it the solve is refused with a ValueError naming what fits.
    bounds : {"nodes", "everywhere", "states"}
        Where the problem's box bounds (``q_bounds``, ``u_bounds``, ``v_bounds``) are imposed:
        at the nodes (the default), or on the whole interpolant, by bounding its Bernstein
        coefficients on every segment (the NLP's hull rows, :func:`pmoc_rs.solve.hull_bounds`; needs ``n <= 24`` per segment). The
        certificate checks the bounds between the nodes either way; ``"everywhere"`` is what
        certifies a bang-bang (pure minimum-time) optimum, whose node-bounded polynomials overshoot.
        ``"states"``: the hull rows for ``q`` (and ``v``) only, the forces bounded at the nodes
        (what the refinement's switch rounds use when a state bound is active: a force that sits
        on its bound over a phase is constant there, and hull rows on it only make Ipopt thrash).
    phases : sequence of int, optional
        Moving segment boundaries (``docs/theory.md`` §7, moving segment boundaries): one phase
        index per segment (0, then equal or one more each segment); the boundaries between phases
        are unknowns (each phase at least ``solve.MIN_PHASE_SCALE`` of its nominal length), the
        segments of a phase keep their proportions. ``refine=True`` sets them itself where the
        solution has switches (:mod:`pmoc_rs.refine`); not for ``dmoc``.
    discretization : :class:`pmoc_rs.options.Discretization`, optional
        The mesh as one typed object (method with its options, ``n``, grid, segments, bounds),
        replacing the keywords ``method``, ``metric``, ``quadrature_points``, ``n``, ``grid``,
        ``segments`` and ``bounds``.
    on_round : callable, optional
        With ``refine=True``: called with each round's record (as in ``Solution.refinement``) as
        soon as that round is certified or not.
    **ipopt_options
        Passed to Ipopt (e.g. ``max_iter=500, tol=1e-10, print_level=5``).

    Returns
    -------
    Solution
        ``success`` is True only when Ipopt reports convergence (``solve_succeeded`` or
        ``solved_to_acceptable_level``, named in ``status``). SIGINT (Ctrl-C) stops Ipopt at its
        next iteration and returns the last iterate with ``status = "interrupted"``.

    Raises
    ------
    ValueError
        On bad input, including Ipopt options Ipopt rejects (``invalid_option``; for
        ``linear_solver`` the message lists the solvers this build can load) and problems whose
        NLP would not fit in memory (the message says which ``n`` would).
    """
    from pmoc_rs._ipopt import job

    # Resolved once (a preset built, a problem file read), not again in every refinement round.
    problem = _problems.resolve(problem)
    refining = refine is True or isinstance(refine, Refinement)
    method, n, segments = solve_discretization(problem, refining and discretization is None, method, n, segments)
    disc, ref = resolve(discretization, refine, {
        "method": method, "n": n, "grid": grid, "metric": metric, "quadrature_points": quadrature_points,
        "segments": segments, "bounds": bounds})
    with job():  # SIGINT stops Ipopt at its next iteration; status "interrupted"
        if ref is not None:
            ref = {"certify_tol": certify_tol, "refine_strategy": refine_strategy, "max_rounds": max_rounds,
                   "max_nodes": max_nodes, "refine_stall": refine_stall, **ref}
            return solve_refined(problem, method=disc["method"], n=disc["n"], grid=disc["grid"], metric=disc["metric"],
                                 guess=guess, segments=disc["segments"], certify_tol=ref["certify_tol"],
                                 strategy=ref["refine_strategy"], max_rounds=ref["max_rounds"],
                                 max_nodes=ref["max_nodes"], stall=ref["refine_stall"], time_budget=time_budget,
                                 hessian=hessian,
                                 quadrature_points=disc["quadrature_points"], progress=progress, on_round=on_round,
                                 memory_limit=memory_limit, bounds=disc["bounds"], phases=phases, **ipopt_options)
        return solve_once(problem, disc["method"], disc["n"], disc["grid"], disc["metric"], guess, hessian=hessian,
                          quadrature_points=disc["quadrature_points"], segments=disc["segments"], progress=progress,
                          memory_limit=memory_limit, bounds=disc["bounds"], phases=phases, **ipopt_options)
