"""Drake's acrobot, with its joint damping, from a problem file: a certified swing-up, stabilized by
a time-varying LQR (pm.stabilize) and checked on a plant whose joints are twice as damped and whose
masses and inertias are 5 % heavier, started 0.02 rad off, against the same motion in open loop.

    python examples/drake_acrobot.py [OUT_DIR]
"""

import sys
from pathlib import Path

import numpy as np

import pmoc_rs as pm
from pmoc_rs.plotting import plot_solution
from pmoc_rs.tracking import perturbed_chain

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")

# --- The problem (damping = [0.1, 0.1] in the file) and its certified optimum ---------------------
problem = pm.problems.load(Path(__file__).with_name("drake_acrobot.toml"))
sol = pm.solve(problem, method="ode", n=16, segments=8, guess="random:2", refine=True, time_budget=240,
               max_rounds=10)
cert = pm.verify(sol)
print(cert.summary())
assert cert.certified
sol.save(out / "drake-acrobot.npz")
plot_solution(sol, out / "drake-acrobot.png")

# --- Tracking under model error: damping 0.2 instead of 0.1, every mass and inertia 5 % heavier ---
ctl = pm.stabilize(sol)
plant = perturbed_chain(sol.chain, 1.05, damping=[0.2, 0.2])
x0 = np.concatenate([sol.q_at(0.0) + 0.02, sol.v_at(0.0)])
closed = pm.simulate(sol, ctl, x0=x0, chain=plant)
opened = pm.simulate(sol, None, x0=x0, chain=plant, t_end=sol.tf + 3.0)
closed.plot(out / "drake-acrobot-tracked.png")
eq, ev = closed.final_error
print(f"closed loop: |q - q*| {eq:.2e}, |v - v*| {ev:.2e} at tf + 3; open loop ends "
      f"{np.abs(opened.q[-1] - [np.pi, 0.0]).max():.2f} rad from upright")
assert eq <= 0.01 and ev <= 0.05
print(f"certified yes: cost {sol.cost:.10g}, tf {sol.tf:.6g}, {sol.t.size} nodes, max |u| {np.abs(sol.u[:, 1]).max():.4g}")
