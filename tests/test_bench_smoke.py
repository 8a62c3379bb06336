"""The bench scripts run, and what they compare is what they claim.

The benchmark's CasADi NLP is the library's NLP: values, Jacobian and Hessian agree at random
points (``bench/vs_casadi.py`` compares solve times of two implementations of *the same* NLP; this
test is what makes that claim checkable). CasADi is an optional (``bench``) dependency: without it
those tests are skipped. ``bench/linear_algebra.py --quick`` runs and prints its table.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

try:
    import casadi as ca
except ImportError:
    ca = None
needs_casadi = pytest.mark.skipif(ca is None, reason="casadi is not installed (pip install 'pmoc-rs[bench]')")

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench"))
if ca is not None:
    import vs_casadi  # noqa: E402
import linear_algebra  # noqa: E402

from pmoc_rs import problems  # noqa: E402
from pmoc_rs.solve import build_core  # noqa: E402


def _dense(core, rows_cols, vals, shape):
    out = np.zeros(shape)
    r, c = (np.asarray(x) for x in rows_cols)
    np.add.at(out, (r, c), np.asarray(vals))
    return out


@needs_casadi
@pytest.mark.parametrize("name", ["acrobot", "3crobot-l"])
@pytest.mark.parametrize("method", ["pmoc", "dae"])
def test_casadi_nlp_matches_nlpcore(name: str, method: str) -> None:
    n = 10
    problem = problems.get(name)
    core = build_core(problem, method, n, "chebyshev-lobatto", "gauss")
    nlp = vs_casadi.casadi_nlp(problem, method, n)
    assert nlp["x"].numel() == core.n_vars and nlp["g"].numel() == core.n_cons
    rng = np.random.default_rng(1)
    z = rng.uniform(-1.0, 1.0, core.n_vars)
    lay = core.layout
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
    scale = max(1.0, float(np.max(np.abs(c))))
    f = float(f.ravel()[0])
    assert abs(f - core.objective(z)) <= 1e-12 * max(1.0, abs(f))
    np.testing.assert_allclose(g.ravel(), c, rtol=0, atol=1e-12 * scale)
    j_ours = _dense(core, core.jacobian_structure(), core.jacobian(z), (core.n_cons, core.n_vars))
    np.testing.assert_allclose(jac, j_ours, rtol=0, atol=1e-11 * max(1.0, float(np.max(np.abs(jac)))))
    h_low = _dense(core, core.hessian_structure(), core.hessian(z, sigma, lam), (core.n_vars, core.n_vars))
    h_ours = h_low + np.tril(h_low, -1).T
    np.testing.assert_allclose(hess, h_ours, rtol=0, atol=1e-10 * max(1.0, float(np.max(np.abs(hess)))))


@needs_casadi
def test_casadi_nlp_rejects_general_chain() -> None:
    with pytest.raises(ValueError, match="uniform-rod"):
        vs_casadi.casadi_nlp(problems.get("cart-double-pendulum"), "pmoc", 8)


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
