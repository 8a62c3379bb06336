"""Animated GIFs of a solution: the chain's links drawn moving through the swing-up.

Matplotlib is imported inside the functions only (as in :mod:`pmoc_rs.plotting`); the figure is a
``matplotlib.figure.Figure`` on the Agg canvas (no pyplot state, no GUI) and the frames are written
by ``matplotlib.animation.PillowWriter`` (Pillow comes with matplotlib).

Notes
-----
Joint positions follow the chain conventions of ``docs/problems.md``: a revolute joint ``k`` adds
``q_k`` to the absolute angle ``phi`` (measured from the downward vertical), and link ``k`` runs
from its joint to ``joint + l_k (sin phi, -cos phi)``; a prismatic joint (the carriage of
``cart-double-pendulum``) slides its joint along ``+x`` by ``q_k`` and leaves ``phi`` unchanged.
Frames sample the polynomial trajectory :meth:`Solution.q_at` at equally spaced times in
``[0, tf]``, so a GIF shows the motion between the nodes as the solution defines it.
"""

from __future__ import annotations

import os
from typing import Optional, Union

import numpy as np
from pmoc_rs.errors import InvalidInput

__all__ = ["joint_positions", "animate_solution"]


def joint_positions(chain, q: np.ndarray) -> np.ndarray:
    """Positions of the base, every joint and the tip: shape ``(m, d + 1, 2)`` for ``q`` of shape ``(m, d)``.

    Row ``k`` of each frame is the start of link ``k`` (row 0 the pivot at the origin, which a
    prismatic base joint moves); row ``d`` is the end of the last link. The chain's own
    kinematics (Rust ``Chain::joint_positions``, the convention of ``docs/problems.md``: a
    prismatic joint slides along ``(cos phi, sin phi)`` of the links before it).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    m, d = q.shape
    if d != chain.n_links:
        raise InvalidInput(f"q has {d} coordinates, the chain has {chain.n_links} links")
    return np.asarray(chain._core.joint_positions(np.ascontiguousarray(q.reshape(-1))), dtype=float).reshape(m, d + 1, 2)


def animate_solution(sol, path: Union[str, "os.PathLike[str]"], *, frames: int = 60, fps: int = 15,
                     dpi: int = 80, size: float = 4.0, title: Optional[str] = None) -> str:
    """Write a GIF of ``sol``'s motion to ``path`` and return the path.

    Parameters
    ----------
    sol : Solution
    path : str or path
        The ``.gif`` to write.
    frames : int
        Number of frames, at equally spaced times from 0 to ``tf`` (both included).
    fps : int
        Frames per second of the GIF (the animation's time is not real time).
    dpi, size : int, float
        Resolution and side length in inches (``size * dpi`` pixels square).
    title : str, optional
        Figure title (default: problem, method, ``n``, cost, ``tf``).
    """
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    frames = int(frames)
    if frames < 2:
        raise InvalidInput(f"frames must be >= 2, got {frames}")
    times = np.linspace(0.0, sol.tf, frames)
    pts = joint_positions(sol.chain, sol.q_at(times))
    dense = joint_positions(sol.chain, sol.q_at(np.linspace(0.0, sol.tf, 10 * frames)))
    reach = float(np.max(np.abs(dense))) * 1.08 + 1e-9

    fig = Figure(figsize=(size, size), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.plot(dense[:, -1, 0], dense[:, -1, 1], color="0.85", lw=0.8, zorder=0)
    (links,) = ax.plot([], [], "-o", color="tab:blue", lw=3, ms=5, mfc="k", mec="k")
    (trace,) = ax.plot([], [], color="tab:orange", lw=1)
    clock = ax.text(0.03, 0.95, "", transform=ax.transAxes, va="top", fontsize="small")
    ax.set_title(title if title is not None else
                 f"{sol.name}: {sol.method}, n = {sol.n}\ncost {sol.cost:.4g}, tf {sol.tf:.4g}",
                 fontsize="small")

    def draw(i: int):
        links.set_data(pts[i, :, 0], pts[i, :, 1])
        trace.set_data(pts[: i + 1, -1, 0], pts[: i + 1, -1, 1])
        clock.set_text(f"t = {times[i]:.2f}")
        return links, trace, clock

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    out = os.fspath(path)
    anim.save(out, writer=PillowWriter(fps=int(fps)), dpi=int(dpi))
    return out
