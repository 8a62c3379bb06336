"""Figures of solutions. The only module that imports matplotlib, and only inside functions.

Figures are built with ``matplotlib.figure.Figure`` directly (no pyplot state, no GUI backend);
saving uses the Agg canvas. Nothing here calls ``plt.show()``.
"""

from __future__ import annotations

import os
from typing import Optional, Union

import numpy as np

__all__ = ["plot_solution", "plot_paper_figure"]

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
    fig.suptitle(f"{sol.problem}: {sol.method}, {res}, cost = {sol.cost:.4g}, tf = {sol.tf:.4g}{cert}"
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
        raise ValueError("plot_paper_figure needs at least one (solution, heading) column")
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
