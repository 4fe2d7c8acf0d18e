"""``utility_server``: the ROS 2 node that scores candidate paths from the live pose graph.

A thin shell around :class:`graph_opt.ros.engine.UtilityEngine`, which converts messages, pairs
the two ``pose_graph/*`` topics, keeps the latest graph and candidates, scores them and builds
the outputs. Each subscription hands its message to :meth:`~UtilityEngine.accept` (conversion
and validation, in the executor), counts what became of it and logs its warnings; a scoring
that is due goes to one worker thread through a :class:`~graph_opt.ros.reliability.ScoringQueue`
(every new batch answered, re-scorings latest-wins), which scores and publishes, so heavy
scoring never blocks receiving. Every batch gets one final reply on
``candidate_utilities/status`` (:mod:`graph_opt.ros.replies`). Counters go out on
``/diagnostics``. Parameters are declared from :mod:`graph_opt.ros.settings`. Topics, QoS,
parameters, the pairing rule, the replies and the counters are documented in
``docs/utility_server.md``.
"""

from __future__ import annotations

import os
import sys
import threading
import time
import traceback
from typing import Any

import rclpy
import rclpy.logging
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from graph_opt.core.base.errors import GraphOptError
from graph_opt.ros import conversions, replies, startup
from graph_opt.ros.descriptors import descriptor
from graph_opt.ros.engine import (
    INPUTS,
    OUTPUTS,
    EngineResult,
    InputKind,
    OutputKind,
    ScoringJob,
    UtilityEngine,
)
from graph_opt.ros.graph_inputs import InputSubscriptions
from graph_opt.ros.graph_inputs import qos as _qos
from graph_opt.ros.parameters import PARAMETER_NAMES, PARAMETERS, GraphDurability
from graph_opt.ros.reliability import (
    Counters,
    DeliveryFilter,
    HealthThresholds,
    Report,
    ScoringQueue,
    counters_summary,
    diagnostic_reports,
)
from graph_opt.ros.settings import ServerSettings, settings_from_parameters
from graph_opt.ros.spinning import spin_until_shutdown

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
#: One final reply per candidate batch (``diagnostic_msgs/DiagnosticArray``).
STATUS_TOPIC = startup.EXTRA_OUTPUTS[0][0]
#: Absolute, as diagnostic_updater publishes (status names carry the node's namespace).
DIAGNOSTICS_TOPIC = '/diagnostics'
#: After a rejection, the counters are published this much later (a burst is coalesced) [s].
BURST_DELAY = 0.1
#: How long shutdown waits for the scoring worker to stop [s]; a scoring in progress is not
#: waited for (its result would not be published): the worker is abandoned (a daemon thread).
WORKER_JOIN_TIMEOUT = 0.2

#: The longest burst of candidate batches sent back to back that is received whole: the depth
#: of the candidate subscriptions, so that no batch is replaced in DDS's history before the
#: executor takes it (each is then answered or refused, see ``max_pending_batches``), and of
#: ``candidate_utilities/status`` (a burst's replies all reach a planner of that depth). DDS
#: holds up to this many untaken samples per candidate topic, of whatever size was sent.
BURST_LIMIT = 256
#: Depth of ``candidate_utilities`` (answers published back to back all reach a planner).
ANSWER_DEPTH = 100

#: How often the graph subscriptions are matched again to the publishers discovered, and the
#: input topics checked for publishers of another type [s].
ADAPT_PERIOD = 0.2
#: How often batches waiting for the first graph are checked against
#: ``first_graph_timeout_sec`` [s].
EXPIRY_PERIOD = 0.1

_DURABILITY = {
    GraphDurability.TRANSIENT_LOCAL: DurabilityPolicy.TRANSIENT_LOCAL,
    GraphDurability.VOLATILE: DurabilityPolicy.VOLATILE,
    GraphDurability.BEST_AVAILABLE: DurabilityPolicy.BEST_AVAILABLE,
}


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
        self._started_at = time.monotonic()
        for spec in PARAMETERS:
            self.declare_parameter(spec.name, spec.default, descriptor(spec))
        self._settings: ServerSettings = settings_from_parameters(self._parameter_values())
        problem = self._settings.scoring_problem()
        if problem is not None:
            raise ValueError(problem)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._engine = UtilityEngine(self._settings, conversions.ros_output_types())
        self._topic_loggers: dict[str, Any] = {}
        self._counters = Counters([])
        self._queue = ScoringQueue(self._settings.max_pending_batches)
        self._deliveries = DeliveryFilter()
        self._publish_lock = threading.Lock()
        self._closing = False
        self._log_deprecations(self._parameter_values())
        self._warn_unknown_parameters()

        durability = self._settings.graph_durability
        graph_qos = (
            None if durability is GraphDurability.AUTOMATIC else _qos(_DURABILITY[durability])
        )
        request_qos = _qos(DurabilityPolicy.VOLATILE, BURST_LIMIT)
        self._inputs = InputSubscriptions(self)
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
                _qos(DurabilityPolicy.TRANSIENT_LOCAL, ANSWER_DEPTH),
            ),
            OutputKind.MARKERS: self.create_publisher(MarkerArray, MARKERS_TOPIC, latched),
            OutputKind.BEST_PATH: self.create_publisher(Path, BEST_PATH_TOPIC, latched),
        }
        self._status = self.create_publisher(
            DiagnosticArray, STATUS_TOPIC, _qos(DurabilityPolicy.TRANSIENT_LOCAL, BURST_LIMIT)
        )
        self._diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self._reported: Any = None
        self._logged_version = 0
        self._logged_at = time.monotonic()
        period = self._settings.diagnostics_period_sec
        # Timers on the steady clock: with use_sim_time they run before /clock does.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._clock_warned = False
        self._diagnostics_timer = self.create_timer(
            period, self._publish_diagnostics, clock=steady
        )
        self._burst_timer = self.create_timer(
            min(BURST_DELAY, period), self._on_burst, clock=steady
        )
        self._burst_timer.cancel()
        self._adapt_timer = self.create_timer(ADAPT_PERIOD, self._inputs.check, clock=steady)
        self._inputs.check()
        self._expiry_timer = self.create_timer(EXPIRY_PERIOD, self._expire_waiting, clock=steady)
        self._worker = threading.Thread(target=self._work, name='scoring', daemon=True)
        self._worker.start()
        utilities_topic = self._publishers_by_output[OutputKind.UTILITIES].topic_name
        self.get_logger().info(
            f'ready: scoring {",".join(c.value for c in self._settings.criteria)} '
            f'({self._settings.utility.value}); utilities on {utilities_topic}, replies on '
            f'{self._status.topic_name}; graph layout {self._settings.graph_layout.value}, '
            f'map frame {self._settings.map_frame!r}, graph durability '
            f'{self._settings.graph_durability.value}'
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

    def _warn_unknown_parameters(self) -> None:
        """Warn of parameters given for this node (``-p``, ``--params-file``) it does not have."""
        given = getattr(self, '_parameter_overrides', {})
        unknown = startup.unknown_parameters(given, PARAMETER_NAMES)
        if unknown:
            self.get_logger().warning(
                f'unknown parameters ignored: {", ".join(unknown)} (utility_server --help lists '
                'the parameters)'
            )

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate the new values; re-score the latest graph and batch with them."""
        values = self._parameter_values()
        values.update({p.name: p.value for p in parameters})
        try:
            settings = settings_from_parameters(values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        problem = settings.scoring_problem(self._engine.graph)
        if problem is not None:  # inside its range, but every batch would fail to score
            return SetParametersResult(successful=False, reason=problem)
        self._settings = settings
        self._engine.settings = settings
        self.get_logger().info(
            'parameters changed: ' + ', '.join(f'{p.name}={p.value!r}' for p in parameters)
        )
        if any(p.name == 'frame_id' for p in parameters):
            self._log_deprecations(values)
        job = self._engine.rescore()
        if job is not None:
            self._enqueue(job)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ plumbing

    def _subscribe(self, msg_type: Any, kind: InputKind, qos: QoSProfile | None) -> None:
        """Subscribe ``kind``'s topic with ``qos``, or (``None``) with subscriptions that
        follow the QoS of the publishers discovered (:class:`InputSubscriptions`)."""
        topic = self.resolve_topic_name(INPUTS[kind].name)

        def guarded(msg: Any, info: dict[str, Any]) -> None:
            # A message delivered to both subscriptions of an adaptive input, or again after a
            # resubscription, is used once. A middleware that fills in no source timestamp or
            # sequence number is not filtered.
            key = (info.get('source_timestamp'), info.get('publication_sequence_number'))
            if all(key) and not self._deliveries.first(topic, key):
                self._counters.duplicate(topic)
                return
            try:
                # Raw: the size is checked before the bytes are decoded.
                result = self._engine.accept_serialized(
                    kind,
                    topic,
                    msg,
                    lambda data: deserialize_message(data, msg_type),
                    self._now(),
                )
            except Exception as exc:  # the node keeps serving, whatever a message holds
                text = f'unexpected error, dropped:\n{traceback.format_exc()}'
                self._settle(kind, topic, msg, None, exc, text)
                return
            self._settle(kind, topic, msg, result)

        self._counters.add_topic(topic)
        self._inputs.add(topic, INPUTS[kind].msgtype, msg_type, guarded, qos)

    def _now(self) -> float:
        """The node clock's time [s] (a graph's stamp when its message has none)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _warn(self, topic: str, text: str) -> None:
        logger = self._topic_loggers.get(topic)
        if logger is None:
            relative = topic.removeprefix(self.get_namespace().rstrip('/') + '/')
            logger = self.get_logger().get_child(relative.replace('/', '.'))
            self._topic_loggers[topic] = logger
        logger.warning(text, throttle_duration_sec=self._settings.warning_throttle_sec)

    def _settle(
        self,
        kind: InputKind,
        topic: str,
        msg: Any,
        result: EngineResult | None,
        error: BaseException | None = None,
        text: str | None = None,
    ) -> None:
        """Count what became of a message and log its warning; reply to a refused batch; hand
        a due scoring to the worker.

        Every input message ends here, refused ones included (``result`` ``None``: ``error``
        was raised, ``text`` says so): a refused candidate message is replied to on
        ``candidate_utilities/status`` with its reason's code, whatever the reason.
        """
        reason = self._counters.message(topic, result, error)
        warning = text if result is None else result.warning
        if warning is not None:
            self._warn(topic, warning)
        if reason is not None:
            self._rejected()
            if not kind.is_graph:
                line = (warning or (str(error) if error else '') or reason.value).splitlines()[0]
                self._reply(replies.message_refused(kind, topic, msg, reason.value, line))
            return
        assert result is not None
        graph = result.graph
        if graph is not None:
            self.get_logger().debug(
                f'graph from {result.topic}: {graph.node_count} vertices, {graph.edge_count} edges'
            )
        if result.job is not None:
            self._enqueue(result.job)

    def _enqueue(self, job: ScoringJob) -> None:
        """Queue ``job``; reply to the batches its arrival dropped (``superseded``)."""
        dropped = self._queue.put(job)
        self._counters.requested(len(dropped))
        limit = self._settings.max_pending_batches
        for old in dropped:
            if old.answers_new_batch:
                self._reply(
                    replies.job_refused(
                        old,
                        replies.ReplyCode.SUPERSEDED,
                        f'more than max_pending_batches={limit} batches waited: dropped for '
                        'newer ones',
                    )
                )

    def _expire_waiting(self) -> None:
        """Refuse batches that waited ``first_graph_timeout_sec`` for the first graph."""
        if self._engine.graph is not None:
            self._expiry_timer.cancel()
            return
        timeout = self._settings.first_graph_timeout_sec
        for job in self._queue.expire(time.time() - timeout):
            self._engine.forget_batch(job.batch_update)
            self._counters.dropped(1)
            self._reply(
                replies.job_refused(
                    job,
                    replies.ReplyCode.NO_GRAPH_YET,
                    f'no graph within first_graph_timeout_sec={timeout:g} s of this batch',
                )
            )

    def _reply(self, reply: replies.Reply) -> None:
        """Publish ``reply`` on ``candidate_utilities/status`` and count it (any thread)."""
        array = DiagnosticArray()
        array.header.stamp.sec = reply.stamp_sec
        array.header.stamp.nanosec = reply.stamp_nanosec
        name = self.get_fully_qualified_name()
        array.status = [
            DiagnosticStatus(
                level=bytes([int(reply.level)]),
                name=f'{name}: {reply.code}',
                message=reply.reason,
                hardware_id=name,
                values=[KeyValue(key=k, value=v) for k, v in replies.reply_values(reply)],
            )
        ]
        with self._publish_lock:
            if self._closing:
                return
            self._status.publish(array)
        self._counters.replied(reply.code, reply.final, reply.stamp, reply.reason)
        if reply.refused and reply.final:
            self._rejected()

    def _rejected(self) -> None:
        if self._burst_timer.is_canceled():
            self._burst_timer.reset()

    # ------------------------------------------------------------------ scoring worker

    def _work(self) -> None:
        """The scoring thread: take the oldest job, score it, publish; until shutdown."""
        while True:
            job = self._queue.take()
            if job is None:
                return
            self._counters.started()
            start = time.perf_counter()
            try:
                scored = self._engine.score(job)
            except Exception as exc:
                if self._closing:
                    return
                expected = isinstance(exc, GraphOptError)
                text = str(exc) if expected else traceback.format_exc()
                self._counters.finished(time.perf_counter() - start, None, text)
                self._warn(job.topic, f'scoring failed: {text}')
                line = text.strip().splitlines()[-1 if not expected else 0]
                self._reply(replies.job_refused(job, replies.ReplyCode.SCORING_FAILED, line))
                continue
            published = time.perf_counter()
            with self._publish_lock:
                if self._closing:
                    return
                for output, msg in scored.messages().items():
                    self._publishers_by_output[output].publish(msg)
            self._reply(replies.answered(job, scored))
            if scored.notes:
                self._warn(job.topic, 'scored with notes: ' + ' | '.join(scored.notes))
            latency = time.time() - job.accepted_at
            self._counters.finished(scored.scoring_seconds, latency)
            self.get_logger().debug(
                f'{len(scored.batch.candidates)} candidates scored on {scored.node_count} '
                f'vertices (ids from {int(job.graph.ids[0]) if job.graph is not None else -1}) '
                f'in {1e3 * scored.scoring_seconds:.1f} ms, outputs published '
                f'{1e3 * (time.perf_counter() - published):.1f} ms later (after {job.topic}; '
                f'graph update {job.graph_update}, batch {job.batch_update}, '
                f'{1e3 * latency:.1f} ms after it was accepted)'
            )

    @property
    def scoring_in_progress(self) -> bool:
        """Whether the scoring worker is still running (after :meth:`destroy_node`: it was
        abandoned in a scoring)."""
        return self._worker.is_alive()

    # ------------------------------------------------------------------ diagnostics

    def _on_burst(self) -> None:
        self._burst_timer.cancel()
        self._publish_diagnostics()

    def _reports(self) -> list[Report]:
        topics, scoring = self._counters.snapshot()
        scoring.pending = self._queue.pending
        scoring.uptime_seconds = time.monotonic() - self._started_at
        scoring.waiting_for_clock = self._waiting_for_clock()
        settings = self._settings
        thresholds = HealthThresholds(
            settings.first_graph_timeout_sec, settings.pending_warn_batches
        )
        reports = diagnostic_reports(
            self.get_fully_qualified_name(), topics, scoring, self._reported, thresholds
        )
        self._reported = (topics, scoring)
        return reports

    def _waiting_for_clock(self) -> bool:
        """Whether ``use_sim_time`` is on and no ``/clock`` has come yet (logged once each)."""
        clock = self.get_clock()
        waiting = bool(clock.ros_time_is_active) and clock.now().nanoseconds == 0
        if waiting != self._clock_warned:
            self._clock_warned = waiting
            if waiting:
                self.get_logger().warning(
                    'use_sim_time is true and no /clock has arrived: the node clock is at 0 '
                    '(graph stamps of messages without a header are 0 until it runs)'
                )
            else:
                self.get_logger().info('/clock arrived: the node clock runs')
        return waiting

    def _publish_diagnostics(self) -> None:
        """Publish the counters on ``diagnostics``; log them at INFO when due and changed."""
        version = self._counters.version
        reports = self._reports()
        topics, scoring = self._reported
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
        """Stop the scoring worker, then the node.

        A scoring in progress is not waited for: nothing is published after this, and the
        worker (a daemon thread) is abandoned; batches still waiting get no reply.
        """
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


def _flush_standard_streams() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # closed, or a reader that went away
            pass


def main(args: list[str] | None = None) -> int:
    """Run the node until Ctrl-C or shutdown: ``utility_server [-h] [--ros-args ...]``.

    Returns 0 after a shutdown (or ``--help``), 2 when the start-up parameters or a
    ``--params-file`` are invalid (one line on stderr). When a scoring was in progress at
    shutdown, the process ends here (``os._exit(0)`` after flushing its output), so that the
    abandoned scoring thread cannot delay or disturb the interpreter's exit.
    """
    node = startup.started_node(
        args, NODE_NAME, startup.usage, UtilityServer, (ValueError, ParameterException)
    )
    if isinstance(node, int):
        return node
    from graph_opt.core.base.blas import single_threaded_blas

    with single_threaded_blas():
        spin_until_shutdown(node)
    if node.scoring_in_progress:
        _flush_standard_streams()
        os._exit(0)
    return 0


if __name__ == '__main__':
    sys.exit(main())
