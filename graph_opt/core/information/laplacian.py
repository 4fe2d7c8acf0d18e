"""Weighted Laplacians of pose graphs, ``L_gamma = sum_j gamma_j E_j`` (paper eq. 11).

With ``gamma_j = ||Phi_j||_p`` a criterion of ``L_gamma`` approximates the same criterion of the
FIM (eq. 41); with ``gamma_j = lambda_min(Phi_j)`` and ``lambda_max(Phi_j)`` the criteria of the
two Laplacians bound it (Loewner order, eq. 31-32): ``L_min (x) I <= Y <= L_max (x) I``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms, kiefer_norm_errors
from graph_opt.core.graph.graph_structure import is_connected
from graph_opt.core.graph.pose_graph import FloatArray, IntArray, PoseGraph
from graph_opt.core.information.fim import Frame, edge_information, frame_adjoints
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
        ``(m,)`` each: the weights and bounds on their relative errors.

    Notes
    -----
    In the rotated and adjoint frames ``Phi_j = Ad^T Phi'_j Ad`` with ``det Ad = 1``, so D's
    weight ``det(Phi_j)^(1/l) = det(Phi'_j)^(1/l)`` is frame-invariant and is taken from the
    recorded ``Phi'_j``; A's and E's come from ``Phi_j^-1 = G G^T`` with ``G = Ad(X_i) R^-T``
    (``Phi'_j = R R^T``): ``b / ||G||_F^2`` and ``1 / lambda_max(G G^T)``, so they depend on the
    recorded block's condition, not on the frame's (a block 1000 m from the origin has
    condition ~1e12 in the adjoint frame, and ``eigvalsh``'s smallest eigenvalue of it is wrong
    in every digit). The Cholesky factor, its inverse and ``G`` are formed in extended
    precision (``numpy.longdouble``); the bound is ``4 b (eps_x kappa_s + eps)`` with
    ``kappa_s`` the condition of the diagonally scaled block
    (:func:`~graph_opt.core.base.kiefer.kiefer_norm_errors`, ``eps_x`` the extended
    precision's). T's and E~'s are accurate in any frame (``4 b eps``). Merged edges recorded
    in both directions, and the local frame, take ``G = R^-T`` of the block in ``frame``;
    blocks that are not positive definite take ``eigvalsh`` (clipped at 0) with an infinite
    bound.
    """
    adjoints = frame_adjoints(graph, frame)
    source = graph.information if adjoints is not None else edge_information(graph, frame)
    if criterion in (Criterion.T, Criterion.ETILDE) or source.shape[0] == 0:
        phi = edge_information(graph, frame)
        return kiefer_matrix_norms(phi, criterion), kiefer_norm_errors(phi, criterion)
    b = source.shape[-1]
    eps = float(np.finfo(float).eps)
    extended = float(np.finfo(np.longdouble).eps)
    errors = kiefer_norm_errors(source, criterion) * (extended / eps) + 4.0 * b * eps
    log_det, inverse_root, definite = _extended_cholesky(source)
    errors[~definite] = np.inf
    weights = np.zeros(source.shape[0])
    if criterion is Criterion.D:
        weights[definite] = np.exp(log_det[definite] / b).astype(float)
    else:
        g = inverse_root[definite]
        if adjoints is not None:
            g = adjoints[definite].astype(np.longdouble) @ g
        if criterion is Criterion.A:
            weights[definite] = (b / np.einsum('mij,mij->m', g, g)).astype(float)
        else:
            covariance = (g @ np.swapaxes(g, 1, 2)).astype(float)
            weights[definite] = 1.0 / np.linalg.eigvalsh(covariance)[:, -1]
    rest = ~definite
    if rest.any():
        weights[rest] = kiefer_matrix_norms(edge_information(graph, frame)[rest], criterion)
    return weights, errors


def _extended_cholesky(
    blocks: FloatArray,
) -> tuple[NDArray[np.longdouble], NDArray[np.longdouble], NDArray[np.bool_]]:
    """``log det B_j``, ``R^-T`` (``B_j = R R^T``, ``R`` lower) and which blocks are positive
    definite, by Cholesky in ``numpy.longdouble`` across the stack."""
    x = blocks.astype(np.longdouble)
    m, b = x.shape[0], x.shape[-1]
    lower = np.zeros_like(x)
    definite = np.ones(m, dtype=bool)
    for j in range(b):
        pivot = x[:, j, j] - np.sum(lower[:, j, :j] ** 2, axis=1)
        definite &= pivot > 0.0
        root = np.sqrt(np.where(pivot > 0.0, pivot, 1.0))
        lower[:, j, j] = root
        for i in range(j + 1, b):
            lower[:, i, j] = (
                x[:, i, j] - np.sum(lower[:, i, :j] * lower[:, j, :j], axis=1)
            ) / root
    log_det = 2.0 * np.sum(np.log(np.diagonal(lower, axis1=1, axis2=2)), axis=1)
    inverse = np.zeros_like(x)
    for i in range(b):
        inverse[:, i, i] = 1.0 / lower[:, i, i]
        for j in range(i):
            inverse[:, i, j] = (
                -np.einsum('mk,mk->m', lower[:, i, j:i], inverse[:, j:i, j]) / lower[:, i, i]
            )
    return log_det, np.swapaxes(inverse, 1, 2), definite
