"""OccupancyGrid, pose and latest-vertex conversions on rosbags' Jazzy messages (no ROS needed),
and the explorer's parameter table against config/explorer.yaml."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import yaml
from ros_harness import REPO

from graph_opt.core.base.errors import FrameMismatchError, LimitError, MessageError
from graph_opt.core.graph.pose_graph import Group
from graph_opt.core.grid.planning import GridGeometry
from graph_opt.ros.conversions import rosbags_output_types, vertices_from_multiarray
from graph_opt.ros.conversions.grids import (
    frontier_markers,
    grid_from_occupancy,
    latest_marker_vertex,
    latest_vertex_pose,
    occupancy_message,
    pose_from_pose_message,
)
from graph_opt.ros.conversions.labelled import VertexTable
from graph_opt.ros.conversions.outputs import default_message
from graph_opt.ros.explorer_parameters import (
    EXPLORER_PARAMETERS,
    PoseSource,
    default_values,
    explorer_settings,
)


@pytest.fixture(scope='module')
def store() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def test_occupancy_grid_round_trip_through_cdr(store: Any) -> None:
    grid = np.arange(-1, 101, dtype=np.int8)[:60].reshape(6, 10)
    geometry = GridGeometry(0.05, -1.5, 2.0, (6, 10), origin_yaw=0.3)
    msg = occupancy_message(
        default_message(store, 'nav_msgs/msg/OccupancyGrid'), grid, geometry, 'map', (7, 5)
    )
    raw = store.serialize_cdr(msg, 'nav_msgs/msg/OccupancyGrid')
    back = grid_from_occupancy(store.deserialize_cdr(raw, 'nav_msgs/msg/OccupancyGrid'))
    np.testing.assert_array_equal(back.data, grid)
    assert back.geometry.shape == (6, 10) and back.geometry.resolution == pytest.approx(0.05)
    assert back.geometry.origin_yaw == pytest.approx(0.3)
    assert (back.geometry.origin_x, back.geometry.origin_y) == (-1.5, 2.0)
    assert back.frame_id == 'map' and back.stamp == pytest.approx(7 + 5e-9)


def test_bad_grids_name_the_field(store: Any) -> None:
    geometry = GridGeometry(0.1, 0.0, 0.0, (2, 3))
    msg = occupancy_message(
        default_message(store, 'nav_msgs/msg/OccupancyGrid'),
        np.zeros((2, 3), dtype=np.int8),
        geometry,
        'map',
        (0, 0),
    )
    with pytest.raises(FrameMismatchError, match="map: header.frame_id: frame 'map'"):
        grid_from_occupancy(msg, map_frame='world')
    with pytest.raises(LimitError, match='exceed the limit of 5'):
        grid_from_occupancy(msg, max_cells=5)
    msg.data = np.zeros(5, dtype=np.int8)
    with pytest.raises(MessageError, match=r'map: data: 5 values for 3 x 2 = 6 cells'):
        grid_from_occupancy(msg)
    msg.data = np.full(6, 120, dtype=np.int8)
    with pytest.raises(MessageError, match='values must be -1 or 0..100'):
        grid_from_occupancy(msg)
    msg.data = np.zeros(6, dtype=np.int8)
    msg.info.resolution = 0.0
    with pytest.raises(MessageError, match=r'map: info.resolution: must be > 0'):
        grid_from_occupancy(msg)


def test_pose_with_covariance_and_pose_stamped(store: Any) -> None:
    msg = default_message(store, 'geometry_msgs/msg/PoseWithCovarianceStamped')
    msg.header.frame_id = 'map'
    msg.pose.pose.position.x, msg.pose.pose.position.y = 1.5, -2.0
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(0.4), math.cos(0.4)
    x, y, yaw = pose_from_pose_message(msg, map_frame='map')
    assert (x, y) == (1.5, -2.0) and yaw == pytest.approx(0.8)
    stamped = default_message(store, 'geometry_msgs/msg/PoseStamped')
    stamped.pose.orientation.w = 1.0
    stamped.pose.position.x = 3.0
    assert pose_from_pose_message(stamped) == (3.0, 0.0, 0.0)
    stamped.pose.orientation.w = 0.0
    with pytest.raises(MessageError, match='pose: pose.orientation: orientation quaternion'):
        pose_from_pose_message(stamped)


def test_latest_vertex_from_the_table_and_from_slam_toolbox_markers(store: Any) -> None:
    table = VertexTable(
        Group.SE2, np.array([4, 9, 2]), np.array([[0, 0, 0], [1.0, 2.0, 0.5], [3, 3, 3.0]])
    )
    assert latest_vertex_pose(table) == (9, 1.0, 2.0, 0.5)
    assert latest_vertex_pose(VertexTable(Group.SE2, np.zeros(0, int), np.zeros((0, 3)))) is None
    types = rosbags_output_types(store)
    markers = []
    for vid, x in [(3, 1.0), (7, 2.0), (5, 3.0)]:
        marker = types.marker()
        marker.header.frame_id = 'map'
        marker.ns, marker.id, marker.type = 'slam_toolbox', vid, 2
        marker.pose.position.x = x
        markers.append(marker)
    edge = types.marker()
    edge.ns, edge.id, edge.type = 'slam_toolbox_edges', 99, 5
    array = types.marker_array()
    array.markers = [*markers, edge]
    assert latest_marker_vertex(array) == (7, 2.0, 0.0, 0.0)
    markers[1].header.frame_id = 'odom'
    with pytest.raises(FrameMismatchError, match=r'markers\[1\].header.frame_id'):
        latest_marker_vertex(array, map_frame='map')
    empty = types.marker_array()
    assert latest_marker_vertex(empty) is None


def test_latest_vertex_from_a_labelled_message(store: Any) -> None:
    from graph_opt.core.graph.pose_graph import PoseGraph
    from graph_opt.ros.conversions import graph_messages

    graph = PoseGraph(
        Group.SE2,
        np.array([0, 1]),
        np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.25]]),
        np.array([[0, 1]]),
        np.eye(3)[None],
    )
    vertices, _ = graph_messages(rosbags_output_types(store), graph)
    assert latest_vertex_pose(vertices_from_multiarray(vertices)) == (1, 1.0, 0.5, 0.25)


def test_parameters_table_matches_the_config_file_and_validates() -> None:
    config = yaml.safe_load((REPO / 'config' / 'explorer.yaml').read_text())
    # '/**': the file applies in a namespace too (a key 'explorer' matches only /explorer).
    assert config['/**']['ros__parameters'] == default_values()
    settings = explorer_settings(default_values())
    assert settings.weights.potential_scale == 3.0 and settings.weights.gain_scale == 1.0
    assert settings.pose_source is PoseSource.GRAPH
    assert len({spec.name for spec in EXPLORER_PARAMETERS}) == len(EXPLORER_PARAMETERS)
    for name, value, match in [
        ('rule', 'greedy', "rule: 'greedy' is not one of: baseline, graph_opt"),
        ('robot_radius', -1.0, 'robot_radius: -1.0 is outside 0 to 100'),
        ('utility_criterion', 'X', "utility_criterion: 'X' is not empty or one of"),
        ('map_frame', ' ', 'map_frame: must not be empty'),
    ]:
        with pytest.raises(ValueError, match=match):
            explorer_settings({**default_values(), name: value})


def test_frontier_markers_colour_each_kind(store: Any) -> None:
    from graph_opt.core.loop.frontier_goals import PlanSettings, plan_candidates

    grid = np.full((20, 30), -1, dtype=np.int8)
    grid[:, :10] = 0
    grid[5:8, 20] = 0  # seen through a gap: unreachable
    geometry = GridGeometry(0.1, 0.0, 0.0, grid.shape)
    plan = plan_candidates(grid, geometry, (0.3, 1.0), PlanSettings(0.1, 65, 0.2))
    array = frontier_markers(rosbags_output_types(store), plan, geometry, 'map', (3, 0))
    assert array.markers[0].action == 3
    kinds = sorted(m.ns for m in array.markers[1:])
    assert kinds == ['frontiers_candidate', 'frontiers_unreachable']
    candidate = next(m for m in array.markers if m.ns == 'frontiers_candidate')
    assert len(candidate.points) == 20 and candidate.color.g == pytest.approx(0.8)
    store.serialize_cdr(array, 'visualization_msgs/msg/MarkerArray')


def test_goal_path_message_heads_each_pose_to_the_next(store: Any) -> None:
    from graph_opt.ros.conversions.grids import goal_path_message

    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    msg = goal_path_message(rosbags_output_types(store), path, 0.3, 'map', (2, 5))
    yaws = [2 * math.atan2(p.pose.orientation.z, p.pose.orientation.w) for p in msg.poses]
    np.testing.assert_allclose(yaws, [0.0, math.pi / 2, 0.3], atol=1e-12)
    assert [p.pose.position.y for p in msg.poses] == [0.0, 0.0, 1.0]
    assert msg.header.frame_id == 'map' and msg.poses[-1].header.stamp.nanosec == 5
    single = goal_path_message(rosbags_output_types(store), path[:1], -0.5, 'map', (0, 0))
    assert len(single.poses) == 1
    assert 2 * math.atan2(
        single.poses[0].pose.orientation.z, single.poses[0].pose.orientation.w
    ) == (pytest.approx(-0.5))
    store.serialize_cdr(msg, 'nav_msgs/msg/Path')
