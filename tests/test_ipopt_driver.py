"""The two Ipopt drivers (``pmoc_rs._ipopt``: Ipopt's C interface from Rust, and cyipopt) and
the two ``ode`` NLPs (velocity unknowns, the default; the condensed ``Ode("eliminated")``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs import _ipopt
from pmoc_rs.errors import InvalidInput
from pmoc_rs.methods import Ode

needs_c = pytest.mark.skipif(_ipopt.ipopt_library() is None, reason="no Ipopt library from cyipopt's wheel found")


def _pendulum() -> pm.Problem:
    return replace(pm.problems.get("pendulum"), tf_bounds=(3.0, 3.0))


@needs_c
def test_the_c_driver_is_the_default_when_the_library_is_found(monkeypatch) -> None:
    monkeypatch.delenv("PMOC_IPOPT_DRIVER", raising=False)
    assert _ipopt.driver() == "c"
    monkeypatch.setenv("PMOC_IPOPT_DRIVER", "cyipopt")
    assert _ipopt.driver() == "cyipopt"


@needs_c
@pytest.mark.parametrize("method", ["ode", "pmoc", "dmoc"])
def test_both_drivers_take_the_same_iterates(monkeypatch, method: str) -> None:
    """Same Ipopt, same callbacks' values: the same iterations, objective, solution and
    multipliers, to the last bit (the evaluations are deterministic)."""
    out = {}
    for drv in ("c", "cyipopt"):
        monkeypatch.setenv("PMOC_IPOPT_DRIVER", drv)
        hist = []
        sol = pm.solve("acrobot", method=method, n=16, guess="paper", max_iter=25, progress=hist.append)
        out[drv] = (sol, hist)
    (a, ha), (b, hb) = out["c"], out["cyipopt"]
    assert a.iterations == b.iterations == 25 and a.status == b.status
    assert a.cost == b.cost
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.u, b.u)
    for k in b.multipliers:
        np.testing.assert_array_equal(a.multipliers[k], b.multipliers[k])
    assert ha == hb and len(ha) >= 26  # one progress row per iteration (restoration may repeat one)
    assert a.timings["callbacks_s"] > 0.0


@needs_c
def test_the_c_driver_reports_rejected_options_and_bad_drivers(monkeypatch) -> None:
    monkeypatch.setenv("PMOC_IPOPT_DRIVER", "c")
    with pytest.raises(InvalidInput, match="not_an_option"):
        pm.solve("acrobot", method="pmoc", n=8, not_an_option=3)
    with pytest.raises(InvalidInput, match="mu_strategy"):
        pm.solve("acrobot", method="pmoc", n=8, mu_strategy="sideways")
    monkeypatch.setenv("PMOC_IPOPT_DRIVER", "fortran")
    with pytest.raises(InvalidInput, match="PMOC_IPOPT_DRIVER='fortran'"):
        _ipopt.driver()
    monkeypatch.setenv("PMOC_IPOPT_DRIVER", "c")
    monkeypatch.setenv("PMOC_IPOPT_LIBRARY", "/nonexistent/libipopt.so")
    with pytest.raises(InvalidInput, match="PMOC_IPOPT_LIBRARY"):
        pm.solve("acrobot", method="pmoc", n=8)


@needs_c
def test_the_c_driver_raises_an_evaluation_error_after_stopping(monkeypatch) -> None:
    """An evaluation the NLP refuses (a start that is not finite): its error stops the solve and
    is raised, naming the bad value, instead of a status."""
    monkeypatch.setenv("PMOC_IPOPT_DRIVER", "c")
    chain = pm.Chain.uniform_rods([1.0, 1.0], actuated=[False, True])
    from pmoc_rs.solve import build_core
    from pmoc_rs._ipopt import run_ipopt

    p = pm.Problem(name="x", chain=chain, q0=[0, 0], v0=[0, 0], qf=[np.pi, 0], vf=[0, 0], tf_bounds=(2.0, 2.0))
    core = build_core(p, "ode", 6)
    x0 = np.full(core.n_vars, np.nan)  # not finite: every evaluation fails
    with pytest.raises(InvalidInput, match=r"z\[0\] = NaN is not finite"):
        run_ipopt(core, x0, np.full(core.n_vars, -1e20), np.full(core.n_vars, 1e20), {"max_iter": 5})


def test_condensed_ode_reaches_the_velocity_unknown_optimum() -> None:
    """The same NLP in exact arithmetic: on the same mesh both converge to the same optimum
    (cost to 1e-12 relative, nodes to 1e-8), the condensed one with a third fewer unknowns."""
    p = _pendulum()
    a = pm.solve(p, method=Ode(), n=24, segments=2, guess="linear", tol=1e-12)
    b = pm.solve(p, method=Ode("eliminated"), n=24, segments=2, guess="linear", tol=1e-12)
    assert a.success and b.success
    assert b.cost == pytest.approx(a.cost, rel=1e-12)
    np.testing.assert_allclose(b.q, a.q, atol=1e-8)
    np.testing.assert_allclose(b.v, a.v, atol=1e-7)
    np.testing.assert_allclose(b.u, a.u, atol=1e-7)
    assert pm.verify(b).certified and pm.verify(a).certified
    from pmoc_rs.solve import build_core
    ca, cb = build_core(p, Ode(), 24, segments=2), build_core(p, Ode("eliminated"), 24, segments=2)
    assert ca.n_vars - cb.n_vars == 48 and ca.n_cons - cb.n_cons == 48
    assert "v" in ca.layout.blocks and "v" not in cb.layout.blocks


def test_condensed_ode_certifies_the_acrobot_from_the_paper_start() -> None:
    sol = pm.solve("acrobot", method=Ode("eliminated"), n=24, segments=4, guess="paper", refine=True, time_budget=60)
    assert sol.certified
    assert sol.cost == pytest.approx(2.1186113924, rel=1e-8)


def test_condensed_ode_options_are_checked() -> None:
    with pytest.raises(InvalidInput, match="velocities"):
        Ode("sometimes")
    p = replace(_pendulum(), v_bounds=([-5.0], [5.0]))
    with pytest.raises(InvalidInput, match="v_bounds need the velocities as unknowns"):
        pm.solve(p, method=Ode("eliminated"), n=8)
    assert repr(Ode()) == "Ode()" and repr(Ode("eliminated")) == "Ode(velocities='eliminated')"
    assert Ode().width(p) == 3 and Ode("eliminated").width(p) == 2  # d = 1, one actuated joint
