"""Writing pose graphs as g2o text, the lines :mod:`graph_opt.core.graph.io` reads.

Each vertex becomes a ``VERTEX_SE2`` or ``VERTEX_SE3:QUAT`` line of its pose, each edge an
``EDGE_SE2`` or ``EDGE_SE3:QUAT`` line whose measurement is the relative pose of its endpoints
(``Z_ik = T_i^-1 T_k``) and whose information is the edge's upper triangle, row by row; a
fixed anchor other than the lowest id gets a ``FIX`` line. Numbers are written with ``repr``
(shortest round-trip), so reading the text back gives the same graph exactly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graph_opt.core.base.errors import GraphError
from graph_opt.core.graph import lie
from graph_opt.core.graph.pose_graph import FloatArray, Group, PoseGraph


def _relative_poses(graph: PoseGraph, poses: FloatArray) -> FloatArray:
    """``Z_ik = T_i^-1 T_k`` of every edge, as poses of the graph's group."""
    if graph.group is Group.SE2:
        t = lie.se2_to_matrix(poses)
    else:
        t = lie.se3_to_matrix(poses)
    z = lie.homogeneous_inverse(t[graph.edges[:, 0]]) @ t[graph.edges[:, 1]]
    return lie.se2_from_matrix(z) if graph.group is Group.SE2 else lie.se3_from_matrix(z)


def _rows(tag: str, ids: list[list[int]], values: FloatArray) -> list[str]:
    return [
        ' '.join([tag, *map(str, head), *map(repr, row)])
        for head, row in zip(ids, values.tolist(), strict=True)
    ]


def format_g2o(graph: PoseGraph) -> str:
    """The g2o text of ``graph`` (vertices by id, then edges in the graph's order).

    Raises
    ------
    GraphError
        When the graph has no vertex poses (an edge's measurement is the relative pose of
        its endpoints).

    Examples
    --------
    >>> from graph_opt.core.graph.io import parse_g2o
    >>> g = parse_g2o('VERTEX_SE2 0 0 0 0\\nVERTEX_SE2 1 1 0 0\\n'
    ...               'EDGE_SE2 0 1 1 0 0 10 0 0 10 0 100\\n')
    >>> print(format_g2o(g), end='')
    VERTEX_SE2 0 0.0 0.0 0.0
    VERTEX_SE2 1 1.0 0.0 0.0
    EDGE_SE2 0 1 1.0 0.0 0.0 10.0 0.0 0.0 10.0 0.0 100.0
    """
    if graph.poses is None:
        raise GraphError('a graph without vertex poses has no g2o measurements')
    if graph.group is Group.SE2:
        vertex_tag, edge_tag = 'VERTEX_SE2', 'EDGE_SE2'
    else:
        vertex_tag, edge_tag = 'VERTEX_SE3:QUAT', 'EDGE_SE3:QUAT'
    ids = graph.ids.tolist()
    lines = _rows(vertex_tag, [[v] for v in ids], graph.poses)
    rows, cols = np.triu_indices(graph.dof)
    upper = graph.information[:, rows, cols]
    measured = _relative_poses(graph, graph.poses)
    pairs = [[ids[i], ids[k]] for i, k in graph.edges.tolist()]
    lines += _rows(edge_tag, pairs, np.hstack([measured, upper]))
    if graph.anchor != 0:
        lines.append(f'FIX {graph.anchor_id}')
    return '\n'.join(lines) + '\n'


def write_g2o(graph: PoseGraph, path: str | Path) -> Path:
    """Write :func:`format_g2o` of ``graph`` to ``path`` (UTF-8); the path written."""
    path = Path(path)
    path.write_text(format_g2o(graph), encoding='utf-8')
    return path
