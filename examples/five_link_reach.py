"""A 5-link arm (every joint actuated, torque limits |u| <= 3) reaching from hanging to straight
out horizontally, minimum effort; the elbow joints are bounded to [-1, 1] rad. (A reach over an
obstacle needs the tip path constraints that are not implemented yet.)

    python examples/five_link_reach.py [OUT_DIR]
"""

import sys
from pathlib import Path

import numpy as np

import pmoc_rs as pm
from pmoc_rs.plotting import plot_solution

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
chain = pm.Chain.uniform_rods([0.4] * 5)
goal = np.array([np.pi / 2, 0.0, 0.0, 0.0, 0.0])
problem = pm.Problem(name="five-link-reach", chain=chain, q0=np.zeros(5), v0=np.zeros(5), qf=goal,
                     vf=np.zeros(5), tf_bounds=(2.0, 8.0), q_bounds=(np.array([-4.0, -1, -1, -1, -1]), np.array([4.0, 1, 1, 1, 1])),
                     u_bounds=(np.full(5, -3.0), np.full(5, 3.0)))
sol = pm.solve(problem, method="ode", n=16, segments=4, guess="linear", refine=True, time_budget=180)
cert = pm.verify(sol)
print(cert.summary())
assert cert.certified
sol.save(out / "five-link-reach.npz")
plot_solution(sol, out / "five-link-reach.png")
print(f"certified yes: cost {sol.cost:.10g}, tf {sol.tf:.6g}, {sol.t.size} nodes")
