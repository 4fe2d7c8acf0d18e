"""``log det`` of long extensions of a graph: a new chain eliminated through its band.

:func:`graph_opt.core.scoring.incremental.ExtensionScorer.extended_batch` takes D of every
candidate's expected graph from ``log det L'_r = log det L_r + log det K`` with the ``(k + t)``
square ``K = [[C, B^T], [Z_TT B, I + Z_TT Delta]]`` (``k`` new vertices, ``t`` touched old ones;
see :mod:`graph_opt.core.scoring.incremental`), stacked dense for the whole batch. That costs ``(k
+ t)^3`` per candidate (every candidate padded to the batch's largest), which for a path of ~400
new vertices outweighs refactoring the whole expected graph. A candidate's new vertices are a chain
(odometry ``i -> i + 1``) with loop closures to old vertices, so ``C`` is banded; this module
scores such *long* extensions by one of two exact routes, whichever is predicted cheaper
(:class:`LongRoute`):

* ``BANDED``: ``log det C`` and ``H = C^-1 B^T`` from a banded Cholesky factorization of ``C``
  (``O(k w^2 + k t w)`` for half-bandwidth ``w``), then the Schur complement
  ``G = Delta - B H`` (``t x t``) and ``log det(I + Z_TT G)``: ``O(t^3)``, not ``(k + t)^3``.
* ``REBUILD``: the reduced Laplacian of the expected graph assembled sparse from the current
  one and factored (:class:`~graph_opt.core.linalg.block_factor.Factor`, AMD): ``O(nnz(L'))``-ish,
  independent of ``t``, and the cheaper one when a path runs along many visited vertices of a
  small graph.

``det L'_r`` is the weighted spanning-tree count of the expected graph (paper eq. 14-15), so
D (the Kiefer mean with ``p = 0``, paper eq. 2-7) is ``exp(log det L'_r / N)``.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray

from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.linalg.block_factor import _SINGULAR_PIVOT as SINGULAR_PIVOT
from graph_opt.core.linalg.block_factor import Factor
from graph_opt.core.linalg.gauged import BlockLaplacian
from graph_opt.core.linalg.ordering import Ordering

#: Extensions with more new vertices than this are *long*: scored here, not in the padded
#: dense stack of :func:`graph_opt.core.scoring.batched_extensions.stacked_log_dets` (whose
#: ``(k + t)^3`` is below either route's per-candidate overhead of about 1 ms for short ones;
#: at 64 the two routes cost the same on M3500, ``benchmarks/long_extensions.py``).
LONG_NEW_VERTICES = 64
#: Largest half-bandwidth ``w = max |a - b|`` over the edges among new vertices for which the
#: ``BANDED`` route is considered (a chain has 1).
MAX_HALF_BANDWIDTH = 8
#: ``BANDED`` is taken when its predicted flops ``t^3`` are at most this many times the
#: ``REBUILD``'s predicted work, the non-zeros of the current graph's factor plus ``k``
#: (dense LAPACK flops are this much cheaper than the sparse factorization's scalar work; the
#: two routes cost alike near ratios 35-100 on MITb's and M3500's explore decisions,
#: ``benchmarks/long_extensions.py``, docs/performance.md).
BANDED_WORK_RATIO = 50.0


class LongRoute(enum.Enum):
    """How a long extension's ``log det`` is computed (see the module notes)."""

    BANDED = 'banded'
    REBUILD = 'rebuild'


def half_bandwidths(
    node_count: int, counts: IntArray, edges: IntArray, candidate: IntArray
) -> IntArray:
    """``(P,)`` largest ``|a - b|`` over each extension's edges between new vertices."""
    inner = (edges >= node_count).all(axis=1)
    width = np.zeros(counts.size, dtype=np.int64)
    np.maximum.at(width, candidate[inner], np.abs(edges[inner, 0] - edges[inner, 1]))
    return width


def choose_route(base: BlockLaplacian, new_count: int, touched: int) -> LongRoute:
    """The cheaper route by predicted work: ``t^3`` against ``BANDED_WORK_RATIO (nnz + k)``."""
    lu = base.factor.lu
    factor_entries = base.size if lu is None else int(lu.L.nnz)
    rebuild = BANDED_WORK_RATIO * (factor_entries + new_count)
    return LongRoute.BANDED if float(touched) ** 3 <= rebuild else LongRoute.REBUILD


def long_log_dets(
    inverse_block: Callable[[IntArray], FloatArray],
    base: BlockLaplacian,
    counts: IntArray,
    edges: IntArray,
    candidate: IntArray,
    weights: FloatArray,
    route: LongRoute | None = None,
) -> FloatArray:
    """``log det L'_r`` of every extension (block 1; ``-inf`` where it is singular).

    Parameters
    ----------
    inverse_block
        ``rows -> (L_r^-1)[rows, rows]`` of ``base`` (reduced rows).
    base
        The current graph's weighted Laplacian, not degenerate.
    counts, edges, candidate, weights
        As :meth:`~graph_opt.core.scoring.incremental.ExtensionScorer.extended_batch`, for block 1.
    route
        Force a route (tests, benchmarks); ``None`` chooses per candidate
        (:func:`choose_route`).

    Notes
    -----
    Both routes are exact: ``BANDED`` evaluates the same determinant identity as the dense
    stack, ``det K = det C det(I + Z_TT G)`` with ``G = Delta - B C^-1 B^T`` (the Schur
    complement of ``C``; matrix determinant lemma), with ``C`` factored in its band;
    ``REBUILD`` factors ``L'_r`` itself. A singular ``C`` makes ``L'_r`` singular (a null
    vector ``v`` of ``C`` is constant on new vertices without loop closures, and ``[0, v]``
    is one of ``L'_r``), so both routes give ``-inf`` for it, with the rebuild's test of a
    pivot (:class:`~graph_opt.core.linalg.block_factor.Factor`). ``(L_r^-1)[U, U]`` is taken once
    for the union ``U`` of the ``BANDED`` candidates' touched vertices.
    """
    n = base.node_count
    total = counts.size
    new_end = edges >= n
    inner: NDArray[np.bool_] = np.asarray(new_end.all(axis=1))
    new_side = np.where(new_end[:, 0], edges[:, 0], edges[:, 1]) - n
    old_side = np.where(new_end[:, 0], edges[:, 1], edges[:, 0])
    touching = ~inner & (old_side != 0)
    pairs = np.unique(candidate[touching] * n + old_side[touching])
    touched = np.bincount(pairs // n, minlength=total)
    routes = [
        route if route is not None else choose_route(base, int(counts[i]), int(touched[i]))
        for i in range(total)
    ]
    banded = np.array([r is LongRoute.BANDED for r in routes], dtype=bool)
    in_band = touching & banded[candidate]
    union, position = np.unique(old_side[in_band] - 1, return_inverse=True)
    z = inverse_block(union) if union.size else np.zeros((0, 0))
    slot = np.full(edges.shape[0], -1)
    slot[in_band] = position
    offsets = np.concatenate([[0], np.cumsum(np.bincount(candidate, minlength=total))])
    order = np.argsort(candidate, kind='stable')
    out = np.empty(total)
    for i in range(total):
        rows = order[offsets[i] : offsets[i + 1]]
        if not banded[i]:
            out[i] = _rebuilt_log_det(base, int(counts[i]), edges[rows], weights[rows])
            continue
        own, mixed = rows[inner[rows]], rows[~inner[rows]]
        value = _banded_log_det(
            int(counts[i]),
            edges[own] - n,
            weights[own],
            new_side[mixed],
            slot[mixed],
            weights[mixed],
            z,
        )
        out[i] = base.reduced_log_det() + value
    return out


def _banded_log_det(
    k: int,
    own: IntArray,
    own_weights: FloatArray,
    new_side: IntArray,
    slot: IntArray,
    mixed_weights: FloatArray,
    z: FloatArray,
) -> float:
    """``log det C + log det(I + Z_TT G)`` of one extension (``-inf`` if ``C`` is singular).

    ``own``: edges among the new vertices (local indices ``0 .. k - 1``); ``new_side`` and
    ``slot``: each edge to an old vertex, its new end and its old end's row in ``z`` (-1 for
    the anchor, which only adds to ``C``'s diagonal). ``-inf`` when ``det(I + Z_TT G) <= 0``,
    as the dense stack.
    """
    keep = own[:, 0] != own[:, 1]  # a self-loop adds nothing to a Laplacian
    own, own_weights = own[keep], own_weights[keep]
    low, high = own.min(axis=1), own.max(axis=1)
    bands = np.zeros((int((high - low).max()) + 1 if low.size else 1, k))
    np.add.at(bands[0], own[:, 0], own_weights)
    np.add.at(bands[0], own[:, 1], own_weights)
    np.add.at(bands[0], new_side, mixed_weights)
    np.add.at(bands, (high - low, low), -own_weights)
    try:
        factor = sla.cholesky_banded(bands, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return -math.inf
    if not np.all(factor[0] ** 2 > SINGULAR_PIVOT * np.maximum(bands[0], 1e-300)):
        return -math.inf
    log_det_c = 2.0 * float(np.log(factor[0]).sum())
    old = slot >= 0
    if not old.any():
        return log_det_c
    rows, local = np.unique(slot[old], return_inverse=True)
    t = rows.size
    border = sp.csr_matrix((-mixed_weights[old], (local, new_side[old])), shape=(t, k))
    delta = np.bincount(local, weights=mixed_weights[old], minlength=t)
    h = sla.cho_solve_banded((factor, True), border.T.toarray(), check_finite=False)
    g = np.diag(delta) - border @ h
    sign, log_det_core = np.linalg.slogdet(np.eye(t) + z[np.ix_(rows, rows)] @ g)
    if sign <= 0 or not math.isfinite(log_det_core):
        return -math.inf
    return log_det_c + float(log_det_core)


def _rebuilt_log_det(base: BlockLaplacian, k: int, edges: IntArray, weights: FloatArray) -> float:
    """``log det L'_r`` of one extension from a sparse factorization of ``L'_r`` itself."""
    size = base.size + k
    ends = edges - 1  # reduced indices; the anchor's row and column are dropped
    a, b = ends[:, 0], ends[:, 1]
    rows = np.concatenate([a, b, a, b])
    cols = np.concatenate([a, b, b, a])
    data = np.concatenate([weights, weights, -weights, -weights])
    keep = (rows >= 0) & (cols >= 0)
    current = base.reduced.tocoo()
    matrix = sp.csc_matrix(
        (
            np.concatenate([current.data, data[keep]]),
            (np.concatenate([current.row, rows[keep]]), np.concatenate([current.col, cols[keep]])),
        ),
        shape=(size, size),
    )
    return Factor(matrix, ordering=Ordering.AMD).log_det
