"""Upper bounds on the trace of a reduced block Laplacian's inverse from effective resistances.

``tr(M_r^-1)`` is the sum over the vertices of their effective resistance to the anchor (the
traces of the blocks of ``M_r^-1``); any spanning tree's path resistances bound it from above
(Rayleigh monotonicity). The bound certifies D's log-determinant without a selected inversion
(:func:`~graph_opt.core.linalg.checked_log_det.factored_uncertainty`) and gives E a lower bound
that always holds (``1 / tr(M_r^-1) <= lambda_min(M_r)``).
"""

from __future__ import annotations

import math

import numpy as np

from graph_opt.core.graph.pose_graph import FloatArray, IntArray


def tree_trace_bound(node_count: int, edges: IntArray, blocks: FloatArray) -> float:
    """An upper bound on ``tr(M_r^-1)`` from the shortest-path tree of the edges' resistances.

    Parameters
    ----------
    node_count, edges, blocks
        The block Laplacian ``M = sum_j E_j (x) B_j`` (``B_j`` positive semi-definite), reduced
        at vertex 0.

    Returns
    -------
    float
        ``sum_i d(i)``, ``d`` the shortest-path distances from vertex 0 under edge lengths
        ``r_j = tr(B_j^-1)`` (edges whose block is not safely definite are left out);
        ``inf`` when those edges do not connect every vertex to vertex 0.

    Notes
    -----
    The edges of any spanning tree ``T`` give ``M_T <= M`` (the others add positive
    semi-definite terms), so ``M_r^-1 <= M_T,r^-1`` in Loewner order; on a tree the block of
    vertex ``i`` in ``M_T,r^-1`` is the sum of ``B_j^-1`` along its path to vertex 0, whose
    trace is ``d(i)`` on the shortest-path tree (Rayleigh monotonicity: an effective resistance
    is at most that of any path). Parallel edges are one edge of conductance ``sum_j 1 / r_j``:
    the same ``M`` for scalar ones, and for blocks ``tr((B_1 + B_2)^-1) <= 1 / (1 / r_1 + 1
    / r_2)`` (A's criterion ``l / tr(B^-1)`` is concave and homogeneous, so superadditive). It
    costs one Dijkstra run, against a selected inversion for the exact trace; the sum is
    widened by ``4 n eps`` for its rounding.

    Examples
    --------
    A path 0 - 1 - 2 of unit scalar weights: ``L_r^-1 = [[1, 1], [1, 2]]`` has trace 3, which
    the tree (the graph itself) gives exactly; a third edge 0 - 2 lowers the trace, not the
    bound's validity.

    >>> path = np.array([[0, 1], [1, 2]])
    >>> round(tree_trace_bound(3, path, np.ones((2, 1, 1))), 12)
    3.0
    >>> round(tree_trace_bound(3, np.vstack([path, [[0, 2]]]), np.ones((3, 1, 1))), 12)
    2.0
    >>> tree_trace_bound(3, path[:1], np.ones((1, 1, 1)))
    inf
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    if node_count <= 1:
        return 0.0
    if blocks.shape[-1] == 1:
        conductance = np.where(np.isfinite(blocks[:, 0, 0]), blocks[:, 0, 0], 0.0)
    else:
        lam = np.linalg.eigvalsh(blocks)
        # eigvalsh is exact to eps * lambda_max: trust lambda_min to 1e-8 relative, with room
        safe = lam[:, 0] > 1e-8 * np.maximum(lam[:, -1], 0.0)
        resistance = np.sum(1.0 / np.where(safe[:, None], lam, 1.0), axis=1) * (1.0 + 1e-6)
        conductance = np.where(safe, 1.0 / resistance, 0.0)
    keep = (conductance > 0.0) & (edges[:, 0] != edges[:, 1])
    low, high = np.sort(edges[keep], axis=1).T
    # Parallel edges are one edge of their summed conductance (csr sums them).
    graph = csr_matrix((conductance[keep], (low, high)), shape=(node_count, node_count))
    graph.data = 1.0 / graph.data
    distance = dijkstra(graph, directed=False, indices=0)
    if not np.all(np.isfinite(distance)):
        return math.inf
    # Rounding of the resistances, the path sums and this sum: each under 2 n eps relative.
    slack = 1.0 + 4.0 * node_count * float(np.finfo(float).eps)
    return float(distance.sum()) * slack
