"""What came back from a solve: node values, the polynomial trajectory they define, and a file format.

A :class:`Solution` stores the trajectory by its values at the node times ``t``; the polynomial
through them is rebuilt by barycentric interpolation from the times alone (no grid kind needed),
which is also how any reader of the ``.npz`` file (``docs/format.md``, "The solution file") can
rebuild it.

Notes
-----
Interpolation: on one polynomial, ``tau = 2 t / tf - 1`` maps the node times to ``[-1, 1]``; with
barycentric weights ``w_i`` of those nodes,
``p(tau) = sum_i (w_i / (tau - tau_i)) p_i / sum_i (w_i / (tau - tau_i))`` (second, "true"
barycentric form; Berrut & Trefethen, SIAM Review 46 (2004) 501-517), evaluated by
``pmoc_rs._core.interpolation_matrix``. Segmented (hp) solutions carry ``segment_bounds``
``(K+1,)`` and ``K`` segments of ``len(t) / K`` consecutive nodes each; each segment is
interpolated on its own interval, and a time on a junction uses the segment to its right (the
last one at ``tf``).
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Union

import numpy as np

from pmoc_rs.piecewise import PiecewisePolynomial
from pmoc_rs.errors import InvalidInput
from pmoc_rs.problem import Guess
from pmoc_rs.records import Round, json_safe

__all__ = ["Solution", "load", "REQUIRED_KEYS"]

#: The keys every solution file has (``docs/format.md``); :func:`load` requires them.
REQUIRED_KEYS = ("t", "q", "v", "u", "tf", "lengths", "masses", "com", "inertia", "gravity",
                 "joint_types", "actuated", "problem", "method", "grid", "metric", "status",
                 "success", "cost", "iterations")

_TIMING_KEYS = ("total_s", "setup_s", "ipopt_s", "callbacks_s")
_MULT_PREFIX = "multipliers__"
#: Largest solution file read (bytes).
MAX_FILE_BYTES = 4 << 30
# Relative tolerance on t outside [0, tf] that is still accepted (rounding of t = tf (tau+1)/2).
_T_SLACK = 1e-13


@dataclass(frozen=True)
class Solution:
    """The result of :func:`pmoc_rs.solve` (or of :func:`load`).

    Attributes
    ----------
    problem : pmoc_rs.Problem or None
        The problem that was solved: boundary values, bounds, cost weights, path constraints
        (``pmoc_rs.verify`` judges the solution by it). Give a name (a ``str``) instead for a
        trajectory whose problem is not known (a file written before ``problem_json``): then
        ``problem`` is None and ``name`` holds the name.
    name : str
        The problem's name (``problem.name``).
    method, grid, metric : str
        How it was solved (``grid`` and ``metric`` as passed to ``solve``).
    n : int
        Nodes per polynomial (per segment for hp solutions).
    t : ndarray (N,)
        Node times in ``[0, tf]``, ascending (segment by segment for hp solutions).
    q, v, u : ndarray (N, d)
        Coordinates, velocities and generalized forces at every joint (0 on passive joints).
    tf : float
    params : dict[str, float]
        Design lengths by 1-based name (``"l2"``, ``"l3"``); empty when there are none.
    chain : pmoc_rs.Chain
        The chain as solved (design lengths applied).
    cost : float
        The problem's cost ``integral sum_a R_a u_a^2 dt + time_weight * tf`` (default
        ``integral |u_act|^2 dt``), as the solver computed it.
    iterations : int
    status : str
    success : bool
    timings : dict[str, float]
        ``"total_s"``, ``"setup_s"``, ``"ipopt_s"``, ``"callbacks_s"`` (wall-clock seconds).
    multipliers : dict[str, ndarray]
        Constraint multipliers by constraint group (solver dependent).
    guess : str
        The guess spec that started the solve.
    segment_bounds : ndarray (K+1,) or None
        Segment end times ``0 = b_0 < ... < b_K = tf`` of an hp solution.
    history : list of dict
        Per-iteration solver records (e.g. ``{"iter", "obj", "inf_pr", "inf_du"}``).
    certified : bool or None
        Whether :func:`pmoc_rs.verify` passed (set by ``solve(refine=True)``; ``None`` otherwise).
    refinement : list of pmoc_rs.records.Round
        The rounds of ``solve(refine=True)`` (frozen records that also read as mappings).
    cost_uncertainty : float or None
        The estimated discretization error of ``cost`` (absolute; ``pmoc_rs.refine``, "How
        accurate the cost is"), set by ``solve(refine=True)`` on a certified result; ``None``
        when not estimated.
    arcs : list of pmoc_rs.switching.Arc
        The switching structure (computed on access): where each box bound is active.
    """

    problem: Any
    method: str
    grid: str
    metric: str
    n: int
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    tf: float
    params: Dict[str, float]
    chain: Any
    cost: float
    iterations: int
    status: str
    success: bool
    timings: Dict[str, float]
    multipliers: Dict[str, np.ndarray] = field(default_factory=dict)
    guess: str = ""
    segment_bounds: Optional[np.ndarray] = None
    history: List[Dict[str, Any]] = field(default_factory=list)
    #: Whether the certificate passed (``None``: never checked); set by ``solve(refine=True)``.
    certified: Optional[bool] = None
    #: The refinement rounds of ``solve(refine=True)`` (:class:`pmoc_rs.records.Round`): resolution,
    #: cost, residual, time each.
    refinement: List[Round] = field(default_factory=list)
    #: The estimated discretization error of ``cost`` (absolute), or None (not estimated).
    cost_uncertainty: Optional[float] = None
    #: The certificate (without the replay) that ``solve(refine=True)`` computed for this very
    #: solution, so that callers need not compute it again (``pmoc_rs.search``, the routes);
    #: None otherwise. Not stored in files (``pm.verify`` recomputes it from a file).
    certificate: Any = field(default=None, repr=False, compare=False)
    #: The problem's name; set from ``problem`` (a Problem or a name), given only with ``problem=None``.
    name: str = ""

    @property
    def arcs(self) -> List[Any]:
        """Where each box bound is active and the switch times (:func:`pmoc_rs.switching.arcs`)."""
        from pmoc_rs.switching import arcs

        return arcs(self)

    @property
    def total_iterations(self) -> int:
        """Ipopt iterations of every refinement round (``solve(refine=True)``), else of the one solve."""
        return int(sum(r.iterations for r in self.refinement)) if self.refinement else int(self.iterations)

    @property
    def problem_data(self) -> Optional[Dict[str, Any]]:
        """The problem as a plain dict (:meth:`pmoc_rs.Problem.to_dict`, what files store as
        ``problem_json``), or None when the problem is not known."""
        return None if self.problem is None else self.problem.to_dict()

    def __post_init__(self) -> None:
        from pmoc_rs.problem import Problem

        if isinstance(self.problem, str):
            object.__setattr__(self, "name", self.problem)
            object.__setattr__(self, "problem", None)
        elif isinstance(self.problem, Problem):
            object.__setattr__(self, "name", self.problem.name)
        elif self.problem is not None:
            raise InvalidInput(f"problem must be a pmoc_rs.Problem or a name, got {type(self.problem).__name__}")
        if not isinstance(self.name, str):
            raise InvalidInput(f"name must be a string, got {self.name!r}")
        object.__setattr__(self, "refinement", [Round.from_dict(r) for r in self.refinement])
        object.__setattr__(self, "t", np.asarray(self.t, dtype=float))
        if self.t.ndim != 1 or self.t.size < 1:
            raise InvalidInput(f"t must be a non-empty 1-d array, got shape {self.t.shape}")
        n_t = self.t.size
        for key in ("q", "v", "u"):
            arr = np.asarray(getattr(self, key), dtype=float)
            if arr.ndim != 2 or arr.shape[0] != n_t:
                raise InvalidInput(f"{key} must have shape ({n_t}, d), got {arr.shape}")
            object.__setattr__(self, key, arr)
        if not (self.q.shape == self.v.shape == self.u.shape):
            raise InvalidInput(f"q, v, u shapes differ: {self.q.shape}, {self.v.shape}, {self.u.shape}")
        object.__setattr__(self, "tf", float(self.tf))
        if not (math.isfinite(self.tf) and self.tf > 0):
            raise InvalidInput(f"tf must be finite and positive, got {self.tf!r}")
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "cost", float(self.cost))
        object.__setattr__(self, "iterations", int(self.iterations))
        object.__setattr__(self, "success", bool(self.success))
        object.__setattr__(self, "params", {str(k): float(x) for k, x in self.params.items()})
        if self.cost_uncertainty is not None:
            cu = float(self.cost_uncertainty)
            if not (cu >= 0.0):
                raise InvalidInput(f"cost_uncertainty must be >= 0 (or None), got {self.cost_uncertainty!r}")
            object.__setattr__(self, "cost_uncertainty", cu)
        if self.segment_bounds is not None:
            b = np.asarray(self.segment_bounds, dtype=float)
            if b.ndim != 1 or b.size < 2 or np.any(np.diff(b) <= 0):
                raise InvalidInput(f"segment_bounds must be ascending with >= 2 entries, got {b.tolist()}")
            if n_t % (b.size - 1) != 0:
                raise InvalidInput(f"{n_t} node times do not split into {b.size - 1} equal segments")
            object.__setattr__(self, "segment_bounds", b)

    # ----------------------------------------------------------------------------------------
    # Interpolation
    # ----------------------------------------------------------------------------------------
    @property
    def n_links(self) -> int:
        return int(self.q.shape[1])

    def _segments(self):
        """``[(a, b, node_slice)]``: the interval and the node rows of each polynomial piece."""
        if self.segment_bounds is None:
            return [(0.0, self.tf, slice(0, self.t.size))]
        b = self.segment_bounds
        k = b.size - 1
        m = self.t.size // k
        return [(float(b[i]), float(b[i + 1]), slice(i * m, (i + 1) * m)) for i in range(k)]

    @property
    def breaks(self) -> np.ndarray:
        """The pieces' interval ends: ``[0, tf]``, or the segment bounds."""
        return np.array([0.0, self.tf]) if self.segment_bounds is None else np.asarray(self.segment_bounds, float)

    @property
    def fractions(self) -> Optional[List[float]]:
        """The segment bounds as fractions of ``tf``, the ends exactly 0 and 1 (None for one
        polynomial): the mesh a solve on the same segments takes (``segments=``)."""
        if self.segment_bounds is None:
            return None
        f = [float(x) for x in np.asarray(self.segment_bounds) / self.tf]
        f[0], f[-1] = 0.0, 1.0
        return f

    def piecewise(self, name: str) -> "PiecewisePolynomial":
        """The node values ``name`` (``"q"``, ``"v"`` or ``"u"``) as their piecewise polynomial
        (:class:`pmoc_rs.piecewise.PiecewisePolynomial`)."""
        if name not in ("q", "v", "u"):
            raise InvalidInput(f"piecewise: name must be 'q', 'v' or 'u', got {name!r}")
        return PiecewisePolynomial.from_nodes(self.t, getattr(self, name), self.breaks)

    def _eval(self, values: np.ndarray, t) -> np.ndarray:
        arr = np.asarray(t, dtype=float)
        x = arr.reshape(-1)
        slack = _T_SLACK * self.tf
        bad = ~((x >= -slack) & (x <= self.tf + slack))  # also catches NaN
        if np.any(bad):
            raise InvalidInput(f"t = {x[bad][0]!r} is outside [0, tf] = [0, {self.tf!r}]")
        x = np.clip(x, 0.0, self.tf)
        out = PiecewisePolynomial.from_nodes(self.t, values, self.breaks)(x)
        return out.reshape(arr.shape + (values.shape[1],))

    def q_at(self, t) -> np.ndarray:
        """Coordinates at time(s) ``t``: scalar -> (d,), array (m,) -> (m, d). ValueError off ``[0, tf]``."""
        return self._eval(self.q, t)

    def v_at(self, t) -> np.ndarray:
        """Velocities (interpolant of the node values ``v``) at time(s) ``t``; shapes as :meth:`q_at`."""
        return self._eval(self.v, t)

    def u_at(self, t) -> np.ndarray:
        """Generalized forces (interpolant of the node values ``u``) at time(s) ``t``; shapes as :meth:`q_at`."""
        return self._eval(self.u, t)

    # ----------------------------------------------------------------------------------------
    # Conversions
    # ----------------------------------------------------------------------------------------
    def as_guess(self) -> Guess:
        """This trajectory as a grid-free :class:`Guess` (interpolants; ``params`` in stored order;
        the node values too, which a solve on the same mesh takes as they are)."""
        return Guess(tf=self.tf, params=np.array(list(self.params.values()), dtype=float),
                     q=self.q_at, u=self.u_at, v=self.v_at,
                     source=f"solution of {self.name} ({self.method}, n={self.n}, {self.grid})",
                     nodes={"t": np.asarray(self.t, float), "q": np.asarray(self.q, float),
                            "v": np.asarray(self.v, float), "u": np.asarray(self.u, float)})

    def to_dict(self) -> Dict[str, Any]:
        """A JSON-able summary (``pmoc solve --json``); non-finite numbers become ``None``."""
        timings = self.timings
        return json_safe({
            "problem": self.name,
            "method": self.method,
            "n": self.n,
            "grid": self.grid,
            "metric": self.metric,
            "guess": self.guess,
            "status": self.status,
            "success": self.success,
            "iterations": self.iterations,
            "cost": self.cost,
            "tf": self.tf,
            "params": self.params,
            "wall_s": timings.get("total_s"),
            "eval_s": timings.get("callbacks_s"),
            "n_links": self.n_links,
            "n_nodes": int(self.t.size),
            "segments": None if self.segment_bounds is None else int(self.segment_bounds.size - 1),
            "timings": timings,
            "certified": self.certified,
            "cost_uncertainty": self.cost_uncertainty,
            "arcs": [a.to_dict() for a in self.arcs],
            "refinement": list(self.refinement),
        })

    # ----------------------------------------------------------------------------------------
    # File format
    # ----------------------------------------------------------------------------------------
    def save(self, path: Union[str, "os.PathLike[str]"]) -> None:
        """Write the ``.npz`` of ``docs/format.md`` to exactly ``path`` (no suffix is added).

        Extra keys beyond the required ones: ``damping``, ``n``, ``params_names``, ``params_values``, ``guess``,
        ``timings_json``, ``history_json``, ``refinement_json``, ``certified``, ``cost_uncertainty``, ``problem_json``
        (the whole problem), ``multipliers__NAME`` per multiplier group and, for hp solutions,
        ``segment_bounds``. The format: ``docs/format.md``. ``path`` may be a binary file object.
        """
        chain = self.chain
        types = chain.joint_types
        types = types if isinstance(types, str) else "".join(types)
        data: Dict[str, np.ndarray] = {
            "t": self.t, "q": self.q, "v": self.v, "u": self.u,
            "tf": np.array(self.tf, dtype=float),
            "lengths": np.asarray(chain.lengths, dtype=float),
            "masses": np.asarray(chain.masses, dtype=float),
            "com": np.asarray(chain.com, dtype=float),
            "inertia": np.asarray(chain.inertia, dtype=float),
            "gravity": np.array(float(chain.gravity)),
            "joint_types": np.array(list(types), dtype=str),
            "actuated": np.asarray(chain.actuated, dtype=bool),
            "damping": np.asarray(chain.damping, dtype=float),
            "problem": np.array(self.name, dtype=str),
            "method": np.array(self.method, dtype=str),
            "grid": np.array(self.grid, dtype=str),
            "metric": np.array(self.metric, dtype=str),
            "status": np.array(self.status, dtype=str),
            "success": np.array(bool(self.success)),
            "cost": np.array(self.cost, dtype=float),
            "iterations": np.array(self.iterations, dtype=np.int64),
            "n": np.array(self.n, dtype=np.int64),
            "params_names": np.array(list(self.params), dtype=str).reshape(-1),
            "params_values": np.array(list(self.params.values()), dtype=float).reshape(-1),
            "guess": np.array(self.guess, dtype=str),
            "timings_json": np.array(json.dumps(self.timings), dtype=str),
            "history_json": np.array(json.dumps(self.history), dtype=str),
            "refinement_json": np.array(json.dumps([r.to_dict() for r in self.refinement]), dtype=str),
            "certified": np.array("" if self.certified is None else str(bool(self.certified)), dtype=str),
        }
        if self.cost_uncertainty is not None:
            data["cost_uncertainty"] = np.array(float(self.cost_uncertainty), dtype=float)
        if self.problem is not None:
            data["problem_json"] = np.array(json.dumps(self.problem.to_dict()), dtype=str)
        for name, value in self.multipliers.items():
            data[_MULT_PREFIX + name] = np.asarray(value)
        if self.segment_bounds is not None:
            data["segment_bounds"] = self.segment_bounds
        if hasattr(path, "write"):  # a binary file object (e.g. io.BytesIO)
            np.savez(path, **data)
            return
        with open(os.fspath(path), "wb") as fh:
            np.savez(fh, **data)

    def to_bytes(self) -> bytes:
        """The ``.npz`` file as bytes (what :meth:`save` writes; :func:`load` reads it back)."""
        buf = io.BytesIO()
        self.save(buf)
        return buf.getvalue()


def _str(x: np.ndarray) -> str:
    return str(x[()])


def _read_npz(data: bytes, path: str) -> Dict[str, np.ndarray]:
    """Every array of an ``.npz`` held in ``data``; ValueError naming what is wrong otherwise."""
    if len(data) == 0:
        raise InvalidInput(f"solution file {path!r} is empty")
    if data[:6] == b"\x93NUMPY":
        raise InvalidInput(f"{path!r} is a single .npy array, not a solution .npz")
    if data[:4] != b"PK\x03\x04":
        raise InvalidInput(f"{path!r} is not a solution .npz: it is not a zip archive "
                           f"(first bytes {data[:8]!r}, expected b'PK\\x03\\x04')")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            bad = zf.testzip()
    except zipfile.BadZipFile as exc:
        raise InvalidInput(f"solution file {path!r} is truncated or damaged ({len(data)} bytes): {exc}") from None
    except (EOFError, zlib.error, OSError, NotImplementedError, RuntimeError) as exc:
        raise InvalidInput(f"solution file {path!r} is truncated or damaged: {type(exc).__name__}: {exc}") from None
    if bad is not None:
        raise InvalidInput(f"solution file {path!r} is damaged: member {bad!r} fails its CRC check")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except zipfile.BadZipFile as exc:
        raise InvalidInput(f"solution file {path!r} is truncated or damaged ({len(data)} bytes): {exc}") from None
    except (EOFError, zlib.error, OSError, NotImplementedError, RuntimeError) as exc:
        raise InvalidInput(f"solution file {path!r} is truncated or damaged: {type(exc).__name__}: {exc}") from None
    except MemoryError:
        raise InvalidInput(f"solution file {path!r} declares arrays too large to load: not a solution file") from None
    except ValueError as exc:
        if "pickle" in str(exc):
            raise InvalidInput(f"solution file {path!r} holds object (pickled) arrays; a solution file has "
                               "only numbers and strings, and pickled data is never loaded") from None
        raise InvalidInput(f"solution file {path!r} is damaged: {exc}") from None


def _flag(a: Any, key: str) -> bool:
    """A stored boolean: a bool array, or 0/1 (older writers); anything else ("no", 2.5) is damage."""
    x = np.asarray(a)
    if x.shape != ():
        raise InvalidInput(f"{key} must be a single value, got shape {x.shape}")
    if x.dtype == bool:
        return bool(x)
    if x.dtype.kind in "iuf" and float(x) in (0.0, 1.0):
        return bool(float(x))
    raise InvalidInput(f"{key} must be a boolean, got {x.item()!r}"[:200])


def load(path: Union[str, "os.PathLike[str]", bytes]) -> Solution:
    """Read a solution ``.npz`` (``docs/format.md`` format) back into a :class:`Solution`.

    The chain is rebuilt from the stored fields with ``pm.Chain(lengths, masses, com, inertia,
    joint_types=..., actuated=..., gravity=..., damping=...)`` (no ``damping`` key: undamped). Arrays come back bitwise equal. Files from
    other writers need only the required keys (:data:`REQUIRED_KEYS`); ``n`` then defaults to the
    number of nodes per segment and ``params`` to empty.

    Raises
    ------
    ValueError
        If the file is not a readable ``.npz`` or lacks required keys (named in the message).
    """
    if isinstance(path, (bytes, bytearray, memoryview)):
        data, path = bytes(path), "<bytes>"
    elif not isinstance(path, (str, os.PathLike)):
        raise InvalidInput(f"a solution file is a path or bytes, got {type(path).__name__} {path!r}")
    else:
        path = os.fspath(path)
        if os.path.exists(path) and not os.path.isfile(path):
            raise InvalidInput(f"{path!r} is not a regular file")
        try:
            if os.path.getsize(path) > MAX_FILE_BYTES:
                raise InvalidInput(f"solution file {path!r} has {os.path.getsize(path)} bytes, more than "
                                   f"{MAX_FILE_BYTES} (not a solution file)")
            with open(path, "rb") as fh:
                data = fh.read()
        except OSError as exc:
            raise InvalidInput(f"cannot read solution file {path!r}: {exc.strerror or exc}") from None
    f = _read_npz(data, path)
    try:
        return _from_arrays(f, path)
    except ValueError as exc:
        message = str(exc)
        if path in message:
            raise
        raise InvalidInput(f"solution file {path!r} is not a valid solution: {message}") from None
    except (TypeError, IndexError, KeyError, AttributeError, json.JSONDecodeError) as exc:
        raise InvalidInput(f"solution file {path!r} is not a valid solution: {type(exc).__name__}: {exc}") from None
    except RecursionError:  # a JSON field nested deeper than Python's recursion limit
        raise InvalidInput(f"solution file {path!r} is not a valid solution: a JSON field is nested too deeply") from None


def _from_arrays(f: Dict[str, np.ndarray], path: str) -> Solution:
    from pmoc_rs.chain import Chain

    missing = [k for k in REQUIRED_KEYS if k not in f]
    if missing:
        raise InvalidInput(f"solution file {path!r} lacks the keys {', '.join(missing)}")
    chain = Chain([float(x) for x in f["lengths"]], [float(x) for x in f["masses"]],
                     [float(x) for x in f["com"]], [float(x) for x in f["inertia"]],
                     joint_types="".join(str(c) for c in f["joint_types"]),
                     actuated=[bool(a) for a in f["actuated"]], gravity=float(f["gravity"]),
                     damping=[float(x) for x in f["damping"]] if "damping" in f else None)
    segment_bounds = f.get("segment_bounds")
    if "n" in f:
        n = int(f["n"])
    else:
        k = 1 if segment_bounds is None else segment_bounds.size - 1
        n = f["t"].size // k
    params: Dict[str, float] = {}
    if "params_names" in f:
        params = {str(k): float(x) for k, x in zip(f["params_names"], f["params_values"])}
    timings = json.loads(_str(f["timings_json"])) if "timings_json" in f else {}
    history = json.loads(_str(f["history_json"])) if "history_json" in f else []
    multipliers = {k[len(_MULT_PREFIX):]: v for k, v in f.items() if k.startswith(_MULT_PREFIX)}
    refinement = json.loads(_str(f["refinement_json"])) if "refinement_json" in f else []
    if not isinstance(refinement, list):
        raise InvalidInput(f"refinement_json is not a list of rounds, got {type(refinement).__name__}")
    problem_data = json.loads(_str(f["problem_json"])) if "problem_json" in f else None
    if problem_data is not None and not isinstance(problem_data, dict):
        raise InvalidInput("problem_json is not an object")
    problem: Any = _str(f["problem"])  # a name only: a file written before problem_json
    if problem_data is not None:
        # The stored problem is what verify, tracking and the switching structure read: a file
        # whose problem does not parse is refused here, naming the key (not a KeyError later).
        from pmoc_rs.problem import Problem

        try:
            problem = Problem.from_dict(problem_data)
        except ValueError as exc:
            raise InvalidInput(f"problem_json: {exc}") from None

    cert_text = _str(f["certified"]) if "certified" in f else ""
    certified = None if cert_text == "" else cert_text == "True"
    cost_uncertainty = float(f["cost_uncertainty"]) if "cost_uncertainty" in f else None
    return Solution(problem=problem, method=_str(f["method"]), grid=_str(f["grid"]),
                    metric=_str(f["metric"]), n=n, t=f["t"], q=f["q"], v=f["v"], u=f["u"],
                    tf=float(f["tf"]), params=params, chain=chain, cost=float(f["cost"]),
                    iterations=int(f["iterations"]), status=_str(f["status"]),
                    success=_flag(f["success"], "success"), timings=timings, multipliers=multipliers,
                    guess=_str(f["guess"]) if "guess" in f else "", segment_bounds=segment_bounds,
                    history=history, certified=certified, refinement=refinement,
                    cost_uncertainty=cost_uncertainty)
