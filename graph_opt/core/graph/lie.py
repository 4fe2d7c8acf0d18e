"""SE(2) and SE(3) poses as arrays: composition, inversion and adjoints, vectorised.

Poses are rows: SE(2) as ``(x, y, theta)``, SE(3) as ``(x, y, z, qx, qy, qz, qw)`` (g2o's
order, Hamilton quaternion). Tangent vectors put translation first, then rotation, as g2o's
information matrices do.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def so2_matrix(theta: FloatArray) -> FloatArray:
    """Rotation matrices of angles, shape ``(..., 2, 2)``."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def quaternion_to_matrix(q: FloatArray) -> FloatArray:
    """Rotation matrices of quaternions ``(qx, qy, qz, qw)``, shape ``(..., 3, 3)``.

    Quaternions are normalised first; a zero quaternion gives NaNs, so callers validate.
    """
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def matrix_to_quaternion(r: FloatArray) -> FloatArray:
    """Quaternions ``(qx, qy, qz, qw)`` with ``qw >= 0`` of rotation matrices ``(..., 3, 3)``."""
    r = np.asarray(r, dtype=float)
    w = np.sqrt(np.maximum(0.0, 1 + r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2])) / 2
    x = np.sqrt(np.maximum(0.0, 1 + r[..., 0, 0] - r[..., 1, 1] - r[..., 2, 2])) / 2
    y = np.sqrt(np.maximum(0.0, 1 - r[..., 0, 0] + r[..., 1, 1] - r[..., 2, 2])) / 2
    z = np.sqrt(np.maximum(0.0, 1 - r[..., 0, 0] - r[..., 1, 1] + r[..., 2, 2])) / 2
    x = np.copysign(x, r[..., 2, 1] - r[..., 1, 2])
    y = np.copysign(y, r[..., 0, 2] - r[..., 2, 0])
    z = np.copysign(z, r[..., 1, 0] - r[..., 0, 1])
    return np.stack([x, y, z, w], -1)


def se2_to_matrix(pose: FloatArray) -> FloatArray:
    """Homogeneous 3x3 matrices of SE(2) rows ``(x, y, theta)``."""
    pose = np.asarray(pose, dtype=float)
    t = np.zeros(pose.shape[:-1] + (3, 3))
    t[..., :2, :2] = so2_matrix(pose[..., 2])
    t[..., :2, 2] = pose[..., :2]
    t[..., 2, 2] = 1.0
    return t


def se3_to_matrix(pose: FloatArray) -> FloatArray:
    """Homogeneous 4x4 matrices of SE(3) rows ``(x, y, z, qx, qy, qz, qw)``."""
    pose = np.asarray(pose, dtype=float)
    t = np.zeros(pose.shape[:-1] + (4, 4))
    t[..., :3, :3] = quaternion_to_matrix(pose[..., 3:7])
    t[..., :3, 3] = pose[..., :3]
    t[..., 3, 3] = 1.0
    return t


def se2_from_matrix(t: FloatArray) -> FloatArray:
    """SE(2) rows ``(x, y, theta)`` of homogeneous 3x3 matrices."""
    return np.stack([t[..., 0, 2], t[..., 1, 2], np.arctan2(t[..., 1, 0], t[..., 0, 0])], -1)


def se3_from_matrix(t: FloatArray) -> FloatArray:
    """SE(3) rows ``(x, y, z, qx, qy, qz, qw)`` of homogeneous 4x4 matrices."""
    return np.concatenate([t[..., :3, 3], matrix_to_quaternion(t[..., :3, :3])], -1)


def skew(v: FloatArray) -> FloatArray:
    """Skew-symmetric matrices ``[v]x`` of 3-vectors, shape ``(..., 3, 3)``."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = np.zeros_like(x)
    return np.stack(
        [np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)],
        -2,
    )


def se2_adjoint(t: FloatArray) -> FloatArray:
    """Adjoint matrices of homogeneous SE(2) matrices, shape ``(..., 3, 3)``.

    Notes
    -----
    For tangent vectors ordered ``(rho_x, rho_y, theta)``,
    ``Ad_T = [[R, (t_y, -t_x)^T], [0, 1]]``, so that ``T exp(xi^) T^-1 = exp((Ad_T xi)^)``
    (the definition used with the paper's linearised error, its eq. 23).
    """
    ad = np.zeros(t.shape[:-2] + (3, 3))
    ad[..., :2, :2] = t[..., :2, :2]
    ad[..., 0, 2] = t[..., 1, 2]
    ad[..., 1, 2] = -t[..., 0, 2]
    ad[..., 2, 2] = 1.0
    return ad


def se3_adjoint(t: FloatArray) -> FloatArray:
    """Adjoint matrices of homogeneous SE(3) matrices, shape ``(..., 6, 6)``.

    Notes
    -----
    For tangent vectors ordered ``(rho, phi)``, ``Ad_T = [[R, [t]x R], [0, R]]``.
    """
    r = t[..., :3, :3]
    ad = np.zeros(t.shape[:-2] + (6, 6))
    ad[..., :3, :3] = r
    ad[..., 3:, 3:] = r
    ad[..., :3, 3:] = skew(t[..., :3, 3]) @ r
    return ad


def homogeneous_inverse(t: FloatArray) -> FloatArray:
    """Inverses of homogeneous rigid transforms of any dimension, shape ``(..., d+1, d+1)``."""
    d = t.shape[-1] - 1
    inv = np.zeros_like(t)
    rt = np.swapaxes(t[..., :d, :d], -1, -2)
    inv[..., :d, :d] = rt
    inv[..., :d, d] = -(rt @ t[..., :d, d, None])[..., 0]
    inv[..., d, d] = 1.0
    return inv
