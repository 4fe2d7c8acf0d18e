"""utility_server at its defaults with a SLAM node and a planner written by someone else.

The peers here are written the usual rclpy way from the node's documentation
(docs/utility_server.md), not with the package's helpers: default-QoS and latched publishers
in either start order, upper-case labels, the paper authors' ExplORB-SLAM arrays, batches sent
back to back and matched to their answers by the ``stamp`` column, candidates in the wrong
frame, parameter changes, an integer for a double parameter, and Ctrl-C (an empty
``map_frame`` is refused in ``test_utility_server.py``, with the other start-up errors).
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
from ros_harness import REPO, Peer, ServerProcess

from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.ros import conversions
from graph_opt.ros.settings import default_parameters, settings_from_parameters

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
DOMAIN_OFFSET = 60
DATA = REPO / 'graph_opt' / 'data'


def small_graph(offset: float = 0.0) -> PoseGraph:
    """An SE(2) square with a loop closure; ``offset`` moves it (a different graph)."""
    poses = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 1.57], [0, 1, 3.14], [0.1, 0.1, 0]])
    poses[:, 0] += offset
    edges = [[0, 1], [1, 2], [2, 3], [3, 4], [4, 0]]
    info = [np.diag([10.0, 10.0, 100.0])] * 4 + [np.diag([5.0, 5.0, 50.0])]
    return PoseGraph.from_arrays(Group.SE2, [0, 1, 2, 3, 4], poses, edges, info)


def expected(graph: PoseGraph, paths: list[np.ndarray], **changes: Any) -> np.ndarray:
    return settings_from_parameters({**default_parameters(), **changes}).score(graph, paths)


def table_message(row_label: str, columns: list[str], rows: np.ndarray) -> Any:
    """A 2-D Float64MultiArray exactly as docs/input_formats.md describes it."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    rows = np.asarray(rows, dtype=np.float64)
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=row_label, size=rows.shape[0], stride=rows.size),
        MultiArrayDimension(label=','.join(columns), size=rows.shape[1], stride=rows.shape[1]),
    ]
    msg.data = rows.reshape(-1).tolist()
    return msg


def labelled_messages(graph: PoseGraph, upper: bool = False) -> tuple[Any, Any]:
    assert graph.poses is not None
    dof = graph.dof
    names = ['id', 'x', 'y', 'theta'] if graph.group is Group.SE2 else [
        'id', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw'
    ]  # fmt: skip
    edge_names = ['from', 'to'] + [f'i{r}{c}' for r in range(dof) for c in range(dof)]
    case = str.upper if upper else str
    vertices = table_message(
        case('vertices'), [case(n) for n in names], np.column_stack([graph.ids, graph.poses])
    )
    edges = table_message(
        case('edges'),
        [case(n) for n in edge_names],
        np.column_stack([graph.ids[graph.edges], graph.information.reshape(-1, dof * dof)]),
    )
    return vertices, edges


def candidate_markers(paths: list[np.ndarray], ids: list[int], stamp: int, frame: str) -> Any:
    """A planner's batch: one LINE_STRIP per candidate, all stamped ``stamp`` seconds."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    array = MarkerArray()
    for candidate_id, path in zip(ids, paths, strict=True):
        marker = Marker()
        marker.header.frame_id = frame
        marker.header.stamp.sec = stamp
        marker.id = candidate_id
        marker.type = Marker.LINE_STRIP
        marker.action = Marker.ADD
        marker.pose.orientation.w = 1.0
        marker.points = [Point(x=float(p[0]), y=float(p[1]), z=0.0) for p in path]
        array.markers.append(marker)
    return array


class Answer:
    """One ``candidate_utilities`` message read the way a planner would: columns by label."""

    def __init__(self, msg: Any) -> None:
        rows_dim, cols_dim = msg.layout.dim
        self.columns = [c.strip() for c in cols_dim.label.split(',')]
        table = np.asarray(msg.data, dtype=np.float64).reshape(rows_dim.size, cols_dim.size)
        self.ids = table[:, self.columns.index('id')].astype(int).tolist()
        self.stamp = float(table[0, self.columns.index('stamp')]) if table.size else None
        # The utility columns are those named by a criterion (the docs' list).
        criteria = [k for k, c in enumerate(self.columns) if c in ('Etilde', 'T', 'D', 'A', 'E')]
        self.utilities = table[:, criteria]


class Stranger:
    """A SLAM node and a planner in one rclpy node, written without graph_opt's helpers."""

    def __init__(self, peer: Peer, namespace: str = '', latched: bool = False) -> None:
        from nav_msgs.msg import Path
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from std_msgs.msg import Float64MultiArray
        from visualization_msgs.msg import MarkerArray

        node = peer.node
        self.peer = peer
        prefix = namespace.rstrip('/') + '/' if namespace else ''
        graph_qos: Any = 10  # ROS's default: reliable, volatile, depth 10
        if latched:
            graph_qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.vertices = node.create_publisher(
            Float64MultiArray, prefix + 'pose_graph/vertices', graph_qos
        )
        self.edges = node.create_publisher(
            Float64MultiArray, prefix + 'pose_graph/edges', graph_qos
        )
        self.candidates = node.create_publisher(MarkerArray, prefix + 'candidate_paths', 10)
        self.path = node.create_publisher(Path, prefix + 'candidate_path', 10)
        self.best_path_frame: str | None = None
        self.best_path = node.create_subscription(
            Path, prefix + 'best_path', self._on_best_path, 10
        )
        self.answers: list[Answer] = []
        self.subscription = node.create_subscription(
            Float64MultiArray,
            prefix + 'candidate_utilities',
            lambda msg: self.answers.append(Answer(msg)),
            10,
        )
        self.timer: Any = None

    def _on_best_path(self, msg: Any) -> None:
        self.best_path_frame = msg.header.frame_id

    def publish_path(self, points: np.ndarray, stamp: int, frame: str) -> None:
        """One candidate as a nav_msgs/Path stamped ``stamp`` seconds in ``frame``."""
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Path

        path = Path()
        path.header.frame_id = frame
        path.header.stamp.sec = stamp
        for x, y in points:
            pose = PoseStamped()
            pose.header = path.header
            pose.pose.position.x, pose.pose.position.y = float(x), float(y)
            pose.pose.orientation.w = 1.0
            path.poses.append(pose)
        assert self.peer.spin_until(lambda: self.path.get_subscription_count() > 0)
        self.path.publish(path)

    def publish_graph(self, messages: tuple[Any, Any]) -> None:
        self.vertices.publish(messages[0])
        self.edges.publish(messages[1])

    def publish_graph_periodically(self, messages: tuple[Any, Any], period: float = 0.2) -> None:
        """What a SLAM node does: republish its graph on a timer, whoever listens."""
        self.timer = self.peer.node.create_timer(period, lambda: self.publish_graph(messages))

    def wait_for_server(self, timeout: float = 15.0, graph: bool = False) -> None:
        """Wait until the server matched the planner (and, with ``graph``, the SLAM side)."""
        publishers = [self.candidates] + ([self.vertices, self.edges] if graph else [])
        assert self.peer.spin_until(
            lambda: (
                all(p.get_subscription_count() > 0 for p in publishers)
                and self.subscription.get_publisher_count() > 0
            ),
            timeout,
        ), 'the server never matched the planner'

    def answer_for(
        self, stamp: float, matches: Callable[[Answer], bool] = lambda a: True, timeout: float = 15
    ) -> Answer:
        """The first answer stamped ``stamp`` that ``matches``."""
        found: list[Answer] = []

        def arrived() -> bool:
            found[:] = [a for a in self.answers if a.stamp == stamp and matches(a)]
            return bool(found)

        if not self.peer.spin_until(arrived, timeout):
            stamps = [a.stamp for a in self.answers]
            pytest.fail(f'no answer stamped {stamp} (answers stamped {stamps})')
        return found[0]

    def close(self) -> None:
        node = self.peer.node
        if self.timer is not None:
            node.destroy_timer(self.timer)
        for endpoint in (self.vertices, self.edges, self.candidates, self.path):
            node.destroy_publisher(endpoint)
        node.destroy_subscription(self.subscription)
        node.destroy_subscription(self.best_path)


PATHS = [np.array([[0.1, 0.1], [0.1, -3.0]]), np.array([[0.1, 0.1], [1.0, 0.2], [1.0, 1.0]])]


@pytest.fixture()
def namespace(request: pytest.FixtureRequest) -> str:
    """A namespace of its own per test, so servers and peers of other tests stay apart."""
    return '/' + request.node.name.replace('[', '_').replace(']', '').replace('-', '_')[:60]


def server_in(namespace: str, start: Callable[..., ServerProcess], *args: str) -> ServerProcess:
    return start('-r', f'__ns:={namespace}', '-p', 'warning_throttle_sec:=0.0', *args)


@contextmanager
def serving(
    peer: Peer, start: Callable[..., ServerProcess], namespace: str, *args: str
) -> Iterator[tuple[Stranger, ServerProcess]]:
    """A server in ``namespace`` (extra ``--ros-args``) and a stranger matched with it; the
    server must exit with 0 when stopped."""
    server = server_in(namespace, start, *args)
    stranger = Stranger(peer, namespace)
    try:
        stranger.wait_for_server()
        yield stranger, server
    finally:
        stranger.close()
    assert server.stop() == 0, server.log()


@pytest.mark.parametrize('latched', [False, True], ids=['default_qos', 'latched'])
@pytest.mark.parametrize('server_first', [True, False], ids=['server_first', 'slam_first'])
def test_slam_publishers_are_heard_in_either_start_order(
    peer: Peer,
    start_server: Callable[..., ServerProcess],
    namespace: str,
    latched: bool,
    server_first: bool,
) -> None:
    """Default-QoS (volatile) and latched (transient-local) graph publishers both work at the
    server's defaults; a latched graph published once, before the server started, is used."""
    graph = small_graph()
    server = server_in(namespace, start_server) if server_first else None
    stranger = Stranger(peer, namespace, latched=latched)
    try:
        messages = labelled_messages(graph)
        if latched:
            stranger.publish_graph(messages)  # once, as a latched publisher may
        else:
            stranger.publish_graph_periodically(messages)
        peer.spin_until(lambda: False, 0.3)
        if server is None:
            server = server_in(namespace, start_server)
        stranger.wait_for_server()
        want = expected(graph, PATHS)
        stamp = 100
        stranger.candidates.publish(candidate_markers(PATHS, [1, 2], stamp, 'map'))
        answer = stranger.answer_for(stamp, lambda a: np.allclose(a.utilities, want, rtol=1e-12))
        assert answer.ids == [1, 2]
        assert 'incompatible QoS' not in server.log(), server.log()
    finally:
        stranger.close()
    assert server.stop() == 0, server.log()


def test_upper_case_labels_are_read(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    graph = small_graph()
    with serving(peer, start_server, namespace) as (stranger, _):
        stranger.publish_graph_periodically(labelled_messages(graph, upper=True))
        want = expected(graph, PATHS)
        stranger.candidates.publish(candidate_markers(PATHS, [1, 2], 7, ''))
        stranger.answer_for(7, lambda a: np.allclose(a.utilities, want, rtol=1e-12))


def explorb_messages(graph: PoseGraph) -> tuple[Any, Any]:
    """``vertex_list`` and ``edge_list`` as ExplORB-SLAM's Node.cc lays them out: one dimension,
    size = all values, stride = the row length, no label."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    messages = []
    for rows in conversions.explorb_tables(graph):
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label='', size=rows.size, stride=rows.shape[1])]
        # The authors write floats: the values pass through float32.
        msg.data = rows.astype(np.float32).astype(np.float64).reshape(-1).tolist()
        messages.append(msg)
    return messages[0], messages[1]


def test_explorb_slam_layout_gives_the_labelled_utilities(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    """The same SE(3) graph in the authors' layout and labelled: the same utilities."""
    graph = read_g2o(DATA / 'tinyGrid3D.g2o')
    assert graph.poses is not None
    # What the authors' float arrays carry, so that both servers see the same numbers.
    f32 = graph.information.astype(np.float32).astype(np.float64)
    graph = PoseGraph.from_arrays(
        graph.group, graph.ids, graph.poses, graph.edges, 0.5 * (f32 + f32.transpose(0, 2, 1))
    )
    here = graph.poses[-1, :3]
    paths = [here + np.array([[0, 0, 0], [3.0, 0, 0]]), here + np.array([[0, 0, 0], [-2, -2, 0]])]
    answers = {}
    for layout in ('labelled', 'explorb_slam'):
        ns = f'{namespace}_{layout}'
        with serving(peer, start_server, ns, '-p', f'graph_layout:={layout}') as (stranger, _):
            messages = labelled_messages(graph) if layout == 'labelled' else None
            stranger.publish_graph_periodically(messages or explorb_messages(graph))
            stranger.candidates.publish(candidate_markers(paths, [1, 2], 3, 'map'))
            answers[layout] = stranger.answer_for(3).utilities
    np.testing.assert_allclose(answers['explorb_slam'], answers['labelled'], rtol=1e-6)


def test_batches_sent_back_to_back_are_each_answered_with_their_stamp(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    graph = small_graph()
    with serving(peer, start_server, namespace) as (stranger, _):
        stranger.publish_graph_periodically(labelled_messages(graph), period=1.0)
        stranger.candidates.publish(candidate_markers(PATHS, [1, 2], 1, 'map'))
        stranger.answer_for(1)
        batches = {10 + k: [PATHS[k % 2] + [0.0, 0.1 * k]] for k in range(6)}
        for stamp, paths in batches.items():
            stranger.candidates.publish(candidate_markers(paths, [stamp], stamp, 'map'))
        for stamp, paths in batches.items():
            want = expected(graph, paths)
            answer = stranger.answer_for(stamp, lambda a, w=want: np.allclose(a.utilities, w))
            assert answer.ids == [stamp]
        order = [a.stamp for a in stranger.answers if a.stamp in batches]
        assert order[: len(batches)] == list(batches), order


def test_candidates_in_another_frame_are_refused_and_counted(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    graph = small_graph()
    statuses: dict[str, dict[str, str]] = {}

    def on_diagnostics(msg: Any) -> None:
        for status in msg.status:
            statuses[status.name] = {kv.key: kv.value for kv in status.values}

    diagnostics = peer.node.create_subscription(
        DiagnosticArray, '/diagnostics', on_diagnostics, 10
    )
    try:
        with serving(peer, start_server, namespace, '-p', 'diagnostics_period_sec:=0.1') as (
            stranger,
            server,
        ):
            stranger.publish_graph_periodically(labelled_messages(graph))
            stranger.candidates.publish(candidate_markers(PATHS, [1, 2], 5, 'odom'))
            name = f'{namespace}/utility_server: {namespace}/candidate_paths'
            assert peer.spin_until(
                lambda: statuses.get(name, {}).get('rejected.wrong_frame') == '1', 10.0
            ), statuses
            server.wait_for_log(r"frame 'odom' is not the map frame 'map'")
            stranger.candidates.publish(candidate_markers(PATHS, [1, 2], 6, 'map'))
            stranger.answer_for(6)
            assert all(a.stamp != 5 for a in stranger.answers)
            assert f'{namespace}/utility_server: scoring' in statuses
            # A nav_msgs/Path, e.g. a nav2 planner's, in odom: refused; in map: answered, and
            # best_path comes back in map.
            path_name = f'{namespace}/utility_server: {namespace}/candidate_path'
            stranger.publish_path(PATHS[0], 21, 'odom')
            assert peer.spin_until(
                lambda: statuses.get(path_name, {}).get('rejected.wrong_frame') == '1', 10.0
            ), statuses
            stranger.publish_path(PATHS[0], 22, 'map')
            assert stranger.answer_for(22).ids == [0]
            assert all(a.stamp != 21 for a in stranger.answers)
            assert peer.spin_until(lambda: stranger.best_path_frame == 'map', 10.0)
    finally:
        peer.node.destroy_subscription(diagnostics)


def test_a_parameter_change_rescores_the_latest_batch(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    graph = small_graph()
    client = AsyncParameterClient(peer.node, f'{namespace}/utility_server')
    with serving(peer, start_server, namespace) as (stranger, _):
        stranger.wait_for_server(graph=True)
        stranger.publish_graph(labelled_messages(graph))  # once: no re-scoring from the graph
        stranger.candidates.publish(candidate_markers(PATHS, [1, 2], 9, 'map'))
        stranger.answer_for(9, lambda a: np.allclose(a.utilities, expected(graph, PATHS)))
        assert client.wait_for_services(10.0)
        future = client.set_parameters([Parameter('node_spacing', value=0.5)])
        peer.executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.result().results[0].successful
        want = expected(graph, PATHS, node_spacing=0.5)
        assert not np.allclose(want, expected(graph, PATHS))
        stranger.answer_for(9, lambda a: np.allclose(a.utilities, want, rtol=1e-12))


def test_an_integer_for_a_double_parameter_is_accepted(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    graph = small_graph()
    with serving(peer, start_server, namespace, '-p', 'node_spacing:=2') as (stranger, _):
        stranger.publish_graph_periodically(labelled_messages(graph))
        want = expected(graph, PATHS, node_spacing=2.0)
        stranger.candidates.publish(candidate_markers(PATHS, [1, 2], 4, 'map'))
        stranger.answer_for(4, lambda a: np.allclose(a.utilities, want, rtol=1e-12))


def test_ctrl_c_stops_cleanly_without_rosout_errors(
    start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    server = server_in(namespace, start_server)
    server.process.send_signal(signal.SIGINT)
    assert server.process.wait(15) == 0, server.log()
    time.sleep(0.2)
    log = server.log()
    assert 'final messages received' in log, log
    assert 'Failed to publish log message to rosout' not in log, log
