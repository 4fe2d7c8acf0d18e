"""Edge weights of a growing graph, computed only for the edges that changed.

A SLAM graph is republished whole on every update, but it only grows: new vertices and edges
are appended, the earlier edges' information stays as it was (in the local frame it does not
depend on the poses). The weights ``gamma_j = ||Phi_j||_p`` (paper eq. 41) of the edges both
graphs share at the start of their edge lists are therefore taken from the previous update,
and the rest only are computed (:func:`graph_edge_weights`).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np

from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.graph.pose_graph import FloatArray, PoseGraph
from graph_opt.core.information.fim import Frame
from graph_opt.core.information.laplacian import weight_sources

#: Updates remembered (the latest graphs of a node, or of a few callers taking turns).
_KEPT = 2
#: Edges above which a graph's information is not kept (its copy would cost more memory than
#: the weights save time: 72 MB for 10^6 edges of 3 x 3 blocks).
_MOST_EDGES = 500_000
_lock = threading.Lock()
_kept: list[tuple[Frame, FloatArray, dict[Criterion, FloatArray]]] = []


def shared_prefix(previous: FloatArray, information: FloatArray) -> int:
    """Number of leading edges whose information blocks are bitwise equal in both stacks.

    Examples
    --------
    >>> a = np.stack([np.eye(2), 2 * np.eye(2), 3 * np.eye(2)])
    >>> shared_prefix(a[:2], a), shared_prefix(a, a[[0, 2, 1]])
    (2, 1)
    """
    if previous.shape[1:] != information.shape[1:]:
        return 0
    m = min(previous.shape[0], information.shape[0])
    head, now = previous[:m], information[:m]
    if head.dtype == now.dtype == np.float64:
        # A growing graph's common case, every shared edge unchanged: compared as bits (a
        # third of the float comparison's time, which also reduces per block).
        if np.array_equal(head.view(np.uint64), now.view(np.uint64)):
            return m
    differ = np.any(previous[:m] != information[:m], axis=tuple(range(1, information.ndim)))
    first = np.flatnonzero(differ)
    return int(first[0]) if first.size else m


def graph_edge_weights(
    graph: PoseGraph, frame: Frame, criteria: Sequence[Criterion]
) -> dict[Criterion, FloatArray]:
    """``||Phi_j||_p`` of every edge of ``graph`` in ``frame`` for each criterion, as
    :func:`~graph_opt.core.information.laplacian.accurate_norms` (the weights every
    ``L_gamma`` is built with), reusing a recent graph's weights.

    Parameters
    ----------
    graph
        The pose graph (with poses, unless ``frame`` is local).
    frame
        The frame of the criteria.
    criteria
        The criteria ``p`` whose weights are wanted.

    Notes
    -----
    An edge's weight depends on its recorded block and, outside the local frame, on the pose
    of its ``from`` vertex (:func:`~graph_opt.core.information.laplacian.weight_sources`).
    The weights of the longest run of leading edges whose blocks and poses equal those of a
    graph seen in the same frame in one of the last :data:`_KEPT` calls are copied
    from it; the others are computed, unless each repeats the last copied one bit for bit (one
    information matrix on every edge), whose weight they take. The result is the same array as
    computed from scratch, bit for bit (the norm of a block depends on that block alone).
    """
    sources = weight_sources(graph, frame)
    source, rows = sources.source, sources.from_poses
    m = source.shape[0]
    key = source if rows is None else np.concatenate([source.reshape(m, -1), rows], axis=1)
    best, reused = 0, {}
    with _lock:
        for kept_frame, previous, weights in _kept:
            if previous.shape[0] <= best:
                continue  # its whole stack cannot share more than the best found
            shared = shared_prefix(previous, key) if kept_frame is frame else 0
            if shared > best:
                best, reused = shared, weights
    out: dict[Criterion, FloatArray] = {}
    fresh = [c for c in criteria if best == 0 or c not in reused]
    if fresh:
        out.update(sources.norms(fresh))
    grown = [c for c in criteria if c not in fresh]
    if grown:
        if _repeat_the_last(key, best):
            # A dataset's one information matrix on the new edges too: the last shared one's.
            found = {c: np.full(m - best, reused[c][best - 1]) for c in grown}
        else:
            found = sources.norms(grown, best)
        for c in grown:
            out[c] = np.concatenate([reused[c][:best], found[c]])
    if m <= _MOST_EDGES:
        with _lock:
            _kept.insert(0, (frame, key.copy(), {c: w.copy() for c, w in out.items()}))
            del _kept[_KEPT:]
    return {c: out[c] for c in criteria}


def _repeat_the_last(key: FloatArray, shared: int) -> bool:
    """Whether every row of ``key`` after the first ``shared`` is bitwise the ``shared``-th
    (a block and, outside the local frame, its pose: its weight is then that row's)."""
    if shared == 0 or key.dtype != np.float64 or shared >= key.shape[0]:
        return False
    rows = np.ascontiguousarray(key[shared - 1 :]).reshape(key.shape[0] - shared + 1, -1)
    bits = rows.view(np.uint64)
    return bool((bits[1:] == bits[0]).all())


def forget() -> None:
    """Drop the kept weights and Laplacians (:mod:`~graph_opt.core.information.kept_laplacians`):
    tests, and a caller that wants every weight and factorization computed afresh."""
    from graph_opt.core.information import kept_laplacians

    with _lock:
        _kept.clear()
    kept_laplacians.forget()
