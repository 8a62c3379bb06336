"""Minimum-time cart-pole swing-up: J = tf, |u| <= 5 on the cart, the cart's final position free
(nan). The optimum is bang-bang; a polynomial through a control jump that is bounded only at the
nodes overshoots the limit between them (measured: 0.1 over at 8 x 16 nodes), which the
certificate rejects. ``bounds="everywhere"`` bounds each segment's Bernstein coefficients instead,
which keeps the whole polynomial inside the limit (docs/theory.md §4), and refinement splits the
segments around the switches until the dynamics are resolved too.

    python examples/cartpole_min_time.py [OUT_DIR]
"""

import sys
from pathlib import Path

import numpy as np

import pmoc_rs as pm
from pmoc_rs.plotting import plot_solution
from pmoc_rs.verify import format_cost

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
# A cart (prismatic joint, carriage of mass 1) carrying a unit rod; only the cart is pushed.
chain = pm.Chain([0.0, 1.0], [1.0, 1.0], [0.0, 0.5], [0.0, 1.0 / 12.0], joint_types="PR", actuated=[True, False])
problem = pm.Problem(name="cartpole-min-time", chain=chain, q0=[0.0, 0.0], v0=[0.0, 0.0],
                     qf=[np.nan, np.pi], vf=[0.0, 0.0], tf_bounds=(0.5, 10.0),
                     u_bounds=([-5.0, -5.0], [5.0, 5.0]), effort_weights=[0.0], time_weight=1.0)
sol = pm.solve(problem, method="ode", n=16, segments=8, guess="linear", bounds="everywhere", refine=True,
               max_rounds=12, max_nodes=3000, time_budget=240)
cert = pm.verify(sol)
print(cert.summary())
assert cert.certified and cert.bound_violation <= 1e-6
u = sol.u_at(np.linspace(0.0, sol.tf, 20001))[:, 0]
sol.save(out / "cartpole-min-time.npz")
plot_solution(sol, out / "cartpole-min-time.png")
# The cost to the digits its uncertainty allows (6e-8: 7 digits; the tenth digit moves with round-off).
print(f"certified yes: cost {format_cost(sol.cost, sol.cost_uncertainty or float('nan'))}, tf {sol.tf:.6g}, max |u| {np.abs(u).max():.12g}, "
      f"cart ends at x = {sol.q[-1, 0]:.4f}, {sol.t.size} nodes")
