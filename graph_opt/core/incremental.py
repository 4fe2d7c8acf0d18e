"""Incremental criteria of a graph's extensions: factor the current graph once, score many.

A batch of candidate paths shares one current graph. Each candidate adds ``k`` new vertices
(a chain from the latest vertex) and edges from them to old vertices (predicted loop
closures). :class:`BorderedLaplacian` is the reduced weighted Laplacian of the extended graph,

    L'_r = [[L_r + E_T Delta E_T^T, E_T B], [B^T E_T^T, C]],

where ``C`` (``k x k``) couples the new vertices among themselves, ``B`` (``t x k``) joins them
to the ``t`` old non-anchor vertices ``T`` they touch and ``Delta`` adds those edges' weights
to ``T``'s diagonal. Eliminating the new vertices exactly (their Schur complement is the
``t x t`` Laplacian ``G = Delta - B C^-1 B^T``) leaves ``M = L_r + E_T G E_T^T``, a rank-``t``
change of the current matrix. With ``X = L_r^-1 E_T`` (``t`` solves with the one
factorization) and ``Z_TT = X[T]``:

* D: ``det L'_r = det L_r det C det(I + G Z_TT)`` (matrix determinant lemma; a pendant chain
  only multiplies the spanning-tree count by its weights, ``det C``);
* A: ``tr L'^-1_r = tr L_r^-1 - tr(W X^T X) + tr C^-1 + tr(H M^-1_TT H^T)`` (Woodbury, with
  ``W = (I + G Z_TT)^-1 G``, ``H = C^-1 B^T``, ``M^-1_TT = Z_TT - Z_TT W Z_TT``);
* T: the current trace plus the new weights, in closed form;
* E and E~: Lanczos on solves with / products of ``L'_r`` formed from the pieces above,
  warm-started from the current graph's eigenvectors.

Results equal the rebuild from scratch (:class:`~graph_opt.core.gauged.BlockLaplacian` of the
extended graph), which stays the reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from graph_opt.core.criteria import Criterion, Spectrum
from graph_opt.core.gauged import BlockLaplacian, GaugedOperator
from graph_opt.core.pose_graph import FloatArray, IntArray


@dataclass
class BorderedLaplacian(GaugedOperator):
    """The reduced weighted Laplacian of ``base``'s graph extended by new vertices and edges.

    Parameters
    ----------
    base
        The current graph's weighted Laplacian (block 1), not degenerate.
    new_count
        Number of new vertices ``k``; they take indices ``n .. n + k - 1``.
    edges
        ``(e, 2)`` vertex indices of the new edges, each with at least one new endpoint.
    weights
        ``(e,)`` non-negative weights ``gamma_j`` of the new edges.
    """

    base: BlockLaplacian
    new_count: int
    edges: IntArray
    weights: FloatArray
    node_count: int = field(init=False)
    eigenvectors: dict[tuple[Criterion, Spectrum], FloatArray] = field(
        default_factory=dict, init=False, repr=False
    )

    def __post_init__(self) -> None:
        if self.base.block != 1:
            raise ValueError('BorderedLaplacian extends weighted Laplacians (block 1)')
        self.node_count = self.base.node_count + self.new_count

    @property
    def block(self) -> int:
        """Block size: 1."""
        return 1

    @cached_property
    def _pieces(self) -> _Pieces | None:
        return _Pieces.of(self.base, self.new_count, self.edges, self.weights)

    @property
    def degenerate(self) -> bool:
        """True when the extended reduced Laplacian is singular."""
        return self.base.degenerate or self._pieces is None

    @property
    def _old_size(self) -> int:
        return self.base.size

    def solve(self, rhs: FloatArray) -> FloatArray:
        """``L'_r^-1 rhs`` by block elimination of the new vertices (one base solve)."""
        p = self._pieces
        assert p is not None
        n_old = self._old_size
        r_old, r_new = rhs[:n_old], rhs[n_old:]
        y_new = sla.cho_solve(p.c_factor, r_new)
        r = r_old.copy()
        r[p.touched] -= p.b @ y_new
        y = self.base.solve(r)
        x_old = y - self._columns @ (p.w @ y[p.touched])
        x_new = y_new - p.h @ x_old[p.touched]
        return np.concatenate([x_old, x_new])

    def apply_reduced(self, v: FloatArray) -> FloatArray:
        """``L'_r v``."""
        p = self._structure
        n_old = self._old_size
        v_old, v_new = v[:n_old], v[n_old:]
        out_old = self.base.apply_reduced(v_old)
        out_old[p.touched] += p.delta * v_old[p.touched] + p.b @ v_new
        out_new = p.b.T @ v_old[p.touched] + p.c @ v_new
        return np.concatenate([out_old, out_new])

    def apply_full(self, v: FloatArray) -> FloatArray:
        """``L' v`` for the unreduced extended Laplacian."""
        n = self.base.node_count
        out = np.asarray(self._extension_laplacian @ v)
        out[:n] += self.base.apply_full(v[:n])
        return out

    @cached_property
    def _extension_laplacian(self) -> sp.csr_matrix:
        size = self.node_count
        i, k, w = self.edges[:, 0], self.edges[:, 1], self.weights
        rows = np.concatenate([i, k, i, k])
        cols = np.concatenate([i, k, k, i])
        vals = np.concatenate([w, w, -w, -w])
        return sp.csr_matrix((vals, (rows, cols)), shape=(size, size))

    @cached_property
    def _columns(self) -> FloatArray:
        """``X = L_r^-1 E_T``: needed by solves and A, not by D."""
        p = self._pieces
        assert p is not None
        return self.base.inverse_columns(p.touched)

    @cached_property
    def _structure(self) -> _Pieces:
        return _Pieces.structure(self.base, self.new_count, self.edges, self.weights)

    def reduced_log_det(self) -> float:
        """``log det L_r + log det C + log det(I + G Z_TT)``."""
        p = self._pieces
        assert p is not None
        return self.base.reduced_log_det() + p.log_det_c + p.log_det_core

    def reduced_trace_of_inverse(self) -> float:
        """``tr L_r^-1 - tr(W X^T X) + tr C^-1 + tr(H M^-1_TT H^T)``."""
        p = self._pieces
        assert p is not None
        x = self._columns
        old = self.base.reduced_trace_of_inverse() - float(np.sum(p.w * (x.T @ x)))
        m_tt = p.z_tt - p.z_tt @ p.w @ p.z_tt
        assert p.c_factor is not None
        trace_c_inverse = float(np.trace(sla.cho_solve(p.c_factor, np.eye(self.new_count))))
        new = trace_c_inverse + float(np.einsum('ij,jk,ik->', p.h, m_tt, p.h))
        return old + new

    def trace(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """The current trace plus the new edges' weights at their non-anchor endpoints."""
        ends = 2.0 * self.weights
        if spectrum is Spectrum.ANCHORED:
            ends = self.weights * ((self.edges != 0).sum(axis=1))
        return self.base.trace(spectrum) + float(np.sum(ends))

    def eigenvector_guess(self, which: Criterion, spectrum: Spectrum) -> FloatArray | None:
        """The current graph's eigenvector, extended by the value at the chain's start."""
        known = self.base.eigenvectors.get((which, spectrum))
        if known is None:
            return None
        first = int(self.edges[0, 0] if self.edges[0, 0] < self.base.node_count else 0)
        offset = 1 if spectrum is Spectrum.ANCHORED else 0
        fill = known[first - offset] if first - offset >= 0 else 0.0
        return np.concatenate([known, np.full(self.new_count, fill)])


@dataclass(frozen=True, eq=False)
class _Pieces:
    """The small matrices of one extension (see the module notes), in reduced indices."""

    touched: IntArray
    delta: FloatArray
    b: FloatArray
    c: FloatArray
    c_factor: tuple[FloatArray, bool] | None = None
    h: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    z_tt: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    w: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    log_det_c: float = 0.0
    log_det_core: float = 0.0

    @classmethod
    def structure(
        cls, base: BlockLaplacian, new_count: int, edges: IntArray, weights: FloatArray
    ) -> _Pieces:
        """``T``, ``Delta``, ``B`` and ``C`` only (enough for products)."""
        n = base.node_count
        new_end = edges >= n
        both_new = new_end.all(axis=1)
        c = np.zeros((new_count, new_count))
        inner, inner_w = edges[both_new] - n, weights[both_new]
        np.add.at(c, (inner[:, 0], inner[:, 0]), inner_w)
        np.add.at(c, (inner[:, 1], inner[:, 1]), inner_w)
        np.add.at(c, (inner[:, 0], inner[:, 1]), -inner_w)
        np.add.at(c, (inner[:, 1], inner[:, 0]), -inner_w)
        mixed = ~both_new
        new_side = np.where(new_end[mixed, 0], edges[mixed, 0], edges[mixed, 1]) - n
        old_side = np.where(new_end[mixed, 0], edges[mixed, 1], edges[mixed, 0])
        mixed_w = weights[mixed]
        np.add.at(c, (new_side, new_side), mixed_w)
        keep = old_side != 0
        touched, where = np.unique(old_side[keep], return_inverse=True)
        delta = np.zeros(touched.size)
        np.add.at(delta, where, mixed_w[keep])
        b = np.zeros((touched.size, new_count))
        np.add.at(b, (where, new_side[keep]), -mixed_w[keep])
        return cls(touched - 1, delta, b, c)

    @classmethod
    def of(
        cls, base: BlockLaplacian, new_count: int, edges: IntArray, weights: FloatArray
    ) -> _Pieces | None:
        """All pieces, or ``None`` when the extended matrix is singular."""
        if base.degenerate:
            return None
        s = cls.structure(base, new_count, edges, weights)
        try:
            c_factor = sla.cho_factor(s.c, lower=True)
        except np.linalg.LinAlgError:
            return None
        log_det_c = 2.0 * float(np.log(np.diag(c_factor[0])).sum())
        h = sla.cho_solve(c_factor, s.b.T)
        g = np.diag(s.delta) - s.b @ h
        t = s.touched.size
        z_tt = base.inverse_entries(s.touched)
        core = np.eye(t) + g @ z_tt
        sign, log_det_core = np.linalg.slogdet(core) if t else (1.0, 0.0)
        if sign <= 0 or not math.isfinite(log_det_core):
            return None
        w = np.linalg.solve(core, g) if t else np.zeros((0, 0))
        return cls(
            s.touched,
            s.delta,
            s.b,
            s.c,
            c_factor,
            h,
            z_tt,
            0.5 * (w + w.T),
            log_det_c,
            float(log_det_core),
        )


@dataclass
class ExtensionScorer:
    """Criteria of many extensions of one graph, with one factorization per criterion.

    Parameters
    ----------
    node_count, edges
        The current graph's vertex count and edges (vertex indices).
    weights
        Per criterion, the current edges' weights ``gamma_j = ||Phi_j||_p`` (paper eq. 41).
    spectrum
        Which eigenvalues the criteria average.
    """

    node_count: int
    edges: IntArray
    weights: dict[Criterion, FloatArray]
    spectrum: Spectrum = Spectrum.ANCHORED
    bases: dict[Criterion, BlockLaplacian] = field(init=False)

    def __post_init__(self) -> None:
        from graph_opt.core.laplacian import laplacian_of_edges

        self.bases = {
            c: laplacian_of_edges(self.node_count, self.edges, w) for c, w in self.weights.items()
        }

    def current(self) -> dict[Criterion, float]:
        """The criteria of the current graph (and the eigenvectors that warm-start E, E~)."""
        return {c: base.criterion(c, self.spectrum) for c, base in self.bases.items()}

    def prefetch(self, edges: IntArray) -> None:
        """Solve at once for the inverse columns of every old vertex that ``edges`` touch."""
        old = edges[edges < self.node_count]
        rows = np.unique(old[old != 0]) - 1
        for base in self.bases.values():
            if not base.degenerate:
                base.cache_inverse_columns(rows)

    def extended(
        self, new_count: int, edges: IntArray, weights: dict[Criterion, FloatArray]
    ) -> dict[Criterion, float]:
        """The criteria of the graph extended by ``new_count`` vertices and ``edges``.

        ``weights[c]`` are the new edges' weights for criterion ``c``. When the current
        graph's Laplacian is degenerate (disconnected, which the extension may repair), the
        extended graph is rebuilt from scratch instead.
        """
        from graph_opt.core.laplacian import laplacian_of_edges

        out: dict[Criterion, float] = {}
        for c, base in self.bases.items():
            if base.degenerate:
                out[c] = laplacian_of_edges(
                    self.node_count + new_count,
                    np.vstack([self.edges, edges]),
                    np.concatenate([self.weights[c], weights[c]]),
                ).criterion(c, self.spectrum)
            else:
                out[c] = BorderedLaplacian(base, new_count, edges, weights[c]).criterion(
                    c, self.spectrum
                )
        return out
