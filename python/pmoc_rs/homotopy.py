"""Homotopy routes to certified optima of underactuated problems.

A route solves a sequence of easier problems, each warm-started from the last and each certified
(:func:`pmoc_rs.solve` with ``refine=True``) before the next, ending at the true problem.

Notes
-----
``actuation`` (the default route). The passive joints get motors whose effort is penalized:
the chain is copied with every joint actuated and the cost becomes
``integral (sum_active u_a^2 + w sum_passive u_p^2) dt``. At ``w = w0`` (small) the problem is
fully actuated and easy; as ``w`` grows the optimal passive torques shrink (like ``1/w``, since
the first-order condition gives ``u_p = lambda_p / w``), and at the end the true, underactuated
problem is solved from the last step, whose passive torques are then dropped. A penalty changes
the problem smoothly, where a bound ``|u_p| <= eps`` switches constraints on and off along the
way (measured: bounds alone run off at eps ~ 0.3 on 3crobot, ``docs/routes.md``).

Step control: ``log10 w`` advances by ``step``; a step that fails to converge or to certify is
retried from the last certified step with half the step; a step that passes lets the next one
grow by half. The route stops when the step falls below ``min_step`` or the budget ends.

``goal``. The control of the guess is replayed through the *true* (underactuated) dynamics from
the start state (a certified Solution as the guess is used as it stands); the simulated motion
is dynamically feasible and ends somewhere, at ``(q_s, v_s)``. The route then moves the goal
from ``(q_s, v_s)`` (where the simulation is a feasible point) to the problem's ``(qf, vf)``:
``qf(lam) = (1 - lam) q_s + lam qf``, likewise ``vf``, ``lam`` from 0 to 1 with the same step
control (on ``lam``, first step ``goal_step``). Every step is the true underactuated problem with another goal, so nothing is dropped at the end.

``soft-goal``. The final state is made a penalty, ``rho/2 |x(tf) - x^f|^2`` added to the cost
(:func:`soft_goal_copy`), and ``rho`` grows from ``rho_start`` to ``rho_end`` in ``log10 rho``
with the step control above; then the true problem (the hard goal) from the last step. The first
step starts from rest (guess ``"rest"``): with a small ``rho`` the problem has no hard terminal
condition, so Ipopt starts feasible and only moves along the dynamics, and every later step is a
small change of the weight. Unlike ``goal`` (one fixed interpolation of the targets) the
optimizer chooses how close to come at each ``rho``; unlike ``actuation`` nothing unphysical
is added: every step is the true underactuated dynamics. The final-state miss of a step is about
``-lambda / rho`` (``lambda``: the hard problem's terminal multipliers), so it falls like ``1/rho``.
At the end, the last certified step is a KKT point of the *hard* problem whose goal is the state
it ends in (its penalty gradient ``rho (x(tf) - x^f)`` is that problem's terminal multiplier), so
the route finishes with ``goal`` from it: the goal moves from that end state to the true one,
the whole way first, halving on failure.

``horizon``. The final time's upper bound moves: step ``lam`` solves the problem with
``tf <= T(lam) = (1 - lam) T0 + lam tf_max`` (``T0 = tf_start``, default twice the problem's
``tf_max``), with the step control of ``goal``. A solution whose ``tf`` is above the next bound
is carried over time-scaled, ``q~(t) = q(s t)``, ``v~ = s v(s t)``, ``u~ = s^2 u(s t) +
(1 - s^2) g(q(s t)) + (s - s^2) B v(s t)`` on the actuated joints (``s = tf_old / tf_new``, ``g``
the gravity forces, ``B`` the chain's damping, which scales with one power of ``s``, not two), so
that the boundary values stay met and an actuated chain's motion stays exactly feasible.

``design``. For problems with design lengths: the design is fixed at each point of a sweep
(``designs``, or ``sweep`` points spread over the design box and projected onto its equalities),
each fixed-design problem is solved and certified, and from every certified one the design is
freed (same mesh, warm start); the cheapest certified free optimum is the route's end.

``resolution``. The true problem on ever finer meshes, uniformly: every step splits every segment
of the last step's mesh in two (the degree stays) and solves once (no adaptive refinement),
warm-started from the last step, until a step certifies, the mesh would exceed ``max_nodes``
or the budget ends. Where adaptive refinement follows error estimates from one unresolved
optimum to the next, this route lets every part of the motion gain resolution at once.

``limits``. For problems with finite input bounds. The first step solves the problem with its input
bounds removed (``limits_start = inf``, the default) or widened by the factor ``limits_start``
(:func:`limits_copy`: ``[lo, hi]`` scaled about 0 when it contains 0, else about its midpoint);
every other bound, the goal and the horizon stay. From its certified optimum ``u*`` the route
takes the factor ``f0 = max(1, max_t, j f_j(u*(t)))`` at which the bounds just hold ``u*``
(checked on the nodes and a fine grid), and tightens ``f(lam) = f0^(1 - lam)`` from 1 (the
relaxed optimum is feasible) to ``lam = 1`` (the true bounds) with the step control of ``goal``
(first step ``limits_step``, default 1: the whole way first); when ``f0 = 1`` the relaxed optimum
already meets the true bounds and one warm-started solve of the true problem ends the route. The
factor shrinks on every accepted step, so the path tightens monotonically. Why it works: from a
cold start the bounded problem's restoration phase must find a motion that pumps within the
limits at once (on the torque-limited pendulum Ipopt ends ``infeasible_problem_detected``
instead); without the bounds the same start converges to a pumping motion, which the bounds then
only have to shape (measured in ``docs/routes.md``).

``tf`` on the way: each step's final time is free within the problem's bounds, as in the problem
(``horizon``: within the step's bounds).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, ClassVar, Dict, List, Optional, Sequence, Union

import numpy as np

from pmoc_rs.methods import as_method
from pmoc_rs.options import (Budget, ROUTE_DISCRETIZATION, ROUTE_REFINEMENT, ROUTE_STEP_BUDGET,
                             ROUTE_TIME_BUDGET)
from pmoc_rs.errors import InvalidInput
from pmoc_rs._ipopt import INTERRUPTED, interrupt_requested, job
from pmoc_rs.problem import Problem
from pmoc_rs.records import Step
from pmoc_rs.solution import Solution

__all__ = ["route", "RouteResult", "ROUTES", "actuated_copy", "soft_goal_copy", "horizon_copy",
           "fixed_design_copy", "design_points", "rescaled", "limits_copy", "has_input_bounds",
           "limits_factor"]



@dataclass
class RouteResult:
    """A route's end and its path.

    ``solution``: the last step's solution on the true problem (or None when the route did not
    reach it); ``certified``: whether that one is certified; ``path``: one record per step
    (``step, parameter, cost, tf, residual, certified, success, n_nodes, iterations, time_s,
    accepted``). ``last_step`` and ``last_parameter``: the last certified step of the homotopy
    (on its relaxed problem) and its weight, from which a route that ran out of budget resumes:
    ``route(problem, kind, guess=res.last_step, rho_start=res.last_parameter)`` (``w_start`` for
    ``actuation``). The steps of the closing ``goal`` stage of ``soft-goal`` carry
    ``stage = "goal"`` and ``lam`` as their parameter."""

    route: str
    solution: Optional[Solution]
    certified: bool
    path: List[Step] = field(default_factory=list)
    stop: str = ""
    wall_s: float = 0.0
    last_step: Optional[Solution] = None
    last_parameter: Optional[float] = None


def actuated_copy(problem: Problem, passive_weight: float) -> Problem:
    """``problem`` with every joint actuated and the formerly passive joints' effort weighted by
    ``passive_weight`` (the active joints keep their weights)."""
    from pmoc_rs.chain import Chain

    act = np.asarray(problem.chain.actuated, bool)
    d = act.size
    fields = problem.chain.to_dict()
    fields["actuated"] = np.ones(d, dtype=bool)
    chain = Chain.from_dict(fields)
    r = np.full(d, float(passive_weight))
    r[act] = problem.effort_weights
    return replace(problem, name=f"{problem.name}+motors(w={passive_weight:.3g})", chain=chain,
                   effort_weights=r)


def soft_goal_copy(problem: Problem, weight: float) -> Problem:
    """``problem`` with every fixed final value (``qf``, ``vf``) made soft with the weight
    ``weight``: the cost gains ``weight/2 |x(tf) - x^f|^2`` (``Problem.goal_weights``)."""
    target = np.concatenate([problem.qf, problem.vf])
    w = np.where(np.isnan(target), 0.0, float(weight))
    return replace(problem, name=f"{problem.name}+soft-goal(rho={weight:.3g})", goal_weights=w)


def horizon_copy(problem: Problem, tf_max: float) -> Problem:
    """``problem`` with its final time bounded by ``tf_max`` (``tf`` in ``[min(lo, tf_max), tf_max]``)."""
    lo, _ = problem.tf_bounds
    t = float(tf_max)
    return replace(problem, name=f"{problem.name}@tf<={t:.4g}", tf_bounds=(min(lo, t), t))


def has_input_bounds(problem: Problem) -> bool:
    """Whether an actuated joint of ``problem`` has a finite input bound (the ``limits`` route's domain)."""
    return bool(problem.bounded_inputs())


def unpenalized_bounded_inputs(problem: Problem) -> List[int]:
    """The actuated joints (0-based) with a finite input bound and no effort weight: removing their
    bounds leaves their forces free and the relaxed problem without an optimum (a minimum-time
    problem's torques grow without limit as tf shrinks), so the ``limits`` route does not apply."""
    r = np.asarray(problem.effort_weights, float)
    return [j for k, j in problem.bounded_inputs() if not r[k] > 0.0]


def _limits_centre(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The point the ``limits`` route scales the bounds about: 0 where ``[lo, hi]`` contains it,
    else the midpoint (the finite end where the other is infinite)."""
    with np.errstate(invalid="ignore"):
        mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), np.where(np.isfinite(lo), lo, hi))
    return np.where((lo <= 0.0) & (hi >= 0.0), 0.0, mid)


def limits_copy(problem: Problem, factor: float) -> Problem:
    """``problem`` with its finite input bounds widened by ``factor >= 1`` about their centre
    (0 when the interval contains it, else its midpoint); ``factor = inf`` removes them.
    ``factor = 1`` returns ``problem`` itself."""
    f = float(factor)
    if not f >= 1.0:
        raise InvalidInput(f"a limits factor must be >= 1, got {factor!r}")
    if problem.u_bounds is None or f == 1.0:
        return problem
    if math.isinf(f):
        return replace(problem, name=f"{problem.name}+limits(off)", u_bounds=None)
    lo, hi = (np.asarray(b, float).reshape(-1).copy() for b in problem.u_bounds)
    c = _limits_centre(lo, hi)
    with np.errstate(invalid="ignore"):
        lo2 = np.where(np.isfinite(lo), c + f * (lo - c), lo)
        hi2 = np.where(np.isfinite(hi), c + f * (hi - c), hi)
    return replace(problem, name=f"{problem.name}+limits(x{f:.4g})", u_bounds=(lo2, hi2))


def limits_factor(sol: Solution, problem: Problem, samples: int = 2001) -> float:
    """The smallest factor ``f >= 1`` for which ``limits_copy(problem, f)``'s input bounds hold
    ``sol``'s control (on its nodes and ``samples`` points of ``[0, tf]``)."""
    if problem.u_bounds is None:
        return 1.0
    act = np.asarray(problem.chain.actuated, bool)
    lo, hi = (np.asarray(b, float).reshape(-1) for b in problem.u_bounds)
    u = np.vstack([np.asarray(sol.u, float).reshape(-1, act.size),
                   np.asarray(sol.u_at(np.linspace(0.0, float(sol.tf), samples)), float).reshape(-1, act.size)])
    c = _limits_centre(lo, hi)
    f = 1.0
    for j in np.flatnonzero(act):
        d = u[:, j] - c[j]
        if np.isfinite(hi[j]) and hi[j] > c[j]:
            f = max(f, float(np.max(d)) / (hi[j] - c[j]))
        if np.isfinite(lo[j]) and lo[j] < c[j]:
            f = max(f, float(np.max(-d)) / (c[j] - lo[j]))
    return f


def fixed_design_copy(problem: Problem, lengths: Sequence[float]) -> Problem:
    """``problem`` with its design lengths fixed at ``lengths`` (no design unknowns left)."""
    p = np.asarray(lengths, dtype=float).reshape(-1)
    if p.size != len(problem.design):
        raise InvalidInput(f"a design point needs {len(problem.design)} lengths, got {p.tolist()}")
    for x, (a, b), i in zip(p, problem.design_bounds, problem.design):
        if not (math.isfinite(x) and a - 1e-12 <= x <= b + 1e-12):
            raise InvalidInput(f"design length l{i + 1} = {float(x)!r} is outside its bounds [{a}, {b}]")
    for coeffs, rhs in problem.design_equalities:
        if abs(float(np.dot(coeffs, p)) - rhs) > 1e-9 * max(1.0, abs(rhs)):
            raise InvalidInput(f"design point {p.tolist()} violates the equality {list(coeffs)} . p = {rhs}")
    full = np.asarray(problem.chain.lengths, dtype=float).copy()
    full[list(problem.design)] = p
    label = ",".join(f"{x:.4g}" for x in p)
    return replace(problem, name=f"{problem.name}@l=({label})", chain=problem.chain.with_lengths(full),
                   design=(), design_bounds=(), design_equalities=())


def design_points(problem: Problem, count: int) -> List[np.ndarray]:
    """``count`` design points that satisfy the problem's design bounds and equalities, spread
    over its design box: the (unscrambled) Sobol sequence on the box, each point moved to the
    nearest point of the equalities' affine set (least-squares), dropped if that leaves the box;
    for a single equality on two lengths (``l2 + l3 = 1``) the points are evenly spaced instead."""
    m = len(problem.design)
    if m == 0:
        raise InvalidInput(f"problem {problem.name!r} has no design lengths: the design route needs some")
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise InvalidInput(f"sweep must be a positive integer, got {count!r}")
    lo = np.array([b[0] for b in problem.design_bounds])
    hi = np.array([b[1] for b in problem.design_bounds])
    if problem.design_equalities:
        A = np.array([c for c, _ in problem.design_equalities], dtype=float)
        r = np.array([b for _, b in problem.design_equalities], dtype=float)
    else:
        A, r = np.zeros((0, m)), np.zeros(0)
    if m == 2 and A.shape[0] == 1 and np.all(A != 0):
        # one line through the box: the segment of it inside, at interior fractions
        a, b = A[0]
        x_lo = max(lo[0], (r[0] - b * hi[1]) / a if a * b > 0 else (r[0] - b * lo[1]) / a)
        x_hi = min(hi[0], (r[0] - b * lo[1]) / a if a * b > 0 else (r[0] - b * hi[1]) / a)
        if x_lo > x_hi:
            raise InvalidInput(f"the design equality {A[0].tolist()} . p = {r[0]} misses the design box")
        xs = x_lo + (x_hi - x_lo) * (np.arange(1, count + 1) / (count + 1))
        return [np.array([x, (r[0] - a * x) / b]) for x in xs]
    from scipy.stats import qmc

    pts: List[np.ndarray] = []
    seen = set()
    for u in qmc.Sobol(d=m, scramble=False).random_base2(12)[1:]:  # the first point is a corner
        x = lo + u * (hi - lo)
        if A.shape[0]:
            x = x - np.linalg.pinv(A) @ (A @ x - r)
        key = tuple(np.round(x, 9))
        if key in seen or np.any(x < lo - 1e-12) or np.any(x > hi + 1e-12):
            continue
        seen.add(key)
        pts.append(np.clip(x, lo, hi))
        if len(pts) == count:
            return pts
    if not pts:
        raise InvalidInput(f"no design point of problem {problem.name!r} meets its bounds and equalities")
    return pts


def rescaled(sol: Solution, tf: float, problem: Problem) -> Any:
    """``sol`` time-scaled to the final time ``tf``, as a Guess (module notes, ``horizon``)."""
    from pmoc_rs.problem import Guess

    s = float(sol.tf) / float(tf)
    chain = sol.chain  # as solved: a design problem's lengths are the solution's
    act = np.asarray(problem.chain.actuated, bool)

    def q(t):
        return sol.q_at(np.asarray(t, float) * s)

    def v(t):
        return s * sol.v_at(np.asarray(t, float) * s)

    def scaled_u(qq: np.ndarray, uu: np.ndarray, vv: np.ndarray) -> np.ndarray:
        zero = np.zeros_like(qq)
        grav = -np.einsum("kij,kj->ki", chain.mass_matrix(qq).reshape(-1, qq.shape[1], qq.shape[1]),
                          np.asarray(chain.forward_dynamics(qq, zero, zero)).reshape(qq.shape))
        out = s * s * uu + (1.0 - s * s) * grav
        if chain.damped:
            out = out + (s - s * s) * chain.damping * vv
        return np.where(act, out, 0.0)

    def u(t):
        x = np.asarray(t, float).reshape(-1)
        qq = np.atleast_2d(sol.q_at(x * s))
        out = scaled_u(qq, np.atleast_2d(sol.u_at(x * s)), np.atleast_2d(sol.v_at(x * s)))
        return out.reshape(np.shape(t) + (qq.shape[1],))

    params = np.array(list(sol.params.values()), dtype=float)
    # the node values too (the same mesh fractions at the scaled times), junction jumps of u kept
    nodes = {"t": np.asarray(sol.t, float) / s, "q": np.asarray(sol.q, float), "v": s * np.asarray(sol.v, float),
             "u": scaled_u(np.asarray(sol.q, float), np.asarray(sol.u, float), np.asarray(sol.v, float))}
    return Guess(tf=float(tf), params=params, q=q, v=v, u=u, source=f"{sol.name} scaled to tf = {tf:.6g}",
                 nodes=nodes)


@dataclass(frozen=True)
class _Context:
    """What every route's steps share: the true problem, the step runner and the mesh of a
    solution (as fractions), the time left, the first mesh, the path of step records, the start
    time and the step limits."""

    prob: Problem
    run: Callable[..., Solution]
    mesh: Callable[[Solution], Any]
    left: Callable[[], float]
    n: int
    segments: Any
    path: List[Step]
    t0: float
    min_step: float
    step_budget: float
    time_budget: float
    max_nodes: int

    def result(self, kind: str, solution: Optional[Solution], stop: str, last: Optional[Solution] = None,
               parameter: Optional[float] = None) -> RouteResult:
        return RouteResult(kind, solution, bool(solution is not None and solution.certified), self.path, stop,
                           time.perf_counter() - self.t0, last, parameter)


def _continue(attempt: Callable[[float, Any, int, Any, Optional[float]], Solution], x0: float, x1: float,
              first_step: float, max_step: float, min_step: float, c: _Context, guess: Any,
              step_budget: Optional[float] = None, first_done: Optional[Solution] = None,
              carry: Optional[Callable[[Solution, float], Any]] = None) -> tuple:
    """The one step controller of every continuation route (module notes): from ``x0`` to ``x1``
    (``x0 <= x1``), ``attempt(x, guess, n, segments, budget)`` solves the step at ``x``; a step
    that certifies is accepted and the next one grows by half (to at most ``max_step``); one that
    fails is retried from the last accepted step with half the step, never past ``x1``; below
    ``min_step`` the route is stuck. The first step, when it converged but its refinement ran out
    of time, refines on from itself once. ``first_done``: a certified step at ``x0`` already in
    hand. ``step_budget``: a warm-started step then gets ``min(step_budget, max(20 s, 5 x the
    last passing step's time))``, so failures fail fast. ``carry(last, x)``: the warm start of the
    step at ``x`` (default: the last accepted solution).

    Returns ``(last accepted solution or None, its x, why it stopped)``: ``""`` (reached
    ``x1``), ``"interrupted"``, ``"budget"``, ``"first"`` (the first step failed), ``"stuck"``."""
    last: Optional[Solution] = first_done
    x, h = x0, float(first_step)
    target = x0 if first_done is None else min(x0 + float(first_step), x1)
    last_ok_s = _seconds(first_done) if first_done is not None else math.nan
    while True:
        halt = _halt(c.left)
        if halt:
            return last, x, halt
        budget = None
        if step_budget is not None and last is not None and math.isfinite(last_ok_s):
            budget = min(step_budget, max(20.0, 5.0 * last_ok_s))
        g = guess if last is None else (last if carry is None else carry(last, target))
        sol = attempt(target, g, c.n if last is None else last.n, c.segments if last is None else c.mesh(last),
                      budget)
        if last is None and not sol.certified and sol.success and sol.status != INTERRUPTED and c.left() > 2.0:
            # The first step converged but its refinement ran out of time: refine on from it.
            c.path[-1] = c.path[-1].with_(accepted=False)
            sol = attempt(target, sol, sol.n, c.mesh(sol), budget)
        if sol.status == INTERRUPTED:
            return last, x, "interrupted"
        c.path[-1] = c.path[-1].with_(accepted=bool(sol.certified))
        if sol.certified:
            last, x = sol, target
            last_ok_s = c.path[-1].time_s
            if x >= x1:
                return last, x, ""
            h = min(1.5 * h, max_step)
            target = min(x + h, x1)
        else:
            if last is None:
                return None, x, "first"
            h *= 0.5
            if h < min_step:
                return last, x, "stuck"
            target = min(x + h, x1)  # a halved step never passes the true problem


def _log_route(kind: str, c: _Context, make: Callable[[float], Problem], guess: Any, w_start: float,
               w_end: float, step: float, first_failed: str,
               finish: Optional[Callable[[Solution], RouteResult]] = None) -> RouteResult:
    """A homotopy in ``log10 w`` from ``w_start`` to ``w_end`` over the problems ``make(w)`` (steps
    of at most 2 decades), then the true problem from the last certified step: ``finish(last)``
    when given, else one solve."""
    last, lw, why = _continue(lambda x, g, n, seg, budget: c.run(make(10.0 ** x), g, n, seg, 10.0 ** x, budget),
                              math.log10(w_start), math.log10(w_end), step, 2.0, c.min_step, c, guess,
                              step_budget=c.step_budget)
    stop = {"": "", "budget": f"budget: {c.time_budget:g} s", "first": first_failed,
            "stuck": f"step below {c.min_step} at w = {10 ** lw:.3g}"}.get(why, why)
    final: Optional[Solution] = None
    if last is not None and (not stop or (c.left() > 2.0 and stop != "interrupted")):
        # The true problem from the last certified step (also when out of budget or stuck).
        if finish is not None:
            n0 = len(c.path)
            end = finish(last)
            c.path[n0:] = [r.with_(stage=end.route) for r in c.path[n0:]]
            final = end.solution
            if not stop or final is not None:
                stop = end.stop
        else:
            final = c.run(c.prob, last, last.n, c.mesh(last), math.inf)
            c.path[-1] = c.path[-1].with_(accepted=bool(final.certified))
            if not stop:
                stop = "reached the true problem" + ("" if final.certified else " (not certified)")
    return c.result(kind, final, stop, last, None if last is None else 10.0 ** lw)


def _lam_route(kind: str, c: _Context, at: Callable[[float], Problem], carry: Callable[[Solution, Problem], Any],
               start: Any, first_step: float, min_step: float, first_failed: str,
               parameter: Callable[[float], float] = float, first_done: Optional[Solution] = None,
               step_budget: Optional[float] = None) -> RouteResult:
    """A homotopy in ``lam`` from 0 to 1 over the problems ``at(lam)`` (``at(1)`` the true one),
    each step warm-started from ``carry(last certified step, next problem)``; steps of at most
    ``max(0.5, first_step)``."""
    last, lam, why = _continue(lambda x, g, n, seg, budget: c.run(at(x), g, n, seg, parameter(x), budget),
                               0.0, 1.0, first_step, max(0.5, first_step), min_step, c, start,
                               step_budget=step_budget, first_done=first_done,
                               carry=lambda last_, x: carry(last_, at(x)))
    stop = {"": "reached the true problem", "first": first_failed,
            "stuck": f"step below {min_step:g} at lam = {lam:.4g}"}.get(why, why)
    done = last is not None and lam >= 1.0 and why == ""
    return c.result(kind, last if done else None, stop, last, None if last is None else parameter(lam))


# --------------------------------------------------------------------------------------------
# The routes: one class each, in the registry ROUTES
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Route:
    """A route to a problem: its parameters (fields), the checks it makes of the problem and the
    method, the options it sets on every step's solve, its default guess and how it follows its
    steps (:meth:`follow`, through ``_continue`` where it is a continuation)."""

    name: ClassVar[str] = ""
    #: ``route()``'s loose keyword of each field (the string convenience).
    loose: ClassVar[Dict[str, str]] = {}

    @classmethod
    def from_options(cls, **options: Any) -> "Route":
        return cls(**{f: options[k] for f, k in cls.loose.items() if k in options})

    def check(self, prob: Problem, method: Any) -> None:
        """An InvalidInput when the route cannot apply to ``prob`` with ``method``."""

    def default_guess(self) -> str:
        return "paper"

    def solve_options(self, opts: Dict[str, Any], method: Any) -> None:
        """Sets the route's own defaults of every step's solve options (in place)."""

    def follow(self, c: _Context, guess: Any) -> RouteResult:
        raise NotImplementedError


@dataclass(frozen=True)
class Direct(Route):
    """The true problem, solved and refined once."""

    name: ClassVar[str] = "direct"

    def follow(self, c: _Context, guess: Any, kind: Optional[str] = None) -> RouteResult:
        sol = c.run(c.prob, guess, c.n, c.segments, math.inf)
        return c.result(kind or self.name, sol, "direct")


@dataclass(frozen=True)
class Actuation(Route):
    """Motors on the passive joints, their effort weight ``w`` raised from ``w_start`` to ``w_end``
    in ``log10 w`` (first step ``step``)."""

    name: ClassVar[str] = "actuation"
    loose: ClassVar[Dict[str, str]] = {"w_start": "w_start", "w_end": "w_end", "step": "step"}
    w_start: float = 1e-2
    w_end: float = 1e4
    step: float = 1.0

    def follow(self, c: _Context, guess: Any) -> RouteResult:
        if not np.any(~np.asarray(c.prob.chain.actuated, bool)):
            return Direct().follow(c, guess, kind=self.name)
        return _log_route(self.name, c, lambda w: actuated_copy(c.prob, w), guess, self.w_start, self.w_end,
                          self.step, "the first (fully actuated) step did not certify")


@dataclass(frozen=True)
class SoftGoal(Route):
    """The goal a penalty of weight ``rho`` raised from ``rho_start`` to ``rho_end`` in
    ``log10 rho``, then the goal moved from where the last step ends to the true one."""

    name: ClassVar[str] = "soft-goal"
    loose: ClassVar[Dict[str, str]] = {"rho_start": "rho_start", "rho_end": "rho_end", "step": "step"}
    rho_start: float = 1.0
    rho_end: float = 1e6
    step: float = 1.0

    def default_guess(self) -> str:
        return "rest"

    def follow(self, c: _Context, guess: Any) -> RouteResult:
        def finish(last: Solution) -> RouteResult:
            # the last soft step is a KKT point of the hard problem whose goal is where it ends;
            # move that goal to the true one, trying the whole way first
            return _goal_route(c, last, 1.0, replace(c, n=last.n, segments=c.mesh(last)))

        return _log_route(self.name, c, lambda r: soft_goal_copy(c.prob, r), guess, self.rho_start, self.rho_end,
                          self.step, "the first (softest) step did not certify", finish)


@dataclass(frozen=True)
class Goal(Route):
    """The goal moved from where the guess's control, replayed, ends to the true one (``lam``
    from 0 to 1, first step ``first_step``)."""

    name: ClassVar[str] = "goal"
    loose: ClassVar[Dict[str, str]] = {"first_step": "goal_step"}
    first_step: float = 0.25

    def follow(self, c: _Context, guess: Any) -> RouteResult:
        return _goal_route(c, guess, self.first_step)


@dataclass(frozen=True)
class Horizon(Route):
    """The final time's upper bound moved from ``tf_start`` (default twice the problem's) to the
    problem's."""

    name: ClassVar[str] = "horizon"
    loose: ClassVar[Dict[str, str]] = {"tf_start": "tf_start", "first_step": "goal_step"}
    tf_start: Optional[float] = None
    first_step: float = 0.25

    def check(self, prob: Problem, method: Any) -> None:
        if self.tf_start is not None and not (self.tf_start > prob.tf_bounds[0] and self.tf_start != prob.tf_bounds[1]):
            raise InvalidInput(f"tf_start = {self.tf_start!r} must differ from the problem's tf bound "
                               f"{prob.tf_bounds[1]:g} and exceed its lower bound {prob.tf_bounds[0]:g}")

    def follow(self, c: _Context, guess: Any) -> RouteResult:
        return _horizon_route(c, guess, self.tf_start, self.first_step)


@dataclass(frozen=True)
class Design(Route):
    """Each design point (``designs``, or ``sweep`` spread over the design box) fixed, solved and
    certified, then freed; the cheapest certified free optimum."""

    name: ClassVar[str] = "design"
    loose: ClassVar[Dict[str, str]] = {"designs": "designs", "sweep": "sweep"}
    designs: Optional[Sequence[Sequence[float]]] = None
    sweep: int = 5

    def points(self, prob: Problem) -> List[np.ndarray]:
        return ([np.asarray(x, dtype=float).reshape(-1) for x in self.designs] if self.designs is not None
                else design_points(prob, self.sweep))

    def check(self, prob: Problem, method: Any) -> None:
        if self.designs is not None and not len(self.designs):
            raise InvalidInput("designs is empty: give at least one design point, or leave it out for a sweep")
        if not prob.design:
            raise InvalidInput(f"problem {prob.name!r} has no design lengths: the design route needs some")
        for x in self.points(prob):
            fixed_design_copy(prob, x)  # checks every point

    def follow(self, c: _Context, guess: Any) -> RouteResult:
        points = self.points(c.prob)
        return _design_route(c, [fixed_design_copy(c.prob, x) for x in points], points, guess)


@dataclass(frozen=True)
class Resolution(Route):
    """The true problem on ever finer meshes: every segment split in two per step."""

    name: ClassVar[str] = "resolution"

    def check(self, prob: Problem, method: Any) -> None:
        if not as_method(method).supports_segments:
            raise InvalidInput("the resolution route splits segments; method 'dmoc' has none (raise its n instead)")

    def follow(self, c: _Context, guess: Any) -> RouteResult:
        return _resolution_route(c, guess)


@dataclass(frozen=True)
class Limits(Route):
    """The input bounds removed (``start = inf``) or widened by ``start``, then tightened to the
    true ones (first step ``step`` in ``lam``)."""

    name: ClassVar[str] = "limits"
    loose: ClassVar[Dict[str, str]] = {"start": "limits_start", "step": "limits_step"}
    start: float = math.inf
    step: float = 1.0

    def check(self, prob: Problem, method: Any) -> None:
        if not has_input_bounds(prob):
            raise InvalidInput(f"problem {prob.name!r} has no finite input bounds on an actuated joint: "
                               "the limits route tightens them (use 'direct')")
        free = unpenalized_bounded_inputs(prob)
        if free:
            raise InvalidInput(f"problem {prob.name!r}: the bounded inputs of joints {[j + 1 for j in free]} carry no "
                               "effort weight, so without their bounds the relaxed problem has no optimum: the limits "
                               "route does not apply (use 'direct')")

    def solve_options(self, opts: Dict[str, Any], method: Any) -> None:
        if as_method(method).collocation:
            # the bounds between the nodes too: an active arc's polynomial overshoots a nodal bound
            # (measured: the cart-pole with |F| <= 10 certified in 23 s with it, not in 120 s without)
            opts.setdefault("bounds", "everywhere")

    def follow(self, c: _Context, guess: Any) -> RouteResult:
        return _limits_route(c, guess, float(self.start), float(self.step))


def _seconds(sol: Solution) -> float:
    return float(sol.timings.get("refine_total_s", sol.timings.get("total_s", math.nan)))


def _same_start(sol: Solution, prob: Problem) -> bool:
    """Whether ``sol`` moves ``prob``'s chain from ``prob``'s start state (so that, certified, it is
    a feasible motion of ``prob`` with another goal)."""
    if sol.problem is None:
        return False
    q0, v0 = sol.problem.q0, sol.problem.v0
    chain = sol.chain if not prob.design else None
    return (sol.n_links == prob.n_links and q0.shape == prob.q0.shape and v0.shape == prob.v0.shape
            and np.array_equal(q0, prob.q0, equal_nan=True) and np.array_equal(v0, prob.v0, equal_nan=True)
            and (chain is None or chain == prob.chain)
            and np.array_equal(np.asarray(sol.chain.actuated, bool), np.asarray(prob.chain.actuated, bool)))


def _halt(left: Callable[[], float]) -> str:
    """Why a route must stop before its next step (``"interrupted"``, ``"budget"``), or ``""``."""
    if interrupt_requested():
        return "interrupted"
    return "budget" if left() < 2.0 else ""


def _feasible_start(prob: Problem, guess: Any) -> Any:
    """The guess's control replayed through the true dynamics from ``(q0, v0)``: a Guess that
    satisfies the equations of motion exactly, and the state it ends in."""
    from scipy.integrate import solve_ivp

    from pmoc_rs import problems
    from pmoc_rs.problem import Guess

    g = problems.initial_guess(prob, guess)
    chain, d = prob.chain, prob.n_links
    act = np.asarray(chain.actuated, bool)
    lo, hi = prob.tf_bounds
    tf = float(np.clip(g.tf, lo, hi))

    def u_of(t: float) -> np.ndarray:
        u = np.asarray(g.u(np.array([t])), float).reshape(-1)
        return np.where(act, u, 0.0)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        return np.concatenate([y[d:], np.asarray(chain.forward_dynamics(y[:d], y[d:], u_of(t)), float)])

    y0 = np.concatenate([np.nan_to_num(prob.q0), np.nan_to_num(prob.v0)])
    sim = solve_ivp(rhs, (0.0, tf), y0, method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
    if sim.status < 0 or not np.all(np.isfinite(sim.y[:, -1])):
        raise InvalidInput(f"the replay of guess {guess!r} through the true dynamics failed: {sim.message}")

    def rows(a: int, b: int):
        def f(t):
            x = np.asarray(t, float)
            return np.asarray(sim.sol(x.reshape(-1)))[a:b].T.reshape(x.shape + (b - a,))
        return f

    def uu(t):
        x = np.asarray(t, float).reshape(-1)
        return np.array([u_of(float(ti)) for ti in x]).reshape(np.shape(t) + (d,))

    start = Guess(tf=tf, params=g.params, q=rows(0, d), v=rows(d, 2 * d), u=uu, source=f"replay of {g.source}")
    return start, sim.y[:d, -1].copy(), sim.y[d:, -1].copy()


def _goal_route(c: _Context, guess: Any, first_step: float, mesh_ctx: Optional[_Context] = None) -> RouteResult:
    """The goal moved from where the guess's replayed control ends (or a certified guess's own
    end) to the true one. ``mesh_ctx``: the context whose first mesh the steps start on."""
    c = mesh_ctx or c
    prob = c.prob
    if isinstance(guess, Solution) and guess.certified and _same_start(guess, prob):
        # a certified motion is feasible as it stands: its own end is the first goal
        start, q_s, v_s = guess, np.asarray(guess.q[-1], float), np.asarray(guess.v[-1], float)
        c = replace(c, n=guess.n, segments=c.mesh(guess))
    else:
        start, q_s, v_s = _feasible_start(prob, guess)
    qf = np.where(np.isnan(prob.qf), q_s, prob.qf)
    vf = np.where(np.isnan(prob.vf), v_s, prob.vf)

    def at(lam: float) -> Problem:
        lam = min(float(lam), 1.0)
        q = (1.0 - lam) * q_s + lam * qf
        v = (1.0 - lam) * v_s + lam * vf
        q = np.where(np.isnan(prob.qf), np.nan, q)
        v = np.where(np.isnan(prob.vf), np.nan, v)
        name = prob.name if lam >= 1.0 else f"{prob.name}@goal{lam:.4g}"
        return replace(prob, name=name, qf=q, vf=v)

    return _lam_route("goal", c, at, lambda last, p: last, start, first_step, c.min_step * 0.1,
                      "the first step (the simulated goal) did not certify")


def _horizon_route(c: _Context, guess: Any, tf_start: Optional[float], first_step: float) -> RouteResult:
    prob = c.prob
    hi = float(prob.tf_bounds[1])
    T0 = 2.0 * hi if tf_start is None else float(tf_start)

    def at(lam: float) -> Problem:
        return prob if lam >= 1.0 else horizon_copy(prob, (1.0 - lam) * T0 + lam * hi)

    def carry(last: Solution, p: Problem) -> Any:
        lo_, hi_ = p.tf_bounds
        if lo_ - 1e-12 <= last.tf <= hi_ + 1e-12:
            return last
        return rescaled(last, float(np.clip(last.tf, lo_, hi_)), p)

    return _lam_route("horizon", c, at, carry, guess, first_step, c.min_step * 0.1,
                      f"the first step (tf <= {T0:g}) did not certify",
                      parameter=lambda lam: float(at(lam).tf_bounds[1]))


def _limits_route(c: _Context, guess: Any, start: float, first_step: float) -> RouteResult:
    """The input bounds relaxed (removed for ``start = inf``), then tightened to the true ones
    (module notes, ``limits``)."""
    prob, path, left = c.prob, c.path, c.left
    relaxed = limits_copy(prob, start)
    sol = c.run(relaxed, guess, c.n, c.segments, start)
    if not sol.certified and sol.success and sol.status != INTERRUPTED and left() > 2.0:
        # converged, but the refinement ran out of time: refine on from it
        path[-1] = path[-1].with_(accepted=False)
        sol = c.run(relaxed, sol, sol.n, c.mesh(sol), start)
    path[-1] = path[-1].with_(accepted=bool(sol.certified))
    if sol.status == INTERRUPTED or not sol.certified:
        stop = "interrupted" if sol.status == INTERRUPTED else "the first (relaxed) step did not certify"
        return c.result("limits", None, stop)
    f0 = limits_factor(sol, prob)
    path[-1] = path[-1].with_(needs=f0)  # the factor at which the bounds just hold the relaxed optimum
    f0 = min(f0, start) if math.isfinite(start) else f0

    def factor(lam: float) -> float:
        return 1.0 if lam >= 1.0 else float(f0 ** (1.0 - lam))

    def at(lam: float) -> Problem:
        return limits_copy(prob, factor(lam))

    # f0 = 1: the relaxed optimum meets the true bounds; the true problem is the next (and only)
    # step, and a failure there has nothing to halve
    inside = f0 <= 1.0 + 1e-12
    return _lam_route("limits", c, at, lambda last, p: last, sol, 1.0 if inside else first_step,
                      1.0 if inside else c.min_step * 0.1, "the first (relaxed) step did not certify",
                      parameter=factor, first_done=sol, step_budget=c.step_budget)


def _design_route(c: _Context, fixed: List[Problem], points: List[np.ndarray], guess: Any) -> RouteResult:
    """Each fixed design solved and certified, then freed from there; the cheapest certified free
    optimum wins (ties: the earlier point)."""
    prob, run, mesh, left, n, segments, path = c.prob, c.run, c.mesh, c.left, c.n, c.segments, c.path
    from pmoc_rs.solve import WARM_START_OPTIONS

    best: Optional[Solution] = None
    best_fixed: Optional[Solution] = None
    stop = "every design point tried"
    for p_fixed, x in zip(fixed, points):
        halt = _halt(left)
        if halt:
            stop = halt
            break
        label = [float(v) for v in x]
        sol = run(p_fixed, guess, n, segments, label)
        path[-1] = path[-1].with_(accepted=bool(sol.certified), design="fixed")
        if sol.status == INTERRUPTED:
            stop = "interrupted"
            break
        if not sol.certified or left() < 2.0:
            continue
        g = replace(sol.as_guess(), params=np.asarray(x, dtype=float), source=f"{p_fixed.name} optimum")
        free = run(prob, g, sol.n, mesh(sol), label, extra=dict(WARM_START_OPTIONS))
        path[-1] = path[-1].with_(accepted=bool(free.certified), design="free")
        if free.certified and (best is None or free.cost < best.cost):
            best, best_fixed = free, sol
    return c.result("design", best, stop if best is not None else f"{stop}; no freed design certified", best_fixed)


def _resolution_route(c: _Context, guess: Any) -> RouteResult:
    """Uniform h-refinement: every segment split in two per step, one solve each (module notes)."""
    prob, run, left, n, segments, path, max_nodes = c.prob, c.run, c.left, c.n, c.segments, c.path, c.max_nodes
    from pmoc_rs.solve import segment_fractions

    fr = np.asarray(segment_fractions(segments), dtype=float)
    g: Any = guess
    last: Optional[Solution] = None
    stop = ""
    while True:
        stop = _halt(left)
        if stop:
            break
        sol = run(prob, g, n, fr.tolist(), int(fr.size - 1), extra={"refine": False})
        path[-1] = path[-1].with_(accepted=bool(sol.success))
        if sol.status == INTERRUPTED:
            stop = "interrupted"
            break
        if sol.certified:
            last = sol
            stop = "reached the true problem"
            break
        if sol.success:
            last, g = sol, sol
        if (2 * (fr.size - 1)) * n > max_nodes:
            stop = f"the next mesh would exceed max_nodes = {max_nodes}"
            break
        fr = np.sort(np.concatenate([fr, 0.5 * (fr[1:] + fr[:-1])]))
    done = last is not None and bool(last.certified)
    return c.result("resolution", last if done else None, stop, last,
                    None if last is None else float(len(c.mesh(last) or [0, 1]) - 1))


#: The registry: ``route(problem, NAME)`` follows ``ROUTES[NAME]`` (built from ``route``'s loose
#: keywords, :meth:`Route.from_options`); ``route`` also takes a Route instance.
ROUTES: Dict[str, type] = {r.name: r for r in (Direct, Actuation, Goal, SoftGoal, Horizon, Design, Resolution,
                                                Limits)}


def route(problem: Union[Problem, str], kind: Union[str, Route] = Actuation.name, *,
          method: str = ROUTE_DISCRETIZATION.method.name,
          n: int = ROUTE_DISCRETIZATION.n, segments: Any = ROUTE_DISCRETIZATION.segments, guess: Any = None,
          w_start: float = Actuation.w_start, w_end: float = Actuation.w_end, step: float = Actuation.step,
          min_step: float = 0.1, time_budget: Union[float, Budget] = ROUTE_TIME_BUDGET,
          step_budget: float = ROUTE_STEP_BUDGET,
          certify_tol: float = ROUTE_REFINEMENT.tol, goal_step: float = Goal.first_step,
          rho_start: float = SoftGoal.rho_start, rho_end: float = SoftGoal.rho_end,
          tf_start: Optional[float] = Horizon.tf_start, designs: Optional[Sequence[Sequence[float]]] = Design.designs,
          sweep: int = Design.sweep, limits_start: float = Limits.start, limits_step: float = Limits.step,
          on_step: Optional[Callable[[Dict[str, Any]], None]] = None, **solve_options: Any) -> RouteResult:
    """Follow the route ``kind`` to ``problem`` (see the module notes): a name of the registry
    :data:`ROUTES` (its parameters from the loose keywords below) or a :class:`Route` instance
    carrying its own (``Limits(start=4.0)``, ``SoftGoal(rho_end=1e5)``).

    ``w_start``, ``w_end``: first and last passive weights (``actuation``); ``rho_start``,
    ``rho_end``: first and last goal weights (``soft-goal``); ``step``: the first step in
    ``log10 w`` or ``log10 rho``; ``goal_step``: the first step in ``lam`` (``goal``);
    ``step_budget``: seconds per step; ``time_budget``: seconds for the route (or a
    :class:`~pmoc_rs.options.Budget`, whose ``step`` then replaces ``step_budget``); ``tf_start``: the
    first final-time bound (``horizon``, default twice the problem's); ``designs`` or ``sweep``:
    the fixed design points, or how many to spread (``design``); ``limits_start``: the first
    step's input-bound factor (``inf``: the bounds removed), ``limits_step``: the first step in
    ``lam`` after it (``limits``). ``guess``:
    default ``"rest"`` for ``soft-goal`` (a motion that satisfies the dynamics when the start is
    an equilibrium), else ``"paper"``. Other options go to every :func:`pmoc_rs.solve`
    (``max_nodes``, Ipopt options...).
    """
    from pmoc_rs import problems
    from pmoc_rs.api import solve
    from pmoc_rs.verify import certificate_of

    t0 = time.perf_counter()
    prob = problems.resolve(problem)
    if not isinstance(prob, Problem):
        raise InvalidInput(f"problem must be a Problem or a preset name, got {problem!r}")
    if not isinstance(kind, Route) and (not isinstance(kind, str) or kind not in ROUTES):
        raise InvalidInput(f"unknown route {kind!r}; valid: {', '.join(ROUTES)}")
    loose_budget = () if isinstance(time_budget, Budget) else (("time_budget", time_budget), ("step_budget", step_budget))
    for name, value in (("w_start", w_start), ("w_end", w_end), ("step", step), ("min_step", min_step),
                        *loose_budget,
                        ("rho_start", rho_start), ("rho_end", rho_end), ("goal_step", goal_step)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise InvalidInput(f"{name} must be a positive number, got {value!r}")
    if w_end < w_start:
        raise InvalidInput(f"w_end = {w_end} is below w_start = {w_start}")
    if rho_end < rho_start:
        raise InvalidInput(f"rho_end = {rho_end} is below rho_start = {rho_start}")
    if tf_start is not None and not (isinstance(tf_start, (int, float)) and math.isfinite(tf_start)
                                     and tf_start > 0):
        raise InvalidInput(f"tf_start must be a positive number, got {tf_start!r}")
    if not (isinstance(limits_start, (int, float)) and not isinstance(limits_start, bool)
            and limits_start > 1.0):
        raise InvalidInput(f"limits_start must be a factor > 1 (inf removes the bounds), got {limits_start!r}")
    if not (isinstance(limits_step, (int, float)) and not isinstance(limits_step, bool)
            and math.isfinite(limits_step) and 0.0 < limits_step <= 1.0):
        raise InvalidInput(f"limits_step must be in (0, 1], got {limits_step!r}")
    the_route = kind if isinstance(kind, Route) else ROUTES[kind].from_options(
        w_start=w_start, w_end=w_end, step=step, goal_step=goal_step, rho_start=rho_start, rho_end=rho_end,
        tf_start=tf_start, designs=designs, sweep=sweep, limits_start=limits_start, limits_step=limits_step)
    the_route.check(prob, method)
    g0 = guess if guess is not None else the_route.default_guess()
    opts = dict(solve_options)
    opts.setdefault("max_nodes", ROUTE_REFINEMENT.max_nodes)
    opts.setdefault("max_rounds", ROUTE_REFINEMENT.max_rounds)
    the_route.solve_options(opts, method)
    path: List[Step] = []

    the_budget = time_budget if isinstance(time_budget, Budget) else Budget(total=time_budget, step=step_budget)
    time_budget, step_budget = the_budget.total, the_budget.step
    left = the_budget.clock().left

    def run(p: Problem, g: Any, n_: int, seg: Any, parameter: Any, budget: Optional[float] = None,
            extra: Optional[Dict[str, Any]] = None) -> Solution:
        kw = {**(extra or {}), **opts}
        if kw.pop("refine", True):
            sol = solve(p, method=method, n=n_, segments=seg, guess=g, refine=True, certify_tol=certify_tol,
                        time_budget=max(1.0, min(budget or step_budget, left())), **kw)
        else:
            for k in ("max_nodes", "max_rounds", "refine_strategy", "refine_stall", "on_round"):
                kw.pop(k, None)
            kw.setdefault("max_wall_time", max(1.0, min(budget or step_budget, left())))
            sol = solve(p, method=method, n=n_, segments=seg, guess=g, **kw)
        cert = certificate_of(sol, certify_tol)
        ok = bool(sol.success and cert.certified)
        rec = Step(step=len(path), parameter=parameter, cost=float(sol.cost), tf=float(sol.tf),
                   residual=float(cert.residual_rel), certified=ok, success=bool(sol.success),
                   n_nodes=int(sol.t.size), iterations=sol.total_iterations, time_s=_seconds(sol), status=sol.status)
        path.append(rec)
        if on_step is not None:
            on_step(rec.to_dict())
        return replace(sol, certified=ok)

    ctx = _Context(prob=prob, run=run, mesh=lambda sol: sol.fractions, left=left, n=n, segments=segments, path=path, t0=t0,
                   min_step=min_step, step_budget=step_budget, time_budget=time_budget,
                   max_nodes=int(opts["max_nodes"]))
    with job():
        return the_route.follow(ctx, g0)
