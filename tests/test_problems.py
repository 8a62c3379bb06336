"""Presets pinned against docs/problems.md, and the initial guesses."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

import pmoc_rs as pm
from pmoc_rs import problems
from pmoc_rs.problem import Guess, Problem

from conftest import fd_derivative, make_poly_solution

PI = math.pi


# --------------------------------------------------------------------------------------------
# Presets
# --------------------------------------------------------------------------------------------

def assert_uniform_rods(chain, lengths):
    lengths = np.asarray(lengths, dtype=float)
    np.testing.assert_array_equal(chain.lengths, lengths)
    np.testing.assert_allclose(chain.masses, lengths, rtol=1e-15, atol=0)          # density 1
    np.testing.assert_allclose(chain.com, lengths / 2, rtol=1e-15, atol=0)
    np.testing.assert_allclose(chain.inertia, lengths ** 3 / 12, rtol=1e-15, atol=0)  # m l^2 / 12
    assert chain.gravity == 1.0
    assert chain.joint_types == "R" * len(lengths)


def assert_swing_up(p: Problem):
    d = p.n_links
    np.testing.assert_array_equal(p.q0, np.zeros(d))
    np.testing.assert_array_equal(p.v0, np.zeros(d))
    np.testing.assert_array_equal(p.qf, np.r_[PI, np.zeros(d - 1)])
    np.testing.assert_array_equal(p.vf, np.zeros(d))
    assert p.tf_bounds == (1.0, 10.0)
    assert p.free_tf
    assert p.q_bounds is None and p.u_bounds is None  # no torque bounds


def test_acrobot_pinned():
    p = problems.get("acrobot")
    assert p.name == "acrobot"
    assert_uniform_rods(p.chain, [1.0, 1.0])
    np.testing.assert_array_equal(p.actuated, [False, True])
    assert_swing_up(p)
    assert p.design == () and p.design_bounds == () and p.design_equalities == ()


def test_acrobot_mass_matrix_and_gravity_at_rest():
    """Closed forms at q = 0: M = [[8/3, 5/6], [5/6, 1/3]]; V'' = [[2, 1/2], [1/2, 1/2]]."""
    chain = problems.get("acrobot").chain
    np.testing.assert_allclose(chain.mass_matrix(np.zeros(2)), [[8 / 3, 5 / 6], [5 / 6, 1 / 3]], rtol=1e-14)
    h = 1e-4
    K = np.empty((2, 2))
    e = np.eye(2) * h
    V = lambda q: chain.energy(q, np.zeros(2))  # noqa: E731
    for i in range(2):
        for j in range(2):
            K[i, j] = (V(e[i] + e[j]) - V(e[i] - e[j]) - V(e[j] - e[i]) + V(-e[i] - e[j])) / (4 * h * h)
    np.testing.assert_allclose(K, [[2.0, 0.5], [0.5, 0.5]], atol=1e-6)


@pytest.mark.parametrize("name", ["3crobot", "3crobot-l"])
def test_3crobot_pinned(name):
    p = problems.get(name)
    assert p.name == name
    assert_uniform_rods(p.chain, [1.0, 0.5, 0.5])
    np.testing.assert_array_equal(p.actuated, [False, False, True])
    assert_swing_up(p)
    if name == "3crobot":
        assert p.design == () and p.design_equalities == ()
    else:
        assert p.design == (1, 2)
        assert p.design_bounds == ((0.05, 0.95), (0.05, 0.95))
        assert p.design_equalities == (((1.0, 1.0), 1.0),)
        np.testing.assert_array_equal(p.design_values(), [0.5, 0.5])
        # masses and inertias follow the design lengths (uniform-rod mode)
        c = p.chain.with_lengths([1.0, 0.3, 0.7])
        np.testing.assert_allclose(c.masses, [1.0, 0.3, 0.7], rtol=1e-15)
        np.testing.assert_allclose(c.inertia, np.array([1.0, 0.3, 0.7]) ** 3 / 12, rtol=1e-15)


def test_pendulum_and_chains():
    p = problems.get("pendulum")
    assert_uniform_rods(p.chain, [1.0])
    np.testing.assert_array_equal(p.actuated, [True])
    assert_swing_up(p)
    for n in range(2, 11):
        p = problems.get(f"chain-{n}")
        assert p.name == f"chain-{n}"
        assert_uniform_rods(p.chain, np.ones(n))
        assert p.actuated.all()
        assert_swing_up(p)


def test_cart_double_pendulum():
    p = problems.get("cart-double-pendulum")
    c = p.chain
    assert c.joint_types == "PRR"
    np.testing.assert_array_equal(c.lengths, [0.0, 1.0, 1.0])
    np.testing.assert_array_equal(c.masses, [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(c.com, [0.0, 0.5, 0.5])
    np.testing.assert_allclose(c.inertia, [0.0, 1 / 12, 1 / 12], rtol=1e-15)
    np.testing.assert_array_equal(p.actuated, [False, True, True])
    np.testing.assert_array_equal(p.q0, np.zeros(3))
    np.testing.assert_array_equal(p.qf, [0.0, PI, 0.0])
    np.testing.assert_array_equal(p.vf, np.zeros(3))
    # physics of the convention: the cart coordinate is cyclic and its momentum is the total
    # horizontal momentum; total mass 3 sliding at unit speed with the pendulum hanging still
    np.testing.assert_allclose(c.mass_matrix(np.zeros(3))[0, 0], 3.0, rtol=1e-14)
    # unactuated cart: horizontal momentum is conserved under internal torques
    q = np.array([0.3, 0.4, -0.2])
    v = np.array([0.1, -0.5, 0.7])
    u = np.array([0.0, 0.8, -0.3])
    a = c.forward_dynamics(q, v, u)
    h = 1e-5
    p_of = lambda s: c.momentum(q + s * v + 0.5 * s * s * a, v + s * a)[0]  # noqa: E731
    assert abs((p_of(h) - p_of(-h)) / (2 * h)) < 1e-8


def test_names_and_unknown():
    names = problems.names()
    assert names[:3] == ["acrobot", "3crobot", "3crobot-l"]
    assert {"pendulum", "cart-double-pendulum", "chain-2", "chain-10"} <= set(names)
    assert "chain-1" not in names and "chain-11" not in names
    for bad in ["acrobat", "chain-11", "", "ACROBOT"]:
        with pytest.raises(ValueError, match="unknown problem") as info:
            problems.get(bad)
        assert repr(bad) in str(info.value) and "3crobot-l" in str(info.value)


def test_get_builds_fresh_equal_problems():
    a, b = problems.get("3crobot-l"), problems.get("3crobot-l")
    assert a is not b and a.chain is not b.chain
    assert a.chain == b.chain  # (Problem's generated __eq__ cannot compare its array fields)
    for key in ("q0", "v0", "qf", "vf"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert (a.tf_bounds, a.design, a.design_bounds, a.design_equalities) == \
        (b.tf_bounds, b.design, b.design_bounds, b.design_equalities)


# --------------------------------------------------------------------------------------------
# Guesses: generic properties
# --------------------------------------------------------------------------------------------

ALL_SPECS = ["paper", "linear", "random:0", "random:7"]
SOME_PROBLEMS = ["acrobot", "3crobot", "3crobot-l", "pendulum", "cart-double-pendulum", "chain-4"]


@pytest.mark.parametrize("name", SOME_PROBLEMS)
@pytest.mark.parametrize("spec", ALL_SPECS)
def test_guess_shapes_and_determinism(name, spec):
    p = problems.get(name)
    g1, g2 = problems.initial_guess(p, spec), problems.initial_guess(p, spec)
    assert isinstance(g1, Guess)
    lo, hi = p.tf_bounds
    assert lo <= g1.tf <= hi
    assert g1.params.shape == (len(p.design),)
    t = np.linspace(0.0, g1.tf, 9)
    d = p.n_links
    for f in ("q", "v", "u"):
        a, b = getattr(g1, f)(t), getattr(g2, f)(t)
        assert a.shape == (9, d)
        assert np.all(np.isfinite(a))
        np.testing.assert_array_equal(a, b)  # deterministic
        assert getattr(g1, f)(0.5).shape == (d,)
    assert g1.tf == g2.tf
    np.testing.assert_array_equal(g1.params, g2.params)


def test_linear_guess():
    p = problems.get("3crobot-l")
    g = problems.initial_guess(p, "linear")
    assert g.tf == 5.0 and g.source == "linear"
    t = np.array([0.0, 1.25, 5.0])
    np.testing.assert_allclose(g.q(t), np.outer(t / 5.0, [PI, 0, 0]), rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(g.v(t), np.tile([PI / 5, 0, 0], (3, 1)), rtol=1e-15)
    np.testing.assert_array_equal(g.u(t), np.zeros((3, 3)))
    np.testing.assert_array_equal(g.params, [0.5, 0.5])


def test_linear_tf_is_clipped():
    base = problems.get("acrobot")
    for bounds, expect in [((1.0, 2.0), 2.0), ((6.0, 9.0), 6.0), ((3.0, 3.0), 3.0)]:
        p = Problem(name="x", chain=base.chain, q0=base.q0, v0=base.v0, qf=base.qf, vf=base.vf,
                    tf_bounds=bounds)
        assert problems.initial_guess(p, "linear").tf == expect
        assert bounds[0] <= problems.initial_guess(p, "random:3").tf <= bounds[1]


def test_paper_falls_back_to_linear():
    p = problems.get("pendulum")
    g = problems.initial_guess(p, "paper")
    assert "linear" in g.source and "pendulum" in g.source
    np.testing.assert_array_equal(g.q(np.array([2.5])), problems.initial_guess(p, "linear").q(np.array([2.5])))


# --------------------------------------------------------------------------------------------
# Paper guesses: they are what they claim to be
# --------------------------------------------------------------------------------------------

def test_paper_acrobot_frequency_is_the_linearized_one():
    """omega = 0.86 is the lower natural frequency of the hanging acrobot, rounded."""
    chain = problems.get("acrobot").chain
    M = chain.mass_matrix(np.zeros(2))
    K = np.array([[2.0, 0.5], [0.5, 0.5]])  # closed form, checked above
    w = np.sqrt(scipy.linalg.eigh(K, M, eigvals_only=True))
    assert abs(w[0] - 0.8556945) < 1e-6
    assert round(w[0], 2) == problems.PAPER_ACROBOT_OMEGA


def test_paper_acrobot_satisfies_dynamics():
    p = problems.get("acrobot")
    g = problems.initial_guess(p, "paper")
    a, w = problems.PAPER_ACROBOT_AMPLITUDE, problems.PAPER_ACROBOT_OMEGA
    assert g.source == "paper"
    assert g.tf == pytest.approx(2 * PI / w, rel=1e-15)
    t = np.linspace(0.3, g.tf - 0.3, 7)
    u = g.u(t)
    np.testing.assert_array_equal(u[:, 0], 0.0)
    np.testing.assert_allclose(u[:, 1], a * np.sin(w * t), rtol=1e-15)
    # starts at rest hanging down
    np.testing.assert_allclose(g.q(np.array([0.0])), 0.0, atol=1e-15)
    np.testing.assert_allclose(g.v(np.array([0.0])), 0.0, atol=1e-15)
    # v = dq/dt and dv/dt = forward_dynamics(q, v, u), by finite differences of the dense output
    np.testing.assert_allclose(fd_derivative(g.q, t), g.v(t), atol=1e-7)
    acc = p.chain.forward_dynamics(g.q(t), g.v(t), u)
    np.testing.assert_allclose(fd_derivative(g.v, t), acc, atol=1e-7)
    # it is a swing, not a spin: the elbow does not flip over
    ts = np.linspace(0.0, g.tf, 400)
    assert 0.2 < np.abs(g.q(ts)[:, 1]).max() < 1.5
    # energy balance: dE/dt = u . v (power of the elbow torque)
    E = lambda s: p.chain.energy(g.q(s), g.v(s))  # noqa: E731
    np.testing.assert_allclose(fd_derivative(E, t), np.sum(u * g.v(t), axis=1), atol=1e-7)


@pytest.mark.parametrize("name", ["3crobot", "3crobot-l"])
def test_paper_3crobot_guess(name):
    p = problems.get(name)
    g = problems.initial_guess(p, "paper")
    kp, kd = problems.PAPER_3CROBOT_KP, problems.PAPER_3CROBOT_KD
    # c: largest static gravity torque of the straight chain: 1*0.5 + 0.5*1.25 + 0.5*1.75 = 2
    c = 2.0
    assert 1.0 <= g.tf <= 10.0
    # stops when theta_1 first reaches pi
    np.testing.assert_allclose(g.q(np.array([g.tf]))[0, 0], PI, atol=1e-8)
    ts = np.linspace(0.0, g.tf, 300)
    assert np.all(g.q(ts[:-1])[:, 0] < PI)
    # joints 2 and 3 are held near 0 by the PD controller
    assert np.abs(g.q(ts)[:, 1:]).max() < 0.1
    t = np.linspace(0.2, g.tf - 0.2, 6)
    q, v, u = g.q(t), g.v(t), g.u(t)
    np.testing.assert_array_equal(u[:, :2], 0.0)
    np.testing.assert_allclose(u[:, 2], -kp * q[:, 2] - kd * v[:, 2], rtol=1e-14, atol=1e-15)
    # the simulated copy is fully actuated: u_full = (c, PD_2, PD_3)
    full = pm.Chain(p.chain.lengths, p.chain.masses, p.chain.com, p.chain.inertia,
                    joint_types="RRR", actuated=[True] * 3, gravity=1.0)
    u_full = np.column_stack([np.full(t.size, c), -kp * q[:, 1] - kd * v[:, 1], u[:, 2]])
    np.testing.assert_allclose(fd_derivative(g.q, t), v, atol=1e-7)
    # (the error, ~2e-6, is the dense interpolant's, independent of the FD step)
    np.testing.assert_allclose(fd_derivative(g.v, t), full.forward_dynamics(q, v, u_full), atol=1e-5)
    # and infeasible for the underactuated problem, on purpose
    gap = fd_derivative(g.v, t) - p.chain.forward_dynamics(q, v, u)
    assert np.abs(gap).max() > 0.1
    if name == "3crobot-l":
        np.testing.assert_array_equal(g.params, [0.5, 0.5])


# --------------------------------------------------------------------------------------------
# Random guesses
# --------------------------------------------------------------------------------------------

def test_random_guesses_differ_and_respect_bounds():
    p = problems.get("3crobot-l")
    t = np.linspace(0.0, 1.0, 11)
    seen = []
    for seed in range(40):
        g = problems.initial_guess(p, f"random:{seed}")
        assert g.source == f"random:{seed}"
        assert 1.0 <= g.tf <= 10.0
        assert np.all(g.params >= 0.05) and np.all(g.params <= 0.95)
        assert abs(g.params.sum() - 1.0) < 1e-14
        tt = t * g.tf
        q = g.q(tt)
        # boundary values of linear are kept (the sine modes vanish at both ends)
        np.testing.assert_allclose(q[0], p.q0, atol=1e-14)
        np.testing.assert_allclose(q[-1], p.qf, atol=1e-13)
        # v is the derivative of q
        mid = tt[1:-1]
        np.testing.assert_allclose(fd_derivative(g.q, mid), g.v(mid), atol=1e-8)
        u = g.u(tt)
        np.testing.assert_array_equal(u[:, :2], 0.0)  # passive joints
        assert 0.0 < np.abs(u[:, 2]).max() < 2.0       # moderate
        seen.append(np.concatenate([q.ravel(), u.ravel(), [g.tf], g.params]))
    seen = np.array(seen)
    # all seeds differ pairwise
    dist = np.abs(seen[:, None, :] - seen[None, :, :]).max(axis=2)
    assert np.all(dist[~np.eye(len(seen), dtype=bool)] > 1e-3)
    assert np.ptp(seen[:, -3]) > 0.5  # tf varies
    assert np.ptp(seen[:, -2]) > 0.1  # l2 varies


def test_random_is_a_perturbation_of_linear():
    p = problems.get("acrobot")
    lin = problems.initial_guess(p, "linear")
    g = problems.initial_guess(p, "random:5")
    t = np.linspace(0, g.tf, 50)
    dev = g.q(t) - (p.q0 + np.outer(t / g.tf, p.qf - p.q0))
    assert 0.0 < np.abs(dev).max() < 0.5 * (1 + 1 / 2 + 1 / 3)
    assert abs(np.log(g.tf / lin.tf)) <= 0.3 + 1e-12


# --------------------------------------------------------------------------------------------
# Guesses from solutions; bad specs
# --------------------------------------------------------------------------------------------

def test_guess_from_solution_and_file(tmp_path):
    ps = make_poly_solution(n=12, tf=4.2, problem="3crobot-l", params={"l2": 0.3, "l3": 0.7})
    sol = ps.sol
    p = problems.get("3crobot-l")
    t = np.linspace(0.0, sol.tf, 17)
    g = problems.initial_guess(p, sol)
    assert g.tf == sol.tf
    np.testing.assert_array_equal(g.params, [0.3, 0.7])
    np.testing.assert_array_equal(g.q(t), sol.q_at(t))
    np.testing.assert_array_equal(g.u(t), sol.u_at(t))
    np.testing.assert_array_equal(g.v(t), sol.v_at(t))
    path = tmp_path / "s.npz"
    sol.save(path)
    for spec in (str(path), path):
        gf = problems.initial_guess(p, spec)
        np.testing.assert_array_equal(gf.q(t), g.q(t))
        np.testing.assert_array_equal(gf.params, g.params)
    # a 3crobot-l solution warm-starts 3crobot (no design): params dropped
    g3 = problems.initial_guess(problems.get("3crobot"), sol)
    assert g3.params.shape == (0,)
    # but not the acrobot: wrong number of coordinates
    with pytest.raises(ValueError, match="3 coordinates"):
        problems.initial_guess(problems.get("acrobot"), sol)
    # a 3crobot solution gives 3crobot-l its chain's lengths as params
    s3 = make_poly_solution(n=8, problem="3crobot").sol
    np.testing.assert_array_equal(problems.initial_guess(p, s3).params, [0.5, 0.5])


@pytest.mark.parametrize("spec, named", [
    ("paperx", "'paperx'"),
    ("Linear", "'Linear'"),
    ("random", "'random'"),
    ("random:", "random:"),
    ("random:-1", "'-1'"),
    ("random:1.5", "'1.5'"),
    ("random:abc", "'abc'"),
    ("random: 3", "' 3'"),
    ("nowhere/solution.npz", "nowhere/solution.npz"),
    (42, "42"),
    (None, "None"),
])
def test_bad_specs(spec, named):
    p = problems.get("acrobot")
    with pytest.raises(ValueError) as info:
        problems.initial_guess(p, spec)
    msg = str(info.value)
    assert named in msg
    assert "random:SEED" in msg and "linear" in msg and "paper" in msg  # lists the valid forms
    with pytest.raises(ValueError):
        problems.parse_guess_spec(spec)


def test_bad_file_spec(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=np.zeros(3))
    with pytest.raises(ValueError, match="lacks the keys"):
        problems.initial_guess(problems.get("acrobot"), str(bad))
    junk = tmp_path / "junk.txt"
    junk.write_text("not a zip")
    with pytest.raises(ValueError, match="not a solution .npz"):
        problems.initial_guess(problems.get("acrobot"), str(junk))


def test_parse_guess_spec_kinds(tmp_path):
    assert problems.parse_guess_spec("paper") == ("paper", None)
    assert problems.parse_guess_spec("linear") == ("linear", None)
    assert problems.parse_guess_spec("random:0") == ("random", 0)
    assert problems.parse_guess_spec("random:0012") == ("random", 12)
    f = tmp_path / "x.npz"
    f.write_bytes(b"")
    assert problems.parse_guess_spec(str(f)) == ("file", str(f))


def _every_kind_of_problem():
    """Every preset, plus one with each optional field (bounds with inf, soft goal, path
    constraints, damping, a design, free ends, time weight)."""
    from dataclasses import replace

    out = [problems.get(n) for n in problems.names()]
    a = problems.get("acrobot")
    out.append(replace(a, q_bounds=(np.array([-np.inf, -4.0]), np.array([np.inf, 4.0])),
                       u_bounds=(np.array([-1.0, -2.5]), np.array([1.0, 2.5])), goal_weights=[1.0, 0.0, 2.5, 0.0],
                       path_constraints=(pm.keep_out(1, (0.5, 0.3), 0.2), pm.tip_bound(0, "x", -1.0, 1.0),
                                         pm.tip_bound(1, "y", upper=1.7)),
                       qf=np.array([np.pi, np.nan]), time_weight=0.125, effort_weights=np.array([0.3])))
    out.append(replace(a, chain=pm.Chain.uniform_rods([1.0, 0.8], actuated=[False, True], damping=[0.1, 0.02])))
    return out


@pytest.mark.parametrize("problem", _every_kind_of_problem(), ids=lambda p: p.name)
def test_dump_reads_like_the_hand_written_files_and_round_trips(problem, tmp_path):
    """``dump`` writes one array per line (``examples/double_pendulum.toml``'s style) and
    ``load`` reads back the same problem, every float exactly."""
    from pmoc_rs.problem_file import dumps, loads

    text = dumps(problem)
    lines = text.splitlines()
    assert all("=" in ln or ln.startswith("[") for ln in lines), text  # no value on a line of its own
    assert any(ln.startswith("q0 = [") and ln.endswith("]") for ln in lines)
    def data(p):  # every field but the preset name a file does not carry; nan compared as text
        return repr({k: v for k, v in p.to_dict().items() if k != "preset"})

    assert data(loads(text)) == data(problem)
    problems.dump(problem, tmp_path / "p.toml")
    assert data(problems.load(tmp_path / "p.toml")) == data(problem)
