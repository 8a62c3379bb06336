"""Records: what one refinement round, one route step and one search run leave behind.

Each is a frozen dataclass: the library writes them once (a later fact, such as a round's stop
reason, is a new record by :meth:`Record.with_`) and reads them by attribute. They are also
read-only mappings, because they leave the library as plain data -- the ``refinement_json`` of a
solution file, the ``record`` column of the search's SQLite store, ``--json`` output, and user
code that reads ``sol.refinement[-1]["stop"]`` or ``result.runs[i]["certified"]`` (promised in
``../shared/API.md``). :meth:`Record.to_dict` is that plain data (the one place that says which
keys exist); :meth:`Record.from_dict` reads it back, keeping keys it does not know (files of
other writers) in ``extra``.

Optional facts (``None`` when they did not happen: a round that did not stop has no ``stop``)
are left out of :meth:`~Record.to_dict`, so ``"stop" in round`` means what it did for a dict.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Dict, FrozenSet, Iterator, Optional, Tuple

import numpy as np

from pmoc_rs.errors import InvalidInput

__all__ = ["Record", "Round", "Step", "Run", "json_safe"]


def json_safe(x: Any) -> Any:
    """A JSON-able copy of ``x``: records as their :meth:`~Record.to_dict`, NumPy scalars and
    arrays as Python numbers and lists, non-finite floats as None (JSON has no NaN), mappings
    with string keys, tuples as lists, anything else as its ``str``. The one sanitiser of what
    leaves the library as JSON (certificates, search records, the paper's results)."""
    if isinstance(x, Record):
        x = x.to_dict()
    if x is None or isinstance(x, str):
        return x
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, Mapping):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    return str(x)


@dataclass(frozen=True, eq=False)
class Record(Mapping):
    """Base of the record types: a frozen dataclass that reads as a read-only mapping."""

    #: Keys not among the fields (files of other writers, an older search's records), as read.
    extra: Dict[str, Any] = field(default_factory=dict, repr=False)

    #: Fields left out of :meth:`to_dict` while ``None``.
    _OPTIONAL: ClassVar[FrozenSet[str]] = frozenset()

    def _names(self) -> Tuple[str, ...]:
        return tuple(f.name for f in fields(self) if f.name != "extra")

    def to_dict(self) -> Dict[str, Any]:
        """The record as plain data (JSON-able when its values are): every field, optional ones
        only when set, then ``extra``."""
        out: Dict[str, Any] = {}
        for name in self._names():
            value = getattr(self, name)
            if value is None and name in self._OPTIONAL:
                continue
            out[name] = list(value) if isinstance(value, tuple) else value
        for k, v in self.extra.items():
            out.setdefault(k, v)
        return out

    @classmethod
    def from_dict(cls, data: Any) -> "Record":
        """A record from plain data (:meth:`to_dict`'s output, or a dict an older version wrote):
        known keys become fields (missing ones take their defaults), the rest go to ``extra``."""
        if isinstance(data, Record):
            return data
        if not isinstance(data, Mapping):
            raise InvalidInput(f"a {cls.__name__.lower()} record must be an object, got {type(data).__name__}")
        names = {f.name for f in fields(cls) if f.name != "extra"}
        known = {k: data[k] for k in data if k in names}
        extra = {str(k): data[k] for k in data if k not in names}
        try:
            return cls(**known, extra=extra)
        except TypeError as exc:
            raise InvalidInput(f"a {cls.__name__.lower()} record lacks fields: {exc}") from None

    def with_(self, **changes: Any) -> "Record":
        """A copy with ``changes`` (fields by name)."""
        return dataclasses.replace(self, **changes)

    # Mapping: keys are to_dict's.
    def __getitem__(self, key: str) -> Any:
        if key in self._names():
            value = getattr(self, key)
            if value is None and key in self._OPTIONAL:
                raise KeyError(key)
            return list(value) if isinstance(value, tuple) else value
        return self.extra[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.to_dict())

    def __len__(self) -> int:
        return len(self.to_dict())

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Mapping):
            return self.to_dict() == dict(other.items())
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]

    def __reduce__(self):  # pickles as its type and its plain data (process pools, Dask)
        return (type(self).from_dict, (self.to_dict(),))


def _nan() -> float:
    return math.nan


@dataclass(frozen=True, eq=False)
class Round(Record):
    """One round of ``solve(refine=True)`` (:mod:`pmoc_rs.refine`): the mesh (``n`` nodes per
    segment, ``segments``, ``n_nodes`` in all, ``phases`` when segment ends moved onto switches),
    the switch times found, the round's cost, relative residual and boundary error, Ipopt's
    iterations and status, whether it certified, its seconds; then what refinement made of it:
    ``rejected`` (drifted away from the anchor), ``stop`` (why refinement ended here), ``next``
    (what the next round tries), ``polished`` (``{"cost", "iterations"}`` of the polish step) and
    ``cost_check`` (how ``cost_uncertainty`` was estimated)."""

    round: int = 0
    n: int = 0
    segments: int = 1
    n_nodes: int = 0
    phases: Optional[int] = None
    switches: Tuple[float, ...] = ()
    cost: float = field(default_factory=_nan)
    residual_rel: float = field(default_factory=_nan)
    boundary_error: float = field(default_factory=_nan)
    iterations: int = 0
    status: str = ""
    success: bool = False
    certified: bool = False
    time_s: float = field(default_factory=_nan)
    rejected: bool = False
    stop: Optional[str] = None
    next: Optional[str] = None
    polished: Optional[Dict[str, Any]] = None
    cost_check: Optional[str] = None

    _OPTIONAL: ClassVar[FrozenSet[str]] = frozenset({"stop", "next", "polished", "cost_check"})

    def __post_init__(self) -> None:
        if not isinstance(self.switches, tuple):
            object.__setattr__(self, "switches", tuple(float(x) for x in self.switches))


@dataclass(frozen=True, eq=False)
class Step(Record):
    """One step of a route (:func:`pmoc_rs.route`): the continuation ``parameter`` (a weight, a
    horizon, a bound factor, a design...), the step's cost, tf, residual, whether it certified and
    converged, its nodes, iterations, seconds and Ipopt status; then ``accepted`` (the route went
    on from it), ``needs`` (the limits route: the factor at which the bounds just hold the relaxed
    optimum), ``design`` (the design route: ``"fixed"`` or ``"free"``) and ``stage`` (the route a
    finishing step belongs to, when one route ends in another)."""

    step: int = 0
    parameter: Any = None
    cost: float = field(default_factory=_nan)
    tf: float = field(default_factory=_nan)
    residual: float = field(default_factory=_nan)
    certified: bool = False
    success: bool = False
    n_nodes: int = 0
    iterations: int = 0
    time_s: float = field(default_factory=_nan)
    status: str = ""
    accepted: Optional[bool] = None
    needs: Optional[float] = None
    design: Optional[str] = None
    stage: Optional[str] = None

    _OPTIONAL: ClassVar[FrozenSet[str]] = frozenset({"accepted", "needs", "design", "stage"})


@dataclass(frozen=True, eq=False)
class Run(Record):
    """One run of :func:`pmoc_rs.search`: its start (``index``, ``guess``, ``method``, ``route``),
    how it ended (Ipopt ``status``, or ``"skipped"``, ``"route stopped"`` (a route that ended before
    the true problem), ``"bad input"``, ``"error"``; ``success``, ``certified``, and ``reason`` when
    not), its cost,
    tf, chain lengths, design ``params``, relative ``residual``, replay deviations (over [0, tf/2]
    and restarted), nodes, segments, iterations, seconds and worker; ``continued`` when leftover
    time went to it (``{"s", "from_cost", "from_residual", "gained"}``) and ``from_store`` when it
    was read back from the store rather than run. Non-finite numbers are ``None`` (JSON)."""

    index: int = 0
    guess: str = ""
    method: str = ""
    route: str = "direct"
    status: str = ""
    success: bool = False
    certified: bool = False
    cost: Optional[float] = None
    tf: Optional[float] = None
    lengths: Optional[Tuple[float, ...]] = None
    params: Dict[str, Any] = field(default_factory=dict)
    residual: Optional[float] = None
    replay: Optional[float] = None
    replay_restarted: Optional[float] = None
    n_nodes: Optional[int] = None
    segments: Optional[int] = None
    iterations: Optional[int] = None
    time_s: float = 0.0
    worker: str = ""
    reason: str = ""
    continued: Optional[Dict[str, Any]] = None
    from_store: Optional[bool] = None

    _OPTIONAL: ClassVar[FrozenSet[str]] = frozenset({"continued", "from_store"})

    def __post_init__(self) -> None:
        if self.lengths is not None and not isinstance(self.lengths, tuple):
            object.__setattr__(self, "lengths", tuple(self.lengths))
