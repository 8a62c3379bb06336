"""The ode Hessian on one thread against all cores (PMOC_THREADS), same NLP, same point.

    python bench/hessian_threads.py

Prints one row per size: nodes, seconds per Hessian on 1 thread and on the default number of
threads, their ratio, and whether the two results are bitwise equal.
"""

import os
import time

import numpy as np

import pmoc_rs as pm
from pmoc_rs.solve import build_core


def per_call(core, z, lam, reps):
    core.hessian(z, 1.0, lam)
    t0 = time.perf_counter()
    for _ in range(reps):
        h = core.hessian(z, 1.0, lam)
    return (time.perf_counter() - t0) / reps, np.asarray(h)


def main() -> None:
    print(f"{'problem':<10} {'nodes':>6} {'1 thread s':>11} {'default s':>10} {'ratio':>6} equal")
    for name, seg in (("acrobot", 8), ("3crobot", 15), ("3crobot", 60)):
        core = build_core(pm.problems.get(name), "ode", 16, "chebyshev-lobatto", "gauss", None, seg, None)
        rng = np.random.default_rng(0)
        z = 0.1 * rng.normal(size=core.n_vars)
        z[core.layout.tf] = 10.0
        lam = rng.normal(size=core.n_cons)
        os.environ["PMOC_THREADS"] = "1"
        t1, h1 = per_call(core, z, lam, 5)
        os.environ.pop("PMOC_THREADS")
        tn, hn = per_call(core, z, lam, 5)
        print(f"{name:<10} {core.layout['n_nodes']:>6} {t1:>11.4f} {tn:>10.4f} {t1 / tn:>6.2f} {np.array_equal(h1, hn)}")


if __name__ == "__main__":
    main()
