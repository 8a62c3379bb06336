"""pmoc_rs: polynomial mechanics and optimal control, with a Rust core.

A pseudo-spectral discretization of the Lagrange–d'Alembert principle for trajectory
optimization of mechanical systems, solved with Ipopt. See the README and ``docs/``.
"""

from pmoc_rs import _core

__version__ = _core.__version__
from pmoc_rs.errors import ConvergenceError, InvalidInput, PmocError, SingularMatrixError  # noqa: E402

from pmoc_rs.chain import Chain  # noqa: E402  (mechanics)
from pmoc_rs import quadrature  # noqa: E402  (spectral kernel)
from pmoc_rs.grid import Grid  # noqa: E402  (spectral kernel)

from pmoc_rs import problems  # noqa: E402  (presets and guesses)
from pmoc_rs.solution import Solution, load  # noqa: E402  (results and files)

__all__ = ["Chain", "PmocError", "InvalidInput", "ConvergenceError", "SingularMatrixError", "__version__"]
__all__ += ["quadrature", "Grid"]
__all__ += ["problems", "Solution", "load"]

from pmoc_rs.problem import Guess, PathConstraint, Problem, keep_out, tip_bound  # noqa: E402  (what to solve)
from pmoc_rs.api import solve  # noqa: E402  (how: one solve, or refined until certified)

__all__ += ["Guess", "Problem", "PathConstraint", "tip_bound", "keep_out", "solve"]

from pmoc_rs.verify import Certificate, simulate_step, verify  # noqa: E402  (certificates)

__all__ += ["verify", "Certificate", "simulate_step"]

__all__ += ["run_paper"]  # the paper's comparison (`pmoc paper`), imported on first use: __getattr__

from pmoc_rs.search import SearchResult, search  # noqa: E402  (many starts, certified)

__all__ += ["search", "SearchResult"]

from pmoc_rs.homotopy import RouteResult, route  # noqa: E402  (homotopy routes to certified optima)

__all__ += ["route", "RouteResult"]

from pmoc_rs.tracking import Controller, Trajectory, robustness, simulate, stabilize  # noqa: E402  (optimum to robot)

__all__ += ["stabilize", "simulate", "robustness", "Controller", "Trajectory"]


def __getattr__(name: str):
    """``pm.run_paper`` loads the paper harness (figures, GIFs, reports) only when asked for."""
    if name == "run_paper":
        from pmoc_rs.paper import run_paper

        return run_paper
    raise AttributeError(f"module 'pmoc_rs' has no attribute {name!r}")
