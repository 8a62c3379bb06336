"""A fully actuated 5-link arm (rods of 0.4) swings from hanging down to straight out
horizontally with minimum effort in a fixed 3 s, while its joints and tip keep out of a round
obstacle (radius 0.2 at (0.4, -0.8)) that the unconstrained motion sweeps through: path
constraints on link end points (``pm.keep_out``), imposed at the nodes and certified between them.

First the free reach, then the obstacle, warm-started from it on its own mesh. Warm starts of a
problem with inequalities keep Ipopt at its start (``pmoc_rs.solve.WARM_START_OPTIONS``); with
Ipopt's default barrier restart the first refinement round ran off (cost 0.87 -> 172).

    python examples/five_link_obstacle.py [OUT_DIR]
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
reach = dict(chain=chain, q0=np.zeros(5), v0=np.zeros(5), qf=np.array([np.pi / 2, 0, 0, 0, 0]), vf=np.zeros(5),
             tf_bounds=(3.0, 3.0))
free = pm.solve(pm.Problem(name="five-link-reach", **reach), method="dae", n=12, segments=4, guess="linear",
                refine=True, time_budget=120)
ends = link_ends(free.chain, free.q_at(np.linspace(0, free.tf, 2001)))
gap = np.min(np.hypot(ends[:, 1:, 0] - center[0], ends[:, 1:, 1] - center[1]) - radius)
print(f"free reach: certified {free.certified}, cost {free.cost:.6g}, closest approach to the obstacle {gap:+.3f}")
problem = pm.Problem(name="five-link-obstacle", **reach,
                     path_constraints=tuple(pm.keep_out(k, center, radius) for k in range(1, 5)))
sol = pm.solve(problem, method="dae", n=free.n, segments=free.segment_bounds / free.tf, guess=free, refine=True,
               max_rounds=16, max_nodes=3000, time_budget=300)
cert = pm.verify(sol)
print(cert.summary())
assert cert.certified
ends = link_ends(sol.chain, sol.q_at(np.linspace(0, sol.tf, 20001)))
gap = np.min(np.hypot(ends[:, 1:, 0] - center[0], ends[:, 1:, 1] - center[1]) - radius)
assert gap >= -1e-6
sol.save(out / "five-link-obstacle.npz")
plot_solution(sol, out / "five-link-obstacle.png")
# The arm at 13 instants (darker later) around the obstacle.
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, ax = plt.subplots(figsize=(5, 5))
ax.add_patch(plt.Circle(center, radius, color="tab:red", alpha=0.3))
times = np.linspace(0, sol.tf, 13)
for i, pts in enumerate(link_ends(sol.chain, sol.q_at(times))):
    xy = np.vstack([[0.0, 0.0], pts])
    ax.plot(xy[:, 0], xy[:, 1], "-o", ms=2, color=plt.cm.viridis(i / 12), lw=1)
ax.set_aspect("equal")
ax.set_title(f"five-link reach around an obstacle, cost {sol.cost:.4f} (certified)")
fig.savefig(out / "five-link-obstacle-arm.png", dpi=120, bbox_inches="tight")
plt.close(fig)
print(f"certified yes: cost {sol.cost:.10g} (free reach {free.cost:.6g}), tf {sol.tf:.6g}, {sol.t.size} nodes, "
      f"closest approach {gap:+.2e}")
