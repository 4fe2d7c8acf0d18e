"""Whole-graph analysis: criteria of the FIM, of its weighted Laplacians, and their bounds."""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field

from graph_opt.core.criteria import ALL_CRITERIA, Criterion, Spectrum, kiefer_matrix_norms
from graph_opt.core.fim import Frame, edge_information, fim_matrix
from graph_opt.core.gauged import Method
from graph_opt.core.laplacian import laplacian_matrix
from graph_opt.core.pose_graph import PoseGraph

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
) -> Values:
    """Each criterion of ``L_gamma`` weighted with ``gamma_j = ||Phi_j||_p`` (paper eq. 41-45)."""
    phi = edge_information(graph, frame)
    return {
        c: laplacian_matrix(graph, kiefer_matrix_norms(phi, c)).criterion(c, spectrum)
        for c in which
    }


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
    """
    phi = edge_information(graph, frame)
    low = laplacian_matrix(graph, kiefer_matrix_norms(phi, Criterion.E))
    high = laplacian_matrix(graph, kiefer_matrix_norms(phi, Criterion.ETILDE))
    return {c: (low.criterion(c, spectrum), high.criterion(c, spectrum)) for c in which}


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
    :data:`~graph_opt.core.gauged.CERTIFIED_RESIDUAL` of the eigenvalue, against the
    square-root product. Its cost is bounded (at most four refinement steps per solve, at
    most ``_ARPACK_MAX_RESTARTS`` eigensolver restarts); whatever fails a check is named in
    :attr:`GraphReport.accuracy_notes` instead of being retried without bound. A comes from
    selected inversion when one refinement step of a probe solve changes it by less than
    1e-7, otherwise from refined solves of every column while their work ``N nnz(L)`` is at
    most :data:`~graph_opt.core.gauged.EXACT_TRACE_WORK`, and beyond that from selected
    inversion with a note (``BlockLaplacian.reduced_trace_of_inverse``). On the synthetic
    stiff graph with 1e4 m lever arms
    (:func:`~graph_opt.core.synthetic.stiff_lever_graph`, condition 2.5e17) it agrees with
    the dense reference to 1.5e-8. D comes from the factorization's pivots and T is exact.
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
