"""Whole-graph analysis: criteria of the FIM, of its weighted Laplacians, and their bounds."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field

import scipy.sparse as sp

from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum, kiefer_matrix_norms
from graph_opt.core.graph.pose_graph import PoseGraph
from graph_opt.core.information.fim import Frame, edge_information, fim_matrix
from graph_opt.core.information.laplacian import laplacian_matrix
from graph_opt.core.linalg.block_factor import Factor
from graph_opt.core.linalg.gauged import BlockLaplacian, Method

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
) -> Values:
    """Each criterion of ``L_gamma`` weighted with ``gamma_j = ||Phi_j||_p`` (paper eq. 41-45).

    What keeps a value from being certified is appended to ``notes``
    (:meth:`~graph_opt.core.linalg.gauged_operator.GaugedOperator.notes`).
    """
    phi = edge_information(graph, frame)
    values = {}
    for c in which:
        operator = laplacian_matrix(graph, kiefer_matrix_norms(phi, c))
        values[c] = operator.criterion(c, spectrum)
        if notes is not None:
            notes.extend(operator.notes())
    return values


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
    falls back to the Gershgorin bound of ``L_max`` and the lower bound of E to 0 (both always
    hold); the other side of each comes from a Rayleigh quotient and holds by construction.
    For the nonzero spectrum the lower bound of E is ``lambda_min(L_min,r)``, which is at most
    the smallest nonzero eigenvalue of ``L_min`` by Cauchy interlacing.
    """
    phi = edge_information(graph, frame)
    low = laplacian_matrix(graph, kiefer_matrix_norms(phi, Criterion.E))
    high = laplacian_matrix(graph, kiefer_matrix_norms(phi, Criterion.ETILDE))
    bounds = {c: (low.criterion(c, spectrum), high.criterion(c, spectrum)) for c in which}
    if Criterion.ETILDE in bounds:
        lo, hi = bounds[Criterion.ETILDE]
        bounds[Criterion.ETILDE] = (lo, _proved_largest_bound(high, spectrum, hi))
    if Criterion.E in bounds:
        lo, hi = bounds[Criterion.E]
        if spectrum is Spectrum.NONZERO and not low.degenerate:
            lo = low.criterion(Criterion.E, Spectrum.ANCHORED)
        bounds[Criterion.E] = (_proved_smallest_bound(low, lo), hi)
    return bounds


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
    """``value (1 - margin)`` if ``lambda_min(M_r)`` is proved above it, else 0."""
    size = matrix.reduced.shape[0]
    if size == 0 or matrix.degenerate or not math.isfinite(value) or value <= 0.0:
        return 0.0 if size else value
    for margin in _PROOF_MARGINS:
        sigma = value * (1.0 - margin)
        if not Factor(sp.csc_matrix(matrix.reduced - sigma * sp.identity(size))).singular:
            return sigma
    return 0.0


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
        }


def analyse_graph(
    graph: PoseGraph,
    frame: Frame = Frame.LOCAL,
    spectrum: Spectrum = Spectrum.ANCHORED,
    method: Method = Method.SPARSE,
) -> GraphReport:
    """All criteria of ``Y`` and ``L_gamma`` and the bounds, timed.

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
    and T is exact.
    """
    start = time.perf_counter()
    y = fim_matrix(graph, frame)
    if method is Method.SPARSE:
        fim = y.criteria(ALL_CRITERIA, spectrum)
    else:
        fim = y.dense_criteria(ALL_CRITERIA, spectrum, method)
    notes = list(dict.fromkeys(y.notes()))
    middle = time.perf_counter()
    lap = laplacian_criteria(graph, frame, spectrum)
    end = time.perf_counter()
    bounds = laplacian_bounds(graph, frame, spectrum)
    return GraphReport(
        graph,
        frame,
        spectrum,
        fim,
        lap,
        bounds,
        {'fim': middle - start, 'laplacian': end - middle},
        notes,
    )
