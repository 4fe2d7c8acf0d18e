"""Block Laplacians ``M = sum_j E_j (x) B_j`` and their criteria, sparse and dense.

Both matrices of the paper are block Laplacians: the FIM ``Y`` (blocks ``Phi_j``, eq. 29) and
the weighted Laplacian ``L_gamma`` (blocks ``gamma_j``, eq. 11). Their kernel holds
``1 (x) I_b``; fixing the gauge removes the first block (the anchor, the vertex with the lowest
id), giving the reduced matrix ``M_r``.

Numerics: ``M`` is kept in square-root form ``M = B^T W B`` (``B`` the incidence matrix (x)
``I_b``, ``W`` block-diagonal), so products ``M v`` are formed from edge differences
``v_i - v_k`` and never cancel large entries. Solves use a sparse factorization of the
assembled ``M_r`` refined against that product: with INTEL's edge FIMs of condition 2.4e11
(``lambda_max(Y) ~ 5e12``, ``lambda_min(Y_r) ~ 5e-4``) this recovers the small eigenvalues
that a plain factorization or a dense ``eigvalsh`` get wrong in the fourth digit.
"""

from __future__ import annotations

import enum
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from graph_opt.core.criteria import ALL_CRITERIA, Criterion, Spectrum, kiefer_mean
from graph_opt.core.ordering import (
    EliminationOrder,
    Ordering,
    PermutedLU,
    QdldlLU,
    block_tree,
    factorize,
    pattern_order,
    vertex_order,
)
from graph_opt.core.pose_graph import FloatArray, IntArray
from graph_opt.core.selected_inverse import (
    block_selected_inverse_diagonal,
    filled_pattern,
    selected_inverse_diagonal,
)

#: A pivot of ``L D L^T`` below this fraction of its diagonal entry counts as zero.
_SINGULAR_PIVOT = 1e-13
#: Lanczos steps between restarts, restarts, and the relative residual that ends them: an
#: eigenvalue error of about residual^2 / gap.
_LANCZOS_STEPS = 12
_LANCZOS_RESTARTS = 6
_LANCZOS_TOLERANCE = 1e-9
#: Relative change of a refined probe solve below which the factorization counts as accurate.
_ACCURATE_FACTOR = 1e-7
#: Most refinement steps per solve; each costs one solve and one product.
_MAX_REFINEMENTS = 4
#: Most ARPACK restarts (each about 20 operator applications): bounds the cost of an
#: eigenvalue on an ill-conditioned operator instead of ARPACK's default ``10 N``.
_ARPACK_MAX_RESTARTS = 100
#: Relative residual bound ``||M_r v - lambda v|| / lambda`` an eigenpair must meet to be
#: certified (the distance to the nearest eigenvalue is at most the residual norm).
CERTIFIED_RESIDUAL = 1e-6
#: Largest :attr:`BlockLaplacian.probe_change` at which the trace of the inverse comes from
#: selected inversion and is still certified: its relative error follows the probe change
#: (2.8e-8 at 1.1e-7 on the stiff lever graph), so it stays below :data:`CERTIFIED_RESIDUAL`.
_SELECTED_INVERSION_PROBE = 1e-6
#: Work ``N nnz(L)`` below which the trace of the inverse always comes from refined solves
#: (milliseconds: exact to working precision whatever the factor's accuracy).
_CHEAP_TRACE_WORK = 1e6
#: Most work ``N nnz(L)`` spent on refined solves of every unit column for an exact trace of
#: the inverse when the factor is not accurate enough for selected inversion (1-5 s here).
EXACT_TRACE_WORK = 2e8
#: Columns solved at once when forming the trace of an inverse.
_TRACE_BLOCK = 256


class Method(enum.Enum):
    """How criteria of a matrix are computed.

    ``SPARSE``: factorization, solves and Lanczos (the default). ``DENSE``: all eigenvalues
    as squared singular values of the dense square root ``B_r^T W^(1/2)``, the accurate
    reference. ``EIGH``: ``numpy.linalg.eigvalsh`` of the dense matrix, the paper's way.
    """

    SPARSE = 'sparse'
    DENSE = 'dense'
    EIGH = 'eigh'


def _block_diagonal(blocks: FloatArray) -> sp.csr_matrix:
    """The block-diagonal sparse matrix of ``(m, b, b)`` blocks."""
    m, b = blocks.shape[0], blocks.shape[-1]
    rows = np.repeat(np.arange(m * b), b)
    cols = (np.arange(m)[:, None, None] * b + np.arange(b)[None, None, :]).repeat(b, axis=1)
    return sp.csr_matrix((blocks.reshape(-1), (rows, cols.reshape(-1))), shape=(m * b, m * b))


def _symmetric_sqrt_factors(blocks: FloatArray) -> FloatArray:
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

    ``L D L^T`` without pivoting in a fill-reducing order (:mod:`~graph_opt.core.ordering`):
    SuperLU in symmetric mode in ``order`` (a scalar order and its elimination tree, as
    :func:`~graph_opt.core.ordering.block_tree` makes for a block Laplacian) when given, or
    in its own ``COLAMD``/``MMD``; otherwise (``AUTO``, ``AMD``) ``qdldl`` in its AMD order
    (:class:`~graph_opt.core.ordering.QdldlLU`). ``U``'s diagonal holds the pivots. A
    pivot below ``1e-13`` of its own diagonal entry marks the matrix singular
    (rank-deficient information leaves round-off pivots of 2e-14 relative and less; the
    worst well-posed bundled FIM, INTEL's, has 3e-11), as does an exactly singular matrix.
    """

    matrix: sp.csc_matrix
    order: EliminationOrder | None = None
    ordering: Ordering = Ordering.AUTO
    lu: PermutedLU | QdldlLU | None = field(init=False, default=None)
    log_det: float = field(init=False, default=-math.inf)

    def __post_init__(self) -> None:
        if self.matrix.shape[0] == 0:
            self.log_det = 0.0
            return
        order = self.order
        lu: PermutedLU | QdldlLU
        try:
            if order is None and self.ordering in (Ordering.AUTO, Ordering.AMD):
                lu = QdldlLU(self.matrix)
            else:
                if order is None and self.ordering is Ordering.NATURAL:
                    order = pattern_order(self.matrix, self.ordering)
                lu = factorize(self.matrix, order, self.ordering)
        except (RuntimeError, ValueError):
            return
        pivots = lu.U.diagonal()
        diagonal = self.matrix.diagonal()[lu.order]
        if not np.all(pivots > _SINGULAR_PIVOT * np.maximum(diagonal, 1e-300)):
            return
        self.lu = lu
        self.log_det = float(np.log(pivots).sum())

    @property
    def singular(self) -> bool:
        """True when the matrix is not (numerically) positive definite."""
        return self.lu is None and self.matrix.shape[0] > 0

    def inverse_diagonal(self) -> FloatArray:
        """Diagonal of the inverse by selected inversion (:mod:`selected_inverse`)."""
        lu = self.lu
        assert lu is not None
        order = lu.order
        lower = sp.csc_matrix(lu.L)
        lower.sort_indices()
        diagonal = np.empty(lower.shape[0])
        if isinstance(lu, QdldlLU):
            diagonal[order] = selected_inverse_diagonal(
                lower.indptr, lower.indices, lower.data, lu.pivots
            )
            return diagonal
        tree = lu.tree
        if tree is not None and tree.structure is not None:
            blocks = _lower_blocks(lower, tree.structure, tree.block)
            diagonal[order] = block_selected_inverse_diagonal(
                *tree.structure, blocks, lu.U.diagonal()
            )
            return diagonal
        permuted = self.matrix[order][:, order]
        indptr, indices = filled_pattern(permuted)
        n = lower.shape[0]
        stored = np.repeat(np.arange(n, dtype=np.int64), np.diff(lower.indptr)) * n
        stored += lower.indices
        filled = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr)) * n + indices
        position = np.searchsorted(filled, stored)
        values = np.zeros(indices.size)
        values[position] = lower.data
        diagonal = np.empty(n)
        diagonal[order] = selected_inverse_diagonal(indptr, indices, values, lu.U.diagonal())
        return diagonal


def _lower_blocks(
    lower: sp.csc_matrix, structure: tuple[IntArray, IntArray], block: int
) -> FloatArray:
    """A scalar factor's entries gathered into ``block x block`` blocks on a block pattern.

    The pattern must contain every stored entry's block (a symbolic block pattern does).
    """
    indptr, indices = structure
    n = indptr.size - 1
    keys = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr)) * n + indices
    columns = np.repeat(np.arange(lower.shape[1], dtype=np.int64), np.diff(lower.indptr))
    rows = lower.indices.astype(np.int64)
    position = np.searchsorted(keys, (columns // block) * n + rows // block)
    blocks = np.zeros((indices.size, block, block))
    blocks[position, rows % block, columns % block] = lower.data
    return blocks


class GaugedOperator(ABC):
    """A symmetric PSD matrix of ``n`` blocks of size ``b`` whose kernel holds ``1 (x) I_b``.

    Subclasses supply the reduced primitives (solves, products, log-determinant, trace of the
    inverse); the criteria of both spectra (:class:`~graph_opt.core.criteria.Spectrum`) are
    derived here once. With ``K = 1 (x) I_b / sqrt(n)`` an orthonormal basis of the kernel,
    the unreduced pseudo-determinant is ``n^b det(M_r)`` and the pseudo-inverse is ``P X P``
    with ``X`` the zero-padded ``M_r^-1`` and ``P = I - K K^T``.
    """

    node_count: int
    #: Eigenvectors found by :meth:`smallest_eigenvalue` / :meth:`largest_eigenvalue`, kept to
    #: warm-start the eigensolvers of matrices derived from this one.
    eigenvectors: dict[tuple[Criterion, Spectrum], FloatArray]

    def notes(self) -> list[str]:
        """Why a result could not be certified accurate (empty: every check passed so far)."""
        found: list[str] = self.__dict__.setdefault('accuracy_notes', [])
        return found

    @property
    @abstractmethod
    def block(self) -> int:
        """Block size ``b``."""

    @property
    @abstractmethod
    def degenerate(self) -> bool:
        """True when ``M_r`` is singular (disconnected graph, rank-deficient information)."""

    @abstractmethod
    def solve(self, rhs: FloatArray) -> FloatArray:
        """``M_r^-1 rhs`` for a vector or a block of columns."""

    @abstractmethod
    def apply_reduced(self, v: FloatArray) -> FloatArray:
        """``M_r v``."""

    @abstractmethod
    def apply_full(self, v: FloatArray) -> FloatArray:
        """``M v`` for the unreduced matrix."""

    @abstractmethod
    def reduced_log_det(self) -> float:
        """``log det M_r`` (only called when not degenerate)."""

    @abstractmethod
    def reduced_trace_of_inverse(self) -> float:
        """``tr(M_r^-1)`` (only called when not degenerate)."""

    @abstractmethod
    def trace(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """``tr(M_r)`` or ``tr(M)``."""

    def eigenvector_guess(self, which: Criterion, spectrum: Spectrum) -> FloatArray | None:
        """A start vector for the eigensolver of E or E~ (``None``: none known)."""
        return None

    @property
    def size(self) -> int:
        """Number of eigenvalues a criterion averages, ``N = b (n - 1)``."""
        return self.block * max(self.node_count - 1, 0)

    def log_det(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """Log of the product of the ``N`` eigenvalues (``-inf`` when degenerate)."""
        if self.degenerate:
            return -math.inf
        if spectrum is Spectrum.ANCHORED:
            return self.reduced_log_det()
        return self.reduced_log_det() + self.block * math.log(self.node_count)

    def trace_of_inverse(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """``tr(M_r^-1)``, or ``tr(M^+) = tr(M_r^-1) - tr(U^T M_r^-1 U) / n``; inf if degenerate.

        ``U`` stacks ``b`` indicator columns (one per tangent coordinate) of the non-anchor
        vertices.
        """
        if self.degenerate:
            return math.inf
        total = self.reduced_trace_of_inverse()
        if spectrum is Spectrum.ANCHORED:
            return total
        u = self._kernel_columns()
        return total - float(np.trace(u.T @ self.solve(u))) / self.node_count

    def _kernel_columns(self) -> FloatArray:
        u = np.zeros((self.size, self.block))
        for c in range(self.block):
            u[c :: self.block, c] = 1.0
        return u

    def smallest_eigenvalue(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """``lambda_min(M_r)``, or the smallest non-gauge eigenvalue of ``M`` (0 if degenerate)."""
        if self.degenerate:
            return 0.0
        start = self.eigenvector_guess(Criterion.E, spectrum)
        if spectrum is Spectrum.ANCHORED:
            value, vector = extreme_eigenpair(self.solve, self.size, start, self.notes())
            self.eigenvectors[Criterion.E, spectrum] = vector
            self._certify_eigenpair('E', value, vector, self.solve)
            return 1.0 / value
        b, n = self.block, self.node_count
        kernel = np.vstack([np.eye(b), self._kernel_columns()]) / math.sqrt(n)

        def pseudo_inverse(v: FloatArray) -> FloatArray:
            v = v - kernel @ (kernel.T @ v)
            x = np.zeros_like(v)
            x[b:] = self.solve(v[b:])
            return x - kernel @ (kernel.T @ x)

        value, vector = extreme_eigenpair(pseudo_inverse, n * b, start, self.notes())
        self.eigenvectors[Criterion.E, spectrum] = vector
        self._certify_eigenpair('E', value, vector, pseudo_inverse)
        return 1.0 / value

    def apply_full_accurately(self, v: FloatArray) -> FloatArray:
        """``M v`` as accurately as the operator can (default :meth:`apply_full`)."""
        return self.apply_full(v)

    def _certify_eigenpair(
        self,
        name: str,
        value: float,
        vector: FloatArray,
        product: Callable[[FloatArray], FloatArray] | None = None,
        record: bool = True,
    ) -> bool:
        """Whether ``||M v - value v|| <= CERTIFIED_RESIDUAL value`` (``v`` normalized).

        ``product`` is ``M_r``'s (default), ``M``'s, or for E the (refined) inverse the
        eigensolver ran on, whose largest eigenvalue is ``1 / E``; a residual ``r`` puts an
        eigenvalue of the operator within ``||r||`` of ``value``. A failure is noted when
        ``record``.
        """
        norm = float(np.linalg.norm(vector))
        if norm == 0.0 or not math.isfinite(value) or value <= 0.0:
            return True
        v = vector / norm
        apply = self.apply_reduced if product is None else product
        residual = float(np.linalg.norm(apply(v) - value * v))
        if residual > CERTIFIED_RESIDUAL * value:
            if record:
                self.notes().append(
                    f'{name}: eigenpair residual {residual / value:.1e} of the eigenvalue '
                    f'(certified below {CERTIFIED_RESIDUAL:.0e})'
                )
            return False
        return True

    def largest_by_shift_invert(
        self, spectrum: Spectrum, start: FloatArray | None
    ) -> tuple[float, FloatArray] | None:
        """``lambda_max`` by Lanczos on ``(sigma I - M)^-1`` (``None``: not available here)."""
        return None

    def largest_eigenvalue(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """``lambda_max(M_r)`` or ``lambda_max(M)``."""
        start = self.eigenvector_guess(Criterion.ETILDE, spectrum)
        tried: list[str] = []
        if spectrum is Spectrum.ANCHORED:
            value, vector = extreme_eigenpair(self.apply_reduced, self.size, start, tried)
        else:
            value, vector = extreme_eigenpair(
                self.apply_full, self.node_count * self.block, start, tried
            )
        accurate = None if spectrum is Spectrum.ANCHORED else self.apply_full_accurately
        if not self._certify_eigenpair('Etilde', value, vector, accurate, record=False):
            # A clustered top (a chain's: relative gaps ~ 1 / n^2) defeats plain Lanczos;
            # shifted just above the Gershgorin bound the top becomes well separated.
            found = self.largest_by_shift_invert(spectrum, vector)
            if found is not None and self._certify_eigenpair(
                'Etilde', found[0], found[1], accurate, record=False
            ):
                value, vector = found
                tried = []
        self.notes().extend(tried)
        self.eigenvectors[Criterion.ETILDE, spectrum] = vector
        self._certify_eigenpair('Etilde', value, vector, accurate)
        return value

    def criterion(self, criterion: Criterion, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """One criterion (NaN for a single vertex).

        Notes
        -----
        T = tr / N; D = exp(log det / N); A = N / tr(inverse); E = 1 / lambda_max(inverse)
        and E~ = lambda_max, by Lanczos (paper eq. 3-7).
        """
        n = self.size
        if n <= 0:
            return math.nan
        if criterion is Criterion.T:
            return self.trace(spectrum) / n
        if criterion is Criterion.ETILDE:
            return self.largest_eigenvalue(spectrum)
        if criterion is Criterion.D:
            return math.exp(self.log_det(spectrum) / n)
        if criterion is Criterion.A:
            return n / self.trace_of_inverse(spectrum)
        return self.smallest_eigenvalue(spectrum)

    def criteria(
        self, which: Iterable[Criterion] = ALL_CRITERIA, spectrum: Spectrum = Spectrum.ANCHORED
    ) -> dict[Criterion, float]:
        """Several criteria, sharing one factorization."""
        return {c: self.criterion(c, spectrum) for c in which}


@dataclass
class BlockLaplacian(GaugedOperator):
    """``M = sum_j E_j (x) B_j`` over ``node_count`` vertices with ``b x b`` PSD blocks.

    Parameters
    ----------
    node_count
        Number of vertices ``n``.
    edges
        ``(m, 2)`` vertex indices.
    blocks
        ``(m, b, b)`` symmetric PSD blocks.
    connected
        Whether the edges that carry information connect every vertex; ``False`` makes D, A
        and E zero and the log-determinant ``-inf``.

    Notes
    -----
    For the ``NONZERO`` spectrum the unreduced quantities follow from ``M_r``: with
    ``K = 1 (x) I_b / sqrt(n)`` an orthonormal basis of the kernel, the pseudo-determinant is
    ``n^b det(M_r)`` and the pseudo-inverse is ``P X P`` with ``X`` the zero-padded ``M_r^-1``
    and ``P = I - K K^T``.
    """

    node_count: int
    edges: IntArray
    blocks: FloatArray
    connected: bool = True
    #: The factorization's fill-reducing ordering (:mod:`~graph_opt.core.ordering`).
    ordering: Ordering = Ordering.AUTO
    eigenvectors: dict[tuple[Criterion, Spectrum], FloatArray] = field(
        default_factory=dict, init=False, repr=False
    )
    accuracy_notes: list[str] = field(default_factory=list, init=False, repr=False)

    @property
    def block(self) -> int:
        """Block size ``b``."""
        return int(self.blocks.shape[-1])

    @cached_property
    def matrix(self) -> sp.csr_matrix:
        """The assembled unreduced matrix, sparse."""
        b = self.block
        size = self.node_count * b
        if self.edges.shape[0] == 0:
            return sp.csr_matrix((size, size))
        i, k = self.edges[:, 0], self.edges[:, 1]
        local_r, local_c = np.meshgrid(np.arange(b), np.arange(b), indexing='ij')
        rows, cols, vals = [], [], []
        for a, c, sign in ((i, i, 1.0), (k, k, 1.0), (i, k, -1.0), (k, i, -1.0)):
            rows.append((a[:, None, None] * b + local_r).reshape(-1))
            cols.append((c[:, None, None] * b + local_c).reshape(-1))
            vals.append((sign * self.blocks).reshape(-1))
        coo = sp.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(size, size),
        )
        return coo.tocsr()

    @cached_property
    def reduced(self) -> sp.csc_matrix:
        """``M_r``: the assembled matrix without the anchor's block."""
        b = self.block
        return sp.csc_matrix(self.matrix[b:, b:])

    @cached_property
    def square_root_parts(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """``B`` (incidence (x) I_b, ``m b x n b``) and block-diagonal ``W``."""
        b = self.block
        m = self.edges.shape[0]
        rows = np.repeat(np.arange(m * b), 2)
        idx = np.arange(b)
        cols = np.stack(
            [self.edges[:, 0, None] * b + idx, self.edges[:, 1, None] * b + idx], -1
        ).reshape(-1)
        vals = np.tile([1.0, -1.0], m * b)
        incidence = sp.csr_matrix((vals, (rows, cols)), shape=(m * b, self.node_count * b))
        weight = _block_diagonal(self.blocks)
        return incidence, weight

    def apply_reduced(self, v: FloatArray) -> FloatArray:
        """``M_r v`` from edge differences (no cancellation of large entries)."""
        incidence, weight = self.reduced_square_root
        return np.asarray(incidence.T @ (weight @ (incidence @ v)))

    @cached_property
    def reduced_square_root(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """``B_r`` (incidence without the anchor's columns) and ``W``: ``M_r = B_r^T W B_r``."""
        incidence, weight = self.square_root_parts
        return sp.csr_matrix(incidence[:, self.block :]), weight

    @cached_property
    def factor(self) -> Factor:
        """The factorization of ``M_r``, computed once, in an order chosen on the vertex graph
        (:func:`~graph_opt.core.ordering.vertex_order`, shared by Laplacians of one graph)."""
        if self.ordering in (Ordering.COLAMD, Ordering.MMD):
            return Factor(self.reduced, ordering=self.ordering)
        if self.block == 1 and self.ordering is not Ordering.NATURAL:
            # qdldl orders (AMD), factors and solves a scalar matrix faster than SuperLU
            # factors it in any order, even where the natural order has no fill.
            return Factor(self.reduced, ordering=Ordering.AMD)
        order = vertex_order(self.node_count, self.edges, self.ordering)
        return Factor(self.reduced, block_tree(order, self.block), self.ordering)

    @property
    def degenerate(self) -> bool:
        """True when ``M_r`` is singular: a disconnected graph or rank-deficient information."""
        return not self.connected or self.factor.singular

    def solve(self, rhs: FloatArray) -> FloatArray:
        """``M_r^-1 rhs`` (vector or columns), refined against :meth:`apply_reduced`.

        Refinement is skipped when the factor is accurate (:attr:`factor_is_accurate`).
        """
        lu = self.factor.lu
        assert lu is not None
        x = np.asarray(lu.solve(rhs))
        if self.factor_is_accurate:
            return x
        scale = np.abs(x).max()
        change = math.inf
        for _ in range(_MAX_REFINEMENTS):
            dx = np.asarray(lu.solve(rhs - self.apply_reduced(x)))
            x = x + dx
            change = float(np.abs(dx).max() / scale) if scale > 0 else 0.0
            if change <= 1e-15:
                break
        if change > _ACCURATE_FACTOR and not self._noted_refinement:
            self._noted_refinement = True
            self.accuracy_notes.append(
                f'solves: refinement stopped after {_MAX_REFINEMENTS} steps with a last '
                f'relative change of {change:.1e} (A and E not certified)'
            )
        return x

    _noted_refinement: bool = field(default=False, init=False, repr=False)

    def gershgorin_bound(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """``nu >= lambda_max``: the largest absolute row sum of ``M_r`` (or ``M``)."""
        matrix = self.reduced if spectrum is Spectrum.ANCHORED else self.matrix
        if matrix.shape[0] == 0:
            return 0.0
        return float(np.asarray(abs(matrix).sum(axis=1)).max())

    def largest_by_shift_invert(
        self, spectrum: Spectrum, start: FloatArray | None
    ) -> tuple[float, FloatArray] | None:
        """``lambda_max`` as ``sigma - 1 / mu_max((sigma I - M)^-1)``, ``sigma`` above Gershgorin.

        Notes
        -----
        With ``sigma = (1 + 1e-6) nu`` (``nu`` :meth:`gershgorin_bound`) ``sigma I - M`` is
        positive definite and its inverse has eigenvalues ``1 / (sigma - lambda_k)``: the top
        of ``M``, however clustered relative to its whole spectrum, is well separated once
        measured from ``sigma`` (a chain of ``n`` equal edges: ``lambda_max = 4 w cos^2(pi/2n)``,
        Gershgorin ``4 w``, the inverse's top two eigenvalues about 4 apart). Costs one
        factorization and a short Lanczos run; ``None`` when the shifted matrix is singular.
        """
        matrix = self.reduced if spectrum is Spectrum.ANCHORED else sp.csc_matrix(self.matrix)
        size = matrix.shape[0]
        if size <= 64:
            return None
        sigma = (1.0 + 1e-6) * self.gershgorin_bound(spectrum)
        shifted = Factor(sp.csc_matrix(sigma * sp.identity(size) - matrix))
        lu = shifted.lu
        if lu is None:
            return None
        mu, vector = extreme_eigenpair(lambda v: np.asarray(lu.solve(v)), size, start)
        if mu <= 0.0:
            return None
        return sigma - 1.0 / mu, vector

    def apply_full(self, v: FloatArray) -> FloatArray:
        """``M v`` with the assembled matrix."""
        return np.asarray(self.matrix @ v)

    def apply_full_accurately(self, v: FloatArray) -> FloatArray:
        """``M v`` from edge differences, ``B^T W B v``."""
        incidence, weight = self.square_root_parts
        return np.asarray(incidence.T @ (weight @ (incidence @ v)))

    def reduced_log_det(self) -> float:
        """``log det M_r`` from the factorization's pivots."""
        return self.factor.log_det

    def reduced_trace_of_inverse(self) -> float:
        """``tr(M_r^-1)``, computed once.

        By refined solves of all unit columns when their work ``N nnz(L)`` is at most 1e6
        (cheap: exact to working precision whatever the factor's accuracy). Beyond that by
        selected inversion of the factorization (``O(sum |S_j|^2)``) when the factor is
        accurate enough (:attr:`probe_change` at most 1e-6, where selected inversion's
        relative error, which follows the probe change, stays below the certification level).
        Otherwise by refined solves of all unit
        columns, exact to working precision, if their work ``N nnz(L)`` is at most
        :data:`EXACT_TRACE_WORK` (INTEL, FIMs of condition 2.4e11, probe change 7e-4 local and
        1e-4 adjoint: 7e7 and 1.3e8; selected inversion would be 5.8e-4 and 2.9e-5 off);
        beyond it by selected inversion with a note that A is not certified, so the cost stays
        bounded (the exact path grows as ``N^2``). Selected inversion's relative error follows
        :attr:`probe_change` (measured 2.8e-8 at 1.1e-7).
        """
        return self._reduced_trace_of_inverse

    def inverse_columns(self, rows: IntArray) -> FloatArray:
        """Columns ``rows`` of ``M_r^-1`` (reduced indices), ``(N, len(rows))``.

        Columns are cached: a batch of candidates touching the same old vertices solves for
        each of them once, and all missing ones in a single multi-column solve.
        """
        self.cache_inverse_columns(rows)
        if rows.size == 0:
            return np.zeros((self.size, 0))
        return np.column_stack([self._inverse_columns[int(r)] for r in rows])

    def inverse_entries(self, rows: IntArray) -> FloatArray:
        """The block ``(M_r^-1)[rows, rows]`` (reduced indices), from cached columns."""
        self.cache_inverse_columns(rows)
        return np.array([self._inverse_columns[int(r)][rows] for r in rows]).reshape(
            rows.size, rows.size
        )

    def cache_inverse_columns(self, rows: IntArray) -> None:
        """Solve, in one multi-column solve, for the columns ``rows`` not cached yet."""
        cache = self._inverse_columns
        missing = [int(r) for r in dict.fromkeys(rows.tolist()) if int(r) not in cache]
        if missing:
            unit = np.zeros((self.size, len(missing)))
            unit[missing, np.arange(len(missing))] = 1.0
            solved = self.solve(unit)
            for k, r in enumerate(missing):
                cache[r] = solved[:, k]

    @cached_property
    def _inverse_columns(self) -> dict[int, FloatArray]:
        return {}

    @cached_property
    def probe_change(self) -> float:
        """Relative change of a random probe solve under one refinement step.

        About the relative error of the factor's unrefined solves against the square-root
        product: 1e-13 to 3e-8 on the bundled datasets in the local frame, 1e-4 on INTEL's
        adjoint-frame FIM, 1e-7 to 3e-6 on :func:`~graph_opt.core.synthetic.stiff_lever_graph`
        of 600 to 2000 vertices.
        """
        lu = self.factor.lu
        assert lu is not None
        probe = np.random.default_rng(0).standard_normal(self.size)
        x = np.asarray(lu.solve(probe))
        dx = np.asarray(lu.solve(probe - self.apply_reduced(x)))
        return float(np.linalg.norm(dx) / np.linalg.norm(x))

    @cached_property
    def factor_is_accurate(self) -> bool:
        """Whether solves with the factor need no refinement (:attr:`probe_change` <= 1e-7)."""
        return self.probe_change <= _ACCURATE_FACTOR

    @cached_property
    def _reduced_trace_of_inverse(self) -> float:
        size = self.size
        work = float(size) * self.factor.lu.L.nnz if self.factor.lu is not None else 0.0
        # Refined solves of every column when they are cheap, whatever the probe says:
        # selected inversion's error follows the probe change, which can pass 1e-8.
        selected_is_accurate = (
            work > _CHEAP_TRACE_WORK and self.probe_change <= _SELECTED_INVERSION_PROBE
        )
        if selected_is_accurate or work > EXACT_TRACE_WORK:
            total = float(self.factor.inverse_diagonal().sum())
            if not selected_is_accurate:
                self.accuracy_notes.append(
                    f'A: trace of the inverse by selected inversion of a factor whose probe '
                    f'solve changes by {self.probe_change:.1e} under refinement (certified '
                    f'below {_SELECTED_INVERSION_PROBE:.0e}; refined solves of all {size} '
                    f'columns would cost {work:.1e} > {EXACT_TRACE_WORK:.0e})'
                )
            return total
        total = 0.0
        for start in range(0, size, _TRACE_BLOCK):
            stop = min(size, start + _TRACE_BLOCK)
            cols = np.arange(stop - start)
            rhs = np.zeros((size, stop - start))
            rhs[start + cols, cols] = 1.0
            total += float(self.solve(rhs)[start + cols, cols].sum())
        return total

    def trace(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """``tr(M_r)`` or ``tr(M)``."""
        diagonal = self.matrix.diagonal()
        if spectrum is Spectrum.ANCHORED:
            return float(diagonal[self.block :].sum())
        return float(diagonal.sum())

    def eigenvalues(
        self, spectrum: Spectrum = Spectrum.ANCHORED, method: Method = Method.DENSE
    ) -> FloatArray:
        """All ``N`` eigenvalues, ascending, by a dense ``O(N^3)`` method (the references).

        ``DENSE`` takes squared singular values of the square root ``W^(1/2) B_r``, accurate
        to ``eps sqrt(lambda_max / lambda)`` relative; ``EIGH`` takes ``eigvalsh`` of the
        assembled dense matrix (the paper's way), accurate to ``eps lambda_max`` absolute.
        """
        b = self.block
        first = b if spectrum is Spectrum.ANCHORED else 0
        if method is Method.EIGH:
            lam = np.linalg.eigvalsh(self.matrix[first:, first:].toarray())
        else:
            incidence, _ = self.square_root_parts
            roots = _block_diagonal(_symmetric_sqrt_factors(self.blocks))
            root = (roots @ incidence[:, first:]).toarray()
            if root.shape[0] < root.shape[1]:
                root = np.vstack([root, np.zeros((root.shape[1] - root.shape[0], root.shape[1]))])
            lam = np.sort(sla.svdvals(root, check_finite=False) ** 2)
        lam = lam[b:] if spectrum is Spectrum.NONZERO else lam
        if not self.connected:
            lam = np.concatenate([[0.0], lam[1:]])
        return lam

    def dense_criteria(
        self,
        which: Iterable[Criterion] = ALL_CRITERIA,
        spectrum: Spectrum = Spectrum.ANCHORED,
        method: Method = Method.DENSE,
    ) -> dict[Criterion, float]:
        """Criteria from all eigenvalues by :meth:`eigenvalues`."""
        lam = self.eigenvalues(spectrum, method)
        return {c: kiefer_mean(lam, c) for c in which}


def extreme_eigenpair(
    apply: Callable[[FloatArray], FloatArray],
    size: int,
    start: FloatArray | None = None,
    notes: list[str] | None = None,
) -> tuple[float, FloatArray]:
    """Largest eigenvalue and its eigenvector of a symmetric operator of ``size``.

    Dense below 64. Otherwise Lanczos from ``start`` (a guess of the eigenvector) mixed with
    a fixed pseudo-random vector: reproducible, and never orthogonal to the top eigenvector
    (a guess alone can be, when the top mode moves to another part of the graph). With a
    guess, a short Lanczos run restarted from its Ritz vector usually converges in one or two
    rounds; otherwise, or if it does not, ARPACK with at most ``_ARPACK_MAX_RESTARTS``
    restarts (a bounded cost); if ARPACK does not converge within them, its best Ritz pair
    is returned and a note is appended to ``notes``.
    """
    if size <= 64:
        dense = np.column_stack([apply(col) for col in np.eye(size)])
        lam, vec = np.linalg.eigh(0.5 * (dense + dense.T))
        return float(lam[-1]), vec[:, -1]
    v0 = np.random.default_rng(0).standard_normal(size)
    if not np.any(apply(v0)):  # the zero operator (no edges): ARPACK cannot start from it
        return 0.0, v0 / np.linalg.norm(v0)
    if start is not None and start.shape == (size,) and np.linalg.norm(start) > 0:
        v0 = start / np.linalg.norm(start) + 0.1 * v0 / np.linalg.norm(v0)
        found = _short_lanczos(apply, v0)
        if found is not None:
            return found
    op = spla.LinearOperator((size, size), matvec=apply, dtype=float)
    try:
        lam, vec = spla.eigsh(op, k=1, which='LA', v0=v0, tol=1e-12, maxiter=_ARPACK_MAX_RESTARTS)
    except spla.ArpackNoConvergence as failed:
        if notes is not None:
            notes.append(f'eigenvalue: ARPACK did not converge in {_ARPACK_MAX_RESTARTS} restarts')
        if failed.eigenvalues.size:
            return float(failed.eigenvalues[-1]), failed.eigenvectors[:, -1]
        v = v0 / np.linalg.norm(v0)
        return float(v @ apply(v)), v
    return float(lam[0]), vec[:, 0]


def _short_lanczos(
    apply: Callable[[FloatArray], FloatArray], start: FloatArray
) -> tuple[float, FloatArray] | None:
    """Lanczos with full reorthogonalization, ``_LANCZOS_STEPS`` at a time, restarted from the
    top Ritz vector until its residual is below ``_LANCZOS_TOLERANCE`` (``None`` if not)."""
    v = start / np.linalg.norm(start)
    steps = min(_LANCZOS_STEPS, v.shape[0] - 1)
    for _ in range(_LANCZOS_RESTARTS):
        basis = np.zeros((steps + 1, v.shape[0]))
        basis[0] = v
        alpha = np.zeros(steps)
        beta = np.zeros(steps)
        used = steps
        for j in range(steps):
            w = apply(basis[j])
            alpha[j] = basis[j] @ w
            w = w - basis[: j + 1].T @ (basis[: j + 1] @ w)
            w = w - basis[: j + 1].T @ (basis[: j + 1] @ w)
            beta[j] = float(np.linalg.norm(w))
            if beta[j] <= 1e-14 * max(abs(alpha[j]), 1e-300):
                used = j + 1
                break
            basis[j + 1] = w / beta[j]
        lam, vec = sla.eigh_tridiagonal(alpha[:used], beta[: used - 1])
        theta, s = float(lam[-1]), vec[:, -1]
        v = s @ basis[:used]
        residual = abs(beta[used - 1] * s[-1])
        if used < steps or residual <= _LANCZOS_TOLERANCE * abs(theta):
            return theta, v / np.linalg.norm(v)
    return None
