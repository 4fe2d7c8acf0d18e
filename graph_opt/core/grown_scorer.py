"""A graph grown by a few vertices, scored on its kept predecessor's factorization.

A SLAM node republishes its graph after every keyframe or two: a few new vertices and their
odometry and loop-closure edges, appended. When the previous graph's Laplacians are kept
(:mod:`~graph_opt.core.kept_laplacians`, factorizations included), the grown graph is the
predecessor bordered by ``k`` new vertices whose edges each have a new endpoint, exactly as a
candidate is (:mod:`~graph_opt.core.incremental`), and D and T of it and of its candidates need
no factorization of their own (:class:`GrownLaplacian`):

    log det L'_r = log det L_r + log det C + log det(I + G Z_TT),

and the block of ``L'^-1_r`` over any rows follows from one touched-set block of ``L_r^-1``
(:class:`~graph_opt.core.selected_inverse.PartialInverse`) by the block inverse of the
bordered matrix. A batch's candidates are then scored against the grown graph by the same
batched determinant-lemma stacks as on a factored one. After :data:`MAX_GROWTH_VERTICES` new
vertices (or :data:`MAX_GROWTH_EDGES` edges) since the predecessor, or for the criteria that
need solves (A, E, Ẽ), or (:class:`~graph_opt.core.candidates.CandidateScorer` decides) when
the graph's weights span more than ``INCREMENTAL_RANGE``, the graph is factored afresh and
becomes the next predecessor.

The values equal a factored graph's to rounding, not bit for bit: within ``1e-13`` relative
on the walks of ``test/core/test_grown_scorer.py``, and a batch's gains within ``7e-13`` of the
largest on city10000 (``benchmarks/growing.py``). A grown graph scored this way makes no
Laplacian of its own, so its predecessor stays the one kept until a graph is factored again.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from graph_opt.core import kept_laplacians
from graph_opt.core.criteria import Criterion, Spectrum
from graph_opt.core.gauged import BlockLaplacian
from graph_opt.core.incremental import (
    ExtensionScorer,
    _chunked_log_dets,
    _Pieces,
    _subset,
)
from graph_opt.core.long_extensions import LONG_NEW_VERTICES, MAX_HALF_BANDWIDTH, half_bandwidths
from graph_opt.core.pose_graph import FloatArray, IntArray

#: Most vertices a graph may have grown by since its factored predecessor.
MAX_GROWTH_VERTICES = 32
#: Most edges the growth may have.
MAX_GROWTH_EDGES = 96
#: The criteria scored on a predecessor's factorization (the others need solves).
GROWN_CRITERIA = frozenset({Criterion.D, Criterion.T})


@dataclass
class GrownLaplacian:
    """``L'_r`` of a kept, factored scalar Laplacian ``base`` bordered by a growth.

    Parameters
    ----------
    base
        The predecessor's Laplacian (factored, not degenerate).
    base_block
        ``rows -> (L_r^-1)[rows, rows]`` of ``base`` (its touched-set solves).
    new_count, edges, weights
        The growth: new vertices and their edges (grown graph's indices, each with an endpoint
        at or above ``base.node_count``), with weights.
    """

    base: BlockLaplacian
    base_block: Callable[[IntArray], FloatArray]
    new_count: int
    edges: IntArray
    weights: FloatArray
    _pieces: tuple[IntArray, FloatArray, FloatArray, FloatArray] | None = field(
        default=None, init=False, repr=False
    )
    log_det: float = field(default=-math.inf, init=False)

    def __post_init__(self) -> None:
        s = _Pieces.structure(
            self.base, self.new_count, self.edges, self.weights.reshape(-1, 1, 1)
        )
        try:
            c_inverse = np.linalg.inv(np.linalg.cholesky(s.c))
        except np.linalg.LinAlgError:
            return
        c_inv = c_inverse.T @ c_inverse
        f = s.b @ c_inv  # B C^-1, (t, k)
        g = s.delta - f @ s.b.T
        z_tt = self.base_block(s.touched) if s.touched.size else np.zeros((0, 0))
        core = np.eye(s.touched.size) + g @ z_tt
        sign, log_det_core = np.linalg.slogdet(core) if s.touched.size else (1.0, 0.0)
        if sign <= 0 or not math.isfinite(log_det_core):
            return
        w = np.linalg.solve(core, g) if s.touched.size else np.zeros((0, 0))
        w = 0.5 * (w + w.T)
        log_det_c = -2.0 * float(np.log(np.abs(np.diag(c_inverse))).sum())
        self.log_det = self.base.reduced_log_det() + log_det_c + float(log_det_core)
        self._pieces = (s.touched, c_inv, f, w)

    @property
    def node_count(self) -> int:
        """Vertices of the grown graph."""
        return self.base.node_count + self.new_count

    @property
    def degenerate(self) -> bool:
        """Whether the grown matrix is singular (it is then factored instead)."""
        return self._pieces is None

    def reduced_log_det(self) -> float:
        """``log det L'_r``."""
        return self.log_det

    def trace(self, spectrum: Spectrum) -> float:
        """``tr L'_r`` (or ``tr L'``)."""
        joins = self.edges[:, 0] != self.edges[:, 1]
        ends = 2.0 if spectrum is Spectrum.NONZERO else (self.edges[joins] != 0).sum(axis=1)
        return self.base.trace(spectrum) + float(np.sum(ends * self.weights[joins]))

    def block(self, rows: IntArray) -> FloatArray:
        """``(L'^-1_r)[rows, rows]`` (reduced indices of the grown graph).

        Notes
        -----
        With ``M = L_r + E_T G E_T^T`` the new vertices' Schur complement,
        ``M^-1 = L_r^-1 - L_r^-1 E_T W E_T^T L_r^-1`` (``W = (I + G Z_TT)^-1 G``), and the
        bordered inverse is ``[[M^-1, -M^-1 E_T F], [-F^T E_T^T M^-1, C^-1 + F^T M^-1_TT F]]``
        with ``F = B C^-1``: all from ``L_r^-1`` over the old rows and ``T``.
        """
        assert self._pieces is not None
        touched, c_inv, f, w = self._pieces
        first_new = self.base.node_count - 1
        old = rows < first_new
        union, where = np.unique(np.concatenate([rows[old], touched]), return_inverse=True)
        at_t = where[old.sum() :]
        z = self.base_block(union)
        z_t = z[:, at_t]
        m_inv = z - z_t @ w @ z_t.T
        m_t = m_inv[:, at_t]
        m_tt = m_t[at_t]
        new = rows[~old] - first_new
        size = rows.size
        out = np.empty((size, size))
        o = np.flatnonzero(old)
        n = np.flatnonzero(~old)
        at_rows = where[: o.size]
        out[np.ix_(o, o)] = m_inv[np.ix_(at_rows, at_rows)]
        cross = -(m_t[at_rows] @ f[:, new])
        out[np.ix_(o, n)] = cross
        out[np.ix_(n, o)] = cross.T
        out[np.ix_(n, n)] = c_inv[np.ix_(new, new)] + f[:, new].T @ m_tt @ f[:, new]
        return out


@dataclass
class GrownScorer:
    """The batch interface of :class:`~graph_opt.core.incremental.ExtensionScorer` for a grown
    graph, on its predecessor's factorization (criteria D and T).

    Long candidates (the banded or refactored route of
    :mod:`~graph_opt.core.long_extensions`) are scored as the predecessor's extension by the
    growth followed by the candidate.
    """

    inner: ExtensionScorer
    grown: dict[Criterion, GrownLaplacian]
    spectrum: Spectrum

    @property
    def node_count(self) -> int:
        """Vertices of the grown graph."""
        return next(iter(self.grown.values())).node_count

    def is_connected(self) -> bool:
        """Whether the grown matrices are non-singular (the graph is connected: checked when
        it was made)."""
        return not any(g.degenerate for g in self.grown.values())

    def current(self) -> dict[Criterion, float]:
        """D and T of the grown graph."""
        n = self.node_count
        out: dict[Criterion, float] = {}
        for c, g in self.grown.items():
            if c is Criterion.T:
                out[c] = g.trace(self.spectrum) / (n - 1)
            else:
                extra = math.log(n) if self.spectrum is Spectrum.NONZERO else 0.0
                out[c] = math.exp((g.reduced_log_det() + extra) / (n - 1))
        return out

    def prefetch(self, edges: IntArray) -> None:
        """Nothing to prefetch: D and T need no inverse columns."""

    def extended_batch(
        self,
        counts: IntArray,
        edges: IntArray,
        candidate: IntArray,
        weights: dict[Criterion, FloatArray],
    ) -> dict[Criterion, FloatArray]:
        """As :meth:`ExtensionScorer.extended_batch`, D and T of every extension of the grown
        graph."""
        n = self.node_count
        out: dict[Criterion, FloatArray] = {}
        long = (counts > LONG_NEW_VERTICES) & (
            half_bandwidths(n, counts, edges, candidate) <= MAX_HALF_BANDWIDTH
        )
        short = np.flatnonzero(~long)
        for c, g in self.grown.items():
            w = weights[c]
            if c is Criterion.T:
                ends = 2.0 * w
                if self.spectrum is Spectrum.ANCHORED:
                    ends = w * (edges != 0).sum(axis=1)
                added = np.bincount(candidate, weights=ends, minlength=counts.size)
                out[c] = (g.trace(self.spectrum) + added) / (n + counts - 1)
                continue
            log_dets = np.empty(counts.size)
            # Only node_count and reduced_log_det of the base are read on the short route.
            log_dets[short] = _chunked_log_dets(
                g.block,
                g,  # type: ignore[arg-type]
                *_subset(short, counts, edges, candidate, w),
            )
            if long.any():
                members = np.flatnonzero(long)
                log_dets[long] = self._long_log_dets(c, members, counts, edges, candidate, w)
            if self.spectrum is Spectrum.NONZERO:
                log_dets = log_dets + np.log(n + counts)
            out[c] = np.exp(log_dets / (n + counts - 1))
        return out

    def _long_log_dets(
        self,
        criterion: Criterion,
        members: IntArray,
        counts: IntArray,
        edges: IntArray,
        candidate: IntArray,
        w: FloatArray,
    ) -> FloatArray:
        """``log det`` of long extensions: the predecessor's, by the growth then the candidate."""
        g = self.grown[criterion]
        counts, edges, candidate, w = _subset(members, counts, edges, candidate, w)
        total, m = counts.size, g.edges.shape[0]
        owner = np.concatenate([np.repeat(np.arange(total), m), candidate])
        order = np.argsort(owner, kind='stable')
        joined = np.vstack([np.tile(g.edges, (total, 1)), edges])[order]
        joined_w = np.concatenate([np.tile(g.weights, total), w])[order]
        base = self.inner.bases[criterion]
        return _chunked_log_dets(
            self.inner.touched_block(criterion),
            base,
            counts + g.new_count,
            joined,
            owner[order],
            joined_w,
        )


def grown_scorer(
    node_count: int,
    edges: IntArray,
    weights: dict[Criterion, FloatArray],
    spectrum: Spectrum,
) -> GrownScorer | None:
    """A :class:`GrownScorer` when the criteria are D and T and a kept graph is this one's
    predecessor: the same first edges with the same weights for every criterion, at most
    :data:`MAX_GROWTH_VERTICES` vertices and :data:`MAX_GROWTH_EDGES` edges fewer, every
    further edge with an endpoint among the new vertices, Laplacians factored accurately.
    ``None`` otherwise (the graph is then factored)."""
    criteria = list(weights)
    if not set(criteria) <= GROWN_CRITERIA:
        return None
    first = weights[criteria[0]]
    for kept in kept_laplacians.kept():
        old, m = kept.node_count, kept.edges.shape[0]
        grown_by, added = node_count - old, edges.shape[0] - m
        if not (0 < grown_by <= MAX_GROWTH_VERTICES and 0 <= added <= MAX_GROWTH_EDGES):
            continue
        if not (
            np.array_equal(kept.edges, edges[:m])
            and np.array_equal(kept.blocks[:, 0, 0], first[:m])
        ):
            continue
        growth = edges[m:]
        if growth.size and not np.all(growth.max(axis=1) >= old):
            continue
        found = [kept_laplacians.find(old, kept.edges, weights[c][:m]) for c in criteria]
        if any(laplacian is None or laplacian.degenerate for laplacian in found):
            continue
        if not kept.connected or not kept_laplacians.connects_appended(
            old, node_count, growth, first[m:]
        ):
            return None
        inner = ExtensionScorer(old, kept.edges, {c: weights[c][:m] for c in criteria}, spectrum)
        grown = {
            c: GrownLaplacian(
                inner.bases[c], inner.touched_block(c), grown_by, growth, weights[c][m:]
            )
            for c in criteria
        }
        return GrownScorer(inner, grown, spectrum)
    return None
