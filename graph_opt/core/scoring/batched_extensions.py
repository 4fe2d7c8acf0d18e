"""D and T of a whole batch of a graph's extensions at once, from one touched-set block.

The formulas are :mod:`graph_opt.core.scoring.incremental`'s (its module notes): T in closed form
(:func:`batched_traces`), ``log det L'_r`` by the matrix determinant lemma over a stack of
small matrices, one per extension, padded to one shape and sent to one batched ``slogdet``
(:func:`stacked_log_dets`), in chunks of bounded memory, long extensions through
:mod:`graph_opt.core.scoring.long_extensions` (:func:`chunked_log_dets`). Both the factored graph's
scorer (:class:`~graph_opt.core.scoring.incremental.ExtensionScorer`) and the grown graph's
(:class:`~graph_opt.core.scoring.grown_scorer.GrownScorer`) use them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from graph_opt.core.base.kiefer import Spectrum
from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.linalg.gauged import BlockLaplacian
from graph_opt.core.linalg.gauged_operator import GaugedOperator
from graph_opt.core.scoring.long_extensions import (
    LONG_NEW_VERTICES,
    MAX_HALF_BANDWIDTH,
    half_bandwidths,
    long_log_dets,
)


def batched_traces(
    base: GaugedOperator,
    spectrum: Spectrum,
    counts: IntArray,
    edges: IntArray,
    candidate: IntArray,
    w: FloatArray,
) -> FloatArray:
    """T of every extension of ``base`` (block 1): its trace plus the new weights at their
    non-anchor ends (both ends for ``NONZERO``), over ``n + k - 1``."""
    ends = 2.0 * w
    if spectrum is Spectrum.ANCHORED:
        ends = w * (edges != 0).sum(axis=1)
    added = np.bincount(candidate, weights=ends, minlength=counts.size)
    return (base.trace(spectrum) + added) / (base.node_count + counts - 1)


def d_of_log_dets(log_dets: FloatArray, node_counts: IntArray, spectrum: Spectrum) -> FloatArray:
    """D of graphs of ``node_counts`` vertices from ``log det L'_r`` (NONZERO: ``n det L'_r``)."""
    if spectrum is Spectrum.NONZERO:
        log_dets = log_dets + np.log(node_counts)
    return np.exp(log_dets / (node_counts - 1))


#: Most entries of the padded stacks of one chunk of a batch (``P k_max^2``): a batch with
#: long candidates is split, shortest first, so memory stays bounded.
_STACK_ENTRIES = 2_000_000


def chunked_log_dets(
    inverse_block: Callable[[IntArray], FloatArray],
    base: BlockLaplacian,
    counts: IntArray,
    edges: IntArray,
    candidate: IntArray,
    weights: FloatArray,
) -> FloatArray:
    """``log det L'_r`` of every extension: long ones by :func:`long_log_dets`, the others by
    :func:`stacked_log_dets` over chunks of similar ``k`` that fit :data:`_STACK_ENTRIES`.

    Long: more than :data:`~graph_opt.core.scoring.long_extensions.LONG_NEW_VERTICES` new vertices
    whose own edges keep within :data:`~graph_opt.core.scoring.long_extensions.MAX_HALF_BANDWIDTH`.
    """
    total = counts.size
    out = np.empty(total)
    if total == 0:
        return out
    chain = pendant_chains(base.node_count, counts, edges, candidate)
    if chain.any():
        with np.errstate(divide='ignore'):  # a zero weight: a singular L'_r, -inf
            sums = np.bincount(candidate, weights=np.log(weights), minlength=total)
        out[chain] = base.reduced_log_det() + sums[chain]
    long = ~chain & (counts > LONG_NEW_VERTICES)
    if long.any():
        long &= half_bandwidths(base.node_count, counts, edges, candidate) <= MAX_HALF_BANDWIDTH
    if long.any():
        members = np.flatnonzero(long)
        out[members] = long_log_dets(
            inverse_block, base, *batch_subset(members, counts, edges, candidate, weights)
        )
    rest = np.flatnonzero(~long & ~chain)
    order = rest[np.argsort(counts[rest], kind='stable')]
    start = 0
    while start < order.size:
        # (members) x k^2 grows along the order: when the last fits, all the rest do
        stop = order.size
        if (stop - start) * int(counts[order[-1]]) ** 2 > _STACK_ENTRIES:
            stop = start + 1
            while (
                stop < order.size
                and (stop + 1 - start) * int(counts[order[stop]]) ** 2 <= _STACK_ENTRIES
            ):
                stop += 1
        members = order[start:stop]
        whole = members.size == total and bool(np.all(members == np.arange(total)))
        out[members] = stacked_log_dets(
            inverse_block,
            base,
            *(
                (counts, edges, candidate, weights)
                if whole
                else batch_subset(members, counts, edges, candidate, weights)
            ),
        )
        start = stop
    return out


def pendant_chains(
    node_count: int, counts: IntArray, edges: IntArray, candidate: IntArray
) -> np.ndarray:
    """Which extensions are a path of new vertices hung from one old vertex by one edge.

    Their ``log det L'_r`` is ``log det L_r`` plus the sum of their edges' ``log gamma_j``:
    the new vertices' block is the reduced Laplacian of a tree grounded at that old vertex,
    whose determinant is the product of the tree's weights (matrix-tree theorem), and the
    Schur complement of a tree onto its one old vertex is zero, so ``L_r`` is unchanged. No
    inverse entry is needed (an odometry chain without loop closures).
    """
    total = counts.size
    inner = (edges >= node_count).all(axis=1)
    per = np.bincount(candidate, minlength=total)
    mixed = per - np.bincount(candidate[inner], minlength=total)
    a, b = edges[inner, 0], edges[inner, 1]
    steps = np.abs(a - b) == 1
    owner = candidate[inner][steps]
    stepped = np.bincount(owner, minlength=total)
    # The distinct upper ends of each extension's steps: counted on a (P, width) table, or
    # sorted when that table would be far larger than the steps (a few very long extensions).
    top = np.maximum(a, b)[steps] - node_count
    width = int(top.max()) + 1 if top.size else 1
    keys = owner * width + top
    if total * width <= max(1 << 16, 8 * keys.size):
        seen = np.bincount(keys, minlength=total * width).reshape(total, width)
        distinct = np.count_nonzero(seen, axis=1)
    else:
        distinct = np.bincount(np.unique(keys) // width, minlength=total)
    return (per == counts) & (mixed == 1) & (stepped == counts - 1) & (distinct == counts - 1)


def batch_subset(
    members: IntArray,
    counts: IntArray,
    edges: IntArray,
    candidate: IntArray,
    weights: FloatArray,
) -> tuple[IntArray, IntArray, IntArray, FloatArray]:
    """The extensions ``members`` of a batch, renumbered ``0 .. len(members) - 1``."""
    renumber = np.full(counts.size, -1)
    renumber[members] = np.arange(members.size)
    mine = renumber[candidate] >= 0
    return counts[members], edges[mine], renumber[candidate[mine]], weights[mine]


def stacked_log_dets(
    inverse_block: Callable[[IntArray], FloatArray],
    base: BlockLaplacian,
    counts: IntArray,
    edges: IntArray,
    candidate: IntArray,
    weights: FloatArray,
) -> FloatArray:
    """``log det L'_r`` of every extension (block 1; ``-inf`` where it is singular).

    Notes
    -----
    As :class:`~graph_opt.core.scoring.incremental.BorderedLaplacian`,
    ``log det L'_r = log det L_r + log det C + log det(I + Z_TT G)`` with
    ``G = Delta - B C^-1 B^T`` (matrix determinant lemma). The last two terms are
    one determinant, of the ``(k + t)`` square matrix

        K = [[C, B^T], [Z_TT B, I + Z_TT Delta]],   det K = det C det(I + Z_TT G)

    (Schur complement of ``C``), so no ``C^-1`` is formed. ``C`` is PSD, so ``det K > 0``
    exactly when ``C`` and ``I + Z_TT G`` are both non-singular with a positive product, as
    the per-extension path requires. Every extension's ``K`` is padded to the batch's largest
    ``k`` and ``t`` with identity rows and columns (which change no determinant) and the stack
    goes to one batched ``slogdet``. ``Z_TT`` comes from one block ``(L_r^-1)[U, U]`` over the
    union ``U`` of the touched sets.
    """
    n = base.node_count
    total = counts.size
    k_max = int(counts.max()) if total else 0
    new_end = edges >= n
    inner = new_end.all(axis=1)
    mixed = ~inner
    mi, mw = candidate[mixed], weights[mixed]
    new_side = np.where(new_end[mixed, 0], edges[mixed, 0], edges[mixed, 1]) - n
    old_side = np.where(new_end[mixed, 0], edges[mixed, 1], edges[mixed, 0])
    keep = old_side != 0
    keys, where = np.unique(mi[keep] * n + old_side[keep], return_inverse=True)
    owner = keys // n
    touched = keys % n - 1
    starts = np.searchsorted(owner, np.arange(total))
    local = np.arange(keys.size) - starts[owner]
    t_max = int(local.max()) + 1 if keys.size else 0
    size = k_max + t_max
    k = np.zeros((total, size, size))
    padded = np.concatenate(
        [np.arange(k_max)[None, :] >= counts[:, None], np.ones((total, t_max), dtype=bool)],
        axis=1,
    )
    k[:, np.arange(size), np.arange(size)] = padded
    flat = k.reshape(-1)
    stride = size * size
    ci, a, b, w = candidate[inner], edges[inner, 0] - n, edges[inner, 1] - n, weights[inner]
    for rows, cols, sign in ((a, a, 1.0), (b, b, 1.0), (a, b, -1.0), (b, a, -1.0)):
        np.add.at(flat, ci * stride + rows * size + cols, sign * w)
    np.add.at(flat, mi * stride + new_side * (size + 1), mw)
    if t_max:
        row, column = owner[where], local[where]
        delta = np.zeros((total, t_max))
        np.add.at(delta, (row, column), mw[keep])
        border = np.zeros((total, t_max, k_max))
        np.add.at(border, (row, column, new_side[keep]), -mw[keep])
        union, position = np.unique(touched, return_inverse=True)
        z = np.zeros((union.size + 1, union.size + 1))
        z[: union.size, : union.size] = inverse_block(union)
        index = np.full((total, t_max), union.size)
        index[owner, local] = position
        z_tt = z[index[:, :, None], index[:, None, :]]
        k[:, :k_max, k_max:] = np.swapaxes(border, 1, 2)
        k[:, k_max:, :k_max] = z_tt @ border
        k[:, k_max:, k_max:] += z_tt * delta[:, None, :]
    sign, log_det = np.linalg.slogdet(k)
    log_det = np.where((sign > 0) & np.isfinite(log_det), log_det, -np.inf)
    return base.reduced_log_det() + log_det
