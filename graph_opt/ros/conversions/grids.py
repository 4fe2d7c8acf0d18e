"""Occupancy grids and robot poses: nav_msgs/OccupancyGrid, PoseWithCovarianceStamped, the
robot's latest pose-graph vertex; read by field name, built from a given message class.

* :func:`grid_from_occupancy` reads an OccupancyGrid (``info.resolution``, ``info.width``,
  ``info.height``, ``info.origin``, ``data`` row-major, row 0 at the origin) into the core's
  :class:`~graph_opt.core.grid.planning.GridGeometry` and an ``int8`` array;
  :func:`occupancy_message` is its inverse (for simulators, bags and tests).
* :func:`pose_from_pose_message` reads a geometry_msgs/PoseWithCovarianceStamped (as
  slam_toolbox publishes on ``pose``) or a PoseStamped: ``(x, y, yaw)``.
* :func:`latest_vertex_pose` is the robot's pose as the pose graph knows it: the vertex with
  the highest id, from ``pose_graph/vertices`` (:class:`VertexTable`) or from slam_toolbox's
  graph markers (:func:`latest_marker_vertex`).

rclpy's messages hold ``data`` as ``array.array('b')`` and rosbags' as numpy arrays: both are
read without a Python loop.
"""

from __future__ import annotations

import array
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from graph_opt.core.base.errors import LimitError, MessageError
from graph_opt.core.graph.pose_graph import Group
from graph_opt.core.grid.planning import GridError, GridGeometry
from graph_opt.ros.conversions.labelled import VertexTable
from graph_opt.ros.conversions.slam_toolbox import SLAM_TOOLBOX_VERTEX_NS
from graph_opt.ros.conversions.validation import (
    DELETE,
    DELETEALL,
    SPHERE,
    check_frame,
    header_of,
    read_field,
)

#: Grids with more cells are refused before their data is read (a 20 000 x 20 000 map).
DEFAULT_MAX_CELLS = 400_000_000


@dataclass(frozen=True, eq=False)
class OccupancyGridData:
    """An OccupancyGrid read: where it lies, its values, its header."""

    geometry: GridGeometry
    #: ``(height, width)`` int8: -1 unknown, 0..100 occupancy probability.
    data: np.ndarray
    frame_id: str
    stamp_sec: int
    stamp_nanosec: int

    @property
    def stamp(self) -> float:
        """Header stamp [s]."""
        return self.stamp_sec + 1e-9 * self.stamp_nanosec


def _yaw(orientation: Any, topic: str, field_name: str) -> float:
    x, y, z, w = (float(orientation.x), float(orientation.y), float(orientation.z),
                  float(orientation.w))  # fmt: skip
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(norm) and norm > 1e-12):
        raise MessageError(topic, field_name, 'orientation quaternion is zero or not finite')
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _finite(value: Any, topic: str, field_name: str) -> float:
    number = float(value)
    if not math.isfinite(number):
        raise MessageError(topic, field_name, f'value is not finite: {number!r}')
    return number


def grid_from_occupancy(
    msg: Any,
    topic: str = 'map',
    map_frame: str | None = None,
    max_cells: int = DEFAULT_MAX_CELLS,
) -> OccupancyGridData:
    """Read a nav_msgs/OccupancyGrid.

    Raises
    ------
    MessageError
        A non-positive or non-finite resolution, a zero size, ``data`` of another length than
        ``width * height``, values outside ``-1..100``, a non-finite origin.
    LimitError
        More than ``max_cells`` cells.
    FrameMismatchError
        A non-empty ``header.frame_id`` other than ``map_frame``.
    """
    frame_id, sec, nanosec = header_of(msg, topic)
    check_frame(frame_id, map_frame, topic, 'header.frame_id')
    info = read_field(msg, 'info', topic)
    width, height = int(info.width), int(info.height)
    if width < 1 or height < 1:
        raise MessageError(topic, 'info.width', f'the grid is empty ({width} x {height})')
    if width * height > max_cells:
        raise LimitError(
            topic, 'info', f'{width} x {height} cells exceed the limit of {max_cells}'
        )
    resolution = _finite(info.resolution, topic, 'info.resolution')
    if resolution <= 0.0:
        raise MessageError(topic, 'info.resolution', f'must be > 0, got {resolution!r}')
    origin = info.origin
    ox = _finite(origin.position.x, topic, 'info.origin.position.x')
    oy = _finite(origin.position.y, topic, 'info.origin.position.y')
    yaw = _yaw(origin.orientation, topic, 'info.origin.orientation')
    raw = read_field(msg, 'data', topic)
    if isinstance(raw, array.array | bytes | bytearray | memoryview):
        values = np.frombuffer(raw, dtype=np.int8)
    else:
        values = np.asarray(raw)
        if values.dtype.kind not in 'iu':
            raise MessageError(topic, 'data', f'expected int8 values, got {values.dtype}')
        values = values.astype(np.int8, copy=False)
    if values.size != width * height:
        raise MessageError(
            topic, 'data', f'{values.size} values for {width} x {height} = {width * height} cells'
        )
    if values.size and (int(values.min()) < -1 or int(values.max()) > 100):
        raise MessageError(
            topic, 'data', f'values must be -1 or 0..100, got {values.min()}..{values.max()}'
        )
    try:
        geometry = GridGeometry(resolution, ox, oy, (height, width), yaw)
    except GridError as exc:
        raise MessageError(topic, 'info', str(exc)) from None
    return OccupancyGridData(geometry, values.reshape(height, width), frame_id, sec, nanosec)


def occupancy_message(
    msg: Any, grid: np.ndarray, geometry: GridGeometry, frame_id: str, stamp: tuple[int, int]
) -> Any:
    """Fill an empty OccupancyGrid ``msg`` (rclpy's, or rosbags' default message) and return it.

    ``data`` is given as ``array.array('b')`` when the message's is one (rclpy), else as a
    numpy ``int8`` array (rosbags).
    """
    values = np.ascontiguousarray(grid, dtype=np.int8)
    if values.shape != tuple(geometry.shape):
        raise GridError(f'grid shape {values.shape} differs from geometry {geometry.shape}')
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp[0]), int(stamp[1])
    info = msg.info
    info.map_load_time.sec, info.map_load_time.nanosec = int(stamp[0]), int(stamp[1])
    info.resolution = float(geometry.resolution)
    info.height, info.width = int(values.shape[0]), int(values.shape[1])
    info.origin.position.x = float(geometry.origin_x)
    info.origin.position.y = float(geometry.origin_y)
    info.origin.position.z = 0.0
    info.origin.orientation.z = math.sin(geometry.origin_yaw / 2.0)
    info.origin.orientation.w = math.cos(geometry.origin_yaw / 2.0)
    if isinstance(msg.data, array.array):
        msg.data = array.array('b', values.tobytes())
    else:
        msg.data = values.reshape(-1).copy()
    return msg


def pose_from_pose_message(
    msg: Any, topic: str = 'pose', map_frame: str | None = None
) -> tuple[float, float, float]:
    """``(x, y, yaw)`` of a PoseWithCovarianceStamped (``pose.pose``) or PoseStamped (``pose``).

    Raises
    ------
    MessageError
        A non-finite position or a zero quaternion.
    FrameMismatchError
        A non-empty ``header.frame_id`` other than ``map_frame``.
    """
    frame_id, _, _ = header_of(msg, topic)
    check_frame(frame_id, map_frame, topic, 'header.frame_id')
    pose = read_field(msg, 'pose', topic)
    field_name = 'pose'
    if hasattr(pose, 'covariance') and hasattr(pose, 'pose'):
        pose, field_name = pose.pose, 'pose.pose'
    x = _finite(pose.position.x, topic, f'{field_name}.position.x')
    y = _finite(pose.position.y, topic, f'{field_name}.position.y')
    return x, y, _yaw(pose.orientation, topic, f'{field_name}.orientation')


def latest_vertex_pose(table: VertexTable) -> tuple[int, float, float, float] | None:
    """``(id, x, y, yaw)`` of the vertex with the highest id (``None`` for no vertices).

    SE(3) vertices give their x, y and the yaw of their quaternion.
    """
    if table.ids.size == 0:
        return None
    k = int(np.argmax(table.ids))
    pose = table.poses[k]
    if table.group is Group.SE2:
        return int(table.ids[k]), float(pose[0]), float(pose[1]), float(pose[2])
    qx, qy, qz, qw = (float(v) for v in pose[3:7])
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return int(table.ids[k]), float(pose[0]), float(pose[1]), yaw


def latest_marker_vertex(
    msg: Any, topic: str = 'slam_toolbox/graph_visualization', map_frame: str | None = None
) -> tuple[int, float, float, float] | None:
    """``(id, x, y, yaw)`` of the highest-id SPHERE in namespace ``slam_toolbox`` of slam_toolbox's
    graph MarkerArray (``None`` when there is none); other markers are ignored.

    Raises
    ------
    MessageError
        A vertex marker's position is not finite.
    FrameMismatchError
        A vertex marker stamped in a non-empty frame other than ``map_frame``.
    """
    best: tuple[int, Any] | None = None
    for k, marker in enumerate(read_field(msg, 'markers', topic)):
        if int(marker.action) in (DELETE, DELETEALL) or int(marker.type) != SPHERE:
            continue
        if str(marker.ns) != SLAM_TOOLBOX_VERTEX_NS:
            continue
        if best is None or int(marker.id) > best[0]:
            check_frame(
                str(marker.header.frame_id), map_frame, topic, f'markers[{k}].header.frame_id'
            )
            best = (int(marker.id), marker)
    if best is None:
        return None
    vertex_id, marker = best
    x = _finite(marker.pose.position.x, topic, 'markers.pose.position.x')
    y = _finite(marker.pose.position.y, topic, 'markers.pose.position.y')
    o = marker.pose.orientation
    zero = float(o.x) == float(o.y) == float(o.z) == float(o.w) == 0.0
    yaw = 0.0 if zero else _yaw(o, topic, 'markers.pose.orientation')
    return vertex_id, x, y, yaw


#: Colours of :func:`frontier_markers` by kind (r, g, b).
FRONTIER_COLOURS = {
    'candidate': (0.1, 0.8, 0.1),
    'blacklisted': (0.9, 0.1, 0.1),
    'unreachable': (0.5, 0.5, 0.5),
}
_POINTS = 8


def frontier_markers(
    types: Any, plan: Any, geometry: GridGeometry, frame_id: str, stamp: tuple[int, int]
) -> Any:
    """``explore/frontiers``: a DELETEALL, then one POINTS marker per frontier of a
    :class:`~graph_opt.core.loop.frontier_goals.CandidatePlan`, in namespace
    ``frontiers_<kind>`` (``candidate`` green, ``blacklisted`` red, ``unreachable`` grey)."""
    clear = types.marker()
    clear.action = DELETEALL
    markers = [clear]
    kinds = [(f, 'unreachable') for f in plan.frontiers if not f.reachable]
    kinds += [(f, 'blacklisted') for f in plan.blacklisted]
    kinds += [(c.frontier, 'candidate') for c in plan.candidates]
    for k, (frontier, kind) in enumerate(kinds):
        marker = types.marker()
        marker.header.frame_id = frame_id
        marker.header.stamp.sec, marker.header.stamp.nanosec = int(stamp[0]), int(stamp[1])
        marker.ns, marker.id, marker.type = f'frontiers_{kind}', k, _POINTS
        marker.pose.orientation.w = 1.0
        marker.scale.x = marker.scale.y = float(geometry.resolution)
        marker.color.r, marker.color.g, marker.color.b = FRONTIER_COLOURS[kind]
        marker.color.a = 1.0
        points = []
        for x, y in geometry.cell_to_world(frontier.cells):
            point = types.point()
            point.x, point.y = float(x), float(y)
            points.append(point)
        marker.points = points
        markers.append(marker)
    array = types.marker_array()
    array.markers = markers
    return array


def goal_path_message(
    types: Any, path: Any, heading: float, frame_id: str, stamp: tuple[int, int]
) -> Any:
    """A nav_msgs/Path of the ``(M, 2)`` points, each pose headed to the next point, the last
    one ``heading`` [rad] (the goal: ``message.poses[-1]`` is the ``goal_pose``)."""
    points = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if len(points) >= 2:
        steps = np.diff(points, axis=0)
        yaws = np.append(np.arctan2(steps[:, 1], steps[:, 0]), heading)
    else:
        yaws = np.full(len(points), heading)
    message = types.path()
    message.header.frame_id = frame_id
    message.header.stamp.sec, message.header.stamp.nanosec = int(stamp[0]), int(stamp[1])
    poses = []
    for (x, y), yaw in zip(points, yaws, strict=True):
        pose = types.pose_stamped()
        pose.header.frame_id = frame_id
        pose.header.stamp.sec, pose.header.stamp.nanosec = int(stamp[0]), int(stamp[1])
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        pose.pose.orientation.z = math.sin(float(yaw) / 2.0)
        pose.pose.orientation.w = math.cos(float(yaw) / 2.0)
        poses.append(pose)
    message.poses = poses
    return message
