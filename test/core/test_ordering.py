"""Fill-reducing orderings: the rule, and every factor consumer under every ordering."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.graph.pose_graph import PoseGraph
from graph_opt.core.information.fim import Frame, fim_matrix
from graph_opt.core.information.laplacian import laplacian_of_edges
from graph_opt.core.information.synthetic import (
    chain_graph,
    grid_world,
    random_walk_world,
    star_graph,
)
from graph_opt.core.linalg.block_factor import Factor
from graph_opt.core.linalg.gauged import BlockLaplacian
from graph_opt.core.linalg.ordering import (
    Ordering,
    QdldlLU,
    amd_order,
    block_order,
    choose_ordering,
    elimination_tree,
    natural_order_may_fill,
    pattern_order,
    vertex_order,
)
from graph_opt.core.linalg.selected_inverse import PartialInverse, filled_pattern

GRAPHS = {
    'walk': lambda: random_walk_world(300, seed=3),
    'grid': lambda: grid_world(12, 15, seed=1),
    'chain': lambda: chain_graph(120),
    'star hub first': lambda: star_graph(90),
    'star hub last': lambda: star_graph(90, hub_last=True),
}


def _reduced_pattern(graph: PoseGraph) -> sp.csc_matrix:
    lap = laplacian_of_edges(graph.node_count, graph.gauge_edges, np.ones(graph.edge_count))
    return lap.reduced


@pytest.mark.parametrize('name', GRAPHS)
def test_natural_rule_matches_the_symbolic_fill(name: str) -> None:
    """The envelope rule says 'no fill' exactly when the elimination tree's fill is zero."""
    pattern = _reduced_pattern(GRAPHS[name]())
    indptr, _ = filled_pattern(pattern)
    fill = int(indptr[-1]) - sp.tril(pattern).nnz
    may_fill = natural_order_may_fill(pattern)
    assert fill >= 0
    if not may_fill:
        assert fill == 0
    expected = Ordering.AMD if name in ('walk', 'grid') else Ordering.NATURAL
    assert choose_ordering(pattern) is expected
    assert may_fill is (expected is Ordering.AMD)


def test_amd_is_a_permutation_and_reduces_fill() -> None:
    pattern = _reduced_pattern(grid_world(20, 20, seed=2))
    tree = amd_order(pattern)
    order = tree.order
    assert np.array_equal(np.sort(order), np.arange(pattern.shape[0]))
    natural = int(filled_pattern(pattern)[0][-1])
    amd = int(filled_pattern(pattern[order][:, order])[0][-1])
    assert amd < natural
    # The tree is the symbolic factor's: Liu's algorithm on the permuted pattern agrees.
    np.testing.assert_array_equal(tree.parent, elimination_tree(pattern[order][:, order]))


def test_degenerate_patterns() -> None:
    assert amd_order(sp.csc_matrix((0, 0))).order.size == 0
    assert amd_order(sp.csc_matrix((1, 1))).order.tolist() == [0]
    # A graph without edges off the anchor (a star on its hub): nothing to order or join.
    tree = vertex_order(5, np.array([[0, k] for k in range(1, 5)]))
    assert tree.order.tolist() == [0, 1, 2, 3]
    assert tree.parent.tolist() == [-1, -1, -1, -1]
    assert not natural_order_may_fill(sp.eye(4))
    assert block_order(np.zeros(0, dtype=np.int64), 3).size == 0
    # A natural order asked for where it fills takes Liu's tree, not the pattern's.
    cycle = _reduced_pattern(random_walk_world(200, seed=1))
    assert natural_order_may_fill(cycle)
    natural = pattern_order(cycle, Ordering.NATURAL)
    np.testing.assert_array_equal(natural.parent, elimination_tree(cycle))
    with pytest.raises(ValueError, match='colamd'):
        vertex_order(5, np.array([[0, 1], [1, 2]]), Ordering.COLAMD)


@pytest.mark.parametrize('ordering', list(Ordering))
@pytest.mark.parametrize('name', ['walk', 'star hub last', 'grid'])
def test_every_consumer_under_every_ordering(ordering: Ordering, name: str) -> None:
    """log-det, solves, selected inversion and partial inverses against the dense inverse."""
    graph = GRAPHS[name]()
    fim = fim_matrix(graph, Frame.LOCAL)
    y = BlockLaplacian(fim.node_count, fim.edges, fim.blocks, ordering=ordering)
    dense = y.reduced.toarray()
    inverse = np.linalg.inv(dense)
    factor = y.factor
    assert factor.lu is not None
    sign, log_det = np.linalg.slogdet(dense)
    assert sign > 0
    assert factor.log_det == pytest.approx(log_det, rel=1e-10)
    rhs = np.random.default_rng(0).standard_normal((dense.shape[0], 3))
    np.testing.assert_allclose(y.solve(rhs), inverse @ rhs, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(factor.inverse_diagonal(), np.diag(inverse), rtol=1e-8)
    partial = PartialInverse.of(factor.lu)
    assert partial is not None
    for rows in (np.array([0, 5, dense.shape[0] - 1, 17]), np.arange(0, dense.shape[0], 7)):
        np.testing.assert_allclose(
            partial.block(rows), inverse[np.ix_(rows, rows)], rtol=1e-8, atol=1e-14
        )
    reference = y.dense_criteria([Criterion.D, Criterion.A])
    assert y.criterion(Criterion.D) == pytest.approx(reference[Criterion.D], rel=1e-9)
    assert y.criterion(Criterion.A) == pytest.approx(reference[Criterion.A], rel=1e-9)


def test_factor_of_a_plain_matrix_and_a_singular_one() -> None:
    m = sp.csc_matrix(np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.0]]))
    for ordering in Ordering:
        factor = Factor(m, ordering=ordering)
        assert factor.log_det == pytest.approx(0.0, abs=1e-12)  # det = 1
    singular = sp.csc_matrix(np.array([[1.0, -1.0], [-1.0, 1.0]]))
    assert Factor(singular).singular


@pytest.mark.parametrize('name', ['walk', 'grid', 'star hub last', 'chain'])
def test_scalar_laplacian_consumers_on_qdldl(name: str) -> None:
    """L_gamma's factor (qdldl): log-det, solves, selected inversion, partial inverses."""
    graph = GRAPHS[name]()
    weights = np.random.default_rng(5).uniform(0.1, 10.0, graph.edge_count)
    lap = laplacian_of_edges(graph.node_count, graph.gauge_edges, weights)
    dense = lap.reduced.toarray()
    inverse = np.linalg.inv(dense)
    factor = lap.factor
    assert isinstance(factor.lu, QdldlLU)
    assert factor.log_det == pytest.approx(np.linalg.slogdet(dense)[1], rel=1e-10)
    rhs = np.random.default_rng(1).standard_normal((dense.shape[0], 4))
    np.testing.assert_allclose(lap.solve(rhs), inverse @ rhs, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(lap.solve(rhs[:, 0]), inverse @ rhs[:, 0], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(factor.inverse_diagonal(), np.diag(inverse), rtol=1e-9)
    partial = PartialInverse.of(factor.lu)
    assert partial is not None
    rows = np.arange(0, dense.shape[0], 5)
    np.testing.assert_allclose(partial.block(rows), inverse[np.ix_(rows, rows)], rtol=1e-8)
