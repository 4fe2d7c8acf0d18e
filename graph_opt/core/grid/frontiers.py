"""Frontiers of an occupancy grid: free cells next to unknown ones, clustered, each with a goal.

A *frontier cell* is a free cell (``0 <= value < occupied_threshold``) with an unknown cell
(``-1``) among its four neighbours; frontier cells are clustered into frontiers by
8-connectivity (:func:`scipy.ndimage.label`), and a frontier smaller than ``min_size`` metres
(cells times resolution, explore_lite's measure) is dropped. Each frontier gets its size, its
centroid and a *goal*: the reachable traversable cell (:mod:`graph_opt.core.grid.planning`)
within ``goal_radius`` of the frontier that lies nearest its centroid (explore_lite drives to
the centroid itself, which on a curved frontier can lie in unknown or occupied space), with the
path length to it.

Usage::

    frontiers, field = find_frontiers(grid, geometry, robot_xy, robot_radius=0.2)
    for f in frontiers:
        if f.reachable:
            xy = geometry.cell_to_world(field.path_cells(f.goal_cell))
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from graph_opt.core.grid.planning import (
    DEFAULT_OCCUPIED_THRESHOLD,
    BoolArray,
    FloatArray,
    GridError,
    GridGeometry,
    IntArray,
    PathField,
    check_grid,
    free_mask,
    inflate,
    plan_from,
)

_FOUR = ndimage.generate_binary_structure(2, 1)
_EIGHT = ndimage.generate_binary_structure(2, 2)


@dataclass(frozen=True)
class Frontier:
    """One frontier: its cells, size, centroid and (once :func:`assign_goals` ran) its goal.

    Attributes
    ----------
    label
        Its label in the clustering, from 1; frontiers are listed by label.
    cells
        ``(K, 2)`` frontier cells ``(row, col)``.
    size
        [m] ``K * resolution`` (explore_lite's frontier size).
    centroid
        ``(2,)`` mean of the cells' centres [m], map frame.
    goal_cell
        The goal cell ``(row, col)``, or ``None`` when no reachable cell lies within the goal
        radius.
    goal
        ``(2,)`` the goal cell's centre [m], or ``None``.
    distance
        [m] path length from the robot to the goal; ``inf`` when unreachable.
    """

    label: int
    cells: IntArray
    size: float
    centroid: FloatArray
    goal_cell: tuple[int, int] | None = None
    goal: FloatArray | None = None
    distance: float = math.inf

    @property
    def reachable(self) -> bool:
        """Whether the frontier has a reachable goal."""
        return self.goal_cell is not None and math.isfinite(self.distance)


def frontier_mask(
    grid: npt.ArrayLike, occupied_threshold: int = DEFAULT_OCCUPIED_THRESHOLD
) -> BoolArray:
    """Free cells with an unknown 4-neighbour (cells beyond the grid's edge are not unknown)."""
    array = check_grid(grid)
    free = free_mask(array, occupied_threshold)
    unknown = array < 0
    near_unknown = ndimage.binary_dilation(unknown, structure=_FOUR)
    return np.asarray(free & near_unknown, dtype=np.bool_)


def detect_frontiers(
    grid: npt.ArrayLike,
    geometry: GridGeometry,
    occupied_threshold: int = DEFAULT_OCCUPIED_THRESHOLD,
    min_size: float = 0.5,
) -> tuple[list[Frontier], IntArray]:
    """Frontiers of a grid, without goals.

    Parameters
    ----------
    grid
        The occupancy grid (``int8``, ``-1`` unknown, ``0..100``), shape ``geometry.shape``.
    geometry
        Its geometry.
    occupied_threshold
        Values at or above it are occupied; below, and known, free.
    min_size
        [m] >= 0: frontiers with ``cells * resolution < min_size`` are dropped.

    Returns
    -------
    frontiers
        The frontiers kept, by label.
    labels
        ``(rows, cols)`` the label of each kept frontier's cells, 0 elsewhere.
    """
    if not (math.isfinite(min_size) and min_size >= 0.0):
        raise GridError(f'min_size must be finite and >= 0, got {min_size!r}')
    array = check_grid(grid, geometry)
    mask = frontier_mask(array, occupied_threshold)
    labels, count = ndimage.label(mask, structure=_EIGHT)
    labels = np.asarray(labels, dtype=np.int64)
    if count == 0:
        return [], labels
    cells = np.argwhere(labels > 0)
    order = np.argsort(labels[cells[:, 0], cells[:, 1]], kind='stable')
    cells = cells[order]
    groups = np.split(cells, np.cumsum(np.bincount(labels[cells[:, 0], cells[:, 1]])[1:])[:-1])
    frontiers: list[Frontier] = []
    kept = np.zeros(count + 1, dtype=np.bool_)
    for label, group in enumerate(groups, start=1):
        size = len(group) * geometry.resolution
        if size + 1e-12 < min_size:
            continue
        kept[label] = True
        centroid = geometry.cell_to_world(group).mean(axis=0)
        frontiers.append(Frontier(label, group, size, centroid))
    labels = np.where(kept[labels], labels, 0)
    return frontiers, labels


def assign_goals(
    frontiers: Sequence[Frontier],
    labels: IntArray,
    field: PathField,
    goal_radius: float,
) -> list[Frontier]:
    """Give each frontier its goal: the reachable cell within ``goal_radius`` nearest its centroid.

    Parameters
    ----------
    frontiers, labels
        From :func:`detect_frontiers`.
    field
        Paths from the robot (:func:`~graph_opt.core.grid.planning.plan_from`).
    goal_radius
        [m] >= 0: a goal is a reachable cell at most this far (centre to centre) from a cell of
        the frontier, and nearer to it than to any other frontier; 0 allows only the frontier's
        own cells.

    Returns
    -------
    list of Frontier
        The same frontiers, in order, with ``goal_cell``, ``goal`` and ``distance`` set (left
        ``None`` / ``inf`` for a frontier with no reachable cell in reach).
    """
    if not (math.isfinite(goal_radius) and goal_radius >= 0.0):
        raise GridError(f'goal_radius must be finite and >= 0, got {goal_radius!r}')
    if not frontiers:
        return []
    geometry = field.geometry
    near, nearest = ndimage.distance_transform_edt(
        labels == 0, sampling=geometry.resolution, return_indices=True
    )
    owner = labels[nearest[0], nearest[1]]
    candidates = np.argwhere(np.isfinite(field.costs) & (near <= goal_radius + 1e-9) & (owner > 0))
    if len(candidates) == 0:
        return list(frontiers)
    cand_owner = owner[candidates[:, 0], candidates[:, 1]]
    centroids = np.zeros((int(labels.max()) + 1, 2))
    for f in frontiers:
        centroids[f.label] = f.centroid
    centres = geometry.cell_to_world(candidates)
    off = np.hypot(*(centres - centroids[cand_owner]).T)
    # Equally near cells (to 1e-6 cells) are taken in row, then column order, so that the
    # choice does not depend on rounding in the map frame (or on the window planned in).
    near_first = np.round(off / geometry.resolution, 6)
    order = np.lexsort((candidates[:, 1], candidates[:, 0], near_first, cand_owner))
    first = order[np.concatenate(([True], np.diff(cand_owner[order]) != 0))]
    best = {int(cand_owner[i]): i for i in first}
    out = []
    for f in frontiers:
        i = best.get(f.label)
        if i is None:
            out.append(f)
            continue
        cell = (int(candidates[i, 0]), int(candidates[i, 1]))
        out.append(replace(f, goal_cell=cell, goal=centres[i], distance=field.distance(cell)))
    return out


def find_frontiers(
    grid: npt.ArrayLike,
    geometry: GridGeometry,
    robot_xy: Sequence[float],
    robot_radius: float,
    occupied_threshold: int = DEFAULT_OCCUPIED_THRESHOLD,
    min_size: float = 0.5,
    goal_radius: float | None = None,
    start_tolerance: float = 0.5,
) -> tuple[list[Frontier], PathField]:
    """Frontiers with goals and the paths to them, in one call.

    Works on the :func:`known_window` of the grid (the same answer, sooner while little is
    known). Inflates the grid by ``robot_radius``, plans from ``robot_xy`` to every cell at once
    (:func:`~graph_opt.core.grid.planning.plan_from`), detects the frontiers and assigns their
    goals. ``goal_radius`` defaults to ``robot_radius + 2 * resolution``: a frontier along a
    wall, whose own cells all lie in the inflation, still gets a goal just beside it.

    Returns
    -------
    frontiers
        Every frontier at least ``min_size`` long, by label; check ``reachable``.
    field
        The paths from the robot, for :meth:`~graph_opt.core.grid.planning.PathField.path_cells`.
    """
    array = check_grid(grid, geometry)
    r0, r1, c0, c1 = known_window(array)
    window = geometry.window(r0, c0, (r1 - r0, c1 - c0))
    sub = array[r0:r1, c0:c1]
    traversable = inflate(sub, window, robot_radius, occupied_threshold)
    field = plan_from(traversable, window, robot_xy, start_tolerance)
    frontiers, labels = detect_frontiers(sub, window, occupied_threshold, min_size)
    radius = robot_radius + 2.0 * geometry.resolution if goal_radius is None else goal_radius
    offset = np.array([r0, c0])
    placed = [
        replace(
            f,
            cells=f.cells + offset,
            goal_cell=None if f.goal_cell is None else (f.goal_cell[0] + r0, f.goal_cell[1] + c0),
        )
        for f in assign_goals(frontiers, labels, field, radius)
    ]
    return placed, field.embedded(geometry, r0, c0)


def known_window(grid: npt.NDArray[np.int8]) -> tuple[int, int, int, int]:
    """``(r0, r1, c0, c1)``: the known cells' bounding box and one cell around it, in the grid.

    Frontiers, inflation and paths computed on this window equal those of the whole grid:
    every obstacle and free cell is inside it, and the ring around it is unknown or the grid's
    edge. A grid with no known cell gives the whole grid.
    """
    known = grid >= 0
    rows = np.flatnonzero(known.any(axis=1))
    cols = np.flatnonzero(known.any(axis=0))
    if rows.size == 0:
        return 0, grid.shape[0], 0, grid.shape[1]
    return (
        max(int(rows[0]) - 1, 0),
        min(int(rows[-1]) + 2, grid.shape[0]),
        max(int(cols[0]) - 1, 0),
        min(int(cols[-1]) + 2, grid.shape[1]),
    )


def near_any(points: FloatArray, blacklist: Sequence[Sequence[float]], radius: float) -> BoolArray:
    """Whether each point ``(N, 2)`` lies within ``radius`` of a blacklisted point."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(blacklist, dtype=np.float64).reshape(-1, 2)
    if len(p) == 0 or len(b) == 0:
        return np.zeros(len(p), dtype=np.bool_)
    d = np.hypot(p[:, None, 0] - b[None, :, 0], p[:, None, 1] - b[None, :, 1])
    return np.asarray((d <= radius).any(axis=1), dtype=np.bool_)
