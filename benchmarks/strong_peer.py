"""The strong peer: D of many expected graphs as an expert in sparse SLAM writes it.

Written from its description alone, in numpy/scipy on the fastest factorization a pip wheel
offers (CHOLMOD from ``cvxopt``, simplicial ``L D L^T``, its AMD order), D only:

- prepare: assemble the lower triangle of the current ``L_r`` (anchor 0 dropped) from the
  edges, factor it once, keep ``L``, ``D``, the permutation and the elimination tree;
- batch: the union ``U`` of the old vertices the candidates touch, ``(L_r^-1)[U, U]`` from one
  dense forward solve restricted to the elimination-tree reach ``R`` of ``U``
  (``Y = L_RR^-1 E_U``, ``Z = Y^T D_R^-1 Y``), then per candidate the matrix determinant lemma
  on the Schur complement of its ``k`` new vertices:
  ``det L'_r = det L_r det C det(I + Z_TT G)``, ``G = Delta - B C^-1 B^T``, taken as the
  determinant of ``K = [[C, B^T], [Z_TT B, I + Z_TT Delta]]``, all candidates' ``K`` padded to
  one shape (identity rows) and sent to one batched ``slogdet``.

The new edges, their weights and the predicted loop closures come from graph_opt's own batch
geometry (:func:`graph_opt.core.scoring.candidate_geometry.extension_batch`), so both sides score
the same expected graphs and both are charged for it. Imports only numpy, scipy and cvxopt at
module level.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp


class StrongPeer:
    """One factorization of ``L_r``, then ``log det`` of every extension of a batch.

    Parameters
    ----------
    node_count
        Vertices ``n`` of the current graph; vertex 0 is the anchor.
    edges
        ``(m, 2)`` vertex indices.
    weights
        ``(m,)`` positive edge weights ``gamma_j`` (D: ``det(Phi_j)^(1/l)``).
    """

    def __init__(self, node_count: int, edges: np.ndarray, weights: np.ndarray) -> None:
        from cvxopt import cholmod, matrix, spmatrix

        self.n = node_count
        i, j = edges[:, 0].astype(np.int64), edges[:, 1].astype(np.int64)
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        off = lo > 0
        diag_at = np.concatenate([i[i > 0], j[j > 0]]) - 1
        diag_w = np.concatenate([weights[i > 0], weights[j > 0]])
        rows = np.concatenate([diag_at, hi[off] - 1])
        cols = np.concatenate([diag_at, lo[off] - 1])
        values = np.concatenate([diag_w, -weights[off]])
        size = node_count - 1
        # cvxopt sums duplicate entries.
        lower = spmatrix(matrix(values), matrix(rows), matrix(cols), (size, size))
        cholmod.options['supernodal'] = 0
        factor = cholmod.symbolic(lower)
        cholmod.numeric(lower, factor)
        order = matrix(np.arange(size, dtype=np.float64))
        cholmod.solve(factor, order, sys=7)  # P' x: row eliminated k-th
        self.order = np.asarray(order).ravel().astype(np.int64)
        self.position = np.empty(size, dtype=np.int64)
        self.position[self.order] = np.arange(size)
        colptr, rowind, vals = cholmod.getfactor(factor).CCS
        stored = sp.csc_matrix(
            (np.asarray(vals).ravel(), np.asarray(rowind).ravel(), np.asarray(colptr).ravel()),
            shape=(size, size),
        )
        stored.sort_indices()
        self.pivots = stored.diagonal()  # CHOLMOD keeps D on L's diagonal
        self.lower = stored
        counts = np.diff(stored.indptr)
        first_below = stored.indices[np.minimum(stored.indptr[:-1] + 1, stored.nnz - 1)]
        self.parent = np.where(counts > 1, first_below, -1)
        self.log_det = float(np.log(self.pivots).sum())

    def inverse_block(self, rows: np.ndarray) -> np.ndarray:
        """``(L_r^-1)[rows, rows]`` from one dense forward solve over the reach of ``rows``."""
        columns = self.position[rows]
        marked = np.zeros(self.n, dtype=bool)  # last slot: the roots' parent -1
        marked[-1] = True
        front = columns
        while front.size:
            front = front[~marked[front]]
            marked[front] = True
            front = self.parent[front]
        reach = np.flatnonzero(marked[:-1])
        columns_r = self.lower[:, reach]  # CSC: a cheap column gather
        position = np.full(self.n - 1, -1, dtype=np.int64)
        position[reach] = np.arange(reach.size)
        row = position[columns_r.indices]
        col = np.repeat(np.arange(reach.size), np.diff(columns_r.indptr))
        keep = row > col  # strictly lower entries inside R (the diagonal holds D)
        sub = np.zeros((reach.size, reach.size))
        sub[row[keep], col[keep]] = columns_r.data[keep]
        unit = np.zeros((reach.size, rows.size))
        unit[np.searchsorted(reach, columns), np.arange(rows.size)] = 1.0
        y = la.solve_triangular(sub, unit, lower=True, unit_diagonal=True, check_finite=False)
        return np.asarray(y.T @ (y / self.pivots[reach][:, None]))

    def log_dets(
        self, counts: np.ndarray, edges: np.ndarray, candidate: np.ndarray, weights: np.ndarray
    ) -> np.ndarray:
        """``log det L'_r`` of every extension (edges in extended indexing: new vertices
        ``n ..``, each edge with a new endpoint; ``candidate`` the owner of each edge)."""
        n, total = self.n, counts.size
        k_max = int(counts.max())
        new = edges >= n
        inner = new.all(axis=1)
        mixed = ~inner
        owner_m, w_m = candidate[mixed], weights[mixed]
        new_side = np.where(new[mixed, 0], edges[mixed, 0], edges[mixed, 1]) - n
        old_side = np.where(new[mixed, 0], edges[mixed, 1], edges[mixed, 0])
        # C: the new vertices' block (inner edges, plus each mixed edge on its new end).
        size_c = k_max
        c = np.zeros((total, size_c, size_c))
        a, b, ow, w = edges[inner, 0] - n, edges[inner, 1] - n, candidate[inner], weights[inner]
        np.add.at(c, (ow, a, a), w)
        np.add.at(c, (ow, b, b), w)
        np.add.at(c, (ow, a, b), -w)
        np.add.at(c, (ow, b, a), -w)
        np.add.at(c, (owner_m, new_side, new_side), w_m)
        pad = np.arange(k_max)[None, :] >= counts[:, None]
        c[:, np.arange(k_max), np.arange(k_max)] += pad
        # T: each candidate's touched old vertices but the anchor, numbered 0.. per candidate.
        touch = old_side != 0
        keys, which = np.unique(owner_m[touch] * n + old_side[touch], return_inverse=True)
        owner_t, vertex_t = keys // n, keys % n
        local = np.arange(keys.size) - np.searchsorted(owner_t, owner_t)
        t_max = int(local.max()) + 1 if keys.size else 0
        k = np.zeros((total, k_max + t_max, k_max + t_max))
        k[:, :k_max, :k_max] = c
        if t_max:
            union, at = np.unique(vertex_t, return_inverse=True)
            z = np.zeros((union.size + 1, union.size + 1))
            z[:-1, :-1] = self.inverse_block(union - 1)
            index = np.full((total, t_max), union.size)
            index[owner_t, local] = at
            z_tt = z[index[:, :, None], index[:, None, :]]
            delta = np.zeros((total, t_max))
            np.add.at(delta, (owner_t[which], local[which]), w_m[touch])
            border = np.zeros((total, t_max, k_max))  # B
            np.add.at(border, (owner_t[which], local[which], new_side[touch]), -w_m[touch])
            k[:, :k_max, k_max:] = np.swapaxes(border, 1, 2)
            k[:, k_max:, :k_max] = z_tt @ border
            k[:, k_max:, k_max:] = z_tt * delta[:, None, :]
            k[:, np.arange(k_max, k_max + t_max), np.arange(k_max, k_max + t_max)] += 1.0
        sign, log_det = np.linalg.slogdet(k)
        return np.where(sign > 0, self.log_det + log_det, -np.inf)


class PeerScorer:
    """The peer as a planner uses it: geometry (graph_opt's) plus :class:`StrongPeer`, D gains."""

    def __init__(self, graph: Any, model: Any) -> None:
        from graph_opt.core.scoring.candidate_geometry import VertexIndex

        assert graph.anchor == 0, 'the peer drops vertex 0: the anchor'
        self.graph, self.model = graph, model
        self.index = VertexIndex.of(graph, model)
        self.weights = d_weights(graph.information)
        self.peer = StrongPeer(graph.node_count, graph.edges, self.weights)
        self.current = float(np.exp(self.peer.log_det / (graph.node_count - 1)))

    def gains(self, paths: Any) -> np.ndarray:
        """D gains of the candidates ``paths``."""
        from graph_opt.core.scoring.candidate_geometry import extension_batch

        batch = extension_batch(self.graph, paths, self.model, self.index)
        w = d_weights(batch.information)
        log_dets = self.peer.log_dets(batch.counts, batch.edges, batch.candidate, w)
        return np.exp(log_dets / (self.graph.node_count + batch.counts - 1)) - self.current


def d_weights(information: np.ndarray) -> np.ndarray:
    """``det(Phi)^(1/l)`` of each ``(l, l)`` information matrix, by Cholesky in log space."""
    chol = np.linalg.cholesky(information)
    diagonal = np.diagonal(chol, axis1=1, axis2=2)
    return np.asarray(np.exp(2.0 * np.log(diagonal).sum(axis=1) / information.shape[-1]))
