"""Spectral grids on ``[-1, 1]`` and their operators (docs/theory.md §1–3), computed in Rust.

``Grid(n, kind="chebyshev-lobatto")`` holds ``n`` ascending nodes of one of the kinds

- ``"chebyshev-lobatto"``: ``tau_i = -cos(pi i / (n-1))`` (endpoints included; the default),
- ``"chebyshev-gauss"``: the roots of ``T_n``,
- ``"legendre-lobatto"``: the Legendre–Gauss–Lobatto points,
- ``"legendre-gauss"``: the roots of ``P_n``,

and their barycentric weights (Berrut & Trefethen, SIAM Review 46, 2004), from which it builds the
differentiation matrix ``D_tau`` (exact for degree ``< n``), interpolation matrices ``A(x)``,
evaluation rows ``l(tau)``, the metric ``G_tau = A^T diag(w) A`` (``kind="gauss"``: n-point
Legendre–Gauss, exact for degree ``< n``; ``"lobatto"``: n-point Legendre–Gauss–Lobatto;
``"quadrature"``: ``diag(w_grid)``), the interpolatory quadrature weights ``w_grid`` (Clenshaw–Curtis
on chebyshev-lobatto) and the boundary matrix ``B = l(1)^T l(1) - l(-1)^T l(-1)``. Everything is on
the reference interval: scale by ``D = (2/tf) D_tau`` and ``G = (tf/2) G_tau``. Every kind needs
``n >= 2``.

Example::

    >>> import numpy as np, pmoc_rs as pm
    >>> g = pm.Grid(8)
    >>> bool(np.allclose(g.differentiation_matrix() @ g.nodes**3, 3 * g.nodes**2))
    True
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmoc_rs.errors import InvalidInput
from pmoc_rs import _core
from pmoc_rs.quadrature import MAX_NODES_GENERAL, check_count

__all__ = ["Grid", "GRID_KINDS", "METRIC_KINDS", "barycentric_weights", "interpolation_matrix"]

GRID_KINDS = ("chebyshev-lobatto", "chebyshev-gauss", "legendre-lobatto", "legendre-gauss")
METRIC_KINDS = ("gauss", "lobatto", "quadrature")


def _points(x: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):  # None, complex, strings, 2**2000...
        raise InvalidInput(f"{name} must be real numbers, got {x!r}"[:300]) from None
    if a.ndim > 1:
        raise InvalidInput(f"{name} must be one-dimensional, got shape {a.shape}")
    return np.ascontiguousarray(np.atleast_1d(a))


def _readonly(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a.flags.writeable = False
    return a


class Grid:
    """``n`` nodes of kind ``kind`` on ``[-1, 1]`` with barycentric weights; see the module docstring."""

    __slots__ = ("_core", "_nodes", "_weights")

    def __init__(self, n: int, kind: str = "chebyshev-lobatto") -> None:
        if not isinstance(kind, str) or kind not in GRID_KINDS:
            raise InvalidInput(f"unknown grid kind {kind!r}; valid grid kinds are {list(GRID_KINDS)}")
        n = check_count(n, 2, f"a {kind} grid")
        # Legendre grids: barycentric weights in O(n^2) time (Lobatto also O(n^2) memory).
        limit = {"legendre-lobatto": MAX_NODES_GENERAL, "legendre-gauss": 20_000}.get(kind, 1_000_000)
        if n > limit:
            raise InvalidInput(f"n = {n}: a {kind} grid takes at most {limit} nodes")
        self._core = _core.GridCore(n, kind)
        self._nodes = _readonly(self._core.nodes())
        self._weights = _readonly(self._core.barycentric_weights())

    @property
    def n_nodes(self) -> int:
        """Number of nodes."""
        return int(self._core.n_nodes)

    @property
    def kind(self) -> str:
        """The grid kind's name."""
        return str(self._core.kind)

    @property
    def has_endpoints(self) -> bool:
        """True for Lobatto kinds (first and last nodes are -1 and 1)."""
        return bool(self._core.has_endpoints)

    @property
    def nodes(self) -> NDArray[np.float64]:
        """The ascending nodes (read-only)."""
        return self._nodes

    @property
    def barycentric_weights(self) -> NDArray[np.float64]:
        """Barycentric weights, scaled to ``max |w| = 1`` (read-only)."""
        return self._weights

    def differentiation_matrix(self) -> NDArray[np.float64]:
        """``D_tau`` (n x n): ``D_tau @ f(nodes) = f'(nodes)`` for degree ``< n``."""
        return self._core.differentiation_matrix()

    def interpolation_matrix(self, x: ArrayLike) -> NDArray[np.float64]:
        """``A(x)`` (len(x) x n): ``A @ f(nodes)`` is the interpolant at ``x``; a point equal
        to a node gives the unit row. NaN/inf points raise ValueError."""
        return self._core.interpolation_matrix(_points(x, "x"))

    def evaluation_row(self, tau: float) -> NDArray[np.float64]:
        """``l(tau)``: the Lagrange basis at one point (unit vector at a node)."""
        try:
            t = float(tau)
        except (TypeError, ValueError, OverflowError):
            raise InvalidInput(f"tau must be a real number, got {tau!r}"[:300]) from None
        return self._core.evaluation_row(t)

    def bernstein_matrix(self) -> NDArray[np.float64]:
        """``B`` (n x n): ``B @ f(nodes)`` are the interpolant's coefficients in the Bernstein basis
        of degree ``n - 1`` on ``[-1, 1]``; the interpolant lies between their min and max on the
        whole interval, so bounding them bounds it between the nodes (``docs/theory.md`` §4).
        Its condition grows like ``2^n``: :func:`pmoc_rs.solve` uses it for ``n <= 24``.

        >>> import numpy as np, pmoc_rs as pm
        >>> g = pm.Grid(6)
        >>> c = g.bernstein_matrix() @ np.ones(6)   # a constant's coefficients are that constant
        >>> bool(np.allclose(c, 1.0))
        True
        """
        return self._core.bernstein_matrix()

    def metric(self, kind: str = "gauss") -> NDArray[np.float64]:
        """The metric ``G_tau`` on ``[-1, 1]`` (``"gauss"``, ``"lobatto"`` or ``"quadrature"``; docs/theory.md §3)."""
        if not isinstance(kind, str) or kind not in METRIC_KINDS:
            raise InvalidInput(f"unknown metric kind {kind!r}; valid metric kinds are {list(METRIC_KINDS)}")
        return self._core.metric(kind)

    def quadrature_weights(self) -> NDArray[np.float64]:
        """Interpolatory weights ``w_grid = G_gauss^T 1`` (exact for degree ``< n``)."""
        return self._core.quadrature_weights()

    def boundary_matrix(self) -> NDArray[np.float64]:
        """``B = l(1)^T l(1) - l(-1)^T l(-1)``."""
        return self._core.boundary_matrix()

    def __repr__(self) -> str:
        return f"Grid({self.n_nodes}, kind={self.kind!r})"


def barycentric_weights(nodes: ArrayLike) -> NDArray[np.float64]:
    """Barycentric weights of arbitrary distinct finite nodes (scaled to ``max |w| = 1``)."""
    return _core.barycentric_weights(_points(nodes, "nodes"))


def interpolation_matrix(nodes: ArrayLike, weights: ArrayLike, x: ArrayLike) -> NDArray[np.float64]:
    """Barycentric interpolation matrix from ``nodes`` (with their ``weights``) to the points ``x``."""
    return _core.interpolation_matrix(_points(nodes, "nodes"), _points(weights, "weights"), _points(x, "x"))
