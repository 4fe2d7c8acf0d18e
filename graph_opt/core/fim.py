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

import enum

import numpy as np
import scipy.sparse as sp

from graph_opt.core import lie
from graph_opt.core.errors import FrameError
from graph_opt.core.gauged import BlockLaplacian
from graph_opt.core.graph_structure import is_connected
from graph_opt.core.pose_graph import FloatArray, Group, PoseGraph


class Frame(enum.Enum):
    """The frame edge information matrices are expressed in (see the module notes)."""

    LOCAL = 'local'
    ROTATED = 'rotated'
    ADJOINT = 'adjoint'


def _adjoint(group: Group, t: FloatArray) -> FloatArray:
    return lie.se2_adjoint(t) if group is Group.SE2 else lie.se3_adjoint(t)


def pose_matrices(graph: PoseGraph) -> FloatArray:
    """Homogeneous matrices of the graph's vertex poses.

    Raises
    ------
    FrameError
        When the graph has no poses.
    """
    if graph.poses is None:
        raise FrameError(
            'this frame needs vertex poses and the graph has none '
            '(edges only, and not every vertex is reachable from the lowest id)'
        )
    if graph.group is Group.SE2:
        return lie.se2_to_matrix(graph.poses)
    return lie.se3_to_matrix(graph.poses)


def edge_information(graph: PoseGraph, frame: Frame = Frame.LOCAL) -> FloatArray:
    """Edge information matrices ``Phi_j`` in ``frame``, shape ``(m, l, l)``.

    Notes
    -----
    ``Phi_j = Ad(X_i^-1)^T Phi'_j Ad(X_i^-1)`` with ``X_i = T_wi`` (``ADJOINT``, paper eq. 28)
    or its rotation (``ROTATED``); ``Phi'_j`` as recorded (``LOCAL``).
    """
    if frame is Frame.LOCAL or graph.edge_count == 0:
        return graph.information
    t = pose_matrices(graph)[graph.edges[:, 0]]
    if frame is Frame.ROTATED:
        t = t.copy()
        d = t.shape[-1] - 1
        t[..., :d, d] = 0.0
    ad = _adjoint(graph.group, lie.homogeneous_inverse(t))
    return np.swapaxes(ad, 1, 2) @ graph.information @ ad


def fim_matrix(graph: PoseGraph, frame: Frame = Frame.LOCAL) -> BlockLaplacian:
    """The FIM ``Y = sum_j E_j (x) Phi_j`` (paper eq. 29) as a :class:`BlockLaplacian`."""
    return BlockLaplacian(
        graph.node_count,
        graph.edges,
        edge_information(graph, frame),
        is_connected(graph.node_count, graph.edges),
    )


def fisher_information(graph: PoseGraph, frame: Frame = Frame.LOCAL) -> sp.csr_matrix:
    """The full FIM ``Y`` (paper eq. 29), assembled sparse, ``l n`` square.

    Examples
    --------
    >>> from graph_opt.core.io import parse_g2o
    >>> g = parse_g2o('VERTEX_SE2 0 0 0 0\\nVERTEX_SE2 1 1 0 0\\n'
    ...               'EDGE_SE2 0 1 1 0 0 10 0 0 10 0 100\\n')
    >>> fisher_information(g).toarray()[:3, 3:].diagonal().tolist()
    [-10.0, -10.0, -100.0]
    """
    return fim_matrix(graph, frame).matrix
