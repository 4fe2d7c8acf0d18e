"""End to end: ``replay --publish`` plays a bag onto the live utility_server over DDS, and what
the server publishes equals the offline replay of the same bag."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_harness import REPO, Peer, ServerProcess, ros_environment

from graph_opt.replay.replay import replay
from graph_opt.ros import conversions

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
DOMAIN_OFFSET = 2
PARAMS_FILE = REPO / 'config' / 'utility_server.yaml'
BAG = REPO / 'bags' / 'mitb_growth'
#: 16.5 s of recording in about 4 s; the server scores a MITb batch in milliseconds, far less
#: than the 125 ms between messages at this rate, so it drops nothing.
RATE = 1.0  # recorded rate: the server's depth-1 subscriptions keep every message
REPLAY_EXECUTABLE = Path(sys.executable).parent / 'replay'


def test_live_server_fed_by_replay_publish_equals_offline_replay(
    start_server: Callable[..., ServerProcess], peer: Peer, module_domain: int
) -> None:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    offline = replay(BAG, PARAMS_FILE)
    server = start_server('--params-file', str(PARAMS_FILE), '-p', 'warning_throttle_sec:=0.0')
    received: list[Any] = []
    qos = QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
    )
    subscription = peer.node.create_subscription(
        Float64MultiArray,
        'candidate_utilities',
        lambda msg: received.append(conversions.utilities_from_multiarray(msg)),
        qos,
    )
    peer.wait_matched([], [subscription])
    player = subprocess.Popen(
        [
            str(REPLAY_EXECUTABLE),
            str(BAG),
            '--publish',
            '--rate',
            str(RATE),
            '--wait-for-subscribers',
            '10',
            '--no-progress',
        ],
        env=ros_environment(module_domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        done = peer.spin_until(
            lambda: player.poll() is not None and len(received) >= len(offline.outputs),
            timeout=60.0,
        )
        out, err = player.communicate(timeout=20)
    finally:
        if player.poll() is None:
            player.kill()
    assert player.returncode == 0, err
    assert 'published 43 messages on 3 topics' in err
    peer.spin_until(lambda: False, timeout=0.3)  # nothing more may arrive
    assert done, f'{len(received)} of {len(offline.outputs)} outputs arrived\n' + server.log()
    assert server.process.poll() is None, server.log()
    assert len(received) == len(offline.outputs), server.log()
    for table, output in zip(received, offline.outputs, strict=True):
        assert table.ids.tolist() == output.scored.ids.tolist()
        assert table.criteria == output.scored.criteria
        assert table.stamp == output.scored.batch.stamp
        np.testing.assert_allclose(table.utilities, output.scored.utilities, rtol=1e-12, atol=0)
    peer.node.destroy_subscription(subscription)


def test_publish_says_which_topics_had_no_subscriber_after_the_wait() -> None:
    """``--wait-for-subscribers`` that runs out is one note naming the unsubscribed topics;
    the bag is still played (exit 0)."""
    from ros_harness import domain_id

    done = subprocess.run(
        [str(REPLAY_EXECUTABLE), str(BAG), '--publish', '--rate', '50']
        + ['--wait-for-subscribers', '0.5', '--no-progress'],
        env=ros_environment(domain_id(DOMAIN_OFFSET + 1)),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    topics = '/candidate_paths, /pose_graph/edges, /pose_graph/vertices'
    note = f'note: no subscriber on {topics} within --wait-for-subscribers 0.5 s: played anyway'
    assert note in done.stderr.splitlines(), done.stderr
    assert 'published 43 messages on 3 topics' in done.stderr
