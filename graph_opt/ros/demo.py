"""The closed loop of ``simulate --strategy laplacian`` over DDS: SLAM simulator, planner, server.

Three processes on one ROS domain:

* the **SLAM simulator** (:func:`slam_main`, run as ``python -m graph_opt.ros.demo``): the robot
  in the dataset world (:class:`~graph_opt.core.roadmap.ActiveSlamSimulation`). It publishes
  the graph it has built on ``pose_graph/vertices`` and ``pose_graph/edges`` with default QoS
  (reliable, volatile, depth 10: a plain ``create_publisher(Float64MultiArray, topic, 10)``),
  and drives each path it receives on :data:`DRIVE_TOPIC`, then publishes the new graph;
* the **planner** (:class:`DemoPlanner`, in the process that runs :func:`run_demo`): at each
  decision it publishes the simulation's candidates as one ``candidate_paths`` MarkerArray
  with a stamp of its own, waits for the ``candidate_utilities`` answer carrying that stamp,
  picks :func:`~graph_opt.core.candidates.best_candidate` of its first column and sends that
  path to the SLAM simulator;
* the real ``utility_server`` executable (the venv's), started by :func:`run_demo` or by the
  user (``start_server=False``). Its ``candidate_utilities/markers`` are what RViz shows.

The planner keeps its own copy of the simulation (:func:`~graph_opt.core.simulation.run_strategy`
with the planner as decider), so the report is built exactly as ``simulate``'s; the SLAM
simulator's copy drives the same paths, so the graph the server scores is the graph the report
describes.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graph_opt.core.candidates import best_candidate
from graph_opt.core.errors import GraphOptError
from graph_opt.core.io import read_g2o
from graph_opt.core.pose_graph import FloatArray, PoseGraph
from graph_opt.core.roadmap import ActiveSlamSimulation, Candidate, Roadmap
from graph_opt.core.simulation import SimulationReport, run_strategy
from graph_opt.core.strategies import DecisionScoring, Strategy
from graph_opt.ros import conversions
from graph_opt.ros.engine import INPUTS, OUTPUTS, InputKind, OutputKind
from graph_opt.ros.settings import ServerSettings

#: The path the SLAM simulator drives next (nav_msgs/Path, in the map frame); an empty path
#: asks it to publish the graph it has (the start).
DRIVE_TOPIC = 'demo/drive'
VERTICES_TOPIC = INPUTS[InputKind.VERTICES].name
EDGES_TOPIC = INPUTS[InputKind.EDGES].name
CANDIDATES_TOPIC = INPUTS[InputKind.CANDIDATE_MARKERS].name
UTILITIES_TOPIC = OUTPUTS[OutputKind.UTILITIES].name
#: The server's final reply to each batch (diagnostic_msgs/DiagnosticArray, stamped as it).
STATUS_TOPIC = UTILITIES_TOPIC + '/status'
DIAGNOSTICS_TOPIC = '/diagnostics'
#: The server's fully qualified node name, as its diagnostics name their statuses.
SERVER_NODE = '/utility_server'
SLAM_NODE_NAME = 'graph_opt_demo_slam'
PLANNER_NODE_NAME = 'graph_opt_demo_planner'
#: Default wait for any one answer, match or acknowledgement [s].
DEFAULT_TIMEOUT = 30.0
#: How long a child process gets to end after SIGTERM before it is killed [s].
STOP_TIMEOUT = 10.0


# ---------------------------------------------------------------------- the world, both sides


@dataclass(frozen=True)
class DemoWorld:
    """What the planner and the SLAM simulator need to build the same simulation.

    Attributes
    ----------
    file
        The dataset (g2o, with poses).
    budget, revisits, revisit_min_age
        As for :class:`~graph_opt.core.roadmap.ActiveSlamSimulation`.
    """

    file: Path
    budget: float | None
    revisits: int
    revisit_min_age: int

    def slam_arguments(self) -> list[str]:
        """The command-line arguments of :func:`slam_main` for this world."""
        args = [str(self.file), '--revisits', str(self.revisits)]
        args += ['--revisit-min-age', str(self.revisit_min_age)]
        if self.budget is not None:
            args += ['--budget', repr(self.budget)]
        return args


def path_points(msg: Any) -> FloatArray:
    """``(k, 3)`` positions of a nav_msgs/Path's poses (read by field name)."""
    points = [(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in msg.poses]
    return np.array(points, dtype=np.float64).reshape(-1, 3)


def path_message(points: FloatArray, frame_id: str, stamp: tuple[int, int] = (0, 0)) -> Any:
    """A nav_msgs/Path through ``points`` (``(k, 2)`` or ``(k, 3)``), in ``frame_id``."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMessage

    msg = PathMessage()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    poses = []
    for xyz in np.asarray(points, dtype=np.float64):
        pose = PoseStamped()
        pose.header = msg.header
        pose.pose.position.x, pose.pose.position.y = float(xyz[0]), float(xyz[1])
        pose.pose.position.z = float(xyz[2]) if xyz.size > 2 else 0.0
        pose.pose.orientation.w = 1.0
        poses.append(pose)
    msg.poses = poses
    return msg


def candidate_through(simulation: ActiveSlamSimulation, points: FloatArray) -> Candidate:
    """The candidate of ``simulation``'s current state whose polyline is ``points``.

    Raises
    ------
    GraphOptError
        No candidate has exactly these points (the planner and the simulator disagree on the
        state, or the path was not made from a candidate).
    """
    width = simulation.roadmap.positions.shape[1]
    for candidate in simulation.candidates():
        if candidate.points.shape[0] == points.shape[0] and np.array_equal(
            candidate.points, points[:, :width]
        ):
            return candidate
    start = ', '.join(f'{v:.3f}' for v in points[0]) if points.size else '-'
    raise GraphOptError(
        f'{DRIVE_TOPIC}: the path of {points.shape[0]} points from ({start}) is not a '
        f'candidate of the robot at place {simulation.robot}'
    )


# ---------------------------------------------------------------------- the SLAM simulator


class SlamSimulator:
    """The SLAM simulator's node: publishes the built graph, drives the paths it is sent.

    Parameters
    ----------
    node
        An rclpy node.
    simulation
        The world and the robot.
    timeout
        Most seconds to wait for a subscriber of the graph topics before publishing.
    """

    def __init__(self, node: Any, simulation: ActiveSlamSimulation, timeout: float) -> None:
        from nav_msgs.msg import Path as PathMessage
        from std_msgs.msg import Float64MultiArray

        self.node = node
        self.simulation = simulation
        self.timeout = timeout
        self.types = conversions.ros_output_types()
        # Default QoS, as a SLAM node written without graph_opt in mind publishes.
        self.vertices = node.create_publisher(Float64MultiArray, VERTICES_TOPIC, 10)
        self.edges = node.create_publisher(Float64MultiArray, EDGES_TOPIC, 10)
        self.commands: deque[Any] = deque()
        self.subscription = node.create_subscription(PathMessage, DRIVE_TOPIC, self._on_drive, 10)
        self.published = 0

    def _on_drive(self, msg: Any) -> None:
        self.commands.append(msg)

    def handle(self, msg: Any, spin_once: Callable[[], None]) -> None:
        """Drive the path of ``msg`` (none if it is empty) and publish the graph.

        Raises
        ------
        GraphOptError
            The path is not a candidate (:func:`candidate_through`), or no subscriber of the
            graph topics appeared within :attr:`timeout`.
        """
        points = path_points(msg)
        if points.shape[0]:
            self.simulation.drive(candidate_through(self.simulation, points))
        deadline = time.monotonic() + self.timeout
        for publisher in (self.vertices, self.edges):
            while publisher.get_subscription_count() == 0:
                if time.monotonic() > deadline:
                    raise GraphOptError(
                        f'no subscriber on {publisher.topic_name} within {self.timeout:g} s '
                        '(is utility_server running on this ROS domain?)'
                    )
                spin_once()
        graph = self.simulation.graph()
        vertices, edges = conversions.graph_messages(self.types, graph)
        self.vertices.publish(vertices)
        self.edges.publish(edges)
        self.published += 1
        print(
            f'graph {self.published} published: {graph.node_count} vertices, '
            f'{graph.edge_count} edges, {self.simulation.distance:.3f} m driven',
            flush=True,
        )


def slam_main(argv: Sequence[str] | None = None) -> int:
    """The SLAM simulator process: ``python -m graph_opt.ros.demo FILE [options]``.

    Runs until SIGINT or SIGTERM; 0 then, 2 after a :class:`GraphOptError` (one line on
    stderr).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    parser = argparse.ArgumentParser(
        prog='graph_opt.ros.demo', description='The SLAM simulator of `python -m graph_opt demo`.'
    )
    parser.add_argument('file', type=Path)
    parser.add_argument('--budget', type=float, default=None)
    parser.add_argument('--revisits', type=int, default=4)
    parser.add_argument('--revisit-min-age', type=int, default=10)
    parser.add_argument('--timeout', type=float, default=DEFAULT_TIMEOUT)
    args = parser.parse_args(argv)
    try:
        graph = read_g2o(args.file)
        simulation = ActiveSlamSimulation(
            Roadmap.of(graph), args.budget, args.revisits, args.revisit_min_age
        )
    except GraphOptError as exc:
        print(f'graph_opt demo (SLAM simulator): error: {exc}', file=sys.stderr)
        return 2
    rclpy.init()
    node = rclpy.create_node(SLAM_NODE_NAME)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    slam = SlamSimulator(node, simulation, args.timeout)
    print(f'ready: {args.file.name}, {simulation.roadmap.place_count} places', flush=True)

    def spin_once() -> None:
        executor.spin_once(timeout_sec=0.05)

    try:
        while rclpy.ok():
            spin_once()
            while slam.commands:
                slam.handle(slam.commands.popleft(), spin_once)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except GraphOptError as exc:
        print(f'graph_opt demo (SLAM simulator): error: {exc}', file=sys.stderr, flush=True)
        return 2
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# ---------------------------------------------------------------------- child processes


class ChildProcess:
    """A process of the demo, its output in a log file, ended by its PID."""

    def __init__(self, name: str, command: list[str], log_path: Path) -> None:
        self.name = name
        self.log_path = log_path
        self._log = log_path.open('w')
        try:
            self.process = subprocess.Popen(
                command, stdout=self._log, stderr=subprocess.STDOUT, env=os.environ.copy()
            )
        except OSError as exc:
            self._log.close()
            raise GraphOptError(f'cannot start {name} ({command[0]}): {exc.strerror}') from None

    @property
    def pid(self) -> int:
        return int(self.process.pid)

    def check(self) -> None:
        """Raise if the process has ended.

        Raises
        ------
        GraphOptError
            Naming the process, its exit code, its last line of output and its log.
        """
        code = self.process.poll()
        if code is None:
            return
        lines = self.log_path.read_text(errors='replace').strip().splitlines()
        last = lines[-1] if lines else '(no output)'
        raise GraphOptError(
            f'{self.name} (pid {self.pid}) exited with code {code}: {last} (log: {self.log_path})'
        )

    def stop(self) -> int | None:
        """SIGTERM by PID, SIGKILL after :data:`STOP_TIMEOUT`; the exit code."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(STOP_TIMEOUT)
        self._log.close()
        return self.process.returncode


def server_executable() -> Path:
    """``utility_server`` next to this Python (the venv's ``bin``), else where ``ros2 run``
    finds it (``<prefix>/lib/graph_opt`` of ``AMENT_PREFIX_PATH``), else on ``PATH``.

    Raises
    ------
    GraphOptError
        None of them exists.
    """
    venv = Path(sys.executable).parent / 'utility_server'
    places = [venv]
    for prefix in filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)):
        places.append(Path(prefix) / 'lib' / 'graph_opt' / 'utility_server')
    on_path = shutil.which('utility_server')
    if on_path is not None:
        places.append(Path(on_path))
    for place in places:
        if place.is_file() and os.access(place, os.X_OK):
            return place
    raise GraphOptError(
        f'no utility_server executable ({venv}, <AMENT_PREFIX_PATH>/lib/graph_opt, PATH): '
        'run scripts/setup.sh, or start one yourself and pass --no-server'
    )


# ---------------------------------------------------------------------- the planner


@dataclass
class _Answer:
    received: float
    table: conversions.UtilityTable


class DemoPlanner:
    """The planner: a :class:`~graph_opt.core.strategies.Decider` that asks the live server.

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

    :meth:`choose` is timed by :func:`~graph_opt.core.simulation.run_strategy` as "seconds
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
    ) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Path as PathMessage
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


# ---------------------------------------------------------------------- the demo


@dataclass
class DemoResult:
    """The report of the loop over DDS, and how it ran.

    Attributes
    ----------
    report
        As :func:`~graph_opt.core.simulation.simulate`'s for ``laplacian`` alone.
    round_trips
        Per decision, seconds from publishing the batch to receiving its answer.
    pids
        Process ids: ``planner``, ``slam``, and ``server`` when the demo started it.
    """

    report: SimulationReport
    round_trips: list[float] = field(default_factory=list)
    pids: dict[str, int] = field(default_factory=dict)


def run_demo(
    file: Path,
    scoring: DecisionScoring,
    settings: ServerSettings,
    decisions: int = 30,
    seed: int = 0,
    budget: float | None = None,
    revisits: int = 4,
    params: Path | None = None,
    start_server: bool = True,
    timeout: float = DEFAULT_TIMEOUT,
    log_dir: Path | None = None,
) -> DemoResult:
    """Run ``simulate --strategy laplacian``'s loop through the live ``utility_server``.

    Parameters
    ----------
    file
        The dataset (g2o, with poses).
    scoring, settings
        The server's settings as the simulation scores (``simulate``'s
        ``scoring_from_settings``) and as the server reads them, from the same ``params``.
    decisions, seed, budget, revisits
        As for :func:`~graph_opt.core.simulation.run_strategy`.
    params
        The server's parameters file, given to the server this function starts.
    start_server
        Start ``utility_server`` from the venv (ended by its PID at the end); ``False``: use
        one already running on this ROS domain, in the default namespace, started with the
        same parameters.
    timeout
        Most seconds to wait for any one answer, match or acknowledgement.
    log_dir
        Where the child processes' output goes (default: a temporary directory, removed
        unless the demo fails).

    Raises
    ------
    GraphOptError
        A bad dataset, a timeout (naming the topic), a child process that ended (naming it
        and its log), a message the server rejected.
    """
    if decisions < 0:
        raise GraphOptError(f'decisions must be >= 0, not {decisions}')
    if not (math.isfinite(timeout) and timeout > 0):
        raise GraphOptError(f'the timeout must be positive, not {timeout}')
    graph = read_g2o(file)
    if graph.poses is None:
        raise GraphOptError(f'{file}: the demo needs vertex poses')
    roadmap = Roadmap.of(graph)
    world = DemoWorld(file.resolve(), budget, revisits, scoring.model.loop_closure_min_id_gap)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    logs = log_dir if log_dir is not None else Path(tempfile.mkdtemp(prefix='graph_opt_demo_'))
    logs.mkdir(parents=True, exist_ok=True)
    children: list[ChildProcess] = []
    context = rclpy.Context()
    node: Any = None
    executor: Any = None
    failed = True
    try:
        if start_server:
            command = [str(server_executable())]
            if params is not None:
                command += ['--ros-args', '--params-file', str(params)]
            children.append(ChildProcess('utility_server', command, logs / 'utility_server.log'))
        slam_command = [sys.executable, '-m', 'graph_opt.ros.demo', *world.slam_arguments()]
        slam_command += ['--timeout', repr(timeout)]
        children.append(ChildProcess('the SLAM simulator', slam_command, logs / 'slam.log'))
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node(PLANNER_NODE_NAME, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        planner = DemoPlanner(node, executor, settings, children, timeout)
        planner.start()
        run = run_strategy(
            roadmap,
            Strategy.LAPLACIAN,
            scoring,
            decisions,
            seed,
            budget,
            revisits,
            compare_with_fim=True,
            decider=planner,
        )
        planner.finish()
        failed = False
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        pids = {'planner': os.getpid()}
        for child in reversed(children):
            pids['server' if child.name == 'utility_server' else 'slam'] = child.pid
            child.stop()
        if log_dir is None and not failed:
            shutil.rmtree(logs, ignore_errors=True)
    agreement = float(np.mean(run.agreement)) if run.agreement else None
    return DemoResult(
        SimulationReport({Strategy.LAPLACIAN: run}, agreement), planner.round_trips, pids
    )


if __name__ == '__main__':
    sys.exit(slam_main())
