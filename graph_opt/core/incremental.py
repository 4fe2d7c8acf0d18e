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
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from graph_opt.core.criteria import Criterion, Spectrum
from graph_opt.core.gauged import BlockLaplacian
from graph_opt.core.gauged_operator import GaugedOperator
from graph_opt.core.long_extensions import (
    LONG_NEW_VERTICES,
    MAX_HALF_BANDWIDTH,
    half_bandwidths,
    long_log_dets,
)
from graph_opt.core.pose_graph import FloatArray, IntArray
from graph_opt.core.selected_inverse import PartialInverse

#: Criteria whose incremental evaluation needs full inverse columns ``X = L_r^-1 E_T``.
COLUMN_CRITERIA = frozenset({Criterion.A, Criterion.E, Criterion.ETILDE})


@dataclass
class BorderedLaplacian(GaugedOperator):
    """The reduced block Laplacian of ``base``'s graph extended by new vertices and edges.

    Parameters
    ----------
    base
        The current graph's block Laplacian (a weighted Laplacian ``L_gamma``, block 1, or a
        FIM ``Y``, block ``l``), not degenerate.
    new_count
        Number of new vertices ``k``; they take indices ``n .. n + k - 1``.
    edges
        ``(e, 2)`` vertex indices of the new edges, each with at least one new endpoint.
    weights
        The new edges' non-negative weights ``gamma_j``, ``(e,)``, or PSD blocks ``Phi_j``,
        ``(e, b, b)``, of ``base``'s block size.

    Notes
    -----
    ``Y`` is a block Laplacian too (paper eq. 29), so the same exact updates apply with
    ``b x b`` blocks in place of scalars: ``T`` then stands for the ``t b`` reduced rows of
    the touched vertices.
    """

    base: BlockLaplacian
    new_count: int
    edges: IntArray
    weights: FloatArray
    #: ``rows -> (L_r^-1)[rows, rows]`` for ``Z_TT`` (default: the base's inverse columns).
    inverse_entries: Callable[[IntArray], FloatArray] | None = None
    node_count: int = field(init=False)
    eigenvectors: dict[tuple[Criterion, Spectrum], FloatArray] = field(
        default_factory=dict, init=False, repr=False
    )

    def __post_init__(self) -> None:
        b = self.base.block
        blocks = np.asarray(self.weights, dtype=np.float64)
        if blocks.ndim == 1:
            blocks = blocks[:, None, None]
        if blocks.shape[1:] != (b, b):
            raise ValueError(f'new blocks are {blocks.shape[1:]}, the base has block {b}')
        self._blocks = blocks
        self.node_count = self.base.node_count + self.new_count

    @property
    def block(self) -> int:
        """Block size ``b`` (the base's)."""
        return self.base.block

    @cached_property
    def _pieces(self) -> _Pieces | None:
        return _Pieces.of(
            self.base, self.new_count, self.edges, self._blocks, self.inverse_entries
        )

    @property
    def degenerate(self) -> bool:
        """True when the extended reduced matrix is singular."""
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
        assert p.c_factor is not None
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
        out_old[p.touched] += p.delta @ v_old[p.touched] + p.b @ v_new
        out_new = p.b.T @ v_old[p.touched] + p.c @ v_new
        return np.concatenate([out_old, out_new])

    def apply_full(self, v: FloatArray) -> FloatArray:
        """``L' v`` for the unreduced extended matrix."""
        n = self.base.node_count * self.block
        out = np.asarray(self._extension_matrix @ v)
        out[:n] += self.base.apply_full(v[:n])
        return out

    @cached_property
    def _extension_matrix(self) -> sp.csr_matrix:
        return BlockLaplacian(self.node_count, self.edges, self._blocks).matrix

    @cached_property
    def _columns(self) -> FloatArray:
        """``X = L_r^-1 E_T``: needed by solves and A, not by D."""
        p = self._pieces
        assert p is not None
        return self.base.inverse_columns(p.touched)

    @cached_property
    def _structure(self) -> _Pieces:
        return _Pieces.structure(self.base, self.new_count, self.edges, self._blocks)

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
        size = p.c.shape[0]
        trace_c_inverse = float(np.trace(sla.cho_solve(p.c_factor, np.eye(size))))
        new = trace_c_inverse + float(np.einsum('ij,jk,ik->', p.h, m_tt, p.h))
        return old + new

    def trace(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """The current trace plus the new blocks' traces at their non-anchor endpoints."""
        traces = np.trace(self._blocks, axis1=1, axis2=2)
        ends = 2.0 * traces
        if spectrum is Spectrum.ANCHORED:
            ends = traces * ((self.edges != 0).sum(axis=1))
        return self.base.trace(spectrum) + float(np.sum(ends))

    def eigenvector_guess(self, which: Criterion, spectrum: Spectrum) -> FloatArray | None:
        """The current graph's eigenvector, extended by the values at the chain's start."""
        known = self.base.eigenvectors.get((which, spectrum))
        if known is None:
            return None
        b = self.block
        first = int(self.edges[0, 0] if self.edges[0, 0] < self.base.node_count else 0)
        offset = 1 if spectrum is Spectrum.ANCHORED else 0
        row = first - offset
        fill = known[row * b : (row + 1) * b] if row >= 0 else np.zeros(b)
        return np.concatenate([known, np.tile(fill, self.new_count)])


@dataclass(frozen=True, eq=False)
class _Pieces:
    """The small matrices of one extension (see the module notes), in reduced indices.

    ``touched`` holds the reduced rows (``b`` per touched vertex) of ``T``; ``delta`` is the
    ``t b x t b`` (block-diagonal) ``Delta``.
    """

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
        cls, base: BlockLaplacian, new_count: int, edges: IntArray, blocks: FloatArray
    ) -> _Pieces:
        """``T``, ``Delta``, ``B`` and ``C`` only (enough for products)."""
        n, b = base.node_count, base.block
        old_ends = edges[edges < n]
        touched = np.unique(old_ends[old_ends != 0])
        t = touched.size
        local = np.where(
            edges >= n, t + edges - n, np.searchsorted(touched, np.where(edges < n, edges, 0))
        )
        local = np.where(edges == 0, -1, local)
        size = t + new_count
        matrix = np.zeros((size + 1, size + 1, b, b))
        first, second = local[:, 0], local[:, 1]
        np.add.at(matrix, (first, first), blocks)
        np.add.at(matrix, (second, second), blocks)
        np.add.at(matrix, (first, second), -blocks)
        np.add.at(matrix, (second, first), -blocks)
        dense = matrix[:size, :size].transpose(0, 2, 1, 3).reshape(size * b, size * b)
        split = t * b
        rows = ((touched - 1)[:, None] * b + np.arange(b)).reshape(-1)
        return cls(rows, dense[:split, :split], dense[:split, split:], dense[split:, split:])

    @classmethod
    def of(
        cls,
        base: BlockLaplacian,
        new_count: int,
        edges: IntArray,
        blocks: FloatArray,
        inverse_entries: Callable[[IntArray], FloatArray] | None = None,
    ) -> _Pieces | None:
        """All pieces, or ``None`` when the extended matrix is singular. ``Z_TT`` comes from
        ``inverse_entries`` (default: the base's cached inverse columns)."""
        if base.degenerate:
            return None
        s = cls.structure(base, new_count, edges, blocks)
        try:
            c_factor = sla.cho_factor(s.c, lower=True)
        except np.linalg.LinAlgError:
            return None
        log_det_c = 2.0 * float(np.log(np.diag(c_factor[0])).sum())
        h = sla.cho_solve(c_factor, s.b.T)
        g = s.delta - s.b @ h
        t = s.touched.size
        z_tt = (inverse_entries or base.inverse_entries)(s.touched)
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

    The bases (``L_gamma`` per criterion) come from
    :func:`~graph_opt.core.kept_laplacians.kept_laplacian`: a recent update's own when the
    Laplacian is unchanged, its factorization included.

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
    _partials: dict[Criterion, PartialInverse] = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        from graph_opt.core.kept_laplacians import kept_laplacian

        self.bases = {
            c: kept_laplacian(self.node_count, self.edges, w) for c, w in self.weights.items()
        }

    def is_connected(self) -> bool:
        """Whether the graph is connected under the first criterion's weights."""
        return next(iter(self.bases.values())).connected

    def touched_block(self, criterion: Criterion) -> Callable[[IntArray], FloatArray]:
        """``rows -> (L_r^-1)[rows, rows]`` of one criterion's base (touched-set solves)."""
        return self._partial(criterion)

    def current(self) -> dict[Criterion, float]:
        """The criteria of the current graph (and the eigenvectors that warm-start E, E~).

        Also prepares D's touched-set solves (:class:`PartialInverse`), so that a batch on
        this graph pays only for its candidates.
        """
        values = {c: base.criterion(c, self.spectrum) for c, base in self.bases.items()}
        if Criterion.D in self.bases and not self.bases[Criterion.D].degenerate:
            self._partial(Criterion.D)
        return values

    def prefetch(self, edges: IntArray) -> None:
        """Solve at once for the inverse columns of every old vertex that ``edges`` touch.

        Only for the criteria that need full columns (A, E, E~); D and T never do.
        """
        old = edges[edges < self.node_count]
        rows = np.unique(old[old != 0]) - 1
        for c, base in self.bases.items():
            if c in COLUMN_CRITERIA and not base.degenerate:
                base.cache_inverse_columns(rows)

    def extended(
        self, new_count: int, edges: IntArray, weights: dict[Criterion, FloatArray]
    ) -> dict[Criterion, float]:
        """The criteria of the graph extended by ``new_count`` vertices and ``edges``.

        ``weights[c]`` are the new edges' weights for criterion ``c``; only the criteria in
        ``weights`` are evaluated. When the current graph's Laplacian is degenerate
        (disconnected, which the extension may repair) or has a single vertex, the extended
        graph is rebuilt from scratch instead.
        """
        from graph_opt.core.laplacian import laplacian_of_edges

        out: dict[Criterion, float] = {}
        for c in weights:
            base = self.bases[c]
            if base.degenerate or base.size == 0:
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

    def extended_batch(
        self,
        counts: IntArray,
        edges: IntArray,
        candidate: IntArray,
        weights: dict[Criterion, FloatArray],
    ) -> dict[Criterion, FloatArray]:
        """The criteria of many extensions of the current graph at once, ``(P,)`` each.

        Parameters
        ----------
        counts
            ``(P,)`` new vertices of each extension.
        edges
            ``(e, 2)`` new edges of all extensions, each in its own extended indexing (new
            vertices ``n .. n + k - 1``), each with at least one new endpoint.
        candidate
            ``(e,)`` the extension of each edge.
        weights
            Per criterion, the new edges' weights.

        Notes
        -----
        D and T are batched across extensions (:func:`_chunked_log_dets`: short extensions
        in one dense stack, long ones through their band or refactored,
        :mod:`graph_opt.core.long_extensions`; closed-form traces); A, E and E~ are evaluated
        per extension by :class:`BorderedLaplacian`.
        """
        out: dict[Criterion, FloatArray] = {}
        total = counts.size
        offsets = np.concatenate([[0], np.cumsum(np.bincount(candidate, minlength=total))])
        for c, base in self.bases.items():
            w = weights[c]
            if not base.degenerate and c is Criterion.T:
                out[c] = batched_traces(base, self.spectrum, counts, edges, candidate, w)
                continue
            if not base.degenerate and c is Criterion.D:
                log_dets = _chunked_log_dets(self._partial(c), base, counts, edges, candidate, w)
                out[c] = d_of_log_dets(log_dets, base.node_count + counts, self.spectrum)
                continue
            values = np.empty(total)
            for i in range(total):
                part = slice(int(offsets[i]), int(offsets[i + 1]))
                values[i] = self.extended(int(counts[i]), edges[part], {c: w[part]})[c]
            out[c] = values
        return out

    def _partial(self, criterion: Criterion) -> Callable[[IntArray], FloatArray]:
        """``rows -> (L_r^-1)[rows, rows]`` of one criterion's base: touched-set solves."""
        base = self.bases[criterion]
        partial = self._partials.get(criterion)
        if partial is None and base.factor.lu is not None and base.factor_is_accurate:
            partial = PartialInverse.of(base.factor.lu)
            if partial is not None:
                self._partials[criterion] = partial
        if partial is None:
            return base.inverse_entries
        return partial.block


def batched_traces(
    base: BlockLaplacian | BorderedLaplacian,
    spectrum: Spectrum,
    counts: IntArray,
    edges: IntArray,
    candidate: IntArray,
    w: FloatArray,
) -> FloatArray:
    """T of every extension of ``base`` (block 1): its trace plus the new weights at their
    non-anchor ends (both ends for ``NONZERO``), over ``n + k - 1``."""
    ends = 2.0 * w
    if spectrum is Spectrum.ANCHORED:
        ends = w * (edges != 0).sum(axis=1)
    added = np.bincount(candidate, weights=ends, minlength=counts.size)
    return (base.trace(spectrum) + added) / (base.node_count + counts - 1)


def d_of_log_dets(log_dets: FloatArray, node_counts: IntArray, spectrum: Spectrum) -> FloatArray:
    """D of graphs of ``node_counts`` vertices from ``log det L'_r`` (NONZERO: ``n det L'_r``)."""
    if spectrum is Spectrum.NONZERO:
        log_dets = log_dets + np.log(node_counts)
    return np.exp(log_dets / (node_counts - 1))


#: Most entries of the padded stacks of one chunk of a batch (``P k_max^2``): a batch with
#: long candidates is split, shortest first, so memory stays bounded.
_STACK_ENTRIES = 2_000_000


def _chunked_log_dets(
    inverse_block: Callable[[IntArray], FloatArray],
    base: BlockLaplacian,
    counts: IntArray,
    edges: IntArray,
    candidate: IntArray,
    weights: FloatArray,
) -> FloatArray:
    """``log det L'_r`` of every extension: long ones by :func:`long_log_dets`, the others by
    :func:`_batched_log_dets` over chunks of similar ``k`` that fit :data:`_STACK_ENTRIES`.

    Long: more than :data:`~graph_opt.core.long_extensions.LONG_NEW_VERTICES` new vertices
    whose own edges keep within :data:`~graph_opt.core.long_extensions.MAX_HALF_BANDWIDTH`.
    """
    total = counts.size
    out = np.empty(total)
    if total == 0:
        return out
    long = (counts > LONG_NEW_VERTICES) & (
        half_bandwidths(base.node_count, counts, edges, candidate) <= MAX_HALF_BANDWIDTH
    )
    if long.any():
        members = np.flatnonzero(long)
        out[members] = long_log_dets(
            inverse_block, base, *_subset(members, counts, edges, candidate, weights)
        )
    rest = np.flatnonzero(~long)
    order = rest[np.argsort(counts[rest], kind='stable')]
    start = 0
    while start < order.size:
        stop = start + 1
        while (
            stop < order.size
            and (stop + 1 - start) * int(counts[order[stop]]) ** 2 <= _STACK_ENTRIES
        ):
            stop += 1
        members = order[start:stop]
        out[members] = _batched_log_dets(
            inverse_block, base, *_subset(members, counts, edges, candidate, weights)
        )
        start = stop
    return out


def _subset(
    members: IntArray,
    counts: IntArray,
    edges: IntArray,
    candidate: IntArray,
    weights: FloatArray,
) -> tuple[IntArray, IntArray, IntArray, FloatArray]:
    """The extensions ``members`` of a batch, renumbered ``0 .. len(members) - 1``."""
    renumber = np.full(counts.size, -1)
    renumber[members] = np.arange(members.size)
    mine = renumber[candidate] >= 0
    return counts[members], edges[mine], renumber[candidate[mine]], weights[mine]


def _batched_log_dets(
    inverse_block: Callable[[IntArray], FloatArray],
    base: BlockLaplacian,
    counts: IntArray,
    edges: IntArray,
    candidate: IntArray,
    weights: FloatArray,
) -> FloatArray:
    """``log det L'_r`` of every extension (block 1; ``-inf`` where it is singular).

    Notes
    -----
    As :class:`BorderedLaplacian`, ``log det L'_r = log det L_r + log det C + log det(I + Z_TT
    G)`` with ``G = Delta - B C^-1 B^T`` (matrix determinant lemma). The last two terms are
    one determinant, of the ``(k + t)`` square matrix

        K = [[C, B^T], [Z_TT B, I + Z_TT Delta]],   det K = det C det(I + Z_TT G)

    (Schur complement of ``C``), so no ``C^-1`` is formed. ``C`` is PSD, so ``det K > 0``
    exactly when ``C`` and ``I + Z_TT G`` are both non-singular with a positive product, as
    the per-extension path requires. Every extension's ``K`` is padded to the batch's largest
    ``k`` and ``t`` with identity rows and columns (which change no determinant) and the stack
    goes to one batched ``slogdet``. ``Z_TT`` comes from one block ``(L_r^-1)[U, U]`` over the
    union ``U`` of the touched sets.
    """
    n = base.node_count
    total = counts.size
    k_max = int(counts.max()) if total else 0
    new_end = edges >= n
    inner = new_end.all(axis=1)
    mixed = ~inner
    mi, mw = candidate[mixed], weights[mixed]
    new_side = np.where(new_end[mixed, 0], edges[mixed, 0], edges[mixed, 1]) - n
    old_side = np.where(new_end[mixed, 0], edges[mixed, 1], edges[mixed, 0])
    keep = old_side != 0
    keys, where = np.unique(mi[keep] * n + old_side[keep], return_inverse=True)
    owner = keys // n
    touched = keys % n - 1
    starts = np.searchsorted(owner, np.arange(total))
    local = np.arange(keys.size) - starts[owner]
    t_max = int(local.max()) + 1 if keys.size else 0
    size = k_max + t_max
    k = np.zeros((total, size, size))
    padded = np.concatenate(
        [np.arange(k_max)[None, :] >= counts[:, None], np.ones((total, t_max), dtype=bool)],
        axis=1,
    )
    k[:, np.arange(size), np.arange(size)] = padded
    flat = k.reshape(-1)
    stride = size * size
    ci, a, b, w = candidate[inner], edges[inner, 0] - n, edges[inner, 1] - n, weights[inner]
    for rows, cols, sign in ((a, a, 1.0), (b, b, 1.0), (a, b, -1.0), (b, a, -1.0)):
        np.add.at(flat, ci * stride + rows * size + cols, sign * w)
    np.add.at(flat, mi * stride + new_side * (size + 1), mw)
    if t_max:
        row, column = owner[where], local[where]
        delta = np.zeros((total, t_max))
        np.add.at(delta, (row, column), mw[keep])
        border = np.zeros((total, t_max, k_max))
        np.add.at(border, (row, column, new_side[keep]), -mw[keep])
        union, position = np.unique(touched, return_inverse=True)
        z = np.zeros((union.size + 1, union.size + 1))
        z[: union.size, : union.size] = inverse_block(union)
        index = np.full((total, t_max), union.size)
        index[owner, local] = position
        z_tt = z[index[:, :, None], index[:, None, :]]
        k[:, :k_max, k_max:] = np.swapaxes(border, 1, 2)
        k[:, k_max:, :k_max] = z_tt @ border
        k[:, k_max:, k_max:] += z_tt * delta[:, None, :]
    sign, log_det = np.linalg.slogdet(k)
    log_det = np.where((sign > 0) & np.isfinite(log_det), log_det, -np.inf)
    return base.reduced_log_det() + log_det
