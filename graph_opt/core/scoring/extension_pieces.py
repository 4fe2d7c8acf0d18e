"""The small matrices of one extension of a graph, and what bounds the rounding of its update.

:class:`~graph_opt.core.scoring.incremental.BorderedLaplacian` eliminates a candidate's ``k``
new vertices exactly: ``C`` (new among new), ``B`` (new to the ``t`` touched old vertices),
``Delta``, ``H = C^-1 B^T``, ``G = Delta - B H``, ``Z_TT = (L_r^-1)[T, T]`` and
``W = (I + G Z_TT)^-1 G`` (:class:`ExtensionPieces`). Across a weak bridge ``Z_TT`` holds
covariances of the size of ``L_r^-1``'s weak mode, and the update subtracts terms of that size
from one another: what is left is known only to the base's solve accuracy
(:func:`solve_accuracy`) and ``W``'s own rounding (:attr:`ExtensionPieces.core_error`) times the
size of what cancelled, which the bordered operator bounds per criterion.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg as sla

from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.linalg.gauged import BlockLaplacian
from graph_opt.core.linalg.gauged_operator import scaled_norm

#: ``u``, the unit roundoff of double precision.
UNIT_ROUNDOFF = float(np.finfo(float).eps)


def solve_accuracy(base: BlockLaplacian) -> float:
    """``eps_s``: the relative error of ``base``'s solves, inverse columns and trace of the
    inverse, at least the unit roundoff.

    The probe change (:attr:`~graph_opt.core.linalg.gauged.BlockLaplacian.probe_change`, one
    refinement step's relative change of a probe solve) estimates the error of the factor's
    unrefined solves; refined solves and selected inversion (whose error follows it) are no
    worse. Computed once per base (two solves).
    """
    return max(base.probe_change, UNIT_ROUNDOFF)


#: Entries above which :func:`squares` sums by ``einsum`` rather than a BLAS ``dot``.
_THREADED_DOT = 8192


def squares(a: FloatArray) -> float:
    """``||a||_F^2``: a BLAS ``dot`` for small arrays (one call), a single-threaded
    ``einsum`` for large ones (a threaded ``dot`` waits for its threads: milliseconds under
    load)."""
    flat = a.reshape(-1)
    if flat.size <= _THREADED_DOT:
        return float(np.dot(flat, flat))
    return float(np.einsum('i,i->', flat, flat))


def column_norms(a: FloatArray) -> FloatArray:
    """2-norm of a vector, or of each column of a matrix, without overflow in the squares."""
    if a.ndim == 1:
        norm = math.sqrt(squares(a))
        return np.asarray(norm if math.isfinite(norm) else scaled_norm(a))
    scale = np.max(np.abs(a), axis=0) if a.size else np.zeros(a.shape[1:])
    safe = np.where(scale > 0.0, scale, 1.0)
    return np.asarray(scale * np.linalg.norm(a / safe, axis=0))


@dataclass(frozen=True, eq=False)
class ExtensionPieces:
    """The small matrices of one extension (see the module notes of
    :mod:`graph_opt.core.scoring.incremental`), in reduced indices.

    ``touched`` holds the reduced rows (``b`` per touched vertex) of ``T``; ``delta`` is the
    ``t b x t b`` (block-diagonal) ``Delta``.
    """

    touched: IntArray
    delta: FloatArray
    b: FloatArray
    c: FloatArray
    c_factor: tuple[FloatArray, bool] | None = None
    h: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    z_tt: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    w: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    log_det_c: float = 0.0
    log_det_core: float = 0.0
    #: ``||I + G Z_TT||_1`` (for ``t > 1``; 0 otherwise).
    core_norm: float = 0.0

    @cached_property
    def core_error(self) -> float:
        """A first-order bound on ``||dW||`` from solving ``(I + G Z_TT) W = G`` in double
        precision: ``u cond_1(I + G Z_TT) ||W||_F`` (LU's backward error, ``u`` the unit
        roundoff), with ``(I + G Z_TT)^-1 = I - W Z_TT`` (no further factorization).

        ``Z_TT`` holds the covariance of the touched vertices, as large as ``L_r^-1``'s across
        a weak bridge, so the core's condition can pass ``1e6``; ``W`` then multiplies the
        large ``X^T X`` (A) or ``y_T`` (E), and its rounding error with it.
        """
        if self.touched.size <= 1:  # a 1 x 1 core has condition 1
            return UNIT_ROUNDOFF * math.sqrt(squares(self.w))
        inverse = np.eye(self.touched.size) - self.w @ self.z_tt
        condition = self.core_norm * float(np.abs(inverse).sum(axis=0).max())
        return UNIT_ROUNDOFF * condition * math.sqrt(squares(self.w))

    @classmethod
    def structure(
        cls, base: BlockLaplacian, new_count: int, edges: IntArray, blocks: FloatArray
    ) -> ExtensionPieces:
        """``T``, ``Delta``, ``B`` and ``C`` only (enough for products)."""
        n, b = base.node_count, base.block
        old_ends = edges[edges < n]
        touched = np.unique(old_ends[old_ends != 0])
        t = touched.size
        local = np.where(
            edges >= n, t + edges - n, np.searchsorted(touched, np.where(edges < n, edges, 0))
        )
        local = np.where(edges == 0, -1, local)
        size = t + new_count
        matrix = np.zeros((size + 1, size + 1, b, b))
        first, second = local[:, 0], local[:, 1]
        np.add.at(matrix, (first, first), blocks)
        np.add.at(matrix, (second, second), blocks)
        np.add.at(matrix, (first, second), -blocks)
        np.add.at(matrix, (second, first), -blocks)
        dense = matrix[:size, :size].transpose(0, 2, 1, 3).reshape(size * b, size * b)
        split = t * b
        rows = ((touched - 1)[:, None] * b + np.arange(b)).reshape(-1)
        return cls(rows, dense[:split, :split], dense[:split, split:], dense[split:, split:])

    @classmethod
    def of(
        cls,
        base: BlockLaplacian,
        new_count: int,
        edges: IntArray,
        blocks: FloatArray,
        inverse_entries: Callable[[IntArray], FloatArray] | None = None,
    ) -> ExtensionPieces | None:
        """All pieces, or ``None`` when the extended matrix is singular. ``Z_TT`` comes from
        ``inverse_entries`` (default: the base's cached inverse columns)."""
        if base.degenerate:
            return None
        s = cls.structure(base, new_count, edges, blocks)
        try:
            c_factor = sla.cho_factor(s.c, lower=True)
        except np.linalg.LinAlgError:
            return None
        log_det_c = 2.0 * float(np.log(np.diag(c_factor[0])).sum())
        h = sla.cho_solve(c_factor, s.b.T)
        g = s.delta - s.b @ h
        t = s.touched.size
        z_tt = (inverse_entries or base.inverse_entries)(s.touched)
        core = np.eye(t) + g @ z_tt
        sign, log_det_core = np.linalg.slogdet(core) if t else (1.0, 0.0)
        if sign <= 0 or not math.isfinite(log_det_core):
            return None
        w = np.linalg.solve(core, g) if t else np.zeros((0, 0))
        return cls(
            s.touched,
            s.delta,
            s.b,
            s.c,
            c_factor,
            h,
            z_tt,
            0.5 * (w + w.T),
            log_det_c,
            float(log_det_core),
            float(np.abs(core).sum(axis=0).max()) if t > 1 else 0.0,  # read by core_error
        )
