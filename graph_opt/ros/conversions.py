"""Conversions between ROS messages and the core's types, duck-typed on field names.

Converters read message fields by name and never check message classes, so the same code reads
messages received by rclpy and messages decoded from bags by rosbags (including types such as
rtabmap_msgs/MapGraph that need not be installed). Array fields are read as numpy views
(``array.array`` from rclpy, ``numpy.ndarray`` from rosbags), never row by row.

Every bad input raises :class:`~graph_opt.core.errors.MessageError` naming the topic and the
field, or :class:`~graph_opt.core.errors.LimitError` when a configured size limit is exceeded.
Builders of the output messages take the message classes as a :class:`OutputTypes`, so this
module imports no ROS package until :func:`ros_output_types` is called.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from scipy.spatial import cKDTree

from graph_opt.core import lie
from graph_opt.core.candidates import segment_headings
from graph_opt.core.criteria import Criterion
from graph_opt.core.errors import GraphError, LimitError, MessageError
from graph_opt.core.graph_structure import is_connected
from graph_opt.core.pose_graph import (
    FloatArray,
    Group,
    IntArray,
    PoseGraph,
    information_problems,
)

T = TypeVar('T')

#: Row label of ``pose_graph/vertices`` and of ``pose_graph/edges``.
VERTICES_LABEL = 'vertices'
EDGES_LABEL = 'edges'
#: Row label of ``candidate_utilities``.
CANDIDATES_LABEL = 'candidates'
#: Column labels of a vertex row, by group.
VERTEX_COLUMNS = {
    Group.SE2: ('id', 'x', 'y', 'theta'),
    Group.SE3: ('id', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw'),
}
#: slam_toolbox's marker namespaces (its loop_closure_assistant).
SLAM_TOOLBOX_VERTEX_NS = 'slam_toolbox'
SLAM_TOOLBOX_EDGE_NS = 'slam_toolbox_edges'
#: ``visualization_msgs/Marker`` constants (identical in every ROS 2 distribution).
SPHERE, LINE_STRIP, LINE_LIST, TEXT_VIEW_FACING = 2, 4, 5, 9
ADD, DELETE, DELETEALL = 0, 2, 3
#: Largest id a float64 column carries exactly.
_MAX_EXACT_ID = 2.0**53
#: rtabmap's information is over x, y, z, roll, pitch, yaw; SE(2) keeps these rows/columns.
_RTABMAP_SE2_AXES = [0, 1, 5]


def edge_columns(group: Group) -> tuple[str, ...]:
    """Column labels of an edge row: ``from, to`` and ``iRC`` of the row-major information.

    Examples
    --------
    >>> len(edge_columns(Group.SE2)), edge_columns(Group.SE2)[:4]
    (11, ('from', 'to', 'i00', 'i01'))
    """
    dof = group.dof
    return ('from', 'to') + tuple(f'i{r}{c}' for r in range(dof) for c in range(dof))


@dataclass(frozen=True)
class Limits:
    """Resource limits on incoming messages (``None``: unlimited)."""

    max_nodes: int | None = None
    max_edges: int | None = None
    max_candidates: int | None = None
    max_points_per_candidate: int | None = None


NO_LIMITS = Limits()


@dataclass(frozen=True, eq=False)
class VertexTable:
    """The rows of a ``pose_graph/vertices`` message: ids ``(n,)`` and poses ``(n, 3|7)``."""

    group: Group
    ids: IntArray
    poses: FloatArray


@dataclass(frozen=True, eq=False)
class EdgeTable:
    """The rows of a ``pose_graph/edges`` message: ``(m, 2)`` ids and ``(m, l, l)`` FIMs."""

    group: Group
    edge_ids: IntArray
    information: FloatArray


@dataclass(frozen=True, eq=False)
class Candidate:
    """One candidate path: its id and ``(k, 3)`` points ``x, y, z``."""

    id: int
    points: FloatArray


@dataclass(frozen=True, eq=False)
class CandidateBatch:
    """Candidates of one message, in the order received, with the message's header."""

    frame_id: str
    stamp_sec: int
    stamp_nanosec: int
    candidates: tuple[Candidate, ...]

    @property
    def ids(self) -> IntArray:
        """Candidate ids, ``(n,)``."""
        return np.array([c.id for c in self.candidates], dtype=np.int64)

    @property
    def paths(self) -> list[FloatArray]:
        """Candidate points, one ``(k, 3)`` array each."""
        return [c.points for c in self.candidates]


class RtabmapProjection(enum.Enum):
    """How rtabmap_msgs/MapGraph is read: full SE(3), or projected to SE(2)."""

    SE2 = 'SE2'
    SE3 = 'SE3'

    @classmethod
    def parse(cls, name: str) -> RtabmapProjection:
        """A projection from its name, case-insensitive."""
        for projection in cls:
            if projection.value.lower() == name.strip().lower():
                return projection
        raise ValueError(f'unknown group {name!r} (choose from SE2, SE3)')


# ----------------------------------------------------------------------------- helpers


def _field(msg: Any, name: str, topic: str, path: str = '') -> Any:
    try:
        return getattr(msg, name)
    except AttributeError:
        where = f'{path}.{name}' if path else name
        raise MessageError(topic, where, 'field is missing (wrong message type?)') from None


def _float_array(values: Any, topic: str, field_name: str) -> FloatArray:
    try:
        return np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise MessageError(topic, field_name, f'not an array of numbers ({exc})') from None


def _check_limit(count: int, limit: int | None, topic: str, field_name: str, what: str) -> None:
    if limit is not None and count > limit:
        raise LimitError(topic, field_name, f'{count} {what} exceed the limit of {limit}')


def _integer_ids(values: FloatArray, topic: str, field_name: str, what: str) -> IntArray:
    bad = np.flatnonzero((values != np.rint(values)) | (np.abs(values) > _MAX_EXACT_ID))
    if bad.size:
        raise MessageError(
            topic, field_name, f'row {int(bad[0])}: {what} {values[bad[0]]!r} is not an integer'
        )
    return values.astype(np.int64)


def _first_duplicate(ids: IntArray) -> int | None:
    ordered = np.sort(ids)
    dup = np.flatnonzero(np.diff(ordered) == 0)
    return None if dup.size == 0 else int(ordered[dup[0]])


def _split_label(label: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in label.split(','))


def _table(
    msg: Any,
    topic: str,
    row_label: str,
    parse_columns: Callable[[tuple[str, ...]], T],
    max_rows: int | None,
    what: str,
    finite: bool = True,
) -> tuple[FloatArray, T]:
    """Validate a self-describing 2-D Float64MultiArray and return its ``(rows, cols)`` view."""
    layout = _field(msg, 'layout', topic)
    dims = list(_field(layout, 'dim', topic, 'layout'))
    if len(dims) != 2:
        raise MessageError(
            topic, 'layout.dim', f'expected 2 dimensions (rows, columns), got {len(dims)}'
        )
    rows_dim, cols_dim = dims
    if rows_dim.label != row_label:
        raise MessageError(
            topic, 'layout.dim[0].label', f'expected {row_label!r}, got {rows_dim.label!r}'
        )
    try:
        parsed = parse_columns(_split_label(cols_dim.label))
    except ValueError as exc:
        raise MessageError(topic, 'layout.dim[1].label', str(exc)) from None
    names = _split_label(cols_dim.label)
    rows, cols = int(rows_dim.size), int(cols_dim.size)
    if cols != len(names):
        raise MessageError(
            topic, 'layout.dim[1].size', f'{cols} columns but the label names {len(names)}'
        )
    if int(cols_dim.stride) != cols:
        raise MessageError(
            topic, 'layout.dim[1].stride', f'expected {cols} (= size), got {cols_dim.stride}'
        )
    if int(rows_dim.stride) != rows * cols:
        raise MessageError(
            topic,
            'layout.dim[0].stride',
            f'expected {rows * cols} (= {rows} rows x {cols} columns), got {rows_dim.stride}',
        )
    _check_limit(rows, max_rows, topic, 'layout.dim[0].size', what)
    offset = int(layout.data_offset)
    data = _float_array(_field(msg, 'data', topic), topic, 'data')
    if data.size != offset + rows * cols:
        raise MessageError(
            topic,
            'data',
            f'expected {offset + rows * cols} values (data_offset {offset} + {rows} x {cols}), '
            f'got {data.size}',
        )
    table = data[offset:].reshape(rows, cols)
    ok = np.isfinite(table) if finite else ~np.isinf(table)
    if not ok.all():
        row, col = (int(v) for v in np.argwhere(~ok)[0])
        raise MessageError(topic, 'data', f'row {row}, column {names[col]!r} is not finite')
    return table, parsed


def _group_of_vertex_columns(names: tuple[str, ...]) -> Group:
    for group, columns in VERTEX_COLUMNS.items():
        if names == columns:
            return group
    options = ' or '.join(repr(','.join(c)) for c in VERTEX_COLUMNS.values())
    raise ValueError(f'expected {options}, got {",".join(names)!r}')


def _group_of_edge_columns(names: tuple[str, ...]) -> Group:
    for group in Group:
        if names == edge_columns(group):
            return group
    raise ValueError(
        "expected 'from,to,i00,...,i22' (11 columns, SE2) or 'from,to,i00,...,i55' "
        f'(38 columns, SE3), got {len(names)} columns starting {",".join(names[:4])!r}'
    )


def _graph(
    topic: str,
    group: Group,
    ids: Any,
    poses: Any,
    edge_ids: Any,
    information: Any,
    field_name: str = 'data',
) -> PoseGraph:
    try:
        return PoseGraph.from_arrays(group, ids, poses, edge_ids, information)
    except GraphError as exc:
        raise MessageError(topic, field_name, str(exc)) from None


def _yaw(quaternions: FloatArray, topic: str, field_name: str) -> FloatArray:
    norms = np.linalg.norm(quaternions, axis=1)
    bad = np.flatnonzero(~(norms > 1e-12))
    if bad.size:
        raise MessageError(
            topic, field_name, f'item {int(bad[0])}: orientation quaternion is zero'
        )
    r = lie.quaternion_to_matrix(quaternions)
    return np.arctan2(r[:, 1, 0], r[:, 0, 0])


def _poses_array(poses: Sequence[Any]) -> FloatArray:
    """``(n, 7)`` rows ``x, y, z, qx, qy, qz, qw`` of geometry_msgs/Pose objects."""
    return np.array(
        [
            (
                p.position.x,
                p.position.y,
                p.position.z,
                p.orientation.x,
                p.orientation.y,
                p.orientation.z,
                p.orientation.w,
            )
            for p in poses
        ],
        dtype=np.float64,
    ).reshape(-1, 7)


def _check_finite(values: FloatArray, topic: str, field_name: str) -> None:
    bad = np.flatnonzero(~np.isfinite(values).all(axis=tuple(range(1, values.ndim))))
    if bad.size:
        raise MessageError(topic, f'{field_name}[{int(bad[0])}]', 'value is not finite')


# ----------------------------------------------------------------------------- pose graph


def vertices_from_multiarray(
    msg: Any, topic: str = 'pose_graph/vertices', limits: Limits = NO_LIMITS
) -> VertexTable:
    """Read a ``pose_graph/vertices`` std_msgs/Float64MultiArray.

    Layout: ``dim[0]`` rows (label ``vertices``, stride ``rows * cols``), ``dim[1]`` columns
    (size = stride, label ``id,x,y,theta`` for SE(2) or ``id,x,y,z,qx,qy,qz,qw`` for SE(3)),
    ``data_offset`` values skipped at the front of ``data``.

    Raises
    ------
    MessageError
        Wrong dimensions, labels, sizes or strides, a data length that does not match, a value
        that is not finite, an id that is not an integer, a duplicate id, a zero quaternion.
    LimitError
        More rows than ``limits.max_nodes``.
    """
    table, group = _table(
        msg, topic, VERTICES_LABEL, _group_of_vertex_columns, limits.max_nodes, 'vertices'
    )
    ids = _integer_ids(table[:, 0], topic, 'data', 'id')
    duplicate = _first_duplicate(ids)
    if duplicate is not None:
        raise MessageError(topic, 'data', f'vertex id {duplicate} appears more than once')
    poses = table[:, 1:]
    if group is Group.SE3:
        bad = np.flatnonzero(np.linalg.norm(poses[:, 3:7], axis=1) < 1e-12)
        if bad.size:
            raise MessageError(topic, 'data', f'row {int(bad[0])}: quaternion is zero')
    return VertexTable(group, ids, poses)


def edges_from_multiarray(
    msg: Any, topic: str = 'pose_graph/edges', limits: Limits = NO_LIMITS
) -> EdgeTable:
    """Read a ``pose_graph/edges`` std_msgs/Float64MultiArray.

    Layout: ``dim[0]`` rows (label ``edges``), ``dim[1]`` columns ``from,to,i00,...`` (11 for
    SE(2), 38 for SE(3)): the ids of the edge's vertices and its ``l x l`` information matrix
    row-major, in the frame of ``from``.

    Raises
    ------
    MessageError
        As :func:`vertices_from_multiarray`, or an edge joining a vertex to itself. The
        information matrices are checked (symmetric, PSD) once, by :func:`graph_from_tables`.
    LimitError
        More rows than ``limits.max_edges``.
    """
    table, group = _table(
        msg, topic, EDGES_LABEL, _group_of_edge_columns, limits.max_edges, 'edges'
    )
    edge_ids = _integer_ids(table[:, :2].reshape(-1), topic, 'data', 'vertex id').reshape(-1, 2)
    loops = np.flatnonzero(edge_ids[:, 0] == edge_ids[:, 1])
    if loops.size:
        j = int(loops[0])
        raise MessageError(topic, 'data', f'row {j}: edge joins vertex {edge_ids[j, 0]} to itself')
    dof = group.dof
    return EdgeTable(group, edge_ids, table[:, 2:].reshape(-1, dof, dof))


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
    vertices: VertexTable, edges: EdgeTable, topic: str = 'pose_graph/edges'
) -> PoseGraph:
    """The pose graph of a paired vertices and edges message (see :func:`pairing_problem`).

    Raises
    ------
    MessageError
        When the two do not pair, or an edge's information is not symmetric PSD (the reason
        names the edge's row and ids), naming ``topic``.
    """
    problem = pairing_problem(vertices, edges)
    if problem is not None:
        raise MessageError(topic, 'data', problem)
    return _graph(
        topic, vertices.group, vertices.ids, vertices.poses, edges.edge_ids, edges.information
    )


def require_connected(graph: PoseGraph, topic: str) -> PoseGraph:
    """``graph`` if its edges connect every vertex, else :class:`MessageError`."""
    if graph.node_count == 0:
        raise MessageError(topic, 'data', 'the graph has no vertices')
    if not is_connected(graph.node_count, graph.edges):
        raise MessageError(topic, 'data', 'the graph is disconnected')
    return graph


def graph_from_markers(
    msg: Any,
    odometry_information: FloatArray,
    loop_closure_information: FloatArray,
    topic: str = 'slam_toolbox/graph_visualization',
    match_tolerance: float = 1e-3,
    limits: Limits = NO_LIMITS,
) -> PoseGraph:
    """Read slam_toolbox's graph visualization (visualization_msgs/MarkerArray), SE(2).

    Parameters
    ----------
    msg
        The MarkerArray: a SPHERE marker per vertex in namespace ``slam_toolbox``
        (``marker.id`` = vertex id, position = the vertex's, heading from its orientation) and
        LINE_LIST markers in ``slam_toolbox_edges`` holding each edge as a pair of points at its
        vertices' positions. DELETE and DELETEALL markers are skipped.
    odometry_information, loop_closure_information
        The constant ``3 x 3`` FIM given to edges between consecutive ids and to the others
        (the messages carry no uncertainty: the paper's constant-uncertainty case).
    topic
        For error messages.
    match_tolerance
        An edge point names the vertex nearest to it within this distance [m].
    limits
        ``max_nodes`` bounds the vertices, ``max_edges`` the edges.

    Raises
    ------
    MessageError
        Another marker type or namespace, a duplicate vertex id, a point that is not finite, an
        odd number of LINE_LIST points, a point with no vertex within the tolerance, an edge
        from a vertex to itself.
    LimitError
        Too many vertices or edges.
    """
    markers = list(_field(msg, 'markers', topic))
    vertex_ids: list[int] = []
    vertex_poses: list[Any] = []
    vertex_index: list[int] = []
    edge_points: list[FloatArray] = []
    edge_count = 0
    for i, marker in enumerate(markers):
        if marker.action in (DELETE, DELETEALL):
            continue
        if marker.action != ADD:
            raise MessageError(topic, f'markers[{i}].action', f'unknown action {marker.action}')
        if marker.ns == SLAM_TOOLBOX_VERTEX_NS and marker.type == SPHERE:
            vertex_ids.append(int(marker.id))
            vertex_poses.append(marker.pose)
            vertex_index.append(i)
            _check_limit(len(vertex_ids), limits.max_nodes, topic, 'markers', 'vertices')
        elif marker.ns == SLAM_TOOLBOX_EDGE_NS and marker.type == LINE_LIST:
            points = marker.points
            if len(points) % 2:
                raise MessageError(
                    topic, f'markers[{i}].points', f'odd number of points ({len(points)})'
                )
            edge_count += len(points) // 2
            _check_limit(edge_count, limits.max_edges, topic, 'markers', 'edges')
            edge_points.append(
                np.array([(p.x, p.y) for p in points], dtype=np.float64).reshape(-1, 2)
            )
        else:
            raise MessageError(
                topic,
                f'markers[{i}]',
                f'unexpected marker (ns {marker.ns!r}, type {marker.type}): expected SPHERE in '
                f'{SLAM_TOOLBOX_VERTEX_NS!r} or LINE_LIST in {SLAM_TOOLBOX_EDGE_NS!r}',
            )
    ids = np.array(vertex_ids, dtype=np.int64)
    if ids.size == 0:
        raise MessageError(topic, 'markers', f'no vertex markers in ns {SLAM_TOOLBOX_VERTEX_NS!r}')
    duplicate = _first_duplicate(ids)
    if duplicate is not None:
        raise MessageError(topic, 'markers', f'vertex id {duplicate} appears more than once')
    pose7 = _poses_array(vertex_poses)
    bad = np.flatnonzero(~np.isfinite(pose7).all(axis=1))
    if bad.size:
        raise MessageError(topic, f'markers[{vertex_index[int(bad[0])]}].pose', 'not finite')
    yaw = _yaw(pose7[:, 3:7], topic, 'markers.pose')
    poses = np.column_stack([pose7[:, :2], yaw])
    points = np.vstack(edge_points) if edge_points else np.zeros((0, 2))
    if not np.isfinite(points).all():
        raise MessageError(topic, 'markers.points', 'an edge point is not finite')
    distance, nearest = cKDTree(poses[:, :2]).query(points, distance_upper_bound=match_tolerance)
    unmatched = np.flatnonzero(~np.isfinite(distance))
    if unmatched.size:
        x, y = points[unmatched[0]]
        raise MessageError(
            topic,
            'markers.points',
            f'edge point ({x:.6g}, {y:.6g}) is not within {match_tolerance} m of any vertex',
        )
    edge_ids = ids[nearest].reshape(-1, 2)
    loops = np.flatnonzero(edge_ids[:, 0] == edge_ids[:, 1])
    if loops.size:
        raise MessageError(
            topic,
            'markers.points',
            f'edge {int(loops[0])} joins vertex {edge_ids[loops[0], 0]} '
            'to itself (two vertices closer than the match tolerance?)',
        )
    odometry = np.abs(edge_ids[:, 0] - edge_ids[:, 1]) == 1
    information = np.where(
        odometry[:, None, None],
        np.asarray(odometry_information),
        np.asarray(loop_closure_information),
    )
    return _graph(topic, Group.SE2, ids, poses, edge_ids, information, 'markers')


def graph_from_map_graph(
    msg: Any,
    projection: RtabmapProjection = RtabmapProjection.SE3,
    topic: str = 'rtabmap/mapGraph',
    limits: Limits = NO_LIMITS,
) -> PoseGraph:
    """Read an rtabmap_msgs/MapGraph: ``poses_id``, ``poses`` and ``links``.

    Each link's ``information`` is a ``6 x 6`` row-major FIM over ``x, y, z, roll, pitch, yaw``
    in the frame of ``from_id``. ``SE3`` keeps it whole (for small angles roll, pitch, yaw are
    the rotation vector of :mod:`graph_opt.core.lie`); ``SE2`` keeps the ``x, y, yaw`` rows and
    columns, the information conditioned on ``z, roll, pitch`` (exact in rtabmap's 3-DoF mode,
    where those are not estimated), and the poses' ``x, y, yaw``. Links with
    ``from_id == to_id`` (priors, gravity) are unary factors, not graph edges, and are skipped.

    Raises
    ------
    MessageError
        ``poses_id`` and ``poses`` of different lengths, duplicate ids, values that are not
        finite, a zero orientation quaternion, a link to an id not in ``poses_id``,
        information that is not PSD.
    LimitError
        Too many poses or links.
    """
    ids = np.asarray(_field(msg, 'poses_id', topic), dtype=np.int64).reshape(-1)
    poses_msg = list(_field(msg, 'poses', topic))
    links = list(_field(msg, 'links', topic))
    _check_limit(ids.size, limits.max_nodes, topic, 'poses_id', 'poses')
    _check_limit(len(links), limits.max_edges, topic, 'links', 'links')
    if ids.size != len(poses_msg):
        raise MessageError(
            topic, 'poses', f'{len(poses_msg)} poses for {ids.size} ids in poses_id'
        )
    pose7 = _poses_array(poses_msg)
    _check_finite(pose7, topic, 'poses')
    duplicate = _first_duplicate(ids)
    if duplicate is not None:
        raise MessageError(topic, 'poses_id', f'id {duplicate} appears more than once')
    from_to = np.array([(link.from_id, link.to_id) for link in links], dtype=np.int64)
    from_to = from_to.reshape(-1, 2)
    information = np.array(
        [np.asarray(link.information, dtype=np.float64) for link in links]
    ).reshape(-1, 36)
    binary = from_to[:, 0] != from_to[:, 1]
    kept = np.flatnonzero(binary)
    _check_finite(information[kept], topic, 'links.information')
    info6 = information[kept].reshape(-1, 6, 6)
    if projection is RtabmapProjection.SE2:
        group = Group.SE2
        axes = np.array(_RTABMAP_SE2_AXES)
        info = info6[:, axes[:, None], axes[None, :]]
        poses = np.column_stack([pose7[:, :2], _yaw(pose7[:, 3:7], topic, 'poses')])
    else:
        group = Group.SE3
        info = info6
        poses = pose7
        bad = np.flatnonzero(np.linalg.norm(pose7[:, 3:7], axis=1) < 1e-12)
        if bad.size:
            raise MessageError(topic, f'poses[{int(bad[0])}]', 'orientation quaternion is zero')
    for j, reason in information_problems(info):
        raise MessageError(topic, f'links[{int(kept[j])}].information', reason)
    known = np.isin(from_to[kept], ids)
    if not known.all():
        row, col = (int(v) for v in np.argwhere(~known)[0])
        raise MessageError(
            topic, f'links[{int(kept[row])}]', f'id {int(from_to[kept][row, col])} not in poses_id'
        )
    return _graph(topic, group, ids, poses, from_to[kept], info, 'links')


def graph_from_slam_toolbox_pose_graph(
    msg: Any, topic: str = 'slam_toolbox/pose_graph', limits: Limits = NO_LIMITS
) -> PoseGraph:
    """Read slam_toolbox's PoseGraph message (``nodes``, ``edges``), SE(2).

    ``nodes[i]`` has ``node_id`` and ``pose`` (geometry_msgs/Pose: x, y and the yaw of the
    orientation); ``edges[j]`` has ``source_id``, ``target_id`` and ``covariance``, a ``3 x 3``
    row-major covariance over ``x, y, theta`` that is inverted into the edge's information.

    Raises
    ------
    MessageError
        Duplicate ids, values that are not finite, an edge to an unknown node, a covariance
        that is not symmetric positive definite.
    LimitError
        Too many nodes or edges.
    """
    nodes = list(_field(msg, 'nodes', topic))
    edges = list(_field(msg, 'edges', topic))
    _check_limit(len(nodes), limits.max_nodes, topic, 'nodes', 'nodes')
    _check_limit(len(edges), limits.max_edges, topic, 'edges', 'edges')
    ids = np.array([node.node_id for node in nodes], dtype=np.int64)
    duplicate = _first_duplicate(ids)
    if duplicate is not None:
        raise MessageError(topic, 'nodes', f'node id {duplicate} appears more than once')
    pose7 = _poses_array([node.pose for node in nodes])
    _check_finite(pose7, topic, 'nodes')
    poses = np.column_stack([pose7[:, :2], _yaw(pose7[:, 3:7], topic, 'nodes.pose')])
    edge_ids = np.array(
        [(edge.source_id, edge.target_id) for edge in edges], dtype=np.int64
    ).reshape(-1, 2)
    covariance = np.array(
        [np.asarray(edge.covariance, dtype=np.float64) for edge in edges]
    ).reshape(-1, 3, 3)
    _check_finite(covariance, topic, 'edges.covariance')
    for j, reason in information_problems(covariance):
        raise MessageError(topic, f'edges[{j}].covariance', reason)
    scale = np.abs(covariance).max(axis=(1, 2), initial=0.0)
    unit = covariance / np.where(scale > 0.0, scale, 1.0)[:, None, None]  # no overflow at 1e308
    lam = np.linalg.eigvalsh(0.5 * (unit + np.swapaxes(unit, 1, 2)))
    singular = np.flatnonzero(lam[:, 0] <= 1e-12 * np.maximum(lam[:, -1], 1e-300))
    if singular.size:
        raise MessageError(
            topic, f'edges[{int(singular[0])}].covariance', 'not positive definite (singular)'
        )
    return _graph(topic, Group.SE2, ids, poses, edge_ids, np.linalg.inv(covariance), 'edges')


# ----------------------------------------------------------------------------- candidates


def _header(msg: Any, topic: str) -> tuple[str, int, int]:
    header = _field(msg, 'header', topic)
    return str(header.frame_id), int(header.stamp.sec), int(header.stamp.nanosec)


def _candidate_points(points: FloatArray, topic: str, field_name: str) -> FloatArray:
    if points.shape[0] < 2:
        raise MessageError(
            topic, field_name, f'a candidate needs at least two points, got {points.shape[0]}'
        )
    if not np.isfinite(points).all():
        raise MessageError(topic, field_name, 'a point is not finite')
    if not (np.linalg.norm(np.diff(points, axis=0), axis=1) > 0.0).any():
        raise MessageError(topic, field_name, 'the candidate has zero length')
    return points


def candidates_from_markers(
    msg: Any, topic: str = 'candidate_paths', limits: Limits = NO_LIMITS
) -> CandidateBatch:
    """Read a batch of candidates from a visualization_msgs/MarkerArray.

    One LINE_STRIP marker per candidate, ``marker.id`` = candidate id, points in the marker's
    frame (its ``pose`` is applied). DELETE and DELETEALL markers are skipped. The batch's
    frame and stamp are the first LINE_STRIP marker's header.

    Raises
    ------
    MessageError
        No candidates, another marker type, an unknown action, a duplicate id, fewer than two
        points, points that are not finite, a zero-length candidate, candidates in different
        frames.
    LimitError
        More candidates than ``limits.max_candidates`` or more points than
        ``limits.max_points_per_candidate``.
    """
    markers = list(_field(msg, 'markers', topic))
    candidates: list[Candidate] = []
    header: tuple[str, int, int] | None = None
    seen: set[int] = set()
    for i, marker in enumerate(markers):
        if marker.action in (DELETE, DELETEALL):
            continue
        if marker.action != ADD:
            raise MessageError(topic, f'markers[{i}].action', f'unknown action {marker.action}')
        if marker.type != LINE_STRIP:
            raise MessageError(
                topic,
                f'markers[{i}].type',
                f'expected LINE_STRIP ({LINE_STRIP}), got {marker.type}',
            )
        _check_limit(len(candidates) + 1, limits.max_candidates, topic, 'markers', 'candidates')
        candidate_id = int(marker.id)
        if candidate_id in seen:
            raise MessageError(topic, f'markers[{i}].id', f'candidate id {candidate_id} repeats')
        seen.add(candidate_id)
        this_header = _header(marker, f'{topic} markers[{i}]')
        if header is None:
            header = this_header
        elif this_header[0] != header[0]:
            raise MessageError(
                topic,
                f'markers[{i}].header.frame_id',
                f"{this_header[0]!r} differs from the first candidate's {header[0]!r}",
            )
        field_name = f'markers[{i}].points'
        _check_limit(
            len(marker.points), limits.max_points_per_candidate, topic, field_name, 'points'
        )
        points = np.array([(p.x, p.y, p.z) for p in marker.points], dtype=np.float64)
        points = points.reshape(-1, 3)
        pose = _poses_array([marker.pose])[0]
        if not np.isfinite(pose).all() or np.linalg.norm(pose[3:]) < 1e-12:
            raise MessageError(topic, f'markers[{i}].pose', 'not finite or zero quaternion')
        if np.any(pose != (0, 0, 0, 0, 0, 0, 1)):
            points = points @ lie.quaternion_to_matrix(pose[3:]).T + pose[:3]
        candidates.append(Candidate(candidate_id, _candidate_points(points, topic, field_name)))
    if header is None:
        raise MessageError(topic, 'markers', 'no LINE_STRIP candidates')
    return CandidateBatch(header[0], header[1], header[2], tuple(candidates))


def candidate_from_path(
    msg: Any, topic: str = 'candidate_path', limits: Limits = NO_LIMITS, candidate_id: int = 0
) -> CandidateBatch:
    """Read one candidate from a nav_msgs/Path (its poses' positions), as a batch of one.

    Raises
    ------
    MessageError
        Fewer than two poses, positions that are not finite, zero length.
    LimitError
        More poses than ``limits.max_points_per_candidate``.
    """
    poses = list(_field(msg, 'poses', topic))
    _check_limit(len(poses), limits.max_points_per_candidate, topic, 'poses', 'points')
    points = np.array(
        [(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in poses],
        dtype=np.float64,
    ).reshape(-1, 3)
    frame_id, sec, nanosec = _header(msg, topic)
    return CandidateBatch(
        frame_id,
        sec,
        nanosec,
        (Candidate(candidate_id, _candidate_points(points, topic, 'poses')),),
    )


# ----------------------------------------------------------------------------- outputs


@dataclass(frozen=True)
class OutputTypes:
    """Message classes the output builders instantiate (no-argument constructors, as rclpy's)."""

    float64_multi_array: Any
    multi_array_dimension: Any
    marker: Any
    marker_array: Any
    path: Any
    pose_stamped: Any
    point: Any


def ros_output_types() -> OutputTypes:
    """The installed ROS 2 message classes (std_msgs, visualization_msgs, nav_msgs...)."""
    from geometry_msgs.msg import Point, PoseStamped
    from nav_msgs.msg import Path
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    from visualization_msgs.msg import Marker, MarkerArray

    return OutputTypes(
        Float64MultiArray, MultiArrayDimension, Marker, MarkerArray, Path, PoseStamped, Point
    )


#: The message type of each :class:`OutputTypes` field, as rosbags and rosbag2 name them.
OUTPUT_MSGTYPES: dict[str, str] = {
    'float64_multi_array': 'std_msgs/msg/Float64MultiArray',
    'multi_array_dimension': 'std_msgs/msg/MultiArrayDimension',
    'marker': 'visualization_msgs/msg/Marker',
    'marker_array': 'visualization_msgs/msg/MarkerArray',
    'path': 'nav_msgs/msg/Path',
    'pose_stamped': 'geometry_msgs/msg/PoseStamped',
    'point': 'geometry_msgs/msg/Point',
}

_NUMPY_DTYPES = {
    'bool': np.bool_,
    'byte': np.uint8,
    'char': np.uint8,
    'octet': np.uint8,
    'int8': np.int8,
    'uint8': np.uint8,
    'int16': np.int16,
    'uint16': np.uint16,
    'int32': np.int32,
    'uint32': np.uint32,
    'int64': np.int64,
    'uint64': np.uint64,
    'float32': np.float32,
    'float64': np.float64,
}


def _default_value(typestore: Any, node: tuple[Any, Any]) -> Any:
    """The zero value of one rosbags field type (``(Nodetype, spec)`` of ``fielddefs``)."""
    kind, spec = node
    if kind.name == 'BASE':
        name = spec[0]
        if name in ('string', 'wstring'):
            return ''
        if name == 'bool':
            return False
        return 0.0 if name.startswith('float') else 0
    if kind.name == 'NAME':
        return default_message(typestore, spec)
    element, size = spec
    if element[0].name == 'BASE' and element[1][0] in _NUMPY_DTYPES:
        return np.zeros(size if kind.name == 'ARRAY' else 0, dtype=_NUMPY_DTYPES[element[1][0]])
    if kind.name == 'ARRAY':
        return [_default_value(typestore, element) for _ in range(size)]
    return []


def default_message(typestore: Any, msgtype: str) -> Any:
    """A rosbags message of ``msgtype`` with every field zero, empty or nested default.

    rosbags' message classes are dataclasses without defaults; this gives them the no-argument
    construction of rclpy's classes, so that the builders below fill them field by field.

    Examples
    --------
    >>> from rosbags.typesys import Stores, get_typestore
    >>> default_message(get_typestore(Stores.ROS2_JAZZY), 'geometry_msgs/msg/Point')
    geometry_msgs__msg__Point(x=0.0, y=0.0, z=0.0, __msgtype__='geometry_msgs/msg/Point')
    """
    _, fields = typestore.fielddefs[msgtype]
    values = {name: _default_value(typestore, node) for name, node in fields}
    return typestore.types[msgtype](**values)


def rosbags_output_types(typestore: Any = None) -> OutputTypes:
    """:class:`OutputTypes` of rosbags' message classes (default: the ROS 2 Jazzy typestore).

    The messages built are rosbags dataclasses: ``typestore.serialize_cdr(msg, msg.__msgtype__)``
    gives the bytes a ROS 2 publisher would send, so no ROS installation is needed to write the
    node's outputs into a bag.
    """
    if typestore is None:
        from rosbags.typesys import Stores, get_typestore

        typestore = get_typestore(Stores.ROS2_JAZZY)

    def factory(msgtype: str) -> Callable[[], Any]:
        def build() -> Any:
            return default_message(typestore, msgtype)

        return build

    return OutputTypes(**{field: factory(t) for field, t in OUTPUT_MSGTYPES.items()})


def _dimension(types: OutputTypes, label: str, size: int, stride: int) -> Any:
    dim = types.multi_array_dimension()
    dim.label = label
    dim.size = size
    dim.stride = stride
    return dim


def utilities_message(
    types: OutputTypes, ids: IntArray, criteria: Sequence[Criterion], utilities: FloatArray
) -> Any:
    """``candidate_utilities``: rows ``candidates``, columns ``id,<criterion>...``."""
    table = np.column_stack([np.asarray(ids, dtype=np.float64), utilities])
    columns = ['id'] + [c.value for c in criteria]
    return _table_message(types, CANDIDATES_LABEL, columns, table.reshape(len(ids), len(columns)))


def _criteria_columns(names: tuple[str, ...]) -> tuple[Criterion, ...]:
    if not names or names[0] != 'id':
        raise ValueError(f"expected 'id,<criterion>...', got {','.join(names)!r}")
    return tuple(Criterion.parse(name) for name in names[1:])


def utilities_from_multiarray(
    msg: Any, topic: str = 'candidate_utilities'
) -> tuple[IntArray, tuple[Criterion, ...], FloatArray]:
    """Read ``candidate_utilities`` back: ids ``(n,)``, criteria, utilities ``(n, c)``.

    NaN utilities are allowed (a criterion undefined for a graph).

    Raises
    ------
    MessageError
        As :func:`vertices_from_multiarray`.
    """
    table, criteria = _table(
        msg, topic, CANDIDATES_LABEL, _criteria_columns, None, 'rows', finite=False
    )
    ids = _integer_ids(table[:, 0], topic, 'data', 'id')
    return ids, criteria, table[:, 1:]


def _point(types: OutputTypes, xyz: FloatArray) -> Any:
    p = types.point()
    p.x, p.y, p.z = float(xyz[0]), float(xyz[1]), float(xyz[2])
    return p


def _stamp(target: Any, batch: CandidateBatch) -> None:
    target.header.frame_id = batch.frame_id
    target.header.stamp.sec = batch.stamp_sec
    target.header.stamp.nanosec = batch.stamp_nanosec


def utility_markers(
    types: OutputTypes,
    batch: CandidateBatch,
    utilities: FloatArray,
    criterion: Criterion,
    best: int | None,
) -> Any:
    """``candidate_utilities/markers``: each candidate coloured by utility, with a label.

    Colour runs from red (lowest utility of the batch under ``criterion``, the first column)
    to green (highest); NaN is grey. The best candidate's line is twice as wide. A DELETEALL
    marker first clears the previous batch. Namespaces: ``candidates`` (LINE_STRIP) and
    ``candidate_labels`` (TEXT_VIEW_FACING at the path's end), ``marker.id`` = candidate id.
    """
    column = np.asarray(utilities, dtype=np.float64)[:, 0]
    finite = column[np.isfinite(column)]
    low, high = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)
    span = high - low
    array = types.marker_array()
    clear = types.marker()
    clear.action = DELETEALL
    markers = [clear]
    for row, candidate in enumerate(batch.candidates):
        value = float(column[row])
        line = types.marker()
        _stamp(line, batch)
        line.ns = 'candidates'
        line.id = candidate.id
        line.type = LINE_STRIP
        line.action = ADD
        line.pose.orientation.w = 1.0
        line.scale.x = 0.2 if row == best else 0.1
        if math.isnan(value):
            line.color.r = line.color.g = line.color.b = 0.5
        else:
            fraction = (value - low) / span if span > 0 else 1.0
            line.color.r, line.color.g, line.color.b = 1.0 - fraction, fraction, 0.0
        line.color.a = 1.0
        line.points = [_point(types, p) for p in candidate.points]
        label = types.marker()
        _stamp(label, batch)
        label.ns = 'candidate_labels'
        label.id = candidate.id
        label.type = TEXT_VIEW_FACING
        label.action = ADD
        end = candidate.points[-1]
        label.pose.position.x, label.pose.position.y = float(end[0]), float(end[1])
        label.pose.position.z = float(end[2]) + 0.5
        label.pose.orientation.w = 1.0
        label.scale.z = 0.5
        label.color.r = label.color.g = label.color.b = label.color.a = 1.0
        label.text = f'{candidate.id}: {criterion.value} {value:.4g}'
        markers += [line, label]
    array.markers = markers
    return array


def best_path_message(types: OutputTypes, batch: CandidateBatch, best: int) -> Any:
    """``best_path``: the best candidate's points, each headed along the path (nav_msgs/Path)."""
    candidate = batch.candidates[best]
    path = types.path()
    _stamp(path, batch)
    yaw = segment_headings(candidate.points)
    yaw = np.append(yaw, yaw[-1])
    poses = []
    for xyz, heading in zip(candidate.points, yaw, strict=True):
        pose = types.pose_stamped()
        _stamp(pose, batch)
        pose.pose.position.x, pose.pose.position.y = float(xyz[0]), float(xyz[1])
        pose.pose.position.z = float(xyz[2])
        pose.pose.orientation.z = math.sin(heading / 2)
        pose.pose.orientation.w = math.cos(heading / 2)
        poses.append(pose)
    path.poses = poses
    return path


def _table_message(types: OutputTypes, row_label: str, columns: Sequence[str], table: Any) -> Any:
    table = np.ascontiguousarray(table, dtype=np.float64)
    rows, cols = table.shape
    msg = types.float64_multi_array()
    msg.layout.dim = [
        _dimension(types, row_label, rows, rows * cols),
        _dimension(types, ','.join(columns), cols, cols),
    ]
    msg.layout.data_offset = 0
    msg.data = table.reshape(-1)
    return msg


def graph_messages(types: OutputTypes, graph: PoseGraph) -> tuple[Any, Any]:
    """The ``pose_graph/vertices`` and ``pose_graph/edges`` messages of a graph with poses.

    The inverse of :func:`vertices_from_multiarray`, :func:`edges_from_multiarray` and
    :func:`graph_from_tables`, for publishers (SLAM adapters, replay, tests).
    """
    if graph.poses is None:
        raise GraphError('the vertices message needs poses and this graph has none')
    dof = graph.dof
    vertices = np.column_stack([graph.ids.astype(np.float64), graph.poses])
    edges = np.column_stack(
        [graph.ids[graph.edges].astype(np.float64), graph.information.reshape(-1, dof * dof)]
    )
    return (
        _table_message(types, VERTICES_LABEL, VERTEX_COLUMNS[graph.group], vertices),
        _table_message(types, EDGES_LABEL, edge_columns(graph.group), edges),
    )


def candidates_message(
    types: OutputTypes, paths: Sequence[Any], ids: Sequence[int], frame_id: str = 'map'
) -> Any:
    """A ``candidate_paths`` MarkerArray: one LINE_STRIP per path (``(k, 2)`` or ``(k, 3)``)."""
    array = types.marker_array()
    markers = []
    for candidate_id, path in zip(ids, paths, strict=True):
        points = np.asarray(path, dtype=np.float64)
        if points.shape[1] == 2:
            points = np.column_stack([points, np.zeros(points.shape[0])])
        marker = types.marker()
        marker.header.frame_id = frame_id
        marker.ns = 'candidates'
        marker.id = int(candidate_id)
        marker.type = LINE_STRIP
        marker.action = ADD
        marker.pose.orientation.w = 1.0
        marker.scale.x = 0.1
        marker.color.a = 1.0
        marker.points = [_point(types, p) for p in points]
        markers.append(marker)
    array.markers = markers
    return array
