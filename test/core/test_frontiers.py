"""Frontier detection on small grids with known answers; goals and candidate paths to them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graph_opt.core.grid.frontiers import (
    assign_goals,
    detect_frontiers,
    find_frontiers,
    frontier_mask,
    near_any,
)
from graph_opt.core.grid.planning import GridError, GridGeometry, inflate, plan_from
from graph_opt.core.loop.frontier_goals import (
    Blacklist,
    PlanSettings,
    ProgressMonitor,
    goal_on_frontier,
    plan_candidates,
    remaining_length,
)


def half_known(rows: int = 10, cols: int = 20) -> np.ndarray:
    """Left half free, right half unknown: one straight frontier in the last free column."""
    grid = np.full((rows, cols), -1, dtype=np.int8)
    grid[:, : cols // 2] = 0
    return grid


def two_doors() -> np.ndarray:
    """A walled 4 x 4 m room (0.1 m cells) with an east door (8 cells) and a north one (10)."""
    grid = np.full((50, 60), -1, dtype=np.int8)
    grid[0:40, 0:40] = 100
    grid[1:39, 1:39] = 0
    grid[3:11, 39] = 0
    grid[39, 5:15] = 0
    return grid


GEOMETRY = GridGeometry(0.1, 0.0, 0.0, (50, 60))


def test_frontier_cells_are_free_cells_with_an_unknown_4_neighbour() -> None:
    grid = np.array(
        [
            [0, 0, -1],
            [0, 100, -1],
            [0, 0, 0],
        ],
        dtype=np.int8,
    )
    # (0, 1) touches (0, 2); (2, 2) touches (1, 2); (1, 1) is occupied; (2, 1) touches only
    # diagonally, which does not count.
    assert frontier_mask(grid).tolist() == [
        [False, True, False],
        [False, False, False],
        [False, False, True],
    ]
    assert not frontier_mask(np.zeros((3, 3), dtype=np.int8)).any()


def test_one_straight_frontier_its_size_and_centroid() -> None:
    geometry = GridGeometry(0.1, 0.0, 0.0, (10, 20))
    frontiers, labels = detect_frontiers(half_known(), geometry, min_size=0.5)
    assert len(frontiers) == 1
    f = frontiers[0]
    assert f.size == pytest.approx(1.0) and len(f.cells) == 10
    assert set(f.cells[:, 1].tolist()) == {9}
    np.testing.assert_allclose(f.centroid, [0.95, 0.5])
    assert (labels > 0).sum() == 10 and not f.reachable
    assert detect_frontiers(half_known(), geometry, min_size=1.05)[0] == []


def test_clusters_are_8_connected_and_small_ones_dropped() -> None:
    grid = np.zeros((9, 9), dtype=np.int8)
    grid[0, 0] = grid[1, 1] = -1  # diagonal unknowns: their free neighbours form one cluster
    grid[8, 8] = -1  # a second frontier: (7, 8) and (8, 7)
    geometry = GridGeometry(0.25, 0.0, 0.0, grid.shape)
    frontiers, _ = detect_frontiers(grid, geometry, min_size=0.0)
    sizes = sorted(len(f.cells) for f in frontiers)
    assert sizes == [2, 4]
    # Size is cells x resolution (explore_lite's): 2 cells = 0.5 m is kept at min_size 0.5.
    kept, _ = detect_frontiers(grid, geometry, min_size=0.5)
    assert sorted(f.size for f in kept) == pytest.approx([0.5, 1.0])
    assert len(detect_frontiers(grid, geometry, min_size=0.6)[0]) == 1
    with pytest.raises(GridError, match='min_size'):
        detect_frontiers(grid, geometry, min_size=-1.0)


def test_two_doors_give_two_frontiers_each_with_a_reachable_goal() -> None:
    frontiers, field = find_frontiers(two_doors(), GEOMETRY, (2.0, 1.0), robot_radius=0.15)
    assert len(frontiers) == 2 and all(f.reachable for f in frontiers)
    by_size = sorted(frontiers, key=lambda f: f.size)
    east, north = by_size
    assert east.size == pytest.approx(0.8) and north.size == pytest.approx(1.0)
    np.testing.assert_allclose(east.centroid, [3.95, 0.7])
    np.testing.assert_allclose(north.centroid, [1.0, 3.95])
    for f in frontiers:
        assert f.goal is not None and f.goal_cell is not None
        assert np.hypot(*(f.goal - f.centroid)) <= 0.15 + 1e-9
        assert f.distance == pytest.approx(field.distance(f.goal_cell))
    assert east.distance < north.distance


def test_a_frontier_behind_a_closed_wall_is_unreachable() -> None:
    grid = two_doors()
    grid[5:8, 45] = 0  # a patch of free space seen through the wall, not connected
    frontiers, _ = find_frontiers(grid, GEOMETRY, (2.0, 1.0), 0.15, min_size=0.0)
    unreachable = [f for f in frontiers if not f.reachable]
    assert len(unreachable) == 1 and math.isinf(unreachable[0].distance)
    assert set(unreachable[0].cells[:, 1].tolist()) == {45}


def test_goal_radius_zero_keeps_goals_on_frontier_cells() -> None:
    grid = two_doors()
    traversable = inflate(grid, GEOMETRY, 0.0)
    field = plan_from(traversable, GEOMETRY, (2.0, 1.0))
    frontiers, labels = detect_frontiers(grid, GEOMETRY, min_size=0.5)
    for f in assign_goals(frontiers, labels, field, goal_radius=0.0):
        assert f.goal_cell is not None
        assert labels[f.goal_cell] == f.label


def test_candidates_blacklist_and_the_robot_at_a_goal() -> None:
    settings = PlanSettings(robot_radius=0.15, min_frontier_size=0.5)
    plan = plan_candidates(two_doors(), GEOMETRY, (2.0, 1.0), settings)
    assert len(plan.candidates) == 2
    for c in plan.candidates:
        np.testing.assert_allclose(c.path[0], [2.0, 1.0])
        np.testing.assert_allclose(c.path[-1], c.frontier.goal)
        steps = np.hypot(*np.diff(c.path, axis=0).T)
        assert steps.max() <= 0.5 + 0.15 and c.distance >= np.hypot(*(c.goal - c.path[0])) - 0.1
    east = min(plan.candidates, key=lambda c: c.distance)
    banned = plan_candidates(two_doors(), GEOMETRY, (2.0, 1.0), settings, [east.goal + 0.3])
    assert len(banned.candidates) == 1 and len(banned.blacklisted) == 1
    assert np.hypot(*(banned.candidates[0].goal - east.goal)) > 1.0
    at_goal = plan_candidates(two_doors(), GEOMETRY, east.goal, settings)
    assert len(at_goal.candidates) == 1 and len(at_goal.at_robot) == 1
    one = plan_candidates(
        two_doors(), GEOMETRY, (2.0, 1.0), PlanSettings(0.15, 65, 0.5, max_candidates=1)
    )
    assert len(one.candidates) == 1 and one.dropped == 1
    assert one.candidates[0].goal == pytest.approx(east.goal)


def test_goal_on_frontier_and_near_any() -> None:
    grid = two_doors()
    assert goal_on_frontier(grid, GEOMETRY, (3.9, 0.7), 0.2)
    assert not goal_on_frontier(grid, GEOMETRY, (2.0, 2.0), 0.2)
    closed = grid.copy()
    closed[3:11, 39] = 100
    assert not goal_on_frontier(closed, GEOMETRY, (3.9, 0.7), 0.2)
    assert not goal_on_frontier(grid, GEOMETRY, (-5.0, -5.0), 0.2)
    assert near_any(np.array([[0.0, 0.0], [1.0, 0.0]]), [(0.0, 0.4)], 0.5).tolist() == [
        True,
        False,
    ]
    assert near_any(np.zeros((2, 2)), [], 0.5).tolist() == [False, False]


def test_progress_monitor_follows_explore_lite_progress_timeout() -> None:
    monitor = ProgressMonitor(timeout=10.0, min_progress=0.1, tolerance=0.5)
    assert monitor.update((0.0, 0.0), 0.0) == ProgressMonitor.WAITING
    monitor.start((5.0, 0.0), 0.0)
    assert monitor.update((0.0, 0.0), 0.0) == ProgressMonitor.PROGRESS
    assert monitor.update((0.05, 0.0), 9.0) == ProgressMonitor.PROGRESS  # 5 cm is no progress
    assert monitor.update((0.05, 0.0), 10.5) == ProgressMonitor.STALLED
    monitor.start((5.0, 0.0), 20.0)
    assert monitor.update((1.0, 0.0), 25.0) == ProgressMonitor.PROGRESS
    assert monitor.update((2.0, 0.0), 34.0) == ProgressMonitor.PROGRESS
    assert monitor.update((2.0, 0.0), 43.9) == ProgressMonitor.PROGRESS
    assert monitor.update((2.0, 0.0), 44.1) == ProgressMonitor.STALLED
    assert monitor.update((4.6, 0.0), 44.2) == ProgressMonitor.REACHED


@pytest.mark.parametrize('yaw', [0.0, 0.7])
def test_the_known_window_gives_the_whole_grids_answer(yaw: float) -> None:
    grid = np.full((90, 100), -1, dtype=np.int8)
    grid[20:70, 30:90] = two_doors()
    grid[80, 10:14] = 0  # a second known patch far away: the window spans both
    geometry = GridGeometry(0.1, -2.0, 1.0, grid.shape, origin_yaw=yaw)
    robot = geometry.cell_to_world([[30, 50]])[0]
    frontiers, field = find_frontiers(grid, geometry, robot, 0.15, min_size=0.3)
    # The whole grid, step by step (no window).
    whole = plan_from(inflate(grid, geometry, 0.15), geometry, robot)
    want, labels = detect_frontiers(grid, geometry, min_size=0.3)
    want = assign_goals(want, labels, whole, 0.15 + 0.2)
    assert len(frontiers) == len(want) == 3
    for got, ref in zip(frontiers, want, strict=True):
        np.testing.assert_array_equal(got.cells, ref.cells)
        np.testing.assert_allclose(got.centroid, ref.centroid, atol=1e-9)
        assert got.goal_cell == ref.goal_cell and got.reachable == ref.reachable
        if got.reachable:
            assert got.distance == pytest.approx(ref.distance, rel=1e-12)
            assert got.goal_cell is not None
            np.testing.assert_array_equal(
                field.path_cells(got.goal_cell), whole.path_cells(got.goal_cell)
            )
    np.testing.assert_array_equal(np.isfinite(field.costs), np.isfinite(whole.costs))
    finite = np.isfinite(whole.costs)
    np.testing.assert_allclose(field.costs[finite], whole.costs[finite], rtol=1e-12)
    assert field.start == whole.start


def test_progress_along_the_path_not_the_straight_line() -> None:
    # The path leaves the goal behind first (round a wall): straight-line distance grows.
    path = np.array([[0.0, 0.0], [-3.0, 0.0], [-3.0, 4.0], [2.0, 4.0], [2.0, 0.5]])
    assert remaining_length(path, (0.0, 0.0)) == pytest.approx(15.5)
    assert remaining_length(path, (-3.0, 2.0)) == pytest.approx(10.5)
    assert remaining_length(path, (-2.0, 0.3)) == pytest.approx(0.3 + 1.0 + 4.0 + 5.0 + 3.5)
    monitor = ProgressMonitor(timeout=10.0, min_progress=0.1, tolerance=0.5)
    monitor.start(path[-1], 0.0, path)
    for t, x in enumerate(np.linspace(0.0, -3.0, 13)):
        assert monitor.update((x, 0.0), 2.0 * t) == ProgressMonitor.PROGRESS
    straight = ProgressMonitor(timeout=10.0, min_progress=0.1, tolerance=0.5)
    straight.start(path[-1], 0.0)
    states = [straight.update((x, 0.0), 2.0 * t) for t, x in enumerate(np.linspace(0, -3, 13))]
    assert states[-1] == ProgressMonitor.STALLED


def test_blacklisted_goals_come_back_once_the_map_changed() -> None:
    blacklist = Blacklist(retries=1, radius=0.5)
    blacklist.add((1.0, 1.0), map_version=3)
    blacklist.add((5.0, 5.0), map_version=4)
    assert len(blacklist) == 2 and blacklist.points == [(1.0, 1.0), (5.0, 5.0)]
    # Not on the map it failed on, nor a goal that is not near one asked for.
    assert blacklist.release([(1.2, 1.0)], map_version=3) == 0
    assert blacklist.release([(3.0, 3.0)], map_version=9) == 0
    assert blacklist.release([(1.2, 1.0)], map_version=4) == 1
    assert blacklist.points == [(5.0, 5.0)]
    # Given up again near where it was: no try left.
    blacklist.add((0.9, 1.1), map_version=6)
    assert len(blacklist) == 2
    assert blacklist.release([(0.9, 1.1), (5.0, 5.0)], map_version=7) == 1
    assert blacklist.points == [(0.9, 1.1)]
    assert blacklist.given_up == 3
    never = Blacklist(retries=0)
    never.add((0.0, 0.0), 0)
    assert never.release([(0.0, 0.0)], 5) == 0 and len(never) == 1
