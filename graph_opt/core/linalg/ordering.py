"""Fill-reducing orderings of block Laplacians, and the sparse ``L D L^T`` factor built on them.

A block Laplacian's reduced matrix ``M_r`` (``b x b`` blocks on the vertices but the anchor)
has the sparsity of the vertex graph with every vertex blown up to ``b`` rows, so its
ordering is chosen on the vertex graph (``n - 1`` rows instead of ``b (n - 1)``) and each
vertex's ``b`` rows are kept together. The rule (:func:`choose_ordering`):

- ``NATURAL`` (the vertex ids' order, no ordering work at all) when that order cannot fill:
  every vertex's neighbours of lower index form a contiguous run ending just below it (its
  envelope holds no zero), as on a chain or a star anchored at its hub;
- otherwise ``AMD``, the approximate minimum degree ordering that ships with the pinned
  ``qdldl`` wheel (SuiteSparse's AMD, run by ``qdldl.Solver`` on a diagonally dominant
  matrix of the vertex graph's pattern; its factor of that scalar matrix is discarded).

Measured on 100,000-vertex graphs (``benchmarks/scale.py``, ``docs/scale.md``), AMD's
factor is as sparse as SuperLU's ``MMD_AT_PLUS_A`` (within 1%, sparser on walks) and half as
dense as ``COLAMD``'s, while MMD itself took 45 s on a random walk and 6.8 s on a star whose
hub is the last vertex. ``COLAMD`` and ``MMD`` stay available (SuperLU's own, for
comparisons).

Factors: a block matrix (``b > 1``, the FIM) is factored by SuperLU in symmetric mode
without pivoting on the matrix permuted beforehand (``permc_spec='NATURAL'``,
:class:`PermutedLU`); a scalar one (``L_gamma``) by ``qdldl`` itself in its AMD order
(:class:`QdldlLU`), which orders, factors and solves it faster than SuperLU factors it in any
order. Both offer the ``solve``, ``L``, ``U``, ``perm_r`` and ``perm_c`` of a plain
``scipy`` ``SuperLU`` object, plus the elimination tree of the symbolic factor, so selected
inversion and the elimination-tree solves see one ``P M P^T = L D L^T``.

A growing graph's order is not kept between updates: each update orders afresh, which costs
less than one numeric factorization (the table in ``docs/growing_graphs.md``), while a kept
order degrades as vertices are appended. Laplacians of one graph (one per criterion) share
one vertex order (:func:`vertex_order` keeps the last few).
"""

from __future__ import annotations

import enum
import hashlib
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
import qdldl
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from graph_opt.core.graph.pose_graph import FloatArray, IntArray


class Ordering(enum.Enum):
    """Fill-reducing ordering of a factorization (see :mod:`~graph_opt.core.linalg.ordering`).

    ``AUTO`` applies :func:`choose_ordering`; ``NATURAL`` and ``AMD`` are chosen on the vertex
    graph; ``COLAMD`` and ``MMD`` (SuperLU's ``MMD_AT_PLUS_A``) on the scalar matrix, kept for
    comparisons.
    """

    AUTO = 'auto'
    NATURAL = 'natural'
    AMD = 'amd'
    COLAMD = 'colamd'
    MMD = 'mmd'


#: SuperLU's ``permc_spec`` of the orderings it computes itself.
_SUPERLU_SPEC = {Ordering.COLAMD: 'COLAMD', Ordering.MMD: 'MMD_AT_PLUS_A'}
#: Vertex orderings kept, by graph (several Laplacians of one graph share theirs).
_CACHE_SIZE = 8
_cache: OrderedDict[tuple[int, str, bytes], EliminationOrder] = OrderedDict()
#: Held while a ``qdldl`` solver is used or handed over (:class:`QdldlLU`), so that no solve
#: runs on a solver another thread is refactoring.
_hand_over_lock = threading.RLock()


def reduced_vertex_pattern(node_count: int, edges: IntArray) -> sp.csr_matrix:
    """Symmetric pattern (ones) of the vertex graph without vertex 0, no diagonal."""
    i, k = edges[:, 0].astype(np.int64), edges[:, 1].astype(np.int64)
    keep = (i != k) & (i > 0) & (k > 0)
    i, k = i[keep] - 1, k[keep] - 1
    size = max(node_count - 1, 0)
    ones = np.ones(2 * i.size)
    pattern = sp.csr_matrix(
        (ones, (np.concatenate([i, k]), np.concatenate([k, i]))), shape=(size, size)
    )
    pattern.sum_duplicates()
    pattern.data[:] = 1.0
    return pattern


def natural_order_may_fill(pattern: sp.spmatrix) -> bool:
    """Whether eliminating a symmetric ``pattern`` in its own order can create fill.

    Notes
    -----
    The fill of ``L`` lies within the envelope ``{(i, j): f_i <= j < i}``, ``f_i`` the lowest
    column of row ``i``. When the envelope has no zero (its size equals the number of
    entries below the diagonal) the order cannot fill.

    Examples
    --------
    A chain cannot fill, a cycle can (its last row's envelope has zeros):

    >>> chain = sp.diags([np.ones(3), np.ones(3)], [-1, 1])
    >>> natural_order_may_fill(chain)
    False
    >>> natural_order_may_fill(chain + sp.coo_matrix(([1.0, 1.0], ([0, 3], [3, 0])), (4, 4)))
    True
    """
    lower = sp.csr_matrix(sp.tril(pattern, k=-1))
    lower.eliminate_zeros()
    if lower.nnz == 0:
        return False
    lower.sort_indices()
    has = np.diff(lower.indptr) > 0
    first = lower.indices[lower.indptr[:-1][has]]
    envelope = int((np.flatnonzero(has) - first).sum())
    return envelope > lower.nnz


def choose_ordering(pattern: sp.spmatrix) -> Ordering:
    """``NATURAL`` when the pattern's own order cannot fill (:func:`natural_order_may_fill`), else
    ``AMD``."""
    return Ordering.AMD if natural_order_may_fill(pattern) else Ordering.NATURAL


@dataclass(frozen=True, eq=False)
class EliminationOrder:
    """An elimination order and its elimination tree.

    Attributes
    ----------
    order
        ``order[k]``: the row eliminated ``k``-th.
    parent
        ``parent[k]``: the position (in elimination order) of the parent of position ``k``
        in the elimination tree of the symbolic factor, ``-1`` for a root. Computed from the
        structure alone, so exact zeros of a numeric factor (cancellation, zero entries
        inside blocks) cannot cut a path to an ancestor.
    """

    order: IntArray
    parent: IntArray
    #: CSC ``indptr, indices`` of the symbolic factor's pattern (diagonal first), in the
    #: elimination order, of the vertices when :attr:`block` > 1; ``None`` if not known.
    structure: tuple[IntArray, IntArray] | None = None
    #: Rows per vertex: :attr:`order` and :attr:`parent` are over ``block`` times as many rows
    #: as :attr:`structure` (:func:`block_tree`).
    block: int = 1


def _with_diagonal(strict: sp.spmatrix) -> tuple[IntArray, IntArray]:
    """``indptr, indices`` of a strictly lower pattern plus the diagonal, sorted."""
    full = sp.csc_matrix(strict, dtype=float, copy=True)
    full.data[:] = 1.0
    full = sp.csc_matrix(full + sp.eye(full.shape[0], format='csc'))
    full.sort_indices()
    return full.indptr.astype(np.int64), full.indices.astype(np.int64)


def _first_below(lower: sp.csc_matrix) -> IntArray:
    """Per column of a strictly lower pattern, its first row (``-1`` if empty)."""
    lower = sp.csc_matrix(lower, copy=True)
    lower.sort_indices()
    counts = np.diff(lower.indptr)
    if lower.indices.size == 0:
        return np.full(counts.size, -1, dtype=np.int64)
    first = lower.indices[np.minimum(lower.indptr[:-1], lower.indices.size - 1)]
    return np.where(counts > 0, first, -1).astype(np.int64)


def amd_order(pattern: sp.spmatrix) -> EliminationOrder:
    """AMD order of a symmetric pattern and its elimination tree, by ``qdldl``'s AMD.

    ``qdldl.Solver`` orders and factors a diagonally dominant matrix of the pattern (the
    number of off-diagonal entries plus one on the diagonal, so it is positive definite
    whatever the graph) and returns its permutation and factor; the factor's stored
    structure (QDLDL stores every entry of the symbolic pattern, zero or not) gives the
    elimination tree, and its values are discarded.
    """
    off = sp.csc_matrix(pattern, dtype=float, copy=True)
    off.setdiag(0.0)
    off.eliminate_zeros()
    off.data[:] = -1.0
    size = off.shape[0]
    if size <= 1:
        return EliminationOrder(np.arange(size, dtype=np.int64), np.full(size, -1, np.int64))
    degree = -np.asarray(off.sum(axis=1)).ravel()
    matrix = sp.triu(off, k=1, format='csc') + sp.diags(degree + 1.0, format='csc')
    lower, _, order = qdldl.Solver(sp.csc_matrix(matrix), upper=True).factors()
    return EliminationOrder(
        np.asarray(order, dtype=np.int64), _first_below(lower), _with_diagonal(lower)
    )


def natural_order(pattern: sp.spmatrix) -> EliminationOrder:
    """The pattern's own order; its elimination tree assumes the order cannot fill
    (:func:`natural_order_may_fill` false), so the factor's structure is the pattern's."""
    size = pattern.shape[0]
    lower = sp.tril(sp.csc_matrix(pattern), k=-1, format='csc')
    lower.eliminate_zeros()
    return EliminationOrder(
        np.arange(size, dtype=np.int64), _first_below(lower), _with_diagonal(lower)
    )


def pattern_order(pattern: sp.spmatrix, ordering: Ordering = Ordering.AUTO) -> EliminationOrder:
    """The order of a symmetric pattern's rows for ``NATURAL``, ``AMD`` or ``AUTO``.

    ``NATURAL`` on a pattern whose order can fill gives the tree of the unfilled pattern,
    which is not its factor's: it is only chosen by ``AUTO`` when no fill can occur, and
    ``NATURAL`` asked for explicitly takes AMD's tree machinery only for the order (the
    tree then comes from :func:`elimination_tree`).
    """
    if ordering is Ordering.AUTO:
        ordering = choose_ordering(pattern)
    if ordering is Ordering.NATURAL:
        if natural_order_may_fill(pattern):
            order = np.arange(pattern.shape[0], dtype=np.int64)
            return EliminationOrder(order, elimination_tree(pattern))
        return natural_order(pattern)
    if ordering is not Ordering.AMD:
        raise ValueError(f'{ordering.value} is not computed here (SuperLU orders by it itself)')
    return amd_order(pattern)


def elimination_tree(pattern: sp.spmatrix) -> IntArray:
    """Elimination tree of a symmetric pattern in its own order (Liu's algorithm).

    A Python loop over the entries, ``O(nnz alpha)``: for orders whose tree is not known
    otherwise (SuperLU's own COLAMD/MMD, a natural order that fills).

    Examples
    --------
    The cycle 0-1-2-3-0: eliminating 0 joins 1 and 3, so 1's parent is 2, 2's is 3:

    >>> cycle = sp.coo_matrix((np.ones(4), ([1, 2, 3, 3], [0, 1, 2, 0])), (4, 4))
    >>> elimination_tree(cycle + cycle.T).tolist()
    [1, 2, 3, -1]
    """
    upper = sp.csc_matrix(sp.triu(pattern, k=1))
    upper.sort_indices()
    size = upper.shape[0]
    parent = np.full(size, -1, dtype=np.int64)
    ancestor = np.full(size, -1, dtype=np.int64)
    indptr, indices = upper.indptr, upper.indices
    for k in range(size):
        for i in indices[indptr[k] : indptr[k + 1]].tolist():
            while i != -1 and i < k:
                following = int(ancestor[i])
                ancestor[i] = k
                if following == -1:
                    parent[i] = k
                i = following
    return parent


def block_tree(tree: EliminationOrder, block: int) -> EliminationOrder:
    """The scalar order and tree of ``b x b`` blocks: each vertex's ``block`` rows in turn.

    The tree is that of the blocks taken dense (a superset of the scalar structure): each
    vertex's rows form a chain ending at the first row of its parent vertex. Its ancestors
    contain the true ones, which is all the elimination-tree solves need.

    Examples
    --------
    >>> t = block_tree(EliminationOrder(np.array([1, 0]), np.array([1, -1])), 2)
    >>> t.order.tolist(), t.parent.tolist()
    ([2, 3, 0, 1], [1, 2, 3, -1])
    """
    order = block_order(tree.order, block)
    within = np.arange(order.size, dtype=np.int64) + 1
    last = np.arange(block - 1, order.size, block)
    up = tree.parent
    within[last] = np.where(up >= 0, up * block, -1)
    return EliminationOrder(order, within, tree.structure, tree.block * block)


def vertex_order(
    node_count: int, edges: IntArray, ordering: Ordering = Ordering.AUTO
) -> EliminationOrder:
    """:func:`pattern_order` of the reduced vertex graph, cached per graph.

    Returns
    -------
    EliminationOrder
        ``order[k]`` the reduced vertex (vertex ``order[k] + 1``) eliminated ``k``-th.
    """
    digest = hashlib.blake2b(np.ascontiguousarray(edges, dtype=np.int64).tobytes()).digest()
    key = (node_count, ordering.value, digest)
    order = _cache.get(key)
    if order is None:
        order = pattern_order(reduced_vertex_pattern(node_count, edges), ordering)
        _cache[key] = order
        while len(_cache) > _CACHE_SIZE:
            _cache.popitem(last=False)
    else:
        _cache.move_to_end(key)
    return order


def block_order(vertex_order: IntArray, block: int) -> IntArray:
    """The scalar order of ``b x b`` blocks: each vertex's ``block`` rows together, in turn.

    Examples
    --------
    >>> block_order(np.array([1, 0]), 2).tolist()
    [2, 3, 0, 1]
    """
    return (vertex_order[:, None] * block + np.arange(block)[None, :]).reshape(-1)


@dataclass(frozen=True, eq=False)
class PermutedLU:
    """SuperLU's factor of ``M[q][:, q]``, seen as a factor of ``M``.

    ``q`` (:attr:`pre_order`) is the order applied before SuperLU ran in its natural order,
    or ``None`` when SuperLU ordered ``M`` itself. ``perm_r == perm_c`` give the position of
    each row of ``M`` in the factored order, as SuperLU's own (``M[order][:, order] = L U``
    with ``order = argsort(perm_c)``), and ``solve`` takes and returns vectors of ``M``.
    """

    lu: spla.SuperLU
    pre_order: IntArray | None
    #: The elimination order's tree and structure (:class:`EliminationOrder`), if known.
    tree: EliminationOrder | None = None

    @property
    def parent(self) -> IntArray | None:
        """The elimination tree in the factored order, if known."""
        return None if self.tree is None else self.tree.parent

    @property
    def order(self) -> IntArray:
        """Row of ``M`` factored ``k``-th, for each ``k``."""
        inner = np.argsort(self.lu.perm_c)
        return inner if self.pre_order is None else self.pre_order[inner]

    @property
    def perm_c(self) -> IntArray:
        """Position of each column of ``M`` in the factored order."""
        order = self.order
        position = np.empty_like(order)
        position[order] = np.arange(order.size)
        return position

    @property
    def perm_r(self) -> IntArray:
        """As :attr:`perm_c` (symmetric ordering, no pivoting)."""
        return self.perm_c

    @property
    def L(self) -> sp.csc_matrix:  # noqa: N802 (SuperLU's name)
        """Unit lower factor in the factored order."""
        return self.lu.L

    @property
    def U(self) -> sp.csc_matrix:  # noqa: N802 (SuperLU's name)
        """Upper factor ``D L^T`` in the factored order."""
        return self.lu.U

    @property
    def shape(self) -> tuple[int, int]:
        """Shape of ``M``."""
        return self.lu.shape

    def solve(self, rhs: FloatArray) -> FloatArray:
        """``M^-1 rhs`` for a vector or a block of columns."""
        q = self.pre_order
        if q is None:
            return np.asarray(self.lu.solve(rhs))
        solved = np.asarray(self.lu.solve(np.ascontiguousarray(rhs[q])))
        out = np.empty_like(solved)
        out[q] = solved
        return out


class QdldlLU:
    """``qdldl``'s ``L D L^T`` of a scalar matrix in its AMD order, seen as SuperLU's factor.

    ``P^T M P = (I + L) D (I + L)^T`` with ``P e_k = e_p[k]``: :attr:`order` is ``p``;
    :attr:`L` holds the unit diagonal, :attr:`U` only ``D`` (its diagonal is all that is
    read), and :attr:`parent` is the elimination tree of QDLDL's stored structure, which is
    the symbolic factor's (entries that cancel to zero are stored too), so the structure
    of :attr:`L` is the filled pattern itself (:attr:`symbolic`).

    On the scalar Laplacians of the bundled graphs it factors, orders included, about as
    fast as SuperLU takes for the factorization alone, and solves faster (``docs/scale.md``).

    Raises
    ------
    ValueError
        From ``qdldl`` when a pivot is exactly zero.
    """

    symbolic = True

    def __init__(
        self, matrix: sp.csc_matrix, upper: bool = False, donor: QdldlLU | None = None
    ) -> None:
        """Factor ``matrix``, of which only the upper triangle is read (``upper``: it holds
        nothing else).

        ``donor``, a factor of a matrix with the same upper pattern, hands over its solver:
        its AMD order and symbolic analysis are kept and only the numeric factorization is
        redone (``qdldl``'s ``update``), which gives the factor a new solver would (AMD
        depends on the pattern alone). The donor makes itself a new solver from its matrix
        if it solves again (:meth:`_live_solver`).
        """
        triangle = matrix if upper else sp.triu(matrix, format='csc')
        self._triangle = triangle
        solver = donor._hand_over(triangle) if donor is not None else None
        if solver is None:
            solver = qdldl.Solver(triangle, upper=True)
        else:
            solver.update(triangle, upper=True)  # no other factor holds it any more
        self._solver: Any = solver
        strict, pivots, order = solver.factors()
        strict = sp.csc_matrix(strict)
        strict.sort_indices()
        size = matrix.shape[0]
        starts, counts = strict.indptr[:-1], np.diff(strict.indptr)
        first = strict.indices[np.minimum(starts, max(strict.nnz - 1, 0))] if strict.nnz else 0
        self.parent = np.where(counts > 0, first, -1).astype(np.int64)
        # The unit diagonal put first in each column (every row below it is larger), every
        # stored entry of the symbolic pattern kept, zero or not.
        self.L = sp.csc_matrix(
            (
                np.insert(strict.data, starts, 1.0),
                np.insert(strict.indices, starts, np.arange(size)),
                strict.indptr + np.arange(size + 1),
            ),
            shape=(size, size),
        )
        self.L.has_sorted_indices = True
        self.pivots = np.asarray(pivots, dtype=np.float64)
        self.order = np.asarray(order, dtype=np.int64)
        self.shape = (size, size)

    @property
    def U(self) -> sp.csc_matrix:  # noqa: N802 (SuperLU's name)
        """``D`` as a diagonal matrix (built straight as CSC: a tenth of ``sp.diags``' time)."""
        size = self.pivots.size
        span = np.arange(size + 1, dtype=np.int32)
        return sp.csc_matrix((self.pivots.copy(), span[:-1], span), shape=(size, size))

    @property
    def perm_c(self) -> IntArray:
        """Position of each column of ``M`` in the factored order."""
        position = np.empty_like(self.order)
        position[self.order] = np.arange(self.order.size)
        return position

    @property
    def perm_r(self) -> IntArray:
        """As :attr:`perm_c` (symmetric ordering, no pivoting)."""
        return self.perm_c

    @property
    def can_hand_over(self) -> bool:
        """Whether this factor still holds a solver it could hand over."""
        return self._solver is not None

    def _hand_over(self, triangle: sp.csc_matrix) -> Any:
        """This factor's solver for a matrix of the same pattern as ``triangle``, given up
        (``None`` when the patterns differ or the solver was given up already)."""
        mine = self._triangle
        with _hand_over_lock:
            solver = self._solver
            same = (
                solver is not None
                and mine.shape == triangle.shape
                and np.array_equal(mine.indptr, triangle.indptr)
                and np.array_equal(mine.indices, triangle.indices)
            )
            if not same:
                return None
            self._solver = None
        return solver

    def _live_solver(self) -> Any:
        """The solver, made again from this factor's matrix if it was handed over."""
        with _hand_over_lock:
            if self._solver is None:
                self._solver = qdldl.Solver(self._triangle, upper=True)
            return self._solver

    def solve(self, rhs: FloatArray) -> FloatArray:
        """``M^-1 rhs`` for a vector or a block of columns."""
        rhs = np.asarray(rhs, dtype=np.float64)
        with _hand_over_lock:
            solver = self._live_solver()
            if rhs.ndim == 1:
                return np.asarray(solver.solve(rhs))
            out = np.empty_like(rhs)
            for k in range(rhs.shape[1]):
                out[:, k] = solver.solve(np.ascontiguousarray(rhs[:, k]))
            return out


def factorize(
    matrix: sp.csc_matrix, order: EliminationOrder | None, ordering: Ordering
) -> PermutedLU:
    """``L D L^T`` of a symmetric matrix by SuperLU in the given order (no pivoting).

    ``order`` (a scalar order, e.g. :func:`block_tree`'s) is used when given; otherwise
    ``ordering`` must be ``COLAMD`` or ``MMD``, which SuperLU computes itself.

    Raises
    ------
    RuntimeError
        From SuperLU for an exactly singular matrix, or when it pivoted off the diagonal
        (only possible on a zero pivot, so on a matrix that is not positive definite).
    """
    options = {'SymmetricMode': True}
    if order is None:
        spec, pre = _SUPERLU_SPEC[ordering], None
    else:
        spec, pre = 'NATURAL', np.asarray(order.order, dtype=np.int64)
        matrix = sp.csc_matrix(matrix[pre][:, pre])
    lu = spla.splu(matrix, permc_spec=spec, diag_pivot_thresh=0.0, options=options)
    if not np.array_equal(lu.perm_r, lu.perm_c):
        raise RuntimeError('the factorization pivoted off the diagonal')
    if order is not None and np.array_equal(lu.perm_c, np.arange(lu.perm_c.size)):
        return PermutedLU(lu, pre, order)
    return PermutedLU(lu, pre)
