"""The paper authors' own graph format: ExplORB-SLAM's ``vertex_list`` and ``edge_list``.

ExplORB-SLAM (the ORB-SLAM2-based active SLAM of Placed & Castellanos) publishes its
covisibility graph as two ``std_msgs/Float64MultiArray`` with ONE layout dimension:
``dim[0].size`` = the total number of values, ``dim[0].stride`` = the row length, no labels.

* ``vertex_list``, rows of 8: ``ID, qw, qx, qy, qz, x, y, z`` of the keyframe's ``T_cw``
  (camera from world, ORB-SLAM2's ``KeyFrame::GetPose()``). The vertex pose is its inverse
  ``T_wc``.
* ``edge_list``, rows of 38: ``ID1, ID2`` and the ``6 x 6`` off-diagonal block ``H(ID1, ID2)``
  of the reduced camera Hessian, row-major, over ORB-SLAM's ``SE3Expmap`` tangent order
  (rotation, translation). Each covisible pair is written twice, once from each keyframe (the
  block transposed).

With ``graph_layout: explorb_slam`` the server reads these from ``pose_graph/vertices`` and
``pose_graph/edges`` (remap the authors' topics onto them) into the same
:class:`~.labelled.VertexTable` and :class:`~.labelled.EdgeTable` as the labelled layout, so
pairing and everything after it are shared.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from graph_opt.core.graph import lie
from graph_opt.core.graph.pose_graph import FloatArray, Group, PoseGraph
from graph_opt.ros.conversions.labelled import EdgeTable, VertexTable, edge_table, vertex_table
from graph_opt.ros.conversions.validation import NO_LIMITS, Limits, integer_ids, strided_table

#: Row lengths of ``vertex_list`` and ``edge_list``.
VERTEX_ROW = 8
EDGE_ROW = 38
#: Eigenvalues of an edge's information at or below this are set to 0 (the authors' cut-off).
EIGENVALUE_FLOOR = 1e-8
#: graph_opt's SE(3) tangent order (x, y, z, rx, ry, rz) read from SE3Expmap's (rx..rz, x..z).
_TANGENT_FROM_EXPMAP = np.array([3, 4, 5, 0, 1, 2])


def vertices_from_explorb(
    msg: Any, topic: str = 'pose_graph/vertices', limits: Limits = NO_LIMITS
) -> VertexTable:
    """Read ExplORB-SLAM's ``vertex_list``: SE(3) vertices, poses ``T_wc = T_cw^-1``.

    Raises
    ------
    MessageError
        Not one dimension, a stride other than 8, a size that is not whole rows, a data length
        that does not match, a value that is not finite, an id that is not an integer, a
        duplicate id, a zero quaternion.
    LimitError
        More rows than ``limits.max_nodes``.
    """
    table = strided_table(msg, topic, VERTEX_ROW, limits.max_nodes, 'vertices')
    ids = integer_ids(table[:, 0], topic, 'data', 'id')
    q_cw = table[:, [2, 3, 4, 1]]  # (qx, qy, qz, qw)
    norms = np.linalg.norm(q_cw, axis=1)
    safe = np.where(norms > 1e-12, norms, 1.0)[:, None]
    r_cw = lie.quaternion_to_matrix(q_cw / safe)
    t_wc = -np.einsum('nji,nj->ni', r_cw, table[:, 5:8])
    q_wc = np.column_stack([-q_cw[:, :3], q_cw[:, 3:]]) / safe
    q_wc[norms <= 1e-12] = 0.0
    return vertex_table(Group.SE3, ids, np.column_stack([t_wc, q_wc]), topic)


def edges_from_explorb(
    msg: Any, topic: str = 'pose_graph/edges', limits: Limits = NO_LIMITS
) -> EdgeTable:
    """Read ExplORB-SLAM's ``edge_list``: one SE(3) edge per covisible pair.

    Returns
    -------
    EdgeTable
        One edge per unordered pair ``{ID1, ID2}``, from the lower id to the higher, with
        information ``Phi`` over graph_opt's tangent order (x, y, z, rx, ry, rz); ``repaired``
        counts the edges whose ``Phi`` had a negative eigenvalue set to 0.

    Raises
    ------
    MessageError
        As :func:`vertices_from_explorb` (stride 38), or an edge joining a vertex to itself.
    LimitError
        More rows than ``limits.max_edges`` (rows, i.e. twice the pairs).

    Notes
    -----
    The reduced camera Hessian of a pose graph is ``Y = sum_j E_j (x) Phi_j`` (paper eq. 29),
    whose off-diagonal block for the pair ``(a, b)`` is ``-Phi_ab``; so the edge's information
    is the negated block, ``Phi = -H(a, b)``. An off-diagonal Hessian block need not be
    symmetric, nor its negation PSD, so each is made so, as the authors do when they weight
    their graph: ``Phi = V max(lambda, 0) V^T`` from the eigen-decomposition of the symmetric
    part ``-(H + H^T) / 2``, with eigenvalues at or below :data:`EIGENVALUE_FLOOR` (1e-8) set to
    0. Rows of the same pair (the block written from each keyframe, transposed) have the same
    symmetric part and are averaged. An edge whose symmetric part had an eigenvalue below
    ``-1e-8`` counts as repaired (``explorb_repaired_edges`` on diagnostics).
    """
    table = strided_table(msg, topic, EDGE_ROW, limits.max_edges, 'edge rows')
    raw_ids = integer_ids(table[:, :2], topic, 'data', 'vertex id')
    pairs = np.sort(raw_ids, axis=1)
    blocks = -table[:, 2:].reshape(-1, 6, 6)
    blocks = 0.5 * (blocks + np.swapaxes(blocks, 1, 2))
    blocks = blocks[:, _TANGENT_FROM_EXPMAP[:, None], _TANGENT_FROM_EXPMAP[None, :]]
    unique, inverse, counts = np.unique(pairs, axis=0, return_inverse=True, return_counts=True)
    summed = np.zeros((unique.shape[0], 6, 6))
    np.add.at(summed, inverse.reshape(-1), blocks)
    information, repaired = _authors_projection(summed / counts[:, None, None])
    return edge_table(Group.SE3, unique.astype(np.int64), information, topic, repaired)


def _authors_projection(symmetric: FloatArray) -> tuple[FloatArray, int]:
    """Symmetric matrices with eigenvalues ``<= 1e-8`` set to 0, and how many were negative."""
    if symmetric.shape[0] == 0:
        return symmetric, 0
    lam, vectors = np.linalg.eigh(symmetric)
    repaired = int((lam[:, 0] < -EIGENVALUE_FLOOR).sum())
    kept = np.where(lam > EIGENVALUE_FLOOR, lam, 0.0)
    projected = np.einsum('nik,nk,njk->nij', vectors, kept, vectors)
    return 0.5 * (projected + np.swapaxes(projected, 1, 2)), repaired


def explorb_tables(graph: PoseGraph) -> tuple[FloatArray, FloatArray]:
    """The ``vertex_list`` and ``edge_list`` rows ExplORB-SLAM would publish for an SE(3) graph.

    The inverse of :func:`vertices_from_explorb` and :func:`edges_from_explorb`: vertex rows
    ``ID, qw, qx, qy, qz, x, y, z`` of ``T_cw``, and for each edge two rows, ``a, b, H`` and
    ``b, a, H^T`` with ``H = -Phi`` over (rotation, translation). For recordings and tests.

    Returns
    -------
    tuple of numpy.ndarray
        ``(n, 8)`` vertex rows and ``(2m, 38)`` edge rows.
    """
    if graph.group is not Group.SE3 or graph.poses is None:
        raise ValueError('the ExplORB-SLAM layout is for SE(3) graphs with poses')
    poses = graph.poses
    r_wc = lie.quaternion_to_matrix(poses[:, 3:7])
    t_cw = -np.einsum('nji,nj->ni', r_wc, poses[:, :3])
    q_cw = np.column_stack([-poses[:, 3:6], poses[:, 6:7]]) / np.linalg.norm(
        poses[:, 3:7], axis=1, keepdims=True
    )
    vertices = np.column_stack([graph.ids, q_cw[:, 3], q_cw[:, :3], t_cw]).astype(np.float64)
    order = np.argsort(_TANGENT_FROM_EXPMAP)
    hessian = -graph.information[:, order[:, None], order[None, :]]
    ids = graph.ids[graph.edges].astype(np.float64)
    forward = np.column_stack([ids, hessian.reshape(-1, 36)])
    backward = np.column_stack([ids[:, ::-1], np.swapaxes(hessian, 1, 2).reshape(-1, 36)])
    edges = np.stack([forward, backward], axis=1).reshape(-1, EDGE_ROW)
    return vertices, edges
