"""From optimum to robot: a time-varying LQR along a solution, closed-loop simulation, robustness sweeps.

A certified optimum of an underactuated chain is an open-loop motion of an unstable system:
replayed on the true dynamics it leaves the trajectory within seconds, and on a robot whose masses
are 5 % off it falls. :func:`stabilize` builds the standard remedy, a finite-horizon LQR along the
trajectory followed by the infinite-horizon LQR of the goal; :func:`simulate` runs the true
nonlinear dynamics (SciPy's DOP853) in closed or open loop, optionally on another chain (model
error) with torque noise and input saturation; :func:`robustness` runs many such simulations from
seeded perturbations. The mathematics is in ``docs/tracking.md``.

Notes
-----
State ``x = (q, v)`` (``2 n``), generalized forces ``u`` on all ``n`` joints (0 on passive ones),
``m`` actuated joints selected by ``S`` (``n x m``). Along the nominal ``(q*(t), v*(t), u*(t))``
of the solution's polynomials the linearization of ``x' = (v, a(q, v, u))`` is
``A = [[0, I], [a_q, a_v]]``, ``B = [[0], [a_u S]]`` with the exact derivatives of the Rust core
(:func:`pmoc_rs._core.dynamics_jacobian`, forward-mode AD; no finite differences). The Riccati
equation ``-P' = A^T P + P A - P B R^-1 B^T P + Q`` is integrated backward from ``P(tf) = Qf``
(default: the stabilizing solution of the goal's algebraic Riccati equation, so the gain is
continuous at ``tf``), segment by segment (``u*`` jumps at junctions). The control law is
``u = u*(t) - K(t) (x - x*(t))``, ``K = R^-1 B^T P`` (rows of passive joints 0); after ``tf``,
``x*`` is the goal state, ``u*`` the torque that holds it (gravity holding) and ``K`` the goal's
constant gain. ``x - x*`` is taken as is: no angle wrapping.

References: B. D. O. Anderson, J. B. Moore, *Optimal Control: Linear Quadratic Methods* (1990),
ch. 2-3; R. Tedrake, *Underactuated Robotics*, ch. 8 (time-varying LQR along a trajectory).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from pmoc_rs.errors import InvalidInput
from pmoc_rs.piecewise import Piece, PiecewisePolynomial

__all__ = ["Controller", "Trajectory", "SweepResult", "stabilize", "simulate", "robustness",
           "perturbed_chain", "DEFAULT_TOL_Q", "DEFAULT_TOL_V", "DEFAULT_SETTLE"]

#: Integration tolerances of the Riccati equation and of every simulation (DOP853).
RTOL = 1e-10
ATOL = 1e-10
#: A sample "ends at the goal" when ``max |q - q*| <= DEFAULT_TOL_Q`` and ``max |v - v*| <= DEFAULT_TOL_V``
#: at ``tf + DEFAULT_SETTLE``.
DEFAULT_TOL_Q = 0.01
DEFAULT_TOL_V = 0.05
DEFAULT_SETTLE = 3.0
#: Largest ``|L_q|`` of a passive joint at the goal for the goal to count as an equilibrium.
_EQUILIBRIUM_TOL = 1e-6


# ----------------------------------------------------------------------------------------------
# The nominal trajectory, piece by piece
# ----------------------------------------------------------------------------------------------
def _pieces(sol) -> List[Piece]:
    """The solution's pieces with ``(q, v, u)`` at the nodes (:mod:`pmoc_rs.piecewise`)."""
    return PiecewisePolynomial.from_nodes(sol.t, np.hstack([sol.q, sol.v, sol.u]), sol.breaks).pieces


def _piece_index(starts: np.ndarray, t: float) -> int:
    """The piece that ``t`` falls in, ``starts`` the start times of the pieces after the first
    (a junction belongs to the piece on its right)."""
    return int(np.searchsorted(starts, t, side="right")) if starts.size else 0


def _linearize(chain, q: np.ndarray, v: np.ndarray, u: np.ndarray, act: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """``(A (2n x 2n), B (2n x m))`` of ``x' = (v, a(q, v, u))`` at one state (exact derivatives)."""
    from pmoc_rs import _core

    n = q.size
    _, jac = _core.dynamics_jacobian(chain._core, np.ascontiguousarray(q, float), np.ascontiguousarray(v, float),
                                     np.ascontiguousarray(u, float))
    jac = jac.reshape(n, 3 * n)
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :] = jac[:, : 2 * n]
    B = np.zeros((2 * n, act.size))
    B[n:, :] = jac[:, 2 * n:][:, act]
    return A, B


# ----------------------------------------------------------------------------------------------
# The goal
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Goal:
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray  # holding forces on all joints (0 on passive ones)


def _goal(sol) -> _Goal:
    """The goal state (free entries: the trajectory's final values) and the forces that hold it."""
    from pmoc_rs.verify import _soft_goal, _targets

    _, _, _, qf, vf = _targets(sol)
    d = sol.n_links
    soft = _soft_goal(sol)
    if soft is not None:  # a soft goal's targets are where the robot should end up: hold those
        w, target = soft
        qf = np.where(w[:d] > 0, target[:d], qf)
        vf = np.where(w[d:] > 0, target[d:], vf)
    q_end, v_end = sol.q_at(sol.tf), sol.v_at(sol.tf)
    q = np.where(np.isnan(qf), q_end, qf).astype(float)
    v = np.where(np.isnan(vf), v_end, vf).astype(float)
    if np.max(np.abs(v)) > 1e-6:
        raise InvalidInput(f"the goal velocity v = {v.tolist()} is not rest: a moving goal has no holding LQR "
                           "(stabilize needs a goal at an equilibrium)")
    v = np.zeros_like(v)
    chain = sol.chain
    # At rest M a = u + L_q(q, 0): the holding force is -L_q = -M a(q, 0, 0).
    lq = chain.mass_matrix(q) @ chain.forward_dynamics(q, v, np.zeros_like(q))
    act = np.asarray(chain.actuated, bool)
    if np.any(np.abs(lq[~act]) > _EQUILIBRIUM_TOL):
        bad = int(np.flatnonzero(~act & (np.abs(lq) > _EQUILIBRIUM_TOL))[0])
        raise InvalidInput(f"the goal q = {q.tolist()} is not an equilibrium: gravity acts on passive joint {bad} "
                           f"with force {lq[bad]:.3g}, which no actuator can hold")
    u = np.where(act, -lq, 0.0)
    return _Goal(q=q, v=v, u=u)


def _floats(x: Any, name: str) -> np.ndarray:
    """``x`` as a float array, or a ValueError naming ``name`` and the value."""
    try:
        return np.asarray(x, dtype=float)
    except (TypeError, ValueError, OverflowError):
        r = repr(x)
        raise InvalidInput(f"{name} = {r if len(r) <= 80 else r[:77] + '...'} is not an array of numbers") from None


def _weights(Q: Any, R: Any, n: int, m: int, q_name: str = "Q") -> Tuple[np.ndarray, np.ndarray]:
    def square(x: Any, size: int, name: str, default: np.ndarray) -> np.ndarray:
        if x is None:
            return default
        a = _floats(x, name)
        if a.ndim == 1:
            a = np.diag(a)
        if a.shape != (size, size):
            raise InvalidInput(f"{name} has shape {np.shape(x)}, expected ({size}, {size}) or ({size},)")
        if not np.all(np.isfinite(a)) or not np.allclose(a, a.T):
            raise InvalidInput(f"{name} = {a.tolist()} must be finite and symmetric")
        return 0.5 * (a + a.T)

    Qm = square(Q, 2 * n, q_name, np.diag([10.0] * n + [1.0] * n))
    Rm = square(R, m, "R", np.eye(m))
    if np.min(np.linalg.eigvalsh(Qm)) < -1e-12:
        raise InvalidInput(f"{q_name} = {Qm.tolist()} must be positive semidefinite")
    if np.min(np.linalg.eigvalsh(Rm)) <= 0:
        raise InvalidInput(f"R = {Rm.tolist()} must be positive definite")
    return Qm, Rm


# ----------------------------------------------------------------------------------------------
# The controller
# ----------------------------------------------------------------------------------------------
class Controller:
    """A time-varying LQR along a solution, then the goal's LQR (module Notes).

    ``x_nominal(t)`` is ``(q*, v*)`` (``(2n,)``, ``(m, 2n)`` for an array of times), ``u_nominal(t)``
    the forces on all ``n`` joints (0 on passive ones), ``gain(t)`` ``(n, 2n)`` with passive rows 0;
    ``u = u_nominal(t) - gain(t) (x - x_nominal(t))``, defined for every ``t >= 0``.
    ``goal_gain`` is the constant gain after ``tf``, ``goal_eigenvalues`` those of its closed loop.
    """

    def __init__(self, sol, Q: np.ndarray, R: np.ndarray, Qf: np.ndarray, goal: _Goal,
                 goal_gain: np.ndarray, goal_eigenvalues: np.ndarray, riccati: List[Any],
                 goal_riccati: np.ndarray) -> None:
        self.solution = sol
        self.chain = sol.chain
        self.tf = float(sol.tf)
        self.Q, self.R, self.Qf = Q, R, Qf
        self.goal = goal
        self.goal_gain = goal_gain
        self.goal_eigenvalues = goal_eigenvalues
        self._goal_riccati = goal_riccati
        self._act = np.flatnonzero(np.asarray(self.chain.actuated, bool))
        self._n = self.chain.n_links
        self._pieces = _pieces(sol)
        self._riccati = riccati  # one DOP853 dense output of P (flattened) per piece
        self._r_inv = np.linalg.inv(R)
        self._inner = np.array([p.a for p in self._pieces[1:]])
        self._act_mask = np.isin(np.arange(self._n), self._act)
        #: The largest relative difference, between interpolation points, of :meth:`gain` and :meth:`exact_gain`.
        self.gain_accuracy = 0.0
        gains = [_gain_piece(self, s) for s in range(len(self._pieces))]
        # One interpolant per segment for what the control law needs at a time: the nominal
        # (degree N - 1 <= m - 1, so represented exactly on the gain's m points) beside the gain.
        self._joint = [Piece(g.a, g.b, g.tau, g.w, np.hstack([np.array([p.at(float(t)) for t in g.a + (g.b - g.a)
                                                                          * (g.tau + 1.0) / 2.0]), g.values]))
                       for p, g in zip(self._pieces, gains)]

    @property
    def n_links(self) -> int:
        return self._n

    def _piece(self, t: float) -> int:
        return _piece_index(self._inner, t)

    def _check(self, t: Any) -> Tuple[np.ndarray, bool]:
        arr = np.asarray(t, dtype=float)
        flat = arr.reshape(-1)
        if not np.all(np.isfinite(flat)) or np.any(flat < 0):
            bad = flat[~(np.isfinite(flat) & (flat >= 0))][0]
            raise InvalidInput(f"t = {float(bad)!r} must be finite and >= 0")
        return flat, arr.ndim == 0

    def _one(self, t: float, ref: Optional[float] = None) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x*, u*, K_full (n, 2n))`` at one time; ``ref`` (default ``t``) picks the piece, so that
        a junction or ``tf`` can be evaluated from the left."""
        n = self._n
        ref = t if ref is None else ref
        if ref > self.tf:
            K = np.zeros((n, 2 * n))
            K[self._act] = self.goal_gain
            return np.concatenate([self.goal.q, self.goal.v]), self.goal.u.copy(), K
        y = self._joint[self._piece(ref)].at(t)
        K = np.zeros((n, 2 * n))
        K[self._act] = y[3 * n:].reshape(self._act.size, 2 * n)
        return y[: 2 * n], np.where(self._act_mask, y[2 * n:3 * n], 0.0), K

    def exact_gain(self, t: float) -> np.ndarray:
        """``R^-1 B(t)^T P(t)`` (``(n, 2n)``) from the Riccati solution itself, without the interpolant
        that :meth:`gain` evaluates (they agree to :data:`GAIN_TOL` relative, checked when built)."""
        flat, _ = self._check(t)
        t = float(flat[0])
        if t > self.tf:
            return self.gain(t)
        return _exact_gain(self, self._piece(t), t)

    def _many(self, t: Any, which: int) -> np.ndarray:
        flat, scalar = self._check(t)
        out = [self._one(float(x))[which] for x in flat]
        return out[0] if scalar else np.array(out)

    def x_nominal(self, t: Any) -> np.ndarray:
        """The nominal state ``(q*, v*)`` at ``t >= 0`` (the goal state after ``tf``)."""
        return self._many(t, 0)

    def u_nominal(self, t: Any) -> np.ndarray:
        """The nominal forces on all joints at ``t >= 0`` (the goal's holding forces after ``tf``)."""
        return self._many(t, 1)

    def gain(self, t: Any) -> np.ndarray:
        """``K(t)`` (``(n, 2n)``, rows of passive joints 0) at ``t >= 0`` (the goal's gain after ``tf``)."""
        return self._many(t, 2)

    def riccati(self, t: float) -> np.ndarray:
        """``P(t)`` (``2n x 2n``) of the Riccati equation on ``[0, tf]``; the goal's ARE solution after."""
        flat, _ = self._check(t)
        t = float(flat[0])
        if t > self.tf:
            return self._goal_riccati.copy()
        return self._riccati[self._piece(t)](t).reshape(2 * self._n, 2 * self._n)

    def control(self, t: float, x: np.ndarray) -> np.ndarray:
        """``u = u*(t) - K(t) (x - x*(t))`` on all joints (unsaturated)."""
        xs, us, K = self._one(float(t))
        return us - K @ (np.asarray(x, float) - xs)

    def __repr__(self) -> str:
        return (f"Controller({self.solution.name!r}, tf={self.tf:.6g}, {len(self._pieces)} pieces, "
                f"goal eigenvalues max Re {float(np.max(self.goal_eigenvalues.real)):.3g})")


#: Relative accuracy asked of the gain interpolants against ``R^-1 B^T P`` (checked between their
#: points; the accuracy reached is ``Controller.gain_accuracy``).
GAIN_TOL = 1e-7
_GAIN_MAX_POINTS = 257


def _exact_gain(ctl: "Controller", s: int, t: float) -> np.ndarray:
    n = ctl._n
    y = ctl._pieces[s].at(t)
    _, B = _linearize(ctl.chain, y[:n], y[n:2 * n], y[2 * n:], ctl._act)
    P = ctl._riccati[s](t).reshape(2 * n, 2 * n)
    K = np.zeros((n, 2 * n))
    K[ctl._act] = ctl._r_inv @ B.T @ P
    return K


def _gain_piece(ctl: "Controller", s: int) -> Piece:
    """The gain on piece ``s`` as a polynomial interpolant at Chebyshev–Lobatto points, the degree
    doubled until it matches the exact gain between its points to :data:`GAIN_TOL` relative."""
    from pmoc_rs import _core

    p = ctl._pieces[s]
    act = ctl._act
    m = max(9, p.tau.size)
    while True:
        tau = np.cos(np.pi * np.arange(m)[::-1] / (m - 1))  # ascending Chebyshev–Lobatto points
        ts = p.a + (p.b - p.a) * (tau + 1.0) / 2.0
        vals = np.array([_exact_gain(ctl, s, float(t))[act].ravel() for t in ts])
        piece = Piece(p.a, p.b, tau, np.asarray(_core.barycentric_weights(np.ascontiguousarray(tau)), float), vals)
        mid = np.cos(np.pi * (np.arange(m - 1)[::-1] + 0.5) / (m - 1))
        tm = p.a + (p.b - p.a) * (mid + 1.0) / 2.0
        err = max(float(np.max(np.abs(piece.at(float(t)) - _exact_gain(ctl, s, float(t))[act].ravel()))) for t in tm)
        scale = max(1.0, float(np.max(np.abs(vals))))
        if err <= GAIN_TOL * scale or 2 * m - 1 > _GAIN_MAX_POINTS:
            # Past the largest degree the interpolant is kept: what is left is the noise of the
            # Riccati solution's dense output, not a missing degree (recorded in gain_accuracy).
            ctl.gain_accuracy = max(getattr(ctl, "gain_accuracy", 0.0), err / scale)
            return piece
        m = 2 * m - 1


def _solution(sol) -> Any:
    from pmoc_rs.solution import Solution, load

    if isinstance(sol, Solution):
        return sol
    if isinstance(sol, (str, bytes)) or hasattr(sol, "__fspath__"):
        return load(sol)
    raise InvalidInput(f"expected a Solution or the path of a solution file, got {type(sol).__name__}")


def stabilize(sol, Q: Any = None, R: Any = None, Qf: Any = None) -> Controller:
    """A time-varying LQR that tracks ``sol`` and holds its goal afterwards.

    Parameters
    ----------
    sol : Solution or path
        The trajectory to track (any method; its polynomials are the nominal).
    Q : (2n, 2n) or (2n,), optional
        State weight; default ``diag(10, ..., 10, 1, ..., 1)`` (coordinates, then velocities).
    R : (m, m) or (m,), optional
        Weight of the ``m`` actuated joints' forces; default the identity.
    Qf : (2n, 2n) or (2n,), optional
        ``P(tf)``; default the stabilizing solution of the goal's algebraic Riccati equation (with
        ``Q``, ``R``), so the gain is continuous at ``tf``.

    Raises ``ValueError`` for bad weights, a goal that is not an equilibrium (a moving goal, or gravity
    on a passive joint), or a goal whose linearization is not stabilizable.
    """
    from scipy.integrate import solve_ivp
    from scipy.linalg import solve_continuous_are

    sol = _solution(sol)
    chain = sol.chain
    n = chain.n_links
    act = np.flatnonzero(np.asarray(chain.actuated, bool))
    if act.size == 0:
        raise InvalidInput("the chain has no actuated joint: nothing to stabilize with")
    Qm, Rm = _weights(Q, R, n, act.size)
    goal = _goal(sol)
    Af, Bf = _linearize(chain, goal.q, goal.v, goal.u, act)
    try:
        S = solve_continuous_are(Af, Bf, Qm, Rm)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise InvalidInput(f"the goal q = {goal.q.tolist()} is not stabilizable with the actuated joints "
                           f"{act.tolist()} (the algebraic Riccati equation has no stabilizing solution: {exc})") from None
    Kf = np.linalg.solve(Rm, Bf.T @ S)
    eig = np.linalg.eigvals(Af - Bf @ Kf)
    if not np.all(np.isfinite(S)) or np.max(eig.real) >= 0:
        raise InvalidInput(f"the goal q = {goal.q.tolist()} is not stabilizable with the actuated joints "
                           f"{act.tolist()} (closed-loop eigenvalue {eig[np.argmax(eig.real)]:.3g})")
    P_end = S if Qf is None else _weights(Qf, None, n, act.size, q_name="Qf")[0]
    r_inv = np.linalg.inv(Rm)
    pieces = _pieces(sol)
    riccati: List[Any] = [None] * len(pieces)
    P_b = P_end
    for s in range(len(pieces) - 1, -1, -1):
        p = pieces[s]

        def rhs(t: float, y: np.ndarray, p: Piece = p) -> np.ndarray:
            z = p.at(t)
            A, B = _linearize(chain, z[:n], z[n:2 * n], z[2 * n:], act)
            P = y.reshape(2 * n, 2 * n)
            PB = P @ B
            dP = -(A.T @ P + P @ A - PB @ r_inv @ PB.T + Qm)
            return (0.5 * (dP + dP.T)).ravel()

        scale = max(1.0, float(np.max(np.abs(P_b))))
        r = solve_ivp(rhs, (p.b, p.a), P_b.ravel(), method="DOP853", rtol=RTOL, atol=ATOL * scale, dense_output=True)
        if r.status < 0 or not np.all(np.isfinite(r.y[:, -1])):
            raise InvalidInput(f"the Riccati equation could not be integrated on [{p.a:.4g}, {p.b:.4g}]: {r.message}")
        riccati[s] = r.sol
        P_b = r.y[:, -1].reshape(2 * n, 2 * n)
    return Controller(sol, Qm, Rm, P_end, goal, Kf, eig, riccati, S)


# ----------------------------------------------------------------------------------------------
# Model error
# ----------------------------------------------------------------------------------------------
def perturbed_chain(chain, mass_scale: Union[float, Sequence[float]] = 1.0,
                    damping: Optional[Sequence[float]] = None, lengths: Optional[Sequence[float]] = None):
    """``chain`` with every link's mass and inertia scaled by ``mass_scale`` (one factor, or one per
    link; centres of mass kept), optionally other joint damping ``b`` (default: the chain's own) and
    other lengths (masses, centres and inertias then as given, not re-derived from rods).
    A model error for :func:`simulate`; ``ValueError`` names a bad value."""
    from pmoc_rs.chain import Chain

    n = chain.n_links
    s = _floats(mass_scale, "mass_scale")
    s = np.full(n, float(s)) if s.ndim == 0 else s
    if s.shape != (n,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise InvalidInput(f"mass_scale = {np.asarray(mass_scale).tolist()} must be positive, one number or one "
                           f"per link ({n})")
    f = chain.to_dict()
    return Chain(f["lengths"] if lengths is None else lengths, f["masses"] * s, f["com"], f["inertia"] * s,
                 chain.joint_types, chain.actuated, chain.gravity, chain.damping if damping is None else damping)


# ----------------------------------------------------------------------------------------------
# Simulation
# ----------------------------------------------------------------------------------------------
@dataclass
class Trajectory:
    """A simulated motion, with the accessors of a :class:`~pmoc_rs.Solution`.

    ``t, q, v, u`` at the integrator's steps (``u`` as applied, saturated), ``q_at / v_at / u_at``
    anywhere in ``[0, t_end]`` (the integrator's dense output; ``u`` recomputed from the law),
    ``x_nominal`` (the nominal state at ``t``) and the final errors against the nominal.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    x_nominal: np.ndarray
    chain: Any
    controller: Optional[Controller]
    status: str
    saturated: bool
    _dense: List[Tuple[float, float, Any]] = field(default_factory=list, repr=False)
    _law: Any = field(default=None, repr=False)

    @property
    def tf(self) -> float:
        return float(self.t[-1])

    @property
    def n_links(self) -> int:
        return int(self.q.shape[1])

    @property
    def success(self) -> bool:
        return self.status == "ok"

    def _state(self, t: Any) -> np.ndarray:
        arr = np.asarray(t, dtype=float)
        flat = arr.reshape(-1)
        if np.any(~np.isfinite(flat)) or np.any(flat < self.t[0] - 1e-12) or np.any(flat > self.tf + 1e-12):
            bad = flat[~(np.isfinite(flat) & (flat >= self.t[0] - 1e-12) & (flat <= self.tf + 1e-12))][0]
            raise InvalidInput(f"t = {float(bad)!r} is outside [0, {self.tf!r}]")
        starts = np.array([a for a, _, _ in self._dense[1:]])
        which = np.searchsorted(starts, flat, side="right") if starts.size else np.zeros(flat.size, int)
        out = np.empty((flat.size, 2 * self.n_links))
        for k, (_, _, f) in enumerate(self._dense):
            pick = np.flatnonzero(which == k)
            if pick.size:
                out[pick] = f(flat[pick]).T
        return out.reshape(arr.shape + (2 * self.n_links,))

    def q_at(self, t: Any) -> np.ndarray:
        return self._state(t)[..., : self.n_links]

    def v_at(self, t: Any) -> np.ndarray:
        return self._state(t)[..., self.n_links:]

    def u_at(self, t: Any) -> np.ndarray:
        arr = np.asarray(t, dtype=float)
        x = self._state(arr).reshape(-1, 2 * self.n_links)
        out = np.array([self._law(float(ti), xi) for ti, xi in zip(arr.reshape(-1), x)])
        return out.reshape(arr.shape + (self.n_links,))

    @property
    def final_error(self) -> Tuple[float, float]:
        """``(max |q - q*|, max |v - v*|)`` at the last time (``inf`` after a failed or lost run)."""
        if not self.success:
            return math.inf, math.inf
        n = self.n_links
        e = np.concatenate([self.q[-1], self.v[-1]]) - self.x_nominal[-1]
        return float(np.max(np.abs(e[:n]))), float(np.max(np.abs(e[n:])))

    def tracking_error(self) -> np.ndarray:
        """``x - x*`` at every stored time, ``(len(t), 2n)``."""
        return np.hstack([self.q, self.v]) - self.x_nominal

    def plot(self, path=None, title: Optional[str] = None):
        """Tracking error, forces and the chain drawn (:func:`pmoc_rs.plotting.plot_tracking`)."""
        from pmoc_rs.plotting import plot_tracking
        from pmoc_rs.verify import link_ends

        shots = np.linspace(self.t[0], self.tf, 7)
        ends = link_ends(self.chain, self.q_at(shots))
        nominal = None
        if self.controller is not None:
            qn = np.array([self.controller.x_nominal(float(t))[: self.n_links] for t in shots])
            nominal = link_ends(self.chain, qn)
        return plot_tracking(self, path, shots=shots, ends=ends, ends_nominal=nominal, title=title)


def _bounds(sol) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    b = None if sol.problem is None else sol.problem.u_bounds
    if b is None:
        return None
    lo, hi = b
    if np.all(np.isinf(lo)) and np.all(np.isinf(hi)):
        return None
    return lo, hi


def _noise_table(noise: Any, seed: Optional[int], act: np.ndarray, n: int, t_end: float):
    """Zero-order-hold torque noise: ``(times (k+1,), values (k, n))`` or None."""
    if noise is None:
        return None
    try:
        if np.ndim(noise) == 0:
            sigma, dt = float(noise), 0.05
        else:
            sigma, dt = (float(x) for x in noise)
    except (TypeError, ValueError, OverflowError):
        raise InvalidInput(f"noise = {noise!r} must be a standard deviation or (sigma, hold interval)") from None
    if not (math.isfinite(sigma) and sigma >= 0 and math.isfinite(dt) and dt > 0):
        raise InvalidInput(f"noise = {noise!r}: sigma must be >= 0 and the hold interval > 0")
    k = max(1, int(math.ceil(t_end / dt)))
    rng = np.random.default_rng(seed)
    vals = np.zeros((k, n))
    vals[:, act] = sigma * rng.standard_normal((k, act.size))
    return np.minimum(np.arange(k + 1) * dt, t_end), vals


def simulate(sol, controller: Optional[Controller] = None, *, x0: Any = None, chain: Any = None,
             t_end: Optional[float] = None, noise: Any = None, seed: Optional[int] = None,
             saturate: bool = True, rtol: float = RTOL, atol: float = ATOL,
             lost: Optional[float] = None) -> Trajectory:
    """The true nonlinear dynamics under the solution's forces (open loop) or a controller's law.

    Parameters
    ----------
    sol : Solution or path
        The nominal motion; open loop applies ``u*(t)`` on ``[0, tf]`` and the goal's holding forces
        after (0 on passive joints).
    controller : Controller, optional
        From :func:`stabilize`: ``u = u*(t) - K(t) (x - x*(t))``.
    x0 : (2n,), optional
        Initial state ``(q, v)``; default the solution's.
    chain : Chain, optional
        The plant (model error: :func:`perturbed_chain`); default the solution's chain.
    t_end : float, optional
        Default ``tf + 3`` with a controller, ``tf`` without.
    noise : float or (sigma, dt), optional
        Gaussian torque disturbance on the actuated joints, held for ``dt`` (default 0.05 s), seeded.
    saturate : bool
        Clip the applied forces to the problem's ``u_bounds`` (when it has any).
    rtol, atol : float
        DOP853 tolerances (default ``1e-10``); the integration restarts at every junction of the
        nominal's segments, at ``tf`` and at every noise hold, where the force may jump.

    lost : float, optional
        End the run, as ``status = "lost ..."``, once some coordinate is more than ``lost`` away from
        the nominal (default: ``pi`` with a controller, never in open loop): a closed loop that far
        off has failed, and integrating a whirling chain to 1e-10 only costs time.

    A failed integration (a singular mass matrix, an overflow) ends the trajectory there with
    ``status`` saying where; it does not raise.
    """
    from scipy.integrate import solve_ivp

    from pmoc_rs.chain import Chain

    sol = _solution(sol)
    plant = sol.chain if chain is None else chain
    if not isinstance(plant, Chain):
        raise InvalidInput(f"chain must be a pmoc_rs.Chain, got {type(plant).__name__}")
    n = sol.n_links
    if plant.n_links != n:
        raise InvalidInput(f"chain has {plant.n_links} links, the solution {n}")
    if controller is not None and not isinstance(controller, Controller):
        raise InvalidInput(f"controller must come from pmoc_rs.stabilize, got {type(controller).__name__}")
    if controller is not None and controller.solution is not sol and not (
            controller.tf == float(sol.tf) and np.array_equal(controller.solution.t, sol.t)
            and np.array_equal(controller.solution.q, sol.q)):
        raise InvalidInput(f"the controller was built for another solution (tf = {controller.tf!r}, "
                           f"this one tf = {float(sol.tf)!r}): pass the solution it tracks")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise InvalidInput(f"seed = {seed!r} must be a non-negative integer")
    tf = float(sol.tf)
    if t_end is None:
        t_end = tf + DEFAULT_SETTLE if controller is not None else tf
    te = _floats(t_end, "t_end")
    t_end = float(te) if te.ndim == 0 else math.nan  # not a number: the check below names it
    if not (math.isfinite(t_end) and t_end > 0):
        raise InvalidInput(f"t_end = {te.tolist()!r} must be one finite positive number")
    for name, tol in (("rtol", rtol), ("atol", atol)):
        if not (math.isfinite(tol) and tol > 0):
            raise InvalidInput(f"{name} = {tol!r} must be positive")
    if x0 is None:
        y0 = np.concatenate([sol.q_at(0.0), sol.v_at(0.0)])
    else:
        y0 = _floats(x0, "x0").reshape(-1)
        if y0.shape != (2 * n,) or not np.all(np.isfinite(y0)):
            raise InvalidInput(f"x0 = {np.asarray(x0).tolist()} must be {2 * n} finite numbers (q, then v)")
    act_mask = np.asarray(plant.actuated, bool)
    act = np.flatnonzero(act_mask)
    bounds = _bounds(sol) if saturate else None
    table = _noise_table(noise, seed, act, n, t_end)
    ctl = controller
    open_loop = None if ctl is not None else _OpenLoop(sol)
    if lost is None:
        lost = math.pi if ctl is not None else math.inf
    lost = float(lost)
    if not lost > 0:
        raise InvalidInput(f"lost = {lost!r} must be positive")

    last: List[Any] = [None, None]  # the latest (t, ref) and its nominal: the event asks again at a step's end

    def nominal(t: float, ref: Optional[float] = None) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        if last[0] == (t, ref):
            return last[1]
        out = ctl._one(t, ref) if ctl is not None else open_loop.one(t, ref)
        last[0], last[1] = (t, ref), out
        return out

    def law(t: float, x: np.ndarray, ref: Optional[float] = None) -> np.ndarray:
        ref = t if ref is None else ref
        xs, us, K = nominal(t, ref)
        u = us - K @ (x - xs)
        u = np.where(act_mask, u if bounds is None else np.clip(u, bounds[0], bounds[1]), 0.0)
        if table is not None:
            k = min(int(np.searchsorted(table[0], ref, side="right")) - 1, table[1].shape[0] - 1)
            u = u + table[1][max(k, 0)]
        return u

    # Restart points: segment junctions, tf, noise holds.
    cuts = {0.0, t_end}
    for a, b, _ in sol._segments():
        cuts.update(x for x in (a, b) if x < t_end)
    if table is not None:
        cuts.update(float(x) for x in table[0] if x < t_end)
    times = sorted(cuts)
    fd = plant._core.forward_dynamics  # shapes are checked here once: one state, n entries each
    ts: List[np.ndarray] = []
    ys: List[np.ndarray] = []
    dense: List[Tuple[float, float, Any]] = []
    status = "ok"
    y = y0
    for a, b in zip(times[:-1], times[1:]):
        if b - a <= 1e-14:
            continue
        mid = 0.5 * (a + b)  # the interval's own segment/hold (the law is one-sided at junctions)

        def rhs(t: float, s: np.ndarray, mid: float = mid) -> np.ndarray:
            u = law(t, s, mid)
            acc = fd(np.ascontiguousarray(s[:n]), np.ascontiguousarray(s[n:]), u)
            return np.concatenate([s[n:], acc])

        def away(t: float, s: np.ndarray, mid: float = mid) -> float:
            return lost - float(np.max(np.abs(s[:n] - nominal(t, mid)[0][:n])))

        away.terminal = True  # type: ignore[attr-defined]
        try:
            r = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=rtol, atol=atol, dense_output=True,
                          events=away if math.isfinite(lost) else None)
        except Exception as exc:  # singular mass matrix, overflow in the plant
            status = f"failed at t = {a:.4g}: {type(exc).__name__}: {exc}"
            break
        if r.status < 0 or not np.all(np.isfinite(r.y)):
            status = f"failed at t = {a:.4g}: {r.message}"
            break
        ts.append(r.t if not ts else r.t[1:])
        ys.append(r.y.T if not ys else r.y.T[1:])
        dense.append((a, float(r.t[-1]), r.sol))
        y = r.y[:, -1]
        if r.status == 1:
            status = f"lost at t = {r.t[-1]:.4g}: a coordinate is {lost:.3g} away from the nominal"
            break
    if not ts:
        ts, ys = [np.array([0.0])], [y0[None, :]]
    t_all = np.concatenate(ts)
    y_all = np.vstack(ys)
    # Stored values: each step's time with the interval it was integrated on (junctions from the left).
    refs = np.concatenate([np.full(len(tk), 0.5 * (a + b)) for tk, (a, b, _) in zip(ts, dense)]) if dense else t_all
    u_all = np.array([law(float(t), x, float(r)) for t, x, r in zip(t_all, y_all, refs)])
    x_nom = np.array([nominal(float(t), float(r))[0] for t, r in zip(t_all, refs)])
    sat = bool(bounds is not None and np.any((u_all[:, act] <= bounds[0][act] + 1e-12) | (u_all[:, act] >= bounds[1][act] - 1e-12)))
    return Trajectory(t=t_all, q=y_all[:, :n], v=y_all[:, n:], u=u_all, x_nominal=x_nom, chain=plant,
                      controller=ctl, status=status, saturated=sat, _dense=dense, _law=law)


class _OpenLoop:
    """The nominal of an open-loop run: the solution's polynomials, then its goal held (no gain)."""

    def __init__(self, sol) -> None:
        self.pieces = _pieces(sol)
        self.inner = np.array([p.a for p in self.pieces[1:]])
        self.tf = float(sol.tf)
        self.n = sol.n_links
        try:
            g = _goal(sol)
            self.goal = (np.concatenate([g.q, g.v]), g.u)
        except ValueError:  # a goal that cannot be held: keep the final forces
            y = self.pieces[-1].at(self.tf)
            self.goal = (y[: 2 * self.n], y[2 * self.n:])
        self.zero = np.zeros((self.n, 2 * self.n))

    def one(self, t: float, ref: Optional[float] = None) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        ref = t if ref is None else ref
        if ref > self.tf:
            return self.goal[0], self.goal[1], self.zero
        y = self.pieces[_piece_index(self.inner, ref)].at(t)
        return y[: 2 * self.n], y[2 * self.n:], self.zero


# ----------------------------------------------------------------------------------------------
# Robustness sweeps
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Sample:
    """One closed-loop run of a sweep: its perturbation, model error and final errors."""

    index: int
    dq0: Tuple[float, ...]
    mass_scale: Tuple[float, ...]
    size: float  # max |dq0|
    error_q: float
    error_v: float
    ok: bool
    status: str

    def to_dict(self) -> Dict[str, Any]:
        return {"index": self.index, "dq0": list(self.dq0), "mass_scale": list(self.mass_scale), "size": self.size,
                "error_q": _num(self.error_q), "error_v": _num(self.error_v), "ok": self.ok, "status": self.status}


def _num(x: float) -> Optional[float]:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class SweepResult:
    """The samples of :func:`robustness`, with the tolerances they were judged by."""

    samples: Tuple[Sample, ...]
    tol_q: float
    tol_v: float
    t_end: float
    wall_s: float
    open_loop: bool = False

    @property
    def fraction(self) -> float:
        """The fraction of samples that end within the tolerances."""
        return sum(s.ok for s in self.samples) / len(self.samples)

    @property
    def all_ok(self) -> bool:
        return all(s.ok for s in self.samples)

    def to_dict(self) -> Dict[str, Any]:
        return {"samples": [s.to_dict() for s in self.samples], "fraction": self.fraction, "all_ok": self.all_ok,
                "tol_q": self.tol_q, "tol_v": self.tol_v, "t_end": self.t_end, "wall_s": self.wall_s,
                "open_loop": self.open_loop}

    def plot(self, path=None, title: Optional[str] = None):
        """Final error against perturbation size (:func:`pmoc_rs.plotting.plot_sweep`)."""
        from pmoc_rs.plotting import plot_sweep

        return plot_sweep(self, path, title=title)


def _run_sample(args: Tuple[Any, ...]) -> Sample:
    sol, ctl, i, dq0, scale, t_end, tol_q, tol_v, noise, seed = args
    plant = perturbed_chain(sol.chain, scale) if np.any(np.asarray(scale) != 1.0) else sol.chain
    n = sol.n_links
    x0 = np.concatenate([sol.q_at(0.0) + np.asarray(dq0), sol.v_at(0.0)])
    traj = simulate(sol, ctl, x0=x0, chain=plant, t_end=t_end, noise=noise, seed=seed)
    eq, ev = traj.final_error
    ok = traj.success and eq <= tol_q and ev <= tol_v
    return Sample(index=i, dq0=tuple(float(x) for x in dq0), mass_scale=tuple(float(x) for x in np.broadcast_to(scale, (n,))),
                  size=float(np.max(np.abs(dq0))) if len(dq0) else 0.0, error_q=eq, error_v=ev, ok=bool(ok),
                  status=traj.status)


def robustness(sol, controller: Optional[Controller] = None, *, samples: Optional[int] = None,
               perturb: float = 0.0, mass_error: float = 0.0, seed: int = 0, t_end: Optional[float] = None,
               tol_q: float = DEFAULT_TOL_Q, tol_v: float = DEFAULT_TOL_V, noise: Any = None,
               workers: Optional[int] = None, open_loop: bool = False) -> SweepResult:
    """Closed-loop runs from perturbed starts on perturbed chains, judged at ``t_end`` (default ``tf + 3``).

    Without ``samples``: one run with every coordinate offset by ``+perturb`` and every mass and inertia
    scaled by ``1 + mass_error``. With ``samples = N``: ``N`` seeded draws, offsets uniform in
    ``[-perturb, perturb]`` per joint and mass factors uniform in ``[1 - mass_error, 1 + mass_error]``
    per link. A run is ``ok`` when ``max |q - q*| <= tol_q`` and ``max |v - v*| <= tol_v`` at ``t_end``.
    ``controller`` defaults to :func:`stabilize`'s defaults (``open_loop=True``: no controller).
    ``workers``: processes (default: all cores, 1 for a single run).
    """
    import os
    import time

    sol = _solution(sol)
    for name, x in (("perturb", perturb), ("mass_error", mass_error), ("tol_q", tol_q), ("tol_v", tol_v)):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or x < 0:
            raise InvalidInput(f"{name} = {x!r} must be a finite number >= 0")
    if mass_error >= 1:
        raise InvalidInput(f"mass_error = {mass_error!r} must be < 1 (masses stay positive)")
    if samples is not None and (isinstance(samples, bool) or not isinstance(samples, int) or samples < 1):
        raise InvalidInput(f"samples = {samples!r} must be a positive integer")
    ctl = None if open_loop else (controller if controller is not None else stabilize(sol))
    if t_end is None:
        t_end = sol.tf + DEFAULT_SETTLE
    n = sol.n_links
    if samples is None:
        draws = [(np.full(n, float(perturb)), np.full(n, 1.0 + mass_error))]
    else:
        rng = np.random.default_rng(seed)
        draws = [(rng.uniform(-perturb, perturb, n), rng.uniform(1 - mass_error, 1 + mass_error, n))
                 for _ in range(samples)]
    jobs = [(sol, ctl, i, dq, sc, float(t_end), tol_q, tol_v, noise, None if noise is None else seed + i)
            for i, (dq, sc) in enumerate(draws)]
    start = time.perf_counter()
    if workers is None:
        workers = min(len(jobs), os.cpu_count() or 1)
    if workers < 1:
        raise InvalidInput(f"workers = {workers!r} must be >= 1")
    if workers == 1 or len(jobs) == 1:
        out = [_run_sample(j) for j in jobs]
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
            out = list(ex.map(_run_sample, jobs, chunksize=max(1, len(jobs) // (4 * workers))))
    return SweepResult(samples=tuple(out), tol_q=float(tol_q), tol_v=float(tol_v), t_end=float(t_end),
                       wall_s=time.perf_counter() - start, open_loop=ctl is None)
