"""One run, executed on a worker: solve, refine, certify one start; a record that says how it ended."""

from __future__ import annotations

import dataclasses
import math
import os
import socket
import time
from typing import Any, Dict, Optional, Tuple


from pmoc_rs._ipopt import INTERRUPTED, job
from pmoc_rs.problem import Problem
from pmoc_rs.records import Run, json_safe
from pmoc_rs.options import SEARCH_DISCRETIZATION, SEARCH_REFINEMENT, Clock
from pmoc_rs.solution import Solution, load

from pmoc_rs.search.specs import _MIN_RUN_S

# --------------------------------------------------------------------------------------------
# One run (executed on a worker)
# --------------------------------------------------------------------------------------------

def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError, AttributeError):
        return f"{socket.gethostname()}:{os.getpid()}"


def _blank_record(spec: Dict[str, Any], **fields: Any) -> Run:
    """A run's record before (or without) a result: the spec, every field empty, then ``fields``."""
    return Run.from_dict({**spec, **fields})


def run_start(problem: Problem, spec: Dict[str, Any], options: Dict[str, Any], clock: Clock,
              run_budget: float, replay_tol: float,
              warm: Optional[bytes] = None) -> Tuple[Run, Optional[bytes]]:
    """Solve, refine and certify one start; never raises (a failure is a record that says why).

    ``clock`` is the search's started budget; the run gets ``min(run_budget, what it has left)``
    seconds. Returns the record and the solution's ``.npz``.
    ``warm``: the ``.npz`` of where an earlier attempt of this run stopped; the run then
    continues from it, on its own mesh, directly on the problem (the search's leftover time).
    """
    from pmoc_rs.api import solve

    t0 = time.perf_counter()
    rec = _blank_record(spec, worker=_worker_name())
    left = clock.left()
    if left < _MIN_RUN_S:
        rec = rec.with_(status="skipped", reason=f"time budget: {max(left, 0):.1f} s left at start")
        return rec, None
    opts = dict(options)
    opts["time_budget"] = float(min(run_budget, left))
    if warm is not None:
        spec = dict(spec, route="direct", guess=load(warm))
        opts.update(n=spec["guess"].n, segments=spec["guess"].fractions)
    certify_tol = float(opts.get("certify_tol", 1e-6))
    blob = None
    try:
        run_end = time.perf_counter() + opts["time_budget"]
        with job():
            if spec.get("route", "direct") == "direct":
                sol = solve(problem, method=spec["method"], guess=spec["guess"], **opts)
            else:
                sol = _via_route(problem, spec, opts)
            cert = _certify(sol, certify_tol, replay_tol)
            replay_ok = _replay_ok(cert)
            # Resolved by the residual but the replay drifts (the replay integrates the error over
            # [0, tf/2]): refine on, warm-started on the same mesh, with a tighter residual target.
            tighter = certify_tol
            while (opts.get("refine") and sol.success and _resolved(cert) and not replay_ok
                   and tighter > certify_tol * 0.5 and run_end - time.perf_counter() > _MIN_RUN_S):
                tighter *= 0.1
                more = dict(opts, certify_tol=tighter, time_budget=run_end - time.perf_counter(), n=sol.n,
                            segments=sol.fractions)
                nxt = solve(problem, method=spec["method"], guess=sol, **more)
                if not nxt.success or nxt.status == INTERRUPTED:
                    break
                nxt = dataclasses.replace(nxt, refinement=list(sol.refinement or []) + list(nxt.refinement or []),
                                          guess=sol.guess)
                sol = nxt
                cert = _certify(sol, certify_tol, replay_tol)
                replay_ok = _replay_ok(cert)
        rounds = sol.refinement or []
        certified = bool(sol.success and cert.certified and replay_ok)
        if not replay_ok:
            cert.reasons[:] = [r for r in cert.reasons if not r.startswith(_RESTART_REASON)]
        reason = "; ".join(cert.reasons)
        if not sol.success:
            reason = f"Ipopt: {sol.status}" + (f"; {reason}" if reason else "")
        if cert.replay and cert.replay_status != "not run" and not replay_ok:
            reason += ("; " if reason else "") + f"restarted replay {cert.replay_restarted:.2e} > {replay_tol:.0e}"
        if rounds and rounds[-1].stop is not None and not certified:
            reason += ("; " if reason else "") + rounds[-1].stop
        rec = rec.with_(status=sol.status, success=bool(sol.success), certified=certified,
                   cost=float(sol.cost), tf=float(sol.tf), lengths=tuple(float(x) for x in sol.chain.lengths),
                   params=dict(sol.params), residual=float(cert.residual_rel), replay=float(cert.replay_half),
                   replay_restarted=float(cert.replay_restarted),
                   n_nodes=int(sol.t.size),
                   segments=1 if sol.segment_bounds is None else int(sol.segment_bounds.size - 1),
                   iterations=sol.total_iterations,
                   reason=reason)
        blob = sol.to_bytes()
    except _RouteStopped as exc:
        rec = rec.with_(status=INTERRUPTED if exc.stop == "interrupted" else "route stopped", reason=str(exc))
    except ValueError as exc:  # bad options: the same for every run; reported, not raised
        rec = rec.with_(status="bad input", reason=" ".join(str(exc).split()))
    except Exception as exc:  # noqa: BLE001 - a run never takes the search down
        rec = rec.with_(status="error", reason=f"{type(exc).__name__}: {' '.join(str(exc).split())}")
    rec = rec.with_(time_s=time.perf_counter() - t0)
    return _json_record(rec), blob


def _via_route(problem: Problem, spec: Dict[str, Any], opts: Dict[str, Any]) -> Solution:
    """One run along a homotopy route (:mod:`pmoc_rs.homotopy`) within the run's budget; the
    route's last certified step on the true problem, or its last step when it did not get there
    (which then fails the certificate and says so)."""
    from pmoc_rs.homotopy import route

    kw = {k: v for k, v in opts.items() if k not in ("refine", "certify_tol", "time_budget", "n", "segments")}
    res = route(problem, spec["route"], method=spec["method"], guess=spec["guess"],
                n=opts.get("n", SEARCH_DISCRETIZATION.n), segments=opts.get("segments", SEARCH_DISCRETIZATION.segments),
                certify_tol=opts.get("certify_tol", SEARCH_REFINEMENT.tol),
                time_budget=opts["time_budget"], step_budget=opts["time_budget"], **kw)
    if res.solution is None:
        raise _RouteStopped(res.stop, f"route {spec['route']!r} did not reach the problem: {res.stop} "
                                      f"({len(res.path)} steps)")
    return res.solution


class _RouteStopped(Exception):
    """A route that ended (out of budget, stuck, interrupted) before the true problem: the run's
    outcome, not an error."""

    def __init__(self, stop: str, message: str) -> None:
        super().__init__(message)
        self.stop = stop


#: How the certificate words a failed restarted replay.
_RESTART_REASON = "restarted replay"


def _resolved(cert: Any) -> bool:
    """The certificate passed but for the restarted replay (residual, boundary, bounds)."""
    return all(r.startswith(_RESTART_REASON) for r in cert.reasons)


def _replay_ok(cert: Any) -> bool:
    """The replay condition of a certified run: the replay restarted from the trajectory on every
    interval of at most tf/16 (``Certificate.replay_restarted``) within ``tol``. The whole-horizon
    replay is reported, not required: near an unstable equilibrium it grows like ``e^(lambda t)``
    whatever the residual (measured: the torque-limited pendulum's certified 28 s pumping motion,
    residual 5e-7, replays 7.3e-3 off on [0, tf/2] and 12.6 on [0, tf], restarted 8.8e-8; the
    acrobot's 2.118611 optimum: 1.4e-6 on [0, tf/2], restarted 2.3e-8)."""
    return bool(math.isfinite(cert.replay_restarted)
                and not any(r.startswith(_RESTART_REASON) for r in cert.reasons))


def _certify(sol: Solution, tol: float, replay_tol: float) -> Any:
    """The certificate, with the replay only where the residual passed: replaying an unresolved
    trajectory of a 3-link chain can take DOP853 minutes and tells nothing new (its replay is
    then reported as not run, ``nan``)."""
    from pmoc_rs.verify import certificate_of, verify

    cert = certificate_of(sol, tol)
    if sol.success and cert.certified:
        cert = verify(sol, tol=tol, replay=True, replay_tol=replay_tol)
    return cert


def _json_record(rec: Run) -> Run:
    """``rec`` with its non-finite numbers as None (what JSON, the store and ``--json`` carry)."""
    return Run.from_dict(json_safe(rec))
