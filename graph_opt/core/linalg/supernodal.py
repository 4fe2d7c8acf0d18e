"""Supernodal selected inversion: the diagonal of ``M^-1`` from ``L D L^T``, batched by level.

Takahashi's recurrences (:mod:`~graph_opt.core.linalg.selected_inverse`) taken over supernodes:
runs of consecutive columns ``J`` of the factor whose structures below the run are one set ``S``
(relaxed: a run may take a few explicit zeros to grow longer). For each supernode, from the root of
the elimination tree down,

    L~ = L[S, J] L[J, J]^-1,     Z[S, J] = -Z[S, S] L~,
    Z[J, J] = L[J, J]^-T D_J^-1 L[J, J]^-1 - L~^T Z[S, J],

where ``Z = M^-1``; every row of ``S`` belongs to an ancestor supernode, so ``Z[S, S]`` is
known. Supernodes at one depth of the supernodal elimination tree do not depend on one
another: they are processed together, in groups of one padded shape, by batched ``numpy``
products instead of one Python step per column.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from graph_opt.core.graph.pose_graph import FloatArray, IntArray

#: Relaxed amalgamation (after CHOLMOD's rule): a column joins its child's supernode when the
#: merged supernode is at most ``w`` vertices wide and at most the fraction ``f`` of its panel
#: is explicit zeros, for each ``(w, f)``; or when the merged panel has at most
#: :data:`_SMALL_PANEL` blocks (a chain's runs: fewer, larger steps at no real cost).
_RELAX = ((4, 1.0), (16, 0.5), (48, 0.1))
_SMALL_PANEL = 1024
#: Padded sizes of a group (vertices): at most 1.5 times the true size.
_LADDER = np.array([1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512])
#: Most scalar entries of one batch's panels and ``Z[S, S]`` (bounds its memory).
_BATCH_ENTRIES = 4_000_000
#: Most stored entries of ``L`` placed into the panels at once.
_FILL_CHUNK = 2_000_000


def _padded(size: IntArray) -> IntArray:
    """Smallest ladder size at least ``size`` (beyond the ladder, ``size`` itself)."""
    position = np.searchsorted(_LADDER, size)
    return np.where(position < _LADDER.size, _LADDER[np.minimum(position, _LADDER.size - 1)], size)


@dataclass(frozen=True, eq=False)
class Supernodes:
    """Relaxed supernodes of a filled pattern (vertex level).

    A supernode is a run of columns ``j, j + 1, ...`` each the elimination-tree parent of the
    one before; its panel's rows are its columns and the structure ``S`` of its last column
    below the run, which contains every column's structure (the tree's nesting), so explicit
    zeros are the only price of merging.

    Attributes
    ----------
    first, width
        First column and number of columns of each supernode.
    below_ptr, below_rows
        CSR-like: the rows ``S`` of each supernode below its columns, sorted.
    depth
        Depth of each supernode in the supernodal elimination tree (roots 0).
    of_column
        The supernode of each column.
    """

    first: IntArray
    width: IntArray
    below_ptr: IntArray
    below_rows: IntArray
    depth: IntArray
    of_column: IntArray

    @classmethod
    def of(cls, indptr: IntArray, indices: IntArray) -> Supernodes:
        """Supernodes of a filled pattern (CSC, sorted rows, diagonal first)."""
        n = indptr.size - 1
        counts = np.diff(indptr)
        has_below = counts > 1
        parent = np.full(n, -1, dtype=np.int64)
        parent[has_below] = indices[indptr[:-1][has_below] + 1]
        chained = (parent[:-1] == np.arange(1, n)).tolist() if n else []
        count_list = counts.tolist()
        starts = [0] if n else []
        true_entries = count_list[0] if n else 0
        for j in range(n - 1):
            span = j + 2 - starts[-1]
            merged = true_entries + count_list[j + 1]
            if chained[j]:
                rows_below = count_list[j + 1] - 1
                panel = span * (span + 1) // 2 + span * rows_below
                zeros = panel - merged
                relaxed = any(span <= w and zeros <= f * panel for w, f in _RELAX)
                if zeros == 0 or relaxed or panel <= _SMALL_PANEL:
                    true_entries = merged
                    continue
            starts.append(j + 1)
            true_entries = count_list[j + 1]
        first = np.asarray(starts, dtype=np.int64)
        last = np.append(first[1:], n) - 1
        width = last - first + 1
        of_column = np.repeat(np.arange(first.size, dtype=np.int64), width)
        below_counts = counts[last] - 1 if n else np.zeros(0, dtype=np.int64)
        below_ptr = np.concatenate([[0], np.cumsum(below_counts)]).astype(np.int64)
        take = np.repeat(indptr[last] + 1 - below_ptr[:-1], below_counts) + np.arange(
            below_ptr[-1]
        )
        below_rows = indices[take].astype(np.int64)
        up = np.where(below_counts > 0, of_column[parent[last]], -1)
        depth = np.zeros(first.size, dtype=np.int64)
        up_list, depth_list = up.tolist(), depth.tolist()
        for k in range(first.size - 1, -1, -1):
            if up_list[k] >= 0:
                depth_list[k] = depth_list[up_list[k]] + 1
        return cls(first, width, below_ptr, below_rows, np.asarray(depth_list), of_column)


def _unit_lower_inverse(lower: FloatArray) -> FloatArray:
    """Inverses of a batch ``(g, w, w)`` of unit lower triangular matrices, ``w`` a power of 2.

    Notes
    -----
    ``[[A, 0], [C, B]]^-1 = [[A^-1, 0], [-B^-1 C A^-1, B^-1]]``, both halves inverted in one
    batch (LAPACK's ``trtri`` recursion): only products with triangular factors, never a
    pivoted factorization.
    """
    g, w, _ = lower.shape
    if w == 1:
        return np.ones_like(lower)
    h = w // 2
    halves = _unit_lower_inverse(np.concatenate([lower[:, :h, :h], lower[:, h:, h:]]))
    a_inv, b_inv = halves[:g], halves[g:]
    out = np.zeros_like(lower)
    out[:, :h, :h] = a_inv
    out[:, h:, h:] = b_inv
    out[:, h:, :h] = -(b_inv @ lower[:, h:, :h] @ a_inv)
    return out


@dataclass(frozen=True, eq=False)
class _Panels:
    """Where each block of a supernode's panel lives: panels of ``b x b`` blocks, row-major
    (panel rows: the supernode's columns, then ``S``; panel columns: its columns), one after
    the other, and a zero block last."""

    nodes: Supernodes
    size: int
    keys: IntArray
    row_start: IntArray
    offset: IntArray

    @classmethod
    def of(cls, nodes: Supernodes, size: int) -> _Panels:
        below = np.diff(nodes.below_ptr)
        rows = nodes.width + below
        row_start = np.concatenate([[0], np.cumsum(rows)]).astype(np.int64)
        owner = np.repeat(np.arange(nodes.first.size, dtype=np.int64), rows)
        within = np.arange(row_start[-1]) - row_start[owner]
        is_column = within < nodes.width[owner]
        panel_rows = np.empty(row_start[-1], dtype=np.int64)
        panel_rows[is_column] = nodes.first[owner[is_column]] + within[is_column]
        panel_rows[~is_column] = nodes.below_rows
        offset = np.concatenate([[0], np.cumsum(rows * nodes.width)]).astype(np.int64)
        return cls(nodes, size, owner * size + panel_rows, row_start, offset)

    @property
    def blocks(self) -> int:
        """Number of blocks of all panels; also the index of the zero block."""
        return int(self.offset[-1])

    def index(self, node: IntArray, row: IntArray, column: IntArray) -> IntArray:
        """Block of (vertex ``row``, vertex ``column``) in ``node``'s panel."""
        position = np.searchsorted(self.keys, node * self.size + row) - self.row_start[node]
        first = self.nodes.first[node]
        return self.offset[node] + position * self.nodes.width[node] + column - first


def supernodal_inverse_diagonal(
    indptr: IntArray,
    indices: IntArray,
    lower: sp.csc_matrix,
    pivots: FloatArray,
    block: int = 1,
) -> FloatArray:
    """Diagonal of ``(L D L^T)^-1``, ``L`` unit lower on a filled pattern of ``b x b`` blocks.

    Parameters
    ----------
    indptr, indices
        The filled pattern of the blocks (vertices): CSC, sorted rows, diagonal first; it must
        contain every stored entry's block.
    lower
        ``L`` (scalar, ``n b`` rows; its diagonal is taken as ones whatever is stored).
    pivots
        ``d``, the diagonal of ``D``.
    block
        ``b``.

    Notes
    -----
    The recurrences of the module docstring; with ``b = 1`` and ``J`` one column they are
    :func:`~graph_opt.core.linalg.selected_inverse.selected_inverse_diagonal`'s (Takahashi et al.
    1973; Lin et al. 2011, SelInv). Their sum ``tr(M_r^-1)`` is A-optimality's (paper eq. 5,
    ``A = (tr(M_r^-1) / l)^-1`` with ``l`` the rows of ``M_r``, the anchored spectrum).

    Examples
    --------
    The path Laplacian ``[[2, -1], [-1, 1]]`` is ``L D L^T`` with ``L_10 = -1/2`` and
    ``d = (2, 1/2)``; its inverse is ``[[1, 1], [1, 2]]``:

    >>> supernodal_inverse_diagonal(
    ...     np.array([0, 2, 3]), np.array([0, 1, 1]),
    ...     sp.csc_matrix(np.array([[1.0, 0.0], [-0.5, 1.0]])), np.array([2.0, 0.5])).tolist()
    [1.0, 2.0]
    """
    n = indptr.size - 1
    b = block
    if n == 0:
        return np.zeros(0)
    nodes = Supernodes.of(np.asarray(indptr, np.int64), np.asarray(indices, np.int64))
    panels = _Panels.of(nodes, n)
    l_blocks = np.zeros((panels.blocks + 1, b, b))
    lower = sp.csc_matrix(lower)
    counts = np.diff(lower.indptr)
    for start in range(0, lower.shape[1], max(1, _FILL_CHUNK // max(1, int(counts.max())))):
        stop = min(start + max(1, _FILL_CHUNK // max(1, int(counts.max()))), lower.shape[1])
        low, high = int(lower.indptr[start]), int(lower.indptr[stop])
        column = np.repeat(np.arange(start, stop, dtype=np.int64), counts[start:stop])
        row = lower.indices[low:high].astype(np.int64)
        vertex = column // b
        where = panels.index(nodes.of_column[vertex], row // b, vertex)
        l_blocks[where, row % b, column % b] = lower.data[low:high]
    z_blocks = np.zeros_like(l_blocks)
    w_pad, s_pad = _padded(nodes.width), _padded(np.diff(nodes.below_ptr))
    order = np.lexsort((s_pad, w_pad, nodes.depth))
    key = np.stack([nodes.depth[order], w_pad[order], s_pad[order]], axis=1)
    breaks = np.flatnonzero(np.any(np.diff(key, axis=0) != 0, axis=1)) + 1
    for group in np.split(order, breaks):
        wp, spad = int(w_pad[group[0]]), int(s_pad[group[0]])
        per = max(1, _BATCH_ENTRIES // (b * b * ((wp + spad) * wp + spad * spad)))
        for start in range(0, group.size, per):
            _step(panels, group[start : start + per], wp, spad, l_blocks, z_blocks, pivots)
    local = np.arange(n) - nodes.first[nodes.of_column]
    diagonal = panels.offset[nodes.of_column] + local * (nodes.width[nodes.of_column] + 1)
    return np.diagonal(z_blocks[diagonal], axis1=1, axis2=2).reshape(-1).copy()


def _step(
    panels: _Panels,
    group: IntArray,
    wp: int,
    spad: int,
    l_blocks: FloatArray,
    z_blocks: FloatArray,
    pivots: FloatArray,
) -> None:
    """The recurrences for supernodes ``group`` of one depth, padded to ``wp`` columns and
    ``spad`` rows below (vertices): padded columns have ``L[J, J] = I``, ``d = 1`` and zeros
    elsewhere, padded rows zeros, so they change no real entry."""
    nodes = panels.nodes
    g, b = group.size, l_blocks.shape[-1]
    width, below = nodes.width[group][:, None], np.diff(nodes.below_ptr)[group][:, None]
    r = np.arange(wp + spad)[None, :]
    panel_row = np.where(r < wp, r, width + r - wp)
    valid_row = np.where(r < wp, r < width, r - wp < below)
    valid_column = np.arange(wp)[None, :] < width
    index = panels.offset[group][:, None, None] + panel_row[:, :, None] * width[:, :, None]
    index = index + np.arange(wp)[None, None, :]
    mask = valid_row[:, :, None] & valid_column[:, None, :]
    index = np.where(mask, index, panels.blocks)
    big_w, big_s = wp * b, spad * b
    panel = l_blocks[index].transpose(0, 1, 3, 2, 4).reshape(g, (wp + spad) * b, big_w)
    l_jj, l_sj = panel[:, :big_w], panel[:, big_w:]
    diag = np.arange(big_w)
    l_jj[:, diag, diag] = 1.0
    size = 1 << max(0, (big_w - 1).bit_length())
    square = np.zeros((g, size, size))
    square[:, :big_w, :big_w] = l_jj
    square[:, np.arange(big_w, size), np.arange(big_w, size)] = 1.0
    u = _unit_lower_inverse(square)[:, :big_w, :big_w]
    columns = np.minimum(nodes.first[group][:, None] * b + diag[None, :], pivots.size - 1)
    d = np.where(np.repeat(valid_column, b, axis=1), pivots[columns], 1.0)
    z_jj = np.swapaxes(u, 1, 2) @ (u / d[:, :, None])
    solved = np.zeros((g, big_s, big_w))
    if spad:
        l_tilde = l_sj @ u
        k = np.arange(spad)[None, :]
        has = k < below
        rows = np.full((g, spad), -1, dtype=np.int64)
        rows[has] = nodes.below_rows[(nodes.below_ptr[group][:, None] + k)[has]]
        x, y = rows[:, :, None], rows[:, None, :]
        pair = (x >= 0) & (y >= 0)
        high, low = np.where(pair, np.maximum(x, y), 0), np.where(pair, np.minimum(x, y), 0)
        where = np.where(pair, panels.index(nodes.of_column[low], high, low), panels.blocks)
        # Stored is the block (high, low); the block (x, y) above the diagonal is its transpose.
        found = z_blocks[where]
        found = np.where((x < y)[..., None, None], np.swapaxes(found, -1, -2), found)
        z_ss = found.transpose(0, 1, 3, 2, 4).reshape(g, big_s, big_s)
        solved = -(z_ss @ l_tilde)
        z_jj = z_jj - np.swapaxes(l_tilde, 1, 2) @ solved
    z_jj = 0.5 * (z_jj + np.swapaxes(z_jj, 1, 2))
    out = np.concatenate([z_jj, solved], axis=1).reshape(g, wp + spad, b, wp, b)
    z_blocks[index[mask]] = out.transpose(0, 1, 3, 2, 4)[mask]
