"""Play a bag onto live ROS 2 topics, its recorded serialized bytes published unchanged.

For testing a running ``utility_server`` end to end on recordings without ``ros2 bag play``
(ros2bag is not on PyPI). Each topic gets a publisher of its message type (the Python message
package must be importable: topics whose type is not are skipped and reported), and each
message's CDR bytes go out as they were recorded (rclpy publishes ``bytes`` raw), at the
recorded pace divided by ``rate``.
"""

from __future__ import annotations

import importlib
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol

from graph_opt.core.base.errors import BagError
from graph_opt.ros.engine import INPUTS

NODE_NAME = 'graph_opt_replay'


@dataclass
class PlaybackReport:
    """What :func:`play_bag` did: messages published, topics played and topics skipped."""

    published: int = 0
    topics: list[str] = field(default_factory=list)
    #: ``topic (msgtype)`` of the topics whose message type is not importable.
    skipped: list[str] = field(default_factory=list)
    #: Topics still without a subscriber when ``wait_for_subscribers`` ran out (played anyway).
    unsubscribed: list[str] = field(default_factory=list)


def message_class(msgtype: str) -> Any | None:
    """The rclpy message class of ``pkg/msg/Name``, or ``None`` if it is not importable.

    Examples
    --------
    >>> message_class('std_msgs/msg/Float64MultiArray').__name__
    'Float64MultiArray'
    >>> message_class('rtabmap_msgs/msg/NotInstalled') is None
    True
    """
    package, _, name = msgtype.rpartition('/')
    try:
        return getattr(importlib.import_module(package.replace('/', '.')), name)
    except (ImportError, AttributeError, ValueError):
        return None


def _qos(latched: bool) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=10,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class RecordedBag(Protocol):
    """What :func:`play_bag` reads of an opened bag
    (:class:`graph_opt.replay.bag_reader.BagReader`)."""

    contents: Any
    latched: dict[int, bool]

    def raw_messages(self) -> Iterator[tuple[int, Any, Any, int, Any]]: ...

    def connection_types(self) -> list[tuple[int, str]]: ...

    def topic_of(self, connection_id: int) -> str: ...


def play_bag(
    reader: RecordedBag,
    rate: float = 1.0,
    wait_for_subscribers: float = 0.0,
    progress: bool = False,
    ack_timeout: float = 5.0,
) -> PlaybackReport:
    """Publish every message of an opened bag on its topic at the recorded pace (over ``rate``).

    Parameters
    ----------
    reader
        An opened bag (``BagReader(bag, topic_remap, inputs_only=False)``), its topics
        already remapped.
    rate
        Speed factor: 2 plays twice as fast.
    wait_for_subscribers
        Before playing, wait up to this long [s] until every publisher has a subscriber.
    progress
        Show a progress bar on stderr.
    ack_timeout
        At the end, wait up to this long [s] for reliable subscribers to acknowledge.

    Returns
    -------
    PlaybackReport

    Raises
    ------
    BagError
        The bag cannot be read (a fault part-way stops the playback there).

    Notes
    -----
    Publishers are reliable with depth 10, transient local where the recorder offered it (or,
    without recorded QoS, for the server's latched inputs ``pose_graph/*``).
    """
    import rclpy
    from rclpy.duration import Duration
    from rclpy.signals import SignalHandlerOptions

    if not rate > 0:
        raise BagError(f'rate must be positive, got {rate}')
    latched_inputs = {spec.name for spec in INPUTS.values() if spec.latched}
    report = PlaybackReport()
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node(NODE_NAME, context=context)
        publishers: dict[int, Any] = {}
        by_topic: dict[str, Any] = {}
        messages = reader.raw_messages()
        assert reader.contents is not None
        total = sum(count for _, count in reader.contents.others.values()) + sum(
            count for _, _, count in reader.contents.inputs.values()
        )
        if progress:
            from tqdm import tqdm

            messages = iter(
                tqdm(
                    messages,
                    total=total,
                    desc='publish',
                    unit='msg',
                    file=sys.stderr,
                    disable=None,
                )
            )
        for connection_id, msgtype in reader.connection_types():
            topic = reader.topic_of(connection_id)
            msg_class = message_class(msgtype)
            if msg_class is None:
                report.skipped.append(f'/{topic} ({msgtype})')
                continue
            if topic not in by_topic:
                latched = reader.latched.get(connection_id, topic in latched_inputs)
                by_topic[topic] = node.create_publisher(msg_class, '/' + topic, _qos(latched))
                report.topics.append('/' + topic)
            publishers[connection_id] = by_topic[topic]
        deadline = time.monotonic() + wait_for_subscribers
        while time.monotonic() < deadline and not all(
            p.get_subscription_count() > 0 for p in by_topic.values()
        ):
            time.sleep(0.02)
        if wait_for_subscribers > 0.0:
            report.unsubscribed = sorted(
                '/' + topic for topic, p in by_topic.items() if p.get_subscription_count() == 0
            )
        start_wall: float | None = None
        start_bag = 0
        for connection_id, _, _, timestamp, rawdata in messages:
            publisher = publishers.get(connection_id)
            if publisher is None:
                continue
            if start_wall is None:
                start_wall, start_bag = time.monotonic(), timestamp
            due = start_wall + (timestamp - start_bag) * 1e-9 / rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            publisher.publish(bytes(rawdata))
            report.published += 1
        for publisher in by_topic.values():
            publisher.wait_for_all_acked(Duration(seconds=ack_timeout))
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    return report
