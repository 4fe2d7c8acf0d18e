"""A 2-D laser SLAM simulated in a grid world: keyframes, odometry, loop closures, GTSAM, a map.

:class:`GridSlam` is what slam_toolbox does as a robot drives through a
:class:`~graph_opt.core.grid.world.GridMap`, reduced to its graph:

* a **keyframe** every :attr:`SlamSettings.keyframe_spacing` metres of travel (slam_toolbox's
  ``minimum_travel_distance``), each with a lidar scan ray-cast from its true pose
  (:func:`~graph_opt.core.grid.world.cast_rays`);
* an **odometry** edge from the previous keyframe, its measurement the true relative pose
  perturbed by noise drawn from its information
  (:func:`~graph_opt.core.loop.backend.draw_measurements`, seeded);
* a **loop closure** from the new keyframe to the nearest old one (at least
  :attr:`SlamSettings.loop_min_gap` keyframes back) within :attr:`SlamSettings.loop_range` and in
  line of sight in the true map, measured the same way; after each, the whole graph is
  optimised by GTSAM's Levenberg-Marquardt (:func:`~graph_opt.core.loop.backend.optimise`, the
  first keyframe held), as slam_toolbox's Ceres back end does;
* the **map**: every keyframe's scan placed at its *estimated* pose in a
  :class:`~graph_opt.core.grid.world.ScanGrid` (rebuilt after each optimisation), so the grid
  carries the estimate's error as slam_toolbox's does;
* the **map error** of the estimate against the true keyframes
  (:func:`~graph_opt.core.loop.map_error.absolute_trajectory_error`,
  :func:`~graph_opt.core.loop.map_error.relative_pose_error`), and the rigid transform of the
  map frame onto the true frame that the ATE aligns by (:meth:`GridSlam.map_alignment`).

Poses are SE(2) rows ``(x, y, theta)`` in the map frame; the first keyframe's estimate is its
true pose (the map frame is where the robot started, as slam_toolbox's is).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graph_opt.core.base.errors import GraphOptError
from graph_opt.core.graph.lie import homogeneous_inverse, se2_from_matrix, se2_to_matrix
from graph_opt.core.graph.pose_graph import FloatArray, Group, PoseGraph
from graph_opt.core.grid.world import GridMap, ScanGrid, beam_angles, cast_rays
from graph_opt.core.loop.backend import draw_measurements, optimise
from graph_opt.core.loop.map_error import (
    absolute_trajectory_error,
    relative_pose_error,
    umeyama_alignment,
)

#: Cells a keyframe's estimate may move before :meth:`GridSlam.grid_values` places its scan
#: again.
REINTEGRATE_SHIFT = 1.0


@dataclass(frozen=True)
class SlamSettings:
    """The simulated SLAM's sensor, front end and noise.

    Attributes
    ----------
    keyframe_spacing
        Metres of travel between keyframes.
    beams, max_range
        The lidar: beams over 360 degrees, range [m].
    loop_range, loop_min_gap, loop_every
        A loop closure joins keyframes at most ``loop_range`` metres apart (true positions) in
        line of sight, at least ``loop_min_gap`` keyframes apart; after one, the next is
        searched for ``loop_every`` keyframes later (slam_toolbox, too, closes a loop then
        drives on before it searches again).
    odometry_sigma, loop_sigma
        ``(sigma_xy [m], sigma_theta [rad])`` of an odometry edge and of a loop closure; the
        edges' information is ``diag(1/sx^2, 1/sx^2, 1/st^2)``. The defaults, 1 cm and
        0.06 degrees per keyframe, are a scan-matching front end's (slam_toolbox matches each
        scan to the map; wheel odometry alone drifts far more).
    noise
        Draw the measurements' noise (``False``: every measurement exact).
    """

    keyframe_spacing: float = 0.5
    beams: int = 360
    max_range: float = 8.0
    loop_range: float = 3.0
    loop_min_gap: int = 10
    loop_every: int = 4
    odometry_sigma: tuple[float, float] = (0.01, 0.001)
    loop_sigma: tuple[float, float] = (0.02, 0.005)
    noise: bool = True

    def __post_init__(self) -> None:
        positive = {
            'keyframe_spacing': self.keyframe_spacing,
            'max_range': self.max_range,
            'loop_range': self.loop_range,
            **{f'odometry_sigma[{i}]': v for i, v in enumerate(self.odometry_sigma)},
            **{f'loop_sigma[{i}]': v for i, v in enumerate(self.loop_sigma)},
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise GraphOptError(f'SLAM setting {name} must be positive, not {value!r}')
        if self.beams < 1 or self.loop_min_gap < 1 or self.loop_every < 1:
            raise GraphOptError(
                'SLAM settings beams, loop_min_gap and loop_every must be at least 1'
            )


def _information(sigma: tuple[float, float]) -> FloatArray:
    sx, st = sigma
    return np.diag([1.0 / sx**2, 1.0 / sx**2, 1.0 / st**2])


def line_of_sight(world: GridMap, a: FloatArray, b: FloatArray) -> bool:
    """Whether the segment from ``a`` to ``b`` (``(x, y)``) crosses no occupied cell."""
    length = float(np.hypot(*(np.asarray(b[:2]) - np.asarray(a[:2]))))
    count = max(2, int(math.ceil(length / (world.resolution / 4.0))) + 1)
    t = np.linspace(0.0, 1.0, count)[:, None]
    points = np.asarray(a[:2])[None, :] * (1 - t) + np.asarray(b[:2])[None, :] * t
    cells = world.cell_of(points)
    if not world.inside(cells).all():
        return False
    return not bool(world.occupied[cells[:, 0], cells[:, 1]].any())


class GridSlam:
    """A SLAM front and back end over keyframes of a robot driving in ``world``.

    Parameters
    ----------
    world
        The true map (for the lidar and line of sight).
    start
        The robot's true start pose ``(x, y, theta)``: keyframe 0.
    settings
        Sensor, front end and noise.
    seed
        Seed of the measurement noise (``numpy.random.default_rng``).
    """

    def __init__(
        self,
        world: GridMap,
        start: FloatArray,
        settings: SlamSettings | None = None,
        seed: int = 0,
    ) -> None:
        self.world = world
        self.settings = settings if settings is not None else SlamSettings()
        self.angles = beam_angles(self.settings.beams)
        self._rng = np.random.default_rng(seed)
        self.truth: list[FloatArray] = []
        self.estimate = np.empty((0, 3, 3))
        self.scans: list[FloatArray] = []
        self.ends: list[tuple[int, int]] = []
        self.measurements: list[FloatArray] = []
        self.information: list[FloatArray] = []
        self.loop_closures: list[tuple[int, int]] = []
        self.optimisations = 0
        self._travel = 0.0
        self._last_true = np.asarray(start, dtype=np.float64)[:3].copy()
        s = self.settings
        self._grid = ScanGrid(world.shape, world.resolution, world.origin)
        self._integrated: list[FloatArray | None] = []
        self._odometry_information = _information(s.odometry_sigma)
        self._loop_information = _information(s.loop_sigma)
        self._add_keyframe(self._last_true)

    @property
    def keyframe_count(self) -> int:
        """Keyframes so far (the pose graph's vertices)."""
        return len(self.truth)

    def move(self, true_pose: FloatArray) -> bool:
        """The robot is now at ``true_pose``; add a keyframe if it has travelled far enough.

        Returns whether a keyframe was added.
        """
        pose = np.asarray(true_pose, dtype=np.float64)[:3]
        self._travel += float(np.hypot(*(pose[:2] - self._last_true[:2])))
        self._last_true = pose.copy()
        if self._travel + 1e-9 < self.settings.keyframe_spacing:
            return False
        self._travel = 0.0
        self._add_keyframe(pose)
        return True

    def _measure(self, i: int, j: int, information: FloatArray) -> FloatArray:
        truth = se2_to_matrix(np.array([self.truth[i], self.truth[j]]))
        if not self.settings.noise:
            return np.asarray(homogeneous_inverse(truth[0]) @ truth[1], dtype=np.float64)
        ends = np.array([[0, 1]], dtype=np.int64)
        return draw_measurements(Group.SE2, truth, ends, information[None], self._rng)[0]

    def _add_keyframe(self, pose: FloatArray) -> None:
        s = self.settings
        i = len(self.truth)
        self.truth.append(pose.copy())
        self.scans.append(cast_rays(self.world, pose, self.angles, s.max_range))
        self._integrated.append(None)
        if i == 0:
            self.estimate = se2_to_matrix(pose[None])
        else:
            z = self._measure(i - 1, i, self._odometry_information)
            self._add_edge(i - 1, i, z, self._odometry_information)
            self.estimate = np.concatenate([self.estimate, (self.estimate[i - 1] @ z)[None]])
        old = self.loop_candidate(i)
        if old is not None:
            z = self._measure(old, i, self._loop_information)
            self._add_edge(old, i, z, self._loop_information)
            self.loop_closures.append((old, i))
            self.estimate = optimise(
                Group.SE2,
                np.array(self.ends, dtype=np.int64),
                np.array(self.measurements),
                np.array(self.information),
                self.estimate,
            )
            self.optimisations += 1

    def _add_edge(self, i: int, j: int, z: FloatArray, information: FloatArray) -> None:
        self.ends.append((i, j))
        self.measurements.append(z)
        self.information.append(information)

    def loop_candidate(self, i: int) -> int | None:
        """The old keyframe keyframe ``i`` closes a loop with: the nearest (true distance)
        at least ``loop_min_gap`` back, within ``loop_range``, in line of sight; else ``None``."""
        s = self.settings
        if i < s.loop_min_gap:
            return None
        if self.loop_closures and i - self.loop_closures[-1][1] < s.loop_every:
            return None
        here = self.truth[i][:2]
        old = np.array([p[:2] for p in self.truth[: i - s.loop_min_gap + 1]])
        distance = np.hypot(*(old - here).T)
        for j in np.argsort(distance, kind='stable'):
            if distance[j] > s.loop_range:
                return None
            if line_of_sight(self.world, self.truth[int(j)], self.truth[i]):
                return int(j)
        return None

    def grid_values(self) -> np.ndarray:
        """The OccupancyGrid values of the map at the current estimate (-1, 0, 100).

        Each keyframe's scan is placed at its estimate; a keyframe whose estimate has moved
        by more than :data:`REINTEGRATE_SHIFT` cells (or its angle times the lidar range)
        since its scan was placed is taken back and placed again.
        """
        max_range = self.settings.max_range
        poses = se2_from_matrix(self.estimate).reshape(-1, 3)
        for i, placed in enumerate(self._integrated):
            if placed is not None:
                shift = float(np.hypot(*(poses[i, :2] - placed[:2])))
                turn = abs(math.remainder(float(poses[i, 2] - placed[2]), 2.0 * math.pi))
                if max(shift, turn * max_range) <= REINTEGRATE_SHIFT * self.world.resolution:
                    continue
                self._grid.add_scan(placed, self.angles, self.scans[i], max_range, weight=-1)
            self._grid.add_scan(poses[i], self.angles, self.scans[i], max_range)
            self._integrated[i] = poses[i].copy()
        return self._grid.values()

    def estimated_pose(self, true_pose: FloatArray) -> FloatArray:
        """The estimate of the robot at ``true_pose``: the last keyframe's estimate composed
        with the (exact) odometry since it, ``(x, y, theta)``."""
        last = se2_to_matrix(self.truth[-1][None])[0]
        now = se2_to_matrix(np.asarray(true_pose, dtype=np.float64)[None, :3])[0]
        return se2_from_matrix(self.estimate[-1] @ homogeneous_inverse(last) @ now)

    def true_pose_of(self, estimated: FloatArray) -> FloatArray:
        """The true pose the robot has when its estimate is ``estimated`` (the inverse of
        :meth:`estimated_pose`: the correction of the last keyframe)."""
        last = se2_to_matrix(self.truth[-1][None])[0]
        est = se2_to_matrix(np.asarray(estimated, dtype=np.float64)[None, :3])[0]
        return se2_from_matrix(last @ homogeneous_inverse(self.estimate[-1]) @ est)

    def pose_graph(self) -> PoseGraph:
        """The keyframe graph: ids ``0..n-1``, estimated poses, odometry and loop edges."""
        n = self.keyframe_count
        dof = 3
        return PoseGraph.from_arrays(
            Group.SE2,
            np.arange(n),
            se2_from_matrix(self.estimate).reshape(n, 3),
            np.array(self.ends, dtype=np.int64).reshape(-1, 2),
            np.array(self.information).reshape(-1, dof, dof),
        )

    def map_alignment(self) -> tuple[FloatArray, FloatArray]:
        """``(R, t)``: the rigid transform ``x -> R x + t`` that best aligns the keyframes'
        estimated positions to their true ones
        (:func:`~graph_opt.core.loop.map_error.umeyama_alignment`, the ATE's alignment).

        The map frame is the first keyframe's estimate, which is true; but the estimate drifts
        as a whole (a heading error of 0.02 rad moves a keyframe 50 m away by 1 m), and loop
        closures make it consistent, not true. A map compared with the true one is first moved
        by this transform, as the ATE moves the trajectory."""
        truth = np.array([p[:2] for p in self.truth], dtype=np.float64)
        estimate = se2_from_matrix(self.estimate).reshape(-1, 3)[:, :2]
        return umeyama_alignment(estimate, truth)

    def map_error(self) -> tuple[float, float]:
        """ATE and RPE RMSE [m] of the keyframe estimate against the truth (NaN below 2)."""
        if self.keyframe_count < 2:
            return (math.nan, math.nan)
        truth = se2_to_matrix(np.array(self.truth))
        return (
            absolute_trajectory_error(truth, self.estimate),
            relative_pose_error(truth, self.estimate),
        )
