"""The search's defaults and its run sequence: which guess, method and route each run starts from."""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from pmoc_rs.errors import InvalidInput
from pmoc_rs.options import (REPLAY_TOL, RUN_BUDGET, SEARCH_DISCRETIZATION, SEARCH_REFINEMENT)



#: Methods of the default search. Measured on the acrobot (n = 24, 4 segments, refine, 40 s a
#: run, starts paper, linear, random:1..12): ``ode`` certified 12 of 14, ``pmoc`` 4 of 14 and
#: never the cheapest optimum; see docs/search.md.
DEFAULT_METHODS: Tuple[str, ...] = (SEARCH_DISCRETIZATION.method.name,)

#: Routes of the default search of a problem with finite input bounds (``routes=None``):
#: ``limits`` (the bounds removed, then tightened: :mod:`pmoc_rs.homotopy`) crossed with the
#: same starts ``direct``, ``limits`` first. Measured (docs/routes.md, "limits"): on the
#: torque-limited pendulum (|u| <= 2) every direct start from ``linear`` ends
#: ``infeasible_problem_detected`` and the limits route certifies 9.229282 in 10 s; on the
#: cart-pole with |F| <= 10 both certify, limits the cheaper optimum (62.277 against 62.797). The
#: direct runs stay because they are cheaper where they work and reach other optima; problems
#: without input bounds keep ``("direct",)``.
BOUNDED_ROUTES: Tuple[str, ...] = ("limits", "direct")

#: The solve options of every run unless the caller overrides them.
DEFAULT_SOLVE: Dict[str, Any] = {"n": SEARCH_DISCRETIZATION.n, "segments": SEARCH_DISCRETIZATION.segments,
                                 "refine": True, "certify_tol": SEARCH_REFINEMENT.tol,
                                 "max_rounds": SEARCH_REFINEMENT.max_rounds, "max_nodes": SEARCH_REFINEMENT.max_nodes,
                                 "refine_stall": SEARCH_REFINEMENT.stall}

#: Largest restarted-replay deviation of a certified run (:func:`_replay_ok`). The replay
#: integrates the true dynamics under the control, so it amplifies any residual by the motion's
#: sensitivity; restarted from the trajectory every tf/16 it measures what the residual does
#: locally. 1e-5 keeps it a real check (an unresolved optimum replays off by O(1)); pass
#: ``replay_tol=1e-6`` for the stricter reading.
DEFAULT_REPLAY_TOL = REPLAY_TOL

#: Default seconds per run (each run also gets no more than what is left of ``time_budget``).
DEFAULT_RUN_BUDGET = RUN_BUDGET
#: A run that would start with less than this much of the search's time left is skipped.
_MIN_RUN_S = 2.0
#: Leftover time shorter than this is not given to continued runs (one refinement round of a
#: 3-link swing-up at ~600 nodes takes 5-10 s here).
_MIN_CONTINUE_S = 10.0
#: Passes of continued runs over the leftover time (a pass that certifies one ends them).
_MAX_CONTINUE_PASSES = 3
#: Relative improvement of the best certified cost that counts as an improvement (patience).
_IMPROVES = 1e-9
_SCHEMA = 1



# --------------------------------------------------------------------------------------------
# Run specs
# --------------------------------------------------------------------------------------------

def run_specs(starts: int, seed: int = 0, methods: Sequence[str] = DEFAULT_METHODS,
              guesses: Optional[Sequence[str]] = None,
              routes: Sequence[str] = ("direct",), first_guess: str = "paper") -> List[Dict[str, Any]]:
    """The first ``starts`` runs, in order: ``{"index", "guess", "method", "route"}`` each
    (guess-major, then method, then route).

    ``guesses`` default: ``first_guess`` (``paper``; the search passes ``rest`` for a problem
    without a paper guess of its own, whose ``paper`` would repeat ``linear``), ``linear``, then
    ``random:seed+1``, ``random:seed+2``, ...
    """
    if isinstance(starts, bool) or not isinstance(starts, (int, np.integer)) or starts < 1:
        raise InvalidInput(f"starts must be a positive integer, got {starts!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidInput(f"seed must be a non-negative integer, got {seed!r}")
    methods = list(methods)
    if not methods:
        raise InvalidInput("methods must name at least one method")
    from pmoc_rs.homotopy import ROUTES

    routes = list(routes)
    if not routes or any(r not in ROUTES for r in routes):
        raise InvalidInput(f"routes must be among {', '.join(ROUTES)}, got {routes!r}")
    from pmoc_rs.solve import METHODS

    for m in methods:
        if m not in METHODS:
            raise InvalidInput(f"unknown method {m!r}; valid: {', '.join(METHODS)}")
    if guesses is not None:
        from pmoc_rs.problems import parse_guess_spec

        pool = [str(g) for g in guesses]
        for g in pool:
            parse_guess_spec(g)
        if len(pool) * len(methods) * len(routes) < starts:
            raise InvalidInput(f"starts = {starts} is more than the {len(pool)} guesses x {len(methods)} methods "
                               f"x {len(routes)} routes given")
    else:
        per = -(-int(starts) // (len(methods) * len(routes)))
        pool = [first_guess, "linear"] + [f"random:{int(seed) + k}" for k in range(1, max(per - 1, 0) + 1)]
    specs = []
    for g in pool:
        for m in methods:
            for r in routes:
                if len(specs) < starts:
                    specs.append({"index": len(specs), "guess": g, "method": m, "route": r})
    return specs
