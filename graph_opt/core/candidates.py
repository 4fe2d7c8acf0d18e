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
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from graph_opt.core.analysis import laplacian_criteria
from graph_opt.core.criteria import Criterion, Spectrum, kiefer_matrix_norms
from graph_opt.core.errors import GraphError
from graph_opt.core.fim import Frame, edge_information, information_in_frame
from graph_opt.core.graph_structure import is_connected
from graph_opt.core.incremental import ExtensionScorer
from graph_opt.core.limits import DEFAULT_BOUNDS, Bounds, coordinate_problem, information_problem
from graph_opt.core.pose_graph import FloatArray, Group, IntArray, PoseGraph, information_problems

#: Criteria whose values need the current graph's eigenvectors (warm starts).
_EIGEN_CRITERIA = frozenset({Criterion.E, Criterion.ETILDE})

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
        Only old vertices whose id is at least this much lower than the robot's current
        vertex (the graph's latest id) are loop-closure candidates: ``id <= latest_id - gap``.
        The robot's own recent trail never closes loops, however far along a candidate the
        new vertex is, so a path back along the trail with no older vertex near it scores
        exactly like pure exploration of the same length.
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
    """What the geometry needs of a graph, built once per graph and model.

    ``tree`` holds the positions of the old vertices that may close loops: ids at most the
    latest id minus ``loop_closure_min_id_gap`` (a prefix, vertices being sorted by id).
    """

    tree: cKDTree | None
    latest: FloatArray

    @classmethod
    def of(cls, graph: PoseGraph, model: ExpectedGraphModel) -> _VertexIndex:
        if graph.node_count == 0:
            raise GraphError('an empty graph has no latest vertex to extend')
        if graph.poses is None:
            raise GraphError('expected graphs need vertex poses and this graph has none')
        width = 2 if graph.group is Group.SE2 else 3
        positions = np.ascontiguousarray(graph.poses[:, :width])
        eligible = int(
            np.searchsorted(graph.ids, int(graph.ids[-1]) - model.loop_closure_min_id_gap, 'right')
        )
        tree = None
        if model.loop_closure_radius > 0.0 and eligible > 0:
            tree = cKDTree(positions[:eligible])
        return cls(tree, positions[-1])


def _path_points(path: ArrayLike, graph: PoseGraph) -> FloatArray:
    points = np.asarray(path, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise GraphError(f'a path must be rows of (x, y) or (x, y, z), not shape {points.shape}')
    if points.shape[0] < 2:
        raise GraphError(f'a path needs at least two points, got {points.shape[0]}')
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
    return _headings(steps, np.zeros(steps.shape[0], dtype=np.int64))


def _headings(steps: FloatArray, first: IntArray) -> FloatArray:
    """Yaw of segments ``steps``; ``first[s]`` is the first segment of ``s``'s polyline."""
    planar = np.hypot(steps[:, 0], steps[:, 1]) > 0.0
    last_planar = np.maximum.accumulate(np.where(planar, np.arange(planar.size), -1))
    source = steps[np.maximum(last_planar, 0)]
    return np.where(last_planar >= first, np.arctan2(source[:, 1], source[:, 0]), 0.0)


@dataclass(frozen=True, eq=False)
class _ExtensionBatch:
    """The extensions of a batch of candidates as flat arrays, candidate after candidate.

    ``edges`` are in each candidate's own extended indexing (new vertices ``n .. n+k-1``),
    ``candidate`` says whose each edge is; each candidate's odometry edges come first, then
    its loop closures (by new vertex, then old index).
    """

    node_count: int
    first_id: int
    counts: IntArray
    poses: FloatArray
    path_lengths: FloatArray
    edges: IntArray
    information: FloatArray
    candidate: IntArray
    loop_closures: IntArray
    #: Per edge: whether it is a loop closure, and the factor on the model's matrix.
    is_loop: IntArray
    scale: FloatArray

    @cached_property
    def vertex_offsets(self) -> IntArray:
        return np.concatenate([[0], np.cumsum(self.counts)]).astype(np.int64)

    @cached_property
    def edge_offsets(self) -> IntArray:
        per = np.bincount(self.candidate, minlength=self.counts.size)
        return np.concatenate([[0], np.cumsum(per)]).astype(np.int64)

    def from_poses(self, graph_poses: FloatArray) -> FloatArray:
        """Pose of each edge's ``from`` vertex, ``(e, w)``."""
        start = self.edges[:, 0]
        new = start >= self.node_count
        rows = np.where(new, self.vertex_offsets[self.candidate] + start - self.node_count, 0)
        return np.where(new[:, None], self.poses[rows], graph_poses[np.where(new, 0, start)])

    def extension(self, i: int) -> GraphExtension:
        """Candidate ``i``'s :class:`GraphExtension`."""
        v0, v1 = int(self.vertex_offsets[i]), int(self.vertex_offsets[i + 1])
        e0, e1 = int(self.edge_offsets[i]), int(self.edge_offsets[i + 1])
        return GraphExtension(
            ids=self.first_id + np.arange(v1 - v0, dtype=np.int64),
            poses=self.poses[v0:v1],
            edges=self.edges[e0:e1],
            information=self.information[e0:e1],
            path_length=float(self.path_lengths[i]),
        )


def _extension_batch(
    graph: PoseGraph,
    paths: Sequence[ArrayLike],
    model: ExpectedGraphModel,
    index: _VertexIndex,
    bounds: Bounds = DEFAULT_BOUNDS,
) -> _ExtensionBatch:
    """The expected extensions of all ``paths`` at once (see :func:`candidate_extension`).

    ``bounds`` are checked before anything the size of the expected graphs is allocated.
    """
    if model.group is not graph.group:
        raise GraphError(
            f'the model is for {model.group.value} and the graph is {graph.group.value}'
        )
    n = graph.node_count
    dof = graph.dof
    count = len(paths)
    if count == 0:
        empty = np.zeros(0, dtype=np.int64)
        return _ExtensionBatch(
            n,
            int(graph.ids[-1]) + 1,
            empty,
            np.zeros((0, graph.group.pose_width)),
            np.zeros(0),
            np.zeros((0, 2), dtype=np.int64),
            np.zeros((0, dof, dof)),
            empty,
            empty,
            empty.astype(bool),
            np.zeros(0),
        )
    polylines = [_path_points(p, graph) for p in paths]
    sizes = np.array([p.shape[0] for p in polylines], dtype=np.int64)
    points = np.concatenate(polylines)
    finite = np.isfinite(points).all(axis=1)
    owner = np.repeat(np.arange(count), sizes)
    if not finite.all():
        raise GraphError(f'path {int(owner[np.flatnonzero(~finite)[0]])}: a point is not finite')
    far = coordinate_problem(points, bounds.max_coordinate)
    if far is not None:
        raise GraphError(f'path {int(owner[far[0]])}: {far[1]}')
    steps = np.diff(points, axis=0)
    lengths = np.linalg.norm(steps, axis=1)
    # Segments within one path, of non-zero length (repeated points are dropped).
    keep = (owner[1:] == owner[:-1]) & (lengths > 0.0)
    seg_path, seg_step, seg_length = owner[1:][keep], steps[keep], lengths[keep]
    seg_start = points[:-1][keep]
    totals = np.bincount(seg_path, weights=seg_length, minlength=count).astype(np.float64)
    if not (totals > 0.0).all():
        raise GraphError('a path has zero length (all its points coincide)')
    wanted = np.rint(totals / model.node_spacing)
    over = np.flatnonzero(wanted > bounds.max_new_vertices_per_candidate)
    if over.size:
        i = int(over[0])
        raise GraphError(
            f'path {i}: {totals[i]:.6g} m at node_spacing {model.node_spacing:g} m would add '
            f'{wanted[i]:.0f} vertices, over max_new_vertices_per_candidate '
            f'{bounds.max_new_vertices_per_candidate}'
        )
    seg_count = np.bincount(seg_path, minlength=count)
    seg_first = np.concatenate([[0], np.cumsum(seg_count)[:-1]])
    local_seg = np.arange(seg_path.size) - seg_first[seg_path]
    padded = np.zeros((count, int(seg_count.max())))
    padded[seg_path, local_seg] = seg_length
    ends = np.cumsum(padded, axis=1)
    ends[padded == 0.0] = np.inf
    vertex_counts = np.maximum(1, np.rint(totals / model.node_spacing)).astype(np.int64)
    vertex_path = np.repeat(np.arange(count), vertex_counts)
    offsets = np.concatenate([[0], np.cumsum(vertex_counts)])
    local = np.arange(vertex_path.size) - offsets[vertex_path]
    arc = totals[vertex_path] * (local + 1) / vertex_counts[vertex_path]
    which = np.minimum((ends[vertex_path] < arc[:, None]).sum(axis=1), seg_count[vertex_path] - 1)
    segment = seg_first[vertex_path] + which
    along = (arc - (ends[vertex_path, which] - seg_length[segment])) / seg_length[segment]
    positions = seg_start[segment] + along[:, None] * seg_step[segment]
    yaw = _headings(seg_step, seg_first[seg_path])[segment]

    odometry_from = np.where(local == 0, n - 1, n + local - 1)
    odometry = np.column_stack([odometry_from, n + local])
    step = totals[vertex_path] / vertex_counts[vertex_path]
    first_points = points[np.concatenate([[0], np.cumsum(sizes)[:-1]])]
    lead = np.linalg.norm(first_points - index.latest, axis=1)
    step = step + np.where(local == 0, lead[vertex_path], 0.0)
    scale = model.node_spacing / step if model.odometry_scale_with_distance else np.ones(step.size)
    odometry_info = scale[:, None, None] * model.odometry_information

    loop_vertex = np.zeros(0, dtype=np.int64)
    loop_old = np.zeros(0, dtype=np.int64)
    if index.tree is not None:
        # A throwaway tree of the new vertices: unbalanced and not compacted builds 3x faster.
        new_tree = cKDTree(positions, leafsize=32, compact_nodes=False, balanced_tree=False)
        near = new_tree.sparse_distance_matrix(
            index.tree, model.loop_closure_radius, output_type='ndarray'
        )
        loop_vertex = near['i'].astype(np.int64)
        loop_old = near['j'].astype(np.int64)
        limit = model.loop_closure_max_per_node
        if limit and loop_vertex.size:
            distance = np.linalg.norm(index.tree.data[loop_old] - positions[loop_vertex], axis=1)
            order = np.lexsort((loop_old, distance, loop_vertex))
            loop_vertex, loop_old = loop_vertex[order], loop_old[order]
            starts = np.flatnonzero(np.concatenate([[True], loop_vertex[1:] != loop_vertex[:-1]]))
            group_start = np.repeat(starts, np.diff(np.concatenate([starts, [loop_vertex.size]])))
            chosen = np.arange(loop_vertex.size) - group_start < limit
            loop_vertex, loop_old = loop_vertex[chosen], loop_old[chosen]
        order = np.lexsort((loop_old, loop_vertex))
        loop_vertex, loop_old = loop_vertex[order], loop_old[order]
    loop_path = vertex_path[loop_vertex]
    loop_edges = np.column_stack([n + local[loop_vertex], loop_old])
    loop_info = np.broadcast_to(model.loop_closure_information, (loop_vertex.size, dof, dof))

    candidate = np.concatenate([vertex_path, loop_path])
    is_loop = np.concatenate([np.zeros(vertex_path.size, bool), np.ones(loop_path.size, bool)])
    order = np.argsort(candidate, kind='stable')
    return _ExtensionBatch(
        n,
        int(graph.ids[-1]) + 1,
        vertex_counts,
        _yaw_pose_rows(graph.group, positions, yaw),
        totals,
        np.vstack([odometry, loop_edges]).astype(np.int64)[order],
        np.concatenate([odometry_info, loop_info])[order],
        candidate[order],
        np.bincount(loop_path, minlength=count),
        is_loop[order],
        np.concatenate([scale, np.ones(loop_path.size)])[order],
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
        from each new vertex to old vertices within ``loop_closure_radius`` whose id is at
        least ``loop_closure_min_id_gap`` below the latest vertex's (the robot's).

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
    return _extension_batch(graph, [path], model, _VertexIndex.of(graph, model)).extension(0)


def extend_graph(graph: PoseGraph, extension: GraphExtension) -> PoseGraph:
    """``graph`` with an extension's vertices and edges appended.

    The result is valid by construction (new ids exceed the old, every new edge touches a new
    vertex, information is PSD), so it is assembled without :meth:`PoseGraph.from_arrays`.
    """
    assert graph.poses is not None
    against = graph.reversed_information
    return PoseGraph(
        graph.group,
        np.concatenate([graph.ids, extension.ids]),
        np.vstack([graph.poses, extension.poses]),
        np.vstack([graph.edges, extension.edges]),
        np.concatenate([graph.information, extension.information]),
        anchor=graph.anchor,  # new vertices come after the old: the anchor keeps its index
        reversed_information=(
            None
            if against is None
            else np.concatenate([against, np.zeros_like(extension.information)])
        ),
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
    """

    utilities: FloatArray
    loop_closures: IntArray
    path_lengths: FloatArray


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
    (:meth:`~graph_opt.core.incremental.ExtensionScorer.extended_batch`); A, E and E~, which
    need full inverse columns and eigensolvers, per candidate.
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
        self._index = _VertexIndex.of(graph, model)
        self._current: FloatArray | None = None
        self._extensions: ExtensionScorer | None = None
        self._weight_ranges: dict[Criterion, tuple[float, float]] = {}
        if scoring is Scoring.INCREMENTAL:
            phi = edge_information(graph, frame)
            weights = {c: kiefer_matrix_norms(phi, c) for c in self.criteria}
            if graph.node_count > 1 and is_connected(
                graph.node_count, graph.edges, next(iter(weights.values()))
            ):
                self._extensions = ExtensionScorer(
                    graph.node_count, graph.gauge_edges, weights, spectrum
                )
                self._weight_ranges = {c: _positive_range(w) for c, w in weights.items()}
            # else a disconnected graph (or one edge of zero information): the incremental
            # updates need a factorization of the current graph, the rebuild does not.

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
        return self.evaluate(paths, utility).utilities

    def extensions(self, paths: Sequence[ArrayLike]) -> list[GraphExtension]:
        """Each path's :class:`GraphExtension` (as :func:`candidate_extension`), batched.

        Raises
        ------
        GraphError
            As :func:`candidate_extension`, for any path.
        """
        batch = _extension_batch(self.graph, paths, self.model, self._index, self.bounds)
        return [batch.extension(i) for i in range(len(paths))]

    def evaluate(self, paths: Sequence[ArrayLike], utility: Utility) -> CandidateScores:
        """Utilities, loop-closure counts and lengths of a batch (see :class:`CandidateScores`).

        Raises
        ------
        GraphError
            As :func:`candidate_extension`, for any path.
        """
        batch = _extension_batch(self.graph, paths, self.model, self._index, self.bounds)
        values = self._checked(batch, self._expected_criteria(batch))
        if utility is not Utility.ABSOLUTE:
            values = values - self.current()
            if utility is Utility.GAIN_PER_METRE:
                values = values / batch.path_lengths[:, None]
        return CandidateScores(
            np.asarray(values, dtype=np.float64).reshape(len(paths), len(self.criteria)),
            batch.loop_closures,
            batch.path_lengths,
        )

    def _rebuilt(self, batch: _ExtensionBatch, row: int) -> FloatArray:
        """Criteria of candidate ``row``'s expected graph, built and scored from scratch."""
        graph = extend_graph(self.graph, batch.extension(row))
        return _criteria_row(graph, self.criteria, self.frame, self.spectrum)

    def _checked(self, batch: _ExtensionBatch, values: FloatArray) -> FloatArray:
        """The incremental ``values`` after their accuracy check; the rebuild when it fails.

        Notes
        -----
        The low-rank updates (matrix determinant lemma, Woodbury) subtract quantities of the
        size of the largest weight ``gamma_j``; their rounding error relative to the result
        grows with the ratio ``r`` of the largest to the smallest positive weight of the
        current and new edges (per criterion). For ``r <=`` :data:`INCREMENTAL_RANGE` the
        result is taken as it is; beyond, the batch is rebuilt from scratch, candidate by
        candidate (counted in :attr:`fallbacks`); beyond :data:`TRUSTED_RANGE` neither is
        trusted and the batch is refused. A row that is not finite for finite input is
        rebuilt; if it stays not finite, the batch is refused.

        Raises
        ------
        GraphError
            Weights spanning more than :data:`TRUSTED_RANGE`, or criteria that are not finite.
        """
        if batch.counts.size == 0:
            return values
        if self._extensions is not None:
            ratio = 0.0
            for c, new in self._weights(batch).items():
                (low, high), (new_low, new_high) = self._weight_ranges[c], _positive_range(new)
                ratio = max(ratio, max(high, new_high) / min(low, new_low))
            if ratio > TRUSTED_RANGE:
                raise GraphError(
                    f'edge weights gamma_j span a ratio of {ratio:.3g} (over {TRUSTED_RANGE:g}): '
                    'criteria of the expected graphs cannot be computed accurately'
                )
            if ratio > INCREMENTAL_RANGE:
                self.fallbacks += 1
                values = np.array([self._rebuilt(batch, i) for i in range(values.shape[0])])
        values = np.array(values, dtype=np.float64)
        for row in np.flatnonzero(~np.isfinite(values).all(axis=1)):
            values[row] = self._rebuilt(batch, int(row))
        bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
        if bad.size:
            raise GraphError(f"path {int(bad[0])}: its expected graph's criteria are not finite")
        return values

    def _expected_criteria(self, batch: _ExtensionBatch) -> FloatArray:
        graph = self.graph
        total = batch.counts.size
        if total == 0:
            return np.zeros((0, len(self.criteria)))
        if self._extensions is None:
            return np.array([self._rebuilt(batch, i) for i in range(total)])
        if graph.node_count > 1 and _EIGEN_CRITERIA.intersection(self.criteria):
            self.current()  # finds the eigenvectors that warm-start E and E~
        weights = self._weights(batch)
        edges = self._gauged(batch.edges)
        self._extensions.prefetch(edges)
        values = self._extensions.extended_batch(batch.counts, edges, batch.candidate, weights)
        return np.column_stack([values[c] for c in self.criteria])

    def _gauged(self, edges: IntArray) -> IntArray:
        """Extension edges relabelled as :attr:`PoseGraph.gauge_edges` (anchor <-> vertex 0)."""
        anchor = self.graph.anchor
        if anchor == 0:
            return edges
        swapped = edges.copy()
        swapped[edges == 0], swapped[edges == anchor] = anchor, 0
        return swapped

    def _weights(self, batch: _ExtensionBatch) -> dict[Criterion, FloatArray]:
        """The new edges' weights ``gamma_j = ||Phi_j||_p`` per criterion (paper eq. 41)."""
        if self.frame is Frame.LOCAL:
            # Every new edge's information is the model's odometry or loop-closure matrix
            # times a positive factor, and Kiefer norms are homogeneous of degree 1.
            both = np.stack([self.model.odometry_information, self.model.loop_closure_information])
            return {
                c: np.where(batch.is_loop, norms[1], norms[0]) * batch.scale
                for c in self.criteria
                for norms in [kiefer_matrix_norms(both, c)]
            }
        assert self.graph.poses is not None
        from_poses = batch.from_poses(self.graph.poses)
        info = information_in_frame(self.graph.group, from_poses, batch.information, self.frame)
        return {c: kiefer_matrix_norms(info, c) for c in self.criteria}


#: Ratio of the largest to the smallest positive edge weight beyond which an incremental batch
#: is rebuilt instead (:meth:`CandidateScorer._checked`). The bundled datasets span at most
#: 6.7e8 (garage, E), most below 1e4; MITb with expected odometry information 1e10 I (ratio
#: 1e11) gives incremental A gains 0.5 % off the rebuild's.
INCREMENTAL_RANGE = 1e9
#: Beyond this ratio neither the incremental nor the rebuilt criteria are trusted: refused.
TRUSTED_RANGE = 1e12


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
