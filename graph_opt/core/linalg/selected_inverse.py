"""Selected inversion: the diagonal of ``M^-1`` from a sparse ``L D L^T`` factorization.

Takahashi's recurrences give the entries of ``Z = M^-1`` on the filled pattern of ``L``
without forming any other entry (:func:`selected_inverse_diagonal`): going from the last
column to the first,

    Z[S, j] = -Z[S, S] L[S, j],     Z[j, j] = 1 / d_j - L[S, j]^T Z[S, j],

where ``S`` is the structure of column ``j`` below the diagonal. ``S`` is a clique of the
filled graph, so every ``Z[S, S]`` needed is already known. The cost is
``sum_j |S_j|^2``, far below the ``N`` solves of forming the inverse column by column.

:mod:`~graph_opt.core.linalg.supernodal` runs these recurrences over supernodes, batched; the
per-column form here is its reference in the tests.

Blocks ``(M^-1)[S, S]`` for a few rows ``S`` anywhere (:class:`PartialInverse`) come from
forward solves restricted to ``S``'s ancestors in the elimination tree.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from graph_opt.core.base.blas import one_blas_thread
from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.linalg.kept_columns import KeptColumns
from graph_opt.core.linalg.ordering import PermutedLU, QdldlLU, elimination_tree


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


@dataclass(frozen=True, eq=False)
class PartialInverse:
    """Blocks ``(M^-1)[S, S]`` of a factored SPD matrix, from solves over ``S``'s reach only.

    Built from a SuperLU factorization in symmetric mode without pivoting (``perm_r ==
    perm_c``), ``P M P^T = L D L^T`` with ``U = D L^T``.

    Notes
    -----
    With ``p`` the permutation, ``(M^-1)[i, j] = y_i^T D^-1 y_j`` where ``y_i = L^-1 e_p[i]``.
    ``y_i`` is non-zero only on the ancestors of ``p[i]`` in the elimination tree (the parent
    of column ``j`` is the first row below the diagonal of ``L[:, j]``), so the forward solves
    need only ``L`` restricted to the union ``R`` of those ancestors: ``O(nnz(L_RR))`` per
    column instead of the ``O(nnz(L))`` forward and backward sweeps of a full solve.
    """

    lower: sp.csc_matrix
    parent: IntArray
    pivots: FloatArray
    permutation: IntArray
    _kept: KeptColumns = field(init=False, repr=False)
    _lock: threading.Lock = field(init=False, repr=False)

    @classmethod
    def of(cls, lu: spla.SuperLU | PermutedLU | QdldlLU) -> PartialInverse | None:
        """The partial inverse of ``lu`` (SuperLU's, or one in a chosen order,
        :class:`~graph_opt.core.linalg.ordering.PermutedLU`), or ``None`` when its row and column
        orders differ."""
        if not np.array_equal(lu.perm_r, lu.perm_c):
            return None
        lower = sp.csc_matrix(lu.L)
        lower.sort_indices()
        parent = getattr(lu, 'parent', None)
        if parent is None:
            # The tree of L's stored pattern: exact zeros dropped from L may cut the chain of
            # first rows below the diagonal, but the filled graph of that pattern contains
            # L's graph, so its ancestors contain every row a solve reaches.
            parent = elimination_tree(lower + lower.T)
        pivots = lu.pivots if isinstance(lu, QdldlLU) else lu.U.diagonal()
        return cls(lower, parent, np.array(pivots), np.asarray(lu.perm_r, dtype=np.int64))

    def reach(self, columns: IntArray) -> IntArray:
        """Sorted union of the elimination-tree ancestors of ``columns`` (themselves included).

        Notes
        -----
        The tree is walked chain by chain: a run ``j, j + 1, .., t`` where each column's parent
        is the next (:attr:`_chain_tops`, ``t`` for every ``j`` in it) is taken in one step, so
        the walk takes as many steps as the deepest path has chains (3-8 on the bundled graphs
        and a 100,000-vertex walk), not as many as it has columns (30-400). A chain entered at
        ``j`` contributes ``j .. t``; entered again lower, it is extended down, and the walk
        goes on above ``t`` once per chain.
        """
        size = self.parent.size
        if columns.size == 0:
            return np.zeros(0, dtype=np.int64)
        tops_of = self._chain_tops
        lowest = np.full(size, size, dtype=np.int64)  # per chain top: the lowest column taken
        front = np.unique(columns)
        while front.size:
            tops, first = np.unique(tops_of[front], return_index=True)
            starts = front[first]  # front is sorted: the lowest entry of each chain
            before = lowest[tops]
            lower = starts < before
            lowest[tops[lower]] = starts[lower]
            above = self.parent[tops[lower & (before == size)]]
            front = np.unique(above[above >= 0])
        tops = np.flatnonzero(lowest < size)
        starts = lowest[tops]
        lengths = tops - starts + 1
        offsets = np.cumsum(lengths) - lengths
        # The chains are disjoint ranges and ``tops`` ascends, so the ranges come sorted.
        return np.arange(int(lengths.sum()), dtype=np.int64) + np.repeat(starts - offsets, lengths)

    @cached_property
    def _chain_tops(self) -> IntArray:
        """For each column ``j``, the last column ``t >= j`` of the run ``j, j + 1, .., t``
        where every column's parent is the next."""
        size = self.parent.size
        ends = np.flatnonzero(self.parent != np.arange(1, size + 1))
        return np.repeat(ends, np.diff(np.concatenate([[-1], ends]))).astype(np.int64)

    def block(self, rows: IntArray) -> FloatArray:
        """``(M^-1)[rows, rows]``, ``(len(rows), len(rows))``.

        Notes
        -----
        ``Y = L_RR^-1 E`` (``E`` the unit columns of ``rows`` within the reach ``R``) by
        dense triangular solves subtree by subtree (:func:`_subtree_solve`) when ``L_RR`` is
        small and dense enough (:func:`_dense_is_cheaper`), on one BLAS thread
        (:func:`~graph_opt.core.base.blas.one_blas_thread`) so that its last bits are those of
        every process; otherwise by the sparse ``spsolve_triangular``. Then
        ``(M^-1)[rows, rows] = Y^T D_R^-1 Y``. The columns of ``Y`` are kept
        (:class:`~graph_opt.core.linalg.kept_columns.KeptColumns`): a later block solves only
        for the rows not asked for before, so batches that touch the same old vertices (a
        graph growing on this factorization, :mod:`~graph_opt.core.scoring.grown_scorer`) pay
        for each solve once. Equal to one solve over ``rows``' reach (:meth:`_block`) to
        rounding.

        Examples
        --------
        >>> m = sp.csc_matrix(np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.0]]))
        >>> lu = spla.splu(m, diag_pivot_thresh=0.0, options={'SymmetricMode': True})
        >>> PartialInverse.of(lu).block(np.array([0, 2])).round(12).tolist()
        [[1.0, 1.0], [1.0, 3.0]]
        """
        if rows.size == 0:
            return np.zeros((0, 0))
        columns = self.permutation[rows]
        with self._lock:
            kept = self._kept
            missing = kept.missing(columns)
            if missing.size:
                reach = self.reach(missing)
                if not kept.fits(missing.size, reach.size * missing.size):
                    kept.clear()
                    missing = np.unique(columns)
                    reach = self.reach(missing)
                scaled = self._scaled(missing, None, reach)
                if not kept.fits(missing.size, scaled.size):
                    # Too large to keep: this block alone.
                    at = np.searchsorted(missing, columns)
                    with one_blas_thread():
                        return np.asarray((scaled.T @ scaled)[np.ix_(at, at)])
                kept.add(missing, reach, scaled)
            return kept.block(columns)

    def _block(self, rows: IntArray, dense: bool | None) -> FloatArray:
        """:meth:`block` from one solve over the reach of ``rows`` and nothing kept, its solve
        dense, sparse or (``None``) as is cheaper."""
        if rows.size == 0:
            return np.zeros((0, 0))
        columns = self.permutation[rows]
        scaled = self._scaled(columns, dense, self.reach(columns))
        with one_blas_thread():
            return np.asarray(scaled.T @ scaled)

    def _scaled(self, columns: IntArray, dense: bool | None, reach: IntArray) -> FloatArray:
        """``D_R^-1/2 L_RR^-1 E`` over ``reach``, the reach ``R`` of ``columns`` (positions in
        the factored order), columns in the order of ``columns``."""
        size = reach.size
        values, row, column = self._restricted(reach)
        at = np.searchsorted(reach, columns)
        root = np.sqrt(self.pivots[reach])[:, None]
        if dense is None:
            dense = _dense_is_cheaper(size, values.size)
        if dense:
            parent = self.parent[reach]
            local_parent = np.where(parent < 0, -1, np.searchsorted(reach, parent))
            with one_blas_thread():
                solved = _subtree_solve(size, values, row, column, local_parent, at)
                return np.asarray(solved / root)
        unit = np.zeros((size, columns.size))
        unit[at, np.arange(columns.size)] = 1.0
        indptr = np.concatenate([[0], np.cumsum(np.bincount(column, minlength=size))])
        restricted = sp.csc_matrix((values, row, indptr), shape=(size, size))
        solved = spla.spsolve_triangular(restricted, unit, lower=True, unit_diagonal=True)
        return np.asarray(solved / root)

    def __post_init__(self) -> None:
        # The forward-solve columns of earlier blocks (:mod:`kept_columns`), and their lock.
        object.__setattr__(self, '_kept', KeptColumns(self.parent.size))
        object.__setattr__(self, '_lock', threading.Lock())

    def _restricted(self, reach: IntArray) -> tuple[FloatArray, IntArray, IntArray]:
        """``L_RR`` as ``(values, rows, columns)`` in ``R``'s positions, column by column.

        Gathered straight from ``L``'s CSC arrays (``R``'s columns, rows kept where they are in
        ``R``), rows sorted within each column as in ``L``: the same entries as
        ``L[R][:, R]`` in a fifth of its time.
        """
        lower = self.lower
        position = np.full(lower.shape[0], -1, dtype=np.int64)
        position[reach] = np.arange(reach.size)
        starts, stops = lower.indptr[reach], lower.indptr[reach + 1]
        lengths = stops - starts
        first = np.cumsum(lengths) - lengths
        taken = np.arange(int(lengths.sum())) + np.repeat(starts - first, lengths)
        row = position[lower.indices[taken]]
        column = np.repeat(np.arange(reach.size), lengths)
        keep = row >= 0
        return lower.data[taken][keep], row[keep], column[keep]


def _subtree_solve(
    size: int, values: FloatArray, row: IntArray, column: IntArray, parent: IntArray, at: IntArray
) -> FloatArray:
    """``Y = L^-1 E`` for a unit-lower ``L`` (``size`` square, its strict entries ``values`` at
    ``row, column``) whose pattern follows the elimination tree ``parent`` (``L[i, j] != 0``
    only for ``i`` an ancestor of ``j``), ``E`` the unit columns at rows ``at``. The columns
    of ``Y`` are in the order of ``at``.

    Notes
    -----
    Column ``k`` of ``Y`` is non-zero only on the ancestors of ``at[k]``. ``L`` is solved in a
    postorder of the tree (:func:`_postorder`, which keeps it lower triangular), where every
    subtree is a range of rows, by dense blocks made from its entries where they are needed: a
    subtree's columns are solved over that subtree alone, its children's subtrees first (each
    with its own columns), then the chain above them, ``Y_C = L_CC^-1 (E_C - sum_c L_C,c
    Y_c)``, wherever that costs fewer flops than one triangular solve over the whole subtree
    (:data:`_SPLIT_FLOPS` for each split). A batch's touched rows hang off a few separators of
    a nested-dissection-like order, so most columns skip most rows (city10000's batch of 100
    candidates: 16 Mflop against 100 for one triangular solve over its 814 rows). Below
    :data:`_FLAT_FLOPS`, one triangular solve.
    """
    if size * size * at.size <= _FLAT_FLOPS:
        lower = np.zeros((size, size), order='F')
        lower[row, column] = values
        unit = np.zeros((size, at.size), order='F')
        unit[at, np.arange(at.size)] = 1.0
        return np.asarray(
            la.solve_triangular(lower, unit, lower=True, unit_diagonal=True, check_finite=False)
        )
    sizes = _subtree_sizes(parent)
    first = np.arange(size) - sizes + 1
    has_parent = parent >= 0
    post: IntArray | None = None
    if np.any(first[has_parent] < first[parent[has_parent]]):
        post = _postorder(parent, sizes)
        row, column, at = post[row], post[column], post[at]
        first = np.empty(size, dtype=np.int64)
        first[post] = post - sizes + 1
        permuted = np.full(size, -1, dtype=np.int64)
        permuted[post[has_parent]] = post[parent[has_parent]]
        parent = permuted
        by_column = np.argsort(column, kind='stable')
        values, row, column = values[by_column], row[by_column], column[by_column]
    column_start = np.searchsorted(column, np.arange(size + 1))
    children = np.argsort(parent, kind='stable')
    child_start = np.searchsorted(parent[children], np.arange(size + 1))
    # The lowest vertex of the chain that ends at each vertex: a chain's single children are
    # the rows right below it.
    last_branch = np.maximum.accumulate(np.where(np.diff(child_start) != 1, np.arange(size), -1))
    order = np.argsort(at, kind='stable')
    sorted_at = at[order]
    work = np.zeros((size, at.size), order='F')
    work[sorted_at, np.arange(at.size)] = 1.0

    def columns_in(lo: int, hi: int) -> tuple[int, int]:
        return int(np.searchsorted(sorted_at, lo)), int(np.searchsorted(sorted_at, hi, 'right'))

    def dense(rows: slice, cols: slice) -> FloatArray:
        """``L[rows, cols]`` dense, from the entries of those columns."""
        a, b = column_start[cols.start], column_start[cols.stop]
        r = row[a:b]
        keep = (r >= rows.start) & (r < rows.stop)
        out = np.zeros((rows.stop - rows.start, cols.stop - cols.start), order='F')
        out[r[keep] - rows.start, column[a:b][keep] - cols.start] = values[a:b][keep]
        return out

    def solve_rows(rows: slice, cols: slice) -> None:
        work[rows, cols] = la.solve_triangular(
            dense(rows, rows), work[rows, cols], lower=True, unit_diagonal=True, check_finite=False
        )

    def solve(lo: int, hi: int, span: tuple[int, int], depth: int) -> None:
        """Rows ``lo..hi`` (a subtree, its root ``hi``) for the columns ``span``."""
        k = span[1] - span[0]
        branch = int(last_branch[hi])
        kids = children[child_start[branch] : child_start[branch + 1]]
        parts = [(int(first[c]), int(c), columns_in(int(first[c]), int(c))) for c in kids]
        top = hi - branch + 1
        split = _SPLIT_FLOPS + top * top * k
        split += sum((top + c - f + 1) * (c - f + 1) * (b - a) for f, c, (a, b) in parts)
        if not parts or split >= (hi - lo + 1) ** 2 * k or depth == _MOST_SPLITS_DEEP:
            solve_rows(slice(lo, hi + 1), slice(*span))
            return
        chain = slice(branch, hi + 1)
        for f, c, part in parts:
            if part[1] > part[0]:
                solve(f, c, part, depth + 1)
                below, cols = slice(f, c + 1), slice(*part)
                work[chain, cols] -= dense(chain, below) @ work[below, cols]
        solve_rows(chain, slice(*span))

    for tree_root in np.flatnonzero(parent < 0):
        lo = int(first[tree_root])
        span = columns_in(lo, int(tree_root))
        if span[1] > span[0]:
            solve(lo, int(tree_root), span, 0)
    solved = work if post is None else work[post]
    return solved[:, np.argsort(order)]


def _subtree_sizes(parent: IntArray) -> IntArray:
    """Subtree sizes of a forest whose every parent follows its children (an elimination
    tree), summed up in one pass in that order.

    Examples
    --------
    >>> _subtree_sizes(np.array([2, 3, 3, -1])).tolist()
    [1, 1, 2, 4]
    """
    counts = [1] * parent.size
    for child, up in enumerate(parent.tolist()):
        if up >= 0:
            counts[up] += counts[child]
    return np.array(counts, dtype=np.int64)


def _postorder(parent: IntArray, sizes: IntArray) -> IntArray:
    """Position of each vertex of a forest (:func:`_subtree_sizes`' ``sizes``) in its
    postorder, children in increasing order.

    Notes
    -----
    A vertex's position is its subtree size minus one plus, over itself and its ancestors,
    the sizes of the earlier siblings (summed up the tree by pointer jumping).

    Examples
    --------
    Vertex 3 has children 1 and 2, vertex 2 has child 0: the postorder is 1, 0, 2, 3.

    >>> parent = np.array([2, 3, 3, -1])
    >>> _postorder(parent, _subtree_sizes(parent)).tolist()
    [1, 0, 2, 3]
    """
    grouped = np.argsort(parent, kind='stable')  # siblings together, in increasing order
    before = np.cumsum(sizes[grouped]) - sizes[grouped]
    group_start = np.searchsorted(parent[grouped], parent[grouped])
    earlier = np.empty(parent.size, dtype=np.int64)
    earlier[grouped] = before - before[group_start]
    up = parent.copy()
    while np.any(up >= 0):
        going = up >= 0
        earlier[going] += earlier[up[going]]
        up[going] = up[up[going]]
    return earlier + sizes - 1


#: Work that one split of :func:`_subtree_solve` is worth, in flops (its Python and copies:
#: about 0.1 ms).
_SPLIT_FLOPS = 2_000_000
#: Most nested splits of :func:`_subtree_solve` (deeper subtrees are solved whole).
_MOST_SPLITS_DEEP = 64
#: Flops of one triangular solve below which :func:`_subtree_solve` looks for no split (the
#: 10k grid's batch of 100: 6 Mflop, 0.3 ms).
_FLAT_FLOPS = 4 * _SPLIT_FLOPS
#: Largest reach whose ``L_RR`` is solved dense (32 MB).
_DENSE_REACH = 2000
#: Dense when ``|R|^2 <= _DENSE_FILL nnz(L_RR)``: ``trsm`` does its ``|R|^2 / 2`` flops per column
#: about 18 times as fast as ``spsolve_triangular`` does its ``nnz`` (city10000's batch:
#: ``|R|^2 / nnz = 26``, 3.1 ms against 4.4 ms; the 10k grid's 12.5, 0.4 ms against 0.7 ms).
_DENSE_FILL = 40


def _dense_is_cheaper(size: int, nnz: int) -> bool:
    """Whether a dense triangular solve over a reach of ``size`` rows with ``nnz`` entries
    in ``L_RR`` beats the sparse one (and fits in memory)."""
    return size <= _DENSE_REACH and size * size <= _DENSE_FILL * nnz
