"""Path constraints on link end points: exact derivatives, the certificate's between-node check,
files, bad input, and a constrained swing-up that certifies."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import pmoc_rs as pm
from pmoc_rs.solve import build_core
from pmoc_rs.verify import link_ends

from conftest import check_derivatives


@pytest.mark.parametrize("name,method", [("acrobot", "ode"), ("3crobot-l", "pmoc"),
                                         ("cart-double-pendulum", "dae"), ("acrobot", "galerkin")])
def test_path_rows_have_exact_derivatives(name, method):
    rng = np.random.default_rng(5)
    p = pm.problems.get(name)
    d = p.n_links
    cons = (pm.tip_bound(d - 1, "y", lower=-0.5), pm.keep_out(1, (0.5, 0.3), 0.2), pm.tip_bound(0, "x", -1, 1))
    p = replace(p, path_constraints=cons, goal_weights=1.5 if name == "acrobot" else None)
    core = build_core(p, method, 5, "chebyshev-lobatto", "gauss", None, 2, None)
    lay = core.layout
    assert lay.n_path == 3 * lay.n_nodes and lay.path + lay.n_path == core.n_cons
    z = 0.5 * rng.normal(size=core.n_vars)
    z[core.layout.tf] = 4.0
    if core.layout.n_design:
        z[core.layout.p:core.layout.p + 2] = [0.4, 0.6]
    assert check_derivatives(core, z, rng.normal(size=core.n_cons)) > 1e-3


@settings(max_examples=40, deadline=None)
@given(q=st.lists(st.floats(-6, 6), min_size=4, max_size=4), s=st.floats(-2, 2))
def test_rust_tips_match_the_numpy_kinematics(q, s):
    """The NLP's tips (Rust, num-dual) against the certificate's (a NumPy loop), on a chain with
    a prismatic base and a prismatic joint in the middle (general data)."""
    chain = pm.Chain([0.0, 0.8, 0.3, 0.5], [1.0, 0.5, 0.2, 0.4], [0.0, 0.4, 0.1, 0.25], [0.1, 0.03, 0.01, 0.02],
                     joint_types="PRPR", actuated=[True, False, True, True])
    qq = np.array([s, q[1], q[2] / 3, q[3]])
    ends = link_ends(chain, qq[None, :])[0]
    for link in range(4):
        x, _, _ = chain._core.tip_second_order(qq, link, [], None)
        assert np.allclose(np.asarray(x), ends[link], atol=1e-13)


def test_certificate_checks_path_constraints_between_the_nodes():
    """A keep-out circle that a certified free optimum crosses: its file judged against the same
    problem with the circle fails, naming the constraint; without it, passes."""
    p = pm.problems.get("pendulum")
    sol = pm.solve(p, method="ode", n=20, segments=4, guess="paper", refine=True, time_budget=60)
    assert sol.certified
    ends = link_ends(sol.chain, sol.q_at(np.linspace(0, sol.tf, 2001)))[:, 0]
    mid = ends[len(ends) // 2]
    bad = replace(p, path_constraints=(pm.keep_out(0, tuple(mid), 0.1),))
    judged = replace(sol, problem=bad)
    cert = pm.verify(judged)
    assert not cert.certified and cert.bound_violation > 0.05
    assert any("path (keep_out, link 0)" in r for r in cert.reasons)
    assert pm.verify(sol).certified


def test_constrained_acrobot_certifies_and_respects_the_bound():
    """The acrobot's tip may not swing out beyond |x| <= 1.55 (the free optimum from the paper
    guess reaches x = -1.91): warm-started from it, certified and respected between the nodes (the
    optimum found may or may not touch the bound: a local optimum; complementarity must hold)."""
    free = pm.solve("acrobot", method="ode", n=24, segments=4, guess="paper", refine=True, time_budget=60)
    assert free.certified
    p = replace(pm.problems.get("acrobot"), path_constraints=(pm.tip_bound(1, "x", -1.55, 1.55),))
    sol = pm.solve(p, method="ode", n=24, segments=4, guess=free, refine=True, time_budget=300,
                   max_rounds=24, max_nodes=3000)
    cert = pm.verify(sol)
    assert sol.certified and cert.certified, cert.reasons
    x = link_ends(sol.chain, sol.q_at(np.linspace(0, sol.tf, 20001)))[:, 1, 0]
    assert np.max(np.abs(x)) <= 1.55 + 1e-6
    # Complementarity: a node row with a nonzero multiplier sits on the bound.
    mult = np.asarray(sol.multipliers["path"])
    xn = link_ends(sol.chain, sol.q)[:, 1, 0]
    on = np.abs(mult) > 1e-6 * max(1.0, np.max(np.abs(mult)))
    assert np.all(np.abs(np.abs(xn[on]) - 1.55) < 1e-6)


def test_path_constraints_in_files_and_bad_input(tmp_path):
    from pmoc_rs import problem_file

    cons = (pm.tip_bound(1, "y", lower=-1.5), pm.keep_out(1, (1.0, -1.0), 0.3))
    p = replace(pm.problems.get("acrobot"), path_constraints=cons)
    f = tmp_path / "p.toml"
    problem_file.dump(p, f)
    back = problem_file.load(f)
    assert back.path_constraints == cons
    assert pm.Problem.from_dict(p.to_dict()).path_constraints == cons
    text = f.read_text()
    for old, new, msg in [("link = 2", "link = 3", r"path\[0\].link must be a 1-based link number in 1..2"),
                          ('kind = "keep_out"', 'kind = "wall"', r"path\[1\].kind must be one of"),
                          ("radius = 0.3", "radius = -0.3", r"path\[1\]: keep-out zone needs .* radius > 0"),
                          ('axis = "y"', 'axis = "z"', r"path\[0\]: tip bound axis must be 'x' or 'y'")]:
        f.write_text(text.replace(old, new, 1))
        with pytest.raises(ValueError, match=msg):
            problem_file.load(f)
    with pytest.raises(ValueError, match="out of range for a 2-link chain"):
        replace(pm.problems.get("acrobot"), path_constraints=(pm.tip_bound(2, "y", lower=0),))
    with pytest.raises(ValueError, match="not both infinite"):
        pm.tip_bound(0, "y")
    with pytest.raises(ValueError, match="lower <= upper"):
        pm.tip_bound(0, "x", 1.0, 0.0)
    with pytest.raises(ValueError, match="dmoc"):
        pm.solve(p, method="dmoc", n=16)
