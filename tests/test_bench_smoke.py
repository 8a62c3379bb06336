"""The bench scripts run, and what they compare is what they claim.

``bench/vs_casadi.py`` and ``bench/scale.py`` compare evaluation and solve times of two
implementations of *the same* NLP; the ``casadi_nlp`` tests are what make that claim checkable
(methods ``pmoc``, ``dae`` and ``ode``, one or several segments). CasADi is an optional (``bench``)
dependency: without it those tests are skipped, and ``bench/scale.py --quick`` runs its own side
only. ``bench/linear_algebra.py --quick`` runs and prints its table.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench"))
import scale  # noqa: E402
import vs_casadi  # noqa: E402  (imports casadi only when called)
import linear_algebra  # noqa: E402

import pmoc_rs as pm  # noqa: E402
from pmoc_rs import problems  # noqa: E402
from pmoc_rs.methods import Ode  # noqa: E402
from pmoc_rs.solve import build_core  # noqa: E402

try:
    import casadi  # noqa: F401

    HAS_CASADI = True
except ImportError:
    HAS_CASADI = False
needs_casadi = pytest.mark.skipif(not HAS_CASADI, reason="casadi is not installed (pip install 'pmoc-rs[bench]')")


def _dense(rows_cols, vals, shape):
    out = np.zeros(shape)
    r, c = (np.asarray(x) for x in rows_cols)
    np.add.at(out, (r, c), np.asarray(vals))
    return out


def _compare(problem, method: str, n: int, segments: int, seed: int = 1) -> None:
    """f, g, the Jacobian and the Lagrangian Hessian of ``casadi_nlp`` against ``NlpCore`` at a
    random point, to round-off relative to the largest entry."""
    import casadi as ca

    # "ode": the default Ode() (velocity unknowns); "ode-c": the condensed Ode("eliminated").
    condensed = method == "ode-c"
    method = "ode" if condensed else method
    meth = Ode("eliminated") if condensed else method
    core = build_core(problem, meth, n, "chebyshev-lobatto", "gauss", segments=segments)
    nlp = vs_casadi.casadi_nlp(problem, method, n, segments=segments, velocities=not condensed)
    assert nlp["x"].numel() == core.n_vars and nlp["g"].numel() == core.n_cons
    rng = np.random.default_rng(seed)
    z = rng.uniform(-1.0, 1.0, core.n_vars)
    lay = core.layout
    if lay.free_tf:
        z[lay.tf] = 3.3
    if lay.n_design:
        z[lay.p:lay.p + 2] = [0.3, 0.65]
    lam = rng.standard_normal(core.n_cons)
    sigma = 0.7
    x, lg, sg = nlp["x"], ca.SX.sym("lam", core.n_cons), ca.SX.sym("sigma")
    lagr = sg * nlp["f"] + ca.dot(lg, nlp["g"])
    fun = ca.Function("F", [x, lg, sg], [nlp["f"], nlp["g"], ca.jacobian(nlp["g"], x), ca.hessian(lagr, x)[0]])
    f, g, jac, hess = (np.asarray(ca.DM(v).full()) for v in fun(z, lam, sigma))
    c = np.asarray(core.constraints(z))
    f = float(f.ravel()[0])
    assert abs(f - core.objective(z)) <= 1e-12 * max(1.0, abs(f))
    # ode: M(q)^{-1} at random q with a 0.3 link costs a few digits (observed <= 1e-13 relative)
    tol = 1e-10 if method == "ode" else 1e-12
    scale_g = max(1.0, float(np.max(np.abs(c))))
    np.testing.assert_allclose(g.ravel(), c, rtol=0, atol=tol * scale_g)
    j_ours = _dense(core.jacobian_structure(), core.jacobian(z), (core.n_cons, core.n_vars))
    jtol = 1e-10 if method == "ode" else 1e-11
    np.testing.assert_allclose(jac, j_ours, rtol=0, atol=jtol * max(1.0, float(np.max(np.abs(jac)))))
    h_low = _dense(core.hessian_structure(), core.hessian(z, sigma, lam), (core.n_vars, core.n_vars))
    h_ours = h_low + np.tril(h_low, -1).T
    np.testing.assert_allclose(hess, h_ours, rtol=0, atol=1e-10 * max(1.0, float(np.max(np.abs(hess)))))


@needs_casadi
@pytest.mark.parametrize("segments", [1, 3])
@pytest.mark.parametrize("name", ["acrobot", "3crobot-l"])
@pytest.mark.parametrize("method", ["pmoc", "dae", "ode", "ode-c"])
def test_casadi_nlp_matches_nlpcore(name: str, method: str, segments: int) -> None:
    _compare(problems.get(name), method, 10 if segments == 1 else 6, segments)


@needs_casadi
@pytest.mark.parametrize("free_tf", [True, False])
@pytest.mark.parametrize("method", ["pmoc", "dae", "ode", "ode-c"])
def test_casadi_nlp_damping_weights_free_ends(method: str, free_tf: bool) -> None:
    """Viscous damping, effort and time weights, a passive middle joint, free (nan) final
    values, fixed or free tf, two segments."""
    chain = pm.Chain.uniform_rods([1.0, 0.7, 0.5], actuated=[True, False, True], damping=[0.1, 0.0, 0.3])
    prob = pm.Problem(name="damped-3", chain=chain, q0=[0, 0, 0], v0=[0, 0, 0], qf=[np.pi, np.nan, 0],
                      vf=[0, np.nan, 0], tf_bounds=(2.0, 5.0) if free_tf else (3.0, 3.0),
                      effort_weights=[1.0, 2.5], time_weight=0.3)
    assert prob.free_tf == free_tf
    _compare(prob, method, 7, 2, seed=2)


@needs_casadi
def test_casadi_nlp_rejects_general_chain() -> None:
    with pytest.raises(ValueError, match="uniform-rod"):
        vs_casadi.casadi_nlp(problems.get("cart-double-pendulum"), "pmoc", 8)


def _tables(out: str) -> dict:
    """The markdown rows of the two tables of bench/scale.py, by (method, 'n x K')."""
    t1, t2 = {}, {}
    part = None
    for line in out.splitlines():
        if line.startswith("Table 1"):
            part = t1
        elif line.startswith("Table 2"):
            part = t2
        elif part is not None and line.startswith("| acrobot"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            part[(cells[1], cells[2])] = cells
    return {"t1": t1, "t2": t2}


@pytest.mark.parametrize("casadi", [True, False], ids=["with-casadi", "ours-only"])
def test_scale_quick(casadi: bool, capsys) -> None:
    """``bench/scale.py --quick`` runs in seconds and prints both tables for ode, pmoc and dae;
    with CasADi the two sides agree (check column, the objective after 3 Ipopt iterations)."""
    if casadi and not HAS_CASADI:
        pytest.skip("casadi is not installed")
    assert scale.main(["--quick"] + ([] if casadi else ["--no-casadi"])) == 0
    out = capsys.readouterr().out
    assert out.startswith("# speed at scale") and "_core built" in out
    tabs = _tables(out)
    keys = {(m, c) for m in ("ode", "pmoc", "dae") for c in ("12 x 1", "8 x 3")}
    assert set(tabs["t1"]) == keys and set(tabs["t2"]) == keys
    for key, cells in tabs["t1"].items():
        g_ours, g_cas, h_ours = float(cells[8]), cells[9], float(cells[14])
        assert g_ours > 0 and h_ours > 0
        if casadi:
            assert float(g_cas) > 0 and float(cells[-1]) <= 1e-12, cells
        else:
            assert g_cas == "skipped" and cells[-2] == "skipped"
    for key, cells in tabs["t2"].items():
        assert cells[4].startswith("3 / ")
        obj_ours, obj_cas = cells[-2].split(" / ")
        if casadi:  # the same NLP from the same point: the same first iterates
            assert abs(float(obj_ours) - float(obj_cas)) <= 1e-5 * abs(float(obj_ours)), cells
            assert cells[-1] == "all", cells
        else:
            assert obj_cas == "skipped" and cells[-1] == ""


def test_scale_cases() -> None:
    assert scale.cases([32, 64], [64, 256, 1024, 1600], 16) == [(32, 1), (64, 1), (16, 4), (16, 16), (16, 64), (16, 100)]
    assert scale.cases([16], [16, 70], 24) == [(16, 1), (24, 1), (24, 3)]


def test_parse_ipopt_timing(tmp_path) -> None:
    path = tmp_path / "ipopt.txt"
    path.write_text("This is Ipopt version 3.14.11, running with linear solver MUMPS 5.5.1.\n\n"
                    "OverallAlgorithm....................:      1.250 (sys:      0.007 wall:      1.300)\n"
                    " PDSystemSolverTotal................:      0.500 (sys:      0.004 wall:      0.520)\n"
                    "  LinearSystemStructureConverterInit:      0.000 (sys:      0.000 wall:      0.000)\n"
                    "Function Evaluations................:      0.700 (sys:      0.002 wall:      0.710)\n")
    st = scale.parse_ipopt_file(str(path))
    assert st["version"] == "Ipopt version 3.14.11, running with linear solver MUMPS 5.5.1"
    assert st["OverallAlgorithm"] == 1.3 and st["PDSystemSolverTotal"] == 0.52
    assert st["Function Evaluations"] == 0.71 and st["LinearSystemStructureConverterInit"] == 0.0
    assert scale._kkt({"ipopt": st}) == pytest.approx(0.4)


def test_linear_algebra_quick(capsys) -> None:
    """``--quick``: acrobot, three option sets, 3 iterations each, one child process per run."""
    assert linear_algebra.main(["--quick"]) == 0
    out = capsys.readouterr().out
    assert "git " in out and "_core built" in out  # provenance
    rows = [ln for ln in out.splitlines() if ln.startswith("| acrobot-ode-24x4 |")]
    assert [ln.split(" | ")[1] for ln in rows] == linear_algebra.QUICK_SETS
    for ln in rows:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        assert cells[2] == "3" and float(cells[4]) > 0 and float(cells[8]) >= 1  # it., total/it, fact./it
    base = rows[0].strip("|").split("|")
    assert base[3].strip() == "yes" and base[-3].strip() == "1.00"  # the baseline against itself


def test_linear_algebra_parses_ipopt_and_mumps_output() -> None:
    journal = """Number of Iterations....: 7
Number of doubles for MUMPS to hold factorization (INFO(9)) = 10
Number of doubles for MUMPS to hold factorization (INFO(9)) = 12
Increasing pivot tolerance for MUMPS from 1.00e-06 to 1.00e-03.
MUMPS used permuting_scaling 5 and pivot_order 6.
OverallAlgorithm....................:      2.500 (sys:      0.500 wall:      3.250)
PDSystemSolverTotal.................:      1.000 (sys:      0.250 wall:      1.500)
Function Evaluations................:      0.750 (sys:      0.000 wall:      0.800)
"""
    j = linear_algebra.parse_journal(journal)
    assert j["iterations"] == 7 and j["factorizations"] == 2 and j["pivtol_increases"] == 1
    assert j["walls"] == {"OverallAlgorithm": 3.25, "PDSystemSolverTotal": 1.5, "Function Evaluations": 0.8}
    assert j["cpu"]["PDSystemSolverTotal"] == 1.25 and j["used"] == "5/6"
    mumps = """ Elapsed time in analysis driver=       0.1429
 ------(3)  Operations in node elimination  = 6.017D+08
 INFOG(13)  Number of delayed pivots        =             489
 Elapsed time in factorization driver=       0.1634
 ------(3)  Operations in node elimination  = 4.000D+08
 INFOG(13)  Number of delayed pivots        =             11
 Elapsed time in factorization driver=       0.2000
 Elapsed time in solve driver=       0.0070
"""
    m = linear_algebra.parse_mumps(mumps)
    assert m["factorizations"] == 2 and abs(m["fact_s"] - 0.3634) < 1e-12 and m["solve_s"] == 0.007
    assert m["flops"] == 1.0017e9 and m["delayed"] == 500 and m["analysis_s"] == 0.1429


def test_iteration_bench_quick(capsys) -> None:
    """``bench/iteration.py``: one small solve per thread count in a child process; the table's rows,
    Ipopt's timers parsed (evaluation and KKT shares present), the same path on 1 and 2 threads."""
    import iteration

    assert iteration.main(["--problem", "acrobot", "-n", "8", "--segments", "2", "--max-iter", "3",
                           "--threads", "1", "2"]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| default |")]
    assert len(rows) == 2
    for ln in rows:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        assert cells[2] == "3" and cells[4] == "yes" and float(cells[5]) > 0 and float(cells[11]) > 0
    assert iteration.main(["--threads", "0"]) == 2
    timers = iteration.parse_timers("Function Evaluations................:      0.750 (sys:      0.000 wall:      0.800)\n")
    assert timers["eval"] == 0.8 and np.isnan(timers["kkt"])
