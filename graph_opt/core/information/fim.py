"""The Fisher information matrix of a pose graph, ``Y = sum_j E_j (x) Phi_j`` (paper eq. 29).

Edge information ``Phi_j`` can be taken in three frames (:class:`Frame`):

* ``LOCAL`` (default): as recorded, in the frame of the edge's ``from`` vertex.
* ``ROTATED``: ``Phi_j = Ad(R_wi^-1)^T Phi'_j Ad(R_wi^-1)``, the rotation of ``T_wi`` only.
* ``ADJOINT``: ``Phi_j = Ad(T_wi^-1)^T Phi'_j Ad(T_wi^-1)``, the paper's world-frame FIM (eq. 28).

Invariance to a change of world frame ``T_wi -> T_0 T_wi`` (tested): ``LOCAL`` ignores poses, so
every criterion is invariant; ``ROTATED`` changes ``Y`` by a block-orthogonal congruence, so
every criterion (and each ``||Phi_j||_p``) is invariant; ``ADJOINT`` is invariant only to world
rotations (``Ad`` of a rotation is orthogonal) and not to translations, which change the
spectra of ``Phi_j`` and ``Y``: its criteria depend on where the world origin is.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np
import scipy.sparse as sp

from graph_opt.core.base.errors import FrameError
from graph_opt.core.graph import lie
from graph_opt.core.graph.graph_structure import is_connected
from graph_opt.core.graph.pose_graph import FloatArray, Group, PoseGraph
from graph_opt.core.linalg.gauged import BlockLaplacian


class Frame(enum.Enum):
    """The frame edge information matrices are expressed in (see the module notes)."""

    LOCAL = 'local'
    ROTATED = 'rotated'
    ADJOINT = 'adjoint'


class Information(enum.Enum):
    """Which edge information the FIM is built from.

    ``RECORDED``: the matrices of the file. ``CONSTANT``: every edge gets the same
    :func:`constant_information` (the paper's constant-uncertainty case, Sec. V-A).
    """

    RECORDED = 'recorded'
    CONSTANT = 'constant'


#: The paper's constant edge FIM (Sec. V-A, eq. 47): non-isotropic, the translational
#: variances correlated; order ``x, y, theta`` as g2o's EDGE_SE2.
CONSTANT_INFORMATION_SE2: FloatArray = np.array(
    [[11.11, -3.0, 0.0], [-3.0, 6.25, 0.0], [0.0, 0.0, 250.0]]
)
#: Its SE(3) counterpart (the paper gives none), order ``x, y, z, rx, ry, rz`` as g2o's
#: EDGE_SE3:QUAT: the SE(2) translation block for ``x, y`` (correlated), ``z`` with ``y``'s
#: information 6.25, uncorrelated, and the SE(2) rotation information 250 on every axis.
CONSTANT_INFORMATION_SE3: FloatArray = np.zeros((6, 6))
CONSTANT_INFORMATION_SE3[:2, :2] = CONSTANT_INFORMATION_SE2[:2, :2]
CONSTANT_INFORMATION_SE3[2, 2] = CONSTANT_INFORMATION_SE2[1, 1]
CONSTANT_INFORMATION_SE3[3:, 3:] = CONSTANT_INFORMATION_SE2[2, 2] * np.eye(3)
CONSTANT_INFORMATION_SE2.setflags(write=False)
CONSTANT_INFORMATION_SE3.setflags(write=False)


def constant_information(group: Group) -> FloatArray:
    """The constant edge FIM ``Phi_bar`` of :data:`CONSTANT_INFORMATION_SE2` / ``_SE3``."""
    return (CONSTANT_INFORMATION_SE2 if group is Group.SE2 else CONSTANT_INFORMATION_SE3).copy()


def with_information(graph: PoseGraph, information: Information) -> PoseGraph:
    """``graph`` with its edge information as chosen (``CONSTANT``: every edge ``Phi_bar``).

    Notes
    -----
    With ``Phi_j = Phi_bar`` for all ``j`` the FIM is ``Y = L (x) Phi_bar`` (eq. 29 with the
    Kronecker product's associativity, eq. 30), whose eigenvalues are the products
    ``mu_k rho_b`` (eq. 33): every Kiefer mean factors, ``||Y||_p = ||L||_p ||Phi_bar||_p``
    (eq. 34, in both spectra), so ``L_gamma = ||Phi_bar||_p L`` has exactly the criteria of
    ``Y``. The constant replaces the recorded information in the local frame; use it with
    ``Frame.LOCAL`` (in the other frames ``Phi_j`` would vary again with the poses).
    """
    if information is Information.RECORDED:
        return graph
    phi = np.broadcast_to(constant_information(graph.group), graph.information.shape).copy()
    return dataclasses.replace(graph, information=phi, reversed_information=None)


def _adjoint(group: Group, t: FloatArray) -> FloatArray:
    return lie.se2_adjoint(t) if group is Group.SE2 else lie.se3_adjoint(t)


def information_in_frame(
    group: Group, from_poses: FloatArray | None, information: FloatArray, frame: Frame
) -> FloatArray:
    """Edge information ``Phi'_j`` (as recorded) expressed in ``frame``, ``(m, l, l)``.

    Parameters
    ----------
    group
        The pose group.
    from_poses
        Pose rows of each edge's ``from`` vertex, ``(m, 3)`` or ``(m, 7)``; unused (may be
        ``None``) for ``LOCAL``.
    information
        ``(m, l, l)`` recorded information.
    frame
        The target frame.

    Notes
    -----
    ``Phi_j = Ad(X_i^-1)^T Phi'_j Ad(X_i^-1)`` with ``X_i = T_wi`` (``ADJOINT``, paper eq. 28)
    or its rotation (``ROTATED``); ``Phi'_j`` as recorded (``LOCAL``).

    Raises
    ------
    FrameError
        When ``frame`` needs poses and ``from_poses`` is ``None``.
    """
    if frame is Frame.LOCAL or information.shape[0] == 0:
        return information
    if from_poses is None:
        raise FrameError(
            f'frame {frame.value!r} needs vertex poses and the graph has none '
            '(edges only, and not every vertex is reachable from the lowest id)'
        )
    if group is Group.SE2:
        t = lie.se2_to_matrix(from_poses)
    else:
        t = lie.se3_to_matrix(from_poses)
    if frame is Frame.ROTATED:
        d = t.shape[-1] - 1
        t[..., :d, d] = 0.0
    ad = _adjoint(group, lie.homogeneous_inverse(t))
    return np.swapaxes(ad, 1, 2) @ information @ ad


def frame_adjoints(graph: PoseGraph, frame: Frame) -> FloatArray | None:
    """``Ad(X_i)`` of every edge's ``from`` vertex for ``frame`` (``X_i = T_wi`` or its
    rotation), so ``Phi_j^-1 = Ad(X_i) Phi'_j^-1 Ad(X_i)^T``; None for ``LOCAL``, a graph
    without poses, or merged edges recorded both ways (no single ``X_i``)."""
    if frame is Frame.LOCAL or graph.poses is None or graph.reversed_information is not None:
        return None
    return pose_adjoints(graph.group, graph.poses[graph.edges[:, 0]], frame)


def pose_adjoints(group: Group, from_poses: FloatArray, frame: Frame) -> FloatArray:
    """``Ad(X_i)`` of pose rows ``(m, 3)`` or ``(m, 7)`` for ``frame`` (``ROTATED``: of the
    rotation only), ``(m, l, l)``: ``Phi_j = Ad(X_i)^-T Phi'_j Ad(X_i)^-1`` (eq. 28)."""
    t = lie.se2_to_matrix(from_poses) if group is Group.SE2 else lie.se3_to_matrix(from_poses)
    if frame is Frame.ROTATED:
        d = t.shape[-1] - 1
        t[..., :d, d] = 0.0
    return _adjoint(group, t)


def edge_information(graph: PoseGraph, frame: Frame = Frame.LOCAL) -> FloatArray:
    """The graph's edge information matrices ``Phi_j`` in ``frame``, ``(m, l, l)``.

    See :func:`information_in_frame`. A merged edge whose parallel edges were recorded in
    both directions (``i -> k`` and ``k -> i``, :attr:`PoseGraph.reversed_information`) gets
    each part transformed with the pose of the vertex it was recorded from, then summed:
    ``Phi_j = Ad(X_i^-1)^T Phi'_ik Ad(X_i^-1) + Ad(X_k^-1)^T Phi'_ki Ad(X_k^-1)`` (the
    same sum as over the unmerged edges, eq. 29). In ``LOCAL`` both parts are taken as
    recorded, as for unmerged edges.
    """
    if frame is Frame.LOCAL:
        return graph.information
    poses = None if graph.poses is None else graph.poses[graph.edges[:, 0]]
    against = graph.reversed_information
    if against is None:
        return information_in_frame(graph.group, poses, graph.information, frame)
    along = information_in_frame(graph.group, poses, graph.information - against, frame)
    assert graph.poses is not None
    other = graph.poses[graph.edges[:, 1]]
    return along + information_in_frame(graph.group, other, against, frame)


def fim_matrix(graph: PoseGraph, frame: Frame = Frame.LOCAL) -> BlockLaplacian:
    """The FIM ``Y = sum_j E_j (x) Phi_j`` (paper eq. 29) as a :class:`BlockLaplacian`."""
    roots = frame_square_roots(graph, frame)
    return BlockLaplacian(
        graph.node_count,
        graph.gauge_edges,
        edge_information(graph, frame),
        is_connected(graph.node_count, graph.edges),
        label='Y',
        roots=roots,
        root_blocks=None if roots is None else graph.information,
    )


def frame_square_roots(graph: PoseGraph, frame: Frame) -> FloatArray | None:
    """``S_j = C_j^T Ad(X_i^-1)`` with ``Phi'_j = C_j C_j^T`` (Cholesky of the recorded block),
    so ``S_j^T S_j = Phi_j`` in ``frame`` without factoring the frame's block.

    In the adjoint frame far from the origin ``Phi_j`` has condition ~1e12 and more from its
    lever arms alone; its own Cholesky (or ``eigh``) loses the weak directions, the recorded
    block's does not. None in the local frame, without poses, for merged edges recorded both
    ways, or when a recorded block is not positive definite (the caller's own roots then).
    """
    adjoints = frame_adjoints(graph, frame)
    if adjoints is None or graph.edge_count == 0:
        return None
    try:
        lower = np.linalg.cholesky(graph.information)
    except np.linalg.LinAlgError:
        return None
    inverse_adjoints = np.linalg.inv(adjoints)
    return np.asarray(np.swapaxes(lower, 1, 2) @ inverse_adjoints)


def fisher_information(graph: PoseGraph, frame: Frame = Frame.LOCAL) -> sp.csr_matrix:
    """The full FIM ``Y`` (paper eq. 29), assembled sparse, ``l n`` square.

    Examples
    --------
    >>> from graph_opt.core.graph.io import parse_g2o
    >>> g = parse_g2o('VERTEX_SE2 0 0 0 0\\nVERTEX_SE2 1 1 0 0\\n'
    ...               'EDGE_SE2 0 1 1 0 0 10 0 0 10 0 100\\n')
    >>> fisher_information(g).toarray()[:3, 3:].diagonal().tolist()
    [-10.0, -10.0, -100.0]
    """
    return fim_matrix(dataclasses.replace(graph, anchor=0), frame).matrix
