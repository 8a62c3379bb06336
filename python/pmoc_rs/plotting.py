"""Figures of solutions. The only module that imports matplotlib, and only inside functions.

Figures are built with ``matplotlib.figure.Figure`` directly (no pyplot state, no GUI backend);
saving uses the Agg canvas. Nothing here calls ``plt.show()``.
"""

from __future__ import annotations

import os
from typing import Optional, Union

import numpy as np
from pmoc_rs.errors import InvalidInput

__all__ = ["plot_solution", "plot_paper_figure", "plot_tracking", "plot_sweep"]

_DENSE = 400


def plot_solution(sol, path: Optional[Union[str, "os.PathLike[str]"]] = None):
    """Plot a :class:`~pmoc_rs.Solution`: the control on top, the joint trajectories below.

    The top axes show the generalized force of each actuated joint (as the paper's figures show
    ``tau``), the bottom axes every coordinate ``q_k``; curves are the solution's polynomial
    interpolants on a dense time grid, markers the node values. The title names the problem,
    method, ``n``, cost and ``tf``.

    Parameters
    ----------
    sol : Solution
    path : str or path, optional
        If given, the figure is also written there (format from the suffix, e.g. ``.png``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax_u, ax_q = fig.subplots(2, 1, sharex=True)
    td = np.linspace(0.0, sol.tf, _DENSE)
    ud, qd = sol.u_at(td), sol.q_at(td)
    actuated = np.asarray(sol.chain.actuated, dtype=bool)
    types = sol.chain.joint_types
    types = types if isinstance(types, str) else "".join(types)
    for k in np.flatnonzero(actuated):
        (line,) = ax_u.plot(td, ud[:, k], label=f"u{k + 1}")
        ax_u.plot(sol.t, sol.u[:, k], ".", color=line.get_color(), ms=4)
    ax_u.set_ylabel("generalized force")
    if actuated.any():
        ax_u.legend(loc="best", fontsize="small")
    for k in range(sol.q.shape[1]):
        name = ("x" if types[k].upper() == "P" else "theta") + str(k + 1)
        (line,) = ax_q.plot(td, qd[:, k], label=name)
        ax_q.plot(sol.t, sol.q[:, k], ".", color=line.get_color(), ms=4)
    if sol.segment_bounds is not None:
        for b in sol.segment_bounds[1:-1]:
            for ax in (ax_u, ax_q):
                ax.axvline(b, color="0.8", lw=0.8, zorder=0)
    ax_q.set_xlabel("t")
    ax_q.set_ylabel("q")
    ax_q.legend(loc="best", fontsize="small")
    for ax in (ax_u, ax_q):
        ax.grid(True, alpha=0.3)
    k = 1 if sol.segment_bounds is None else sol.segment_bounds.size - 1
    res = f"{k} x {sol.n} nodes" if k > 1 else f"n = {sol.n}"
    cert = {None: "", True: ", certified", False: ", NOT certified"}[sol.certified]
    fig.suptitle(f"{sol.name}: {sol.method}, {res}, cost = {sol.cost:.4g}, tf = {sol.tf:.4g}{cert}"
                 + ("" if sol.success else f" [{sol.status}]"))
    if path is not None:
        fig.savefig(os.fspath(path), dpi=120)
    return fig


def plot_paper_figure(columns, path: Optional[Union[str, "os.PathLike[str]"]] = None, *,
                      title: Optional[str] = None):
    """A figure in the layout of the paper's figures 2 and 4: one column per solution, the optimal
    control on top and the trajectory found by the optimizer below.

    Parameters
    ----------
    columns : sequence of (Solution, str)
        The solutions and their column headings (e.g. method, cost and whether it is certified).
    path : str or path, optional
        If given, the figure is also written there.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    columns = list(columns)
    if not columns:
        raise InvalidInput("plot_paper_figure needs at least one (solution, heading) column")
    fig = Figure(figsize=(4.6 * len(columns) + 0.6, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.asarray(fig.subplots(2, len(columns), squeeze=False))
    for c, (sol, heading) in enumerate(columns):
        ax_u, ax_q = axes[0, c], axes[1, c]
        td = np.linspace(0.0, sol.tf, _DENSE)
        ud, qd = sol.u_at(td), sol.q_at(td)
        for k in np.flatnonzero(np.asarray(sol.chain.actuated, dtype=bool)):
            ax_u.plot(td, ud[:, k], label=f"tau (joint {k + 1})")
        ax_u.set_title(heading, fontsize="small")
        ax_u.set_ylabel("control tau")
        ax_u.legend(loc="best", fontsize="x-small")
        for k in range(sol.q.shape[1]):
            ax_q.plot(td, qd[:, k], label=f"theta{k + 1}")
        ax_q.set_xlabel("t")
        ax_q.set_ylabel("joint angles (rad)")
        ax_q.legend(loc="best", fontsize="x-small")
        for ax in (ax_u, ax_q):
            ax.grid(True, alpha=0.3)
            ax.set_xlim(0.0, sol.tf)
    if title:
        fig.suptitle(title, fontsize="medium")
    if path is not None:
        fig.savefig(os.fspath(path), dpi=110)
    return fig


def plot_tracking(traj, path: Optional[Union[str, "os.PathLike[str]"]] = None, *, shots=None, ends=None,
                  ends_nominal=None, title: Optional[str] = None):
    """A simulated motion (:class:`pmoc_rs.tracking.Trajectory`): the tracking error ``x - x*`` of
    every coordinate and velocity (log scale), the applied forces beside the nominal ones, and the
    chain drawn at the times ``shots`` (link end points ``ends`` (k, n, 2) of the plant in colour,
    ``ends_nominal`` of the nominal in grey; :meth:`Trajectory.plot` computes them).

    Returns the ``matplotlib.figure.Figure``; written to ``path`` when given.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 6.5), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.6, 1.0))
    ax_e = fig.add_subplot(grid[0, 0])
    ax_u = fig.add_subplot(grid[1, 0], sharex=ax_e)
    ax_c = fig.add_subplot(grid[:, 1])
    n = traj.n_links
    err = np.abs(traj.tracking_error())
    for k in range(n):
        ax_e.semilogy(traj.t, np.maximum(err[:, k], 1e-10), label=f"|q{k + 1} - q*|")
    ax_e.semilogy(traj.t, np.maximum(np.max(err[:, n:], axis=1), 1e-10), "k:", label="max |v - v*|")
    ax_e.set_ylabel("tracking error")
    ax_e.legend(loc="best", fontsize="small")
    act = np.flatnonzero(np.asarray(traj.chain.actuated, bool))
    ctl = traj.controller
    for k in act:
        (line,) = ax_u.plot(traj.t, traj.u[:, k], label=f"u{k + 1} applied")
        if ctl is not None:
            nominal = np.array([ctl.u_nominal(float(t))[k] for t in traj.t])
            ax_u.plot(traj.t, nominal, "--", color=line.get_color(), lw=0.9, label=f"u{k + 1} nominal")
    if ctl is not None:
        for ax in (ax_e, ax_u):
            ax.axvline(ctl.tf, color="0.6", lw=0.8, zorder=0)
    ax_u.set_xlabel("t")
    ax_u.set_ylabel("generalized force")
    ax_u.legend(loc="best", fontsize="small")
    for ax in (ax_e, ax_u):
        ax.grid(True, alpha=0.3)
    shots = np.asarray(shots if shots is not None else [], dtype=float)
    for j in range(shots.size if ends is not None else 0):
        pts = np.vstack([[0.0, 0.0], ends[j]])
        if ends_nominal is not None:
            pn = np.vstack([[0.0, 0.0], ends_nominal[j]])
            ax_c.plot(pn[:, 0], pn[:, 1], "-", color="0.8", lw=3, zorder=1)
        ax_c.plot(pts[:, 0], pts[:, 1], "o-", color=(0.1, 0.3, 0.8, 0.25 + 0.75 * j / max(shots.size - 1, 1)),
                  ms=3, lw=1.5, zorder=2, label=f"t = {shots[j]:.3g}" if j in (0, shots.size - 1) else None)
    ax_c.set_aspect("equal")
    ax_c.grid(True, alpha=0.3)
    ax_c.legend(loc="best", fontsize="small")
    ax_c.set_title("chain (grey: nominal)", fontsize="small")
    eq, ev = traj.final_error
    mode = "closed loop" if ctl is not None else "open loop"
    fig.suptitle(title or f"{mode}: final |q - q*| = {eq:.3g}, |v - v*| = {ev:.3g} at t = {traj.tf:.4g}"
                 + ("" if traj.success else f" [{traj.status}]"))
    if path is not None:
        fig.savefig(os.fspath(path), dpi=120)
    return fig


def plot_sweep(result, path: Optional[Union[str, "os.PathLike[str]"]] = None, *, title: Optional[str] = None):
    """A robustness sweep (:class:`pmoc_rs.tracking.SweepResult`): each sample's final coordinate error
    against its initial offset (left) and against the spread of its mass factors (right), with the tolerance drawn
    (the "funnel"); samples outside it are crosses, runs that were lost sit at 1e3.

    Returns the ``matplotlib.figure.Figure``; written to ``path`` when given.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 4.4), layout="constrained")
    FigureCanvasAgg(fig)
    ax_q, ax_m = fig.subplots(1, 2, sharey=True)
    size = np.array([s.size for s in result.samples])
    err = np.array([s.error_q if np.isfinite(s.error_q) else np.nan for s in result.samples])
    # A common factor on every mass is nearly harmless (it scales M and gravity alike); what moves the
    # passive dynamics is the spread of the factors.
    ratio = np.array([max(s.mass_scale) / min(s.mass_scale) - 1.0 for s in result.samples])
    ok = np.array([s.ok for s in result.samples])
    shown = np.where(np.isfinite(err), np.maximum(err, 1e-16), 1e3)
    for ax, x, label in ((ax_q, size, "initial offset max |dq0| (rad)"),
                         (ax_m, ratio, "mass-ratio error max(s) / min(s) - 1")):
        ax.scatter(x[ok], shown[ok], marker="o", color="tab:blue", label="within tolerance")
        if np.any(~ok):
            ax.scatter(x[~ok], shown[~ok], marker="x", color="tab:red", label="outside (lost runs at 1e3)")
        ax.axhline(result.tol_q, color="k", lw=0.8, ls="--", label=f"tolerance {result.tol_q:g} rad")
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.grid(True, alpha=0.3)
    ax_q.set_ylabel(f"final max |q - q*| at t = {result.t_end:.4g}")
    ax_q.legend(loc="best", fontsize="small")
    fig.suptitle(title or f"{len(result.samples)} samples, {100 * result.fraction:.0f} % within tolerance"
                 + (" (open loop)" if result.open_loop else ""))
    if path is not None:
        fig.savefig(os.fspath(path), dpi=120)
    return fig


def plot_search(result, path: Optional[Union[str, "os.PathLike[str]"]] = None):
    """Plot a :class:`~pmoc_rs.search.SearchResult`: cost against ``tf`` of every run (certified
    filled, others hollow, the best starred), beside the best run's trajectory and control.
    Returns the ``matplotlib.figure.Figure``; written to ``path`` when given."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax_best = fig.subplots(1, 2)
    done = [r for r in result.runs if r.cost is not None and r.tf is not None]
    cert = [r for r in done if r.certified]
    unc = [r for r in done if not r.certified]
    if unc:
        ax.scatter([r.tf for r in unc], [max(r.cost, 1e-12) for r in unc], facecolors="none",
                   edgecolors="tab:gray", label=f"not certified ({len(unc)})")
    if cert:
        ax.scatter([r.tf for r in cert], [max(r.cost, 1e-12) for r in cert], color="tab:blue",
                   label=f"certified ({len(cert)})")
    best = result.best
    if best is not None:
        ax.scatter([best.tf], [best.cost], marker="*", s=220, color="tab:red", zorder=5,
                   label=f"best {best.cost:.6g}")
    if done:
        ax.set_yscale("log")
        tfs = [r.tf for r in done]
        lo, hi = min(tfs), max(tfs)
        if hi - lo <= 1e-6 * max(abs(hi), 1.0):  # one tf up to round-off (a bound): no offset axis
            ax.set_xlim(lo - 0.05 * max(abs(lo), 1.0), hi + 0.05 * max(abs(hi), 1.0))
        ax.ticklabel_format(axis="x", useOffset=False)
    ax.set_xlabel("tf")
    ax.set_ylabel("cost")
    ax.set_title(f"{result.problem}: {len(result.runs)} runs, {len(cert)} certified")
    ax.legend(fontsize=8)
    if best is not None:
        t = np.linspace(0.0, best.tf, 600)
        q, u = best.q_at(t), best.u_at(t)
        for k in range(q.shape[1]):
            ax_best.plot(t, q[:, k], label=f"q{k + 1}")
        for k in np.flatnonzero(np.asarray(best.chain.actuated, bool)):
            ax_best.plot(t, u[:, k], "--", label=f"u{k + 1}")
        ax_best.set_xlabel("t")
        ax_best.set_title(f"best certified (run {result.best_index}): {best.method}, cost {best.cost:.6g}")
        ax_best.legend(fontsize=8)
    else:
        ax_best.text(0.5, 0.5, "no certified run", ha="center", va="center", transform=ax_best.transAxes)
        ax_best.set_axis_off()
    if path is not None:
        fig.savefig(os.fspath(path), dpi=110)
    return fig
