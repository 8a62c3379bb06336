"""A fully actuated 3-link arm (rods 1, 0.5, 0.5) reaching from hanging down to straight out
horizontally with minimum effort, tf free in [2, 6].

The same reach with 5 rods of 0.4 around an obstacle: examples/five_link_obstacle.py.

    python examples/three_link_reach.py [OUT_DIR]
"""

import sys
from pathlib import Path

import numpy as np

import pmoc_rs as pm
from pmoc_rs.plotting import plot_solution

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
chain = pm.Chain.uniform_rods([1.0, 0.5, 0.5])
problem = pm.Problem(name="three-link-reach", chain=chain, q0=np.zeros(3), v0=np.zeros(3),
                     qf=np.array([np.pi / 2, 0.0, 0.0]), vf=np.zeros(3), tf_bounds=(2.0, 6.0))
sol = pm.solve(problem, method="ode", n=16, segments=4, guess="linear", refine=True, time_budget=180)
cert = pm.verify(sol)
print(cert.summary())
assert cert.certified
sol.save(out / "three-link-reach.npz")
plot_solution(sol, out / "three-link-reach.png")
print(f"certified yes: cost {sol.cost:.10g}, tf {sol.tf:.6g}, {sol.t.size} nodes")
