"""Bursts, parameters that would fail scoring, degenerate expected graphs and sim time, live.

Each test starts the real executable over DDS on loopback (``start_server``) and talks to it
as a planner would: bursts of 30 and 100 batches sent back to back each get exactly one final
reply (answered or refused, never silence); a parameter inside its range that would make every
batch fail is refused when it is set and the old settings kept; an expected graph left in
pieces by singular odometry information is answered at WARN with a note; with ``use_sim_time``
and no ``/clock`` the diagnostics say so and the first-graph timeout still fires.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from ros_harness import Peer, ServerProcess
from test_foreign_clients import candidate_markers, expected, small_graph
from test_planner_contract import PATHS, Planner, planning

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
DOMAIN_OFFSET = 86


@pytest.fixture()
def namespace(request: pytest.FixtureRequest) -> str:
    return '/' + request.node.name.replace('[', '_').replace(']', '').replace('-', '_')[:60]


class BurstPlanner(Planner):
    """A :class:`Planner` whose candidate publisher and reply subscription are ``depth`` deep
    (as the docs advise: at least the largest burst)."""

    def __init__(self, peer: Peer, namespace: str, depth: int) -> None:
        super().__init__(peer, namespace)
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile
        from visualization_msgs.msg import MarkerArray

        node = peer.node
        prefix = namespace.rstrip('/') + '/'
        node.destroy_publisher(self.candidates)
        self.candidates = node.create_publisher(
            MarkerArray, prefix + 'candidate_paths', QoSProfile(depth=depth)
        )
        node.destroy_subscription(self.subscriptions[1])
        self.subscriptions[1] = node.create_subscription(
            DiagnosticArray,
            prefix + 'candidate_utilities/status',
            self._on_status,
            QoSProfile(depth=depth),
        )


@pytest.mark.parametrize('burst', [30, 100])
def test_a_burst_gets_one_final_reply_per_batch(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str, burst: int
) -> None:
    graph = small_graph()
    server = start_server('-r', f'__ns:={namespace}', '-p', 'warning_throttle_sec:=0.0')
    planner = BurstPlanner(peer, namespace, depth=burst)
    try:
        planner.wait_matched()
        planner.publish_graph(graph)
        planner.settle(0.5)
        stamps = [planner.send([PATHS[k % 2]], 1000 + k) for k in range(burst)]
        planner.wait_for_finals(stamps, timeout=60.0)
        planner.settle(0.5)
        codes = []
        for stamp in stamps:
            (final,) = planner.final(stamp)  # exactly one each
            codes.append(final['code'])
        assert set(codes) <= {'answered', 'superseded'}, codes
        assert codes[-1] == 'answered', codes
        for k, (stamp, code) in enumerate(zip(stamps, codes, strict=True)):
            if code == 'answered':
                (answer,) = planner.answers[stamp]
                np.testing.assert_allclose(
                    answer['utilities'], expected(graph, [PATHS[k % 2]]), rtol=1e-12
                )
            else:
                assert stamp not in planner.answers
        # Arrivals and replies reconcile: every batch received was counted and replied to.
        planner.settle(1.5)
        assert any(
            key.endswith('candidate_paths') and message.startswith(f'{burst} received')
            for key, (_, message) in planner.diagnostics.items()
        ), planner.diagnostics
    finally:
        planner.close()
    assert server.stop() == 0, server.log()


def _set(peer: Peer, server_name: str, name: str, value: Any) -> Any:
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = peer.node.create_client(SetParameters, f'{server_name}/set_parameters')
    try:
        assert client.wait_for_service(timeout_sec=10.0)
        request = SetParameters.Request()
        request.parameters = [Parameter(name, value=value).to_parameter_msg()]
        future = client.call_async(request)
        assert peer.spin_until(future.done, 10.0)
        return future.result().results[0]
    finally:
        peer.node.destroy_client(client)


@pytest.mark.parametrize('scale', [1e15, 1e-15])
def test_a_parameter_that_would_fail_scoring_is_refused_and_the_old_kept(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str, scale: float
) -> None:
    graph = small_graph()
    with planning(peer, start_server, namespace) as (planner, _):
        planner.publish_graph(graph)
        planner.settle(0.3)
        first = planner.send(PATHS, 1)
        planner.wait_for_finals([first])
        result = _set(peer, f'{namespace}/utility_server', 'odometry_information_se2', [scale] * 3)
        assert not result.successful
        assert 'odometry_information_se2' in result.reason and 'ratio' in result.reason
        later = planner.send(PATHS, 2)
        planner.wait_for_finals([later])
        (final,) = planner.final(later)
        assert final['code'] == 'answered', final
        np.testing.assert_allclose(
            planner.answers[later][0]['utilities'], expected(graph, PATHS), rtol=1e-12
        )


def test_an_expected_graph_cut_by_singular_odometry_is_answered_with_a_note(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    graph = small_graph()
    args = ('-p', 'odometry_information_se2:=[0.0, 0.0, 0.0]', '-p', 'loop_closure_radius:=0.0')
    with planning(peer, start_server, namespace, *args) as (planner, _):
        planner.publish_graph(graph)
        planner.settle(0.3)
        stamp = planner.send(PATHS, 3)
        planner.wait_for_finals([stamp])
        (final,) = planner.final(stamp)
        assert final['code'] == 'answered' and final['level'] == 1, final
        assert 'zero D weight' in final['notes'], final
        assert 'note:' in final['message']


def test_sim_time_without_a_clock_is_reported_and_the_first_graph_timeout_fires(
    peer: Peer, start_server: Callable[..., ServerProcess], namespace: str
) -> None:
    args = (
        '-p', 'use_sim_time:=true', '-p', 'first_graph_timeout_sec:=0.5',
        '-p', 'diagnostics_period_sec:=0.1',
    )  # fmt: skip
    with planning(peer, start_server, namespace, *args) as (planner, server):
        assert peer.spin_until(
            lambda: 'no /clock' in planner.diagnostics.get(planner.scoring_status, (0, ''))[1],
            10.0,
        ), planner.diagnostics
        assert planner.diagnostics[planner.scoring_status][0] == 1
        planner.candidates.publish(candidate_markers(PATHS, [0, 1], 7, 'map'))
        planner.wait_for_finals([7.0], timeout=15.0)
        (final,) = planner.final(7.0)
        assert final['code'] == 'no_graph_yet', final
        server.wait_for_log('no /clock has arrived')
