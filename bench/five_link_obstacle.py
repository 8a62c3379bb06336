"""A fully actuated 5-link arm (rods of 0.4) swings from hanging down to straight out
horizontally, with minimum effort in a fixed 3 s, while its joints and tip keep out of a round
obstacle (radius 0.2 at (0.4, -0.8)) that the unconstrained motion sweeps through: path
constraints on link end points (``pm.keep_out``), imposed at the nodes and certified between them.

    python bench/five_link_obstacle.py [OUT_DIR]

Not certified yet (docs/routes.md): kept as a measurement, not an example.
"""

import sys
from pathlib import Path

import numpy as np

import pmoc_rs as pm
from pmoc_rs.plotting import plot_solution
from pmoc_rs.verify import link_ends

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
chain = pm.Chain.uniform_rods([0.4] * 5)
center, radius = (0.4, -0.8), 0.2
free = pm.Problem(name="five-link-reach", chain=chain, q0=np.zeros(5), v0=np.zeros(5),
                  qf=np.array([np.pi / 2, 0, 0, 0, 0]), vf=np.zeros(5), tf_bounds=(3.0, 3.0))
# First the free reach (its tip passes through the obstacle), then the obstacle, warm-started.
first = pm.solve(free, method="dae", n=12, segments=4, guess="linear", refine=True, time_budget=120)
ends = link_ends(first.chain, first.q_at(np.linspace(0, first.tf, 2001)))
gap = np.min(np.hypot(ends[..., 0] - center[0], ends[..., 1] - center[1]) - radius)
print(f"free reach: certified {first.certified}, cost {first.cost:.6g}, closest approach to the obstacle {gap:+.3f}")
# The obstacle grows from a tenth of its radius to all of it, each step warm-started from the
# last certified one (a homotopy in the radius: a big obstacle at once throws the arm onto
# unresolved branches, measured: residual 0.09 at 288 nodes after 240 s).
sol = first
for r in (0.25 * radius, 0.5 * radius, radius):
    problem = pm.Problem(name="five-link-obstacle", chain=chain, q0=free.q0, v0=free.v0, qf=free.qf, vf=free.vf,
                         tf_bounds=free.tf_bounds,
                         path_constraints=tuple(pm.keep_out(k, center, r) for k in range(1, 5)))
    mesh = sol.segment_bounds / sol.tf  # warm-started on the last solution's own mesh
    sol = pm.solve(problem, method="dae", n=sol.n, segments=mesh, guess=sol, refine=True,
                   time_budget=120, max_rounds=16, max_nodes=3000)
    print(f"radius {r:.3g}: certified {sol.certified}, cost {sol.cost:.6g}, {sol.t.size} nodes")
cert = pm.verify(sol)
for r in sol.refinement:
    print({k: r[k] for k in ("round", "n", "segments", "cost", "residual_rel", "status", "time_s")}, r.get("rejected"), r.get("stop", ""))
print(cert.summary())
if not cert.certified:
    sys.exit(f"not certified: {cert.reasons}")
ends = link_ends(sol.chain, sol.q_at(np.linspace(0, sol.tf, 20001)))
gap = np.min(np.hypot(ends[:, 1:, 0] - center[0], ends[:, 1:, 1] - center[1]) - radius)
assert gap >= -1e-6
sol.save(out / "five-link-obstacle.npz")
plot_solution(sol, out / "five-link-obstacle.png")
print(f"certified yes: cost {sol.cost:.10g} (free reach {first.cost:.6g}), tf {sol.tf:.6g}, {sol.t.size} nodes, "
      f"closest approach {gap:+.2e}")
