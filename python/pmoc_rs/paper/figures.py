"""Figures and GIFs of the chosen runs."""

from __future__ import annotations

import os
from typing import Any, Dict

from pmoc_rs.paper.config import PaperConfig
from pmoc_rs.paper.ranking import _candidates, _pick
from pmoc_rs.paper.records import _Log, _add_replay, _e, _num


def _heading(rec, sol, where: str, certified: bool) -> str:
    cert = rec.get("certificate") or {}
    tag = "CERTIFIED" if certified else f"UNCERTIFIED (off-grid residual {_e(cert.get('residual_rel'))})"
    params = ", ".join(f"{k} = {v:.3f}" for k, v in sol.params.items())
    return (f"{rec['label']}, {where}\ncost {sol.cost:.4g}, tf {sol.tf:.4g}" + (f", {params}" if params else "")
            + f"\n{tag}")


def _figures(out_dir: str, cfg: PaperConfig, runs, sols, refinement, refined_sols, say: _Log) -> Dict[str, Any]:
    from pmoc_rs.plotting import plot_paper_figure

    best: Dict[str, Any] = {}
    for p in cfg.problems:
        cands = _candidates(p, runs, sols, refinement, refined_sols, cfg.configs)
        chosen, certified = _pick(cands)
        if chosen is None:
            best[p] = {"note": "no solution to show (every run raised)"}
            continue
        rec, sol, where = chosen
        if not (rec.get("certificate") or {}).get("replay"):
            _add_replay(rec, sol, cfg) if "phase" in rec else None
        columns = [(sol, _heading(rec, sol, where, certified))]
        if p == "acrobot" and "ode" in cfg.configs and rec["config"] != "ode":  # the paper's fig. 2: PMOC | ODE-EL
            ode, ode_cert = _pick(_candidates(p, runs, sols, refinement, refined_sols, ("ode",)))
            if ode is not None:
                columns.append((ode[1], _heading(ode[0], ode[1], ode[2], ode_cert)))
        fig = os.path.join(out_dir, f"fig-{p}.png")
        entry = {"config": rec["config"], "label": rec["label"], "from": where, "certified": certified,
                 "converged": bool(rec["success"]),
                 "cost": _num(sol.cost), "tf": _num(sol.tf), "params": _num(dict(sol.params)), "n": sol.n,
                 "residual_rel": _num((rec.get("certificate") or {}).get("residual_rel")),
                 "figure": os.path.basename(fig), "columns": [c[1].split("\n")[0] for c in columns]}
        try:
            plot_paper_figure(columns, fig, title=f"{p} (this library's pinned model; Ipopt, not SNOPT)")
        except Exception as exc:
            entry["figure_error"] = f"{type(exc).__name__}: {exc}"
        npz = os.path.join(out_dir, f"best-{p}.npz")
        sol.save(npz)
        entry["solution"] = os.path.basename(npz)
        if cfg.gif:
            from pmoc_rs.animate import animate_solution

            gif = os.path.join(out_dir, f"anim-{p}.gif")
            try:
                animate_solution(sol, gif, frames=cfg.gif_frames, dpi=cfg.gif_dpi,
                                 title=f"{p}: {rec['label'].split(' (')[0]}, cost {sol.cost:.3g}, "
                                       f"tf {sol.tf:.3g}\n{'certified' if certified else 'UNCERTIFIED'}")
                entry["gif"] = os.path.basename(gif)
                entry["gif_bytes"] = os.path.getsize(gif)
            except Exception as exc:
                entry["gif_error"] = f"{type(exc).__name__}: {exc}"
        best[p] = entry
        say(f"figure     {p}: {rec['label']} ({where}), {'certified' if certified else 'UNCERTIFIED'}")
    return best
