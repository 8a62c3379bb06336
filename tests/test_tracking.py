"""Tracking (pmoc_rs.tracking): the linearization against finite differences, the Riccati solution
against a closed form, the controller's API, closed loops that converge where the open loop
diverges, saturation, sweeps and `pmoc track`.

`tests/data/acrobot-search-best.npz` is the certified acrobot optimum of `pmoc search acrobot --out
FILE` (cost 1.658478849, tf = 10, ode 17 x 24 nodes; certified again below)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import pmoc_rs as pm
from pmoc_rs import _core, tracking
from pmoc_rs.cli import main

DATA = Path(__file__).parent / "data"
ACROBOT = DATA / "acrobot-search-best.npz"


@pytest.fixture(scope="module")
def acrobot():
    return pm.load(ACROBOT)


@pytest.fixture(scope="module")
def acrobot_ctl(acrobot):
    return pm.stabilize(acrobot)


def _fd_jacobian(chain, q, v, u, h=1e-6):
    n = q.size
    x = np.concatenate([q, v, u])
    cols = []
    for c in range(3 * n):
        xp, xm = x.copy(), x.copy()
        xp[c] += h
        xm[c] -= h
        fp = chain.forward_dynamics(xp[:n], xp[n:2 * n], xp[2 * n:])
        fm = chain.forward_dynamics(xm[:n], xm[n:2 * n], xm[2 * n:])
        cols.append((fp - fm) / (2 * h))
    return np.array(cols).T


CHAINS = [
    pm.Chain.uniform_rods([1.0, 1.0], actuated=[False, True]),
    pm.Chain([0.0, 1.0], [1.0, 0.1], [0.0, 0.5], [0.0, 0.1 / 12], "PR", [True, False], 9.81, damping=[0.3, 0.05]),
    pm.Chain.uniform_rods([1.0, 0.7, 0.5], gravity=9.81, damping=[0.1, 0.2, 0.0]),
]


def test_damping_enters_the_linearization_as_minus_the_inverse_mass_matrix_times_b():
    damped = CHAINS[2]
    plain = damped.with_damping(None)
    q, v, u = np.array([0.3, -0.5, 1.1]), np.array([0.7, 0.2, -0.4]), np.array([0.1, 0.0, -0.2])
    jd = _core.dynamics_jacobian(damped._core, q, v, u)[1].reshape(3, 9)
    jp = _core.dynamics_jacobian(plain._core, q, v, u)[1].reshape(3, 9)
    want = -np.linalg.solve(damped.mass_matrix(q), np.diag(damped.damping))
    assert np.allclose(jd[:, 3:6] - jp[:, 3:6], want, atol=1e-12)
    assert np.allclose(jd[:, 6:], jp[:, 6:], atol=1e-14)


@settings(max_examples=40, deadline=None)
@given(k=st.integers(0, len(CHAINS) - 1),
       x=st.lists(st.floats(-3, 3, allow_nan=False), min_size=9, max_size=9))
def test_dynamics_jacobian_matches_finite_differences(k, x):
    chain = CHAINS[k]
    n = chain.n_links
    x = np.array(x[: 3 * n])
    q, v, u = x[:n], x[n:2 * n], x[2 * n:]
    a, jac = _core.dynamics_jacobian(chain._core, q, v, u)
    # Two float computations of M^-1 (...) (dual-number sweeps, the forward dynamics): they agree to
    # round-off of the largest entry, not of each one (measured: 1.9e-12 on an entry of 0.37 beside
    # one of 43, a hypothesis example that failed rtol = atol = 1e-12 entry-wise).
    b = chain.forward_dynamics(q, v, u)
    assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, float(np.max(np.abs(b)))))
    want = _fd_jacobian(chain, q, v, u)
    err = np.max(np.abs(jac.reshape(n, 3 * n) - want) / (1 + np.abs(want)))
    assert err < 1e-6, err


def test_dynamics_jacobian_names_bad_input():
    chain = CHAINS[0]
    with pytest.raises(ValueError, match="v has 1 entries"):
        _core.dynamics_jacobian(chain._core, np.zeros(2), np.zeros(1), np.zeros(2))
    with pytest.raises(ValueError, match="q"):
        _core.dynamics_jacobian(chain._core, np.array([0.0, np.nan]), np.zeros(2), np.zeros(2))


# ----------------------------------------------------------------------------------------------
# A linear plant: the double integrator x'' = u / m (one carriage on a horizontal rail)
# ----------------------------------------------------------------------------------------------
def _carriage_at_rest(mass=2.0, tf=3.0, n=12):
    """A Solution of the carriage resting at x = 0 (u = 0): the nominal of a linear system."""
    chain = pm.Chain([0.0], [mass], [0.0], [0.0], "P", [True], 1.0)
    t = tf * (1 - np.cos(np.pi * np.arange(n) / (n - 1))) / 2
    z = np.zeros((n, 1))
    problem = pm.Problem(name="carriage", chain=chain, q0=[0.0], v0=[0.0], qf=[0.0], vf=[0.0], tf_bounds=(tf, tf))
    return pm.Solution(problem=problem, method="ode", grid="chebyshev-lobatto", metric="-", n=n, t=t, q=z, v=z,
                       u=z, tf=tf, params={}, chain=chain, cost=0.0, iterations=0, status="solve_succeeded",
                       success=True, timings={})


def test_riccati_matches_the_closed_form_of_the_double_integrator():
    # For a linear plant P = Y X^-1 with [X; Y](t) = expm(H (t - tf)) [I; Qf] (Radon's lemma),
    # H = [[A, -B R^-1 B^T], [-Q, -A^T]]: a matrix exponential, no ODE integration.
    from scipy.linalg import expm

    m, tf, r = 2.0, 3.0, 0.5
    sol = _carriage_at_rest(m, tf)
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0 / m]])
    Q = np.diag([1.0, 0.5])
    Qf = np.array([[4.0, 1.0], [1.0, 2.0]])
    ctl = pm.stabilize(sol, Q=Q, R=[r], Qf=Qf)
    H = np.block([[A, -B @ B.T / r], [-Q, -A.T]])
    for t in np.linspace(0, tf, 7):
        XY = expm(H * (t - tf)) @ np.vstack([np.eye(2), Qf])
        P = XY[2:] @ np.linalg.inv(XY[:2])
        assert np.allclose(ctl.riccati(t), P, rtol=1e-8, atol=1e-10), (t, ctl.riccati(t), P)
        K = B.T @ P / r
        assert np.allclose(ctl.gain(t), K, rtol=1e-7, atol=1e-9)


def test_default_terminal_weight_is_the_goal_lqr_so_the_gain_is_constant():
    # With Qf the ARE solution the Riccati solution stays there: K = [sqrt(a/r), sqrt(b/r + 2 sqrt(a/r))]
    # for x'' = u (m = 1), Q = diag(a, b).
    sol = _carriage_at_rest(mass=1.0)
    a, b, r = 3.0, 0.5, 2.0
    ctl = pm.stabilize(sol, Q=[a, b], R=[[r]])
    want = np.array([[math.sqrt(a / r), math.sqrt(b / r + 2 * math.sqrt(a / r))]])
    for t in (0.0, 1.3, sol.tf, sol.tf + 5):
        assert np.allclose(ctl.gain(t), want, rtol=1e-8)
    assert np.all(ctl.goal_eigenvalues.real < 0)


def test_an_unstabilizable_goal_is_a_clear_error():
    # Two carriages on one rail, only the first driven: the second's absolute momentum never changes.
    chain = pm.Chain([0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0], "PP", [True, False], 1.0)
    base = _carriage_at_rest()
    z = np.zeros((base.t.size, 2))
    problem = pm.Problem(name="two", chain=chain, q0=[0, 0], v0=[0, 0], qf=[0, 0], vf=[0, 0], tf_bounds=(3.0, 3.0))
    sol = dataclasses.replace(base, chain=chain, q=z, v=z, u=z, problem=problem)
    with pytest.raises(ValueError, match="not stabilizable"):
        pm.stabilize(sol)


def test_goals_that_cannot_be_held_are_clear_errors(acrobot):
    tilted = dataclasses.replace(acrobot, problem=dataclasses.replace(acrobot.problem, qf=[math.pi / 2, 0.0]))
    with pytest.raises(ValueError, match="not an equilibrium.*passive joint 0"):
        pm.stabilize(tilted)
    moving = dataclasses.replace(acrobot, problem=dataclasses.replace(acrobot.problem, vf=[1.0, 0.0]))
    with pytest.raises(ValueError, match="not rest"):
        pm.stabilize(moving)


@pytest.mark.parametrize("kw, match", [
    ({"Q": np.eye(3)}, "Q has shape"),
    ({"R": [[-1.0]]}, "R = .* positive definite"),
    ({"Q": -np.eye(4)}, "positive semidefinite"),
    ({"R": [[1.0, 0.0], [0.0, 1.0]]}, "R has shape"),
    ({"Qf": [[np.nan] * 4] * 4}, "finite"),
])
def test_bad_weights_name_the_value(acrobot, kw, match):
    with pytest.raises(ValueError, match=match):
        pm.stabilize(acrobot, **kw)


# ----------------------------------------------------------------------------------------------
# The acrobot's certified optimum
# ----------------------------------------------------------------------------------------------
def test_reference_optimum_is_certified(acrobot):
    cert = pm.verify(acrobot)
    assert cert.certified, cert.summary()
    assert abs(acrobot.cost - 1.658478849) < 1e-9


def test_controller_api_shapes_and_conventions(acrobot, acrobot_ctl):
    ctl, n = acrobot_ctl, 2
    assert ctl.x_nominal(1.0).shape == (2 * n,)
    assert ctl.u_nominal(1.0).shape == (n,)
    assert ctl.gain(1.0).shape == (n, 2 * n)
    ts = np.array([0.0, 2.5, 7.0])
    assert ctl.x_nominal(ts).shape == (3, 2 * n) and ctl.gain(ts).shape == (3, n, 2 * n)
    assert np.allclose(ctl.x_nominal(2.5), np.concatenate([acrobot.q_at(2.5), acrobot.v_at(2.5)]))
    assert np.allclose(ctl.u_nominal(2.5), acrobot.u_at(2.5))
    assert np.all(ctl.gain(ts)[:, 0, :] == 0) and np.all(ctl.u_nominal(ts)[:, 0] == 0)  # joint 1 passive
    # After tf: the goal (upright, at rest), its holding force (0 upright) and its constant gain.
    assert np.allclose(ctl.x_nominal(12.0), [math.pi, 0, 0, 0], atol=1e-12)
    assert np.allclose(ctl.u_nominal(12.0), 0, atol=1e-12)
    assert np.array_equal(ctl.gain(12.0)[1], ctl.goal_gain[0])
    # Continuous at tf (Qf is the goal's ARE solution).
    k_before, k_after = ctl.gain(acrobot.tf - 1e-9), ctl.gain(acrobot.tf)
    assert np.max(np.abs(k_before - k_after)) < 1e-5 * np.max(np.abs(k_after))
    with pytest.raises(ValueError, match="t = -1"):
        ctl.gain(-1.0)
    # The interpolated gain is the Riccati gain.
    for t in (0.3, 4.1, 9.7):
        assert np.allclose(ctl.gain(t), ctl.exact_gain(t), rtol=1e-5, atol=1e-6 * np.max(np.abs(ctl.goal_gain)))


def test_gain_against_a_finite_difference_linearization(acrobot, acrobot_ctl):
    chain, n = acrobot.chain, 2
    for t in (1.0, 5.5, 9.0):
        q, v, u = acrobot.q_at(t), acrobot.v_at(t), acrobot.u_at(t)
        J = _fd_jacobian(chain, q, v, u)
        B = np.zeros((2 * n, 1))
        B[n:, 0] = J[:, 2 * n + 1]
        K_fd = np.linalg.solve(acrobot_ctl.R, B.T @ acrobot_ctl.riccati(t))
        assert np.allclose(acrobot_ctl.exact_gain(t)[1], K_fd[0], rtol=1e-6, atol=1e-6)


def test_controller_pickles(acrobot_ctl):
    import pickle

    back = pickle.loads(pickle.dumps(acrobot_ctl))
    for t in (0.0, 3.3, 10.0, 11.0):
        assert np.allclose(back.gain(t), acrobot_ctl.gain(t), rtol=1e-12, atol=0)


def test_closed_loop_converges_where_the_open_loop_diverges(acrobot, acrobot_ctl):
    # The tracking issue's case: 0.02 rad off on both joints, every mass and inertia 5 % heavier.
    heavy = tracking.perturbed_chain(acrobot.chain, 1.05)
    x0 = np.concatenate([acrobot.q_at(0.0) + 0.02, acrobot.v_at(0.0)])
    closed = pm.simulate(acrobot, acrobot_ctl, x0=x0, chain=heavy)
    assert closed.success and closed.tf == pytest.approx(acrobot.tf + 3.0)
    eq, ev = closed.final_error
    assert eq <= 0.01 and ev <= 0.05, (eq, ev)
    assert np.max(np.abs(closed.q[-1] - [math.pi, 0.0])) <= 0.01
    opened = pm.simulate(acrobot, None, x0=x0, chain=heavy, t_end=acrobot.tf + 3.0)
    assert np.max(np.abs(opened.q[-1] - [math.pi, 0.0])) > 0.5
    # The README's numbers: (1.7e-04, 1.5e-04) closed, 5.2 open.
    assert f"{eq:.1e}" == "1.7e-04" and f"{ev:.1e}" == "1.5e-04"
    assert f"{np.max(np.abs(opened.q[-1] - [math.pi, 0.0])):.1f}" == "5.2"
    # The accessors of a Solution, on the dense output.
    assert np.allclose(closed.q_at(closed.t[5]), closed.q[5], atol=1e-9)
    assert closed.u_at(np.array([1.0, 2.0])).shape == (2, 2)


def test_an_outside_simulator_needs_only_the_nominal_and_the_gains(acrobot, acrobot_ctl):
    """scipy alone, with u = u_nominal(t) - gain(t) (x - x_nominal(t)) on the heavier plant."""
    from scipy.integrate import solve_ivp

    ctl = acrobot_ctl
    heavy = tracking.perturbed_chain(acrobot.chain, 1.05)

    def rhs(t, x):
        u = ctl.u_nominal(t) - ctl.gain(t) @ (x - ctl.x_nominal(t))
        return np.concatenate([x[2:], heavy.forward_dynamics(x[:2], x[2:], u)])

    x0 = np.concatenate([acrobot.q_at(0.0) + 0.02, acrobot.v_at(0.0)])
    r = solve_ivp(rhs, (0, acrobot.tf + 3), x0, method="DOP853", rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(r.y[:2, -1] - [math.pi, 0])) <= 0.01 and np.max(np.abs(r.y[2:, -1])) <= 0.05


def test_saturation_is_honoured(acrobot):
    limited = dataclasses.replace(acrobot, problem=dataclasses.replace(
        acrobot.problem, u_bounds=([-math.inf, -0.5], [math.inf, 0.5])))
    ctl = pm.stabilize(limited)
    x0 = np.concatenate([limited.q_at(0.0) + 0.05, limited.v_at(0.0)])
    traj = pm.simulate(limited, ctl, x0=x0, t_end=6.0)
    assert traj.saturated
    assert np.max(np.abs(traj.u[:, 1])) <= 0.5 + 1e-12
    assert np.all(traj.u[:, 0] == 0)
    free = pm.simulate(limited, ctl, x0=x0, t_end=6.0, saturate=False)
    assert np.max(np.abs(free.u[:, 1])) > 0.5


def test_noise_is_seeded_and_a_lost_run_stops(acrobot, acrobot_ctl):
    a = pm.simulate(acrobot, acrobot_ctl, t_end=2.0, noise=(0.05, 0.1), seed=3)
    b = pm.simulate(acrobot, acrobot_ctl, t_end=2.0, noise=(0.05, 0.1), seed=3)
    c = pm.simulate(acrobot, acrobot_ctl, t_end=2.0, noise=(0.05, 0.1), seed=4)
    assert np.array_equal(a.q, b.q) and not np.allclose(a.q[-1], c.q[-1], atol=1e-12)
    far = pm.simulate(acrobot, acrobot_ctl, x0=np.array([2.0, 0.0, 0.0, 0.0]), t_end=3.0, lost=1.0)
    assert far.status.startswith("lost") and far.final_error == (math.inf, math.inf)
    with pytest.raises(ValueError, match="noise"):
        pm.simulate(acrobot, acrobot_ctl, noise=(-1.0, 0.1))
    with pytest.raises(ValueError, match="x0"):
        pm.simulate(acrobot, acrobot_ctl, x0=[0.0, 0.0])
    with pytest.raises(ValueError, match="t_end"):
        pm.simulate(acrobot, acrobot_ctl, t_end=-1.0)


def test_sweeps_are_seeded_and_independent_of_the_workers(acrobot, acrobot_ctl):
    one = pm.robustness(acrobot, acrobot_ctl, samples=4, perturb=0.02, mass_error=0.05, seed=7, workers=1)
    two = pm.robustness(acrobot, acrobot_ctl, samples=4, perturb=0.02, mass_error=0.05, seed=7, workers=2)
    assert [s.to_dict() for s in one.samples] == [s.to_dict() for s in two.samples]
    assert 0.0 <= one.fraction <= 1.0 and len(one.samples) == 4
    assert all(max(abs(x) for x in s.dq0) <= 0.02 for s in one.samples)
    assert all(abs(m - 1) <= 0.05 for s in one.samples for m in s.mass_scale)
    with pytest.raises(ValueError, match="mass_error = 1.5"):
        pm.robustness(acrobot, acrobot_ctl, mass_error=1.5)
    with pytest.raises(ValueError, match="samples = 0"):
        pm.robustness(acrobot, acrobot_ctl, samples=0)


def test_figures(acrobot, acrobot_ctl, tmp_path):
    traj = pm.simulate(acrobot, acrobot_ctl, t_end=11.0)
    traj.plot(tmp_path / "t.png")
    res = pm.robustness(acrobot, acrobot_ctl, samples=2, perturb=0.01, workers=1)
    res.plot(tmp_path / "s.png")
    assert (tmp_path / "t.png").stat().st_size > 10_000 and (tmp_path / "s.png").stat().st_size > 10_000


def test_pmoc_track_exit_codes(tmp_path, capsys):
    assert main(["track", str(ACROBOT), "--perturb", "0.02", "--mass-error", "0.05", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["all_ok"] and d["samples"][0]["error_q"] <= 0.01 and d["controller"] == "tvlqr"
    assert main(["track", str(ACROBOT), "--perturb", "0.02", "--mass-error", "0.05", "--open-loop"]) == 1
    capsys.readouterr()
    assert main(["track", str(tmp_path / "missing.npz")]) == 2
    assert main(["track", str(ACROBOT), "--mass-error", "-0.1"]) == 2
    assert main(["track", str(ACROBOT), "--samples", "0"]) == 2
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a file")
    assert main(["track", str(bad)]) == 2
    assert "track" in capsys.readouterr().err


def test_the_funnel_numbers_the_readme_quotes(acrobot, acrobot_ctl):
    """README / docs/tracking.md: offsets up to 0.1 rad and equal 5 % mass errors are held; of 20 seeded
    draws with independent mass errors up to 5 % per link (bench/tracking.py --only funnel), 55 % are."""
    corner = pm.robustness(acrobot, acrobot_ctl, perturb=0.1, mass_error=0.05, workers=1)
    assert corner.all_ok
    draws = pm.robustness(acrobot, acrobot_ctl, samples=20, perturb=0.0, mass_error=0.05, seed=1)
    assert draws.fraction == pytest.approx(0.55)


def test_a_passive_cart_cannot_be_held():
    """The cart-double-pendulum preset's cart is passive on a frictionless rail: the horizontal momentum
    never changes, so no gain holds the cart at its goal (a clear error, not a controller that drifts)."""
    p = pm.problems.get("cart-double-pendulum")
    base = _carriage_at_rest()
    n = base.t.size
    z = np.zeros((n, 3))
    sol = dataclasses.replace(base, problem=p, chain=p.chain, q=np.tile(p.qf, (n, 1)), v=z, u=z)
    with pytest.raises(ValueError, match=r"not stabilizable with the actuated joints \[1, 2\]"):
        pm.stabilize(sol)



def test_a_soft_goal_is_held_at_its_targets():
    """A soft-goal optimum ends near, not at, its target; the controller holds the target."""
    from pmoc_rs.homotopy import soft_goal_copy

    p = soft_goal_copy(dataclasses.replace(pm.problems.get("pendulum"), tf_bounds=(4.0, 4.0)), 1e3)
    sol = pm.solve(p, method="ode", n=20, guess="linear")
    assert sol.success and abs(sol.v_at(sol.tf)[0]) > 1e-6  # not exactly at rest
    ctl = pm.stabilize(sol)
    assert np.allclose(ctl.x_nominal(sol.tf + 1.0), [math.pi, 0.0], atol=0)
    traj = pm.simulate(sol, ctl)
    assert traj.success and np.max(np.abs(traj.q[-1] - math.pi)) < 1e-3


@pytest.mark.parametrize("call, match", [
    (lambda s, c: pm.stabilize(s, Qf=np.eye(3)), "Qf has shape"),
    (lambda s, c: pm.stabilize(s, Qf=-np.eye(4)), "Qf = .* positive semidefinite"),
    (lambda s, c: pm.stabilize(s, Q={}), "Q = {} is not an array of numbers"),
    (lambda s, c: pm.stabilize(s, Q="abc"), "Q = 'abc'"),
    (lambda s, c: pm.simulate(s, c, x0="ab"), "x0 = 'ab'"),
    (lambda s, c: pm.simulate(s, c, t_end="x"), "t_end = 'x'"),
    (lambda s, c: pm.simulate(s, c, noise="abc"), "noise = 'abc'"),
    (lambda s, c: pm.simulate(s, c, chain="x"), "chain must be a pmoc_rs.Chain"),
    (lambda s, c: pm.simulate(s, c, noise=0.1, seed=-1), "seed = -1"),
    (lambda s, c: tracking.perturbed_chain(s.chain, "abc"), "mass_scale = 'abc'"),
    (lambda s, c: pm.simulate(dataclasses.replace(s, tf=9.0), c), "built for another solution"),
])
def test_bad_tracking_input_names_the_value(acrobot, acrobot_ctl, call, match):
    with pytest.raises(ValueError, match=match):
        call(acrobot, acrobot_ctl)
