"""The report: tables and prose of ``results.md`` from the results dictionary alone."""

from __future__ import annotations

import statistics
from typing import Any, Dict, List, Optional

from pmoc_rs.paper.config import PAPER_SNOPT, _CONFIG
from pmoc_rs.paper.records import _clock, _cost, _e, _g, _residual, _resolution


def _paper_cell(problem: str, method: str) -> str:
    if method == "galerkin":
        return "— (not in the paper)"
    return PAPER_SNOPT.get(problem, {}).get(method, "—")


def _status_cell(r: Dict[str, Any]) -> str:
    s = r["status"]
    return s if r["success"] or s.startswith(("error", "skipped")) else f"{s} (not converged)"


def _lengths(params: Dict[str, Any]) -> str:
    if not params:
        return "—"
    return "(" + ", ".join(_g(v, ".3f") for v in params.values()) + ")"


def _yes(r: Dict[str, Any]) -> str:
    if r.get("certificate") is None:
        return "—"
    if r["certified_result"]:
        return "**yes**"
    if r["certified"]:
        return "no (certificate passes, Ipopt did not converge)"
    return "no"


def _table_paper(result: Dict[str, Any], p: str) -> List[str]:
    rows = [r for r in result["runs"] if r["problem"] == p and r["phase"] == "paper"]
    design = p == "3crobot-l"
    head = ["method", "status", "Ipopt it.", "cost", "tf"] + (["(l2, l3)"] if design else []) + \
        ["wall s", "off-grid residual (rel)", "replay dev. [0, tf/2]", "boundary err.", "certified",
         "paper (SNOPT, N = 64)"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        c = r["certificate"] or {}
        rep = _e(c.get("replay_half")) if c.get("replay") else "not run"
        cells = [r["label"], _status_cell(r), _g(r["iterations"], "d") if r["iterations"] is not None else "—",
                 _g(r["cost"]), _g(r["tf"])] + ([_lengths(r["params"])] if design else []) + \
            [_g(r["wall_s"], ".1f"), _e(c.get("residual_rel")), rep, _e(c.get("boundary_error")), _yes(r),
             _paper_cell(p, r["method"])]
        out.append("| " + " | ".join(cells) + " |")
    return out


def _median(xs: List[float]) -> Optional[float]:
    return statistics.median(xs) if xs else None


def _table_multistart(result: Dict[str, Any], p: str) -> List[str]:
    design = p == "3crobot-l"
    head = ["method", "runs", "converged", "certified", "best certified cost (seed, tf" +
            (", lengths" if design else "") + ")", "median certified cost",
            "best uncertified cost (seed, residual)", "median uncertified cost", "median wall s"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    keys = [k for k in result["meta"]["config"]["configs"]]
    for key in keys:
        rows = [r for r in result["runs"] if r["problem"] == p and r["config"] == key and r["phase"] == "multistart"]
        if not rows:
            continue
        ran = [r for r in rows if not r["status"].startswith("skipped")]
        conv = [r for r in ran if r["success"]]
        cert = [r for r in ran if r["certified_result"]]
        unc = [r for r in conv if not r["certified_result"] and r["cost"] is not None]
        if cert:
            b = min(cert, key=_cost)
            best_c = f"{_g(b['cost'])} ({b['guess']}, tf {_g(b['tf'])}" + (f", {_lengths(b['params'])}" if design else "") + ")"
        else:
            best_c = "none certified"
        if unc:
            b = min(unc, key=_cost)
            best_u = f"{_g(b['cost'])} UNCERTIFIED ({b['guess']}, res {_e(_residual(b))})"
        else:
            best_u = "—"
        walls = [r["wall_s"] for r in ran if r["wall_s"] is not None]
        label = rows[0]["label"]
        out.append("| " + " | ".join([
            label, f"{len(ran)}" + (f" (+{len(rows) - len(ran)} skipped)" if len(ran) < len(rows) else ""),
            f"{len(conv)}/{len(ran)}", f"{len(cert)}/{len(ran)}", best_c,
            _g(_median([r["cost"] for r in cert])) if cert else "—", best_u,
            (_g(_median([r["cost"] for r in unc])) + " UNCERTIFIED") if unc else "—",
            _g(_median(walls), ".1f")]) + " |")
    return out


def _table_refine(result: Dict[str, Any], p: str) -> List[str]:
    head = ["method", "certified (refined)", "tf", "replay dev. [0, tf/2]", "refined from",
            "rounds (resolution: status, cost, residual)", "time s"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for e in result["refinement"]:
        if e["problem"] != p:
            continue
        if e["certified_cost"] is not None:
            cell = f"**{_g(e['certified_cost'])}** at {e['certified_n']}"
        else:
            cell = "not certified: " + (e["note"] or "—")
        st = e.get("start")
        start = f"{st['guess']} (n = {st['n']}, cost {_g(st['cost'])}, res {_e(st['residual_rel'])})" if st else (
            e.get("certified_from") or "—")
        rounds = []
        for rd in e.get("rounds") or []:
            if isinstance(rd, dict) and "n" in rd:
                ok = "certified" if rd.get("success") and rd.get("certified") else (
                    "converged" if rd.get("success") else str(rd.get("status", "?")))
                res = _resolution(rd) if rd.get("n_nodes") else f"n = {rd['n']}"
                rounds.append(f"{res}: {ok}, {_g(rd.get('cost'))}, {_e(rd.get('residual_rel'))}")
            else:
                rounds.append(str(rd)[:80])
        fin, cert = e.get("final") or {}, e.get("certificate") or {}
        rep = _e(cert.get("replay_half")) if cert.get("replay") else "—"
        out.append("| " + " | ".join([e["label"], cell, _g(fin.get("tf")), rep, start, "; ".join(rounds) or "—",
                                       _g(e.get("wall_s"), ".1f")]) + " |")
    return out


def headline_table(result: Dict[str, Any]) -> List[str]:
    """One row per problem and method: the paper's number, ours from the paper guess, the
    multi-start best certified cost and the certified (refined) cost."""
    head = ["problem", "method", "paper (SNOPT)", "ours from paper guess (Ipopt)", "multi-start best certified",
            "certified (refined)", "certified (pmoc search)"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in result["meta"]["config"]["problems"]:
        for key in result["meta"]["config"]["configs"]:
            pr = [r for r in result["runs"] if r["problem"] == p and r["config"] == key and r["phase"] == "paper"]
            if not pr:
                continue
            r = pr[0]
            ours = (f"{'converged' if r['success'] else r['status']}, {r['iterations']} it., cost {_g(r['cost'])}"
                    f"{', ' + _lengths(r['params']) if r['params'] else ''}, "
                    f"{'certified' if r['certified_result'] else 'UNCERTIFIED'}"
                    if r["iterations"] is not None else r["status"])
            ms = [x for x in result["runs"] if x["problem"] == p and x["config"] == key and x["phase"] == "multistart"
                  and x["certified_result"]]
            ms_cell = _g(min(_cost(x) for x in ms)) if ms else "none certified"
            ref = [e for e in result["refinement"] if e["problem"] == p and e["config"] == key]
            ref_cell = "—"
            if ref:
                e = ref[0]
                ref_cell = (f"{_g(e['certified_cost'])} at {e['certified_n']}" if e["certified_cost"] is not None
                            else "not certified within budget")
            out.append("| " + " | ".join([p, r["label"], _paper_cell(p, r["method"]), ours, ms_cell, ref_cell,
                                          _search_cell(result, p, key)]) + " |")
    return out


def _search_section(result: Dict[str, Any]) -> List[str]:
    """The certified column's source: one search per problem (pm.search), its runs summarized."""
    cfg = result["meta"]["config"]
    if not result.get("search"):
        return []
    L = ["## Certified (pmoc search)", "",
         f"Per problem, `pm.search` with {cfg['search_starts']} runs over the guesses `paper`, `linear`, "
         f"`random:1...` crossed with the methods {', '.join(cfg['search_methods'])} (n = 24 per segment, 4 "
         f"segments to start, `refine=True`, {cfg['search_run_budget_s']:.0f} s per run, "
         f"{cfg['search_budget_s']:.0f} s per search); a run is certified when Ipopt converged, the "
         "certificate passed and the replay stays within 1e-5 on [0, tf/2]. Ranked among certified runs only.",
         "", "| problem | runs | certified | best certified | from | tf | nodes | stop |", "|---|---|---|---|---|---|---|---|"]
    for p, s in result["search"].items():
        b = s.get("best")
        L.append(f"| {p} | {s['n_runs']} | {s['certified_runs']} | "
                 + (f"{_g(s['cost'], '.10g')} | {b['guess']} ({b['method']}) | {_g(s['tf'])} | {b['n_nodes']}"
                    if b else "none | — | — | —") + f" | {s['stop']} |")
    return L


def _search_cell(result: Dict[str, Any], p: str, key: str) -> str:
    """The best certified cost of the search runs of this method (pmoc searches use metric gauss)."""
    s = (result.get("search") or {}).get(p)
    method, metric = _CONFIG[key][1], _CONFIG[key][2]
    if s is None or method not in result["meta"]["config"].get("search_methods", ()) or (
            method == "pmoc" and metric != "gauss"):
        return "not searched"
    runs = [r for r in s["runs"] if r["method"] == method]
    cert = [r for r in runs if r["certified"]]
    if not cert:
        return f"none of {len(runs)} runs certified"
    b = min(cert, key=lambda r: (r["cost"], r["index"]))
    return f"{_g(b['cost'], '.7g')} ({len(cert)} of {len(runs)} runs certified; best from {b['guess']})"


def _differences(result: Dict[str, Any]) -> List[str]:
    """Factual statements, generated from the runs, of where ours differ from the paper."""
    runs = [r for r in result["runs"] if r["phase"] == "paper"]
    lines = []

    def find(p: str, key: str) -> Optional[Dict[str, Any]]:
        for r in runs:
            if r["problem"] == p and r["config"] == key:
                return r
        return None

    for p in result["meta"]["config"]["problems"]:
        facts = []
        for key in result["meta"]["config"]["configs"]:
            r = find(p, key)
            if r is None or key == "galerkin":
                continue
            paper = _paper_cell(p, r["method"])
            c = r["certificate"] or {}
            what = (f"{'converged' if r['success'] else 'did not converge (' + r['status'] + ')'}"
                    + (f" in {r['iterations']} iterations, cost {_g(r['cost'])}, tf {_g(r['tf'])}"
                       if r["iterations"] is not None else "")
                    + (f", lengths {_lengths(r['params'])}" if r["params"] else "")
                    + (f", {'certified' if r['certified_result'] else 'not certified (off-grid residual ' + _e(c.get('residual_rel')) + ')'}"
                       if c else ""))
            facts.append(f"{r['label']}: paper {paper}; ours {what}.")
        lines.append(f"- **{p}**: " + " ".join(facts))
    n_all = len([r for r in result["runs"] if r["certificate"] is not None])
    n_cert = len([r for r in result["runs"] if r["certified_result"]])
    n_conv = len([r for r in result["runs"] if r["success"]])
    tf_hi = len([r for r in result["runs"] if r["success"] and r["tf"] is not None and r["tf"] > 9.99])
    lines.append(f"- Of {n_all} solves at n = {result['meta']['config']['n']} that returned a solution, "
                 f"{n_conv} converged and {n_cert} are certified results; {tf_hi} of the converged ones sit "
                 f"at the upper bound tf = 10.")
    for p in result["meta"]["config"]["problems"]:
        pm_conv = [r["metric"] for r in runs if r["problem"] == p and r["method"] == "pmoc" and r["success"]]
        pm_all = [r for r in runs if r["problem"] == p and r["method"] == "pmoc"]
        if pm_all:
            others = sorted({r["status"] for r in pm_all if not r["success"]})
            lines.append(f"- PMOC from the paper guess on {p}: converged with "
                         + (", ".join(f"metric {m}" for m in pm_conv) if pm_conv else "no metric")
                         + f" ({len(pm_conv)} of {len(pm_all)})"
                         + (f"; the others stopped with {', '.join(others)}" if others else "")
                         + "; converged or not, no n = %d PMOC run is certified." % result["meta"]["config"]["n"]
                         if not any(r["certified_result"] for r in pm_all) else ".")
        cert = [e for e in result["refinement"] if e["problem"] == p and e["certified_cost"] is not None]
        if cert:
            lines.append(f"- Certified costs on {p} (after refinement): " + "; ".join(
                f"{e['label']} {_g(e['certified_cost'])} at {e['certified_n']}, tf {_g((e.get('final') or {}).get('tf'))}"
                for e in cert) + f". The paper reports {_paper_cell(p, 'pmoc')} (PMOC) and "
                f"{_paper_cell(p, 'ode')} (ODE-EL); different certified costs are different local optima.")
    n_ref = len([e for e in result["refinement"] if e["certified_cost"] is not None])
    lines.append(f"- Refinement certified {n_ref} of {len(result['refinement'])} (problem, method) pairs "
                 f"within its budget.")
    return lines


_REASONS = """Likely reasons, in the order we would check them:

1. **Unresolved optima (docs/theory.md §7).** At n = 64 the optimizer exploits the aliasing between the
   collocated equations and the true dynamics: the certificate measures the true residual
   `M(q) q'' + c + g - u` between the nodes, and where it is of the order of the torques the cost
   is an artefact of the grid, not a cost of the swing-up. Such costs are typically *lower* than
   the resolved ones, and nothing suggests that the paper's costs were checked this way, so
   uncertified numbers (ours or the paper's) are not comparable.
2. **Our pinned model is a reading of the paper, not its data** (docs/problems.md: uniform slender rods
   of density 1, centres of mass at mid-link, `g = 1`, `tf` in `[1, 10]`). The paper does not
   give every parameter; different masses or inertias give different optimal costs and lengths.
3. **Ipopt versus SNOPT.** An interior-point method with the exact Hessian and an SQP method with
   a quasi-Newton Hessian take different paths and stop at different local optima; iteration
   counts ("major iterations" there, Ipopt iterations here) are comparable only in spirit. The
   paper's DAE-EL failures ("no feasible solution", "singular basis") are SNOPT basis failures
   that need not occur in Ipopt.
4. **The guesses.** Our `paper` guesses follow the paper's description with constants we chose
   (`pmoc_rs.problems`); the paper's own constants are not given.
5. **The metric.** The paper's appendix uses the Gauss–Lobatto metric; with `gauss` or `lobatto`
   PMOC has the feasible set of DAE-EL (scaled by `G`), with `quadrature` a different, exactly
   variational discretization, so the three PMOC rows may end at different optima.

No problem, guess or option was tuned to approach the paper's numbers."""


def render_markdown(result: Dict[str, Any]) -> str:
    """``results.md`` from the content of ``results.json``."""
    meta, cfg = result["meta"], result["meta"]["config"]
    L: List[str] = []
    L.append("# Reproducing the paper: PMOC versus DAE-EL and ODE-EL, certified")
    L.append("")
    L.append(f"Made by `{meta['command']}` (pmoc-rs {meta['version']}, Python {meta['python']}, "
             f"{meta['cpus']} CPUs, started {meta['started']}, total {_clock(meta['total_s'])}). "
             "Problems: this library's pinned reading of the paper (`docs/problems.md`), not the paper's "
             "own data. Solver: Ipopt (MUMPS, exact Hessian); the paper used SNOPT, whose numbers are "
             "shown beside ours, labelled as such.")
    L.append("")
    L.append("**A cost is a result only together with its certificate.** A run is *certified* here when "
             f"Ipopt converged and `pm.verify` passed: relative off-grid dynamics residual <= "
             f"{cfg['certify_tol']:.0e} (max over {cfg['n_check']} Gauss points of "
             "`|M q'' + c + g - u|` / (max|u| + max|g|)) and boundary errors <= 1e-8. The replay "
             "deviation (DOP853 of the true dynamics under the interpolated control, max |dq| over "
             "[0, tf/2]) is reported, not required. Uncertified costs are shown, marked, and never "
             "ranked with certified ones.")
    L.append("")
    L.append(f"Setup: n = {cfg['n']} nodes, chebyshev-lobatto grid; guesses `paper` and "
             f"`random:{cfg['seeds'][0]}..{cfg['seeds'][-1]}` ({len(cfg['seeds'])} multi-starts).")
    L.append(f"Budgets: paper-guess solves max_iter = {cfg['max_iter']}, max_wall_time = "
             f"{cfg['max_wall_time']:.0f} s; multi-start solves max_iter = {cfg['multistart_max_iter']}, "
             f"max_wall_time = {cfg['multistart_max_wall_time']:.0f} s, phase budget "
             f"{cfg['multistart_budget_s']:.0f} s; refinement "
             + ("by the library's `pm.solve(refine=True, certify_tol=%g)` (strategy `auto`: split the "
                "worst segments, warm-started, at most 6 rounds and 1024 nodes), started from the converged "
                "run with the smallest residual" % cfg["certify_tol"] if meta["lead_refine"] else
                "by our own loop (warm-started continuation in n = "
                + " -> ".join(str(x) for x in [cfg['n']] + list(cfg['refine_ns'])) + ", single polynomial; "
                "the library's `refine=True` was not available when this ran)")
             + f", {cfg['refine_chain_budget_s']:.0f} s per (problem, method), {cfg['refine_budget_s']:.0f} s in all. "
             "The budgets were chosen from timed trial runs so that the full run stays well under an hour "
             "on a shared 2-core machine; wall-time caps make the statuses of the slowest runs depend on "
             "the machine's load.")
    L.append("")
    L.append("## Headline")
    L.append("")
    L += headline_table(result)
    L.append("")
    L.append("## From the paper guesses (n = %d)" % cfg["n"])
    for p in cfg["problems"]:
        L.append("")
        L.append(f"### {p}")
        L.append("")
        L += _table_paper(result, p)
    L.append("")
    L.append("## Multi-starts (best and median among certified runs only)")
    for p in cfg["problems"]:
        L.append("")
        L.append(f"### {p}")
        L.append("")
        L += _table_multistart(result, p)
    L.append("")
    L.append("## Certified (refined)")
    L.append("")
    L.append("Per method: the best certified cost and the resolution that certified it. A method with a "
             "certified run at n = %d needs no refinement; otherwise its converged run with the smallest "
             "residual is refined until certified or out of budget." % cfg["n"])
    over = [e["wall_s"] for e in result["refinement"] if e.get("wall_s")]
    if meta["lead_refine"] and over and max(over) > cfg["refine_chain_budget_s"]:
        L.append("")
        L.append(f"The library's refinement checks its time budget between rounds, so a chain can overrun "
                 f"its {cfg['refine_chain_budget_s']:.0f} s by one round (longest here: {max(over):.0f} s); "
                 "the phase budget is checked before each chain.")
    for p in cfg["problems"]:
        L.append("")
        L.append(f"### {p}")
        L.append("")
        L += _table_refine(result, p)
    L.append("")
    L += _search_section(result)
    L.append("")
    L.append("## Figures")
    L.append("")
    for p in cfg["problems"]:
        b = result["best"].get(p, {})
        if "figure" not in b:
            L.append(f"- {p}: {b.get('note', 'no figure')}")
            continue
        L.append(f"- **{p}**: {b['label']} ({b['from']}), cost {_g(b['cost'])}, tf {_g(b['tf'])}"
                 + (f", lengths {_lengths(b['params'])}" if b["params"] else "")
                 + f", {'certified' if b['certified'] else 'UNCERTIFIED (residual ' + _e(b['residual_rel']) + ')'}"
                 + (" — the best certified result" if b["certified"] else
                    (" — no certified result exists; shown: the converged run with the smallest residual"
                     if b.get("converged") else " — no run converged; shown: the run with the smallest residual"))
                 + f". Figure `{b['figure']}`" + (f", animation `{b['gif']}`" if b.get("gif") else "")
                 + f", solution `{b['solution']}` (`pmoc verify {b['solution']}`).")
        L.append("")
        L.append(f"![{p}]({b['figure']})")
        L.append("")
    L.append("## What differs from the paper")
    L.append("")
    L += _differences(result)
    L.append("")
    L.append(_REASONS.replace("At n = 64", f"At n = {cfg['n']}"))
    L.append("")
    L.append("## Run times")
    L.append("")
    L.append("| phase | wall s |")
    L.append("|---|---|")
    for k, v in meta["phase_s"].items():
        L.append(f"| {k} | {_g(v, '.0f')} |")
    L.append(f"| total | {_g(meta['total_s'], '.0f')} |")
    L.append("")
    walls = [r["wall_s"] for r in result["runs"] if r["wall_s"] is not None]
    if walls:
        L.append(f"{len(walls)} solves, wall time per solve (including the certificate without replay): "
                 f"median {_g(statistics.median(walls), '.1f')} s, max {_g(max(walls), '.1f')} s. Every run, "
                 "with its full certificate, is in `results.json`.")
    L.append("")
    return "\n".join(L)
