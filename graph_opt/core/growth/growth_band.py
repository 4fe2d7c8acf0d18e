"""The band of a block Laplacian under growth: banded factorizations while the graph is narrow.

An exploring robot's graph, grown in vertex order, is narrow until its first loop closure:
odometry joins ``i`` to ``i + 1`` and local scan matches reach a few vertices back, so in growth
order ``M`` is a band matrix of half-bandwidth ``(w + 1) b - 1`` (``w = max |a - c|`` over its
edges ``(a, c)``, ``b`` the block). :class:`GrowthBand` keeps that band, extended by the edges
of each appended vertex, and factors ``M_r`` or ``sigma I - M`` in it with LAPACK's banded
Cholesky in ``O(N w^2 b^2)``: the growth's E and E~ (:mod:`graph_opt.core.growth.growth`) iterate
with these solves instead of products with the dense kept inverse (``O(N^2)`` each) and a sparse
factorization rebuilt at every step. Once an edge reaches more than :data:`MAX_GROWTH_BAND`
vertices back (the first loop closure) the band is given up for good.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from graph_opt.core.base.kiefer import Spectrum
from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.linalg.block_factor import _SINGULAR_PIVOT as SINGULAR_PIVOT

#: Widest edge, in vertices of growth order, for which the growth stays banded: a local scan
#: match a few poses back keeps it; a loop closure
#: (:data:`~graph_opt.core.growth.growth_order.LOOP_GAP` vertices back or more) ends it.
MAX_GROWTH_BAND = 8

Solve = Callable[[FloatArray], FloatArray]

# LAPACK's banded and tridiagonal factorizations and solves, called directly: a chain's solve
# takes about 0.1 ms, and scipy's checking wrappers around them cost a third as much again.
_PBTRF, _PBTRS, _PTTRF, _PTTRS = sla.get_lapack_funcs(
    ('pbtrf', 'pbtrs', 'pttrf', 'pttrs'), (np.zeros(1),)
)


@dataclass
class GrowthBand:
    """The lower band of a block Laplacian ``M`` in growth order, extended vertex by vertex.

    Parameters
    ----------
    block
        Block size ``b``.
    capacity
        Most vertices the graph will have (the band is preallocated).

    Notes
    -----
    Lower band storage, ``bands[i - j, j] = M[i, j]`` for ``0 <= i - j <= u``: an edge
    ``(a, c)``, ``a < c``, with block ``B`` adds ``B`` to the diagonal blocks of ``a`` and
    ``c`` and ``-B`` to block ``(c, a)`` (eq. 29 for ``Y``, eq. 11 for ``L_gamma``). Dropping
    the anchor's block (vertex 0) drops the band's first ``b`` columns, so ``M_r``'s band is a
    slice. :attr:`exceeded` turns true for good at the first edge wider than
    :data:`MAX_GROWTH_BAND` vertices.
    """

    block: int
    capacity: int
    width: int = 0
    exceeded: bool = False
    bands: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        b = self.block
        self.bands = np.zeros(((MAX_GROWTH_BAND + 1) * b, self.capacity * b))

    @property
    def half_bandwidth(self) -> int:
        """``u = (w + 1) b - 1`` of the edges added so far (scalar rows)."""
        return (self.width + 1) * self.block - 1

    def add_edges(self, edges: IntArray, blocks: FloatArray) -> None:
        """Add edges ``(a, c)`` with PSD ``blocks`` (``(m, b, b)``) to the band."""
        if self.exceeded or not len(edges):
            return
        low, high = edges.min(axis=1), edges.max(axis=1)
        keep = high > low  # a self-loop adds nothing to a Laplacian
        low, high, blocks = low[keep], high[keep], blocks[keep]
        if not low.size:
            return
        width = int((high - low).max())
        if width > MAX_GROWTH_BAND:
            self.exceeded = True
            return
        self.width = max(self.width, width)
        b = self.block
        i, j = np.divmod(np.arange(b * b), b)
        lower = i >= j
        flat = blocks.reshape(-1, b * b)
        for vertex in (low, high):
            rows = (i - j)[lower]
            cols = vertex[:, None] * b + j[lower]
            np.add.at(self.bands, (np.broadcast_to(rows, cols.shape), cols), flat[:, lower])
        rows = (high - low)[:, None] * b + (i - j)
        cols = low[:, None] * b + j
        np.add.at(self.bands, (rows, cols), -flat)

    def _slice(self, nodes: int, spectrum: Spectrum) -> FloatArray:
        """The band of ``M_r`` (anchored) or ``M`` (non-zero spectrum) of the first ``nodes``."""
        first = self.block if spectrum is Spectrum.ANCHORED else 0
        return self.bands[: self.half_bandwidth + 1, first : nodes * self.block]

    def gershgorin_bound(self, nodes: int, spectrum: Spectrum) -> float:
        """``nu >= lambda_max``: the largest absolute row sum of ``M_r`` (or ``M``)."""
        band = np.abs(self._slice(nodes, spectrum))
        if band.shape[1] == 0:
            return 0.0
        sums = band.sum(axis=0)
        for k in range(1, band.shape[0]):
            sums[k:] += band[k, :-k]
        return float(sums.max())

    def solver(self, nodes: int, spectrum: Spectrum, shift: float | None = None) -> Solve | None:
        """Solves with ``M_r`` (``shift`` None, anchored) or ``shift I - M``, banded Cholesky.

        ``None`` when the band was given up or the matrix is not numerically positive
        definite (a pivot below ``1e-13`` of its diagonal entry, the sparse factorizations'
        singular-pivot test).
        """
        if self.exceeded:
            return None
        band = np.asfortranarray(self._slice(nodes, spectrum))
        if shift is not None:
            band = -band
            band[0] += shift
        if band.shape[1] == 0:
            return None
        if band.shape[0] == 2 and band.shape[1] > 1:
            return _tridiagonal_solver(band)
        factor, info = _PBTRF(band, lower=1)
        if info != 0 or not np.all(factor[0] ** 2 > SINGULAR_PIVOT * np.maximum(band[0], 1e-300)):
            return None

        def solve(v: FloatArray) -> FloatArray:
            x, _ = _PBTRS(factor, v, lower=1)
            return np.asarray(x)

        return solve


def _tridiagonal_solver(band: FloatArray) -> Solve | None:
    """Solves with a tridiagonal matrix (a scalar chain) by ``L D L^T`` (``pttrf``/``pttrs``,
    a third of the banded routines' time); ``None`` unless every pivot is positive and above
    ``1e-13`` of its diagonal entry."""
    diagonal = np.array(band[0])
    pivots, multipliers, info = _PTTRF(diagonal, band[1, :-1])
    if info != 0 or not np.all(pivots > SINGULAR_PIVOT * np.maximum(diagonal, 1e-300)):
        return None

    def solve(v: FloatArray) -> FloatArray:
        x, _ = _PTTRS(pivots, multipliers, v)
        return np.asarray(x)

    return solve
