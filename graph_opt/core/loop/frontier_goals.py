"""The explorer's numerics: candidate paths to the frontiers, the blacklist, progress to a goal.

:func:`plan_candidates` turns an occupancy grid and the robot's position into one candidate per
reachable frontier (:mod:`graph_opt.core.grid.frontiers`), each a path of waypoints from the
robot to the frontier's goal (:mod:`graph_opt.core.grid.planning`); these are the paths the
explorer sends to ``utility_server`` as one batch and among which
:func:`~graph_opt.core.loop.goal_rule.choose_goal` picks. :class:`ProgressMonitor` is
explore_lite's ``progress_timeout``: a goal to which the robot has not come closer by
``min_progress`` for ``timeout`` seconds is given up (blacklisted); closer along the path it
drives when it has one, as nav2's ``distance_remaining``. :class:`Blacklist` holds the goals
given up, and gives each one back (at most ``retries`` times) when nothing else is left to
explore and the map has changed since it was given up.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from graph_opt.core.grid.frontiers import Frontier, find_frontiers, frontier_mask, near_any
from graph_opt.core.grid.planning import (
    DEFAULT_OCCUPIED_THRESHOLD,
    FloatArray,
    GridGeometry,
    PathField,
    simplify_path,
)
from graph_opt.core.loop.goal_rule import DEFAULT_WEIGHTS, RuleWeights, baseline_costs


@dataclass(frozen=True)
class PlanSettings:
    """How frontiers and their paths are found (the explorer's parameters of the same names).

    Attributes
    ----------
    robot_radius
        [m] inflation of obstacles.
    occupied_threshold
        Grid values at or above it are obstacles.
    min_frontier_size
        [m] smaller frontiers are ignored (explore_lite's ``min_frontier_size``).
    goal_radius
        [m] a frontier's goal lies within this of it (see
        :func:`~graph_opt.core.grid.frontiers.assign_goals`).
    path_spacing
        [m] between waypoints of a candidate path.
    blacklist_radius
        [m] a frontier whose goal lies within this of a blacklisted goal is skipped.
    min_goal_distance
        [m] a goal this close to the robot counts as reached: such a frontier is returned in
        ``at_robot`` (the robot stands there and its sensor has not cleared it), not as a
        candidate.
    max_candidates
        At most this many candidates, those of lowest baseline cost (``utility_server``'s
        ``max_candidates`` refuses larger batches).
    start_tolerance
        [m] how far the start may be moved onto traversable space.
    """

    robot_radius: float = 0.2
    occupied_threshold: int = DEFAULT_OCCUPIED_THRESHOLD
    min_frontier_size: float = 0.75
    goal_radius: float = 0.4
    path_spacing: float = 0.5
    blacklist_radius: float = 0.5
    min_goal_distance: float = 0.5
    max_candidates: int = 100
    start_tolerance: float = 0.5


#: The default :class:`PlanSettings`.
DEFAULT_PLAN = PlanSettings()


@dataclass(frozen=True, eq=False)
class FrontierCandidate:
    """One reachable frontier and the path to its goal.

    Attributes
    ----------
    frontier
        The frontier (size, centroid, goal).
    path
        ``(M, 2)`` waypoints [m], the robot's position first, the goal last; ``M >= 2``.
    distance
        [m] the grid path's length from the start cell to the goal (the rule's distance).
    """

    frontier: Frontier
    path: FloatArray
    distance: float

    @property
    def goal(self) -> FloatArray:
        """``(2,)`` the goal [m]."""
        return self.path[-1]

    @property
    def size(self) -> float:
        """[m] the frontier's size."""
        return self.frontier.size


@dataclass(eq=False)
class CandidatePlan:
    """What :func:`plan_candidates` found.

    Attributes
    ----------
    candidates
        Reachable, not blacklisted frontiers with their paths (at most ``max_candidates``).
    frontiers
        Every frontier found (reachable or not).
    blacklisted
        Frontiers skipped because their goal is near a blacklisted one.
    at_robot
        Goals of frontiers within ``min_goal_distance`` of the robot.
    dropped
        Reachable frontiers left out over ``max_candidates``.
    field
        The paths from the robot.
    """

    candidates: list[FrontierCandidate]
    frontiers: list[Frontier]
    blacklisted: list[Frontier] = field(default_factory=list)
    at_robot: list[FloatArray] = field(default_factory=list)
    dropped: int = 0
    field: PathField | None = None


def plan_candidates(
    grid: npt.ArrayLike,
    geometry: GridGeometry,
    robot_xy: Sequence[float],
    settings: PlanSettings = DEFAULT_PLAN,
    blacklist: Sequence[Sequence[float]] = (),
    weights: RuleWeights = DEFAULT_WEIGHTS,
) -> CandidatePlan:
    """One candidate path per reachable frontier, from the robot to the frontier's goal.

    Parameters
    ----------
    grid, geometry
        The occupancy grid (OccupancyGrid values) and where it lies.
    robot_xy
        The robot's position [m], map frame.
    settings
        :class:`PlanSettings`.
    blacklist
        Goals given up before (``(k, 2)`` [m]).
    weights
        For ranking when more than ``max_candidates`` frontiers are reachable (baseline cost).

    Returns
    -------
    CandidatePlan

    Raises
    ------
    GridError
        If the robot's position has no traversable cell within ``start_tolerance``.

    Notes
    -----
    Each path is the grid path from the start cell (the robot's, or the nearest traversable
    one) to the goal cell, its cell centres thinned to about every ``path_spacing`` metres, with
    the robot's exact position put first when it is not the start cell's centre.
    """
    robot = np.asarray(robot_xy, dtype=np.float64).reshape(2)
    frontiers, path_field = find_frontiers(
        grid,
        geometry,
        (float(robot[0]), float(robot[1])),
        settings.robot_radius,
        settings.occupied_threshold,
        settings.min_frontier_size,
        settings.goal_radius,
        settings.start_tolerance,
    )
    plan = CandidatePlan([], frontiers, field=path_field)
    reachable = [f for f in frontiers if f.reachable]
    if not reachable:
        return plan
    goals = np.array([f.goal for f in reachable], dtype=np.float64).reshape(-1, 2)
    banned = near_any(goals, blacklist, settings.blacklist_radius)
    near = np.hypot(*(goals - robot).T) <= settings.min_goal_distance
    kept = []
    for f, is_banned, is_near in zip(reachable, banned, near, strict=True):
        if is_banned:
            plan.blacklisted.append(f)
        elif is_near:
            assert f.goal is not None
            plan.at_robot.append(np.asarray(f.goal, dtype=np.float64))
        else:
            kept.append(f)
    if len(kept) > settings.max_candidates:
        costs = baseline_costs([f.distance for f in kept], [f.size for f in kept], weights)
        order = np.argsort(costs, kind='stable')[: settings.max_candidates]
        plan.dropped = len(kept) - settings.max_candidates
        kept = [kept[i] for i in sorted(order.tolist())]
    for f in kept:
        assert f.goal_cell is not None
        xy = geometry.cell_to_world(path_field.path_cells(f.goal_cell))
        if float(np.hypot(*(xy[0] - robot))) > 1e-9:
            xy = np.vstack([robot, xy])
        path = simplify_path(xy, settings.path_spacing)
        if len(path) < 2:
            path = np.vstack([robot, xy[-1]])
        plan.candidates.append(FrontierCandidate(f, path, f.distance))
    return plan


def goal_on_frontier(
    grid: npt.ArrayLike,
    geometry: GridGeometry,
    goal_xy: Sequence[float],
    radius: float,
    occupied_threshold: int = DEFAULT_OCCUPIED_THRESHOLD,
) -> bool:
    """Whether a frontier cell lies within ``radius`` of ``goal_xy`` (the goal is still worth
    driving to); a goal outside the grid is not."""
    mask = frontier_mask(grid, occupied_threshold)
    cell = geometry.world_to_cell([goal_xy])[0]
    reach = int(math.ceil(radius / geometry.resolution))
    rows, cols = mask.shape
    r0, r1 = max(0, cell[0] - reach), min(rows, cell[0] + reach + 1)
    c0, c1 = max(0, cell[1] - reach), min(cols, cell[1] + reach + 1)
    if r0 >= r1 or c0 >= c1:
        return False
    found = np.argwhere(mask[r0:r1, c0:c1]) + (r0, c0)
    if len(found) == 0:
        return False
    centres = geometry.cell_to_world(found)
    goal = np.asarray(goal_xy, dtype=np.float64).reshape(2)
    return bool((np.hypot(*(centres - goal).T) <= radius + 1e-9).any())


class Blacklist:
    """Goals given up, each retried at most ``retries`` times after the map has changed.

    explore_lite keeps a goal it gave up for good. But a goal is given up for what the robot
    met on the way (a planner that failed on the map of that moment, a door a drifting map
    drew shut, a path that first leads away from the goal), and the map it failed on is
    redrawn after every loop closure. So, when only blacklisted frontiers are left
    (:meth:`release`), a goal given up on an older map than the current one goes back on
    trial; given up again (:meth:`add` near it) it counts one more try.

    Parameters
    ----------
    retries
        >= 0: how often a goal may be given back (0: never, explore_lite's behaviour).
    radius
        [m] a goal within this of an entry is that entry (the explorer's ``blacklist_radius``).
    """

    def __init__(self, retries: int = 1, radius: float = 0.5) -> None:
        self.retries = retries
        self.radius = radius
        #: ``[x, y, map_version, tries, active]`` per goal ever given up.
        self._entries: list[list[float]] = []
        #: Blacklistings in all (a goal given up again counts again).
        self.given_up = 0

    def __len__(self) -> int:
        """Goals blacklisted now."""
        return sum(1 for e in self._entries if e[4])

    @property
    def points(self) -> list[tuple[float, float]]:
        """``(x, y)`` of the goals blacklisted now."""
        return [(e[0], e[1]) for e in self._entries if e[4]]

    def _near(self, goal: Sequence[float]) -> list[float] | None:
        for entry in self._entries:
            if math.hypot(entry[0] - goal[0], entry[1] - goal[1]) <= self.radius:
                return entry
        return None

    def add(self, goal: Sequence[float], map_version: int) -> None:
        """Give up ``goal`` ``(x, y)`` on map ``map_version`` (a count of maps received)."""
        self.given_up += 1
        entry = self._near(goal)
        if entry is not None and not entry[4]:
            entry[:3], entry[4] = [float(goal[0]), float(goal[1]), map_version], 1.0
            return
        self._entries.append([float(goal[0]), float(goal[1]), map_version, 0.0, 1.0])

    def release(self, goals: Sequence[Sequence[float]], map_version: int) -> int:
        """Give back the blacklisted goals within ``radius`` of ``goals`` that were given up
        before ``map_version`` and have a try left; how many were given back."""
        released = 0
        for goal in goals:
            for entry in self._entries:
                if (
                    entry[4]
                    and entry[2] < map_version
                    and entry[3] < self.retries
                    and math.hypot(entry[0] - goal[0], entry[1] - goal[1]) <= self.radius
                ):
                    entry[3] += 1
                    entry[4] = 0.0
                    released += 1
        return released


def remaining_length(path: FloatArray, robot_xy: Sequence[float]) -> float:
    """[m] from ``robot_xy`` to the end of ``path`` ``(M, 2)`` along it: to the path's nearest
    segment, then along the path (nav2's ``distance_remaining``).

    Examples
    --------
    >>> path = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0]])
    >>> float(remaining_length(path, (1.0, 1.0)))
    7.0
    """
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    robot = np.asarray(robot_xy, dtype=np.float64).reshape(2)
    if len(p) < 2:
        return float(np.hypot(*(robot - p[-1])))
    a, b = p[:-1], p[1:]
    d = b - a
    lengths = np.hypot(*d.T)
    t = np.clip(((robot - a) * d).sum(axis=1) / np.maximum(lengths**2, 1e-18), 0.0, 1.0)
    off = np.hypot(*(a + t[:, None] * d - robot).T)
    after = np.concatenate((np.cumsum(lengths[::-1])[::-1][1:], [0.0]))
    along = off + (1.0 - t) * lengths + after
    return float(along[int(np.argmin(off))])


class ProgressMonitor:
    """explore_lite's ``progress_timeout``: is the robot still getting closer to its goal?

    Parameters
    ----------
    timeout
        [s] > 0: the goal is given up when the robot has not come ``min_progress`` closer to
        it (along its path when it has one, else in a straight line) for this long.
    min_progress
        [m] >= 0: how much closer counts as progress.
    tolerance
        [m] within this of the goal it is reached.
    """

    REACHED = 'reached'
    PROGRESS = 'progress'
    STALLED = 'stalled'
    WAITING = 'waiting'

    def __init__(self, timeout: float, min_progress: float, tolerance: float) -> None:
        self.timeout = timeout
        self.min_progress = min_progress
        self.tolerance = tolerance
        self.goal: FloatArray | None = None
        self.path: FloatArray | None = None
        self._best = math.inf
        self._since = 0.0

    def start(self, goal: Sequence[float], now: float, path: FloatArray | None = None) -> None:
        """A new goal at time ``now`` [s]; with ``path`` (``(M, 2)``, ending at the goal),
        progress is measured along it (:func:`remaining_length`), else in a straight line."""
        self.goal = np.asarray(goal, dtype=np.float64).reshape(2)
        self.path = None if path is None else np.asarray(path, dtype=np.float64).reshape(-1, 2)
        self._best = math.inf
        self._since = now

    def clear(self) -> None:
        """No goal."""
        self.goal = None

    def pause(self, now: float) -> None:
        """Time does not count against the goal while paused: restart the clock at ``now``."""
        self._since = now

    def update(self, robot_xy: Sequence[float], now: float) -> str:
        """``REACHED``, ``PROGRESS``, ``STALLED`` (no progress for ``timeout``) or ``WAITING``
        (no goal)."""
        if self.goal is None:
            return self.WAITING
        distance = float(np.hypot(*(np.asarray(robot_xy, dtype=np.float64) - self.goal)))
        if distance <= self.tolerance:
            return self.REACHED
        if self.path is not None:
            distance = remaining_length(self.path, robot_xy)
        if distance < self._best - self.min_progress or not math.isfinite(self._best):
            self._best = distance
            self._since = now
            return self.PROGRESS
        if now - self._since > self.timeout:
            return self.STALLED
        return self.PROGRESS
