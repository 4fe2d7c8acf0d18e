"""The utility server's input subscriptions: graph topics that follow their publishers' QoS, and
warnings about publishers of another type.

``graph_durability: automatic`` (the default) gives each graph topic a volatile subscription from
the start, so a publisher of ROS's default QoS matches it as soon as DDS discovers the two (no
wait for the ROS graph, no resubscription), and adds a transient-local one while every publisher
discovered is latched, which receives the last message they published before it matched. A
message delivered to both is used once (the node's delivery filter). :func:`qos_matching` is
the rule; :class:`InputSubscriptions` applies it every ``check``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def qos(
    durability: DurabilityPolicy,
    depth: int = 1,
    reliability: ReliabilityPolicy = ReliabilityPolicy.RELIABLE,
) -> QoSProfile:
    """A keep-last QoS profile."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=reliability,
        durability=durability,
    )


def qos_matching(publishers: list[Any]) -> QoSProfile | None:
    """The subscription QoS that hears every publisher and gets a latched message if it can.

    Transient local when every publisher offers it (their last message is then delivered on
    matching, even if it was published before), else volatile, which matches every
    publisher; best effort if any publisher is best effort, else reliable; depth 1. ``None``
    when there are no publishers. This is how rosbag2's recorder adapts to what it discovers.
    """
    if not publishers:
        return None
    offered = [info.qos_profile for info in publishers]
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    best_effort = any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered)
    return qos(
        DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
    )


@dataclass
class _AdaptiveInput:
    """A graph input whose subscriptions follow the publishers' QoS.

    ``base`` is volatile and exists from the start (reliable; best effort once a best-effort
    publisher is discovered); ``latched`` is an extra transient-local subscription while every
    publisher discovered offers transient local.
    """

    msg_type: Any
    callback: Callable[[Any, dict[str, Any]], None]
    base_qos: QoSProfile | None = None
    base: Any = None
    latched_qos: QoSProfile | None = None
    latched: Any = None


class InputSubscriptions:
    """The input subscriptions of ``node``, fixed or following their publishers.

    :meth:`check` (on a timer) warns once per topic and type of a publisher of another type
    than the topic takes (its messages never arrive), and matches every adaptive input again
    to the publishers of the right type discovered.
    """

    def __init__(self, node: Any) -> None:
        self.node = node
        self._adaptive: dict[str, _AdaptiveInput] = {}
        #: Every input topic and the type it takes.
        self._types: dict[str, str] = {}
        self._warned: set[tuple[str, str]] = set()

    def add(
        self,
        topic: str,
        msgtype: str,
        msg_type: Any,
        callback: Callable[[Any, dict[str, Any]], None],
        profile: QoSProfile | None,
    ) -> None:
        """Subscribe ``topic`` (of type ``msgtype``, class ``msg_type``) with ``profile``, or
        (``None``) with subscriptions that follow its publishers."""
        self._types[topic] = msgtype
        if profile is not None:
            self.node.create_subscription(msg_type, topic, callback, profile, raw=True)
            return
        entry = _AdaptiveInput(msg_type, callback)
        self._adaptive[topic] = entry
        self._resubscribe(topic, entry, qos(DurabilityPolicy.VOLATILE), None)

    def check(self) -> None:
        """Warn of publishers of another type; follow the publishers of adaptive inputs."""
        for topic, expected in self._types.items():
            publishers = self.node.get_publishers_info_by_topic(topic)
            for info in publishers:
                other = str(info.topic_type)
                if other != expected and (topic, other) not in self._warned:
                    self._warned.add((topic, other))
                    name = f'{info.node_namespace.rstrip("/")}/{info.node_name}'
                    who = 'a publisher' if 'UNKNOWN' in name else f'node {name}'
                    self.node.get_logger().warning(
                        f'{topic}: {who} publishes {other}, but this topic takes {expected}: '
                        'its messages are not received'
                    )
            entry = self._adaptive.get(topic)
            if entry is None:
                continue
            wanted = qos_matching([p for p in publishers if str(p.topic_type) == expected])
            best_effort = (
                wanted is not None and wanted.reliability is ReliabilityPolicy.BEST_EFFORT
            )
            base = qos(
                DurabilityPolicy.VOLATILE,
                reliability=(
                    ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
                ),
            )
            latched = None
            if wanted is not None and wanted.durability is DurabilityPolicy.TRANSIENT_LOCAL:
                latched = wanted
            self._resubscribe(topic, entry, base, latched)

    def _resubscribe(
        self, topic: str, entry: _AdaptiveInput, base: QoSProfile, latched: QoSProfile | None
    ) -> None:
        node = self.node
        if base != entry.base_qos:
            if entry.base is not None:
                node.destroy_subscription(entry.base)
            entry.base_qos = base
            entry.base = node.create_subscription(
                entry.msg_type, topic, entry.callback, base, raw=True
            )
            node.get_logger().debug(
                f'{topic}: subscribed {base.reliability.name.lower()}, volatile'
            )
        if latched != entry.latched_qos:
            if entry.latched is not None:
                node.destroy_subscription(entry.latched)
                entry.latched = None
            entry.latched_qos = latched
            if latched is not None:
                entry.latched = node.create_subscription(
                    entry.msg_type, topic, entry.callback, latched, raw=True
                )
                node.get_logger().info(
                    f'{topic}: every publisher is latched: added a transient-local subscription'
                )
            else:
                node.get_logger().info(
                    f'{topic}: not every publisher is latched: transient-local subscription '
                    'removed'
                )
