"""A fully actuated 3-link arm (rods 1, 0.5, 0.5) reaching from hanging down to straight out
horizontally with minimum effort, tf free in [2, 6].

Measured and left out: the same reach with 5 rods of 0.4 did not certify within 150 s (ode:
residual 6.6e-2 at 432 nodes; pmoc: 0.36), nor with joint or torque bounds within 180 s; a reach
over an obstacle needs tip path constraints, which are not implemented yet.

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
