"""Map error of an estimated trajectory against the truth, as evo computes it.

Two metrics, both on homogeneous pose matrices ``(n, d+1, d+1)`` (``d`` = 2 for SE(2), 3 for
SE(3)), estimate and truth paired by index:

* :func:`absolute_trajectory_error`: the ATE, evo's ``evo_ape`` with ``--align`` (no scale)
  and the translation part: the estimate is moved by the rigid transform that best aligns its
  positions to the truth's (Umeyama, :func:`umeyama_alignment`), then the RMSE of the position
  differences.
* :func:`relative_pose_error`: the RPE, evo's ``evo_rpe`` with ``--delta 1 --delta_unit f``
  and the translation part: for consecutive pairs ``(i, i+1)`` the error
  ``E_i = (Q_i^-1 Q_{i+1})^-1 (P_i^-1 P_{i+1})`` (truth ``Q``, estimate ``P``), the RMSE of
  ``||t(E_i)||``. No alignment (it is invariant to one).

Planar trajectories are aligned in the plane (SE(2)); evo aligns them in space, and for
positions with one common ``z`` both give the same rotation (a test checks against evo).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from graph_opt.core.base.errors import GraphError
from graph_opt.core.graph.lie import homogeneous_inverse
from graph_opt.core.graph.pose_graph import FloatArray


def _check_pair(truth: FloatArray, estimate: FloatArray) -> None:
    if truth.ndim != 3 or truth.shape[1] != truth.shape[2] or truth.shape[1] not in (3, 4):
        raise GraphError(f'poses must be (n, 3, 3) or (n, 4, 4) matrices, not {truth.shape}')
    if truth.shape != estimate.shape:
        raise GraphError(f'truth and estimate differ in shape: {truth.shape} and {estimate.shape}')
    if not (np.isfinite(truth).all() and np.isfinite(estimate).all()):
        raise GraphError('poses must be finite')


def umeyama_alignment(source: FloatArray, target: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The rotation ``R`` and translation ``t`` minimising ``sum ||y_i - (R x_i + t)||^2``.

    Parameters
    ----------
    source, target
        ``(n, d)`` paired points ``x_i`` and ``y_i``.

    Returns
    -------
    (R, t)
        ``(d, d)`` proper rotation and ``(d,)`` translation.

    Notes
    -----
    Umeyama (1991), without scale, as evo's ``geometry.umeyama_alignment``: with the centred
    cross-covariance ``C = 1/n sum (y_i - mu_y)(x_i - mu_x)^T = U D V^T``,
    ``R = U S V^T`` where ``S = diag(1, ..., 1, det(U) det(V))`` and ``t = mu_y - R mu_x``.
    One point gives ``R = I``.

    Examples
    --------
    >>> x = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    >>> r, t = umeyama_alignment(x, x @ np.array([[0.0, -1.0], [1.0, 0.0]]).T + [3.0, 4.0])
    >>> np.round(r, 12).tolist(), np.round(t, 12).tolist()
    ([[0.0, -1.0], [1.0, 0.0]], [3.0, 4.0])
    """
    mu_x, mu_y = source.mean(axis=0), target.mean(axis=0)
    covariance = (target - mu_y).T @ (source - mu_x) / source.shape[0]
    u, _, vt = np.linalg.svd(covariance)
    s = np.eye(source.shape[1])
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        s[-1, -1] = -1.0
    rotation = u @ s @ vt
    return rotation, mu_y - rotation @ mu_x


def aligned(truth: FloatArray, estimate: FloatArray) -> FloatArray:
    """``estimate`` moved by the rigid transform aligning its positions to ``truth``'s."""
    _check_pair(truth, estimate)
    d = truth.shape[1] - 1
    rotation, translation = umeyama_alignment(estimate[:, :d, d], truth[:, :d, d])
    transform = np.eye(d + 1)
    transform[:d, :d] = rotation
    transform[:d, d] = translation
    return np.asarray(transform @ estimate, dtype=np.float64)


def absolute_trajectory_error(truth: FloatArray, estimate: FloatArray) -> float:
    """RMSE of the positions after rigid alignment [m] (evo's APE, translation part, aligned).

    Raises
    ------
    GraphError
        Poses of different or wrong shapes, not finite, or none.

    Notes
    -----
    ``ATE = sqrt(1/n sum ||t(Q_i) - t(S P_i)||^2)`` with ``S`` from
    :func:`umeyama_alignment` of the estimate's positions to the truth's.

    Examples
    --------
    A moved copy of the truth has no error:

    >>> from graph_opt.core.graph.lie import se2_to_matrix
    >>> q = se2_to_matrix(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.5], [1.0, 1.0, 1.0]]))
    >>> moved = se2_to_matrix(np.array([2.0, -1.0, 0.7])) @ q
    >>> round(absolute_trajectory_error(q, moved), 12)
    0.0
    """
    _check_pair(truth, estimate)
    if truth.shape[0] == 0:
        raise GraphError('the ATE of an empty trajectory is undefined')
    d = truth.shape[1] - 1
    moved = aligned(truth, estimate)
    errors = np.linalg.norm(truth[:, :d, d] - moved[:, :d, d], axis=1)
    return float(math.sqrt(np.mean(errors**2)))


def relative_pose_error(truth: FloatArray, estimate: FloatArray) -> float:
    """RMSE of the translation of consecutive relative-pose errors [m] (evo's RPE, delta 1).

    Raises
    ------
    GraphError
        As :func:`absolute_trajectory_error`, or fewer than two poses.

    Notes
    -----
    ``E_i = (Q_i^-1 Q_{i+1})^-1 (P_i^-1 P_{i+1})``, ``RPE = sqrt(1/(n-1) sum ||t(E_i)||^2)``.
    """
    _check_pair(truth, estimate)
    if truth.shape[0] < 2:
        raise GraphError('the RPE needs at least two poses')
    d = truth.shape[1] - 1
    step_truth = homogeneous_inverse(truth[:-1]) @ truth[1:]
    step_estimate = homogeneous_inverse(estimate[:-1]) @ estimate[1:]
    errors = homogeneous_inverse(step_truth) @ step_estimate
    norms = np.linalg.norm(errors[:, :d, d], axis=1)
    return float(math.sqrt(np.mean(norms**2)))


@dataclass
class MapError:
    """The map error of one route over noise seeds.

    Attributes
    ----------
    ate, rpe
        Per seed, the ATE and RPE RMSE [m] of GTSAM's estimate
        (:mod:`graph_opt.core.loop.map_error`).
    trace
        ``(distance driven, ATE)`` along the route for the first seed (empty unless asked).
    """

    ate: list[float]
    rpe: list[float]
    trace: list[tuple[float, float]] = field(default_factory=list)

    @staticmethod
    def _summary(values: list[float]) -> dict[str, float]:
        array = np.array(values, dtype=np.float64)
        std = float(np.std(array, ddof=1)) if array.size > 1 else 0.0
        return {'mean': float(np.mean(array)), 'std': std}

    def as_json(self) -> dict[str, dict[str, float]]:
        """``{"ate_rmse": {"mean", "std"}, "rpe_rmse": {"mean", "std"}}`` (sample std,
        ``ddof = 1``; 0 for one seed)."""
        return {'ate_rmse': self._summary(self.ate), 'rpe_rmse': self._summary(self.rpe)}
