"""What to solve: a mechanical system, its boundary conditions and its bounds.

A :class:`Problem` is pure data (validated once, in ``__post_init__``); how it is discretized and
solved is :func:`pmoc_rs.solve`'s business, and what came back is a :class:`pmoc_rs.Solution`.

Notes
-----
Symbols (see ``docs/theory.md``): ``d`` joints, ``q, v`` (d,) joint coordinates and velocities,
``tf`` the final time, ``p`` the design parameters: the lengths of the links listed in
``design`` (0-based link indices); for uniform-rod chains masses and inertias follow them.
The cost is ``J = integral_0^tf sum_a R_a u_a^2 dt + time_weight * tf`` over the actuated joints
(``R_a = 1``, ``time_weight = 0`` by default: minimum effort), plus, for a *soft goal*
(``goal_weights``), ``1/2 sum_i w_i (x_i(tf) - x_i^f)^2`` over ``x = (q, v)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Dict, Optional, Sequence, Tuple

import numpy as np
from pmoc_rs.errors import InvalidInput

__all__ = ["Problem", "Guess", "PathConstraint", "tip_bound", "keep_out"]


def _vector(name: str, value: object, size: int, free_ok: bool = False) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInput(f"{name} must be {size} numbers, got {value!r}") from None
    if arr.shape != (size,):
        raise InvalidInput(f"{name} must have shape ({size},), got {arr.shape}: {value!r}")
    bad = np.isinf(arr) if free_ok else ~np.isfinite(arr)
    if np.any(bad):
        what = "finite or nan (free)" if free_ok else "finite"
        raise InvalidInput(f"{name} must be {what}, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


PATH_KINDS = ("tip", "keep_out")


def _json_number(x: float):
    """A float for JSON: non-finite values as the strings ``"nan"``, ``"inf"``, ``"-inf"``."""
    x = float(x)
    return x if np.isfinite(x) else repr(x)


@dataclass(frozen=True)
class PathConstraint:
    """A path inequality on the end point of a link (``docs/theory.md`` §4, path constraints).

    ``kind = "tip"``: ``lower <= x_k(t) <= upper`` for the tip's coordinate ``axis`` (``"x"`` or
    ``"y"``; ``y`` up, the pivot at the origin), e.g. a floor ``tip_bound(2, "y", lower=-0.5)``.
    ``kind = "keep_out"``: ``|p_k(t) - center| >= radius``, a circular zone the tip stays out of.
    ``link`` is 0-based (as ``Problem.design``); the end point of link ``k`` is where link
    ``k + 1`` is attached (the chain's tip for the last link). Imposed at every node and checked
    between the nodes by :func:`pmoc_rs.verify`. Build them with :func:`tip_bound` and
    :func:`keep_out`.
    """

    kind: str
    link: int
    axis: str = "y"
    lower: float = -np.inf
    upper: float = np.inf
    center: Tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in PATH_KINDS:
            raise InvalidInput(f"path constraint kind {self.kind!r}; valid: {', '.join(PATH_KINDS)}")
        if isinstance(self.link, bool) or not isinstance(self.link, (int, np.integer)) or self.link < 0:
            raise InvalidInput(f"path constraint link must be a non-negative integer (0-based), got {self.link!r}")
        object.__setattr__(self, "link", int(self.link))
        if self.kind == "tip":
            if self.axis not in ("x", "y"):
                raise InvalidInput(f"tip bound axis must be 'x' or 'y', got {self.axis!r}")
            lo, hi = float(self.lower), float(self.upper)
            if np.isnan(lo) or np.isnan(hi) or lo > hi or (np.isinf(lo) and np.isinf(hi)):
                raise InvalidInput(f"tip bound on link {self.link} needs lower <= upper, not both infinite; "
                                   f"got lower={self.lower!r}, upper={self.upper!r}")
            object.__setattr__(self, "lower", lo)
            object.__setattr__(self, "upper", hi)
        else:
            c = tuple(float(x) for x in self.center)
            r = float(self.radius)
            if len(c) != 2 or not all(np.isfinite(c)) or not (np.isfinite(r) and r > 0):
                raise InvalidInput(f"keep-out zone needs a finite center (x, y) and a radius > 0, got "
                                   f"center={self.center!r}, radius={self.radius!r}")
            object.__setattr__(self, "center", c)
            object.__setattr__(self, "radius", r)

    def bounds(self) -> Tuple[float, float]:
        """Bounds of the row :meth:`value` (the NLP's ``cl, cu``)."""
        return (self.lower, self.upper) if self.kind == "tip" else (0.0, np.inf)

    def value(self, xy: np.ndarray) -> np.ndarray:
        """The row at end points ``xy`` (..., 2): the coordinate, or ``|p - c|^2 - r^2``."""
        xy = np.asarray(xy, dtype=float)
        if self.kind == "tip":
            return xy[..., 0 if self.axis == "x" else 1]
        e = xy - np.asarray(self.center)
        return np.sum(e * e, axis=-1) - self.radius ** 2

    def violation(self, xy: np.ndarray) -> np.ndarray:
        """How far (in length units) end points ``xy`` (..., 2) are outside the allowed set."""
        xy = np.asarray(xy, dtype=float)
        if self.kind == "tip":
            h = self.value(xy)
            return np.maximum(np.maximum(self.lower - h, h - self.upper), 0.0)
        dist = np.linalg.norm(xy - np.asarray(self.center), axis=-1)
        return np.maximum(self.radius - dist, 0.0)

    def to_dict(self) -> dict:
        if self.kind == "tip":
            return {"kind": "tip", "link": self.link, "axis": self.axis, "lower": _json_number(self.lower),
                    "upper": _json_number(self.upper)}
        return {"kind": "keep_out", "link": self.link, "center": list(self.center), "radius": self.radius}

    @classmethod
    def from_dict(cls, data: dict) -> "PathConstraint":
        if not isinstance(data, dict) or "kind" not in data or "link" not in data:
            raise InvalidInput(f"a path constraint needs 'kind' and 'link', got {data!r}")
        if data["kind"] == "tip":
            return cls("tip", data["link"], str(data.get("axis", "y")), float(data.get("lower", -np.inf)),
                       float(data.get("upper", np.inf)))
        return cls(str(data["kind"]), data["link"], center=tuple(data.get("center", (np.nan, np.nan))),
                   radius=float(data.get("radius", np.nan)))


def tip_bound(link: int, axis: str = "y", lower: float = -np.inf, upper: float = np.inf) -> PathConstraint:
    """``lower <= (tip of link)[axis] <= upper`` along the whole motion (link 0-based)."""
    return PathConstraint("tip", link, axis, lower, upper)


def keep_out(link: int, center: Sequence[float], radius: float) -> PathConstraint:
    """The tip of ``link`` (0-based) stays at least ``radius`` away from ``center``."""
    return PathConstraint("keep_out", link, center=tuple(center), radius=radius)


@dataclass(frozen=True, eq=False)
class Problem:
    """A point-to-point, minimum-effort optimal control problem for a chain.

    Parameters
    ----------
    name : str
        Short identifier (``"acrobot"``, ...), stored in solution files.
    chain : pmoc_rs.Chain
        The mechanical system; ``chain.actuated`` says which joints carry a control.
    q0, v0, qf, vf : array_like, shape (d,)
        Boundary conditions at ``t = 0`` and ``t = tf``; a ``nan`` entry leaves that coordinate
        free (e.g. a cart's final position, or a free final velocity).
    tf_bounds : (float, float)
        Bounds on the final time; equal bounds fix it.
    design : tuple of int
        Links whose lengths are decision variables (empty for none).
    design_bounds : tuple of (float, float)
        One bound pair per design length.
    design_equalities : tuple of (coefficients, rhs)
        Linear equalities ``coefficients . p = rhs`` on the design lengths (e.g. ``l2 + l3 = 1``).
    q_bounds, u_bounds : optional (lower, upper) arrays of shape (d,)
        Box bounds on the coordinates and on the generalized forces, both over *all* joints
        (``u_bounds`` entries of passive joints are ignored: their force is 0). ``inf`` allowed.
    v_bounds : optional (lower, upper) arrays of shape (d,)
        Box bounds on the joint velocities (method ``ode`` only, whose velocities are unknowns).
    effort_weights : optional array, one weight ``R_a >= 0`` per actuated joint
        (or one per joint, the passive entries ignored). Default: 1 on every actuated joint.
    time_weight : float
        ``>= 0``. The cost is ``J = integral_0^tf sum_a R_a u_a^2 dt + time_weight * tf``.
    path_constraints : tuple of :class:`PathConstraint`
        Inequalities on link end points (:func:`tip_bound`, :func:`keep_out`), at every node;
        the certificate checks them between the nodes.
    goal_weights : optional array of shape (2 d,) (``qf`` entries, then ``vf``) or a number
        ``>= 0``. An entry ``w_i > 0`` makes that final value *soft*: it is no longer a
        constraint, and the cost gains ``w_i/2 (x_i(tf) - x_i^f)^2`` (a terminal penalty, the
        route ``soft-goal`` of :func:`pmoc_rs.homotopy.route`). ``0`` (the default) keeps it hard.

    Conventions: joint 1's angle is measured from the downward vertical at the fixed pivot (0 =
    hanging down), later revolute angles relative to the previous link; see :class:`pmoc_rs.Chain`.
    """

    name: str
    chain: object
    q0: np.ndarray
    v0: np.ndarray
    qf: np.ndarray
    vf: np.ndarray
    tf_bounds: Tuple[float, float] = (1.0, 10.0)
    design: Tuple[int, ...] = ()
    design_bounds: Tuple[Tuple[float, float], ...] = ()
    design_equalities: Tuple[Tuple[Tuple[float, ...], float], ...] = ()
    q_bounds: Optional[Tuple[np.ndarray, np.ndarray]] = None
    u_bounds: Optional[Tuple[np.ndarray, np.ndarray]] = None
    description: str = field(default="", compare=False)
    v_bounds: Optional[Tuple[np.ndarray, np.ndarray]] = None
    effort_weights: Optional[np.ndarray] = None
    time_weight: float = 0.0
    #: The preset this problem was built from (``pm.problems.get``), which keys its ``paper``
    #: guess; ``None`` for problems of one's own, whatever their name.
    preset: Optional[str] = None
    goal_weights: Optional[np.ndarray] = None
    path_constraints: Tuple[PathConstraint, ...] = ()

    def __post_init__(self) -> None:
        try:
            self._validate()
        except (TypeError, IndexError, KeyError, OverflowError, AttributeError) as exc:
            # A field of the wrong kind (a number where a pair belongs, a dict for bounds...).
            raise InvalidInput(f"Problem {self.name!r}: malformed field ({type(exc).__name__}: {exc})") from None

    def _validate(self) -> None:
        from pmoc_rs.chain import Chain

        if not isinstance(self.chain, Chain):
            raise InvalidInput(f"chain must be a pmoc_rs.Chain, got {self.chain!r}")
        if not isinstance(self.name, str):
            raise InvalidInput(f"name must be a string, got {self.name!r}")
        d = int(self.chain.n_links)
        for key in ("q0", "v0", "qf", "vf"):
            object.__setattr__(self, key, _vector(key, getattr(self, key), d, free_ok=True))
        lo, hi = (float(x) for x in self.tf_bounds)
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0.0:
            raise InvalidInput(f"tf_bounds must be finite and positive, got {self.tf_bounds!r}")
        if lo > hi:
            raise InvalidInput(f"tf_bounds are inverted: lower {lo} > upper {hi}")
        object.__setattr__(self, "tf_bounds", (lo, hi))
        design = tuple(int(i) for i in self.design)
        for i in design:
            if not 0 <= i < d:
                raise InvalidInput(f"design link index {i} is out of range for a {d}-link chain")
        if len(set(design)) != len(design):
            raise InvalidInput(f"design link indices repeat: {design}")
        object.__setattr__(self, "design", design)
        if len(self.design_bounds) != len(design):
            raise InvalidInput(
                f"design_bounds needs one (lower, upper) per design length ({len(design)}), "
                f"got {self.design_bounds!r}")
        bounds = tuple((float(a), float(b)) for a, b in self.design_bounds)
        for (a, b), i in zip(bounds, design):
            if not (a > 0.0 and a <= b and np.isfinite(b)):
                raise InvalidInput(f"design_bounds for link {i} must satisfy 0 < lower <= upper < inf, got {(a, b)}")
        object.__setattr__(self, "design_bounds", bounds)
        eqs = []
        for coeffs, rhs in self.design_equalities:
            c = tuple(float(x) for x in coeffs)
            if len(c) != len(design) or not np.all(np.isfinite(c)) or not np.isfinite(float(rhs)):
                raise InvalidInput(f"design equality needs {len(design)} finite coefficients, got {coeffs!r} = {rhs!r}")
            eqs.append((c, float(rhs)))
        object.__setattr__(self, "design_equalities", tuple(eqs))
        for key in ("q_bounds", "u_bounds", "v_bounds"):
            b = getattr(self, key)
            if b is None:
                continue
            lower = np.asarray(b[0], dtype=float)
            upper = np.asarray(b[1], dtype=float)
            if lower.shape != (d,) or upper.shape != (d,) or np.any(np.isnan(lower)) or np.any(np.isnan(upper)):
                raise InvalidInput(f"{key} must be two arrays of shape ({d},) without NaN, got {b!r}")
            if np.any(lower > upper):
                raise InvalidInput(f"{key} are inverted: lower {lower.tolist()} > upper {upper.tolist()}")
            object.__setattr__(self, key, (lower, upper))
        na = int(np.count_nonzero(self.actuated))
        if self.effort_weights is None:
            r = np.ones(na)
        else:
            r = np.asarray(self.effort_weights, dtype=float).reshape(-1)
            if r.shape == (d,) and na != d:
                r = r[self.actuated]
            if r.shape != (na,):
                raise InvalidInput(f"effort_weights needs one weight per actuated joint ({na}) or per joint ({d}), "
                                   f"got {np.asarray(self.effort_weights).tolist()}")
            if not np.all(np.isfinite(r)) or np.any(r < 0):
                raise InvalidInput(f"effort_weights must be finite and >= 0, got {r.tolist()}")
        r.setflags(write=False)
        object.__setattr__(self, "effort_weights", r)
        tw = float(self.time_weight)
        if not (np.isfinite(tw) and tw >= 0):
            raise InvalidInput(f"time_weight must be finite and >= 0, got {self.time_weight!r}")
        object.__setattr__(self, "time_weight", tw)
        if self.goal_weights is None:
            gw = np.zeros(2 * d)
        else:
            gw = np.asarray(self.goal_weights, dtype=float).reshape(-1)
            if gw.size == 1:
                gw = np.full(2 * d, float(gw[0]))
            if gw.shape != (2 * d,):
                raise InvalidInput(f"goal_weights needs 2 d = {2 * d} weights (qf entries, then vf) or one "
                                   f"number, got {np.asarray(self.goal_weights).tolist()}")
            if not np.all(np.isfinite(gw)) or np.any(gw < 0):
                raise InvalidInput(f"goal_weights must be finite and >= 0, got {gw.tolist()}")
            target = np.concatenate([self.qf, self.vf])
            bad = np.flatnonzero((gw > 0) & np.isnan(target))
            if bad.size:
                names = [("qf" if i < d else "vf") + f"[{i % d}]" for i in bad]
                raise InvalidInput(f"goal_weights > 0 on free (nan) final values {', '.join(names)}: "
                                   "a soft goal needs a target")
        gw.setflags(write=False)
        object.__setattr__(self, "goal_weights", gw)
        paths = tuple(c if isinstance(c, PathConstraint) else PathConstraint.from_dict(c) for c in self.path_constraints)
        for c in paths:
            if c.link >= d:
                raise InvalidInput(f"path constraint on link {c.link} (0-based) is out of range for a {d}-link chain")
        object.__setattr__(self, "path_constraints", paths)
        if na == 0 or (not np.any(r > 0)):
            if tw == 0.0 and na > 0:
                raise InvalidInput("the cost is identically 0: give some effort_weights > 0 or a time_weight > 0")

    def bounded_inputs(self) -> Tuple[Tuple[int, int], ...]:
        """``(k, j)`` for every actuated joint ``j`` (the ``k``-th actuated one) with a finite input
        bound (lower or upper)."""
        if self.u_bounds is None:
            return ()
        lo, hi = self.u_bounds
        act = np.flatnonzero(np.asarray(self.chain.actuated, bool))
        return tuple((k, int(j)) for k, j in enumerate(act) if np.isfinite(lo[j]) or np.isfinite(hi[j]))

    def free_mask(self) -> dict:
        """``{"q0", "v0", "qf", "vf"}`` -> bool arrays (d,): True where the coordinate is free."""
        return {k: np.isnan(getattr(self, k)) for k in ("q0", "v0", "qf", "vf")}

    @property
    def minimum_effort(self) -> bool:
        """Whether the cost is the default ``integral |u_act|^2 dt``."""
        return self.time_weight == 0.0 and bool(np.all(self.effort_weights == 1.0)) and not self.soft_goal

    @property
    def soft_goal(self) -> bool:
        """Whether some final value is a penalty rather than a constraint (``goal_weights > 0``)."""
        return bool(np.any(self.goal_weights > 0))

    def to_dict(self) -> dict:
        """Plain JSON-able data that defines the problem (stored in solution files; non-finite
        numbers as the strings ``"nan"``, ``"inf"``, ``"-inf"``). :meth:`from_dict` inverts it."""
        num = _json_number

        def vec(a):
            return None if a is None else [num(x) for x in np.asarray(a, dtype=float).reshape(-1)]

        c = self.chain
        chain = {"lengths": vec(c.lengths), "masses": vec(c.masses), "com": vec(c.com),
                 "inertia": vec(c.inertia), "joint_types": str(c.joint_types),
                 "actuated": [bool(a) for a in c.actuated], "gravity": num(c.gravity),
                 "density": None if c._core.rod_density is None else num(c._core.rod_density)}
        if c.damped:  # only then: an undamped problem keeps the dict (and a search store's key) it had
            chain["damping"] = vec(c.damping)
        return {
            "name": self.name, "description": self.description,
            "chain": chain,
            "q0": vec(self.q0), "v0": vec(self.v0), "qf": vec(self.qf), "vf": vec(self.vf),
            "tf_bounds": vec(self.tf_bounds), "design": [int(i) for i in self.design],
            "design_bounds": [vec(b) for b in self.design_bounds],
            "design_equalities": [[vec(cf), num(r)] for cf, r in self.design_equalities],
            "q_bounds": None if self.q_bounds is None else [vec(b) for b in self.q_bounds],
            "u_bounds": None if self.u_bounds is None else [vec(b) for b in self.u_bounds],
            "v_bounds": None if self.v_bounds is None else [vec(b) for b in self.v_bounds],
            "effort_weights": vec(self.effort_weights), "time_weight": num(self.time_weight),
            "preset": self.preset, "goal_weights": vec(self.goal_weights),
            "path_constraints": [c.to_dict() for c in self.path_constraints],
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Problem":
        """Inverse of :meth:`to_dict` (ValueError naming the key on malformed data)."""
        from pmoc_rs.chain import Chain

        def arr(x):
            return None if x is None else np.array([float(v) for v in x], dtype=float)

        try:
            ch = data["chain"]
            fields = {"lengths": arr(ch["lengths"]), "masses": arr(ch["masses"]), "com": arr(ch["com"]),
                      "inertia": arr(ch["inertia"]), "joint_types": ch["joint_types"],
                      "actuated": ch["actuated"], "gravity": float(ch["gravity"]), "density": ch.get("density"),
                      "damping": arr(ch.get("damping"))}
            chain = Chain.from_dict(fields)
            return cls(name=str(data["name"]), chain=chain, q0=arr(data["q0"]), v0=arr(data["v0"]),
                       qf=arr(data["qf"]), vf=arr(data["vf"]), tf_bounds=tuple(arr(data["tf_bounds"])),
                       design=tuple(int(i) for i in data.get("design", ())),
                       design_bounds=tuple(tuple(arr(b)) for b in data.get("design_bounds", ())),
                       design_equalities=tuple((tuple(arr(cf)), float(r)) for cf, r in data.get("design_equalities", ())),
                       q_bounds=None if data.get("q_bounds") is None else tuple(arr(b) for b in data["q_bounds"]),
                       u_bounds=None if data.get("u_bounds") is None else tuple(arr(b) for b in data["u_bounds"]),
                       v_bounds=None if data.get("v_bounds") is None else tuple(arr(b) for b in data["v_bounds"]),
                       description=str(data.get("description", "")),
                       effort_weights=arr(data.get("effort_weights")), time_weight=float(data.get("time_weight", 0.0)),
                       preset=data.get("preset"), goal_weights=arr(data.get("goal_weights")),
                       path_constraints=tuple(PathConstraint.from_dict(c) for c in data.get("path_constraints") or ()))
        except KeyError as exc:
            raise InvalidInput(f"problem data lacks the key {exc.args[0]!r}") from None
        except (TypeError, AttributeError) as exc:
            raise InvalidInput(f"problem data is malformed: {exc}") from None

    @property
    def n_links(self) -> int:
        return int(self.chain.n_links)

    @property
    def free_tf(self) -> bool:
        return self.tf_bounds[0] < self.tf_bounds[1]

    @property
    def actuated(self) -> np.ndarray:
        return np.asarray(self.chain.actuated, dtype=bool)

    def design_values(self) -> np.ndarray:
        """The chain's current lengths of the design links (a starting point for ``p``)."""
        return np.asarray(self.chain.lengths, dtype=float)[list(self.design)]


@dataclass(frozen=True)
class Guess:
    """An initial guess in physical time, independent of any grid.

    ``q(t)`` and ``u(t)`` map an array of times of shape (m,) to arrays of shape (m, d)
    (``u`` holds generalized forces at every joint; passive entries are ignored); ``v(t)``, if
    given, is used for the velocity unknowns of ``ode``, otherwise the derivative of the
    interpolated ``q`` is used.

    ``nodes`` (set by :meth:`pmoc_rs.Solution.as_guess`): the solution's node values ``t, q, v,
    u``. A block of unknowns sampled at exactly those times takes them as they are: an
    interpolant can give only one value at a segment junction, where ``u`` jumps.
    """

    tf: float
    params: np.ndarray
    q: Callable[[np.ndarray], np.ndarray]
    u: Callable[[np.ndarray], np.ndarray]
    v: Optional[Callable[[np.ndarray], np.ndarray]] = None
    source: str = ""
    nodes: Optional[Dict[str, np.ndarray]] = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        tf = float(self.tf)
        if not np.isfinite(tf) or tf <= 0:
            raise InvalidInput(f"guess tf must be finite and positive, got {self.tf!r}")
        object.__setattr__(self, "tf", tf)
        p = np.asarray(self.params, dtype=float).reshape(-1)
        if not np.all(np.isfinite(p)):
            raise InvalidInput(f"guess params must be finite, got {p.tolist()}")
        object.__setattr__(self, "params", p)
