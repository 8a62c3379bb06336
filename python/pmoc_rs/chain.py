"""Planar serial chains of rigid links: the mechanical model of every problem.

Notes
-----
Conventions (the library's reading of the paper; see ``docs/problems.md``):

- ``q`` are joint coordinates. A revolute joint ``"R"`` contributes an angle: ``theta_1`` is link
  1's absolute angle from the downward vertical at the fixed pivot, later angles are relative, and
  link ``i``'s absolute angle is ``phi_i = theta_1 + ... + theta_i`` (revolute joints only).
- A prismatic joint ``"P"`` contributes a displacement along the slide direction
  ``a(phi) = (cos phi, sin phi)`` of the previous frame: the horizontal ``x`` axis for the base
  joint. Its link is a *carriage* that does not rotate relative to the previous frame (the base
  carriage does not rotate at all); ``"PR"`` is the cart-pole, ``"PRR"`` a cart carrying a double
  pendulum whose angles are measured from the downward vertical. A carriage may have length 0.
- Link ``i`` points along ``e(phi_i) = (sin phi_i, -cos phi_i)`` from its joint; its centre of
  mass lies ``com_i`` along it; ``inertia_i`` is about the centre of mass; gravity ``g`` along -y.
- ``L = T - V``, ``T = sum_i m_i |c_i'|^2 / 2 + I_i phi_i'^2 / 2``, ``V = sum_i m_i g y(c_i)``.
- Uniform rods (:meth:`Chain.uniform_rods`): ``m_i = density l_i``, ``com_i = l_i / 2``,
  ``I_i = m_i l_i^2 / 12``; these follow the lengths (also in design derivatives).
- Viscous joint damping ``b_i >= 0`` (``damping``, default none): joint ``i`` feels the
  generalized force ``-b_i q_i'`` beside the control, so the equations of motion are
  ``d/dt L_v - L_q = u - B v`` with ``B = diag(b)`` (``docs/theory.md`` §4, "Damping"). It is not
  part of ``L``: :meth:`Chain.lagrangian`, :meth:`Chain.energy` and the derivatives of ``L`` do not
  see it; :meth:`Chain.forward_dynamics` and every transcription do.

Shapes: every method takes one state (arrays of shape ``(n,)``) or ``N`` states (``(N, n)``)
and answers with the matching leading shape. Derivative variables per state are
``y = (q, v, p)``, ``p`` the lengths of the ``design`` links (0-based link indices).

References: M. W. Spong, "The swing up control problem for the Acrobot", IEEE Control Systems
15(1), 1995 (the two-link equations used in the tests); R. Tedrake, Underactuated Robotics, ch. 3.
"""

from __future__ import annotations

from typing import Any, Dict, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmoc_rs.errors import InvalidInput
from pmoc_rs import _core

__all__ = ["Chain"]

Array = NDArray[np.float64]


def _actuated_mask(actuated: Any, n: int) -> list:
    """A bool mask from ``None`` (all actuated), a sequence of bools, or of 0-based joint indices."""
    if actuated is None:
        return [True] * n
    if isinstance(actuated, (str, bytes)):
        raise InvalidInput(f"actuated = {actuated!r} must be a sequence of bools or of joint indices")
    arr = np.asarray(actuated)
    if arr.ndim != 1:
        raise InvalidInput(f"actuated = {actuated!r} must be one-dimensional")
    if arr.size == 0:
        return [False] * n
    if arr.dtype == np.bool_:
        return [bool(a) for a in arr]
    if np.issubdtype(arr.dtype, np.integer):
        mask = [False] * n
        for i in arr.tolist():
            if not 0 <= i < n:
                raise InvalidInput(f"actuated joint index {i} is out of range for {n} links")
            if mask[i]:
                raise InvalidInput(f"actuated joint index {i} is listed twice")
            mask[i] = True
        return mask
    raise InvalidInput(f"actuated = {actuated!r} must be a sequence of bools or of 0-based joint indices")


def _short(x: Any) -> str:
    """``repr(x)`` cut to 80 characters (a 300-digit integer stays readable in a message)."""
    r = repr(x)
    return r if len(r) <= 80 else r[:77] + "..."


def _scalar(x: Any, name: str) -> float:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise InvalidInput(f"{name} = {x!r} must be a number")
    return float(x)


def _with_damping(core: Any, damping: Optional[ArrayLike]) -> Any:
    """``core`` with viscous joint damping (``None``: unchanged, i.e. undamped)."""
    if damping is None:
        return core
    return core.with_damping(_vector(damping, "damping"))


def _vector(x: ArrayLike, name: str) -> list:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as e:
        raise InvalidInput(f"{name} = {x!r} is not a sequence of numbers") from e
    if arr.ndim != 1:
        raise InvalidInput(f"{name} = {x!r} must be one-dimensional")
    return arr.tolist()


class Chain:
    """A planar serial chain of rigid links (revolute ``R`` or prismatic ``P`` joints).

    Parameters
    ----------
    lengths, masses, com, inertia : sequences of float, one per link
        Link lengths (revolute: > 0, prismatic carriage: >= 0), masses (> 0), centre-of-mass
        offsets along the links from their joints, inertias about the centres of mass (>= 0).
    joint_types : str, optional
        One letter per link, ``"R"`` or ``"P"`` (default all ``"R"``).
    actuated : sequence of bool, or sequence of int, optional
        Which joints carry a generalized force: a mask of ``n`` bools, or 0-based joint indices
        (``[]`` = none). Default: all joints actuated.
    gravity : float
        Gravitational acceleration along ``-y`` (default 1, the paper's scaling).
    damping : sequence of float, optional
        Viscous joint damping ``b_i`` (finite, ``>= 0``, one per joint): the generalized force
        ``-b_i q_i'`` acts at joint ``i`` beside the control. Default: none (all zero).

    Bad input raises ``ValueError`` naming the field and value. The object is immutable and
    picklable; :meth:`to_dict` gives the fields stored in a solution file.
    """

    __slots__ = ("_core",)

    def __init__(
        self,
        lengths: ArrayLike,
        masses: ArrayLike,
        com: ArrayLike,
        inertia: ArrayLike,
        joint_types: Optional[str] = None,
        actuated: Any = None,
        gravity: float = 1.0,
        damping: Optional[ArrayLike] = None,
    ) -> None:
        lengths_l = _vector(lengths, "lengths")
        n = len(lengths_l)
        if joint_types is None:
            joint_types = "R" * n
        if not isinstance(joint_types, str):
            joint_types = "".join(str(j) for j in np.asarray(joint_types).ravel().tolist())
        core = _core.ChainCore.general(
            lengths_l,
            _vector(masses, "masses"),
            _vector(com, "com"),
            _vector(inertia, "inertia"),
            joint_types,
            _actuated_mask(actuated, n),
            _scalar(gravity, "gravity"),
        )
        object.__setattr__(self, "_core", _with_damping(core, damping))

    @classmethod
    def uniform_rods(
        cls,
        lengths: ArrayLike,
        actuated: Any = None,
        density: float = 1.0,
        gravity: float = 1.0,
        damping: Optional[ArrayLike] = None,
    ) -> "Chain":
        """The paper's chain of uniform slender rods, all joints revolute (docs/problems.md):
        ``m_i = density l_i``, ``com_i = l_i / 2``, ``I_i = m_i l_i^2 / 12``, following the lengths.
        ``actuated`` and ``damping`` as in :class:`Chain` (default: all actuated, undamped)."""
        lengths_l = _vector(lengths, "lengths")
        core = _core.ChainCore.uniform_rods(
            lengths_l, _actuated_mask(actuated, len(lengths_l)), _scalar(density, "density"), _scalar(gravity, "gravity")
        )
        return cls._wrap(_with_damping(core, damping))

    @classmethod
    def _wrap(cls, core: Any) -> "Chain":
        obj = cls.__new__(cls)
        object.__setattr__(obj, "_core", core)
        return obj

    @classmethod
    def from_dict(cls, fields: Dict[str, Any]) -> "Chain":
        """Inverse of :meth:`to_dict`. With ``density`` given (not None) a uniform-rod chain is
        rebuilt; otherwise a general chain with the stored masses, com and inertia. ``damping``
        is optional (missing or None: undamped)."""
        density = fields.get("density")
        damping = fields.get("damping")
        actuated = np.asarray(fields["actuated"], dtype=bool)
        if density is not None and not (isinstance(density, np.ndarray) and density.ndim == 0 and np.isnan(density)):
            return cls.uniform_rods(fields["lengths"], actuated, float(density), float(fields["gravity"]), damping)
        jt = fields.get("joint_types")
        if jt is not None and not isinstance(jt, str):
            jt = "".join(str(j) for j in np.asarray(jt).ravel().tolist())
        return cls(
            fields["lengths"], fields["masses"], fields["com"], fields["inertia"], jt, actuated, float(fields["gravity"]),
            damping,
        )

    def to_dict(self) -> Dict[str, Any]:
        """The fields of a solution file (docs/problems.md): ``lengths, masses, com, inertia`` (n,),
        ``gravity`` (), ``joint_types`` (n,) of ``"R"``/``"P"``, ``actuated`` (n,) bool,
        ``damping`` (n,); plus ``density`` (float for uniform rods, else None)."""
        return {
            "lengths": self.lengths,
            "masses": self.masses,
            "com": self.com,
            "inertia": self.inertia,
            "gravity": self.gravity,
            "joint_types": np.array(list(self.joint_types)),
            "actuated": self.actuated,
            "damping": self.damping,
            "density": self._core.rod_density,
        }

    def __reduce__(self) -> Tuple[Any, Tuple[Dict[str, Any]]]:
        return (Chain.from_dict, (self.to_dict(),))

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("Chain is immutable; use with_lengths or build a new Chain")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Chain):
            return NotImplemented
        a, b = self.to_dict(), other.to_dict()
        return all(np.array_equal(a[k], b[k]) if k != "density" else a[k] == b[k] for k in a)

    def __hash__(self) -> int:
        return hash((tuple(self.lengths), tuple(self.masses), self.joint_types, tuple(self.actuated), self.gravity))

    def __repr__(self) -> str:
        d = self._core.rod_density
        damping = f", damping={self.damping.tolist()}" if self.damped else ""
        if d is not None:
            return (
                f"Chain.uniform_rods(lengths={self.lengths.tolist()}, actuated={self.actuated.tolist()}, "
                f"density={d}, gravity={self.gravity}{damping})"
            )
        return (
            f"Chain(lengths={self.lengths.tolist()}, masses={self.masses.tolist()}, com={self.com.tolist()}, "
            f"inertia={self.inertia.tolist()}, joint_types={self.joint_types!r}, "
            f"actuated={self.actuated.tolist()}, gravity={self.gravity}{damping})"
        )

    # --- properties -------------------------------------------------------------------------
    @property
    def n_links(self) -> int:
        """Number of links (= joints = coordinates)."""
        return int(self._core.n_links)

    @property
    def lengths(self) -> Array:
        return np.array(self._core.lengths)

    @property
    def masses(self) -> Array:
        """Masses as used (following the lengths for uniform rods)."""
        return np.array(self._core.masses)

    @property
    def com(self) -> Array:
        """Centre-of-mass offsets along the links, as used."""
        return np.array(self._core.com)

    @property
    def inertia(self) -> Array:
        """Inertias about the centres of mass, as used."""
        return np.array(self._core.inertia)

    @property
    def joint_types(self) -> str:
        """One letter per joint, ``"R"`` or ``"P"``."""
        return str(self._core.joint_types)

    @property
    def actuated(self) -> NDArray[np.bool_]:
        """Bool mask of the actuated joints."""
        return np.array(self._core.actuated, dtype=bool)

    @property
    def gravity(self) -> float:
        return float(self._core.gravity)

    @property
    def density(self) -> Optional[float]:
        """Rod density for a uniform-rod chain, else None."""
        d = self._core.rod_density
        return None if d is None else float(d)

    @property
    def damping(self) -> Array:
        """Viscous joint damping ``b`` (n,): the force ``-b_i q_i'`` at joint ``i`` (zeros: undamped)."""
        return np.array(self._core.damping, dtype=float)

    @property
    def damped(self) -> bool:
        """Whether some joint has nonzero damping."""
        return bool(np.any(self.damping != 0.0))

    def with_damping(self, damping: Optional[ArrayLike]) -> "Chain":
        """The same chain with other joint damping (``None``: undamped); ValueError naming a bad value."""
        b = [0.0] * self.n_links if damping is None else _vector(damping, "damping")
        return Chain._wrap(self._core.with_damping(b))

    def with_lengths(self, lengths: ArrayLike) -> "Chain":
        """The same chain with other lengths (masses, com and inertias follow for uniform rods;
        the damping is kept)."""
        return Chain._wrap(self._core.with_lengths(_vector(lengths, "lengths")))

    # --- shapes -----------------------------------------------------------------------------
    def _states(self, x: ArrayLike, name: str, width: Optional[int] = None) -> Tuple[Array, bool]:
        """``(flat contiguous array, single)``; ``x`` of shape ``(width,)`` or ``(N, width)``."""
        width = self.n_links if width is None else width
        try:
            arr = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError, OverflowError) as e:  # OverflowError: an int beyond float64
            raise InvalidInput(f"{name} is not an array of float64 numbers: {_short(x)}") from e
        if arr.ndim == 1 and arr.shape[0] == width:
            return np.ascontiguousarray(arr), True
        if arr.ndim == 2 and arr.shape[1] == width:
            return np.ascontiguousarray(arr).ravel(), False
        raise InvalidInput(f"{name} has shape {arr.shape}, expected ({width},) or (N, {width})")

    def _pair(self, q: ArrayLike, v: ArrayLike) -> Tuple[Array, Array, bool]:
        qf, single = self._states(q, "q")
        vf, single_v = self._states(v, "v")
        if single != single_v or qf.size != vf.size:
            raise InvalidInput(f"v has shape {np.shape(v)}, expected the shape of q {np.shape(q)}")
        return qf, vf, single

    def _design(self, design: Sequence[int], p: Optional[ArrayLike]) -> Tuple[list, Optional[list]]:
        links = [int(i) for i in np.asarray(design, dtype=np.int64).ravel()] if len(design) else []
        if any(i < 0 for i in links):
            raise InvalidInput(f"design = {list(design)!r} must hold 0-based link indices")
        pl = None if p is None else _vector(p, "p")
        return links, pl

    # --- mechanics --------------------------------------------------------------------------
    def lagrangian(self, q: ArrayLike, v: ArrayLike) -> Union[float, Array]:
        """``L = T - V`` at one state (a float) or ``N`` states (shape ``(N,)``)."""
        qf, vf, single = self._pair(q, v)
        out = self._core.lagrangian(qf, vf)
        return float(out[0]) if single else out

    def energy(self, q: ArrayLike, v: ArrayLike) -> Union[float, Array]:
        """Total energy ``E = T + V``."""
        qf, vf, single = self._pair(q, v)
        out = self._core.energy(qf, vf)
        return float(out[0]) if single else out

    def momentum(self, q: ArrayLike, v: ArrayLike) -> Array:
        """Generalized momentum ``p = dL/dv``, shape ``(n,)`` or ``(N, n)``."""
        qf, vf, single = self._pair(q, v)
        out = self._core.momentum(qf, vf)
        return out if single else out.reshape(-1, self.n_links)

    def mass_matrix(self, q: ArrayLike) -> Array:
        """``M(q) = d^2L/dv^2``, shape ``(n, n)`` or ``(N, n, n)``; symmetric positive definite."""
        qf, single = self._states(q, "q")
        n = self.n_links
        out = self._core.mass_matrix(qf)
        return out.reshape(n, n) if single else out.reshape(-1, n, n)

    def forward_dynamics(self, q: ArrayLike, v: ArrayLike, u: ArrayLike) -> Array:
        """Accelerations ``q'' = M(q)^{-1} (u - B v + Lq - Lvq v)`` (Lagrange–d'Alembert with
        generalized forces ``u`` at every joint, used as given, and the chain's damping ``B``). A singular mass matrix raises
        :class:`pmoc_rs.ConvergenceError`."""
        qf, vf, single = self._pair(q, v)
        uf, single_u = self._states(u, "u")
        if single_u != single or uf.size != qf.size:
            raise InvalidInput(f"u has shape {np.shape(u)}, expected the shape of q {np.shape(q)}")
        out = self._core.forward_dynamics(qf, vf, uf)
        return out if single else out.reshape(-1, self.n_links)

    def derivatives(
        self, q: ArrayLike, v: ArrayLike, design: Sequence[int] = (), p: Optional[ArrayLike] = None
    ) -> Dict[str, Union[float, Array]]:
        """Exact first and second derivatives of ``L`` (automatic differentiation).

        Keys: ``L``; ``Lq, Lv`` (n), ``Lp`` (n_p); ``Lqq`` (n, n), ``Lqv`` (n, n) with
        ``Lqv[a, b] = d^2L / dq_a dv_b``, ``Lvv`` (n, n) = the mass matrix, ``Lqp, Lvp`` (n, n_p),
        ``Lpp`` (n_p, n_p); with a leading ``N`` for batched states. ``design`` lists the 0-based
        links whose lengths are the parameters ``p`` (default: the chain's lengths there).
        """
        qf, vf, single = self._pair(q, v)
        links, pl = self._design(design, p)
        raw = self._core.derivatives(qf, vf, links, pl)
        n, n_p = self.n_links, len(links)
        shapes = {
            "L": (), "Lq": (n,), "Lv": (n,), "Lp": (n_p,), "Lqq": (n, n), "Lqv": (n, n),
            "Lvv": (n, n), "Lqp": (n, n_p), "Lvp": (n, n_p), "Lpp": (n_p, n_p),
        }  # fmt: skip
        out: Dict[str, Union[float, Array]] = {}
        for k, shape in shapes.items():
            a = raw[k]
            if single:
                out[k] = float(a[0]) if shape == () else a.reshape(shape)
            else:
                out[k] = a.reshape((qf.size // n,) + shape)
        return out

    def second_order(
        self, q: ArrayLike, v: ArrayLike, design: Sequence[int] = (), p: Optional[ArrayLike] = None
    ) -> Tuple[Union[float, Array], Array, Array]:
        """``(L, grad, hess)`` over ``y = (q, v, p)``: shapes ``(), (n_y,), (n_y, n_y)`` (leading
        ``N`` when batched), ``n_y = 2 n + n_p``."""
        qf, vf, single = self._pair(q, v)
        links, pl = self._design(design, p)
        ny = 2 * self.n_links + len(links)
        lag, g, h = self._core.second_order(qf, vf, links, pl)
        if single:
            return float(lag[0]), g, h.reshape(ny, ny)
        return lag, g.reshape(-1, ny), h.reshape(-1, ny, ny)

    def third_contracted(
        self, q: ArrayLike, v: ArrayLike, w: ArrayLike, design: Sequence[int] = (), p: Optional[ArrayLike] = None
    ) -> Array:
        """For each state and direction ``w`` (``n_y = 2 n + n_p`` entries over ``y = (q, v, p)``):
        the Hessian of ``y -> grad L(y) . w``, i.e. ``H[a, b] = sum_c d^3L/dy_a dy_b dy_c w_c``;
        shape ``(n_y, n_y)`` or ``(N, n_y, n_y)``."""
        qf, vf, single = self._pair(q, v)
        links, pl = self._design(design, p)
        ny = 2 * self.n_links + len(links)
        wf, single_w = self._states(w, "w", ny)
        if single_w != single or wf.size != ny * (qf.size // self.n_links):
            raise InvalidInput(f"w has shape {np.shape(w)}, expected ({ny},) or (N, {ny}) matching q")
        h = self._core.third_contracted(qf, vf, wf, links, pl)
        return h.reshape(ny, ny) if single else h.reshape(-1, ny, ny)
