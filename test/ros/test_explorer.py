"""The real ``explorer`` executable over DDS, fed slam_toolbox-shaped inputs.

The world (:func:`two_door_room`): a known 4 x 4 m room with two openings onto unknown space, a
near one (east, 0.8 m) and a far one (north, 1.0 m). explore_lite's baseline cost picks the near
one; a fake ``utility_server`` (written from docs/utility_server.md: answers each batch on
``candidate_utilities`` with the batch's stamp, and a final reply on
``candidate_utilities/status``) that gives the far one the best utility makes the graph_opt rule
pick the far one. Without a server the explorer falls back to the baseline and says so; a goal
it makes no progress to is blacklisted; ``explore/resume`` pauses and resumes; a closed room
ends the exploration. Last, a bag of slam_toolbox's ``map`` and ``graph_visualization`` played
onto the topics drives it, its pose from the graph's latest vertex.
"""

from __future__ import annotations

import json
import re
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_harness import Peer, ServerProcess, ros_environment

from graph_opt.core.grid.planning import GridGeometry

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
DOMAIN_OFFSET = 33
EXPLORER = Path(sys.executable).parent / 'explorer'
READY = re.compile(r'\[explorer\]: ready')
GEOMETRY = GridGeometry(0.1, 0.0, 0.0, (50, 60))
ROBOT = (2.0, 1.0)
#: Parameters of every explorer here: small frontiers count, quick replans.
COMMON = (
    '-p', 'min_frontier_size:=0.5', '-p', 'robot_radius:=0.15', '-p', 'planner_frequency:=2.0',
    '-p', 'pose_source:=pose', '-p', 'diagnostics_period:=0.2',
)  # fmt: skip


def two_door_room() -> np.ndarray:
    """50 x 60 cells of 0.1 m: the room (rows 1-38, cols 1-38) free, walls around, unknown
    beyond; an east door (col 39, rows 3-10) and a north door (row 39, cols 5-14)."""
    grid = np.full(GEOMETRY.shape, -1, dtype=np.int8)
    grid[0:40, 0:40] = 100
    grid[1:39, 1:39] = 0
    grid[3:11, 39] = 0
    grid[39, 5:15] = 0
    return grid


def closed_room() -> np.ndarray:
    grid = two_door_room()
    grid[3:11, 39] = 100
    grid[39, 5:15] = 100
    return grid


EAST, NORTH = np.array([3.95, 0.7]), np.array([1.0, 3.95])


class World:
    """The test's side: map and pose publishers, a fake server, and what the explorer says."""

    def __init__(self, peer: Peer, server: bool) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
        from nav_msgs.msg import OccupancyGrid, Path
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Bool, Float64MultiArray, String
        from visualization_msgs.msg import MarkerArray

        node = peer.node
        self.peer = peer
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.map_pub = node.create_publisher(OccupancyGrid, 'map', latched)
        self.pose_pub = node.create_publisher(PoseWithCovarianceStamped, 'pose', 10)
        self.resume_pub = node.create_publisher(Bool, 'explore/resume', 10)
        self.utilities_pub = node.create_publisher(Float64MultiArray, 'candidate_utilities', 10)
        self.status_pub = node.create_publisher(
            DiagnosticArray, 'candidate_utilities/status', QoSProfile(depth=100)
        )
        self.server = server
        self.goals: list[Any] = []
        self.paths: list[Any] = []
        self.statuses: list[dict[str, Any]] = []
        self.batches: list[Any] = []
        self.diagnostics: list[Any] = []
        self.subscriptions = [
            node.create_subscription(PoseStamped, 'goal_pose', self.goals.append, latched),
            node.create_subscription(Path, 'explore/path', self.paths.append, latched),
            node.create_subscription(
                String, 'explore/status', lambda m: self.statuses.append(json.loads(m.data)),
                latched,
            ),
            node.create_subscription(MarkerArray, 'candidate_paths', self._on_batch, 10),
            node.create_subscription(
                DiagnosticArray, '/diagnostics', self.diagnostics.append, 10
            ),
        ]  # fmt: skip
        self.publishers = [
            self.map_pub, self.pose_pub, self.resume_pub, self.utilities_pub, self.status_pub
        ]  # fmt: skip
        self.Bool = Bool

    def close(self) -> None:
        for entity in self.subscriptions:
            self.peer.node.destroy_subscription(entity)
        for entity in self.publishers:
            self.peer.node.destroy_publisher(entity)

    def publish_map(self, grid: np.ndarray) -> None:
        from nav_msgs.msg import OccupancyGrid

        from graph_opt.ros.conversions.grids import occupancy_message

        self.map_pub.publish(occupancy_message(OccupancyGrid(), grid, GEOMETRY, 'map', (1, 0)))

    def publish_pose(self, xy: tuple[float, float] = ROBOT) -> None:
        from geometry_msgs.msg import PoseWithCovarianceStamped

        msg = PoseWithCovarianceStamped()
        msg.header.frame_id = 'map'
        msg.pose.pose.position.x, msg.pose.pose.position.y = float(xy[0]), float(xy[1])
        msg.pose.pose.orientation.w = 1.0
        self.pose_pub.publish(msg)

    def _on_batch(self, msg: Any) -> None:
        """The fake server: utility = the path end's y (the north door's path scores best)."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        from graph_opt.core.base.kiefer import Criterion
        from graph_opt.ros import conversions

        self.batches.append(msg)
        if not self.server:
            return
        stamp = msg.markers[0].header.stamp
        seconds = stamp.sec + 1e-9 * stamp.nanosec
        ids = np.array([m.id for m in msg.markers], dtype=np.int64)
        utilities = np.array([[m.points[-1].y] for m in msg.markers])
        self.utilities_pub.publish(
            conversions.utilities_message(
                conversions.ros_output_types(), ids, [Criterion.D], utilities, seconds
            )
        )
        reply = DiagnosticArray()
        reply.header.stamp = stamp
        values = {'code': 'answered', 'stamp': repr(seconds), 'final': 'true'}
        reply.status = [
            DiagnosticStatus(
                name='utility_server: answered',
                message='answered',
                values=[KeyValue(key=k, value=v) for k, v in values.items()],
            )
        ]
        self.status_pub.publish(reply)

    def spin_until(self, condition: Callable[[], bool], timeout: float = 15.0) -> bool:
        return self.peer.spin_until(condition, timeout)

    def last_goal(self) -> np.ndarray:
        goal = self.goals[-1].pose.position
        return np.array([goal.x, goal.y])


@pytest.fixture
def world_of(peer: Peer) -> Iterator[Callable[[bool], World]]:
    made: list[World] = []

    def make(server: bool) -> World:
        made.append(World(peer, server))
        return made[-1]

    yield make
    for world in made:
        world.close()


@pytest.fixture
def explorer(module_domain: int, tmp_path: Path) -> Iterator[Callable[..., ServerProcess]]:
    started: list[ServerProcess] = []

    def start(*ros_args: str) -> ServerProcess:
        process = ServerProcess(
            [str(EXPLORER), '--ros-args', *COMMON, *ros_args],
            ros_environment(module_domain),
            tmp_path / f'explorer{len(started)}.log',
        )
        started.append(process)
        process.wait_for_log(READY, 20.0)
        return process

    yield start
    for process in started:
        assert process.stop() == 0, process.log()


def test_graph_opt_rule_uses_the_answer_then_pauses_resumes_and_stops(
    explorer: Callable[..., ServerProcess], world_of: Callable[[bool], World]
) -> None:
    world = world_of(True)
    process = explorer('-p', 'rule:=graph_opt', '-p', 'utility_scale:=10.0')
    world.publish_map(two_door_room())
    assert world.spin_until(lambda: world.publish_pose() or bool(world.goals), 20.0), process.log()
    # The far (north) door wins by its utility; the baseline would pick the east door.
    assert np.linalg.norm(world.last_goal() - NORTH) < 0.6, world.last_goal()
    assert world.spin_until(lambda: bool(world.paths))
    path = world.paths[-1]
    points = np.array([[p.pose.position.x, p.pose.position.y] for p in path.poses])
    np.testing.assert_allclose(points[0], ROBOT, atol=1e-9)
    np.testing.assert_allclose(points[-1], world.last_goal(), atol=1e-9)
    assert path.header.frame_id == 'map' and len(points) >= 3
    assert world.batches and len(world.batches[-1].markers) == 2
    assert world.spin_until(lambda: world.statuses and world.statuses[-1]['goals'] >= 1)
    status = world.statuses[-1]
    assert status['decided_by'] == 'graph_opt' and status['fallbacks'] == 0, status
    # A replan that keeps the goal says so, and by which rule (not the first decision's words).
    assert world.spin_until(lambda: 'kept' in world.statuses[-1]['reason']), world.statuses[-1]
    assert world.statuses[-1]['reason'].endswith('by the graph_opt rule'), world.statuses[-1]

    world.resume_pub.publish(world.Bool(data=False))
    assert world.spin_until(lambda: world.statuses[-1]['state'] == 'paused'), world.statuses[-1]
    # Stopped where it stands: the goal is the robot's position.
    assert world.spin_until(lambda: np.linalg.norm(world.last_goal() - ROBOT) < 1e-6)
    goals_paused = len(world.goals)
    world.resume_pub.publish(world.Bool(data=True))
    assert world.spin_until(
        lambda: len(world.goals) > goals_paused and world.statuses[-1]['state'] == 'exploring'
    ), process.log()
    assert np.linalg.norm(world.last_goal() - NORTH) < 0.6

    # The server goes (its reader on candidate_paths with it): the baseline decides at once,
    # and explore/status no longer calls the server answering.
    world.peer.node.destroy_subscription(world.subscriptions.pop(3))
    world.resume_pub.publish(world.Bool(data=False))
    assert world.spin_until(lambda: world.statuses[-1]['state'] == 'paused')
    world.resume_pub.publish(world.Bool(data=True))
    assert world.spin_until(
        lambda: world.statuses[-1]['fallback_reason'] == 'no subscriber on candidate_paths'
    ), world.statuses[-1]
    assert world.statuses[-1]['server'] == 'unknown', world.statuses[-1]

    world.publish_map(closed_room())
    assert world.spin_until(lambda: world.statuses[-1]['state'] == 'done', 20.0), process.log()
    assert 'no reachable frontier' in world.statuses[-1]['reason']
    assert re.search(r'exploration done: no reachable frontier left', process.log())


def test_without_server_the_baseline_decides_and_a_stalled_goal_is_blacklisted(
    explorer: Callable[..., ServerProcess], world_of: Callable[[bool], World]
) -> None:
    from diagnostic_msgs.msg import DiagnosticStatus

    world = world_of(False)
    process = explorer(
        '-p', 'rule:=graph_opt', '-p', 'server_timeout:=0.5', '-p', 'progress_timeout:=1.5'
    )
    world.publish_map(two_door_room())
    assert world.spin_until(lambda: world.publish_pose() or bool(world.goals), 20.0), process.log()
    # No answer: explore_lite's cost picks the near (east) door, and the explorer says why.
    assert np.linalg.norm(world.last_goal() - EAST) < 0.6, world.last_goal()
    assert world.batches, 'the batch was still sent to candidate_paths'
    assert world.spin_until(lambda: world.statuses and world.statuses[-1]['fallbacks'] >= 1)
    assert world.statuses[-1]['decided_by'] == 'baseline'
    assert 'no answer within 0.5 s' in world.statuses[-1]['fallback_reason']
    assert 'deciding by the baseline rule' in process.log()

    def warned() -> bool:
        return any(
            s.level == DiagnosticStatus.WARN and 'baseline rule in use' in s.message
            for d in world.diagnostics
            for s in d.status
        )

    assert world.spin_until(warned, 5.0)
    # The robot never moves: the east goal is blacklisted after progress_timeout, then north.
    assert world.spin_until(
        lambda: world.publish_pose() or np.linalg.norm(world.last_goal() - NORTH) < 0.6, 20.0
    ), process.log()
    assert world.spin_until(lambda: world.statuses[-1]['blacklisted'] >= 1)
    assert 'blacklisted: no progress for 1.5 s' in process.log()


def _bag_world(path: Path) -> Path:
    """A bag of slam_toolbox-shaped ``map`` (latched) and ``graph_visualization`` messages."""
    from graph_opt.replay.bag_writer import BagRecorder
    from graph_opt.ros.conversions import rosbags_output_types
    from graph_opt.ros.conversions.grids import occupancy_message
    from graph_opt.ros.conversions.outputs import default_message

    bag = path / 'slam_toolbox_bag'
    with BagRecorder(bag) as recorder:
        store = recorder.typestore
        types = rosbags_output_types(store)
        recorder.add_topic('/map', 'nav_msgs/msg/OccupancyGrid', latched=True)
        recorder.add_topic(
            '/slam_toolbox/graph_visualization', 'visualization_msgs/msg/MarkerArray'
        )
        grid = occupancy_message(
            default_message(store, 'nav_msgs/msg/OccupancyGrid'), two_door_room(), GEOMETRY,
            'map', (1, 0),
        )  # fmt: skip
        # Republished as slam_toolbox does (every map update): ten messages over 2 s, each
        # with one vertex more, the newest always at the robot, so that the messages sent
        # after DDS matched the explorer's (volatile) subscription give it its pose.
        for k in range(10):
            vertices = [(i, 0.1 * i, 1.0) for i in range(k)] + [(k, ROBOT[0], ROBOT[1])]
            markers = []
            for vid, x, y in vertices:
                marker = types.marker()
                marker.header.frame_id = 'map'
                marker.ns, marker.id, marker.type = 'slam_toolbox', vid, 2
                marker.pose.position.x, marker.pose.position.y = x, y
                marker.pose.orientation.w = 1.0
                markers.append(marker)
            array = types.marker_array()
            array.markers = markers
            stamp = (k + 1) * 200_000_000
            if k % 5 == 0:
                recorder.write('/map', stamp, grid)
            recorder.write('/slam_toolbox/graph_visualization', stamp + 1, array)
    return bag


def test_a_slam_toolbox_bag_drives_the_explorer(
    explorer: Callable[..., ServerProcess], world_of: Callable[[bool], World], tmp_path: Path
) -> None:
    from graph_opt.replay.bag_reader import BagReader
    from graph_opt.ros.playback import play_bag

    world = world_of(False)
    process = explorer('-p', 'rule:=baseline', '-p', 'pose_source:=graph')
    with BagReader(_bag_world(tmp_path), inputs_only=False) as reader:
        report = play_bag(reader, wait_for_subscribers=10.0)
    assert report.published == 12 and not report.skipped, report
    assert world.spin_until(lambda: bool(world.goals), 20.0), process.log()
    # From the latest vertex (2.0, 1.0) the baseline picks the east door, no batch sent.
    assert np.linalg.norm(world.last_goal() - EAST) < 0.6, world.last_goal()
    assert world.spin_until(lambda: bool(world.paths))
    first = world.paths[-1].poses[0].pose.position
    np.testing.assert_allclose([first.x, first.y], ROBOT, atol=1e-9)
    assert not world.batches
    assert world.spin_until(lambda: bool(world.statuses))
    assert world.statuses[-1]['decided_by'] == 'baseline'
    assert world.statuses[-1]['fallbacks'] == 0


def test_a_goal_nav2_aborts_is_blacklisted(
    explorer: Callable[..., ServerProcess], world_of: Callable[[bool], World]
) -> None:
    from action_msgs.msg import GoalStatus, GoalStatusArray

    world = world_of(False)
    status = world.peer.node.create_publisher(
        GoalStatusArray, 'navigate_to_pose/_action/status', 10
    )
    world.publishers.append(status)
    process = explorer('-p', 'rule:=baseline', '-p', 'planner_frequency:=0.05')
    world.publish_map(two_door_room())
    assert world.spin_until(lambda: world.publish_pose() or bool(world.goals), 20.0), process.log()
    assert np.linalg.norm(world.last_goal() - EAST) < 0.6

    def report(code: int, seconds_ago: float) -> None:
        now = world.peer.node.get_clock().now().nanoseconds - int(seconds_ago * 1e9)
        old, new = GoalStatus(), GoalStatus()
        old.goal_info.stamp.sec, old.status = now // 10**9 - 60, GoalStatus.STATUS_ABORTED
        new.goal_info.stamp.sec, new.goal_info.stamp.nanosec = now // 10**9, now % 10**9
        new.status = code
        status.publish(GoalStatusArray(status_list=[old, new]))

    # A goal accepted long before ours is another's: ignored.
    report(GoalStatus.STATUS_ABORTED, 30.0)
    world.spin_until(lambda: False, 1.0)
    assert 'nav2 aborted' not in process.log()
    report(GoalStatus.STATUS_EXECUTING, 0.0)
    report(GoalStatus.STATUS_ABORTED, 0.0)
    assert world.spin_until(lambda: np.linalg.norm(world.last_goal() - NORTH) < 0.6), process.log()
    assert 'blacklisted: nav2 aborted the goal' in process.log()


def test_with_no_subscriber_on_candidate_paths_the_baseline_decides_after_discovery_wait(
    explorer: Callable[..., ServerProcess], world_of: Callable[[bool], World]
) -> None:
    # A batch published before any server's reader is matched is lost: the explorer waits for
    # DDS discovery at most server_timeout from start, then decides by the baseline rule
    # instead of waiting again for an answer that cannot come.
    world = world_of(False)
    batches = world.subscriptions.pop(3)
    world.peer.node.destroy_subscription(batches)
    started = time.monotonic()
    process = explorer('-p', 'rule:=graph_opt', '-p', 'server_timeout:=4.0')

    def said(reason: str) -> Callable[[], bool]:
        return lambda: any(
            s['state'] == 'waiting' and s['reason'] == reason for s in world.statuses
        )

    # explore/status (latched) says what the explorer waits for, before anything arrives too.
    assert world.spin_until(said('waiting for map and pose'), 10.0), world.statuses
    world.publish_map(two_door_room())

    def waiting_for_server() -> bool:
        world.publish_pose()
        return any(
            'subscriber on candidate_paths' in str(d.status[0].message)
            for d in world.diagnostics
            if d.status
        )

    assert world.spin_until(waiting_for_server, 20.0), process.log()
    assert not world.goals
    waiting = 'waiting for a subscriber on candidate_paths (utility_server)'
    assert world.spin_until(said(waiting), 5.0), world.statuses
    assert world.statuses[-1]['decisions'] == 0, world.statuses[-1]
    assert world.spin_until(lambda: world.publish_pose() or bool(world.goals), 20.0), process.log()
    assert time.monotonic() - started >= 4.0
    assert np.linalg.norm(world.last_goal() - EAST) < 0.6, world.last_goal()
    assert world.spin_until(lambda: world.statuses and world.statuses[-1]['fallbacks'] >= 1)
    status = world.statuses[-1]
    assert status['decided_by'] == 'baseline'
    assert status['batches'] == 0
    assert status['fallback_reason'] == 'no subscriber on candidate_paths'


def test_an_invalid_navigation_status_topic_is_one_line_and_exit_2(
    module_domain: int, tmp_path: Path
) -> None:
    import subprocess

    params = tmp_path / 'explorer.yaml'
    params.write_text(
        "explorer:\n  ros__parameters:\n    navigation_status_topic: 'nav 2/status'\n"
    )
    done = subprocess.run(
        [str(EXPLORER), '--ros-args', '--params-file', str(params)],
        env=ros_environment(module_domain), capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in done.stderr, done.stderr
    expected = "explorer: invalid parameters: navigation_status_topic: 'nav 2/status' is not"
    assert lines[0].startswith(expected), lines


def test_under_use_sim_time_it_says_it_waits_for_clock_then_explores(
    explorer: Callable[..., ServerProcess], world_of: Callable[[bool], World]
) -> None:
    from diagnostic_msgs.msg import DiagnosticStatus
    from rosgraph_msgs.msg import Clock

    world = world_of(False)
    clock = world.peer.node.create_publisher(Clock, '/clock', 10)
    world.publishers.append(clock)
    process = explorer('-p', 'use_sim_time:=true', '-p', 'rule:=baseline')
    world.publish_map(two_door_room())
    reason = 'waiting for /clock (use_sim_time; the node clock is at 0)'

    def told() -> bool:
        world.publish_pose()
        return any(s['reason'] == reason for s in world.statuses) and any(
            s.level == DiagnosticStatus.WARN and reason in s.message
            for d in world.diagnostics
            for s in d.status
        )

    assert world.spin_until(told, 10.0), (world.statuses, process.log())
    assert not world.goals and 'nothing is planned until /clock runs' in process.log()
    now = [50.0]

    def tick() -> bool:
        now[0] += 0.05
        message = Clock()
        message.clock.sec, message.clock.nanosec = int(now[0]), int(now[0] % 1 * 1e9)
        clock.publish(message)
        world.publish_pose()
        return bool(world.goals)

    assert world.spin_until(tick, 15.0), process.log()
    assert np.linalg.norm(world.last_goal() - EAST) < 0.6, world.last_goal()
    assert world.spin_until(lambda: world.statuses[-1]['state'] == 'exploring')
