"""Gauss, Gauss–Radau and Gauss–Lobatto quadrature rules on ``[-1, 1]`` (Rust core).

``pm.quadrature.gauss(n, family="legendre", alpha=0.0, beta=0.0) -> (nodes, weights)`` and
``gauss_lobatto`` / ``gauss_radau`` return NumPy float64 arrays, nodes ascending, weights
positive, so that ``sum(weights * f(nodes))`` approximates ``integral_{-1}^{1} f(x) w(x) dx`` with

- ``family="legendre"``: ``w = 1``;
- ``family="chebyshev"``: ``w = (1 - x^2)^(-1/2)`` (first kind; closed-form rules);
- ``family="jacobi"``: ``w = (1 - x)^alpha (1 + x)^beta``, ``alpha, beta > -1``.

Exactness: Gauss degree ``2n - 1``; Radau ``2n - 2`` (the rule contains the *left* endpoint
``-1``); Lobatto ``2n - 3`` (both endpoints; ``n >= 2``).

Method: Golub–Welsch on the (Golub 1973 modified) Jacobi matrix, then a Newton polish on the
three-term recurrence with weights recomputed from the polished nodes; Legendre–Gauss uses
Newton from Tricomi's asymptotic initial guesses (O(n) per node). See the rustdoc of
``rust/src/quadrature.rs`` for formulas and references (Golub & Welsch, Math. Comp. 23, 1969;
Golub, SIAM Review 15, 1973; Hale & Townsend, SIAM J. Sci. Comput. 35, 2013).

Example::

    >>> import numpy as np, pmoc_rs as pm
    >>> x, w = pm.quadrature.gauss(3)
    >>> bool(abs(w @ x**4 - 0.4) < 1e-15)
    True
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from numpy.typing import NDArray

from pmoc_rs.errors import InvalidInput
from pmoc_rs import _core

__all__ = ["gauss", "gauss_lobatto", "gauss_radau", "FAMILIES"]

FAMILIES = ("legendre", "chebyshev", "jacobi")

Rule = tuple[NDArray[np.float64], NDArray[np.float64]]


def check_count(n: object, minimum: int, what: str) -> int:
    """``n`` as a Python int: integers (also NumPy integers) and integral floats are accepted;
    bools, strings, non-integral or non-finite numbers, and ``n < minimum`` raise ValueError
    naming the value."""
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Real):
        raise InvalidInput(f"n = {n!r}: {what} needs an integer number of nodes")
    if isinstance(n, numbers.Integral):
        value = int(n)
    else:
        f = float(n)
        if not math.isfinite(f) or not f.is_integer():
            raise InvalidInput(f"n = {n!r}: {what} needs an integer number of nodes")
        value = int(f)
    if value < minimum:
        raise InvalidInput(f"n = {value}: {what} needs n >= {minimum} nodes")
    if value > MAX_NODES:
        raise InvalidInput(f"n = {value}: {what} takes at most {MAX_NODES} nodes (O(n) memory, O(n^2) work "
                           "beyond the fast Legendre path)")
    return value


def _check_general(n: int, what: str) -> None:
    if n > MAX_NODES_GENERAL:
        raise InvalidInput(f"n = {n}: {what} takes at most {MAX_NODES_GENERAL} nodes (the general path is "
                           "O(n^2) in memory; only Gauss-Legendre has an O(n) path)")


#: Largest node count of the general (Golub-Welsch / Golub 1973, O(n^2) memory) rules.
MAX_NODES_GENERAL = 10_000
#: Largest node count of a rule or grid (a rule of 10^7 nodes already takes seconds and 100+ MB).
MAX_NODES = 10_000_000
#: Largest node count of a Gauss-Legendre rule: its Newton path is O(n) per node, O(n^2) in all
#: (measured on 2 cores: 0.015 s at 10^4 nodes, 1.9 s at 10^5, 13 s at 3 x 10^5; 10^6 would take
#: minutes), so a larger n is refused at once instead of hanging.
MAX_NODES_LEGENDRE = 100_000


def _family(family: object) -> str:
    if not isinstance(family, str) or family not in FAMILIES:
        raise InvalidInput(f"unknown family {family!r}; valid families are {list(FAMILIES)}")
    return family


def _param(name: str, value: object) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InvalidInput(f"{name} = {value!r} must be a real number")
    try:
        return float(value)
    except OverflowError:
        text = repr(value)
        raise InvalidInput(f"{name} = {text if len(text) < 40 else text[:20] + '...'} does not fit a double") from None


def _jacobi(family: str, alpha: float, beta: float) -> tuple:
    """The checked exponents: a Jacobi rule's weights sum to ``mu0 = 2^(a+b+1) G(a+1) G(b+1) /
    G(a+b+2)``, which must be a finite double (it overflows near ``a + b = 1000``; beyond it the
    weights would come back as inf or nan)."""
    a, b = _param("alpha", alpha), _param("beta", beta)
    if family == "jacobi" and a > -1 and b > -1 and math.isfinite(a) and math.isfinite(b):
        log_mu0 = (a + b + 1) * math.log(2.0) + math.lgamma(a + 1) + math.lgamma(b + 1) - math.lgamma(a + b + 2)
        if not log_mu0 < math.log(np.finfo(float).max):
            raise InvalidInput(f"alpha = {a!r}, beta = {b!r}: the Jacobi weights sum to exp({log_mu0:.4g}), "
                               "beyond double precision")
    return a, b


def gauss(n: int, family: str = "legendre", alpha: float = 0.0, beta: float = 0.0) -> Rule:
    """``n``-point Gauss rule ``(nodes, weights)``, exact for polynomials of degree ``<= 2n - 1``.

    ``alpha``, ``beta`` are the Jacobi exponents (``family="jacobi"`` only; > -1).
    """
    n = check_count(n, 1, "a Gauss rule")
    if family != "legendre":
        _check_general(n, "a non-Legendre Gauss rule")
    elif n > MAX_NODES_LEGENDRE:
        raise InvalidInput(f"n = {n}: a Gauss-Legendre rule takes at most {MAX_NODES_LEGENDRE} nodes (O(n^2) "
                           "work: about 2 s at the limit)")
    return _core.gauss(n, _family(family), *_jacobi(family, alpha, beta))


def gauss_lobatto(n: int, family: str = "legendre", alpha: float = 0.0, beta: float = 0.0) -> Rule:
    """``n``-point Gauss–Lobatto rule (nodes include ``-1`` and ``1``; ``n >= 2``), exact for
    degree ``<= 2n - 3``."""
    n = check_count(n, 2, "a Gauss-Lobatto rule")
    _check_general(n, "a Gauss-Lobatto rule")
    return _core.gauss_lobatto(n, _family(family), *_jacobi(family, alpha, beta))


def gauss_radau(n: int, family: str = "legendre", alpha: float = 0.0, beta: float = 0.0) -> Rule:
    """``n``-point Gauss–Radau rule containing the left endpoint ``-1``, exact for degree
    ``<= 2n - 2``."""
    n = check_count(n, 1, "a Gauss-Radau rule")
    _check_general(n, "a Gauss-Radau rule")
    return _core.gauss_radau(n, _family(family), *_jacobi(family, alpha, beta))
