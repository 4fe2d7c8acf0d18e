"""Selected inversion: the diagonal of ``M^-1`` from a sparse ``L D L^T`` factorization.

Takahashi's recurrences give the entries of ``Z = M^-1`` on the filled pattern of ``L``
without forming any other entry: going from the last column to the first,

    Z[S, j] = -Z[S, S] L[S, j],     Z[j, j] = 1 / d_j - L[S, j]^T Z[S, j],

where ``S`` is the structure of column ``j`` below the diagonal. ``S`` is a clique of the
filled graph, so every ``Z[S, S]`` needed is already known. The cost is
``sum_j |S_j|^2``, far below the ``N`` solves of forming the inverse column by column.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from graph_opt.core.pose_graph import FloatArray, IntArray


def filled_pattern(matrix: sp.spmatrix) -> tuple[IntArray, IntArray]:
    """Structure of the Cholesky factor of a symmetric matrix, by its elimination tree.

    Returns
    -------
    indptr, indices
        CSC column pointers and sorted row indices of ``L`` (diagonal included, first in
        each column).

    Notes
    -----
    ``struct(L_j) = struct(A_j, below j) U (U_{children c} struct(L_c) minus j)``, and the
    parent of ``j`` in the elimination tree is the smallest row of ``struct(L_j)``.
    """
    n = matrix.shape[0]
    lower = sp.csc_matrix(sp.tril(matrix, format='csc'))
    lower.sort_indices()
    children: list[list[int]] = [[] for _ in range(n)]
    structures: list[IntArray] = []
    for j in range(n):
        rows = lower.indices[lower.indptr[j] : lower.indptr[j + 1]].astype(np.int64)
        parts = [rows[rows > j]]
        for child in children[j]:
            below = structures[child]
            parts.append(below[below > j])
        structure = np.unique(np.concatenate(parts)) if len(parts) > 1 else parts[0]
        structures.append(structure)
        if structure.size:
            children[int(structure[0])].append(j)
    counts = np.array([s.size + 1 for s in structures], dtype=np.int64)
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    indices = np.concatenate([np.concatenate([[j], s]) for j, s in enumerate(structures)]).astype(
        np.int64
    )
    return indptr, indices


def selected_inverse_diagonal(
    indptr: IntArray, indices: IntArray, lower_values: FloatArray, pivots: FloatArray
) -> FloatArray:
    """Diagonal of ``(L D L^T)^-1`` with unit-lower ``L`` on a filled pattern.

    Parameters
    ----------
    indptr, indices
        The filled pattern (:func:`filled_pattern`): sorted rows, diagonal first.
    lower_values
        ``L``'s values on that pattern (ones on the diagonal; zeros where ``L`` has none).
    pivots
        ``d``, the diagonal of ``D``.

    Examples
    --------
    The path Laplacian ``[[2, -1], [-1, 1]]`` is ``L D L^T`` with ``L_10 = -1/2`` and
    ``d = (2, 1/2)``; its inverse is ``[[1, 1], [1, 2]]``:

    >>> selected_inverse_diagonal(
    ...     np.array([0, 2, 3]), np.array([0, 1, 1]), np.array([1.0, -0.5, 1.0]),
    ...     np.array([2.0, 0.5])).tolist()
    [1.0, 2.0]
    """
    n = indptr.size - 1
    keys = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr)) * n + indices
    z = np.zeros(indices.size)
    for j in range(n - 1, -1, -1):
        start, end = int(indptr[j]), int(indptr[j + 1])
        below = indices[start + 1 : end]
        if below.size == 0:
            z[start] = 1.0 / pivots[j]
            continue
        column = lower_values[start + 1 : end]
        a, b = np.triu_indices(below.size)
        position = np.searchsorted(keys, below[a] * n + below[b])
        block = np.empty((below.size, below.size))
        block[a, b] = z[position]
        block[b, a] = z[position]
        solved = -(block @ column)
        z[start + 1 : end] = solved
        z[start] = 1.0 / pivots[j] - column @ solved
    return z[indptr[:-1]]
