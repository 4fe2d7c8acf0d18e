"""Block Laplacians ``M = sum_j E_j (x) B_j`` and their criteria, sparse and dense.

Both matrices of the paper are block Laplacians: the FIM ``Y`` (blocks ``Phi_j``, eq. 29) and
the weighted Laplacian ``L_gamma`` (blocks ``gamma_j``, eq. 11). Their kernel holds
``1 (x) I_b``; removing the anchor's block gives ``M_r`` (:mod:`~.gauged_operator`).

Numerics: ``M`` is kept in square-root form ``M = B^T W B`` (``B`` the incidence matrix (x)
``I_b``, ``W`` block-diagonal), so products ``M v`` are formed from edge differences
``v_i - v_k`` and never cancel large entries. Solves use a sparse factorization of the
assembled ``M_r`` (:mod:`~graph_opt.core.linalg.block_factor`) refined against that product: with
INTEL's edge FIMs of condition 2.4e11 (``lambda_max(Y) ~ 5e12``, ``lambda_min(Y_r) ~ 5e-4``) this
recovers the small eigenvalues that a plain factorization or a dense ``eigvalsh`` get wrong in
the fourth digit.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum, kiefer_mean
from graph_opt.core.graph.graph_structure import is_connected
from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.linalg import block_factor
from graph_opt.core.linalg.block_factor import Factor, block_diagonal, symmetric_sqrt_factors
from graph_opt.core.linalg.checked_log_det import (
    D_CERTIFIED,
    EXACT_TRACE_WORK,
    PieceTree,
    fallback_criterion,
    log_det_estimate,
    piece_tree,
    positive_definite_blocks,
    square_root_notes,
)
from graph_opt.core.linalg.eigensolvers import SHIFT_ABOVE_GERSHGORIN, shifted_inverse_top
from graph_opt.core.linalg.gauged_operator import GaugedOperator
from graph_opt.core.linalg.ordering import Ordering, QdldlLU, block_tree, vertex_order
from graph_opt.core.linalg.selected_inverse import PartialInverse

#: Relative change of a refined probe solve below which the factorization counts as accurate.
_ACCURATE_FACTOR = 1e-7
#: Most refinement steps per solve; each costs one solve and one product.
_MAX_REFINEMENTS = 4

#: Largest :attr:`BlockLaplacian.probe_change` at which the trace of the inverse comes from
#: selected inversion and is still certified: its relative error follows the probe change
#: (2.8e-8 at 1.1e-7 on the stiff lever graph), so it stays below :data:`CERTIFIED_RESIDUAL`.
_SELECTED_INVERSION_PROBE = 1e-6
#: Work ``N nnz(L)`` below which the trace of the inverse always comes from refined solves
#: (milliseconds: exact to working precision whatever the factor's accuracy).
_CHEAP_TRACE_WORK = 1e6
#: Columns solved at once when forming the trace of an inverse.
_TRACE_BLOCK = 256


def scalar_reduced_upper(node_count: int, edges: IntArray, weights: FloatArray) -> sp.csc_matrix:
    """Upper triangle of the reduced scalar Laplacian ``L_r`` (vertex 0 removed), CSC.

    Every vertex but the anchor has its diagonal entry (explicit zeros included), every edge
    between two of them its entry ``-w`` at ``(min, max)``; parallel edges are summed and
    self-loops contribute nothing (``E_j = 0``). The diagonal is summed edge by edge in edge
    order, so a graph grown by appended edges continues its sums
    (:func:`~graph_opt.core.information.kept_laplacians.extended_reduced_upper`).

    Examples
    --------
    >>> edges = np.array([[0, 1], [1, 2], [2, 1]])
    >>> scalar_reduced_upper(3, edges, np.array([2.0, 3.0, 1.0])).toarray()
    array([[ 6., -4.],
           [ 0.,  4.]])
    """
    size = max(node_count - 1, 0)
    i, k = edges[:, 0].astype(np.int64), edges[:, 1].astype(np.int64)
    w = np.asarray(weights, dtype=np.float64)
    joins = i != k
    i, k, w = i[joins], k[joins], w[joins]
    diagonal = np.zeros(node_count)
    np.add.at(diagonal, np.stack([i, k], axis=1).reshape(-1), np.repeat(w, 2))
    low, high = np.minimum(i, k), np.maximum(i, k)
    off = low > 0
    steps = np.arange(size)
    return sp.csc_matrix(
        (
            np.concatenate([-w[off], diagonal[1:]]),
            (np.concatenate([low[off] - 1, steps]), np.concatenate([high[off] - 1, steps])),
        ),
        shape=(size, size),
    )


class Method(enum.Enum):
    """How criteria of a matrix are computed.

    ``SPARSE``: factorization, solves and Lanczos (the default). ``DENSE``: all eigenvalues
    as squared singular values of the dense square root ``B_r^T W^(1/2)``, the accurate
    reference. ``EIGH``: ``numpy.linalg.eigvalsh`` of the dense matrix, the paper's way.
    """

    SPARSE = 'sparse'
    DENSE = 'dense'
    EIGH = 'eigh'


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
    #: The factorization's fill-reducing ordering (:mod:`~graph_opt.core.linalg.ordering`).
    ordering: Ordering = Ordering.AUTO
    eigenvectors: dict[tuple[Criterion, Spectrum], FloatArray] = field(
        default_factory=dict, init=False, repr=False
    )
    accuracy_notes: list[str] = field(default_factory=list, init=False, repr=False)
    #: A Laplacian of the same edges (other weights) whose ``qdldl`` factor, if it has one,
    #: hands its order and symbolic analysis to this one's
    #: (:func:`~graph_opt.core.information.kept_laplacians.kept_laplacian` sets it).
    pattern_donor: BlockLaplacian | None = field(
        default=None, init=False, repr=False, compare=False
    )
    #: The matrix's name in notes (``Y``, ``L_gamma``).
    label: str = field(default='M', compare=False)
    #: ``S_j^T S_j = B_j`` formed by the caller (None: Cholesky), and the blocks factored.
    roots: FloatArray | None = field(default=None, compare=False, repr=False)
    root_blocks: FloatArray | None = field(default=None, compare=False, repr=False)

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
    def reduced_upper(self) -> sp.csc_matrix:
        """The upper triangle of ``M_r`` (diagonal included), the part ``qdldl`` factors.

        A scalar Laplacian's is assembled from the edges (:func:`scalar_reduced_upper`),
        without the unreduced matrix; a block Laplacian's is taken from :attr:`reduced`.
        """
        if self.block != 1:
            return sp.triu(self.reduced, format='csc')
        return scalar_reduced_upper(self.node_count, self.edges, self.blocks[:, 0, 0])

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
        weight = block_diagonal(self.blocks)
        return incidence, weight

    def apply_reduced(self, v: FloatArray) -> FloatArray:
        """``M_r v`` from edge differences (no cancellation of large entries).

        For a scalar Laplacian of one vector the differences ``w_j (v_i - v_k)`` are summed
        into their end vertices directly (``bincount``), without assembling ``B_r`` and ``W``.
        """
        if self.block == 1 and np.ndim(v) == 1 and self.edges.shape[0]:
            full = np.concatenate([[0.0], np.asarray(v, dtype=float)])
            i, k = self.edges[:, 0], self.edges[:, 1]
            flow = self.blocks[:, 0, 0] * (full[i] - full[k])
            size = self.node_count
            summed = np.bincount(i, flow, size) - np.bincount(k, flow, size)
            return np.asarray(summed[1:])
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
        (:func:`~graph_opt.core.linalg.ordering.vertex_order`, shared by a graph's Laplacians)."""
        if self.ordering in (Ordering.COLAMD, Ordering.MMD):
            return Factor(self.reduced, ordering=self.ordering, definite=self.definite)
        scalar_or_large = self.block == 1 or self.reduced.nnz > block_factor.SUPERLU_MAX_ENTRIES
        if scalar_or_large and self.ordering is not Ordering.NATURAL:
            # qdldl (AMD) factors and solves a scalar matrix faster than SuperLU in any order
            return Factor(
                self.reduced_upper,
                ordering=Ordering.AMD,
                upper=True,
                donor=self._qdldl_donor(),
                definite=self.definite,
            )
        order = vertex_order(self.node_count, self.edges, self.ordering)
        return Factor(
            self.reduced, block_tree(order, self.block), self.ordering, definite=self.definite
        )

    def part(self, node_count: int, edges: IntArray, blocks: FloatArray) -> BlockLaplacian:
        """A block Laplacian of a connected part of this one, same ordering and label."""
        return BlockLaplacian(node_count, edges, blocks, True, self.ordering, label=self.label)

    def certify_eigenpair(
        self,
        name: str,
        value: float,
        vector: FloatArray,
        product: Callable[[FloatArray], FloatArray],
    ) -> bool:
        """Whether ``(value, vector)`` is an eigenpair of ``product`` to the certified residual."""
        return self._certify_eigenpair(name, value, vector, product, record=False)

    @cached_property
    def piece_tree(self) -> PieceTree | None:
        """The pieces its bridges leave, in a tree
        (:func:`~graph_opt.core.linalg.checked_log_det.piece_tree`)."""
        return piece_tree(self)

    @cached_property
    def definite(self) -> bool:
        """Whether ``M_r`` is positive definite by structure: the edges whose blocks are
        positive definite connect every vertex (then ``M_r`` dominates a spanning tree's)."""
        if not self.connected or self.node_count <= 1:
            return self.connected
        if self.block == 1:
            positive = self.blocks[:, 0, 0] > 0.0
        else:
            positive = positive_definite_blocks(self.blocks)
        return is_connected(self.node_count, self.edges, positive.astype(float))

    @property
    def unresolved(self) -> bool:
        """True when ``M_r`` is positive definite by structure but its factorization has a
        pivot it cannot vouch for (not positive): its values need another way."""
        return self.definite and self.factor.singular

    def _qdldl_donor(self) -> QdldlLU | None:
        """The :attr:`pattern_donor`'s ``qdldl`` factor if it made one (the link is dropped)."""
        donor, self.pattern_donor = self.pattern_donor, None
        if donor is None or 'factor' not in donor.__dict__:
            return None
        lu = donor.factor.lu
        return lu if isinstance(lu, QdldlLU) else None

    @property
    def degenerate(self) -> bool:
        """True when ``M_r`` is singular: a disconnected graph or rank-deficient information."""
        return not self.connected or (self.factor.singular and not self.definite)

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
        if change > _ACCURATE_FACTOR and self._solving_for not in self._noted_refinement:
            self._noted_refinement.add(self._solving_for)
            self.accuracy_notes.append(
                f'{self._solving_for} of {self.label}: solves: refinement stopped after '
                f'{_MAX_REFINEMENTS} steps with a last relative change of {change:.1e} (not '
                'certified)'
            )
        return x

    #: The criteria the solves are for, named in their notes (set by :meth:`criterion`).
    _solving_for: str = field(default='A and E', init=False, repr=False, compare=False)
    _noted_refinement: set[str] = field(default_factory=set, init=False, repr=False)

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
        sigma = SHIFT_ABOVE_GERSHGORIN * self.gershgorin_bound(spectrum)
        shifted = Factor(sp.csc_matrix(sigma * sp.identity(size) - matrix))
        lu = shifted.lu
        if lu is None:
            return None
        return shifted_inverse_top(lambda v: np.asarray(lu.solve(v)), sigma, size, start)

    def apply_full(self, v: FloatArray) -> FloatArray:
        """``M v`` with the assembled matrix."""
        return np.asarray(self.matrix @ v)

    def apply_full_accurately(self, v: FloatArray) -> FloatArray:
        """``M v`` from edge differences, ``B^T W B v``."""
        incidence, weight = self.square_root_parts
        return np.asarray(incidence.T @ (weight @ (incidence @ v)))

    def reduced_log_det(self) -> float:
        """``log det M_r``, checked: from the pivots when their backward error vouches for it.

        Notes
        -----
        A factorization is exact for ``M_r + E``, so its log det is off by at most ``||E||_2
        tr(M_r^-1)`` to first order; beyond :data:`D_CERTIFIED` per eigenvalue the fallbacks
        are :meth:`log_det_estimate`'s (pieces, dense square root); if none vouches for it a
        note says so (NaN when no way had a value).
        """
        value, uncertainty, how = self.log_det_estimate
        if uncertainty > D_CERTIFIED * max(self.size, 1):
            self.accuracy_notes.append(
                f'D of {self.label}: log det uncertain by {uncertainty / self.size:.1e} per '
                f'eigenvalue ({how}; certified below {D_CERTIFIED:.0e})'
            )
        return value

    @cached_property
    def log_det_estimate(self) -> tuple[float, float, str]:
        """The best ``log det M_r`` found, a bound on its error, and how it was found
        (:func:`~graph_opt.core.linalg.checked_log_det.log_det_estimate`)."""
        return log_det_estimate(self)

    def criterion(self, criterion: Criterion, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """One criterion, as :meth:`GaugedOperator.criterion`, its notes naming it.

        Anchored A of a matrix whose factorization cannot resolve it (:attr:`unresolved`, or
        solves that need refinement) from the trace of the inverse assembled over the pieces
        its bridges leave, when each piece's is certified
        (:func:`~graph_opt.core.linalg.checked_log_det.piecewise_trace_of_inverse`). A and E
        of an unresolved matrix from the dense square root when ``N`` is at most
        :data:`DENSE_FALLBACK_SIZE`, else NaN with a note.
        """
        self._solving_for = criterion.value
        try:
            return self._criterion(criterion, spectrum)
        finally:
            self._solving_for = 'A and E'

    def _criterion(self, criterion: Criterion, spectrum: Spectrum) -> float:
        found = fallback_criterion(self, criterion, spectrum)
        if found is not None:
            return found
        return super().criterion(criterion, spectrum)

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

    def forget_inverse_columns(self) -> None:
        """Drop the cached columns (their memory is ``N`` floats each)."""
        self._inverse_columns.clear()

    @cached_property
    def _inverse_columns(self) -> dict[int, FloatArray]:
        return {}

    @cached_property
    def probe_change(self) -> float:
        """Relative change of a random probe solve under one refinement step.

        About the relative error of the factor's unrefined solves against the square-root
        product (1e-13 to 3e-8 on the bundled datasets, local frame; 1e-4 on INTEL's adjoint).
        """
        lu = self.factor.lu
        assert lu is not None
        probe = np.random.default_rng(0).standard_normal(self.size)
        x = np.asarray(lu.solve(probe))
        dx = np.asarray(lu.solve(probe - self.apply_reduced(x)))
        # Norms of x and dx scaled by x's largest entry: a matrix of tiny information (1e-300)
        # has solves near 1e300, whose squares would overflow.
        scale = float(np.max(np.abs(x)))
        if not (math.isfinite(scale) and scale > 0.0):
            return math.inf
        return float(np.linalg.norm(dx / scale) / np.linalg.norm(x / scale))

    @cached_property
    def partial_inverse(self) -> PartialInverse | None:
        """Blocks of ``M_r^-1`` by touched-set solves, kept with this factorization (so a
        graph growing on it reuses its solves, :class:`PartialInverse`); ``None`` when the
        factor is singular or needs refined solves (:attr:`factor_is_accurate`)."""
        lu = self.factor.lu
        if lu is None or not self.factor_is_accurate:
            return None
        return PartialInverse.of(lu)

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
                    f'A of {self.label}: trace of the inverse by selected inversion of a factor '
                    f'whose probe '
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
        """All ``N`` eigenvalues, ascending, by a dense ``O(N^3)`` method, computed once."""
        key = (spectrum, method)
        found = self._eigenvalues.get(key)
        if found is None:
            found = self._eigenvalues[key] = self._dense_eigenvalues(spectrum, method)
        return found

    @cached_property
    def _eigenvalues(self) -> dict[tuple[Spectrum, Method], FloatArray]:
        return {}

    def _dense_eigenvalues(self, spectrum: Spectrum, method: Method) -> FloatArray:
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
            own = self.roots if self.roots is not None else symmetric_sqrt_factors(self.blocks)
            roots = block_diagonal(own)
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
        """Criteria from all eigenvalues by :meth:`eigenvalues`, with :func:`square_root_notes`."""
        lam, which = self.eigenvalues(spectrum, method), tuple(which)
        svd = lam if method is Method.DENSE and self.connected else lam[:0]
        self.accuracy_notes.extend(square_root_notes(self, which, svd))
        return {c: kiefer_mean(lam, c) for c in which}
