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

Results equal the rebuild from scratch (:class:`~graph_opt.core.linalg.gauged.BlockLaplacian` of
the extended graph), which stays the reference, to a bound each update checks: A's trace and E's
solves subtract terms of the size of ``L_r^-1``'s from one another, and what is left is known only
to the base's solve accuracy and ``W``'s rounding times the size of what cancelled
(:mod:`~graph_opt.core.scoring.extension_pieces`, :attr:`BorderedLaplacian.update_errors`). A
bridge of ``1e-6`` that a candidate's loop closure spans makes ``tr L_r^-1`` about ``1e5`` times
``tr L'^-1_r``; beyond :data:`~graph_opt.core.linalg.gauged_operator.CERTIFIED_RESIDUAL` the
scorer rebuilds that candidate's criterion (:meth:`ExtensionScorer.extended`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.linalg.gauged import BlockLaplacian
from graph_opt.core.linalg.gauged_operator import (
    CERTIFIED_RESIDUAL,
    GaugedOperator,
    scaled_norm,
)
from graph_opt.core.scoring.batched_extensions import (
    batched_traces,
    chunked_log_dets,
    d_of_log_dets,
)
from graph_opt.core.scoring.extension_pieces import (
    ExtensionPieces,
    column_norms,
    solve_accuracy,
    squares,
)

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
    #: Per criterion evaluated (A, E), a bound on its relative error from the update's
    #: cancellation (:meth:`trace_of_inverse`, :meth:`_certify_eigenpair`).
    update_errors: dict[Criterion, float] = field(default_factory=dict, init=False, repr=False)
    #: Whether solves bound their error into ``update_errors`` (E's certification, only).
    _bounding: bool = field(default=False, init=False, repr=False)

    def __post_init__(self) -> None:
        b = self.base.block
        blocks = np.asarray(self.weights, dtype=np.float64)
        if blocks.ndim == 1:
            blocks = blocks[:, None, None]
        if blocks.shape[1:] != (b, b):
            raise ValueError(f'new blocks are {blocks.shape[1:]}, the base has block {b}')
        self._blocks = blocks
        self.node_count = self.base.node_count + self.new_count
        self.label = f'expected {self.base.label}'

    @property
    def block(self) -> int:
        """Block size ``b`` (the base's)."""
        return self.base.block

    @cached_property
    def _pieces(self) -> ExtensionPieces | None:
        return ExtensionPieces.of(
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
        solved, error = self._solve(rhs, bound=self._bounding)
        if self._bounding:
            size = scaled_norm(solved)
            self.update_errors[Criterion.E] = float(error) / size if size > 0.0 else math.inf
        return solved

    def _solve(self, rhs: FloatArray, bound: bool = False) -> tuple[FloatArray, FloatArray]:
        """:meth:`solve`, and when ``bound`` a bound on each column's error (2-norm).

        ``x_old = y - X W y_T`` with ``y = L_r^-1 r`` subtracts two vectors of the size of
        ``L_r^-1 r``, ``y`` and ``X`` each known to the base's :func:`solve_accuracy` ``eps_s``
        relative and ``W`` to :attr:`ExtensionPieces.core_error`:
        ``||dx_old|| <= eps_s (||y|| + ||X||_F ||W y_T||) + ||dW|| ||X||_F ||y_T||``, and
        ``x_new = y_new - H x_old[T]`` carries it times ``1 + ||H||_F``.
        """
        p = self._pieces
        assert p is not None
        n_old = self._old_size
        r_old, r_new = rhs[:n_old], rhs[n_old:]
        assert p.c_factor is not None
        y_new = sla.cho_solve(p.c_factor, r_new)
        r = r_old.copy()
        r[p.touched] -= p.b @ y_new
        y = self.base.solve(r)
        correction = self._columns @ (p.w @ y[p.touched])
        x_old = y - correction
        x_new = y_new - p.h @ x_old[p.touched]
        error = np.zeros(np.shape(rhs)[1:])
        if bound:
            y_t, x_norm = y[p.touched], self._columns_norm
            inputs = column_norms(y) + x_norm * column_norms(p.w @ y_t)
            inputs = inputs * solve_accuracy(self.base)
            core = p.core_error * x_norm * column_norms(y_t)
            error = (inputs + core) * (1.0 + math.sqrt(squares(p.h)))
        return np.concatenate([x_old, x_new]), error

    @cached_property
    def _columns_norm(self) -> float:
        """``||X||_F``."""
        return float(column_norms(self._columns.reshape(-1)))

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
    def _structure(self) -> ExtensionPieces:
        return ExtensionPieces.structure(self.base, self.new_count, self.edges, self._blocks)

    def reduced_log_det(self) -> float:
        """``log det L_r + log det C + log det(I + G Z_TT)``."""
        p = self._pieces
        assert p is not None
        return self.base.reduced_log_det() + p.log_det_c + p.log_det_core

    def reduced_trace_of_inverse(self) -> float:
        """``tr L_r^-1 - tr(W X^T X) + tr C^-1 + tr(H M^-1_TT H^T)``."""
        return self._trace_and_error[0]

    @cached_property
    def _trace_and_error(self) -> tuple[float, float]:
        """:meth:`reduced_trace_of_inverse` and a bound on its absolute error.

        ``tr L_r^-1``, ``X`` and ``Z_TT`` are each known to the base's :func:`solve_accuracy`
        ``eps_s`` relative; the terms that cancel (``tr L_r^-1`` against ``tr(W X^T X)``,
        ``Z_TT`` against ``Z_TT W Z_TT`` inside ``tr(H M^-1_TT H^T)``) leave an error up to
        ``eps_s`` times the sum of their magnitudes (``||H||_F^2 ||.||_F`` for the latter),
        however small the result. ``W``'s own error ``dW`` (:attr:`ExtensionPieces.core_error`)
        adds
        ``|tr(dW X^T X)| <= ||dW|| ||X||_F^2`` and ``|tr(H Z_TT dW Z_TT H^T)| <= ||dW||
        ||Z_TT||_F^2 ||H||_F^2``.
        """
        p = self._pieces
        assert p is not None
        x = self._columns
        base_trace = self.base.reduced_trace_of_inverse()
        # Columns of an inverse of tiny information (1e-300) overflow in X^T X: the trace is
        # then not finite, and the batch is rebuilt or refused for it (CandidateScorer).
        with np.errstate(over='ignore', invalid='ignore'):
            gram = x.T @ x
            removed = float(np.sum(p.w * gram))
            old = base_trace - removed
        shrunk = p.z_tt @ p.w @ p.z_tt
        m_tt = p.z_tt - shrunk
        assert p.c_factor is not None
        size = p.c.shape[0]
        trace_c_inverse = float(np.trace(sla.cho_solve(p.c_factor, np.eye(size))))
        new = trace_c_inverse + float(np.einsum('ij,jk,ik->', p.h, m_tt, p.h))
        h_norm = squares(p.h)  # ||H||_F^2
        z_norm, shrunk_norm = math.sqrt(squares(p.z_tt)), math.sqrt(squares(shrunk))
        magnitude = abs(base_trace) + abs(removed) + trace_c_inverse
        magnitude += h_norm * (z_norm + shrunk_norm)
        core = float(np.trace(gram)) + z_norm**2 * h_norm
        error = solve_accuracy(self.base) * magnitude + p.core_error * core
        return old + new, error

    def trace_of_inverse(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """As :meth:`GaugedOperator.trace_of_inverse`, its update's error bound relative to
        the value kept in :attr:`update_errors` (A)."""
        if self.degenerate:
            return math.inf
        total, error = self._trace_and_error
        if spectrum is Spectrum.NONZERO:
            u = self._kernel_columns()
            solved, errors = self._solve(u, bound=True)
            total -= float(np.trace(u.T @ solved)) / self.node_count
            # |u_j^T dx_j| <= ||u_j|| ||dx_j||, ||u_j|| = sqrt(N / b)
            error += math.sqrt(self.size / self.block) * float(errors.sum()) / self.node_count
        self.update_errors[Criterion.A] = error / abs(total) if total else math.inf
        return total

    def _certify_eigenpair(
        self,
        name: str,
        value: float,
        vector: FloatArray,
        product: Callable[[FloatArray], FloatArray] | None = None,
        record: bool = True,
    ) -> bool:
        """As :meth:`GaugedOperator._certify_eigenpair`; for E its solve at the eigenvector
        (through the pseudo-inverse in the nonzero spectrum) also bounds the update's error
        there, relative to the value kept in :attr:`update_errors`.

        Notes
        -----
        The eigensolver runs on the computed solve ``S = L'^-1_r + Delta``; at its
        eigenvector ``v`` (``S v ~ mu v``, ``mu = 1 / E``) some eigenvalue of ``L'^-1_r`` lies
        within ``||S v - mu v|| + ||Delta v||`` of ``mu`` (residual bound). The first term is
        certified as for any operator; the second is bounded by :meth:`_solve`, relative to
        ``||S v||``.
        """
        self._bounding = name == 'E'
        try:
            return super()._certify_eigenpair(name, value, vector, product, record)
        finally:
            self._bounding = False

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


class BatchScorer(Protocol):
    """What :class:`~graph_opt.core.scoring.candidates.CandidateScorer` asks of the scorer of one
    graph's batches: :class:`ExtensionScorer`, or for a graph grown by a few vertices since a
    factored one :class:`~graph_opt.core.scoring.grown_scorer.GrownScorer`."""

    def is_connected(self) -> bool:
        """Whether the current graph is connected (its reduced matrices non-singular)."""
        ...

    def current(self) -> dict[Criterion, float]:
        """The criteria of the current graph."""
        ...

    def notes(self) -> list[str]:
        """What keeps a criterion of the current graph from being certified, so far."""
        ...

    def prefetch(self, edges: IntArray) -> None:
        """Prepare what a batch of these new edges needs."""
        ...

    def extended_batch(
        self,
        counts: IntArray,
        edges: IntArray,
        candidate: IntArray,
        weights: dict[Criterion, FloatArray],
        notes: list[str] | None = None,
    ) -> dict[Criterion, FloatArray]:
        """The criteria of many extensions at once (:meth:`ExtensionScorer.extended_batch`)."""
        ...


@dataclass
class ExtensionScorer:
    """Criteria of many extensions of one graph, with one factorization per criterion.

    The bases (``L_gamma`` per criterion) come from
    :func:`~graph_opt.core.information.kept_laplacians.kept_laplacian`: a recent update's own when
    the Laplacian is unchanged, its factorization included.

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
    #: Criteria of extensions rebuilt from scratch because their update's error bound failed.
    rebuilt: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        from graph_opt.core.information.kept_laplacians import kept_laplacian

        self.bases = {
            c: kept_laplacian(self.node_count, self.edges, w) for c, w in self.weights.items()
        }

    def is_connected(self) -> bool:
        """Whether the graph is connected under the first criterion's weights, and every base
        factorization vouches for its matrix (else the rebuild path scores the candidates)."""
        if not next(iter(self.bases.values())).connected:
            return False
        return not any(base.unresolved for base in self.bases.values())

    def notes(self) -> list[str]:
        """What keeps a criterion of the current graph from being certified, so far."""
        return list(dict.fromkeys(n for base in self.bases.values() for n in base.notes()))

    def touched_block(self, criterion: Criterion) -> Callable[[IntArray], FloatArray]:
        """``rows -> (L_r^-1)[rows, rows]`` of one criterion's base (touched-set solves)."""
        return self._partial(criterion)

    def current(self) -> dict[Criterion, float]:
        """The criteria of the current graph (and the eigenvectors that warm-start E, E~).

        Also prepares D's touched-set solves
        (:class:`~graph_opt.core.linalg.selected_inverse.PartialInverse`, kept with the base), so
        that a batch on this graph pays only for its candidates.
        """
        values = {c: base.criterion(c, self.spectrum) for c, base in self.bases.items()}
        if Criterion.D in self.bases and not self.bases[Criterion.D].degenerate:
            self._partial(Criterion.D)
        return values

    def prefetch(self, edges: IntArray) -> None:
        """Solve at once for the inverse columns of every old vertex that ``edges`` touch.

        Only for the criteria that need full columns (A, E, E~); D and T never do.
        """
        wanting = [
            base for c, base in self.bases.items() if c in COLUMN_CRITERIA and not base.degenerate
        ]
        if not wanting:
            return
        old = edges[edges < self.node_count]
        rows = np.unique(old[old != 0]) - 1
        for base in wanting:
            base.cache_inverse_columns(rows)

    def extended(
        self,
        new_count: int,
        edges: IntArray,
        weights: dict[Criterion, FloatArray],
        notes: list[str] | None = None,
    ) -> dict[Criterion, float]:
        """The criteria of the graph extended by ``new_count`` vertices and ``edges``.

        ``weights[c]`` are the new edges' weights for criterion ``c``; only the criteria in
        ``weights`` are evaluated. When the current graph's Laplacian is degenerate
        (disconnected, which the extension may repair) or has a single vertex, the extended
        graph is rebuilt from scratch instead, and so it is for a criterion whose update's
        error bound (:attr:`BorderedLaplacian.update_errors`) passes
        :data:`~graph_opt.core.linalg.gauged_operator.CERTIFIED_RESIDUAL` (counted in
        :attr:`rebuilt`). What keeps a value from being certified (an eigensolver's,
        :meth:`~graph_opt.core.linalg.gauged_operator.GaugedOperator.notes`) is appended to
        ``notes``.
        """
        from graph_opt.core.information.laplacian import laplacian_of_edges

        out: dict[Criterion, float] = {}
        for c in weights:
            base = self.bases[c]
            operator: GaugedOperator
            bordered = not (base.degenerate or base.size == 0)
            if bordered:
                operator = BorderedLaplacian(base, new_count, edges, weights[c])
                out[c] = operator.criterion(c, self.spectrum)
                error = operator.update_errors.get(c, 0.0)
                # Not `<=`: a NaN bound (an overflowed trace) is no certificate either.
                bordered = not error > CERTIFIED_RESIDUAL
                self.rebuilt += 0 if bordered else 1
            if not bordered:
                operator = laplacian_of_edges(
                    self.node_count + new_count,
                    np.vstack([self.edges, edges]),
                    np.concatenate([self.weights[c], weights[c]]),
                )
                out[c] = operator.criterion(c, self.spectrum)
            if notes is not None:
                notes.extend(operator.notes())
        return out

    def extended_batch(
        self,
        counts: IntArray,
        edges: IntArray,
        candidate: IntArray,
        weights: dict[Criterion, FloatArray],
        notes: list[str] | None = None,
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
        notes
            Where to append what keeps a value from being certified, as ``path i: ...``
            (``i`` the extension's index).

        Notes
        -----
        D and T are batched across extensions
        (:func:`~graph_opt.core.scoring.batched_extensions.chunked_log_dets`: short extensions in
        one dense stack, long ones through their band or refactored,
        :mod:`graph_opt.core.scoring.long_extensions`; closed-form traces); A, E and E~ are
        evaluated per extension by :class:`BorderedLaplacian`.
        """
        out: dict[Criterion, FloatArray] = {}
        total = counts.size
        offsets: IntArray | None = None
        for c, base in self.bases.items():
            w = weights[c]
            if not base.degenerate and c is Criterion.T:
                out[c] = batched_traces(base, self.spectrum, counts, edges, candidate, w)
                continue
            if not base.degenerate and c is Criterion.D:
                log_dets = chunked_log_dets(self._partial(c), base, counts, edges, candidate, w)
                out[c] = d_of_log_dets(log_dets, base.node_count + counts, self.spectrum)
                continue
            values = np.empty(total)
            if offsets is None:
                per = np.bincount(candidate, minlength=total)
                offsets = np.concatenate([[0], np.cumsum(per)])
            for i in range(total):
                part = slice(int(offsets[i]), int(offsets[i + 1]))
                found: list[str] = []
                values[i] = self.extended(int(counts[i]), edges[part], {c: w[part]}, found)[c]
                if notes is not None:
                    notes.extend(f'path {i}: {note}' for note in found)
            out[c] = values
        return out

    def _partial(self, criterion: Criterion) -> Callable[[IntArray], FloatArray]:
        """``rows -> (L_r^-1)[rows, rows]`` of one criterion's base: touched-set solves."""
        base = self.bases[criterion]
        partial = base.partial_inverse if base.factor.lu is not None else None
        if partial is None:
            return base.inverse_entries
        return partial.block
