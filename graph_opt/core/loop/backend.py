"""A real SLAM back end for the simulated loop: noisy measurements, optimised by GTSAM.

* :func:`draw_measurements`: each measurement of an edge is its true relative pose
  ``T_i^-1 T_j`` (the dataset's poses) perturbed by ``Exp(xi)``, ``xi ~ N(0, Phi^-1)`` in the
  edge's local tangent space, ``Phi`` its recorded information.
* :func:`optimise`: the measured graph as GTSAM ``BetweenFactor`` s with Gaussian noise models
  from the information, the first vertex held by a tight prior, solved by batch
  Levenberg-Marquardt; :func:`measured_graph_error` runs iSAM2 as the robot drives, then
  that batch solve, and measures the map error.
* :func:`linearised_information`: the Gauss-Newton Hessian ``J^T Omega J`` that GTSAM's
  linearisation of the same factors gives at a set of poses, anchored (the first vertex's
  block removed): the FIM a real back end has, to set against graph_opt's ``Y`` in each
  :class:`~graph_opt.core.information.fim.Frame`.

Tangent orders: graph_opt (as g2o) puts translation first, SE(2) ``(x, y, theta)`` and SE(3)
``(x, y, z, rx, ry, rz)``; GTSAM's Pose2 is also ``(x, y, theta)`` but its Pose3 is
``(rx, ry, rz, x, y, z)``, so SE(3) information is permuted (:func:`to_gtsam_order`). The
rotation block of g2o's SE(3) information is used as the information of the rotation vector,
as graph_opt's ``Y`` and GTSAM's own g2o reader do.

GTSAM (the ``gtsam`` wheel) is imported inside the functions that need it, so importing
``graph_opt.core`` does not load it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from graph_opt.core.base.errors import GraphError
from graph_opt.core.graph import lie
from graph_opt.core.graph.pose_graph import FloatArray, Group, IntArray, PoseGraph

#: Standard deviation of the prior holding the anchor (first vertex) at its true pose.
ANCHOR_SIGMA = 1e-6

_SE3_PERMUTATION = np.array([3, 4, 5, 0, 1, 2])


def to_gtsam_order(group: Group, information: FloatArray) -> FloatArray:
    """``(..., l, l)`` information in GTSAM's tangent order (SE(3): rotation first)."""
    if group is Group.SE2:
        return information
    p = _SE3_PERMUTATION
    return np.asarray(information[..., p, :][..., :, p], dtype=np.float64)


def pose_matrices(group: Group, poses: FloatArray) -> FloatArray:
    """Homogeneous matrices of pose rows (graph_opt's, g2o's order)."""
    return lie.se2_to_matrix(poses) if group is Group.SE2 else lie.se3_to_matrix(poses)


def _gtsam_pose(group: Group, matrix: FloatArray) -> Any:
    import gtsam

    if group is Group.SE2:
        x, y, theta = lie.se2_from_matrix(matrix)
        return gtsam.Pose2(float(x), float(y), float(theta))
    return gtsam.Pose3(np.ascontiguousarray(matrix, dtype=np.float64))


def _exp(group: Group, xi: FloatArray) -> FloatArray:
    """``Exp`` of a tangent vector in GTSAM's order, as a homogeneous matrix."""
    import gtsam

    if group is Group.SE2:
        return np.asarray(gtsam.Pose2.Expmap(xi).matrix(), dtype=np.float64)
    return np.asarray(gtsam.Pose3.Expmap(xi).matrix(), dtype=np.float64)


def draw_measurements(
    group: Group,
    truth: FloatArray,
    ends: IntArray,
    information: FloatArray,
    rng: np.random.Generator,
) -> FloatArray:
    """One noisy measurement of each of ``ends``' relative poses, ``(k, d+1, d+1)``.

    Parameters
    ----------
    group
        The pose group.
    truth
        ``(n, d+1, d+1)`` true poses.
    ends
        ``(k, 2)`` vertex indices ``(i, j)``: measurement ``r`` observes ``T_i^-1 T_j``.
    information
        ``(k, l, l)`` information of each measurement (graph_opt's tangent order).
    rng
        The noise source.

    Returns
    -------
    FloatArray
        ``Z_r = T_i^-1 T_j Exp(xi_r)`` with ``xi_r ~ N(0, Phi_r^-1)``.

    Raises
    ------
    GraphError
        An information matrix that is not positive definite.

    Notes
    -----
    With ``Phi = L L^T`` (Cholesky), ``xi = L^-T z`` for ``z ~ N(0, I)`` has covariance
    ``L^-T L^-1 = Phi^-1``. The perturbation is on the right, in the tangent space at the
    measurement, which is where GTSAM's ``BetweenFactor`` error
    ``Log(Z^-1 T_i^-1 T_j)`` lives: at the truth that error is ``-xi``, of covariance
    ``Phi^-1``, as the noise model says.
    """
    k = ends.shape[0]
    d = truth.shape[1] - 1
    out = np.empty((k, d + 1, d + 1))
    if k == 0:
        return out
    ordered = to_gtsam_order(group, information)
    try:
        roots = np.linalg.cholesky(ordered)
    except np.linalg.LinAlgError as error:
        raise GraphError(
            'a measured edge has information that is not positive definite'
        ) from error
    z = rng.standard_normal((k, ordered.shape[1]))
    xi = np.linalg.solve(np.swapaxes(roots, 1, 2), z[..., None])[..., 0]
    relative = lie.homogeneous_inverse(truth[ends[:, 0]]) @ truth[ends[:, 1]]
    for r in range(k):
        out[r] = relative[r] @ _exp(group, xi[r])
    return out


def _factor_graph(
    group: Group, ends: IntArray, measurements: FloatArray, information: FloatArray
) -> Any:
    import gtsam

    graph = gtsam.NonlinearFactorGraph()
    between = gtsam.BetweenFactorPose2 if group is Group.SE2 else gtsam.BetweenFactorPose3
    ordered = to_gtsam_order(group, information)
    for r in range(ends.shape[0]):
        model = gtsam.noiseModel.Gaussian.Information(np.ascontiguousarray(ordered[r]))
        graph.add(
            between(int(ends[r, 0]), int(ends[r, 1]), _gtsam_pose(group, measurements[r]), model)
        )
    return graph


def _values(group: Group, poses: FloatArray) -> Any:
    import gtsam

    values = gtsam.Values()
    for key, matrix in enumerate(poses):
        values.insert(key, _gtsam_pose(group, matrix))
    return values


def optimise(
    group: Group,
    ends: IntArray,
    measurements: FloatArray,
    information: FloatArray,
    initial: FloatArray,
    max_iterations: int = 100,
) -> FloatArray:
    """The maximum-likelihood poses of the measured graph, ``(n, d+1, d+1)``.

    Parameters
    ----------
    group
        The pose group.
    ends, measurements, information
        ``(k, 2)`` vertex indices, ``(k, d+1, d+1)`` measured relative poses (as
        :func:`draw_measurements`) and ``(k, l, l)`` their information.
    initial
        ``(n, d+1, d+1)`` starting poses; vertex 0 is held at its initial pose by a prior of
        standard deviation :data:`ANCHOR_SIGMA`.
    max_iterations
        Levenberg-Marquardt's iteration limit.

    Notes
    -----
    Minimises ``sum_r ||Log(Z_r^-1 T_i^-1 T_j)||^2_{Phi_r}`` with GTSAM's batch
    Levenberg-Marquardt (default parameters otherwise).
    """
    import gtsam

    graph = _factor_graph(group, ends, measurements, information)
    dof = 3 if group is Group.SE2 else 6
    prior = gtsam.PriorFactorPose2 if group is Group.SE2 else gtsam.PriorFactorPose3
    graph.add(
        prior(
            0, _gtsam_pose(group, initial[0]), gtsam.noiseModel.Isotropic.Sigma(dof, ANCHOR_SIGMA)
        )
    )
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    result = gtsam.LevenbergMarquardtOptimizer(graph, _values(group, initial), params).optimize()
    at = result.atPose2 if group is Group.SE2 else result.atPose3
    return np.array([at(key).matrix() for key in range(initial.shape[0])], dtype=np.float64)


def linearised_information(
    group: Group,
    ends: IntArray,
    measurements: FloatArray,
    information: FloatArray,
    at: FloatArray,
) -> sp.csc_matrix:
    """GTSAM's Gauss-Newton Hessian of the graph at poses ``at``, anchored at vertex 0.

    Parameters
    ----------
    group, ends, measurements, information
        As :func:`optimise` (measurements ``T_i^-1 T_j`` of ``at`` give zero residuals).
    at
        ``(n, d+1, d+1)`` linearisation point.

    Returns
    -------
    scipy.sparse.csc_matrix
        ``H_r = A_r^T A_r``, ``l (n-1)`` square, in graph_opt's tangent order (translation
        first) per vertex, where ``A`` stacks each factor's whitened Jacobian
        (``Phi^1/2 dLog(Z^-1 T_i^-1 T_j)/d(delta_i, delta_j)``, GTSAM's right perturbations
        ``T_i Exp(delta_i)``) and ``A_r`` drops vertex 0's columns (anchored as
        :class:`~graph_opt.core.information.fim.Frame`'s ``Y_r``).
    """
    graph = _factor_graph(group, ends, measurements, information)
    linear = graph.linearize(_values(group, at))
    dof = 3 if group is Group.SE2 else 6
    back = np.arange(dof) if group is Group.SE2 else np.argsort(_SE3_PERMUTATION)
    rows: list[IntArray] = []
    cols: list[IntArray] = []
    vals: list[FloatArray] = []
    row = 0
    for index in range(linear.size()):
        factor = linear.at(index)
        jacobian, _ = factor.jacobian()
        keys = list(factor.keys())
        height = jacobian.shape[0]
        for position, key in enumerate(keys):
            if key == 0:
                continue
            block = jacobian[:, position * dof : (position + 1) * dof][:, back]
            r, c = np.meshgrid(np.arange(height), np.arange(dof), indexing='ij')
            rows.append((row + r).ravel())
            cols.append(((int(key) - 1) * dof + c).ravel())
            vals.append(block.ravel())
        row += height
    n = at.shape[0]
    a = sp.csr_matrix(
        (
            np.concatenate(vals) if vals else np.zeros(0),
            (
                np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64),
                np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64),
            ),
        ),
        shape=(row, dof * (n - 1)),
    )
    return sp.csc_matrix(a.T @ a)


@dataclass(frozen=True)
class RouteError:
    """The map error of a measured route (:func:`measured_graph_error`).

    Attributes
    ----------
    ate, rpe
        ATE and RPE RMSE [m] of the final estimate (:mod:`graph_opt.core.loop.map_error`).
    step_ate
        ATE of the incremental estimate after each step, when asked for.
    """

    ate: float
    rpe: float
    step_ate: tuple[float, ...] = ()


def _estimate_matrices(group: Group, values: Any, count: int) -> FloatArray:
    at = values.atPose2 if group is Group.SE2 else values.atPose3
    return np.array([at(key).matrix() for key in range(count)], dtype=np.float64)


class IncrementalBackend:
    """GTSAM's iSAM2 over a route's measurements as they are made: the loop's SLAM back end.

    Parameters
    ----------
    graph
        The dataset (the truth: its poses; the noise: its edges' information).
    seed
        Seed of ``numpy.random.default_rng`` for the noise; the measurements are drawn in the
        order they are made, so updating in several steps draws what one step would.

    Raises
    ------
    GraphError
        A graph without poses.

    Notes
    -----
    Each :meth:`update` draws the new measurements (:func:`draw_measurements`) and gives
    them to iSAM2 as ``BetweenFactor`` s (the first update also a prior of standard deviation
    :data:`ANCHOR_SIGMA` holding the first place at its true pose); each new vertex starts at
    the current estimate of the vertex it was measured from composed with the measurement
    (dead reckoning from the estimate), as a SLAM front end initialises it. :meth:`final` is a
    batch Levenberg-Marquardt (:func:`optimise`) of every measurement so far, started from
    iSAM2's estimate.
    """

    def __init__(self, graph: PoseGraph, seed: int) -> None:
        import gtsam

        if graph.poses is None:
            raise GraphError('the map error needs the true vertex poses and this graph has none')
        self.graph = graph
        self.group = graph.group
        self._truth = pose_matrices(graph.group, graph.poses)
        self._rng = np.random.default_rng(seed)
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(0.01)
        params.setFactorization('QR')
        self._isam = gtsam.ISAM2(params)
        n = graph.node_count
        self._index = np.full(n, -1, dtype=np.int64)
        self.order: list[int] = []
        self._estimate = np.empty((n, *self._truth.shape[1:]))
        self._placed = np.zeros(n, dtype=bool)
        self._ends: list[IntArray] = []
        self._values: list[FloatArray] = []
        self._information: list[FloatArray] = []
        self.measurement_count = 0

    def truth(self) -> FloatArray:
        """The true poses of the places visited so far, in visit order."""
        return self._truth[np.array(self.order, dtype=np.int64)]

    def update(self, visit_order: Sequence[int], measured: Sequence[int]) -> FloatArray:
        """Take the measurements made since the last update; the estimate, in visit order.

        Parameters
        ----------
        visit_order
            Places in the order of first visit so far (a prefix of the next call's).
        measured
            The dataset's edge of every measurement so far, in order (a prefix of the next
            call's); those beyond :attr:`measurement_count` are new.

        Raises
        ------
        GraphError
            A measurement of an unvisited place, a visited place no measurement reaches, or
            as :func:`draw_measurements`.
        """
        import gtsam

        group = self.group
        for place in visit_order[len(self.order) :]:
            self._index[place] = len(self.order)
            self.order.append(int(place))
        if not self.order:
            raise GraphError('the back end needs a route that visits at least one place')
        edges = np.asarray(measured[self.measurement_count :], dtype=np.int64)
        ends = self._index[self.graph.edges[edges]].reshape(-1, 2)
        if (ends < 0).any():
            raise GraphError('a measurement joins a place that was never visited')
        truth = self.truth()
        information = self.graph.information[edges]
        values = draw_measurements(group, truth, ends, information, self._rng)
        factors = _factor_graph(group, ends, values, information)
        initial = gtsam.Values()
        estimate, placed = self._estimate, self._placed
        if self.measurement_count == 0 and not placed[0]:
            anchor_noise = gtsam.noiseModel.Isotropic.Sigma(self.graph.dof, ANCHOR_SIGMA)
            prior = gtsam.PriorFactorPose2 if group is Group.SE2 else gtsam.PriorFactorPose3
            factors.add(prior(0, _gtsam_pose(group, truth[0]), anchor_noise))
            initial.insert(0, _gtsam_pose(group, truth[0]))
            estimate[0] = truth[0]
            placed[0] = True
        for r in range(ends.shape[0]):
            i, j = int(ends[r, 0]), int(ends[r, 1])
            if placed[i] and not placed[j]:
                estimate[j] = estimate[i] @ values[r]
                placed[j] = True
                initial.insert(j, _gtsam_pose(group, estimate[j]))
            elif placed[j] and not placed[i]:
                estimate[i] = estimate[j] @ lie.homogeneous_inverse(values[r])
                placed[i] = True
                initial.insert(i, _gtsam_pose(group, estimate[i]))
        self._isam.update(factors, initial)
        self._ends.append(ends)
        self._values.append(values)
        self._information.append(information)
        self.measurement_count += edges.size
        count = len(self.order)
        if not placed[:count].all():
            missing = self.order[int(np.flatnonzero(~placed[:count])[0])]
            raise GraphError(f'place {missing} was visited but never measured')
        estimate[:count] = _estimate_matrices(group, self._isam.calculateEstimate(), count)
        return estimate[:count].copy()

    def final(self) -> FloatArray:
        """Batch Levenberg-Marquardt of every measurement so far, from iSAM2's estimate."""
        count = len(self.order)
        return optimise(
            self.group,
            np.concatenate(self._ends),
            np.concatenate(self._values),
            np.concatenate(self._information),
            self._estimate[:count],
        )


def measured_graph_error(
    graph: PoseGraph,
    visit_order: Sequence[int],
    measured: Sequence[int],
    seed: int,
    steps: Sequence[int] = (),
    step_errors: bool = False,
) -> RouteError:
    """Draw a route's measurements, optimise them with GTSAM as the robot drives, and
    measure the map error.

    Parameters
    ----------
    graph
        The dataset (the truth: its poses; the noise: its edges' information).
    visit_order
        Places in the order of first visit: the built graph's vertices (the first is the
        anchor).
    measured
        The dataset's edge of every measurement, in order (each draws its own noise).
    seed
        Seed of ``numpy.random.default_rng`` for the noise.
    steps
        Increasing measurement counts at which the incremental back end updates (the
        decisions); the whole sequence is one step if empty.
    step_errors
        Also the ATE of the incremental estimate after each step.

    Raises
    ------
    GraphError
        A graph without poses, fewer than two places, a measurement of an unvisited place,
        or as :func:`draw_measurements`.

    Notes
    -----
    An :class:`IncrementalBackend` updated at each step; the final map is its
    :meth:`~IncrementalBackend.final` batch solve. Its vertices in visit order are compared
    with the true poses by :func:`~graph_opt.core.loop.map_error.absolute_trajectory_error` and
    :func:`~graph_opt.core.loop.map_error.relative_pose_error` (consecutive visits).
    """
    from graph_opt.core.loop.map_error import absolute_trajectory_error, relative_pose_error

    if graph.poses is None:
        raise GraphError('the map error needs the true vertex poses and this graph has none')
    order = [int(v) for v in visit_order]
    if len(order) < 2:
        raise GraphError('the map error needs a route that visits at least two places')
    edges = [int(e) for e in measured]
    index = np.full(graph.node_count, -1, dtype=np.int64)
    index[order] = np.arange(len(order))
    if edges and (index[graph.edges[edges]] < 0).any():
        raise GraphError('a measurement joins a place that was never visited')
    bounds = [int(k) for k in steps if 0 < int(k) <= len(edges)]
    if not bounds or bounds[-1] != len(edges):
        bounds.append(len(edges))
    backend = IncrementalBackend(graph, seed)
    step_ate: list[float] = []
    for bound in bounds:
        # The places reached by the measurements so far, in visit order.
        reached = np.zeros(graph.node_count, dtype=bool)
        reached[order[0]] = True
        reached[graph.edges[edges[:bound]].reshape(-1)] = True
        visited = [v for v in order if reached[v]]
        if visited != order[: len(visited)]:
            raise GraphError('the measurements do not reach the places in their visit order')
        current = backend.update(visited, edges[:bound])
        if step_errors:
            step_ate.append(absolute_trajectory_error(backend.truth(), current))
    if len(backend.order) < len(order):
        raise GraphError(f'place {order[len(backend.order)]} was visited but never measured')
    final = backend.final()
    truth = backend.truth()
    return RouteError(
        absolute_trajectory_error(truth, final),
        relative_pose_error(truth, final),
        tuple(step_ate),
    )
