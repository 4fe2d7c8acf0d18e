"""Frames of the edge information: invariance to the world frame, and the adjoint by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from graphs import (
    PROPERTY,
    assert_close,
    assert_criteria_close,
    change_world,
    matrix_pose,
    pose_matrix,
    random_pose_graph,
    random_spd,
    random_transform,
)
from hypothesis import given
from hypothesis import strategies as st

from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.criteria.analysis import fim_criteria, laplacian_bounds, laplacian_criteria
from graph_opt.core.graph import lie
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.fim import Frame, edge_information

# --- the adjoint from its definition -----------------------------------------------------


def hat(group: Group, xi: np.ndarray) -> np.ndarray:
    """Lie algebra element of a tangent vector, translation first (g2o's order)."""
    if group is Group.SE2:
        rho, theta = xi[:2], xi[2]
        return np.array([[0.0, -theta, rho[0]], [theta, 0.0, rho[1]], [0.0, 0.0, 0.0]])
    rho, phi = xi[:3], xi[3:]
    m = np.zeros((4, 4))
    m[:3, :3] = [[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]]
    m[:3, 3] = rho
    return m


def vee(group: Group, m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat`."""
    if group is Group.SE2:
        return np.array([m[0, 2], m[1, 2], m[1, 0]])
    return np.array([m[0, 3], m[1, 3], m[2, 3], m[2, 1], m[0, 2], m[1, 0]])


def adjoint_by_definition(group: Group, t: np.ndarray) -> np.ndarray:
    """``Ad_T`` column by column: ``(Ad_T xi)^ = T xi^ T^-1`` on the basis vectors."""
    dof = group.dof
    t_inv = np.linalg.inv(t)
    return np.column_stack([vee(group, t @ hat(group, e) @ t_inv) for e in np.eye(dof)])


def lie_pose(group: Group, t: np.ndarray) -> np.ndarray:
    """A pose row of ``t`` (SE2 angle, SE3 quaternion ``qx, qy, qz, qw``), by hand."""
    row = matrix_pose(group, t)
    np.testing.assert_allclose(pose_matrix(group, row), t, atol=1e-12)
    return row


@pytest.mark.parametrize('group', list(Group))
def test_adjoint_by_definition_satisfies_the_exponential_identity(group: Group) -> None:
    rng = np.random.default_rng(7)
    for _ in range(5):
        t = random_transform(rng, group, 5.0)
        ad = adjoint_by_definition(group, t)
        xi = 0.1 * rng.standard_normal(group.dof)
        left = t @ scipy.linalg.expm(hat(group, xi)) @ np.linalg.inv(t)
        right = scipy.linalg.expm(hat(group, ad @ xi))
        np.testing.assert_allclose(left, right, atol=1e-12)
        # the core's closed forms are the same matrices
        core = lie.se2_adjoint(t) if group is Group.SE2 else lie.se3_adjoint(t)
        np.testing.assert_allclose(core, ad, atol=1e-12)


@pytest.mark.parametrize('group', list(Group))
def test_adjoint_edge_information_by_hand(group: Group) -> None:
    rng = np.random.default_rng(8 + group.dof)
    t_from = random_transform(rng, group, 4.0)
    t_to = random_transform(rng, group, 4.0)
    poses = np.array([lie_pose(group, t) for t in (t_from, t_to)])
    phi = random_spd(rng, group.dof, 50.0)
    graph = PoseGraph.from_arrays(group, [3, 8], poses, [(3, 8)], phi[None])
    ad = adjoint_by_definition(group, np.linalg.inv(t_from))
    expected = ad.T @ phi @ ad
    np.testing.assert_allclose(
        edge_information(graph, Frame.ADJOINT)[0],
        expected,
        rtol=1e-10,
        atol=1e-10 * np.abs(expected).max(),
    )
    r_from = t_from.copy()
    r_from[:-1, -1] = 0.0
    ad_r = adjoint_by_definition(group, np.linalg.inv(r_from))
    np.testing.assert_allclose(
        edge_information(graph, Frame.ROTATED)[0],
        ad_r.T @ phi @ ad_r,
        rtol=1e-10,
        atol=1e-10 * np.abs(phi).max(),
    )
    np.testing.assert_array_equal(edge_information(graph, Frame.LOCAL)[0], phi)
    # the edge's *from* vertex sets the frame, even when it has the higher id
    flipped = PoseGraph.from_arrays(group, [8, 3], poses, [(8, 3)], phi[None])
    np.testing.assert_allclose(
        edge_information(flipped, Frame.ADJOINT)[0],
        expected,
        rtol=1e-10,
        atol=1e-10 * np.abs(expected).max(),
    )


# --- invariance to a change of world frame -----------------------------------------------


def _pure_rotation(t: np.ndarray) -> np.ndarray:
    r = t.copy()
    r[:-1, -1] = 0.0
    return r


@PROPERTY
@given(
    random_pose_graph(max_nodes=8, spread=5.0),
    st.integers(0, 2**32 - 1),
    st.sampled_from(Spectrum),
)
def test_local_and_rotated_criteria_ignore_the_world_frame(
    graph: PoseGraph, seed: int, spectrum: Spectrum
) -> None:
    t0 = random_transform(np.random.default_rng(seed), graph.group, 20.0)
    moved = change_world(graph, t0)
    for frame in (Frame.LOCAL, Frame.ROTATED):
        assert_criteria_close(
            fim_criteria(moved, frame, spectrum),
            fim_criteria(graph, frame, spectrum),
            1e-9,
            f'Y {frame.value}',
        )
        assert_criteria_close(
            laplacian_criteria(moved, frame, spectrum),
            laplacian_criteria(graph, frame, spectrum),
            1e-9,
            f'L_gamma {frame.value}',
        )
        for c, (low, high) in laplacian_bounds(graph, frame, spectrum).items():
            moved_low, moved_high = laplacian_bounds(moved, frame, spectrum)[c]
            assert_close(moved_low, low, 1e-9, f'{c.value} lower')
            assert_close(moved_high, high, 1e-9, f'{c.value} upper')
    np.testing.assert_array_equal(edge_information(moved), edge_information(graph))


@PROPERTY
@given(
    random_pose_graph(max_nodes=8, spread=5.0),
    st.integers(0, 2**32 - 1),
    st.sampled_from(Spectrum),
)
def test_adjoint_criteria_ignore_a_world_rotation(
    graph: PoseGraph, seed: int, spectrum: Spectrum
) -> None:
    r0 = _pure_rotation(random_transform(np.random.default_rng(seed), graph.group, 1.0))
    moved = change_world(graph, r0)
    assert_criteria_close(
        fim_criteria(moved, Frame.ADJOINT, spectrum),
        fim_criteria(graph, Frame.ADJOINT, spectrum),
        1e-9,
        'Y adjoint',
    )
    # a rotation's adjoint is orthogonal, so every ||Phi_j||_p is unchanged too
    assert_criteria_close(
        laplacian_criteria(moved, Frame.ADJOINT, spectrum),
        laplacian_criteria(graph, Frame.ADJOINT, spectrum),
        1e-9,
        'L_gamma adjoint',
    )


@pytest.mark.parametrize('group', list(Group))
def test_adjoint_criteria_depend_on_the_world_origin(group: Group) -> None:
    rng = np.random.default_rng(21)
    n = 6
    edges = [(k, k + 1) for k in range(n - 1)] + [(0, n - 1)]
    poses = np.array([lie_pose(group, random_transform(rng, group, 2.0)) for _ in range(n)])
    info = np.array([random_spd(rng, group.dof, 10.0) for _ in edges])
    graph = PoseGraph.from_arrays(group, range(n), poses, edges, info)
    shift = np.eye(group.dof // 3 + 2)
    shift[:-1, -1] = 25.0
    moved = change_world(graph, shift)
    before = fim_criteria(graph, Frame.ADJOINT)
    after = fim_criteria(moved, Frame.ADJOINT)
    # the translation enters Ad(T^-1): the rotational information leaks into translation
    assert abs(after[Criterion.T] - before[Criterion.T]) > 1e-3 * before[Criterion.T]
    changed = [c for c in ALL_CRITERIA if not math.isclose(after[c], before[c], rel_tol=1e-6)]
    assert Criterion.T in changed and len(changed) >= 3, changed
    # while T of Y still equals T of L_gamma in that frame (eq. 42 holds in every frame)
    assert_close(
        laplacian_criteria(moved, Frame.ADJOINT)[Criterion.T],
        after[Criterion.T],
        1e-12,
        'T adjoint',
    )
    # and the local frame does not care
    assert_criteria_close(fim_criteria(moved), fim_criteria(graph), 1e-12, 'local')


# --- parallel edges recorded in both directions ------------------------------------------


def _frame_transform(group: Group, frame: Frame, t_from: np.ndarray) -> np.ndarray:
    """The map ``Ad(X^-1)`` of a frame for an edge recorded from pose ``t_from``, by hand."""
    if frame is Frame.LOCAL:
        return np.eye(group.dof)
    x = t_from.copy()
    if frame is Frame.ROTATED:
        x[:-1, -1] = 0.0
    return adjoint_by_definition(group, np.linalg.inv(x))


def _dense_reference(
    group: Group,
    frame: Frame,
    transforms: list[np.ndarray],
    raw_edges: list[tuple[int, int]],
    raw_information: list[np.ndarray],
) -> dict[Criterion, float]:
    """Criteria of ``Y_r = sum_j E_j (x) Phi_j`` over the *unmerged* edges, densely."""
    dof, n = group.dof, len(transforms)
    y = np.zeros((n * dof, n * dof))
    for (i, k), phi_rec in zip(raw_edges, raw_information, strict=True):
        ad = _frame_transform(group, frame, transforms[i])
        phi = ad.T @ phi_rec @ ad
        for a, c, sign in ((i, i, 1.0), (k, k, 1.0), (i, k, -1.0), (k, i, -1.0)):
            y[a * dof : (a + 1) * dof, c * dof : (c + 1) * dof] += sign * phi
    reduced = y[dof:, dof:]
    lam = np.linalg.eigvalsh(0.5 * (reduced + reduced.T))
    size = lam.size
    return {
        Criterion.ETILDE: float(lam[-1]),
        Criterion.T: float(lam.sum() / size),
        Criterion.D: float(np.exp(np.log(lam).sum() / size)),
        Criterion.A: float(size / (1.0 / lam).sum()),
        Criterion.E: float(lam[0]),
    }


@pytest.mark.parametrize('group', list(Group))
@pytest.mark.parametrize('frame', list(Frame))
def test_reversed_parallel_edges_are_transformed_before_they_are_merged(
    group: Group, frame: Frame
) -> None:
    """``i -> k`` and ``k -> i`` between one pair: each part in its own frame, then summed."""
    from graph_opt.core.growth.experiment import run_experiment

    rng = np.random.default_rng(31 + group.dof)
    n = 7
    transforms = [random_transform(rng, group, 6.0) for _ in range(n)]
    poses = np.array([lie_pose(group, t) for t in transforms])
    raw_edges = [(k, k + 1) for k in range(n - 1)]
    # parallel edges: reversed (2 <- 1 twice, 4 <- 3), same direction (5 -> 6), a reversed
    # loop closure (0 <- 5) and a pair recorded only against the merged direction's first
    raw_edges += [(2, 1), (2, 1), (4, 3), (5, 6), (5, 0), (0, 5)]
    raw_information = [random_spd(rng, group.dof, 30.0) for _ in raw_edges]
    graph = PoseGraph.from_arrays(
        group, np.arange(n) * 10, poses, np.array(raw_edges) * 10, np.array(raw_information)
    )
    assert graph.edge_count == n  # every parallel edge merged
    assert graph.reversed_information is not None
    expected = _dense_reference(group, frame, transforms, raw_edges, raw_information)
    assert_criteria_close(fim_criteria(graph, frame), expected, 1e-9, f'criteria {frame}')
    last = run_experiment(graph, frame=frame).steps[-1]
    assert last.fim is not None
    assert_criteria_close(last.fim, expected, 1e-9, f'experiment {frame}')
    # merging the reversed edges in the wrong frame would have shown (not a vacuous test)
    if frame is not Frame.LOCAL:
        wrong = dict(
            zip(
                ALL_CRITERIA,
                fim_criteria(
                    PoseGraph(group, graph.ids, graph.poses, graph.edges, graph.information),
                    frame,
                ).values(),
                strict=True,
            )
        )
        assert max(abs(wrong[c] - expected[c]) / expected[c] for c in ALL_CRITERIA) > 1e-6
