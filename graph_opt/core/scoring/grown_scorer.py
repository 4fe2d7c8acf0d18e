"""A graph grown by a few vertices, scored on its kept predecessor's factorization.

A SLAM node republishes its graph after every keyframe or two: a few new vertices and their
odometry and loop-closure edges, appended. When the previous graph's Laplacians are kept
(:mod:`~graph_opt.core.information.kept_laplacians`, factorizations included), the grown graph is
the predecessor bordered by ``k`` new vertices whose edges each have a new endpoint, exactly as a
candidate is (:mod:`~graph_opt.core.scoring.incremental`), and D and T of it and of its candidates
need no factorization of their own (:class:`GrownLaplacian`):

    log det L'_r = log det L_r + log det C + log det(I + G Z_TT),

and the block of ``L'^-1_r`` over any rows follows from one touched-set block of ``L_r^-1``
(:class:`~graph_opt.core.linalg.selected_inverse.PartialInverse`) by the block inverse of the
bordered matrix. A batch's candidates are then scored against the grown graph by the same
batched determinant-lemma stacks as on a factored one. After :data:`MAX_GROWTH_VERTICES` new
vertices (or :data:`MAX_GROWTH_EDGES` edges) since the predecessor, or for the criteria that
need solves (A, E, Ẽ), or (:class:`~graph_opt.core.scoring.candidates.CandidateScorer` decides)
when the graph's weights span more than ``INCREMENTAL_RANGE``, the graph is factored afresh and
becomes the next predecessor.

The values equal a factored graph's to rounding, not bit for bit: within ``1e-13`` relative
on the walks of ``test/core/test_grown_scorer.py``, and a batch's gains within ``7e-13`` of the
largest on city10000 (``benchmarks/growing.py``). A grown graph scored this way makes no
Laplacian of its own, so its predecessor stays the one kept until a graph is factored again.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg as sla

from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.information import kept_laplacians
from graph_opt.core.scoring.batched_extensions import (
    batch_subset,
    batched_traces,
    chunked_log_dets,
    d_of_log_dets,
)
from graph_opt.core.scoring.incremental import BorderedLaplacian, ExtensionScorer
from graph_opt.core.scoring.long_extensions import (
    LONG_NEW_VERTICES,
    MAX_HALF_BANDWIDTH,
    half_bandwidths,
)

#: Most vertices a graph may have grown by since its factored predecessor.
MAX_GROWTH_VERTICES = 32
#: Most edges the growth may have.
MAX_GROWTH_EDGES = 96
#: The criteria scored on a predecessor's factorization (the others need solves).
GROWN_CRITERIA = frozenset({Criterion.D, Criterion.T})


@dataclass
class GrownLaplacian(BorderedLaplacian):
    """``L'_r`` of a kept, factored scalar Laplacian ``base`` bordered by a growth.

    A :class:`~graph_opt.core.scoring.incremental.BorderedLaplacian` (the growth's vertices and
    edges, each edge with an endpoint at or above ``base.node_count``) whose ``Z_TT`` comes from
    ``inverse_entries``, the base's touched-set solves, and which also gives blocks of its inverse
    over any rows (:meth:`inverse_block`).
    """

    @cached_property
    def _c_inverse(self) -> FloatArray:
        p = self._pieces
        assert p is not None and p.c_factor is not None
        return np.asarray(sla.cho_solve(p.c_factor, np.eye(p.c.shape[0])))

    def inverse_block(self, rows: IntArray) -> FloatArray:
        """``(L'^-1_r)[rows, rows]`` (reduced indices of the grown graph).

        Notes
        -----
        With ``M = L_r + E_T G E_T^T`` the new vertices' Schur complement,
        ``M^-1 = L_r^-1 - L_r^-1 E_T W E_T^T L_r^-1`` (``W = (I + G Z_TT)^-1 G``), and the
        bordered inverse is ``[[M^-1, -M^-1 E_T F], [-F^T E_T^T M^-1, C^-1 + F^T M^-1_TT F]]``
        with ``F = B C^-1``: all from ``L_r^-1`` over the old rows and ``T``.
        """
        p = self._pieces
        assert p is not None and self.inverse_entries is not None
        touched, c_inv, f, w = p.touched, self._c_inverse, p.h.T, p.w
        first_new = self.base.node_count - 1
        old = rows < first_new
        union, where = np.unique(np.concatenate([rows[old], touched]), return_inverse=True)
        at_t = where[old.sum() :]
        z = self.inverse_entries(union)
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
    """The batch interface of :class:`~graph_opt.core.scoring.incremental.ExtensionScorer` for a
    grown graph, on its predecessor's factorization (criteria D and T).

    Long candidates (the banded or refactored route of
    :mod:`~graph_opt.core.scoring.long_extensions`) are scored as the predecessor's extension by
    the growth followed by the candidate.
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
        return not any(g.base.unresolved or g.degenerate for g in self.grown.values())

    def current(self) -> dict[Criterion, float]:
        """D and T of the grown graph."""
        return {c: g.criterion(c, self.spectrum) for c, g in self.grown.items()}

    def notes(self) -> list[str]:
        """What keeps a criterion of the grown graph from being certified, so far."""
        return list(dict.fromkeys(n for g in self.grown.values() for n in g.notes()))

    def prefetch(self, edges: IntArray) -> None:
        """Nothing to prefetch: D and T need no inverse columns."""

    def extended_batch(
        self,
        counts: IntArray,
        edges: IntArray,
        candidate: IntArray,
        weights: dict[Criterion, FloatArray],
        notes: list[str] | None = None,
    ) -> dict[Criterion, FloatArray]:
        """As :meth:`ExtensionScorer.extended_batch`, D and T of every extension of the grown
        graph (nothing to note: no eigensolver runs)."""
        n = self.node_count
        out: dict[Criterion, FloatArray] = {}
        long = counts > LONG_NEW_VERTICES
        if long.any():
            long &= half_bandwidths(n, counts, edges, candidate) <= MAX_HALF_BANDWIDTH
        short = np.flatnonzero(~long)
        for c, g in self.grown.items():
            w = weights[c]
            if c is Criterion.T:
                out[c] = batched_traces(g, self.spectrum, counts, edges, candidate, w)
                continue
            log_dets = np.empty(counts.size)
            everyone = short.size == counts.size
            # Only node_count and reduced_log_det of the base are read on the short route.
            log_dets[short] = chunked_log_dets(
                g.inverse_block,
                g,  # type: ignore[arg-type]
                *(
                    (counts, edges, candidate, w)
                    if everyone
                    else batch_subset(short, counts, edges, candidate, w)
                ),
            )
            if long.any():
                members = np.flatnonzero(long)
                log_dets[long] = self._long_log_dets(c, members, counts, edges, candidate, w)
            out[c] = d_of_log_dets(log_dets, n + counts, self.spectrum)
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
        counts, edges, candidate, w = batch_subset(members, counts, edges, candidate, w)
        total, m = counts.size, g.edges.shape[0]
        owner = np.concatenate([np.repeat(np.arange(total), m), candidate])
        order = np.argsort(owner, kind='stable')
        joined = np.vstack([np.tile(g.edges, (total, 1)), edges])[order]
        joined_w = np.concatenate([np.tile(g.weights, total), w])[order]
        base = self.inner.bases[criterion]
        return chunked_log_dets(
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
    kept = kept_laplacians.predecessor(node_count, edges, first)
    if kept is None:
        return None
    old, m = kept.node_count, kept.edges.shape[0]
    growth = edges[m:]
    if not (0 < node_count - old <= MAX_GROWTH_VERTICES and growth.shape[0] <= MAX_GROWTH_EDGES):
        return None
    if growth.size and not np.all(growth.max(axis=1) >= old):
        return None
    found = [kept_laplacians.find(old, kept.edges, weights[c][:m]) for c in criteria]
    if any(laplacian is None or laplacian.degenerate for laplacian in found):
        return None
    if not kept.connected or not kept_laplacians.connects_appended(
        old, node_count, growth, first[m:]
    ):
        return None
    inner = ExtensionScorer(old, kept.edges, {c: weights[c][:m] for c in criteria}, spectrum)
    grown = {
        c: GrownLaplacian(
            inner.bases[c], node_count - old, growth, weights[c][m:], inner.touched_block(c)
        )
        for c in criteria
    }
    return GrownScorer(inner, grown, spectrum)
