"""The planner's contract over DDS: one final reply per batch, answers that name their graph.

The planner here is written the usual rclpy way from docs/utility_server.md alone ("Replies"):
it publishes batches with stamps of its own, reads ``candidate_utilities`` by column label and
``candidate_utilities/status`` as a DiagnosticArray whose header stamp is the batch's, and counts
the replies per stamp: batches sent before the first graph, a burst faster than scoring, refused
batches of every kind, a batch that waits longer than ``first_graph_timeout_sec``, and re-scores
on a newer graph. Each test starts the real executable (``start_server``) on loopback.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
from ros_harness import REPO, Peer, ServerProcess
from test_foreign_clients import candidate_markers, expected, labelled_messages, small_graph

from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import Group, PoseGraph

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
DOMAIN_OFFSET = 80
DATA = REPO / 'graph_opt' / 'data'

PATHS = [np.array([[0.1, 0.1], [0.1, -3.0]]), np.array([[0.1, 0.1], [1.0, 0.2], [1.0, 1.0]])]


def stamp_of(header: Any) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


class Planner:
    """A SLAM publisher and a planner that counts what comes back for each of its stamps."""

    def __init__(self, peer: Peer, namespace: str) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Path
        from rclpy.qos import QoSProfile
        from std_msgs.msg import Float64MultiArray
        from visualization_msgs.msg import MarkerArray

        node = peer.node
        self.peer = peer
        prefix = namespace.rstrip('/') + '/'
        self.vertices = node.create_publisher(
            Float64MultiArray, prefix + 'pose_graph/vertices', 10
        )
        self.edges = node.create_publisher(Float64MultiArray, prefix + 'pose_graph/edges', 10)
        self.candidates = node.create_publisher(MarkerArray, prefix + 'candidate_paths', 10)
        self.path = node.create_publisher(Path, prefix + 'candidate_path', 10)
        #: Per batch stamp: every answer (a dict of the reply columns and the utilities).
        self.answers: dict[float, list[dict[str, Any]]] = {}
        #: Per batch stamp: every status (its values, plus ``level`` and ``message``).
        self.statuses: dict[float, list[dict[str, Any]]] = {}
        self.diagnostics: dict[str, tuple[int, str]] = {}
        self.subscriptions = [
            node.create_subscription(
                Float64MultiArray, prefix + 'candidate_utilities', self._on_answer, 10
            ),
            node.create_subscription(
                DiagnosticArray,
                prefix + 'candidate_utilities/status',
                self._on_status,
                QoSProfile(depth=100),
            ),
            node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10),
        ]
        self.scoring_status = f'{namespace}/utility_server: scoring'

    def _on_answer(self, msg: Any) -> None:
        rows, cols = msg.layout.dim
        columns = [c.strip() for c in cols.label.split(',')]
        table = np.asarray(msg.data, dtype=np.float64).reshape(rows.size, cols.size)
        reply = ('id', 'stamp', 'graph_stamp', 'graph_vertices', 'graph_latest_id', 'rescore')
        answer = {name: table[:, columns.index(name)] for name in reply}
        answer['utilities'] = table[:, [k for k, c in enumerate(columns) if c not in reply]]
        self.answers.setdefault(float(answer['stamp'][0]), []).append(answer)

    def _on_status(self, msg: Any) -> None:
        for status in msg.status:
            values: dict[str, Any] = {kv.key: kv.value for kv in status.values}
            values['level'] = int.from_bytes(status.level, 'little')
            values['message'] = status.message
            self.statuses.setdefault(stamp_of(msg.header), []).append(values)

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            self.diagnostics[status.name] = (
                int.from_bytes(status.level, 'little'),
                status.message,
            )

    def final(self, stamp: float) -> list[dict[str, Any]]:
        """The final replies to the batch ``stamp`` (there must be exactly one)."""
        return [s for s in self.statuses.get(stamp, []) if s['final'] == 'true']

    def wait_for_finals(self, stamps: list[float], timeout: float = 20.0) -> None:
        if not self.peer.spin_until(lambda: all(self.final(s) for s in stamps), timeout):
            missing = [s for s in stamps if not self.final(s)]
            pytest.fail(f'no final reply to the batches stamped {missing}: {self.statuses}')

    def settle(self, seconds: float = 0.5) -> None:
        """Keep receiving for ``seconds`` (to see that nothing more comes)."""
        self.peer.spin_until(lambda: False, seconds)

    def wait_matched(self) -> None:
        publishers = [self.vertices, self.edges, self.candidates, self.path]
        assert self.peer.spin_until(
            lambda: (
                all(p.get_subscription_count() > 0 for p in publishers)
                and all(s.get_publisher_count() > 0 for s in self.subscriptions[:2])
            ),
            15.0,
        ), 'the server never matched the planner'

    def publish_graph(self, graph: PoseGraph) -> None:
        vertices, edges = labelled_messages(graph)
        self.vertices.publish(vertices)
        self.edges.publish(edges)

    def send(self, paths: list[np.ndarray], stamp: int, frame: str = 'map') -> float:
        self.candidates.publish(candidate_markers(paths, list(range(len(paths))), stamp, frame))
        return float(stamp)

    def close(self) -> None:
        node = self.peer.node
        for endpoint in (self.vertices, self.edges, self.candidates, self.path):
            node.destroy_publisher(endpoint)
        for subscription in self.subscriptions:
            node.destroy_subscription(subscription)


@pytest.fixture()
def namespace(request: pytest.FixtureRequest) -> str:
    return '/' + request.node.name.replace('[', '_').replace(']', '').replace('-', '_')[:60]


@contextmanager
def planning(
    peer: Peer, start: Callable[..., ServerProcess], namespace: str, *args: str
) -> Iterator[tuple[Planner, ServerProcess]]:
    server = start('-r', f'__ns:={namespace}', '-p', 'warning_throttle_sec:=0.0', *args)
    planner = Planner(peer, namespace)
    try:
        planner.wait_matched()
        yield planner, server
    finally:
        planner.close()
    assert server.stop() == 0, server.log()


def grown(graph: PoseGraph) -> PoseGraph:
    """``graph`` with one more vertex chained to its latest (a newer graph)."""
    assert graph.poses is not None
    ids = [*graph.ids.tolist(), int(graph.ids.max()) + 1]
    poses = np.vstack([graph.poses, graph.poses[-1] + [0.5, 0.0, 0.0]])
    edges = [*graph.ids[graph.edges].tolist(), [ids[-2], ids[-1]]]
    information = np.concatenate([graph.information, graph.information[:1]])
    return PoseGraph.from_arrays(Group.SE2, ids, poses, edges, information)


def test_batches_sent_before_the_first_graph_wait_and_are_each_answered_on_it(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    graph = small_graph()
    with planning(peer, start_server, namespace) as (planner, _):
        batches = {10 + k: [PATHS[k % 2] + [0.0, 0.05 * k]] for k in range(4)}
        stamps = [planner.send(paths, stamp) for stamp, paths in batches.items()]
        planner.settle(0.5)
        assert not planner.statuses and not planner.answers  # waiting, not refused
        planner.publish_graph(graph)  # once
        planner.wait_for_finals(stamps)
        planner.settle(0.5)
        for stamp, paths in zip(stamps, batches.values(), strict=True):
            (final,) = planner.final(stamp)
            assert final['code'] == 'answered' and final['level'] == 0, final
            (answer,) = planner.answers[stamp]  # one answer each: the graph re-scores nothing
            assert answer['rescore'].tolist() == [0.0]
            assert answer['graph_vertices'].tolist() == [graph.node_count]
            assert answer['graph_latest_id'].tolist() == [4.0]
            np.testing.assert_allclose(answer['utilities'], expected(graph, paths), rtol=1e-12)
        assert list(planner.answers) == stamps  # in the order sent


def test_a_burst_faster_than_scoring_gets_one_final_reply_per_batch(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    """MITb under D, A and E takes a few hundred ms per batch: a burst of 6 overflows a queue
    of 2; every batch still hears back, the newest two answered, the others superseded."""
    mitb = read_g2o(DATA / 'MITb.g2o')
    assert mitb.poses is not None
    rng = np.random.default_rng(3)
    here = mitb.poses[-1, :2]
    args = ('-p', 'max_pending_batches:=2', '-p', 'criteria:=[D, A, E]')
    with planning(peer, start_server, namespace, *args) as (planner, _):
        planner.publish_graph(mitb)
        paths = [here + np.cumsum(rng.normal(0, 2, (6, 2)), axis=0) for _ in range(10)]
        paths = [np.vstack([here, p]) for p in paths]
        stamps = [planner.send(paths, 100 + k) for k in range(6)]
        planner.wait_for_finals(stamps, timeout=60.0)
        planner.settle(0.5)
        codes = [planner.final(s)[0]['code'] for s in stamps]
        assert all(len(planner.final(s)) == 1 for s in stamps), planner.statuses
        assert set(codes) <= {'answered', 'superseded'} and 'superseded' in codes, codes
        assert codes[-2:] == ['answered', 'answered'], codes
        for stamp, code in zip(stamps, codes, strict=True):
            if code == 'answered':
                assert len(planner.answers[stamp]) == 1
            else:
                assert stamp not in planner.answers
                assert 'max_pending_batches=2' in planner.final(stamp)[0]['message']


def test_refused_batches_hear_why(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    graph = small_graph()
    args = ('-p', 'max_candidates:=3', '-p', 'diagnostics_period_sec:=0.1')
    with planning(peer, start_server, namespace, *args) as (planner, _):
        planner.publish_graph(graph)
        ok = planner.send(PATHS, 1)
        planner.wait_for_finals([ok])
        refused = {
            planner.send(PATHS, 2, 'odom'): 'wrong_frame',
            planner.send([np.array([[0.1, 0.1]])], 3): 'malformed',
            planner.send([PATHS[0]] * 4, 4): 'over_limit',
        }
        planner.wait_for_finals(list(refused))
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Path

        path = Path()
        path.header.frame_id = 'odom'
        path.header.stamp.sec = 5
        for x, y in PATHS[0]:
            pose = PoseStamped()
            pose.header = path.header
            pose.pose.position.x, pose.pose.position.y = float(x), float(y)
            path.poses.append(pose)
        planner.path.publish(path)
        refused[5.0] = 'wrong_frame'
        planner.wait_for_finals([5.0])

        def reported() -> bool:
            # The refusal's final comes at once; the periodic diagnostics say it at their next
            # tick (the one before it may still name the batch refused before).
            level, message = planner.diagnostics.get(planner.scoring_status, (0, ''))
            return level == 1 and 'last batch refused: wrong_frame' in message

        assert peer.spin_until(reported, 10.0), planner.diagnostics
        # A point at 1e300 is refused: by scoring today (scoring_failed, ERROR), or by an input
        # bound before it (over_limit).
        huge = planner.send([np.array([[0.1, 0.1], [1e300, 0.1]])], 6)
        planner.wait_for_finals([huge])
        (final,) = planner.final(huge)
        assert final['code'] in ('scoring_failed', 'over_limit'), final
        if final['code'] == 'scoring_failed':
            assert final['level'] == 2
            assert peer.spin_until(
                lambda: planner.diagnostics.get(planner.scoring_status, (0, ''))[0] == 2, 10.0
            ), planner.diagnostics
        last = planner.send(PATHS, 7)
        planner.wait_for_finals([last])
        planner.settle(0.3)
        for stamp, code in refused.items():
            (final,) = planner.final(stamp)
            assert final['code'] == code and final['level'] == 1, final
            assert final['message'] and '\n' not in final['message']
            assert stamp not in planner.answers
        assert planner.final(last)[0]['code'] == 'answered' and len(planner.answers[last]) == 1
        assert peer.spin_until(
            lambda: planner.diagnostics.get(planner.scoring_status, (1, ''))[0] == 0, 10.0
        ), planner.diagnostics


def test_a_batch_that_waits_too_long_for_the_first_graph_is_refused(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    graph = small_graph()
    args = ('-p', 'first_graph_timeout_sec:=0.5', '-p', 'diagnostics_period_sec:=0.1')
    with planning(peer, start_server, namespace, *args) as (planner, _):
        assert peer.spin_until(
            lambda: 'no graph' in planner.diagnostics.get(planner.scoring_status, (0, ''))[1],
            10.0,
        ), planner.diagnostics
        assert planner.diagnostics[planner.scoring_status][0] == 1
        early = planner.send(PATHS, 20)
        planner.wait_for_finals([early])
        (final,) = planner.final(early)
        assert (
            final['code'] == 'no_graph_yet' and 'first_graph_timeout_sec=0.5' in final['message']
        ), final
        planner.publish_graph(graph)
        later = planner.send(PATHS, 21)
        planner.wait_for_finals([later])
        planner.settle(0.3)
        assert early not in planner.answers  # refused means no answer, also on the graph
        assert planner.final(later)[0]['code'] == 'answered'


def test_a_rescore_on_a_newer_graph_says_so_and_names_the_graph(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    first = small_graph()
    newer = grown(first)
    with planning(peer, start_server, namespace) as (planner, _):
        planner.publish_graph(first)
        stamp = planner.send(PATHS, 30)
        planner.wait_for_finals([stamp])
        planner.publish_graph(newer)
        assert peer.spin_until(lambda: len(planner.answers.get(stamp, [])) == 2, 15.0)
        original, rescored = planner.answers[stamp]
        assert original['rescore'].tolist() == [0.0, 0.0]
        assert rescored['rescore'].tolist() == [1.0, 1.0]
        assert original['graph_vertices'][0] == 5 and rescored['graph_vertices'][0] == 6
        assert original['graph_latest_id'][0] == 4 and rescored['graph_latest_id'][0] == 5
        # pose_graph/* carry no header: the graph is stamped when received, later for newer.
        assert 0 < original['graph_stamp'][0] < rescored['graph_stamp'][0]
        assert not math.isnan(rescored['graph_stamp'][0])
        np.testing.assert_allclose(rescored['utilities'], expected(newer, PATHS), rtol=1e-12)
        planner.settle(0.3)
        statuses = planner.statuses[stamp]
        assert [(s['code'], s['final'], s['rescore']) for s in statuses] == [
            ('answered', 'true', 'false'),
            ('answered', 'false', 'true'),
        ]
        assert statuses[1]['graph_vertices'] == '6'


def test_an_answer_on_a_graph_cut_by_singular_information_carries_its_note(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    """A chain whose middle edge has singular information (PSD: the node takes it) is cut
    under the D weights: the batch is answered with D = 0 at level WARN and a ``notes`` value
    saying why; re-scored on a connected graph, the reply is OK with no notes."""
    square = small_graph()
    assert square.poses is not None
    information = [np.diag([10.0, 10.0, 100.0])] * 4
    information[1] = np.diag([10.0, 10.0, 0.0])
    cut = PoseGraph.from_arrays(
        Group.SE2, [0, 1, 2, 3, 4], square.poses, [[0, 1], [1, 2], [2, 3], [3, 4]], information
    )
    with planning(peer, start_server, namespace) as (planner, _):
        planner.publish_graph(cut)
        planner.settle(0.5)
        stamp = planner.send(PATHS, 40)
        planner.wait_for_finals([stamp])
        (final,) = planner.final(stamp)
        assert final['code'] == 'answered' and final['level'] == 1, final
        assert 'not connected' in final['notes'] and 'leave 2 components' in final['notes']
        assert 'note: the graph is not connected' in final['message']
        (answer,) = planner.answers[stamp]
        assert answer['utilities'][:, 0].tolist() == [0.0, 0.0]
        planner.publish_graph(square)
        assert planner.peer.spin_until(lambda: len(planner.statuses[stamp]) == 2, 20.0)
        rescored = planner.statuses[stamp][1]
        assert rescored['rescore'] == 'true' and rescored['code'] == 'answered'
        assert rescored['level'] == 0 and rescored['notes'] == '', rescored
