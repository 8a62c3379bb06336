"""What the paper harness runs: the problems, the transcriptions compared, the paper's own numbers, and the budgets (:class:`PaperConfig`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Tuple


#: The paper's problems, in its order.
PAPER_PROBLEMS: Tuple[str, ...] = ("acrobot", "3crobot", "3crobot-l")


#: (key, method, metric, label) of every transcription compared; galerkin is our extra row.
CONFIGS: Tuple[Tuple[str, str, str, str], ...] = (
    ("pmoc-gauss", "pmoc", "gauss", "PMOC (metric gauss)"),
    ("pmoc-lobatto", "pmoc", "lobatto", "PMOC (metric lobatto)"),
    ("pmoc-quadrature", "pmoc", "quadrature", "PMOC (metric quadrature)"),
    ("dae", "dae", "gauss", "DAE-EL"),
    ("ode", "ode", "gauss", "ODE-EL"),
    ("galerkin", "galerkin", "gauss", "Galerkin (ours, extra; not in the paper)"),
)


#: What the paper reports (SNOPT, N = 64, "major iterations"; docs/problems.md), by problem and method.
PAPER_SNOPT: Dict[str, Dict[str, str]] = {
    "acrobot": {"pmoc": "218 it., cost 0.63", "dae": "no feasible solution", "ode": "688 it., cost 0.80"},
    "3crobot": {"pmoc": "498 it., cost 0.61", "dae": "singular basis", "ode": "> 1758 it., not converged"},
    "3crobot-l": {"pmoc": "358 it., cost 0.31, (l2, l3) ~ (0.3, 0.7)", "dae": "singular basis",
                  "ode": "> 1758 it., not converged"},
}


@dataclass(frozen=True)
class PaperConfig:
    """What :func:`run_paper` runs, and its budgets (defaults: the full run)."""

    problems: Tuple[str, ...] = PAPER_PROBLEMS
    configs: Tuple[str, ...] = tuple(c[0] for c in CONFIGS)
    n: int = 64
    seeds: Tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 8)
    max_iter: int = 1000
    max_wall_time: float = 45.0
    multistart_max_iter: int = 1000
    multistart_max_wall_time: float = 12.0
    multistart_budget_s: float = 720.0
    refine_ns: Tuple[int, ...] = (96, 128, 192, 256)
    refine_chain_budget_s: float = 60.0
    refine_budget_s: float = 600.0
    certify_tol: float = 1e-6
    n_check: int = 2000
    gif_frames: int = 60
    gif_dpi: int = 80
    gif: bool = True
    name: str = "full"
    #: The certified column: ``pm.search`` per problem over these methods (``search_starts = 0``: none).
    search_methods: Tuple[str, ...] = ("ode", "pmoc")
    search_starts: int = 16
    search_budget_s: float = 900.0
    search_run_budget_s: float = 60.0

    @classmethod
    def quick(cls) -> "PaperConfig":
        """A reduced run for CI: all three problems at ``n = 16``, three methods, one random start,
        short budgets, a tiny GIF."""
        return cls(configs=("pmoc-gauss", "dae", "ode"), n=16, seeds=(1,), max_iter=60, max_wall_time=5.0,
                   multistart_max_iter=60, multistart_max_wall_time=5.0, multistart_budget_s=20.0,
                   refine_ns=(24,), refine_chain_budget_s=3.0, refine_budget_s=7.0, n_check=400,
                   gif_frames=6, gif_dpi=30, name="quick", search_methods=("ode",), search_starts=1,
                   search_budget_s=20.0, search_run_budget_s=8.0)


_CONFIG = {c[0]: c for c in CONFIGS}
