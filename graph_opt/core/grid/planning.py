"""Paths over an occupancy grid: inflation by the robot radius, one-source all-targets paths.

The grid is an ``int8`` array in nav_msgs/OccupancyGrid's convention, row-major with row 0 at
the origin (``grid[row, col]``, ``row`` along the map's y, ``col`` along its x): ``-1`` unknown,
``0..100`` the probability of occupancy. A cell is *free* when ``0 <= value <
occupied_threshold``, *occupied* when ``value >= occupied_threshold``.

The API, in the order a planner uses it (this is what the explorer and the grid world's
simulated robot both call, so the robot drives what the explorer planned, as nav2 would)::

    geometry = GridGeometry(resolution=0.05, origin_x=-10.0, origin_y=-10.0, shape=grid.shape)
    traversable = inflate(grid, geometry, robot_radius=0.2, occupied_threshold=65)
    field = plan_from(traversable, geometry, start_xy=(x, y))   # costs to every cell at once
    cells = field.path_cells(goal_cell)                         # (N, 2) rows, cols; start first
    xy = geometry.cell_to_world(cells)                          # (N, 2) metres, map frame
    waypoints = simplify_path(xy, spacing=0.5)                  # every ~0.5 m, both ends kept
    # or in one call: plan_path(grid, geometry, start_xy, goal_xy, robot_radius=0.2)

Costs come from scikit-image's :class:`skimage.graph.MCP_Geometric` (Dijkstra over the
8-connected cells, a move costing its length: 1 cell straight, sqrt(2) diagonal, times
``resolution``), so :attr:`PathField.costs` is the path length in metres to every cell, inf
where it cannot be reached; the test checks it against :func:`scipy.sparse.csgraph.dijkstra`
on the same graph.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from graph_opt.core.base.errors import GraphOptError

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: nav2 costmap's and map_server's default: values at or above it are occupied.
DEFAULT_OCCUPIED_THRESHOLD = 65


class GridError(GraphOptError):
    """A grid, a point or a parameter given to the grid functions is not usable."""


@dataclass(frozen=True)
class GridGeometry:
    """Where a grid lies in the map frame: cell size, origin pose and shape.

    Parameters
    ----------
    resolution
        Cell edge [m], > 0 (OccupancyGrid's ``info.resolution``).
    origin_x, origin_y, origin_yaw
        The pose of cell ``(0, 0)``'s outer corner in the map frame (``info.origin``; only its
        yaw is taken from the orientation, as map_server writes it).
    shape
        ``(rows, cols)`` = ``(info.height, info.width)``.

    Notes
    -----
    Cell ``(row, col)`` has its centre at
    ``origin + R(yaw) @ ((col + 0.5) * resolution, (row + 0.5) * resolution)``.
    """

    resolution: float
    origin_x: float
    origin_y: float
    shape: tuple[int, int]
    origin_yaw: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution) and self.resolution > 0.0):
            raise GridError(f'resolution must be finite and > 0, got {self.resolution!r}')
        if len(self.shape) != 2 or min(self.shape) < 1:
            raise GridError(f'shape must be (rows, cols), both >= 1, got {self.shape!r}')
        for name in ('origin_x', 'origin_y', 'origin_yaw'):
            if not math.isfinite(getattr(self, name)):
                raise GridError(f'{name} must be finite, got {getattr(self, name)!r}')

    def cell_to_world(self, cells: npt.ArrayLike) -> FloatArray:
        """Centres of cells ``(N, 2)`` of ``(row, col)`` in the map frame, ``(N, 2)`` of x, y."""
        rc = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
        local_x = (rc[:, 1] + 0.5) * self.resolution
        local_y = (rc[:, 0] + 0.5) * self.resolution
        c, s = math.cos(self.origin_yaw), math.sin(self.origin_yaw)
        return np.column_stack(
            (self.origin_x + c * local_x - s * local_y, self.origin_y + s * local_x + c * local_y)
        )

    def world_to_cell(self, xy: npt.ArrayLike) -> IntArray:
        """Cells ``(N, 2)`` of ``(row, col)`` holding points ``(N, 2)`` of x, y (maybe outside)."""
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        dx, dy = p[:, 0] - self.origin_x, p[:, 1] - self.origin_y
        c, s = math.cos(self.origin_yaw), math.sin(self.origin_yaw)
        col = np.floor((c * dx + s * dy) / self.resolution)
        row = np.floor((-s * dx + c * dy) / self.resolution)
        return np.column_stack((row, col)).astype(np.int64)

    def window(self, row: int, col: int, shape: tuple[int, int]) -> GridGeometry:
        """The geometry of the sub-grid of ``shape`` whose cell ``(0, 0)`` is ``(row, col)``."""
        c, s = math.cos(self.origin_yaw), math.sin(self.origin_yaw)
        dx, dy = col * self.resolution, row * self.resolution
        return GridGeometry(
            self.resolution,
            self.origin_x + c * dx - s * dy,
            self.origin_y + s * dx + c * dy,
            shape,
            self.origin_yaw,
        )

    def contains(self, cells: npt.ArrayLike) -> BoolArray:
        """Whether each cell ``(N, 2)`` lies inside the grid."""
        rc = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        rows, cols = self.shape
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)
        return np.asarray(inside, dtype=np.bool_)


def check_grid(grid: npt.ArrayLike, geometry: GridGeometry | None = None) -> npt.NDArray[np.int8]:
    """The grid as a 2-D ``int8`` array with values in ``-1..100``; raises :class:`GridError`."""
    array = np.asarray(grid)
    if array.ndim != 2 or array.size == 0:
        raise GridError(f'the grid must be a non-empty 2-D array, got shape {array.shape}')
    if geometry is not None and tuple(array.shape) != tuple(geometry.shape):
        raise GridError(f'grid shape {array.shape} differs from geometry {geometry.shape}')
    if array.dtype.kind not in 'iu':
        raise GridError(f'the grid must hold integers, got dtype {array.dtype}')
    low, high = int(array.min()), int(array.max())
    if low < -1 or high > 100:
        raise GridError(f'grid values must be -1 (unknown) or 0..100, got {low}..{high}')
    return array.astype(np.int8, copy=False)


def _check_threshold(occupied_threshold: int) -> None:
    if not 1 <= occupied_threshold <= 100:
        raise GridError(f'occupied_threshold must be in 1..100, got {occupied_threshold}')


def free_mask(
    grid: npt.ArrayLike, occupied_threshold: int = DEFAULT_OCCUPIED_THRESHOLD
) -> BoolArray:
    """Free cells: known (``>= 0``) and below ``occupied_threshold``."""
    _check_threshold(occupied_threshold)
    array = check_grid(grid)
    return np.asarray((array >= 0) & (array < occupied_threshold), dtype=np.bool_)


def occupied_mask(
    grid: npt.ArrayLike, occupied_threshold: int = DEFAULT_OCCUPIED_THRESHOLD
) -> BoolArray:
    """Occupied cells: ``value >= occupied_threshold``."""
    _check_threshold(occupied_threshold)
    return np.asarray(check_grid(grid) >= occupied_threshold, dtype=np.bool_)


def inflate(
    grid: npt.ArrayLike,
    geometry: GridGeometry,
    robot_radius: float,
    occupied_threshold: int = DEFAULT_OCCUPIED_THRESHOLD,
) -> BoolArray:
    """Traversable cells: free, with their centre farther than ``robot_radius`` from any obstacle.

    Parameters
    ----------
    grid
        The occupancy grid (``int8``, ``-1`` unknown, ``0..100``).
    geometry
        Its :class:`GridGeometry` (the resolution scales the distances).
    robot_radius
        [m], >= 0. A cell is blocked when the Euclidean distance between its centre and the
        nearest occupied cell's centre is at most ``robot_radius`` (nav2's inscribed radius).
    occupied_threshold
        Values at or above it are obstacles.

    Returns
    -------
    numpy.ndarray
        Boolean ``(rows, cols)``; unknown cells are never traversable (the robot plans over
        known free space; frontiers are free cells at its edge).

    Notes
    -----
    One :func:`scipy.ndimage.distance_transform_edt` of the non-occupied cells, with
    ``sampling = resolution``. A grid without obstacles is all its free cells.
    """
    if not (math.isfinite(robot_radius) and robot_radius >= 0.0):
        raise GridError(f'robot_radius must be finite and >= 0, got {robot_radius!r}')
    array = check_grid(grid, geometry)
    free = free_mask(array, occupied_threshold)
    occupied = array >= occupied_threshold
    if not occupied.any():
        return free
    clearance = ndimage.distance_transform_edt(~occupied, sampling=geometry.resolution)
    return np.asarray(free & (clearance > robot_radius), dtype=np.bool_)


@dataclass
class PathField:
    """Shortest paths from one start cell to every cell of a traversable mask.

    Attributes
    ----------
    geometry
        The grid's geometry.
    start
        The start cell ``(row, col)`` (after :func:`plan_from` moved it onto traversable space).
    costs
        ``(rows, cols)`` path length [m] from ``start`` to each cell; ``inf`` where unreachable.
    start_offset
        [m] how far the start cell was moved from the cell holding the given start point (0
        when that cell was traversable).
    """

    geometry: GridGeometry
    start: tuple[int, int]
    costs: FloatArray
    start_offset: float
    _mcp: object = field(repr=False)
    #: ``(row, col)`` of the planned window's first cell in the grid (see :meth:`embedded`).
    _window: tuple[int, int] = (0, 0)

    def embedded(self, geometry: GridGeometry, row: int, col: int) -> PathField:
        """This field, planned on the window of ``geometry`` starting at ``(row, col)``, as a
        field of the whole grid (cells outside the window unreachable)."""
        costs = np.full(geometry.shape, np.inf)
        rows, cols = self.costs.shape
        costs[row : row + rows, col : col + cols] = self.costs
        start = (self.start[0] + row, self.start[1] + col)
        window = (self._window[0] + row, self._window[1] + col)
        return PathField(geometry, start, costs, self.start_offset, self._mcp, window)

    def reachable(self, cells: npt.ArrayLike) -> BoolArray:
        """Whether each cell ``(N, 2)`` is inside the grid and reachable from the start."""
        rc = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        out = np.zeros(len(rc), dtype=np.bool_)
        inside = self.geometry.contains(rc)
        out[inside] = np.isfinite(self.costs[rc[inside, 0], rc[inside, 1]])
        return out

    def distance(self, cell: Sequence[int]) -> float:
        """Path length [m] from the start to ``cell``; ``inf`` if unreachable or outside."""
        rc = np.asarray(cell, dtype=np.int64).reshape(1, 2)
        if not self.geometry.contains(rc)[0]:
            return math.inf
        return float(self.costs[rc[0, 0], rc[0, 1]])

    def path_cells(self, cell: Sequence[int]) -> IntArray:
        """The cells ``(N, 2)`` of a shortest path from the start to ``cell``, start first.

        Raises
        ------
        GridError
            If ``cell`` is outside the grid or unreachable.
        """
        goal = (int(cell[0]), int(cell[1]))
        if not math.isfinite(self.distance(goal)):
            raise GridError(f'cell {goal} is not reachable from {self.start}')
        local = (goal[0] - self._window[0], goal[1] - self._window[1])
        steps = self._mcp.traceback(local)  # type: ignore[attr-defined]
        return np.asarray(steps, dtype=np.int64).reshape(-1, 2) + np.asarray(self._window)


def nearest_traversable(
    traversable: BoolArray, cell: Sequence[int], max_distance_cells: float
) -> tuple[int, int] | None:
    """The traversable cell nearest ``cell`` within ``max_distance_cells``, or ``None``."""
    rows, cols = traversable.shape
    r, c = int(cell[0]), int(cell[1])
    if 0 <= r < rows and 0 <= c < cols and traversable[r, c]:
        return r, c
    if not traversable.any():
        return None
    reach = int(math.ceil(max_distance_cells))
    r0, r1 = max(0, r - reach), min(rows, r + reach + 1)
    c0, c1 = max(0, c - reach), min(cols, c + reach + 1)
    if r0 >= r1 or c0 >= c1:
        return None
    window = traversable[r0:r1, c0:c1]
    found = np.argwhere(window)
    if len(found) == 0:
        return None
    found = found + (r0, c0)
    d = np.hypot(found[:, 0] - r, found[:, 1] - c)
    best = int(np.argmin(d))
    if d[best] > max_distance_cells:
        return None
    return int(found[best, 0]), int(found[best, 1])


def plan_from(
    traversable: BoolArray,
    geometry: GridGeometry,
    start_xy: Sequence[float],
    start_tolerance: float = 0.5,
) -> PathField:
    """Shortest paths from the robot's position to every traversable cell at once.

    Parameters
    ----------
    traversable
        From :func:`inflate`.
    geometry
        The grid's geometry.
    start_xy
        The robot's position ``(x, y)`` [m] in the map frame.
    start_tolerance
        [m] when the robot's cell is not traversable (it stands within the inflation of a wall,
        or on a cell the map calls unknown), the nearest traversable cell within this distance
        is the start, as nav2's planners tolerate a start in the inflation.

    Returns
    -------
    PathField
        Costs to every cell and the traceback to any of them.

    Raises
    ------
    GridError
        If no traversable cell lies within ``start_tolerance`` of the start.

    Notes
    -----
    :class:`skimage.graph.MCP_Geometric` over costs 1 on traversable cells and ``inf``
    elsewhere (impassable), 8-connected, ``sampling = (resolution, resolution)``: a move costs
    its length in metres (Dijkstra, one source, every target).
    """
    from skimage.graph import MCP_Geometric

    mask = np.asarray(traversable, dtype=np.bool_)
    if mask.shape != tuple(geometry.shape):
        raise GridError(f'traversable shape {mask.shape} differs from geometry {geometry.shape}')
    if not (len(start_xy) == 2 and all(math.isfinite(float(v)) for v in start_xy)):
        raise GridError(f'the start must be two finite coordinates, got {start_xy!r}')
    cell = geometry.world_to_cell([start_xy])[0]
    start = nearest_traversable(mask, cell, start_tolerance / geometry.resolution)
    if start is None:
        raise GridError(
            f'no traversable cell within {start_tolerance} m of the start '
            f'({float(start_xy[0]):.3f}, {float(start_xy[1]):.3f})'
        )
    offset = math.hypot(start[0] - cell[0], start[1] - cell[1]) * geometry.resolution
    costs = np.where(mask, 1.0, np.inf)
    mcp = MCP_Geometric(costs, fully_connected=True, sampling=(geometry.resolution,) * 2)
    cumulative, _ = mcp.find_costs([start])
    cumulative = np.asarray(cumulative, dtype=np.float64)
    cumulative[~mask] = np.inf
    return PathField(geometry, start, cumulative, offset, mcp)


def path_length(xy: npt.ArrayLike) -> float:
    """Length [m] of a polyline ``(N, 2)``."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0


def simplify_path(xy: npt.ArrayLike, spacing: float = 0.5) -> FloatArray:
    """Waypoints of a grid path about every ``spacing`` metres along it, both ends kept.

    Parameters
    ----------
    xy
        ``(N, 2)`` points of the path, start first.
    spacing
        [m] > 0: a point is kept each time the arc length passes a multiple of it.

    Returns
    -------
    numpy.ndarray
        ``(M, 2)``, a subset of the points in order: the first, those where the arc length
        first reaches ``k * spacing`` (k = 1, 2, ...), and the last. A path of one point is
        returned as it is.
    """
    if not (math.isfinite(spacing) and spacing > 0.0):
        raise GridError(f'spacing must be finite and > 0, got {spacing!r}')
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(p) <= 2:
        return p.copy()
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))))
    bins = np.floor(arc / spacing + 1e-9).astype(np.int64)
    keep = np.zeros(len(p), dtype=np.bool_)
    keep[0] = keep[-1] = True
    keep[1:] |= bins[1:] != bins[:-1]
    return p[keep]


def plan_path(
    grid: npt.ArrayLike,
    geometry: GridGeometry,
    start_xy: Sequence[float],
    goal_xy: Sequence[float],
    robot_radius: float,
    occupied_threshold: int = DEFAULT_OCCUPIED_THRESHOLD,
    spacing: float = 0.5,
    goal_tolerance: float = 0.5,
) -> FloatArray:
    """A path ``(M, 2)`` [m] from ``start_xy`` to ``goal_xy`` over inflated free space.

    The convenience a simulated robot uses to drive to a ``goal_pose`` as nav2 would: inflate,
    :func:`plan_from`, trace back to the goal's cell (or the nearest traversable cell within
    ``goal_tolerance``), :func:`simplify_path` every ``spacing``; the first point is the start
    cell's centre and the last the goal cell's.

    Raises
    ------
    GridError
        If the start or the goal has no traversable cell within its tolerance, or the goal is
        not reachable.
    """
    traversable = inflate(grid, geometry, robot_radius, occupied_threshold)
    path_field = plan_from(traversable, geometry, start_xy)
    goal_cell = geometry.world_to_cell([goal_xy])[0]
    goal = nearest_traversable(traversable, goal_cell, goal_tolerance / geometry.resolution)
    if goal is None or not math.isfinite(path_field.distance(goal)):
        raise GridError(
            f'goal ({float(goal_xy[0]):.3f}, {float(goal_xy[1]):.3f}) is not reachable from '
            f'({float(start_xy[0]):.3f}, {float(start_xy[1]):.3f})'
        )
    cells = path_field.path_cells(goal)
    return simplify_path(geometry.cell_to_world(cells), spacing)
