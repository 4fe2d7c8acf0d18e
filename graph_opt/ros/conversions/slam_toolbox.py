"""slam_toolbox's messages: its graph visualization markers and its PoseGraph, SE(2)."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from graph_opt.core.base.errors import MessageError
from graph_opt.core.graph.pose_graph import FloatArray, Group, PoseGraph, information_problems
from graph_opt.ros.conversions.validation import (
    ADD,
    DELETE,
    DELETEALL,
    LINE_LIST,
    NO_LIMITS,
    SPHERE,
    Limits,
    build_graph,
    check_finite,
    check_frame,
    check_limit,
    first_duplicate,
    poses_array,
    read_field,
    yaw_of_quaternions,
)

#: slam_toolbox's marker namespaces (its loop_closure_assistant).
SLAM_TOOLBOX_VERTEX_NS = 'slam_toolbox'
SLAM_TOOLBOX_EDGE_NS = 'slam_toolbox_edges'


def graph_from_markers(
    msg: Any,
    odometry_information: FloatArray,
    loop_closure_information: FloatArray,
    topic: str = 'slam_toolbox/graph_visualization',
    match_tolerance: float = 1e-3,
    limits: Limits = NO_LIMITS,
    map_frame: str | None = None,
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
    map_frame
        The frame the server works in: a marker stamped in another (non-empty) frame is
        refused; ``None`` checks nothing.

    Raises
    ------
    MessageError
        Another marker type or namespace, a duplicate vertex id, a point that is not finite, an
        odd number of LINE_LIST points, a point with no vertex within the tolerance (naming the
        marker and the point), an edge from a vertex to itself.
    FrameMismatchError
        A marker in a frame other than ``map_frame``.
    LimitError
        Too many vertices or edges.
    """
    markers = list(read_field(msg, 'markers', topic))
    vertex_ids: list[int] = []
    vertex_poses: list[Any] = []
    vertex_index: list[int] = []
    edge_points: list[FloatArray] = []
    edge_markers: list[int] = []
    edge_count = 0
    for i, marker in enumerate(markers):
        if marker.action in (DELETE, DELETEALL):
            continue
        if marker.action != ADD:
            raise MessageError(topic, f'markers[{i}].action', f'unknown action {marker.action}')
        check_frame(str(marker.header.frame_id), map_frame, topic, f'markers[{i}].header.frame_id')
        if marker.ns == SLAM_TOOLBOX_VERTEX_NS and marker.type == SPHERE:
            vertex_ids.append(int(marker.id))
            vertex_poses.append(marker.pose)
            vertex_index.append(i)
            check_limit(len(vertex_ids), limits.max_nodes, topic, 'markers', 'vertices')
        elif marker.ns == SLAM_TOOLBOX_EDGE_NS and marker.type == LINE_LIST:
            points = marker.points
            if len(points) % 2:
                raise MessageError(
                    topic, f'markers[{i}].points', f'odd number of points ({len(points)})'
                )
            edge_count += len(points) // 2
            check_limit(edge_count, limits.max_edges, topic, 'markers', 'edges')
            edge_points.append(
                np.array([(p.x, p.y) for p in points], dtype=np.float64).reshape(-1, 2)
            )
            edge_markers.append(i)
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
    duplicate = first_duplicate(ids)
    if duplicate is not None:
        raise MessageError(topic, 'markers', f'vertex id {duplicate} appears more than once')
    pose7 = poses_array(vertex_poses)
    bad = np.flatnonzero(~np.isfinite(pose7).all(axis=1))
    if bad.size:
        raise MessageError(topic, f'markers[{vertex_index[int(bad[0])]}].pose', 'not finite')
    yaw = yaw_of_quaternions(pose7[:, 3:7], topic, 'markers.pose')
    poses = np.column_stack([pose7[:, :2], yaw])
    points = np.vstack(edge_points) if edge_points else np.zeros((0, 2))
    # Marker index and point index within it, of every edge point, for error messages.
    sizes = [block.shape[0] for block in edge_points]
    marker_of_point = np.repeat(np.array(edge_markers, dtype=np.int64), sizes)
    point_in_marker = np.arange(points.shape[0]) - np.repeat(
        np.cumsum([0, *sizes[:-1]]), sizes
    ).astype(np.int64)

    def where(k: int) -> str:
        return f'markers[{int(marker_of_point[k])}].points[{int(point_in_marker[k])}]'

    bad_points = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if bad_points.size:
        raise MessageError(topic, where(int(bad_points[0])), 'an edge point is not finite')
    distance, nearest = cKDTree(poses[:, :2]).query(points, distance_upper_bound=match_tolerance)
    unmatched = np.flatnonzero(~np.isfinite(distance))
    if unmatched.size:
        k = int(unmatched[0])
        x, y = points[k]
        raise MessageError(
            topic,
            where(k),
            f'edge point ({x:.6g}, {y:.6g}) is not within {match_tolerance} m of any vertex',
        )
    edge_ids = ids[nearest].reshape(-1, 2)
    loops = np.flatnonzero(edge_ids[:, 0] == edge_ids[:, 1])
    if loops.size:
        k = 2 * int(loops[0])
        raise MessageError(
            topic,
            where(k),
            f'edge {int(loops[0])} joins vertex {edge_ids[loops[0], 0]} '
            'to itself (two vertices closer than the match tolerance?)',
        )
    odometry = np.abs(edge_ids[:, 0] - edge_ids[:, 1]) == 1
    information = np.where(
        odometry[:, None, None],
        np.asarray(odometry_information),
        np.asarray(loop_closure_information),
    )
    return build_graph(topic, Group.SE2, ids, poses, edge_ids, information, 'markers')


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
    nodes = list(read_field(msg, 'nodes', topic))
    edges = list(read_field(msg, 'edges', topic))
    check_limit(len(nodes), limits.max_nodes, topic, 'nodes', 'nodes')
    check_limit(len(edges), limits.max_edges, topic, 'edges', 'edges')
    ids = np.array([node.node_id for node in nodes], dtype=np.int64)
    duplicate = first_duplicate(ids)
    if duplicate is not None:
        raise MessageError(topic, 'nodes', f'node id {duplicate} appears more than once')
    pose7 = poses_array([node.pose for node in nodes])
    check_finite(pose7, topic, 'nodes')
    poses = np.column_stack([pose7[:, :2], yaw_of_quaternions(pose7[:, 3:7], topic, 'nodes.pose')])
    edge_ids = np.array(
        [(edge.source_id, edge.target_id) for edge in edges], dtype=np.int64
    ).reshape(-1, 2)
    covariance = np.array(
        [np.asarray(edge.covariance, dtype=np.float64) for edge in edges]
    ).reshape(-1, 3, 3)
    check_finite(covariance, topic, 'edges.covariance')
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
    return build_graph(topic, Group.SE2, ids, poses, edge_ids, np.linalg.inv(covariance), 'edges')
