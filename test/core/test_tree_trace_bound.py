"""The shortest-path-tree bound on ``tr(M_r^-1)`` holds against the dense inverse."""

from __future__ import annotations

import numpy as np
import pytest
from graphs import dense_block_laplacian, random_spd

from graph_opt.core.linalg.resistance_bounds import tree_trace_bound


def _reduced(node_count: int, edges: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    b = blocks.shape[-1]
    return dense_block_laplacian(node_count, edges, blocks)[b:, b:]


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


@pytest.mark.parametrize('scale', [1e-6, 1e-13, 1e-16])
def test_e_lower_bound_across_weak_bridges_is_the_tree_bound_not_zero(scale: float) -> None:
    """Where the inertia proof of ``lambda_min(L_min,r)`` cannot resolve weak bridges, the
    lower bound of E is ``1 / tr(L_min,T,r^-1)``: positive, and below E of ``Y`` and of
    ``L_min`` (the exact reference), in SE(2) and SE(3)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from cluster_trees import cluster_tree, exact_reference

    from graph_opt.core.base.kiefer import Criterion
    from graph_opt.core.criteria.analysis import analyse_graph
    from graph_opt.core.graph.pose_graph import Group
    from graph_opt.core.information.fim import Frame

    for group in (Group.SE2, Group.SE3):
        tree = cluster_tree(group, bridge_scale=scale, spread=0.0, seed=3)
        report = analyse_graph(tree.graph, Frame.LOCAL, which=(Criterion.E,))
        fim, _, bounds = exact_reference(tree, Frame.LOCAL, report.spectrum)
        low = report.bounds[Criterion.E][0]
        assert 0.0 < low <= bounds[Criterion.E][0] <= fim[Criterion.E]
        assert low >= 0.1 * bounds[Criterion.E][0]  # within a factor of the vertex count
