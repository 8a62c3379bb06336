"""pm.Grid: nodes, differentiation, interpolation, metrics, quadrature weights, boundary matrix,
checked against closed forms and NumPy's polynomial classes (independent of the Rust core)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.polynomial import legendre as L

import pmoc_rs as pm
from pmoc_rs.grid import GRID_KINDS, METRIC_KINDS


@pytest.mark.parametrize("kind", GRID_KINDS)
def test_nodes_match_definitions(kind: str) -> None:
    n = 9
    g = pm.Grid(n, kind=kind)
    assert g.n_nodes == n and g.kind == kind and g.nodes.dtype == np.float64
    want = {
        "chebyshev-lobatto": -np.cos(np.pi * np.arange(n) / (n - 1)),
        "chebyshev-gauss": -np.cos((2 * np.arange(n) + 1) * np.pi / (2 * n)),
        "legendre-gauss": L.leggauss(n)[0],
        "legendre-lobatto": np.concatenate([[-1.0], np.sort(L.Legendre.basis(n - 1).deriv().roots()), [1.0]]),
    }[kind]
    np.testing.assert_allclose(g.nodes, want, atol=1e-15)
    assert g.has_endpoints == kind.endswith("lobatto")
    with pytest.raises(ValueError):
        g.nodes[0] = 3.0  # read-only


def test_default_kind_and_repr() -> None:
    g = pm.Grid(5)
    assert g.kind == "chebyshev-lobatto" and "Grid(5" in repr(g)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 40), kind=st.sampled_from(GRID_KINDS), seed=st.integers(0, 2**31))
def test_differentiation_and_interpolation_exact_below_degree_n(n: int, kind: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = L.Legendre(rng.standard_normal(n))  # degree n - 1
    g = pm.Grid(n, kind)
    f = p(g.nodes)
    scale = np.abs(p.coef).sum()
    np.testing.assert_allclose(g.differentiation_matrix() @ f, p.deriv()(g.nodes), atol=1e-12 * n * n * scale)
    x = rng.uniform(-1, 1, 7)
    np.testing.assert_allclose(g.interpolation_matrix(x) @ f, p(x), atol=1e-13 * n * scale)
    np.testing.assert_allclose(g.evaluation_row(1.0) @ f, p(1.0), atol=1e-13 * n * scale)


def test_interpolation_unit_rows_at_nodes_and_arbitrary_node_helpers() -> None:
    g = pm.Grid(7, "legendre-gauss")
    a = g.interpolation_matrix(g.nodes)
    np.testing.assert_array_equal(a, np.eye(7))
    np.testing.assert_array_equal(g.evaluation_row(g.nodes[2]), np.eye(7)[2])
    w = pm.grid.barycentric_weights(g.nodes)
    np.testing.assert_allclose(w, g.barycentric_weights, rtol=1e-12)
    x = np.linspace(-1, 1, 5)
    np.testing.assert_allclose(pm.grid.interpolation_matrix(g.nodes, w, x), g.interpolation_matrix(x), atol=1e-14)
    # arbitrary nodes (unsorted) reproduce a cubic
    nodes = np.array([0.3, -0.9, 0.0, 0.75, -0.2])
    w = pm._core.barycentric_weights(nodes)
    a = pm._core.interpolation_matrix(nodes, w, np.array([0.1, 0.5]))
    np.testing.assert_allclose(a @ nodes**3, np.array([0.1, 0.5]) ** 3, atol=1e-14)


@pytest.mark.parametrize("kind", GRID_KINDS)
@pytest.mark.parametrize("n", [4, 12, 64])
def test_metrics_and_integration_by_parts(kind: str, n: int) -> None:
    g = pm.Grid(n, kind)
    d, b = g.differentiation_matrix(), g.boundary_matrix()
    xg, wg = L.leggauss(n)
    vals = L.legvander(g.nodes, n - 1)  # P_k at the nodes
    for mk in METRIC_KINDS:
        gm = g.metric(mk)
        np.testing.assert_array_equal(gm, gm.T)
        np.linalg.cholesky(gm)  # positive definite
        ibp = np.abs(d.T @ gm + gm @ d - b).max() / np.abs(d.T @ gm).max()
        if mk == "quadrature" and kind.startswith("chebyshev"):
            assert ibp > 1e-3, (kind, n, ibp)
        else:
            assert ibp < 1e-12, (kind, mk, n, ibp)
    # gauss metric: <P_j, P_k> = 2/(2j+1) delta_jk
    gram = vals.T @ g.metric("gauss") @ vals
    np.testing.assert_allclose(gram, np.diag(2.0 / (2 * np.arange(n) + 1)), atol=1e-12)
    # quadrature weights integrate degree < n exactly; they are G_gauss^T 1
    w = g.quadrature_weights()
    np.testing.assert_allclose(w, g.metric("gauss").sum(axis=0), atol=1e-14)
    np.testing.assert_allclose(w @ vals, np.eye(n)[0] * 2.0, atol=1e-13)


def test_clenshaw_curtis_weights_on_chebyshev_lobatto() -> None:
    # Trefethen, Spectral Methods in MATLAB, clencurt.m
    n = 17
    N = n - 1
    theta = np.pi * np.arange(n) / N
    v = np.ones(N - 1)
    for k in range(1, N // 2):
        v -= 2 * np.cos(2 * k * theta[1:-1]) / (4 * k * k - 1)
    v -= np.cos(N * theta[1:-1]) / (N * N - 1)
    w = np.empty(n)
    w[0] = w[-1] = 1 / (N * N - 1)
    w[1:-1] = 2 * v / N
    np.testing.assert_allclose(pm.Grid(n).quadrature_weights(), w, atol=1e-15)


def test_boundary_matrix_for_lobatto_is_two_corners() -> None:
    b = pm.Grid(6, "chebyshev-lobatto").boundary_matrix()
    want = np.zeros((6, 6))
    want[-1, -1], want[0, 0] = 1.0, -1.0
    np.testing.assert_allclose(b, want, atol=1e-15)


def test_large_grid_is_finite() -> None:
    g = pm.Grid(4096, "legendre-gauss")
    assert np.all(np.isfinite(g.barycentric_weights)) and np.all(g.barycentric_weights != 0)
    w = pm.grid.barycentric_weights(pm.Grid(2000, "chebyshev-lobatto").nodes)
    assert np.all(np.isfinite(w))


@pytest.mark.parametrize("bad", [3.5, "4", True, 1, 0, -2, float("inf")])
def test_bad_n(bad: object) -> None:
    with pytest.raises(ValueError, match="n = "):
        pm.Grid(bad)


def test_bad_names_and_points() -> None:
    with pytest.raises(ValueError, match="uniform.*chebyshev-lobatto.*legendre-gauss"):
        pm.Grid(5, "uniform")
    g = pm.Grid(5)
    with pytest.raises(ValueError, match="L2.*gauss.*lobatto.*quadrature"):
        g.metric("L2")
    with pytest.raises(ValueError, match=r"x\[1\] = NaN"):
        g.interpolation_matrix([0.0, np.nan])
    with pytest.raises(ValueError, match="inf"):
        g.evaluation_row(np.inf)
    with pytest.raises(ValueError, match="distinct"):
        pm.grid.barycentric_weights([0.0, 0.5, 0.0])


def test_grid_points_of_the_wrong_kind_are_value_errors():
    """Found by the long fuzz profile: TypeError/OverflowError escaped before."""
    import pytest

    g = pm.Grid(8)
    for bad in (None, 1j, 2 ** 2000, "x"):
        with pytest.raises(ValueError, match="tau must be a real number"):
            g.evaluation_row(bad)
    for bad in ([1j], [2 ** 2000], ["a"]):
        with pytest.raises(ValueError, match="x must be real numbers"):
            g.interpolation_matrix(bad)


def _bernstein_mpmath(nodes: np.ndarray) -> np.ndarray:
    """The inverse Bernstein-Vandermonde matrix at 60 digits (independent of the Rust LU)."""
    import mpmath as mp

    with mp.workdps(60):
        n = len(nodes)
        xs = [(mp.mpf(float(t)) + 1) / 2 for t in nodes]
        v = mp.matrix(n, n)
        for i, x in enumerate(xs):
            for j in range(n):
                v[i, j] = mp.binomial(n - 1, j) * x ** j * (1 - x) ** (n - 1 - j)
        inv = v ** -1
        return np.array([[float(inv[i, j]) for j in range(n)] for i in range(n)])


@pytest.mark.parametrize("kind", GRID_KINDS)
@pytest.mark.parametrize("n", [2, 7, 16, 24])
def test_bernstein_matrix_matches_mpmath(kind: str, n: int) -> None:
    g = pm.Grid(n, kind=kind)
    want = _bernstein_mpmath(g.nodes)
    got = g.bernstein_matrix()
    # Entries grow like 2^n; the float64 LU is accurate to cond * eps relative to the largest.
    assert np.max(np.abs(got - want)) <= 1e-12 * 2.0 ** n * np.max(np.abs(want))


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 24), kind=st.sampled_from(GRID_KINDS), seed=st.integers(0, 2**31))
def test_interpolant_lies_in_the_hull_of_its_bernstein_coefficients(n: int, kind: str, seed: int) -> None:
    g = pm.Grid(n, kind=kind)
    f = np.random.default_rng(seed).normal(size=n)
    c = g.bernstein_matrix() @ f
    p = g.interpolation_matrix(np.linspace(-1, 1, 801)) @ f
    slack = 1e-12 * 2.0 ** n * np.max(np.abs(f))
    assert np.all(p >= c.min() - slack) and np.all(p <= c.max() + slack)
    # The end coefficients are the end values (Bernstein interpolates at both ends).
    ends = g.interpolation_matrix(np.array([-1.0, 1.0])) @ f
    np.testing.assert_allclose(c[[0, -1]], ends, atol=slack)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 30), shift=st.floats(-0.4, 0.4), seed=st.integers(0, 1000))
def test_rust_differentiation_matrix_is_exact_for_polynomials(n, shift, seed):
    """``D`` of the Rust kernel (``pmoc_rs.piecewise.differentiation_matrix``) on arbitrary
    distinct nodes: exact on polynomials of degree < n, and equal to the barycentric formula
    written out in NumPy."""
    from pmoc_rs.piecewise import differentiation_matrix

    rng = np.random.default_rng(seed)
    x = np.sort(np.cos(np.pi * (np.arange(n) + rng.uniform(0.1, 0.9, n)) / n)) * (1 - abs(shift)) + shift
    if np.min(np.diff(x)) < 1e-3:
        return
    w = np.asarray(pm._core.barycentric_weights(x))
    D = differentiation_matrix(x, w)
    c = rng.normal(size=n)
    p = np.polynomial.Polynomial(c)
    scale = max(1.0, np.max(np.abs(p.deriv()(x))))
    assert np.max(np.abs(D @ p(x) - p.deriv()(x))) <= 1e-9 * scale * n ** 2
    diff = x[:, None] - x[None, :]
    np.fill_diagonal(diff, 1.0)
    ref = (w[None, :] / w[:, None]) / diff
    np.fill_diagonal(ref, 0.0)
    np.fill_diagonal(ref, -ref.sum(axis=1))
    assert np.allclose(D, ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref)))


def test_differentiation_matrix_bad_input():
    with pytest.raises(ValueError, match="distinct"):
        pm._core.differentiation_matrix(np.array([0.0, 0.0, 1.0]), np.array([1.0, -2.0, 1.0]))
    with pytest.raises(ValueError, match="3 nodes but 2 weights"):
        pm._core.differentiation_matrix(np.array([0.0, 0.5, 1.0]), np.array([1.0, -2.0]))
