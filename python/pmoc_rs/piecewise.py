"""The one piecewise polynomial of the package: node values on polynomial pieces, evaluated by the
barycentric formula of the Rust kernel (in the spirit of ``scipy.interpolate.PPoly`` and chebfun).

A trajectory of a :class:`~pmoc_rs.Solution` is, on each segment ``[a, b]``, the polynomial
through its values at that segment's nodes (a junction time is a node of both segments, each with
its own value). :class:`Piece` is one segment (reference nodes ``tau`` on ``[-1, 1]``, their
barycentric weights, the values); :class:`PiecewisePolynomial` is the list of them with the
breaks. Every evaluation in the package goes through here: ``Solution.q_at`` / ``v_at`` /
``u_at``, the certificate's check times and replays (:mod:`pmoc_rs.verify`) and the tracking
controller's nominal trajectory (:mod:`pmoc_rs.tracking`). Derivatives are the nodal values of the
interpolant's derivative, ``D values`` with the Rust differentiation matrix of the piece's nodes
scaled by ``2 / (b - a)``.

>>> import numpy as np
>>> from pmoc_rs.piecewise import PiecewisePolynomial
>>> t = np.array([0.0, 0.5, 1.0, 1.0, 1.5, 2.0])          # two pieces of three nodes
>>> pp = PiecewisePolynomial.from_nodes(t, (t ** 2)[:, None], breaks=[0.0, 1.0, 2.0])
>>> float(pp(1.25)[0]), float(pp.derivative()(1.25)[0])
(1.5625, 2.5)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Sequence

import numpy as np

from pmoc_rs import _core
from pmoc_rs.errors import InvalidInput

__all__ = ["Piece", "PiecewisePolynomial", "barycentric_at", "differentiation_matrix"]


def differentiation_matrix(nodes: np.ndarray, weights: Optional[np.ndarray] = None) -> np.ndarray:
    """``D`` on distinct ``nodes`` from their barycentric weights (Rust: ``D_ij = (w_j / w_i) /
    (x_i - x_j)``, the diagonal the negative row sum), so ``D f`` are the derivative's values of the
    interpolant of ``f`` at the nodes."""
    x = np.ascontiguousarray(nodes, dtype=float)
    w = np.asarray(_core.barycentric_weights(x), float) if weights is None else np.ascontiguousarray(weights, float)
    return np.asarray(_core.differentiation_matrix(x, w), dtype=float)


def barycentric_at(a: float, b: float, tau: np.ndarray, w: np.ndarray, values: np.ndarray, t: float) -> np.ndarray:
    """The interpolant of ``values`` (rows at the reference nodes ``tau`` of ``[a, b]``, barycentric
    weights ``w``) at one time ``t``: the second barycentric formula, a node's row where ``t`` hits one.
    One scalar time at a time, for right-hand sides (no matrix built)."""
    x = 2.0 * (t - a) / (b - a) - 1.0
    diff = x - tau
    hit = np.flatnonzero(diff == 0.0)
    if hit.size:
        return values[hit[0]].copy()
    c = w / diff
    return (c @ values) / c.sum()


@dataclass
class Piece:
    """One polynomial piece on ``[a, b]``: reference nodes ``tau`` (on ``[-1, 1]``), their
    barycentric weights ``w`` and the values at them (rows)."""

    a: float
    b: float
    tau: np.ndarray
    w: np.ndarray
    values: np.ndarray

    def matrix(self, t: np.ndarray) -> np.ndarray:
        """The interpolation matrix from the nodes to the times ``t`` (clipped to ``[a, b]``)."""
        x = np.ascontiguousarray(np.clip(2.0 * (np.asarray(t, float) - self.a) / (self.b - self.a) - 1.0, -1.0, 1.0))
        return np.asarray(_core.interpolation_matrix(np.ascontiguousarray(self.tau), np.ascontiguousarray(self.w), x),
                          float)

    def derivative_matrix(self) -> np.ndarray:
        """``d/dt`` at the nodes: the differentiation matrix of ``tau`` times ``2 / (b - a)``."""
        return differentiation_matrix(self.tau, self.w) * (2.0 / (self.b - self.a))

    def at(self, t: float) -> np.ndarray:
        """The values' interpolant at one time (also at the piece's ends)."""
        return barycentric_at(self.a, self.b, self.tau, self.w, self.values, t)


class PiecewisePolynomial:
    """Polynomial pieces on the intervals between ``breaks`` (see the module notes)."""

    def __init__(self, pieces: Sequence[Piece]) -> None:
        if not pieces:
            raise InvalidInput("a piecewise polynomial needs at least one piece")
        self.pieces: List[Piece] = list(pieces)
        self.breaks = np.array([p.a for p in self.pieces] + [self.pieces[-1].b], dtype=float)
        self._inner = self.breaks[1:-1]

    @classmethod
    def from_nodes(cls, t: np.ndarray, values: np.ndarray, breaks: Sequence[float]) -> "PiecewisePolynomial":
        """Pieces of equally many node rows of ``t`` (times) and ``values`` (rows), one per interval
        of ``breaks``."""
        t = np.asarray(t, dtype=float)
        values = np.asarray(values, dtype=float)
        b = np.asarray(breaks, dtype=float)
        k = b.size - 1
        if k < 1 or t.size % k or values.shape[0] != t.size:
            raise InvalidInput(f"{t.size} node times and {values.shape[0]} value rows do not split into "
                               f"{k} equal pieces")
        m = t.size // k
        pieces = []
        for i in range(k):
            a, bb, rows = float(b[i]), float(b[i + 1]), slice(i * m, (i + 1) * m)
            tau = np.ascontiguousarray(2.0 * (t[rows] - a) / (bb - a) - 1.0)
            pieces.append(Piece(a, bb, tau, np.asarray(_core.barycentric_weights(tau), float), values[rows]))
        return cls(pieces)

    def piece_index(self, t: np.ndarray) -> np.ndarray:
        """The piece of every time (a junction belongs to the piece on its right)."""
        x = np.asarray(t, dtype=float).reshape(-1)
        if not self._inner.size:
            return np.zeros(x.size, dtype=int)
        return np.searchsorted(self._inner, x, side="right")

    def __call__(self, t, which: Optional[np.ndarray] = None) -> np.ndarray:
        """The values at the times ``t`` (scalar -> (k,), array (m,) -> (m, k)); ``which`` the
        piece of each time when the caller knows it (default :meth:`piece_index`)."""
        arr = np.asarray(t, dtype=float)
        x = arr.reshape(-1)
        which = self.piece_index(x) if which is None else np.asarray(which)
        k = self.pieces[0].values.shape[1]
        out = np.empty((x.size, k))
        for s, p in enumerate(self.pieces):
            pick = np.flatnonzero(which == s)
            if pick.size:
                out[pick] = p.matrix(x[pick]) @ p.values
        return out.reshape(arr.shape + (k,))

    def derivative(self) -> "PiecewisePolynomial":
        """The piecewise derivative (on each piece the derivative of its polynomial)."""
        return PiecewisePolynomial([Piece(p.a, p.b, p.tau, p.w, p.derivative_matrix() @ p.values)
                                    for p in self.pieces])
