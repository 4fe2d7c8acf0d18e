"""A block Laplacian's log-determinant with a bound on its error, and the fallbacks behind it.

A sparse factorization ``L D L^T`` of ``M_r`` is exact for ``M_r + E``; to first order its
log-determinant is off by ``tr(M_r^-1 E)``, at most ``||E||_2 tr(M_r^-1)`` (von Neumann's trace
inequality; the growth experiment's :func:`~graph_opt.core.growth.growth_checks.log_det_trust`).
:func:`log_det_estimate` takes the pivots' sum when that bound is small, else the sum over the
pieces a graph's bridges leave (:mod:`~graph_opt.core.linalg.pieces`, each piece checked the
same way), else the dense square root's singular values, and returns the value with the smallest
bound, which D (eq. 4) is certified or marked by.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from graph_opt.core.base.kiefer import Spectrum
from graph_opt.core.graph.pose_graph import FloatArray
from graph_opt.core.linalg.gauged_operator import CERTIFIED_RESIDUAL
from graph_opt.core.linalg.pieces import block_log_dets, piece_decomposition, piece_members

if TYPE_CHECKING:
    from graph_opt.core.linalg.gauged import BlockLaplacian

#: Largest ``N`` whose criteria fall back to the dense square root's singular values when
#: the sparse path cannot vouch for them (a few seconds at this size).
DENSE_FALLBACK_SIZE = 1500
#: Largest relative error of D (uncertainty of ``log det M_r`` per eigenvalue) certified.
D_CERTIFIED = CERTIFIED_RESIDUAL

Estimate = tuple[float, float, str]


#: A block's Cholesky pivot above this fraction of its diagonal entry is a true one: a
#: rank-deficient ``b x b`` block leaves round-off pivots of ``~ b eps`` of it.
DEFINITE_BLOCK_PIVOT = 1e-12


def positive_definite_blocks(blocks: FloatArray) -> np.ndarray:
    """Which ``(m, b, b)`` blocks are positive definite beyond round-off, ``(m,)`` booleans.

    A block counts when Cholesky factors it with every pivot above
    :data:`DEFINITE_BLOCK_PIVOT` of its diagonal entry.

    Examples
    --------
    >>> blocks = np.stack([np.eye(2), np.diag([1.0, 0.0]), np.ones((2, 2))])
    >>> positive_definite_blocks(blocks).tolist()
    [True, False, False]
    """
    found = np.zeros(blocks.shape[0], dtype=bool)
    diagonal = np.diagonal(blocks, axis1=1, axis2=2)
    for j, block in enumerate(blocks):
        try:
            root = np.linalg.cholesky(block)
        except np.linalg.LinAlgError:
            continue
        pivots = np.diagonal(root) ** 2
        found[j] = bool(np.all(pivots > DEFINITE_BLOCK_PIVOT * diagonal[j]))
    return found


def dense_relative_errors(lam: FloatArray) -> FloatArray:
    """Bounds on the relative errors of eigenvalues ``lam`` (ascending) found as squared
    singular values of a square root: ``2 p eps sqrt(lambda_max / lambda)``, ``p = 4 sqrt(N)``
    (the SVD's absolute error ``p eps sigma_max``; infinite for a zero eigenvalue)."""
    eps = float(np.finfo(float).eps)
    factor = 8.0 * math.sqrt(lam.size) * eps
    with np.errstate(divide='ignore'):
        return np.asarray(factor * np.sqrt(lam[-1] / np.maximum(lam, 0.0)))


def log_det_estimate(matrix: BlockLaplacian) -> Estimate:
    """The best ``log det M_r`` of ``matrix``, a bound on its error, and how it was found.

    In turn, stopping at the first whose bound is at most :data:`D_CERTIFIED` per eigenvalue:
    the factorization's pivots (:func:`factored_uncertainty`), the sum over pieces and
    bridges (:func:`piecewise_log_det`), the dense square root (``N`` up to
    :data:`DENSE_FALLBACK_SIZE`, :func:`dense_relative_errors`). Otherwise the one with the
    smallest bound; NaN with an infinite bound when none had a value.
    """
    if matrix.size == 0:
        return 0.0, 0.0, 'empty matrix'
    limit = D_CERTIFIED * max(matrix.size, 1)
    best: Estimate = (math.nan, math.inf, 'no factorization, bridge or dense fallback')
    factor = matrix.factor
    if factor.lu is not None:
        best = (factor.log_det, factored_uncertainty(matrix), 'factorization')
        if best[1] <= limit:
            return best
    pieces = piecewise_log_det(matrix)
    if pieces is not None and pieces[1] < best[1]:
        best = pieces
        if best[1] <= limit:
            return best
    if matrix.size <= DENSE_FALLBACK_SIZE:
        lam = matrix.eigenvalues(Spectrum.ANCHORED)
        if lam.size and lam[0] > 0.0:
            error = float(dense_relative_errors(lam).sum())
            if error < best[1]:
                best = (float(math.fsum(np.log(lam))), error, 'dense square root')
    return best


def factored_uncertainty(matrix: BlockLaplacian) -> float:
    """``||E||_2 tr(M_r^-1)`` plus summation rounding for the factorization's log det.

    ``||E||_2`` is estimated by the residual of one unrefined solve of a random right-hand
    side against the square-root product (the residual is ``E x``); ``tr(M_r^-1)`` is the
    trace A uses when it is known, else selected inversion's.
    """
    factor = matrix.factor
    lu = factor.lu
    assert lu is not None
    size = matrix.size
    probe = np.random.default_rng(1).standard_normal(size)
    x = np.asarray(lu.solve(probe))
    norm = float(np.linalg.norm(x))
    if not math.isfinite(norm) or norm == 0.0:
        return math.inf
    backward = float(np.linalg.norm(probe - matrix.apply_reduced(x))) / norm
    known = matrix.__dict__.get('_reduced_trace_of_inverse')
    if known is not None:
        trace = float(known)
    else:
        trace = float(np.abs(factor.inverse_diagonal()).sum())
    if not math.isfinite(trace):
        return math.inf
    rounding = 16.0 * float(np.finfo(float).eps) * (size + abs(factor.log_det))
    return backward * trace + rounding


def piecewise_log_det(matrix: BlockLaplacian) -> Estimate | None:
    """``log det M_r`` summed over the pieces and the bridges' blocks
    (:func:`~graph_opt.core.linalg.pieces.piece_decomposition`); None without a bridge, or
    when a bridge's block is not positive definite."""
    if not matrix.definite or matrix.edges.shape[0] == 0:
        return None
    pieces = piece_decomposition(matrix.node_count, matrix.edges)
    if not pieces.bridges.any():
        return None
    logs, errors = block_log_dets(matrix.blocks[pieces.bridges])
    if not np.all(np.isfinite(logs)):
        return None
    terms, uncertainty = logs.tolist(), float(errors.sum())
    for vertices, ids, local in piece_members(pieces, matrix.edges):
        part = type(matrix)(
            vertices.size, local, matrix.blocks[ids], True, matrix.ordering, label=matrix.label
        )
        value, error, _ = part.log_det_estimate
        terms.append(value)
        uncertainty += error
    bridges = int(pieces.bridges.sum())
    how = f'sum over {pieces.count} pieces joined by {bridges} bridges'
    return float(math.fsum(terms)), uncertainty, how
