"""A torque-limited double pendulum from a problem file: swing-up with |u| <= 2, final elbow free.

    python examples/torque_limited_double_pendulum.py [OUT_DIR]
"""

import sys
from pathlib import Path

import pmoc_rs as pm
from pmoc_rs.plotting import plot_solution

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
problem = pm.problems.load(Path(__file__).with_name("double_pendulum.toml"))
sol = pm.solve(problem, method="ode", n=24, segments=4, guess="linear", refine=True, time_budget=120)
cert = pm.verify(sol)
print(cert.summary())
assert cert.certified and abs(sol.u).max() <= 2.0 + 1e-9
sol.save(out / "double-pendulum.npz")
plot_solution(sol, out / "double-pendulum.png")
print(f"certified yes: cost {sol.cost:.10g}, tf {sol.tf:.6g}, {sol.t.size} nodes")
