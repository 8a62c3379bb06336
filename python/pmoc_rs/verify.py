"""Verification: solution certificates, momentum drift and the simulation-mode flow map.

A cost is a result only together with its certificate (``docs/theory.md`` §7): optimizers exploit
discretization error, so :func:`verify` judges a :class:`~pmoc_rs.Solution` by the *true*
equations of motion, independently of the transcription that produced it.

Notes
-----
The trajectory is the (piecewise) polynomial through the stored nodes ``t, q`` (one polynomial
per segment of ``segment_bounds``; ``Solution.q_at``). On a segment ``[a, b]`` with reference
nodes ``tau_i = 2 (t_i - a)/(b - a) - 1`` and barycentric weights ``w_i``,
``D_ij = (w_j / w_i) / (tau_i - tau_j)``, ``D_ii = -sum_{j != i} D_ij`` (Berrut & Trefethen,
SIAM Review 46 (2004), eq. 9.4) is exact on the polynomial, so ``q' = (2/(b-a)) D q`` and
``q'' = (2/(b-a))^2 D D q`` at the nodes, and their interpolants are ``q'(t)``, ``q''(t)``
exactly. The stored ``v`` is *not* used (an ``ode`` solution is judged on its ``q``).

Certificate fields (all maxima are over joints and times; angles in radians):

``boundary``
    ``|q(0) - q0|, |q'(0) - v0|, |q(tf) - qf|, |q'(tf) - vf|`` with the targets of the problem
    of the solution (``Solution.problem``, ``boundary_source = "problem"``); for older files
    without it, those of the preset ``pm.problems.get(problem)`` when the file names one
    (``"preset"``), else the stored end-node values ``q[0], v[0], q[-1], v[-1]`` (``"nodes"``: a
    check that cannot fail, said as such). Soft final values (``goal_weights > 0``) are cost
    terms, not conditions: they are skipped here and their penalty is part of ``cost``.
``residual``
    ``r(t) = M(q) (q'' - forward_dynamics(q, q', u)) = M q'' + c(q, q') + g(q) + B q' - u`` at the nodes
    and at ``n_check`` off-grid times (Gauss–Legendre points of every segment); absolute, and
    relative to ``scale = max|u| + max|g(q)|`` (``g(q) = -dL/dq(q, 0)``, over the check times).
    ``B = diag(b)`` is the viscous joint damping of the solution's chain (``Solution.chain.damping``,
    stored in the file), so a damped solution is judged by the damped equations, and by nothing
    else: checked against the undamped chain it fails, and so does the converse.
``cost``
    ``integral_0^tf sum_a R_a u_a(t)^2 dt + time_weight * tf`` (the stored problem's weights;
    1 and 0 for older files) of the ``u`` interpolant by Gauss–Legendre quadrature with
    ``max(2 n + 8, 32)`` points per segment (exact for the polynomial), plus a soft goal's
    ``1/2 sum_i w_i (x_i(tf) - x_i^f)^2`` from the interpolant's end, against the stored cost.
``replay``
    The true (damped, when the chain is) equations of motion integrated by SciPy's DOP853 (``rtol = atol = 1e-12``, restarted
    at every segment bound) from the targets' ``(q0, v0)`` (for ``"nodes"``: ``(q(0), q'(0))``) under the
    interpolated control; the largest ``|q_sim(t) - q(t)|`` over the check times in ``[0, tf/2]``
    and in ``[0, tf]``, and the final-state errors ``|q_sim(tf) - qf|``, ``|v_sim(tf) - vf|``.

``replay_restarted``
    The same integration restarted from the trajectory's own ``(q(a), q'(a))`` at the start of
    every interval ``[a, b]`` (the segments, each cut into pieces of at most ``tf/16``), the largest
    ``|q_sim - q|`` at the check times: what the residual does locally, without the growth
    ``e^(lambda t)`` of a whole-horizon replay near an unstable equilibrium (measured: a certified
    28 s torque-limited pendulum pumping motion replays 7.3e-3 off on ``[0, tf/2]`` and 12.6 on
    ``[0, tf]``, restarted 8.8e-8).

``bounds``
    The worst violation of the stored problem's box bounds on ``q``, ``q'``, ``u`` (relative to
    ``max(1, |bound|)``, as the residual is relative to its scale) and of its path constraints (a
    tip coordinate outside its bounds, a tip inside a keep-out circle, in length units; end points
    by :func:`link_ends`) at the check times, between the nodes too.

``certified`` is True when the relative off-grid residual is ``<= tol`` (default ``1e-6``),
every boundary error is ``<= 1e-8`` (:data:`BOUNDARY_TOL`) and no box bound is violated by more
than ``1e-6 max(1, |bound|)`` nor a path constraint by more than ``1e-6`` (:data:`BOUND_TOL`), and, when the replay is run, the restarted
replay is within ``1e-5`` (:data:`RESTART_TOL`). The whole-horizon replay and the cost check are
reported, not required: a chaotic system can amplify a certified residual of ``1e-7`` into a
visible replay drift, and that is information, not a contradiction.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from pmoc_rs.piecewise import Piece, barycentric_at, differentiation_matrix  # noqa: F401  (re-exported)
from pmoc_rs.options import CERTIFY_TOL, N_CHECK
from pmoc_rs.errors import InvalidInput
from pmoc_rs.records import json_safe

__all__ = ["verify", "Certificate", "cost_digits", "format_cost", "RESTART_TOL", "BOUNDARY_TOL", "BOUND_TOL", "link_ends", "momentum_drift", "dmoc_momentum_drift", "simulate_step",
           "symplectic_defect", "differentiation_matrix", "certificate_of"]

#: Largest boundary-condition error a certified solution may have.
BOUNDARY_TOL = 1e-8
#: Largest violation between the nodes of a certified solution: of a box bound (on q, v = q', u),
#: relative to ``max(1, |bound|)``; of a path constraint, in length units.
BOUND_TOL = 1e-6
_RTOL = 1e-12
_ATOL = 1e-12


# --------------------------------------------------------------------------------------------
# Polynomial pieces
# --------------------------------------------------------------------------------------------

_GAUSS: Dict[int, Tuple[np.ndarray, np.ndarray]] = {}


def _gauss(m: int) -> Tuple[np.ndarray, np.ndarray]:
    """The ``m``-point Gauss–Legendre rule (the library's Golub–Welsch + Newton, cached)."""
    if m not in _GAUSS:
        from pmoc_rs import quadrature

        x, w = quadrature.gauss(m)
        _GAUSS[m] = (np.asarray(x, float), np.asarray(w, float))
    return _GAUSS[m]


@dataclass
class _Piece(Piece):
    """One polynomial segment (a :class:`pmoc_rs.piecewise.Piece` of ``q``) with the nodal values of
    ``q'``, ``q''`` and ``u`` on the same nodes."""

    qd: np.ndarray = None
    qdd: np.ndarray = None
    u: np.ndarray = None

    @property
    def q(self) -> np.ndarray:
        return self.values

    def u_at(self, t: float) -> np.ndarray:
        """The control interpolant at one time (barycentric formula, for the ODE right-hand side)."""
        return barycentric_at(self.a, self.b, self.tau, self.w, self.u, t)


def _pieces(sol) -> List[_Piece]:
    """The solution's ``q`` pieces (:meth:`pmoc_rs.Solution.piecewise`) with ``q' = D q``,
    ``q'' = D q'`` (the Rust differentiation matrix of each piece) and ``u``."""
    pp = sol.piecewise("q")
    out = []
    for p, u in zip(pp.pieces, np.split(np.asarray(sol.u, float), len(pp.pieces))):
        D = p.derivative_matrix()
        qd = D @ p.values
        out.append(_Piece(p.a, p.b, p.tau, p.w, p.values, qd, D @ qd, u))
    return out


def _check_times(pieces: List[_Piece], n_check: int) -> Tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre points of every segment (an even count, >= 2 each): times and piece index."""
    m = max(2, int(math.ceil(n_check / len(pieces))))
    m += m % 2
    x, _ = _gauss(m)
    ts = [p.a + (p.b - p.a) * (x + 1.0) / 2.0 for p in pieces]
    return np.concatenate(ts), np.repeat(np.arange(len(pieces)), m)


def _evaluate(pieces: List[_Piece], t: np.ndarray, which: np.ndarray) -> Dict[str, np.ndarray]:
    d = pieces[0].q.shape[1]
    out = {k: np.empty((t.size, d)) for k in ("q", "qd", "qdd", "u")}
    for s, p in enumerate(pieces):
        pick = np.flatnonzero(which == s)
        if pick.size == 0:
            continue
        A = p.matrix(t[pick])
        for k in out:
            out[k][pick] = A @ getattr(p, k)
    return out


def _residual(chain, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``M(q) (q'' - forward_dynamics(q, q', u))`` per row."""
    acc = np.asarray(chain.forward_dynamics(q, qd, u)).reshape(q.shape)
    M = np.asarray(chain.mass_matrix(q)).reshape(q.shape[0], q.shape[1], q.shape[1])
    return np.einsum("nij,nj->ni", M, qdd - acc)


def _gravity(chain, q: np.ndarray) -> np.ndarray:
    """``g(q) = -dL/dq (q, 0)``, the generalized gravity force of ``M q'' + c + g = u``."""
    return -np.asarray(chain.derivatives(q, np.zeros_like(q))["Lq"]).reshape(q.shape)


# --------------------------------------------------------------------------------------------
# The certificate
# --------------------------------------------------------------------------------------------

@dataclass
class Certificate:
    """What :func:`verify` found (fields: module docstring). ``certified``: relative off-grid
    residual ``<= tol`` and every boundary error ``<= BOUNDARY_TOL``; ``reasons`` says why not."""

    problem: str
    method: str
    grid: str
    metric: str
    n: int
    n_nodes: int
    n_segments: int
    tf: float
    tol: float
    boundary_source: str
    boundary: Dict[str, float]
    boundary_error: float
    residual_scale: float
    residual_nodes_abs: float
    residual_nodes_rel: float
    residual_abs: float
    residual_rel: float
    residual_worst_time: float
    n_check: int
    cost_stored: float
    cost_recomputed: float
    cost_error: float
    replay: bool
    replay_start: str
    replay_status: str
    replay_half: float
    replay_full: float
    replay_final_q: float
    replay_final_v: float
    bound_violation: float
    certified: bool
    reasons: List[str] = field(default_factory=list)
    #: The estimated discretization error of the stored cost (absolute), as the solution file
    #: carries it (``Solution.cost_uncertainty``; NaN when the file has none).
    cost_uncertainty: float = math.nan
    #: The replay restarted from the trajectory on every interval of at most tf/16 (NaN: not run).
    replay_restarted: float = math.nan
    #: The switching structure (``Solution.arcs`` as dicts): where each box bound is active.
    arcs: List[Dict[str, Any]] = field(default_factory=list)

    @property
    def cost_digits(self) -> Optional[int]:
        """Significant digits of the stored cost that the uncertainty allows (None: unknown)."""
        return cost_digits(self.cost_stored, self.cost_uncertainty)

    def to_dict(self) -> Dict[str, Any]:
        """A JSON-able dict (non-finite numbers become ``None``)."""
        return json_safe(asdict(self))

    def summary(self) -> str:
        """A few lines for humans."""
        def g(x: float) -> str:
            return f"{x:.2e}" if math.isfinite(x) else str(x)

        head = "CERTIFIED" if self.certified else "NOT certified"
        lines = [
            f"{self.problem}: {self.method}, n = {self.n}, {self.n_nodes} nodes, {self.n_segments} segment(s), tf = {self.tf:.6g}: {head}",
            f"  residual   off-grid {g(self.residual_rel)} rel ({g(self.residual_abs)} abs, scale {g(self.residual_scale)}, "
            f"worst at t = {self.residual_worst_time:.4g}); nodes {g(self.residual_nodes_rel)} rel",
            f"  boundary   {g(self.boundary_error)} ({self.boundary_source}: "
            + ", ".join(f"{k} {g(v)}" for k, v in self.boundary.items()) + ")",
            f"  bounds     worst violation {g(self.bound_violation)} (q, q', u relative to max(1, |bound|), and path constraints, at the check times)",
            f"  cost       stored {self.cost_stored:.10g}, recomputed {self.cost_recomputed:.10g} (diff {g(self.cost_error)})",
            "  accuracy   " + (f"cost {format_cost(self.cost_stored, self.cost_uncertainty)} "
                               f"(uncertainty {g(self.cost_uncertainty)}: {self.cost_digits} significant digits)"
                               if math.isfinite(self.cost_uncertainty) else "cost uncertainty not estimated (not in the file)"),
        ]
        if self.arcs:
            lines.append("  switches   " + "; ".join(
                f"{a['kind']}[{a['joint']}] {a['side']} on [{a['start']:.6g}, {a['end']:.6g}]" for a in self.arcs))
        if self.replay:
            lines.append(f"  replay     max |dq| {g(self.replay_half)} on [0, tf/2], {g(self.replay_full)} on [0, tf]; "
                         f"final |q - qf| {g(self.replay_final_q)}, |v - vf| {g(self.replay_final_v)} (integration: {self.replay_status}; the replay is reported, not required)")
            lines.append(f"  restarted  max |dq| {g(self.replay_restarted)} (restarted from the trajectory every <= tf/16)")
        if self.reasons:
            lines.append("  fails      " + "; ".join(self.reasons))
        return "\n".join(lines)


def _targets(sol) -> Tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Boundary targets: the problem stored in the solution, else (older files) the preset of that
    name, else the solution's own end nodes (a check that cannot fail, said as ``"nodes"``)."""
    from pmoc_rs import problems

    prob = sol.problem
    if prob is not None:
        vals = [np.array(getattr(prob, k), dtype=float) for k in ("q0", "v0", "qf", "vf")]
        if all(v.shape == (sol.n_links,) for v in vals):
            soft = _soft_goal(sol)
            if soft is not None:  # soft final values are a cost term, not a boundary condition
                d = sol.n_links
                vals[2] = np.where(soft[0][:d] > 0, np.nan, vals[2])
                vals[3] = np.where(soft[0][d:] > 0, np.nan, vals[3])
            return ("problem", *vals)
        raise InvalidInput(f"the solution's stored problem has {vals[0].size} joints, its trajectory {sol.n_links}")
    if sol.name in problems.names():
        p = problems.get(sol.name)
        if p.n_links == sol.n_links:
            return "preset", p.q0, p.v0, p.qf, p.vf
    return "nodes", sol.q[0], sol.v[0], sol.q[-1], sol.v[-1]


def _soft_goal(sol) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """``(weights, targets)`` (2 d,) of the stored problem's soft goal, or None for a hard goal."""
    prob = sol.problem
    if prob is None or not prob.soft_goal:
        return None
    w = np.asarray(prob.goal_weights, dtype=float)
    if w.shape != (2 * sol.n_links,):
        raise InvalidInput(f"the stored goal_weights {w.tolist()} do not match {sol.n_links} joints")
    return w, np.concatenate([prob.qf, prob.vf]).astype(float)


def _target_error(value: np.ndarray, target: np.ndarray) -> float:
    """Largest ``|value - target|`` over the fixed entries (``nan`` targets are free: skipped)."""
    fixed = ~np.isnan(target)
    return float(np.max(np.abs(value[fixed] - target[fixed]))) if np.any(fixed) else 0.0


def link_ends(chain, q: np.ndarray) -> np.ndarray:
    """End points of every link, ``(m, d, 2)`` for ``q`` of shape ``(m, d)``, by the chain
    convention (``docs/problems.md``): revolute joints add their angle to ``phi``; a prismatic joint
    slides its link by ``q_i`` along ``(cos phi, sin phi)``; link ``i`` then extends by
    ``l_i (sin phi, -cos phi)``. A plain NumPy loop, independent of the Rust kinematics the NLP
    differentiates (``ChainCore.tip_second_order``)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    lengths = np.asarray(chain.lengths, dtype=float)
    m, d = q.shape
    out = np.zeros((m, d, 2))
    phi = np.zeros(m)
    pos = np.zeros((m, 2))
    for i, kind in enumerate(str(chain.joint_types)):
        if kind.upper() == "P":
            pos = pos + q[:, i, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        else:
            phi = phi + q[:, i]
        pos = pos + lengths[i] * np.stack([np.sin(phi), -np.cos(phi)], axis=1)
        out[:, i] = pos
    return out


def _violations(sol, ev: Dict[str, np.ndarray]) -> List[Tuple[str, np.ndarray]]:
    """Per bound kind (``"q"``, ``"v"``, ``"u"``, ``"path (...)"``), the worst violation at each
    check time of ``ev`` (negative inside), for the stored problem's box bounds on q, u (and v =
    q') and its path constraints (in length units); empty without a stored problem."""
    prob = sol.problem
    out: List[Tuple[str, np.ndarray]] = []
    if prob is None:
        return out
    act = np.asarray(sol.chain.actuated, bool)
    for key, values in (("q_bounds", ev["q"]), ("v_bounds", ev["qd"]), ("u_bounds", ev["u"])):
        b = getattr(prob, key)
        if b is None:
            continue
        lo, hi = b
        cols = act if key == "u_bounds" else np.ones(lo.size, bool)
        if np.any(cols) and values.shape[0]:
            # Relative to the bound's size (at least 1), as the residual is to its scale: a force
            # limit of 50 N held to 1e-6 N would be 50 times stricter than the dynamics themselves.
            up = (values[:, cols] - hi[cols]) / np.maximum(1.0, np.abs(np.where(np.isfinite(hi[cols]), hi[cols], 1.0)))
            down = (lo[cols] - values[:, cols]) / np.maximum(1.0, np.abs(np.where(np.isfinite(lo[cols]), lo[cols], 1.0)))
            out.append((key[0], np.max(np.maximum(up, down), axis=1)))
    if prob.path_constraints:
        ends = link_ends(sol.chain, ev["q"])
        for c in prob.path_constraints:
            over = c.violation(ends[:, c.link])
            if over.size:
                out.append((f"path ({c.kind}, link {c.link})", np.asarray(over, float)))
    return out


def _bound_violation(sol, ev: Dict[str, np.ndarray]) -> Tuple[float, str]:
    """The worst violation of the stored problem's bounds and path constraints over the check
    times, between the nodes too (:func:`_violations`); ``(0, "")`` without any."""
    worst, where = 0.0, ""
    for what, over in _violations(sol, ev):
        if over.size and float(np.max(over)) > worst:
            worst, where = float(np.max(over)), what
    return worst, where


def _cost_weights(sol, n_act: int) -> Tuple[np.ndarray, float]:
    prob = sol.problem
    if prob is None:
        return np.ones(n_act), 0.0
    r = np.asarray(prob.effort_weights, dtype=float)
    if r.shape != (n_act,):
        raise InvalidInput(f"the stored effort_weights {r.tolist()} do not match {n_act} actuated joints")
    return r, float(prob.time_weight)


def _flow(chain, d: int, p: _Piece):
    """The first-order right-hand side ``(q', v')`` of the true dynamics under ``p``'s control."""
    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        return np.concatenate([y[d:], np.asarray(chain.forward_dynamics(y[:d], y[d:], p.u_at(t)), float)])
    return rhs


def _replay(sol, pieces: List[_Piece], q0: np.ndarray, v0: np.ndarray, t_check: np.ndarray
            ) -> Tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    """DOP853 per segment; returns (status, q at t_check (nan after a failure), q(tf), v(tf))."""
    from scipy.integrate import solve_ivp

    chain = sol.chain
    d = sol.n_links
    y = np.concatenate([q0, v0]).astype(float)
    q_check = np.full((t_check.size, d), np.nan)
    status = "ok"
    for p in pieces:
        rhs = _flow(chain, d, p)
        try:
            r = solve_ivp(rhs, (p.a, p.b), y, method="DOP853", rtol=_RTOL, atol=_ATOL, dense_output=True)
        except Exception as exc:  # singular mass matrix, overflow: the replay failed
            status = f"failed at t = {p.a:.4g}: {type(exc).__name__}"
            break
        if r.status < 0 or not np.all(np.isfinite(r.y[:, -1])):
            status = f"failed at t = {p.a:.4g}: {r.message}"
            break
        pick = (t_check >= p.a) & (t_check <= p.b)
        if np.any(pick):
            q_check[pick] = r.sol(t_check[pick])[:d].T
        y = r.y[:, -1]
    if status != "ok":
        return status, q_check, np.full(d, np.nan), np.full(d, np.nan)
    return status, q_check, y[:d], y[d:]


#: The restarted replay's intervals: the segments, each cut into pieces of at most this fraction of tf.
RESTART_FRACTION = 1.0 / 16.0
#: Largest restarted-replay deviation of a certified solution (when the replay is run), relative
#: to ``max(1, max |q|)`` (angles in radians, lengths in the problem's unit).
RESTART_TOL = 1e-5


def _replay_restarted(sol, pieces: List[_Piece], t_check: np.ndarray, q_check: np.ndarray) -> float:
    """The true dynamics integrated (DOP853) from the trajectory's own ``(q, q')`` at the start of
    every interval (each segment cut into pieces of at most ``RESTART_FRACTION tf``), under the
    interpolated control; the largest ``|q_sim - q|`` at the check times. What the residual
    predicts locally, without the growth ``e^(lambda t)`` of a whole-horizon replay near an
    unstable equilibrium (module notes)."""
    from scipy.integrate import solve_ivp

    chain = sol.chain
    d = sol.n_links
    worst = 0.0
    for p in pieces:
        k = max(1, int(math.ceil((p.b - p.a) / (RESTART_FRACTION * sol.tf) - 1e-9)))
        edges = p.a + (p.b - p.a) * np.arange(k + 1) / k
        at = p.matrix(edges)
        qs, vs = at @ p.q, at @ p.qd
        rhs = _flow(chain, d, p)

        for i in range(k):
            a, b = edges[i], edges[i + 1]
            try:
                r = solve_ivp(rhs, (a, b), np.concatenate([qs[i], vs[i]]), method="DOP853", rtol=_RTOL,
                              atol=_ATOL, dense_output=True)
            except Exception:  # singular mass matrix, overflow
                return math.inf
            if r.status < 0 or not np.all(np.isfinite(r.y[:, -1])):
                return math.inf
            pick = (t_check >= a) & (t_check <= b)
            if np.any(pick):
                worst = max(worst, float(np.max(np.abs(r.sol(t_check[pick])[:d].T - q_check[pick]))))
    return worst


def cost_digits(cost: float, uncertainty: float) -> Optional[int]:
    """The number of significant digits of ``cost`` that ``uncertainty`` leaves (at least 1,
    at most 15; None when the uncertainty is unknown)."""
    if not (math.isfinite(uncertainty) and math.isfinite(cost)):
        return None
    if cost == 0.0 or uncertainty <= 0.0:
        return 15
    return int(min(15, max(1, math.floor(math.log10(abs(cost) / uncertainty)))))


def format_cost(cost: float, uncertainty: float) -> str:
    """``cost`` to the digits its uncertainty allows (all 10 when unknown)."""
    digits = cost_digits(cost, uncertainty)
    return f"{cost:.{10 if digits is None else digits}g}"


def certificate_of(solution: Any, tol: float = CERTIFY_TOL) -> Certificate:
    """The certificate of ``solution`` without the replay: the one ``solve(refine=True)`` computed
    for it (``Solution.certificate``) when that used the same ``tol`` and the default check times,
    else :func:`verify` now (``replay=False``). Refinement, the routes and the search then judge one
    solution once instead of up to three times."""
    c = getattr(solution, "certificate", None)
    if c is not None and c.tol == tol and c.n_check == N_CHECK and not c.replay:
        return c
    return verify(solution, tol=tol, replay=False)


def verify(solution: Union[Any, str, "os.PathLike[str]"], *, n_check: int = N_CHECK, tol: float = CERTIFY_TOL,
           replay: bool = True, replay_tol: float = None) -> Certificate:
    """The certificate of a solution (or of the path of a solution ``.npz``).

    Parameters
    ----------
    solution : Solution or path
    n_check : int
        Number of off-grid check times (at least 2 per segment).
    tol : float
        Largest relative off-grid residual of a certified solution.
    replay : bool
        Also integrate the true dynamics under the control (DOP853) and compare.
    replay_tol : float, optional
        Largest restarted-replay deviation of a certified solution, relative to
        ``max(1, max |q|)`` (default :data:`RESTART_TOL`).

    Raises
    ------
    ValueError
        On an unreadable file, ``n_check < 1`` or ``tol <= 0``.
    """
    from pmoc_rs.solution import Solution, load

    if not isinstance(solution, (Solution, str, os.PathLike, bytes)):
        raise InvalidInput(f"verify needs a Solution or the path of a solution file, got {type(solution).__name__}")
    sol = solution if isinstance(solution, Solution) else load(solution)
    if isinstance(n_check, bool) or not isinstance(n_check, (int, np.integer)) or not 1 <= n_check <= 100_000:
        raise InvalidInput(f"n_check must be an integer in 1..100000, got {n_check!r}")
    if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating)) or not (float(tol) > 0):
        raise InvalidInput(f"tol must be a positive number, got {tol!r}")
    chain = sol.chain
    act = np.asarray(chain.actuated, bool)
    pieces = _pieces(sol)

    # Boundary conditions, from the q polynomial.
    source, q0, v0, qf, vf = _targets(sol)
    first, last = pieces[0], pieces[-1]
    row0 = first.matrix(np.array([first.a]))[0]
    rowf = last.matrix(np.array([last.b]))[0]
    bnd = {"q0": _target_error(row0 @ first.q, q0), "v0": _target_error(row0 @ first.qd, v0),
           "qf": _target_error(rowf @ last.q, qf), "vf": _target_error(rowf @ last.qd, vf)}
    bnd_err = max(bnd.values())

    # Dynamics residual at the nodes and off the grid.
    tc, which = _check_times(pieces, n_check)
    ev = _evaluate(pieces, tc, which)
    r_off = _residual(chain, ev["q"], ev["qd"], ev["qdd"], ev["u"])
    nodes_q = np.concatenate([p.q for p in pieces])
    r_nodes = _residual(chain, nodes_q, np.concatenate([p.qd for p in pieces]),
                        np.concatenate([p.qdd for p in pieces]), np.concatenate([p.u for p in pieces]))
    scale = float(np.max(np.abs(ev["u"])) + np.max(np.abs(_gravity(chain, ev["q"]))))
    denom = scale if scale > 0 else 1.0
    abs_off = float(np.max(np.abs(r_off)))
    worst_t = float(tc[np.argmax(np.max(np.abs(r_off), axis=1))])
    abs_nodes = float(np.max(np.abs(r_nodes)))

    # Cost by dense Gauss–Legendre quadrature of the u interpolant (weights of the stored problem).
    weights, time_weight = _cost_weights(sol, int(np.count_nonzero(act)))
    cost = time_weight * float(sol.tf)
    for p in pieces:
        m = max(2 * p.tau.size + 8, 32)
        x, w = _gauss(m)
        uu = p.matrix(p.a + (p.b - p.a) * (x + 1.0) / 2.0) @ p.u
        cost += 0.5 * (p.b - p.a) * float(w @ (uu[:, act] ** 2 @ weights))
    soft = _soft_goal(sol)
    if soft is not None:
        miss = np.nan_to_num(np.concatenate([rowf @ last.q, rowf @ last.qd]) - soft[1])
        cost += 0.5 * float(np.sum(soft[0] * miss * miss))

    # Replay.
    rep = {"status": "not run", "half": math.nan, "full": math.nan, "fq": math.nan, "fv": math.nan,
           "restarted": math.nan}
    start = "-"
    if replay:
        if source in ("preset", "problem"):
            # Free (nan) start values: the trajectory's own.
            y0q = np.where(np.isnan(q0), row0 @ first.q, q0)
            y0v = np.where(np.isnan(v0), row0 @ first.qd, v0)
            start = f"{source} (q0, v0)"
        else:
            y0q, y0v, start = row0 @ first.q, row0 @ first.qd, "interpolant (q(0), q'(0))"
        status, q_sim, q_end, v_end = _replay(sol, pieces, y0q, y0v, tc)
        dev = np.max(np.abs(q_sim - ev["q"]), axis=1)
        dev = np.where(np.isnan(dev), np.inf, dev)
        half = tc <= 0.5 * sol.tf
        rep = {"status": status, "half": float(np.max(dev[half])) if np.any(half) else math.nan,
               "full": float(np.max(dev)), "fq": _target_error(q_end, qf), "fv": _target_error(v_end, vf),
               "restarted": _replay_restarted(sol, pieces, tc, ev["q"])}
        if status != "ok":
            rep["fq"] = rep["fv"] = math.inf

    rel_off = abs_off / denom
    viol, viol_what = _bound_violation(sol, ev)
    reasons = []
    if viol > BOUND_TOL:
        reasons.append(f"{viol_what} bound violated by {viol:.2e} between the nodes (> {BOUND_TOL:.0e})")
    if not rel_off <= tol:
        reasons.append(f"off-grid relative residual {rel_off:.2e} > tol {tol:.0e}")
    if not bnd_err <= BOUNDARY_TOL:
        worst = max(bnd, key=bnd.get)
        reasons.append(f"boundary error {bnd_err:.2e} ({worst}) > {BOUNDARY_TOL:.0e}")
    r_tol = (RESTART_TOL if replay_tol is None else float(replay_tol)) * max(1.0, float(np.max(np.abs(sol.q))))
    if replay and not rep["restarted"] <= r_tol:
        reasons.append(f"restarted replay off by {rep['restarted']:.2e} (> {r_tol:.1e}): the control does "
                       "not produce the trajectory under the true dynamics")
    return Certificate(
        problem=sol.name, method=sol.method, grid=sol.grid, metric=sol.metric, n=sol.n,
        n_nodes=int(sol.t.size), n_segments=len(pieces), tf=sol.tf, tol=float(tol), boundary_source=source,
        boundary=bnd, boundary_error=bnd_err, residual_scale=scale, residual_nodes_abs=abs_nodes,
        residual_nodes_rel=abs_nodes / denom, residual_abs=abs_off, residual_rel=rel_off,
        residual_worst_time=worst_t, n_check=int(tc.size), cost_stored=float(sol.cost),
        cost_recomputed=cost, cost_error=abs(cost - float(sol.cost)), replay=bool(replay),
        replay_start=start, replay_status=rep["status"], replay_half=rep["half"], replay_full=rep["full"],
        replay_final_q=rep["fq"], replay_final_v=rep["fv"], bound_violation=viol, certified=not reasons,
        reasons=reasons, replay_restarted=rep["restarted"],
        cost_uncertainty=math.nan if sol.cost_uncertainty is None else float(sol.cost_uncertainty),
        arcs=[a.to_dict() for a in sol.arcs])


# --------------------------------------------------------------------------------------------
# Conservation (docs/theory.md §6)
# --------------------------------------------------------------------------------------------

def momentum_drift(solution, coordinate: int = 0) -> Dict[str, float]:
    """Drift of the generalized momentum ``p_k = dL/dv_k (q_i, v_i)`` at the stored nodes.

    Returns ``{"abs": max_i |p_k(t_i) - p_k(t_0)|, "rel": abs / max_i ||p(t_i)||_inf,
    "ends": |p_k(tf) - p_k(0)|}``. ``v`` are the stored node velocities (``D q`` for the
    collocation methods, the ``V`` unknowns for ``ode``, the step slopes for ``dmoc``).
    """
    p = np.asarray(solution.chain.momentum(solution.q, solution.v)).reshape(solution.q.shape)
    pk = p[:, coordinate]
    drift = float(np.max(np.abs(pk - pk[0])))
    scale = float(np.max(np.abs(p)))
    return {"abs": drift, "rel": drift / scale if scale > 0 else drift, "ends": float(abs(pk[-1] - pk[0]))}


def dmoc_momentum_drift(solution, coordinate: int = 0) -> Dict[str, float]:
    """Drift of DMOC's discrete momentum ``L_v(q_{k+1/2}, (q_{k+1} - q_k)/h)`` over the steps.

    For a cyclic coordinate with no force, the forced discrete Euler–Lagrange row is
    ``D2 L_d(q_{k-1}, q_k) + D1 L_d(q_k, q_{k+1}) = L_v(mid_{k-1}) - L_v(mid_k) = 0``
    (Ober-Blöbaum et al. 2011, discrete Noether): this, not ``L_v`` at the nodes, is conserved.
    Same keys as :func:`momentum_drift`.
    """
    q, v = solution.q, solution.v
    mid = 0.5 * (q[0::2] + q[1::2])
    p = np.asarray(solution.chain.momentum(mid, v[0::2])).reshape(mid.shape)
    pk = p[:, coordinate]
    drift = float(np.max(np.abs(pk - pk[0])))
    scale = float(np.max(np.abs(p)))
    return {"abs": drift, "rel": drift / scale if scale > 0 else drift, "ends": float(abs(pk[-1] - pk[0]))}


# --------------------------------------------------------------------------------------------
# Simulation mode (docs/theory.md §6)
# --------------------------------------------------------------------------------------------

def simulate_step(chain, q0: Sequence[float], p0: Sequence[float], u: Any, h: float, *, n: int = 8,
                  metric: str = "quadrature", method: str = "pmoc", grid: str = "chebyshev-lobatto",
                  quadrature_points: Optional[int] = None) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of length ``h`` of a PMOC scheme with fixed control (Rust: ``transcription::simulate``).

    Given ``q_0`` and the momentum ``p_0``, solves the rows whose test functions vanish at
    ``t = h`` for ``q_1 .. q_{N-1}`` (Newton, exact Jacobian) and returns ``(q_h, p_h, dPhi)``,
    ``dPhi`` the ``(2d, 2d)`` Jacobian of ``(q_0, p_0) -> (q_h, p_h)`` (implicit differentiation).

    Parameters
    ----------
    chain : pmoc_rs.Chain
    q0, p0 : (d,)
    u : float, (d,) or (n, d)
        Generalized forces at every joint: constant, or at the grid nodes.
    h : float
    n : int
        Nodes of the (Lobatto) grid.
    metric : {"gauss", "lobatto", "quadrature"}
        The metric of the ``pmoc`` rows (ignored by ``galerkin``).
    method : {"pmoc", "galerkin"}
    grid : {"chebyshev-lobatto", "legendre-lobatto"}
    quadrature_points : int, optional
        Gauss–Legendre points of ``galerkin`` (default ``ceil(3n/2)``).
    """
    from pmoc_rs import _core

    d = int(chain.n_links)
    ua = np.asarray(u, dtype=float)
    if ua.ndim == 0 or ua.shape == (d,):
        ua = np.broadcast_to(ua, (n, d))
    if ua.shape != (n, d):
        raise InvalidInput(f"u has shape {np.shape(u)}, expected (), ({d},) or ({n}, {d})")
    _, qh, ph, jac, _, _ = _core.simulate_step(chain._core, [float(x) for x in np.ravel(q0)],
                                               [float(x) for x in np.ravel(p0)],
                                               np.ascontiguousarray(ua.reshape(-1)), float(h), int(n), grid,
                                               metric, method, quadrature_points)
    return np.asarray(qh), np.asarray(ph), np.asarray(jac).reshape(2 * d, 2 * d)


def symplectic_defect(jacobian: np.ndarray) -> float:
    """``max |dPhi^T J dPhi - J|`` with ``J = [[0, I], [-I, 0]]``."""
    m = jacobian.shape[0]
    d = m // 2
    J = np.block([[np.zeros((d, d)), np.eye(d)], [-np.eye(d), np.zeros((d, d))]])
    return float(np.max(np.abs(jacobian.T @ J @ jacobian - J)))


# --------------------------------------------------------------------------------------------
# Residual profile (for refinement)
# --------------------------------------------------------------------------------------------

def bound_violation_profile(solution, n_check: int = N_CHECK, at: bool = False):
    """Per segment, the worst violation of the stored problem's box bounds and path constraints
    at the check times (``(K,)``; zeros without bounds); with ``at``, also the check time of each
    segment's worst violation of a box bound (``(K,)``, nan where no box bound is violated; path
    constraints are not located). Used by :mod:`pmoc_rs.refine` to split where it is."""
    pieces = _pieces(solution)
    tc, which = _check_times(pieces, n_check)
    ev = _evaluate(pieces, tc, which)
    over = np.zeros(tc.size)
    box = np.zeros(tc.size)
    for what, v in _violations(solution, ev):
        over = np.maximum(over, v)
        if what in ("q", "v", "u"):
            box = np.maximum(box, v)
    out = np.zeros(len(pieces))
    when = np.full(len(pieces), np.nan)
    for s in range(len(pieces)):
        pick = np.flatnonzero(which == s)
        if pick.size:
            out[s] = max(0.0, float(np.max(over[pick])))
            if float(np.max(box[pick])) > 0.0:
                when[s] = float(tc[pick[int(np.argmax(box[pick]))]])
    return (out, when) if at else out


def residual_profile(solution, n_check: int = N_CHECK) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The certificate's off-grid residual as a profile: ``(times, segment, rel)``.

    ``rel[i] = max_k |r_k(times[i])| / scale`` with the certificate's ``r`` and ``scale``
    (module notes); ``segment[i]`` is the index of the segment of ``times[i]``. Used by
    :mod:`pmoc_rs.refine` to split where the residual is largest.
    """
    pieces = _pieces(solution)
    tc, which = _check_times(pieces, n_check)
    ev = _evaluate(pieces, tc, which)
    r = _residual(solution.chain, ev["q"], ev["qd"], ev["qdd"], ev["u"])
    scale = float(np.max(np.abs(ev["u"])) + np.max(np.abs(_gravity(solution.chain, ev["q"]))))
    return tc, which, np.max(np.abs(r), axis=1) / (scale if scale > 0 else 1.0)
