"""Weighted Laplacians of pose graphs, ``L_gamma = sum_j gamma_j E_j`` (paper eq. 11).

With ``gamma_j = ||Phi_j||_p`` a criterion of ``L_gamma`` approximates the same criterion of the
FIM (eq. 41); with ``gamma_j = lambda_min(Phi_j)`` and ``lambda_max(Phi_j)`` the criteria of the
two Laplacians bound it (Loewner order, eq. 31-32): ``L_min (x) I <= Y <= L_max (x) I``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from graph_opt.core.base.kiefer import (
    Criterion,
    conditioned_norms,
    kiefer_matrix_norms,
    kiefer_norm_errors,
)
from graph_opt.core.graph.graph_structure import is_connected
from graph_opt.core.graph.pose_graph import FloatArray, Group, IntArray, PoseGraph
from graph_opt.core.information.fim import Frame, edge_information, pose_adjoints
from graph_opt.core.linalg.gauged import BlockLaplacian


def laplacian_of_edges(
    node_count: int, edges: IntArray, weights: FloatArray, label: str = 'L_gamma'
) -> BlockLaplacian:
    """``L_gamma`` as a :class:`BlockLaplacian` (block size 1), named ``label`` in notes."""
    w = np.asarray(weights, dtype=float)
    return BlockLaplacian(
        node_count, edges, w.reshape(-1, 1, 1), is_connected(node_count, edges, w), label=label
    )


def weighted_laplacian(node_count: int, edges: IntArray, weights: FloatArray) -> sp.csr_matrix:
    """The weighted Laplacian ``L_gamma`` (paper eq. 11), assembled sparse ``n x n``.

    Examples
    --------
    >>> weighted_laplacian(3, np.array([[0, 1], [1, 2]]), np.array([2.0, 3.0])).toarray()
    array([[ 2., -2.,  0.],
           [-2.,  5., -3.],
           [ 0., -3.,  3.]])
    """
    return laplacian_of_edges(node_count, edges, weights).matrix


def edge_weights(graph: PoseGraph, criterion: Criterion, frame: Frame = Frame.LOCAL) -> FloatArray:
    """``gamma_j = ||Phi_j||_p`` of every edge for ``criterion`` (paper eq. 41)."""
    return kiefer_matrix_norms(edge_information(graph, frame), criterion)


def laplacian_matrix(graph: PoseGraph, weights: FloatArray) -> BlockLaplacian:
    """``L_gamma`` of ``graph`` with per-edge ``weights``."""
    return laplacian_of_edges(graph.node_count, graph.gauge_edges, weights)


def accurate_edge_weights(
    graph: PoseGraph, criterion: Criterion, frame: Frame = Frame.LOCAL
) -> tuple[FloatArray, FloatArray]:
    """``gamma_j = ||Phi_j||_p`` in ``frame`` accurate relative to itself, and error bounds.

    Returns
    -------
    weights, errors
        ``(m,)`` each: the weights (:func:`accurate_norms` of :func:`weight_sources`) and
        bounds on their relative errors.

    Notes
    -----
    The bound is ``4 b (eps_x kappa_s + eps)`` with ``kappa_s`` the condition of the
    diagonally scaled block that is factored (the recorded one, or the frame's where
    :func:`weight_sources` takes it; :func:`~graph_opt.core.base.kiefer.kiefer_norm_errors`,
    ``eps_x`` the extended precision's); T's and E~'s are ``4 b eps`` in any frame; blocks
    that are not positive definite have an infinite bound.
    """
    sources = weight_sources(graph, frame)
    source, in_frame = sources.source, sources.in_frame
    adjoints = None if sources.from_poses is None else sources.adjoints
    if criterion in (Criterion.T, Criterion.ETILDE) or source.shape[0] == 0:
        return kiefer_matrix_norms(in_frame, criterion), kiefer_norm_errors(in_frame, criterion)
    b = source.shape[-1]
    eps = float(np.finfo(float).eps)
    extended = float(np.finfo(np.longdouble).eps)
    weights, definite, plain = _accurate_norms([criterion], source, in_frame, adjoints)
    errors = kiefer_norm_errors(source, criterion) * (extended / eps) + 4.0 * b * eps
    errors[plain] = kiefer_norm_errors(in_frame[plain], criterion)
    errors[~definite] = np.inf
    return weights[criterion], errors


@dataclass(frozen=True)
class WeightSources:
    """What :func:`accurate_norms` takes for a graph's edges (:func:`weight_sources`).

    ``in_frame`` is ``Phi_j`` in ``frame``; ``source`` the block to factor: the recorded
    ``Phi'_j`` where :meth:`adjoints` gives ``Ad(X_i)`` of the ``from`` vertex (rows
    ``from_poses``), else ``in_frame`` (the local frame, no poses: ``from_poses`` None).
    """

    source: FloatArray
    in_frame: FloatArray
    group: Group
    frame: Frame
    from_poses: FloatArray | None = None
    #: Merged edges with a part recorded in the other direction (no single ``X_i``): their
    #: block in ``frame`` is factored, with ``Ad = I``.
    merged: NDArray[np.bool_] | None = None

    def adjoints(self) -> FloatArray:
        """``(m, b, b)`` ``Ad(X_i)`` per edge (``I`` for :attr:`merged` edges)."""
        assert self.from_poses is not None
        found = pose_adjoints(self.group, self.from_poses, self.frame)
        if self.merged is not None:
            found[self.merged] = np.eye(self.source.shape[-1])
        return found

    def norms(self, criteria: Sequence[Criterion], start: int = 0) -> dict[Criterion, FloatArray]:
        """:func:`accurate_norms` of the edges from ``start`` on."""
        if self.from_poses is None:
            source = self.source[start:]
            same = self.in_frame is self.source  # the local frame: one stack
            return accurate_norms(criteria, source, source if same else self.in_frame[start:])
        tail = WeightSources(
            self.source[start:],
            self.in_frame[start:],
            self.group,
            self.frame,
            self.from_poses[start:],
            None if self.merged is None else self.merged[start:],
        )
        return accurate_norms(criteria, tail.source, tail.in_frame, tail.adjoints)


def weight_sources(graph: PoseGraph, frame: Frame) -> WeightSources:
    """The :class:`WeightSources` of ``graph``'s edges in ``frame``: ``in_frame`` as
    :func:`~graph_opt.core.information.fim.edge_information`; in the local frame, or without
    poses, ``source`` is it; otherwise the recorded blocks, but for merged edges with a part
    recorded in the other direction, which take their block in ``frame``."""
    in_frame = edge_information(graph, frame)
    if frame is Frame.LOCAL or graph.poses is None or graph.edge_count == 0:
        return WeightSources(in_frame, in_frame, graph.group, frame)
    source, merged = graph.information, None
    against = graph.reversed_information
    if against is not None:
        both = np.any(against != 0.0, axis=(1, 2))
        if both.any():
            source, merged = source.copy(), both
            source[both] = in_frame[both]
    rows = graph.poses[graph.edges[:, 0]]
    return WeightSources(source, in_frame, graph.group, frame, rows, merged)


def accurate_norms(
    criteria: Sequence[Criterion],
    source: FloatArray,
    in_frame: FloatArray,
    adjoints: FloatArray | Callable[[], FloatArray] | None = None,
) -> dict[Criterion, FloatArray]:
    """``||Phi_j||_p`` of a stack of edge blocks for each criterion, accurate relative to
    themselves whatever the frame: the weights of every ``L_gamma`` (paper eq. 41).

    Parameters
    ----------
    criteria
        The criteria ``p``.
    source
        ``(m, b, b)``: ``Phi'_j`` as recorded when ``adjoints`` is given, else ``Phi_j``.
    in_frame
        ``(m, b, b)``: ``Phi_j = Ad^-T Phi'_j Ad^-1`` in the frame of the criteria.
    adjoints
        ``(m, b, b)`` ``Ad(X_i)`` of each edge's ``from`` vertex (or a function that makes
        them, called only when a block needs them), or None (``source`` is ``in_frame``).

    Notes
    -----
    ``det Ad = 1``, so D's weight ``det(Phi_j)^(1/b) = det(Phi'_j)^(1/b)`` is frame-invariant
    and is taken from ``source``; A's and E's come from ``Phi_j^-1 = G G^T`` with
    ``G = Ad R^-T`` (``Phi'_j = R R^T``): ``b / ||G||_F^2`` and ``1 / lambda_max(G G^T)``, so
    they depend on the recorded block's condition, not on the frame's (a block 1000 m from the
    origin has condition ~1e12 in the adjoint frame, and ``eigvalsh``'s smallest eigenvalue of
    it is wrong in every digit). The Cholesky factor, its inverse and ``G`` are formed in
    extended precision (``numpy.longdouble``), one factorization shared by D, A and E. Blocks
    of condition at most 100 in the frame (:func:`~graph_opt.core.base.kiefer.
    conditioned_norms`, most of a SLAM graph's in the local frame) need none of it: their
    :func:`~graph_opt.core.base.kiefer.kiefer_matrix_norms` are accurate to 3e-13. T's and
    E~'s come from ``in_frame`` (accurate in any frame). Blocks that are not positive definite
    take :func:`~graph_opt.core.base.kiefer.kiefer_matrix_norms` of ``in_frame``.

    Examples
    --------
    >>> phi = np.array([[[4.0, 0.0], [0.0, 1.0]]])
    >>> w = accurate_norms([Criterion.D, Criterion.A, Criterion.E], phi, phi)
    >>> [round(float(w[c][0]), 12) for c in (Criterion.D, Criterion.A, Criterion.E)]
    [2.0, 1.6, 1.0]
    """
    m = source.shape[0]
    if adjoints is None and in_frame is source and _all_equal(source):
        # One information matrix on every edge (many datasets): its norms once, the same
        # values bit for bit (a block's norm depends on that block alone), taken from a stack
        # of two so that it is computed as a stack is.
        found = _accurate_norms(criteria, source[:2], source[:2], None)[0]
        return {c: np.full(m, values[0]) for c, values in found.items()}
    return _accurate_norms(criteria, source, in_frame, adjoints)[0]


#: Leading blocks compared first by :func:`_all_equal` (a stack that differs there costs a
#: few microseconds).
_EQUAL_SAMPLE = 64


def _all_equal(blocks: FloatArray) -> bool:
    """Whether a stack of at least two float64 blocks holds one block, bit for bit."""
    m = blocks.shape[0]
    if m < 2 or blocks.dtype != np.float64:
        return False
    rows = np.ascontiguousarray(blocks).reshape(m, -1).view(np.uint64)
    if not bool((rows[:_EQUAL_SAMPLE] == rows[0]).all()):
        return False
    return bool((rows == rows[0]).all())


def _accurate_norms(
    criteria: Sequence[Criterion],
    source: FloatArray,
    in_frame: FloatArray,
    adjoints: FloatArray | Callable[[], FloatArray] | None,
) -> tuple[dict[Criterion, FloatArray], NDArray[np.bool_], NDArray[np.bool_]]:
    """:func:`accurate_norms`, which ``source`` blocks are positive definite, and which blocks
    were taken in double precision (well conditioned in ``frame``)."""
    m, b = source.shape[0], source.shape[-1]
    out: dict[Criterion, FloatArray] = {}
    factored = [c for c in criteria if c in (Criterion.D, Criterion.A, Criterion.E)]
    definite = np.ones(m, dtype=bool)
    for c in criteria:
        if c not in factored or m == 0:
            out[c] = kiefer_matrix_norms(in_frame, c)
    if not factored or m == 0:
        return out, definite, np.ones(m, dtype=bool)
    # Blocks of condition at most 100 in the frame: double precision resolves them to 3e-13.
    first, plain = conditioned_norms(in_frame, factored[0])
    hard = np.flatnonzero(~plain)
    for c in factored:
        out[c] = first if c is factored[0] else np.zeros(m)
        if c is not factored[0]:
            out[c][plain] = kiefer_matrix_norms(in_frame[plain], c)
    if hard.size == 0:
        return out, definite, plain
    if callable(adjoints):
        adjoints = adjoints()
    lower, hard_definite = _extended_cholesky(source[hard])
    definite[hard] = hard_definite
    kept = hard[hard_definite]
    g: NDArray[np.longdouble] | None = None
    for c in factored:
        if c is Criterion.D:
            # log det = 2 sum log R_kk (the pivots of blocks not definite are 1: left out)
            log_det = 2.0 * np.log(np.diagonal(lower, axis1=0, axis2=1)).sum(axis=1)
            out[c][kept] = np.exp(log_det[hard_definite] / b).astype(float)
        else:
            if g is None:
                g = _inverse_transpose(lower[:, :, hard_definite])
                if adjoints is not None:
                    ad = np.moveaxis(adjoints[kept], 0, -1).astype(np.longdouble)
                    g = np.einsum('ikm,kjm->ijm', ad, g)
            if c is Criterion.A:
                out[c][kept] = (b / (g * g).sum(axis=(0, 1))).astype(float)
            else:
                covariance = np.einsum('ikm,jkm->mij', g, g).astype(float)
                out[c][kept] = 1.0 / np.linalg.eigvalsh(covariance)[:, -1]
        rest = hard[~hard_definite]
        if rest.size:
            out[c][rest] = kiefer_matrix_norms(in_frame[rest], c)
    return out, definite, plain


def _extended_cholesky(blocks: FloatArray) -> tuple[NDArray[np.longdouble], NDArray[np.bool_]]:
    """Lower Cholesky factors ``R`` (``B_j = R R^T``) laid out ``(b, b, m)`` and which blocks
    are positive definite, in ``numpy.longdouble`` across the stack (a block that is not has
    pivots of 1 where its own are not positive)."""
    x = np.moveaxis(blocks, 0, -1).astype(np.longdouble)
    b, m = x.shape[0], x.shape[-1]
    lower = np.zeros_like(x)
    definite = np.ones(m, dtype=bool)
    for j in range(b):
        pivot = x[j, j] - (lower[j, :j] ** 2).sum(axis=0)
        positive = pivot > 0.0
        definite &= positive
        root = np.sqrt(np.where(positive, pivot, 1.0))
        lower[j, j] = root
        if j + 1 < b:
            inner = (lower[j + 1 :, :j] * lower[j, :j][None]).sum(axis=1)
            lower[j + 1 :, j] = (x[j + 1 :, j] - inner) / root
    return lower, definite


def _inverse_transpose(lower: NDArray[np.longdouble]) -> NDArray[np.longdouble]:
    """``R^-T`` of lower triangular ``(b, b, m)`` factors, the same layout."""
    b = lower.shape[0]
    inverse = np.zeros_like(lower)
    for i in range(b):
        inverse[i, i] = 1.0 / lower[i, i]
        for j in range(i):
            inverse[i, j] = -(lower[i, j:i] * inverse[j:i, j]).sum(axis=0) / lower[i, i]
    return np.swapaxes(inverse, 0, 1)
