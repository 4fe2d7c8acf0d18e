"""The grid SLAM simulator: keyframes by travel, loop closures by range and line of sight,
GTSAM's estimate with and without noise, the map at the estimate."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graph_opt.core.base.errors import GraphOptError
from graph_opt.core.graph.lie import homogeneous_inverse, se2_to_matrix
from graph_opt.core.grid.world import (
    FREE,
    GridMap,
    coverage,
    load_map,
    moved_values,
    reachable_free,
    write_map,
)
from graph_opt.core.loop.grid_slam import GridSlam, SlamSettings, line_of_sight


def _corridor_loop(tmp_path: Path) -> GridMap:
    """10 x 8 m: a 1.6 m wide corridor round a solid block (one loop)."""
    occupied = np.ones((80, 100), dtype=bool)
    occupied[2:78, 2:98] = False
    occupied[18:62, 18:82] = True
    return load_map(write_map(tmp_path / 'loop.yaml', occupied, 0.1))


def _drive_round(slam: GridSlam, laps: float = 1.0) -> None:
    """Drive the corridor's centre line anticlockwise from (1, 1), 2 cm at a time."""
    corners = np.array([[1.0, 1.0], [9.0, 1.0], [9.0, 7.0], [1.0, 7.0], [1.0, 1.0]])
    length = 28.0 * laps
    travelled = 0.0
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        heading = float(np.arctan2(*(b - a)[::-1]))
        for t in np.arange(0.02, np.hypot(*(b - a)) + 1e-9, 0.02):
            slam.move(np.array([*(a + (b - a) / np.hypot(*(b - a)) * t), heading]))
            travelled += 0.02
            if travelled >= length:
                return


def test_keyframes_every_half_metre_and_odometry_chain(tmp_path: Path) -> None:
    world = _corridor_loop(tmp_path)
    slam = GridSlam(world, np.array([1.0, 1.0, 0.0]), SlamSettings(noise=False), seed=0)
    assert slam.keyframe_count == 1
    for x in np.arange(1.02, 3.0 + 1e-9, 0.02):
        slam.move(np.array([x, 1.0, 0.0]))
    assert slam.keyframe_count == 5  # 0, 0.5, 1.0, 1.5, 2.0 m
    np.testing.assert_allclose([p[0] for p in slam.truth], [1.0, 1.5, 2.0, 2.5, 3.0], atol=0.021)
    graph = slam.pose_graph()
    assert graph.node_count == 5
    assert graph.edges.tolist() == [[0, 1], [1, 2], [2, 3], [3, 4]]
    np.testing.assert_allclose(graph.poses, np.array(slam.truth), atol=1e-9)
    assert slam.loop_closures == []


def test_loop_closure_needs_range_gap_and_line_of_sight(tmp_path: Path) -> None:
    world = _corridor_loop(tmp_path)
    assert line_of_sight(world, np.array([1.0, 1.0]), np.array([9.0, 1.0]))
    assert not line_of_sight(world, np.array([1.0, 1.0]), np.array([9.0, 7.0]))
    slam = GridSlam(world, np.array([1.0, 1.0, 0.0]), SlamSettings(noise=False), seed=0)
    _drive_round(slam, laps=0.9)
    # Back near the start, nothing closed yet but the last stretch's 3 m of the start.
    before = list(slam.loop_closures)
    _drive_round(slam, laps=1.0)
    assert slam.loop_closures
    for old, new in slam.loop_closures:
        assert new - old >= slam.settings.loop_min_gap
        assert np.hypot(*(slam.truth[old][:2] - slam.truth[new][:2])) <= 3.0
        assert line_of_sight(world, slam.truth[old], slam.truth[new])
    # One every loop_every keyframes at most.
    news = [new for _, new in slam.loop_closures]
    assert all(
        b - a >= slam.settings.loop_every for a, b in zip(news[:-1], news[1:], strict=False)
    )
    assert len(before) <= len(slam.loop_closures)
    # Exact measurements: the optimised estimate is the truth.
    ate, rpe = slam.map_error()
    assert ate == pytest.approx(0.0, abs=1e-6)
    assert rpe == pytest.approx(0.0, abs=1e-6)
    graph = slam.pose_graph()
    assert graph.edge_count == slam.keyframe_count - 1 + len(slam.loop_closures)


def test_no_loop_closure_through_a_wall(tmp_path: Path) -> None:
    occupied = np.ones((40, 100), dtype=bool)
    occupied[2:18, 2:98] = False  # two corridors, 0.4 m of wall between them,
    occupied[22:38, 2:98] = False  # joined at the east end
    occupied[18:22, 90:98] = False
    world = load_map(write_map(tmp_path / 'u.yaml', occupied, 0.1))
    slam = GridSlam(world, np.array([0.5, 1.0, 0.0]), SlamSettings(noise=False), seed=0)
    for x in np.arange(0.52, 9.4, 0.02):
        slam.move(np.array([x, 1.0, 0.0]))
    for y in np.arange(1.02, 3.0, 0.02):
        slam.move(np.array([9.4, y, np.pi / 2]))
    for x in np.arange(9.38, 0.5, -0.02):
        slam.move(np.array([x, 3.0, np.pi]))
    # The corridors are 2 m apart (within range) but a wall stands between them: only the
    # keyframes round the east bend see each other.
    for old, new in slam.loop_closures:
        assert slam.truth[old][0] > 7.0 and slam.truth[new][0] > 7.0


def test_noise_is_seeded_and_loop_closures_bound_the_error(tmp_path: Path) -> None:
    world = _corridor_loop(tmp_path)
    settings = SlamSettings(odometry_sigma=(0.05, 0.02))
    runs = []
    for seed in (3, 3, 4):
        slam = GridSlam(world, np.array([1.0, 1.0, 0.0]), settings, seed=seed)
        _drive_round(slam, laps=1.5)
        runs.append(slam)
    np.testing.assert_array_equal(runs[0].estimate, runs[1].estimate)
    assert not np.allclose(runs[0].estimate, runs[2].estimate)
    for slam in runs:
        ate, rpe = slam.map_error()
        assert 0.0 < ate < 0.5
        assert 0.0 < rpe < 0.2
        assert slam.optimisations == len(slam.loop_closures) > 0
        # The map is drawn at the estimate: its free cells are (nearly all) free in truth.
        values = slam.grid_values()
        assert np.mean(world.free[values == FREE]) > 0.97
    # Without loop closures (a gap longer than the route), the same noise drifts further.
    open_loop = GridSlam(
        world,
        np.array([1.0, 1.0, 0.0]),
        SlamSettings(odometry_sigma=(0.05, 0.02), loop_min_gap=10**6),
        seed=3,
    )
    _drive_round(open_loop, laps=1.5)
    assert open_loop.loop_closures == []
    assert open_loop.map_error()[0] > runs[0].map_error()[0]


def test_estimated_and_true_pose_are_inverse(tmp_path: Path) -> None:
    world = _corridor_loop(tmp_path)
    slam = GridSlam(world, np.array([1.0, 1.0, 0.0]), SlamSettings(), seed=1)
    _drive_round(slam, laps=0.3)
    true_pose = np.array([5.3, 1.1, 0.2])
    np.testing.assert_allclose(slam.true_pose_of(slam.estimated_pose(true_pose)), true_pose)


def test_bad_settings_are_refused() -> None:
    with pytest.raises(GraphOptError, match='keyframe_spacing'):
        SlamSettings(keyframe_spacing=0.0)
    with pytest.raises(GraphOptError, match='odometry_sigma'):
        SlamSettings(odometry_sigma=(0.1, float('nan')))


def test_a_map_drawn_in_a_turned_frame_is_laid_back_on_the_truth(tmp_path: Path) -> None:
    world = _corridor_loop(tmp_path)
    start = np.array([1.0, 1.0, 0.0])
    slam = GridSlam(world, start, SlamSettings(noise=False), seed=0)
    _drive_round(slam)
    reachable = reachable_free(world, start, 0.2)
    exact = coverage(slam.grid_values(), reachable)
    rotation, translation = slam.map_alignment()
    np.testing.assert_allclose(rotation, np.eye(2), atol=1e-9)
    np.testing.assert_allclose(translation, [0.0, 0.0], atol=1e-9)
    # The whole estimate turned by 0.06 rad about the start: a heading drift that loop
    # closures, all consistent with it, would not undo.
    turn = se2_to_matrix(np.array([[1.0, 1.0, 0.06]]))[0] @ homogeneous_inverse(
        se2_to_matrix(start[None])[0]
    )
    slam.estimate = turn @ slam.estimate
    turned = slam.grid_values()
    rotation, translation = slam.map_alignment()
    np.testing.assert_allclose(rotation, turn[:2, :2].T, atol=1e-9)
    moved = moved_values(turned, world.resolution, world.origin, rotation, translation)
    # Turned, the map misses 7% of the truth (0.925); laid back, what it still misses is the
    # cell at each wall that a turned grid draws a cell off (0.975).
    assert coverage(turned, reachable) < exact - 0.05
    assert coverage(moved, reachable) > coverage(turned, reachable) + 0.04
    assert coverage(moved, reachable) >= exact - 0.03
