"""Whole-graph analysis: criteria of the FIM, of its weighted Laplacians, and their bounds."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.graph.graph_structure import component_count, is_connected
from graph_opt.core.graph.pose_graph import FloatArray, PoseGraph
from graph_opt.core.information.fim import Frame, fim_matrix
from graph_opt.core.information.laplacian import accurate_edge_weights, laplacian_matrix
from graph_opt.core.linalg.block_factor import Factor
from graph_opt.core.linalg.checked_log_det import positive_definite_blocks
from graph_opt.core.linalg.gauged import BlockLaplacian, Method
from graph_opt.core.linalg.gauged_operator import (
    CERTIFIED_RESIDUAL,
    joined_names,
    unresolved_blocks_note,
)
from graph_opt.core.linalg.resistance_bounds import tree_trace_bound

Values = dict[Criterion, float]


def fim_criteria(
    graph: PoseGraph,
    frame: Frame = Frame.LOCAL,
    spectrum: Spectrum = Spectrum.ANCHORED,
    method: Method = Method.SPARSE,
    which: Iterable[Criterion] = ALL_CRITERIA,
) -> Values:
    """Criteria of the FIM ``Y`` exactly, by ``method`` (see :class:`Method`)."""
    y = fim_matrix(graph, frame)
    if method is Method.SPARSE:
        return y.criteria(which, spectrum)
    return y.dense_criteria(which, spectrum, method)


def laplacian_criteria(
    graph: PoseGraph,
    frame: Frame = Frame.LOCAL,
    spectrum: Spectrum = Spectrum.ANCHORED,
    which: Iterable[Criterion] = ALL_CRITERIA,
    notes: list[str] | None = None,
    graph_notes: list[str] | None = None,
    zero_marks: list[str] | None = None,
) -> Values:
    """Each criterion of ``L_gamma`` weighted with ``gamma_j = ||Phi_j||_p`` (paper eq. 41-45).

    What keeps a value from being certified is appended to ``notes``
    (:meth:`~graph_opt.core.linalg.gauged_operator.GaugedOperator.notes`), as are the edge
    blocks whose weight double precision does not resolve to 1e-6
    (:func:`~graph_opt.core.information.laplacian.accurate_edge_weights`). A connected graph
    that a criterion's weights leave in pieces (edges of zero weight), whose D, A or E is then
    0, is noted in ``graph_notes`` (:func:`disconnected_note`) and ``zero_marks``
    (:func:`disconnected_mark`).
    """
    values = {}
    connected = graph_notes is not None and is_connected(graph.node_count, graph.edges)
    apart: dict[int, list[Criterion]] = {}  # criteria by the components their weights leave
    for c in which:
        weights, errors = accurate_edge_weights(graph, c, frame)
        operator = laplacian_matrix(graph, weights)
        values[c] = operator.criterion(c, spectrum)
        if notes is not None:
            notes.extend(operator.notes())
            note = weight_note(f'{c.value} of L_gamma', weights, errors)
            if note:
                notes.append(note)
        if graph_notes is not None and connected and c in ZERO_WHEN_DISCONNECTED:
            components = component_count(graph.node_count, graph.edges, weights)
            if components > 1:
                apart.setdefault(components, []).append(c)
    for components, zeroed in apart.items():
        assert graph_notes is not None
        graph_notes.append(disconnected_note(components, zeroed, ['L_gamma'], zeroed))
        if zero_marks is not None:
            zero_marks.append(disconnected_mark(zeroed, ['L_gamma'], zeroed))
    return values


#: Criteria that are 0 on a graph its edges (or a criterion's weights) leave in pieces:
#: ``M_r`` is singular, and ``M`` has more zero eigenvalues than its gauge's ``b``.
ZERO_WHEN_DISCONNECTED = (Criterion.D, Criterion.A, Criterion.E)


def disconnected_note(
    components: int,
    criteria: Sequence[Criterion],
    matrices: Sequence[str],
    weights: Sequence[Criterion] = (),
) -> str:
    """How a graph in pieces is worded wherever its criteria are shown (``criteria``,
    ``score``, the node): its edges (of positive ``weights``, if given) leave ``components``
    components, so ``criteria`` of ``matrices`` are 0, exactly (anchored and nonzero spectra).

    Examples
    --------
    >>> for part in disconnected_note(2, ZERO_WHEN_DISCONNECTED, ['Y', 'L_gamma']).split(', so '):
    ...     print(part)
    the graph is not connected: its edges leave 2 components
    D, A and E of Y and L_gamma are 0 (singular beyond the gauge)
    >>> print(disconnected_note(3, [Criterion.D], ['L_gamma'], [Criterion.D]).split(', so ')[1])
    D of L_gamma is 0 (singular beyond the gauge)
    """
    names = joined_names([c.value for c in criteria])
    by = joined_names([c.value for c in weights]) if weights else ''
    edges = f'its edges of positive {by} weight' if by else 'its edges'
    verb = 'is' if len(criteria) == 1 and len(matrices) == 1 else 'are'
    return (
        f'the graph is not connected: {edges} leave {components} components, so {names} of '
        f'{joined_names(list(matrices))} {verb} 0 (singular beyond the gauge)'
    )


def disconnected_mark(
    criteria: Sequence[Criterion], matrices: Sequence[str], weights: Sequence[Criterion] = ()
) -> str:
    """The zeros of :func:`disconnected_note` named, for an accuracy line.

    Examples
    --------
    >>> disconnected_mark(ZERO_WHEN_DISCONNECTED, ['Y', 'L_gamma'])
    'D, A and E of Y and L_gamma: 0: the graph is disconnected'
    >>> disconnected_mark([Criterion.E], ['L_gamma'], [Criterion.E])
    'E of L_gamma: 0: the graph is disconnected under its E weights'
    """
    names = f'{joined_names([c.value for c in criteria])} of {joined_names(list(matrices))}'
    by = joined_names([c.value for c in weights]) if weights else ''
    under = f' under its {by} weights' if by else ''
    return f'{names}: 0: the graph is disconnected{under}'


def weight_note(name: str, weights: FloatArray, errors: FloatArray) -> str:
    """A note naming the edge blocks of positive weight whose weight error bound passes 1e-6
    ('' if none; a weight of 0, a singular block, leaves its edge out, as the notes on
    connectivity say)."""
    return unresolved_blocks_note(name, errors, weights > 0.0, 'weight')


def laplacian_bounds(
    graph: PoseGraph,
    frame: Frame = Frame.LOCAL,
    spectrum: Spectrum = Spectrum.ANCHORED,
    which: Iterable[Criterion] = ALL_CRITERIA,
) -> dict[Criterion, tuple[float, float]]:
    """Certified bounds ``X(L_min) <= X(Y) <= X(L_max)`` needing no FIM work.

    Notes
    -----
    ``lambda_min(Phi_j) I <= Phi_j <= lambda_max(Phi_j) I`` (paper eq. 31) and the Kronecker
    sum (eq. 29) give ``L_min (x) I <= Y <= L_max (x) I`` in the Loewner order (eq. 32, and
    its mirror); every Kiefer mean is monotone in that order and ``L (x) I_l`` has the criteria
    of ``L``, so the bounds hold for every criterion and both spectra.

    The two bounds that an eigensolver could get on the wrong side, the upper bound of E~
    (``lambda_max(L_max)``) and the lower bound of E (``lambda_min(L_min)``), are proved by
    inertia: ``sigma I - L_max`` (resp. ``L_min,r - sigma I``) factored with positive pivots
    (Sylvester's law of inertia) shows ``lambda_max(L_max) < sigma`` (resp.
    ``lambda_min(L_min,r) > sigma``), with ``sigma`` the computed value moved to the safe
    side by 1e-12, else 1e-9, else 1e-6 of itself. When the proof fails the upper bound of E~
    falls back to the Gershgorin bound of ``L_max`` and the lower bound of E to the tree bound
    ``1 / tr(L_min,T,r^-1)`` of a shortest-path tree (both always hold; 0 for a disconnected
    graph); the other side of each comes from a Rayleigh quotient and holds by construction.
    For the nonzero spectrum the lower bound of E is ``lambda_min(L_min,r)``, which is at most
    the smallest nonzero eigenvalue of ``L_min`` by Cauchy interlacing.
    """
    low_weights, low_errors = accurate_edge_weights(graph, Criterion.E, frame)
    high_weights, high_errors = accurate_edge_weights(graph, Criterion.ETILDE, frame)
    low = laplacian_matrix(graph, low_weights * np.maximum(1.0 - low_errors, 0.0))
    high = laplacian_matrix(graph, high_weights * (1.0 + high_errors))
    bounds = {c: _safe_bounds(low, high, c, spectrum) for c in which}
    if Criterion.ETILDE in bounds:
        lo, hi = bounds[Criterion.ETILDE]
        bounds[Criterion.ETILDE] = (lo, _proved_largest_bound(high, spectrum, hi))
    if Criterion.E in bounds:
        lo, hi = bounds[Criterion.E]
        if spectrum is Spectrum.NONZERO and not low.degenerate:
            lo = low.criterion(Criterion.E, Spectrum.ANCHORED)
        bounds[Criterion.E] = (_proved_smallest_bound(low, lo), hi)
    return bounds


def _safe_bounds(
    low: BlockLaplacian, high: BlockLaplacian, c: Criterion, spectrum: Spectrum
) -> tuple[float, float]:
    """``(X(L_min), X(L_max))`` moved outward by what they are not certified to.

    A value the sparse path could not find (NaN) gives the bound that always holds: 0 below,
    T of ``L_max`` above (every p-mean is at most the arithmetic mean, and T is exact); D's
    bounds move by their log-determinant's error bound (``exp(-/+ u / N)``); an A or E whose
    matrix has notes gives 0 below and T of ``L_max`` above.
    """
    lo, hi = low.criterion(c, spectrum), high.criterion(c, spectrum)
    if c is Criterion.D:
        if not low.degenerate:
            lo *= math.exp(-low.log_det_estimate[1] / max(low.size, 1))
        if not high.degenerate:
            hi *= math.exp(high.log_det_estimate[1] / max(high.size, 1))
    elif c in (Criterion.A, Criterion.E):
        if low.notes():
            lo = 0.0
        if high.notes():
            hi = math.nan
    if not math.isfinite(lo):
        lo = 0.0
    if not math.isfinite(hi) or hi < 0.0:
        hi = high.criterion(Criterion.T, spectrum)
    return lo, hi


#: Relative margins by which a computed extreme eigenvalue is moved, in turn, before its
#: inertia proof (the first that proves it is kept).
_PROOF_MARGINS = (1e-12, 1e-9, 1e-6)


def _proved_largest_bound(matrix: BlockLaplacian, spectrum: Spectrum, value: float) -> float:
    """``value (1 + margin)`` if ``lambda_max`` is proved below it, else the Gershgorin bound."""
    assembled = matrix.reduced if spectrum is Spectrum.ANCHORED else matrix.matrix
    size = assembled.shape[0]
    if size == 0 or not math.isfinite(value):
        return value
    for margin in _PROOF_MARGINS:
        sigma = value * (1.0 + margin)
        if not Factor(sp.csc_matrix(sigma * sp.identity(size) - assembled)).singular:
            return sigma
    return matrix.gershgorin_bound(spectrum)


def _proved_smallest_bound(matrix: BlockLaplacian, value: float) -> float:
    """``value (1 - margin)`` if ``lambda_min(M_r)`` is proved above it, else the tree bound.

    The tree bound ``1 / tr(M_T,r^-1) <= 1 / tr(M_r^-1) <= lambda_min(M_r)``
    (:func:`~graph_opt.core.linalg.resistance_bounds.tree_trace_bound`) holds for every
    connected graph and needs no eigenvalue: it is the bound when the proof fails (a
    factorization that cannot resolve weak bridges), and kept when it is the larger.
    """
    size = matrix.reduced.shape[0]
    if size == 0:
        return value
    if not matrix.connected:
        return 0.0
    trace = tree_trace_bound(matrix.node_count, matrix.edges, matrix.blocks)
    floor = (1.0 - 4.0 * float(np.finfo(float).eps)) / trace if math.isfinite(trace) else 0.0
    if matrix.degenerate or not math.isfinite(value) or value <= 0.0:
        return floor
    for margin in _PROOF_MARGINS:
        sigma = value * (1.0 - margin)
        if not Factor(sp.csc_matrix(matrix.reduced - sigma * sp.identity(size))).singular:
            return max(sigma, floor)
    return floor


@dataclass
class GraphReport:
    """What the ``criteria`` command prints for one graph."""

    graph: PoseGraph
    frame: Frame
    spectrum: Spectrum
    fim: Values
    laplacian: Values
    bounds: dict[Criterion, tuple[float, float]]
    seconds: dict[str, float] = field(default_factory=dict)
    #: Why the FIM's criteria could not be certified accurate (empty: all checks passed).
    accuracy_notes: list[str] = field(default_factory=list)
    #: What a reader of the values must know of the graph: it is not connected, so D, A and
    #: E are 0 (:func:`disconnected_note`), and those zeros named (:func:`disconnected_mark`).
    graph_notes: list[str] = field(default_factory=list)
    zero_marks: list[str] = field(default_factory=list)

    def as_json(self) -> dict[str, object]:
        """The command's JSON contract (keys ``nodes, edges, dim, anchor, frame, ...``)."""
        return {
            'nodes': self.graph.node_count,
            'edges': self.graph.edge_count,
            'dim': self.graph.dof,
            'anchor': self.graph.anchor_id,
            'frame': self.frame.value,
            'spectrum': self.spectrum.value,
            'fim': {c.value: v for c, v in self.fim.items()},
            'laplacian': {c.value: v for c, v in self.laplacian.items()},
            'bounds': {c.value: [lo, hi] for c, (lo, hi) in self.bounds.items()},
            'seconds': self.seconds,
            'accuracy': {'certified': not self.accuracy_notes, 'notes': self.accuracy_notes},
            'notes': self.graph_notes,
            'zero': self.zero_marks,
        }


def analyse_graph(
    graph: PoseGraph,
    frame: Frame = Frame.LOCAL,
    spectrum: Spectrum = Spectrum.ANCHORED,
    method: Method = Method.SPARSE,
    which: Iterable[Criterion] = ALL_CRITERIA,
) -> GraphReport:
    """The criteria ``which`` (default all five) of ``Y`` and ``L_gamma`` and their bounds, timed.

    Notes
    -----
    The sparse path certifies what it can check a posteriori: every refined solve converged
    (A, E), and the eigenpairs of E and E~ have a residual below
    :data:`~graph_opt.core.linalg.gauged_operator.CERTIFIED_RESIDUAL` of the eigenvalue, against
    the square-root product. Its cost is bounded (at most four refinement steps per solve, at most
    ``_ARPACK_MAX_RESTARTS`` eigensolver restarts); whatever fails a check is named in
    :attr:`GraphReport.accuracy_notes` instead of being retried without bound. A comes from
    selected inversion when one refinement step of a probe solve changes it by less than 1e-7,
    otherwise from refined solves of every column while their work ``N nnz(L)`` is at most
    :data:`~graph_opt.core.linalg.gauged.EXACT_TRACE_WORK`, and beyond that from selected inversion
    with a note (``BlockLaplacian.reduced_trace_of_inverse``). On the synthetic stiff graph with
    1e4 m lever arms (:func:`~graph_opt.core.information.synthetic.stiff_lever_graph`, condition
    2.5e17) it agrees with the dense reference to 1.5e-8. D comes from the factorization's pivots
    and T is exact; D is certified when the factorization's backward error times
    ``tr(M_r^-1)`` bounds its log-determinant's error below 1e-6 per eigenvalue, else summed
    over the pieces left by the graph's bridges, else from the dense square root
    (:func:`~graph_opt.core.linalg.checked_log_det.log_det_estimate`). Before anything is
    reported certified the p-mean order ``E <= A <= D <= T <= E~`` of ``Y`` and the bounds
    around each value are checked (:func:`order_notes`, :func:`bound_notes`).
    """
    which = tuple(c for c in ALL_CRITERIA if c in set(which))
    start = time.perf_counter()
    y = fim_matrix(graph, frame)
    if method is Method.SPARSE:
        fim = y.criteria(which, spectrum)
    else:
        fim = y.dense_criteria(which, spectrum, method)
    notes = list(y.notes())
    middle = time.perf_counter()
    graph_notes: list[str] = []
    zero_marks: list[str] = []
    components = component_count(graph.node_count, graph.edges)
    zeros = [c for c in ZERO_WHEN_DISCONNECTED if c in which]
    if components > 1 and zeros:
        both = ['Y', 'L_gamma']
        graph_notes.append(disconnected_note(components, zeros, both))
        zero_marks.append(disconnected_mark(zeros, both))
    elif fim.get(Criterion.D) == 0.0 and graph.node_count > 1 and not y.definite:
        definite = positive_definite_blocks(y.blocks).astype(float)
        pieces = component_count(graph.node_count, graph.edges, definite)
        graph_notes.append(
            f'Y is singular beyond its gauge although the graph is connected: its edges with '
            f'positive-definite information leave {pieces} components and the others leave a '
            'direction unobserved (to working precision), so D, A and E of Y are 0'
        )
        zero_marks.append('D, A and E of Y: 0: Y is singular (edge blocks not definite)')
    lap = laplacian_criteria(
        graph, frame, spectrum, which, notes=notes, graph_notes=graph_notes, zero_marks=zero_marks
    )
    end = time.perf_counter()
    bounds = laplacian_bounds(graph, frame, spectrum, which)
    notes.extend(order_notes('Y', fim))
    notes.extend(order_notes('L_gamma', lap))
    if not any(note.startswith(('A of Y', 'E of Y', 'D of Y', 'A and E of Y')) for note in notes):
        notes.extend(bound_notes(fim, bounds))
    notes = list(dict.fromkeys(notes))
    return GraphReport(
        graph,
        frame,
        spectrum,
        fim,
        lap,
        bounds,
        {'fim': middle - start, 'laplacian': end - middle},
        notes,
        graph_notes,
        zero_marks,
    )


def order_notes(name: str, values: Values) -> list[str]:
    """Notes for any break of the p-mean order ``E <= A <= D <= T <= E~`` (Kiefer means are
    monotone in ``p``), beyond 1e-6 relative.

    It holds for ``Y`` and for ``L_gamma`` with each criterion's own weights: the weights
    ``||Phi_j||_p`` grow with ``p`` too, so each Laplacian dominates the previous one.
    """
    found = []
    chain = [Criterion.E, Criterion.A, Criterion.D, Criterion.T, Criterion.ETILDE]
    present = [c for c in chain if c in values and math.isfinite(values[c])]
    for below, above in zip(present, present[1:], strict=False):
        if values[below] > values[above] * (1.0 + CERTIFIED_RESIDUAL):
            found.append(
                f'{below.value} and {above.value} of {name}: {below.value} = '
                f'{values[below]:.6g} above {above.value} = {values[above]:.6g}, against the '
                'p-mean order E <= A <= D <= T <= Etilde (neither certified)'
            )
    return found


def bound_notes(values: Values, bounds: dict[Criterion, tuple[float, float]]) -> list[str]:
    """Notes for a value of ``Y`` outside its bounds beyond 1e-6 relative."""
    found = []
    for c, (lo, hi) in bounds.items():
        value = values.get(c, math.nan)
        if not math.isfinite(value):
            continue
        slack = CERTIFIED_RESIDUAL * abs(value)
        if lo > value + slack or (math.isfinite(hi) and hi < value - slack):
            found.append(
                f'{c.value} of Y: {value:.6g} outside its bounds [{lo:.6g}, {hi:.6g}] '
                '(value or bound not certified)'
            )
    return found
