"""The NLP and the solve (issue 4): derivatives against finite differences and Ipopt's own
checker, the pmoc/dae identity of docs/theory.md §4, end-to-end solves, and bad input."""

from __future__ import annotations

import re

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs.problem import Guess, Problem
from pmoc_rs.solve import build_core, initial_point, variable_bounds

from conftest import check_derivatives, random_point

METHODS = [("pmoc", "gauss"), ("pmoc", "lobatto"), ("pmoc", "quadrature"), ("dae", "gauss"),
           ("ode", "gauss"), ("galerkin", "gauss")]


def _random_point(core, rng):
    return random_point(core, rng)


def _fd_check(core, seed):
    rng = np.random.default_rng(seed)
    z = _random_point(core, rng)
    return check_derivatives(core, z, rng.uniform(-1, 1, core.n_cons), obj_factor=1.3)


@pytest.mark.parametrize("method,metric", METHODS)
@pytest.mark.parametrize("problem,grid,n", [("acrobot", "chebyshev-lobatto", 6),
                                             ("3crobot-l", "legendre-gauss", 5)])
def test_jacobian_and_hessian_match_finite_differences(method, metric, problem, grid, n):
    core = build_core(pm.problems.get(problem), method, n, grid, metric)
    hmax = _fd_check(core, seed=n + len(method))
    assert hmax > 1e-3  # the Hessian is not trivially zero


def test_fixed_final_time_derivatives():
    p = pm.problems.get("acrobot")
    fixed = Problem(name="fixed", chain=p.chain, q0=p.q0, v0=p.v0, qf=p.qf, vf=p.vf, tf_bounds=(3.0, 3.0))
    for method, metric in METHODS:
        core = build_core(fixed, method, 6, "chebyshev-lobatto", metric)
        assert not core.layout.free_tf
        _fd_check(core, seed=3)


def test_ipopt_derivative_checker_finds_no_errors(tmp_path):
    import cyipopt

    problem = pm.problems.get("acrobot")
    core = build_core(problem, "pmoc", 8, "chebyshev-lobatto", "gauss")
    z0 = initial_point(core, problem, pm.problems.initial_guess(problem, "paper"))
    lb, ub = variable_bounds(core, problem)

    class Obj:
        objective = core.objective
        gradient = core.gradient
        constraints = core.constraints
        jacobian = core.jacobian

        def jacobianstructure(self):
            return core.jacobian_structure()

        def hessianstructure(self):
            return core.hessian_structure()

        def hessian(self, x, lam, sigma):
            return core.hessian(x, float(sigma), np.ascontiguousarray(lam))

    nlp = cyipopt.Problem(n=core.n_vars, m=core.n_cons, problem_obj=Obj(), lb=lb, ub=ub,
                          cl=np.zeros(core.n_cons), cu=np.zeros(core.n_cons))
    log = tmp_path / "ipopt.log"
    for k, v in [("derivative_test", "second-order"), ("derivative_test_tol", 2e-2), ("derivative_test_perturbation", 1e-8),
                 ("max_iter", 1), ("print_level", 0), ("sb", "yes"),
                 ("output_file", str(log)), ("file_print_level", 5)]:
        nlp.add_option(k, v)
    nlp.solve(z0)
    # Ipopt's checker uses one-sided differences (error ~ perturbation * |f''|) and measures
    # relative error against max(|fd|, 1e-4), so its noise floor here is ~1e-2; a wrong
    # derivative shows as O(1). The precise checks are the central-difference tests above.
    text = log.read_text()
    assert "Starting derivative checker" in text
    assert "No errors detected by derivative checker." in text, text[:3000]


@pytest.mark.parametrize("grid", ["chebyshev-lobatto", "legendre-gauss", "chebyshev-gauss"])
def test_pmoc_gauss_equals_minus_metric_times_dae(grid):
    problem = pm.problems.get("acrobot")
    n = 10
    pmoc = build_core(problem, "pmoc", n, grid, "gauss")
    dae = build_core(problem, "dae", n, grid, "gauss")
    z = _random_point(pmoc, np.random.default_rng(5))
    g = pm.Grid(n, grid).metric("gauss")
    nd = pmoc.layout.n_dynamics
    rp = pmoc.constraints(z)[:nd].reshape(n, 2)
    rd = dae.constraints(z)[:nd].reshape(n, 2)
    np.testing.assert_allclose(rp, -g @ rd, rtol=0, atol=1e-12 * np.abs(rp).max())


def _boundary_errors(sol, problem):
    return max(np.abs(sol.q_at(0.0) - problem.q0).max(), np.abs(sol.v_at(0.0) - problem.v0).max(),
               np.abs(sol.q_at(sol.tf) - problem.qf).max(), np.abs(sol.v_at(sol.tf) - problem.vf).max())


@pytest.fixture(scope="module")
def acrobot32():
    return pm.solve("acrobot", method="pmoc", n=32, guess="paper")


def test_acrobot_converges_with_tight_boundary_conditions(acrobot32):
    sol = acrobot32
    problem = pm.problems.get("acrobot")
    assert sol.success, sol.status
    assert sol.status == "solve_succeeded"
    assert sol.iterations > 0
    assert _boundary_errors(sol, problem) <= 1e-8
    assert 1.0 <= sol.tf <= 10.0
    # The passive joint carries no force; the cost is the quadrature of u^2.
    assert np.all(sol.u[:, 0] == 0.0)
    w = pm.Grid(32, "chebyshev-lobatto").quadrature_weights() * sol.tf / 2
    assert sol.cost == pytest.approx(float(w @ sol.u[:, 1] ** 2), rel=1e-12)
    assert set(sol.timings) == {"total_s", "setup_s", "ipopt_s", "callbacks_s"}
    assert 0 < sol.timings["callbacks_s"] < sol.timings["ipopt_s"] <= sol.timings["total_s"]
    assert sol.multipliers["dynamics"].shape == (64,)


def test_a_second_identical_run_gives_the_identical_cost(acrobot32):
    again = pm.solve("acrobot", method="pmoc", n=32, guess="paper")
    assert again.cost == acrobot32.cost
    assert again.iterations == acrobot32.iterations
    np.testing.assert_array_equal(again.q, acrobot32.q)


def test_save_load_round_trip(acrobot32, tmp_path):
    path = tmp_path / "acrobot.npz"
    acrobot32.save(path)
    back = pm.load(path)
    for key in ("t", "q", "v", "u"):
        np.testing.assert_array_equal(getattr(back, key), getattr(acrobot32, key))
    assert (back.cost, back.tf, back.status, back.iterations) == (
        acrobot32.cost, acrobot32.tf, acrobot32.status, acrobot32.iterations)


def test_warm_start_on_a_finer_grid_converges_fast(acrobot32):
    finer = pm.solve("acrobot", method="pmoc", n=40, guess=acrobot32)
    assert finer.success
    assert finer.iterations < acrobot32.iterations
    # The cost itself moves with n (12% from n = 32 to 40 here): these optima are not resolved
    # (docs/theory.md §7), which is what the certificates are for.
    problem = pm.problems.get("acrobot")
    core = build_core(problem, "pmoc", 40, "chebyshev-lobatto", "gauss")
    z0 = initial_point(core, problem, pm.problems.initial_guess(problem, acrobot32))
    t = acrobot32.tf * np.asarray(core.layout.blocks["q"].times)
    np.testing.assert_allclose(z0[:80].reshape(40, 2), acrobot32.q_at(t), rtol=0, atol=1e-12)


def test_design_problem_keeps_the_length_equality():
    sol = pm.solve("3crobot-l", method="pmoc", n=16, guess="linear")
    assert sol.success, sol.status
    l2, l3 = sol.params["l2"], sol.params["l3"]
    assert abs(l2 + l3 - 1.0) <= 1e-12
    assert 0.05 <= l2 <= 0.95 and 0.05 <= l3 <= 0.95
    np.testing.assert_allclose(sol.chain.lengths, [1.0, l2, l3], rtol=0, atol=0)
    np.testing.assert_allclose(sol.chain.masses, [1.0, l2, l3])


@pytest.mark.parametrize("method,metric", METHODS)
def test_every_method_solves_the_acrobot(method, metric):
    sol = pm.solve("acrobot", method=method, metric=metric, n=16, guess="paper")
    assert sol.success, (method, metric, sol.status)
    assert _boundary_errors(sol, pm.problems.get("acrobot")) <= 1e-7
    assert sol.metric == (metric if method == "pmoc" else "-")


def test_limited_memory_hessian_option():
    sol = pm.solve("acrobot", n=12, hessian="limited-memory", max_iter=3000)
    assert sol.success, sol.status


def test_solver_failure_is_reported_not_raised():
    sol = pm.solve("acrobot", n=16, max_iter=2)
    assert not sol.success
    assert sol.status == "maximum_iterations_exceeded"
    assert sol.iterations == 2


@pytest.mark.parametrize("kwargs,match", [
    ({"method": "collocation"}, r"unknown method 'collocation'; valid: pmoc, dae, ode, galerkin"),
    ({"metric": "euclid"}, r"unknown metric 'euclid'; valid: gauss, lobatto, quadrature"),
    ({"grid": "uniform"}, r"unknown grid 'uniform'; valid: chebyshev-lobatto"),
    ({"n": 3}, r"n = 3 is too small"),
    ({"n": 8.5}, r"n must be an integer, got 8.5"),
    ({"n": True}, r"n must be an integer, got True"),
    ({"guess": "warm"}, r"bad guess 'warm'"),
    ({"hessian": "bfgs"}, r"hessian='bfgs'"),
    ({"max_iter": 2.5}, r"max_iter=2.5 must be an integer"),
])
def test_bad_arguments_raise_value_error_naming_the_value(kwargs, match):
    with pytest.raises(ValueError, match=match):
        pm.solve("acrobot", **kwargs)


def test_unknown_problem_lists_the_valid_ones():
    with pytest.raises(ValueError, match=r"unknown problem 'acrobat'.*acrobot, 3crobot, 3crobot-l"):
        pm.solve("acrobat")


@pytest.mark.parametrize("bounds,match", [((5.0, 2.0), "inverted"), ((0.0, 2.0), "positive"),
                                          ((-1.0, 2.0), "positive")])
def test_bad_tf_bounds(bounds, match):
    p = pm.problems.get("acrobot")
    with pytest.raises(ValueError, match=match):
        Problem(name="x", chain=p.chain, q0=p.q0, v0=p.v0, qf=p.qf, vf=p.vf, tf_bounds=bounds)


def test_bad_guesses_name_the_problem():
    good = pm.problems.initial_guess(pm.problems.get("acrobot"), "linear")
    nan_q = Guess(tf=3.0, params=[], q=lambda t: np.full((len(t), 2), np.nan), u=good.u)
    with pytest.raises(ValueError, match=r"guess q is not finite"):
        pm.solve("acrobot", n=8, guess=nan_q)
    wrong = Guess(tf=3.0, params=[], q=lambda t: np.zeros((len(t), 3)), u=good.u)
    with pytest.raises(ValueError, match=re.escape("guess q has shape (8, 3), expected (8, 2)")):
        pm.solve("acrobot", n=8, guess=wrong)
    with pytest.raises(ValueError, match="tf must be finite and positive"):
        Guess(tf=float("nan"), params=[], q=good.q, u=good.u)


def test_core_rejects_bad_points_without_crashing():
    core = build_core(pm.problems.get("acrobot"), "pmoc", 6, "chebyshev-lobatto", "gauss")
    with pytest.raises(ValueError, match="z has 3 entries"):
        core.constraints(np.zeros(3))
    z = np.zeros(core.n_vars)
    z[0] = np.nan
    with pytest.raises(ValueError, match=r"z\[0\] = NaN is not finite"):
        core.jacobian(z)
    z = np.zeros(core.n_vars)
    z[core.layout.tf] = -1.0
    with pytest.raises(ValueError, match="tf = -1 must be positive"):
        core.hessian(z, 1.0, np.zeros(core.n_cons))
    with pytest.raises(ValueError, match="lambda has 2 entries"):
        core.hessian(np.ones(core.n_vars), 1.0, np.zeros(2))


@pytest.mark.parametrize("segments", [1, 3])
def test_ode_guess_without_velocities_starts_from_the_derivative_of_q(segments):
    """``Guess(v=None)``: the ``v`` unknowns of ``ode`` start at dq/dt of the interpolated ``q``
    (a cubic here, exact on 8 nodes), not at zero."""
    problem = pm.problems.get("acrobot")
    core = build_core(problem, "ode", 8, "chebyshev-lobatto", "gauss", None, segments)
    g = Guess(tf=3.0, params=np.zeros(0), q=lambda t: np.stack([t ** 3, 1 - t ** 2], axis=1),
              u=lambda t: np.zeros((len(t), 2)))
    z = initial_point(core, problem, g)
    lay = core.layout
    t = 3.0 * np.asarray(lay.blocks["v"].times)
    want = np.stack([3 * t ** 2, -2 * t], axis=1)
    np.testing.assert_allclose(z[lay.blocks["v"].offset:lay.blocks["v"].stop].reshape(-1, 2), want, atol=1e-10)
    # The layout is data: the blocks tile z up to tf, whatever the method.
    for method in ("ode", "pmoc", "dmoc"):
        lay = build_core(problem, method, 8, "chebyshev-lobatto", "gauss").layout
        ends = sorted((b.offset, b.stop) for b in lay.blocks.values())
        assert ends[0][0] == 0 and all(a[1] == b[0] for a, b in zip(ends, ends[1:])) and ends[-1][1] == lay.tf
        assert lay.tf + 1 == lay.p and lay.n_vars == lay.p + lay.n_design


@pytest.mark.parametrize("method", ["pmoc", "ode", "dae"])
def test_a_solution_rebuilds_exactly_on_its_own_mesh(method, tmp_path):
    # u jumps at segment junctions, where an interpolant has one value: a warm start on the same
    # mesh must take the node values as they are (it used to violate the dynamics by 7e-3 on
    # this acrobot and by 99 on 3crobot, so "warm" starts began far from the solution).
    p = pm.problems.get("acrobot")
    s = pm.solve(p, method=method, n=16, segments=4, guess="linear", max_iter=1000, print_level=0)
    assert s.success
    jumps = np.abs(np.diff(s.u[:, 1]))[15::16][:3]
    assert jumps.max() > 1e-3  # the junction values of u do differ
    f = list(s.segment_bounds / s.tf)
    f[0], f[-1] = 0.0, 1.0
    core = build_core(p, method, 16, s.grid, "gauss", segments=f)
    for sol in (s, pm.solution.load(_saved(s, tmp_path))):
        z = initial_point(core, p, sol.as_guess())
        assert np.abs(core.constraints(z)).max() < 1e-5  # Ipopt's own tolerance on the rows
    # the interpolants alone (no node values) miss the junctions' second u
    from dataclasses import replace

    z = initial_point(core, p, replace(s.as_guess(), nodes=None))
    assert np.abs(core.constraints(z)).max() > 1e-4
    again = pm.solve(p, method=method, n=16, segments=f, guess=s, print_level=0)
    assert again.success and again.iterations <= 3 and again.cost == pytest.approx(s.cost, rel=1e-8)


def _saved(sol, tmp_path):
    path = tmp_path / "s.npz"
    sol.save(path)
    return path
