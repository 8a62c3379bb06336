"""The switching structure of a solution: where each box bound is active, and the switch times.

A bound is *active* at a node when its bound multiplier, recorded by the solve, is not
negligible (above :data:`MULT_TOL` times the largest multiplier of its kind) and the node's value
is near the bound (within :data:`MULT_GAP_TOL`, relative to ``max(1, |bound|)``), or when it sits
on the bound to :data:`SIT_TOL` (with ``bounds="everywhere"`` the rows between the nodes may carry
the force and leave the nodal multiplier at ~0); for a solution
without recorded multipliers, when the value is within :data:`GAP_TOL` of it. The multiplier is
the sharp test (measured, ``docs/switches.md``): a barrier method leaves an inactive node's
multiplier at ``mu / slack``, 1e-12..1e-8 at convergence, an active one at 1e-4..1e2 (the double
integrator's nodes next to its switch: 9e-4 against 9e-9), while the gap of an active node is only
as small as the barrier's slack (3e-6 there) and a node where a state constraint is entered
tangentially has a small gap but a negligible multiplier.

An :class:`Arc` is a maximal run of active nodes in time order (both copies of a junction node
are kept: on a mesh whose junction sits on a switch, the left copy is on one arc, the right one
on the next). Its ends are estimated halfway between its outermost active nodes and their
inactive neighbours, with half that gap as the uncertainty: the refinement puts moving segment
boundaries there (:mod:`pmoc_rs.refine`), and the solver then moves them onto the switches
(``docs/theory.md``, moving segment boundaries). Arcs touching ``t = 0`` or ``t = tf`` start or
end there exactly.

A run that stops one node short of ``t = 0`` or ``t = tf`` is taken to reach it (the end nodes'
forces are the least determined unknowns: measured, the double integrator's last node at
``u = -0.86`` with multiplier 2e-8 inside an arc on ``u = -1``).

Only box bounds are analysed here (``q``, ``u``, and ``v`` where the method has velocity
unknowns); path constraints are reported by the certificate's bound check, not as arcs.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from pmoc_rs.methods import METHODS

__all__ = ["Arc", "arcs", "switch_times", "interior_switches", "switch_mesh", "GAP_TOL", "MULT_TOL", "MULT_GAP_TOL", "SIT_TOL"]

#: Without recorded multipliers: a node is on a bound when within this gap of it, times ``max(1, |bound|)``.
GAP_TOL = 1e-6
#: With multipliers: a node is on a bound when its multiplier exceeds this fraction of the largest
#: of its kind ...
MULT_TOL = 1e-5
#: ... and it is within this gap of the bound, times ``max(1, |bound|)``.
MULT_GAP_TOL = 1e-4
#: A node this close to a bound (times ``max(1, |bound|)``) is on it whatever its multiplier.
SIT_TOL = 1e-9
#: Two arcs of one bound less than this fraction of tf apart, or about two node gaps, are one
#: (broken by a node or two off the bound, e.g. a junction's copy).
MERGE_GAP = 1e-3


@dataclass(frozen=True)
class Arc:
    """One arc on which a box bound is active.

    ``kind``: ``"q"``, ``"v"`` or ``"u"``; ``joint``: 0-based joint index; ``side``: ``"lower"``
    or ``"upper"``; ``bound``: the bound's value; ``start``/``end``: the estimated switch times
    (seconds), with ``start_uncertainty``/``end_uncertainty`` (0 at ``t = 0`` and ``t = tf``);
    ``nodes``: how many nodes are active."""

    kind: str
    joint: int
    side: str
    bound: float
    start: float
    end: float
    start_uncertainty: float
    end_uncertainty: float
    nodes: int

    def to_dict(self) -> Dict[str, Any]:
        return asdict(self)

    def __str__(self) -> str:
        return (f"{self.kind}[{self.joint}] on its {self.side} bound {self.bound:g} over "
                f"[{self.start:.6g}, {self.end:.6g}] ({self.nodes} nodes)")


def _boxes(problem: Any, method: str, d: int) -> Dict[str, tuple]:
    if problem is None:
        return {}
    out = {}
    for kind in ("q", "v", "u"):
        box = getattr(problem, f"{kind}_bounds")
        if box is None or (kind == "v" and not getattr(METHODS.get(method), "has_velocity", False)):
            continue
        lo, hi = box
        if lo.size == d:
            out[kind] = (lo, hi)
    return out


def arcs(solution: Any, gap_tol: float = GAP_TOL, mult_tol: float = MULT_TOL,
         mult_gap_tol: float = MULT_GAP_TOL) -> List[Arc]:
    """The arcs of ``solution`` (a :class:`~pmoc_rs.Solution`) on which a box bound of its
    problem is active, sorted by start time (see the module notes)."""
    t = np.asarray(solution.t, dtype=float)
    d = int(solution.q.shape[1])
    boxes = _boxes(getattr(solution, "problem", None), solution.method, d)
    if not getattr(METHODS.get(solution.method), "collocation", False) or not boxes:
        return []
    tf = float(solution.tf)
    act = [bool(a) for a in solution.chain.actuated]
    sb = getattr(solution, "segment_bounds", None)
    junctions = np.zeros(0) if sb is None else np.asarray(sb, dtype=float)[1:-1]
    # the nodes on a segment junction (both copies), for every bound below
    at_j = (np.min(np.abs(t[:, None] - junctions[None, :]), axis=1) <= 1e-9 * max(1.0, tf) if junctions.size
            else np.zeros(t.size, dtype=bool))
    out: List[Arc] = []
    for kind, (lo, hi) in boxes.items():
        values = np.asarray(getattr(solution, kind), dtype=float)
        mult = solution.multipliers.get(f"{kind}_bound") if solution.multipliers else None
        mult = None if mult is None else np.asarray(mult, dtype=float)
        if mult is not None and mult.shape != solution.q.shape:
            mult = None
        for j in range(d):
            if kind == "u" and not act[j]:
                continue
            for side, b, sign in (("lower", lo[j], -1.0), ("upper", hi[j], 1.0)):
                if not math.isfinite(b):
                    continue
                gap = sign * (b - values[:, j])  # >= 0 inside the box
                size = max(1.0, abs(b))
                if mult is None:
                    on = gap <= gap_tol * size
                    # Inner nodes of a state-constrained arc sit a barrier's slack off (7.6e-6
                    # measured, Breakwell l = 0.1 at tol 1e-8): bridged as below, more tightly.
                    on = _bridge(on, gap <= 10.0 * gap_tol * size)
                else:
                    lam = sign * mult[:, j]  # the side's multiplier, >= 0
                    scale = float(np.max(np.abs(mult[:, j]))) if mult.size else 0.0
                    on = (lam > mult_tol * max(scale, 1e-300)) & (gap <= mult_gap_tol * size)
                    # A node held on the bound by the rows between the nodes (bounds="everywhere":
                    # the Bernstein rows carry the force, the nodal multiplier is ~0) sits on it.
                    on |= np.abs(gap) <= SIT_TOL * size
                    # Two runs with only near-bound nodes between them are one arc: a state
                    # constraint's multiplier is a measure with atoms at the entry and exit and no
                    # density inside (Breakwell: u = 0 on the arc), so the arc's inner nodes sit
                    # within the barrier's slack (2e-8 measured) with multipliers ~1e-7 of the atoms'.
                    on = _bridge(on, gap <= mult_gap_tol * size)
                    # At a switch the multiplier passes through 0 (a bang-bang switching function:
                    # 5e-8 of its scale one node before a moved boundary, 1.8e-6 off the bound; the
                    # 2-link minimum-time arm): near-bound nodes from a run up to a junction are on.
                    on = _extend_to_junctions(on, gap <= mult_gap_tol * size, at_j)
                out.extend(_runs(kind, j, side, float(b), t, on, tf, at_j))
    return sorted(out, key=lambda a: (a.start, a.kind, a.joint))


def _extend_to_junctions(on: np.ndarray, near: np.ndarray, at_j: np.ndarray) -> np.ndarray:
    """``on`` with every stretch of ``near`` nodes from a run's end up to a segment junction's node
    (``at_j``, and the junction's node itself) switched on, forwards and backwards."""
    if not np.any(at_j) or not np.any(on):
        return on
    out = on.copy()
    m = on.size
    for i in np.flatnonzero(on):
        for step in (1, -1):
            k = i + step
            while 0 <= k < m and not on[k] and near[k] and not at_j[k]:
                k += step
            if 0 <= k < m and not on[k] and near[k] and at_j[k]:
                lo, hi = sorted((i + step, k))
                out[lo:hi + 1] = True
    return out


def _bridge(on: np.ndarray, near: np.ndarray) -> np.ndarray:
    """``on`` with every stretch of ``near`` nodes between two ``on`` nodes switched on too."""
    out = on.copy()
    idx = np.flatnonzero(on)
    for a, b in zip(idx, idx[1:]):
        if b > a + 1 and np.all(near[a + 1:b]):
            out[a + 1:b] = True
    return out


def _runs(kind: str, joint: int, side: str, bound: float, t: np.ndarray, on: np.ndarray, tf: float,
          at_j: np.ndarray) -> List[Arc]:
    """The runs of ``on`` as arcs; an outermost active node at a segment junction (``at_j``) is the switch
    itself (a mesh whose boundaries moved onto the switches), otherwise the switch is put halfway
    to the inactive neighbour."""
    out = []
    i, m = 0, t.size
    while i < m:
        if not on[i]:
            i += 1
            continue
        k = i
        while k + 1 < m and on[k + 1]:
            k += 1
        # The end nodes' controls are the least determined of all (a collocation end row is all
        # that holds them): a run that stops one node short of an end is taken to reach it.
        if i == 1:
            i = 0
        if k == m - 2:
            k = m - 1
        if i == 0:
            start, du = float(t[0]), 0.0
        elif at_j[i] or t[i] == t[i - 1]:
            start, du = float(t[i]), 0.5 * (t[i] - t[i - 2 if t[i] == t[i - 1] and i >= 2 else i - 1])
        else:
            start, du = 0.5 * (t[i - 1] + t[i]), 0.5 * (t[i] - t[i - 1])
        if k == m - 1:
            end, de = float(t[-1]), 0.0
        elif at_j[k] or t[k + 1] == t[k]:
            end, de = float(t[k]), 0.5 * (t[k + 2 if t[k + 1] == t[k] and k + 2 < m else k + 1] - t[k])
        else:
            end, de = 0.5 * (t[k] + t[k + 1]), 0.5 * (t[k + 1] - t[k])
        arc = Arc(kind, joint, side, bound, float(start), float(end), float(du), float(de), k - i + 1)
        if out and arc.start - out[-1].end <= max(MERGE_GAP * tf, 2.0 * (out[-1].end_uncertainty + arc.start_uncertainty)):
            # Broken only by a node or two off the bound (at a junction, or node noise): one arc.
            prev = out.pop()
            arc = Arc(kind, joint, side, bound, prev.start, arc.end, prev.start_uncertainty, arc.end_uncertainty,
                      prev.nodes + arc.nodes)
        out.append(arc)
        i = k + 1
    return out


def switch_mesh(found: Sequence[Arc], tf: float, n_segments: int, min_gap: float = 1e-3,
                solution: Any = None) -> tuple:
    """The mesh whose phase boundaries are the switch times of ``found``: ``(bounds, phases)``,
    bounds as fractions of ``tf``; each phase gets ``max(1, round(length * n_segments))`` equal
    segments (the current density). Switches closer than ``min_gap`` (fraction) to each other are
    one switch at their midpoint (a bang-bang jump: the phase between a mesh's two copies of it
    collapsed to its smallest size, measured 4e-4 tf on the double integrator), and those closer
    to an end are dropped. With ``solution`` (the solution ``found`` was read from), a bang-bang
    jump is located from its nodes (:func:`_jump_times`)."""
    groups: List[List[float]] = []
    for x in _jump_times(found, tf, solution=solution):
        f = x / tf
        if groups and f - groups[-1][-1] <= min_gap:
            groups[-1].append(f)
        else:
            groups.append([f])
    cuts = [0.0] + [0.5 * (g[0] + g[-1]) for g in groups if min_gap < 0.5 * (g[0] + g[-1]) < 1.0 - min_gap] + [1.0]
    bounds, phases = [0.0], []
    for p, (a, b) in enumerate(zip(cuts, cuts[1:])):
        k = max(1, int(round((b - a) * n_segments)))
        bounds.extend(a + (b - a) * (i + 1) / k for i in range(k))
        phases.extend([p] * k)
    bounds[-1] = 1.0
    return bounds, phases


#: A bang-bang jump left unresolved on a mesh: at most this many nodes strictly between an arc of
#: a force on one bound and the next arc of the same force on the other (the polynomial rings
#: across the jump: measured on a minimum-time 2-link arm at 4 x 24 nodes, 1 to 3 nodes of which
#: the arcs' half-spacing estimates, 0.021 and 0.086 s apart, left two copies of two jumps).
JUMP_NODES = 3


def _jump_times(found: Sequence[Arc], tf: float, min_nodes: int = 2, solution: Any = None) -> List[float]:
    """The switch times with every bang-bang jump taken once: an arc of a force or coordinate
    followed, less than two node gaps later, by an arc of the same one on its other bound meets it
    at the midpoint (the nodes between are the unresolved jump, not an arc off the bounds).

    With ``solution``, a pair with at most :data:`JUMP_NODES` nodes between its arcs is one jump
    too, put where the nodal values cross the middle of the two bounds (linear between the nodes;
    the midpoint of the gap when they do not cross)."""
    kept = [a for a in found if a.nodes >= min_nodes]
    times = set(switch_times(kept, tf))
    by: Dict[tuple, List[Arc]] = {}
    for a in kept:
        by.setdefault((a.kind, a.joint), []).append(a)
    t = None if solution is None else np.asarray(solution.t, dtype=float)
    for (kind, joint), arcs_ in by.items():
        arcs_.sort(key=lambda a: a.start)
        for p, q in zip(arcs_, arcs_[1:]):
            gap = q.start - p.end
            if p.side == q.side or gap < 0.0:
                continue
            near = gap <= max(1e-3 * tf, 2.0 * (p.end_uncertainty + q.start_uncertainty))
            at = 0.5 * (p.end + q.start)
            if t is not None:
                inside = np.flatnonzero((t > p.end) & (t < q.start))
                if np.unique(t[inside]).size <= JUMP_NODES:
                    near = True
                    at = _crossing(t, np.asarray(getattr(solution, kind), dtype=float)[:, joint],
                                   p.end, q.start, 0.5 * (p.bound + q.bound), at)
            if near:
                times.discard(p.end)
                times.discard(q.start)
                times.add(at)
    return sorted(times)


def _crossing(t: np.ndarray, x: np.ndarray, a: float, b: float, level: float, default: float) -> float:
    """Where the nodal values ``x`` cross ``level`` between ``a`` and ``b`` (linear between the
    nodes, from the last node at or before ``a`` to the first at or after ``b``; junction copies
    taken in order), or ``default`` when they do not cross once."""
    lo = np.flatnonzero(t <= a)
    hi = np.flatnonzero(t >= b)
    if lo.size == 0 or hi.size == 0:
        return default
    idx = np.arange(lo[-1], hi[0] + 1)
    s = x[idx] - level
    cross = [k for k in range(idx.size - 1) if s[k] * s[k + 1] < 0.0]
    if len(cross) != 1:
        return default
    k = cross[0]
    t0, t1 = t[idx[k]], t[idx[k + 1]]
    if t1 <= t0:
        return float(t0)  # a jump across a junction's two copies: the junction
    return float(t0 + (t1 - t0) * s[k] / (s[k] - s[k + 1]))


def switch_times(found: Sequence[Arc], tf: float, merge: float = 1e-9, min_nodes: int = 2) -> List[float]:
    """The interior switch times of ``found`` (arc ends strictly inside ``(0, tf)``) of the arcs
    with at least ``min_nodes`` active nodes (a single node on a bound is no arc to resolve),
    ascending, times closer than ``merge * tf`` taken once."""
    times = sorted(x for a in found if a.nodes >= min_nodes for x in (a.start, a.end) if 0.0 < x < tf)
    out: List[float] = []
    for x in times:
        if not out or x - out[-1] > merge * tf:
            out.append(x)
    return out


def interior_switches(found: Sequence[Arc], tf: float, segment_bounds: Optional[np.ndarray],
                      rel: float = 1e-6) -> List[float]:
    """The switch times of ``found`` that do not sit on a segment boundary (within ``rel * tf``)
    and fall strictly inside a segment: what a mesh with moving boundaries would move onto."""
    b = np.asarray([0.0, tf] if segment_bounds is None else segment_bounds, dtype=float)
    return [x for x in switch_times(found, tf) if float(np.min(np.abs(b - x))) > rel * tf]
