"""The demo's planner: a decider that asks the live ``utility_server`` over DDS.

:class:`DemoPlanner` runs in the process of :func:`graph_opt.ros.demo.run_demo`: at each decision
it publishes the simulation's candidates as one ``candidate_paths`` MarkerArray with a stamp of
its own, waits for the ``candidate_utilities`` answer carrying that stamp, picks
:func:`~graph_opt.core.scoring.candidates.best_candidate` of its first column and sends that path
to the SLAM simulator (:mod:`graph_opt.ros.demo_slam`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from graph_opt.core.base.errors import GraphOptError
from graph_opt.core.graph.pose_graph import FloatArray, PoseGraph
from graph_opt.core.loop.roadmap import Candidate
from graph_opt.core.scoring.candidates import best_candidate
from graph_opt.ros import conversions
from graph_opt.ros.child_process import ChildProcess
from graph_opt.ros.demo_slam import (
    CANDIDATES_TOPIC,
    DEFAULT_TIMEOUT,
    DIAGNOSTICS_TOPIC,
    DRIVE_TOPIC,
    EDGES_TOPIC,
    MAP_ERROR_TOPIC,
    SERVER_NODE,
    STATUS_TOPIC,
    UTILITIES_TOPIC,
    VERTICES_TOPIC,
    path_message,
)
from graph_opt.ros.settings import ServerSettings


@dataclass
class _Answer:
    received: float
    table: conversions.UtilityTable


class DemoPlanner:
    """The planner: a :class:`~graph_opt.core.loop.strategies.Decider` that asks the live server.

    Parameters
    ----------
    node, executor
        The planner's rclpy node and the executor spinning it.
    settings
        The server's settings (map frame, candidate limit, criteria expected in the answer).
    children
        Processes checked while waiting (an error names the one that ended).
    timeout
        Most seconds to wait for any one answer, match or acknowledgement.
    map_error
        Also listen to the SLAM simulator's map error (:data:`MAP_ERROR_TOPIC`), for a
        simulator that runs a back end.

    Notes
    -----
    An answer carries its batch's stamp and names the graph it was scored on
    (``graph_vertices``, ``graph_latest_id``), and the server re-scores its latest batch when a
    graph arrives (``rescore`` 1). So every batch is decided on the graph of its own state: the
    planner sends batch ``k`` at once and takes the first answer with its stamp that names
    graph ``k`` (the vertex count and latest id of the graph it was given), ignoring an answer
    on an older graph the server still held (the re-score on graph ``k`` follows). Graph 0 is
    published when :meth:`start` asks the SLAM simulator; a batch sent before the server has any
    graph waits for it there.

    :meth:`choose` is timed by :func:`~graph_opt.core.loop.simulation.run_strategy` as "seconds
    deciding": here it includes waiting for graph ``k`` to reach the server (the simulator
    driving and publishing) besides the batch's round trip. A refusal of a batch (its final
    reply on ``candidate_utilities/status``) or a rejection the server reports on
    ``/diagnostics`` for the simulator's topics ends the demo with its reason.
    """

    def __init__(
        self,
        node: Any,
        executor: Any,
        settings: ServerSettings,
        children: Sequence[ChildProcess],
        timeout: float = DEFAULT_TIMEOUT,
        map_error: bool = False,
    ) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Path as PathMessage
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from std_msgs.msg import Float64MultiArray
        from visualization_msgs.msg import MarkerArray

        self.node = node
        self.executor = executor
        self.settings = settings
        self.children = list(children)
        self.timeout = timeout
        self.types = conversions.ros_output_types()
        self.candidates = node.create_publisher(MarkerArray, CANDIDATES_TOPIC, 10)
        self.drive = node.create_publisher(PathMessage, DRIVE_TOPIC, 10)
        self.utilities = node.create_subscription(
            Float64MultiArray, UTILITIES_TOPIC, self._on_utilities, 10
        )
        self.diagnostics = node.create_subscription(
            DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, 10
        )
        self.replies = node.create_subscription(DiagnosticArray, STATUS_TOPIC, self._on_reply, 100)
        #: The latest ``(graphs published, ATE, RPE)`` the SLAM simulator reported.
        self.latest_map_error: tuple[int, float, float] | None = None
        if map_error:
            latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self.map_errors = node.create_subscription(
                Float64MultiArray, MAP_ERROR_TOPIC, self._on_map_error, latched
            )
        self.utilities_topic = self.utilities.topic_name
        self.candidates_topic = self.candidates.topic_name
        self._watched = {
            f'{SERVER_NODE}: {node.resolve_topic_name(t)}'
            for t in (CANDIDATES_TOPIC, VERTICES_TOPIC, EDGES_TOPIC)
        }
        self._answers: dict[float, list[_Answer]] = {}
        self._graph_updates: int | None = None
        self._rejected: dict[str, int] = {}
        self._failure: GraphOptError | None = None
        self._last_stamp = 0.0
        self._started = False
        self.stamps: list[float] = []
        #: Seconds from publishing each batch to receiving its answer.
        self.round_trips: list[float] = []

    # -------------------------------------------------------------- callbacks

    def _on_utilities(self, msg: Any) -> None:
        try:
            table = conversions.utilities_from_multiarray(msg, self.utilities_topic)
        except GraphOptError as exc:
            self._failure = exc
            return
        self._answers.setdefault(table.stamp, []).append(_Answer(time.perf_counter(), table))

    def _on_map_error(self, msg: Any) -> None:
        graphs, _, ate, rpe = (float(v) for v in msg.data)
        self.latest_map_error = (int(graphs), ate, rpe)

    def _on_reply(self, msg: Any) -> None:
        """A refusal of one of the planner's batches (its final reply) ends the demo."""
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            refused = values.get('final') == 'true' and values.get('code') != 'answered'
            if refused and stamp in self.stamps and self._failure is None:
                self._failure = GraphOptError(
                    f'utility_server refused the batch stamped {stamp:.9f} '
                    f'({values.get("code")}): {status.message}'
                )

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name == f'{SERVER_NODE}: scoring' and 'graph_updates' in values:
                self._graph_updates = int(values['graph_updates'])
            elif status.name in self._watched and 'rejected' in values:
                rejected = int(values['rejected'])
                before = self._rejected.setdefault(status.name, rejected)
                if rejected > before and self._failure is None:
                    topic = status.name.split(': ', 1)[1]
                    self._failure = GraphOptError(
                        f'utility_server rejected a message on {topic}: '
                        f'{values.get("last_rejection", "")}'
                    )

    # -------------------------------------------------------------- waiting

    def _wait(self, condition: Callable[[], bool], what: str) -> None:
        """Spin until ``condition()``.

        Raises
        ------
        GraphOptError
            Not within :attr:`timeout` (``what`` names it: the topic and what was awaited), a
            child process ended, the server rejected a message or sent a malformed answer.
        """
        deadline = time.monotonic() + self.timeout
        while True:
            if self._failure is not None:
                raise self._failure
            if condition():
                return
            for child in self.children:
                child.check()
            if time.monotonic() > deadline:
                raise GraphOptError(f'no {what} within {self.timeout:g} s')
            self.executor.spin_once(timeout_sec=0.02)

    def _answer_count(self, stamp: float) -> int:
        return len(self._answers.get(stamp, ()))

    def _answer_on(self, stamp: float, graph: PoseGraph) -> _Answer | None:
        """The first answer to ``stamp`` scored on ``graph`` (by vertex count and latest id)."""
        latest = float(np.max(graph.ids))
        for answer in self._answers.get(stamp, ()):
            table = answer.table
            if table.graph_vertices == graph.node_count and table.graph_latest_id == latest:
                return answer
        return None

    def _connect(self) -> None:
        """Wait until the server and the SLAM simulator are matched, and for diagnostics."""
        self._wait(
            lambda: self.candidates.get_subscription_count() > 0,
            f'subscriber of {self.candidates_topic} (is utility_server running?)',
        )
        self._wait(
            lambda: self.utilities.get_publisher_count() > 0,
            f'publisher of {self.utilities_topic} (is utility_server running?)',
        )
        self._wait(
            lambda: self.drive.get_subscription_count() > 0,
            f'subscriber of {self.drive.topic_name} (the SLAM simulator)',
        )
        self._wait(
            lambda: self._graph_updates is not None,
            f'{SERVER_NODE}: scoring status on {DIAGNOSTICS_TOPIC}',
        )

    def _next_stamp(self) -> tuple[int, int, float]:
        """A stamp (sec, nanosec) later than every earlier one, and its value in seconds as
        the server writes it in the ``stamp`` column."""
        now = time.time_ns()
        while True:
            sec, nanosec = divmod(now, 1_000_000_000)
            value = sec + 1e-9 * nanosec
            if value > self._last_stamp:
                self._last_stamp = value
                return sec, nanosec, value
            now += 1000

    def _send_path(self, points: FloatArray) -> None:
        self.drive.publish(path_message(points, self.settings.map_frame))

    # -------------------------------------------------------------- the decider

    def start(self) -> None:
        """Wait for the server and the SLAM simulator, have the first graph published and
        wait until the server holds it (counted in its diagnostics).

        Raises
        ------
        GraphOptError
            As :meth:`_wait`.
        """
        self._connect()
        before = self._graph_updates
        assert before is not None
        self._send_path(np.zeros((0, 3)))
        self._wait(
            lambda: (self._graph_updates or 0) > before,
            f'graph update counted on {DIAGNOSTICS_TOPIC} after the first graph on '
            f'{VERTICES_TOPIC} and {EDGES_TOPIC}',
        )
        self._started = True

    def choose(self, graph: PoseGraph, candidates: Sequence[Candidate]) -> int:
        """Send ``candidates`` to the server, pick the best of its answer, drive it.

        Raises
        ------
        GraphOptError
            A timeout or failure (see :meth:`_wait`), more candidates than the server's
            ``max_candidates``, or an answer for other candidates or criteria.
        """
        decision = len(self.stamps)
        if not self._started:
            self.start()
        limit = self.settings.limits.max_candidates
        if limit is not None and len(candidates) > limit:
            raise GraphOptError(
                f'{self.candidates_topic}: {len(candidates)} candidates, more than the '
                f"server's max_candidates ({limit})"
            )
        sec, nanosec, stamp = self._next_stamp()
        self.stamps.append(stamp)
        message = conversions.candidates_message(
            self.types,
            [c.points for c in candidates],
            list(range(len(candidates))),
            frame_id=self.settings.map_frame,
            stamp=(sec, nanosec),
        )
        sent = time.perf_counter()
        self.candidates.publish(message)
        self._wait(
            lambda: self._answer_on(stamp, graph) is not None,
            f'answer on {self.utilities_topic} with stamp {stamp:.9f} (batch {decision + 1}) '
            f'on the graph of {graph.node_count} vertices',
        )
        answer = self._answer_on(stamp, graph)
        assert answer is not None
        self.round_trips.append(answer.received - sent)
        table = answer.table
        if not np.array_equal(table.ids, np.arange(len(candidates))):
            raise GraphOptError(
                f'{self.utilities_topic}: the answer with stamp {stamp:.9f} has ids '
                f'{table.ids.tolist()}, not 0..{len(candidates) - 1}'
            )
        if table.criteria[:1] != self.settings.criteria[:1]:
            raise GraphOptError(
                f'{self.utilities_topic}: the server ranks by {table.criteria[0].value}, the '
                f'parameters given by {self.settings.criteria[0].value}: start it with them'
            )
        best = best_candidate(table.utilities)
        choice = 0 if best is None else best
        self._send_path(candidates[choice].points)
        return choice

    def finish(self) -> None:
        """Wait until the server holds the graph of the last drive (its markers show it)."""
        if self.stamps:
            last = self.stamps[-1]
            self._wait(
                lambda: any(a.table.rescore for a in self._answers.get(last, ())),
                f'answer on {self.utilities_topic} re-scoring the last batch on the final graph',
            )

    def map_error(self) -> tuple[float, float]:
        """ATE and RPE [m] of the SLAM simulator's estimate of the last graph it published.

        The start's graph and one per decision: the estimate after the last drive.

        Raises
        ------
        GraphOptError
            As :meth:`_wait`: none within :attr:`timeout`.
        """
        graphs = len(self.stamps) + 1
        self._wait(
            lambda: self.latest_map_error is not None and self.latest_map_error[0] == graphs,
            f'map error of the estimate of graph {graphs} on {MAP_ERROR_TOPIC}',
        )
        assert self.latest_map_error is not None
        return self.latest_map_error[1], self.latest_map_error[2]
