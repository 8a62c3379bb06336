"""Tests of pm.Chain: closed forms, finite differences, conservation laws, bad input."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

import pmoc_rs as pm

RNG = np.random.default_rng(20240611)


# --- closed forms --------------------------------------------------------------------------
def spong(m, l1, lc, inertia, g, q, v):
    """Spong's two-link equations, theta_1 from the downward vertical (Tedrake, Underactuated
    Robotics, ch. 3): ``M q'' + C(q, v) v = tau_g(q) + u``. Returns ``M, C v, tau_g``."""
    c2, s1, s2, s12 = np.cos(q[1]), np.sin(q[0]), np.sin(q[1]), np.sin(q[0] + q[1])
    m11 = inertia[0] + inertia[1] + m[0] * lc[0] ** 2 + m[1] * (l1**2 + lc[1] ** 2 + 2 * l1 * lc[1] * c2)
    m12 = inertia[1] + m[1] * (lc[1] ** 2 + l1 * lc[1] * c2)
    m22 = inertia[1] + m[1] * lc[1] ** 2
    h = m[1] * l1 * lc[1] * s2
    cv = np.array([-2 * h * v[0] * v[1] - h * v[1] ** 2, h * v[0] ** 2])
    tau_g = np.array([-m[0] * g * lc[0] * s1 - m[1] * g * (l1 * s1 + lc[1] * s12), -m[1] * g * lc[1] * s12])
    return np.array([[m11, m12], [m12, m22]]), cv, tau_g


ACROBOTS = {
    "rods": pm.Chain.uniform_rods([1.0, 1.0], actuated=[False, True]),
    "rods-scaled": pm.Chain.uniform_rods([0.7, 1.3], actuated=[1], density=2.0, gravity=9.81),
    "general": pm.Chain([1.3, 0.8], [0.9, 1.4], [0.5, 0.45], [0.11, 0.07], "RR", actuated=[1], gravity=9.81),
}


@pytest.mark.parametrize("name", list(ACROBOTS))
def test_acrobot_matches_spong(name: str) -> None:
    c = ACROBOTS[name]
    if name.startswith("rods"):
        l = c.lengths
        assert np.allclose(c.masses, c.density * l) and np.allclose(c.com, l / 2)
        assert np.allclose(c.inertia, c.masses * l**2 / 12)
    n = 40
    q = RNG.uniform(-4, 4, (n, 2))
    v = RNG.uniform(-3, 3, (n, 2))
    u = RNG.uniform(-1, 1, (n, 2))
    M = c.mass_matrix(q)
    acc = c.forward_dynamics(q, v, u)
    d = c.derivatives(q, v)
    for i in range(n):
        Mr, cv, tg = spong(c.masses, c.lengths[0], c.com, c.inertia, c.gravity, q[i], v[i])
        np.testing.assert_allclose(M[i], Mr, rtol=1e-13, atol=1e-13)
        # Lq - Lvq v = tau_g - C v  (Lqv[a, b] = d2L/dq_a dv_b, so Lvq v = Lqv^T v)
        np.testing.assert_allclose(d["Lq"][i] - d["Lqv"][i].T @ v[i], tg - cv, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(acc[i], np.linalg.solve(Mr, u[i] + tg - cv), rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(d["Lvv"][i], Mr, rtol=1e-13, atol=1e-13)
    # single-state calls agree with the batch
    np.testing.assert_array_equal(c.mass_matrix(q[3]), M[3])
    np.testing.assert_array_equal(c.forward_dynamics(q[3], v[3], u[3]), acc[3])


def test_energy_and_momentum_closed_form_cart_pendulum() -> None:
    """Cart (mass mc) + pendulum (m, com lc, I): T = (mc+m) x'^2/2 + m lc cos(th) x' th' + (m lc^2 + I) th'^2/2."""
    mc, m, lc, I, g = 2.0, 0.7, 0.4, 0.03, 9.81
    c = pm.Chain([0.0, 1.0], [mc, m], [0.0, lc], [0.5, I], "PR", actuated=[0], gravity=g)
    q = RNG.uniform(-2, 2, (20, 2))
    v = RNG.uniform(-2, 2, (20, 2))
    x, th = q.T
    xd, thd = v.T
    T = 0.5 * (mc + m) * xd**2 + m * lc * np.cos(th) * xd * thd + 0.5 * (m * lc**2 + I) * thd**2
    V = -m * g * lc * np.cos(th)
    np.testing.assert_allclose(c.energy(q, v), T + V, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(c.lagrangian(q, v), T - V, rtol=1e-13, atol=1e-13)
    p = c.momentum(q, v)
    np.testing.assert_allclose(p[:, 0], (mc + m) * xd + m * lc * np.cos(th) * thd, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(p[:, 1], m * lc * np.cos(th) * xd + (m * lc**2 + I) * thd, rtol=1e-13, atol=1e-13)


# --- finite differences through the bindings ------------------------------------------------
FD_CHAINS = [
    (pm.Chain.uniform_rods([1.0, 0.5, 0.5], actuated=[2]), [1, 2]),
    (pm.Chain([0.0, 1.0, 0.6], [2.0, 1.0, 0.5], [0.0, 0.5, 0.3], [0.3, 0.08, 0.02], "PRR", actuated=[0]), [0, 2]),
    (pm.Chain([0.8, 0.3, 0.9], [1.0, 0.7, 0.9], [0.35, 0.1, 0.45], [0.05, 0.01, 0.07], "RPR", gravity=2.0), [1]),
]


def _lag_y(c: pm.Chain, design: list, y: np.ndarray) -> float:
    n = c.n_links
    lengths = c.lengths.copy()
    lengths[design] = y[2 * n :]
    return c.with_lengths(lengths).lagrangian(y[:n], y[n : 2 * n]) if c.density is not None else _general(
        c, lengths
    ).lagrangian(y[:n], y[n : 2 * n])


def _general(c: pm.Chain, lengths: np.ndarray) -> pm.Chain:
    return pm.Chain(lengths, c.masses, c.com, c.inertia, c.joint_types, c.actuated, c.gravity)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.mark.parametrize("k", range(len(FD_CHAINS)))
def test_derivatives_match_central_differences(k: int) -> None:
    c, design = FD_CHAINS[k]
    n, n_p = c.n_links, len(design)
    ny = 2 * n + n_p
    h = 1e-5
    worst = {"grad": 0.0, "hess": 0.0, "third": 0.0, "design": 0.0}
    for _ in range(4):
        q, v = RNG.uniform(-2, 2, n), RNG.uniform(-2, 2, n)
        p = RNG.uniform(0.3, 1.4, n_p)
        w = RNG.uniform(-1, 1, ny)
        y = np.concatenate([q, v, p])
        L, g, H = c.second_order(q, v, design, p)
        assert abs(L - _lag_y(c, design, y)) < 1e-13
        E = np.eye(ny) * h
        fd_g = np.array([(_lag_y(c, design, y + e) - _lag_y(c, design, y - e)) / (2 * h) for e in E])
        grads = [c.second_order((y + s * e)[:n], (y + s * e)[n : 2 * n], design, (y + s * e)[2 * n :])[1] for e in E for s in (1, -1)]
        fd_H = np.array([(grads[2 * b] - grads[2 * b + 1]) / (2 * h) for b in range(ny)]).T
        T = c.third_contracted(q, v, w, design, p)
        yp, ym = y + h * w, y - h * w
        fd_T = (c.second_order(yp[:n], yp[n : 2 * n], design, yp[2 * n :])[2] - c.second_order(ym[:n], ym[n : 2 * n], design, ym[2 * n :])[2]) / (2 * h)
        worst["grad"] = max(worst["grad"], _rel(g, fd_g))
        worst["hess"] = max(worst["hess"], _rel(H, fd_H))
        worst["third"] = max(worst["third"], _rel(T, fd_T))
        worst["design"] = max(worst["design"], _rel(H[:, 2 * n :], fd_H[:, 2 * n :]), _rel(g[2 * n :], fd_g[2 * n :]))
        # the dict's blocks are the same numbers
        d = c.derivatives(q, v, design, p)
        np.testing.assert_array_equal(d["Lqv"], H[:n, n : 2 * n])
        np.testing.assert_array_equal(d["Lvp"], H[n : 2 * n, 2 * n :])
        np.testing.assert_array_equal(d["Lp"], g[2 * n :])
        np.testing.assert_array_equal(d["Lpp"], H[2 * n :, 2 * n :])
    print(f"FD relative errors ({c.joint_types}, design {design}):", {k: f"{e:.1e}" for k, e in worst.items()})
    assert max(worst.values()) <= 1e-7, worst


def test_third_contracted_batched_matches_single() -> None:
    c, design = FD_CHAINS[0]
    ny = 2 * c.n_links + len(design)
    q, v, w = RNG.uniform(-2, 2, (5, 3)), RNG.uniform(-2, 2, (5, 3)), RNG.uniform(-1, 1, (5, ny))
    T = c.third_contracted(q, v, w, design)
    assert T.shape == (5, ny, ny)
    np.testing.assert_array_equal(T[2], c.third_contracted(q[2], v[2], w[2], design))


# --- conservation laws ----------------------------------------------------------------------
def _simulate(c: pm.Chain, q0, v0, tf: float):
    n = c.n_links
    u = np.zeros(n)

    def rhs(t, x):
        return np.concatenate([x[n:], c.forward_dynamics(x[:n], x[n:], u)])

    sol = solve_ivp(rhs, (0, tf), np.concatenate([q0, v0]), method="DOP853", rtol=1e-12, atol=1e-12, dense_output=False)
    assert sol.success
    return sol.y[:n].T, sol.y[n:].T


def test_energy_conserved_unforced_three_link() -> None:
    c = pm.Chain.uniform_rods([1.0, 0.5, 0.5], actuated=[2])
    q, v = _simulate(c, np.array([2.0, -1.0, 0.5]), np.array([0.3, -0.2, 0.8]), 20.0)
    E = c.energy(q, v)
    drift = float(np.max(np.abs(E - E[0])) / abs(E[0]))
    print(f"3-link energy drift over 20 time units (DOP853, rtol 1e-12): {drift:.2e}; |E0| = {abs(E[0]):.3f}")
    assert drift <= 1e-9
    # it really moved (the test could fail): the angles swept a wide range
    assert np.ptp(q[:, 0]) > 1.0


def test_free_cart_horizontal_momentum_conserved() -> None:
    """PRR with an unactuated cart: x is cyclic, so p_x = Lv_x = total horizontal momentum is constant."""
    mc, m, lc, I, l = 1.5, [0.8, 0.5], [0.5, 0.3], [0.07, 0.02], [1.0, 0.6]
    c = pm.Chain([0.0] + l, [mc] + m, [0.0] + lc, [0.2] + I, "PRR", actuated=[False, True, True])
    q, v = _simulate(c, np.array([0.0, 2.5, -1.0]), np.array([0.4, 0.0, 1.5]), 20.0)
    px = c.momentum(q, v)[:, 0]
    # independent: sum of m_i * horizontal com velocity
    x, t1, t2 = q.T
    xd, w1, w2 = v.T
    p_ref = mc * xd + m[0] * (xd + lc[0] * np.cos(t1) * w1) + m[1] * (
        xd + l[0] * np.cos(t1) * w1 + lc[1] * np.cos(t1 + t2) * (w1 + w2)
    )
    np.testing.assert_allclose(px, p_ref, rtol=1e-13, atol=1e-13)
    var = float(np.max(np.abs(px - px[0])) / np.max(np.abs(p_ref)))
    print(f"free cart: horizontal momentum variation {var:.2e} (p_x = {px[0]:.6f}); cart moved {np.ptp(x):.3f}")
    assert var <= 1e-9
    assert np.ptp(xd) > 0.1  # the cart velocity changes, only the momentum is constant


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.05, 3.0), min_size=1, max_size=6),
    st.integers(0, 2**31),
    st.booleans(),
)
def test_mass_matrix_spd(lengths, seed, rods) -> None:
    n = len(lengths)
    rng = np.random.default_rng(seed)
    if rods:
        c = pm.Chain.uniform_rods(lengths, density=float(rng.uniform(0.1, 5)))
    else:
        jt = "".join(rng.choice(["R", "P"], n))
        c = pm.Chain(lengths, rng.uniform(0.1, 3, n), rng.uniform(0.05, 1.0, n) * np.array(lengths), rng.uniform(0.01, 1, n), jt)
    q = rng.uniform(-6, 6, (8, n))
    M = c.mass_matrix(q)
    np.testing.assert_array_equal(M, np.swapaxes(M, 1, 2))
    ev = np.linalg.eigvalsh(M)
    assert np.all(ev > 0), ev


# --- objects and bad input ------------------------------------------------------------------
def test_pickle_and_fields_round_trip() -> None:
    for c in [*ACROBOTS.values(), *(c for c, _ in FD_CHAINS)]:
        c2 = pickle.loads(pickle.dumps(c))
        assert c2 == c and c2.density == c.density and c2.joint_types == c.joint_types
        c3 = pm.Chain.from_dict({k: v for k, v in c.to_dict().items() if k != "density"})
        np.testing.assert_array_equal(c3.masses, c.masses)
        np.testing.assert_array_equal(c3.actuated, c.actuated)
    with pytest.raises(AttributeError):
        ACROBOTS["rods"].gravity = 2.0  # type: ignore[misc]


def test_defaults_and_with_lengths() -> None:
    c = pm.Chain.uniform_rods([1.0, 0.5, 0.5])
    assert c.actuated.all() and c.joint_types == "RRR" and c.n_links == 3 and c.gravity == 1.0
    c2 = c.with_lengths([1.0, 0.3, 0.7])
    np.testing.assert_allclose(c2.masses, [1.0, 0.3, 0.7])
    np.testing.assert_allclose(c2.inertia, np.array([1.0, 0.3, 0.7]) ** 3 / 12)
    assert pm.Chain.uniform_rods([1, 1], actuated=[]).actuated.tolist() == [False, False]
    assert pm.Chain.uniform_rods([1, 1], actuated=[1]).actuated.tolist() == [False, True]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(lengths=[1.0, 0.0]), r"lengths\[1\] = 0"),
        (dict(lengths=[1.0, -0.5]), r"lengths\[1\] = -0.5"),
        (dict(lengths=[1.0, np.nan]), r"lengths\[1\] = NaN"),
        (dict(masses=[1.0, 0.0]), r"masses\[1\] = 0"),
        (dict(masses=[-1.0, 1.0]), r"masses\[0\] = -1"),
        (dict(inertia=[0.1, -0.2]), r"inertia\[1\] = -0.2"),
        (dict(com=[0.5]), r"com has 1 entries"),
        (dict(joint_types="RX"), r"joint_types\[1\] = 'X'"),
        (dict(joint_types="RRR"), r"joint_types has 3 entries"),
        (dict(actuated=[True]), r"actuated has 1 entries"),
        (dict(actuated=[5]), r"actuated joint index 5"),
        (dict(gravity=np.inf), r"gravity = inf"),
        (dict(joint_types="PR", lengths=[-0.1, 1.0]), r"lengths\[0\] = -0.1"),
    ],
)
def test_bad_chain_input(kwargs, match) -> None:
    args = dict(lengths=[1.0, 1.0], masses=[1.0, 1.0], com=[0.5, 0.5], inertia=[0.1, 0.1], joint_types="RR")
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        pm.Chain(**args)


def test_bad_state_input() -> None:
    c = ACROBOTS["rods"]
    with pytest.raises(ValueError, match=r"q has shape \(3,\)"):
        c.mass_matrix([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"v has shape"):
        c.energy(np.zeros((4, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"q\[1\] = NaN"):
        c.lagrangian([0.0, np.nan], [0.0, 0.0])
    with pytest.raises(ValueError, match=r"u has shape"):
        c.forward_dynamics([0.0, 0.0], [0.0, 0.0], [0.0])
    with pytest.raises(ValueError, match=r"w has shape"):
        c.third_contracted([0.0, 0.0], [0.0, 0.0], [0.0] * 3)
    with pytest.raises(ValueError, match=r"design\[0\] = 7"):
        c.derivatives([0.0, 0.0], [0.0, 0.0], design=[7])
    with pytest.raises(ValueError, match=r"lengths\[0\] = 0"):
        pm.Chain.uniform_rods([0.0, 1.0])
    with pytest.raises(ValueError, match=r"density = -1"):
        pm.Chain.uniform_rods([1.0, 1.0], density=-1.0)
    with pytest.raises(ValueError, match=r"lengths\[1\] = -1"):
        c.with_lengths([1.0, -1.0])
    # a rod whose mass or inertia underflows (or overflows) would make M singular (or infinite)
    with pytest.raises(ValueError, match=r"lengths\[0\] = 5e-324 at density = 1e-8"):
        pm.Chain.uniform_rods([5e-324], density=1e-8)
    with pytest.raises(ValueError, match=r"lengths\[1\] = 1e-110 .* positive normal floats"):
        pm.Chain.uniform_rods([1.0, 1e-110])
    with pytest.raises(ValueError, match=r"lengths\[0\] = 1e110"):
        pm.Chain.uniform_rods([1e110])
    with pytest.raises(ValueError, match=r"lengths\[1\] = 1e-200"):
        pm.Chain.uniform_rods([1.0, 1.0]).with_lengths([1.0, 1e-200])


def test_singular_mass_matrix_is_an_error() -> None:
    # a point mass at the pivot on the last link with no inertia: M is singular
    c = pm.Chain([1.0, 1.0], [1.0, 1.0], [0.5, 0.0], [0.1, 0.0], "RR")
    with pytest.raises(pm.ConvergenceError, match="mass matrix"):
        c.forward_dynamics([0.1, 0.2], [0.0, 0.0], [0.0, 0.0])


def test_forward_dynamics_overflow_is_bad_input_not_a_singular_matrix() -> None:
    """A state so large that the mass matrix's derivatives overflow (fuzz: v = 1.8e308) is a
    ValueError naming the node, not a SingularMatrixError."""
    c = pm.Chain.uniform_rods([1e100], actuated=[True], density=5e-324, gravity=2.5)
    with pytest.raises(pm.InvalidInput, match="forward dynamics at node 0 overflow"):
        c.forward_dynamics([-1.0157], [1.7976931348623157e308], [1.7976931348623157e308])
    assert np.all(np.isfinite(c.forward_dynamics([-1.0], [1.0], [0.5])))
