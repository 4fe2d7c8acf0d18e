"""The growth's band (:mod:`graph_opt.core.growth.growth_band`) against dense matrices.

The band kept vertex by vertex must be the band of the block Laplacian assembled densely
from the same edges; its solves, shifted solves and Gershgorin bound must be those of the
dense matrix; and the growth's E and E~ taken through it must match dense eigenvalues at
every step, for a chain and for a narrow graph with local scan matches, in both spectrum
conventions.
"""

from __future__ import annotations

import numpy as np
import pytest
from graphs import assert_growth_matches_prefix_criteria, dense_block_laplacian

from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.graph.pose_graph import PoseGraph
from graph_opt.core.growth import growing_inverse
from graph_opt.core.growth.growing_inverse import GrowingInverse
from graph_opt.core.growth.growth import fim_growth, growth_order, laplacian_growth
from graph_opt.core.growth.growth_band import MAX_GROWTH_BAND, GrowthBand
from graph_opt.core.information.fim import Frame, edge_information
from graph_opt.core.information.synthetic import chain_graph


def _random_spd(rng: np.random.Generator, count: int, b: int) -> np.ndarray:
    a = rng.standard_normal((count, b, b))
    return a @ a.transpose(0, 2, 1) + 0.5 * np.eye(b)


def _narrow_graph(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Odometry, a scan match two and three poses back, and a self-loop; block 3."""
    rng = np.random.default_rng(seed)
    edges = [(i, i + 1) for i in range(n - 1)]
    edges += [(i, i + 2) for i in range(0, n - 2, 3)]
    edges += [(i, i + 3) for i in range(1, n - 3, 7)]
    edges += [(5, 5)]
    pairs = np.array(edges)
    pairs = pairs[np.argsort(pairs.max(axis=1), kind='stable')]
    return pairs, _random_spd(rng, len(pairs), 3)


@pytest.mark.parametrize('block', [1, 3])
def test_band_is_the_dense_matrix_band_at_every_step(block: int) -> None:
    edges, blocks = _narrow_graph(40)
    blocks = blocks[:, :block, :block]
    band = GrowthBand(block, 40)
    u = None
    for k in range(1, 40):
        new = edges.max(axis=1) == k
        band.add_edges(edges[new], blocks[new])
        upto = edges.max(axis=1) <= k
        dense = dense_block_laplacian(k + 1, edges[upto], blocks[upto])
        for spectrum, first in ((Spectrum.ANCHORED, block), (Spectrum.NONZERO, 0)):
            m = dense[first:, first:]
            got = band._slice(k + 1, spectrum)
            u = got.shape[0] - 1
            for d in range(u + 1):
                # Equal up to the order of the sums (rounding of the last bit).
                assert np.allclose(
                    got[d, : max(m.shape[0] - d, 0)], np.diag(m, -d), rtol=1e-14, atol=1e-13
                )
            assert np.all(np.triu(np.tril(m, -(u + 1))) == 0.0)  # nothing beyond the band
            assert band.gershgorin_bound(k + 1, spectrum) == pytest.approx(
                np.abs(m).sum(axis=1).max(), rel=1e-14
            )
    assert not band.exceeded
    assert u == 4 * block - 1  # an edge three poses back: w = 3


@pytest.mark.parametrize(('block', 'odometry_only'), [(3, False), (1, False), (1, True)])
def test_band_solves_and_shifted_solves_are_the_dense_ones(
    block: int, odometry_only: bool
) -> None:
    """Banded Cholesky, and for a scalar chain (tridiagonal) ``L D L^T``, against dense."""
    edges, blocks = _narrow_graph(60, seed=1)
    if odometry_only:
        chain = edges[:, 1] - edges[:, 0] == 1
        edges, blocks = edges[chain], blocks[chain]
    blocks = blocks[:, :block, :block]
    band = GrowthBand(block, 60)
    band.add_edges(edges, blocks)
    assert band.half_bandwidth == (1 if odometry_only else 4 * block - 1)
    dense = dense_block_laplacian(60, edges, blocks)
    rhs = np.random.default_rng(2).standard_normal(59 * block)
    solve = band.solver(60, Spectrum.ANCHORED)
    assert solve is not None
    expected = np.linalg.solve(dense[block:, block:], rhs)
    assert np.allclose(solve(rhs), expected, rtol=1e-10, atol=1e-12 * np.abs(expected).max())
    sigma = 1.000001 * band.gershgorin_bound(60, Spectrum.NONZERO)
    shifted = band.solver(60, Spectrum.NONZERO, sigma)
    assert shifted is not None
    full = np.random.default_rng(3).standard_normal(60 * block)
    expected = np.linalg.solve(sigma * np.eye(60 * block) - dense, full)
    assert np.allclose(shifted(full), expected, rtol=1e-10, atol=1e-12 * np.abs(expected).max())
    # Below the top eigenvalue the shifted matrix is indefinite: no factorization.
    assert band.solver(60, Spectrum.NONZERO, 0.5 * np.linalg.eigvalsh(dense)[-1]) is None


def test_band_is_given_up_at_the_first_wide_edge_and_a_singular_matrix_has_no_solver() -> None:
    band = GrowthBand(1, 30)
    band.add_edges(np.array([[0, 1], [1, 2]]), np.ones((2, 1, 1)))
    assert band.solver(3, Spectrum.ANCHORED) is not None
    assert band.solver(4, Spectrum.ANCHORED) is None  # vertex 3 has no edge yet: singular
    band.add_edges(np.array([[2, 3 + MAX_GROWTH_BAND]]), np.ones((1, 1, 1)))
    assert band.exceeded
    assert band.solver(3, Spectrum.ANCHORED) is None


def _narrow_pose_graph(n: int) -> PoseGraph:
    """An SE(2) path with a scan match two poses back at every fourth pose, random FIMs."""
    chain = chain_graph(n)
    extra = np.array([(i, i + 2) for i in range(0, n - 2, 4)])
    edges = np.vstack([chain.edges, extra])
    information = _random_spd(np.random.default_rng(5), len(edges), 3) * 50.0
    graph = PoseGraph.from_arrays(chain.group, chain.ids, chain.poses, edges, information)
    return growth_order(graph)


@pytest.mark.parametrize('spectrum', [Spectrum.ANCHORED, Spectrum.NONZERO])
@pytest.mark.parametrize('graph_kind', ['chain', 'varying chain', 'narrow'])
def test_growth_e_and_etilde_through_the_band_match_dense_eigenvalues(
    spectrum: Spectrum, graph_kind: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_dense_power_iteration(*args: object) -> None:
        raise AssertionError('E came from the kept inverse, not the band')

    monkeypatch.setattr(growing_inverse, '_dominant_eigenpair', no_dense_power_iteration)
    graph = {
        'chain': lambda: chain_graph(150),
        # information 0.5-2x from edge to edge: E~ certified by Lanczos at a cost that sends
        # the next steps to shift-invert on the band
        'varying chain': lambda: chain_graph(150, varying=True),
        'narrow': lambda: _narrow_pose_graph(150),
    }[graph_kind]()
    phi = edge_information(graph, Frame.LOCAL)
    for make in (fim_growth, laplacian_growth):
        state = make(graph, Frame.LOCAL, spectrum)
        for k in range(1, graph.node_count):
            state.grow()
            values = state.criteria((Criterion.E, Criterion.ETILDE))
            if k % 37 and k != graph.node_count - 1:
                continue
            assert state.accuracy.certified, state.accuracy.notes
            assert not state.bands[Criterion.E].exceeded
            upto = graph.edges.max(axis=1) <= k
            if make is fim_growth:
                blocks = phi[upto]
            else:
                blocks = state.blocks[Criterion.E][: int(upto.sum())]
            dense = dense_block_laplacian(k + 1, graph.edges[upto], blocks)
            b = blocks.shape[-1]
            eigenvalues = (
                np.linalg.eigvalsh(dense[b:, b:])
                if spectrum is Spectrum.ANCHORED
                else np.linalg.eigvalsh(dense)[b:]
            )
            # Dense eigvalsh is accurate to eps * lambda_max absolute only.
            slack = 1e-13 * eigenvalues[-1]
            assert abs(values[Criterion.E] - eigenvalues[0]) <= 1e-9 * eigenvalues[0] + slack
            if make is laplacian_growth:
                etilde_blocks = state.blocks[Criterion.ETILDE][: int(upto.sum())]
                top = np.linalg.eigvalsh(
                    dense_block_laplacian(k + 1, graph.edges[upto], etilde_blocks)
                )
                eigenvalues = (
                    top
                    if spectrum is Spectrum.NONZERO
                    else np.linalg.eigvalsh(
                        dense_block_laplacian(k + 1, graph.edges[upto], etilde_blocks)[1:, 1:]
                    )
                )
            assert abs(values[Criterion.ETILDE] - eigenvalues[-1]) <= 1e-10 * eigenvalues[-1]


def test_a_tree_inverse_without_dense_z_equals_the_dense_inverse() -> None:
    """``Z`` held by its spanning tree (products by two sweeps, trace from its diagonal
    blocks) against ``inv(M_r)``; the first loop-closing edge makes it dense, still exact."""
    rng = np.random.default_rng(7)
    n, b = 40, 3
    parents = np.array([0] + [int(rng.integers(0, k)) for k in range(1, n)])
    edges = np.column_stack([parents[1:], np.arange(1, n)])
    blocks = _random_spd(rng, n - 1, b)
    inverse = GrowingInverse(b, n)
    for k in range(1, n):
        inverse.add_vertex(edges[k - 1 : k, 0], blocks[k - 1 : k])
    assert inverse.tree and inverse.z.size == 0
    reference = np.linalg.inv(dense_block_laplacian(n, edges, blocks)[b:, b:])
    vectors = rng.standard_normal(((n - 1) * b, 4))
    assert np.allclose(inverse.apply(vectors), reference @ vectors, rtol=1e-12, atol=1e-12)
    assert np.allclose(inverse.apply(vectors[:, 0]), reference @ vectors[:, 0], rtol=1e-12)
    assert inverse.trace() == pytest.approx(np.trace(reference), rel=1e-13)
    closing = _random_spd(rng, 1, b)[0]
    inverse.add_edge(3, n - 1, closing)
    assert not inverse.tree and not inverse.lost
    grown = dense_block_laplacian(
        n, np.vstack([edges, [[3, n - 1]]]), np.concatenate([blocks, [closing]])
    )
    assert np.allclose(inverse.apply(vectors), np.linalg.solve(grown[b:, b:], vectors), rtol=1e-10)


def test_a_chain_too_large_for_a_dense_inverse_grows_on_its_tree_and_band() -> None:
    """``N = 3 (n - 1)`` above ``MAX_DENSE_SIZE``: no dense ``Z`` may be formed, and before
    the tree and the band every step went to the rebuilt sparse matrix."""
    from graph_opt.core.growth.growth import MAX_DENSE_SIZE
    from graph_opt.core.linalg.gauged import Method

    n = MAX_DENSE_SIZE // 3 + 60
    criteria = [Criterion.D, Criterion.A, Criterion.E, Criterion.ETILDE]
    steps = assert_growth_matches_prefix_criteria(
        chain_graph(n), n // 2, Method.SPARSE, criteria, 1e-9
    )
    assert steps[-1] == n
