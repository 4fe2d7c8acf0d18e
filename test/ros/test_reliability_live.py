"""The live node under a stream of good and bad input, and under load: the real executable over
DDS on loopback. The counters it publishes on ``diagnostics`` must match what was sent exactly,
its memory must stay flat, and heavy scoring must not stop it from taking new graphs.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_harness import REPO, Peer, ServerProcess, slow_city_batch
from test_utility_server import PARAMS_FILE, Channels, expected_utilities

from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.ros import conversions
from graph_opt.ros.reliability import RejectReason
from graph_opt.ros.settings import ServerSettings

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
DOMAIN_OFFSET = 40
TYPES = conversions.ros_output_types()
DATA = REPO / 'graph_opt' / 'data'

#: Limits of the soak server (MITb, 808 vertices and 827 edges, fits).
LIMITS = {'max_nodes': 1000, 'max_edges': 2000, 'max_candidates': 40,
          'max_points_per_candidate': 200}  # fmt: skip
SOAK_ARGS = (
    '--params-file',
    str(PARAMS_FILE),
    '-p',
    'warning_throttle_sec:=0.0',
    '-p',
    'diagnostics_period_sec:=0.05',
    *(arg for name, value in LIMITS.items() for arg in ('-p', f'{name}:={value}')),
)
#: RSS may grow this much between the warm-up point and the end of a soak [kB].
RSS_GROWTH_BOUND_KB = 20_000
#: Topics of the soak, relative.
VERTICES, EDGES = 'pose_graph/vertices', 'pose_graph/edges'
MARKER_GRAPH, CANDIDATES, CANDIDATE_PATH = (
    'slam_toolbox/graph_visualization',
    'candidate_paths',
    'candidate_path',
)


def rss_kb(pid: int) -> int:
    """VmRSS of a process [kB], from /proc/<pid>/status."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise AssertionError(f'no VmRSS for {pid}')


@dataclass
class Expected:
    """What the server should have counted, built as the test sends."""

    received: Counter[str] = field(default_factory=Counter)
    accepted: Counter[str] = field(default_factory=Counter)
    rejected: Counter[tuple[str, RejectReason]] = field(default_factory=Counter)
    unpaired: Counter[str] = field(default_factory=Counter)
    sent_by_kind: Counter[str] = field(default_factory=Counter)
    requested: int = 0
    has_graph: bool = False
    has_batch: bool = False
    #: The next vertices message will be held once (the edges held name unknown vertices).
    vertices_unpaired_next: bool = False


class Diagnostics:
    """The server's ``diagnostics``, latest values by status name, and a paced sender."""

    def __init__(self, channels: Channels, namespace: str = '') -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.channels = channels
        self.peer = channels.peer
        self.prefix = namespace.rstrip('/')
        #: diagnostic_updater's naming: '<fully qualified node name>: <task>'.
        self.node_name = f'{self.prefix}/utility_server'
        self.latest: dict[str, dict[str, str]] = {}
        self.arrays = 0
        self.subscription = self.peer.node.create_subscription(
            DiagnosticArray, '/diagnostics', self._on_array, 10
        )
        self.expected = Expected()
        assert self.peer.spin_until(lambda: self.arrays > 0), 'no diagnostics from the server'

    def _on_array(self, msg: Any) -> None:
        self.arrays += 1
        for status in msg.status:
            self.latest[status.name] = {kv.key: kv.value for kv in status.values}

    def topic(self, topic: str) -> dict[str, str]:
        return self.latest.get(f'{self.node_name}: {self.prefix}/{topic}', {})

    def scoring(self) -> dict[str, str]:
        return self.latest.get(f'{self.node_name}: scoring', {})

    def wait(self, condition: Callable[[], bool], what: str, timeout: float = 15.0) -> None:
        if not self.peer.spin_until(condition, timeout):
            pytest.fail(f'diagnostics never showed {what}; latest: {self.latest}')

    def send(
        self,
        kind: str,
        topic: str,
        msg: Any,
        outcome: RejectReason | str = 'accepted',
        *,
        unpaired: bool = False,
    ) -> None:
        """Publish ``msg`` on ``topic``, record what the server should make of it and wait
        until the server counted it (depth-1 subscriptions: pacing keeps every message)."""
        e = self.expected
        e.sent_by_kind[kind] += 1
        e.received[topic] += 1
        if isinstance(outcome, RejectReason):
            e.rejected[topic, outcome] += 1
        else:
            e.accepted[topic] += 1
        if unpaired:
            e.unpaired[topic] += 1
        publisher = {
            VERTICES: self.channels.vertices,
            EDGES: self.channels.edges,
            MARKER_GRAPH: self.channels.marker_graph,
            CANDIDATES: self.channels.candidates,
            CANDIDATE_PATH: self.channels.candidate_path,
        }[topic]
        publisher.publish(msg)
        count = e.received[topic]
        self.wait(lambda: int(self.topic(topic).get('received', -1)) >= count, f'{topic} #{count}')

    def graph_update(self, kind: str, graph: PoseGraph) -> None:
        vertices, edges = conversions.graph_messages(TYPES, graph)
        self.send(kind, VERTICES, vertices, unpaired=self.expected.vertices_unpaired_next)
        self.expected.vertices_unpaired_next = False
        self.send(kind, EDGES, edges)
        self._due(graph=True)

    def batch(self, kind: str, ids: list[int], paths: list[np.ndarray]) -> None:
        self.send(kind, CANDIDATES, conversions.candidates_message(TYPES, paths, ids))
        self._due(graph=False)

    def _due(self, graph: bool) -> None:
        e = self.expected
        if graph:
            e.has_graph = True
        else:
            e.has_batch = True
        # A batch is always a request (before the first graph it waits for it); a graph
        # re-scores the latest batch, if there is one.
        if e.has_batch and (e.has_graph or not graph):
            e.requested += 1

    def check_counters(self) -> None:
        """Every counter equals what the test sent (waits for scoring to go idle)."""
        e = self.expected

        def idle() -> bool:
            s = self.scoring()
            done = sum(int(s.get(k, 0)) for k in ('scored', 'dropped_stale', 'failed'))
            return (
                s.get('busy') == 'false' and s.get('pending') == 'false' and (done == e.requested)
            )

        self.wait(idle, f'{e.requested} scorings requested and done')
        for topic in (VERTICES, EDGES, MARKER_GRAPH, CANDIDATES, CANDIDATE_PATH):
            got = self.topic(topic)
            want = {
                'received': e.received[topic],
                'accepted': e.accepted[topic],
                'unpaired': e.unpaired[topic],
                **{f'rejected.{r.value}': e.rejected[topic, r] for r in RejectReason},
            }
            assert {k: int(got[k]) for k in want} == want, topic
        s = self.scoring()
        assert int(s['requested']) == e.requested
        assert int(s['failed']) == 0


def mitb() -> PoseGraph:
    return read_g2o(DATA / 'MITb.g2o')


def star(graph: PoseGraph, count: int, length: float = 6.0) -> list[np.ndarray]:
    assert graph.poses is not None
    here = graph.poses[-1, :2]
    angles = np.linspace(0, 2 * np.pi, count, endpoint=False)
    return [np.array([here, here + length * np.array([np.cos(a), np.sin(a)])]) for a in angles]


def with_dims(msg: Any, **changes: Any) -> Any:
    """A copy of a table message with fields of ``layout.dim[i]`` changed (``d0_stride=...``)."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    out = Float64MultiArray()
    out.layout.data_offset = msg.layout.data_offset
    out.layout.dim = [
        MultiArrayDimension(label=d.label, size=d.size, stride=d.stride) for d in msg.layout.dim
    ]
    out.data = list(msg.data)
    for key, value in changes.items():
        if key == 'data':
            out.data = value
        else:
            index, name = key[1], key[3:]
            setattr(out.layout.dim[int(index)], name, value)
    return out


def marker_array(points_per_marker: list[np.ndarray]) -> Any:
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    markers = []
    for i, points in enumerate(points_per_marker):
        marker = Marker(ns='candidates', id=i, type=Marker.LINE_STRIP)
        marker.pose.orientation.w = 1.0
        marker.points = [Point(x=float(x), y=float(y)) for x, y in points]
        markers.append(marker)
    return MarkerArray(markers=markers)


def bad_messages(graph: PoseGraph) -> Iterator[Callable[[Diagnostics], None]]:
    """Senders of every kind of bad input, each recording its expected outcome; cycled."""
    vertices, edges = conversions.graph_messages(TYPES, graph)
    n, m = graph.node_count, graph.edge_count
    malformed, over = RejectReason.MALFORMED, RejectReason.OVER_LIMIT

    def stride(d: Diagnostics) -> None:
        d.send('wrong_stride', VERTICES, with_dims(vertices, d0_stride=n * 4 + 1), malformed)

    def label(d: Diagnostics) -> None:
        d.send('bad_label', VERTICES, with_dims(vertices, d1_label='id,x,y'), malformed)

    def nan(d: Diagnostics) -> None:
        data = list(vertices.data)
        data[5] = float('nan')
        d.send('nan', VERTICES, with_dims(vertices, data=data), malformed)

    def short_data(d: Diagnostics) -> None:
        d.send('wrong_data_length', EDGES, with_dims(edges, data=list(edges.data)[:-1]), malformed)

    def non_psd(d: Diagnostics) -> None:
        data = np.array(edges.data).reshape(m, 11)
        data[3, 2:] = np.diag([-1.0, 1.0, 1.0]).reshape(-1)
        d.send(
            'non_psd_information', EDGES, with_dims(edges, data=data.ravel().tolist()), malformed
        )

    def unknown_ids(d: Diagnostics) -> None:
        # A consistent-looking pair whose edges name a vertex the vertices do not list: held
        # (unpaired) until the next pair, whose vertices are then held once too.
        data = np.array(edges.data).reshape(m, 11)
        data[-1, 1] = 10**6
        d.send('unknown_vertex_ids', VERTICES, vertices)
        d.send('unknown_vertex_ids', EDGES, with_dims(edges, data=data.ravel().tolist()),
               unpaired=True)  # fmt: skip
        d.expected.vertices_unpaired_next = True

    def over_nodes(d: Diagnostics) -> None:
        big = with_dims(vertices, d0_size=10**6, d0_stride=4 * 10**6)  # data not even there
        d.send('over_limit_nodes', VERTICES, big, over)

    def over_edges(d: Diagnostics) -> None:
        d.send('over_limit_edges', EDGES, with_dims(edges, d0_size=2001, d0_stride=2001 * 11),
               over)  # fmt: skip

    def over_candidates(d: Diagnostics) -> None:
        paths = star(graph, LIMITS['max_candidates'] + 1)
        d.send('over_limit_candidates', CANDIDATES, marker_array([p[:, :2] for p in paths]), over)

    def over_points(d: Diagnostics) -> None:
        line = np.column_stack([np.linspace(0, 5, 201), np.zeros(201)])
        d.send('over_limit_points', CANDIDATES, marker_array([line]), over)

    def one_point(d: Diagnostics) -> None:
        d.send('one_point_candidate', CANDIDATES, marker_array([np.zeros((1, 2))]), malformed)

    def empty(d: Diagnostics) -> None:
        d.send('empty_candidates', CANDIDATES, marker_array([]), malformed)

    def nan_candidate(d: Diagnostics) -> None:
        line = np.array([[0.0, 0.0], [np.nan, 1.0]])
        d.send('nan_candidate', CANDIDATES, marker_array([line]), malformed)

    def one_pose_path(d: Diagnostics) -> None:
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Path as PathMsg

        d.send('one_point_path', CANDIDATE_PATH, PathMsg(poses=[PoseStamped()]), malformed)

    def unknown_marker_vertex(d: Diagnostics) -> None:
        from test_utility_server import square_markers

        array, _, _ = square_markers(4)
        array.markers[-1].points[0].x += 0.5  # an edge end that names no vertex
        d.send('marker_graph_unknown_vertex', MARKER_GRAPH, array, malformed)

    def disconnected(d: Diagnostics) -> None:
        # Two components, every vertex with an edge: pairs, then fails as disconnected.
        two = PoseGraph.from_arrays(
            Group.SE2,
            [0, 1, 2, 3],
            [[0, 0, 0], [1, 0, 0], [5, 0, 0], [6, 0, 0]],
            [[0, 1], [2, 3]],
            [np.eye(3), np.eye(3)],
        )
        v, e = conversions.graph_messages(TYPES, two)
        d.send('disconnected_graph', VERTICES, v)
        d.send('disconnected_graph', EDGES, e, malformed)

    senders = [stride, label, nan, short_data, non_psd, unknown_ids, over_nodes, over_edges,
               over_candidates, over_points, one_point, empty, nan_candidate, one_pose_path,
               unknown_marker_vertex, disconnected]  # fmt: skip
    while True:
        yield from senders


def soak(diagnostics: Diagnostics, server: ServerProcess, seconds: float, rounds: int) -> dict:
    """Send a mixed stream for ``rounds`` rounds or ``seconds``; returns the RSS figures."""
    full = mitb()
    rng = np.random.default_rng(6)
    bad = bad_messages(full)
    warm_rss = None
    start = time.monotonic()
    done = 0
    while done < rounds or time.monotonic() - start < seconds:
        size = int(rng.integers(40, full.node_count + 1))
        graph = full.induced_by_first(size)
        diagnostics.graph_update('valid_graph', graph)
        next(bad)(diagnostics)
        burst = 4 if done % 3 == 0 else 1
        for b in range(burst):
            count = int(rng.integers(2, LIMITS['max_candidates'] + 1))
            kind = 'candidate_burst' if burst > 1 else 'valid_candidates'
            diagnostics.batch(kind, list(range(100 * b, 100 * b + count)), star(graph, count))
        done += 1
        if done == 3:
            warm_rss = rss_kb(server.process.pid)
        if seconds and time.monotonic() - start > seconds and done >= rounds:
            break
    assert warm_rss is not None
    return {'rounds': done, 'warm_rss_kb': warm_rss, 'seconds': time.monotonic() - start}


@pytest.fixture(scope='module')
def soak_server(start_server: Callable[..., ServerProcess]) -> ServerProcess:
    return start_server(*SOAK_ARGS)


@pytest.fixture(scope='module')
def soak_diagnostics(peer: Peer, soak_server: ServerProcess) -> Diagnostics:
    return Diagnostics(Channels(peer))


def finish_soak(
    diagnostics: Diagnostics, server: ServerProcess, figures: dict, settings: ServerSettings
) -> None:
    """The final valid graph and batch are answered as the core computes; counters exact;
    RSS within the bound."""
    graph = mitb().induced_by_first(500)
    paths = star(graph, 7)
    ids = list(range(900, 907))
    expected = expected_utilities(graph, paths, settings)
    diagnostics.graph_update('final', graph)
    diagnostics.batch('final', ids, paths)
    got = diagnostics.channels.wait_for_utilities(
        ids, lambda values: np.allclose(values, expected, rtol=1e-9, atol=1e-12)
    )
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
    diagnostics.check_counters()
    end_rss = rss_kb(server.process.pid)
    figures.update(end_rss_kb=end_rss, sent=dict(diagnostics.expected.sent_by_kind))
    print(f'soak figures: {figures}')
    assert end_rss - figures['warm_rss_kb'] < RSS_GROWTH_BOUND_KB, figures
    assert server.process.poll() is None


@pytest.fixture(scope='module')
def soak_settings() -> ServerSettings:
    import yaml

    from graph_opt.ros.settings import settings_from_parameters

    values = yaml.safe_load(PARAMS_FILE.read_text())['/**']['ros__parameters']
    return settings_from_parameters({**values, **LIMITS})


def test_short_soak(
    soak_diagnostics: Diagnostics, soak_server: ServerProcess, soak_settings: ServerSettings
) -> None:
    figures = soak(soak_diagnostics, soak_server, 0.0, rounds=96)
    finish_soak(soak_diagnostics, soak_server, figures, soak_settings)
    assert 'rejected: /pose_graph/vertices: layout.dim[0].size: 1000000 vertices exceed' in (
        soak_server.log()
    )


@pytest.mark.slow
@pytest.mark.timeout(1200)  # 600 s of traffic, then the final check
def test_long_soak(
    soak_diagnostics: Diagnostics, soak_server: ServerProcess, soak_settings: ServerSettings
) -> None:
    figures = soak(soak_diagnostics, soak_server, 600.0, rounds=1)
    finish_soak(soak_diagnostics, soak_server, figures, soak_settings)


def test_slow_scoring_does_not_block_new_graphs(
    peer: Peer, start_server: Callable[..., ServerProcess]
) -> None:
    """While city10000 with 100 candidates is scored (seconds), two small graphs arrive: both
    are taken at once, the first is dropped as stale, the next output is for the second."""
    # D alone scores 100 candidates on city10000 in 0.2 s; with A and E it takes seconds.
    server = start_server(
        '--params-file', str(PARAMS_FILE), '-p', 'diagnostics_period_sec:=0.05', '-p',
        'criteria:=[D, A, E]', '-r', '__ns:=/busy',
    )  # fmt: skip
    diagnostics = Diagnostics(Channels(peer, '/busy'), '/busy')
    channels = diagnostics.channels
    city, paths = slow_city_batch(100)
    ids = list(range(100))
    diagnostics.batch('slow_batch', ids, paths)
    first = len(channels.received.utilities)
    diagnostics.graph_update('slow_graph', city)
    diagnostics.wait(lambda: diagnostics.scoring().get('busy') == 'true', 'busy scoring', 10.0)
    small = mitb()
    newest = small.induced_by_first(300)
    diagnostics.graph_update('new_graph', small)
    diagnostics.graph_update('new_graph', newest)
    scoring = diagnostics.scoring()
    assert scoring['busy'] == 'true', 'the slow scoring ended before the new graphs came'
    # Dropped: the city graph's re-scoring (the batch, sent before any graph, waited for it
    # and is answered on it) and the first small graph's (replaced by the newest).
    assert int(scoring['graph_updates']) == 3 and int(scoring['dropped_stale']) == 2, scoring
    slow = default_settings(criteria=['D', 'A', 'E'])
    slow_expected = expected_utilities(city, paths, slow)
    new_expected = expected_utilities(newest, paths, slow)
    assert peer.spin_until(lambda: len(channels.received.utilities) >= first + 2, 30.0)
    outputs = [t.utilities for t in channels.received.utilities[first:]]
    np.testing.assert_allclose(outputs[0], slow_expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(outputs[1], new_expected, rtol=1e-9, atol=1e-12)
    diagnostics.check_counters()
    scoring = diagnostics.scoring()
    assert (int(scoring['scored']), int(scoring['dropped_stale'])) == (2, 2)
    assert server.stop() == 0, server.log()


def default_settings(**changes: object) -> ServerSettings:
    import yaml

    from graph_opt.ros.settings import settings_from_parameters

    values = yaml.safe_load(PARAMS_FILE.read_text())['/**']['ros__parameters']
    return settings_from_parameters({**values, **changes})
