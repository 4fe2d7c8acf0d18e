"""Weighted Laplacians of pose graphs, ``L_gamma = sum_j gamma_j E_j`` (paper eq. 11).

With ``gamma_j = ||Phi_j||_p`` a criterion of ``L_gamma`` approximates the same criterion of the
FIM (eq. 41); with ``gamma_j = lambda_min(Phi_j)`` and ``lambda_max(Phi_j)`` the criteria of the
two Laplacians bound it (Loewner order, eq. 31-32): ``L_min (x) I <= Y <= L_max (x) I``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms
from graph_opt.core.graph.graph_structure import is_connected
from graph_opt.core.graph.pose_graph import FloatArray, IntArray, PoseGraph
from graph_opt.core.information.fim import Frame, edge_information
from graph_opt.core.linalg.gauged import BlockLaplacian


def laplacian_of_edges(node_count: int, edges: IntArray, weights: FloatArray) -> BlockLaplacian:
    """``L_gamma`` as a :class:`BlockLaplacian` (block size 1)."""
    w = np.asarray(weights, dtype=float)
    return BlockLaplacian(
        node_count, edges, w.reshape(-1, 1, 1), is_connected(node_count, edges, w)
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
