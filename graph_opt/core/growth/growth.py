"""One block Laplacian under growth, the paper's growth order, and the reduced FRH.

Step ``k`` of the growth adds vertex ``k`` (in id order) and its edges to vertices ``< k``;
:class:`GrowthState` gives all five criteria of one block Laplacian (``Y`` or an ``L_gamma``)
at any step, from a :class:`~graph_opt.core.growth.growing_inverse.GrowingInverse` while one is
affordable and from the sparse matrix otherwise, and checks itself (:mod:`growth_checks`).
T is a running sum and E~ is Lanczos on the sparse matrix; while the graph is narrow in growth
order (before its first loop closure) E and E~ iterate on banded factorizations instead
(:mod:`growth_band`). :func:`until_first_loop` (:mod:`growth_order`) is the paper's reduced
FRH; the experiment that drives two states side by side is :mod:`graph_opt.core.growth.experiment`.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import scipy.sparse as sp

from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.graph.graph_structure import is_connected
from graph_opt.core.graph.pose_graph import FloatArray, IntArray, PoseGraph
from graph_opt.core.growth.growing_inverse import GrowingInverse
from graph_opt.core.growth.growth_band import GrowthBand
from graph_opt.core.growth.growth_checks import (
    D_CERTIFIED,
    FIRST_LOG_DET_CHECK,
    PROBE_TOLERANCE,
    LogDetCheck,
    StepAccuracy,
    compare_log_dets,
    eigenpair_residual,
    norm_bound,
    probe_backward_error,
    solve_backward_error,
)
from graph_opt.core.growth.growth_order import LOOP_GAP as LOOP_GAP
from graph_opt.core.growth.growth_order import first_loop_vertex as first_loop_vertex
from graph_opt.core.growth.growth_order import growth_order as growth_order
from graph_opt.core.growth.growth_order import until_first_loop as until_first_loop
from graph_opt.core.information.fim import Frame, edge_information
from graph_opt.core.information.laplacian import accurate_edge_weights
from graph_opt.core.linalg.eigensolvers import (
    SHIFT_ABOVE_GERSHGORIN,
    extreme_eigenpair,
    shifted_inverse_top,
)
from graph_opt.core.linalg.gauged import BlockLaplacian
from graph_opt.core.linalg.gauged_operator import CERTIFIED_RESIDUAL

Values = dict[Criterion, float]
_Shared = TypeVar('_Shared')

#: Largest ``Z`` kept dense (``N = l (n - 1)`` rows of the FIM: 800 MB), and the most
#: Woodbury work (``loop-closing edges x N^2 l`` multiply-adds) worth paying over the growth;
#: beyond either, ``Z`` is kept only while its tree holds it (no cycle yet, see
#: :class:`GrowingInverse`) and criteria are computed from the sparse matrix rebuilt at each
#: evaluated step after that (the path a lost ``Z`` takes), which ``--every K`` makes
#: affordable. The choice is made once, on the FIM's sizes, for both sides
#: (:func:`dense_growth`).
MAX_DENSE_SIZE = 10_000
MAX_WOODBURY_WORK = 1e12
#: ARPACK restarts for E~ before shift-invert takes over (:meth:`GrowthState._largest`).
_ETILDE_RESTARTS = 10
#: Products with ``M`` beyond which E~'s Lanczos is costlier than shift-invert on the band
#: (a warm start converges in one or two rounds of 12; ARPACK takes hundreds).
_COSTLY_PRODUCTS = 30
#: Shift-invert for E~ first tries ``sigma`` this factor above the last step's E~ (a banded
#: Cholesky of ``sigma I - M`` that fails says it is not above, and the Gershgorin shift is
#: taken): the top then stands out in ``(sigma I - M)^-1`` even where Gershgorin's bound is
#: loose, as when the edges' information varies.
_TIGHT_SHIFT = 1.0 + 1e-3


class Weighting(enum.Enum):
    """Edge weights of ``L_gamma`` in the growth experiment.

    ``P``: ``gamma_j = ||Phi_j||_p`` for the criterion of exponent ``p`` (eq. 41, the
    approximation). ``INF``: ``gamma_j = ||Phi_j||_inf = lambda_max(Phi_j)`` for every
    criterion, which bounds ``Y`` from above, ``X(Y) <= X(L_gamma)`` for every ``p`` (eq. 40,
    Loewner order as eq. 31-32).
    """

    P = 'p'
    INF = 'inf'


@dataclass
class GrowthState:
    """One block Laplacian under growth: all five criteria at any step, self-checked.

    Holds a :class:`GrowingInverse` per criterion that needs one (the FIM shares one; each
    Laplacian weighting has its own) and running traces; E~ is Lanczos on products formed
    from the edges added so far. ``Z`` is kept dense only while it is affordable (at most
    :data:`MAX_DENSE_SIZE` rows and :data:`MAX_WOODBURY_WORK` of Woodbury work over the
    growth); otherwise D, A and E come from the sparse matrix rebuilt at each evaluated step.
    While every edge so far is within :data:`~graph_opt.core.growth.growth_band.MAX_GROWTH_BAND`
    vertices in growth order, E and E~'s shift-invert run on :attr:`bands` (``O(N)`` per
    step for a chain, where ``Z``'s products cost ``O(N^2)``).
    Every evaluation first runs the checks of :mod:`growth_checks` on each kept inverse
    (their time is kept in :attr:`check_seconds`); :attr:`accuracy` says what the last
    evaluation found.
    """

    node_count: int
    edges: IntArray
    blocks: dict[Criterion, FloatArray]
    spectrum: Spectrum
    #: Keep ``Z`` dense (``None``: decide by :func:`dense_growth` on this matrix's block).
    dense: bool | None = None
    inverses: dict[Criterion, GrowingInverse] = field(init=False)
    #: The band of E's and E~'s matrices while the graph is narrow (:mod:`growth_band`).
    bands: dict[Criterion, GrowthBand] = field(init=False)
    nodes: int = field(init=False, default=1)
    check_seconds: float = field(init=False, default=0.0)
    accuracy: StepAccuracy = field(init=False, default_factory=StepAccuracy)
    _edge_end: IntArray = field(init=False, repr=False)
    _incidence: sp.csr_matrix = field(init=False, repr=False)
    _prefix: tuple[sp.csr_matrix, sp.csc_matrix] | None = field(
        init=False, default=None, repr=False
    )
    _weights: dict[int, sp.bsr_matrix] = field(default_factory=dict, init=False, repr=False)
    _trace: dict[Criterion, float] = field(init=False, repr=False)
    _top: dict[Criterion, FloatArray] = field(default_factory=dict, init=False, repr=False)
    _top_value: dict[Criterion, float] = field(default_factory=dict, init=False, repr=False)
    _norms: dict[int, FloatArray] = field(default_factory=dict, init=False, repr=False)
    _next_log_det_check: int = field(init=False, default=FIRST_LOG_DET_CHECK, repr=False)
    #: Criteria whose E~ needed shift-invert at the last evaluation, or whose Lanczos there
    #: cost more than :data:`_COSTLY_PRODUCTS` products while the band held (:meth:`_largest`).
    _clustered: set[Criterion] = field(default_factory=set, init=False, repr=False)

    def __post_init__(self) -> None:
        self._edge_end = np.searchsorted(
            self.edges.max(axis=1), np.arange(self.node_count), 'right'
        )
        b = self.block
        dense = self.dense
        if dense is None:
            dense = dense_growth(self.node_count, self.edges.shape[0], b)
        self.inverses = self._per_blocks(
            (Criterion.D, Criterion.A, Criterion.E),
            lambda: GrowingInverse(b, self.node_count, dense),
        )
        self.bands = self._per_blocks(
            (Criterion.E, Criterion.ETILDE), lambda: GrowthBand(b, self.node_count)
        )
        self._trace = dict.fromkeys((Criterion.T, Criterion.ETILDE), 0.0)
        m = self.edges.shape[0]
        idx = np.arange(b)
        cols = np.stack([self.edges[:, 0, None] * b + idx, self.edges[:, 1, None] * b + idx], -1)
        self._incidence = sp.csr_matrix(
            (np.tile([1.0, -1.0], m * b), (np.repeat(np.arange(m * b), 2), cols.reshape(-1))),
            shape=(m * b, self.node_count * b),
        )

    @property
    def block(self) -> int:
        """Block size ``b``."""
        return int(self.blocks[Criterion.T].shape[-1])

    @property
    def edge_count(self) -> int:
        """Edges among the vertices grown so far."""
        return int(self._edge_end[self.nodes - 1])

    def _per_blocks(
        self, criteria: tuple[Criterion, ...], make: Callable[[], _Shared]
    ) -> dict[Criterion, _Shared]:
        """One ``make()`` per distinct blocks array among ``criteria``, shared by their criteria
        (``Y``'s criteria all share one; each ``L_gamma`` weighting has its own)."""
        made: dict[int, _Shared] = {}
        for c in criteria:
            if id(self.blocks[c]) not in made:
                made[id(self.blocks[c])] = make()
        return {c: made[id(self.blocks[c])] for c in criteria}

    @staticmethod
    def _distinct(shared: dict[Criterion, _Shared]) -> list[tuple[Criterion, _Shared]]:
        """Each object of ``shared`` once, with the first criterion that uses it."""
        seen: dict[int, tuple[Criterion, _Shared]] = {}
        for c, item in shared.items():
            seen.setdefault(id(item), (c, item))
        return list(seen.values())

    def grow(self) -> None:
        """Add the next vertex and its edges to earlier vertices."""
        k = self.nodes
        lo, hi = self._edge_end[k - 1], self._edge_end[k]
        pair = self.edges[lo:hi]
        neighbours = np.where(pair[:, 0] == k, pair[:, 1], pair[:, 0])
        for c, inverse in self._distinct(self.inverses):
            inverse.add_vertex(neighbours, self.blocks[c][lo:hi])
        for c, band in self._distinct(self.bands):
            band.add_edges(pair, self.blocks[c][lo:hi])
        touches_anchor = (pair == 0).any(axis=1)
        ends = np.where(touches_anchor, 1.0, 2.0)
        if self.spectrum is Spectrum.NONZERO:
            ends = np.full_like(ends, 2.0)
        self._trace[Criterion.T] += float(
            (ends * np.trace(self.blocks[Criterion.T][lo:hi], axis1=1, axis2=2)).sum()
        )
        self.nodes += 1

    def _product(
        self, criterion: Criterion, spectrum: Spectrum | None = None
    ) -> Callable[[FloatArray], FloatArray]:
        """``v -> M v`` of the current matrix (``M_r``: the anchor's block dropped)."""
        b = self.block
        anchored = (spectrum or self.spectrum) is Spectrum.ANCHORED
        first = b if anchored else 0
        stop = self.nodes * b
        incidence, transposed = self._prefix_incidence()
        weight = self._prefix_weight(criterion)

        def apply(v: FloatArray) -> FloatArray:
            full = np.zeros(stop)
            full[first:] = v
            return np.asarray(transposed @ (weight @ (incidence @ full)))[first:]

        return apply

    def _prefix_weight(self, criterion: Criterion) -> sp.bsr_matrix:
        """``W``: the current edges' blocks as one block-diagonal matrix (cached per step)."""
        blocks = self.blocks[criterion]
        m, b = self.edge_count, self.block
        cached = self._weights.get(id(blocks))
        if cached is None or cached.shape[0] != m * b:
            cached = sp.bsr_matrix(
                (blocks[:m], np.arange(m), np.arange(m + 1)), shape=(m * b, m * b)
            )
            self._weights[id(blocks)] = cached
        return cached

    def _prefix_incidence(self) -> tuple[sp.csr_matrix, sp.csc_matrix]:
        """The incidence (x) ``I_b`` of the edges and vertices grown so far, and its transpose.

        Edges are in growth order, so the current ones are the first rows, and they reach
        only the current vertices: the prefix is a view of the whole graph's arrays (made
        once per step).
        """
        if self._prefix is None or self._prefix[0].shape[1] != self.nodes * self.block:
            rows = self.edge_count * self.block
            whole = self._incidence
            entries = int(whole.indptr[rows])
            prefix = sp.csr_matrix(
                (whole.data[:entries], whole.indices[:entries], whole.indptr[: rows + 1]),
                shape=(rows, self.nodes * self.block),
            )
            self._prefix = (prefix, prefix.T)
        return self._prefix

    def _rebuilt(self, criterion: Criterion) -> BlockLaplacian:
        """The matrix so far built from scratch: the reference path, used once ``Z`` is lost
        (labelled ``Y`` or ``L_gamma``, as its notes name it)."""
        m = self.edge_count
        blocks = self.blocks[criterion][:m]
        informative = np.linalg.eigvalsh(blocks)[:, -1] > 0.0
        edges = self.edges[:m]
        connected = is_connected(self.nodes, edges[informative])
        label = 'Y' if self.block > 1 else 'L_gamma'
        return BlockLaplacian(self.nodes, edges, blocks, connected, label=label)

    def _norm_bound(self, criterion: Criterion) -> float:
        blocks = self.blocks[criterion]
        key = id(blocks)
        if key not in self._norms:
            self._norms[key] = np.abs(np.linalg.eigvalsh(blocks)).max(axis=1)
        m = self.edge_count
        return norm_bound(self.nodes, self.edges[:m], self._norms[key][:m])

    def _probe(self, criterion: Criterion, inverse: GrowingInverse) -> float:
        inverse.probe = probe_backward_error(
            inverse.apply,
            self._product(criterion, Spectrum.ANCHORED),
            inverse.size,
            self._norm_bound(criterion),
            seed=self.nodes,
        )
        inverse.unprobed = False
        return inverse.probe

    def _factor_error(self, fresh: BlockLaplacian) -> float:
        """``||F - M_r||`` estimated for the fresh factorization ``F`` (unrefined solve);
        ``inf`` when the factorization cannot vouch for ``M_r`` at all (a pivot not positive
        in a structurally definite matrix: bridges below what double precision resolves)."""
        lu = fresh.factor.lu
        if lu is None:
            return math.inf
        return solve_backward_error(
            lambda y: np.asarray(lu.solve(y)), fresh.apply_reduced, fresh.size, seed=self.nodes
        )

    def _rebuild(self, criterion: Criterion, inverse: GrowingInverse, why: str) -> None:
        """Refill ``Z`` from a fresh factorization; the sparse path if that fails its probe."""
        label = f'{criterion.value} inverse' if self.block == 1 else 'inverse'
        if not inverse.dense:
            inverse.lost = True
            self.accuracy.rebuilt.append(f'{label}: {why}; too large to keep dense, sparse path')
            return
        fresh = self._rebuilt(criterion)
        if fresh.degenerate or fresh.factor.lu is None:
            inverse.lost = True
            how = 'singular' if fresh.degenerate else 'not resolved by the factorization'
            self.accuracy.rebuilt.append(f'{label}: {why}; {how}, sparse path from here')
            return
        inverse.reset(fresh.solve(np.eye(inverse.size)), fresh.reduced_log_det())
        error = self._probe(criterion, inverse)
        if error > PROBE_TOLERANCE:
            inverse.lost = True
            self.accuracy.rebuilt.append(
                f'{label}: {why}; the rebuilt inverse fails its probe too ({error:.1e}), '
                'sparse path from here'
            )
            return
        inverse.log_det_uncertainty = self._factor_error(fresh) * inverse.trace()
        self.accuracy.rebuilt.append(f'{label}: {why}; rebuilt from a fresh factorization')

    def _check_log_det(self, criterion: Criterion, inverse: GrowingInverse) -> None:
        """The kept log-determinant against a fresh factorization's, within their trust.

        Called after ``Z`` passed its probe, so ``tr Z`` stands for ``tr(M_r^-1)`` in the trust
        bounds (:func:`~graph_opt.core.growth.growth_checks.log_det_trust`). When the two disagree
        beyond both, the accumulated log-determinant is what is wrong (``Z`` is right by its
        probe): it is replaced by the factorization's and ``Z`` is kept.
        """
        fresh = self._rebuilt(criterion)
        if fresh.degenerate:
            why = f'kept log det {inverse.log_det:.12g}, the prefix matrix is singular'
            self._rebuild(criterion, inverse, f'{why} at n={self.nodes}')
            return
        factored, trust, _ = fresh.log_det_estimate  # pivots', or summed over pieces
        outcome: LogDetCheck = compare_log_dets(
            inverse.log_det,
            factored,
            inverse.size,
            inverse.trace(),
            inverse.probe * self._norm_bound(criterion),
            min(self._factor_error(fresh), trust / inverse.trace()),
        )
        if not outcome.agree:
            label = f'{criterion.value} log det' if self.block == 1 else 'log det'
            self.accuracy.rebuilt.append(
                f'{label}: kept {inverse.log_det:.12g} against {factored:.12g} factored at '
                f'n={self.nodes}, beyond both trust bounds ({outcome.kept_trust:.1e} kept, '
                f'{outcome.factored_trust:.1e} factored); the factored one adopted, the kept '
                'inverse (its probe passed) kept'
            )
            inverse.log_det = factored
        elif outcome.factored_trust < abs(inverse.log_det - factored):
            # Within both trusts, but the kept value is the less known (updates that cancel):
            # the factored one is known to its own trust, so it is adopted with that.
            inverse.log_det = factored
            inverse.log_det_uncertainty = outcome.factored_trust
            return
        inverse.log_det_uncertainty = outcome.uncertainty

    def check(self, final: bool = False) -> None:
        """Probe the kept inverses, and at doubling vertex counts (and ``final``) the log-dets.

        An inverse is probed when a Woodbury update or a rebuild changed it since its last
        probe (and at the first evaluation and ``final``): a vertex joined by one edge
        extends ``Z`` by copies of a block row plus ``B^-1``, exact to rounding, which leaves
        the backward error of the last probe as it was. A failed probe rebuilds, a log-det
        disagreement replaces the log-det (see :mod:`growth_checks`); the outcome goes to
        :attr:`accuracy`, and D is not certified while the last log-det check left it known
        only to more than :data:`~graph_opt.core.growth.growth_checks.D_CERTIFIED` relative.
        """
        start = time.perf_counter()
        # Also checked at once when the updates' rounding (kept in the uncertainty) may have
        # carried the kept log-determinant beyond what D is certified to.
        kept = self.inverses.get(Criterion.D)
        drifted = kept is not None and kept.log_det_uncertainty > D_CERTIFIED * max(kept.size, 1)
        log_det_step = final or drifted or self.nodes >= self._next_log_det_check
        if log_det_step:
            while self._next_log_det_check <= self.nodes:
                self._next_log_det_check *= 2
        for c, inverse in self._distinct(self.inverses):
            if inverse.lost or inverse.size == 0:
                continue
            error = self._probe(c, inverse) if inverse.unprobed or final else inverse.probe
            self.accuracy.probe = max(self.accuracy.probe, error)
            if error > PROBE_TOLERANCE:
                self._rebuild(c, inverse, f'probe backward error {error:.1e} at n={self.nodes}')
            # Only D reads the log-determinant (L_gamma's A and E weights have their own).
            if inverse is not self.inverses[Criterion.D]:
                continue
            if error <= PROBE_TOLERANCE and log_det_step:
                self._check_log_det(c, inverse)
            relative = inverse.log_det_uncertainty / inverse.size
            if not inverse.lost and relative > D_CERTIFIED:
                label = 'L_gamma' if self.block == 1 else 'Y'
                self.accuracy.notes.append(
                    f'D ({label}): the log-determinant is known to {relative:.1e} per '
                    f'eigenvalue only (checked against a factorization trusted to that; '
                    f'certified below {D_CERTIFIED:.0e})'
                )
        self.check_seconds += time.perf_counter() - start

    def _largest(self, criterion: Criterion, notes: list[str]) -> float:
        """E~ by warm-started Lanczos on the product; shift-invert where that is not certified.

        A chain's top spectrum is clustered (relative gaps ~ 1 / n^2): Lanczos and ARPACK
        returned 182 for E~ of a 1000-vertex chain's FIM whose E~ is 999.998 (noted as not
        converged after 100 restarts at every step, the growth's cost there). ARPACK is
        therefore given :data:`_ETILDE_RESTARTS` restarts only, and a pair whose residual is
        above ``CERTIFIED_RESIDUAL`` is recomputed by Lanczos on ``(sigma I - M)^-1``
        (one factorization of ``sigma I - M``: banded while :attr:`bands` holds, else
        :meth:`~graph_opt.core.linalg.gauged.BlockLaplacian.largest_by_shift_invert`'s sparse one),
        and so is the next step's first (also after a certified Lanczos that cost more than
        :data:`_COSTLY_PRODUCTS` products, while the band holds); a pair neither certifies is
        noted.
        """
        size = self.block * (self.nodes - 1)
        full = size if self.spectrum is Spectrum.ANCHORED else size + self.block
        product = self._product(criterion)
        start = GrowingInverse._extend(self._top.get(criterion), full)
        band = self.bands[criterion]

        def shift_invert(vector: FloatArray) -> tuple[tuple[float, FloatArray] | None, float]:
            if band.exceeded:
                found = self._rebuilt(criterion).largest_by_shift_invert(self.spectrum, vector)
            else:
                sigma = SHIFT_ABOVE_GERSHGORIN * band.gershgorin_bound(self.nodes, self.spectrum)
                solve = None
                last = self._top_value.get(criterion)
                if last is not None and 0.0 < _TIGHT_SHIFT * last < sigma:
                    solve = band.solver(self.nodes, self.spectrum, _TIGHT_SHIFT * last)
                    sigma = _TIGHT_SHIFT * last if solve is not None else sigma
                if solve is None:
                    solve = band.solver(self.nodes, self.spectrum, sigma)
                found = None if solve is None else shifted_inverse_top(solve, sigma, full, vector)
            return found, (math.inf if found is None else eigenpair_residual(product, *found))

        if criterion in self._clustered:
            # The last step needed shift-invert: its top is still clustered, go there first.
            found, shifted = shift_invert(start)
            if found is not None and shifted <= CERTIFIED_RESIDUAL:
                self._top[criterion] = found[1]
                self._top_value[criterion] = found[0]
                return found[0]
            self._clustered.discard(criterion)
        tried: list[str] = []
        products = 0

        def counted(v: FloatArray) -> FloatArray:
            nonlocal products
            products += 1
            return product(v)

        value, vector = extreme_eigenpair(counted, full, start, tried, _ETILDE_RESTARTS)
        residual = eigenpair_residual(product, value, vector)
        if residual <= CERTIFIED_RESIDUAL and products > _COSTLY_PRODUCTS and not band.exceeded:
            # Certified, but slowly (a top spectrum that is clustered without failing Lanczos,
            # as when the edges' information varies): the next step goes to the band first.
            self._clustered.add(criterion)
        if residual > CERTIFIED_RESIDUAL:
            found, shifted = shift_invert(vector)
            if found is not None and shifted <= CERTIFIED_RESIDUAL:
                (value, vector), tried = found, []
                self._clustered.add(criterion)
            else:
                tried.append(
                    f'Etilde: eigenpair residual {min(residual, shifted):.1e} of the eigenvalue '
                    f'(certified below {CERTIFIED_RESIDUAL:.0e})'
                )
        notes.extend(tried)
        self._top[criterion] = vector
        self._top_value[criterion] = value
        return value

    def _smallest(self, inverse: GrowingInverse, notes: list[str]) -> float:
        """E: by banded solves while the graph is narrow, else from the kept inverse ``Z``.

        While the band holds (:class:`~graph_opt.core.growth.growth_band.GrowthBand`), Lanczos runs
        on the banded factorization's solves (``O(N w^2)`` each instead of ``O(N^2)`` with
        ``Z``), when it converged (residual of ``mu`` below ``1e-9`` relative) and the
        factorization ``F = M_r + E`` is accurate enough: ``||E|| <= CERTIFIED_RESIDUAL E`` by
        one solve's backward error
        (:func:`~graph_opt.core.growth.growth_checks.solve_backward_error`; a random right-hand
        side's solve is dominated by the smallest eigenvectors). Both ``1 / mu`` and the Rayleigh
        quotient ``v^T M v`` (square-root product) are then within ``||E||`` of E; the latter is
        returned, its error second order (INTEL's first 78 vertices: ``1 / mu`` 1.6e-8 off the
        refined sparse reference). Otherwise the kept inverse's power iteration decides (the
        rebuilt sparse matrix if ``Z`` may not be dense).
        """
        solve = self.bands[Criterion.E].solver(self.nodes, Spectrum.ANCHORED)
        if solve is not None:
            tried: list[str] = []
            value, vector = inverse.smallest_eigenpair(self.spectrum, tried, solve)
            reduced = self._product(Criterion.E, Spectrum.ANCHORED)
            error = solve_backward_error(solve, reduced, inverse.size, seed=self.nodes)
            if not tried and error <= CERTIFIED_RESIDUAL * value:
                v = vector / np.linalg.norm(vector)
                return float(v @ self._product(Criterion.E)(v))
        if inverse.materialize():
            return inverse.smallest_eigenpair(self.spectrum, notes)[0]
        matrix = self._rebuilt(Criterion.E)
        value = matrix.criterion(Criterion.E, self.spectrum)
        notes.extend(matrix.notes())
        return value

    def criteria(self, which: tuple[Criterion, ...] = ALL_CRITERIA, final: bool = False) -> Values:
        """The criteria of the graph grown so far, after :meth:`check` (``final``: last step)."""
        self.accuracy = StepAccuracy()
        self.check(final)
        b = self.block
        size = b * (self.nodes - 1)
        out: Values = {}
        rebuilt: dict[int, BlockLaplacian] = {}
        notes = self.accuracy.notes
        for c in which:
            inverse = self.inverses.get(c)
            if size == 0:
                out[c] = math.nan
            elif inverse is not None and inverse.lost:
                if id(inverse) not in rebuilt:
                    rebuilt[id(inverse)] = self._rebuilt(c)
                out[c] = rebuilt[id(inverse)].criterion(c, self.spectrum)
            elif c is Criterion.E and inverse is not None:
                out[c] = self._smallest(inverse, notes)
            elif inverse is not None:
                out[c] = inverse.criterion(c, self.spectrum, notes)
            elif c is Criterion.T:
                out[c] = self._trace[Criterion.T] / size
            else:
                out[c] = self._largest(c, notes)
        for matrix in rebuilt.values():
            notes.extend(matrix.notes())
        self.accuracy.notes[:] = list(dict.fromkeys(notes))
        return out


def dense_growth(node_count: int, edge_count: int, block: int) -> bool:
    """Whether a growth keeps dense inverses (:data:`MAX_DENSE_SIZE`, :data:`MAX_WOODBURY_WORK`).

    ``N = block (n - 1)``; every edge beyond a spanning tree is a Woodbury update of about
    ``N^2 block`` multiply-adds.
    """
    size = block * max(node_count - 1, 0)
    extra_edges = max(edge_count - (node_count - 1), 0)
    return size <= MAX_DENSE_SIZE and extra_edges * float(size) ** 2 * block <= MAX_WOODBURY_WORK


def fim_growth(
    graph: PoseGraph, frame: Frame, spectrum: Spectrum, dense: bool | None = None
) -> GrowthState:
    """Growth of the FIM ``Y``: one inverse shared by D, A and E."""
    phi = edge_information(graph, frame)
    return GrowthState(
        graph.node_count, graph.edges, dict.fromkeys(ALL_CRITERIA, phi), spectrum, dense
    )


def laplacian_growth(
    graph: PoseGraph,
    frame: Frame,
    spectrum: Spectrum,
    weighting: Weighting = Weighting.P,
    dense: bool | None = None,
) -> GrowthState:
    """Growth of ``L_gamma``: ``gamma_j = ||Phi_j||_p`` per criterion, or ``||Phi_j||_inf``.

    With :attr:`Weighting.INF` every criterion shares one Laplacian (and one inverse).
    """
    if weighting is Weighting.INF:
        upper = accurate_edge_weights(graph, Criterion.ETILDE, frame)[0].reshape(-1, 1, 1)
        weights = dict.fromkeys(ALL_CRITERIA, upper)
    else:
        weights = {c: accurate_edge_weights(graph, c, frame)[0][:, None, None] for c in Criterion}
    return GrowthState(graph.node_count, graph.edges, weights, spectrum, dense)
