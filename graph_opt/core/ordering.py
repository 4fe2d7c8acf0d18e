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

Measured on 100,000-vertex graphs (``benchmarks/scale.py``, ``docs/performance.md``), AMD's
factor is as sparse as SuperLU's ``MMD_AT_PLUS_A`` (within 2%, sparser on walks) and half as
dense as ``COLAMD``'s, while MMD itself took 45 s on a random walk and 6.8 s on a star whose
hub is the last vertex. ``COLAMD`` and ``MMD`` stay available (SuperLU's own, for
comparisons).

The numeric factorization is SuperLU's in symmetric mode without pivoting on the matrix
permuted beforehand (``permc_spec='NATURAL'``): :class:`PermutedLU` wraps it with the same
``solve``, ``L``, ``U``, ``perm_r`` and ``perm_c`` as a plain ``scipy`` ``SuperLU`` object,
so selected inversion and the elimination-tree solves see one ``P M P^T = L D L^T``.
"""

from __future__ import annotations

import enum
import hashlib
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from graph_opt.core.pose_graph import FloatArray, IntArray


class Ordering(enum.Enum):
    """Fill-reducing ordering of a factorization (see :mod:`~graph_opt.core.ordering`).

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
_cache: OrderedDict[tuple[int, str, bytes], IntArray] = OrderedDict()


def _reduced_vertex_pattern(node_count: int, edges: IntArray) -> sp.csr_matrix:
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
    rows = np.repeat(np.arange(lower.shape[0]), np.diff(lower.indptr))
    first = np.full(lower.shape[0], lower.shape[0], dtype=np.int64)
    np.minimum.at(first, rows, lower.indices)
    has = first < lower.shape[0]
    envelope = int((np.arange(lower.shape[0])[has] - first[has]).sum())
    return envelope > lower.nnz


def choose_ordering(pattern: sp.spmatrix) -> Ordering:
    """``NATURAL`` when the pattern's own order cannot fill (:func:`natural_order_may_fill`), else
    ``AMD``."""
    return Ordering.AMD if natural_order_may_fill(pattern) else Ordering.NATURAL


def amd_order(pattern: sp.spmatrix) -> IntArray:
    """AMD order of a symmetric pattern, by ``qdldl``'s AMD.

    ``qdldl.Solver`` orders and factors a diagonally dominant matrix of the pattern (the
    number of off-diagonal entries plus one on the diagonal, so it is positive definite
    whatever the graph) and returns its permutation; the factor of that matrix is discarded.
    """
    import qdldl

    off = sp.csc_matrix(pattern, dtype=float, copy=True)
    off.setdiag(0.0)
    off.eliminate_zeros()
    off.data[:] = -1.0
    size = off.shape[0]
    if size <= 1:
        return np.arange(size, dtype=np.int64)
    degree = -np.asarray(off.sum(axis=1)).ravel()
    matrix = sp.triu(off, k=1, format='csc') + sp.diags(degree + 1.0, format='csc')
    solver = qdldl.Solver(sp.csc_matrix(matrix), upper=True)
    return np.asarray(solver.factors()[2], dtype=np.int64)


def pattern_order(pattern: sp.spmatrix, ordering: Ordering = Ordering.AUTO) -> IntArray:
    """The order of a symmetric pattern's rows for ``NATURAL``, ``AMD`` or ``AUTO``."""
    if ordering is Ordering.AUTO:
        ordering = choose_ordering(pattern)
    if ordering is Ordering.NATURAL:
        return np.arange(pattern.shape[0], dtype=np.int64)
    if ordering is not Ordering.AMD:
        raise ValueError(f'{ordering.value} is not computed here (SuperLU orders by it itself)')
    return amd_order(pattern)


def vertex_order(node_count: int, edges: IntArray, ordering: Ordering = Ordering.AUTO) -> IntArray:
    """:func:`pattern_order` of the reduced vertex graph, cached per graph.

    Returns
    -------
    IntArray
        ``q`` with ``q[k]`` the reduced vertex (vertex ``q[k] + 1``) eliminated ``k``-th.
    """
    digest = hashlib.blake2b(np.ascontiguousarray(edges, dtype=np.int64).tobytes()).digest()
    key = (node_count, ordering.value, digest)
    order = _cache.get(key)
    if order is None:
        order = pattern_order(_reduced_vertex_pattern(node_count, edges), ordering)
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


def factorize(matrix: sp.csc_matrix, order: IntArray | None, ordering: Ordering) -> PermutedLU:
    """``L D L^T`` of a symmetric matrix by SuperLU in the given order (no pivoting).

    ``order`` (a scalar order, e.g. :func:`block_order`) is used when given; otherwise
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
        spec, pre = 'NATURAL', np.asarray(order, dtype=np.int64)
        matrix = sp.csc_matrix(matrix[pre][:, pre])
    lu = spla.splu(matrix, permc_spec=spec, diag_pivot_thresh=0.0, options=options)
    if not np.array_equal(lu.perm_r, lu.perm_c):
        raise RuntimeError('the factorization pivoted off the diagonal')
    return PermutedLU(lu, pre)
