"""Bridges of a block Laplacian's graph, and its log-determinant as a sum over the pieces.

A *bridge* is an edge on no cycle; removing all of them leaves the *pieces* (2-edge-connected
components, single vertices included), joined in a tree by the bridges. The reduced matrix's
determinant factors over that tree (:func:`piece_decomposition`), so the log-determinant of a
graph whose weak or stiff edges are bridges (two maps joined by one weak edge, an odometry
chain whose edge information spans many decades) is a sum of well-conditioned parts, which a
single factorization of the whole matrix cannot resolve in double precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from graph_opt.core.graph.pose_graph import FloatArray, IntArray


def bridge_edges(node_count: int, edges: IntArray) -> np.ndarray:
    """Which edges are bridges (on no cycle; parallel edges never are), ``(m,)`` booleans.

    Tarjan's low-link depth-first search, iterative, over edge ids (so a parallel edge counts
    as a second path). Self-loops are never bridges.

    Examples
    --------
    >>> bridge_edges(4, np.array([[0, 1], [1, 2], [2, 0], [2, 3]])).tolist()
    [False, False, False, True]
    >>> bridge_edges(2, np.array([[0, 1], [1, 0]])).tolist()
    [False, False]
    """
    m = edges.shape[0]
    is_bridge = np.zeros(m, dtype=bool)
    if m == 0:
        return is_bridge
    ends = np.concatenate([edges[:, 0], edges[:, 1]])
    others = np.concatenate([edges[:, 1], edges[:, 0]])
    ids = np.concatenate([np.arange(m), np.arange(m)])
    order = np.argsort(ends, kind='stable')
    start = np.searchsorted(ends[order], np.arange(node_count + 1))
    neighbour, edge_id = others[order].tolist(), ids[order].tolist()
    first = start.tolist()
    seen = [-1] * node_count
    low = [0] * node_count
    clock = 0
    for root in range(node_count):
        if seen[root] >= 0:
            continue
        seen[root] = low[root] = clock
        clock += 1
        stack = [(root, -1, first[root])]
        while stack:
            v, via, at = stack[-1]
            if at < first[v + 1]:
                stack[-1] = (v, via, at + 1)
                w, e = neighbour[at], edge_id[at]
                if e == via:
                    continue
                if seen[w] < 0:
                    seen[w] = low[w] = clock
                    clock += 1
                    stack.append((w, e, first[w]))
                elif seen[w] < low[v]:
                    low[v] = seen[w]
                continue
            stack.pop()
            if stack:
                parent = stack[-1][0]
                if low[v] < low[parent]:
                    low[parent] = low[v]
                if low[v] > seen[parent]:
                    is_bridge[via] = True
    is_bridge &= edges[:, 0] != edges[:, 1]
    return is_bridge


@dataclass(frozen=True)
class Pieces:
    """A graph cut at its bridges.

    Attributes
    ----------
    labels
        ``(n,)`` piece of every vertex.
    bridges
        ``(m,)`` which edges are bridges.
    count
        Number of pieces.
    """

    labels: IntArray
    bridges: np.ndarray
    count: int

    def piece(self, k: int, edges: IntArray) -> tuple[IntArray, IntArray, IntArray]:
        """Piece ``k``'s vertices, its non-bridge edges (ids) and those edges renumbered."""
        vertices = np.flatnonzero(self.labels == k)
        local = np.full(self.labels.shape[0], -1, dtype=np.int64)
        local[vertices] = np.arange(vertices.size)
        inside = np.flatnonzero(~self.bridges & (self.labels[edges[:, 0]] == k))
        return vertices, inside, local[edges[inside]]


def piece_decomposition(node_count: int, edges: IntArray) -> Pieces:
    """The pieces of a connected graph and its bridges.

    Notes
    -----
    For ``M = sum_j E_j (x) B_j`` on a connected graph and a bridge ``e = (u, v)`` splitting
    it into ``G_1`` (holding the anchor) and ``G_2``, the change of variables
    ``x_w = x_v + y_w`` (``w`` in ``G_2``) and ``x_v = x_u + z`` has determinant 1 and
    separates the quadratic form into ``G_1``'s, ``z^T B_e z`` and ``G_2``'s anchored at
    ``v``; so ``det M_r = det M_1,r det B_e det M_2,r`` (the reduced determinant of a
    connected block Laplacian does not depend on the vertex removed). By induction over the
    bridges, ``log det M_r`` is the sum of every piece's reduced log-determinant and every
    bridge's ``log det B_e``; the covariance of ``x_w`` likewise sums the pieces' and the
    bridges' along the tree path from the anchor.
    """
    is_bridge = bridge_edges(node_count, edges)
    kept = edges[~is_bridge]
    adjacency = sp.coo_matrix(
        (np.ones(kept.shape[0]), (kept[:, 0], kept[:, 1])), shape=(node_count, node_count)
    )
    count, labels = connected_components(adjacency, directed=False)
    return Pieces(labels.astype(np.int64), is_bridge, int(count))


def block_log_dets(blocks: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``log det B_j`` of PSD blocks by Cholesky, and a bound on each one's error.

    The bound is ``2 b^2 eps kappa_j`` with ``kappa_j = ||B_j||_F ||B_j^-1||_F`` (Cholesky's
    backward error ``|E| <= c b eps |R^T| |R|`` moves ``log det`` by ``tr(B^-1 E)``);
    ``-inf`` and ``inf`` for a block that Cholesky cannot factor.
    """
    m, b = blocks.shape[0], blocks.shape[-1]
    eps = np.finfo(float).eps
    if b == 1:
        w = blocks[:, 0, 0]
        positive = w > 0.0
        logs = np.log(np.where(positive, w, 1.0))
        return np.where(positive, logs, -np.inf), np.where(positive, 2.0 * eps, np.inf)
    values = np.full(m, -np.inf)
    errors = np.full(m, np.inf)
    for j in range(m):
        try:
            root = np.linalg.cholesky(blocks[j])
        except np.linalg.LinAlgError:
            continue
        diagonal = np.diagonal(root)
        if not np.all(diagonal > 0.0):
            continue
        values[j] = 2.0 * float(np.log(diagonal).sum())
        inverse = np.linalg.inv(root)
        kappa = float(np.linalg.norm(blocks[j]) * np.sum(inverse * inverse))
        errors[j] = 2.0 * b * b * eps * kappa
    return values, errors


def piece_members(pieces: Pieces, edges: IntArray) -> list[tuple[IntArray, IntArray, IntArray]]:
    """Every piece of more than one vertex as :meth:`Pieces.piece` gives it, in one pass."""
    n = pieces.labels.shape[0]
    by_vertex = np.argsort(pieces.labels, kind='stable')
    vertex_starts = np.searchsorted(pieces.labels[by_vertex], np.arange(pieces.count + 1))
    inside = np.flatnonzero(~pieces.bridges)
    edge_labels = pieces.labels[edges[inside, 0]]
    by_edge = inside[np.argsort(edge_labels, kind='stable')]
    edge_starts = np.searchsorted(np.sort(edge_labels), np.arange(pieces.count + 1))
    local = np.empty(n, dtype=np.int64)
    found = []
    for k in range(pieces.count):
        vertices = by_vertex[vertex_starts[k] : vertex_starts[k + 1]]
        if vertices.size <= 1:
            continue
        local[vertices] = np.arange(vertices.size)
        ids = by_edge[edge_starts[k] : edge_starts[k + 1]]
        found.append((vertices, ids, local[edges[ids]]))
    return found
