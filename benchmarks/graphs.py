"""The graphs of the scoring benchmarks, by name, and their reduced ``L_r`` under D weights.

``MITb``, ``M3500``, ``city10000`` (any bundled dataset) are read from ``graph_opt/data``;
``walk100k`` is :func:`~graph_opt.core.information.synthetic.random_walk_world` of 100,000
vertices (seed 0; its loop closures within 1.5 m, per-edge information 0.5-2x), its edges in
the order they were made (by their newer vertex), as a SLAM node publishes them.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

WALK = 'walk100k'


@functools.lru_cache(maxsize=8)
def load(name: str) -> Any:
    """The pose graph called ``name``."""
    if name == WALK:
        from graph_opt.core.information.synthetic import random_walk_world

        graph = random_walk_world(100_000, seed=0)
        return graph.select_edges(np.argsort(graph.edges.max(axis=1), kind='stable'))
    from graph_opt.core.graph.io import read_g2o
    from graph_opt.paper import DATA_DIR

    return read_g2o(DATA_DIR / f'{name}.g2o')


def reduced_upper_d(graph: Any) -> Any:
    """The upper triangle of ``L_r`` under D weights ``gamma_j = ||Phi_j||_D``, as the scorer
    assembles it."""
    from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms
    from graph_opt.core.linalg.gauged import scalar_reduced_upper

    weights = kiefer_matrix_norms(graph.information, Criterion.D)
    return scalar_reduced_upper(graph.node_count, graph.gauge_edges, weights)
