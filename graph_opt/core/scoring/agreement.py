"""Do the cheap criteria decide the same? Rankings of candidates by ``Y`` and by ``L_gamma``.

At several steps of a dataset's growth, a batch of candidate paths of equal length is drawn
from the robot's current pose: exploratory (straight away from the robot), revisiting (toward
an old vertex) and mixed (away, then back). Each candidate's expected graph
(:func:`~graph_opt.core.scoring.candidate_geometry.expected_graph`) is scored by every criterion on
the full FIM ``Y`` (exact, sparse) and on the weighted Laplacians ``L_gamma`` (paper eq. 41); the
rankings are compared by top-1 agreement and Kendall's tau. Both sides are incremental: the current
graph's matrices are factored once per batch and each candidate enters by exact low-rank updates
(:mod:`graph_opt.core.scoring.incremental`), equal to scoring the rebuilt expected graphs.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.criteria.analysis import fim_criteria
from graph_opt.core.graph.pose_graph import FloatArray, Group, PoseGraph
from graph_opt.core.information.fim import Frame, fim_matrix, information_in_frame
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel, GraphExtension, extend_graph
from graph_opt.core.scoring.candidates import CandidateScorer, Utility
from graph_opt.core.scoring.incremental import BorderedLaplacian

#: Relative tolerance within which two candidates' values count as a tie.
_TIE = 1e-9
#: Most entries of the current ``Y_r^-1`` columns a batch keeps (256 MB of float64).
COLUMN_BUDGET = 1 << 25
#: Most batches and candidates per batch :func:`ranking_agreement` takes (its time grows with
#: their product, one expected graph on ``Y`` and on ``L_gamma`` each).
MAX_BATCHES = 50
MAX_CANDIDATES = 100


class PathKind(enum.Enum):
    """The kinds of candidate path in a batch."""

    EXPLORATORY = 'exploratory'
    REVISITING = 'revisiting'
    MIXED = 'mixed'


@dataclass(frozen=True)
class CandidateBatch:
    """Candidate polylines (``(k, 2)`` points) from the robot's position, with their kinds."""

    paths: list[FloatArray]
    kinds: list[PathKind]


def _polyline(start: FloatArray, directions: list[FloatArray], length: float) -> FloatArray:
    """Points from ``start`` along unit ``directions``, ``length / len(directions)`` each."""
    step = length / len(directions)
    points = [start]
    for d in directions:
        points.append(points[-1] + step * d)
    return np.array(points)


def _unit(v: FloatArray) -> FloatArray:
    norm = float(np.linalg.norm(v))
    return v / norm if norm > 0 else np.array([1.0, 0.0])


def candidate_batch(
    graph: PoseGraph, count: int, length: float, rng: np.random.Generator
) -> CandidateBatch:
    """``count`` candidate paths of equal ``length`` from the latest vertex (a third of each kind).

    Exploratory paths head in random directions; revisiting paths head for a random old
    vertex at least ``length`` away (and stop after ``length``); mixed paths go half the
    length in a random direction and then turn toward an old vertex.
    """
    assert graph.poses is not None
    xy = graph.poses[:, :2]
    start = xy[-1]
    far = np.flatnonzero(np.linalg.norm(xy[:-1] - start, axis=1) >= 0.5 * length)
    targets = far if far.size else np.arange(max(graph.node_count - 1, 1))
    paths: list[FloatArray] = []
    kinds: list[PathKind] = []
    for i in range(count):
        kind = list(PathKind)[i % 3]
        angle = rng.uniform(-math.pi, math.pi)
        away = np.array([math.cos(angle), math.sin(angle)])
        if kind is PathKind.EXPLORATORY:
            path = _polyline(start, [away] * 4, length)
        elif kind is PathKind.REVISITING:
            target = xy[int(rng.choice(targets))]
            path = _polyline(start, [_unit(target - start)] * 4, length)
        else:
            middle = start + 0.5 * length * away
            target = xy[int(rng.choice(targets))]
            path = _polyline(
                start, [away, away, _unit(target - middle), _unit(target - middle)], length
            )
        paths.append(path)
        kinds.append(kind)
    return CandidateBatch(paths, kinds)


def typical_spacing(graph: PoseGraph) -> float:
    """The median distance between consecutive vertices (1 when there is none) [m]."""
    assert graph.poses is not None
    width = 2 if graph.group is Group.SE2 else 3
    steps = np.linalg.norm(np.diff(graph.poses[:, :width], axis=0), axis=1)
    return float(np.median(steps[steps > 0])) if np.any(steps > 0) else 1.0


def dataset_model(graph: PoseGraph, node_spacing: float, radius: float) -> ExpectedGraphModel:
    """An expected-graph model with the dataset's own typical (median) edge information."""
    info = np.median(graph.information, axis=0)
    info = 0.5 * (info + info.T)
    return ExpectedGraphModel(
        node_spacing=node_spacing,
        odometry_information=info,
        loop_closure_radius=radius,
        loop_closure_min_id_gap=10,
        loop_closure_information=info,
        loop_closure_max_per_node=1,
    )


def expected_fim_criteria(
    graph: PoseGraph,
    extensions: list[GraphExtension],
    frame: Frame = Frame.LOCAL,
    spectrum: Spectrum = Spectrum.ANCHORED,
) -> FloatArray:
    """Every criterion of the expected FIM ``Y`` of each extension, ``(P, 5)`` (exact).

    ``Y`` is a block Laplacian (paper eq. 29), so the current graph's ``Y_r`` is factored
    once and each extension enters by the exact low-rank updates of
    :class:`~graph_opt.core.scoring.incremental.BorderedLaplacian`, with ``l x l`` blocks; a
    degenerate current ``Y`` (which an extension may repair) is rebuilt per extension.
    Columns in the order of :data:`~graph_opt.core.base.kiefer.ALL_CRITERIA`.
    """
    assert graph.poses is not None
    base = fim_matrix(graph, frame)
    if base.degenerate or graph.node_count <= 1:
        return np.array(
            [
                [fim_criteria(extend_graph(graph, e), frame, spectrum)[c] for c in ALL_CRITERIA]
                for e in extensions
            ]
        ).reshape(len(extensions), len(ALL_CRITERIA))
    for c in (Criterion.E, Criterion.ETILDE):
        base.criterion(c, spectrum)  # eigenvectors that warm-start the extensions'
    b = base.block
    old = np.concatenate([e.edges[e.edges < graph.node_count] for e in extensions])
    touched = np.unique(old[old != 0]) - 1
    # One multi-column solve for every column the batch needs, when they fit in
    # COLUMN_BUDGET; else each extension's own, forgotten after it (memory stays bounded).
    shared = base.size * touched.size * b <= COLUMN_BUDGET
    if shared:
        base.cache_inverse_columns((touched[:, None] * b + np.arange(b)).reshape(-1))
    rows = []
    for extension in extensions:
        poses = np.vstack([graph.poses, extension.poses])[extension.edges[:, 0]]
        info = information_in_frame(graph.group, poses, extension.information, frame)
        bordered = BorderedLaplacian(base, extension.ids.size, extension.edges, info)
        rows.append([bordered.criterion(c, spectrum) for c in ALL_CRITERIA])
        if not shared:
            base.forget_inverse_columns()
    return np.array(rows).reshape(len(extensions), len(ALL_CRITERIA))


@dataclass
class AgreementResult:
    """Per criterion: how often ``L_gamma``'s best candidate is ``Y``'s, and Kendall's tau."""

    batches: int
    candidates: int
    top1: dict[Criterion, float]
    kendall_tau: dict[Criterion, float]

    def as_json(self) -> dict[str, object]:
        """The ``agreement`` command's JSON."""
        return {
            'batches': self.batches,
            'candidates_per_batch': self.candidates,
            'top1_agreement': {c.value: v for c, v in self.top1.items()},
            'kendall_tau_median': {c.value: v for c, v in self.kendall_tau.items()},
        }


def _spread(values: FloatArray) -> bool:
    return bool(np.ptp(values) > 1e-12 * max(1.0, float(np.abs(values).max())))


def ranking_agreement(
    graph: PoseGraph,
    batches: int = 8,
    candidates: int = 20,
    path_length: float | None = None,
    frame: Frame = Frame.LOCAL,
    spectrum: Spectrum = Spectrum.ANCHORED,
    seed: int = 0,
    progress: Callable[[Iterator[int]], Iterator[int]] | None = None,
) -> AgreementResult:
    """Rank candidate batches by each criterion of ``Y`` and of ``L_gamma`` and compare.

    Parameters
    ----------
    graph
        The dataset (SE(2) or SE(3), with poses); growth follows vertex ids.
    batches
        Number of growth steps sampled (evenly between 20% and 100% of the vertices).
    candidates
        Paths per batch.
    path_length
        Length of every path; default 10 median odometry steps.
    frame, spectrum
        As for the criteria.
    seed
        Seed of the path generator.

    Raises
    ------
    GraphError
        ``batches`` over :data:`MAX_BATCHES`, ``candidates`` over :data:`MAX_CANDIDATES`, or a
        graph without edges.

    Returns
    -------
    AgreementResult
        Top-1 agreement (fraction of batches where the path ``L_gamma`` picks is also best for
        ``Y``, ties within 1e-9 relative counting as best: equal-length paths often tie on T)
        and the median Kendall tau over batches, per criterion. Batches where a criterion does
        not tell the candidates apart on ``Y`` are left out for that criterion (E~ of ``Y`` is
        often set by one stiff old edge, the same for every candidate).
    """
    from scipy.stats import kendalltau  # here: scipy.stats takes 0.5 s to import

    if graph.poses is None:
        raise ValueError('agreement needs vertex poses')
    for name, value, most in (
        ('batches', batches, MAX_BATCHES),
        ('candidates', candidates, MAX_CANDIDATES),
    ):
        if not 1 <= value <= most:
            raise GraphError(f'--{name} {value} is outside [1, {most}]')
    if graph.edge_count == 0:
        raise GraphError('agreement needs edges (their median information is the model)')
    rng = np.random.default_rng(seed)
    spacing = typical_spacing(graph)
    length = path_length if path_length is not None else 10.0 * spacing
    model = dataset_model(graph, spacing, 2.0 * spacing)
    counts = np.unique(np.linspace(0.2 * graph.node_count, graph.node_count, batches).astype(int))
    counts = counts[counts >= 2]  # a batch needs a current graph with a latest vertex and an edge
    top1: dict[Criterion, list[float]] = {c: [] for c in ALL_CRITERIA}
    taus: dict[Criterion, list[float]] = {c: [] for c in ALL_CRITERIA}
    iterator: Iterator[int] = iter(range(counts.size))
    if progress is not None:
        iterator = progress(iterator)
    for index in iterator:
        current = graph.induced_by_first(int(counts[index]))
        batch = candidate_batch(current, candidates, length, rng)
        scorer = CandidateScorer(current, ALL_CRITERIA, model, frame, spectrum)
        lap = scorer.score(batch.paths, Utility.ABSOLUTE)
        y = expected_fim_criteria(current, scorer.extensions(batch.paths), frame, spectrum)
        for j, c in enumerate(ALL_CRITERIA):
            if not _spread(y[:, j]):
                continue
            best = float(y[:, j].max())
            chosen = float(y[int(np.argmax(lap[:, j])), j])
            top1[c].append(float(chosen >= best - _TIE * abs(best)))
            tau = kendalltau(y[:, j], lap[:, j]).statistic
            if math.isfinite(tau):
                taus[c].append(float(tau))
    return AgreementResult(
        int(counts.size),
        candidates,
        {c: float(np.mean(v)) if v else math.nan for c, v in top1.items()},
        {c: float(np.median(v)) if v else math.nan for c, v in taus.items()},
    )
