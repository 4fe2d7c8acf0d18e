"""The grid world's robot, nav2 and slam_toolbox in one node, on a simulated clock.

Run as ``python -m graph_opt.ros.grid_slam_sim MAP.yaml --start X Y [options]`` (node
``grid_slam_sim``). It is the clock of the run: each step advances the simulated time by
``--step`` seconds, and steps are run as the wall clock times ``--time-scale`` owes them (at
most :data:`MAX_CATCH_UP` between looks at the subscriptions: a loaded machine slows the
simulated clock instead of skipping decisions); the time goes out on ``/clock``
(rosgraph_msgs/Clock) for every other node to run with ``use_sim_time:=true``. The clock stays
at 0 until an explorer and a graph consumer are up (``--wait``). The explorer's and the
server's thinking time counts, times the scale, in the simulated time.

Takes (as nav2's bt_navigator): ``goal_pose`` (geometry_msgs/PoseStamped, map frame); a new goal
preempts the old. When the latest ``explore/path`` (nav_msgs/Path) ends within
:data:`PATH_GOAL_TOLERANCE` of the goal the robot follows that path, from its waypoint nearest
the robot (also when the path arrives after the goal: the two topics keep no common order);
otherwise it plans one over the map it has built with
:func:`graph_opt.core.grid.planning.plan_path`, as nav2's planner would. It drives the path at
``--speed`` in the map frame (its SLAM estimate, as nav2 localised by slam_toolbox does); a step
whose true position is not free in the true map slides along the wall (the step's move along
one axis of the true frame, when that one is free), and stops it (``blocked``) when no slide
moves it.

Publishes (stamped with the simulated time, frame ``map``):

* ``map`` nav_msgs/OccupancyGrid, reliable and transient local (as slam_toolbox), every
  ``--map-period`` simulated seconds when a keyframe was added
  (:meth:`~graph_opt.core.loop.grid_slam.GridSlam.grid_values`);
* ``pose`` geometry_msgs/PoseWithCovarianceStamped, the SLAM estimate, every step;
* ``pose_graph/vertices`` and ``pose_graph/edges`` (std_msgs/Float64MultiArray, the tables of
  :func:`graph_opt.ros.conversions.graph_messages`) at every keyframe;
* :data:`STATUS_TOPIC` std_msgs/String, JSON (transient local): the run so far (see
  :meth:`GridSlamSim.status`); the same JSON goes to ``--result`` (written atomically) at every
  status and at exit, with the explorer's last ``explore/status``; at exit the final map's
  values go beside it (``<result>.grid.npy``).
"""

from __future__ import annotations

import argparse
import array
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from graph_opt.core.base.errors import GraphOptError
from graph_opt.core.grid.planning import GridGeometry, plan_path
from graph_opt.core.grid.world import (
    FREE,
    GridMap,
    coverage,
    load_map,
    moved_values,
    reachable_free,
)
from graph_opt.core.loop.grid_slam import GridSlam, SlamSettings
from graph_opt.ros import conversions

NODE_NAME = 'grid_slam_sim'
STATUS_TOPIC = 'grid_slam_sim/status'
EXPLORER_STATUS_TOPIC = 'explore/status'
#: A path on ``explore/path`` is the goal's when it ends this close to it [m].
PATH_GOAL_TOLERANCE = 0.3
#: A waypoint counts as reached this close [m].
WAYPOINT_TOLERANCE = 0.05
#: Simulated seconds between statuses.
STATUS_PERIOD = 2.0
#: A slide along a wall shorter than this [m] counts as blocked.
MIN_SLIDE = 1e-3
#: Most simulation steps run between two looks at the subscriptions.
MAX_CATCH_UP = 5


class GridSlamSim:
    """The simulated robot, its navigation and its SLAM, one step at a time (rclpy plumbing in
    :meth:`attach`, nothing numerical).

    Parameters
    ----------
    world
        The true map.
    start
        ``(x, y, theta)`` true start pose.
    slam
        The SLAM simulator started there.
    speed
        Driving speed [m/s].
    robot_radius
        For the planner when the robot plans its own path, and for the reachable area.
    """

    def __init__(
        self, world: GridMap, start: np.ndarray, slam: GridSlam, speed: float, robot_radius: float
    ) -> None:
        self.world = world
        self.slam = slam
        self.speed = speed
        self.robot_radius = robot_radius
        self.true_pose = np.asarray(start, dtype=np.float64)[:3].copy()
        self.reachable = reachable_free(world, self.true_pose, robot_radius)
        self.geometry = GridGeometry(
            resolution=world.resolution,
            origin_x=world.origin[0],
            origin_y=world.origin[1],
            shape=world.shape,
        )
        self.time = 0.0
        self.distance = 0.0
        self.state = 'idle'
        self.goals = 0
        self.path: np.ndarray | None = None
        self.goal: np.ndarray | None = None
        self.waypoint = 0
        self._on_explorer_path = False
        self.explorer_path: np.ndarray | None = None
        self.explorer_status: dict[str, Any] | None = None
        self.history: list[dict[str, float]] = []
        self.route: list[tuple[float, float]] = [(float(start[0]), float(start[1]))]
        self.last_error = ''
        self._values = slam.grid_values()

    def values(self) -> np.ndarray:
        """The built map's OccupancyGrid values (updated by :meth:`refresh_map`)."""
        return self._values

    def refresh_map(self) -> None:
        """Rebuild the map at the current estimate and record explored area and coverage."""
        self._values = self.slam.grid_values()
        free_area = float(np.count_nonzero(self._values == FREE)) * self.world.resolution**2
        self.history.append(
            {
                'time': self.time,
                'distance': self.distance,
                'free_area': free_area,
                'coverage': self.coverage(),
            }
        )

    def coverage(self, aligned: bool = True) -> float:
        """Share of the reachable true free cells that the map knows: the map moved onto the
        true frame by the ATE's alignment (:meth:`GridSlam.map_alignment`), or, with
        ``aligned=False``, as drawn in its own frame."""
        if not aligned:
            return coverage(self._values, self.reachable)
        rotation, translation = self.slam.map_alignment()
        world = self.world
        moved = moved_values(self._values, world.resolution, world.origin, rotation, translation)
        return coverage(moved, self.reachable)

    def estimate(self) -> np.ndarray:
        """The SLAM estimate of the robot's pose ``(x, y, theta)``."""
        return self.slam.estimated_pose(self.true_pose)

    def set_goal(self, goal: np.ndarray) -> None:
        """Drive to ``goal`` ``(x, y)``: along the explorer's path if it ends there, else plan."""
        self.goals += 1
        self.goal = np.asarray(goal, dtype=np.float64).reshape(2)
        if self._ends_at_goal(self.explorer_path):
            assert self.explorer_path is not None
            self._follow(self.explorer_path, explorer=True)
            return
        try:
            here = self.estimate()[:2]
            points = plan_path(self._values, self.geometry, here, goal, self.robot_radius)
        except GraphOptError as exc:
            self.state, self.path, self.last_error = 'failed', None, str(exc)
            self._on_explorer_path = False
            return
        self._follow(points, explorer=False)

    def take_path(self, points: np.ndarray) -> None:
        """The explorer's latest ``explore/path``. It and ``goal_pose`` come on two topics, in
        either order: a path that ends at the goal being driven replaces the robot's own plan
        for it (or its failure to plan), as when it came first."""
        self.explorer_path = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if (
            self.goal is not None
            and not self._on_explorer_path
            and self.state in ('driving', 'failed')
            and self._ends_at_goal(self.explorer_path)
        ):
            self._follow(self.explorer_path, explorer=True)

    def _ends_at_goal(self, path: np.ndarray | None) -> bool:
        return (
            path is not None
            and self.goal is not None
            and bool(path.shape[0])
            and float(np.hypot(*(path[-1] - self.goal))) <= PATH_GOAL_TOLERANCE
        )

    def _follow(self, points: np.ndarray, explorer: bool) -> None:
        here = self.estimate()[:2]
        nearest = int(np.argmin(np.hypot(*(points - here).T)))
        self.path, self.waypoint = np.asarray(points, dtype=np.float64), nearest
        self.state, self._on_explorer_path = 'driving', explorer

    def step(self, dt: float) -> bool:
        """Advance the simulation by ``dt`` seconds; whether a keyframe was added."""
        self.time += dt
        if self.state != 'driving' or self.path is None:
            return False
        budget = self.speed * dt
        estimate = self.estimate()
        position, heading = estimate[:2].copy(), float(estimate[2])
        while budget > 0 and self.waypoint < self.path.shape[0]:
            offset = self.path[self.waypoint] - position
            gap = float(np.hypot(*offset))
            if gap <= WAYPOINT_TOLERANCE:
                self.waypoint += 1
                continue
            move = min(budget, gap)
            heading = math.atan2(offset[1], offset[0])
            position = position + offset / gap * move
            budget -= move
        target = self.slam.true_pose_of(np.array([position[0], position[1], heading]))
        if not bool(self.world.is_free(target[:2])):
            slid = self._slide(target)
            if slid is None:
                self.state, self.path = 'blocked', None
                self.last_error = f'({target[0]:.2f}, {target[1]:.2f}) is not free in the true map'
                return False
            target = slid
        self.distance += float(np.hypot(*(target[:2] - self.true_pose[:2])))
        self.true_pose = target
        self.route.append((float(target[0]), float(target[1])))
        if self.waypoint >= self.path.shape[0]:
            self.state, self.path = 'arrived', None
        return self.slam.move(self.true_pose)

    def _slide(self, target: np.ndarray) -> np.ndarray | None:
        """The move along one axis of the true frame towards ``target`` that stays in free
        space (a controller keeping off a wall its lidar sees, as nav2's local costmap does),
        the longer if both do; ``None`` if neither moves the robot by :data:`MIN_SLIDE`."""
        here = self.true_pose
        slides = []
        for axis in (0, 1):
            moved = here.copy()
            moved[axis], moved[2] = target[axis], target[2]
            length = abs(float(target[axis] - here[axis]))
            if length >= MIN_SLIDE and bool(self.world.is_free(moved[:2])):
                slides.append((length, axis, moved))
        return max(slides, key=lambda slide: slide[0])[2] if slides else None

    def status(self) -> dict[str, Any]:
        """The run so far: state, time [s], distance [m], goals, keyframes, loop closures,
        coverage of the reachable free area (the map aligned to the true frame as the ATE
        aligns the keyframes, and as drawn in the map frame), ATE and RPE [m], the
        explored-area history, the true route and the explorer's last status."""
        ate, rpe = self.slam.map_error()
        return {
            'state': self.state,
            'time': self.time,
            'distance': self.distance,
            'goals': self.goals,
            'keyframes': self.slam.keyframe_count,
            'loop_closures': len(self.slam.loop_closures),
            'coverage': self.coverage(),
            'coverage_map_frame': self.coverage(aligned=False),
            'reachable_area': float(self.reachable.sum()) * self.world.resolution**2,
            'ate_rmse': ate,
            'rpe_rmse': rpe,
            'last_error': self.last_error,
            'start': [float(v) for v in self.route[0]],
            'history': self.history,
            'route': self.route,
            'explorer': self.explorer_status,
        }


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def write_result(path: Path, status: dict[str, Any]) -> None:
    """``status`` as JSON to ``path``, atomically (a reader never sees half a file)."""
    partial = path.with_name(path.name + '.partial')
    partial.write_text(json.dumps(_json_safe(status)))
    os.replace(partial, path)


def _stamp(seconds: float) -> tuple[int, int]:
    sec = int(math.floor(seconds))
    return sec, int(round((seconds - sec) * 1e9)) % 1_000_000_000


class _Node:
    """The rclpy side: publishers, subscriptions and messages of a :class:`GridSlamSim`."""

    def __init__(self, node: Any, sim: GridSlamSim) -> None:
        from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
        from nav_msgs.msg import OccupancyGrid
        from nav_msgs.msg import Path as PathMessage
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64MultiArray, String

        self.node, self.sim = node, sim
        latched = QoSProfile(
            depth=1,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
            reliability=ReliabilityPolicy.RELIABLE,
        )
        self.types = conversions.ros_output_types()
        self.clock = node.create_publisher(Clock, '/clock', 10)
        self.map = node.create_publisher(OccupancyGrid, 'map', latched)
        self.pose = node.create_publisher(PoseWithCovarianceStamped, 'pose', 10)
        self.vertices = node.create_publisher(Float64MultiArray, 'pose_graph/vertices', 10)
        self.edges = node.create_publisher(Float64MultiArray, 'pose_graph/edges', 10)
        self.status = node.create_publisher(String, STATUS_TOPIC, latched)
        node.create_subscription(PoseStamped, 'goal_pose', self._on_goal, 10)
        node.create_subscription(PathMessage, 'explore/path', self._on_path, latched)
        node.create_subscription(String, EXPLORER_STATUS_TOPIC, self._on_explorer, latched)
        self._messages = (Clock, OccupancyGrid, PoseWithCovarianceStamped, String)

    def _on_goal(self, msg: Any) -> None:
        self.sim.set_goal(np.array([msg.pose.position.x, msg.pose.position.y]))

    def _on_path(self, msg: Any) -> None:
        points = [(p.pose.position.x, p.pose.position.y) for p in msg.poses]
        self.sim.take_path(np.array(points, dtype=np.float64).reshape(-1, 2))

    def _on_explorer(self, msg: Any) -> None:
        try:
            self.sim.explorer_status = json.loads(msg.data)
        except json.JSONDecodeError:
            self.sim.explorer_status = {'raw': msg.data}

    def publish_clock(self) -> None:
        clock = self._messages[0]()
        clock.clock.sec, clock.clock.nanosec = _stamp(self.sim.time)
        self.clock.publish(clock)

    def publish_pose(self) -> None:
        msg = self._messages[2]()
        msg.header.frame_id = 'map'
        msg.header.stamp.sec, msg.header.stamp.nanosec = _stamp(self.sim.time)
        x, y, theta = (float(v) for v in self.sim.estimate())
        msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
        msg.pose.pose.orientation.z = math.sin(theta / 2.0)
        msg.pose.pose.orientation.w = math.cos(theta / 2.0)
        self.pose.publish(msg)

    def publish_graph(self) -> None:
        vertices, edges = conversions.graph_messages(self.types, self.sim.slam.pose_graph())
        self.vertices.publish(vertices)
        self.edges.publish(edges)

    def publish_map(self) -> None:
        sim = self.sim
        msg = self._messages[1]()
        msg.header.frame_id = 'map'
        msg.header.stamp.sec, msg.header.stamp.nanosec = _stamp(sim.time)
        msg.info.map_load_time = msg.header.stamp
        msg.info.resolution = float(sim.world.resolution)
        msg.info.height, msg.info.width = sim.world.shape
        msg.info.origin.position.x, msg.info.origin.position.y = sim.world.origin
        msg.info.origin.orientation.w = 1.0
        msg.data = array.array('b', sim.values().reshape(-1).tobytes())
        self.map.publish(msg)

    def publish_status(self, result: Path | None) -> None:
        status = self.sim.status()
        self.status.publish(
            self._messages[3](
                data=json.dumps(
                    _json_safe({k: v for k, v in status.items() if k not in ('history', 'route')})
                )
            )
        )
        if result is not None:
            write_result(result, status)


def _peers_ready(ros: _Node) -> bool:
    """An explorer (a publisher of ``goal_pose``, a subscriber of ``map``) is up, and a graph
    consumer is matched to both graph publishers.

    The graph consumer is counted by the publishers' matched subscriptions, not by the ROS
    graph: the graph can list a subscriber before its DDS reader is matched, and the graph
    published in that gap (volatile) is lost. The server then has no graph until the robot
    moves, and the robot waits for the server's first answer.
    """
    node = ros.node
    return bool(
        node.count_publishers('goal_pose') > 0
        and node.count_subscribers('map') > 0
        and ros.vertices.get_subscription_count() > 0
        and ros.edges.get_subscription_count() > 0
    )


def _wait_for_peers(ros: _Node, executor: Any, timeout: float) -> None:
    """Hold the clock at 0 until :func:`_peers_ready`, or for ``timeout`` wall seconds, so the
    processes' start-up is not simulated time."""
    import rclpy

    deadline = time.monotonic() + timeout
    while rclpy.ok() and time.monotonic() < deadline:
        if _peers_ready(ros):
            return
        executor.spin_once(timeout_sec=0.1)
    print(f'no explorer and graph consumer within {timeout:g} s: the clock starts', flush=True)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='graph_opt.ros.grid_slam_sim',
        description='The grid world: robot, navigation and SLAM on a simulated clock.',
    )
    parser.add_argument('map', type=Path, help='map_server YAML')
    parser.add_argument('--start', type=float, nargs=3, metavar=('X', 'Y', 'YAW'), required=True)
    parser.add_argument('--seed', type=int, default=0, help='odometry and loop noise seed')
    parser.add_argument('--no-noise', action='store_true', help='exact measurements')
    parser.add_argument('--speed', type=float, default=0.5, help='m/s (default 0.5)')
    parser.add_argument('--step', type=float, default=0.1, help='simulated s per step')
    parser.add_argument(
        '--time-scale',
        type=float,
        default=10.0,
        help='simulated seconds per wall second (default 10)',
    )
    parser.add_argument('--map-period', type=float, default=1.0, help='simulated s')
    parser.add_argument('--robot-radius', type=float, default=0.2, help='m (default 0.2)')
    parser.add_argument('--max-range', type=float, default=8.0, help='lidar range, m')
    parser.add_argument(
        '--odometry-sigma',
        type=float,
        nargs=2,
        metavar=('XY', 'THETA'),
        default=None,
        help='odometry noise per keyframe [m, rad] (default: SlamSettings)',
    )
    parser.add_argument('--result', type=Path, default=None, help='JSON status file')
    parser.add_argument(
        '--wait',
        type=float,
        default=60.0,
        help='most wall seconds to hold the clock at 0 for the explorer and server (default 60)',
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """The simulator process; 0 after SIGINT or SIGTERM, 2 after a :class:`GraphOptError`."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from graph_opt.ros.spinning import stopped_quietly

    args = _parser().parse_args(argv)
    try:
        for name in ('speed', 'step', 'time_scale', 'map_period', 'robot_radius'):
            value = getattr(args, name)
            if not (math.isfinite(value) and value > 0):
                raise GraphOptError(f'--{name.replace("_", "-")} must be positive, not {value}')
        world = load_map(args.map)
        start = np.array(args.start, dtype=np.float64)
        settings = SlamSettings(max_range=args.max_range, noise=not args.no_noise)
        if args.odometry_sigma is not None:
            settings = replace(settings, odometry_sigma=tuple(args.odometry_sigma))
        slam = GridSlam(world, start, settings, args.seed)
        sim = GridSlamSim(world, start, slam, args.speed, args.robot_radius)
    except GraphOptError as exc:
        print(f'grid_slam_sim: error: {exc}', file=sys.stderr)
        return 2
    rclpy.init()
    node = rclpy.create_node(NODE_NAME)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    ros = _Node(node, sim)
    print(f'ready: {args.map}, start {start[0]:.2f} {start[1]:.2f}', flush=True)
    next_map = next_status = 0.0
    changed = True
    try:
        with stopped_quietly():
            ros.publish_graph()
            sim.refresh_map()
            ros.publish_map()
            ros.publish_clock()
            _wait_for_peers(ros, executor, args.wait)
            ros.publish_graph()  # again: a volatile subscriber that came up late missed the first
            began, steps = time.monotonic(), 0
            while rclpy.ok():
                # Steps owed at this wall time; a loaded machine slows the clock rather than
                # bursting (at most MAX_CATCH_UP steps between looks at the subscriptions).
                owed = int((time.monotonic() - began) * args.time_scale / args.step) - steps
                if owed <= 0:
                    wait = (steps + 1) * args.step / args.time_scale - (time.monotonic() - began)
                    executor.spin_once(timeout_sec=max(0.0, wait))
                    continue
                if owed > MAX_CATCH_UP:
                    began += (owed - MAX_CATCH_UP) * args.step / args.time_scale
                    owed = MAX_CATCH_UP
                for _ in range(owed):
                    steps += 1
                    if sim.step(args.step):
                        ros.publish_graph()
                        changed = True
                ros.publish_clock()
                ros.publish_pose()
                if sim.time >= next_map and changed:
                    sim.refresh_map()
                    ros.publish_map()
                    next_map, changed = sim.time + args.map_period, False
                if sim.time >= next_status:
                    ros.publish_status(args.result)
                    next_status = sim.time + STATUS_PERIOD
                executor.spin_once(timeout_sec=0.0)
    finally:
        if args.result is not None:
            sim.refresh_map()
            write_result(args.result, sim.status())
            np.save(args.result.with_suffix('.grid.npy'), sim.values())
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
