"""utility_server's command line and lifecycle: --help, parameters files, unknown parameters,
publishers of another type, and Ctrl-C or SIGTERM while a scoring is in progress.

The real executable, over DDS on loopback, ended by its PID.
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from ros_harness import (
    SERVER_EXECUTABLE,
    Peer,
    ServerProcess,
    ros_environment,
    slow_city_batch,
)

from graph_opt.ros import conversions

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
DOMAIN_OFFSET = 85


def run(module_domain: int, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(SERVER_EXECUTABLE), *args],
        env=ros_environment(module_domain),
        capture_output=True,
        text=True,
        timeout=30,
    )


@pytest.mark.parametrize('flag', ['--help', '-h'])
def test_help_prints_the_usage_and_exits_0(module_domain: int, flag: str) -> None:
    done = run(module_domain, flag)
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert out.startswith('usage: utility_server')
    for needle in ('candidate_utilities/status', 'pose_graph/edges', 'first_graph_timeout_sec',
                   'max_pending_batches', 'docs/utility_server.md'):  # fmt: skip
        assert needle in out, needle
    assert 'ready' not in out + done.stderr  # the node was not started


@pytest.mark.parametrize(
    ('content', 'reason'),
    [
        (None, 'cannot read'),
        ('/**:\n  ros__parameters: [unclosed\n', 'not YAML'),
        (b'\xff\xfe\x00bad', 'not UTF-8'),
        ('just a string\n', 'expected a mapping'),
        ('/**:\n  ros__parameters: [1, 2]\n', '/**/ros__parameters: expected a mapping'),
    ],
    ids=['missing', 'unparsable', 'not_utf8', 'not_a_mapping', 'parameters_not_a_mapping'],
)
def test_a_bad_params_file_is_one_line_and_exit_2(
    module_domain: int, tmp_path: Path, content: str | bytes | None, reason: str
) -> None:
    path = tmp_path / 'params.yaml'
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    done = run(module_domain, '--ros-args', '--params-file', str(path))
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and reason in lines[0], done.stderr
    assert 'Traceback' not in done.stderr


def test_unknown_parameters_are_warned_by_name(
    start_server: Callable[..., ServerProcess], tmp_path: Path
) -> None:
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    critera: [D]\n    node_spacing: 2.0\n')
    server = start_server('--params-file', str(params), '-p', 'max_pendin_batches:=3',
                          '-r', '__ns:=/unknown')  # fmt: skip
    server.wait_for_log(r'unknown parameters ignored: critera, max_pendin_batches \(')
    assert 'node_spacing' not in server.log().split('unknown parameters ignored')[1].split('\n')[0]
    assert server.stop() == 0, server.log()


def test_a_graph_publisher_of_another_type_is_warned_about(
    peer: Peer, start_server: Callable[..., ServerProcess]
) -> None:
    from std_msgs.msg import Float32MultiArray

    server = start_server('-r', '__ns:=/typed')
    wrong = peer.node.create_publisher(Float32MultiArray, '/typed/pose_graph/edges', 10)
    try:
        server.wait_for_log(
            r'/typed/pose_graph/edges: (a publisher|node /graph_opt_test_peer) publishes '
            r'std_msgs/msg/Float32MultiArray, but this topic takes '
            r'std_msgs/msg/Float64MultiArray',
            15.0,
        )
    finally:
        peer.node.destroy_publisher(wrong)
    assert server.stop() == 0, server.log()


#: The bound the tests put on the exit after a signal while scoring [s]: the contract is 1 s,
#: measured 0.27-0.35 s on a 2-core machine at load average 10.9; CI gets headroom.
EXIT_BOUND = 5.0


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['sigint', 'sigterm'])
def test_a_signal_while_scoring_exits_0_at_once_and_cleanly(
    peer: Peer, start_server: Callable[..., ServerProcess], sig: signal.Signals
) -> None:
    """city10000 with 100 candidates under D, A and E scores for seconds: a signal in the
    middle ends the process with 0, without waiting for the scoring, and prints no
    'Exception ignored' line."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray
    from visualization_msgs.msg import MarkerArray

    namespace = f'/signal_{sig.name.lower()}'
    server = start_server('-r', f'__ns:={namespace}', '-p', 'criteria:=[D, A, E]',
                          '-p', 'diagnostics_period_sec:=0.05')  # fmt: skip
    scoring: dict[str, str] = {}

    def on_diagnostics(msg: Any) -> None:
        for status in msg.status:
            if status.name == f'{namespace}/utility_server: scoring':
                scoring.update({kv.key: kv.value for kv in status.values})

    node = peer.node
    diagnostics = node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    vertices = node.create_publisher(Float64MultiArray, f'{namespace}/pose_graph/vertices', 10)
    edges = node.create_publisher(Float64MultiArray, f'{namespace}/pose_graph/edges', 10)
    candidates = node.create_publisher(MarkerArray, f'{namespace}/candidate_paths', 10)
    try:
        peer.wait_matched([vertices, edges, candidates], [])
        city, paths = slow_city_batch(100)
        types = conversions.ros_output_types()
        candidates.publish(conversions.candidates_message(types, paths, range(100)))
        graph = conversions.graph_messages(types, city)
        vertices.publish(graph[0])
        edges.publish(graph[1])
        assert peer.spin_until(lambda: scoring.get('busy') == 'true', 60.0), scoring
        peer.spin_until(lambda: False, 0.3)  # well inside a scoring of seconds
        assert scoring.get('busy') == 'true' and scoring.get('scored') == '0', scoring
        start = time.monotonic()
        server.process.send_signal(sig)
        code = server.process.wait(30)
        elapsed = time.monotonic() - start
    finally:
        for endpoint in (vertices, edges, candidates):
            node.destroy_publisher(endpoint)
        node.destroy_subscription(diagnostics)
    log = server.log()
    assert code == 0, log
    assert elapsed < EXIT_BOUND, f'{elapsed:.2f} s\n{log}'
    assert 'Exception ignored' not in log and 'Traceback' not in log, log
    assert 'final messages received' in log, log
