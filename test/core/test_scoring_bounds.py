"""Scoring within its bounds: memory of the geometry, degenerate models, weights, caps.

The geometry places a batch's new vertices in memory bounded by ``PLACEMENT_BUDGET`` whatever
its longest candidate (the same vertices as the one-table pass, bit for bit); expected graphs
that singular odometry information leaves in pieces carry a note; a model whose weights
scoring would refuse is found before a batch (:func:`model_weight_problem`); ``agreement``
and ``max_new_vertices_per_candidate`` have caps.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.base.limits import MAX_NEW_VERTICES_PER_CANDIDATE, Bounds
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.scoring import candidate_geometry
from graph_opt.core.scoring.agreement import MAX_BATCHES, MAX_CANDIDATES, ranking_agreement
from graph_opt.core.scoring.candidate_geometry import VertexIndex, extension_batch
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel
from graph_opt.core.scoring.candidates import (
    TRUSTED_RANGE,
    CandidateScorer,
    Utility,
    model_weight_problem,
)


def chain(count: int = 30) -> PoseGraph:
    """``count`` SE(2) vertices 1 m apart on the x axis, chained by the paper-like FIM."""
    poses = [[float(i), 0.0, 0.0] for i in range(count)]
    edges = [[i, i + 1] for i in range(count - 1)]
    info = [np.diag([10.0, 10.0, 100.0])] * (count - 1)
    return PoseGraph.from_arrays(Group.SE2, list(range(count)), poses, edges, info)


def wiggly_paths(graph: PoseGraph, sizes: list[int], seed: int = 0) -> list[np.ndarray]:
    assert graph.poses is not None
    rng = np.random.default_rng(seed)
    here = graph.poses[-1, :2]
    return [np.vstack([here, here + np.cumsum(rng.normal(0, 0.7, (k, 2)), axis=0)]) for k in sizes]


def test_both_placements_give_the_same_vertices_bit_for_bit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    graph = chain()
    model = ExpectedGraphModel(node_spacing=0.5)
    index = VertexIndex.of(graph, model)
    paths = wiggly_paths(graph, [1, 5, 40, 200, 3])
    table = extension_batch(graph, paths, model, index)
    monkeypatch.setattr(candidate_geometry, 'PLACEMENT_BUDGET', 1)
    by_path = extension_batch(graph, paths, model, index)
    assert np.array_equal(table.poses, by_path.poses)
    assert np.array_equal(table.edges, by_path.edges)
    assert np.array_equal(table.counts, by_path.counts)


def test_a_batch_of_long_candidates_is_placed_in_bounded_memory() -> None:
    """100 candidates of 999 m at 1 m spacing, one of them 10,000 points: the one-table pass
    would be 99,900 x 9,999 floats (7.4 GiB); placed path by path it stays small."""
    graph = chain()
    assert graph.poses is not None
    here = graph.poses[-1, :2]
    paths = [np.vstack([here, here + [0.0, 999.0]]) for _ in range(99)]
    paths.insert(0, here + np.outer(np.linspace(0.0, 999.0, 10_000), [1.0, 0.0]))
    model = ExpectedGraphModel(loop_closure_radius=0.0)
    tracemalloc.start()
    try:
        batch = extension_batch(graph, paths, model, VertexIndex.of(graph, model))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert batch.counts.tolist() == [999] * 100
    np.testing.assert_allclose(batch.poses[998, :2], here + [999.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(batch.poses[-1, :2], here + [0.0, 999.0], atol=1e-9)
    assert peak < 200e6, peak


def test_max_new_vertices_per_candidate_has_a_ceiling() -> None:
    Bounds(max_new_vertices_per_candidate=MAX_NEW_VERTICES_PER_CANDIDATE)
    with pytest.raises(GraphError, match='max_new_vertices_per_candidate must be in'):
        Bounds(max_new_vertices_per_candidate=MAX_NEW_VERTICES_PER_CANDIDATE + 1)


@pytest.mark.parametrize(
    'odometry',
    [np.zeros((3, 3)), np.diag([10.0, 10.0, 0.0])],
    ids=['zero', 'rank-deficient'],
)
def test_an_expected_graph_cut_by_singular_odometry_carries_a_note(odometry: np.ndarray) -> None:
    graph = chain()
    paths = wiggly_paths(graph, [3, 4])
    model = ExpectedGraphModel(odometry_information=odometry, loop_closure_radius=0.0)
    scorer = CandidateScorer(graph, [Criterion.D, Criterion.T], model)
    scores = scorer.evaluate(paths, Utility.GAIN)
    current = scorer.current()
    np.testing.assert_allclose(scores.utilities[:, 0], -current[0], rtol=1e-12)
    assert len(scores.notes) == 1, scores.notes  # D, not T (T of a cut graph is not 0)
    assert '2 of 2 candidates (path 0, 1)' in scores.notes[0]
    assert 'zero D weight' in scores.notes[0]


def test_a_loop_closure_that_reconnects_leaves_no_note() -> None:
    """Zero odometry weight, but every new vertex closes a loop: connected, no note."""
    graph = chain()
    assert graph.poses is not None
    back = [graph.poses[-1, :2], graph.poses[5, :2] + [0.0, 0.3]]
    model = ExpectedGraphModel(
        node_spacing=30.0, odometry_information=np.zeros((3, 3)), loop_closure_radius=1.0
    )
    scores = CandidateScorer(graph, [Criterion.D], model).evaluate([np.array(back)], Utility.GAIN)
    assert scores.notes == ()
    assert scores.utilities[0, 0] > -CandidateScorer(graph, [Criterion.D], model).current()[0]


def test_healthy_models_leave_no_note() -> None:
    graph = chain()
    scores = CandidateScorer(graph, [Criterion.D], ExpectedGraphModel()).evaluate(
        wiggly_paths(graph, [3, 4]), Utility.GAIN
    )
    assert scores.notes == ()


@pytest.mark.parametrize('scale', [1e15, 1e-15])
def test_model_weights_that_scoring_refuses_are_found_first(scale: float) -> None:
    graph = chain()
    model = ExpectedGraphModel(odometry_information=scale * np.eye(3), loop_closure_radius=0.0)
    found = model_weight_problem(graph, model, [Criterion.D])
    assert found is not None and found[0] == 'odometry_information'
    assert f'over {TRUSTED_RANGE:g}' in found[1]
    with pytest.raises(GraphError, match='span a ratio'):  # what a batch would meet
        CandidateScorer(graph, [Criterion.D], model).evaluate(
            wiggly_paths(graph, [3]), Utility.GAIN
        )


def test_loop_closure_information_counts_only_with_a_radius() -> None:
    graph = chain()
    stiff = 1e15 * np.eye(3)
    on = ExpectedGraphModel(loop_closure_information=stiff)
    found = model_weight_problem(graph, on, [Criterion.D])
    assert found is not None and found[0] == 'loop_closure_information'
    off = ExpectedGraphModel(loop_closure_information=stiff, loop_closure_radius=0.0)
    assert model_weight_problem(graph, off, [Criterion.D]) is None


@pytest.mark.parametrize(
    ('batches', 'candidates'), [(MAX_BATCHES + 1, 2), (1, MAX_CANDIDATES + 1), (0, 2)]
)
def test_agreement_refuses_counts_beyond_its_caps(batches: int, candidates: int) -> None:
    with pytest.raises(GraphError, match='is outside'):
        ranking_agreement(chain(), batches=batches, candidates=candidates)
