"""A torque-limited pendulum from a problem file: swing-up with |u| <= 2 against m g d = 9.81.

The limit cannot lift the load directly, so the optimum pumps several swings. From a cold start
the bounded problem ends ``infeasible_problem_detected``; the ``limits`` route solves it with the
bound removed first and then puts it back (``docs/routes.md``).

    python examples/torque_limited_pendulum.py [OUT_DIR]
"""

import sys
from pathlib import Path

import numpy as np

import pmoc_rs as pm
from pmoc_rs.plotting import plot_solution

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
problem = pm.problems.load(Path(__file__).with_name("torque_limited_pendulum.toml"))
# From linear (tf = 5 and a straight line) the route ends at a local optimum with fewer swings;
# from rest (tf at its upper bound) at the cheapest one known, which pmoc search also finds first.
other = pm.route(problem, "limits", method="ode", n=16, segments=4, guess="linear", time_budget=120)
res = pm.route(problem, "limits", method="ode", n=16, segments=4, guess="rest", time_budget=120)
print(f"route limits from linear: {other.stop}, cost {other.solution.cost:.6g}, tf {other.solution.tf:.6g}")
print(f"route limits from rest: {res.stop}, {len(res.path)} steps, {res.wall_s:.1f} s")
sol = res.solution
assert sol is not None, res.stop
cert = pm.verify(sol)
print(cert.summary())
u = sol.u_at(np.linspace(0.0, sol.tf, 20001))
assert cert.certified and np.abs(u).max() <= 2.0 + 1e-6
sol.save(out / "torque-limited-pendulum.npz")
plot_solution(sol, out / "torque-limited-pendulum.png")
print(f"certified yes: cost {sol.cost:.10g}, tf {sol.tf:.6g}, {sol.t.size} nodes")
