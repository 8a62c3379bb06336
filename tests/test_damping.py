"""Viscous joint damping (``docs/theory.md`` §4, "Damping"): the chain's ``damping`` field and its
validation, the damped forward dynamics against closed forms and the energy balance, exact
derivatives of every transcription with damping, damped solves that agree across methods and
certify, the certificate's refusal of a damped solution checked against undamped dynamics (and
the converse), and the round trips through problem dicts, TOML files and solution files."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

import pmoc_rs as pm
from pmoc_rs import cli, problem_file
from pmoc_rs.problem import Problem
from pmoc_rs.solve import build_core

from conftest import check_derivatives, random_point

B_PENDULUM = 0.3


def _carriage(m: float, b: float) -> pm.Chain:
    """A point mass on a horizontal rail (one prismatic joint): ``m x'' = u - b x'``."""
    return pm.Chain([0.0], [m], [0.0], [0.0], joint_types="P", actuated=[True], damping=[b])


@pytest.fixture(scope="module")
def damped_pendulum() -> Problem:
    """The pendulum swing-up preset with damping 0.3 and tf fixed at 4."""
    base = pm.problems.get("pendulum")
    return dataclasses.replace(base, name="damped-pendulum", chain=base.chain.with_damping([B_PENDULUM]),
                               tf_bounds=(4.0, 4.0), preset=None)


# --------------------------------------------------------------------------------------------
# The field
# --------------------------------------------------------------------------------------------

def test_default_is_undamped_and_the_damping_is_kept():
    c = pm.Chain.uniform_rods([1.0, 0.5], actuated=[1])
    assert np.array_equal(c.damping, [0.0, 0.0]) and not c.damped
    cd = pm.Chain.uniform_rods([1.0, 0.5], actuated=[1], damping=[0.1, 0.25])
    assert np.array_equal(cd.damping, [0.1, 0.25]) and cd.damped and cd != c
    assert np.array_equal(cd.with_lengths([1.0, 0.7]).damping, [0.1, 0.25])
    assert cd.with_damping(None) == c and c.with_damping([0.1, 0.25]) == cd
    import pickle
    assert pickle.loads(pickle.dumps(cd)) == cd
    assert pm.Chain.from_dict(cd.to_dict()) == cd
    # A dict without the key (older files) is undamped.
    assert pm.Chain.from_dict({k: v for k, v in cd.to_dict().items() if k != "damping"}) == c
    g = pm.Chain([0.0, 1.0], [1.0, 0.3], [0.0, 0.5], [0.0, 0.02], joint_types="PR", damping=[0.5, 0.0])
    assert np.array_equal(g.damping, [0.5, 0.0]) and pm.Chain.from_dict(g.to_dict()) == g
    assert "damping=[0.5, 0.0]" in repr(g) and "damping" not in repr(c)


@pytest.mark.parametrize("bad,match", [
    ([0.1, -0.5], r"damping\[1\] = -0.5"),
    ([math.nan, 0.0], r"damping\[0\] = NaN"),
    ([0.0, math.inf], r"damping\[1\] = inf"),
    ([0.1], r"damping has 1 entries, expected 2"),
    ([[0.1, 0.2]], r"damping = \[\[0.1, 0.2\]\] must be one-dimensional"),
    (["a", 0.1], r"damping = \['a', 0.1\] is not a sequence of numbers"),
])
def test_bad_damping_is_a_value_error_naming_the_value(bad, match):
    with pytest.raises(ValueError, match=match):
        pm.Chain.uniform_rods([1.0, 1.0], damping=bad)
    with pytest.raises(ValueError, match=match):
        pm.Chain([1.0, 1.0], [1.0, 1.0], [0.5, 0.5], [0.1, 0.1], damping=bad)


# --------------------------------------------------------------------------------------------
# Forward dynamics
# --------------------------------------------------------------------------------------------

CHAINS = {
    "rods": pm.Chain.uniform_rods([1.0, 0.6, 0.8], actuated=[2]),
    "cart-pole": pm.Chain([0.0, 1.0], [1.0, 0.3], [0.0, 0.5], [0.0, 0.02], joint_types="PR", actuated=[0]),
    "PRR": pm.Chain([0.0, 1.0, 0.7], [1.0, 0.5, 0.4], [0.0, 0.5, 0.35], [0.0, 0.04, 0.02], joint_types="PRR"),
}


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(sorted(CHAINS)), seed=st.integers(0, 2**32 - 1))
def test_damped_forward_dynamics_is_undamped_minus_the_damping_acceleration(name, seed):
    """``a_B(q, v, u) = a_0(q, v, u) - M(q)^{-1} B v`` on random states."""
    rng = np.random.default_rng(seed)
    c = CHAINS[name]
    d = c.n_links
    b = rng.uniform(0.0, 3.0, d)
    cd = c.with_damping(b)
    q, v, u = rng.uniform(-2, 2, (4, d)), rng.uniform(-3, 3, (4, d)), rng.uniform(-1, 1, (4, d))
    want = c.forward_dynamics(q, v, u) - np.linalg.solve(c.mass_matrix(q), (b * v)[..., None])[..., 0]
    np.testing.assert_allclose(cd.forward_dynamics(q, v, u), want, rtol=1e-11, atol=1e-11)
    # The damping is a force, not part of L.
    assert np.array_equal(cd.lagrangian(q, v), c.lagrangian(q, v))


def test_damped_carriage_matches_the_closed_form():
    """``m x'' = u - b x'`` with a constant force: ``v(t) = u/b + (v0 - u/b) e^{-b t/m}``."""
    m, b, u, v0 = 2.0, 1.5, 0.8, -0.6
    c = _carriage(m, b)
    r = solve_ivp(lambda t, y: [y[1], c.forward_dynamics([y[0]], [y[1]], [u])[0]], (0, 3.0), [0.0, v0],
                  method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    t = np.linspace(0, 3.0, 7)
    vinf = u / b
    x = vinf * t + (v0 - vinf) * (m / b) * (1 - np.exp(-b * t / m))
    v = vinf + (v0 - vinf) * np.exp(-b * t / m)
    np.testing.assert_allclose(r.sol(t)[0], x, atol=1e-10)
    np.testing.assert_allclose(r.sol(t)[1], v, atol=1e-10)


def test_small_damped_pendulum_matches_the_linear_oscillator():
    """A rod pendulum (``M = 1/3``, ``g = 1``, ``V ~ q^2/4``) at amplitude 1e-4 is the damped
    oscillator ``q'' + 3 b q' + (3/2) q = 0``, underdamped for ``b = 0.3``."""
    b = 0.3
    c = pm.Chain.uniform_rods([1.0], damping=[b])
    q0 = 1e-4
    r = solve_ivp(lambda t, y: [y[1], c.forward_dynamics([y[0]], [y[1]], [0.0])[0]], (0, 6.0), [q0, 0.0],
                  method="DOP853", rtol=1e-12, atol=1e-16, dense_output=True)
    zeta_w, w0 = 1.5 * b, math.sqrt(1.5)
    wd = math.sqrt(w0**2 - zeta_w**2)
    t = np.linspace(0, 6.0, 13)
    want = q0 * np.exp(-zeta_w * t) * (np.cos(wd * t) + zeta_w / wd * np.sin(wd * t))
    np.testing.assert_allclose(r.sol(t)[0], want, atol=q0 * 1e-7)  # the cubic term is ~q0^3


def test_energy_decays_at_the_damping_rate_along_a_replay():
    """``dE/dt = u . v - v^T B v`` along a damped double pendulum under a control (the work
    integrated as an extra state of the same DOP853)."""
    b = np.array([0.3, 0.5])
    c = pm.Chain.uniform_rods([1.0, 0.8], damping=b)

    def u_of(t):
        return np.array([0.2 * math.sin(t), -0.1])

    def rhs(t, y):
        q, v = y[:2], y[2:4]
        u = u_of(t)
        return np.concatenate([v, c.forward_dynamics(q, v, u), [(u - b * v) @ v]])

    y0 = np.array([1.0, -0.5, 0.3, 0.8, 0.0])
    r = solve_ivp(rhs, (0, 5.0), y0, method="DOP853", rtol=1e-12, atol=1e-12)
    y = r.y[:, -1]
    de = c.energy(y[:2], y[2:4]) - c.energy(y0[:2], y0[2:4])
    assert y[4] < -0.1  # the damping dissipates
    assert abs(de - y[4]) < 1e-9
    # Passive and unforced: the energy never rises.
    r = solve_ivp(lambda t, y: np.concatenate([y[2:], c.forward_dynamics(y[:2], y[2:], [0.0, 0.0])]), (0, 5.0),
                  y0[:4], method="DOP853", rtol=1e-12, atol=1e-12)
    e = c.energy(r.y[:2].T, r.y[2:].T)
    assert np.all(np.diff(e) <= 1e-12) and e[-1] < e[0] - 0.1


def test_damped_simulation_step_contracts_phase_volume():
    """``det dPhi = exp(-b h / M)`` for the rod pendulum (constant ``M = 1/3``)."""
    b, h = 0.2, 1.0
    c = pm.Chain.uniform_rods([1.0], damping=[b])
    for metric in ("quadrature", "gauss"):
        _, _, jac = pm.simulate_step(c, [1.0], [0.1], [0.0], h, n=14, grid="legendre-lobatto", metric=metric)
        det = float(np.linalg.det(jac))
        assert abs(det - math.exp(-3 * b * h)) < 1e-7, (metric, det)


# --------------------------------------------------------------------------------------------
# Exact derivatives of every transcription
# --------------------------------------------------------------------------------------------

METHODS = [("pmoc", "gauss"), ("pmoc", "lobatto"), ("pmoc", "quadrature"), ("dae", "gauss"),
           ("ode", "gauss"), ("galerkin", "gauss"), ("dmoc", "gauss")]


@pytest.mark.parametrize("method,metric", METHODS)
@pytest.mark.parametrize("preset,grid,n,segments", [("acrobot", "chebyshev-lobatto", 6, None),
                                                     ("3crobot-l", "legendre-gauss", 5, 2),
                                                     ("cart-double-pendulum", "legendre-lobatto", 5, None)])
def test_damped_derivatives_match_finite_differences(method, metric, preset, grid, n, segments):
    if method == "dmoc" and segments is not None:
        segments = None
    base = pm.problems.get(preset)
    d = base.n_links
    prob = dataclasses.replace(base, chain=base.chain.with_damping(np.linspace(0.2, 0.9, d)))
    core = build_core(prob, method, n, grid, metric, segments=segments)
    plain = build_core(base, method, n, grid, metric, segments=segments)
    rng = np.random.default_rng(n + len(method))
    z = random_point(core, rng)
    assert core.layout.free_tf  # the presets leave tf free: its derivatives are checked too
    assert not np.allclose(core.constraints(z), plain.constraints(z))
    hmax = check_derivatives(core, z, rng.uniform(-1, 1, core.n_cons), obj_factor=1.3)
    assert hmax > 1e-3


# --------------------------------------------------------------------------------------------
# Damped solves and their certificates
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def damped_solutions(damped_pendulum):
    return {m: pm.solve(damped_pendulum, method=m, n=24, refine=True, print_level=0)
            for m in ("pmoc", "ode", "dae", "galerkin")}


def test_damped_swing_up_agrees_across_methods_and_certifies(damped_solutions, damped_pendulum):
    costs = {m: s.cost for m, s in damped_solutions.items()}
    for m, s in damped_solutions.items():
        assert s.success and s.certified, (m, s.status)
        assert np.array_equal(s.chain.damping, [B_PENDULUM])
    assert max(costs.values()) - min(costs.values()) < 1e-6, costs
    # The damping matters: the undamped optimum is cheaper by far more than that.
    undamped = pm.solve(dataclasses.replace(damped_pendulum, chain=damped_pendulum.chain.with_damping(None)),
                        method="ode", n=24, refine=True, print_level=0)
    assert undamped.certified and undamped.cost < costs["ode"] - 1e-2, (undamped.cost, costs)
    # dmoc converges to the same cost at second order.
    dm = pm.solve(damped_pendulum, method="dmoc", n=400, print_level=0)
    assert dm.success and abs(dm.cost - costs["ode"]) < 1e-3 * costs["ode"], (dm.cost, costs)
    assert abs(dm.cost - costs["ode"]) < 0.1 * abs(undamped.cost - costs["ode"])


def test_the_certificate_uses_the_damped_equations(damped_solutions, damped_pendulum):
    sol = damped_solutions["pmoc"]
    cert = pm.verify(sol)
    assert cert.certified and cert.replay_full < 1e-6
    # The damped solution checked against the undamped chain fails, residual and replay both.
    wrong = dataclasses.replace(sol, chain=sol.chain.with_damping(None))
    bad = pm.verify(wrong)
    assert not bad.certified and bad.residual_rel > 1e-2 and bad.replay_full > 1e-2
    # And the converse: an undamped optimum checked against the damped chain.
    undamped = pm.solve(dataclasses.replace(damped_pendulum, chain=damped_pendulum.chain.with_damping(None)),
                        method="pmoc", n=24, refine=True, print_level=0)
    assert undamped.certified
    bad = pm.verify(dataclasses.replace(undamped, chain=undamped.chain.with_damping([B_PENDULUM])))
    assert not bad.certified and bad.residual_rel > 1e-2


def test_solution_file_carries_the_damping(damped_solutions, tmp_path):
    sol = damped_solutions["ode"]
    path = tmp_path / "damped.npz"
    sol.save(path)
    back = pm.load(path)
    # (the file rebuilds a general chain: the rod density lives in problem_json only)
    assert np.array_equal(back.chain.damping, [B_PENDULUM])
    np.testing.assert_array_equal(back.chain.forward_dynamics(sol.q, sol.v, sol.u),
                                  sol.chain.forward_dynamics(sol.q, sol.v, sol.u))
    assert back.problem_data["chain"]["damping"] == [B_PENDULUM]
    assert back.problem.chain.damping.tolist() == [B_PENDULUM]
    assert pm.verify(path).certified
    with np.load(path) as f:
        assert np.array_equal(f["damping"], [B_PENDULUM])


# --------------------------------------------------------------------------------------------
# Problem dicts and files
# --------------------------------------------------------------------------------------------

def test_problem_dict_round_trip_keeps_the_damping(damped_pendulum):
    d = damped_pendulum.to_dict()
    assert d["chain"]["damping"] == [B_PENDULUM]
    back = Problem.from_dict(d)
    assert back.chain == damped_pendulum.chain
    # Older dicts without the key are undamped.
    del d["chain"]["damping"]
    assert not Problem.from_dict(d).chain.damped


TOML = """
name = "damped-double"
[chain]
lengths = [1.0, 0.7]
actuated = [false, true]
damping = [0.1, 0.1]
[boundary]
q0 = [0.0, 0.0]
v0 = [0.0, 0.0]
qf = [3.141592653589793, 0.0]
vf = [0.0, 0.0]
"""


def test_toml_round_trip_with_damping(tmp_path):
    prob = problem_file.loads(TOML)
    assert np.array_equal(prob.chain.damping, [0.1, 0.1])
    path = tmp_path / "p.toml"
    pm.problems.dump(prob, path)
    assert "damping = [" in path.read_text()
    back = pm.problems.load(path)
    assert back.chain == prob.chain
    # A general chain with damping, too.
    general = TOML.replace("damping = [0.1, 0.1]",
                           "damping = [0.0, 0.4]\nmasses = [1.0, 0.5]\ncom = [0.5, 0.35]\ninertia = [0.08, 0.02]")
    prob = problem_file.loads(general)
    assert np.array_equal(problem_file.loads(problem_file.dumps(prob)).chain.damping, [0.0, 0.4])
    # An undamped chain writes no key.
    assert "damping" not in problem_file.dumps(pm.problems.get("acrobot"))


@pytest.mark.parametrize("value,match", [
    ("[0.1, -0.2]", r"chain.damping\[1\] = -0.2 must be finite and >= 0"),
    ("[nan, 0.1]", r"chain.damping\[0\] = nan must be finite and >= 0"),
    ("[inf, 0.1]", r"chain.damping\[0\] = inf must be finite and >= 0"),
    ("[0.1]", r"chain.damping must have 2 entries, got 1"),
    ("0.1", r"chain.damping must be an array of numbers, got 0.1"),
])
def test_bad_damping_in_a_problem_file(value, match, tmp_path, capsys):
    text = TOML.replace("damping = [0.1, 0.1]", f"damping = {value}")
    with pytest.raises(ValueError, match=match):
        problem_file.loads(text)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert cli.main(["solve", str(path), "--quiet"]) == 2
    assert "chain.damping" in capsys.readouterr().err


def test_time_scaled_warm_start_stays_exactly_feasible_with_damping(damped_solutions, damped_pendulum):
    """``homotopy.rescaled``: with ``q~(t) = q(s t)``, ``v~ = s v(s t)`` and
    ``u~ = s^2 u + (1 - s^2) g + (s - s^2) B v``, the damped forward dynamics give exactly
    ``q~'' = s^2 q''(s t)`` (the damping force scales with ``s``, gravity with 1, the rest with ``s^2``)."""
    from pmoc_rs.homotopy import rescaled

    sol = damped_solutions["ode"]
    tf_new = 5.0
    s = sol.tf / tf_new
    g = rescaled(sol, tf_new, damped_pendulum)
    t = np.linspace(0.0, tf_new, 9)
    c = sol.chain
    old = c.forward_dynamics(sol.q_at(s * t), sol.v_at(s * t), sol.u_at(s * t))
    new = c.forward_dynamics(g.q(t), g.v(t), g.u(t))
    np.testing.assert_allclose(new, s * s * old, rtol=1e-12, atol=1e-12)
    # On the nodes, too.
    new_nodes = c.forward_dynamics(g.nodes["q"], g.nodes["v"], g.nodes["u"])
    np.testing.assert_allclose(new_nodes, s * s * c.forward_dynamics(sol.q, sol.v, sol.u), rtol=1e-12, atol=1e-12)
