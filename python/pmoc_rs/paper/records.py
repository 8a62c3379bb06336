"""The run record (one dict per solve: what was run, how it ended, its certificate) and the formatting helpers shared by the harness."""

from __future__ import annotations

import math
import time
from typing import Any, Dict, Optional, TextIO, TypedDict

from pmoc_rs.records import json_safe

from pmoc_rs.paper.config import PaperConfig, _CONFIG
from pmoc_rs.methods import as_method


_num = json_safe  # JSON-able copy: numpy scalars to Python, non-finite floats to None


def _g(x: Optional[float], fmt: str = ".4g") -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _e(x: Optional[float]) -> str:
    return _g(x, ".1e")


def _clock(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    return f"{m}m{s:02d}s"


class _Log:
    def __init__(self, stream: Optional[TextIO]) -> None:
        self.stream, self.t0 = stream, time.perf_counter()

    def __call__(self, msg: str) -> None:
        if self.stream is not None:
            self.stream.write(f"[{_clock(time.perf_counter() - self.t0)}] {msg}\n")
            self.stream.flush()


def _certify(sol, cfg: PaperConfig, replay: bool) -> Dict[str, Any]:
    from pmoc_rs.verify import verify

    cert = verify(sol, n_check=cfg.n_check, tol=cfg.certify_tol, replay=replay)
    return _num(cert.to_dict())


class RunRecord(TypedDict, total=False):
    """One solve of the harness, as written to ``results.json`` (``runs``): what ran (problem,
    transcription ``config``/``method``/``metric``, ``guess``, ``n``, ``phase``: paper, multistart
    or refine), how Ipopt ended, and the certificate (:func:`pmoc_rs.verify` as a dict);
    ``certified_result`` = converged and certified. Later phases add ``replay_*`` and ``rounds``."""

    problem: str
    config: str
    label: str
    method: str
    metric: str
    guess: str
    n: int
    phase: str
    status: str
    success: bool
    iterations: Optional[int]
    cost: Optional[float]
    tf: Optional[float]
    params: Dict[str, Any]
    wall_s: Optional[float]
    certificate: Optional[Dict[str, Any]]
    certified: bool
    certified_result: bool
    error: Optional[str]


def _record(problem: str, key: str, guess: str, n: int, phase: str) -> RunRecord:
    _, method, metric, label = _CONFIG[key]
    return {"problem": problem, "config": key, "label": label, "method": method,
            "metric": as_method(method, metric).metric, "guess": guess, "n": n, "phase": phase,
            "status": "not run", "success": False, "iterations": None, "cost": None, "tf": None,
            "params": {}, "wall_s": None, "certificate": None, "certified": False,
            "certified_result": False, "error": None}


def _fill(rec: RunRecord, sol, cert: Optional[Dict[str, Any]]) -> None:
    rec.update(status=sol.status, success=bool(sol.success), iterations=int(sol.iterations),
               cost=_num(sol.cost), tf=_num(sol.tf), params=_num(dict(sol.params)))
    if cert is not None:
        rec["certificate"] = cert
        rec["certified"] = bool(cert["certified"])
        rec["certified_result"] = bool(sol.success and cert["certified"])


def _add_replay(rec: Dict[str, Any], sol, cfg: PaperConfig) -> None:
    """Recompute the certificate with the DOP853 replay (adds ``replay_half`` etc.)."""
    if sol is None or (rec["certificate"] or {}).get("replay"):
        return
    t0 = time.perf_counter()
    try:
        cert = _certify(sol, cfg, replay=True)
    except Exception as exc:
        rec["replay_error"] = f"{type(exc).__name__}: {exc}"
        return
    rec["certificate"] = cert
    rec["certified"] = bool(cert["certified"])
    rec["certified_result"] = bool(rec["success"] and cert["certified"])
    rec["replay_s"] = time.perf_counter() - t0


def _resolution(d: Dict[str, Any]) -> str:
    """``"n = 64"`` or ``"4 x 64 = 256 nodes"`` for a round or final record."""
    k = int(d.get("segments") or 1)
    return f"n = {d.get('n')}" if k == 1 else f"{k} x {d.get('n')} = {d.get('n_nodes')} nodes"


def _residual(rec: Dict[str, Any]) -> float:
    r = (rec.get("certificate") or {}).get("residual_rel")
    return math.inf if r is None else float(r)


def _cost(rec: Dict[str, Any]) -> float:
    return math.inf if rec.get("cost") is None else float(rec["cost"])
