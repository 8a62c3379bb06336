"""Certificates (pmoc_rs.verify): each field against a case with a known answer, and
certificates that pass on exactly physical trajectories and fail on perturbed or
under-resolved ones."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pmoc_rs as pm
from pmoc_rs.cli import main
from pmoc_rs.verify import differentiation_matrix

TF = 3.0


def _chain():
    return pm.Chain.uniform_rods([1.0, 1.0], actuated=[False, True])


def _control(t):
    t = np.asarray(t, float)
    u = np.zeros(t.shape + (2,))
    u[..., 1] = 0.02 * np.sin(1.3 * t) + 0.007 * np.cos(0.7 * t)
    return u


@pytest.fixture(scope="module")
def motion():
    """A smooth physical motion of the 2-link chain: ``motion(t)`` integrates with DOP853
    (rtol = atol = 1e-13) from node to node, so every sample is a step end, not a dense-output
    interpolant (whose own error would show in q''). A gentle motion (amplitude ~0.13 rad): larger
    swings excite the fast elbow mode and need far more than 40 nodes for q'' to 1e-6."""
    chain = _chain()

    def rhs(t, y):
        return np.concatenate([y[2:], chain.forward_dynamics(y[:2], y[2:], _control(t))])

    def sample(times):
        y = np.array([0.1, 0.05, 0.0, 0.0])
        out, t0 = [], 0.0
        for t1 in times:
            if t1 > t0:
                r = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=1e-13, atol=1e-13)
                assert r.success
                y, t0 = r.y[:, -1], t1
            out.append(y)
        return np.array(out).T

    return sample


def _cheb_times(n, a=0.0, b=TF):
    tau = -np.cos(np.pi * np.arange(n) / (n - 1))
    return a + (b - a) * (tau + 1.0) / 2.0


def _solution(t, q, v, u, problem="custom", segment_bounds=None, cost=0.0, tf=TF, chain=None):
    return pm.Solution(problem=problem, method="ode", grid="chebyshev-lobatto", metric="-",
                       n=len(t) if segment_bounds is None else len(t) // (len(segment_bounds) - 1),
                       t=t, q=q, v=v, u=u, tf=tf, params={}, chain=chain or _chain(), cost=cost, iterations=0,
                       status="test", success=True, timings={}, segment_bounds=segment_bounds)


def _physical(motion, n, bump=0.0):
    t = _cheb_times(n)
    y = motion(t).T
    q = y[:, :2].copy()
    q[:, 1] += bump * np.exp(-((t - TF / 2) / 0.3) ** 2)
    return _solution(t, q, y[:, 2:], _control(t))


def test_exact_physical_trajectory_is_certified(motion):
    c = pm.verify(_physical(motion, 40))
    assert c.certified, c.summary()
    assert c.residual_rel < 1e-8
    assert c.boundary_source == "nodes" and c.boundary_error < 1e-10
    assert c.replay_status == "ok" and c.replay_full < 1e-9 and c.replay_half <= c.replay_full
    assert c.n_check >= 2000


def test_perturbed_trajectory_fails_with_the_residual_rising(motion):
    good = pm.verify(_physical(motion, 40), replay=False)
    bad = pm.verify(_physical(motion, 40, bump=1e-4), replay=False)
    assert not bad.certified
    assert bad.residual_rel > 1e3 * good.residual_rel and bad.residual_rel > 1e-6
    # A larger bump, a larger residual (linear in the bump for a small bump).
    worse = pm.verify(_physical(motion, 40, bump=1e-3), replay=False)
    assert worse.residual_abs == pytest.approx(10 * bad.residual_abs, rel=0.05)
    assert any("residual" in r for r in bad.reasons)


def test_under_resolved_trajectory_fails(motion):
    c = pm.verify(_physical(motion, 8))
    assert not c.certified
    assert c.residual_rel > 1e-4
    assert c.replay_full > 1e-6


def test_segmented_physical_trajectory_is_certified(motion):
    bounds = np.array([0.0, 1.0, 1.8, TF])
    t = np.concatenate([_cheb_times(24, a, b) for a, b in zip(bounds[:-1], bounds[1:])])
    y = motion(t).T
    c = pm.verify(_solution(t, y[:, :2], y[:, 2:], _control(t), segment_bounds=bounds))
    assert c.n_segments == 3 and c.certified, c.summary()
    assert c.replay_full < 1e-9


def test_residual_has_its_closed_form_on_a_pendulum():
    # Pendulum rod: M = 1/3, g(q) = sin(q)/2; q = a t^2, u = 0: r(t) = 2a/3 + sin(a t^2)/2.
    chain = pm.Chain.uniform_rods([1.0])
    a, tf = 0.4, 2.0
    t = _cheb_times(6, 0.0, tf)
    q = (a * t**2)[:, None]
    s = _solution(t, q, (2 * a * t)[:, None], np.zeros((6, 1)), chain=chain, tf=tf)
    c = pm.verify(s, replay=False, n_check=4000)
    fine = np.linspace(0, tf, 200001)
    r = 2 * a / 3 + 0.5 * np.sin(a * fine**2)
    assert c.residual_abs == pytest.approx(np.max(np.abs(r)), rel=1e-6)
    assert c.residual_scale == pytest.approx(0.5 * np.max(np.abs(np.sin(a * fine**2))), rel=1e-6)
    assert c.residual_nodes_abs == pytest.approx(np.max(np.abs(2 * a / 3 + 0.5 * np.sin(q[:, 0]))), rel=1e-12)


def test_a_control_offset_shows_as_exactly_that_residual(motion):
    s = _physical(motion, 40)
    s.u[:, 1] += 0.01
    c = pm.verify(s, replay=False)
    assert c.residual_abs == pytest.approx(0.01, rel=1e-6)


def test_cost_is_the_integral_of_the_control_interpolant():
    # u_2(t) = t on [0, 2]: integral of t^2 = 8/3, whatever cost is stored; u_1 is passive.
    t = _cheb_times(5, 0.0, 2.0)
    u = np.stack([np.ones(5), t], axis=1)
    s = _solution(t, np.zeros((5, 2)), np.zeros((5, 2)), u, tf=2.0, cost=1.0)
    c = pm.verify(s, replay=False)
    assert c.cost_recomputed == pytest.approx(8.0 / 3.0, rel=1e-14)
    assert c.cost_stored == 1.0 and c.cost_error == pytest.approx(8.0 / 3.0 - 1.0, rel=1e-14)


def test_boundary_errors_against_a_preset_are_the_known_offsets():
    # pendulum preset: q0 = 0, v0 = 0, qf = pi, vf = 0. q = delta + (pi - delta) S(t/tf) + eps t/tf,
    # S = 3s^2 - 2s^3: errors q0 = delta, qf = eps, v0 = eps/tf, vf = eps/tf.
    chain = pm.Chain.uniform_rods([1.0])
    tf, delta, eps = 4.0, 1e-3, 2e-5
    t = _cheb_times(8, 0.0, tf)
    s_ = t / tf
    q = (delta + (math.pi - delta) * (3 * s_**2 - 2 * s_**3) + eps * s_)[:, None]
    sol = _solution(t, q, np.zeros((8, 1)), np.zeros((8, 1)), problem="pendulum", chain=chain, tf=tf)
    c = pm.verify(sol, replay=False)
    assert c.boundary_source == "preset"
    assert c.boundary["q0"] == pytest.approx(delta, rel=1e-10)
    assert c.boundary["qf"] == pytest.approx(eps, rel=1e-8)
    assert c.boundary["v0"] == pytest.approx(eps / tf, rel=1e-8)
    assert c.boundary["vf"] == pytest.approx(eps / tf, rel=1e-8)
    assert c.boundary_error == pytest.approx(delta, rel=1e-10) and not c.certified
    assert any("boundary" in r for r in c.reasons)


def test_replay_of_a_known_motion_from_the_preset_start():
    # Pendulum under u = M q'' + g(q) for q = pi (3s^2 - 2s^3): the replay from rest follows q.
    # The control is then exactly physical only as far as its degree-(n-1) interpolant is; with
    # n = 40 on tf = 4 that is ~1e-12.
    chain = pm.Chain.uniform_rods([1.0])
    tf, n = 4.0, 40
    t = _cheb_times(n, 0.0, tf)
    s_ = t / tf
    q = math.pi * (3 * s_**2 - 2 * s_**3)
    qdd = math.pi * (6 - 12 * s_) / tf**2
    u = (qdd / 3 + 0.5 * np.sin(q))[:, None]
    v = (math.pi * (6 * s_ - 6 * s_**2) / tf)[:, None]
    sol = _solution(t, q[:, None], v, u, problem="pendulum", chain=chain, tf=tf)
    c = pm.verify(sol)
    assert c.replay_start.startswith("preset")
    assert c.replay_full < 1e-8 and c.replay_final_q < 1e-8 and c.replay_final_v < 1e-8
    assert c.certified, c.summary()


def test_differentiation_matrix_is_exact_on_polynomials():
    x = np.sort(np.random.default_rng(3).uniform(-1, 1, 9))
    D = differentiation_matrix(x)
    assert np.allclose(D @ x**5, 5 * x**4, atol=1e-10)
    assert np.allclose(D @ np.ones(9), 0.0, atol=1e-12)


def test_dmoc_solution_verifies_and_its_cost_is_exact():
    s = pm.solve("pendulum", method="dmoc", n=16, guess="linear")
    c = pm.verify(s, replay=False)
    assert c.n_segments == 16 and c.n_nodes == 32
    assert c.cost_error < 1e-12 * max(1.0, c.cost_stored)
    # A piecewise-linear q has q'' = 0 and q' = the step slopes: the residual is O(h), honest.
    assert not c.certified


def test_to_dict_is_json_and_summary_names_the_verdict(motion):
    c = pm.verify(_physical(motion, 16))
    d = json.loads(json.dumps(c.to_dict()))
    assert d["certified"] is False and set(d["boundary"]) == {"q0", "v0", "qf", "vf"}
    assert "NOT certified" in c.summary()


def test_bad_arguments():
    with pytest.raises(ValueError, match="n_check"):
        pm.verify(pm.solve("pendulum", n=6, guess="linear", max_iter=3), n_check=0)
    with pytest.raises(ValueError, match="cannot read"):
        pm.verify("/nonexistent/file.npz")


def test_cli_exit_codes(motion, tmp_path, capsys):
    good, bad = tmp_path / "good.npz", tmp_path / "bad.npz"
    _physical(motion, 40).save(good)
    _physical(motion, 10).save(bad)
    assert main(["verify", str(good), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["certified"] is True and out["residual_rel"] < 1e-8
    assert main(["verify", str(bad)]) == 1
    assert "NOT certified" in capsys.readouterr().out
    assert main(["verify", str(tmp_path / "missing.npz")]) == 2
    assert "missing.npz" in capsys.readouterr().err
    np.savez(tmp_path / "nokeys.npz", t=np.zeros(3))
    assert main(["verify", str(tmp_path / "nokeys.npz")]) == 2
    assert "lacks the keys" in capsys.readouterr().err


def test_refinement_hands_its_certificate_to_the_callers():
    """solve(refine=True) keeps the certificate it computed on the solution; certificate_of reuses
    it (same tolerance, default check times) and otherwise computes one; both say the same."""
    from pmoc_rs.verify import certificate_of

    sol = pm.solve("pendulum", method="ode", n=12, segments=2, guess="linear", refine=True, time_budget=30)
    assert sol.certified and sol.certificate is not None and not sol.certificate.replay
    assert certificate_of(sol) is sol.certificate
    fresh = pm.verify(sol, replay=False)
    assert fresh.certified == sol.certificate.certified
    assert fresh.residual_rel == pytest.approx(sol.certificate.residual_rel, rel=1e-12, abs=1e-18)
    assert certificate_of(sol, tol=1e-3) is not sol.certificate  # another tolerance: computed anew
    assert pm.load(sol.to_bytes()).certificate is None  # files do not carry it
