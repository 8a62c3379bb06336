"""pm.quadrature against committed mpmath references (tests/data/make_reference.py), NumPy,
SciPy, exactness properties and bad input.

Accuracy reached (measured against the 40-digit references, n in {2, 3, 5, 16, 64, 200}):
nodes within 1.17 ulp of 1/2 (absolute error <= 1.3e-16) for every rule; weights relative
error <= 3.5e-15 for Legendre Gauss, 3.6e-15 Legendre Lobatto, 4.3e-15 Legendre Radau,
4.9e-17 Chebyshev Gauss, and for Jacobi(0.5, -0.3) 4.5e-15 Gauss, 5.7e-15 Radau, 4.0e-15 Lobatto
(before the endpoint-offset polish: 2.6e-14 Legendre Radau and 6.4e-13 Jacobi Gauss at n = 200).
The bounds below are these with a margin of ~1.4; Chebyshev's is the rigorous one for pi/n.
"""

from __future__ import annotations

import json
from pathlib import Path

import mpmath as mp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import special

import pmoc_rs as pm

REF = json.loads((Path(__file__).parent / "data" / "quadrature_reference.json").read_text())
ULP_HALF = 2.0**-53  # ulp of numbers in [1/2, 1)

RULES = {
    "legendre-gauss": lambda n: pm.quadrature.gauss(n),
    "legendre-lobatto": lambda n: pm.quadrature.gauss_lobatto(n),
    "legendre-radau": lambda n: pm.quadrature.gauss_radau(n),
    "chebyshev-gauss": lambda n: pm.quadrature.gauss(n, "chebyshev"),
    "jacobi-gauss": lambda n: pm.quadrature.gauss(n, "jacobi", alpha=0.5, beta=-0.3),
    "jacobi-radau": lambda n: pm.quadrature.gauss_radau(n, "jacobi", alpha=0.5, beta=-0.3),
    "jacobi-lobatto": lambda n: pm.quadrature.gauss_lobatto(n, "jacobi", alpha=0.5, beta=-0.3),
}

# weight relative-error bounds (see the module docstring for what is reached)
WEIGHT_TOL = {
    "legendre-gauss": 5e-15,
    "legendre-lobatto": 5e-15,
    "legendre-radau": 6e-15,
    "chebyshev-gauss": 1.6e-16,  # pi/n: one rounding of pi and one of the quotient
    "jacobi-gauss": 6e-15,
    "jacobi-radau": 8e-15,
    "jacobi-lobatto": 6e-15,
}
NODE_TOL = 1.25 * ULP_HALF  # absolute; measured 1.17 ulp of 1/2 (Jacobi n = 2, 3)


def _cases():
    for name in RULES:
        for n in REF[name]:
            yield name, int(n)


@pytest.mark.parametrize("name,n", list(_cases()))
def test_against_mpmath_reference(name: str, n: int) -> None:
    x, w = RULES[name](n)
    assert x.dtype == np.float64 and w.dtype == np.float64 and x.shape == (n,) == w.shape
    ref = REF[name][str(n)]
    mp.mp.dps = 45
    xr = [mp.mpf(s) for s in ref["nodes"]]
    wr = [mp.mpf(s) for s in ref["weights"]]
    node_err = max(abs(float(mp.mpf(float(a)) - b)) for a, b in zip(x, xr))
    weight_err = max(abs(float((mp.mpf(float(a)) - b) / b)) for a, b in zip(w, wr))
    assert node_err <= NODE_TOL, f"{name} n={n}: node error {node_err:.2e}"
    assert weight_err <= WEIGHT_TOL[name], f"{name} n={n}: weight error {weight_err:.2e}"
    assert np.all(np.diff(x) > 0) and np.all(w > 0)


@pytest.mark.parametrize("n", [1, 2, 7, 64, 300, 1000])
def test_agrees_with_numpy_and_scipy(n: int) -> None:
    x, w = pm.quadrature.gauss(n)
    xs, ws = special.roots_legendre(n)
    np.testing.assert_allclose(x, xs, rtol=0, atol=1e-14)
    # scipy's Legendre weights carry relative errors ~1e-12 at n = 64 and ~1e-8 at n = 1000 (ours
    # are checked against mpmath above), so compare at scipy's level.
    np.testing.assert_allclose(w, ws, rtol=1e-7)
    if n <= 300:  # leggauss builds a dense companion matrix
        xn, wn = np.polynomial.legendre.leggauss(n)
        np.testing.assert_allclose(x, xn, rtol=0, atol=1e-14)
        np.testing.assert_allclose(w, wn, rtol=1e-9)  # leggauss weights: ~6e-11 rel error at n = 300
    for a, b in [(0.5, -0.3), (2.0, 1.0), (-0.7, -0.7)]:
        xj, wj = pm.quadrature.gauss(n, "jacobi", a, b)
        xs, ws = special.roots_jacobi(n, a, b)
        np.testing.assert_allclose(xj, xs, rtol=0, atol=1e-13)
        # scipy's Jacobi weights are the less accurate ones (vs mpmath at n = 200: scipy 5.5e-10,
        # pm 4.5e-15; see test_more_accurate_than_scipy_jacobi), so compare at scipy's level.
        np.testing.assert_allclose(wj, ws, rtol=1e-7)


@pytest.mark.parametrize("n", [64, 200])
def test_more_accurate_than_scipy(n: int) -> None:
    mp.mp.dps = 45

    def err(name: str, w: np.ndarray) -> float:
        wr = [mp.mpf(s) for s in REF[name][str(n)]["weights"]]
        return max(abs(float((mp.mpf(float(a)) - b) / b)) for a, b in zip(w, wr))

    ours = err("jacobi-gauss", pm.quadrature.gauss(n, "jacobi", 0.5, -0.3)[1])
    assert ours < err("jacobi-gauss", special.roots_jacobi(n, 0.5, -0.3)[1]) / 100
    assert err("legendre-gauss", pm.quadrature.gauss(n)[1]) < err("legendre-gauss", special.roots_legendre(n)[1]) / 10


def test_chebyshev_and_lobatto_radau_endpoints() -> None:
    x, w = pm.quadrature.gauss_lobatto(6, "chebyshev")
    np.testing.assert_allclose(x, -np.cos(np.pi * np.arange(6) / 5), atol=1e-16)
    assert x[0] == -1.0 and x[-1] == 1.0 and abs(w.sum() - np.pi) < 1e-14
    x, w = pm.quadrature.gauss_radau(5)
    assert x[0] == -1.0 and x[-1] < 1.0 and abs(w[0] - 2 / 25) < 1e-16
    x, w = pm.quadrature.gauss_lobatto(5, "jacobi", alpha=1.0, beta=1.0)
    assert x[0] == -1.0 and x[-1] == 1.0 and abs(w.sum() - 4 / 3) < 1e-15


def _moment(family: str, k: int, a: float = 0.0, b: float = 0.0) -> float:
    mp.mp.dps = 30
    if family == "legendre":
        return 0.0 if k % 2 else 2.0 / (k + 1)
    if family == "chebyshev":
        return float(mp.quad(lambda t: mp.cos(t) ** k, [0, mp.pi]))
    return float(mp.quad(lambda x: (1 - x) ** a * (1 + x) ** b * x**k, [-1, 0, 1]))


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(2, 24),
    rule=st.sampled_from(["gauss", "gauss_radau", "gauss_lobatto"]),
    family=st.sampled_from(["legendre", "chebyshev"]),
    seed=st.integers(0, 2**31),
)
def test_exactness_on_random_polynomials(n: int, rule: str, family: str, seed: int) -> None:
    degree = {"gauss": 2 * n - 1, "gauss_radau": 2 * n - 2, "gauss_lobatto": 2 * n - 3}[rule]
    x, w = getattr(pm.quadrature, rule)(n, family)
    c = np.random.default_rng(seed).standard_normal(degree + 1)
    # exact integral of sum c_k T_k-like random polynomial in the Legendre basis (well conditioned)
    if family == "legendre":
        exact = 2.0 * c[0]  # only P_0 has nonzero integral
        got = w @ np.polynomial.legendre.legval(x, c)
    else:
        exact = np.pi * c[0]  # only T_0 has nonzero Chebyshev-weighted integral
        got = w @ np.polynomial.chebyshev.chebval(x, c)
    assert abs(got - exact) < 1e-13 * np.abs(c).sum()


def test_jacobi_exactness_on_monomials() -> None:
    a, b = 0.5, -0.3
    for n in (3, 6):
        for rule, deg in (("gauss", 2 * n - 1), ("gauss_radau", 2 * n - 2), ("gauss_lobatto", 2 * n - 3)):
            x, w = getattr(pm.quadrature, rule)(n, "jacobi", alpha=a, beta=b)
            for k in range(deg + 1):
                assert abs(w @ x**k - _moment("jacobi", k, a, b)) < 1e-13, (rule, n, k)
            assert abs(w @ x ** (deg + 1) - _moment("jacobi", deg + 1, a, b)) > 1e-8


def test_large_n_holds_accuracy() -> None:
    x, w = pm.quadrature.gauss(4096)
    assert np.all(np.diff(x) > 0) and np.all(w > 0)
    assert abs(w.sum() - 2.0) < 1e-13
    np.testing.assert_array_equal(x, -x[::-1])
    xs, ws = special.roots_legendre(4096)
    assert np.max(np.abs(x - xs)) < 1e-14


BAD_N = [3.5, "4", True, None, float("nan"), -1]


@pytest.mark.parametrize("bad", BAD_N)
@pytest.mark.parametrize("rule", ["gauss", "gauss_lobatto", "gauss_radau"])
def test_bad_n_is_a_value_error_naming_it(rule: str, bad: object) -> None:
    with pytest.raises(ValueError, match=r"n = "):
        getattr(pm.quadrature, rule)(bad)


def test_bad_input_messages() -> None:
    with pytest.raises(ValueError, match="n = 1"):
        pm.quadrature.gauss_lobatto(1)
    with pytest.raises(ValueError, match="n = 0"):
        pm.quadrature.gauss(0)
    with pytest.raises(ValueError, match="hermite.*legendre.*chebyshev.*jacobi"):
        pm.quadrature.gauss(4, "hermite")
    with pytest.raises(ValueError, match="alpha = -1"):
        pm.quadrature.gauss(4, "jacobi", alpha=-1.0)
    with pytest.raises(ValueError, match="beta = -2.5"):
        pm.quadrature.gauss_radau(4, "jacobi", beta=-2.5)
    with pytest.raises(ValueError, match="alpha = nan|alpha = NaN"):
        pm.quadrature.gauss(4, "jacobi", alpha=float("nan"))
    with pytest.raises(ValueError, match="alpha"):
        pm.quadrature.gauss(4, "legendre", alpha=0.5)
    assert pm.quadrature.gauss(4.0)[0].shape == (4,)
    assert pm.quadrature.gauss(np.int64(5))[0].shape == (5,)


def test_large_gauss_legendre_is_refused_at_once() -> None:
    """Gauss-Legendre's Newton path is O(n^2) (1.9 s at 10^5 nodes): 10^6 used to run for minutes."""
    import time

    t0 = time.perf_counter()
    for n in (pm.quadrature.MAX_NODES_LEGENDRE + 1, 10**6):
        with pytest.raises(ValueError, match=rf"n = {n}: a Gauss-Legendre rule takes at most 100000"):
            pm.quadrature.gauss(n)
    with pytest.raises(ValueError, match=r"n = 1000000000: a Gauss rule takes at most 10000000"):
        pm.quadrature.gauss(10**9)
    assert time.perf_counter() - t0 < 1.0
    x, w = pm.quadrature.gauss(20_000)
    assert abs(w.sum() - 2.0) < 1e-12 and x.shape == (20_000,)


@pytest.mark.parametrize("alpha", [1e5, 1e300, 2**2000])
def test_jacobi_exponents_whose_weights_overflow_are_refused(alpha):
    """The weights of a Jacobi rule sum to 2^(a+b+1) G(a+1) G(b+1) / G(a+b+2): beyond a double it
    is a ValueError naming alpha, not inf/nan weights or a non-converged QL."""
    with pytest.raises(ValueError, match="alpha"):
        pm.quadrature.gauss(5, "jacobi", alpha=alpha)
    with pytest.raises(ValueError, match="alpha"):
        pm.quadrature.gauss_lobatto(5, "jacobi", alpha=alpha)


def test_large_but_representable_jacobi_exponent_is_exact():
    import mpmath as mp

    nodes, weights = pm.quadrature.gauss(6, "jacobi", alpha=200.0)
    assert np.all(np.isfinite(weights))
    want = float(mp.mpf(2) ** 201 / 201)  # mu0 = 2^(a+1) / (a+1) for beta = 0
    assert abs(weights.sum() - want) <= 1e-12 * want
