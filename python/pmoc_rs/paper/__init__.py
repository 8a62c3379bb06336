"""Reproducing the paper's comparison honestly: every method, certified (``pmoc paper``).

:func:`run_paper` solves the paper's three problems (``acrobot``, ``3crobot``, ``3crobot-l``; this
library's pinned reading of them, ``docs/problems.md``) with every transcription at ``n = 64`` on the
default grid, from the ``paper`` guesses and from seeded random multi-starts, certifies every
solution with :func:`pmoc_rs.verify`, refines until certified within a time budget, and writes

``results.md``
    The tables (the paper's SNOPT numbers beside ours, labelled as such), the refinement, what
    differs from the paper and why that is likely, the budgets and the run times.
``results.json``
    Every run with all its fields and its certificate.
``fig-PROBLEM.png``, ``anim-PROBLEM.gif``, ``best-PROBLEM.npz``
    Per problem: the paper-style figure (control on top, trajectory below) of the best run, an
    animation of it, and its solution file (``pmoc verify`` reads it).

Honesty rules (``docs/theory.md`` §7)
------------------------------
Optimizers exploit discretization error on exactly these problems, so a cost is a result only
together with its certificate. Here a run is a *certified result* when Ipopt converged
(``success``) **and** :func:`~pmoc_rs.verify` passed (relative off-grid dynamics residual
``<= certify_tol`` and boundary errors ``<= 1e-8``). Best and median costs are taken over
certified results only; uncertified costs are shown, marked as such, never ranked with them.
Nothing here is tuned to match the paper: the guesses are the library's ``paper`` and
``random:SEED`` guesses, the problems its presets.

Budgets
-------
Each Ipopt solve gets ``max_iter`` and a wall-time cap (``max_wall_time``; a run that hits it
reports ``maximum_walltime_exceeded``, one that hits ``max_iter`` reports
``maximum_iterations_exceeded``, both with ``success = False``). Multi-starts and refinement each
have a phase budget; runs that do not start because a budget ran out are recorded with status
``"skipped: ..."``. A run that raises records ``"error: ..."`` and the others continue. The
DOP853 replay in the certificate is expensive on wild trajectories, so it is run for the
``paper``-guess runs that converged, the best run of each multi-start set, the refined end points
and the figure runs; elsewhere ``replay_half`` is ``None`` (the certificate does not need it).

The package: :mod:`~pmoc_rs.paper.config` (what runs, budgets), :mod:`~pmoc_rs.paper.records`
(the run record), :mod:`~pmoc_rs.paper.ranking` (which run is shown), :mod:`~pmoc_rs.paper.figures`,
:mod:`~pmoc_rs.paper.report` (``results.md``) and :mod:`~pmoc_rs.paper.run` (:func:`run_paper`).
"""

from pmoc_rs.paper.config import CONFIGS, PAPER_PROBLEMS, PAPER_SNOPT, PaperConfig
from pmoc_rs.paper.report import headline_table, render_markdown
from pmoc_rs.paper.run import run_paper

__all__ = ["run_paper", "PaperConfig", "PAPER_SNOPT", "CONFIGS", "PAPER_PROBLEMS", "headline_table", "render_markdown"]
