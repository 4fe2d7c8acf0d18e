"""The strong peer of ``benchmarks/peers.py`` scores what graph_opt scores.

Its D gains (CHOLMOD factor, determinant lemma per candidate, reach-restricted dense solve) equal
graph_opt's incremental ones and it picks the same best candidate, on a small walk with loop
closures and on MITb.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from graph_opt.commands.score import random_candidates
from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.information import edge_weights
from graph_opt.core.information.synthetic import random_walk_world
from graph_opt.core.scoring.agreement import dataset_model, typical_spacing
from graph_opt.core.scoring.candidates import CandidateScorer, Utility, best_candidate

pytest.importorskip('cvxopt')
PEER = Path(__file__).resolve().parents[1] / 'benchmarks' / 'strong_peer.py'


def _peer_module():
    spec = importlib.util.spec_from_file_location('strong_peer', PEER)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _graph(name: str):
    if name == 'walk':
        return random_walk_world(400, seed=3)
    from graph_opt.core.graph.io import read_g2o
    from graph_opt.paper import DATA_DIR

    return read_g2o(DATA_DIR / f'{name}.g2o')


@pytest.mark.parametrize('name', ['walk', 'MITb'])
def test_peer_gains_equal_graph_opt(name: str) -> None:
    graph = _graph(name)
    spacing = typical_spacing(graph)
    model = dataset_model(graph, spacing, 2.0 * spacing)
    paths = random_candidates(graph, 40, 1)
    edge_weights.forget()
    ours = CandidateScorer(graph, [Criterion.D], model).score(paths, Utility.GAIN)[:, 0]
    peer = _peer_module().PeerScorer(graph, model)
    theirs = peer.gains(paths)
    assert np.max(np.abs(theirs - ours)) <= 1e-9 * np.max(np.abs(ours))
    assert best_candidate(theirs[:, None]) == best_candidate(ours[:, None])
    # The peer's current D is the factored graph's.
    current = CandidateScorer(graph, [Criterion.D], model).current()[0]
    assert peer.current == pytest.approx(current, rel=1e-12)
