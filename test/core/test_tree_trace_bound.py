"""The shortest-path-tree bound on ``tr(M_r^-1)`` holds against the dense inverse."""

from __future__ import annotations

import numpy as np
import pytest
from graphs import random_spd

from graph_opt.core.linalg.checked_log_det import tree_trace_bound


def _reduced(node_count: int, edges: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    b = blocks.shape[-1]
    full = np.zeros((node_count * b, node_count * b))
    for (i, k), block in zip(edges, blocks, strict=True):
        for u, v, sign in ((i, i, 1), (k, k, 1), (i, k, -1), (k, i, -1)):
            full[u * b : (u + 1) * b, v * b : (v + 1) * b] += sign * block
    return full[b:, b:]


@pytest.mark.parametrize('b', [1, 3])
@pytest.mark.parametrize('seed', range(6))
def test_the_bound_is_at_least_the_trace(b: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 40))
    tree = np.column_stack([rng.integers(0, np.arange(1, n)), np.arange(1, n)])
    extra = rng.integers(0, n, size=(int(rng.integers(0, 2 * n)), 2))
    edges = np.vstack([tree, extra])
    scale = 10.0 ** rng.uniform(-3, 3, size=edges.shape[0])
    blocks = np.stack([random_spd(rng, b, 3.0) * s for s in scale]).reshape(-1, b, b)
    exact = float(np.trace(np.linalg.inv(_reduced(n, edges, blocks))))
    bound = tree_trace_bound(n, edges, blocks)
    assert bound >= exact * (1 - 1e-6)


@pytest.mark.parametrize('b', [1, 3])
def test_on_a_tree_the_bound_is_the_trace(b: int) -> None:
    rng = np.random.default_rng(7)
    n = 30
    tree = np.column_stack([rng.integers(0, np.arange(1, n)), np.arange(1, n)])
    blocks = np.stack([random_spd(rng, b, 3.0) for _ in range(n - 1)]).reshape(-1, b, b)
    exact = float(np.trace(np.linalg.inv(_reduced(n, tree, blocks))))
    assert tree_trace_bound(n, tree, blocks) == pytest.approx(exact, rel=1e-5)


def test_a_disconnected_graph_has_no_bound() -> None:
    edges = np.array([[0, 1], [2, 3]])
    assert tree_trace_bound(4, edges, np.ones((2, 1, 1))) == np.inf
