"""The batch's shortcuts against its general path: pendant chains in closed form, and the
nearest old vertices from one k-nearest query."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from graph_opt.commands.score import random_candidates
from graph_opt.core.information.laplacian import laplacian_of_edges
from graph_opt.core.information.synthetic import grid_world, random_walk_world
from graph_opt.core.scoring import candidate_geometry
from graph_opt.core.scoring.batched_extensions import (
    chunked_log_dets,
    pendant_chains,
    stacked_log_dets,
)
from graph_opt.core.scoring.candidate_geometry import VertexIndex, extension_batch
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel


def _chain(n: int, k: int, at: int) -> np.ndarray:
    """``k`` new vertices ``n .. n + k - 1`` in a path, the first joined to old vertex ``at``."""
    return np.array([[at, n]] + [[n + j - 1, n + j] for j in range(1, k)])


def test_pendant_chains_are_the_general_determinant() -> None:
    rng = np.random.default_rng(3)
    n = 60
    tree = [(int(rng.integers(0, i)), i) for i in range(1, n)]
    extra = [tuple(int(v) for v in rng.choice(n, 2, replace=False)) for _ in range(30)]
    edges = np.array(tree + extra)
    base = laplacian_of_edges(n, edges, rng.uniform(0.1, 10.0, len(edges)))
    assert base.partial_inverse is not None
    block = base.partial_inverse.block
    pieces = [
        (_chain(n, 5, 7), True),  # hung from an old vertex
        (_chain(n, 3, 0), True),  # hung from the anchor
        (_chain(n, 1, 12), True),  # one vertex, one edge
        (np.vstack([_chain(n, 4, 7), [[n + 3, 20]]]), False),  # a loop closure
        (np.vstack([_chain(n, 4, 7), [[n, 7]]]), False),  # two edges to one old vertex
        (np.array([[7, n], [n, n + 1], [n, n + 1], [n + 2, n + 3]]), False),  # cut in two
        (np.array([[7, n], [n, n + 2], [n + 2, n + 1]]), False),  # not in id order
    ]
    counts = np.array([int(e.max()) - n + 1 for e, _ in pieces])
    new_edges = np.vstack([e for e, _ in pieces])
    owner = np.concatenate([np.full(len(e), i) for i, (e, _) in enumerate(pieces)])
    weights = rng.uniform(0.1, 10.0, len(new_edges))
    chain = pendant_chains(n, counts, new_edges, owner)
    assert chain.tolist() == [hung for _, hung in pieces]
    got = chunked_log_dets(block, base, counts, new_edges, owner, weights)
    want = stacked_log_dets(block, base, counts, new_edges, owner, weights)
    finite = np.isfinite(want)
    assert not finite[5]  # the cut one is singular on both paths
    assert np.array_equal(np.isfinite(got), finite)
    np.testing.assert_allclose(got[finite], want[finite], rtol=1e-12)
    weights[0] = 0.0  # a zero weight leaves the chain's expected graph singular
    assert chunked_log_dets(block, base, counts, new_edges, owner, weights)[0] == -np.inf


def test_pendant_chains_beside_a_very_long_one_are_found_by_sorting() -> None:
    """Many short extensions and one of 20,000 vertices: the distinct steps are sorted, not
    tabled (P x k would be far larger than the steps), with the same answer."""
    n = 50
    pieces = [_chain(n, 2, 3) for _ in range(98)]
    pieces += [_chain(n, 20_000, 5), np.array([[7, n], [n, n + 1], [n + 2, n + 1], [n + 1, n]])]
    counts = np.array([int(e.max()) - n + 1 for e in pieces])
    edges = np.vstack(pieces)
    owner = np.concatenate([np.full(len(e), i) for i, e in enumerate(pieces)])
    assert pendant_chains(n, counts, edges, owner).tolist() == [True] * 99 + [False]
    short = np.flatnonzero(counts < 100)
    mine = np.isin(owner, short)
    renumber = np.searchsorted(short, owner[mine])
    expected = [True] * 98 + [False]
    assert pendant_chains(n, counts[short], edges[mine], renumber).tolist() == expected


@pytest.mark.parametrize(
    'graph', [random_walk_world(3000, seed=4), grid_world(40, 40, seed=1)], ids=['walk', 'grid']
)
@pytest.mark.parametrize('limit', [1, 2, 3])
@pytest.mark.parametrize('radius', [1.0, 1.5, 2.5])
def test_queried_nearest_are_the_pairs_of_the_radius_search(
    graph: object, limit: int, radius: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The grid's distances tie exactly (and equal the radius): those batches take the
    radius search, and both give the same edges either way."""
    model = dataclasses.replace(
        ExpectedGraphModel(), loop_closure_max_per_node=limit, loop_closure_radius=radius
    )
    paths = random_candidates(graph, 60, 3)
    index = VertexIndex.of(graph, model)
    fast = extension_batch(graph, paths, model, index)
    monkeypatch.setattr(candidate_geometry, '_nearest_queried', lambda *_: None)
    slow = extension_batch(graph, paths, model, index)
    assert slow.loop_closures.sum() > 0
    for name in ('edges', 'candidate', 'information', 'scale', 'is_loop', 'loop_closures'):
        assert np.array_equal(getattr(fast, name), getattr(slow, name)), name


@pytest.mark.parametrize('limit', [0, 1, 2])
def test_a_grown_graph_reuses_the_tree_and_scores_the_same(limit: int) -> None:
    """Keyframes grow the graph: each reuses the first graph's tree (its new eligible vertices
    in the tail) and gives the batch a tree of its own would; a moved pose gets a new tree."""
    whole = random_walk_world(3000, seed=4)
    model = dataclasses.replace(ExpectedGraphModel(), loop_closure_max_per_node=limit)
    first = VertexIndex.of(whole.induced_by_first(2900), model)
    for count in (2901, 2930, 2960):
        graph = whole.induced_by_first(count)
        index = VertexIndex.of(graph, model)
        assert index.tree is first.tree and index.tail.shape[0] == count - 2900
        own = index.whole_tree
        assert own is not None
        fresh = VertexIndex(own, index.latest, index.tail[:0])
        paths = random_candidates(graph, 60, count)
        grown, alone = (extension_batch(graph, paths, model, i) for i in (index, fresh))
        assert grown.loop_closures.sum() > 0
        for name in ('edges', 'candidate', 'information', 'is_loop', 'loop_closures'):
            assert np.array_equal(getattr(grown, name), getattr(alone, name)), name
    assert VertexIndex.of(whole, model).tree is not first.tree  # 100 behind: a tree of its own
    moved = whole.induced_by_first(2950)
    assert moved.poses is not None
    poses = moved.poses.copy()
    poses[5, 0] += 1e-9
    shifted = dataclasses.replace(moved, poses=poses)
    assert VertexIndex.of(shifted, model).tree.data[5, 0] == poses[5, 0]
