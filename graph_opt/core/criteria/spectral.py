"""Connectivity indices of weighted graphs, from the unreduced Laplacian (paper Sec. III-D).

These are graph indices under their own names, not criteria: ``mu_2`` (algebraic
connectivity) is E-opt only in the paper's ``NONZERO`` convention, while graph_opt's default
E-opt is ``lambda_min`` of the anchored ``L_r``. All work in log space or by sparse solves, so
they do not overflow at 100k vertices.
"""

from __future__ import annotations

import math

import numpy as np

from graph_opt.core.base.kiefer import Spectrum
from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.information.laplacian import laplacian_of_edges


def log_spanning_tree_count(node_count: int, edges: IntArray, weights: FloatArray) -> float:
    """Natural log of the weighted spanning-tree count ``t(G_gamma)`` (paper eq. 14-15).

    Notes
    -----
    Kirchhoff's matrix-tree theorem: ``t(G_gamma) = det(L_r) = (1/n) prod_{k>=2} mu_k``, taken
    as the log-determinant of a sparse factorization of ``L_r``. ``-inf`` for a disconnected
    graph; 0 for a single vertex.

    Examples
    --------
    The complete graph on 5 vertices has ``5^3 = 125`` spanning trees:

    >>> import itertools
    >>> k5 = np.array(list(itertools.combinations(range(5), 2)))
    >>> round(math.exp(log_spanning_tree_count(5, k5, np.ones(10))), 6)
    125.0
    """
    return laplacian_of_edges(node_count, edges, weights).log_det(Spectrum.ANCHORED)


def algebraic_connectivity(node_count: int, edges: IntArray, weights: FloatArray) -> float:
    """``mu_2``, the second-smallest eigenvalue of the unreduced ``L_gamma`` (paper eq. 16).

    0 for a disconnected graph, NaN for fewer than two vertices.

    Examples
    --------
    The path on 3 vertices has Laplacian eigenvalues 0, 1, 3:

    >>> round(algebraic_connectivity(3, np.array([[0, 1], [1, 2]]), np.ones(2)), 9)
    1.0
    """
    if node_count < 2:
        return math.nan
    return laplacian_of_edges(node_count, edges, weights).smallest_eigenvalue(Spectrum.NONZERO)


def kirchhoff_index(node_count: int, edges: IntArray, weights: FloatArray) -> float:
    """Kirchhoff index ``K(G_gamma) = n sum_{k>=2} 1/mu_k = n tr(L^+)`` (paper eq. 17).

    The sum of effective resistances over all vertex pairs; ``inf`` when disconnected.

    Examples
    --------
    For the path on 3 vertices: ``3 (1/1 + 1/3) = 4``:

    >>> round(kirchhoff_index(3, np.array([[0, 1], [1, 2]]), np.ones(2)), 9)
    4.0
    """
    lap = laplacian_of_edges(node_count, edges, weights)
    return node_count * lap.trace_of_inverse(Spectrum.NONZERO)


def average_weighted_degree(node_count: int, weights: FloatArray) -> float:
    """``2 sum_j gamma_j / n``; with unit weights the average degree ``d = 2m/n``."""
    return 2.0 * float(np.sum(weights)) / node_count if node_count else math.nan
