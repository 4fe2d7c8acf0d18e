"""The geometry of candidate paths: new vertices placed along a path, predicted edges found.

:func:`candidate_extension` places the new vertices along a candidate path (spacing and headings
from the model, :func:`segment_headings`), chains them from the latest vertex by odometry edges
and predicts loop closures to old vertices nearby (a k-d tree of the graph's positions, built
once per graph); many candidates share one vectorised pass. :func:`expected_graph` is the
whole expected :class:`~graph_opt.core.graph.pose_graph.PoseGraph` of one path.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.limits import DEFAULT_BOUNDS, Bounds, coordinate_problem
from graph_opt.core.graph.pose_graph import FloatArray, Group, IntArray, PoseGraph
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel, GraphExtension, extend_graph


@dataclass(frozen=True, eq=False)
class VertexIndex:
    """What the geometry needs of a graph, built once per graph and model.

    The old vertices that may close loops are those of ids at most the latest id minus
    ``loop_closure_min_id_gap`` (a prefix, vertices being sorted by id): ``tree`` holds the
    first of them and ``tail`` the positions of the rest, searched by a small tree of their own
    (:attr:`tail_tree`; a search the nearest-neighbour query cannot decide takes one tree of
    both, :attr:`whole_tree`). A graph that grew from the last one indexed (its eligible
    positions start with the tree's, bit for bit: a keyframe added and no pose moved) reuses
    that tree, at most :data:`MOST_TAIL` vertices behind; any other graph gets a tree of its
    own.
    """

    tree: cKDTree | None
    latest: FloatArray
    tail: FloatArray

    @classmethod
    def of(cls, graph: PoseGraph, model: ExpectedGraphModel) -> VertexIndex:
        if graph.node_count == 0:
            raise GraphError('an empty graph has no latest vertex to extend')
        if graph.poses is None:
            raise GraphError('expected graphs need vertex poses and this graph has none')
        width = 2 if graph.group is Group.SE2 else 3
        positions = np.ascontiguousarray(graph.poses[:, :width])
        eligible = int(
            np.searchsorted(graph.ids, int(graph.ids[-1]) - model.loop_closure_min_id_gap, 'right')
        )
        if model.loop_closure_radius <= 0.0 or eligible == 0:
            return cls(None, positions[-1], positions[:0])
        with _kept_lock:
            tree = _kept_tree[0]
            if (
                tree is None
                or not tree.n <= eligible <= tree.n + MOST_TAIL
                or tree.m != width
                or not np.array_equal(tree.data, positions[: tree.n])
            ):
                tree = _kept_tree[0] = _tree_of(positions[:eligible])
        return cls(tree, positions[-1], positions[tree.n : eligible])

    @cached_property
    def tail_tree(self) -> cKDTree | None:
        """A tree of ``tail`` (``None`` when it is empty)."""
        return _tree_of(self.tail) if self.tail.shape[0] else None

    @cached_property
    def whole_tree(self) -> cKDTree | None:
        """One tree of every eligible position (``tree``'s and ``tail``'s)."""
        if self.tree is None or self.tail.shape[0] == 0:
            return self.tree
        return _tree_of(np.concatenate([self.tree.data, self.tail]))


#: Most eligible vertices a reused tree leaves to the tail (:class:`VertexIndex`).
MOST_TAIL = 64
#: The tree of the last graph indexed, reused by the graphs grown from it.
_kept_tree: list[cKDTree | None] = [None]
_kept_lock = threading.Lock()


def _tree_of(positions: FloatArray) -> cKDTree:
    # Only ever searched within a radius or for a few nearest (the same pairs in any tree):
    # unbalanced and not compacted builds 2.5x faster (10,000 vertices: 0.9 ms).
    return cKDTree(positions, leafsize=32, compact_nodes=False, balanced_tree=False)


def _path_points(path: ArrayLike, graph: PoseGraph, index: int) -> FloatArray:
    points = np.asarray(path, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise GraphError(
            f'path {index}: must be rows of (x, y) or (x, y, z), not shape {points.shape}'
        )
    if points.shape[0] < 2:
        raise GraphError(f'path {index}: needs at least two points, got {points.shape[0]}')
    if graph.group is Group.SE2:
        return points[:, :2]
    if points.shape[1] == 3:
        return points
    assert graph.poses is not None
    z = np.full((points.shape[0], 1), graph.poses[-1, 2])
    return np.hstack([points, z])


def _polylines(paths: Sequence[ArrayLike], graph: PoseGraph) -> tuple[FloatArray, IntArray]:
    """Every path's points, one after the other, in the graph's width, and how many each has.

    Paths of one shape (a planner's usual batch) are converted at once; any other batch path
    by path (:func:`_path_points`, which names the path a bad one is).
    """
    width = 2 if graph.group is Group.SE2 else 3
    try:
        stacked = np.asarray(paths, dtype=np.float64)
    except (ValueError, TypeError):
        stacked = None  # ragged, or not numbers: path by path
    if (
        stacked is not None
        and stacked.ndim == 3
        and stacked.shape[1] >= 2
        and stacked.shape[2] in (width, 3)
    ):
        count, size = stacked.shape[:2]
        return stacked[:, :, :width].reshape(-1, width), np.full(count, size, dtype=np.int64)
    polylines = [_path_points(p, graph, i) for i, p in enumerate(paths)]
    sizes = np.array([p.shape[0] for p in polylines], dtype=np.int64)
    return np.concatenate(polylines), sizes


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
class ExtensionBatch:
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
    candidate: IntArray
    loop_closures: IntArray
    #: Per edge: whether it is a loop closure, and the factor on the model's matrix.
    is_loop: IntArray
    scale: FloatArray
    #: The model whose matrices the edges' information is made of.
    model: ExpectedGraphModel

    @cached_property
    def information(self) -> FloatArray:
        """``(e, l, l)`` information of each edge: the model's loop-closure matrix, or its
        odometry matrix times the edge's ``scale`` (made when asked: D and T in the local
        frame need only the norms of the model's two matrices)."""
        odometry = self.scale[:, None, None] * self.model.odometry_information
        loop = self.model.loop_closure_information
        return np.where(self.is_loop[:, None, None], loop, odometry)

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


def extension_batch(
    graph: PoseGraph,
    paths: Sequence[ArrayLike],
    model: ExpectedGraphModel,
    index: VertexIndex,
    bounds: Bounds = DEFAULT_BOUNDS,
) -> ExtensionBatch:
    """The expected extensions of all ``paths`` at once (see :func:`candidate_extension`).

    ``bounds`` are checked before anything the size of the expected graphs is allocated.
    """
    if model.group is not graph.group:
        raise GraphError(
            f'the model is for {model.group.value} and the graph is {graph.group.value}'
        )
    n = graph.node_count
    count = len(paths)
    if count == 0:
        empty = np.zeros(0, dtype=np.int64)
        return ExtensionBatch(
            n,
            int(graph.ids[-1]) + 1,
            empty,
            np.zeros((0, graph.group.pose_width)),
            np.zeros(0),
            np.zeros((0, 2), dtype=np.int64),
            empty,
            empty,
            empty.astype(bool),
            np.zeros(0),
            model,
        )
    points, sizes = _polylines(paths, graph)
    finite = np.isfinite(points).all(axis=1)
    owner = np.repeat(np.arange(count), sizes)
    if not finite.all():
        raise GraphError(f'path {int(owner[np.flatnonzero(~finite)[0]])}: a point is not finite')
    far = coordinate_problem(points, bounds.max_coordinate)
    if far is not None:
        raise GraphError(f'path {int(owner[far[0]])}: {far[1]}')
    steps = np.diff(points, axis=0)
    lengths = _row_norms(steps)
    # Segments within one path, of non-zero length (repeated points are dropped).
    keep = (owner[1:] == owner[:-1]) & (lengths > 0.0)
    seg_path, seg_step, seg_length = owner[1:][keep], steps[keep], lengths[keep]
    seg_start = points[:-1][keep]
    totals = np.bincount(seg_path, weights=seg_length, minlength=count).astype(float, copy=False)
    if not (totals > 0.0).all():
        i = int(np.flatnonzero(~(totals > 0.0))[0])
        raise GraphError(f'path {i}: zero length (all its points coincide)')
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
    vertex_counts = np.maximum(1, wanted).astype(np.int64)
    vertex_path = np.repeat(np.arange(count), vertex_counts)
    offsets = np.concatenate([[0], np.cumsum(vertex_counts)])
    local = np.arange(vertex_path.size) - offsets[vertex_path]
    total_at, count_at = totals[vertex_path], vertex_counts[vertex_path]
    arc = total_at * (local + 1) / count_at
    which, end = _segments_at(seg_length, seg_count, seg_first, vertex_path, arc)
    segment = seg_first[vertex_path] + which
    along = (arc - (end - seg_length[segment])) / seg_length[segment]
    positions = seg_start[segment] + along[:, None] * seg_step[segment]
    yaw = _headings(seg_step, seg_first[seg_path])[segment]

    odometry_from = np.where(local == 0, n - 1, n + local - 1)
    odometry = np.column_stack([odometry_from, n + local])
    scale = np.ones(vertex_path.size)
    if model.odometry_scale_with_distance:
        step = total_at / count_at
        first_points = points[np.concatenate([[0], np.cumsum(sizes)[:-1]])]
        step[offsets[:-1]] += _row_norms(first_points - index.latest)  # the lead-in
        scale = model.node_spacing / step

    loop_vertex = np.zeros(0, dtype=np.int64)
    loop_old = np.zeros(0, dtype=np.int64)
    if index.tree is not None:
        limit = model.loop_closure_max_per_node
        found = _nearest_queried(index, positions, model.loop_closure_radius, limit)
        if found is None:
            whole = index.whole_tree
            assert whole is not None
            # A throwaway tree of the new vertices (unbalanced, not compacted: 3x faster).
            near = _tree_of(positions).sparse_distance_matrix(
                whole, model.loop_closure_radius, output_type='ndarray'
            )
            loop_vertex = near['i'].astype(np.int64)
            loop_old = near['j'].astype(np.int64)
            if limit and loop_vertex.size:
                distance = _row_norms(whole.data[loop_old] - positions[loop_vertex])
                loop_vertex, loop_old = _nearest(loop_vertex, loop_old, distance, limit)
            order = np.lexsort((loop_old, loop_vertex))
            loop_vertex, loop_old = loop_vertex[order], loop_old[order]
        else:
            loop_vertex, loop_old = found
            if limit > 1:  # the query's pairs come by new vertex, nearest first
                order = np.lexsort((loop_old, loop_vertex))
                loop_vertex, loop_old = loop_vertex[order], loop_old[order]
    loop_path = vertex_path[loop_vertex]
    loop_edges = np.column_stack([n + local[loop_vertex], loop_old])

    candidate = np.concatenate([vertex_path, loop_path])
    is_loop = np.concatenate([np.zeros(vertex_path.size, bool), np.ones(loop_path.size, bool)])
    order = np.argsort(candidate, kind='stable')
    return ExtensionBatch(
        n,
        int(graph.ids[-1]) + 1,
        vertex_counts,
        _yaw_pose_rows(graph.group, positions, yaw),
        totals,
        np.vstack([odometry, loop_edges]).astype(np.int64)[order],
        candidate[order],
        np.bincount(loop_path, minlength=count),
        is_loop[order],
        np.concatenate([scale, np.ones(loop_path.size)])[order],
        model,
    )


#: Most entries of the ``(vertices, segments)`` table that places a batch's new vertices on
#: their segments in one vectorised pass (32 MB of float64); a larger batch is placed path by
#: path, in memory of the order of its points and new vertices.
PLACEMENT_BUDGET = 1 << 22


def _segments_at(
    seg_length: FloatArray,
    seg_count: IntArray,
    seg_first: IntArray,
    vertex_path: IntArray,
    arc: FloatArray,
) -> tuple[IntArray, FloatArray]:
    """For each new vertex (of path ``vertex_path`` at arc length ``arc`` along it): the index
    of its segment within its path and the arc length at that segment's end.

    The segment is the first whose cumulative end is not below ``arc`` (the last one when
    rounding puts ``arc`` past every end). Within :data:`PLACEMENT_BUDGET` one padded table
    of every path's cumulative ends serves the whole batch; beyond, each path's ends are
    searched on their own (the same cumulative sums, so the same values bit for bit), so that
    memory never grows with (new vertices) x (segments of the longest path).
    """
    count = seg_count.size
    longest = int(seg_count.max())
    if max(count, vertex_path.size) * longest <= PLACEMENT_BUDGET:
        seg_path = np.repeat(np.arange(count), seg_count)
        local_seg = np.arange(seg_path.size) - seg_first[seg_path]
        padded = np.zeros((count, longest))
        padded[seg_path, local_seg] = seg_length
        ends = np.cumsum(padded, axis=1)
        ends[padded == 0.0] = np.inf
        which = np.minimum(
            (ends[vertex_path] < arc[:, None]).sum(axis=1), seg_count[vertex_path] - 1
        )
        return which, ends[vertex_path, which]
    which = np.empty(vertex_path.size, dtype=np.int64)
    end = np.empty(vertex_path.size)
    starts = np.concatenate([[0], np.cumsum(np.bincount(vertex_path, minlength=count))])
    for p in range(count):
        v0, v1 = int(starts[p]), int(starts[p + 1])
        s0 = int(seg_first[p])
        ends = np.cumsum(seg_length[s0 : s0 + int(seg_count[p])])
        found = np.minimum(np.searchsorted(ends, arc[v0:v1], 'left'), ends.size - 1)
        which[v0:v1] = found
        end[v0:v1] = ends[found]
    return which, end


#: Relative gap below which two distances from one new vertex count as tied
#: (:func:`_nearest_queried`): far above the rounding of a k-d tree's distances.
_TIE = 1e-9


def _nearest_queried(
    index: VertexIndex, positions: FloatArray, radius: float, limit: int
) -> tuple[IntArray, IntArray] | None:
    """The pairs ``(new vertex, old vertex)`` of :func:`_nearest` (the ``limit`` nearest old
    vertices within ``radius`` of each new one) from one k-nearest query of the index's tree
    and one of its tail's (:attr:`VertexIndex.tail_tree`), or ``None`` when that cannot
    decide them: no limit (every old vertex within the radius is wanted), a limit beyond 8, or
    a tie (to :data:`_TIE`) between the ``limit``-th and the next nearest, or a distance within
    :data:`_TIE` of the radius, where the order among equals is by old index and the radius
    inclusive.
    """
    tree = index.tree
    if tree is None or limit == 0 or limit > 8 or positions.shape[0] == 0:
        return None
    bound = radius * (1 + _TIE)
    distance, old = tree.query(positions, k=limit + 1, distance_upper_bound=bound)
    tail = index.tail_tree
    if tail is not None:
        # The tail's own nearest (its tree's), after the tree's: the limit + 1 nearest of both.
        k = min(limit + 1, tail.n)
        to_tail, at = tail.query(positions, k=k, distance_upper_bound=bound)
        shape = (positions.shape[0], k)
        distance = np.concatenate([distance, to_tail.reshape(shape)], axis=1)
        old = np.concatenate([old, tree.n + at.reshape(shape)], axis=1)
        nearest = np.argsort(distance, axis=1, kind='stable')[:, : limit + 1]
        distance = np.take_along_axis(distance, nearest, axis=1)
        old = np.take_along_axis(old, nearest, axis=1)
    near_radius = np.abs(distance - radius) <= _TIE * radius
    kept, next_one = distance[:, limit - 1], distance[:, limit]
    with np.errstate(invalid='ignore'):  # inf - inf where fewer than limit + 1 are near
        tied = np.isfinite(next_one) & (next_one - kept <= _TIE * radius)
    if near_radius.any() or tied.any():
        return None
    within = np.isfinite(distance[:, :limit])
    vertex = np.repeat(np.arange(positions.shape[0], dtype=np.int64), limit).reshape(-1, limit)
    return vertex[within], old[:, :limit][within].astype(np.int64)


def _row_norms(rows: FloatArray) -> FloatArray:
    """Euclidean norm of each row of a ``(N, 2)`` or ``(N, 3)`` array.

    The squares added left to right, as ``np.linalg.norm(rows, axis=1)`` adds them along a
    short row (so the same values bit for bit, ``test_candidate_geometry``), without its
    per-row reduction: a quarter of its time on 14,000 rows.
    """
    total = rows[:, 0] * rows[:, 0]
    for k in range(1, rows.shape[1]):
        total = total + rows[:, k] * rows[:, k]
    return np.sqrt(total)


def _nearest(
    vertex: IntArray, old: IntArray, distance: FloatArray, limit: int
) -> tuple[IntArray, IntArray]:
    """The pairs ``(vertex, old)`` that are among the ``limit`` nearest of their ``vertex``:
    by ``distance``, ties by ``old``; grouped by ``vertex``, nearest first.

    ``limit == 1`` (the default model's) takes each group's minimum by two ``reduceat`` passes
    over one stable sort by ``vertex``, the same pairs as the general three-key ``lexsort``
    (a third of its time on 14,000 pairs).

    Examples
    --------
    >>> v, o = np.array([1, 0, 1, 0, 1]), np.array([5, 7, 3, 2, 4])
    >>> d = np.array([0.5, 0.2, 0.5, 0.9, 0.1])
    >>> [a.tolist() for a in _nearest(v, o, d, 1)], [a.tolist() for a in _nearest(v, o, d, 2)]
    ([[0, 1], [7, 4]], [[0, 0, 1, 1], [7, 2, 4, 3]])
    """
    if limit == 1:
        order = np.argsort(vertex, kind='stable')
        vertex, old, distance = vertex[order], old[order], distance[order]
        starts = np.flatnonzero(np.concatenate([[True], vertex[1:] != vertex[:-1]]))
        sizes = np.diff(np.concatenate([starts, [vertex.size]]))
        nearest = np.repeat(np.minimum.reduceat(distance, starts), sizes)
        tied = np.where(distance == nearest, old, np.iinfo(np.int64).max)
        return vertex[starts], np.minimum.reduceat(tied, starts)
    order = np.lexsort((old, distance, vertex))
    vertex, old = vertex[order], old[order]
    starts = np.flatnonzero(np.concatenate([[True], vertex[1:] != vertex[:-1]]))
    group_start = np.repeat(starts, np.diff(np.concatenate([starts, [vertex.size]])))
    chosen = np.arange(vertex.size) - group_start < limit
    return vertex[chosen], old[chosen]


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
    return extension_batch(graph, [path], model, VertexIndex.of(graph, model)).extension(0)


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
