"""Touched-set blocks of ``L_r^-1`` (:class:`PartialInverse`): dense and sparse solves agree
with the dense inverse and with each other, and do not depend on BLAS's thread count."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from threadpoolctl import threadpool_limits

from graph_opt.core.information.laplacian import laplacian_of_edges
from graph_opt.core.information.synthetic import random_walk_world
from graph_opt.core.linalg import selected_inverse
from graph_opt.core.linalg.selected_inverse import PartialInverse, _dense_is_cheaper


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


def _random_forest(size: int, rng: np.random.Generator) -> np.ndarray:
    """A forest in an order where every parent follows its children, not a postorder."""
    parent = np.full(size, -1, dtype=np.int64)
    for j in range(size - 1):
        if rng.random() < 0.9:
            parent[j] = int(rng.integers(j + 1, size))
    return parent


def _postorder_by_search(parent: np.ndarray) -> np.ndarray:
    """The postorder by a depth-first search, children in increasing order."""
    children: list[list[int]] = [[] for _ in parent]
    for j, p in enumerate(parent.tolist()):
        if p >= 0:
            children[p].append(j)
    position = np.empty(parent.size, dtype=np.int64)
    count = 0

    def visit(j: int) -> None:
        nonlocal count
        for c in children[j]:
            visit(c)
        position[j] = count
        count += 1

    for root in np.flatnonzero(parent < 0).tolist():
        visit(root)
    return position


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), size=st.integers(1, 300))
def test_postorder_is_the_depth_first_one(seed: int, size: int) -> None:
    parent = _random_forest(size, np.random.default_rng(seed))
    sizes = selected_inverse._subtree_sizes(parent)
    assert np.array_equal(selected_inverse._postorder(parent, sizes), _postorder_by_search(parent))


def _tree_lower(parent: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Strict entries of a unit-lower ``L`` on ancestor pairs of ``parent``, random values."""
    rows, columns = [], []
    for j in range(parent.size):
        up = int(parent[j])
        while up >= 0:
            if rng.random() < 0.5 or up == parent[j]:
                rows.append(up)
                columns.append(j)
            up = int(parent[up])
    values = rng.uniform(-0.5, 0.5, len(rows))
    return values, np.array(rows, dtype=np.int64), np.array(columns, dtype=np.int64)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), size=st.integers(1, 80), split=st.booleans())
def test_subtree_solve_is_one_triangular_solve(seed: int, size: int, split: bool) -> None:
    """Split wherever it can (``split``: no threshold) or as the cost model says, in
    postorder or not, the subtree solves give one dense triangular solve's ``L^-1 E``."""
    rng = np.random.default_rng(seed)
    parent = _random_forest(size, rng)
    if rng.random() < 0.5:  # relabel into the postorder: the no-permutation path
        post = _postorder_by_search(parent)
        relabelled = np.full(size, -1, dtype=np.int64)
        relabelled[post[parent >= 0]] = post[parent[parent >= 0]]
        parent = relabelled
    values, row, column = _tree_lower(parent, rng)
    at = rng.choice(size, int(rng.integers(1, size + 1)), replace=False)
    lower = np.eye(size)
    lower[row, column] = values
    unit = np.zeros((size, at.size))
    unit[at, np.arange(at.size)] = 1.0
    want = np.linalg.solve(lower, unit)
    thresholds = (
        (0, 0)
        if split
        else (
            selected_inverse._SPLIT_FLOPS,
            selected_inverse._FLAT_FLOPS,
        )
    )
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(selected_inverse, '_SPLIT_FLOPS', thresholds[0])
        patch.setattr(selected_inverse, '_FLAT_FLOPS', thresholds[1])
        got = selected_inverse._subtree_solve(size, values, row, column, parent, at)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10 * max(1.0, np.abs(want).max()))


def test_a_batch_block_splits_and_matches_the_dense_inverse() -> None:
    """On a 3,000-vertex walk with 50 touched rows the dense path splits the reach (one
    triangular solve over it is over the threshold), and the block is the dense inverse's."""
    graph = random_walk_world(3000, seed=4)
    weights = np.random.default_rng(5).uniform(0.5, 2.0, graph.edge_count)
    base = laplacian_of_edges(graph.node_count, graph.gauge_edges, weights)
    partial = PartialInverse.of(base.factor.lu)
    assert partial is not None
    rows = np.random.default_rng(6).choice(graph.node_count - 1, 50, replace=False)
    reach = partial.reach(partial.permutation[rows])
    assert _dense_is_cheaper(reach.size, partial.lower[reach][:, reach].nnz)
    assert reach.size**2 * rows.size > selected_inverse._FLAT_FLOPS
    calls = []
    flat = selected_inverse.la.solve_triangular

    def counted(*args: object, **kwargs: object) -> np.ndarray:
        calls.append(1)
        return flat(*args, **kwargs)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(selected_inverse.la, 'solve_triangular', counted)
        got = partial.block(rows)
    assert len(calls) > 1  # split
    want = np.linalg.inv(base.reduced.toarray())[np.ix_(rows, rows)]
    np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-11 * np.abs(want).max())


def test_kept_columns_give_the_blocks_of_one_solve() -> None:
    """Blocks over overlapping row sets, the later ones from kept forward-solve columns, equal
    one solve over each set's reach; a set too large to keep beside the kept ones starts the
    store over, and one too large to keep at all is solved alone."""
    from graph_opt.core.linalg import kept_columns

    graph = random_walk_world(3000, seed=4)
    weights = np.random.default_rng(5).uniform(0.5, 2.0, graph.edge_count)
    base = laplacian_of_edges(graph.node_count, graph.gauge_edges, weights)
    partial = PartialInverse.of(base.factor.lu)
    assert partial is not None
    rng = np.random.default_rng(6)
    pool = rng.choice(graph.node_count - 1, 400, replace=False)
    for size in (30, 60, 90, 60, 200, 900):
        rows = rng.choice(pool if size < 900 else graph.node_count - 1, size, replace=False)
        got = partial.block(rows)
        want = partial._block(rows, dense=False)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13 * np.abs(want).max())
    assert partial._kept._count <= kept_columns.MOST_COLUMNS
    # Asked again: every column is kept, nothing is solved.
    rows = pool[:50]
    first = partial.block(rows)
    assert np.array_equal(partial.block(rows), first)


def test_kept_columns_start_over_and_refuse_at_their_bounds(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from graph_opt.core.linalg import kept_columns

    monkeypatch.setattr(kept_columns, 'MOST_COLUMNS', 64)
    graph = random_walk_world(1500, seed=7)
    base = laplacian_of_edges(graph.node_count, graph.gauge_edges, np.ones(graph.edge_count))
    partial = PartialInverse.of(base.factor.lu)
    assert partial is not None
    rng = np.random.default_rng(8)
    for size, kept_after in ((40, 40), (40, None), (100, 0)):
        rows = rng.choice(graph.node_count - 1, size, replace=False)
        want = partial._block(rows, dense=False)
        got = partial.block(rows)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13 * np.abs(want).max())
        if kept_after is not None:
            assert partial._kept._count == kept_after
        assert partial._kept._count <= 64
