"""The batch geometry's fast paths against the slow ones they replace: the nearest old vertex
per new vertex, and the unbalanced k-d tree of the old vertices."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from graph_opt.commands.score import random_candidates
from graph_opt.core.information.synthetic import grid_world, random_walk_world
from graph_opt.core.scoring.candidate_geometry import (
    VertexIndex,
    _nearest,
    _row_norms,
    extension_batch,
)
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel


def _nearest_by_lexsort(
    vertex: np.ndarray, old: np.ndarray, distance: np.ndarray, limit: int
) -> tuple[np.ndarray, np.ndarray]:
    """The general rule, written out: sort by (vertex, distance, old), keep ``limit``."""
    order = np.lexsort((old, distance, vertex))
    kept: dict[int, int] = {}
    rows = []
    for k in order:
        v = int(vertex[k])
        if kept.get(v, 0) < limit:
            kept[v] = kept.get(v, 0) + 1
            rows.append(k)
    chosen = np.array(rows, dtype=np.int64)
    return vertex[chosen], old[chosen]


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), pairs=st.integers(1, 300), limit=st.integers(1, 4))
def test_nearest_is_the_lexsort_rule_with_ties(seed: int, pairs: int, limit: int) -> None:
    rng = np.random.default_rng(seed)
    vertex = rng.integers(0, max(1, pairs // 4), pairs)
    old = rng.permutation(10 * pairs)[:pairs]
    distance = rng.integers(0, 4, pairs) / 4.0  # many ties
    got = _nearest(vertex, old, distance, limit)
    want = _nearest_by_lexsort(vertex, old, distance, limit)
    assert [a.tolist() for a in got] == [a.tolist() for a in want]


@pytest.mark.parametrize('graph', [random_walk_world(3000, seed=4), grid_world(40, 40, seed=1)])
@pytest.mark.parametrize('limit', [0, 1, 2])
def test_batch_is_the_same_with_a_balanced_index_tree(graph: object, limit: int) -> None:
    model = dataclasses.replace(ExpectedGraphModel(), loop_closure_max_per_node=limit)
    paths = random_candidates(graph, 60, 3)
    index = VertexIndex.of(graph, model)
    assert index.tree is not None
    whole = index.whole_tree
    assert whole is not None
    balanced = VertexIndex(cKDTree(whole.data), index.latest, index.tail[:0])
    fast = extension_batch(graph, paths, model, index)
    slow = extension_batch(graph, paths, model, balanced)
    assert fast.loop_closures.sum() > 0
    for name in ('edges', 'candidate', 'information', 'scale', 'is_loop', 'loop_closures'):
        assert np.array_equal(getattr(fast, name), getattr(slow, name)), name


@pytest.mark.parametrize('width', [2, 3])
def test_row_norms_are_numpys_bit_for_bit(width: int) -> None:
    rng = np.random.default_rng(width)
    rows = rng.standard_normal((5000, width)) * np.exp(rng.uniform(-30.0, 30.0, (5000, 1)))
    rows[:10] = 0.0
    assert np.array_equal(_row_norms(rows), np.linalg.norm(rows, axis=1))
