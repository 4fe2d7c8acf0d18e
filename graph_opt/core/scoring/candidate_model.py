"""The expected-graph model of a candidate path: what the robot's graph is predicted to gain.

An :class:`ExpectedGraphModel` says how the pose graph grows along a path (vertex spacing,
odometry and loop-closure information, loop-closure radius); a :class:`GraphExtension` is one
candidate's predicted new vertices and edges, which :func:`extend_graph` appends to the graph.
Where the vertices go and which edges are predicted is
:mod:`graph_opt.core.scoring.candidate_geometry`; the utilities are
:mod:`graph_opt.core.scoring.candidates`.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.graph.pose_graph import (
    FloatArray,
    Group,
    IntArray,
    PoseGraph,
    information_problems,
)
from graph_opt.core.information.fim import constant_information
from graph_opt.core.information.laplacian import accurate_norms


def _paper_information() -> FloatArray:
    return constant_information(Group.SE2)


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
        ``from`` vertex (tangent order as :mod:`graph_opt.core.graph.lie`).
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


def model_norms(
    model: ExpectedGraphModel, criteria: Sequence[Criterion]
) -> dict[Criterion, FloatArray]:
    """Per criterion, ``||Phi||_p`` of the model's odometry and loop-closure matrices, ``(2,)``
    (:func:`~graph_opt.core.information.laplacian.accurate_norms`, as the graph's edges).

    The norms of the last :data:`_KEPT_MODELS` models are kept, by their matrices' bytes: a
    node makes a scorer per graph update, with one model. The arrays are read-only.
    """
    both = np.stack([model.odometry_information, model.loop_closure_information])
    key = (tuple(criteria), both.tobytes())
    with _model_norms_lock:
        found = _kept_model_norms.get(key)
    if found is None:
        found = accurate_norms(criteria, both, both)
        for norms in found.values():
            norms.setflags(write=False)
        with _model_norms_lock:
            _kept_model_norms[key] = found
            while len(_kept_model_norms) > _KEPT_MODELS:
                del _kept_model_norms[next(iter(_kept_model_norms))]
    return found


#: Models whose matrices' norms :func:`model_norms` keeps.
_KEPT_MODELS = 8
_kept_model_norms: dict[tuple[tuple[Criterion, ...], bytes], dict[Criterion, FloatArray]] = {}
_model_norms_lock = threading.Lock()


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
