"""A minimum-time two-link arm from a problem file: |u| <= 1 on both joints, no gravity.

Both torques are bang-bang (three switches). Refinement reads the switches off the first solve,
puts moving segment boundaries on them and certifies the next round; the time is then checked
against a shooting solution of the same bang-bang structure, computed here with SciPy alone
(``docs/switches.md``).

    python examples/arm_min_time.py [OUT_DIR]
"""

import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

import pmoc_rs as pm
from pmoc_rs.plotting import plot_solution

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
problem = pm.problems.load(Path(__file__).with_name("arm_min_time.toml"))
sol = pm.solve(problem, method="ode", n=24, segments=4, guess="linear", refine=True, time_budget=120)
cert = pm.verify(sol)
print(cert.summary())
assert cert.certified


def arm(_t, x, u):
    """Spong's two-link equations for uniform rods of 1 m and 1 kg, no gravity."""
    q, v = x[:2], x[2:]
    lc, ic, c2, h = 0.5, 1.0 / 12.0, np.cos(q[1]), 0.5 * np.sin(q[1])
    m = np.array([[2 * ic + 2 * lc**2 + 1 + 2 * lc * c2, ic + lc**2 + lc * c2], [ic + lc**2 + lc * c2, ic + lc**2]])
    return np.r_[v, np.linalg.solve(m, np.asarray(u, float) - [-2 * h * v[0] * v[1] - h * v[1] ** 2, h * v[0] ** 2])]


def miss(z):
    """The end state's miss when u0 = +1, -1 (switch z[1]) and u1 = +1, -1, +1 (switches z[0], z[2])."""
    x = np.zeros(4)
    for a, b, u in ((0.0, z[0], (1, 1)), (z[0], z[1], (1, -1)), (z[1], z[2], (-1, -1)), (z[2], z[3], (-1, 1))):
        x = solve_ivp(arm, (a, b), x, args=(u,), method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    return x - [np.pi / 2, 0.0, 0.0, 0.0]


switches = sorted({round(x, 9) for a in sol.arcs for x in (a.start, a.end) if 0.0 < x < sol.tf - 1e-9})
shot = fsolve(miss, switches + [sol.tf], xtol=1e-12)
assert np.abs(miss(shot)).max() < 1e-11
print(f"switches {', '.join(f'{x:.6f}' for x in switches)}; shooting {', '.join(f'{x:.6f}' for x in shot[:3])}")
print(f"tf {sol.tf:.10f}, shooting {shot[3]:.10f}: differ by {abs(sol.tf - shot[3]):.1e} "
      f"(cost uncertainty {sol.cost_uncertainty:.1e})")
assert abs(sol.tf - shot[3]) <= sol.cost_uncertainty
sol.save(out / "arm-min-time.npz")
plot_solution(sol, out / "arm-min-time.png")
print(f"certified yes: cost {sol.cost:.9g}, tf {sol.tf:.6g}, {sol.t.size} nodes")
