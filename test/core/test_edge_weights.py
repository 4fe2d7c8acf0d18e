"""Edge weights carried across the updates of a growing graph, against the from-scratch ones."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from graph_opt.commands.score import random_candidates
from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, kiefer_matrix_norms
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import FloatArray
from graph_opt.core.information import edge_weights
from graph_opt.core.information.edge_weights import graph_edge_weights
from graph_opt.core.information.fim import Frame, edge_information
from graph_opt.core.information.synthetic import random_walk_world
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel, extend_graph
from graph_opt.core.scoring.candidates import CandidateScorer, Utility


@pytest.fixture(autouse=True)
def _fresh() -> Iterator[None]:
    edge_weights.forget()
    yield
    edge_weights.forget()


@pytest.fixture
def computed(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Number of blocks whose norm is computed, per call of the norm."""
    counts: list[int] = []

    def counting(matrices: FloatArray, criterion: Criterion) -> FloatArray:
        counts.append(len(matrices))
        return kiefer_matrix_norms(matrices, criterion)

    monkeypatch.setattr(edge_weights, 'kiefer_matrix_norms', counting)
    return counts


def _scratch(information: FloatArray) -> dict[Criterion, FloatArray]:
    return {c: kiefer_matrix_norms(information, c) for c in ALL_CRITERIA}


def test_appended_edges_are_the_only_ones_computed(computed: list[int]) -> None:
    information = edge_information(random_walk_world(600, seed=2), Frame.LOCAL)
    first = graph_edge_weights(information[:500], ALL_CRITERIA)
    grown = graph_edge_weights(information, ALL_CRITERIA)
    assert computed == [500] * 5 + [information.shape[0] - 500] * 5
    for c, expected in _scratch(information).items():
        np.testing.assert_array_equal(grown[c], expected)  # bit for bit
        np.testing.assert_array_equal(first[c], expected[:500])


def test_a_changed_edge_is_recomputed_from_there_on(computed: list[int]) -> None:
    information = edge_information(random_walk_world(300, seed=5), Frame.LOCAL)
    graph_edge_weights(information, [Criterion.D])
    changed = information.copy()
    changed[120] *= 3.0
    again = graph_edge_weights(changed, [Criterion.D, Criterion.A])
    # D from edge 120 on; A was never kept, so all of it.
    assert computed[1:] == [changed.shape[0] - 120, changed.shape[0]]
    for c in (Criterion.D, Criterion.A):
        np.testing.assert_array_equal(again[c], kiefer_matrix_norms(changed, c))
    # A different block size shares nothing.
    other = np.stack([np.eye(2)] * 4)
    np.testing.assert_array_equal(graph_edge_weights(other, [Criterion.D])[Criterion.D], 1.0)
    assert computed[-1] == 4


def test_returned_weights_do_not_alias_the_kept_ones() -> None:
    information = edge_information(random_walk_world(100, seed=1), Frame.LOCAL)
    graph_edge_weights(information, [Criterion.T])[Criterion.T][:] = -1.0
    np.testing.assert_array_equal(
        graph_edge_weights(information, [Criterion.T])[Criterion.T],
        kiefer_matrix_norms(information, Criterion.T),
    )


def test_a_growing_graph_scores_as_from_scratch(computed: list[int]) -> None:
    """The node's path: a scorer per update of a graph grown by a candidate's vertices and
    edges scores a batch as a scorer built with no kept weights, and computes only the new
    edges' weights."""
    from pathlib import Path

    data = Path(__file__).resolve().parents[2] / 'graph_opt' / 'data'
    graph = read_g2o(data / 'MITb.g2o').induced_by_first(400)
    model = ExpectedGraphModel()
    criteria = [Criterion.D, Criterion.A]
    scorer = CandidateScorer(graph, criteria, model)
    scorer.current()
    grown = extend_graph(graph, scorer.extensions(random_candidates(graph, 1, 4))[0])
    assert grown.edge_count > graph.edge_count
    paths = random_candidates(grown, 20, 7)
    before = len(computed)
    kept = CandidateScorer(grown, criteria, model).evaluate(paths, Utility.GAIN).utilities
    assert computed[before : before + 2] == [grown.edge_count - graph.edge_count] * 2
    edge_weights.forget()
    scratch = CandidateScorer(grown, criteria, model).evaluate(paths, Utility.GAIN).utilities
    np.testing.assert_array_equal(kept, scratch)
