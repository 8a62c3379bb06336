"""Shared fixtures: synthetic solutions with known polynomial trajectories."""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np
import numpy.polynomial.chebyshev as C
import pytest

import pmoc_rs as pm


def chebyshev_lobatto(n: int) -> np.ndarray:
    """``tau_i = -cos(pi i / (n - 1))``, ascending on [-1, 1] (docs/theory.md section 1)."""
    return -np.cos(np.pi * np.arange(n) / (n - 1))


class PolySolution:
    """A Solution whose q, v, u are known polynomials (Chebyshev series in tau per segment)."""

    def __init__(self, sol: pm.Solution, coeffs: list, bounds: np.ndarray) -> None:
        self.sol, self.coeffs, self.bounds = sol, coeffs, bounds

    def exact(self, what: str, t: np.ndarray) -> np.ndarray:
        """The exact polynomial ``what`` in q/v/u at times ``t`` (junctions: the right segment)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        seg = np.clip(np.searchsorted(self.bounds[1:-1], t, side="right"), 0, len(self.bounds) - 2)
        out = np.empty((t.size, self.sol.n_links))
        for s in range(len(self.bounds) - 1):
            a, b = self.bounds[s], self.bounds[s + 1]
            m = seg == s
            tau = 2.0 * (t[m] - a) / (b - a) - 1.0
            out[m] = C.chebval(tau, self.coeffs[s][what]).T
        return out


def make_poly_solution(n: int = 16, tf: float = 3.7, segments: int = 1, seed: int = 0,
                       problem: str = "acrobot", params: Optional[dict] = None,
                       node_fn: Callable[[int], np.ndarray] = chebyshev_lobatto) -> PolySolution:
    rng = np.random.default_rng(seed)
    prob = pm.problems.get(problem)
    d = prob.n_links
    chain = prob.chain
    if params:
        lengths = chain.lengths.copy()
        for key, value in params.items():
            lengths[int(key[1:]) - 1] = value
        chain = chain.with_lengths(lengths)
    bounds = np.linspace(0.0, tf, segments + 1)
    ts, qs, vs, us, coeffs = [], [], [], [], []
    tau = node_fn(n)
    for s in range(segments):
        a, b = bounds[s], bounds[s + 1]
        # decaying Chebyshev coefficients (degree n-1), one column per coordinate
        scale = 0.7 ** np.arange(n)
        cs = {k: rng.standard_normal((n, d)) * scale[:, None] for k in ("q", "v", "u")}
        cs["u"] = cs["u"] * prob.actuated[None, :]
        coeffs.append(cs)
        ts.append(a + (b - a) * (tau + 1.0) / 2.0)
        qs.append(C.chebval(tau, cs["q"]).T)
        vs.append(C.chebval(tau, cs["v"]).T)
        us.append(C.chebval(tau, cs["u"]).T)
    t = np.concatenate(ts)
    t[0], t[-1] = 0.0, tf
    sol = pm.Solution(problem=problem, method="pmoc", grid="chebyshev-lobatto", metric="gauss", n=n,
                      t=t, q=np.concatenate(qs), v=np.concatenate(vs), u=np.concatenate(us), tf=tf,
                      params=dict(params or {}), chain=chain, cost=0.123456789, iterations=42,
                      status="Solve_Succeeded", success=True,
                      timings={"total_s": 1.5, "setup_s": 0.1, "ipopt_s": 1.3, "callbacks_s": 0.9},
                      guess="paper", segment_bounds=None if segments == 1 else bounds,
                      multipliers={"dynamics": rng.standard_normal((n * segments, d))},
                      history=[{"iter": 0, "obj": 1.0, "inf_pr": 0.5, "inf_du": 0.25}])
    return PolySolution(sol, coeffs, bounds)


@pytest.fixture
def poly_solution() -> PolySolution:
    return make_poly_solution()


def fd_derivative(f: Callable[[np.ndarray], np.ndarray], t: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """Fourth-order central difference of ``f`` (times (m,) -> (m, d))."""
    return (-f(t + 2 * h) + 8 * f(t + h) - 8 * f(t - h) + f(t - 2 * h)) / (12 * h)



def dense(structure, values, shape) -> np.ndarray:
    """A dense matrix from a sparse ``(rows, cols)`` structure and its values (duplicates add)."""
    m = np.zeros(shape)
    np.add.at(m, (np.asarray(structure[0], dtype=np.int64), np.asarray(structure[1], dtype=np.int64)),
              np.asarray(values, dtype=float))
    return m


def random_point(core, rng, scale: float = 1.0) -> np.ndarray:
    """A random decision vector of ``core`` with ``tf`` in [1.5, 3] and design lengths in [0.3, 0.7]."""
    lay = core.layout
    z = scale * rng.uniform(-1.0, 1.0, lay.n_vars)
    if lay.free_tf:
        z[lay.tf] = rng.uniform(1.5, 3.0)
    z[lay.p:lay.p + lay.n_design] = rng.uniform(0.3, 0.7, lay.n_design)
    return z


def check_derivatives(core, z: np.ndarray, lam: np.ndarray, obj_factor: float = 0.7, h: float = 1e-6,
                      tol: float = 1e-6) -> float:
    """The one finite-difference checker of the Python tests: central differences of the
    objective, the constraints and the Lagrangian gradient ``of grad f + J^T lam`` against the
    core's gradient, Jacobian and lower-triangle Hessian, each relative to ``max(1, max |FD|)``.
    Returns ``max |H|`` (callers check the Hessian is not trivially zero)."""
    nv, nc = int(core.n_vars), int(core.n_cons)
    js = core.jacobian_structure()

    def grad_lagrangian(x):
        return obj_factor * np.asarray(core.gradient(x), dtype=float) + dense(js, core.jacobian(x), (nc, nv)).T @ lam

    fd_g, fd_j, fd_h = np.empty(nv), np.empty((nc, nv)), np.empty((nv, nv))
    for c in range(nv):
        zp, zm = z.copy(), z.copy()
        zp[c] += h
        zm[c] -= h
        fd_g[c] = (core.objective(zp) - core.objective(zm)) / (2 * h)
        fd_j[:, c] = (np.asarray(core.constraints(zp)) - np.asarray(core.constraints(zm))) / (2 * h)
        fd_h[:, c] = (grad_lagrangian(zp) - grad_lagrangian(zm)) / (2 * h)
    rows, cols = (np.asarray(a) for a in core.hessian_structure())
    assert np.all(rows >= cols), "the Hessian must be the lower triangle"
    lower = dense((rows, cols), core.hessian(z, obj_factor, lam), (nv, nv))
    full = lower + np.tril(lower, -1).T
    for name, ours, fd in (("gradient", np.asarray(core.gradient(z)), fd_g),
                           ("jacobian", dense(js, core.jacobian(z), (nc, nv)), fd_j), ("hessian", full, fd_h)):
        err = np.max(np.abs(ours - fd)) / max(1.0, np.max(np.abs(fd)))
        assert err < tol, f"{name}: relative error {err:.2e} against finite differences"
    return float(np.abs(full).max())
