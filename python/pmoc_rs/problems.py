"""The library's problem presets and their initial guesses.

``get(name)`` builds a :class:`~pmoc_rs.problem.Problem`; ``initial_guess(problem, spec)`` builds
a grid-free :class:`~pmoc_rs.problem.Guess` for it. The paper's three problems (``acrobot``,
``3crobot``, ``3crobot-l``) are pinned in ``docs/problems.md``: they are this library's reading of the
paper (which does not give every parameter), not the paper's own data.

Presets
-------
All chains are uniform slender rods of density 1 (``m_i = l_i``, centre of mass at ``l_i / 2``,
``I_i = m_i l_i^2 / 12``) under ``g = 1`` along ``-y``; all problems minimize
``integral_0^tf |u_act|^2 dt`` with ``tf`` free in ``[1, 10]``, start at rest hanging down and end
at rest upright (``q(0) = 0``, ``v(0) = 0``, ``q(tf) = (pi, 0, ..., 0)``, ``v(tf) = 0``).

============================ ============================ =========================================
name                         links                        actuation / design
============================ ============================ =========================================
``acrobot``                  ``(1, 1)``                   joint 2 (the elbow)
``3crobot``                  ``(1, 0.5, 0.5)``            joint 3 (farthest from the ground)
``3crobot-l``                ``(1, l2, l3)``              joint 3; ``l2, l3`` in ``[0.05, 0.95]``,
                                                          ``l2 + l3 = 1``, starting at ``(0.5, 0.5)``
``pendulum``                 ``(1,)``                     joint 1
``cart-double-pendulum``     cart + ``(1, 1)``, "PRR"     both revolute joints; the cart is passive
``chain-N`` (N = 2..10)      ``N`` rods of length 1       every joint (fully actuated)
============================ ============================ =========================================

``cart-double-pendulum`` follows the prismatic convention of ``rust/src/mechanics/chain.rs``: the
base joint is a carriage (length 0, centre of mass 0, mass 1, inertia 0) sliding along ``+x``
on a frictionless rail, ``q = (x, theta_1, theta_2)`` with ``theta_1`` the first rod's angle from
the downward vertical and ``theta_2`` relative. Its goal is ``q(tf) = (0, pi, 0)`` at rest: the
pendulum swings up and the cart returns to ``x = 0``.

``chain-N`` is fully actuated on purpose: it is a scaling benchmark (cost of one NLP as the
number of links grows), and full actuation keeps it well posed and easy for every method.

Initial guesses (``spec``)
--------------------------
``"paper"``
    ``acrobot``: the acrobot simulated from rest under the elbow torque
    ``tau(t) = a sin(omega t)`` for ``0 <= t <= tf0``, with ``a = PAPER_ACROBOT_AMPLITUDE = 0.2``
    (40 % of the elbow's largest static gravity torque ``m_2 g l_2 / 2 = 0.5``: large enough to
    swing both links, small enough that the elbow does not flip over), ``omega =
    PAPER_ACROBOT_OMEGA = 0.86`` (the lower natural frequency of the acrobot linearized about
    hanging rest, 0.8557 rounded; ``tests/test_problems.py`` recomputes it from ``pm.Chain``), and
    ``tf0 = 2 pi / omega`` (one forcing period, so the torque vanishes at both ends).
    ``3crobot``, ``3crobot-l``: a *fully actuated* copy of the chain, simulated from rest with a
    constant torque ``u_1 = c`` on joint 1 and ``u_j = -kp q_j - kd v_j`` holding joints 2, 3
    near 0 (``kp = PAPER_3CROBOT_KP = 10``, ``kd = PAPER_3CROBOT_KD = 2``), where ``c`` is the
    largest static gravity torque of the straightened chain about the pivot,
    ``c = g sum_i m_i (sum_{j<i} l_j + l_i/2)`` (= 2 for the start lengths), so the chain rotates
    over the top. The simulation stops when ``theta_1`` first reaches ``pi`` (about 3.96 time
    units), ``tf0`` is that time clipped into ``tf_bounds`` (the upper bound if it never does).
    The guess is the simulated ``q, v`` and the joint-3 PD torque as ``u`` (joints 1, 2 zero):
    infeasible on purpose, as in the paper.
    Other problems: no paper guess exists; ``"paper"`` falls back to ``"linear"`` (the guess's
    ``source`` says so).
    Simulations use ``scipy.integrate.solve_ivp`` (DOP853, ``rtol = 1e-10``, ``atol = 1e-12``)
    on ``pm.Chain.forward_dynamics``; ``Guess.q, v, u`` are evaluated from its dense output.
``"rest"``
    ``q = q0`` (free entries as for ``linear``), ``v = 0``, ``u = 0``, ``tf`` the upper bound:
    staying at the start. It satisfies the equations of motion when the start is an equilibrium
    at rest (hanging down): the first step of the ``soft-goal`` route.
``"linear"``
    ``q`` linear from ``q0`` to ``qf``, ``v`` its constant slope, ``u = 0``, ``tf = 5`` clipped
    into ``tf_bounds``, ``params`` the chain's lengths of the design links.
``"random:SEED"``
    ``numpy.random.default_rng(SEED)`` perturbation of ``linear``: ``q`` plus three sine modes
    ``c_jk sin(k pi t / tf)`` (``k = 1, 2, 3``, ``c_jk`` uniform in ``[-0.5/k, 0.5/k]``, zero at both
    ends, so the boundary values are kept), ``u`` on the actuated joints the cosine series
    ``sum_{k=0}^{2} b_jk cos(k pi t / tf)`` with ``b_jk`` uniform in ``[-0.5, 0.5]``, ``tf`` the
    linear one times ``exp(U[-0.3, 0.3])`` clipped into ``tf_bounds``, ``params`` perturbed by up to
    25 % of their bound range, projected onto the design equalities and pulled back inside the
    bounds along the segment to the (feasible) start lengths.
a :class:`~pmoc_rs.Solution`, or the path of a solution ``.npz``
    ``Solution.as_guess()``: the solution's polynomial interpolants (any ``n`` and grid).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from typing import Callable, Dict, List, Sequence, Tuple, Union

import numpy as np

from pmoc_rs.errors import InvalidInput
from pmoc_rs.chain import Chain
from pmoc_rs.problem import Guess, Problem

__all__ = [
    "get",
    "names",
    "initial_guess",
    "parse_guess_spec",
    "GUESS_FORMS",
    "PAPER_ACROBOT_AMPLITUDE",
    "PAPER_ACROBOT_OMEGA",
    "PAPER_3CROBOT_KP",
    "PAPER_3CROBOT_KD",
]

#: Amplitude ``a`` of the elbow torque ``a sin(omega t)`` of the acrobot's paper guess.
PAPER_ACROBOT_AMPLITUDE = 0.2
#: ``omega``: the lower natural frequency of the hanging acrobot (0.8557), rounded.
PAPER_ACROBOT_OMEGA = 0.86
#: Proportional gain holding joints 2 and 3 of the 3crobot's fully actuated copy near 0.
PAPER_3CROBOT_KP = 10.0
#: Damping gain of the same controller.
PAPER_3CROBOT_KD = 2.0

_LINEAR_TF = 5.0
_SIM_RTOL = 1e-10
_SIM_ATOL = 1e-12
#: Right-hand-side evaluations after which a guess simulation gives up (a preset's own guess
#: needs ~2e4; a custom chain under the preset's guess can be stiff enough to never finish).
_SIM_MAX_CALLS = 200_000
_CHAIN_N = range(2, 11)

#: The accepted forms of ``spec`` (for error messages and ``--help``).
GUESS_FORMS = "'paper', 'linear', 'rest', 'random:SEED' (SEED a non-negative integer), a Solution, or the path of a solution .npz"


# --------------------------------------------------------------------------------------------
# Problems
# --------------------------------------------------------------------------------------------

def _rods(lengths: Sequence[float], actuated: Sequence[bool]):
    return Chain.uniform_rods(list(map(float, lengths)), actuated=list(map(bool, actuated)),
                                     density=1.0, gravity=1.0)


def _swing_up(name: str, chain, description: str, **kw) -> Problem:
    d = int(chain.n_links)
    qf = np.zeros(d)
    qf[0] = math.pi
    return Problem(name=name, chain=chain, q0=np.zeros(d), v0=np.zeros(d), qf=qf, vf=np.zeros(d),
                   tf_bounds=(1.0, 10.0), description=description, preset=name, **kw)


def _acrobot() -> Problem:
    return _swing_up("acrobot", _rods([1.0, 1.0], [False, True]),
                     "Acrobot: two unit rods, elbow actuated, swing-up from hanging to upright.")


def _3crobot() -> Problem:
    return _swing_up("3crobot", _rods([1.0, 0.5, 0.5], [False, False, True]),
                     "3crobot: rods (1, 0.5, 0.5), last joint actuated, swing-up.")


def _3crobot_l() -> Problem:
    return _swing_up("3crobot-l", _rods([1.0, 0.5, 0.5], [False, False, True]),
                     "3crobot with design lengths l2 + l3 = 1, each in [0.05, 0.95].",
                     design=(1, 2), design_bounds=((0.05, 0.95), (0.05, 0.95)),
                     design_equalities=(((1.0, 1.0), 1.0),))


def _pendulum() -> Problem:
    return _swing_up("pendulum", _rods([1.0], [True]), "Single unit rod, actuated, swing-up.")


def _cart_double_pendulum() -> Problem:
    # Prismatic base joint = carriage: length 0, com 0, mass 1, inertia 0 (chain.rs conventions).
    chain = Chain([0.0, 1.0, 1.0], [1.0, 1.0, 1.0], [0.0, 0.5, 0.5], [0.0, 1.0 / 12.0, 1.0 / 12.0],
                        joint_types="PRR", actuated=[False, True, True], gravity=1.0)
    qf = np.array([0.0, math.pi, 0.0])
    return Problem(name="cart-double-pendulum", chain=chain, q0=np.zeros(3), v0=np.zeros(3), qf=qf,
                   vf=np.zeros(3), tf_bounds=(1.0, 10.0), preset="cart-double-pendulum",
                   description="Passive cart (mass 1) on a horizontal rail carrying an actuated "
                               "double pendulum of unit rods; swing-up, cart back at x = 0.")


def _chain_n(n: int) -> Problem:
    return _swing_up(f"chain-{n}", _rods([1.0] * n, [True] * n),
                     f"{n} unit rods, every joint actuated, swing-up (scaling benchmark).")


_BUILDERS: Dict[str, Callable[[], Problem]] = {
    "acrobot": _acrobot,
    "3crobot": _3crobot,
    "3crobot-l": _3crobot_l,
    "pendulum": _pendulum,
    "cart-double-pendulum": _cart_double_pendulum,
}
for _n in _CHAIN_N:
    _BUILDERS[f"chain-{_n}"] = (lambda n: (lambda: _chain_n(n)))(_n)


def load(path: Union[str, "os.PathLike[str]"]) -> Problem:
    """A problem file (TOML; schema in :mod:`pmoc_rs.problem_file`) as a :class:`Problem`."""
    from pmoc_rs.problem_file import load as _load

    return _load(path)


def dump(problem: Problem, path: Union[str, "os.PathLike[str]"]) -> None:
    """Write ``problem`` as a problem file (TOML) that :func:`load` reads back."""
    from pmoc_rs.problem_file import dump as _dump

    _dump(problem, path)


def resolve(spec: Union[Problem, str, "os.PathLike[str]"]) -> Problem:
    """A Problem, a preset name, or the path of a problem file (``.toml``) as a Problem."""
    if isinstance(spec, Problem):
        return spec
    if isinstance(spec, os.PathLike) or (isinstance(spec, str) and spec.endswith(".toml")):
        return load(spec)
    if isinstance(spec, str):
        return get(spec)
    raise InvalidInput(f"problem must be a Problem, a preset name or a problem file (.toml), got {spec!r}")


def names() -> List[str]:
    """The names :func:`get` accepts, the paper's three first."""
    return list(_BUILDERS)


def get(name: str) -> Problem:
    """The preset problem called ``name`` (see the module docstring and ``docs/problems.md``).

    A new :class:`Problem` (with a new chain) is built on every call.

    Raises
    ------
    ValueError
        If ``name`` is not one of :func:`names`.
    """
    if not isinstance(name, str) or name not in _BUILDERS:
        raise InvalidInput(f"unknown problem {name!r}; valid names: {', '.join(names())}")
    return _BUILDERS[name]()


# --------------------------------------------------------------------------------------------
# Guess building blocks (callables of an array of times -> (m, d))
# --------------------------------------------------------------------------------------------

def _times(t) -> Tuple[np.ndarray, tuple]:
    arr = np.asarray(t, dtype=float)
    return arr.reshape(-1), arr.shape


class _Affine:
    """``t -> a + b t`` per coordinate."""

    def __init__(self, a: np.ndarray, b: np.ndarray) -> None:
        self.a, self.b = np.asarray(a, float), np.asarray(b, float)

    def __call__(self, t) -> np.ndarray:
        x, shape = _times(t)
        return (self.a + np.outer(x, self.b)).reshape(shape + self.a.shape)


class _SineSeries:
    """``t -> base(t) + sum_k C[k-1] * f(k pi t / tf)`` with ``f`` = sin, or its time derivative."""

    def __init__(self, base: Callable, coeffs: np.ndarray, tf: float, derivative: bool = False,
                 cosine: bool = False) -> None:
        self.base, self.coeffs, self.tf = base, np.asarray(coeffs, float), float(tf)
        self.derivative, self.cosine = derivative, cosine

    def __call__(self, t) -> np.ndarray:
        x, shape = _times(t)
        n_modes = self.coeffs.shape[0]
        k = np.arange(n_modes) if self.cosine else np.arange(1, n_modes + 1)
        arg = np.outer(x, k) * (math.pi / self.tf)
        if self.cosine:
            basis = -np.sin(arg) * (k * math.pi / self.tf) if self.derivative else np.cos(arg)
        else:
            basis = np.cos(arg) * (k * math.pi / self.tf) if self.derivative else np.sin(arg)
        out = basis @ self.coeffs
        if self.base is not None:
            out = out + self.base(x)
        return out.reshape(shape + (self.coeffs.shape[1],))


class _Dense:
    """Rows ``rows`` of a ``solve_ivp`` dense output (state ``(q, v)``), as ``t -> (m, len(rows))``."""

    def __init__(self, dense, rows: slice) -> None:
        self.dense, self.rows = dense, rows

    def __call__(self, t) -> np.ndarray:
        x, shape = _times(t)
        y = np.asarray(self.dense(x))[self.rows].T
        return y.reshape(shape + (y.shape[1],))


class _Map:
    """``t -> f(t)`` for a vectorized ``f`` of an array ``(m,)`` giving ``(m, d)``."""

    def __init__(self, f: Callable[[np.ndarray], np.ndarray], d: int) -> None:
        self.f, self.d = f, d

    def __call__(self, t) -> np.ndarray:
        x, shape = _times(t)
        return np.asarray(self.f(x), float).reshape(shape + (self.d,))


def _linear_tf(problem: Problem) -> float:
    lo, hi = problem.tf_bounds
    return float(min(max(_LINEAR_TF, lo), hi))


def _ends(problem: Problem) -> Tuple[np.ndarray, np.ndarray]:
    """Start and goal for the straight-line guesses; a free end takes the other end's value (0 if
    both are free)."""
    q0 = np.where(np.isnan(problem.q0), np.where(np.isnan(problem.qf), 0.0, problem.qf), problem.q0)
    qf = np.where(np.isnan(problem.qf), q0, problem.qf)
    return q0, qf


def _linear(problem: Problem) -> Guess:
    tf = _linear_tf(problem)
    q0, qf = _ends(problem)
    slope = (qf - q0) / tf
    d = problem.n_links
    return Guess(tf=tf, params=problem.design_values(), q=_Affine(q0, slope),
                 v=_Affine(slope, np.zeros(d)), u=_Affine(np.zeros(d), np.zeros(d)), source="linear")


def _rest(problem: Problem) -> Guess:
    q0, _ = _ends(problem)
    zero = np.zeros(problem.n_links)
    return Guess(tf=float(problem.tf_bounds[1]), params=problem.design_values(), q=_Affine(q0, zero),
                 v=_Affine(zero, zero), u=_Affine(zero, zero), source="rest")


def _project_design(problem: Problem, p: np.ndarray, base: np.ndarray) -> np.ndarray:
    """``p`` projected onto ``{C p = r}`` then pulled toward ``base`` until inside the bounds."""
    if problem.design_equalities:
        C = np.array([c for c, _ in problem.design_equalities])
        r = np.array([b for _, b in problem.design_equalities])
        p = p - C.T @ np.linalg.lstsq(C @ C.T, C @ p - r, rcond=None)[0]
    lo = np.array([a for a, _ in problem.design_bounds])
    hi = np.array([b for _, b in problem.design_bounds])
    if np.all((base >= lo) & (base <= hi)):
        step = p - base
        s = 1.0
        for i in np.flatnonzero(step):
            limit = (hi[i] - base[i]) / step[i] if step[i] > 0 else (lo[i] - base[i]) / step[i]
            s = min(s, limit)
        return base + s * step
    return np.clip(p, lo, hi)


def _random(problem: Problem, seed: int) -> Guess:
    rng = np.random.default_rng(seed)
    d = problem.n_links
    lo, hi = problem.tf_bounds
    tf = float(np.clip(_linear_tf(problem) * math.exp(rng.uniform(-0.3, 0.3)), lo, hi))
    n_modes = 3
    amp = 0.5 / np.arange(1, n_modes + 1)
    cq = rng.uniform(-1.0, 1.0, size=(n_modes, d)) * amp[:, None]
    cu = rng.uniform(-0.5, 0.5, size=(n_modes, d)) * problem.actuated[None, :]
    base = problem.design_values()
    p = base
    if problem.design:
        span = np.array([b - a for a, b in problem.design_bounds])
        p = _project_design(problem, base + rng.uniform(-0.25, 0.25, size=base.shape) * span, base)
    q0, qf = _ends(problem)
    slope = (qf - q0) / tf
    q_lin = _Affine(q0, slope)
    v_lin = _Affine(slope, np.zeros(d))
    return Guess(tf=tf, params=p, q=_SineSeries(q_lin, cq, tf), v=_SineSeries(v_lin, cq, tf, derivative=True),
                 u=_SineSeries(None, cu, tf, cosine=True), source=f"random:{seed}")


# --------------------------------------------------------------------------------------------
# Paper guesses: simulations
# --------------------------------------------------------------------------------------------

def _simulate(chain, force: Callable[[float, np.ndarray, np.ndarray], np.ndarray], tf: float,
              events=None):
    """Integrate ``q'' = forward_dynamics(q, v, force(t, q, v))`` from rest (DOP853)."""
    from scipy.integrate import solve_ivp

    d = int(chain.n_links)

    calls = [0]

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        calls[0] += 1
        if calls[0] > _SIM_MAX_CALLS:
            raise InvalidInput(f"the paper guess's simulation did not finish within {_SIM_MAX_CALLS} evaluations "
                               f"(stiff or violent dynamics at t = {t:.4g}); use guess='linear' or 'random:SEED'")
        q, v = y[:d], y[d:]
        a = np.asarray(chain.forward_dynamics(q, v, force(t, q, v)), dtype=float)
        return np.concatenate([v, a])

    sol = solve_ivp(rhs, (0.0, tf), np.zeros(2 * d), method="DOP853", rtol=_SIM_RTOL, atol=_SIM_ATOL,
                    dense_output=True, events=events)
    if sol.status < 0:
        raise RuntimeError(f"guess simulation failed: {sol.message}")
    return sol


def _paper_acrobot(problem: Problem) -> Guess:
    a, w = PAPER_ACROBOT_AMPLITUDE, PAPER_ACROBOT_OMEGA
    tf0 = 2.0 * math.pi / w
    d = problem.n_links
    elbow = np.zeros(d)
    elbow[1] = 1.0

    def force(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return elbow * (a * math.sin(w * t))

    sol = _simulate(problem.chain, force, tf0)
    tf = float(sol.t[-1])
    return Guess(tf=tf, params=problem.design_values(), q=_Dense(sol.sol, slice(0, d)),
                 v=_Dense(sol.sol, slice(d, 2 * d)),
                 u=_Map(lambda t: np.outer(a * np.sin(w * t), elbow), d), source="paper")


def _fully_actuated(chain):
    types = chain.joint_types
    types = types if isinstance(types, str) else "".join(types)
    return Chain(list(chain.lengths), list(chain.masses), list(chain.com), list(chain.inertia),
                    joint_types=types, actuated=[True] * int(chain.n_links), gravity=float(chain.gravity),
                    damping=chain.damping)


def _straight_gravity_torque(chain) -> float:
    """``g sum_i m_i (sum_{j<i} l_j + com_i)``: the largest static gravity torque of the straight chain."""
    lengths = np.asarray(chain.lengths, float)
    reach = np.concatenate([[0.0], np.cumsum(lengths)[:-1]]) + np.asarray(chain.com, float)
    return float(chain.gravity) * float(np.dot(np.asarray(chain.masses, float), reach))


def _paper_3crobot(problem: Problem) -> Guess:
    kp, kd = PAPER_3CROBOT_KP, PAPER_3CROBOT_KD
    chain = _fully_actuated(problem.chain)
    d = problem.n_links
    c = _straight_gravity_torque(problem.chain)
    lo, hi = problem.tf_bounds

    def force(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        f = -kp * q - kd * v
        f[0] = c
        return f

    def upright(t: float, y: np.ndarray) -> float:
        return y[0] - math.pi

    upright.terminal = True  # type: ignore[attr-defined]
    upright.direction = 1  # type: ignore[attr-defined]
    sol = _simulate(chain, force, hi, events=upright)
    tf = float(min(max(sol.t[-1], lo), hi))
    q, v = _Dense(sol.sol, slice(0, d)), _Dense(sol.sol, slice(d, 2 * d))
    last = np.zeros(d)
    last[d - 1] = 1.0

    def torque(t: np.ndarray) -> np.ndarray:
        return np.outer(-kp * q(t)[:, d - 1] - kd * v(t)[:, d - 1], last)

    return Guess(tf=tf, params=problem.design_values(), q=q, v=v, u=_Map(torque, d), source="paper")


_PAPER: Dict[str, Callable[[Problem], Guess]] = {
    "acrobot": _paper_acrobot,
    "3crobot": _paper_3crobot,
    "3crobot-l": _paper_3crobot,
}


# --------------------------------------------------------------------------------------------
# Dispatch
# --------------------------------------------------------------------------------------------

_RANDOM = re.compile(r"random:(.*)\Z", re.DOTALL)


def _from_solution(problem: Problem, sol) -> Guess:
    d = problem.n_links
    if sol.q.shape[1] != d:
        raise InvalidInput(f"guess solution of {sol.name!r} has {sol.q.shape[1]} coordinates, "
                           f"problem {problem.name!r} has {d}")
    g = sol.as_guess()
    if g.params.shape != (len(problem.design),):
        lengths = np.asarray(sol.chain.lengths, float)
        g = dataclasses.replace(g, params=lengths[list(problem.design)])
    return g


def parse_guess_spec(spec: Union[str, "os.PathLike[str]", object]) -> Tuple[str, object]:
    """Check a guess spec without building the guess: ``(kind, value)``.

    ``kind`` is ``"paper"``, ``"linear"``, ``"rest"``, ``"random"`` (value: the seed), ``"file"`` (value: the
    path; the file must exist) or ``"solution"`` (value: the :class:`~pmoc_rs.Solution`).
    Raises ``ValueError`` naming the bad spec (or seed) and listing the valid forms.
    """
    from pmoc_rs.solution import Solution

    if isinstance(spec, Solution):
        return "solution", spec
    if isinstance(spec, os.PathLike):
        spec = os.fspath(spec)
    if not isinstance(spec, str):
        raise InvalidInput(f"bad guess {spec!r}; valid forms: {GUESS_FORMS}")
    if spec in ("paper", "linear", "rest"):
        return spec, None
    m = _RANDOM.match(spec)
    if m:
        seed_text = m.group(1)
        if not re.fullmatch(r"[0-9]+", seed_text):
            raise InvalidInput(f"bad seed {seed_text!r} in guess {spec!r}: SEED must be a non-negative "
                               f"integer; valid forms: {GUESS_FORMS}")
        return "random", int(seed_text)
    if os.path.isfile(spec):
        return "file", spec
    if spec.endswith(".npz"):
        raise InvalidInput(f"guess file {spec!r} does not exist; valid forms: {GUESS_FORMS}")
    raise InvalidInput(f"bad guess {spec!r}; valid forms: {GUESS_FORMS}")


def has_paper_guess(problem: Problem) -> bool:
    """Whether the ``paper`` guess of ``problem`` is its own (else it falls back to ``linear``)."""
    return problem.preset in _PAPER and problem.n_links == get(problem.preset).n_links


def initial_guess(problem: Problem, spec: Union[str, "os.PathLike[str]", object] = "paper") -> Guess:
    """A deterministic, grid-free initial guess for ``problem`` (forms: module docstring).

    Parameters
    ----------
    problem : Problem
    spec : str, path or Solution
        ``"paper"``, ``"linear"``, ``"rest"``, ``"random:SEED"``, a :class:`~pmoc_rs.Solution`, or the path of a
        solution ``.npz`` written by :meth:`Solution.save`.

    Raises
    ------
    ValueError
        On an unknown spec or a bad seed (the message names it and lists the valid forms), an
        unreadable solution file, or a solution whose number of coordinates does not match.
    """
    from pmoc_rs.solution import load

    if not isinstance(problem, Problem):
        raise InvalidInput(f"problem must be a Problem, got {problem!r}")
    kind, value = parse_guess_spec(spec)
    if kind == "solution":
        return _from_solution(problem, value)
    if kind == "file":
        return _from_solution(problem, load(value))
    if kind == "random":
        return _random(problem, int(value))  # type: ignore[arg-type]
    if kind == "paper":
        builder = _PAPER.get(problem.preset or "")
        if builder is not None and problem.n_links != get(problem.preset).n_links:
            builder = None  # the preset's guess is for its own chain
        if builder is not None:
            return builder(problem)
        g = _linear(problem)
        return Guess(tf=g.tf, params=g.params, q=g.q, u=g.u, v=g.v,
                     source=f"linear (no paper guess for {problem.name!r}: not built from a preset with one)")
    if kind == "rest":
        return _rest(problem)
    return _linear(problem)
