"""Benchmark: the per-node derivative kernels of the chain Lagrangian against sympy.

For uniform-rod chains of 2, 3, 5 and 10 links (and the 3-link chain with 2 design lengths, as
in ``3crobot-l``), N = 256 nodes batched: time per node of everything up to the Hessian
contraction, i.e. ``second_order`` (L, gradient, Hessian) + ``third_contracted`` (the Hessian of
``grad L . w``), through the public Python bindings; against the same quantities from
sympy-lambdified NumPy code (``cse=True``, vectorized over the nodes) in the same run. Also
checks that both agree (max absolute difference over all entries).

Run: ``python bench/chain.py [--quick]``.
"""

from __future__ import annotations

import argparse
import signal
import time

import numpy as np
import sympy as sp

import pmoc_rs as pm


def sympy_kernels(n: int, design: list[int]):
    """Lambdified ``(q, v, p, w) -> (L, grad, hess, third)`` for uniform rods (docs/problems.md formulas)."""
    q = sp.symbols(f"q0:{n}")
    v = sp.symbols(f"v0:{n}")
    p = sp.symbols(f"p0:{len(design)}")
    lengths = [sp.Float(1.0) / n * (i + 1) for i in range(n)]  # placeholder values, overwritten below
    lens = list(sp.symbols(f"l0:{n}"))
    for j, i in enumerate(design):
        lens[i] = p[j]
    phi = [sum(q[: i + 1]) for i in range(n)]
    om = [sum(v[: i + 1]) for i in range(n)]
    L = sp.Integer(0)
    for i in range(n):
        m = lens[i]
        x_dot = sum(lens[j] * sp.cos(phi[j]) * om[j] for j in range(i)) + lens[i] / 2 * sp.cos(phi[i]) * om[i]
        y_dot = sum(lens[j] * sp.sin(phi[j]) * om[j] for j in range(i)) + lens[i] / 2 * sp.sin(phi[i]) * om[i]
        y = -sum(lens[j] * sp.cos(phi[j]) for j in range(i)) - lens[i] / 2 * sp.cos(phi[i])
        L += m * (x_dot**2 + y_dot**2) / 2 + m * lens[i] ** 2 / 12 * om[i] ** 2 / 2 - m * y
    fixed = [s for k, s in enumerate(sp.symbols(f"l0:{n}")) if k not in design]
    ys = list(q) + list(v) + list(p)
    ny = len(ys)
    w = sp.symbols(f"w0:{ny}")
    grad = [sp.diff(L, a) for a in ys]
    hess = [[sp.diff(grad[a], ys[b]) for b in range(ny)] for a in range(ny)]
    phi_w = sum(grad[c] * w[c] for c in range(ny))
    third = [[sp.diff(phi_w, ys[a], ys[b]) for b in range(ny)] for a in range(ny)]
    del lengths
    f = sp.lambdify([*ys, *w, *fixed], [L, grad, hess, third], modules="numpy", cse=True)
    return f, [k for k in range(n) if k not in design]


class _Budget(Exception):
    pass


def _alarm(signum, frame):  # noqa: ARG001
    raise _Budget()


def run(n: int, design: list[int], n_nodes: int, reps: int, rng: np.random.Generator, budget: int) -> dict:
    lengths = rng.uniform(0.3, 1.2, n)
    c = pm.Chain.uniform_rods(lengths)
    ny = 2 * n + len(design)
    q = rng.uniform(-2, 2, (n_nodes, n))
    v = rng.uniform(-2, 2, (n_nodes, n))
    w = rng.uniform(-1, 1, (n_nodes, ny))
    p = lengths[design]

    def ours():
        _, g, h = c.second_order(q, v, design, p)
        t = c.third_contracted(q, v, w, design, p)
        return g, h, t

    ours()
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        g, h, t3 = ours()
        best = min(best, time.perf_counter() - t0)
    t_rust = best / n_nodes

    t0 = time.perf_counter()
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(budget)
    try:
        f, fixed_idx = sympy_kernels(n, design)
    except _Budget:
        return dict(n=n, n_p=len(design), ny=ny, rust=t_rust, sym=None, gen=budget)
    finally:
        signal.alarm(0)
    t_gen = time.perf_counter() - t0
    ones = np.ones(n_nodes)
    args = [*q.T, *v.T, *(pk * ones for pk in p), *w.T, *(lengths[k] for k in fixed_idx)]

    def theirs():
        _, gs, hs, ts = f(*args)
        bc = lambda e: np.broadcast_to(np.asarray(e, dtype=float), (n_nodes,))  # noqa: E731
        g = np.stack([bc(e) for e in gs], axis=-1)
        h = np.stack([np.stack([bc(e) for e in row], axis=-1) for row in hs], axis=-2)
        t = np.stack([np.stack([bc(e) for e in row], axis=-1) for row in ts], axis=-2)
        return g, h, t

    theirs()
    best = np.inf
    for _ in range(max(1, reps // 2)):
        t0 = time.perf_counter()
        gs, hs, ts = theirs()
        best = min(best, time.perf_counter() - t0)
    t_sym = best / n_nodes
    diff = max(np.max(np.abs(g - gs)), np.max(np.abs(h - hs)), np.max(np.abs(t3 - ts)))
    scale = max(np.max(np.abs(hs)), np.max(np.abs(ts)))
    return dict(n=n, n_p=len(design), ny=ny, rust=t_rust, sym=t_sym, gen=t_gen, diff=diff, scale=scale)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2, 3 links only")
    ap.add_argument("--nodes", type=int, default=256)
    ap.add_argument("--sympy-budget", type=int, default=90, help="seconds allowed for sympy codegen per case")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    cases = [(2, []), (3, []), (3, [1, 2]), (5, []), (10, [])]
    if args.quick:
        cases = cases[:3]
    print(f"chain derivative kernels, N = {args.nodes} nodes batched; time per node (second_order + third_contracted)")
    print(f"{'links':>5} {'n_p':>3} {'n_y':>3} | {'pmoc_rs [us]':>12} {'sympy [us]':>11} {'ratio':>7} | {'max |diff|':>10} {'max |value|':>11} | sympy codegen [s]")
    for n, design in cases:
        r = run(n, design, args.nodes, reps=20, rng=rng, budget=args.sympy_budget)
        if r["sym"] is None:
            print(
                f"{r['n']:>5} {r['n_p']:>3} {r['ny']:>3} | {r['rust'] * 1e6:12.2f} {'n/a':>11} {'n/a':>7} |"
                f" {'n/a':>10} {'n/a':>11} | > {r['gen']} (sympy skipped)",
                flush=True,
            )
            continue
        print(
            f"{r['n']:>5} {r['n_p']:>3} {r['ny']:>3} | {r['rust'] * 1e6:12.2f} {r['sym'] * 1e6:11.2f} {r['sym'] / r['rust']:7.1f} |"
            f" {r['diff']:10.1e} {r['scale']:11.1e} | {r['gen']:.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
