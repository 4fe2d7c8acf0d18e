"""``utility_server``: the ROS 2 node that scores candidate paths from the live pose graph.

A thin shell around :class:`graph_opt.ros.engine.UtilityEngine`, which converts messages, pairs
the two ``pose_graph/*`` topics, keeps the latest graph and candidates, scores them and builds
the outputs. Each subscription hands its message to :meth:`~UtilityEngine.accept` (conversion
and validation, in the executor), counts what became of it and logs its warnings; a scoring
that is due goes to one worker thread through a :class:`~graph_opt.ros.reliability.ScoringQueue`
(every new batch answered, re-scorings latest-wins), which scores and publishes, so heavy
scoring never blocks receiving. Counters go out on ``/diagnostics``. Parameters are declared from
:mod:`graph_opt.ros.settings`. Topics, QoS, parameters, the pairing rule and the counters are
documented in ``docs/utility_server.md``.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import rclpy
import rclpy.logging
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Path
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from graph_opt.core.errors import GraphOptError
from graph_opt.ros import conversions
from graph_opt.ros.engine import (
    INPUTS,
    OUTPUTS,
    EngineResult,
    InputKind,
    OutputKind,
    UtilityEngine,
)
from graph_opt.ros.reliability import (
    Counters,
    DeliveryFilter,
    ScoringQueue,
    counters_summary,
    diagnostic_reports,
)
from graph_opt.ros.settings import (
    PARAMETER_NAMES,
    PARAMETERS,
    GraphDurability,
    ParameterSpec,
    ServerSettings,
    settings_from_parameters,
)

NODE_NAME = 'utility_server'

VERTICES_TOPIC = INPUTS[InputKind.VERTICES].name
EDGES_TOPIC = INPUTS[InputKind.EDGES].name
MARKER_GRAPH_TOPIC = INPUTS[InputKind.MARKER_GRAPH].name
RTABMAP_GRAPH_TOPIC = INPUTS[InputKind.MAP_GRAPH].name
SLAM_TOOLBOX_GRAPH_TOPIC = INPUTS[InputKind.SLAM_TOOLBOX_GRAPH].name
CANDIDATES_TOPIC = INPUTS[InputKind.CANDIDATE_MARKERS].name
CANDIDATE_PATH_TOPIC = INPUTS[InputKind.CANDIDATE_PATH].name
UTILITIES_TOPIC = OUTPUTS[OutputKind.UTILITIES].name
MARKERS_TOPIC = OUTPUTS[OutputKind.MARKERS].name
BEST_PATH_TOPIC = OUTPUTS[OutputKind.BEST_PATH].name
#: Absolute, as diagnostic_updater publishes (status names carry the node's namespace).
DIAGNOSTICS_TOPIC = '/diagnostics'
#: After a rejection, the counters are published this much later (a burst is coalesced) [s].
BURST_DELAY = 0.1
#: How long shutdown waits for a scoring in progress [s].
WORKER_JOIN_TIMEOUT = 5.0

#: Queue depth of the candidate subscriptions (batches sent back to back are all received) and
#: of ``candidate_utilities`` (answers published back to back all reach a planner).
REQUEST_DEPTH = 10

#: How often the graph subscriptions are matched again to the publishers discovered [s]
#: (``graph_durability: automatic``).
ADAPT_PERIOD = 0.2

_DURABILITY = {
    GraphDurability.TRANSIENT_LOCAL: DurabilityPolicy.TRANSIENT_LOCAL,
    GraphDurability.VOLATILE: DurabilityPolicy.VOLATILE,
    GraphDurability.BEST_AVAILABLE: DurabilityPolicy.BEST_AVAILABLE,
}


def _qos(
    durability: DurabilityPolicy,
    depth: int = 1,
    reliability: ReliabilityPolicy = ReliabilityPolicy.RELIABLE,
) -> QoSProfile:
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
    return _qos(
        DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
    )


@dataclass
class _AdaptiveInput:
    """A graph input whose one subscription follows the publishers' QoS."""

    kind: InputKind
    msg_type: Any
    callback: Callable[[Any, dict[str, Any]], None]
    qos: QoSProfile | None = None
    subscription: Any = None


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The ROS parameter descriptor of a :class:`~graph_opt.ros.settings.ParameterSpec`."""
    result = ParameterDescriptor(
        name=spec.name,
        description=spec.description,
        additional_constraints=spec.constraints,
        read_only=spec.read_only,
        # A double (or double array) given as an integer (node_spacing:=2) is accepted: the
        # type is checked, and ints converted, by settings_from_parameters.
        dynamic_typing=spec.is_floating,
    )
    if spec.limits is not None:
        low, high = spec.limits
        if isinstance(spec.default, int) and not isinstance(spec.default, bool):
            result.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            result.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
            ]
    return result


def _optional_message_type(module: str, name: str) -> Any | None:
    try:
        return getattr(__import__(module, fromlist=[name]), name)
    except (ImportError, AttributeError):
        return None


class UtilityServer(Node):
    """Scores candidate paths against the latest pose graph and publishes their utilities.

    Raises
    ------
    ValueError
        On construction, when the start-up parameters are invalid (the reason names the
        parameter).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for spec in PARAMETERS:
            self.declare_parameter(spec.name, spec.default, descriptor(spec))
        self._settings: ServerSettings = settings_from_parameters(self._parameter_values())
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._engine = UtilityEngine(self._settings, conversions.ros_output_types())
        self._topic_loggers: dict[str, Any] = {}
        self._counters = Counters([])
        self._queue = ScoringQueue(self._settings.max_pending_batches)
        self._deliveries = DeliveryFilter()
        self._publish_lock = threading.Lock()
        self._closing = False
        self._log_deprecations(self._parameter_values())

        durability = self._settings.graph_durability
        graph_qos = (
            None if durability is GraphDurability.AUTOMATIC else _qos(_DURABILITY[durability])
        )
        request_qos = _qos(DurabilityPolicy.VOLATILE, REQUEST_DEPTH)
        self._adaptive: dict[str, _AdaptiveInput] = {}
        self._subscribe(Float64MultiArray, InputKind.VERTICES, graph_qos)
        self._subscribe(Float64MultiArray, InputKind.EDGES, graph_qos)
        self._subscribe(MarkerArray, InputKind.MARKER_GRAPH, graph_qos)
        self._subscribe(MarkerArray, InputKind.CANDIDATE_MARKERS, request_qos)
        self._subscribe(Path, InputKind.CANDIDATE_PATH, request_qos)
        map_graph = _optional_message_type('rtabmap_msgs.msg', 'MapGraph')
        if map_graph is not None:
            self._subscribe(map_graph, InputKind.MAP_GRAPH, graph_qos)
        else:
            self.get_logger().info(f'rtabmap_msgs not importable: {RTABMAP_GRAPH_TOPIC} unused')
        pose_graph = _optional_message_type('slam_toolbox.msg', 'PoseGraph')
        if pose_graph is not None:
            self._subscribe(pose_graph, InputKind.SLAM_TOOLBOX_GRAPH, graph_qos)
        else:
            self.get_logger().info(
                f'slam_toolbox messages not importable: {SLAM_TOOLBOX_GRAPH_TOPIC} unused'
            )
        latched = _qos(DurabilityPolicy.TRANSIENT_LOCAL)
        self._publishers_by_output = {
            OutputKind.UTILITIES: self.create_publisher(
                Float64MultiArray,
                UTILITIES_TOPIC,
                _qos(DurabilityPolicy.TRANSIENT_LOCAL, REQUEST_DEPTH),
            ),
            OutputKind.MARKERS: self.create_publisher(MarkerArray, MARKERS_TOPIC, latched),
            OutputKind.BEST_PATH: self.create_publisher(Path, BEST_PATH_TOPIC, latched),
        }
        self._diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self._reported: Any = None
        self._logged_version = 0
        self._logged_at = time.monotonic()
        period = self._settings.diagnostics_period_sec
        self._diagnostics_timer = self.create_timer(period, self._publish_diagnostics)
        self._burst_timer = self.create_timer(min(BURST_DELAY, period), self._on_burst)
        self._burst_timer.cancel()
        if self._adaptive:
            self._adapt_timer = self.create_timer(ADAPT_PERIOD, self._adapt_subscriptions)
            self._adapt_subscriptions()
        self._worker = threading.Thread(target=self._work, name='scoring', daemon=True)
        self._worker.start()
        utilities_topic = self._publishers_by_output[OutputKind.UTILITIES].topic_name
        self.get_logger().info(
            f'ready: scoring {",".join(c.value for c in self._settings.criteria)} '
            f'({self._settings.utility.value}); utilities on {utilities_topic}; graph layout '
            f'{self._settings.graph_layout.value}, map frame {self._settings.map_frame!r}, '
            f'graph durability {self._settings.graph_durability.value}'
        )

    # ------------------------------------------------------------------ parameters

    def _parameter_values(self) -> dict[str, object]:
        return {name: self.get_parameter(name).value for name in PARAMETER_NAMES}

    def _log_deprecations(self, values: dict[str, object]) -> None:
        if values.get('frame_id') != 'map':
            self.get_logger().warning(
                f'frame_id is deprecated, use map_frame (the map frame is '
                f'{self._settings.map_frame!r})'
            )

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate the new values; re-score the latest graph and batch with them."""
        values = self._parameter_values()
        values.update({p.name: p.value for p in parameters})
        try:
            settings = settings_from_parameters(values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._settings = settings
        self._engine.settings = settings
        self.get_logger().info(
            'parameters changed: ' + ', '.join(f'{p.name}={p.value!r}' for p in parameters)
        )
        if any(p.name == 'frame_id' for p in parameters):
            self._log_deprecations(values)
        job = self._engine.rescore()
        if job is not None:
            self._counters.requested(self._queue.put(job))
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ plumbing

    def _subscribe(self, msg_type: Any, kind: InputKind, qos: QoSProfile | None) -> None:
        """Subscribe ``kind``'s topic with ``qos``, or (``None``) with a subscription that
        follows the QoS of the publishers discovered (:func:`qos_matching`)."""
        topic = self.resolve_topic_name(INPUTS[kind].name)

        def guarded(msg: Any, info: dict[str, Any]) -> None:
            # A resubscription delivers a latched message again: use each message once. A
            # middleware that fills in no source timestamp or sequence number is not filtered.
            key = (info.get('source_timestamp'), info.get('publication_sequence_number'))
            if all(key) and not self._deliveries.first(topic, key):
                self._counters.duplicate(topic)
                return
            try:
                # Raw: the size is checked before the bytes are decoded.
                result = self._engine.accept_serialized(
                    kind, topic, msg, lambda data: deserialize_message(data, msg_type)
                )
            except Exception as exc:  # the node keeps serving, whatever a message holds
                self._counters.message(topic, None, exc)
                self._warn(topic, f'unexpected error, dropped:\n{traceback.format_exc()}')
                self._rejected()
                return
            self._accepted(result)

        self._counters.add_topic(topic)
        if qos is None:
            self._adaptive[topic] = _AdaptiveInput(kind, msg_type, guarded)
        else:
            self.create_subscription(msg_type, topic, guarded, qos, raw=True)

    def _adapt_subscriptions(self) -> None:
        """Match each adaptive graph subscription again to the publishers discovered."""
        for topic, entry in self._adaptive.items():
            wanted = qos_matching(self.get_publishers_info_by_topic(topic))
            if wanted == entry.qos:
                continue
            if entry.subscription is not None:
                self.destroy_subscription(entry.subscription)
                entry.subscription = None
            entry.qos = wanted
            if wanted is None:
                self.get_logger().info(f'{topic}: no publishers, unsubscribed')
                continue
            entry.subscription = self.create_subscription(
                entry.msg_type, topic, entry.callback, wanted, raw=True
            )
            self.get_logger().info(
                f'{topic}: subscribed {wanted.reliability.name.lower()}, '
                f'{wanted.durability.name.lower()} to match its publishers'
            )

    def _warn(self, topic: str, text: str) -> None:
        logger = self._topic_loggers.get(topic)
        if logger is None:
            relative = topic.removeprefix(self.get_namespace().rstrip('/') + '/')
            logger = self.get_logger().get_child(relative.replace('/', '.'))
            self._topic_loggers[topic] = logger
        logger.warning(text, throttle_duration_sec=self._settings.warning_throttle_sec)

    def _accepted(self, result: EngineResult) -> None:
        """Count and log what the engine made of a message; hand a due scoring to the worker."""
        reason = self._counters.message(result.topic, result)
        if result.warning is not None:
            self._warn(result.topic, result.warning)
        if reason is not None:
            self._rejected()
        graph = result.graph
        if graph is not None:
            self.get_logger().debug(
                f'graph from {result.topic}: {graph.node_count} vertices, {graph.edge_count} edges'
            )
        if result.job is not None:
            self._counters.requested(self._queue.put(result.job))

    def _rejected(self) -> None:
        if self._burst_timer.is_canceled():
            self._burst_timer.reset()

    # ------------------------------------------------------------------ scoring worker

    def _work(self) -> None:
        """The scoring thread: take the latest job, score it, publish; until shutdown."""
        while True:
            job = self._queue.take()
            if job is None:
                return
            self._counters.started()
            start = time.perf_counter()
            try:
                scored = self._engine.score(job)
            except Exception as exc:
                expected = isinstance(exc, GraphOptError)
                text = str(exc) if expected else traceback.format_exc()
                self._counters.finished(time.perf_counter() - start, None, text)
                self._warn(job.topic, f'scoring failed: {text}')
                continue
            published = time.perf_counter()
            with self._publish_lock:
                if self._closing:
                    return
                for output, msg in scored.messages().items():
                    self._publishers_by_output[output].publish(msg)
            latency = time.time() - job.accepted_at
            self._counters.finished(scored.scoring_seconds, latency)
            self.get_logger().debug(
                f'{len(scored.batch.candidates)} candidates scored on {scored.node_count} '
                f'vertices (ids from {int(job.graph.ids[0])}) '
                f'in {1e3 * scored.scoring_seconds:.1f} ms, outputs published '
                f'{1e3 * (time.perf_counter() - published):.1f} ms later (after {job.topic}; '
                f'graph update {job.graph_update}, batch {job.batch_update}, '
                f'{1e3 * latency:.1f} ms after it was accepted)'
            )

    # ------------------------------------------------------------------ diagnostics

    def _on_burst(self) -> None:
        self._burst_timer.cancel()
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        """Publish the counters on ``diagnostics``; log them at INFO when due and changed."""
        version = self._counters.version
        topics, scoring = self._counters.snapshot()
        scoring.pending = self._queue.pending
        reports = diagnostic_reports(
            self.get_fully_qualified_name(), topics, scoring, self._reported
        )
        self._reported = (topics, scoring)
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        hardware_id = self.get_fully_qualified_name()
        array.status = [
            DiagnosticStatus(
                level=bytes([int(report.level)]),
                name=report.name,
                message=report.message,
                hardware_id=hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in report.values],
            )
            for report in reports
        ]
        self._diagnostics.publish(array)
        log_period = self._settings.counters_log_period_sec
        now = time.monotonic()
        due = log_period > 0 and now - self._logged_at >= log_period
        if due and version != self._logged_version:
            self._logged_version, self._logged_at = version, now
            self.get_logger().info(counters_summary(topics, scoring))

    @property
    def counters(self) -> Counters:
        """The node's counters (per input topic, and scoring)."""
        return self._counters

    def destroy_node(self) -> None:
        """Stop the scoring worker (waiting for a scoring in progress), then the node."""
        with self._publish_lock:
            self._closing = True
        self._queue.close()
        self._worker.join(WORKER_JOIN_TIMEOUT)
        topics, scoring = self._counters.snapshot()
        summary = 'final ' + counters_summary(topics, scoring)
        if self.context.ok():
            self.get_logger().info(summary)
        else:
            # After Ctrl-C the context is shut down and the node's logger could not publish
            # to /rosout; a logger of another name writes to the console and the log file only.
            rclpy.logging.get_logger(f'{NODE_NAME}_shutdown').info(summary)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the node until Ctrl-C or shutdown: ``utility_server [--ros-args ...]``.

    Returns 0 after a shutdown, 2 when the start-up parameters are invalid.
    """
    rclpy.init(args=args)
    try:
        node = UtilityServer()
    except (ValueError, ParameterException) as exc:
        print(f'{NODE_NAME}: invalid parameters: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # A signal that shuts the context down while the executor builds its wait set makes
        # rclpy raise its internal RCLError instead of ExternalShutdownException.
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
