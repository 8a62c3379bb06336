"""The transcriptions as classes in one registry, in the spirit of ``scipy.integrate.solve_ivp``'s
``METHODS``: each carries its own options (pmoc's metric, galerkin's quadrature points), its
capabilities, its memory estimate and how it builds its Rust NLP, so the solve has no branch
on a method's name.

``METHODS`` maps the names of ``pm.solve(method=...)`` to the classes; :func:`as_method` turns a
name (with the loose ``metric`` / ``quadrature_points`` conveniences) or an instance into an
instance. A method is a frozen dataclass, so it can be a dict key and is compared by value:

>>> from pmoc_rs.methods import METHODS, Galerkin, Pmoc, as_method
>>> as_method("pmoc", metric="lobatto")
Pmoc(metric='lobatto')
>>> sorted(METHODS)
['dae', 'dmoc', 'galerkin', 'ode', 'pmoc']
>>> Galerkin().supports_segments, METHODS["dmoc"]().supports_segments
(True, False)

Adding a method: a subclass here (its options validated in ``__post_init__``, its capabilities
as class attributes, :meth:`Method.build` when it is not one of the Rust collocation NLPs) and
its entry in ``METHODS``; the Rust side gets its transcription in ``transcription::nlp``
(``docs/architecture.md``).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Any, ClassVar, Dict, List, Optional, Sequence, Tuple, Type, Union

import numpy as np

from pmoc_rs import _core
from pmoc_rs.errors import InvalidInput
from pmoc_rs.problem import PathConstraint, Problem

__all__ = ["Method", "Pmoc", "Dae", "Ode", "Galerkin", "Dmoc", "METHODS", "METRICS", "as_method",
           "NlpSpec", "HullBound", "nlp_spec", "segment_fractions", "MAX_SEGMENTS"]

#: The metrics of ``pmoc`` (docs/theory.md §3).
METRICS = ("gauss", "lobatto", "quadrature")
#: Most segments of an hp discretization.
MAX_SEGMENTS = 100_000


def _check_n(n: object, what: str = "n") -> int:
    if isinstance(n, bool) or not isinstance(n, numbers.Integral):
        raise InvalidInput(f"{what} must be an integer, got {n!r}")
    if int(n) < 4:
        raise InvalidInput(f"{what} = {int(n)} is too small: at least 4 nodes are needed")
    return int(n)


def segment_fractions(segments: Union[None, int, Sequence[float]]) -> List[float]:
    """Segment bounds as fractions of ``tf``: ``None`` or 1 -> one polynomial, ``K`` -> ``K``
    equal segments, or explicit ascending bounds from 0 to 1."""
    if segments is None:
        return [0.0, 1.0]
    if isinstance(segments, numbers.Integral) and not isinstance(segments, bool):
        k = int(segments)
        if k < 1:
            raise InvalidInput(f"segments must be >= 1, got {k}")
        if k > MAX_SEGMENTS:
            raise InvalidInput(f"segments = {k} is more than {MAX_SEGMENTS}")
        return [i / k for i in range(k)] + [1.0]
    if isinstance(segments, (bool, str)):
        raise InvalidInput(f"segments must be a count or ascending bounds in [0, 1], got {segments!r}")
    try:
        if len(segments) > MAX_SEGMENTS + 1:
            raise InvalidInput(f"{len(segments) - 1} segments is more than {MAX_SEGMENTS}")
        b = [float(x) for x in segments]
    except TypeError:
        raise InvalidInput(f"segments must be a count or ascending bounds in [0, 1], got {segments!r}") from None
    if len(b) < 2 or b[0] != 0.0 or b[-1] != 1.0 or any(not (y > x) for x, y in zip(b, b[1:])):
        raise InvalidInput(f"segment bounds must ascend strictly from 0 to 1, got {b}")
    return b


@dataclass(frozen=True)
class HullBound:
    """``lower <= x(t) <= upper`` between the nodes for component ``component`` of the sampled block
    ``block`` (``"q"``, ``"v"`` of ``ode``, ``"u"``: index among the actuated joints), kept by the
    Bernstein hull rows of ``bounds="everywhere"``."""

    block: str
    component: int
    lower: float
    upper: float


@dataclass(frozen=True)
class NlpSpec:
    """Everything that defines one collocation NLP, as the Rust core reads it (``_core.NlpCore(spec)``
    takes it attribute by attribute; ``docs/architecture.md``). Boundary values are fixed numbers
    (free entries are 0 here and unconstrained by their rows' bounds, ``solve.constraint_bounds``);
    ``tf`` is the fixed final time (ignored when ``free_tf``); ``segments`` the segment bounds as
    fractions of ``tf``; ``phases`` one phase per segment when the boundaries move (empty: fixed).
    The row blocks: ``path`` (rows ``layout.path``; a keep-out row is bounded by ``[0, inf)``
    whatever its ``lower``/``upper``), ``hull`` (rows ``layout.hull``) and ``soft_goal`` (``(entry,
    weight)``, entry ``0..d`` for ``qf``, ``d..2d`` for ``vf``: a penalty in the cost, no rows)."""

    chain: Any
    design: Tuple[int, ...]
    method: str
    metric: str
    grid: str
    n: int
    q0: Tuple[float, ...]
    v0: Tuple[float, ...]
    qf: Tuple[float, ...]
    vf: Tuple[float, ...]
    free_tf: bool
    tf: float
    equalities: Tuple[Tuple[Tuple[float, ...], float], ...] = ()
    quadrature_points: Optional[int] = None
    segments: Tuple[float, ...] = (0.0, 1.0)
    effort_weights: Tuple[float, ...] = ()
    time_weight: float = 0.0
    phases: Tuple[int, ...] = ()
    path: Tuple[PathConstraint, ...] = ()
    hull: Tuple[HullBound, ...] = ()
    soft_goal: Tuple[Tuple[int, float], ...] = ()
    #: Force-rate penalty weights, one per actuated joint (empty: none; a regularization the
    #: refinement adds on singular arcs, docs/theory.md §7).
    rate_weights: Tuple[float, ...] = ()
    #: ``ode`` only: the nodal velocities as unknowns (with kinematic rows; the default, as
    #: ``Ode()``) or eliminated (``V = D_tau Q / h``, the condensed NLP; docs/theory.md §4).
    velocities: bool = True


def nlp_spec(problem: Problem, method: str, n: int, grid: str, metric: str = "gauss",
             quadrature_points: Optional[int] = None, segments: Any = None,
             phases: Optional[Sequence[int]] = None, hull: Sequence[HullBound] = (),
             velocities: bool = True, rate_weights: Sequence[float] = ()) -> NlpSpec:
    """The :class:`NlpSpec` of ``problem`` for the Rust method name ``method``."""
    fixed = {k: tuple(np.nan_to_num(getattr(problem, k), nan=0.0).tolist()) for k in ("q0", "v0", "qf", "vf")}
    return NlpSpec(
        chain=problem.chain._core, design=tuple(problem.design), method=method, metric=metric, grid=grid, n=n,
        free_tf=problem.free_tf, tf=float(problem.tf_bounds[0]),
        equalities=tuple((tuple(map(float, c)), float(r)) for c, r in problem.design_equalities),
        quadrature_points=quadrature_points, segments=tuple(segment_fractions(segments)),
        effort_weights=tuple(float(x) for x in problem.effort_weights), time_weight=float(problem.time_weight),
        phases=tuple(phases or ()), path=tuple(problem.path_constraints), hull=tuple(hull),
        soft_goal=tuple((int(i), float(problem.goal_weights[i])) for i in np.flatnonzero(problem.goal_weights > 0)),
        velocities=bool(velocities), rate_weights=tuple(float(x) for x in rate_weights), **fixed)


@dataclass(frozen=True)
class Method:
    """A transcription: its options (fields), its capabilities (class attributes), its memory
    estimate and its NLP. Subclasses: :class:`Pmoc`, :class:`Dae`, :class:`Ode`,
    :class:`Galerkin`, :class:`Dmoc`."""

    #: The name of ``pm.solve(method=...)``, of solution files and of the Rust transcription.
    name: ClassVar[str] = ""
    #: Whether the method can hold nodal velocities as unknowns of the NLP (``v_bounds`` need
    #: them); whether a given NLP does is :meth:`velocity_unknowns`.
    has_velocity: ClassVar[bool] = False
    #: Whether the nodes are polynomial nodes, segment by segment (hp meshes, moving phase
    #: boundaries, Bernstein hull rows, the switching structure); False for step methods.
    collocation: ClassVar[bool] = True
    #: Path constraints, free (nan) boundary values, soft goals and general costs (effort and
    #: time weights).
    supports_path: ClassVar[bool] = True
    supports_free_boundary: ClassVar[bool] = True
    supports_general_cost: ClassVar[bool] = True

    @property
    def supports_segments(self) -> bool:
        return self.collocation

    @property
    def metric(self) -> str:  # noqa: D401 (a field on Pmoc)
        """The metric recorded in solution files (``"-"`` where the method has none)."""
        return "-"

    @property
    def quadrature_points(self) -> Optional[int]:
        return None

    @classmethod
    def from_options(cls, metric: Optional[str] = None, quadrature_points: Optional[int] = None) -> "Method":
        """The method from the loose string-call options (each method reads its own)."""
        if quadrature_points is not None:
            raise InvalidInput(f"quadrature_points={quadrature_points!r} only applies to method 'galerkin'")
        return cls()

    def velocity_unknowns(self, problem: Problem) -> bool:
        """Whether the NLP of ``problem`` holds the nodal velocities as unknowns."""
        return self.has_velocity

    def width(self, problem: Problem) -> int:
        """Unknowns per node: the coordinates, their velocities where those are unknowns, the
        actuated forces."""
        d = int(problem.chain.n_links)
        na = int(np.count_nonzero(np.asarray(problem.chain.actuated, bool)))
        return (2 * d if self.velocity_unknowns(problem) else d) + na

    def estimate_memory(self, problem: Problem, n: int, n_segments: int) -> float:
        """An upper estimate (bytes) of what the NLP and its factorization need. Per segment the
        spectral operators are dense ``n x n``; the Jacobian and the Lagrangian Hessian couple
        every pair of nodes of a segment, so the KKT matrix holds dense blocks of side ``n * w``
        (:meth:`width`), and MUMPS fills them in: 8-byte values and 4-byte indices for the
        Jacobian and Hessian entries (``~2 (n w)^2`` per segment), the factor (``~(n w)^2``), and
        a safety factor of 2."""
        block = (float(n) * self.width(problem)) ** 2
        return 2.0 * float(n_segments) * (3.0 * block * 12.0 + 6.0 * float(n) ** 2 * 8.0) + 1e6

    def check(self, problem: Problem, phases: Optional[Sequence[int]], hull: Sequence[HullBound]) -> None:
        """An InvalidInput when the problem asks for what this method cannot do."""
        if problem.v_bounds is not None and not self.velocity_unknowns(problem):
            if self.has_velocity:
                raise InvalidInput(f"v_bounds need the velocities as unknowns: {self!r} eliminates them "
                                   "(use the default Ode(), velocities='unknowns')")
            raise InvalidInput(f"v_bounds need method 'ode' (the only one with velocity unknowns), not {self.name!r}")
        if problem.path_constraints and not self.supports_path:
            raise InvalidInput(f"method {self.name!r} has no path constraints; {len(problem.path_constraints)} given "
                               "need another method")
        if not self.supports_free_boundary and any(m.any() for m in problem.free_mask().values()):
            free = ", ".join(f"{k}[{i}]" for k, m in problem.free_mask().items() for i in np.flatnonzero(m))
            raise InvalidInput(f"method {self.name!r} needs every boundary value fixed (its discrete Legendre "
                               f"transforms use them); free (nan) entries: {free}")
        if not self.supports_general_cost and not problem.minimum_effort:
            raise InvalidInput(f"method {self.name!r} implements only the minimum-effort cost with a hard goal; "
                               f"effort_weights {problem.effort_weights.tolist()} / time_weight "
                               f"{problem.time_weight} / goal_weights {problem.goal_weights.tolist()} need another method")
        if phases is not None and not self.collocation:
            raise InvalidInput(f"phases (moving segment boundaries) do not apply to method {self.name!r} (uniform steps)")

    def build(self, problem: Problem, n: int, grid: str, segments: Any = None,
              phases: Optional[Sequence[int]] = None, hull: Sequence[HullBound] = (),
              rate_weights: Sequence[float] = ()) -> Any:
        """The Rust NLP (``_core.NlpCore``) of ``problem`` on ``n`` nodes per segment
        (``rate_weights``: the force-rate penalty's, one per actuated joint, or empty)."""
        metric = self.metric if self.metric != "-" else "gauss"
        return _core.NlpCore(nlp_spec(problem, self.name, n, grid, metric, self.quadrature_points, segments,
                                      phases, hull, velocities=self.velocity_unknowns(problem),
                                      rate_weights=rate_weights))


@dataclass(frozen=True)
class Pmoc(Method):
    """The variational pseudo-spectral transcription (docs/theory.md §4) with ``metric`` in
    ``gauss``, ``lobatto``, ``quadrature``."""

    name: ClassVar[str] = "pmoc"
    metric: str = "gauss"  # type: ignore[assignment]

    @classmethod
    def from_options(cls, metric: Optional[str] = None, quadrature_points: Optional[int] = None) -> "Method":
        if quadrature_points is not None:
            raise InvalidInput(f"quadrature_points={quadrature_points!r} only applies to method 'galerkin'")
        return cls("gauss" if metric is None else metric)

    def __post_init__(self) -> None:
        if not isinstance(self.metric, str) or self.metric not in METRICS:
            raise InvalidInput(f"unknown metric {self.metric!r}; valid: {', '.join(METRICS)}")


@dataclass(frozen=True)
class Dae(Method):
    """Collocation of the Euler–Lagrange equations in momentum form, ``D L_v - L_q - u = 0``."""

    name: ClassVar[str] = "dae"


#: The values of ``Ode(velocities=...)``.
ODE_VELOCITIES = ("unknowns", "eliminated")


@dataclass(frozen=True)
class Ode(Method):
    """Collocation of the first-order ODE ``q' = v, v' = a(q, v, u)`` at the nodes.

    ``velocities``: ``"unknowns"`` (the default) keeps the nodal velocities ``V`` as unknowns with
    the kinematic rows ``D Q = V`` (``v_bounds`` are bounds on ``V``); ``"eliminated"`` solves the
    condensed NLP, in which ``V = D_tau Q / h`` (exactly what the kinematic rows impose) and only
    ``q``, ``u`` are unknowns. Both are the same NLP in exact arithmetic (same feasible set, same
    optimum). The condensed one has a third fewer unknowns, half the dynamics rows and a KKT
    matrix MUMPS factors with ~5x less work at 1000+ nodes (3-link 24 x 58: 135 against 288 ms
    per iteration), but Ipopt converges on it in more iterations from cold starts (its rows hold
    ``D_tau^2``, entries ~n^4; on the acrobot search 2-10x the iterations per run, 132 s against
    46 s: docs/performance.md), so it is the choice for large meshes from good starts, not the
    default."""

    name: ClassVar[str] = "ode"
    has_velocity: ClassVar[bool] = True
    velocities: str = "unknowns"

    def __post_init__(self) -> None:
        if self.velocities not in ODE_VELOCITIES:
            raise InvalidInput(f"Ode velocities must be one of {', '.join(ODE_VELOCITIES)}, got {self.velocities!r}")

    def __repr__(self) -> str:
        return "Ode()" if self.velocities == "unknowns" else f"Ode(velocities={self.velocities!r})"

    def velocity_unknowns(self, problem: Problem) -> bool:
        return self.velocities == "unknowns"


#: Most Gauss–Legendre points of galerkin.
MAX_QUADRATURE_POINTS = 10_000


@dataclass(frozen=True)
class Galerkin(Method):
    """De-aliased, exactly variational PMOC with ``points`` Gauss–Legendre points per segment
    (default ``ceil(3n/2)``)."""

    name: ClassVar[str] = "galerkin"
    points: Optional[int] = None

    @classmethod
    def from_options(cls, metric: Optional[str] = None, quadrature_points: Optional[int] = None) -> "Method":
        return cls(quadrature_points)

    def __post_init__(self) -> None:
        p = self.points
        if p is None:
            return
        if isinstance(p, bool) or not isinstance(p, numbers.Integral):
            raise InvalidInput(f"quadrature_points must be an integer, got {p!r}")
        if p > MAX_QUADRATURE_POINTS:
            raise InvalidInput(f"quadrature_points = {p} is more than {MAX_QUADRATURE_POINTS}")
        p = _check_n(p, "quadrature_points") if p >= 4 else int(p)
        if p < 1:
            raise InvalidInput(f"quadrature_points must be >= 1, got {p}")
        object.__setattr__(self, "points", p)

    @property
    def quadrature_points(self) -> Optional[int]:
        return self.points


@dataclass(frozen=True)
class Dmoc(Method):
    """The discrete-mechanics foil (Ober-Blöbaum et al.): ``n`` uniform steps, midpoint discrete
    Lagrangian, one force per step; banded, so its memory is ``n`` steps of ``w^2`` entries."""

    name: ClassVar[str] = "dmoc"
    collocation: ClassVar[bool] = False
    supports_path: ClassVar[bool] = False
    supports_free_boundary: ClassVar[bool] = False
    supports_general_cost: ClassVar[bool] = False

    def estimate_memory(self, problem: Problem, n: int, n_segments: int) -> float:
        return 2.0 * 40.0 * float(n + 1) * float(self.width(problem)) ** 2 * 8.0 + 1e6

    def build(self, problem: Problem, n: int, grid: str, segments: Any = None,
              phases: Optional[Sequence[int]] = None, hull: Sequence[HullBound] = (),
              rate_weights: Sequence[float] = ()) -> Any:
        if any(float(x) != 0.0 for x in rate_weights):
            raise InvalidInput(f"a force-rate penalty (rate_weights={list(rate_weights)!r}) does not apply to method 'dmoc' "
                               "(its forces are constant per step)")
        if segments not in (None, 1):
            raise InvalidInput(f"segments={segments!r} does not apply to method 'dmoc' (n is its number of steps)")
        if hull:
            raise InvalidInput('bounds="everywhere" does not apply to method \'dmoc\' (its forces are constant per step '
                               "and its q linear between the steps: the bounds at the steps hold everywhere already); "
                               'use bounds="nodes"')
        spec = nlp_spec(problem, self.name, n, grid)
        return _core.NlpCore.dmoc(spec)


#: The registry: ``pm.solve(method=NAME)`` builds ``METHODS[NAME]()``.
METHODS: Dict[str, Type[Method]] = {m.name: m for m in (Pmoc, Dae, Ode, Galerkin, Dmoc)}


def as_method(method: Union[str, Method], metric: Optional[str] = None,
              quadrature_points: Optional[int] = None) -> Method:
    """``method`` as a :class:`Method`: an instance as it is, a name through :data:`METHODS` with
    the string conveniences ``metric`` (pmoc only; ignored by the others, as ``pm.solve`` always
    did) and ``quadrature_points`` (galerkin only; an error elsewhere)."""
    if isinstance(method, Method):
        if quadrature_points is not None and not isinstance(method, Galerkin):
            raise InvalidInput(f"quadrature_points={quadrature_points!r} only applies to method 'galerkin'")
        return method
    if not isinstance(method, str) or method not in METHODS:
        raise InvalidInput(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    return METHODS[method].from_options(metric, quadrature_points)
