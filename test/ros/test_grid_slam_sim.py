"""The grid world's robot without DDS: it follows the explorer's path or plans its own, stops
at a wall, and reports coverage, distance and time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graph_opt.core.grid.world import load_map, write_map
from graph_opt.core.loop.grid_slam import GridSlam, SlamSettings
from graph_opt.ros.grid_slam_sim import GridSlamSim, write_result


def _sim(tmp_path: Path) -> GridSlamSim:
    occupied = np.ones((40, 70), dtype=bool)
    occupied[2:38, 2:33] = False
    occupied[2:38, 37:68] = False
    occupied[8:18, 33:37] = False
    world = load_map(write_map(tmp_path / 'plan.yaml', occupied, 0.1))
    start = np.array([1.0, 1.0, 0.0])
    slam = GridSlam(world, start, SlamSettings(noise=False), seed=0)
    return GridSlamSim(world, start, slam, speed=0.5, robot_radius=0.2)


def _run(sim: GridSlamSim, seconds: float, dt: float = 0.1) -> None:
    for _ in range(int(round(seconds / dt))):
        sim.step(dt)


def test_follows_the_explorers_path_at_its_speed(tmp_path: Path) -> None:
    sim = _sim(tmp_path)
    sim.explorer_path = np.array([[1.0, 1.0], [2.0, 1.0], [2.0, 3.0]])
    sim.set_goal(np.array([2.0, 3.0]))
    assert sim.state == 'driving'
    _run(sim, 2.0)
    assert sim.distance == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(sim.true_pose[:2], [2.0, 1.0], atol=0.06)  # a corner cut
    _run(sim, 5.0)
    assert sim.state == 'arrived'
    assert sim.distance == pytest.approx(3.0, abs=0.06)
    assert sim.time == pytest.approx(7.0)
    assert sim.slam.keyframe_count == 1 + int(sim.distance // 0.5)  # every 0.5 m


def test_plans_its_own_path_through_the_door(tmp_path: Path) -> None:
    sim = _sim(tmp_path)
    sim.refresh_map()
    # Outside the plan: no path, the robot stays.
    sim.set_goal(np.array([10.0, 10.0]))
    assert sim.state == 'failed' and 'not reachable' in sim.last_error
    # A goal on the known side of the door is reached round the wall.
    sim.set_goal(np.array([3.0, 1.5]))
    assert sim.state == 'driving'
    _run(sim, 30.0)
    assert sim.state == 'arrived'
    assert sim.distance > np.hypot(2.0, 0.5)
    sim.refresh_map()
    assert sim.history[-1]['coverage'] > sim.history[0]['coverage']


def test_a_path_into_a_wall_stops_the_robot(tmp_path: Path) -> None:
    sim = _sim(tmp_path)
    sim.explorer_path = np.array([[1.0, 1.0], [1.0, 0.0]])
    sim.set_goal(np.array([1.0, 0.0]))
    _run(sim, 3.0)
    assert sim.state == 'blocked'
    assert sim.world.is_free(sim.true_pose[:2])
    assert sim.true_pose[1] >= 0.2


def test_status_round_trips_through_json(tmp_path: Path) -> None:
    import json

    sim = _sim(tmp_path)
    sim.refresh_map()
    status = sim.status()
    write_result(tmp_path / 'r.json', status)
    back = json.loads((tmp_path / 'r.json').read_text())
    assert back['state'] == 'idle' and back['goals'] == 0
    assert back['ate_rmse'] is None  # one keyframe: NaN, written as null
    assert back['coverage'] == pytest.approx(status['coverage'])
    assert back['start'] == [1.0, 1.0]


def test_a_step_into_a_wall_slides_along_it(tmp_path: Path) -> None:
    sim = _sim(tmp_path)
    sim.explorer_path = np.array([[1.0, 1.0], [3.0, 0.0]])
    sim.set_goal(np.array([3.0, 0.0]))
    _run(sim, 10.0)
    # Down to the south wall, then along it to below the waypoint, which is in the wall.
    assert sim.state == 'blocked'
    assert sim.true_pose[0] == pytest.approx(3.0, abs=0.06)
    assert 0.2 <= sim.true_pose[1] < 0.3


def test_a_path_that_comes_after_its_goal_is_followed(tmp_path: Path) -> None:
    sim = _sim(tmp_path)
    sim.refresh_map()
    # goal_pose first: the robot plans its own way (the latest path is an older goal's) ...
    sim.take_path(np.array([[1.0, 1.0], [3.0, 1.0]]))
    sim.set_goal(np.array([2.0, 3.0]))
    assert sim.state == 'driving' and not np.allclose(sim.path[-1], [3.0, 1.0])
    own = sim.path.copy()
    # ... then explore/path for it: the robot drives that instead.
    path = np.array([[1.0, 1.0], [2.0, 1.0], [2.0, 3.0]])
    sim.take_path(path)
    np.testing.assert_array_equal(sim.path, path)
    assert not np.array_equal(own, path)
    # A later path for another goal does not replace it.
    sim.take_path(np.array([[1.0, 1.0], [1.0, 3.0]]))
    np.testing.assert_array_equal(sim.path, path)
    _run(sim, 7.0)
    assert sim.state == 'arrived' and sim.distance == pytest.approx(3.0, abs=0.06)
    # A goal the robot cannot plan to (beyond its map) is driven once its path comes.
    sim.set_goal(np.array([5.0, 3.0]))
    assert sim.state == 'failed'
    sim.take_path(np.array([[2.0, 3.0], [5.0, 3.0]]))
    assert sim.state == 'driving'


def test_the_clock_waits_for_a_matched_graph_consumer() -> None:
    # The ROS graph can list the server's subscriber before its reader is matched; the graph
    # published then is lost, so the clock starts only once both graph publishers are matched.
    from types import SimpleNamespace

    from graph_opt.ros.grid_slam_sim import _peers_ready

    def publisher(matched: int) -> SimpleNamespace:
        return SimpleNamespace(get_subscription_count=lambda: matched)

    listed = SimpleNamespace(count_publishers=lambda topic: 1, count_subscribers=lambda topic: 1)
    for vertices, edges, ready in ((0, 0, False), (1, 0, False), (0, 1, False), (1, 1, True)):
        ros = SimpleNamespace(node=listed, vertices=publisher(vertices), edges=publisher(edges))
        assert _peers_ready(ros) is ready  # type: ignore[arg-type]
    no_explorer = SimpleNamespace(
        count_publishers=lambda topic: 0, count_subscribers=lambda topic: 1
    )
    ros = SimpleNamespace(node=no_explorer, vertices=publisher(1), edges=publisher(1))
    assert _peers_ready(ros) is False  # type: ignore[arg-type]
