"""The demo's SLAM simulator process and the topics the demo's three processes share.

The **SLAM simulator** (:func:`slam_main`, run as ``python -m graph_opt.ros.demo_slam``) is the
robot in the dataset world (:class:`~graph_opt.core.loop.roadmap.ActiveSlamSimulation`). It
publishes the graph it has built on ``pose_graph/vertices`` and ``pose_graph/edges`` with default
QoS (reliable, volatile, depth 10: a plain ``create_publisher(Float64MultiArray, topic, 10)``), and
drives each path it receives on :data:`DRIVE_TOPIC`, then publishes the new graph. The planner is
:mod:`graph_opt.ros.demo_planner`; the orchestration :mod:`graph_opt.ros.demo`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from graph_opt.core.base.errors import GraphOptError
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.lie import se2_from_matrix, se3_from_matrix
from graph_opt.core.graph.pose_graph import FloatArray, Group
from graph_opt.core.loop.backend import IncrementalBackend
from graph_opt.core.loop.map_error import absolute_trajectory_error, relative_pose_error
from graph_opt.core.loop.roadmap import ActiveSlamSimulation, Candidate, Roadmap
from graph_opt.ros import conversions
from graph_opt.ros.engine import INPUTS, OUTPUTS, InputKind, OutputKind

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
#: With a back end (``--noise-seed``): the map error of the SLAM simulator's estimate after each
#: graph it publishes, std_msgs/Float64MultiArray ``[graphs published, places, ATE, RPE]``
#: (metres; NaN for fewer than two places), latched.
MAP_ERROR_TOPIC = 'demo/map_error'
#: Default wait for any one answer, match or acknowledgement [s].
DEFAULT_TIMEOUT = 30.0


@dataclass(frozen=True)
class DemoWorld:
    """What the planner and the SLAM simulator need to build the same simulation.

    Attributes
    ----------
    file
        The dataset (g2o, with poses).
    budget, revisits, revisit_min_age
        As for :class:`~graph_opt.core.loop.roadmap.ActiveSlamSimulation`.
    noise_seed
        ``None``: the simulator publishes the true poses of the places visited. A seed: every
        measurement is drawn from its edge's information and the published poses are GTSAM's
        iSAM2 estimate (:class:`~graph_opt.core.loop.backend.IncrementalBackend`), as a SLAM back
        end publishes them.
    """

    file: Path
    budget: float | None
    revisits: int
    revisit_min_age: int
    noise_seed: int | None = None

    def slam_arguments(self) -> list[str]:
        """The command-line arguments of :func:`slam_main` for this world."""
        args = [str(self.file), '--revisits', str(self.revisits)]
        args += ['--revisit-min-age', str(self.revisit_min_age)]
        if self.budget is not None:
            args += ['--budget', repr(self.budget)]
        if self.noise_seed is not None:
            args += ['--noise-seed', str(self.noise_seed)]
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
    backend
        ``None``: publish the true poses. Else the back end whose estimate is published, and
        whose map error goes to :data:`MAP_ERROR_TOPIC`.
    """

    def __init__(
        self,
        node: Any,
        simulation: ActiveSlamSimulation,
        timeout: float,
        backend: IncrementalBackend | None = None,
    ) -> None:
        from nav_msgs.msg import Path as PathMessage
        from rclpy.qos import DurabilityPolicy, QoSProfile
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
        self.backend = backend
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.map_error = (
            None
            if backend is None
            else node.create_publisher(Float64MultiArray, MAP_ERROR_TOPIC, latched)
        )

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
        self.published += 1
        errors = ''
        if self.backend is not None:
            estimate = self.backend.update(
                self.simulation.visit_order, self.simulation.measurement_log
            )
            pose_rows = se2_from_matrix if graph.group is Group.SE2 else se3_from_matrix
            graph = replace(graph, poses=pose_rows(estimate))
            errors = self._publish_map_error(estimate)
        vertices, edges = conversions.graph_messages(self.types, graph)
        self.vertices.publish(vertices)
        self.edges.publish(edges)
        print(
            f'graph {self.published} published: {graph.node_count} vertices, '
            f'{graph.edge_count} edges, {self.simulation.distance:.3f} m driven{errors}',
            flush=True,
        )

    def _publish_map_error(self, estimate: FloatArray) -> str:
        """ATE and RPE of ``estimate`` against the truth on :data:`MAP_ERROR_TOPIC`."""
        from std_msgs.msg import Float64MultiArray

        assert self.backend is not None and self.map_error is not None
        ate = rpe = math.nan
        if estimate.shape[0] >= 2:
            truth = self.backend.truth()
            ate = absolute_trajectory_error(truth, estimate)
            rpe = relative_pose_error(truth, estimate)
        data = [float(self.published), float(estimate.shape[0]), ate, rpe]
        self.map_error.publish(Float64MultiArray(data=data))
        return f', estimate ATE {ate:.3f} m, RPE {rpe:.3f} m'


def slam_main(argv: Sequence[str] | None = None) -> int:
    """The SLAM simulator process: ``python -m graph_opt.ros.demo_slam FILE [options]``.

    Runs until SIGINT or SIGTERM; 0 then, 2 after a :class:`GraphOptError` (one line on
    stderr).
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from graph_opt.ros.spinning import stopped_quietly

    parser = argparse.ArgumentParser(
        prog='graph_opt.ros.demo_slam',
        description='The SLAM simulator of `python -m graph_opt demo`.',
    )
    parser.add_argument('file', type=Path)
    parser.add_argument('--budget', type=float, default=None)
    parser.add_argument('--revisits', type=int, default=4)
    parser.add_argument('--revisit-min-age', type=int, default=10)
    parser.add_argument('--timeout', type=float, default=DEFAULT_TIMEOUT)
    parser.add_argument('--noise-seed', type=int, default=None)
    args = parser.parse_args(argv)
    try:
        graph = read_g2o(args.file)
        simulation = ActiveSlamSimulation(
            Roadmap.of(graph), args.budget, args.revisits, args.revisit_min_age
        )
        backend = None if args.noise_seed is None else IncrementalBackend(graph, args.noise_seed)
    except GraphOptError as exc:
        print(f'graph_opt demo (SLAM simulator): error: {exc}', file=sys.stderr)
        return 2
    rclpy.init()
    node = rclpy.create_node(SLAM_NODE_NAME)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    slam = SlamSimulator(node, simulation, args.timeout, backend)
    print(f'ready: {args.file.name}, {simulation.roadmap.place_count} places', flush=True)

    def spin_once() -> None:
        executor.spin_once(timeout_sec=0.05)

    try:
        with stopped_quietly():
            while rclpy.ok():
                spin_once()
                while slam.commands:
                    slam.handle(slam.commands.popleft(), spin_once)
    except GraphOptError as exc:
        print(f'graph_opt demo (SLAM simulator): error: {exc}', file=sys.stderr, flush=True)
        return 2
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(slam_main())
