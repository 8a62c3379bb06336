"""The pure ranking: which run per problem and method is shown (certified first, then resolved, then cheapest)."""

from __future__ import annotations

from typing import Sequence

from pmoc_rs.paper.records import _cost, _residual, _resolution


def _candidates(p: str, runs, sols, refinement, refined_sols, keys: Sequence[str]):
    """(record-like dict, Solution, where) for every kept solution of problem ``p``."""
    out = []
    for i, r in enumerate(runs):
        if r["problem"] == p and r["config"] in keys and i in sols:
            out.append((r, sols[i], f"{r['guess']} at n = {r['n']}"))
    for e in refinement:
        sol = refined_sols.get((e["problem"], e["config"]))
        if e["problem"] == p and e["config"] in keys and sol is not None and e.get("final"):
            fin, cert = e["final"], e.get("certificate") or {}
            rec = {"config": e["config"], "label": e["label"], "success": fin["success"], "cost": fin["cost"],
                   "certificate": cert, "certified_result": bool(fin["success"] and cert.get("certified")),
                   "n": fin["n"]}
            out.append((rec, sol, f"refined from {e['start']['guess']} to {_resolution(fin)}"))
    return out


def _pick(cands):
    """Best certified result by cost; else the converged run with the smallest residual."""
    cert = [c for c in cands if c[0]["certified_result"]]
    if cert:
        return min(cert, key=lambda c: _cost(c[0])), True
    conv = [c for c in cands if c[0]["success"]] or cands
    if not conv:
        return None, False
    return min(conv, key=lambda c: (_residual(c[0]), _cost(c[0]))), False
