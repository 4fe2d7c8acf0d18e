"""The GTSAM back end and the map-error metrics: evo's definitions, the noise model, and
which of graph_opt's frames the linearised FIM is."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
from graphs import dataset, random_poses, random_spd

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.graph import lie
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.fim import Frame, fim_matrix
from graph_opt.core.linalg.gauged import BlockLaplacian
from graph_opt.core.loop import backend
from graph_opt.core.loop.map_error import (
    absolute_trajectory_error,
    relative_pose_error,
    umeyama_alignment,
)


def test_hand_computed_ate_and_rpe() -> None:
    truth = lie.se2_to_matrix(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]))
    estimate = lie.se2_to_matrix(np.array([[0.0, 0.1, 0.0], [1.0, -0.2, 0.0], [2.0, 0.1, 0.0]]))
    # Centred, the offsets are orthogonal to the spread: the alignment is the identity, the
    # position errors 0.1, 0.2, 0.1; the steps (1, -0.3) and (1, 0.3) against (1, 0).
    assert absolute_trajectory_error(truth, estimate) == pytest.approx(math.sqrt(0.02))
    assert relative_pose_error(truth, estimate) == pytest.approx(0.3)


@pytest.mark.parametrize('group', [Group.SE2, Group.SE3])
def test_ate_and_rpe_are_evos(group: Group) -> None:
    from evo.core import metrics, sync  # noqa: F401
    from evo.core.trajectory import PoseTrajectory3D

    rng = np.random.default_rng(7)
    n = 40
    truth = backend.pose_matrices(group, random_poses(rng, group, n, 5.0))
    noise = backend.pose_matrices(group, random_poses(rng, group, n, 0.2))
    estimate = lie.se2_to_matrix(np.array([3.0, -2.0, 0.8])) if group is Group.SE2 else None
    moved = (estimate if estimate is not None else np.eye(4)) @ truth @ noise

    def embed(poses: np.ndarray) -> list[np.ndarray]:
        if group is Group.SE3:
            return list(poses)
        out = np.tile(np.eye(4), (poses.shape[0], 1, 1))
        out[:, :2, :2] = poses[:, :2, :2]
        out[:, :2, 3] = poses[:, :2, 2]
        return list(out)

    stamps = np.arange(n, dtype=float)
    reference = PoseTrajectory3D(poses_se3=embed(truth), timestamps=stamps)
    estimated = PoseTrajectory3D(poses_se3=embed(moved), timestamps=stamps)
    estimated.align(reference, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((reference, estimated))
    rpe = metrics.RPE(
        metrics.PoseRelation.translation_part, delta=1, delta_unit=metrics.Unit.frames
    )
    rpe.process_data((reference, PoseTrajectory3D(poses_se3=embed(moved), timestamps=stamps)))
    assert absolute_trajectory_error(truth, moved) == pytest.approx(
        ape.get_statistic(metrics.StatisticsType.rmse), rel=1e-9
    )
    assert relative_pose_error(truth, moved) == pytest.approx(
        rpe.get_statistic(metrics.StatisticsType.rmse), rel=1e-9
    )


def test_umeyama_recovers_a_rotation_and_metrics_reject_bad_input() -> None:
    rng = np.random.default_rng(2)
    points = rng.normal(size=(10, 3))
    rotation = lie.quaternion_to_matrix(np.array([0.3, -0.2, 0.5, 0.8]))
    r, t = umeyama_alignment(points, points @ rotation.T + [1.0, 2.0, 3.0])
    np.testing.assert_allclose(r, rotation, atol=1e-12)
    np.testing.assert_allclose(t, [1.0, 2.0, 3.0], atol=1e-12)
    one = np.eye(3)[None]
    with pytest.raises(GraphError, match='at least two poses'):
        relative_pose_error(one, one)
    with pytest.raises(GraphError, match='differ in shape'):
        absolute_trajectory_error(one, np.eye(4)[None])
    with pytest.raises(GraphError, match='finite'):
        absolute_trajectory_error(one, one * np.nan)


@pytest.mark.parametrize('group', [Group.SE2, Group.SE3])
def test_measurement_noise_has_the_edge_covariance(group: Group) -> None:
    import gtsam

    rng = np.random.default_rng(11)
    dof = group.dof
    # Anisotropic and correlated, translation and rotation apart: a wrong tangent order shows.
    information = random_spd(rng, dof, condition=50.0) * 100.0
    scale = np.diag([0.5] * 3 + [3.0] * (dof - 3))
    information = scale @ information @ scale
    truth = backend.pose_matrices(group, random_poses(rng, group, 2, 3.0))
    k = 20000
    ends = np.tile([0, 1], (k, 1))
    z = backend.draw_measurements(group, truth, ends, np.tile(information, (k, 1, 1)), rng)
    relative = lie.homogeneous_inverse(truth[0]) @ truth[1]
    log = gtsam.Pose2.Logmap if group is Group.SE2 else gtsam.Pose3.Logmap
    pose = (lambda m: gtsam.Pose2(*lie.se2_from_matrix(m))) if group is Group.SE2 else gtsam.Pose3
    xi = np.array([log(pose(lie.homogeneous_inverse(relative) @ m)) for m in z])
    if group is Group.SE3:
        xi = xi[:, [3, 4, 5, 0, 1, 2]]  # back to graph_opt's order, translation first
    covariance = np.cov(xi.T)
    expected = np.linalg.inv(information)
    spread = np.sqrt(np.outer(np.diag(expected), np.diag(expected)))
    np.testing.assert_allclose(covariance / spread, expected / spread, atol=0.04)


def _gtsam_hessian(graph: PoseGraph) -> tuple[sp.csc_matrix, np.ndarray]:
    assert graph.poses is not None and graph.anchor == 0
    poses = backend.pose_matrices(graph.group, graph.poses)
    ends = graph.edges
    measured = lie.homogeneous_inverse(poses[ends[:, 0]]) @ poses[ends[:, 1]]
    return backend.linearised_information(
        graph.group, ends, measured, graph.information, poses
    ), poses


@pytest.mark.parametrize('name', ['tinyGrid3D', 'MITb'])
def test_linearised_fim_is_the_adjoint_frame_at_the_to_vertex(name: str) -> None:
    graph = dataset(name)
    if graph.node_count > 200:
        graph = graph.induced_by_first(200)
    hessian, poses = _gtsam_hessian(graph)
    adjoint = lie.se2_adjoint if graph.group is Group.SE2 else lie.se3_adjoint
    # World-frame (left) perturbations: every edge's Jacobian is Ad(T_j^-1) [-I, I], so the
    # Hessian is the block Laplacian of Ad(T_j^-1)^T Phi Ad(T_j^-1) ...
    to_inverse = adjoint(lie.homogeneous_inverse(poses[graph.edges[:, 1]]))
    blocks = np.swapaxes(to_inverse, 1, 2) @ graph.information @ to_inverse
    world = BlockLaplacian(graph.node_count, graph.edges, blocks, True)
    # ... and GTSAM's right perturbations delta_i = Ad(T_i^-1) delta_w change it by the
    # congruence with blockdiag(Ad(T_i)).
    congruence = sp.block_diag([adjoint(p) for p in poses[1:]], format='csc')
    expected = congruence.T @ world.reduced @ congruence
    assert sp.linalg.norm(hessian - expected) <= 1e-10 * sp.linalg.norm(hessian)
    # det Ad = 1: D (and only D in general) is the to-vertex adjoint Laplacian's.
    d_world = world.criteria([Criterion.D])[Criterion.D]
    lu = sp.linalg.splu(hessian, diag_pivot_thresh=0.0)
    d_hessian = math.exp(np.sum(np.log(np.abs(lu.U.diagonal()))) / hessian.shape[0])
    assert d_hessian == pytest.approx(d_world, rel=1e-8)
    # graph_opt's frames: the adjoint one (eq. 28, at the from vertex) is the nearest in D.
    gaps = {
        frame: abs(fim_matrix(graph, frame).criteria([Criterion.D])[Criterion.D] - d_hessian)
        for frame in Frame
    }
    assert min(gaps, key=gaps.__getitem__) is Frame.ADJOINT


def test_optimise_recovers_the_truth_from_exact_measurements() -> None:
    graph = dataset('tinyGrid3D')
    assert graph.poses is not None
    poses = backend.pose_matrices(graph.group, graph.poses)
    measured = lie.homogeneous_inverse(poses[graph.edges[:, 0]]) @ poses[graph.edges[:, 1]]
    rng = np.random.default_rng(0)
    start = poses @ backend.pose_matrices(
        graph.group, random_poses(rng, graph.group, len(poses), 0.05)
    )
    start[0] = poses[0]
    estimate = backend.optimise(graph.group, graph.edges, measured, graph.information, start)
    np.testing.assert_allclose(estimate, poses, atol=1e-6)


def test_measured_graph_error_rejects_bad_routes() -> None:
    graph = dataset('tinyGrid3D')
    with pytest.raises(GraphError, match='at least two places'):
        backend.measured_graph_error(graph, [0], [], 0)
    with pytest.raises(GraphError, match='never visited'):
        backend.measured_graph_error(
            graph, [0, 1], [int(np.flatnonzero(graph.edges[:, 1] > 1)[0])], 0
        )
