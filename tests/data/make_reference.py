"""Writes the 40-digit reference rules used by tests/test_quadrature.py.

Run from the repository root:  python tests/data/make_reference.py   (about a minute)

Output: tests/data/quadrature_reference.json, a dict
    {"<rule>": {"<n>": {"nodes": [decimal strings], "weights": [decimal strings]}}}
for the rules
    legendre-gauss, legendre-lobatto, legendre-radau (left endpoint -1 included),
    chebyshev-gauss, jacobi-gauss, jacobi-radau, jacobi-lobatto (alpha=0.5, beta=-0.3)
and n in {2, 3, 5, 16, 64, 200}.

Method (independent of pmoc_rs): mpmath at 50 significant digits, written with 40.
- Each node is Newton-polished in mpmath from a double-precision start taken from SciPy
  (``scipy.special.roots_legendre`` / ``roots_jacobi``) until the step is below 1e-45; mpmath's
  ``polyroots`` would be far too slow at n = 200.
- The characterizations and weight formulas are the textbook ones (Abramowitz & Stegun 25.4.29,
  25.4.31, 25.4.32, 25.4.38; Szego 1975, (15.3.2)):
  * Legendre–Gauss: roots of P_n, w = 2 / ((1 - x^2) P_n'(x)^2);
  * Legendre–Gauss–Lobatto: +-1 and the roots of P_{n-1}', w = 2 / (n (n-1) P_{n-1}(x)^2);
  * Legendre–Gauss–Radau: -1 and the roots of (P_{n-1} + P_n) / (1 + x),
    w_{-1} = 2 / n^2, w = (1 - x) / (n^2 P_{n-1}(x)^2);
  * Chebyshev–Gauss: x_j = -cos((2j+1) pi / (2n)), w = pi / n (closed form in mpmath);
  * Jacobi–Gauss: roots of P_n^(a,b) (three-term recurrence in mpmath), weights
    w = Gamma(n+a+1) Gamma(n+b+1) / (Gamma(n+a+b+1) n!) * 2^(a+b+1) / ((1 - x^2) P_n^(a,b)'(x)^2);
  * Jacobi–Gauss–Radau (left endpoint -1): the free nodes are the (n-1)-point Gauss–Jacobi(a, b+1)
    nodes, w_j = w_j^{GJ(a,b+1)} / (1 + x_j), and w_{-1} = mu_0 - sum_j w_j;
  * Jacobi–Gauss–Lobatto: the free nodes are the (n-2)-point Gauss–Jacobi(a+1, b+1) nodes,
    w_j = w_j^{GJ(a+1,b+1)} / (1 - x_j^2), and the end weights from the moments of degree 0 and 1:
    w_{-1} + w_1 = mu_0 - sum_j w_j, w_1 - w_{-1} = mu_1 - sum_j w_j x_j, mu_1 = mu_0 (b-a)/(a+b+2)
    [Gautschi 2004, §3.1.1 (modified weights (1+x) w and (1-x^2) w)].
    The shifted parameters b+1, a+1 are formed in mpmath (0.7 = -0.3 + 1 in binary is not the
    double nearest 0.7: the difference alone moves the end weights by 1e-13).
- Each rule is checked before it is written: the weights sum to mu_0 to 1e-35 and the nodes
  ascend strictly.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import mpmath as mp
import numpy as np
from scipy import special

DPS = 50
DIGITS = 40
SIZES = [2, 3, 5, 16, 64, 200]
JACOBI = (0.5, -0.3)
OUT = Path(__file__).with_name("quadrature_reference.json")


def legendre_pd(n: int, x: mp.mpf) -> tuple[mp.mpf, mp.mpf, mp.mpf]:
    """(P_n(x), P_n'(x), P_{n-1}(x)) by Bonnet's recurrence and P_k' = k (x P_k - P_{k-1}) / (x^2 - 1),
    with the derivative tracked by its own recurrence so x = +-1 is fine."""
    p0, p1 = mp.mpf(0), mp.mpf(1)
    d0, d1 = mp.mpf(0), mp.mpf(0)
    for k in range(n):
        p2 = ((2 * k + 1) * x * p1 - k * p0) / (k + 1)
        d2 = ((2 * k + 1) * (x * d1 + p1) - k * d0) / (k + 1)
        p0, p1, d0, d1 = p1, p2, d1, d2
    return p1, d1, p0


def jacobi_pd(n: int, a: mp.mpf, b: mp.mpf, x: mp.mpf) -> tuple[mp.mpf, mp.mpf]:
    """(P_n^(a,b)(x), its derivative) by the standard recurrence (A&S 22.7.1) and
    d/dx P_n^(a,b) = (n + a + b + 1)/2 P_{n-1}^(a+1,b+1)."""

    def value(n: int, a: mp.mpf, b: mp.mpf) -> mp.mpf:
        if n == 0:
            return mp.mpf(1)
        p0 = mp.mpf(1)
        p1 = (a - b) / 2 + (a + b + 2) * x / 2
        for k in range(1, n):
            c = 2 * k + a + b
            a1 = 2 * (k + 1) * (k + a + b + 1) * c
            a2 = (c + 1) * (a * a - b * b)
            a3 = c * (c + 1) * (c + 2)
            a4 = 2 * (k + a) * (k + b) * (c + 2)
            p0, p1 = p1, ((a2 + a3 * x) * p1 - a4 * p0) / a1
        return p1

    return value(n, a, b), (n + a + b + 1) / 2 * value(n - 1, a + 1, b + 1) if n > 0 else mp.mpf(0)


def newton(f, x0: float) -> mp.mpf:
    """Newton in mpmath from a double start; f returns (value, derivative)."""
    x = mp.mpf(x0)
    for _ in range(60):
        v, d = f(x)
        dx = v / d
        x -= dx
        if abs(dx) < mp.mpf(10) ** (-(DPS - 5)):
            return x
    raise RuntimeError(f"Newton did not converge from {x0}")


def legendre_gauss(n: int):
    x0, _ = special.roots_legendre(n)
    xs = [newton(lambda x: legendre_pd(n, x)[:2], float(v)) for v in x0]
    ws = [2 / ((1 - x * x) * legendre_pd(n, x)[1] ** 2) for x in xs]
    return xs, ws, mp.mpf(2)


def legendre_lobatto(n: int):
    m = n - 1
    inner0 = special.roots_jacobi(n - 2, 1.0, 1.0)[0] if n > 2 else np.array([])

    def fp(x):  # P_m' and P_m'' from the Legendre ODE: (1 - x^2) P'' = 2 x P' - m (m+1) P
        p, d, _ = legendre_pd(m, x)
        return d, (2 * x * d - m * (m + 1) * p) / (1 - x * x)

    inner = [newton(fp, float(v)) for v in inner0]
    xs = [mp.mpf(-1)] + inner + [mp.mpf(1)]
    ws = [2 / (n * (n - 1) * legendre_pd(m, x)[0] ** 2) for x in xs]
    return xs, ws, mp.mpf(2)


def legendre_radau(n: int):
    inner0 = special.roots_jacobi(n - 1, 0.0, 1.0)[0] if n > 1 else np.array([])

    def f(x):
        pn, dn, pm = legendre_pd(n, x)
        pm_, dm, _ = legendre_pd(n - 1, x)
        return pn + pm_, dn + dm

    inner = [newton(f, float(v)) for v in inner0]
    xs = [mp.mpf(-1)] + inner
    ws = [mp.mpf(2) / n**2] + [(1 - x) / (n**2 * legendre_pd(n - 1, x)[0] ** 2) for x in inner]
    return xs, ws, mp.mpf(2)


def chebyshev_gauss(n: int):
    xs = [-mp.cos((2 * j + 1) * mp.pi / (2 * n)) for j in range(n)]
    return xs, [mp.pi / n] * n, mp.pi


def _gauss_jacobi(n: int, a: mp.mpf, b: mp.mpf) -> tuple[list, list]:
    """n-point Gauss–Jacobi(a, b) nodes and weights in mpmath (a, b exact mpf values)."""
    if n == 0:
        return [], []
    x0, _ = special.roots_jacobi(n, float(a), float(b))
    xs = [newton(lambda x: jacobi_pd(n, a, b, x), float(v)) for v in x0]
    c = mp.gamma(n + a + 1) * mp.gamma(n + b + 1) / (mp.gamma(n + a + b + 1) * mp.factorial(n)) * 2 ** (a + b + 1)
    ws = [c / ((1 - x * x) * jacobi_pd(n, a, b, x)[1] ** 2) for x in xs]
    return xs, ws


def _jacobi_mu0(a: mp.mpf, b: mp.mpf) -> mp.mpf:
    return 2 ** (a + b + 1) * mp.gamma(a + 1) * mp.gamma(b + 1) / mp.gamma(a + b + 2)


def jacobi_gauss(n: int):
    a, b = mp.mpf(JACOBI[0]), mp.mpf(JACOBI[1])
    xs, ws = _gauss_jacobi(n, a, b)
    return xs, ws, _jacobi_mu0(a, b)


def jacobi_radau(n: int):
    a, b = mp.mpf(JACOBI[0]), mp.mpf(JACOBI[1])
    mu0 = _jacobi_mu0(a, b)
    xi, wi = _gauss_jacobi(n - 1, a, b + 1)
    wi = [w / (1 + x) for x, w in zip(xi, wi)]
    return [mp.mpf(-1)] + xi, [mu0 - mp.fsum(wi)] + wi, mu0


def jacobi_lobatto(n: int):
    a, b = mp.mpf(JACOBI[0]), mp.mpf(JACOBI[1])
    mu0 = _jacobi_mu0(a, b)
    mu1 = mu0 * (b - a) / (a + b + 2)
    xi, wi = _gauss_jacobi(n - 2, a + 1, b + 1)
    wi = [w / (1 - x * x) for x, w in zip(xi, wi)]
    s0, s1 = mu0 - mp.fsum(wi), mu1 - mp.fsum(w * x for x, w in zip(xi, wi))
    return [mp.mpf(-1)] + xi + [mp.mpf(1)], [(s0 - s1) / 2] + wi + [(s0 + s1) / 2], mu0


RULES = {
    "legendre-gauss": legendre_gauss,
    "legendre-lobatto": legendre_lobatto,
    "legendre-radau": legendre_radau,
    "chebyshev-gauss": chebyshev_gauss,
    "jacobi-gauss": jacobi_gauss,
    "jacobi-radau": jacobi_radau,
    "jacobi-lobatto": jacobi_lobatto,
}


def main() -> None:
    mp.mp.dps = DPS
    t0 = time.perf_counter()
    out: dict = {"_about": {"digits": DIGITS, "jacobi": {"alpha": JACOBI[0], "beta": JACOBI[1]},
                            "radau_endpoint": -1, "generator": "tests/data/make_reference.py"}}
    for name, rule in RULES.items():
        out[name] = {}
        for n in SIZES:
            xs, ws, mu0 = rule(n)
            assert all(xs[i] < xs[i + 1] for i in range(n - 1)), (name, n)
            assert abs(mp.fsum(ws) - mu0) < mp.mpf(10) ** -35, (name, n, mp.fsum(ws) - mu0)
            out[name][str(n)] = {"nodes": [mp.nstr(x, DIGITS) for x in xs],
                                 "weights": [mp.nstr(w, DIGITS) for w in ws]}
        print(f"{name}: done ({time.perf_counter() - t0:.1f} s)")
    OUT.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
