"""Design optimization: a fully actuated double pendulum of total length 1.6 whose split
l1 + l2 = 1.6 is a decision variable (each in [0.3, 1.3]); minimum-effort swing-up of both links
to upright (q = (pi, 0)), masses and inertias following the lengths (uniform rods).

    python examples/design_double_pendulum.py [OUT_DIR]
"""

import sys
from pathlib import Path

import numpy as np

import pmoc_rs as pm
from pmoc_rs.plotting import plot_solution

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
chain = pm.Chain.uniform_rods([0.8, 0.8], actuated=[True, True])
problem = pm.Problem(name="design-double-pendulum", chain=chain, q0=[0.0, 0.0], v0=[0.0, 0.0],
                     qf=[np.pi, 0.0], vf=[0.0, 0.0], tf_bounds=(1.0, 6.0), design=(0, 1),
                     design_bounds=((0.3, 1.3), (0.3, 1.3)), design_equalities=(((1.0, 1.0), 1.6),))
sol = pm.solve(problem, method="ode", n=24, segments=4, guess="linear", refine=True, time_budget=120)
cert = pm.verify(sol)
print(cert.summary())
l1, l2 = sol.params["l1"], sol.params["l2"]
assert cert.certified and abs(l1 + l2 - 1.6) < 1e-9
sol.save(out / "design-double-pendulum.npz")
plot_solution(sol, out / "design-double-pendulum.png")
print(f"certified yes: cost {sol.cost:.10g}, tf {sol.tf:.6g}, (l1, l2) = ({l1:.6f}, {l2:.6f}), {sol.t.size} nodes")
