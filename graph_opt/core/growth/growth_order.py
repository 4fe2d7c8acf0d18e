"""The order the growth experiment adds vertices in, and the paper's reduced FRH.

Step ``k`` of the growth adds vertex ``k`` (in id order) and its edges to vertices ``< k``
(:func:`growth_order`); :func:`until_first_loop` is the path before the first loop closure.
"""

from __future__ import annotations

import numpy as np

from graph_opt.core.base.errors import GraphError
from graph_opt.core.graph.pose_graph import PoseGraph

#: Vertices further apart than this in growth order are joined by a loop-closing edge.
LOOP_GAP = 10


def growth_order(graph: PoseGraph) -> PoseGraph:
    """The graph with edges sorted by their later endpoint (the order growth adds them)."""
    return graph.select_edges(np.argsort(graph.edges.max(axis=1), kind='stable'))


def first_loop_vertex(graph: PoseGraph, gap: int = LOOP_GAP) -> int | None:
    """Vertex count at which the growth adds its first loop-closing edge (``None``: never).

    A loop-closing edge joins vertices more than ``gap`` apart in growth order (vertex index):
    the robot returning to a place it saw long before. Edges between near neighbours in the
    sequence are local constraints (FRH records an ``i -> i+2`` edge beside each odometry
    edge), not loop closures, although they close short cycles. The returned ``k`` is the
    later endpoint of the first such edge; the graph grown to ``k`` vertices has none.
    """
    edges = graph.edges
    closing = np.abs(edges[:, 0] - edges[:, 1]) > gap
    if not closing.any():
        return None
    return int(edges[closing].max(axis=1).min())


def until_first_loop(graph: PoseGraph, gap: int = LOOP_GAP) -> PoseGraph:
    """The path before the first loop closure, purely exploratory: the paper's "reduced FRH".

    Parameters
    ----------
    graph
        A pose graph grown in vertex id order.
    gap
        An edge joining vertices more than ``gap`` apart in growth order closes a loop.

    Returns
    -------
    PoseGraph
        The ``k`` vertices grown before the first loop-closing edge
        (:func:`first_loop_vertex`; all vertices when there is none) and, among them, only the
        odometry edges ``(i, i+1)``: a chain, a tree.

    Raises
    ------
    GraphError
        When a vertex of the path has no odometry edge to its predecessor (the chain would
        fall apart).

    Notes
    -----
    The paper (Sec. V-A, Fig. 2) uses "a reduced trajectory of the FRH 2D dataset that
    contains the path before the first loop closure occurs (purely exploratory)"; its edges
    are odometry or loop closures (Fig. 1: ``Y_1`` odometry, ``Y_10`` loop closure), and its
    FRH has ``m = 1485 = (n - 1) + 170`` edges (Table I). The bundled FRH (2820 edges) also
    records an ``i -> i+2`` scan match beside every odometry edge, which the paper's file
    does not have; dropping them leaves the paper's purely exploratory graph: on FRH the first
    loop closure joins vertex 428 to vertex 39, so the reduced FRH has 428 vertices and 427
    edges. Vertex poses are kept; the anchor is kept if it is on the path, else vertex 0.
    """
    k = first_loop_vertex(graph, gap)
    prefix = graph if k is None else graph.induced_by_first(k)
    odometry = np.abs(prefix.edges[:, 0] - prefix.edges[:, 1]) == 1
    linked = np.zeros(prefix.node_count, dtype=bool)
    linked[prefix.edges[odometry].max(axis=1)] = True
    missing = np.flatnonzero(~linked[1:])
    if missing.size:
        vertex = int(prefix.ids[missing[0] + 1])
        raise GraphError(
            f'vertex {vertex} has no odometry edge to vertex {int(prefix.ids[missing[0]])}: '
            'the path before the first loop closure is not a chain'
        )
    return prefix.select_edges(odometry)
