"""Options as types: the discretization, the refinement and the time budget, each a frozen
dataclass with its defaults written once, and the defaults of every entry point (``pm.solve``, ``pm.route``,
``pm.search`` and the command line) as named instances here.

The keyword arguments of ``pm.solve`` and the others keep working (``../shared/API.md``); their
defaults *are* these objects' fields (``inspect.signature`` shows the same numbers, and
``tests/test_options.py`` checks the signatures and ``pmoc ... --help`` against them). A typed
object may be given instead: ``pm.solve(problem, discretization=Discretization(Ode(), n=24,
segments=4), refine=Refinement(max_nodes=2048))``.

Why the entry points differ:

- ``pm.solve`` keeps the paper's single polynomial of ``n = 64`` (the API promises it) and a
  refinement that stops at 1024 nodes; a refined solve that names no method, ``n`` or segments
  starts on the search's mesh instead (:func:`solve_discretization`: 19 of 20 acrobot cold starts
  certified there, 5 of 20 on the paper's mesh).
- ``pm.search`` runs ``ode`` on 4 segments of 24 nodes, to 1536 nodes in 10 rounds: measured on
  acrobot cold starts (random:1..20), these runs certify 17 of 20 where a bare
  ``pm.solve(..., refine=True)`` on the paper's mesh certifies 2 of 20 (the issue's measurement; 5 of 20 at 120 s each in
  ``bench/bare_refine.py``; ``docs/search.md``).
- ``pm.route`` steps through intermediate problems on 8 segments of 24 nodes and lets its last
  step refine further (2048 nodes, 12 rounds): its steps are warm-started, so each round is cheap.

>>> from pmoc_rs.options import Discretization, Refinement, SEARCH_DISCRETIZATION
>>> SEARCH_DISCRETIZATION
Discretization(method=Ode(), n=24, grid='chebyshev-lobatto', segments=4, bounds='nodes')
>>> Refinement(max_nodes=2048).max_rounds
6
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Tuple, Union

from pmoc_rs.errors import InvalidInput
from pmoc_rs.methods import Method, Ode, Pmoc, _check_n, as_method, segment_fractions

__all__ = ["Discretization", "Refinement", "Budget", "Clock", "as_budget", "check_choice",
           "search_discretization", "solve_discretization",
           "SOLVE_BUDGET", "ROUTE_BUDGET", "SEARCH_BUDGET", "GRIDS", "BOUNDS", "STRATEGIES",
           "SOLVE_DISCRETIZATION", "SOLVE_REFINEMENT", "SOLVE_TIME_BUDGET",
           "ROUTE_DISCRETIZATION", "ROUTE_REFINEMENT", "ROUTE_TIME_BUDGET", "ROUTE_STEP_BUDGET",
           "SEARCH_DISCRETIZATION", "SEARCH_BOUNDED_DISCRETIZATION", "SEARCH_REFINEMENT", "SEARCH_TIME_BUDGET", "RUN_BUDGET", "REPLAY_TOL",
           "N_CHECK", "CERTIFY_TOL"]

GRIDS = ("chebyshev-lobatto", "chebyshev-gauss", "legendre-lobatto", "legendre-gauss")
#: Where box bounds are imposed (``solve(bounds=...)``).
#: Where box bounds hold: at the nodes, on the whole interpolant (Bernstein hull rows), or on the
#: whole interpolant for the states q (and v) and at the nodes for the forces.
BOUNDS = ("nodes", "everywhere", "states")
#: Refinement strategies (:mod:`pmoc_rs.refine`).
STRATEGIES = ("auto", "h", "p")


def check_choice(name: str, value: object, valid: Tuple[str, ...]) -> str:
    """``value`` when it is one of ``valid``, else an InvalidInput naming it and the valid ones."""
    if not isinstance(value, str) or value not in valid:
        raise InvalidInput(f"unknown {name} {value!r}; valid: {', '.join(valid)}")
    return value


@dataclass(frozen=True)
class Discretization:
    """The mesh of one transcription: the method (a :class:`~pmoc_rs.methods.Method` or its
    name), ``n`` nodes per segment, the node grid, the segments (a count or the bounds as
    fractions of ``tf``; None: one polynomial) and where box bounds hold (``"nodes"``,
    ``"everywhere"`` or ``"states"``)."""

    method: Union[str, Method] = field(default_factory=Pmoc)
    n: int = 64
    grid: str = "chebyshev-lobatto"
    segments: Union[None, int, Tuple[float, ...]] = None
    bounds: str = "nodes"

    def __post_init__(self) -> None:
        object.__setattr__(self, "method", as_method(self.method))
        object.__setattr__(self, "n", _check_n(self.n))
        check_choice("grid", self.grid, GRIDS)
        check_choice("bounds", self.bounds, BOUNDS)
        if self.segments is not None:
            segment_fractions(self.segments)  # validated
            if not (isinstance(self.segments, numbers.Integral) and not isinstance(self.segments, bool)):
                object.__setattr__(self, "segments", tuple(float(x) for x in self.segments))

    def kwargs(self) -> Dict[str, Any]:
        """The keyword arguments of ``pm.solve`` this discretization stands for."""
        return {"method": self.method, "n": self.n, "grid": self.grid, "segments": self.segments,
                "bounds": self.bounds}


@dataclass(frozen=True)
class Refinement:
    """Refinement until certified (:mod:`pmoc_rs.refine`): the relative off-grid residual
    target ``tol``, the strategy (``"auto"``, ``"h"`` splits, ``"p"`` raises the degree), and the
    limits ``max_rounds`` (refinement rounds after the first solve) and ``max_nodes`` (nodes in
    all)."""

    tol: float = 1e-6  # CERTIFY_TOL
    strategy: str = "auto"
    max_rounds: int = 6
    max_nodes: int = 1024
    #: Stop a refinement whose residual, at the rate it fell per doubling of the nodes, would not
    #: reach ``tol`` within ``max_nodes`` (``pmoc_rs.refine._stalled``): what a search wants of
    #: its runs (the time goes to other starts), not a single solve (default off).
    stall: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.tol, bool) or not isinstance(self.tol, (int, float)) or not (
                math.isfinite(self.tol) and self.tol > 0):
            raise InvalidInput(f"certify_tol must be a positive number, got {self.tol!r}")
        check_choice("refinement strategy", self.strategy, STRATEGIES)
        if not isinstance(self.stall, bool):
            raise InvalidInput(f"stall must be True or False, got {self.stall!r}")
        for name in ("max_rounds", "max_nodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise InvalidInput(f"{name} must be a non-negative integer, got {value!r}")

    def kwargs(self) -> Dict[str, Any]:
        """The keyword arguments of ``pm.solve(..., refine=True)`` this refinement stands for."""
        return {"certify_tol": self.tol, "refine_strategy": self.strategy, "max_rounds": self.max_rounds,
                "max_nodes": self.max_nodes, "refine_stall": self.stall}


def _seconds(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (value > 0):
        raise InvalidInput(f"{name} must be a positive number of seconds, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Budget:
    """Wall-clock seconds: ``total`` for the whole call (a solve with its refinement, a route, a
    search), ``run`` for each run of a search and ``step`` for each step of a route (each also
    gets no more than what is left of ``total``). ``run`` and ``step`` matter only to the entry
    point that has runs or steps.

    ``pm.solve(..., time_budget=Budget(120))``, ``pm.route(..., time_budget=Budget(300, step=60))``
    and ``pm.search(..., time_budget=Budget(600, run=90))`` take one; a number is ``total`` alone
    (with the entry point's default ``run`` / ``step``)."""

    total: float = 600.0
    run: float = 60.0
    step: float = 200.0

    def __post_init__(self) -> None:
        for name in ("total", "run", "step"):
            object.__setattr__(self, name, _seconds(f"time budget {name}" if name != "total" else "time_budget",
                                                    getattr(self, name)))

    def clock(self) -> "Clock":
        """This budget, started now."""
        return Clock(deadline=time.time() + self.total, total=self.total)


@dataclass(frozen=True)
class Clock:
    """A started :class:`Budget`: its end as a ``time.time()`` stamp, so that it means the same in a
    worker process (the search's runs) as where it started. The one way refinement, the routes and
    the search tell how much time is left."""

    deadline: float
    total: float

    def left(self) -> float:
        """Seconds left (negative once past the end)."""
        return self.deadline - time.time()

    def spent(self) -> float:
        """Seconds since the start."""
        return self.total - self.left()

    def expired(self) -> bool:
        return self.left() <= 0.0

    def cap(self, seconds: float, floor: float = 1.0) -> float:
        """``seconds``, but no more than what is left, and at least ``floor`` (a solve that is
        started gets a chance to return)."""
        return max(floor, min(float(seconds), self.left()))


def as_budget(value: Union[float, Budget, None], default: "Budget") -> Budget:
    """A :class:`Budget` from an entry point's ``time_budget`` (a Budget, or seconds: ``total``
    with ``default``'s ``run`` and ``step``)."""
    if isinstance(value, Budget):
        return value
    if value is None:
        return default
    return Budget(total=_seconds("time_budget", value), run=default.run, step=default.step)


#: The certificate's residual tolerance (``pm.verify(tol=...)``, a refinement's target).
CERTIFY_TOL = Refinement.tol
#: ``pm.solve`` and ``pmoc solve``: the paper's mesh, and its refinement.
SOLVE_DISCRETIZATION = Discretization()
SOLVE_REFINEMENT = Refinement()
#: Wall seconds of a refined solve.
SOLVE_BUDGET = Budget(total=600.0)
SOLVE_TIME_BUDGET = SOLVE_BUDGET.total
#: Off-grid check times of the certificate.
N_CHECK = 2000

#: ``pm.route`` (``pmoc_rs.homotopy``): every step on this mesh, the last one refined this far.
ROUTE_DISCRETIZATION = Discretization(Ode(), n=24, segments=8)
ROUTE_REFINEMENT = Refinement(max_rounds=12, max_nodes=2048)
#: Wall seconds of a route, and per step.
ROUTE_BUDGET = Budget(total=600.0, step=200.0)
ROUTE_TIME_BUDGET = ROUTE_BUDGET.total
ROUTE_STEP_BUDGET = ROUTE_BUDGET.step

#: ``pm.search`` and ``pmoc search``: every run on this mesh, refined this far.
SEARCH_DISCRETIZATION = Discretization(Ode(), n=24, segments=4)
#: ... and for a problem with finite input bounds (unless n or segments are given): more, shorter
#: segments. Measured (``pmoc search FILE --time-budget 120``, 12 starts, 24 x 4 -> 16 x 8): the
#: double pendulum |u| <= 2 10 -> 12 certified, best 0.3434725 -> 0.2939319, 69 -> 23 s; Drake's
#: acrobot |u| <= 8 1 -> 2, 48.66219 -> 43.45269; Kelly's cart-pole |F| <= 10 2 -> 4, 58.86580 ->
#: 58.86946; the torque-limited pendulum 4 -> 5, 2.953197 both; the minimum-time arm 12 both,
#: 13.6 -> 22 s (docs/switches.md).
SEARCH_BOUNDED_DISCRETIZATION = Discretization(Ode(), n=16, segments=8)
SEARCH_REFINEMENT = Refinement(max_rounds=10, max_nodes=1536, stall=True)
#: Wall seconds of a search, and per run (each run also gets no more than what is left).
SEARCH_BUDGET = Budget(total=600.0, run=60.0)
SEARCH_TIME_BUDGET = SEARCH_BUDGET.total
RUN_BUDGET = SEARCH_BUDGET.run
#: Largest restarted-replay deviation of a certified search run (``pmoc_rs.search._replay_ok``).
REPLAY_TOL = 1e-5


def search_discretization(problem: Any) -> Discretization:
    """The search's mesh for ``problem`` (a :class:`~pmoc_rs.Problem`): :data:`SEARCH_BOUNDED_DISCRETIZATION`
    when an actuated joint has a finite input bound, else :data:`SEARCH_DISCRETIZATION`."""
    return SEARCH_BOUNDED_DISCRETIZATION if problem.bounded_inputs() else SEARCH_DISCRETIZATION


def solve_discretization(problem: Any, refine: Union[bool, Refinement, None], method: Any, n: Optional[int],
                         segments: Any) -> Tuple[Any, int, Any]:
    """``(method, n, segments)`` of ``pm.solve`` (None: not given). A solve that names none of the
    three and refines gets the search's mesh for its problem (:func:`search_discretization`):
    measured on acrobot cold starts (``guess="random:k"``, k = 1..20, ``bench/bare_refine.py``,
    120 s each), ``pm.solve(..., refine=True)`` certified 5 of 20 on the paper's single polynomial
    of 64 nodes (``pmoc``; median 120 s, the budget) and 19 of 20 on ``ode``, 4 segments of 24
    nodes (median 8.6 s; the 20th ran out of its 6 rounds and certifies with ``max_rounds=10,
    max_nodes=1536``); docs/search.md. Otherwise what is not given is
    :data:`SOLVE_DISCRETIZATION`'s (the paper's ``pmoc``, ``n = 64``, one polynomial)."""
    if refine and method is None and n is None and segments is None:
        d = search_discretization(problem)
        return d.method, d.n, d.segments
    return (SOLVE_DISCRETIZATION.method.name if method is None else method,
            SOLVE_DISCRETIZATION.n if n is None else n, segments)


def resolve(discretization: Optional[Discretization], refine: Union[bool, Refinement, None],
            loose: Dict[str, Any]) -> Tuple[Dict[str, Any], Optional[Dict[str, Any]]]:
    """The keyword arguments of one solve from a typed ``discretization`` / ``refine`` (when given)
    over the loose keywords ``loose``: ``(discretization keywords, refinement keywords or None
    without refinement)``."""
    disc = dict(loose)
    if discretization is not None:
        if not isinstance(discretization, Discretization):
            raise InvalidInput(f"discretization must be a pmoc_rs.options.Discretization, got {discretization!r}")
        disc.update(discretization.kwargs())
        disc["metric"], disc["quadrature_points"] = None, None  # the method carries its own
    if isinstance(refine, Refinement):
        return disc, refine.kwargs()
    if refine is None or isinstance(refine, bool):
        return disc, ({} if refine else None)
    raise InvalidInput(f"refine must be True, False or a pmoc_rs.options.Refinement, got {refine!r}")
