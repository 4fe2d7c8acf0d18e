"""Expected graphs of candidate paths and their utilities (active SLAM decision making).

A planner proposes candidate paths; each is scored by how much the weighted-Laplacian criteria
of the pose graph would improve if the robot drove it. The robot's future graph is predicted by
an :class:`ExpectedGraphModel`: new vertices along the path, chained from the latest vertex by
odometry edges, plus predicted loop closures to old vertices nearby.

The module keeps the three steps apart, so that a faster scorer can replace the last one:

1. geometry: :func:`candidate_extension` places the new vertices and finds the predicted edges,
   giving a :class:`GraphExtension`;
2. model: :func:`extend_graph` / :func:`expected_graph` assemble the expected
   :class:`~graph_opt.core.pose_graph.PoseGraph`;
3. scoring: :func:`score_candidates` evaluates criteria of the expected graphs, by default
   incrementally from one factorization of the current graph
   (:mod:`graph_opt.core.incremental`), or rebuilt from scratch (the reference).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from graph_opt.core.analysis import laplacian_criteria
from graph_opt.core.criteria import Criterion, Spectrum, kiefer_matrix_norms
from graph_opt.core.errors import GraphError
from graph_opt.core.fim import Frame, edge_information, information_in_frame
from graph_opt.core.incremental import ExtensionScorer
from graph_opt.core.pose_graph import FloatArray, Group, IntArray, PoseGraph, information_problems

#: The constant, non-isotropic edge FIM of the paper's constant-uncertainty experiment (eq. 47),
#: over ``(x, y, theta)``.
PAPER_CONSTANT_INFORMATION: tuple[tuple[float, ...], ...] = (
    (11.11, -3.0, 0.0),
    (-3.0, 6.25, 0.0),
    (0.0, 0.0, 250.0),
)


class Scoring(enum.Enum):
    """How expected graphs are scored.

    ``INCREMENTAL`` (default): the current graph's Laplacians are factored once and each
    candidate enters by exact low-rank updates (:mod:`graph_opt.core.incremental`).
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


def _paper_information() -> FloatArray:
    return np.array(PAPER_CONSTANT_INFORMATION)


def _check_information(name: str, matrix: FloatArray) -> None:
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1] or matrix.shape[0] not in (3, 6):
        raise GraphError(f'{name} must be 3x3 (SE2) or 6x6 (SE3), not shape {matrix.shape}')
    for _, reason in information_problems(matrix[None]):
        raise GraphError(f'{name}: {reason}')


@dataclass(frozen=True, eq=False, kw_only=True)
class ExpectedGraphModel:
    """How the pose graph is expected to grow along a candidate path.

    Attributes
    ----------
    node_spacing
        Distance travelled between new vertices [m]. The path's length ``s`` is cut into
        ``k = max(1, round(s / node_spacing))`` equal steps, so the last new vertex is the
        path's end and every step is close to ``node_spacing``.
    odometry_information
        ``l x l`` FIM of an odometry edge of length ``node_spacing``, in the frame of its
        ``from`` vertex (tangent order as :mod:`graph_opt.core.lie`).
    odometry_scale_with_distance
        If true, odometry noise is a random walk: an edge of length ``d`` gets
        ``odometry_information * node_spacing / d`` (covariance grows linearly with the
        distance travelled). If false, every odometry edge gets ``odometry_information``.
    loop_closure_radius
        A new vertex closes a loop with an old vertex at most this far away [m] (xy for SE(2),
        xyz for SE(3)); 0 predicts no loop closures.
    loop_closure_min_id_gap
        Only old vertices whose id is at least this much lower than the new vertex's id are
        loop-closure candidates, so the robot's own recent vertices do not count.
    loop_closure_information
        ``l x l`` FIM of a predicted loop-closure edge.
    loop_closure_max_per_node
        At most this many loop closures per new vertex, nearest first; 0 for every old vertex
        within the radius.

    Raises
    ------
    GraphError
        On construction, for a non-positive spacing, a negative radius, a gap below 1, or
        information matrices that are not 3x3 / 6x6 of one size, finite, symmetric and PSD.

    Notes
    -----
    The expected edges enter the FIM ``Y = sum_j E_j (x) Phi_j`` (paper eq. 29) like recorded
    ones: odometry edge ``k`` over a distance ``d_k`` has ``Phi_k = c_k Phi_odo`` with
    ``c_k = node_spacing / d_k`` (random walk) or ``c_k = 1``; loop closures have
    ``Phi_lc``. The defaults are the paper's constant, non-isotropic FIM (eq. 47) for both.
    """

    node_spacing: float = 1.0
    odometry_information: FloatArray = field(default_factory=_paper_information)
    odometry_scale_with_distance: bool = False
    loop_closure_radius: float = 2.0
    loop_closure_min_id_gap: int = 10
    loop_closure_information: FloatArray = field(default_factory=_paper_information)
    loop_closure_max_per_node: int = 1

    def __post_init__(self) -> None:
        odometry = np.array(self.odometry_information, dtype=np.float64)
        loop = np.array(self.loop_closure_information, dtype=np.float64)
        _check_information('odometry_information', odometry)
        _check_information('loop_closure_information', loop)
        if odometry.shape != loop.shape:
            raise GraphError(
                f'odometry_information is {odometry.shape[0]}x{odometry.shape[0]} but '
                f'loop_closure_information is {loop.shape[0]}x{loop.shape[0]}'
            )
        if not (math.isfinite(self.node_spacing) and self.node_spacing > 0.0):
            raise GraphError(f'node_spacing must be positive, not {self.node_spacing}')
        if not (math.isfinite(self.loop_closure_radius) and self.loop_closure_radius >= 0.0):
            raise GraphError(f'loop_closure_radius must be >= 0, not {self.loop_closure_radius}')
        if self.loop_closure_min_id_gap < 1:
            raise GraphError(
                f'loop_closure_min_id_gap must be >= 1, not {self.loop_closure_min_id_gap}'
            )
        if self.loop_closure_max_per_node < 0:
            raise GraphError(
                f'loop_closure_max_per_node must be >= 0, not {self.loop_closure_max_per_node}'
            )
        odometry.setflags(write=False)
        loop.setflags(write=False)
        object.__setattr__(self, 'odometry_information', odometry)
        object.__setattr__(self, 'loop_closure_information', loop)

    @property
    def group(self) -> Group:
        """The pose group the information matrices are for."""
        return Group.from_dof(int(self.odometry_information.shape[0]))


@dataclass(frozen=True, eq=False)
class GraphExtension:
    """What a candidate path adds to a graph of ``n`` vertices.

    Attributes
    ----------
    ids
        Ids of the new vertices, ``(k,)``, continuing after the graph's highest id.
    poses
        Their poses, ``(k, 3)`` or ``(k, 7)``.
    edges
        ``(e, 2)`` vertex indices in the extended graph (new vertices are ``n .. n+k-1``):
        the ``k`` odometry edges first, then the loop closures (``from`` the new vertex).
    information
        ``(e, l, l)`` information matrices of those edges.
    path_length
        Length of the candidate polyline [m].
    """

    ids: IntArray
    poses: FloatArray
    edges: IntArray
    information: FloatArray
    path_length: float

    @property
    def loop_closure_count(self) -> int:
        """Number of predicted loop-closure edges."""
        return int(self.edges.shape[0] - self.ids.shape[0])


@dataclass(frozen=True, eq=False)
class _VertexIndex:
    """The old vertices' positions in a k-d tree, built once per graph."""

    tree: cKDTree
    positions: FloatArray

    @classmethod
    def of(cls, graph: PoseGraph) -> _VertexIndex:
        if graph.node_count == 0:
            raise GraphError('an empty graph has no latest vertex to extend')
        if graph.poses is None:
            raise GraphError('expected graphs need vertex poses and this graph has none')
        width = 2 if graph.group is Group.SE2 else 3
        positions = np.ascontiguousarray(graph.poses[:, :width])
        return cls(cKDTree(positions), positions)


def _path_points(path: ArrayLike, graph: PoseGraph) -> FloatArray:
    points = np.asarray(path, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise GraphError(f'a path must be rows of (x, y) or (x, y, z), not shape {points.shape}')
    if points.shape[0] < 2:
        raise GraphError(f'a path needs at least two points, got {points.shape[0]}')
    if not np.isfinite(points).all():
        raise GraphError('a path point is not finite')
    if graph.group is Group.SE2:
        return points[:, :2]
    if points.shape[1] == 3:
        return points
    assert graph.poses is not None
    z = np.full((points.shape[0], 1), graph.poses[-1, 2])
    return np.hstack([points, z])


def _yaw_pose_rows(group: Group, positions: FloatArray, yaw: FloatArray) -> FloatArray:
    if group is Group.SE2:
        return np.column_stack([positions, yaw])
    zeros = np.zeros_like(yaw)
    return np.column_stack([positions, zeros, zeros, np.sin(yaw / 2), np.cos(yaw / 2)])


def segment_headings(points: ArrayLike) -> FloatArray:
    """Yaw of each segment of a polyline, ``(k - 1,)`` for ``k`` points.

    A segment with no horizontal extent (repeated or vertically stacked points) keeps the
    previous segment's yaw, or 0 at the start.

    Examples
    --------
    >>> segment_headings([[0, 0], [1, 0], [1, 0], [1, 2]]).round(4).tolist()
    [0.0, 0.0, 1.5708]
    """
    steps = np.diff(np.asarray(points, dtype=np.float64), axis=0)
    planar = np.hypot(steps[:, 0], steps[:, 1]) > 0.0
    last_planar = np.maximum.accumulate(np.where(planar, np.arange(planar.size), -1))
    source = steps[np.maximum(last_planar, 0)]
    return np.where(last_planar >= 0, np.arctan2(source[:, 1], source[:, 0]), 0.0)


def _place_vertices(
    points: FloatArray, spacing: float
) -> tuple[FloatArray, FloatArray, float, int]:
    """New vertex positions and headings along a polyline: ``(k, d)``, ``(k,)``, length, k."""
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    points = points[np.concatenate([[True], lengths > 0.0])]
    steps = np.diff(points, axis=0)
    lengths = lengths[lengths > 0.0]
    total = float(lengths.sum())
    if total <= 0.0:
        raise GraphError('a path has zero length (all its points coincide)')
    count = max(1, round(total / spacing))
    arc = total * np.arange(1, count + 1) / count
    ends = np.cumsum(lengths)
    segment = np.minimum(np.searchsorted(ends, arc, side='left'), lengths.size - 1)
    along = (arc - (ends[segment] - lengths[segment])) / lengths[segment]
    positions = points[:-1][segment] + along[:, None] * steps[segment]
    return positions, segment_headings(points)[segment], total, count


def _extension(
    graph: PoseGraph, path: ArrayLike, model: ExpectedGraphModel, index: _VertexIndex
) -> GraphExtension:
    if model.group is not graph.group:
        raise GraphError(
            f'the model is for {model.group.value} and the graph is {graph.group.value}'
        )
    points = _path_points(path, graph)
    positions, yaw, length, count = _place_vertices(points, model.node_spacing)
    n = graph.node_count
    new_index = n + np.arange(count)
    new_ids = int(graph.ids[-1]) + 1 + np.arange(count, dtype=np.int64)

    odometry_edges = np.column_stack([np.concatenate([[n - 1], new_index[:-1]]), new_index])
    step = np.full(count, length / count)
    step[0] += float(np.linalg.norm(points[0] - index.positions[-1]))
    scale = model.node_spacing / step if model.odometry_scale_with_distance else np.ones(count)
    odometry_info = scale[:, None, None] * model.odometry_information

    loop_pairs: list[tuple[int, int]] = []
    if model.loop_closure_radius > 0.0:
        near = index.tree.query_ball_point(positions, model.loop_closure_radius)
        # Vertices are sorted by id, so the old vertices far enough back form a prefix.
        eligible = np.searchsorted(graph.ids, new_ids - model.loop_closure_min_id_gap, 'right')
        for i in range(count):
            old = np.asarray(near[i], dtype=np.int64)
            old = old[old < eligible[i]]
            if model.loop_closure_max_per_node and old.size > model.loop_closure_max_per_node:
                distance = np.linalg.norm(index.positions[old] - positions[i], axis=1)
                order = np.lexsort((old, distance))
                old = old[order[: model.loop_closure_max_per_node]]
            loop_pairs.extend((int(new_index[i]), int(j)) for j in np.sort(old))
    loop_edges = np.array(loop_pairs, dtype=np.int64).reshape(-1, 2)
    loop_info = np.broadcast_to(
        model.loop_closure_information, (loop_edges.shape[0], graph.dof, graph.dof)
    )
    return GraphExtension(
        ids=new_ids,
        poses=_yaw_pose_rows(graph.group, positions, yaw),
        edges=np.vstack([odometry_edges, loop_edges]).astype(np.int64),
        information=np.concatenate([odometry_info, loop_info]),
        path_length=length,
    )


def candidate_extension(
    graph: PoseGraph, path: ArrayLike, model: ExpectedGraphModel
) -> GraphExtension:
    """The vertices and edges a candidate path is expected to add to ``graph``.

    Parameters
    ----------
    graph
        The current pose graph, with poses; its latest vertex (highest id) is the robot's.
    path
        ``(k, 2)`` or ``(k, 3)`` points ``x, y[, z]`` of the candidate polyline, ``k >= 2``,
        in the graph's frame. For an SE(3) graph and 2-D points, ``z`` is the latest pose's.
    model
        The :class:`ExpectedGraphModel`, for the graph's group.

    Returns
    -------
    GraphExtension
        New vertices every ``node_spacing`` along the path (see the model), headed along it
        (yaw of the path's direction; no roll or pitch for SE(3)), with ids continuing after
        the highest id; odometry edges chaining them from the latest vertex; and loop closures
        from each new vertex to old vertices within ``loop_closure_radius`` that are at least
        ``loop_closure_min_id_gap`` older.

    Raises
    ------
    GraphError
        For an empty graph, a graph without poses, a model of the other group, or a path with
        fewer than two points, non-finite points or zero length.

    Notes
    -----
    The first odometry edge's length is the distance from the latest vertex to the path's
    start plus one step, so a path that starts away from the robot pays for the gap when
    information scales with distance. Loop closures join only vertices of the current graph,
    not new vertices of the same candidate.

    Examples
    --------
    >>> g = PoseGraph.from_arrays(
    ...     Group.SE2, [0, 1], [[0, 0, 0], [1, 0, 0]], [[0, 1]], [np.eye(3)])
    >>> ext = candidate_extension(g, [[1, 0], [1, 3]], ExpectedGraphModel(node_spacing=1.0))
    >>> ext.ids.tolist(), ext.edges.tolist(), ext.poses[-1].round(4).tolist()
    ([2, 3, 4], [[1, 2], [2, 3], [3, 4]], [1.0, 3.0, 1.5708])
    """
    return _extension(graph, path, model, _VertexIndex.of(graph))


def extend_graph(graph: PoseGraph, extension: GraphExtension) -> PoseGraph:
    """``graph`` with an extension's vertices and edges appended.

    The result is valid by construction (new ids exceed the old, every new edge touches a new
    vertex, information is PSD), so it is assembled without :meth:`PoseGraph.from_arrays`.
    """
    assert graph.poses is not None
    return PoseGraph(
        graph.group,
        np.concatenate([graph.ids, extension.ids]),
        np.vstack([graph.poses, extension.poses]),
        np.vstack([graph.edges, extension.edges]),
        np.concatenate([graph.information, extension.information]),
    )


def expected_graph(graph: PoseGraph, path: ArrayLike, model: ExpectedGraphModel) -> PoseGraph:
    """The pose graph expected after driving ``path`` (see :func:`candidate_extension`).

    Raises
    ------
    GraphError
        As :func:`candidate_extension`.

    Examples
    --------
    >>> g = PoseGraph.from_arrays(
    ...     Group.SE2, [0, 1], [[0, 0, 0], [1, 0, 0]], [[0, 1]], [np.eye(3)])
    >>> e = expected_graph(g, [[1, 0], [4, 0]], ExpectedGraphModel())
    >>> e.node_count, e.edge_count, e.ids[-1].item()
    (5, 4, 4)
    """
    return extend_graph(graph, candidate_extension(graph, path, model))


def _criteria_row(
    graph: PoseGraph, criteria: Sequence[Criterion], frame: Frame, spectrum: Spectrum
) -> FloatArray:
    values = laplacian_criteria(graph, frame, spectrum, criteria)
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
        :func:`~graph_opt.core.analysis.laplacian_criteria`).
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

    >>> g = PoseGraph.from_arrays(Group.SE2, [0, 1, 2], [[0, 0, 0], [1, 0, 0], [2, 0, 0]],
    ...                           [[0, 1], [1, 2]], [np.eye(3), np.eye(3)])
    >>> model = ExpectedGraphModel(odometry_information=np.eye(3), loop_closure_radius=0.5,
    ...                            loop_closure_min_id_gap=2, loop_closure_information=np.eye(3))
    >>> away, back = [[2, 0], [4, 0]], [[2, 0], [2, 1], [0, 1], [0, 0]]
    >>> gains = score_candidates(g, [away, back], [Criterion.D], Utility.GAIN, model)
    >>> gains[0, 0].round(12).item(), bool(gains[1, 0] > 0.1)
    (0.0, True)
    """
    scorer = CandidateScorer(graph, criteria, model, frame, spectrum, scoring)
    return scorer.score(paths, utility)


class CandidateScorer:
    """Scores batches of candidate paths against one graph: build once per graph update.

    Everything that depends on the graph alone (the vertex index for loop-closure search,
    the Laplacians' factorizations, the current criteria, cached inverse columns) is kept,
    so each batch pays only for its candidates. :func:`score_candidates` is the one-shot
    form; parameters are as there.
    """

    def __init__(
        self,
        graph: PoseGraph,
        criteria: Sequence[Criterion],
        model: ExpectedGraphModel,
        frame: Frame = Frame.LOCAL,
        spectrum: Spectrum = Spectrum.ANCHORED,
        scoring: Scoring = Scoring.INCREMENTAL,
    ) -> None:
        self.graph = graph
        self.criteria = tuple(criteria)
        self.model = model
        self.frame = frame
        self.spectrum = spectrum
        self.scoring = scoring
        self._index = _VertexIndex.of(graph)
        self._current: FloatArray | None = None
        self._extensions: ExtensionScorer | None = None
        if scoring is Scoring.INCREMENTAL:
            phi = edge_information(graph, frame)
            self._extensions = ExtensionScorer(
                graph.node_count,
                graph.edges,
                {c: kiefer_matrix_norms(phi, c) for c in self.criteria},
                spectrum,
            )

    def current(self) -> FloatArray:
        """Criteria of the current graph (0 for a single vertex), computed once."""
        if self._current is None:
            if self.graph.node_count <= 1:
                self._current = np.zeros(len(self.criteria))
            elif self._extensions is not None:
                values = self._extensions.current()
                self._current = np.array([values[c] for c in self.criteria])
            else:
                self._current = _criteria_row(self.graph, self.criteria, self.frame, self.spectrum)
        return self._current

    def score(self, paths: Sequence[ArrayLike], utility: Utility) -> FloatArray:
        """``(len(paths), len(criteria))`` utilities, rows in the order of ``paths``.

        Raises
        ------
        GraphError
            As :func:`candidate_extension`, for any path.
        """
        extensions = [_extension(self.graph, p, self.model, self._index) for p in paths]
        rows = self._expected_criteria(extensions) if extensions else []
        base = None if utility is Utility.ABSOLUTE else self.current()
        out = []
        for extension, row in zip(extensions, rows, strict=True):
            if base is None:
                out.append(row)
            elif utility is Utility.GAIN:
                out.append(row - base)
            else:
                out.append((row - base) / extension.path_length)
        return np.array(out, dtype=np.float64).reshape(len(paths), len(self.criteria))

    def _expected_criteria(self, extensions: Sequence[GraphExtension]) -> list[FloatArray]:
        graph = self.graph
        if self._extensions is None:
            return [
                _criteria_row(extend_graph(graph, e), self.criteria, self.frame, self.spectrum)
                for e in extensions
            ]
        if graph.node_count > 1:
            self.current()  # also finds the eigenvectors that warm-start E and E~
        assert graph.poses is not None
        self._extensions.prefetch(np.vstack([e.edges for e in extensions]))
        rows = []
        for extension in extensions:
            poses = np.vstack([graph.poses, extension.poses])[extension.edges[:, 0]]
            info = information_in_frame(graph.group, poses, extension.information, self.frame)
            weights = {c: kiefer_matrix_norms(info, c) for c in self.criteria}
            values = self._extensions.extended(extension.ids.shape[0], extension.edges, weights)
            rows.append(np.array([values[c] for c in self.criteria]))
        return rows


def best_candidate(utilities: FloatArray, column: int = 0) -> int | None:
    """Row of the largest utility in ``column`` (first on ties; NaNs never win).

    Returns ``None`` when there are no rows or every value is NaN.

    Examples
    --------
    >>> best_candidate(np.array([[1.0], [np.nan], [3.0], [3.0]]))
    2
    """
    values = np.asarray(utilities, dtype=np.float64)
    if values.shape[0] == 0:
        return None
    col = values[:, column]
    if np.isnan(col).all():
        return None
    return int(np.nanargmax(col))
