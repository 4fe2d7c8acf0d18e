"""What the server publishes (utilities, markers, best path) and what its peers publish
(graph tables, candidate markers), built from message classes given as an :class:`OutputTypes`.

The builders take the classes as arguments, so this module imports no ROS package until
:func:`ros_output_types` is called; :func:`rosbags_output_types` gives rosbags' classes, whose
messages serialize to the bytes a ROS 2 publisher sends.
"""

from __future__ import annotations

import array
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.graph.pose_graph import FloatArray, IntArray, PoseGraph
from graph_opt.core.scoring.candidate_geometry import segment_headings
from graph_opt.ros.conversions.candidates import CandidateBatch
from graph_opt.ros.conversions.explorb_slam import explorb_tables
from graph_opt.ros.conversions.labelled import (
    EDGES_LABEL,
    VERTEX_COLUMNS,
    VERTICES_LABEL,
    edge_columns,
)
from graph_opt.ros.conversions.validation import (
    ADD,
    DELETEALL,
    LINE_STRIP,
    TEXT_VIEW_FACING,
    integer_ids,
    labelled_table,
)

#: Row label of ``candidate_utilities``.
CANDIDATES_LABEL = 'candidates'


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


#: The columns of ``candidate_utilities`` before the criteria: which batch (``stamp``) and
#: which graph (``graph_stamp``, ``graph_vertices``, ``graph_latest_id``) an answer belongs to,
#: and whether it re-scores a batch answered before (``rescore``: 1, else 0).
REPLY_COLUMNS = ('id', 'stamp', 'graph_stamp', 'graph_vertices', 'graph_latest_id', 'rescore')


@dataclass(frozen=True)
class GraphIdentity:
    """Which graph an answer was scored on, as ``candidate_utilities`` names it.

    ``stamp`` is the graph message's header stamp [s], or the time the server received it when
    the message has none (``pose_graph/*`` tables); ``vertices`` the graph's vertex count and
    ``latest_id`` its highest vertex id (the robot's current vertex).
    """

    stamp: float
    vertices: int
    latest_id: int

    @classmethod
    def of(cls, graph: PoseGraph, stamp: float) -> GraphIdentity:
        """The identity of ``graph`` received (or stamped) at ``stamp`` seconds."""
        return cls(float(stamp), int(graph.node_count), int(np.max(graph.ids)))


def utilities_message(
    types: OutputTypes,
    ids: IntArray,
    criteria: Sequence[Criterion],
    utilities: FloatArray,
    stamp: float = 0.0,
    graph: GraphIdentity | None = None,
    rescore: bool = False,
) -> Any:
    """``candidate_utilities``: rows ``candidates``, columns :data:`REPLY_COLUMNS` then one per
    criterion (``id,stamp,graph_stamp,graph_vertices,graph_latest_id,rescore,D``).

    ``stamp`` is the answered batch's header stamp in seconds (float64, the same in every
    row), so a planner can tell which of its batches an answer belongs to; the ``graph_*``
    columns name the graph it was scored on (NaN when ``graph`` is ``None``), so a planner can
    drop an answer scored on an older graph than one it has; ``rescore`` is 1 when the batch was
    answered before and this answer scores it again (a newer graph or a parameter change).
    """
    count = len(ids)
    known = graph is not None
    header = [
        float(stamp),
        graph.stamp if known else np.nan,
        graph.vertices if known else np.nan,
        graph.latest_id if known else np.nan,
        1.0 if rescore else 0.0,
    ]
    table = np.column_stack(
        [np.asarray(ids, dtype=np.float64), np.tile(header, (count, 1)), utilities]
    )
    columns = [*REPLY_COLUMNS, *(c.value for c in criteria)]
    return _table_message(types, CANDIDATES_LABEL, columns, table.reshape(count, len(columns)))


@dataclass(frozen=True, eq=False)
class UtilityTable:
    """A ``candidate_utilities`` message read back.

    Tables recorded before a column existed read it as NaN (``stamp``, the ``graph_*``
    columns) or 0 (``rescore``).
    """

    #: Candidate ids, ``(n,)``.
    ids: IntArray
    #: The answered batch's stamp [s] per row, ``(n,)``; NaN when the message has no ``stamp``.
    stamps: FloatArray
    criteria: tuple[Criterion, ...]
    #: ``(n, len(criteria))``, larger is better; NaN where a criterion is undefined.
    utilities: FloatArray
    #: The ``graph_stamp``, ``graph_vertices``, ``graph_latest_id`` and ``rescore`` columns'
    #: value (the same in every row; NaN, or 0 for ``rescore``, when absent or no rows).
    graph_stamp: float = float('nan')
    graph_vertices: float = float('nan')
    graph_latest_id: float = float('nan')
    rescore: bool = False

    @property
    def stamp(self) -> float:
        """The answered batch's stamp [s] (NaN for an empty or stamp-less table)."""
        return float(self.stamps[0]) if self.stamps.size else float('nan')


@dataclass(frozen=True)
class _UtilityColumns:
    """Where the columns of a ``candidate_utilities`` table are (``None``: absent)."""

    id: int
    reply: dict[str, int | None]
    values: list[int]
    criteria: tuple[Criterion, ...]


def _utility_columns(names: tuple[str, ...]) -> _UtilityColumns:
    if 'id' not in names:
        raise ValueError(
            f"expected '{','.join(REPLY_COLUMNS)},<criterion>...', got {','.join(names)!r}"
        )
    values = [k for k, n in enumerate(names) if n not in REPLY_COLUMNS]
    return _UtilityColumns(
        names.index('id'),
        {n: names.index(n) if n in names else None for n in REPLY_COLUMNS[1:]},
        values,
        tuple(Criterion.parse(names[k]) for k in values),
    )


def utilities_from_multiarray(msg: Any, topic: str = 'candidate_utilities') -> UtilityTable:
    """Read ``candidate_utilities`` back, its columns found by their labels (any order, any
    case); a table without ``stamp`` or the ``graph_*`` columns (recorded before they existed)
    reads them as NaN, one without ``rescore`` as 0.

    NaN utilities are allowed (a criterion undefined for a graph).

    Raises
    ------
    MessageError
        As :func:`~graph_opt.ros.conversions.labelled.vertices_from_multiarray`.
    """
    table, columns, _ = labelled_table(
        msg, topic, CANDIDATES_LABEL, _utility_columns, None, 'rows', finite=False
    )
    ids = integer_ids(table[:, columns.id], topic, 'data', 'id')

    def column(name: str) -> FloatArray:
        k = columns.reply[name]
        return table[:, k] if k is not None else np.full(ids.size, np.nan)

    def first(name: str) -> float:
        values = column(name)
        return float(values[0]) if values.size else float('nan')

    rescore = first('rescore')
    return UtilityTable(
        ids,
        column('stamp'),
        columns.criteria,
        table[:, columns.values],
        graph_stamp=first('graph_stamp'),
        graph_vertices=first('graph_vertices'),
        graph_latest_id=first('graph_latest_id'),
        rescore=bool(rescore == rescore and rescore != 0.0),
    )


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
    set_float64_data(msg, table)
    return msg


def set_float64_data(msg: Any, values: Any) -> None:
    """Set a ``float64[]`` field ``msg.data`` to ``values`` (flattened), in the message's own
    array type: an ``array.array('d')`` for rclpy, whose setter copies a numpy array element
    by element (15 ms for city10000's 1.8 MB edges table, against 2 ms for its bytes), and
    numpy for rosbags."""
    flat = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    if isinstance(msg.data, array.array):
        msg.data = array.array('d', flat.tobytes())
    else:
        msg.data = flat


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
    types: OutputTypes,
    paths: Sequence[Any],
    ids: Sequence[int],
    frame_id: str = 'map',
    stamp: tuple[int, int] = (0, 0),
) -> Any:
    """A ``candidate_paths`` MarkerArray: one LINE_STRIP per path (``(k, 2)`` or ``(k, 3)``),
    every marker stamped ``stamp`` (``(sec, nanosec)``) in ``frame_id``."""
    array = types.marker_array()
    markers = []
    for candidate_id, path in zip(ids, paths, strict=True):
        points = np.asarray(path, dtype=np.float64)
        if points.shape[1] == 2:
            points = np.column_stack([points, np.zeros(points.shape[0])])
        marker = types.marker()
        marker.header.frame_id = frame_id
        marker.header.stamp.sec, marker.header.stamp.nanosec = int(stamp[0]), int(stamp[1])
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


def explorb_graph_messages(types: OutputTypes, graph: PoseGraph) -> tuple[Any, Any]:
    """``vertex_list`` and ``edge_list`` as ExplORB-SLAM publishes them, for an SE(3) graph:
    one layout dimension (``size`` = all values, ``stride`` = the row length, no label).

    See :func:`~graph_opt.ros.conversions.explorb_slam.explorb_tables` for the rows.
    """
    messages = []
    for rows in explorb_tables(graph):
        msg = types.float64_multi_array()
        msg.layout.dim = [_dimension(types, '', rows.size, rows.shape[1])]
        msg.layout.data_offset = 0
        set_float64_data(msg, rows)
        messages.append(msg)
    return messages[0], messages[1]
