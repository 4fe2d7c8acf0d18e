"""Scalar Laplacians of a growing graph's recent updates: reused whole, or extended.

A node's graph is republished whole on every update, and between two updates it either stays
as it was (the poses were re-optimized; in the local frame the edges' information, so the
weights and ``L_gamma``, do not depend on them) or grows by appended vertices and edges.
:func:`kept_laplacian` returns the :class:`~graph_opt.core.linalg.gauged.BlockLaplacian` of one of
the scalar Laplacians it made for the last :data:`_KEPT_GRAPHS` graphs when the new one is the same
(same vertex count, edges and weights, bit for bit): its factorization, probe solve and criteria
come with it, so a republished graph costs no factorization. When the new graph only appended
vertices, and edges whose entries of ``L_r`` fall in the new vertices' columns (or on the
diagonal), the upper triangle that ``qdldl`` factors is extended from the kept one
(:func:`extended_reduced_upper`) instead of assembled again; the ordering and factorization are
computed afresh (``qdldl`` takes no permutation). When only the weights changed (the same vertices
and edges: information re-estimated, or a pose-dependent frame), the new factor takes over the kept
one's AMD order and symbolic analysis and redoes only the numeric factorization
(:attr:`~graph_opt.core.linalg.gauged.BlockLaplacian.pattern_donor`).

A graph grown by only a few vertices since a kept one is not factored at all for D and T
(:mod:`~graph_opt.core.scoring.grown_scorer`).

Both give the matrix :func:`~graph_opt.core.linalg.gauged.scalar_reduced_upper` assembles from
scratch, bit for bit (its diagonal is summed edge by edge, in edge order, so appending edges
continues the same sums), so a kept or extended Laplacian changes no result.
"""

from __future__ import annotations

import threading

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from graph_opt.core.graph.graph_structure import is_connected
from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.linalg.gauged import BlockLaplacian, scalar_reduced_upper
from graph_opt.core.linalg.ordering import QdldlLU

#: Graphs whose Laplacians are remembered: the latest and the one before (one Laplacian per
#: criterion each), so a node holds at most the bases of its last two updates; the older
#: update's go when a third graph is kept.
_KEPT_GRAPHS = 2
#: Edges above which a Laplacian is not kept (its factor stays alive while it is kept).
_MOST_EDGES = 500_000
#: Most appended edges whose connectivity is searched by union-find (:func:`connects_appended`).
_UNION_FIND_EDGES = 5_000
_lock = threading.Lock()
_kept: list[BlockLaplacian] = []


def extended_reduced_upper(
    kept: BlockLaplacian, node_count: int, edges: IntArray, weights: FloatArray
) -> sp.csc_matrix | None:
    """The upper triangle of ``L_r`` of ``kept``'s graph grown by ``edges`` (appended, with
    their ``weights``) to ``node_count`` vertices; ``None`` when an appended edge joins two of
    ``kept``'s vertices other than the anchor (its entry would go into a kept column).

    Notes
    -----
    The kept columns are copied with their diagonal entries (the last of each column) raised
    by the appended edges' weights; the new columns are assembled as
    :func:`~graph_opt.core.linalg.gauged.scalar_reduced_upper` assembles them, from the appended
    edges alone, and appended.
    """
    old = kept.node_count
    i, k = edges[:, 0].astype(np.int64), edges[:, 1].astype(np.int64)
    joins = i != k
    low, high = np.minimum(i, k)[joins], np.maximum(i, k)[joins]
    if np.any((low > 0) & (high < old)):
        return None
    upper = kept.reduced_upper
    data = upper.data.copy()
    diagonal_at = upper.indptr[1:] - 1
    diagonal = np.zeros(node_count)
    diagonal[1:old] = data[diagonal_at]
    w = np.asarray(weights, dtype=np.float64)[joins]
    np.add.at(diagonal, np.stack([i[joins], k[joins]], axis=1).reshape(-1), np.repeat(w, 2))
    data[diagonal_at] = diagonal[1:old]
    size, first = node_count - 1, old - 1
    off = low > 0
    steps = np.arange(first, size)
    added = sp.csc_matrix(
        (
            np.concatenate([-w[off], diagonal[old:]]),
            (np.concatenate([low[off] - 1, steps]), np.concatenate([high[off] - 1, steps])),
        ),
        shape=(size, size),
    )
    return sp.csc_matrix(
        (
            np.concatenate([data, added.data]),
            np.concatenate([upper.indices, added.indices]),
            np.concatenate([upper.indptr, upper.nnz + added.indptr[first + 1 :]]),
        ),
        shape=(size, size),
    )


def connects_appended(old: int, node_count: int, edges: IntArray, weights: FloatArray) -> bool:
    """Whether a connected graph of ``old`` vertices stays connected when grown to
    ``node_count`` vertices by the appended ``edges`` (those of positive weight count).

    The old vertices are one component, so they are contracted into one vertex and only the
    appended vertices and edges are searched: by union-find in Python for at most
    :data:`_UNION_FIND_EDGES` edges (a growth step's few dozen take 0.1 ms, ``scipy``'s graph
    search costs 1-2 ms whatever the size), by
    :func:`~graph_opt.core.graph.graph_structure.is_connected` beyond.

    Examples
    --------
    >>> connects_appended(2, 4, np.array([[1, 2], [2, 3]]), np.array([1.0, 1.0]))
    True
    >>> connects_appended(2, 4, np.array([[1, 2], [2, 3]]), np.array([1.0, 0.0]))
    False
    """
    if node_count == old:
        return True
    contracted = np.maximum(np.asarray(edges, dtype=np.int64) - (old - 1), 0)
    size = node_count - old + 1
    if contracted.shape[0] > _UNION_FIND_EDGES:
        return is_connected(size, contracted, weights)
    parent = list(range(size))

    def root(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    components = size
    for a, b in contracted[np.asarray(weights) > 0.0].tolist():
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[ra] = rb
            components -= 1
    return components == 1


def kept_laplacian(node_count: int, edges: IntArray, weights: FloatArray) -> BlockLaplacian:
    """``L_gamma`` (block size 1) of ``edges`` with ``weights``, a kept one when it is the same.

    Otherwise a new one, whose upper triangle of ``L_r`` is extended from a kept Laplacian of
    which this graph is a growth (:func:`extended_reduced_upper`), when there is one; it is
    kept in turn (graphs of at most :data:`_MOST_EDGES` edges).
    """
    edges = np.asarray(edges)
    w = np.asarray(weights, dtype=np.float64)
    kept = _snapshot()
    grown = predecessor(node_count, edges, w)
    if grown is not None and _same_graph(grown, node_count, edges):
        with _lock:
            _kept[:] = [grown] + [x for x in _kept if x is not grown]
        return grown
    upper, connected = None, None
    if grown is not None:
        m = grown.edges.shape[0]
        upper = extended_reduced_upper(grown, node_count, edges[m:], w[m:])
        if grown.connected:
            connected = connects_appended(grown.node_count, node_count, edges[m:], w[m:])
    if upper is None:
        upper = scalar_reduced_upper(node_count, edges, w)
    if connected is None:
        connected = _connected_by(upper, node_count, edges, w)
    same_graph = [x for x in kept if _same_graph(x, node_count, edges)]
    own_edges = same_graph[0].edges if same_graph else edges.copy()
    made = BlockLaplacian(
        node_count, own_edges, w.reshape(-1, 1, 1).copy(), connected, label='L_gamma'
    )
    made.__dict__['reduced_upper'] = upper
    # Definite by structure (BlockLaplacian.definite) means connected by the edges of positive
    # weight, which ``connected`` already says: not searched a second time.
    made.__dict__['definite'] = connected
    promised = {id(x.pattern_donor) for x in kept if x.pattern_donor is not None}
    made.pattern_donor = next(
        (x for x in same_graph if id(x) not in promised and _can_donate(x)), None
    )
    if edges.shape[0] <= _MOST_EDGES:
        with _lock:
            _kept.insert(0, made)
            _keep_latest_graphs()
    return made


def _connected_by(
    upper: sp.csc_matrix, node_count: int, edges: IntArray, weights: FloatArray
) -> bool:
    """:func:`~graph_opt.core.graph.graph_structure.is_connected` of the edges of positive
    weight, searched on the assembled upper triangle of ``L_r`` when every weight is positive
    (its stored entries are then the edges between non-anchor vertices): connected when every
    component it leaves holds a neighbour of the anchor. Half the time of a search of the
    edge list (which converts it to a sparse matrix first)."""
    if node_count <= 1:
        return True
    if not bool(np.all(weights > 0.0)):
        return is_connected(node_count, edges, weights)
    count, labels = connected_components(upper, directed=False)
    first, second = edges[:, 0], edges[:, 1]
    reached = np.zeros(count, dtype=bool)
    reached[labels[second[(first == 0) & (second != 0)] - 1]] = True
    reached[labels[first[(second == 0) & (first != 0)] - 1]] = True
    return bool(reached.all())


def _can_donate(laplacian: BlockLaplacian) -> bool:
    """Whether ``laplacian`` has a ``qdldl`` factor whose solver it can still hand over."""
    if 'factor' not in laplacian.__dict__:
        return False
    lu = laplacian.factor.lu
    return isinstance(lu, QdldlLU) and lu.can_hand_over


def _same_graph(laplacian: BlockLaplacian, node_count: int, edges: IntArray) -> bool:
    """Whether ``laplacian`` has these vertices and edges (its weights aside)."""
    return laplacian.node_count == node_count and (
        laplacian.edges is edges or np.array_equal(laplacian.edges, edges)
    )


def _keep_latest_graphs() -> None:
    """Drop the kept Laplacians of all but the :data:`_KEPT_GRAPHS` latest graphs (lock held)."""
    graphs: list[BlockLaplacian] = []
    kept = []
    for laplacian in _kept:
        if not any(_same_graph(g, laplacian.node_count, laplacian.edges) for g in graphs):
            if len(graphs) == _KEPT_GRAPHS:
                continue
            graphs.append(laplacian)
        kept.append(laplacian)
    _kept[:] = kept


def _snapshot() -> list[BlockLaplacian]:
    """The kept Laplacians, the latest first."""
    with _lock:
        return list(_kept)


def predecessor(node_count: int, edges: IntArray, weights: FloatArray) -> BlockLaplacian | None:
    """The kept Laplacian of which this graph is a growth, the one with the most edges: at
    most ``node_count`` vertices, its edges and weights the first of these (the graph itself
    when it is kept with these weights)."""
    w = np.asarray(weights, dtype=np.float64)
    best: BlockLaplacian | None = None
    for laplacian in _snapshot():
        m = laplacian.edges.shape[0]
        if node_count < laplacian.node_count or edges.shape[0] < m:
            continue
        if best is not None and m <= best.edges.shape[0]:
            continue
        if np.array_equal(laplacian.edges, edges[:m]) and np.array_equal(
            laplacian.blocks[:, 0, 0], w[:m]
        ):
            best = laplacian
    return best


def find(node_count: int, edges: IntArray, weights: FloatArray) -> BlockLaplacian | None:
    """The kept Laplacian of exactly this graph and these weights, if there is one."""
    found = predecessor(node_count, edges, weights)
    return found if found is not None and _same_graph(found, node_count, edges) else None


def forget() -> None:
    """Drop the kept Laplacians (tests, benchmarks of a cold start)."""
    with _lock:
        _kept.clear()
