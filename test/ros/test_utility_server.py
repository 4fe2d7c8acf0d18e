"""The real ``utility_server`` executable, over real DDS on loopback, against the core."""

from __future__ import annotations

import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
import yaml
from ros_harness import REPO, SERVER_EXECUTABLE, Peer, ServerProcess, ros_environment
from scipy.spatial import cKDTree

from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.scoring.candidate_geometry import candidate_extension
from graph_opt.ros import conversions
from graph_opt.ros.settings import ServerSettings, settings_from_parameters

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
DOMAIN_OFFSET = 0
PARAMS_FILE = REPO / 'config' / 'utility_server.yaml'
SERVER_ARGS = ('--params-file', str(PARAMS_FILE), '-p', 'warning_throttle_sec:=0.0')
TYPES = conversions.ros_output_types()


@dataclass
class Received:
    """Every ``candidate_utilities`` message, converted, plus the latest markers and path."""

    utilities: list[conversions.UtilityTable] = field(default_factory=list)
    markers: Any = None
    best_path: Any = None


class Channels:
    """The server's topics under ``namespace``, seen from the test's peer node."""

    def __init__(self, peer: Peer, namespace: str = '') -> None:
        from nav_msgs.msg import Path
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray
        from visualization_msgs.msg import MarkerArray

        node = peer.node
        self.peer = peer
        prefix = namespace.rstrip('/') + '/' if namespace else ''
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.vertices = node.create_publisher(
            Float64MultiArray, prefix + 'pose_graph/vertices', latched
        )
        self.edges = node.create_publisher(Float64MultiArray, prefix + 'pose_graph/edges', latched)
        self.marker_graph = node.create_publisher(
            MarkerArray, prefix + 'slam_toolbox/graph_visualization', 1
        )
        self.candidates = node.create_publisher(MarkerArray, prefix + 'candidate_paths', 1)
        self.candidate_path = node.create_publisher(Path, prefix + 'candidate_path', 1)
        self.received = Received()
        outputs = [
            node.create_subscription(
                Float64MultiArray, prefix + 'candidate_utilities', self._on_utilities, 10
            ),
            node.create_subscription(
                MarkerArray, prefix + 'candidate_utilities/markers', self._on_markers, 10
            ),
            node.create_subscription(Path, prefix + 'best_path', self._on_best_path, 10),
        ]
        inputs = [self.vertices, self.edges, self.marker_graph, self.candidates]
        peer.wait_matched([*inputs, self.candidate_path], outputs)

    def _on_utilities(self, msg: Any) -> None:
        self.received.utilities.append(conversions.utilities_from_multiarray(msg))

    def _on_markers(self, msg: Any) -> None:
        self.received.markers = msg

    def _on_best_path(self, msg: Any) -> None:
        self.received.best_path = msg

    def publish_graph(self, graph: PoseGraph) -> None:
        vertices, edges = conversions.graph_messages(TYPES, graph)
        self.vertices.publish(vertices)
        self.edges.publish(edges)

    def publish_candidates(self, ids: list[int], paths: list[np.ndarray]) -> None:
        self.candidates.publish(conversions.candidates_message(TYPES, paths, ids))

    def wait_for_utilities(
        self, ids: list[int], matches: Callable[[np.ndarray], bool], timeout: float = 15.0
    ) -> np.ndarray:
        """The utilities of the first message for ``ids`` that ``matches``; fail if none comes.

        Topics are not ordered with each other, so the server may first score new candidates on
        the previous graph: wait for the answer the test expects, then check it.
        """
        seen = 0

        def arrived() -> bool:
            nonlocal seen
            for table in self.received.utilities[seen:]:
                seen += 1
                if table.ids.tolist() == ids and matches(table.utilities):
                    self.match = table.utilities
                    return True
            return False

        if not self.peer.spin_until(arrived, timeout):
            last = self.received.utilities[-1] if self.received.utilities else None
            pytest.fail(f'no matching utilities for candidates {ids}; last received: {last}')
        return self.match


@pytest.fixture(scope='module')
def settings() -> ServerSettings:
    values = yaml.safe_load(PARAMS_FILE.read_text())['/**']['ros__parameters']
    return settings_from_parameters(values)


@pytest.fixture(scope='module')
def server(start_server: Callable[..., ServerProcess]) -> ServerProcess:
    return start_server(*SERVER_ARGS)


@pytest.fixture(scope='module')
def channels(peer: Peer, server: ServerProcess) -> Channels:
    return Channels(peer)


def expected_utilities(
    graph: PoseGraph, paths: list[np.ndarray], settings: ServerSettings
) -> np.ndarray:
    return settings.score(graph, paths)


@dataclass
class MitbBatch:
    graph: PoseGraph
    ids: list[int]
    paths: list[np.ndarray]
    #: Rows: back along the recent trail, and exploration of the same length; a real return
    #: to places visited long ago, and exploration of that length.
    trail: int
    trail_exploration: int
    loop: int
    exploration: int
    utilities: np.ndarray


def open_direction(graph: PoseGraph, length: float, clearance: float) -> np.ndarray:
    """A straight path of ``length`` from the latest vertex that passes no vertex closer than
    ``clearance`` (after its first 30 %)."""
    assert graph.poses is not None
    xy = graph.poses[:, :2]
    here, tree = xy[-1], cKDTree(xy)
    for angle in np.linspace(0, 2 * np.pi, 72, endpoint=False):
        end = here + length * np.array([np.cos(angle), np.sin(angle)])
        samples = here + np.linspace(0.3, 1, 30)[:, None] * (end - here)
        if np.all(tree.query(samples)[0] > clearance):
            return np.array([here, end])
    raise AssertionError(f'no open direction of {length:.1f} m from the latest vertex')


def path_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


@pytest.fixture(scope='module')
def mitb(channels: Channels, settings: ServerSettings) -> MitbBatch:
    """MITb's graph and seven candidates from its latest vertex, scored by the server.

    Candidate 14 drives back along the last 8 vertices (only 2-8 ids older than the robot's:
    its own trail, no loop closure), 15 as far into the open; 16 drives back 15 vertices, to
    places visited 10 and more ids before the robot's vertex (loop closures), 17 as far into
    the open.
    """
    graph = read_g2o(REPO / 'graph_opt' / 'data' / 'MITb.g2o')
    assert graph.poses is not None
    xy = graph.poses[:, :2]
    here = xy[-1]
    clearance = 2 * settings.models[Group.SE2].loop_closure_radius
    trail_path, loop_path = xy[-1:-9:-1], xy[-1:-16:-1]
    trail_exploration = open_direction(graph, path_length(trail_path), clearance)
    loop_exploration = open_direction(graph, path_length(loop_path), clearance)
    rng = np.random.default_rng(3)
    others = [here + np.cumsum(rng.normal(0, 3, (6, 2)), axis=0) for _ in range(3)]
    paths = [np.vstack([here, p]) for p in others]
    paths += [trail_path, trail_exploration, loop_path, loop_exploration]
    ids = [11, 12, 13, 14, 15, 16, 17]
    expected = expected_utilities(graph, paths, settings)
    channels.publish_graph(graph)
    channels.publish_candidates(ids, paths)
    utilities = channels.wait_for_utilities(
        ids, lambda got: np.allclose(got, expected, rtol=1e-12, atol=0)
    )
    return MitbBatch(graph, ids, paths, 3, 4, 5, 6, utilities)


def test_mitb_utilities_match_the_core(mitb: MitbBatch, settings: ServerSettings) -> None:
    expected = expected_utilities(mitb.graph, mitb.paths, settings)
    assert mitb.utilities.shape == (7, len(settings.criteria))
    np.testing.assert_allclose(mitb.utilities, expected, rtol=1e-12)


def test_loop_closure_outscores_exploration_of_the_same_length(
    mitb: MitbBatch, settings: ServerSettings
) -> None:
    model = settings.models[Group.SE2]
    loop = candidate_extension(mitb.graph, mitb.paths[mitb.loop], model)
    exploration = candidate_extension(mitb.graph, mitb.paths[mitb.exploration], model)
    assert loop.path_length == pytest.approx(exploration.path_length)
    assert loop.loop_closure_count >= 1
    assert exploration.loop_closure_count == 0
    d = settings.criteria.index(Criterion.D)
    assert mitb.utilities[mitb.loop, d] > mitb.utilities[mitb.exploration, d]


def test_driving_back_along_the_recent_trail_scores_exactly_as_exploration(
    mitb: MitbBatch, settings: ServerSettings
) -> None:
    """The robot's own recent vertices are not loop closures: the gap is counted from the
    robot's vertex, so a path back over the last few metres closes nothing (issue 9, item 6)."""
    model = settings.models[Group.SE2]
    trail = candidate_extension(mitb.graph, mitb.paths[mitb.trail], model)
    exploration = candidate_extension(mitb.graph, mitb.paths[mitb.trail_exploration], model)
    assert trail.path_length == pytest.approx(exploration.path_length)
    assert trail.loop_closure_count == exploration.loop_closure_count == 0
    assert mitb.utilities[mitb.trail].tolist() == mitb.utilities[mitb.trail_exploration].tolist()
    assert mitb.utilities[mitb.loop, 0] > mitb.utilities[mitb.trail, 0]


def test_best_path_and_markers_follow_the_utilities(mitb: MitbBatch, channels: Channels) -> None:
    best = int(np.argmax(mitb.utilities[:, 0]))
    assert channels.peer.spin_until(
        lambda: (
            channels.received.best_path is not None
            and len(channels.received.best_path.poses) == len(mitb.paths[best])
        )
    )
    got = np.array(
        [(p.pose.position.x, p.pose.position.y) for p in channels.received.best_path.poses]
    )
    np.testing.assert_allclose(got, mitb.paths[best])
    markers = channels.received.markers.markers
    lines = {m.id: m for m in markers if m.ns == 'candidates'}
    labels = {m.id: m.text for m in markers if m.ns == 'candidate_labels'}
    assert sorted(lines) == mitb.ids and sorted(labels) == mitb.ids
    assert lines[mitb.ids[best]].color.g == pytest.approx(1.0)


def square_markers(side: int) -> tuple[Any, np.ndarray, np.ndarray]:
    """slam_toolbox-style markers of a square loop of vertices 1 m apart, closed at the end.

    Returns the MarkerArray, the vertices' ``(x, y)`` (ids 1, 2, ...) and the edges' rows.
    """
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    corners = np.array([[0, 0], [side, 0], [side, side], [0, side], [0, 0]], dtype=float)
    xy = np.vstack(
        [np.linspace(corners[k], corners[k + 1], side, endpoint=False) for k in range(4)]
    )
    spheres = []
    for row, (x, y) in enumerate(xy):
        sphere = Marker(ns='slam_toolbox', id=row + 1, type=Marker.SPHERE)
        sphere.header.frame_id = 'map'
        sphere.pose.position.x, sphere.pose.position.y = float(x), float(y)
        sphere.pose.orientation.w = 1.0
        spheres.append(sphere)
    pairs = np.array([(i, i + 1) for i in range(len(xy) - 1)] + [(len(xy) - 1, 0)])
    edges = Marker(ns='slam_toolbox_edges', id=0, type=Marker.LINE_LIST)
    edges.pose.orientation.w = 1.0
    edges.points = [Point(x=float(xy[k, 0]), y=float(xy[k, 1])) for k in pairs.reshape(-1)]
    return MarkerArray(markers=[Marker(action=Marker.DELETEALL), *spheres, edges]), xy, pairs


def test_slam_toolbox_markers_end_to_end(channels: Channels, settings: ServerSettings) -> None:
    array, xy, pairs = square_markers(6)
    ids = np.arange(1, len(xy) + 1)
    odometry = np.abs(np.diff(ids[pairs], axis=1)[:, 0]) == 1
    information = np.where(
        odometry[:, None, None],
        settings.marker_odometry_information,
        settings.marker_loop_closure_information,
    )
    graph = PoseGraph.from_arrays(
        Group.SE2, ids, np.column_stack([xy, np.zeros(len(xy))]), ids[pairs], information
    )
    paths = [np.array([xy[-1], [3.0, 3.0], [0.0, 0.0]]), np.array([xy[-1], [-5.0, 10.0]])]
    expected = expected_utilities(graph, paths, settings)
    channels.marker_graph.publish(array)
    channels.publish_candidates([21, 22], paths)
    got = channels.wait_for_utilities(
        [21, 22], lambda values: np.allclose(values, expected, rtol=1e-12, atol=0)
    )
    np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_malformed_messages_are_rejected_and_the_node_keeps_serving(
    channels: Channels, server: ServerProcess, settings: ServerSettings
) -> None:
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    bad = Float64MultiArray()
    bad.layout.dim = [
        MultiArrayDimension(label='vertices', size=2, stride=6),
        MultiArrayDimension(label='id,x,y', size=3, stride=3),
    ]
    bad.data = [0.0, 0.0, 0.0, 1.0, 1.0, 0.0]
    channels.vertices.publish(bad)
    server.wait_for_log(r'pose_graph/vertices: layout\.dim\[1\]\.label')
    channels.publish_candidates([31], [np.array([[0.0, 0.0]])])
    server.wait_for_log(r'candidate_paths: markers\[0\]\.points: a candidate needs at least two')
    assert server.process.poll() is None

    graph = PoseGraph.from_arrays(
        Group.SE2,
        [0, 1, 2],
        [[0, 0, 0], [1, 0, 0], [2, 0, 0]],
        [[0, 1], [1, 2]],
        [np.eye(3), np.eye(3)],
    )
    paths = [np.array([[2.0, 0.0], [2.0, 3.0]])]
    expected = expected_utilities(graph, paths, settings)
    channels.publish_graph(graph)
    channels.publish_candidates([32], paths)
    channels.wait_for_utilities([32], lambda values: np.allclose(values, expected, rtol=1e-12))


def test_parameters_are_validated_at_run_time(
    channels: Channels, settings: ServerSettings
) -> None:
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    peer = channels.peer
    client = AsyncParameterClient(peer.node, 'utility_server')
    assert client.wait_for_services(timeout_sec=10.0)

    def set_parameter(name: str, value: Any) -> Any:
        future = client.set_parameters([Parameter(name, value=value)])
        peer.executor.spin_until_future_complete(future, timeout_sec=10.0)
        return future.result().results[0]

    assert not set_parameter('node_spacing', -1.0).successful
    refused = set_parameter('criteria', ['D', 'X'])
    assert not refused.successful and 'criteria' in refused.reason
    assert not set_parameter('graph_durability', 'volatile').successful
    assert set_parameter('criteria', ['D', 'T']).successful
    try:
        graph = PoseGraph.from_arrays(
            Group.SE2, [0, 1], [[0, 0, 0], [1, 0, 0]], [[0, 1]], [np.eye(3)]
        )
        paths = [np.array([[1.0, 0.0], [4.0, 0.0]])]
        two = settings_from_parameters(
            {
                **yaml.safe_load(PARAMS_FILE.read_text())['/**']['ros__parameters'],
                'criteria': ['D', 'T'],
            }
        )
        expected = expected_utilities(graph, paths, two)
        channels.publish_graph(graph)
        channels.publish_candidates([41], paths)
        got = channels.wait_for_utilities(
            [41], lambda values: values.shape == (1, 2) and np.allclose(values, expected)
        )
        assert channels.received.utilities[-1].criteria == (Criterion.D, Criterion.T)
        np.testing.assert_allclose(got, expected, rtol=1e-12)
    finally:
        assert set_parameter('criteria', ['D']).successful


def test_namespace_remap(
    peer: Peer, start_server: Callable[..., ServerProcess], settings: ServerSettings
) -> None:
    robot = start_server(*SERVER_ARGS, '-r', '__ns:=/robot1')
    assert peer.spin_until(
        lambda: ('utility_server', '/robot1') in peer.node.get_node_names_and_namespaces()
    )
    robot1 = Channels(peer, '/robot1')
    graph = PoseGraph.from_arrays(
        Group.SE2,
        [5, 6, 7],
        [[0, 0, 0], [0, 1, 0], [0, 2, 0]],
        [[5, 6], [6, 7]],
        [np.eye(3), 2 * np.eye(3)],
    )
    paths = [np.array([[0.0, 2.0], [0.0, 5.0]]), np.array([[0.0, 2.0], [1.0, 1.0], [0.0, 0.0]])]
    expected = expected_utilities(graph, paths, settings)
    robot1.publish_graph(graph)
    robot1.publish_candidates([51, 52], paths)
    robot1.wait_for_utilities([51, 52], lambda values: np.allclose(values, expected, rtol=1e-12))
    assert robot.stop() == 0, robot.log()


@pytest.mark.parametrize(
    ('parameter', 'reason'),
    [
        ('criteria:=[D, X]', "invalid parameters: criteria: unknown criterion 'X'"),
        ("map_frame:=''", 'invalid parameters: map_frame: must not be empty'),
    ],
)
def test_invalid_start_up_parameters_exit_with_code_2(
    module_domain: int, parameter: str, reason: str
) -> None:
    done = subprocess.run(
        [str(SERVER_EXECUTABLE), '--ros-args', '-p', parameter],
        env=ros_environment(module_domain),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 2, done.stderr
    assert reason in done.stderr


def test_a_graph_growing_by_keyframes_scores_as_the_core(
    channels: Channels, settings: ServerSettings
) -> None:
    """A SLAM node publishing per keyframe: MITb's first 700 vertices, then 701, 704 and 712
    (its edges in the order they were made). The server scores the grown graphs on the 700
    vertices' factorization (``graph_opt.core.scoring.grown_scorer``); the core here factors each
    one (nothing kept), and both agree to rounding."""
    from graph_opt.core.information import edge_weights

    whole = read_g2o(REPO / 'graph_opt' / 'data' / 'MITb.g2o')
    ordered = whole.select_edges(np.argsort(whole.edges.max(axis=1), kind='stable'))
    for count in (700, 701, 704, 712):
        graph = ordered.induced_by_first(count)
        assert graph.poses is not None
        here = graph.poses[-1, :2]
        paths = [
            np.array([here, here + 5.0 * np.array([np.cos(a), np.sin(a)])])
            for a in (0.3, 2.4, 4.5)
        ]
        ids = [10 * count + i for i in range(len(paths))]
        edge_weights.forget()
        expected = expected_utilities(graph, paths, settings)
        channels.publish_graph(graph)
        channels.publish_candidates(ids, paths)
        got = channels.wait_for_utilities(
            ids,
            lambda u, e=expected: u.shape == e.shape and bool(np.allclose(u, e, rtol=1e-9)),
        )
        np.testing.assert_allclose(got, expected, rtol=1e-10)
