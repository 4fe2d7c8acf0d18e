"""``utility_server``: the ROS 2 node that scores candidate paths from the live pose graph.

A thin shell around :class:`graph_opt.ros.engine.UtilityEngine`, which converts messages, pairs
the two ``pose_graph/*`` topics, keeps the latest graph and candidates, scores them and builds
the outputs. Each subscription hands its message to :meth:`~UtilityEngine.accept` (conversion
and validation, in the executor), counts what became of it and logs its warnings; a scoring
that is due goes to one worker thread through a latest-wins slot
(:class:`~graph_opt.ros.reliability.LatestSlot`), which scores and publishes, so heavy scoring
never blocks receiving. Counters go out on ``diagnostics``. Parameters are declared from
:mod:`graph_opt.ros.settings`. Topics, QoS, parameters, the pairing rule and the counters are
documented in ``docs/utility_server.md``.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from typing import Any

import rclpy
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
    ScoringJob,
    UtilityEngine,
)
from graph_opt.ros.reliability import (
    Counters,
    LatestSlot,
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
DIAGNOSTICS_TOPIC = 'diagnostics'
#: After a rejection, the counters are published this much later (a burst is coalesced) [s].
BURST_DELAY = 0.1
#: How long shutdown waits for a scoring in progress [s].
WORKER_JOIN_TIMEOUT = 5.0

_DURABILITY = {
    GraphDurability.TRANSIENT_LOCAL: DurabilityPolicy.TRANSIENT_LOCAL,
    GraphDurability.VOLATILE: DurabilityPolicy.VOLATILE,
    GraphDurability.BEST_AVAILABLE: DurabilityPolicy.BEST_AVAILABLE,
}


def _qos(durability: DurabilityPolicy) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=durability,
    )


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The ROS parameter descriptor of a :class:`~graph_opt.ros.settings.ParameterSpec`."""
    result = ParameterDescriptor(
        name=spec.name,
        description=spec.description,
        additional_constraints=spec.constraints,
        read_only=spec.read_only,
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
        self._slot: LatestSlot[ScoringJob] = LatestSlot()
        self._publish_lock = threading.Lock()
        self._closing = False

        graph_qos = _qos(_DURABILITY[self._settings.graph_durability])
        latest_qos = _qos(DurabilityPolicy.VOLATILE)
        output_qos = _qos(DurabilityPolicy.TRANSIENT_LOCAL)
        self._subscriptions_by_topic: dict[str, Any] = {}
        self._subscribe(Float64MultiArray, InputKind.VERTICES, graph_qos)
        self._subscribe(Float64MultiArray, InputKind.EDGES, graph_qos)
        self._subscribe(MarkerArray, InputKind.MARKER_GRAPH, latest_qos)
        self._subscribe(MarkerArray, InputKind.CANDIDATE_MARKERS, latest_qos)
        self._subscribe(Path, InputKind.CANDIDATE_PATH, latest_qos)
        map_graph = _optional_message_type('rtabmap_msgs.msg', 'MapGraph')
        if map_graph is not None:
            self._subscribe(map_graph, InputKind.MAP_GRAPH, latest_qos)
        else:
            self.get_logger().info(f'rtabmap_msgs not importable: {RTABMAP_GRAPH_TOPIC} unused')
        pose_graph = _optional_message_type('slam_toolbox.msg', 'PoseGraph')
        if pose_graph is not None:
            self._subscribe(pose_graph, InputKind.SLAM_TOOLBOX_GRAPH, latest_qos)
        else:
            self.get_logger().info(
                f'slam_toolbox messages not importable: {SLAM_TOOLBOX_GRAPH_TOPIC} unused'
            )
        self._publishers_by_output = {
            OutputKind.UTILITIES: self.create_publisher(
                Float64MultiArray, UTILITIES_TOPIC, output_qos
            ),
            OutputKind.MARKERS: self.create_publisher(MarkerArray, MARKERS_TOPIC, output_qos),
            OutputKind.BEST_PATH: self.create_publisher(Path, BEST_PATH_TOPIC, output_qos),
        }
        self._diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self._reported: Any = None
        self._logged_version = 0
        self._logged_at = time.monotonic()
        period = self._settings.diagnostics_period_sec
        self._diagnostics_timer = self.create_timer(period, self._publish_diagnostics)
        self._burst_timer = self.create_timer(min(BURST_DELAY, period), self._on_burst)
        self._burst_timer.cancel()
        self._worker = threading.Thread(target=self._work, name='scoring', daemon=True)
        self._worker.start()
        utilities_topic = self._publishers_by_output[OutputKind.UTILITIES].topic_name
        self.get_logger().info(
            f'ready: scoring {",".join(c.value for c in self._settings.criteria)} '
            f'({self._settings.utility.value}); utilities on {utilities_topic}'
        )

    # ------------------------------------------------------------------ parameters

    def _parameter_values(self) -> dict[str, object]:
        return {name: self.get_parameter(name).value for name in PARAMETER_NAMES}

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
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
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ plumbing

    def _subscribe(self, msg_type: Any, kind: InputKind, qos: QoSProfile) -> None:
        holder: dict[str, str] = {}

        def guarded(msg: Any) -> None:
            resolved = holder['topic']
            try:
                result = self._engine.accept(kind, resolved, msg)
            except Exception as exc:  # the node keeps serving, whatever a message holds
                self._counters.message(resolved, None, exc)
                self._warn(resolved, f'unexpected error, dropped:\n{traceback.format_exc()}')
                self._rejected()
                return
            self._accepted(result)

        topic = INPUTS[kind].name
        subscription = self.create_subscription(msg_type, topic, guarded, qos)
        holder['topic'] = subscription.topic_name
        self._subscriptions_by_topic[topic] = subscription
        self._counters.add_topic(subscription.topic_name)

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
            self._counters.requested(self._slot.put(result.job))

    def _rejected(self) -> None:
        if self._burst_timer.is_canceled():
            self._burst_timer.reset()

    # ------------------------------------------------------------------ scoring worker

    def _work(self) -> None:
        """The scoring thread: take the latest job, score it, publish; until shutdown."""
        while True:
            job = self._slot.take()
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
        scoring.pending = self._slot.pending
        reports = diagnostic_reports(self.get_name(), topics, scoring, self._reported)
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
        self._slot.close()
        self._worker.join(WORKER_JOIN_TIMEOUT)
        topics, scoring = self._counters.snapshot()
        self.get_logger().info('final ' + counters_summary(topics, scoring))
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
