"""Sparse factorizations of reduced block Laplacians, and the block helpers they need.

:class:`Factor` holds one fill-reducing factorization of ``M_r``
(:mod:`graph_opt.core.linalg.ordering`): its solves, its log-determinant from the pivots, whether a
pivot vanished, and the diagonal of the inverse by supernodal selected inversion
(:mod:`graph_opt.core.linalg.supernodal`). :func:`block_diagonal` and
:func:`symmetric_sqrt_factors` build the square-root form ``M = B^T W B`` of
:class:`graph_opt.core.linalg.gauged.BlockLaplacian`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from graph_opt.core.graph.pose_graph import FloatArray
from graph_opt.core.linalg.ordering import (
    EliminationOrder,
    Ordering,
    PermutedLU,
    QdldlLU,
    factorize,
    pattern_order,
)
from graph_opt.core.linalg.selected_inverse import filled_pattern
from graph_opt.core.linalg.supernodal import supernodal_inverse_diagonal

#: A pivot of ``L D L^T`` below this fraction of its diagonal entry counts as zero, for a
#: matrix whose structure does not prove it positive definite (:func:`singular_by_pivots`).
_SINGULAR_PIVOT = 1e-13


#: Entries of a block ``M_r`` beyond which :class:`~graph_opt.core.linalg.gauged.BlockLaplacian`
#: has it factored by ``qdldl`` (AMD) instead of SuperLU in the vertex graph's order: SuperLU
#: reserves about 20 nnz(M_r) of address space before it starts (8.4 GB for a 380,000-vertex
#: SE(2) chain, 1e7 entries, whose factor holds 5.7e6), qdldl what its symbolic analysis counts.
#: Every bundled dataset's FIM is below it (garage's has 0.51e6 entries).
SUPERLU_MAX_ENTRIES = 2_000_000


def singular_by_pivots(pivots: FloatArray, diagonal: FloatArray, definite: bool) -> bool:
    """Whether a factored ``L D L^T`` leaves its matrix singular, from what the pivots vouch for.

    Parameters
    ----------
    pivots
        ``D``'s entries, in elimination order.
    diagonal
        The matrix's diagonal entries in the same order.
    definite
        The matrix is positive definite by its structure (a block Laplacian whose edges with
        positive-definite blocks connect every vertex, reduced at one of them).

    Notes
    -----
    A non-positive or non-finite pivot always fails: the factor cannot vouch for the matrix,
    and its callers fall back or mark the values that depend on it. A structurally definite
    matrix is positive definite in exact arithmetic, so a small positive pivot is a true one
    (two maps joined by one edge of 1e-12 of the others' information have pivots of 1e-14 of
    their diagonal), whose accuracy the log-determinant's backward-error check measures
    (:meth:`~graph_opt.core.linalg.gauged.BlockLaplacian.log_det_uncertainty`). Otherwise a
    pivot below ``1e-13`` of its diagonal entry counts as zero (rank-deficient information
    leaves round-off pivots of 2e-14 relative and less; the worst well-posed bundled FIM,
    INTEL's, has 3e-11).

    Examples
    --------
    >>> singular_by_pivots(np.array([1.0, 1e-15]), np.array([1.0, 1.0]), definite=True)
    False
    >>> singular_by_pivots(np.array([1.0, 1e-15]), np.array([1.0, 1.0]), definite=False)
    True
    """
    if not (np.all(np.isfinite(pivots)) and np.all(pivots > 0.0)):
        return True
    if definite:
        return False
    return not bool(np.all(pivots > _SINGULAR_PIVOT * np.maximum(diagonal, 1e-300)))


def block_diagonal(blocks: FloatArray) -> sp.csr_matrix:
    """The block-diagonal sparse matrix of ``(m, b, b)`` blocks."""
    m, b = blocks.shape[0], blocks.shape[-1]
    rows = np.repeat(np.arange(m * b), b)
    cols = (np.arange(m)[:, None, None] * b + np.arange(b)[None, None, :]).repeat(b, axis=1)
    return sp.csr_matrix((blocks.reshape(-1), (rows, cols.reshape(-1))), shape=(m * b, m * b))


def symmetric_sqrt_factors(blocks: FloatArray) -> FloatArray:
    """``S_j`` with ``S_j^T S_j = B_j`` for PSD blocks: Cholesky, else eigendecomposition.

    Notes
    -----
    Cholesky is componentwise backward stable, so it keeps the weak directions of a graded
    block: an adjoint-frame block ``Ad^T Phi' Ad`` with 1e4 m lever arms has eigenvalues from
    0.5 to 2e14, and ``eigh`` returns the small one with an absolute error of
    ``eps ||B_j||`` (8% here), which moved the dense reference's ``tr(Y_r^-1)`` by 0.8% on
    such a graph while the factorization, selected inversion and ``Phi'^(1/2) Ad`` agreed to
    1e-8. Blocks that are only semidefinite (Cholesky fails) take the eigendecomposition.
    """
    try:
        return np.asarray(np.swapaxes(np.linalg.cholesky(blocks), 1, 2))
    except np.linalg.LinAlgError:
        pass
    roots = np.zeros_like(blocks)
    definite = np.zeros(blocks.shape[0], dtype=bool)
    for j, block in enumerate(blocks):
        try:
            roots[j] = np.linalg.cholesky(block).T
            definite[j] = True
        except np.linalg.LinAlgError:
            pass
    if not definite.all():
        lam, vec = np.linalg.eigh(blocks[~definite])
        roots[~definite] = np.sqrt(np.maximum(lam, 0.0))[:, :, None] * np.swapaxes(vec, 1, 2)
    return roots


@dataclass
class Factor:
    """A sparse factorization of a symmetric positive definite matrix, or its failure.

    ``L D L^T`` without pivoting in a fill-reducing order (:mod:`~graph_opt.core.linalg.ordering`):
    SuperLU in symmetric mode in ``order`` (a scalar order and its elimination tree, as
    :func:`~graph_opt.core.linalg.ordering.block_tree` makes for a block Laplacian) when given, or
    in its own ``COLAMD``/``MMD``; otherwise (``AUTO``, ``AMD``) ``qdldl`` in its AMD order
    (:class:`~graph_opt.core.linalg.ordering.QdldlLU`). ``U``'s diagonal holds the pivots;
    :func:`singular_by_pivots` decides from them, the diagonal and ``definite`` (the matrix
    is positive definite by its structure) whether the matrix counts as singular, as does an
    exactly singular matrix.
    ``upper`` says that ``matrix`` holds only its upper triangle (diagonal included), as
    ``qdldl`` reads it; the other factorizations are given the whole matrix made from it.
    ``donor``, a ``qdldl`` factor of a matrix with the same pattern, gives its order and
    symbolic analysis to this one (:class:`~graph_opt.core.linalg.ordering.QdldlLU`).
    """

    matrix: sp.csc_matrix
    order: EliminationOrder | None = None
    ordering: Ordering = Ordering.AUTO
    upper: bool = False
    donor: QdldlLU | None = field(default=None, repr=False)
    definite: bool = False
    lu: PermutedLU | QdldlLU | None = field(init=False, default=None)
    log_det: float = field(init=False, default=-math.inf)

    def __post_init__(self) -> None:
        if self.matrix.shape[0] == 0:
            self.log_det = 0.0
            return
        order = self.order
        lu: PermutedLU | QdldlLU
        qdldl = order is None and self.ordering in (Ordering.AUTO, Ordering.AMD)
        if self.upper and not qdldl:
            strict = sp.triu(self.matrix, k=1)
            self.matrix = sp.csc_matrix(self.matrix + strict.T)
            self.upper = False
        try:
            if qdldl:
                lu = QdldlLU(self.matrix, upper=self.upper, donor=self.donor)
                self.donor = None
            else:
                if order is None and self.ordering is Ordering.NATURAL:
                    order = pattern_order(self.matrix, self.ordering)
                try:
                    lu = factorize(self.matrix, order, self.ordering)
                except (MemoryError, SystemError):
                    # SuperLU reserves about 20 nnz(M) of address space before it starts (8.4
                    # GB for a 380,000-vertex SE(2) chain, whose factor holds 5.7e6 entries)
                    # and fails under a limit (scipy's gstrf: SystemError); qdldl allocates
                    # what its symbolic analysis counts.
                    lu = QdldlLU(self.matrix)
        except (RuntimeError, ValueError):
            return
        pivots = lu.U.diagonal()
        diagonal = self.matrix.diagonal()[lu.order]
        if singular_by_pivots(pivots, diagonal, self.definite):
            return
        self.lu = lu
        self.log_det = float(np.log(pivots).sum())

    @property
    def singular(self) -> bool:
        """True when the matrix is not (numerically) positive definite."""
        return self.lu is None and self.matrix.shape[0] > 0

    def inverse_diagonal(self) -> FloatArray:
        """Diagonal of the inverse by supernodal selected inversion (:mod:`supernodal`)."""
        lu = self.lu
        assert lu is not None
        order = lu.order
        lower = sp.csc_matrix(lu.L)
        lower.sort_indices()
        diagonal = np.empty(lower.shape[0])
        tree = None if isinstance(lu, QdldlLU) else lu.tree
        if isinstance(lu, QdldlLU):
            # QDLDL stores the whole symbolic pattern: L's own structure is the filled one.
            pattern, block, pivots = (lower.indptr, lower.indices), 1, lu.pivots
        elif tree is not None and tree.structure is not None:
            pattern, block, pivots = tree.structure, tree.block, lu.U.diagonal()
        else:
            pattern, block = filled_pattern(self.matrix[order][:, order]), 1
            pivots = lu.U.diagonal()
        diagonal[order] = supernodal_inverse_diagonal(*pattern, lower, pivots, block)
        return diagonal
