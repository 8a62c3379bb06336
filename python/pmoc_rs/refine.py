"""Refinement until the certificate passes (issue 7, ``docs/theory.md`` §7).

Optimizers on these problems happily return optima that the grid does not resolve. This module
wraps one solve (:func:`pmoc_rs.solve.solve_once`): solve, certify with :func:`pmoc_rs.verify`, and while the
certificate fails, refine the discretization and solve again, warm-started from the last
solution, until it passes or a stated budget runs out.

Notes
-----
Refinement strategies (``strategy``):

``"h"``
    Split every segment whose relative off-grid residual exceeds ``certify_tol`` into two
    halves (all segments when none does, e.g. when only the boundary or Ipopt failed).
``"p"``
    Raise the number of nodes per segment by half (``n -> ceil(1.5 n)``).
``"auto"`` (default)
    ``"p"`` while ``n < 16``, then ``"h"``: segments keep the Jacobian block-sparse (cost linear
    in the number of segments), where a single polynomial would grow as ``n^2``.

How ``auto`` relates to the ph rule of GPOPS-II and Dymos (Patterson, Hager and Rao, "A ph mesh
refinement method for optimal control", 2015): there a segment with relative error ``e_k > tol``
and ``n_k`` nodes needs ``p_k = ceil(log(e_k / tol) / log(n_k))`` more nodes, and when
``n_k + p_k`` exceeds the largest degree allowed it is split into ``max(2, ceil((n_k + p_k) /
N_min))`` segments. Here every segment of a mesh has the same ``n``; from 16 nodes on, ``auto``
is that rule with ``N_min = N_max = n``: ``p_k <= n`` whenever ``e_k / tol <= n^n`` (1e33 at
``n = 24``), so the count is always 2, the halving used here. Below 16 nodes the degree of
every segment is raised by half at once.

A round is certified when Ipopt converged (``Solution.success``) *and* the certificate passed.
Rounds that stay resolved: a round that fails to converge (also: cut by its time cap) or whose
residual jumps above 10 times the best round's is *rejected*; the next round restarts from the
best round's solution and mesh in a way not tried from it yet: the degree raised (``p``), the
worst segments split (``h``), every segment split. When all of those jumped too, the jump is what
finer meshes agree on and the refinement follows it (the rejected round becomes the reference).
The rounds record ``rejected`` and, after a rejection, ``next`` (what the next round does).

Switches (``docs/theory.md`` §7, switches and the cost's accuracy): after every converged round the
arcs of its active box bounds are read off (:mod:`pmoc_rs.switching`). When a switch lies inside a
segment, or the switching structure differs from the current phases, the next round is a *switch
round* (at most ``MAX_SWITCH_ROUNDS``): phase boundaries at the switches (a bang-bang jump over a
few nodes taken once, where the nodal values cross; arcs of fewer than ``SWITCH_MIN_NODES`` nodes
or ``SWITCH_MIN_LENGTH`` of tf left out), moving, the bounds kept on the whole interpolant
(``bounds="everywhere"`` up to 24 nodes per segment) when a state bound is active (input arcs
alone: at the nodes), Ipopt polished (:data:`pmoc_rs.solve.POLISH_OPTIONS`), warm-started. A switch
round is exempt from the jump rule unless the round it came from was resolved already. A segment
that fails by a bound violation alone is split at its worst violation. A certified round with switches inside its
segments is not the end: its cost is off by the kink's error (Breakwell with the bounds everywhere:
4.446163 for 4.444444). Later splits keep each new segment in its parent's phase, and the phase
bounds where the solver moved them.

Singular arcs (``docs/theory.md`` §7, force-rate penalty): a bounded force with no effort weight
in a problem that weighs time can leave its bounds over an interval where the cost does not change
to second order in it (measured: opty's minimum-time double pendulum on a cart, 1300-1800 Ipopt
iterations without converging from good warm starts, the nodal forces ringing). From the round
after one that shows such an interval (at least ``SINGULAR_MIN_LENGTH`` of tf between two arcs of
the force), every round minimizes the cost plus ``rho sum_segments int (du/dt)^2 dt`` with ``rho =
RATE_KAPPA * time_weight * tf^2 / U^2`` (``U`` the force's larger bound, ``tf`` the last converged
round's): the penalty vanishes with its gradient wherever the force is constant per segment (a
bang-bang optimum on boundaries that moved onto its switches is unchanged), damps the ringing, and
is added to ``cost_uncertainty`` (its value at the result, ``timings["regularization"]``; the cost
reported is the problem's own).

A certified result gets ``cost_uncertainty``: a bounded one on a fixed mesh is first polished on
its own mesh (bounds exact, tolerance 1e-12; kept when it certifies too), then re-solved with a
quarter more nodes per segment (at most 600 nodes; else the previous converged round's cost is the
comparison) and ``cost_uncertainty = |J - J_check|``, scaled up as the check's difference
understates the error (``1 / (1 - n/m)`` with switches inside segments, algebraic convergence;
``RESOLVED_RATIO / (RESOLVED_RATIO - 1)`` = 2 otherwise); ``refinement[-1].cost_check`` says which.

The budget: at most ``max_rounds`` refinements, ``max_nodes`` nodes in all, ``time_budget``
seconds of wall time (each warm-started round's Ipopt gets ``max_wall_time`` = the remaining time,
but at most 3 times what all earlier rounds took (at least 20 s), unless the caller sets it); whichever ends first, the result says plainly that it is not certified, and it
is the round with the smallest off-grid residual among those where Ipopt converged (the last
round if none did), not necessarily the last one.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Optional, Any, Dict, List, Sequence, Tuple, Union

import numpy as np

from pmoc_rs.methods import as_method
from pmoc_rs.records import Round
from pmoc_rs.options import (N_CHECK, SOLVE_BUDGET, SOLVE_REFINEMENT, SOLVE_TIME_BUDGET, STRATEGIES, Budget,
                             Refinement, as_budget, check_choice)
from pmoc_rs.solve import MAX_HULL_NODES, POLISH_OPTIONS, segment_fractions, solve_once
from pmoc_rs.switching import interior_switches, switch_mesh, switch_times
from pmoc_rs.verify import BOUND_TOL, bound_violation_profile, residual_profile, verify

__all__ = ["solve_refined", "segment_residuals", "refine_discretization", "STRATEGIES"]

#: A converged round whose residual exceeds this many times the best round's is rejected.
_JUMP = 10.0
#: ... unless it stays below this fraction of the tolerance (a jump from 1e-13 to 5e-12 is round-off).
_JUMP_FLOOR = 1e-2
#: A warm-started round gets at most this many times the time of all rounds before it (and at
#: least _ROUND_FLOOR_S seconds), within the budget.
_ROUND_FACTOR = 3.0
_ROUND_FLOOR_S = 20.0
#: At most this many switch rounds (moving boundaries put onto a new switching structure).
MAX_SWITCH_ROUNDS = 3
#: ... taken only from a round whose relative residual is at most this (a coarser round's arcs are
#: fragments: measured on a minimum-time 2-link arm at 4 x 8 nodes, residual 2.6e-2, 13 switches of
#: which most were node noise; at 4 x 12, residual 4e-3, the structure of the finer meshes).
SWITCH_RESIDUAL = 1e-2
#: ... and made only of arcs with at least this many active nodes and this fraction of tf: shorter
#: ones are touch points or arcs a phase of their own cannot hold (the bounded Drake acrobot: a 7 ms
#: arc of u <= 8, 0.1 % of tf, on 2 of 36 nodes; its switch round failed at residual 5e-3 from
#: 2.8e-7, and again at 1.3e-2 once a split had put 11 nodes on it), refined instead by a split at
#: the worst violation (``_refined_mesh``), which certified it.
SWITCH_MIN_NODES = 3
SWITCH_MIN_LENGTH = 0.01


def _phase_arcs(found: Sequence[Any], tf: float) -> List[Any]:
    """The arcs a switch round puts phases on (``SWITCH_MIN_NODES``, ``SWITCH_MIN_LENGTH``); two
    arcs of one bound less than ``SWITCH_MIN_LENGTH`` of tf apart are one (the force leaves its
    bound for a moment, a stretch no phase of its own can hold either: measured on opty's
    minimum-time double pendulum on a cart, a 0.0215 s gap, 0.7 % of tf, on the -50 arc, whose
    10-phase switch round ended infeasible after 1251 iterations from residual 2.8e-7)."""
    kept = sorted((a for a in found if a.nodes >= SWITCH_MIN_NODES and a.end - a.start >= SWITCH_MIN_LENGTH * tf),
                  key=lambda a: (a.kind, a.joint, a.side, a.start))
    out: List[Any] = []
    for a in kept:
        prev = out[-1] if out else None
        if (prev is not None and (prev.kind, prev.joint, prev.side) == (a.kind, a.joint, a.side)
                and a.start - prev.end < SWITCH_MIN_LENGTH * tf):
            out[-1] = dataclasses.replace(prev, end=a.end, end_uncertainty=a.end_uncertainty, nodes=prev.nodes + a.nodes)
        else:
            out.append(a)
    return sorted(out, key=lambda a: (a.start, a.kind, a.joint))


#: The cost check (cost_uncertainty) re-solves a certified result with this many more nodes per
#: segment (a quarter more, at least 2), warm-started, when it has at most CHECK_MAX_NODES nodes.
CHECK_MAX_NODES = 600
#: ... and, on a mesh that resolves the switches, takes the error at n nodes to fall at least this
#: many times by the check's m: cost_uncertainty = |J_n - J_m| * ratio / (ratio - 1) >= e_n. Measured
#: on the minimum-time 2-link arm (ode, 4 phases, errors against a shooting solution to 1e-14):
#: e = 7.3e-10 at n = 24, 4.4e-11 at 30 (a ratio of 17), so |J_24 - J_30| = 6.9e-10 < e_24 alone.
RESOLVED_RATIO = 2.0
#: The force-rate penalty's weight (module notes, singular arcs): ``rho = RATE_KAPPA * time_weight *
#: tf^2 / U^2``. Measured on opty's double pendulum on a cart (U = 50, tf = 2.89): rho = 1e-8
#: (kappa 3e-6) converged in 257-463 Ipopt iterations to residual 7e-9..2e-8 on 464 nodes where none
#: converged in 1300-1800 (with or without an effort term eps int F^2 of 1e-7..1e-4).
RATE_KAPPA = 3e-6
#: ... switched on once a force is off its bounds between two arcs over this fraction of tf (the
#: double pendulum on a cart: 0.29 s of 2.89, 10 %; the minimum-time arm's jumps: under 1 %).
SINGULAR_MIN_LENGTH = 0.05


def rate_weights(problem: Any, tf: float) -> Tuple[float, ...]:
    """The force-rate penalty's weight of every actuated joint (module notes): ``RATE_KAPPA *
    time_weight * tf^2 / U^2`` for a force with a finite bound and no effort weight, else 0;
    ``()`` when no joint gets one."""
    tw = float(getattr(problem, "time_weight", 0.0) or 0.0)
    if not (tw > 0.0 and problem.u_bounds is not None and math.isfinite(tf) and tf > 0.0):
        return ()
    act = np.flatnonzero(problem.chain.actuated)
    lo, hi = (np.asarray(x, dtype=float)[act] for x in problem.u_bounds)
    out = []
    for a in range(act.size):
        big = max(abs(lo[a]) if math.isfinite(lo[a]) else 0.0, abs(hi[a]) if math.isfinite(hi[a]) else 0.0)
        out.append(RATE_KAPPA * tw * tf * tf / (big * big) if big > 0.0 and float(problem.effort_weights[a]) == 0.0 else 0.0)
    return tuple(out) if any(out) else ()


#: A split at a bound violation's worst point is made when that point is at least this fraction of
#: the segment's length from both its ends (else the midpoint).
SPLIT_MARGIN = 0.1


def segment_residuals(solution: Any, n_check: int = 2000) -> np.ndarray:
    """The certificate's relative off-grid dynamics residual, per segment (shape ``(K,)``)."""
    _, which, rel = residual_profile(solution, n_check=n_check)
    k = 1 if solution.segment_bounds is None else solution.segment_bounds.size - 1
    out = np.zeros(k)
    np.maximum.at(out, which, rel)
    return out


def refine_discretization(n: int, bounds: Sequence[float], seg_residual: np.ndarray, tol: float,
                          strategy: str = "auto", max_n: int = 10**9,
                          at: Optional[Sequence[float]] = None) -> Tuple[int, List[float]]:
    """The next ``(n, bounds)`` (bounds as fractions of ``tf``) after a failed certificate; a
    raise of the degree above ``max_n`` nodes per segment becomes a split, at the segment's
    midpoint or, where ``at`` gives one (a fraction of ``tf``, nan for none), there."""
    check_choice("refinement strategy", strategy, STRATEGIES)
    b = [float(x) for x in bounds]
    if (strategy == "p" or (strategy == "auto" and n < 16)) and math.ceil(1.5 * n) <= max_n:
        return int(math.ceil(1.5 * n)), b
    bad = [i for i, r in enumerate(seg_residual) if not r <= tol]
    if not bad:
        bad = list(range(len(b) - 1))
    out = [b[0]]
    for i in range(len(b) - 1):
        if i in bad:
            cut = at[i] if at is not None and math.isfinite(at[i]) else 0.5 * (b[i] + b[i + 1])
            out.append(float(cut))
        out.append(b[i + 1])
    return n, out


def _fractions(sol: Any) -> List[float]:
    """``sol``'s segment bounds as fractions of its tf, the ends exactly 0 and 1 (where the
    bounds moved to, for a solve with phases)."""
    return sol.fractions or [0.0, 1.0]


def _own_bounds(sol: Any, bounds: Sequence[float], phases: Any) -> List[float]:
    """The segment bounds (fractions) of ``sol``'s mesh: where they moved to with phases."""
    if phases is None or sol.segment_bounds is None:
        return [float(x) for x in bounds]
    return _fractions(sol)


def _carry_phases(old: Sequence[float], phases: Any, new: Sequence[float]) -> Any:
    """The phase of each segment of ``new`` (a refinement of ``old``): its parent's."""
    if phases is None:
        return None
    old = np.asarray(old, dtype=float)
    mids = 0.5 * (np.asarray(new[:-1], dtype=float) + np.asarray(new[1:], dtype=float))
    parent = np.clip(np.searchsorted(old, mids) - 1, 0, len(phases) - 1)
    return [int(phases[i]) for i in parent]


def _mesh_key(n: int, bounds: Sequence[float]) -> Tuple[int, Tuple[float, ...]]:
    return int(n), tuple(round(float(b), 12) for b in bounds)


def _refined_mesh(sol: Any, n: int, bounds: Sequence[float], how: str, tol: float, n_check: int,
                  max_n: int) -> Tuple[int, List[float]]:
    """``refine_discretization`` driven by ``sol``'s residual and bound violations per segment
    (both in units of their tolerance); ``how == "all"`` splits every segment."""
    if how == "all":
        b = [float(x) for x in bounds]
        return n, sorted(b + [0.5 * (x + y) for x, y in zip(b, b[1:])])
    viol, when = bound_violation_profile(sol, n_check, at=True)
    res = segment_residuals(sol, n_check) / tol
    worst = np.maximum(res, viol / BOUND_TOL)
    # A segment failed by a bound violation alone (its residual within the tolerance) is split where the
    # violation is worst, unless that is near its ends: a short arc or touch point between the
    # nodes then lies on a junction, where the nodes cluster (the bounded Drake acrobot: u over its
    # bound by 1.5e-3 between the two nodes of a 7 ms arc; split there, by 0 with 11 nodes on it).
    b = np.asarray(bounds, dtype=float)
    frac = when / float(sol.tf)
    inner = (b[:-1] + SPLIT_MARGIN * np.diff(b) < frac) & (frac < b[1:] - SPLIT_MARGIN * np.diff(b))
    at = np.where((viol > BOUND_TOL) & (res <= 1.0) & inner, frac, np.nan)
    return refine_discretization(n, bounds, worst * tol, tol, how, max_n, at=at)


def _retry_mesh(anchor: Any, mesh: Tuple[int, List[float]], tried: set, tol: float, n_check: int,
                max_n: int, max_nodes: int):
    """The first way from the anchor round not tried yet: its degree raised, its worst segments
    split, every segment split; ``(how, (n, bounds))`` or None when each was tried (or too big)."""
    n, bounds = mesh
    for how in ("p", "h", "all"):
        cand = _refined_mesh(anchor, n, bounds, how, tol, n_check, max_n)
        if _mesh_key(*cand) not in tried and cand[0] * (len(cand[1]) - 1) <= max_nodes:
            tried.add(_mesh_key(*cand))
            return how, cand
    return None


def solve_refined(problem: Any, *, method: str, n: int, grid: str, metric: str, guess: Any,
                  segments: Any, certify_tol: float = SOLVE_REFINEMENT.tol, strategy: str = SOLVE_REFINEMENT.strategy,
                  max_rounds: int = SOLVE_REFINEMENT.max_rounds, max_nodes: int = SOLVE_REFINEMENT.max_nodes,
                  time_budget: Union[float, Budget] = SOLVE_TIME_BUDGET, n_check: int = N_CHECK, on_round: Any = None,
                  stall: bool = SOLVE_REFINEMENT.stall, **solve_kwargs: Any):
    """Solve, certify, refine until certified or out of budget (see the module notes).

    Returns the last :class:`~pmoc_rs.Solution`, with ``certified`` set and ``refinement``
    listing every round: ``round, n, segments, n_nodes, cost, residual_rel, boundary_error,
    iterations, status, success, certified, time_s``, and ``stop`` on the last round.
    """
    from pmoc_rs._ipopt import INTERRUPTED, interrupt_requested

    Refinement(certify_tol, strategy, max_rounds, max_nodes, stall)  # the one check of these options
    clock = as_budget(time_budget, SOLVE_BUDGET).clock()
    max_n = MAX_HULL_NODES if solve_kwargs.get("bounds") in ("everywhere", "states") else 10**9
    phases: Any = solve_kwargs.pop("phases", None)  # the phase of each segment once boundaries move
    start = time.perf_counter()
    bounds = segment_fractions(segments)
    rounds: List[Round] = []
    own_wall = "max_wall_time" not in solve_kwargs
    # Phased rounds keep the bounds on the whole interpolant when a state bound is active (or the
    # caller asked for it); on input arcs alone the nodes' bounds (module notes, switches).
    hull_phases = solve_kwargs.get("bounds") in ("everywhere", "states")
    # The force-rate penalty (module notes, singular arcs): on from the round after one whose
    # unweighted bounded force is off its bounds between two arcs over SINGULAR_MIN_LENGTH of tf;
    # its reference duration the last converged round's.
    rate_tf: List[float] = []

    def run(n_: int, bounds_: List[float], guess_: Any, phases_: Any = None, polish: bool = False,
            cap: Any = None):
        kw = dict(solve_kwargs)
        if polish:
            kw = {**POLISH_OPTIONS, **kw}
        if phases_ is not None:
            # Moving boundaries: the bounds kept exactly and the KKT conditions tight, so the
            # switches are found to the digits the cost is reported to (unless the caller says);
            # with a state bound active, the state bounds on the whole interpolant (the forces at
            # the nodes: on an arc a force is constant over its phase, and hull rows on it only
            # make Ipopt thrash), else the boundaries move to where the polynomials can cut the
            # corners between the nodes (module notes; hull_phases).
            kw = {**POLISH_OPTIONS, **kw, "phases": phases_}
            if n_ <= MAX_HULL_NODES and hull_phases and kw.get("bounds") != "everywhere":
                kw["bounds"] = "states"
        if own_wall:
            left = clock.left()
            # A warm-started round that will converge does so in a fraction of the time the
            # rounds so far took; one that wanders off is cut early, rejected and retried.
            spent = sum(r.time_s for r in rounds)
            limit = left if not rounds else min(left, max(_ROUND_FLOOR_S, _ROUND_FACTOR * spent))
            kw["max_wall_time"] = max(1.0, limit if cap is None else min(limit, cap))
        if rate_tf and as_method(method).collocation:
            kw.setdefault("rate_weights", rate_weights(problem, rate_tf[-1]))
        return solve_once(problem, method=method, n=n_, grid=grid, metric=metric, guess=guess_,
                          segments=bounds_, **kw)

    sol = run(n, bounds, guess, phases)
    first_guess = sol.guess
    best: Tuple[float, Any, int] = (math.inf, None, -1)  # the round returned when none certifies
    # The anchor: the round jumps are measured against and retries restart from (the best round,
    # until every other way from it jumped too and the refinement follows the jump).
    anchor: Tuple[float, Any, int] = best
    anchor_mesh: Tuple[int, List[float]] = (n, list(bounds))
    tried: set = set()  # meshes tried from the anchor
    switch_rounds = 0
    last_switch = -1  # the round index of the last switch round
    best_certified: Tuple[float, Any, int] = (math.inf, None, -1)
    round_phases: Dict[int, Any] = {id(sol): phases}  # the phases each round's solution was solved with
    round_certs: Dict[int, Any] = {}  # the certificate (without replay) of each round's solution
    anchor_phases: Any = phases
    for r in range(max_rounds + 1):
        cert = verify(sol, tol=certify_tol, n_check=n_check, replay=False)
        round_certs[id(sol)] = cert
        certified = bool(cert.certified and sol.success)
        found = sol.arcs  # [] for dmoc
        on_phases = _phase_arcs(found, sol.tf)  # the arcs a switch round would put phases on
        # Switches inside segments, or a switching structure that differs from the phases (a
        # phase collapsed onto a jump): the next round moves boundaries onto them (module notes).
        # On a fixed mesh any switch counts (an arc that ends on a junction may be a switch smeared
        # over the next segment: bounds="everywhere" makes the polynomial leave the bound a whole
        # segment early); on a phased mesh only a change of the structure (the number of phases).
        inner: List[float] = []
        if sol.success and as_method(method).collocation and switch_rounds < MAX_SWITCH_ROUNDS and cert.residual_rel <= SWITCH_RESIDUAL:
            switches = switch_times(on_phases, sol.tf)
            if phases is None:
                inner = switches
            elif switch_mesh(on_phases, sol.tf, len(bounds) - 1, solution=sol)[1][-1] != phases[-1]:
                inner = switches
        rounds.append(Round(round=r, n=n, segments=len(bounds) - 1, n_nodes=int(sol.t.size),
                            phases=None if phases is None else int(max(phases)) + 1,
                            switches=tuple(float(x) for x in switch_times(found, sol.tf)),
                            cost=float(sol.cost), residual_rel=float(cert.residual_rel),
                            boundary_error=float(cert.boundary_error), iterations=int(sol.iterations),
                            status=sol.status, success=bool(sol.success), certified=certified,
                            time_s=float(sol.timings.get("total_s", math.nan))))
        if on_round is not None:
            on_round(rounds[-1].to_dict())
        # A round that did not converge, or whose residual jumped far above the best so far,
        # drifted to another (unresolved) optimum: it is rejected, and the next round restarts
        # from the anchor (the best round) in a way not tried from it yet (module notes).
        # A switch round changed the structure: its residual is no jump from the anchor's.
        # ... unless the round it came from was resolved already (only bounds failing) and the switch
        # round is not (the bounded Drake acrobot: from 2.8e-7 to 5e-3 onto a 7 ms arc's phase).
        if last_switch != r:
            jump = cert.residual_rel > max(_JUMP * anchor[0], _JUMP_FLOOR * certify_tol)
        else:
            jump = anchor[0] <= certify_tol and cert.residual_rel > max(_JUMP * anchor[0], certify_tol)
        rejected = anchor[1] is not None and (not sol.success or (not certified and jump))
        rounds[-1] = rounds[-1].with_(rejected=bool(rejected))
        if sol.success and not rejected and (rate_tf or _singular_stretch(problem, found, sol.tf)):
            rate_tf.append(float(sol.tf))
        if sol.success and cert.residual_rel < best[0]:
            best = (float(cert.residual_rel), sol, r)
        if certified and best_certified[1] is None:
            best_certified = (float(cert.residual_rel), sol, r)
        elif certified and last_switch == r:
            best_certified = (float(cert.residual_rel), sol, r)  # a certified switch round supersedes
        if sol.success and not rejected and (cert.residual_rel < anchor[0] or last_switch == r):
            anchor, anchor_mesh, tried = (float(cert.residual_rel), sol, r), (n, _own_bounds(sol, bounds, phases)), set()
            anchor_phases = phases
        if certified and not inner:
            rounds[-1] = rounds[-1].with_(stop="certified")
            break
        if interrupt_requested() or sol.status == INTERRUPTED:
            rounds[-1] = rounds[-1].with_(stop="interrupted")
            break
        if r == max_rounds:
            rounds[-1] = rounds[-1].with_(stop=f"budget: {max_rounds} refinement rounds")
            break
        if clock.expired():
            rounds[-1] = rounds[-1].with_(stop=f"budget: {clock.total:g} s")
            break
        stalled = _stalled(rounds, certify_tol, max_nodes) if stall and not inner else None
        if stalled:
            rounds[-1] = rounds[-1].with_(stop=stalled)
            break
        if rejected and last_switch == r:
            # A switch round the solver could not settle (the structure of a coarse round's
            # fragments): back to the anchor, refined the usual way, and no more switch rounds.
            switch_rounds = MAX_SWITCH_ROUNDS
        if inner and not rejected:
            # The switching structure: phase boundaries at the switches, moving; warm-started.
            switch_rounds += 1
            new_bounds, new_phases = switch_mesh(on_phases, sol.tf, len(bounds) - 1, solution=sol)
            rounds[-1] = rounds[-1].with_(next=f"switches: {len(inner)} off the phase boundaries, {max(new_phases) + 1} phases")
            if n * (len(new_bounds) - 1) > max_nodes:
                rounds[-1] = rounds[-1].with_(stop=f"budget: {max_nodes} nodes")
                break
            bounds, phases = new_bounds, new_phases
            hull_phases = hull_phases or any(a.kind != "u" for a in found)
            sol = run(n, bounds, sol, phases)
            round_phases[id(sol)] = phases
            last_switch = r + 1
            continue
        # Split where the residual or a bound violation between the nodes is worst (both in
        # units of their tolerance).
        bounds = _own_bounds(sol, bounds, phases)  # where they moved to
        base = sol
        if rejected:
            tried.add(_mesh_key(n, bounds))
            retry = _retry_mesh(anchor[1], anchor_mesh, tried, certify_tol, n_check, max_n, max_nodes)
            if retry is not None:
                base, (new_n, new_bounds) = anchor[1], retry[1]
                rounds[-1] = rounds[-1].with_(next=f"retry from round {anchor[2]}: {retry[0]}")
            elif not sol.success:
                rounds[-1] = rounds[-1].with_(stop=(f"every retry from round {anchor[2]} was rejected or would exceed "
                                      f"{max_nodes} nodes"))
                break
            else:
                # Every other way from the anchor jumped as well: the jump is what finer meshes
                # agree on, so the refinement follows it from this round.
                anchor, anchor_mesh, tried = (float(cert.residual_rel), sol, r), (n, _own_bounds(sol, bounds, phases)), set()
                anchor_phases = phases
                rounds[-1] = rounds[-1].with_(next="follow this round (every retry from the anchor jumped too)")
        if base is sol:
            new_n, new_bounds = _refined_mesh(sol, n, bounds, strategy, certify_tol, n_check, max_n)
        if base is anchor[1]:
            tried.add(_mesh_key(new_n, new_bounds))  # a retry never repeats a round from the anchor
        if new_n * (len(new_bounds) - 1) > max_nodes:
            rounds[-1] = rounds[-1].with_(stop=f"budget: {max_nodes} nodes")
            break
        phases = (_carry_phases(bounds, phases, new_bounds) if base is sol
                  else _carry_phases(anchor_mesh[1], anchor_phases, new_bounds))
        n, bounds = new_n, new_bounds
        sol = run(n, bounds, base, phases)
        round_phases[id(sol)] = phases
    interrupted = rounds[-1].stop == "interrupted"
    certified_end = bool(rounds[-1].certified)
    if not certified_end and not interrupted and best_certified[1] is not None:
        # A certified round followed by switch rounds that did not certify: the certified one.
        sol, certified_end = best_certified[1], True
        rounds[-1] = rounds[-1].with_(stop=rounds[-1].stop + f"; returned round {best_certified[2]} (certified)")
    elif not certified_end and not interrupted and best[1] is not None and best[1] is not sol:
        sol = best[1]
        rounds[-1] = rounds[-1].with_(stop=rounds[-1].stop + f"; returned round {best[2]} (smallest residual among converged rounds)")
    uncertainty, check_s = None, 0.0
    sol_phases = round_phases.get(id(sol), phases)
    if certified_end and not interrupted and sol_phases is None and sol.arcs and sol.t.size <= CHECK_MAX_NODES:
        # Active bounds on a fixed mesh: the bounds kept exactly and the KKT conditions to 1e-12
        # (a warm start on the same mesh: a few iterations), kept when it certifies too.
        polished = run(int(sol.n), _fractions(sol), sol, None, polish=True, cap=_check_cap(rounds))
        polished_cert = verify(polished, tol=certify_tol, n_check=n_check, replay=False) if polished.success else None
        if polished_cert is not None and polished_cert.certified:
            rounds[-1] = rounds[-1].with_(polished={"cost": float(polished.cost), "iterations": int(polished.iterations)})
            sol = polished
            round_certs[id(sol)] = polished_cert
    if certified_end and not interrupted:
        polished_tol = POLISH_OPTIONS["tol"] if (sol_phases is not None or rounds[-1].polished is not None) else 1e-8
        uncertainty, how, check_s = _cost_uncertainty(sol, round_certs[id(sol)], rounds, sol_phases, run,
                                                      clock.left(), max_n,
                                                      float(solve_kwargs.get("tol", polished_tol)))
        if uncertainty is not None:
            # The force-rate penalty moved the optimum by about its own value (module notes: an
            # estimate, measured twice within 2 %; not a bound where it dominates the cost's curvature).
            uncertainty = float(uncertainty) + float(sol.timings.get("regularization", 0.0))
        rounds[-1] = rounds[-1].with_(cost_check=how)
    # A new Solution: the rounds' own Solutions (kept by callers, e.g. as warm starts) stay as solved.
    timings = {**sol.timings, "refine_total_s": time.perf_counter() - start,
               "refine_iterations": float(sum(r.iterations for r in rounds)), "cost_check_s": check_s}
    extra = {"status": INTERRUPTED, "success": False} if interrupted else {}
    cert = round_certs.get(id(sol))
    if cert is not None:
        cert = dataclasses.replace(cert, cost_uncertainty=math.nan if uncertainty is None else float(uncertainty))
    return dataclasses.replace(sol, guess=first_guess, certified=certified_end, refinement=rounds,
                               timings=timings, cost_uncertainty=uncertainty, certificate=cert, **extra)


#: The stall rule (``Refinement.stall``): judged from this many rounds on, on the converged
#: rounds' residuals, once the nodes have grown this many times, and only above this multiple of the
#: tolerance; a refinement stops when, at the rate its residual fell per doubling of the nodes,
#: certifying would take more than ``STALL_MARGIN`` times ``max_nodes``.
STALL_MIN_ROUNDS = 4
STALL_MIN_GROWTH = 8.0
STALL_FLOOR = 1e3
STALL_MARGIN = 4.0


def _singular_stretch(problem: Any, found: Sequence[Any], tf: float) -> bool:
    """Whether a force that :func:`rate_weights` would penalize is off both its bounds between
    two of its arcs for at least ``SINGULAR_MIN_LENGTH`` of tf (a singular arc; a bang-bang jump
    is a few nodes long)."""
    weights = rate_weights(problem, tf)
    if not weights:
        return False
    act = [int(j) for j in np.flatnonzero(problem.chain.actuated)]
    for a, w in enumerate(weights):
        if w == 0.0:
            continue
        mine = sorted((x for x in found if x.kind == "u" and x.joint == act[a]), key=lambda x: x.start)
        if any(q.start - p.end >= SINGULAR_MIN_LENGTH * tf for p, q in zip(mine, mine[1:])):
            return True
    return False


def _stalled(rounds: List[Round], tol: float, max_nodes: int) -> Optional[str]:
    """Why a refinement should stop as stalled (module notes, the stall rule), or None.

    From the first to the last converged round the residual fell by ``g`` while the nodes grew by
    ``2^k``: ``g^(1/k)`` per doubling. At that rate the last residual reaches ``tol`` after
    ``log(res / tol) / log(rate)`` more doublings; beyond ``STALL_MARGIN * max_nodes`` nodes it
    never will within the budget. Measured on the acrobot search's ``linear`` start (ode, 24 x 4):
    3.3 at 96 nodes to 0.18 at 912 (2.4x per doubling), projected 1.2e7 nodes: it stops there after
    32 s instead of running into its 60 s budget. The growth of 8 before judging is what lets a
    pre-asymptotic run through: random:8 fell only 3x per doubling up to 432 nodes (1.98 to 0.185),
    then 1.85e-1 -> 3e-2 -> 5.5e-4 -> 2.7e-7 and certified at 744 nodes (5.25x growth at 504)."""
    if len(rounds) < STALL_MIN_ROUNDS:
        return None
    conv = [r for r in rounds if r.success and math.isfinite(r.residual_rel) and r.residual_rel > 0]
    if len(conv) < 3:
        return None
    first, last = conv[0], conv[-1]
    growth = last.n_nodes / first.n_nodes
    if growth < STALL_MIN_GROWTH or last.residual_rel <= STALL_FLOOR * tol:
        return None
    gain = first.residual_rel / last.residual_rel
    per = gain ** (1.0 / math.log2(growth)) if gain > 1.0 else 1.0
    need = math.inf if per <= 1.0 + 1e-9 else math.log(last.residual_rel / tol) / math.log(per)
    projected = last.n_nodes * 2.0 ** min(need, 60.0)
    if projected <= STALL_MARGIN * max_nodes:
        return None
    return (f"stalled: the residual fell {per:.3g}x per doubling of the nodes ({first.residual_rel:.2e} at "
            f"{first.n_nodes} -> {last.residual_rel:.2e} at {last.n_nodes}); certifying would take "
            f"~{projected:.2g} nodes, above {max_nodes}")


def _hidden_switches(sol: Any, found: Sequence[Any]) -> bool:
    """Whether a segment's Bernstein rows press on a bound while none of its nodes is on it (a
    touch point or a smeared switch inside the segment, invisible to the nodal arcs: measured,
    Breakwell l = 0.2 on 5 x 6 nodes with the bounds everywhere certifies 7.1e-3 off, no arcs)."""
    per = sol.multipliers.get("hull_segments") if sol.multipliers else None
    if per is None or not np.size(per) or not np.max(per) > 0:
        return False
    b = np.asarray([0.0, sol.tf] if sol.segment_bounds is None else sol.segment_bounds, dtype=float)
    if np.size(per) != b.size - 1:
        return False
    for k in np.flatnonzero(np.asarray(per) > 1e-5 * float(np.max(per))):
        a, e = b[k], b[k + 1]
        if not any(arc.start < e and arc.end > a for arc in found):
            return True
    return False


def _check_cap(rounds: List[Round]) -> float:
    """Seconds for a polish or check solve: what the rounds took, at least 10 s."""
    return max(10.0, sum(r.time_s for r in rounds if math.isfinite(r.time_s)))


def _cost_uncertainty(sol: Any, cert: Any, rounds: List[Round], phases: Any,
                      run: Any, time_left: float, max_n: int, ipopt_tol: float) -> Tuple[Any, str, float]:
    """The a-posteriori estimate of a certified cost's discretization error (module notes, "How
    accurate the cost is"): ``(estimate or None, how, seconds)``."""
    t0 = time.perf_counter()
    # The stored cost is the nodal quadrature's; the certificate integrates the interpolant densely.
    # Their difference is part of what is not known about the cost.
    floor = float(cert.cost_error)
    found = sol.arcs
    if found:
        # Active bounds: the barrier leaves the cost off by about Ipopt's tolerance (measured: the
        # double integrator's tf 2 + 2.9e-8 at tol 1e-8, 2 + 3e-12 at 1e-12), whatever the mesh.
        floor = max(floor, 10.0 * ipopt_tol * max(1.0, abs(float(sol.cost))))
    n, bounds = int(sol.n), _fractions(sol)
    # Switches left inside segments converge algebraically (error ~ n^-1): a difference between n
    # and m nodes is then only (1 - n/m) of the error, so it is scaled up by 1 / (1 - n/m).
    unresolved = bool(switch_times(found, sol.tf) if phases is None
                      else interior_switches(found, sol.tf, sol.segment_bounds)) or _hidden_switches(sol, found)
    if sol.t.size <= CHECK_MAX_NODES and time_left > 1.0:
        m = n + max(2, int(math.ceil(n / 4)))
        if m <= max_n:
            check = run(m, bounds, sol, phases, polish=bool(found), cap=_check_cap(rounds))
            if check.success:
                # Resolved: |J_n - J_m| = e_n - e_m is e_n only when e_m << e_n; the estimate
                # assumes no more than e_m <= e_n / RESOLVED_RATIO (spectral convergence).
                diff = abs(float(check.cost) - float(sol.cost)) * (
                    1.0 / (1.0 - n / m) if unresolved else RESOLVED_RATIO / (RESOLVED_RATIO - 1.0))
                return max(diff, floor), f"re-solved with n = {m}", time.perf_counter() - t0
    # Otherwise a converged round on a coarser mesh (fewer nodes: an over-estimate when the costs
    # converge); none: not estimated.
    prev = [r for r in rounds if r.success and r.n_nodes < sol.t.size]
    if prev:
        return max(abs(float(prev[-1].cost) - float(sol.cost)), floor), f"round {prev[-1].round}", time.perf_counter() - t0
    return None, "none", time.perf_counter() - t0
