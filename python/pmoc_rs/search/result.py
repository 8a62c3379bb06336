"""What a search found (:class:`SearchResult`) and the live progress line."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, TextIO, Union


from pmoc_rs.records import Run
from pmoc_rs.solution import Solution



# --------------------------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------------------------

@dataclass
class SearchResult:
    """What :func:`search` found.

    Attributes
    ----------
    problem : str
    runs : list of pmoc_rs.records.Run
        One record per run in run order (frozen; also read as mappings): ``index, guess, method,
        route, status, success, certified, cost, tf, lengths, params, residual, replay, n_nodes,
        segments, iterations, time_s, worker, reason`` (and ``from_store`` when it was read back
        from the store).
    best : Solution or None
        The cheapest certified run's solution (ties: the earlier run), or None.
    best_index : int or None
    stop : str
        Why the search ended: ``"all runs done"``, ``"time budget"``, ``"patience"``, ``"interrupted"``.
    wall_s : float
    store : str or None
    """

    problem: str
    runs: List[Run]
    best: Optional[Solution]
    best_index: Optional[int]
    stop: str
    wall_s: float
    store: Optional[str] = None
    options: Dict[str, Any] = field(default_factory=dict)
    #: Runs continued with the search's leftover time (none was certified after every run had
    #: its run budget); each such record carries ``continued`` (seconds, the cost, residual and
    #: nodes it continued from, whether it gained).
    continued: List[int] = field(default_factory=list)

    @property
    def certified_runs(self) -> List[Run]:
        return [r for r in self.runs if r.certified]

    @property
    def interrupted(self) -> bool:
        return self.stop == "interrupted"

    def to_dict(self, runs: bool = True) -> Dict[str, Any]:
        """A JSON-able summary (``pmoc search --json``)."""
        b = self.best
        return {
            "problem": self.problem, "certified": b is not None,
            "cost": None if b is None else float(b.cost), "tf": None if b is None else float(b.tf),
            "params": {} if b is None else dict(b.params), "best_index": self.best_index,
            "best": None if self.best_index is None else self.runs_by_index()[self.best_index].to_dict(),
            "runs": [r.to_dict() for r in self.runs] if runs else len(self.runs), "n_runs": len(self.runs),
            "certified_runs": len(self.certified_runs), "stop": self.stop, "wall_s": self.wall_s,
            "store": self.store, "continued": list(self.continued),
        }

    def runs_by_index(self) -> Dict[int, Run]:
        return {int(r.index): r for r in self.runs}

    def table(self) -> str:
        """One line per run (run order), the best marked with ``*``."""
        def g(x: Any, fmt: str) -> str:
            width = int("".join(ch for ch in fmt.split(".")[0] if ch.isdigit()) or 0)
            return "-".rjust(width) if x is None else format(x, fmt)

        head = (f"{'run':>4} {'guess':<12} {'method':<8} {'route':<9} {'status':<28} {'cert':<4} {'cost':>12} {'tf':>8} "
                f"{'residual':>9} {'replay':>9} {'nodes':>6} {'iter':>6} {'time_s':>7}  worker")
        lines = [head, "-" * len(head)]
        for r in self.runs:
            mark = "*" if r.index == self.best_index else " "
            lines.append(f"{r.index:>3}{mark} {r.guess:<12} {r.method:<8} {r.route:<9} "
                         f"{str(r.status)[:28]:<28} "
                         f"{'yes' if r.certified else 'no':<4} {g(r.cost, '12.7g')} {g(r.tf, '8.4g')} "
                         f"{g(r.residual, '9.2e')} {g(r.replay, '9.2e')} {g(r.n_nodes, '6d')} "
                         f"{g(r.iterations, '6d')} {g(r.time_s, '7.1f')}  {r.worker}")
        best = "none certified" if self.best is None else (
            f"best certified: run {self.best_index}, cost {self.best.cost:.10g}, tf {self.best.tf:.6g}")
        if self.continued:
            by = self.runs_by_index()
            def part(i: int) -> str:
                r, c = by[i], by[i].continued
                if not c.get("gained"):
                    return f"run {i} ({c['s']:.0f} s, no gain: residual stays {c['from_residual']:.2e})"
                return (f"run {i} ({c['s']:.0f} s, residual {c['from_residual']:.2e} -> {r.residual:.2e}"
                        f"{', certified' if r.certified else ''})")

            parts = [part(i) for i in self.continued if i in by and by[i].continued]
            lines.append("nothing was certified within the run budgets; the time left went to " + ", ".join(parts))
        lines.append(f"{len(self.certified_runs)} of {len(self.runs)} runs certified; {best}; "
                     f"stop: {self.stop}; {self.wall_s:.1f} s")
        return "\n".join(lines)

    def plot(self, path: Union[str, "os.PathLike[str]"]) -> None:
        """Cost against tf of every run (certified filled, others hollow, the best starred),
        beside the best run's trajectory and control (:func:`pmoc_rs.plotting.plot_search`)."""
        from pmoc_rs.plotting import plot_search

        plot_search(self, path)


# --------------------------------------------------------------------------------------------
# Progress
# --------------------------------------------------------------------------------------------

class _ProgressLine:
    def __init__(self, stream: Optional[TextIO], total: int) -> None:
        self.stream = stream
        self.total = total
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())

    def __call__(self, done: int, certified: int, best: Optional[float], last: Run) -> None:
        if self.stream is None:
            return
        b = "none" if best is None else f"{best:.10g}"
        line = (f"search: {done}/{self.total} runs done, {certified} certified, best certified cost {b} "
                f"(last: run {last.index} {last.guess} {last.method}: "
                f"{'certified' if last.certified else last.status or 'not certified'})")
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.stream is not None and self.tty:
            self.stream.write("\n")
            self.stream.flush()
