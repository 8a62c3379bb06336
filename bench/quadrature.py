"""Benchmark: pm.quadrature.gauss vs numpy.polynomial.legendre.leggauss and
scipy.special.roots_legendre (Gauss–Legendre), plus building D and the gauss metric.

Run: python bench/quadrature.py   (about a minute; leggauss at n = 4096 dominates)

Times are the best of several repeats, all measured in this run. Accuracy: max |node error| and
max weight relative error against a reference:
- n <= 256: mpmath (50 digits) Newton-polished roots of P_n started from scipy's nodes,
  weights 2 / ((1 - x^2) P_n'(x)^2) in mpmath;
- n > 256: a double-double (~32 digit) Newton polish of *our* nodes with the three-term recurrence
  evaluated in mpmath at 32 digits on a subsample of nodes (every node near the ends, a stride
  in the middle) - i.e. a quad-precision Newton reference computed from our nodes.
"""

from __future__ import annotations

import os
import time

import mpmath as mp
import numpy as np
from scipy import special

import pmoc_rs as pm


def best_time(f, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


def legendre_pd(n: int, x: mp.mpf) -> tuple[mp.mpf, mp.mpf]:
    p0, p1, d0, d1 = mp.mpf(0), mp.mpf(1), mp.mpf(0), mp.mpf(0)
    for k in range(n):
        p0, p1, d0, d1 = p1, ((2 * k + 1) * x * p1 - k * p0) / (k + 1), d1, ((2 * k + 1) * (x * d1 + p1) - k * d0) / (k + 1)
    return p1, d1


def reference(n: int, start: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """High-precision nodes and weights at the indices idx, Newton from `start`."""
    mp.mp.dps = 50 if n <= 256 else 32
    xs, ws = [], []
    for i in idx:
        x = mp.mpf(float(start[i]))
        for _ in range(10):
            p, d = legendre_pd(n, x)
            dx = p / d
            x -= dx
            if abs(dx) < mp.mpf(10) ** (-(mp.mp.dps - 4)):
                break
        p, d = legendre_pd(n, x)
        xs.append(x)
        ws.append(2 / ((1 - x * x) * d * d))
    return np.array(xs, dtype=object), np.array(ws, dtype=object)


def errors(x: np.ndarray, w: np.ndarray, idx: np.ndarray, xr: np.ndarray, wr: np.ndarray) -> tuple[float, float]:
    ex = max(abs(float(mp.mpf(float(x[i])) - xr[k])) for k, i in enumerate(idx))
    ew = max(abs(float((mp.mpf(float(w[i])) - wr[k]) / wr[k])) for k, i in enumerate(idx))
    return ex, ew


def main() -> None:
    core = os.environ.get("OPENBLAS_CORETYPE")
    print(f"OPENBLAS_CORETYPE: {'set to ' + core if core else 'not set'}; numpy {np.__version__}, "
          f"scipy {__import__('scipy').__version__}")
    rows = []
    for n in (16, 64, 256, 1024, 4096):
        reps = 30 if n <= 256 else (5 if n <= 1024 else 3)
        t_pm = best_time(lambda: pm.quadrature.gauss(n), reps)
        t_sp = best_time(lambda: special.roots_legendre(n), reps)
        t_np = best_time(lambda: np.polynomial.legendre.leggauss(n), reps if n < 4096 else 1)
        rules = {"pm": pm.quadrature.gauss(n), "scipy": special.roots_legendre(n),
                 "numpy": np.polynomial.legendre.leggauss(n)}
        if n <= 256:
            idx = np.arange(n)
            xr, wr = reference(n, rules["scipy"][0], idx)
        else:
            idx = np.unique(np.concatenate([np.arange(20), np.arange(n - 20, n), np.arange(0, n, n // 40)]))
            xr, wr = reference(n, rules["pm"][0], idx)
        acc = {k: errors(x, w, idx, xr, wr) for k, (x, w) in rules.items()}
        rows.append((n, t_pm, t_np, t_sp, acc))
    print()
    print("Gauss-Legendre: time (best of repeats) and accuracy (max node abs err / max weight rel err)")
    hdr = f"{'n':>5} | {'pm ms':>8} {'numpy ms':>9} {'scipy ms':>9} | {'np/pm':>6} {'sp/pm':>6} | " \
          f"{'pm node':>8} {'pm wt':>8} | {'np node':>8} {'np wt':>8} | {'sp node':>8} {'sp wt':>8} | ref"
    print(hdr)
    print("-" * len(hdr))
    for n, t_pm, t_np, t_sp, acc in rows:
        ref = "mpmath50" if n <= 256 else "qp-Newton(pm)"
        print(f"{n:>5} | {t_pm * 1e3:8.3f} {t_np * 1e3:9.3f} {t_sp * 1e3:9.3f} | {t_np / t_pm:6.1f} {t_sp / t_pm:6.1f} | "
              f"{acc['pm'][0]:8.1e} {acc['pm'][1]:8.1e} | {acc['numpy'][0]:8.1e} {acc['numpy'][1]:8.1e} | "
              f"{acc['scipy'][0]:8.1e} {acc['scipy'][1]:8.1e} | {ref}")
    print()
    print("Spectral operators (chebyshev-lobatto grid), best of 10:")
    for n in (64, 256):
        g = pm.Grid(n)
        t_d = best_time(g.differentiation_matrix, 10)
        t_g = best_time(lambda: g.metric("gauss"), 10)
        t_grid = best_time(lambda: pm.Grid(n), 10)
        print(f"  n = {n:>3}: Grid() {t_grid * 1e3:7.3f} ms, differentiation_matrix {t_d * 1e3:7.3f} ms, "
              f"metric('gauss') {t_g * 1e3:7.3f} ms")


if __name__ == "__main__":
    main()
