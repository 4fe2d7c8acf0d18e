"""Touched-set blocks of ``L_r^-1`` (:class:`PartialInverse`): dense and sparse solves agree
with the dense inverse and with each other, and do not depend on BLAS's thread count."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from threadpoolctl import threadpool_limits

from graph_opt.core.laplacian import laplacian_of_edges
from graph_opt.core.selected_inverse import PartialInverse, _dense_is_cheaper
from graph_opt.core.synthetic import random_walk_world


def _partial(size: int, seed: int) -> tuple[PartialInverse, np.ndarray]:
    """The partial inverse of a random tree-plus-chords Laplacian, and its dense inverse."""
    rng = np.random.default_rng(seed)
    edges = [(int(rng.integers(0, i)), i) for i in range(1, size)]
    edges += [tuple(int(v) for v in rng.choice(size, 2, replace=False)) for _ in range(size)]
    base = laplacian_of_edges(size, np.array(edges), rng.uniform(0.1, 10.0, len(edges)))
    assert base.factor.lu is not None
    partial = PartialInverse.of(base.factor.lu)
    assert partial is not None
    return partial, np.linalg.inv(base.reduced.toarray())


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), size=st.integers(2, 120))
def test_dense_and_sparse_solves_give_the_dense_inverse(seed: int, size: int) -> None:
    partial, inverse = _partial(size, seed)
    rng = np.random.default_rng(seed + 1)
    rows = rng.choice(size - 1, int(rng.integers(1, size)), replace=False)
    want = inverse[np.ix_(rows, rows)]
    dense = partial._block(rows, dense=True)
    sparse = partial._block(rows, dense=False)
    scale = np.abs(want).max()
    np.testing.assert_allclose(dense, want, rtol=1e-9, atol=1e-12 * scale)
    np.testing.assert_allclose(dense, sparse, rtol=1e-12, atol=1e-14 * scale)
    assert np.array_equal(dense, dense.T) or np.allclose(dense, dense.T, rtol=1e-15)


def test_block_is_the_same_bit_for_bit_on_one_or_two_blas_threads() -> None:
    graph = random_walk_world(3000, seed=1)
    weights = np.random.default_rng(2).uniform(0.5, 2.0, graph.edge_count)
    base = laplacian_of_edges(graph.node_count, graph.gauge_edges, weights)
    assert base.factor.lu is not None
    partial = PartialInverse.of(base.factor.lu)
    assert partial is not None
    rows = np.random.default_rng(3).choice(graph.node_count - 1, 50, replace=False)
    reach = partial.reach(partial.permutation[rows])
    nnz = partial.lower[reach][:, reach].nnz
    assert _dense_is_cheaper(reach.size, nnz)  # the dense path is the one under test
    blocks = []
    for threads in (1, 2, 1):
        with threadpool_limits(limits=threads, user_api='blas'):
            blocks.append(partial.block(rows))
    assert all(np.array_equal(blocks[0], b) for b in blocks[1:])
    np.testing.assert_allclose(blocks[0], partial._block(rows, dense=False), rtol=1e-11)


@pytest.mark.parametrize(('size', 'nnz', 'dense'), [(814, 25092, True), (2001, 10**7, False)])
def test_dense_only_when_small_and_filled(size: int, nnz: int, dense: bool) -> None:
    assert _dense_is_cheaper(size, nnz) is dense
    assert not _dense_is_cheaper(1000, 1000)  # a sparse chain: the sparse solve


@pytest.mark.parametrize('size', [2, 30, 400])
def test_restricted_factor_is_the_fancy_indexed_one(size: int) -> None:
    partial, _ = _partial(size, size)
    rows = np.random.default_rng(size).choice(size - 1, max(1, size // 10), replace=False)
    reach = partial.reach(partial.permutation[rows])
    values, row, column = partial._restricted(reach)
    want = partial.lower[reach][:, reach].tocoo()
    got = np.zeros((reach.size, reach.size))
    np.add.at(got, (row, column), values)
    assert values.size == want.nnz
    assert np.array_equal(got, want.toarray())
    assert np.all(np.diff(column) >= 0)
    assert np.all((np.diff(row) > 0) | (np.diff(column) > 0))  # rows sorted within a column
