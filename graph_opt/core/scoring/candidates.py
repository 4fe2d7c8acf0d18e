"""Candidate paths' utilities (active SLAM decision making).

A planner proposes candidate paths; each is scored by how much the weighted-Laplacian criteria of
the pose graph would improve if the robot drove it. The three steps live apart, so that a faster
scorer can replace the last one:

1. model: :mod:`graph_opt.core.scoring.candidate_model` (:class:`ExpectedGraphModel`, the predicted
   :class:`GraphExtension`, :func:`extend_graph`);
2. geometry: :mod:`graph_opt.core.scoring.candidate_geometry` (:func:`candidate_extension` places
   the new vertices and finds the predicted edges);
3. scoring, here: :func:`score_candidates` and :class:`CandidateScorer` evaluate criteria of the
   expected graphs, by default incrementally from one factorization of the current graph
   (:mod:`graph_opt.core.scoring.incremental`), or rebuilt from scratch (the reference).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.base.limits import DEFAULT_BOUNDS, Bounds, information_problem
from graph_opt.core.criteria.analysis import disconnected_note, laplacian_criteria
from graph_opt.core.graph.graph_structure import component_count
from graph_opt.core.graph.pose_graph import FloatArray, IntArray, PoseGraph
from graph_opt.core.information.edge_weights import graph_edge_weights
from graph_opt.core.information.fim import Frame, information_in_frame, pose_adjoints
from graph_opt.core.information.laplacian import accurate_norms
from graph_opt.core.scoring.candidate_geometry import (
    ExtensionBatch,
    VertexIndex,
    extension_batch,
)
from graph_opt.core.scoring.candidate_model import (
    ExpectedGraphModel,
    GraphExtension,
    extend_graph,
    model_norms,
)
from graph_opt.core.scoring.grown_scorer import grown_scorer
from graph_opt.core.scoring.incremental import BatchScorer, ExtensionScorer

#: Criteria whose values need the current graph's eigenvectors (warm starts).
_EIGEN_CRITERIA = frozenset({Criterion.E, Criterion.ETILDE})


class Scoring(enum.Enum):
    """How expected graphs are scored.

    ``INCREMENTAL`` (default): the current graph's Laplacians are factored once and each
    candidate enters by exact low-rank updates (:mod:`graph_opt.core.scoring.incremental`).
    ``REBUILD``: each expected graph is built and scored from scratch (the reference).
    """

    INCREMENTAL = 'incremental'
    REBUILD = 'rebuild'


class Utility(enum.Enum):
    """How a candidate's criterion values become its utility (larger is better).

    ``ABSOLUTE``: ``X(L_gamma)`` of the expected graph. ``GAIN``: that minus ``X`` of the
    current graph. ``GAIN_PER_METRE``: the gain divided by the candidate path's length.
    """

    ABSOLUTE = 'absolute'
    GAIN = 'gain'
    GAIN_PER_METRE = 'gain_per_metre'

    @classmethod
    def parse(cls, name: str) -> Utility:
        """A utility from its name, case-insensitive (``'gain'``, ``'gain-per-metre'``)."""
        key = name.strip().lower().replace('-', '_').replace(' ', '_')
        for utility in cls:
            if utility.value == key:
                return utility
        valid = ', '.join(u.value for u in cls)
        raise ValueError(f'unknown utility {name!r} (choose from {valid})')


def _criteria_row(
    graph: PoseGraph,
    criteria: Sequence[Criterion],
    frame: Frame,
    spectrum: Spectrum,
    notes: list[str] | None = None,
) -> FloatArray:
    values = laplacian_criteria(graph, frame, spectrum, criteria, notes)
    return np.array([values[c] for c in criteria])


def score_candidates(
    graph: PoseGraph,
    paths: Sequence[ArrayLike],
    criteria: Sequence[Criterion],
    utility: Utility,
    model: ExpectedGraphModel,
    frame: Frame = Frame.LOCAL,
    spectrum: Spectrum = Spectrum.ANCHORED,
    scoring: Scoring = Scoring.INCREMENTAL,
) -> FloatArray:
    """Utilities of candidate paths under each criterion, from the expected graphs' Laplacians.

    Parameters
    ----------
    graph
        The current pose graph (with poses).
    paths
        Candidate polylines, each as for :func:`candidate_extension`.
    criteria
        Criteria ``X`` to evaluate, one column each.
    utility
        :class:`Utility`: absolute, gain over the current graph, or gain per metre of path.
    model
        The :class:`ExpectedGraphModel`.
    frame, spectrum
        Frame of the edge information and eigenvalues averaged (as
        :func:`~graph_opt.core.criteria.analysis.laplacian_criteria`).
    scoring
        :class:`Scoring`: incremental (default) or rebuilt from scratch; equal results.

    Returns
    -------
    numpy.ndarray
        ``(len(paths), len(criteria))``, larger is better, rows in the order of ``paths``.

    Raises
    ------
    GraphError
        As :func:`candidate_extension`, for any path.

    Notes
    -----
    ``X`` is a criterion of
    the weighted Laplacian ``L_gamma = sum_j gamma_j E_j`` (paper eq. 11) with
    ``gamma_j = ||Phi_j||_p``, the approximation ``X(Y) ~ X(L_gamma)`` (eq. 41). For D-opt
    that is the weighted spanning-tree count, ``(n t(G_gamma))^(1/n)`` (eq. 44), taken in log
    space (eq. 46), so a candidate that closes loops adds spanning trees and scores higher
    than pure exploration: a new leaf vertex only multiplies ``t(G_gamma)`` by its edge's
    weight. A disconnected graph has D, A and E of 0. A graph with a single vertex has no
    information: its criteria count as 0 in gains.

    Examples
    --------
    Three vertices in a row with unit-weight edges; exploring straight on adds leaves of the
    same weight (D gain 0), turning back closes a loop with vertex 0:

    >>> from graph_opt.core.graph.pose_graph import Group, PoseGraph
    >>> g = PoseGraph.from_arrays(Group.SE2, [0, 1, 2], [[0, 0, 0], [1, 0, 0], [2, 0, 0]],
    ...                           [[0, 1], [1, 2]], [np.eye(3), np.eye(3)])
    >>> model = ExpectedGraphModel(odometry_information=np.eye(3), loop_closure_radius=0.5,
    ...                            loop_closure_min_id_gap=2, loop_closure_information=np.eye(3))
    >>> away, back = [[2, 0], [4, 0]], [[2, 0], [2, 1], [0, 1], [0, 0]]
    >>> gains = score_candidates(g, [away, back], [Criterion.D], Utility.GAIN, model)
    >>> bool(abs(gains[0, 0]) < 1e-12), bool(gains[1, 0] > 0.1)
    (True, True)
    """
    scorer = CandidateScorer(graph, criteria, model, frame, spectrum, scoring)
    return scorer.score(paths, utility)


@dataclass(frozen=True, eq=False)
class CandidateScores:
    """What :meth:`CandidateScorer.evaluate` finds for a batch, rows in the order of the paths.

    Attributes
    ----------
    utilities
        ``(P, len(criteria))`` utilities, larger is better.
    loop_closures
        ``(P,)`` predicted loop-closure edges of each candidate.
    path_lengths
        ``(P,)`` length of each candidate polyline [m].
    notes
        What a reader of the utilities must know: the current graph is not connected, a
        value is not certified (an eigensolver did not converge, ``path i: ...`` for the
        ``i``-th path), the batch was rebuilt from scratch. Empty when every check passed.
    """

    utilities: FloatArray
    loop_closures: IntArray
    path_lengths: FloatArray
    notes: tuple[str, ...] = ()


class CandidateScorer:
    """Scores batches of candidate paths against one graph: build once per graph update.

    Everything that depends on the graph alone (the vertex index for loop-closure search,
    the Laplacians' factorizations, the current criteria, cached inverse columns) is kept,
    so each batch pays only for its candidates. :func:`score_candidates` is the one-shot
    form; parameters are as there.

    Notes
    -----
    A batch is processed as arrays: the geometry of every candidate at once (one k-d tree
    search for all new vertices), then D and T of all expected graphs together from one
    block of the current inverse over the touched old vertices
    (:meth:`~graph_opt.core.scoring.incremental.ExtensionScorer.extended_batch`); A, E and E~,
    which need full inverse columns and eigensolvers, per candidate.
    """

    def __init__(
        self,
        graph: PoseGraph,
        criteria: Sequence[Criterion],
        model: ExpectedGraphModel,
        frame: Frame = Frame.LOCAL,
        spectrum: Spectrum = Spectrum.ANCHORED,
        scoring: Scoring = Scoring.INCREMENTAL,
        bounds: Bounds = DEFAULT_BOUNDS,
    ) -> None:
        self.graph = graph
        self.criteria = tuple(criteria)
        self.model = model
        self.frame = frame
        self.spectrum = spectrum
        self.scoring = scoring
        self.bounds = bounds
        #: Batches whose incremental result failed its accuracy check and were rebuilt.
        self.fallbacks = 0
        for name in ('odometry_information', 'loop_closure_information'):
            found = information_problem(getattr(model, name)[None], bounds.max_information)
            if found is not None:
                raise GraphError(f'{name}: {found[1]}')
        self._index = VertexIndex.of(graph, model)
        self._current: FloatArray | None = None
        self._extensions: BatchScorer | None = None
        self._weight_ranges: dict[Criterion, tuple[float, float]] = {}
        self._graph_notes: list[str] = []
        connected = False
        weights: dict[Criterion, FloatArray] = {}
        if scoring is Scoring.INCREMENTAL:
            # Weights of the edges a previous update shared are reused (growing graphs).
            weights = graph_edge_weights(graph, frame, self.criteria)
            extensions: BatchScorer | None = None
            ranges = {c: _positive_range(w) for c, w in weights.items()}
            if graph.node_count > 1:
                # Grown by a few vertices since a kept graph: on that graph's factorization,
                # where the low-rank updates are accurate (as for a batch, _checked).
                if all(high <= INCREMENTAL_RANGE * low for low, high in ranges.values()):
                    edges = graph.gauge_edges
                    extensions = grown_scorer(graph.node_count, edges, weights, spectrum)
                if extensions is None:
                    extensions = ExtensionScorer(
                        graph.node_count, graph.gauge_edges, weights, spectrum
                    )
            # Connected under the first criterion's weights (each base knows its own).
            if extensions is not None and extensions.is_connected():
                self._extensions = extensions
                self._weight_ranges = ranges
                connected = True
            # else a disconnected graph (or one edge of zero information): the incremental
            # updates need a factorization of the current graph, the rebuild does not.
        if graph.node_count > 1:
            zeroed = [c for c in self.criteria if c in _ZERO_WHEN_SINGULAR]
            if not weights and zeroed:
                weights = graph_edge_weights(graph, frame, zeroed)
            for c in zeroed:
                # Connected under the first criterion's weights and every weight positive:
                # connected under these weights too.
                if not (connected and bool(np.all(weights[c] > 0.0))):
                    components = component_count(graph.node_count, graph.gauge_edges, weights[c])
                    if components > 1:
                        self._graph_notes.append(_disconnected_note(c, components))

    @property
    def rebuilt_criteria(self) -> int:
        """Candidates' criteria rebuilt as their update's error bound failed (right: no note)."""
        return self._extensions.rebuilt if isinstance(self._extensions, ExtensionScorer) else 0

    def current(self) -> FloatArray:
        """Criteria of the current graph (0 for a single vertex), computed once."""
        if self._current is None:
            if self.graph.node_count <= 1:
                self._current = np.zeros(len(self.criteria))
            elif self._extensions is not None:
                values = self._extensions.current()
                self._current = np.array([values[c] for c in self.criteria])
            else:
                self._current = _criteria_row(
                    self.graph, self.criteria, self.frame, self.spectrum, self._graph_notes
                )
        return self._current

    def notes(self) -> list[str]:
        """What keeps the current graph's criteria from being right as they stand: it is not
        connected, or a value is not certified (so far)."""
        found = self._extensions.notes() if self._extensions is not None else []
        return list(dict.fromkeys(self._graph_notes + found))

    def score(self, paths: Sequence[ArrayLike], utility: Utility) -> FloatArray:
        """``(len(paths), len(criteria))`` utilities, rows in the order of ``paths``.

        Raises
        ------
        GraphError
            As :func:`candidate_extension`, for any path.
        """
        return self.evaluate(paths, utility).utilities

    def extensions(self, paths: Sequence[ArrayLike]) -> list[GraphExtension]:
        """Each path's :class:`GraphExtension` (as :func:`candidate_extension`), batched.

        Raises
        ------
        GraphError
            As :func:`candidate_extension`, for any path.
        """
        batch = extension_batch(self.graph, paths, self.model, self._index, self.bounds)
        return [batch.extension(i) for i in range(len(paths))]

    def evaluate(self, paths: Sequence[ArrayLike], utility: Utility) -> CandidateScores:
        """Utilities, loop-closure counts and lengths of a batch (see :class:`CandidateScores`).

        Raises
        ------
        GraphError
            As :func:`candidate_extension`, for any path.
        """
        batch = extension_batch(self.graph, paths, self.model, self._index, self.bounds)
        found: list[str] = []
        incremental = self._extensions is not None and batch.counts.size > 0
        weights = self._weights(batch) if incremental else {}
        values = self._expected_criteria(batch, weights, found)
        values = self._checked(batch, weights, values, found)
        found.extend(self._cut_off(batch, weights))
        if utility is not Utility.ABSOLUTE:
            values = values - self.current()
            if utility is Utility.GAIN_PER_METRE:
                values = values / batch.path_lengths[:, None]
        return CandidateScores(
            np.asarray(values, dtype=np.float64).reshape(len(paths), len(self.criteria)),
            batch.loop_closures,
            batch.path_lengths,
            tuple(dict.fromkeys(self.notes() + found)),
        )

    def _rebuilt(self, batch: ExtensionBatch, row: int, notes: list[str]) -> FloatArray:
        """Criteria of candidate ``row``'s expected graph, built and scored from scratch
        (what keeps them from being certified appended to ``notes``)."""
        graph = extend_graph(self.graph, batch.extension(row))
        found: list[str] = []
        values = _criteria_row(graph, self.criteria, self.frame, self.spectrum, found)
        notes.extend(f'path {row}: {note}' for note in found)
        return values

    def _checked(
        self,
        batch: ExtensionBatch,
        weights: dict[Criterion, FloatArray],
        values: FloatArray,
        notes: list[str],
    ) -> FloatArray:
        """The incremental ``values`` after their accuracy check (``weights``: the new edges'
        per criterion, :meth:`_weights`); the rebuild when it fails.

        Notes
        -----
        A and E of each low-rank update are taken within their error bound, else rebuilt
        (:attr:`rebuilt_criteria`). Beyond a ratio of largest to smallest positive weight of
        :data:`INCREMENTAL_RANGE` (per criterion) the batch is rebuilt (counted in
        :attr:`fallbacks`, noted in ``notes``), beyond :data:`TRUSTED_RANGE` refused. A row
        not finite for finite input is rebuilt; if it stays not finite, the batch is refused.

        Raises
        ------
        GraphError
            Weights spanning more than :data:`TRUSTED_RANGE`, or criteria that are not finite.
        """
        if batch.counts.size == 0:
            return values
        if self._extensions is not None:
            ratio = 0.0
            for c, new in weights.items():
                (low, high), (new_low, new_high) = self._weight_ranges[c], _positive_range(new)
                ratio = max(ratio, max(high, new_high) / min(low, new_low))
            if ratio > TRUSTED_RANGE:
                raise GraphError(
                    f'edge weights gamma_j span a ratio of {ratio:.3g} (over {TRUSTED_RANGE:g}): '
                    'criteria of the expected graphs cannot be computed accurately'
                )
            if ratio > INCREMENTAL_RANGE:
                self.fallbacks += 1
                notes.append(
                    f'the batch was rebuilt from scratch: edge weights gamma_j span a ratio of '
                    f'{ratio:.3g} (incremental updates are taken up to {INCREMENTAL_RANGE:g})'
                )
                rows = range(values.shape[0])
                values = np.array([self._rebuilt(batch, i, notes) for i in rows])
        values = np.array(values, dtype=np.float64)
        rebuilt = np.flatnonzero(~np.isfinite(values).all(axis=1))
        for row in rebuilt:
            values[row] = self._rebuilt(batch, int(row), notes)
        bad = rebuilt[~np.isfinite(values[rebuilt]).all(axis=1)]
        if bad.size:
            raise GraphError(f"path {int(bad[0])}: its expected graph's criteria are not finite")
        return values

    def _expected_criteria(
        self, batch: ExtensionBatch, weights: dict[Criterion, FloatArray], notes: list[str]
    ) -> FloatArray:
        graph = self.graph
        total = batch.counts.size
        if total == 0:
            return np.zeros((0, len(self.criteria)))
        if self._extensions is None:
            return np.array([self._rebuilt(batch, i, notes) for i in range(total)])
        if graph.node_count > 1 and _EIGEN_CRITERIA.intersection(self.criteria):
            self.current()  # finds the eigenvectors that warm-start E and E~
        edges = self._gauged(batch.edges)
        self._extensions.prefetch(edges)
        values = self._extensions.extended_batch(
            batch.counts, edges, batch.candidate, weights, notes
        )
        return np.column_stack([values[c] for c in self.criteria])

    def _cut_off(self, batch: ExtensionBatch, weights: dict[Criterion, FloatArray]) -> list[str]:
        """Notes on the candidates whose expected graph a criterion's weights leave in pieces
        (a new vertex joined to the rest only by edges of zero weight: singular expected
        odometry information and no loop closure to make up for it), whose criterion is then
        0 (:data:`_ZERO_WHEN_SINGULAR`) and whose gain is minus the current graph's."""
        total = batch.counts.size
        if total == 0 or self.graph.node_count == 0:
            return []
        notes = []
        for c, gamma in (weights or self._weights(batch)).items():
            if c not in _ZERO_WHEN_SINGULAR or bool(np.all(gamma > 0.0)):
                continue
            cut = np.flatnonzero(~_extensions_connected(batch, gamma > 0.0))
            if cut.size == 0:
                continue
            shown = ', '.join(str(int(i)) for i in cut[:10]) + (', ...' if cut.size > 10 else '')
            notes.append(
                f'{cut.size} of {total} candidates (path {shown}) leave a new vertex joined only '
                f'by edges of zero {c.value} weight (singular expected odometry information, no '
                f'loop closure to it): {c.value} of their expected graph is 0, not a gain'
            )
        return notes

    def _gauged(self, edges: IntArray) -> IntArray:
        """Extension edges relabelled as :attr:`PoseGraph.gauge_edges` (anchor <-> vertex 0)."""
        anchor = self.graph.anchor
        if anchor == 0:
            return edges
        swapped = edges.copy()
        swapped[edges == 0], swapped[edges == anchor] = anchor, 0
        return swapped

    def _weights(self, batch: ExtensionBatch) -> dict[Criterion, FloatArray]:
        """The new edges' weights ``gamma_j = ||Phi_j||_p`` per criterion (paper eq. 41), by
        the routine that weighs the current graph's edges and the rebuilt expected graph's
        (:func:`~graph_opt.core.information.laplacian.accurate_norms`), the batch at once."""
        if self.frame is Frame.LOCAL:
            # Every new edge's information is the model's odometry or loop-closure matrix
            # times a positive factor, and Kiefer norms are homogeneous of degree 1.
            return {
                c: np.where(batch.is_loop, norms[1], norms[0]) * batch.scale
                for c, norms in model_norms(self.model, self.criteria).items()
            }
        assert self.graph.poses is not None
        group, from_poses = self.graph.group, batch.from_poses(self.graph.poses)
        info = information_in_frame(group, from_poses, batch.information, self.frame)
        frame = self.frame
        return accurate_norms(
            self.criteria, batch.information, info, lambda: pose_adjoints(group, from_poses, frame)
        )


#: Ratio of the largest to the smallest positive edge weight beyond which an incremental batch
#: is rebuilt (:meth:`CandidateScorer._checked`; D and T have no per-update bound). Bundled
#: datasets span at most 6.7e8 (garage, E), most below 1e4.
INCREMENTAL_RANGE = 1e9
#: Beyond this ratio neither the incremental nor the rebuilt criteria are trusted: refused.
TRUSTED_RANGE = 1e12


#: Criteria that are 0 on a graph that their weights leave disconnected (``L_r`` singular).
_ZERO_WHEN_SINGULAR = frozenset({Criterion.D, Criterion.A, Criterion.E})


def _extensions_connected(batch: ExtensionBatch, positive: np.ndarray) -> np.ndarray:
    """Per candidate of ``batch``: whether its new vertices reach the current graph by edges
    where ``positive`` (per edge of the batch) holds, the current graph taken as connected.

    Each candidate's old vertices become one node of its own, so the candidates are one
    graph of ``new vertices + candidates`` nodes, labelled once.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n, count = batch.node_count, batch.counts.size
    base = batch.vertex_offsets[:-1] + np.arange(count)  # each candidate's old-graph node
    own = base[batch.candidate]
    ends = np.where(batch.edges >= n, own[:, None] + 1 + batch.edges - n, own[:, None])
    ends = ends[positive]
    size = int(batch.vertex_offsets[-1]) + count
    adjacency = coo_matrix((np.ones(ends.shape[0]), (ends[:, 0], ends[:, 1])), shape=(size, size))
    _, labels = connected_components(adjacency, directed=False)
    node_candidate = np.repeat(np.arange(count), batch.counts + 1)
    apart = labels != labels[base][node_candidate]
    return np.bincount(node_candidate, weights=apart, minlength=count) == 0


def model_weight_problem(
    graph: PoseGraph,
    model: ExpectedGraphModel,
    criteria: Sequence[Criterion],
    frame: Frame = Frame.LOCAL,
) -> tuple[str, str] | None:
    """Whether scoring candidates on ``graph`` with ``model`` would be refused for the range
    of its edge weights, as :meth:`CandidateScorer.evaluate` refuses a batch: ``(name,
    reason)``, ``name`` the model's information that goes beyond, else ``None``.

    The weights ``gamma_j = ||Phi_j||_p`` (paper eq. 41) of the graph's edges and of the
    model's expected odometry edge (and loop-closure edge, when ``loop_closure_radius > 0``)
    must span at most :data:`TRUSTED_RANGE` under every criterion; odometry edges are taken at
    ``node_spacing`` (their factor under ``odometry_scale_with_distance`` is about 1).

    Examples
    --------
    >>> from graph_opt.core.graph.pose_graph import Group
    >>> g = PoseGraph.from_arrays(Group.SE2, [0, 1], [[0, 0, 0], [1, 0, 0]], [[0, 1]],
    ...                           [np.eye(3)])
    >>> model_weight_problem(g, ExpectedGraphModel(), [Criterion.D]) is None
    True
    >>> stiff = ExpectedGraphModel(odometry_information=1e15 * np.eye(3))
    >>> model_weight_problem(g, stiff, [Criterion.D])[0]
    'odometry_information'
    """
    weights = graph_edge_weights(graph, frame, criteria)
    names = ['odometry_information']
    if model.loop_closure_radius > 0.0:
        names.append('loop_closure_information')
    for name in names:
        matrix = getattr(model, name)[None]
        for c in criteria:
            expected = accurate_norms([c], matrix, matrix)[c]
            low, high = _positive_range(np.concatenate([weights[c], expected]))
            if high > TRUSTED_RANGE * low:
                return name, (
                    f"with the graph's edges, {c.value} edge weights gamma_j would span a ratio "
                    f'of {high / low:.3g} (over {TRUSTED_RANGE:g}): criteria of the expected '
                    'graphs could not be computed accurately'
                )
    return None


def _disconnected_note(criterion: Criterion, components: int) -> str:
    """What ``criterion``'s utilities mean on a graph that its weights leave in pieces."""
    found = disconnected_note(components, [criterion], ['L_gamma'], [criterion])
    return f'{found}; a candidate raises {criterion.value} only if its expected graph is connected'


def _positive_range(weights: FloatArray) -> tuple[float, float]:
    """``(smallest positive, largest)`` of ``weights`` (``(inf, 0)``: none positive)."""
    positive = weights[weights > 0.0]
    if positive.size == 0:
        return math.inf, 0.0
    return float(positive.min()), float(positive.max())


#: Utilities within this relative distance of the best count as equal to it: they differ by
#: rounding (e.g. two candidates whose expected graphs are the same up to the order of edges).
TIE_TOLERANCE = 1e-12


def best_candidate(utilities: FloatArray, column: int = 0) -> int | None:
    """Row of the largest utility in ``column``: the first of those within
    :data:`TIE_TOLERANCE` (relative) of the largest, so that a tie is not decided by rounding;
    NaNs never win.

    Returns ``None`` when there are no rows or every value is NaN.

    Examples
    --------
    >>> best_candidate(np.array([[1.0], [np.nan], [3.0], [3.0]]))
    2
    >>> best_candidate(np.array([[24.721918291278648], [1.0], [24.721918291278673]]))
    0
    """
    values = np.asarray(utilities, dtype=np.float64)
    if values.shape[0] == 0:
        return None
    col = values[:, column]
    if np.isnan(col).all():
        return None
    best = float(np.nanmax(col))
    if not math.isfinite(best):
        return int(np.nanargmax(col))
    tied = np.flatnonzero(col >= best - TIE_TOLERANCE * abs(best))
    return int(tied[0])
