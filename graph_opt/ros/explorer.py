"""``explorer``: frontier exploration for a ROS 2 stack (slam_toolbox + nav2), goals by graph_opt.

A drop-in for explore_lite (m-explore-ros2) that asks ``utility_server`` how each frontier's path
would make the pose graph more certain. On ``map`` (nav_msgs/OccupancyGrid, transient local, as
slam_toolbox publishes it) it finds the frontiers and plans a path to each over free space inflated
by the robot radius (:func:`graph_opt.core.loop.frontier_goals.plan_candidates`), sends the paths
as one batch on ``candidate_paths``, takes the answer with the batch's stamp
(``candidate_utilities`` and ``candidate_utilities/status``, see docs/utility_server.md), picks the
goal by the rule (:mod:`graph_opt.core.loop.goal_rule`) and publishes it on ``goal_pose`` (what
nav2's bt_navigator takes) with the chosen path on ``explore/path``. A goal it makes no progress to
for ``progress_timeout`` is blacklisted (and tried again, ``blacklist_retries``, when nothing else
is left); ``explore/resume`` (Bool) pauses and resumes; without an answer within ``server_timeout``
it decides by the baseline rule and says so; with no reachable frontier left it stops and says so
on ``explore/status`` and ``/diagnostics``. See docs/explorer.md.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from action_msgs.msg import GoalStatus, GoalStatusArray
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid, Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import Bool, Float64MultiArray, String
from visualization_msgs.msg import MarkerArray

from graph_opt.core.base.errors import GraphOptError
from graph_opt.core.grid.planning import GridError
from graph_opt.core.loop.frontier_goals import (
    Blacklist,
    CandidatePlan,
    ProgressMonitor,
    goal_on_frontier,
    plan_candidates,
)
from graph_opt.core.loop.goal_rule import GoalRule, choose_goal
from graph_opt.ros import conversions, startup
from graph_opt.ros.conversions.grids import (
    OccupancyGridData,
    frontier_markers,
    goal_path_message,
    grid_from_occupancy,
    latest_marker_vertex,
    latest_vertex_pose,
    pose_from_pose_message,
)
from graph_opt.ros.explorer_parameters import (
    EXPLORER_PARAMETER_NAMES,
    EXPLORER_PARAMETERS,
    NODE_NAME,
    ExplorerSettings,
    PoseSource,
    explorer_settings,
    usage,
)
from graph_opt.ros.graph_inputs import qos
from graph_opt.ros.spinning import spin_until_shutdown
from graph_opt.ros.utility_server import descriptor

#: [s] of the node clock (simulated under use_sim_time) between checks of progress and plans.
TICK = 0.1
#: [s] of wall time between checks of the server's answer time (scoring takes wall time).
SERVER_CHECK = 0.05
#: [s] a nav2 goal accepted up to this long before ours was sent is still taken to be ours.
NAVIGATION_CLOCK_SLACK = 0.5


def _qos(depth: int, latched: bool = False) -> QoSProfile:
    return qos(DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE, depth)


@dataclass
class _Pending:
    """A batch sent to the server and not answered yet."""

    sec: int
    nanosec: int
    sent_wall: float
    plan: CandidatePlan

    @property
    def stamp(self) -> float:
        return self.sec + 1e-9 * self.nanosec


class Explorer(Node):
    """The explorer node (module docstring). Raises ``ValueError`` on invalid parameters."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for spec in EXPLORER_PARAMETERS:
            self.declare_parameter(spec.name, spec.default, descriptor(spec))
        self._settings: ExplorerSettings = explorer_settings(self._values())
        self.add_on_set_parameters_callback(self._on_set_parameters)
        unknown = startup.unknown_parameters(
            getattr(self, '_parameter_overrides', {}), EXPLORER_PARAMETER_NAMES
        )
        if unknown:
            self.get_logger().warning(f'unknown parameters ignored: {", ".join(unknown)}')
        self._types = conversions.ros_output_types()
        self._grid: OccupancyGridData | None = None
        self._map_changed = False
        self._pose: tuple[float, float, float] | None = None
        self._graph_pose: tuple[float, float, float] | None = None
        self._state = 'waiting'
        self._reason = 'waiting for map and pose'
        self._pending: _Pending | None = None
        self._probe: tuple[int, int] | None = None
        self._server = 'unknown'
        self._started_wall = time.monotonic()
        self._server_matched = False  # a reader on candidate_paths was matched once
        s = self._settings
        self._monitor = ProgressMonitor(
            s.progress_timeout, s.progress_min_distance, s.goal_tolerance
        )
        self._blacklist = Blacklist(s.blacklist_retries, s.plan.blacklist_radius)
        self._maps = 0  # maps received: the version a goal is blacklisted on
        self._last_plan = -math.inf
        self._replan_now = True
        self._last_stamp = (0, 0)
        self._counts = {'decisions': 0, 'goals': 0, 'fallbacks': 0, 'batches': 0}
        self._last = {'decided_by': '', 'frontiers': 0, 'candidates': 0, 'fallback_reason': ''}
        self._warned: dict[str, float] = {}

        self.create_subscription(OccupancyGrid, 'map', self._on_map, _qos(1, latched=True))
        self.create_subscription(PoseWithCovarianceStamped, 'pose', self._on_pose, 10)
        self.create_subscription(Float64MultiArray, 'pose_graph/vertices', self._on_vertices, 1)
        self.create_subscription(
            MarkerArray, 'slam_toolbox/graph_visualization', self._on_graph_markers, 1
        )
        self.create_subscription(
            Float64MultiArray, 'candidate_utilities', self._on_utilities, _qos(10)
        )
        self.create_subscription(
            DiagnosticArray, 'candidate_utilities/status', self._on_replies, _qos(100)
        )
        self.create_subscription(Bool, 'explore/resume', self._on_resume, 10)
        self._goal_sent = -math.inf
        if s.navigation_status_topic:
            startup.check_topic_name('navigation_status_topic', s.navigation_status_topic)
            self.create_subscription(
                GoalStatusArray, s.navigation_status_topic, self._on_navigation_status, _qos(10)
            )
        self._candidates_pub = self.create_publisher(MarkerArray, 'candidate_paths', _qos(10))
        self._goal_pub = self.create_publisher(PoseStamped, 'goal_pose', _qos(1, latched=True))
        self._path_pub = self.create_publisher(Path, 'explore/path', _qos(1, latched=True))
        self._markers_pub = self.create_publisher(
            MarkerArray, 'explore/frontiers', _qos(1, latched=True)
        )
        self._status_pub = self.create_publisher(String, 'explore/status', _qos(1, latched=True))
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._status_said = ('', '')
        self._publish_status()  # waiting for map and pose
        self.create_timer(TICK, self._tick)  # node clock: /clock under use_sim_time
        steady = Clock(clock_type=ClockType.STEADY_TIME)  # works before /clock does
        self.create_timer(SERVER_CHECK, self._check_server, clock=steady)
        self.create_timer(s.diagnostics_period, self._publish_diagnostics, clock=steady)
        self.get_logger().info(
            f'ready: rule {self._settings.rule.value}, pose from '
            f'{self._settings.pose_source.value}, map frame {self._settings.map_frame!r}'
        )

    # ------------------------------------------------------------------ parameters

    def _values(self) -> dict[str, Any]:
        return {name: self.get_parameter(name).value for name in EXPLORER_PARAMETER_NAMES}

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        values = self._values()
        values.update({p.name: p.value for p in parameters if p.name in values})
        try:
            settings = explorer_settings(values)
        except (ValueError, GraphOptError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._settings = settings
        self._monitor.timeout = settings.progress_timeout
        self._monitor.min_progress = settings.progress_min_distance
        self._monitor.tolerance = settings.goal_tolerance
        self._blacklist.retries = settings.blacklist_retries
        self._blacklist.radius = settings.plan.blacklist_radius
        self._replan_now = True
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ inputs

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _warn(self, key: str, text: str, period: float = 5.0) -> None:
        now = time.monotonic()
        if now - self._warned.get(key, -math.inf) >= period:
            self._warned[key] = now
            self.get_logger().warning(text)

    def _on_map(self, msg: Any) -> None:
        try:
            self._grid = grid_from_occupancy(msg, 'map', self._settings.map_frame)
            self._map_changed, self._maps = True, self._maps + 1
        except GraphOptError as exc:
            self._warn('map', f'rejected: {exc}')

    def _on_pose(self, msg: Any) -> None:
        try:
            self._pose = pose_from_pose_message(msg, 'pose', self._settings.map_frame)
        except GraphOptError as exc:
            self._warn('pose', f'rejected: {exc}')

    def _on_vertices(self, msg: Any) -> None:
        rows = conversions.vertices_from_multiarray
        self._take_graph_pose('vertices', lambda: latest_vertex_pose(rows(msg)))

    def _on_graph_markers(self, msg: Any) -> None:
        frame = self._settings.map_frame
        self._take_graph_pose('markers', lambda: latest_marker_vertex(msg, map_frame=frame))

    def _take_graph_pose(self, key: str, read: Any) -> None:
        try:
            latest = read()
        except GraphOptError as exc:
            self._warn(key, f'rejected: {exc}')
            return
        if latest is not None:
            self._graph_pose = latest[1:]

    def _on_navigation_status(self, msg: Any) -> None:
        """nav2's NavigateToPose goals: ABORTED blacklists the goal, SUCCEEDED replans, as
        explore_lite's result callback (the newest goal accepted since ours was sent only)."""
        goal = self._monitor.goal
        if goal is None or self._state != 'exploring' or not msg.status_list:
            return
        newest = max(
            msg.status_list,
            key=lambda s: (s.goal_info.stamp.sec, s.goal_info.stamp.nanosec),
        )
        accepted = newest.goal_info.stamp.sec + 1e-9 * newest.goal_info.stamp.nanosec
        if accepted < self._goal_sent - NAVIGATION_CLOCK_SLACK:
            return
        if newest.status == GoalStatus.STATUS_ABORTED:
            self._blacklist_goal(goal, 'nav2 aborted the goal')
            self._replan_now = True
        elif newest.status == GoalStatus.STATUS_SUCCEEDED:
            self._monitor.clear()
            self._replan_now = True

    def _robot(self) -> tuple[float, float, float] | None:
        if self._settings.pose_source is PoseSource.POSE:
            return self._pose
        return self._graph_pose

    def _on_resume(self, msg: Any) -> None:
        if bool(msg.data):
            if self._state in ('paused', 'done'):
                self.get_logger().info('exploration resumed')
                self._state, self._reason = 'exploring', 'resumed'
                self._replan_now = True
                self._monitor.pause(self._now())
                self._publish_status()
            return
        if self._state == 'paused':
            return
        self.get_logger().info('exploration paused (explore/resume false)')
        self._state, self._reason = 'paused', 'paused on explore/resume'
        self._pending = None
        robot = self._robot()
        if self._settings.stop_on_pause and robot is not None:
            self._send_goal(np.array([[robot[0], robot[1]]]), robot[2])
        self._monitor.clear()
        self._publish_status()

    # ------------------------------------------------------------------ the loop

    def _tick(self) -> None:
        if self._state in ('paused', 'done') or self._pending is not None:
            return
        robot = self._robot()
        if self._grid is None or robot is None:
            missing = [n for n, v in (('map', self._grid), ('pose', robot)) if v is None]
            self._set_state('waiting', 'waiting for ' + ' and '.join(missing))
            return
        if self._state == 'waiting' and not self._awaiting_discovery():
            self._set_state('exploring', 'map and pose received')
        now = self._now()
        status = self._monitor.update(robot[:2], now)
        goal = self._monitor.goal
        reason = ''
        if status == ProgressMonitor.STALLED and goal is not None:
            self._blacklist_goal(goal, f'no progress for {self._settings.progress_timeout:g} s')
            reason = 'no progress'
        elif status == ProgressMonitor.REACHED:
            self._monitor.clear()
            reason = 'goal reached'
        elif goal is None or self._replan_now:
            reason = 'no goal' if goal is None else 'asked'
        elif self._map_changed and not goal_on_frontier(
            self._grid.data,
            self._grid.geometry,
            goal,
            self._settings.plan.goal_radius + self._grid.geometry.resolution,
            self._settings.plan.occupied_threshold,
        ):
            reason = 'the goal left the frontier'
        elif now - self._last_plan >= 1.0 / self._settings.planner_frequency:
            reason = 'periodic'
        self._map_changed = False
        if reason:
            self._plan(now, robot)

    def _blacklist_goal(self, goal: Sequence[float], why: str) -> None:
        self._blacklist.add(goal, self._maps)
        self._monitor.clear()
        self.get_logger().warning(
            f'goal ({goal[0]:.2f}, {goal[1]:.2f}) blacklisted: {why} '
            f'({self._blacklist.given_up} blacklisted)'
        )

    def _plan(self, now: float, robot: tuple[float, float, float]) -> None:
        assert self._grid is not None
        settings = self._settings
        if self._awaiting_discovery():
            return
        self._replan_now = False
        self._last_plan = now
        try:
            plan = plan_candidates(
                self._grid.data,
                self._grid.geometry,
                robot[:2],
                settings.plan,
                self._blacklist.points,
                settings.weights,
            )
        except GridError as exc:
            self._warn('plan', f'cannot plan: {exc}')
            return
        for goal in plan.at_robot:
            self._blacklist_goal(goal, 'reached, and still on the frontier')
        self._last['frontiers'] = len(plan.frontiers)
        self._last['candidates'] = len(plan.candidates)
        self._publish_frontiers(plan)
        if not plan.candidates:
            retried = self._blacklist.release([f.goal for f in plan.blacklisted], self._maps)
            if retried:
                self.get_logger().info(f'{retried} blacklisted goals tried again: the map changed')
            if plan.at_robot or retried:
                self._replan_now = True
                return
            unreachable = sum(1 for f in plan.frontiers if not f.reachable)
            self._finish(
                f'no reachable frontier left ({len(plan.frontiers)} frontiers: {unreachable} '
                f'unreachable, {len(plan.blacklisted)} blacklisted; {self._blacklist.given_up} '
                'goals blacklisted in all)'
            )
            return
        if settings.rule is GoalRule.BASELINE:
            self._decide(plan, None)
            return
        if self._candidates_pub.get_subscription_count() == 0:  # a batch would be lost
            self._server = 'unknown'  # none matched now (not 'answering': it has gone)
            self._decide(plan, None, 'no subscriber on candidate_paths')
            return
        self._server_matched = True
        sec, nanosec = self._batch_stamp()
        paths = [c.path for c in plan.candidates]
        self._candidates_pub.publish(
            conversions.candidates_message(
                self._types, paths, list(range(len(paths))), settings.map_frame, (sec, nanosec)
            )
        )
        self._counts['batches'] += 1
        if self._server == 'silent':
            self._probe = (sec, nanosec)
            self._decide(plan, None, f'no answer within {settings.server_timeout:g} s')
        else:
            self._pending = _Pending(sec, nanosec, time.monotonic(), plan)

    def _awaiting_discovery(self) -> bool:
        """Until a reader on ``candidate_paths`` is first matched, at most ``server_timeout``
        wall seconds from start, the graph_opt rule waits for DDS discovery rather than send a
        batch nobody receives."""
        if (
            self._settings.rule is not GoalRule.GRAPH_OPT
            or self._server_matched
            or self._candidates_pub.get_subscription_count() > 0
            or time.monotonic() - self._started_wall >= self._settings.server_timeout
        ):
            return False
        self._set_state('waiting', 'waiting for a subscriber on candidate_paths (utility_server)')
        return True

    def _batch_stamp(self) -> tuple[int, int]:
        ns = self.get_clock().now().nanoseconds
        last = self._last_stamp[0] * 1_000_000_000 + self._last_stamp[1]
        ns = max(ns, last + 1)
        self._last_stamp = (ns // 1_000_000_000, ns % 1_000_000_000)
        return self._last_stamp

    def _check_server(self) -> None:
        clockless = self._state == 'waiting' and self.get_clock().now().nanoseconds == 0
        if clockless and time.monotonic() - self._started_wall >= 1.0:  # DDS brings /clock
            self._set_state('waiting', 'waiting for /clock (use_sim_time; the node clock is at 0)')
            self._warn('clock', f'{self._reason}: nothing is planned until /clock runs', 30.0)
        pending = self._pending
        if pending is None:
            return
        if time.monotonic() - pending.sent_wall >= self._settings.server_timeout:
            self._pending = None
            self._server = 'silent'
            self._probe = (pending.sec, pending.nanosec)
            self._decide(
                pending.plan, None, f'no answer within {self._settings.server_timeout:g} s'
            )

    def _on_utilities(self, msg: Any) -> None:
        try:
            table = conversions.utilities_from_multiarray(msg)
        except GraphOptError as exc:
            self._warn('utilities', f'rejected: {exc}')
            return
        pending = self._pending
        if self._probe is not None and table.stamp == self._probe[0] + 1e-9 * self._probe[1]:
            self._server, self._probe = 'answering', None
            self.get_logger().info('utility_server answers again: graph_opt rule in use')
        if pending is None or table.stamp != pending.stamp:
            return
        self._pending = None
        self._server = 'answering'
        criterion = self._settings.utility_criterion
        if criterion is not None and criterion not in table.criteria:
            self._decide(pending.plan, None, f'the answer has no {criterion.value} column')
            return
        column = 0 if criterion is None else table.criteria.index(criterion)
        utilities = np.full(len(pending.plan.candidates), np.nan)
        inside = (table.ids >= 0) & (table.ids < len(utilities))
        utilities[table.ids[inside]] = table.utilities[inside, column]
        self._decide(pending.plan, utilities)

    def _on_replies(self, msg: Any) -> None:
        pending = self._pending
        if pending is None:
            return
        stamp = msg.header.stamp
        if (int(stamp.sec), int(stamp.nanosec)) != (pending.sec, pending.nanosec):
            return
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if values.get('final') == 'true' and values.get('code') != 'answered':
                self._pending = None
                self._server = 'answering'
                why = f'the batch was refused: {values.get("code")}: {status.message}'
                self._decide(pending.plan, None, why)
                return

    def _decide(self, plan: CandidatePlan, utilities: Any, why: str = '') -> None:
        if self._state in ('paused', 'done'):
            return
        settings = self._settings
        choice = choose_goal(
            settings.rule,
            [c.distance for c in plan.candidates],
            [c.size for c in plan.candidates],
            utilities,
            settings.weights,
        )
        self._counts['decisions'] += 1
        self._last['decided_by'] = choice.rule.value
        if choice.fallback:
            self._counts['fallbacks'] += 1
            self._last['fallback_reason'] = why
            self._warn('fallback', f'graph_opt rule: {why}; deciding by the baseline rule')
        else:
            self._last['fallback_reason'] = ''
        if choice.index is None:
            return
        chosen = plan.candidates[choice.index]
        goal = self._monitor.goal
        rule = choice.rule.value
        why = f'frontier of {chosen.size:.2f} m at {chosen.distance:.2f} m, by the {rule} rule'
        if goal is not None and float(np.hypot(*(chosen.goal - goal))) <= settings.goal_tolerance:
            self._reason = f'goal ({goal[0]:.2f}, {goal[1]:.2f}) kept: {why}'
            self._publish_status()
            return
        path = chosen.path
        heading = math.atan2(path[-1, 1] - path[-2, 1], path[-1, 0] - path[-2, 0])
        self._send_goal(path, heading)
        self._monitor.start(chosen.goal, self._now(), chosen.path)
        self._counts['goals'] += 1
        self._reason = f'goal ({chosen.goal[0]:.2f}, {chosen.goal[1]:.2f}): {why}'
        self.get_logger().info(self._reason)
        self._publish_status()

    def _set_state(self, state: str, reason: str) -> None:
        """Enter ``state`` for ``reason``; ``explore/status`` says so unless it last said so."""
        self._state, self._reason = state, reason
        if (state, reason) != self._status_said:
            self._publish_status()

    def _finish(self, why: str) -> None:
        self._state, self._reason = 'done', why
        self._monitor.clear()
        self.get_logger().info(f'exploration done: {why}')
        self._publish_status()
        self._publish_diagnostics()

    # ------------------------------------------------------------------ outputs

    def _send_goal(self, path: np.ndarray, heading: float) -> None:
        """Publish ``explore/path`` (orientations along it), then ``goal_pose`` at its end."""
        stamp = self.get_clock().now()
        message = goal_path_message(
            self._types, path, heading, self._settings.map_frame, stamp.seconds_nanoseconds()
        )
        self._goal_sent = stamp.nanoseconds * 1e-9
        self._path_pub.publish(message)
        self._goal_pub.publish(message.poses[-1])

    def _publish_frontiers(self, plan: CandidatePlan) -> None:
        if not self._settings.visualize:
            return
        assert self._grid is not None
        stamp = self.get_clock().now().to_msg()
        self._markers_pub.publish(
            frontier_markers(
                self._types,
                plan,
                self._grid.geometry,
                self._settings.map_frame,
                (stamp.sec, stamp.nanosec),
            )
        )

    def _summary(self) -> dict[str, Any]:
        goal = self._monitor.goal
        return {
            'state': self._state,
            'rule': self._settings.rule.value,
            'decided_by': self._last['decided_by'],
            'server': self._server if self._settings.rule is GoalRule.GRAPH_OPT else 'unused',
            **self._counts,
            'blacklisted': self._blacklist.given_up,
            'frontiers': self._last['frontiers'],
            'candidates': self._last['candidates'],
            'goal': None if goal is None else [float(goal[0]), float(goal[1])],
            'fallback_reason': self._last['fallback_reason'],
            'reason': self._reason,
        }

    def _publish_status(self) -> None:
        self._status_said = (self._state, self._reason)
        self._status_pub.publish(String(data=json.dumps(self._summary())))

    def _publish_diagnostics(self) -> None:
        summary = self._summary()
        level = DiagnosticStatus.OK
        message = f'{self._state}: {self._reason}'
        if self._last['fallback_reason']:
            level = DiagnosticStatus.WARN
            message = f'baseline rule in use: {self._last["fallback_reason"]}'
        elif self._state == 'waiting':
            level = DiagnosticStatus.WARN
        status = DiagnosticStatus(
            level=level,
            name=f'{self.get_fully_qualified_name()}: exploration',
            message=message,
            hardware_id=self.get_fully_qualified_name(),
            values=[KeyValue(key=k, value=str(v)) for k, v in summary.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)


def main(args: list[str] | None = None) -> int:
    """Run the explorer until Ctrl-C or shutdown; 2 on invalid parameters."""
    node = startup.started_node(
        args, NODE_NAME, usage, Explorer, (ValueError, ParameterException, GraphOptError)
    )
    if isinstance(node, int):
        return node
    spin_until_shutdown(node)
    return 0


if __name__ == '__main__':
    sys.exit(main())
