"""Block Laplacians: sparse criteria against dense references, spectra and degenerate cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from graphs import (
    PROPERTY,
    assert_close,
    assert_criteria_close,
    dense_fim,
    dense_laplacian,
    make_graph,
    random_pose_graph,
    random_poses,
    random_psd,
    random_spd,
    tree_edges,
)
from hypothesis import given
from hypothesis import strategies as st

from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum, kiefer_mean
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.fim import Frame, edge_information, fim_matrix, fisher_information
from graph_opt.core.information.laplacian import laplacian_of_edges, weighted_laplacian
from graph_opt.core.linalg.gauged import BlockLaplacian, Method

ZERO_WHEN_DEGENERATE = (Criterion.D, Criterion.A, Criterion.E)
I3 = np.diag([10.0, 10.0, 100.0])


def _reduced(matrix: np.ndarray, b: int, spectrum: Spectrum) -> np.ndarray:
    return matrix[b:, b:] if spectrum is Spectrum.ANCHORED else matrix


# --- assembly ----------------------------------------------------------------------------


@PROPERTY
@given(random_pose_graph(), st.sampled_from(Frame))
def test_fim_is_the_kronecker_sum_of_edge_generators(graph: PoseGraph, frame: Frame) -> None:
    phi = edge_information(graph, frame)
    expected = dense_fim(graph, phi)
    got = fisher_information(graph, frame).toarray()
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
    y = fim_matrix(graph, frame)
    np.testing.assert_allclose(y.reduced.toarray(), got[graph.dof :, graph.dof :], atol=0)
    v = np.random.default_rng(0).standard_normal(y.size)
    np.testing.assert_allclose(
        y.apply_reduced(v), expected[graph.dof :, graph.dof :] @ v, rtol=1e-10, atol=1e-10
    )


def test_weighted_laplacian_is_the_sum_of_weighted_generators() -> None:
    edges = np.array([[0, 1], [1, 2], [2, 0], [2, 3], [1, 2]])
    w = np.array([1.0, 2.0, 0.5, 4.0, 3.0])
    got = weighted_laplacian(4, edges, w).toarray()
    np.testing.assert_array_equal(got, dense_laplacian(4, edges.tolist(), w))
    np.testing.assert_array_equal(got.sum(axis=1), np.zeros(4))


# --- sparse against dense ----------------------------------------------------------------


@PROPERTY
@given(
    random_pose_graph(max_nodes=13),
    st.sampled_from(Frame),
    st.sampled_from(Spectrum),
)
def test_sparse_criteria_match_dense_and_eigh(
    graph: PoseGraph, frame: Frame, spectrum: Spectrum
) -> None:
    y = fim_matrix(graph, frame)
    assert not y.degenerate
    sparse = y.criteria(spectrum=spectrum)
    dense = y.dense_criteria(spectrum=spectrum, method=Method.DENSE)
    eigh = y.dense_criteria(spectrum=spectrum, method=Method.EIGH)
    assert_criteria_close(sparse, dense, 1e-8, f'{frame.value} {spectrum.value} sparse vs dense')
    assert_criteria_close(sparse, eigh, 1e-8, f'{frame.value} {spectrum.value} sparse vs eigh')
    # and the dense references against numpy on a matrix built from the definition
    lam = np.linalg.eigvalsh(
        _reduced(dense_fim(graph, edge_information(graph, frame)), graph.dof, spectrum)
    )
    lam = lam[graph.dof :] if spectrum is Spectrum.NONZERO else lam
    assert lam.size == y.size == graph.dof * (graph.node_count - 1)
    oracle = {c: kiefer_mean(lam, c) for c in ALL_CRITERIA}
    assert_criteria_close(dense, oracle, 1e-8, 'dense vs numpy oracle')
    assert_close(y.log_det(spectrum), float(np.log(lam).sum()), 1e-9, 'log det')
    assert_close(y.trace_of_inverse(spectrum), float(np.sum(1 / lam)), 1e-8, 'tr inverse')


@PROPERTY
@given(random_pose_graph(), st.sampled_from(Method))
def test_nonzero_spectrum_is_the_unreduced_spectrum_without_the_gauge_zeros(
    graph: PoseGraph, method: Method
) -> None:
    if method is Method.SPARSE:
        method = Method.DENSE
    y = fim_matrix(graph)
    b = graph.dof
    full = np.linalg.eigvalsh(dense_fim(graph))
    assert np.all(np.abs(full[:b]) <= 1e-9 * full[-1])  # the gauge: 1 (x) I_b
    got = y.eigenvalues(Spectrum.NONZERO, method)
    np.testing.assert_allclose(got, full[b:], rtol=1e-8)
    anchored = y.eigenvalues(Spectrum.ANCHORED, method)
    np.testing.assert_allclose(anchored, np.linalg.eigvalsh(dense_fim(graph)[b:, b:]), rtol=1e-8)
    # Cauchy interlacing: removing the anchor block can only lower eigenvalues
    assert np.all(anchored <= got * (1 + 1e-9))


# --- degenerate cases --------------------------------------------------------------------


@pytest.mark.parametrize('spectrum', list(Spectrum))
def test_disconnected_graph_has_zero_d_a_e_and_no_exception(spectrum: Spectrum) -> None:
    graph = make_graph(Group.SE2, [0, 1, 2, 3, 4], [(0, 1), (2, 3), (3, 4)], [I3, 2 * I3, I3])
    y = fim_matrix(graph)
    assert y.degenerate
    assert y.log_det(spectrum) == -math.inf
    assert y.trace_of_inverse(spectrum) == math.inf
    assert y.smallest_eigenvalue(spectrum) == 0.0
    sparse = y.criteria(spectrum=spectrum)
    for method in (Method.DENSE, Method.EIGH):
        dense = y.dense_criteria(spectrum=spectrum, method=method)
        for c in ZERO_WHEN_DEGENERATE:
            assert sparse[c] == 0.0 and dense[c] == 0.0, (c, method)
        assert_close(sparse[Criterion.T], dense[Criterion.T], 1e-12, 'T')
        assert_close(sparse[Criterion.ETILDE], dense[Criterion.ETILDE], 1e-12, 'Etilde')
    trace = dense_fim(graph).trace() - (0 if spectrum is Spectrum.NONZERO else 120.0)
    assert sparse[Criterion.T] == pytest.approx(trace / 12)


def test_disconnected_laplacian_zero_weight_edge() -> None:
    # an edge of weight 0 carries no information: the graph counts as disconnected
    lap = laplacian_of_edges(3, np.array([[0, 1], [1, 2]]), np.array([1.0, 0.0]))
    assert not lap.connected and lap.degenerate
    assert lap.criterion(Criterion.D) == 0.0
    assert lap.criterion(Criterion.T) == pytest.approx(0.5)


def test_single_vertex_criteria_are_nan() -> None:
    graph = PoseGraph.from_arrays(
        Group.SE3, [4], np.array([[0, 0, 0, 0, 0, 0, 1.0]]), np.zeros((0, 2)), np.zeros((0, 6, 6))
    )
    y = fim_matrix(graph)
    assert y.size == 0
    for spectrum in Spectrum:
        assert all(math.isnan(v) for v in y.criteria(spectrum=spectrum).values())
        eigh = y.dense_criteria(spectrum=spectrum, method=Method.EIGH)
        assert all(math.isnan(v) for v in eigh.values())


def test_empty_graph_criteria_are_nan() -> None:
    graph = PoseGraph.from_arrays(Group.SE2, [], None, np.zeros((0, 2)), np.zeros((0, 3, 3)))
    assert graph.node_count == 0
    assert all(math.isnan(v) for v in fim_matrix(graph).criteria().values())


@pytest.mark.parametrize('nodes', [1, 2, 3])
def test_dense_method_handles_a_graph_without_edges(nodes: int) -> None:
    """Method.DENSE must agree with Method.EIGH on edgeless graphs (NaN, or 0 for D/A/E).

    Regression: ``BlockLaplacian.eigenvalues(method=Method.DENSE)`` used to call
    ``scipy.sparse.block_diag`` on an empty list of blocks and raise ``ValueError: need at
    least one array to concatenate`` for any graph with no edges.
    """
    graph = PoseGraph.from_arrays(
        Group.SE2, list(range(nodes)), None, np.zeros((0, 2)), np.zeros((0, 3, 3))
    )
    y = fim_matrix(graph)
    for spectrum in Spectrum:
        eigh = y.dense_criteria(spectrum=spectrum, method=Method.EIGH)
        dense = y.dense_criteria(spectrum=spectrum, method=Method.DENSE)
        sparse = y.criteria(spectrum=spectrum)
        for c in ALL_CRITERIA:
            assert dense[c] == pytest.approx(eigh[c], nan_ok=True), c
            assert sparse[c] == pytest.approx(eigh[c], nan_ok=True), c


def test_rank_deficient_information_with_exact_zero_pivot_is_degenerate() -> None:
    no_rotation = np.diag([10.0, 10.0, 0.0])
    graph = make_graph(Group.SE2, [0, 1, 2], [(0, 1), (1, 2)], [no_rotation, no_rotation])
    y = fim_matrix(graph)
    assert y.degenerate
    assert y.log_det() == -math.inf
    c = y.criteria()
    assert [c[k] for k in ZERO_WHEN_DEGENERATE] == [0.0, 0.0, 0.0]
    assert c[Criterion.T] == pytest.approx(60.0 / 6)  # (2 * 20 + 20) / N


SINGULAR_INTEGER_BLOCK = np.array([[18.0, 6.0, 9.0], [6.0, 4.0, 2.0], [9.0, 2.0, 5.0]])


def test_rank_deficient_information_is_degenerate_without_an_exact_zero_pivot() -> None:
    """A singular ``Y_r`` must be degenerate: D = A = E = 0, never a negative A.

    Core bug: ``block_factor.Factor`` calls the matrix singular only when a pivot is exactly
    ``<= 0``. For two SE2 vertices joined by one edge with the rank-2 information
    ``[[18, 6, 9], [6, 4, 2], [9, 2, 5]]`` (``= G G^T``, ``G = [[-3, -3], [-2, 0], [-1, -2]]``,
    determinant exactly 0), ``Y_r`` is that matrix, SuperLU's last pivot is round-off, and
    ``degenerate`` is False, D = 2.3e-5, A = -7.8e-16 (negative), E = 4.4e-17, log det -32.
    """
    assert round(np.linalg.det(SINGULAR_INTEGER_BLOCK)) == 0
    graph = make_graph(Group.SE2, [0, 1], [(0, 1)], [SINGULAR_INTEGER_BLOCK])
    y = fim_matrix(graph)
    c = y.criteria()
    assert c[Criterion.A] >= 0.0, f'negative A-opt {c[Criterion.A]!r}'
    assert y.degenerate, f'singular Y_r not degenerate: {c}'
    assert [c[k] for k in ZERO_WHEN_DEGENERATE] == [0.0, 0.0, 0.0]
    assert y.log_det() == -math.inf


def test_rank_deficient_trees_are_always_degenerate() -> None:
    """On a tree ``det(Y_r) = det(B_r)^2 prod det(Phi_j)``: one singular block, singular Y_r.

    Seeded sweep over random trees whose edge blocks all have rank < l (same core bug as
    above: some are not reported degenerate and get non-zero D, A, E).
    """
    rng = np.random.default_rng(2024)
    wrong = []
    for trial in range(150):
        group = Group.SE2 if trial % 2 else Group.SE3
        n = int(rng.integers(2, 8))
        edges = [(int(rng.integers(0, k)), k) for k in range(1, n)]
        blocks = [random_psd(rng, group.dof, int(rng.integers(1, group.dof))) for _ in edges]
        y = fim_matrix(make_graph(group, range(n), edges, blocks))
        c = y.criteria(which=ZERO_WHEN_DEGENERATE)
        if not y.degenerate or any(v != 0.0 for v in c.values()):
            wrong.append((trial, group.value, n, {k.value: v for k, v in c.items()}))
    assert wrong == [], f'{len(wrong)} of 150 singular trees not degenerate, e.g. {wrong[:3]}'


def test_rank_deficient_blocks_can_still_give_a_regular_fim() -> None:
    """Parallel rank-2 edges whose information sums to full rank: merged, regular, exact."""
    a = np.diag([10.0, 10.0, 0.0])
    b = np.diag([0.0, 5.0, 50.0])
    graph = make_graph(Group.SE2, [0, 1, 2], [(0, 1), (0, 1), (1, 2), (1, 2)], [a, b, a, b])
    assert graph.edge_count == 2
    y = fim_matrix(graph)
    assert not y.degenerate
    # Y_r = [[2S, -S], [-S, S]] with S = diag(10, 15, 50): eigenvalues s (3 +- sqrt 5) / 2
    s = np.array([10.0, 15.0, 50.0])
    lam = np.sort(np.concatenate([s * (3 - math.sqrt(5)) / 2, s * (3 + math.sqrt(5)) / 2]))
    expected = {c: kiefer_mean(lam, c) for c in ALL_CRITERIA}
    assert_criteria_close(y.criteria(), expected, 1e-12, 'sparse')
    assert_criteria_close(y.dense_criteria(), expected, 1e-12, 'dense')


def test_block_laplacian_direct_use() -> None:
    """A BlockLaplacian by hand: the unit path 0-1-2 has ``L_r = [[2, -1], [-1, 1]]``."""
    lap = BlockLaplacian(3, np.array([[0, 1], [1, 2]]), np.ones((2, 1, 1)), True)
    assert lap.block == 1 and lap.size == 2
    lam = np.array([(3 - math.sqrt(5)) / 2, (3 + math.sqrt(5)) / 2])
    assert_criteria_close(
        lap.criteria(), {c: kiefer_mean(lam, c) for c in ALL_CRITERIA}, 1e-12, 'path'
    )
    assert lap.log_det() == pytest.approx(0.0, abs=1e-15)  # det L_r = 1 spanning tree
    nonzero = lap.criteria(spectrum=Spectrum.NONZERO)
    assert nonzero[Criterion.E] == pytest.approx(1.0) and nonzero[
        Criterion.ETILDE
    ] == pytest.approx(3.0)
    assert lap.log_det(Spectrum.NONZERO) == pytest.approx(math.log(3.0))


@pytest.mark.parametrize(('group', 'n'), [(Group.SE2, 40), (Group.SE3, 22)])
@pytest.mark.parametrize('spectrum', list(Spectrum))
def test_sparse_matches_dense_beyond_the_small_matrix_shortcut(
    group: Group, n: int, spectrum: Spectrum
) -> None:
    """``N > 64``: the extreme eigenvalues come from Lanczos, not from a dense shortcut."""
    rng = np.random.default_rng(n)
    edges = tree_edges([int(rng.integers(0, k)) for k in range(1, n)], rng.random(n - 1) < 0.5)
    for _ in range(n // 2):
        i, k = (int(v) for v in rng.choice(n, 2, replace=False))
        edges.append((i, k))
    info = [random_spd(rng, group.dof, 1e3) for _ in edges]
    graph = make_graph(group, range(100, 100 + n), edges, info, random_poses(rng, group, n, 5.0))
    for frame in Frame:
        y = fim_matrix(graph, frame)
        assert y.size > 64
        assert_criteria_close(
            y.criteria(spectrum=spectrum),
            y.dense_criteria(spectrum=spectrum, method=Method.DENSE),
            1e-8,
            f'{group.value} {frame.value} {spectrum.value}',
        )
