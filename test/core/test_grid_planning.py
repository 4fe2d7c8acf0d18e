"""Grid planning: geometry, inflation, one-source paths checked against scipy's Dijkstra."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from graph_opt.core.grid.planning import (
    GridError,
    GridGeometry,
    inflate,
    nearest_traversable,
    path_length,
    plan_from,
    plan_path,
    simplify_path,
)


def csgraph_costs(
    traversable: np.ndarray, start: tuple[int, int], resolution: float
) -> np.ndarray:
    """Path lengths over the 8-connected traversable cells by scipy.sparse.csgraph.dijkstra."""
    rows, cols = traversable.shape
    index = np.arange(rows * cols).reshape(rows, cols)
    sources, targets, weights = [], [], []
    for dr, dc in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        r0, r1 = max(0, -dr), rows - max(0, dr)
        c0, c1 = max(0, -dc), cols - max(0, dc)
        both = traversable[r0:r1, c0:c1] & traversable[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        sources.append(index[r0:r1, c0:c1][both])
        targets.append(index[r0 + dr : r1 + dr, c0 + dc : c1 + dc][both])
        weights.append(np.full(both.sum(), math.hypot(dr, dc) * resolution))
    s, t, w = (np.concatenate(x) for x in (sources, targets, weights))
    graph = coo_matrix((w, (s, t)), shape=(rows * cols, rows * cols)).tocsr()
    costs = dijkstra(graph, directed=False, indices=index[start])
    costs = costs.reshape(rows, cols)
    costs[~traversable] = np.inf
    return costs


def random_grid(seed: int, shape: tuple[int, int] = (30, 40)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    grid = np.zeros(shape, dtype=np.int8)
    grid[rng.random(shape) < 0.25] = 100
    grid[rng.random(shape) < 0.05] = -1
    return grid


def test_geometry_cells_round_trip_and_yaw() -> None:
    geometry = GridGeometry(0.05, -1.0, 2.0, (10, 20))
    cells = np.array([[0, 0], [3, 7], [9, 19]])
    np.testing.assert_allclose(
        geometry.cell_to_world(cells)[1], [-1.0 + 7.5 * 0.05, 2.0 + 3.5 * 0.05]
    )
    np.testing.assert_array_equal(geometry.world_to_cell(geometry.cell_to_world(cells)), cells)
    turned = GridGeometry(1.0, 0.0, 0.0, (2, 2), origin_yaw=math.pi / 2)
    np.testing.assert_allclose(turned.cell_to_world([[0, 1]]), [[-0.5, 1.5]], atol=1e-12)
    np.testing.assert_array_equal(turned.world_to_cell([[-0.5, 1.5]]), [[0, 1]])
    assert geometry.contains([[-1, 0], [9, 19], [10, 0]]).tolist() == [False, True, False]
    with pytest.raises(GridError, match='resolution'):
        GridGeometry(0.0, 0.0, 0.0, (1, 1))


def test_inflation_blocks_cells_within_the_radius() -> None:
    grid = np.zeros((11, 11), dtype=np.int8)
    grid[5, 5] = 100
    grid[0, 0] = -1
    geometry = GridGeometry(0.1, 0.0, 0.0, grid.shape)
    traversable = inflate(grid, geometry, robot_radius=0.2)
    rows, cols = np.indices(grid.shape)
    within = np.hypot(rows - 5, cols - 5) * 0.1 <= 0.2 + 1e-12
    np.testing.assert_array_equal(traversable, ~within & (grid >= 0))
    assert not traversable[0, 0]  # unknown is never traversable
    # Occupancy 64 is free and 65 occupied at the default threshold.
    grid[5, 5] = 64
    assert inflate(grid, geometry, 0.2).sum() == grid.size - 1
    with pytest.raises(GridError, match='-1 .unknown. or 0..100'):
        inflate(np.full((2, 2), 101, dtype=np.int16), GridGeometry(1, 0, 0, (2, 2)), 0.0)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_costs_equal_scipy_csgraph_dijkstra(seed: int) -> None:
    grid = random_grid(seed)
    geometry = GridGeometry(0.1, 0.0, 0.0, grid.shape)
    traversable = inflate(grid, geometry, 0.0)
    start = tuple(int(v) for v in np.argwhere(traversable)[0])
    field = plan_from(traversable, geometry, geometry.cell_to_world([start])[0])
    assert field.start == start and field.start_offset == 0.0
    want = csgraph_costs(traversable, start, 0.1)
    np.testing.assert_array_equal(np.isfinite(field.costs), np.isfinite(want))
    finite = np.isfinite(want)
    np.testing.assert_allclose(field.costs[finite], want[finite], rtol=1e-12, atol=1e-12)
    # A traced path is 8-connected over traversable cells and as long as its cost.
    far = tuple(int(v) for v in np.argwhere(finite)[np.argmax(want[finite])])
    cells = field.path_cells(far)
    assert tuple(cells[0]) == start and tuple(cells[-1]) == far
    assert np.abs(np.diff(cells, axis=0)).max() == 1
    assert traversable[cells[:, 0], cells[:, 1]].all()
    assert path_length(geometry.cell_to_world(cells)) == pytest.approx(want[far], rel=1e-12)


def test_a_wall_with_a_door_is_gone_around() -> None:
    grid = np.zeros((20, 30), dtype=np.int8)
    grid[:, 15] = 100
    grid[17, 15] = 0
    geometry = GridGeometry(1.0, 0.0, 0.0, grid.shape)
    field = plan_from(inflate(grid, geometry, 0.0), geometry, (0.5, 2.5))
    # From (2, 0) to (2, 29) through the door at (17, 15): 15 diagonal-ish rows each way.
    want = csgraph_costs(inflate(grid, geometry, 0.0), (2, 0), 1.0)[2, 29]
    assert field.distance((2, 29)) == pytest.approx(want)
    assert field.distance((2, 29)) > 29.0
    assert (17, 15) in {tuple(c) for c in field.path_cells((2, 29))}
    closed = grid.copy()
    closed[17, 15] = 100
    cut = plan_from(inflate(closed, geometry, 0.0), geometry, (0.5, 2.5))
    assert math.isinf(cut.distance((2, 29))) and not cut.reachable([[2, 29]])[0]
    with pytest.raises(GridError, match='not reachable'):
        cut.path_cells((2, 29))


def test_start_inside_the_inflation_moves_to_the_nearest_traversable_cell() -> None:
    grid = np.zeros((10, 10), dtype=np.int8)
    grid[:, 0] = 100
    geometry = GridGeometry(0.1, 0.0, 0.0, grid.shape)
    traversable = inflate(grid, geometry, 0.15)  # columns 0 and 1 blocked
    field = plan_from(traversable, geometry, (0.15, 0.55))
    assert field.start == (5, 2) and field.start_offset == pytest.approx(0.1)
    with pytest.raises(GridError, match='no traversable cell within 0.05 m'):
        plan_from(traversable, geometry, (0.05, 0.55), start_tolerance=0.05)
    assert nearest_traversable(traversable, (5, 0), 1.0) is None


def test_simplify_keeps_the_ends_and_a_point_every_spacing() -> None:
    xy = np.column_stack([np.arange(0.0, 2.05, 0.1), np.zeros(21)])
    kept = simplify_path(xy, 0.5)
    np.testing.assert_allclose(kept[:, 0], [0.0, 0.5, 1.0, 1.5, 2.0], atol=1e-12)
    np.testing.assert_array_equal(simplify_path(xy[:1], 0.5), xy[:1])
    with pytest.raises(GridError, match='spacing'):
        simplify_path(xy, 0.0)


def test_plan_path_between_two_points() -> None:
    grid = np.zeros((40, 40), dtype=np.int8)
    grid[10:30, 20] = 100
    geometry = GridGeometry(0.1, 0.0, 0.0, grid.shape)
    path = plan_path(grid, geometry, (0.55, 2.05), (3.55, 2.05), robot_radius=0.2)
    np.testing.assert_allclose(path[0], [0.55, 2.05])
    np.testing.assert_allclose(path[-1], [3.55, 2.05])
    clearance = ndimage.distance_transform_edt(grid < 65) * 0.1
    cells = geometry.world_to_cell(path)
    assert (clearance[cells[:, 0], cells[:, 1]] > 0.2).all()
    assert np.hypot(*np.diff(path, axis=0).T).max() <= 0.5 + 0.15
    with pytest.raises(GridError, match='not reachable'):
        plan_path(grid, geometry, (0.55, 2.05), (2.05, 2.05), robot_radius=0.2, goal_tolerance=0.1)
