"""Box bounds between the nodes (``solve(bounds="everywhere")``, ``HullCore``): the Bernstein rows
are the interpolant's coefficients, their derivatives are exact, the guarantee holds on a dense
sampling, and a pure minimum-time (bang-bang) optimum certifies with them where node bounds
overshoot."""

from dataclasses import replace

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs import _core
from pmoc_rs.solve import MAX_HULL_NODES, build_core, constraint_bounds

from conftest import check_derivatives, random_point


def _bounded_acrobot():
    return replace(pm.problems.get("acrobot"), u_bounds=([-np.inf, -3.0], [np.inf, 2.0]),
                   q_bounds=([-1.0, -np.inf], [4.0, np.inf]), v_bounds=([-5.0, -6.0], [5.0, 6.0]))


@pytest.mark.parametrize("method,grid", [("ode", "chebyshev-lobatto"), ("pmoc", "legendre-gauss"),
                                         ("dae", "chebyshev-gauss")])
def test_hull_rows_are_the_bernstein_coefficients_with_exact_derivatives(method, grid):
    p = _bounded_acrobot()
    if method != "ode":
        p = replace(p, v_bounds=None)
    p = replace(p, path_constraints=(pm.tip_bound(1, "y", lower=-1.5),))
    m, k = 6, 3
    core = build_core(p, method, m, grid, "gauss", None, k, None, "everywhere")
    lay = core.layout
    assert isinstance(core, _core.NlpCore)  # every row in the one Rust NLP
    assert lay.n_path == lay.n_nodes and lay.hull == lay.path + lay.n_path and lay.hull + lay.n_hull == core.n_cons
    rng = np.random.default_rng(2)
    z = random_point(core, rng)
    c = np.asarray(core.constraints(z))
    interior = m - 2 if grid.endswith("lobatto") else m
    comps = 1 + 1 + (2 if method == "ode" else 0)  # q1 and u (the elbow) bounded, q2 not; v both (ode)
    assert lay.n_hull == comps * k * interior
    assert list(lay.hull_segments) == list(np.tile(np.repeat(np.arange(k), interior), comps))
    # The first rows: q1 on segment 0, against the Bernstein coefficients from pm.Grid.
    b = pm.Grid(m, grid).bernstein_matrix()
    keep = slice(1, m - 1) if grid.endswith("lobatto") else slice(0, m)
    q1 = z[lay.q:lay.q + m * 2].reshape(m, 2)[:, 0]
    np.testing.assert_allclose(c[lay.hull:lay.hull + interior], (b @ q1)[keep], rtol=1e-13, atol=1e-13)
    cl, cu = constraint_bounds(core, p)
    assert cl[lay.hull] == -1.0 and cu[lay.hull] == 4.0
    assert np.all(cl[lay.hull - lay.n_nodes:lay.hull] == -1.5)  # the path rows keep theirs
    assert check_derivatives(core, z, rng.uniform(-1, 1, core.n_cons)) > 1e-3


def test_bad_bounds_choice_and_too_many_nodes():
    p = _bounded_acrobot()
    with pytest.raises(ValueError, match="bounds"):
        pm.solve(p, method="ode", n=6, bounds="between")
    with pytest.raises(ValueError, match=f"at most {MAX_HULL_NODES} nodes per segment"):
        build_core(p, "ode", MAX_HULL_NODES + 1, "chebyshev-lobatto", "gauss", None, 1, None, "everywhere")
    # Without any finite bound there is nothing to add.
    core = build_core(pm.problems.get("acrobot"), "ode", 6, "chebyshev-lobatto", "gauss", None, 1, None, "everywhere")
    assert core.layout.n_hull == 0 and core.layout.hull == core.n_cons
    with pytest.raises(ValueError, match="does not apply to method 'dmoc'"):
        build_core(replace(p, v_bounds=None), "dmoc", 6, "chebyshev-lobatto", "gauss", None, 1, None, "everywhere")


def _cartpole_min_time():
    chain = pm.Chain([0.0, 1.0], [1.0, 1.0], [0.0, 0.5], [0.0, 1.0 / 12.0], joint_types="PR", actuated=[True, False])
    return pm.Problem(name="cartpole-min-time", chain=chain, q0=[0.0, 0.0], v0=[0.0, 0.0],
                      qf=[np.nan, np.pi], vf=[0.0, 0.0], tf_bounds=(0.5, 10.0),
                      u_bounds=([-5.0, -5.0], [5.0, 5.0]), effort_weights=[0.0], time_weight=1.0)


@pytest.mark.slow
def test_pure_minimum_time_certifies_with_bounds_everywhere():
    p = _cartpole_min_time()
    nodes_only = pm.solve(p, method="ode", n=16, segments=8, guess="linear")
    assert nodes_only.success
    over = pm.verify(nodes_only).bound_violation
    assert over > 1e-2  # the bang-bang polynomials overshoot |u| <= 5 between the nodes
    sol = pm.solve(p, method="ode", n=16, segments=8, guess="linear", bounds="everywhere", refine=True,
                   max_rounds=12, max_nodes=3000, time_budget=240)
    cert = pm.verify(sol)
    assert sol.certified and cert.certified and cert.bound_violation <= 1e-9
    u = sol.u_at(np.linspace(0.0, sol.tf, 20001))[:, 0]
    assert np.max(np.abs(u)) <= 5.0 + 1e-9
    # A sufficient condition costs a little time: on the same mesh, from the same point, the
    # node-bounded optimum is no slower, and only slightly faster (both to Ipopt's tol 1e-12: the
    # result is polished, pmoc_rs.refine).
    same = pm.solve(p, method="ode", n=sol.n, segments=sol.segment_bounds / sol.tf, guess=sol, tol=1e-12)
    assert same.success and same.tf <= sol.tf + 1e-9 and sol.tf - same.tf < 1e-3
    assert sol.multipliers["hull"].size > 0 and np.max(np.abs(sol.multipliers["hull"])) > 0
