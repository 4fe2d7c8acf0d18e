"""The live node under absurd but finite candidates and oversized messages, mixed with valid
traffic over DDS: every valid batch is answered, every absurd message is refused as
``over_limit`` (counted exactly), and the server's memory stays bounded.

The absurd inputs of the hostile trial: a candidate ending at 1e300, a 10 km and a 30 km
two-point path (10,000 and 30,000 expected vertices at 1 m spacing; before the bounds, 16 s of
scoring and 1.7 GB, then a MemoryError), a nav_msgs/Path of 100,000 poses (refused from its
CDR header before it is decoded; here, where ``max_message_bytes`` is 1 MiB, a 10,000-pose Path
is refused so and the 100,000-pose one from its size) and a vertices message over
``max_message_bytes``. After each,
a valid batch follows at once and must be answered: no valid batch is lost. The time from
publishing each absurd message to the server counting its refusal is printed (the figure
docs/reliability.md reports), not asserted.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from ros_harness import Peer, ServerProcess
from test_reliability_live import (
    CANDIDATE_PATH,
    CANDIDATES,
    LIMITS,
    RSS_GROWTH_BOUND_KB,
    VERTICES,
    Diagnostics,
    default_settings,
    marker_array,
    mitb,
    rss_kb,
    star,
)
from test_utility_server import PARAMS_FILE, Channels, expected_utilities

from graph_opt.ros.reliability import RejectReason

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
DOMAIN_OFFSET = 44
#: The soak server's message size limit: a vertices message of MITb's 808 rows is 31 kB.
MAX_MESSAGE_BYTES = 1 << 20
SERVER_ARGS = (
    '--params-file', str(PARAMS_FILE),
    '-p', 'warning_throttle_sec:=0.0',
    '-p', 'diagnostics_period_sec:=0.05',
    '-p', f'max_message_bytes:={MAX_MESSAGE_BYTES}',
    *(arg for name, value in LIMITS.items() for arg in ('-p', f'{name}:={value}')),
)  # fmt: skip
OVER = RejectReason.OVER_LIMIT


def huge_path(poses: int) -> Any:
    """A nav_msgs/Path of ``poses`` poses along x (built once: it takes a while in Python)."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg

    msg = PathMsg()
    msg.header.frame_id = 'map'
    out = []
    for i in range(poses):
        pose = PoseStamped()
        pose.pose.position.x = float(i) * 0.01
        pose.pose.orientation.w = 1.0
        out.append(pose)
    msg.poses = out
    return msg


def oversized_vertices() -> Any:
    """A labelled vertices message of 2 MiB of data (over :data:`MAX_MESSAGE_BYTES`)."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    rows = (2 << 20) // (8 * 4)
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label='vertices', size=rows, stride=rows * 4),
        MultiArrayDimension(label='id,x,y,theta', size=4, stride=4),
    ]
    msg.data = np.zeros(rows * 4).tolist()
    return msg


def absurd_senders(
    here: np.ndarray,
) -> list[tuple[str, str, Callable[[], Any]]]:
    """``(kind, topic, message factory)`` of every absurd input."""
    path = huge_path(100_000)  # 7.2 MB: over max_message_bytes
    long_path = huge_path(10_000)  # 0.7 MB: over max_points_per_candidate, from its header
    big = oversized_vertices()
    return [
        ('end_at_1e300', CANDIDATES, lambda: marker_array([np.array([here, [1e300, 0.0]])])),
        ('path_10_km', CANDIDATES, lambda: marker_array([np.array([here, here + [1e4, 0.0]])])),
        ('path_30_km', CANDIDATES, lambda: marker_array([np.array([here, here + [3e4, 0.0]])])),
        ('path_100000_poses', CANDIDATE_PATH, lambda: path),
        ('path_10000_poses', CANDIDATE_PATH, lambda: long_path),
        ('vertices_2_mib', VERTICES, lambda: big),
    ]


def test_absurd_candidates_and_oversized_messages_are_refused_and_valid_ones_answered(
    peer: Peer, start_server: Callable[..., ServerProcess]
) -> None:
    server = start_server(*SERVER_ARGS)
    diagnostics = Diagnostics(Channels(peer))
    channels = diagnostics.channels
    settings = default_settings(**LIMITS)
    graph = mitb().induced_by_first(400)
    assert graph.poses is not None
    here = graph.poses[-1, :2]
    diagnostics.graph_update('valid_graph', graph)
    senders = absurd_senders(here)
    from rclpy.serialization import serialize_message

    refusal_seconds: dict[str, list[float]] = {kind: [] for kind, _, _ in senders}
    serialize_seconds: dict[str, float] = {}
    for kind, _, make in senders:
        start = time.monotonic()
        serialize_message(make())
        serialize_seconds[kind] = round(time.monotonic() - start, 3)
    answered = 0
    warm_rss = None
    rounds = 6
    for round_ in range(rounds):
        for kind, topic, make in senders:
            msg = make()
            start = time.monotonic()
            diagnostics.send(kind, topic, msg, OVER)
            refusal_seconds[kind].append(time.monotonic() - start)
            # a valid batch right after: answered, with the utilities the core computes
            count = 3 + (answered % 5)
            ids = list(range(1000 * round_ + 10 * answered, 1000 * round_ + 10 * answered + count))
            paths = star(graph, count)
            expected = expected_utilities(graph, paths, settings)
            diagnostics.batch('valid_after_absurd', ids, paths)
            got = channels.wait_for_utilities(
                ids, lambda v, e=expected: np.allclose(v, e, rtol=1e-9, atol=1e-12)
            )
            np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
            answered += 1
        if round_ == 0:
            warm_rss = rss_kb(server.process.pid)
    diagnostics.check_counters()
    end_rss = rss_kb(server.process.pid)
    assert warm_rss is not None
    figures = {
        'valid_batches_answered': answered,
        'absurd_refused': sum(len(v) for v in refusal_seconds.values()),
        'refusal_seconds_max': {k: round(max(v), 3) for k, v in refusal_seconds.items()},
        'refusal_seconds_median': {
            k: round(float(np.median(v)), 3) for k, v in refusal_seconds.items()
        },
        'publisher_serialize_seconds': serialize_seconds,
        'warm_rss_kb': warm_rss,
        'end_rss_kb': end_rss,
    }
    print(f'hostile soak figures: {figures}')
    assert answered == rounds * len(senders)
    assert end_rss - warm_rss < RSS_GROWTH_BOUND_KB, figures
    log = server.log()
    assert 'max_new_vertices_per_candidate' in log and 'max_coordinate' in log
    assert 'exceed max_message_bytes' in log and '10000 points exceed' in log, log[-3000:]
    assert server.stop() == 0, server.log()
