"""Combinatorial facts about a graph's edges: connectivity."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from graph_opt.core.graph.pose_graph import FloatArray, IntArray


def is_connected(node_count: int, edges: IntArray, weights: FloatArray | None = None) -> bool:
    """Whether the edges (those of positive weight, if given) connect all vertices.

    An empty graph and a single vertex count as connected.

    Examples
    --------
    >>> is_connected(3, np.array([[0, 1], [1, 2]]), np.array([1.0, 0.0]))
    False
    """
    return node_count <= 1 or component_count(node_count, edges, weights) == 1


def component_count(node_count: int, edges: IntArray, weights: FloatArray | None = None) -> int:
    """The number of connected components that the edges (those of positive weight, if
    given) leave among ``node_count`` vertices.

    Examples
    --------
    >>> component_count(4, np.array([[0, 1], [1, 2]]), np.array([1.0, 0.0]))
    3
    """
    if node_count <= 1:
        return node_count
    keep = edges if weights is None else edges[np.asarray(weights) > 0.0]
    adjacency = sp.coo_matrix(
        (np.ones(keep.shape[0]), (keep[:, 0], keep[:, 1])), shape=(node_count, node_count)
    )
    count, _ = connected_components(adjacency, directed=False)
    return int(count)
