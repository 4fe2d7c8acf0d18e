"""``pose_graph/vertices`` and ``pose_graph/edges`` as self-describing Float64MultiArray tables.

The default ``graph_layout`` (``labelled``): two 2-D tables whose dimension labels name the rows
and the columns. :func:`graph_from_tables` joins a vertices and an edges table into a pose graph;
the ExplORB-SLAM layout (:mod:`.explorb_slam`) produces the same two tables.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from graph_opt.core.base.errors import MessageError
from graph_opt.core.graph.pose_graph import FloatArray, Group, IntArray, PoseGraph
from graph_opt.ros.conversions.validation import (
    NO_LIMITS,
    Limits,
    build_graph,
    first_duplicate,
    integer_ids,
    labelled_table,
)

#: Row label of ``pose_graph/vertices`` and of ``pose_graph/edges``.
VERTICES_LABEL = 'vertices'
EDGES_LABEL = 'edges'
#: Column labels of a vertex row, by group.
VERTEX_COLUMNS = {
    Group.SE2: ('id', 'x', 'y', 'theta'),
    Group.SE3: ('id', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw'),
}


def edge_columns(group: Group) -> tuple[str, ...]:
    """Column labels of an edge row: ``from, to`` and ``iRC`` of the row-major information.

    Examples
    --------
    >>> len(edge_columns(Group.SE2)), edge_columns(Group.SE2)[:4]
    (11, ('from', 'to', 'i00', 'i01'))
    """
    dof = group.dof
    return ('from', 'to') + tuple(f'i{r}{c}' for r in range(dof) for c in range(dof))


@dataclass(frozen=True, eq=False)
class VertexTable:
    """The rows of a ``pose_graph/vertices`` message: ids ``(n,)`` and poses ``(n, 3|7)``."""

    group: Group
    ids: IntArray
    poses: FloatArray


@dataclass(frozen=True, eq=False)
class EdgeTable:
    """The rows of a ``pose_graph/edges`` message: ``(m, 2)`` ids and ``(m, l, l)`` FIMs.

    ``repaired`` counts edges whose information had to be made symmetric PSD on reading (the
    ExplORB-SLAM layout, see :mod:`.explorb_slam`); 0 for the labelled layout, which refuses
    such information.
    """

    group: Group
    edge_ids: IntArray
    information: FloatArray
    repaired: int = 0


def _group_of_vertex_columns(names: tuple[str, ...]) -> Group:
    for group, columns in VERTEX_COLUMNS.items():
        if names == columns:
            return group
    options = ' or '.join(repr(','.join(c)) for c in VERTEX_COLUMNS.values())
    raise ValueError(f'expected {options} (any case), got {",".join(names)!r}')


def _group_of_edge_columns(names: tuple[str, ...]) -> Group:
    for group in Group:
        if names == edge_columns(group):
            return group
    raise ValueError(
        "expected 'from,to,i00,...,i22' (11 columns, SE2) or 'from,to,i00,...,i55' "
        f'(38 columns, SE3), any case; got {len(names)} columns starting {",".join(names[:4])!r}'
    )


def vertex_table(group: Group, ids: IntArray, poses: FloatArray, topic: str) -> VertexTable:
    """A :class:`VertexTable` after the checks every layout shares (unique ids, quaternions)."""
    duplicate = first_duplicate(ids)
    if duplicate is not None:
        raise MessageError(topic, 'data', f'vertex id {duplicate} appears more than once')
    if group is Group.SE3:
        bad = np.flatnonzero(np.linalg.norm(poses[:, 3:7], axis=1) < 1e-12)
        if bad.size:
            raise MessageError(topic, 'data', f'row {int(bad[0])}: quaternion is zero')
    return VertexTable(group, ids, poses)


def vertices_from_multiarray(
    msg: Any, topic: str = 'pose_graph/vertices', limits: Limits = NO_LIMITS
) -> VertexTable:
    """Read a ``pose_graph/vertices`` std_msgs/Float64MultiArray.

    Layout: ``dim[0]`` rows (label ``vertices``, stride ``rows * cols``), ``dim[1]`` columns
    (size = stride, label ``id,x,y,theta`` for SE(2) or ``id,x,y,z,qx,qy,qz,qw`` for SE(3)),
    ``data_offset`` values skipped at the front of ``data``. Labels are case-insensitive.

    Raises
    ------
    MessageError
        Wrong dimensions, labels, sizes or strides, a data length that does not match, a value
        that is not finite, an id that is not an integer, a duplicate id, a zero quaternion.
    LimitError
        More rows than ``limits.max_nodes``.
    """
    table, group, _ = labelled_table(
        msg, topic, VERTICES_LABEL, _group_of_vertex_columns, limits.max_nodes, 'vertices'
    )
    ids = integer_ids(table[:, 0], topic, 'data', 'id')
    return vertex_table(group, ids, table[:, 1:], topic)


def edge_table(
    group: Group, edge_ids: IntArray, information: FloatArray, topic: str, repaired: int = 0
) -> EdgeTable:
    """An :class:`EdgeTable` after the checks every layout shares (no edge to itself)."""
    loops = np.flatnonzero(edge_ids[:, 0] == edge_ids[:, 1])
    if loops.size:
        j = int(loops[0])
        raise MessageError(topic, 'data', f'row {j}: edge joins vertex {edge_ids[j, 0]} to itself')
    return EdgeTable(group, edge_ids, information, repaired)


def edges_from_multiarray(
    msg: Any, topic: str = 'pose_graph/edges', limits: Limits = NO_LIMITS
) -> EdgeTable:
    """Read a ``pose_graph/edges`` std_msgs/Float64MultiArray.

    Layout: ``dim[0]`` rows (label ``edges``), ``dim[1]`` columns ``from,to,i00,...`` (11 for
    SE(2), 38 for SE(3)): the ids of the edge's vertices and its ``l x l`` information matrix
    row-major, in the frame of ``from``. Labels are case-insensitive.

    Raises
    ------
    MessageError
        As :func:`vertices_from_multiarray`, or an edge joining a vertex to itself. The
        information matrices are checked (symmetric, PSD) once, by :func:`graph_from_tables`.
    LimitError
        More rows than ``limits.max_edges``.
    """
    table, group, _ = labelled_table(
        msg, topic, EDGES_LABEL, _group_of_edge_columns, limits.max_edges, 'edges'
    )
    edge_ids = integer_ids(table[:, :2], topic, 'data', 'vertex id')
    dof = group.dof
    return edge_table(group, edge_ids, table[:, 2:].reshape(-1, dof, dof), topic)


def pairing_problem(vertices: VertexTable, edges: EdgeTable) -> str | None:
    """Why a vertices and an edges message do not describe one graph, or ``None``.

    They pair when they are of one group, every edge joins listed vertices and every vertex
    has an edge (a lone vertex is fine). A mismatch usually means one of the two topics has not
    caught up yet.

    Examples
    --------
    >>> v = VertexTable(Group.SE2, np.array([0, 1, 2]), np.zeros((3, 3)))
    >>> e = EdgeTable(Group.SE2, np.array([[0, 1]]), np.eye(3)[None])
    >>> pairing_problem(v, e)
    'vertex 2 has no edge'
    """
    if vertices.group is not edges.group:
        return f'vertices are {vertices.group.value} but edges are {edges.group.value}'
    known = np.isin(edges.edge_ids, vertices.ids)
    if not known.all():
        row, col = (int(v) for v in np.argwhere(~known)[0])
        return f'edge row {row} refers to vertex {int(edges.edge_ids[row, col])}, not listed'
    if vertices.ids.size > 1:
        touched = np.isin(vertices.ids, edges.edge_ids)
        if not touched.all():
            return f'vertex {int(vertices.ids[np.argmin(touched)])} has no edge'
    return None


def graph_from_tables(
    vertices: VertexTable,
    edges: EdgeTable,
    topic: str = 'pose_graph/edges',
    information_checked: bool = False,
) -> PoseGraph:
    """The pose graph of a paired vertices and edges message (see :func:`pairing_problem`);
    ``information_checked``: the edges' information was checked with
    :func:`~graph_opt.core.graph.pose_graph.information_problems` and symmetrised already.

    Raises
    ------
    MessageError
        When the two do not pair, or an edge's information is not symmetric PSD (the reason
        names the edge's row and ids), naming ``topic``.
    """
    problem = pairing_problem(vertices, edges)
    if problem is not None:
        raise MessageError(topic, 'data', problem)
    return build_graph(
        topic,
        vertices.group,
        vertices.ids,
        vertices.poses,
        edges.edge_ids,
        edges.information,
        information_checked=information_checked,
    )
