"""Helpers shared by the message families: field access, limits, ids, tables, poses, frames.

Every helper raises :class:`~graph_opt.core.base.errors.MessageError` (or its subclasses) naming
the topic and the field, so the converters built on them report bad input the same way.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from graph_opt.core.base.errors import FrameMismatchError, GraphError, LimitError, MessageError
from graph_opt.core.graph import lie
from graph_opt.core.graph.graph_structure import is_connected
from graph_opt.core.graph.pose_graph import FloatArray, Group, IntArray, PoseGraph

T = TypeVar('T')

#: ``visualization_msgs/Marker`` constants (identical in every ROS 2 distribution).
SPHERE, LINE_STRIP, LINE_LIST, TEXT_VIEW_FACING = 2, 4, 5, 9
ADD, DELETE, DELETEALL = 0, 2, 3
#: Largest id a float64 column carries exactly.
MAX_EXACT_ID = 2.0**53


@dataclass(frozen=True)
class Limits:
    """Resource limits on incoming messages (``None``: unlimited)."""

    max_nodes: int | None = None
    max_edges: int | None = None
    max_candidates: int | None = None
    max_points_per_candidate: int | None = None
    #: Largest ``|x|, |y|, |z|`` of a candidate point [m].
    max_coordinate: float | None = None
    #: Longest candidate path [m] (``max_new_vertices_per_candidate * node_spacing``).
    max_path_length: float | None = None


NO_LIMITS = Limits()


def read_field(msg: Any, name: str, topic: str, path: str = '') -> Any:
    """``msg.<name>``, or :class:`MessageError` naming ``path.name`` when it is missing."""
    try:
        return getattr(msg, name)
    except AttributeError:
        where = f'{path}.{name}' if path else name
        raise MessageError(topic, where, 'field is missing (wrong message type?)') from None


def float_array(values: Any, topic: str, field_name: str) -> FloatArray:
    """A flat float64 view (or copy) of an array field."""
    try:
        return np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise MessageError(topic, field_name, f'not an array of numbers ({exc})') from None


def check_limit(count: int, limit: int | None, topic: str, field_name: str, what: str) -> None:
    """:class:`LimitError` when ``count`` exceeds ``limit``."""
    if limit is not None and count > limit:
        raise LimitError(topic, field_name, f'{count} {what} exceed the limit of {limit}')


def integer_ids(values: FloatArray, topic: str, field_name: str, what: str) -> IntArray:
    """Float ids as int64; each must be an integer carried exactly by a double.

    ``values`` is a column of ids or rows of them (an edge's ``from, to``): a refusal names
    the row of the first bad id.
    """
    wrong = (values != np.rint(values)) | (np.abs(values) > MAX_EXACT_ID)
    bad = np.argwhere(wrong)
    if bad.size:
        row = int(bad[0][0])
        raise MessageError(
            topic,
            field_name,
            f'row {row}: {what} {float(values[tuple(bad[0])])!r} is not an integer',
        )
    return values.astype(np.int64)


def first_duplicate(ids: IntArray) -> int | None:
    """The lowest id that appears twice, or ``None``."""
    ordered = np.sort(ids)
    dup = np.flatnonzero(np.diff(ordered) == 0)
    return None if dup.size == 0 else int(ordered[dup[0]])


def split_label(label: str) -> tuple[str, ...]:
    """Column names of a comma-separated label, stripped and lower-case.

    Examples
    --------
    >>> split_label('ID, X,y ,THETA')
    ('id', 'x', 'y', 'theta')
    """
    return tuple(part.strip().lower() for part in label.split(','))


def labelled_table(
    msg: Any,
    topic: str,
    row_label: str,
    parse_columns: Callable[[tuple[str, ...]], T],
    max_rows: int | None,
    what: str,
    finite: bool = True,
) -> tuple[FloatArray, T, tuple[str, ...]]:
    """Validate a self-describing 2-D Float64MultiArray: its ``(rows, cols)`` view, what
    ``parse_columns`` made of the column names, and the names (lower-case).

    Labels are compared case-insensitively (``VERTICES`` and ``ID,X,Y,THETA`` are read).
    """
    layout = read_field(msg, 'layout', topic)
    dims = list(read_field(layout, 'dim', topic, 'layout'))
    if len(dims) != 2:
        hint = (
            ' (the ExplORB-SLAM layout? set graph_layout: explorb_slam)' if len(dims) == 1 else ''
        )
        raise MessageError(
            topic, 'layout.dim', f'expected 2 dimensions (rows, columns), got {len(dims)}{hint}'
        )
    rows_dim, cols_dim = dims
    if str(rows_dim.label).strip().lower() != row_label:
        raise MessageError(
            topic, 'layout.dim[0].label', f'expected {row_label!r}, got {rows_dim.label!r}'
        )
    names = split_label(str(cols_dim.label))
    try:
        parsed = parse_columns(names)
    except ValueError as exc:
        raise MessageError(topic, 'layout.dim[1].label', str(exc)) from None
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
    check_limit(rows, max_rows, topic, 'layout.dim[0].size', what)
    table = _data_rows(msg, layout, topic, rows, cols)
    ok = np.isfinite(table) if finite else ~np.isinf(table)
    if not ok.all():
        row, col = (int(v) for v in np.argwhere(~ok)[0])
        raise MessageError(topic, 'data', f'row {row}, column {names[col]!r} is not finite')
    return table, parsed, names


def _data_rows(msg: Any, layout: Any, topic: str, rows: int, cols: int) -> FloatArray:
    offset = int(layout.data_offset)
    data = float_array(read_field(msg, 'data', topic), topic, 'data')
    if data.size != offset + rows * cols:
        raise MessageError(
            topic,
            'data',
            f'expected {offset + rows * cols} values (data_offset {offset} + {rows} x {cols}), '
            f'got {data.size}',
        )
    return data[offset:].reshape(rows, cols)


def strided_table(
    msg: Any, topic: str, row_length: int, max_rows: int | None, what: str
) -> FloatArray:
    """A Float64MultiArray with one dimension of ``size`` values in rows of ``stride``.

    The layout of ExplORB-SLAM's ``vertex_list`` and ``edge_list``: ``dim[0].size`` is the
    total number of values, ``dim[0].stride`` the row length; labels are not used. Returns the
    ``(rows, row_length)`` view; every value must be finite.
    """
    layout = read_field(msg, 'layout', topic)
    dims = list(read_field(layout, 'dim', topic, 'layout'))
    if len(dims) != 1:
        raise MessageError(
            topic,
            'layout.dim',
            f'expected 1 dimension (size = all values, stride = {row_length}), got {len(dims)}',
        )
    size, stride = int(dims[0].size), int(dims[0].stride)
    if stride != row_length:
        raise MessageError(topic, 'layout.dim[0].stride', f'expected {row_length}, got {stride}')
    if size % stride:
        raise MessageError(
            topic, 'layout.dim[0].size', f'{size} values are not whole rows of {stride}'
        )
    rows = size // stride
    check_limit(rows, max_rows, topic, 'layout.dim[0].size', what)
    table = _data_rows(msg, layout, topic, rows, stride)
    bad = np.argwhere(~np.isfinite(table))
    if bad.size:
        raise MessageError(
            topic, 'data', f'row {int(bad[0, 0])}, column {int(bad[0, 1])} is not finite'
        )
    return table


def build_graph(
    topic: str,
    group: Group,
    ids: Any,
    poses: Any,
    edge_ids: Any,
    information: Any,
    field_name: str = 'data',
    information_checked: bool = False,
) -> PoseGraph:
    """:meth:`PoseGraph.from_arrays`, its errors as :class:`MessageError` on ``field_name``
    (``information_checked``: as there, the caller checked and symmetrised ``information``)."""
    try:
        return PoseGraph.from_arrays(
            group, ids, poses, edge_ids, information, information_checked=information_checked
        )
    except GraphError as exc:
        raise MessageError(topic, field_name, str(exc)) from None


def require_connected(graph: PoseGraph, topic: str) -> PoseGraph:
    """``graph`` if its edges connect every vertex, else :class:`MessageError`."""
    if graph.node_count == 0:
        raise MessageError(topic, 'data', 'the graph has no vertices')
    if not is_connected(graph.node_count, graph.edges):
        raise MessageError(topic, 'data', 'the graph is disconnected')
    return graph


def yaw_of_quaternions(quaternions: FloatArray, topic: str, field_name: str) -> FloatArray:
    """Yaw of ``(n, 4)`` ``x, y, z, w`` quaternions; a zero quaternion is an error."""
    norms = np.linalg.norm(quaternions, axis=1)
    bad = np.flatnonzero(~(norms > 1e-12))
    if bad.size:
        raise MessageError(
            topic, field_name, f'item {int(bad[0])}: orientation quaternion is zero'
        )
    r = lie.quaternion_to_matrix(quaternions)
    return np.arctan2(r[:, 1, 0], r[:, 0, 0])


def poses_array(poses: Sequence[Any]) -> FloatArray:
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


def check_finite(values: FloatArray, topic: str, field_name: str) -> None:
    """:class:`MessageError` naming ``field_name[i]`` for the first item that is not finite."""
    bad = np.flatnonzero(~np.isfinite(values).all(axis=tuple(range(1, values.ndim))))
    if bad.size:
        raise MessageError(topic, f'{field_name}[{int(bad[0])}]', 'value is not finite')


def header_of(msg: Any, topic: str) -> tuple[str, int, int]:
    """``(frame_id, sec, nanosec)`` of a message's ``header``."""
    header = read_field(msg, 'header', topic)
    return str(header.frame_id), int(header.stamp.sec), int(header.stamp.nanosec)


def check_frame(frame_id: str, expected: str | None, topic: str, field_name: str) -> None:
    """:class:`FrameMismatchError` when ``frame_id`` is set and is not ``expected``.

    An empty ``frame_id`` is taken to be ``expected``; ``expected=None`` checks nothing.
    graph_opt does not transform between frames (tf2): that is the publisher's job.

    Examples
    --------
    >>> check_frame('', 'map', 'candidate_path', 'header.frame_id')
    >>> check_frame('odom', 'map', 'candidate_path', 'header.frame_id')  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    graph_opt.core.base.errors.FrameMismatchError: candidate_path: header.frame_id: frame 'odom'...
    """
    if expected is not None and frame_id and frame_id != expected:
        raise FrameMismatchError(
            topic,
            field_name,
            f'frame {frame_id!r} is not the map frame {expected!r} (graph_opt does not '
            f'transform between frames: publish in {expected!r})',
        )
