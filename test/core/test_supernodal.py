"""Supernodal selected inversion against the per-column recurrences, dense inverses and solves."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from graph_opt.core.graph.pose_graph import PoseGraph
from graph_opt.core.information.fim import Frame, fim_matrix
from graph_opt.core.information.synthetic import (
    chain_graph,
    grid_world,
    random_walk_world,
    star_graph,
)
from graph_opt.core.linalg import supernodal
from graph_opt.core.linalg.ordering import (
    EliminationOrder,
    Ordering,
    amd_order,
    block_order,
    elimination_tree,
    factorize,
)
from graph_opt.core.linalg.selected_inverse import filled_pattern, selected_inverse_diagonal
from graph_opt.core.linalg.supernodal import Supernodes, supernodal_inverse_diagonal

GRAPHS = {
    'walk': lambda: random_walk_world(400, seed=4),
    'grid': lambda: grid_world(14, 13, seed=2),
    'chain': lambda: chain_graph(150),
    'star hub last': lambda: star_graph(80, hub_last=True),
}


def _block_matrix(graph: PoseGraph, block: int, seed: int) -> tuple[sp.csc_matrix, np.ndarray]:
    """A random SPD matrix of ``block x block`` blocks on the reduced vertex graph, AMD-ordered
    (scalar rows of a vertex together), and that vertex order."""
    rng = np.random.default_rng(seed)
    n = graph.node_count - 1
    keep = (graph.edges[:, 0] > 0) & (graph.edges[:, 1] > 0)
    i, k = graph.edges[keep, 0] - 1, graph.edges[keep, 1] - 1
    pattern = sp.csc_matrix((np.ones(i.size), (i, k)), shape=(n, n))
    pattern = sp.csc_matrix(pattern + pattern.T)
    tree = amd_order(pattern)
    blocks = rng.standard_normal((i.size, block, block))
    rows = (i[:, None, None] * block + np.arange(block)[None, :, None]).repeat(block, axis=2)
    cols = (k[:, None, None] * block + np.arange(block)[None, None, :]).repeat(block, axis=1)
    off = sp.csc_matrix((blocks.ravel(), (rows.ravel(), cols.ravel())), shape=(n * block,) * 2)
    off = off + off.T
    dominance = np.asarray(abs(off).sum(axis=1)).ravel() + rng.uniform(0.1, 1.0, n * block)
    matrix = sp.csc_matrix(off + sp.diags(dominance))
    order = block_order(tree.order, block)
    return sp.csc_matrix(matrix[order][:, order]), tree.order


@pytest.mark.parametrize('block', [1, 3])
@pytest.mark.parametrize('name', GRAPHS)
def test_equals_the_per_column_recurrences_and_the_dense_inverse(name: str, block: int) -> None:
    """Random SPD block matrices: the batched supernodes give the per-column Takahashi result
    and the dense inverse's diagonal."""
    matrix, _ = _block_matrix(GRAPHS[name](), block, seed=block)
    lower, pivots = _factor_in_place(matrix)
    # The scalar filled pattern, with L's values on it, for the per-column reference.
    indptr, indices = filled_pattern(matrix)
    keys = np.repeat(np.arange(indptr.size - 1), np.diff(indptr)) * matrix.shape[0] + indices
    stored = np.repeat(np.arange(lower.shape[1]), np.diff(lower.indptr)) * matrix.shape[0]
    values = np.zeros(indices.size)
    values[np.searchsorted(keys, stored + lower.indices)] = lower.data
    reference = selected_inverse_diagonal(indptr, indices, values, pivots)
    vertex_pattern = filled_pattern(_vertex_pattern(matrix, block))
    found = supernodal_inverse_diagonal(*vertex_pattern, lower, pivots, block)
    np.testing.assert_allclose(found, reference, rtol=1e-11)
    np.testing.assert_allclose(found, np.diag(np.linalg.inv(matrix.toarray())), rtol=1e-9)


def test_small_batches_and_the_scalar_pattern_give_the_same_result(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Splitting groups into many batches, or taking the scalar pattern of a block matrix
    (supernodes of single rows), changes nothing but round-off."""
    matrix, _ = _block_matrix(GRAPHS['walk'](), 2, seed=7)
    lower, pivots = _factor_in_place(matrix)
    vertex_pattern = filled_pattern(_vertex_pattern(matrix, 2))
    whole = supernodal_inverse_diagonal(*vertex_pattern, lower, pivots, 2)
    scalar = supernodal_inverse_diagonal(*filled_pattern(matrix), lower, pivots, 1)
    monkeypatch.setattr(supernodal, '_BATCH_ENTRIES', 50)
    monkeypatch.setattr(supernodal, '_FILL_CHUNK', 30)
    batched = supernodal_inverse_diagonal(*vertex_pattern, lower, pivots, 2)
    np.testing.assert_allclose(batched, whole, rtol=1e-12)
    np.testing.assert_allclose(scalar, whole, rtol=1e-11)


@pytest.mark.parametrize('name', GRAPHS)
def test_supernodes_cover_every_column_structure(name: str) -> None:
    """Each supernode is a chain of the elimination tree whose panel rows hold the structure
    of each of its columns (what the recurrences read), and depths decrease towards roots."""
    graph = GRAPHS[name]()
    matrix, _ = _block_matrix(graph, 1, seed=0)
    indptr, indices = filled_pattern(matrix)
    nodes = Supernodes.of(indptr, indices)
    assert nodes.width.sum() == indptr.size - 1
    for k in range(nodes.first.size):
        columns = np.arange(nodes.first[k], nodes.first[k] + nodes.width[k])
        below = nodes.below_rows[nodes.below_ptr[k] : nodes.below_ptr[k + 1]]
        rows = set(columns.tolist()) | set(below.tolist())
        for j in columns:
            structure = indices[indptr[j] : indptr[j + 1]]
            assert set(structure.tolist()) <= rows
        if below.size:
            up = nodes.of_column[below[0]]
            assert nodes.depth[up] == nodes.depth[k] - 1
        else:
            assert nodes.depth[k] == 0
    if name == 'chain':
        assert nodes.first.size < (indptr.size - 1) // 10  # amalgamated runs of a path


def test_fim_of_a_walk_against_refined_solves() -> None:
    """The FIM of a 1,500-vertex walk (4,497 rows), factored as the criteria factor it: the
    diagonal of the inverse at 60 rows equals refined solves of their unit columns."""
    fim = fim_matrix(random_walk_world(1500, seed=9), Frame.LOCAL)
    factor = fim.factor
    assert factor.lu is not None
    diagonal = factor.inverse_diagonal()
    matrix = fim.reduced
    rows = np.random.default_rng(3).choice(matrix.shape[0], 60, replace=False)
    unit = np.zeros((matrix.shape[0], rows.size))
    unit[rows, np.arange(rows.size)] = 1.0
    solved = factor.lu.solve(unit)
    for _ in range(2):
        solved = solved + factor.lu.solve(unit - matrix @ solved)
    np.testing.assert_allclose(diagonal[rows], solved[rows, np.arange(rows.size)], rtol=1e-9)


def _factor_in_place(matrix: sp.csc_matrix) -> tuple[sp.csc_matrix, np.ndarray]:
    """SuperLU's ``L`` (sorted) and ``d`` of ``matrix`` in its own row order."""
    size = matrix.shape[0]
    order = EliminationOrder(np.arange(size), elimination_tree(matrix))
    lu = factorize(matrix, order, Ordering.NATURAL)
    lower = sp.csc_matrix(lu.L)
    lower.sort_indices()
    return lower, lu.U.diagonal()


def _vertex_pattern(matrix: sp.csc_matrix, block: int) -> sp.csc_matrix:
    """The vertex-level pattern of a matrix of ``block x block`` blocks."""
    coo = sp.coo_matrix(matrix)
    n = matrix.shape[0] // block
    return sp.csc_matrix((np.ones(coo.nnz), (coo.row // block, coo.col // block)), shape=(n, n))


def test_int32_indices_of_a_large_factor() -> None:
    """A 62,500-vertex grid's scalar ``L_gamma`` (qdldl, int32 indices): products of row
    indices pass 2^31 (main's per-column loop overflowed there, off by 40x on a 100,000-vertex
    walk); the diagonal still equals refined solves."""
    from graph_opt.core.information.laplacian import laplacian_of_edges

    graph = grid_world(250, 250, seed=0)
    weights = np.random.default_rng(2).uniform(0.5, 2.0, graph.edge_count)
    lap = laplacian_of_edges(graph.node_count, graph.gauge_edges, weights)
    factor = lap.factor
    assert factor.lu is not None
    assert factor.lu.L.indices.dtype == np.int32
    diagonal = factor.inverse_diagonal()
    rows = np.array([0, 17, 40_000, 51_234, graph.node_count - 2])
    unit = np.zeros((lap.reduced.shape[0], rows.size))
    unit[rows, np.arange(rows.size)] = 1.0
    solved = factor.lu.solve(unit)
    solved = solved + factor.lu.solve(unit - lap.reduced @ solved)
    np.testing.assert_allclose(diagonal[rows], solved[rows, np.arange(rows.size)], rtol=1e-9)
