"""A graph grown by a few vertices, scored on its predecessor's factorization, against a
scorer that factors it (nothing kept)."""

from __future__ import annotations

import numpy as np
import pytest

from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.graph.pose_graph import FloatArray, PoseGraph
from graph_opt.core.information import edge_weights, kept_laplacians
from graph_opt.core.information.synthetic import random_walk_world
from graph_opt.core.scoring.agreement import candidate_batch, typical_spacing
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel
from graph_opt.core.scoring.candidates import CandidateScorer, Utility
from graph_opt.core.scoring.grown_scorer import MAX_GROWTH_VERTICES, GrownScorer
from graph_opt.core.scoring.incremental import ExtensionScorer

MODEL = ExpectedGraphModel()


def _in_growth_order(graph: PoseGraph) -> PoseGraph:
    return graph.select_edges(np.argsort(graph.edges.max(axis=1), kind='stable'))


def _scored(
    graph: PoseGraph, criteria: list[Criterion], spectrum: Spectrum, paths: list[FloatArray]
) -> tuple[CandidateScorer, FloatArray, FloatArray, FloatArray]:
    scorer = CandidateScorer(graph, criteria, MODEL, spectrum=spectrum)
    current = scorer.current()
    return (
        scorer,
        current,
        scorer.score(paths, Utility.ABSOLUTE),
        scorer.score(paths, Utility.GAIN),
    )


def _fresh(
    graph: PoseGraph, criteria: list[Criterion], spectrum: Spectrum, paths: list[FloatArray]
) -> tuple[CandidateScorer, FloatArray, FloatArray, FloatArray]:
    """As :func:`_scored` with nothing kept, the kept state put back afterwards."""
    saved = kept_laplacians._snapshot()
    edge_weights.forget()
    try:
        return _scored(graph, criteria, spectrum, paths)
    finally:
        edge_weights.forget()
        with kept_laplacians._lock:
            kept_laplacians._kept[:] = saved


def _assert_grown_scores_as_factored(
    graph: PoseGraph, criteria: list[Criterion], spectrum: Spectrum, paths: list[FloatArray]
) -> None:
    """Scored on a kept predecessor's factorization, as a scorer that factors the graph."""
    scorer, current, absolute, gain = _scored(graph, criteria, spectrum, paths)
    assert isinstance(scorer._extensions, GrownScorer)
    fresh, f_current, f_absolute, f_gain = _fresh(graph, criteria, spectrum, paths)
    assert isinstance(fresh._extensions, ExtensionScorer)
    np.testing.assert_allclose(current, f_current, rtol=1e-13)
    np.testing.assert_allclose(absolute, f_absolute, rtol=1e-13)
    np.testing.assert_allclose(gain, f_gain, rtol=0, atol=1e-11 * np.abs(f_gain).max())


def _paths(graph: PoseGraph, length: float, seed: int) -> list[FloatArray]:
    spacing = typical_spacing(graph)
    return candidate_batch(graph, 30, length * spacing, np.random.default_rng(seed)).paths


@pytest.mark.parametrize('spectrum', [Spectrum.ANCHORED, Spectrum.NONZERO])
@pytest.mark.parametrize('criteria', [[Criterion.D], [Criterion.T, Criterion.D]])
def test_a_walk_grown_by_a_few_vertices_scores_as_factored(
    criteria: list[Criterion], spectrum: Spectrum
) -> None:
    whole = _in_growth_order(random_walk_world(900, seed=6))
    first = whole.induced_by_first(860)
    _scored(first, criteria, spectrum, [])
    for count in (861, 867, 860 + MAX_GROWTH_VERTICES):
        graph = whole.induced_by_first(count)
        paths = _paths(graph, 10.0, count)
        _assert_grown_scores_as_factored(graph, criteria, spectrum, paths)


def test_long_candidates_of_a_grown_graph_score_as_factored() -> None:
    whole = _in_growth_order(random_walk_world(700, seed=8))
    _scored(whole.induced_by_first(690), [Criterion.D], Spectrum.ANCHORED, [])
    graph = whole.induced_by_first(700)
    paths = _paths(graph, 90.0, 1)  # more new vertices than LONG_NEW_VERTICES
    scorer, current, absolute, _ = _scored(graph, [Criterion.D], Spectrum.ANCHORED, paths)
    assert isinstance(scorer._extensions, GrownScorer)
    assert max(extension.ids.size for extension in scorer.extensions(paths)) > 64
    _, f_current, f_absolute, _ = _fresh(graph, [Criterion.D], Spectrum.ANCHORED, paths)
    np.testing.assert_allclose(current, f_current, rtol=1e-13)
    np.testing.assert_allclose(absolute, f_absolute, rtol=1e-12)


def test_what_is_factored_instead() -> None:
    """A, E and E~ need solves; more growth than the limit; an edge between old vertices."""
    whole = _in_growth_order(random_walk_world(600, seed=9))
    first = whole.induced_by_first(550)
    _scored(first, [Criterion.D, Criterion.A], Spectrum.ANCHORED, [])
    grown = whole.induced_by_first(555)
    scorer = CandidateScorer(grown, [Criterion.D, Criterion.A], MODEL)
    assert isinstance(scorer._extensions, ExtensionScorer)
    edge_weights.forget()
    _scored(first, [Criterion.D], Spectrum.ANCHORED, [])
    far = whole.induced_by_first(550 + MAX_GROWTH_VERTICES + 1)
    assert isinstance(CandidateScorer(far, [Criterion.D], MODEL)._extensions, ExtensionScorer)
    closing = grown.select_edges(np.arange(grown.edge_count))
    old_pair = np.array([[10, 500]])
    closing = type(grown)(
        grown.group,
        grown.ids,
        grown.poses,
        np.vstack([grown.edges, old_pair]),
        np.concatenate([grown.information, grown.information[:1]]),
        grown.anchor,
    )
    assert isinstance(CandidateScorer(closing, [Criterion.D], MODEL)._extensions, ExtensionScorer)


def test_a_growth_joined_by_no_information_is_not_scored_incrementally() -> None:
    whole = _in_growth_order(random_walk_world(400, seed=2))
    first = whole.induced_by_first(390)
    _scored(first, [Criterion.D], Spectrum.ANCHORED, [])
    grown = whole.induced_by_first(391)
    information = grown.information.copy()
    information[grown.edges.max(axis=1) == 390] = 0.0
    cut = type(grown)(grown.group, grown.ids, grown.poses, grown.edges, information, grown.anchor)
    scorer = CandidateScorer(cut, [Criterion.D], MODEL)
    assert not isinstance(scorer._extensions, GrownScorer)


def test_a_growth_with_edges_to_the_anchor_and_parallel_edges() -> None:
    whole = _in_growth_order(random_walk_world(500, seed=4))
    first = whole.induced_by_first(480)
    _scored(first, [Criterion.D, Criterion.T], Spectrum.ANCHORED, [])
    grown = whole.induced_by_first(486)
    extra = np.array([[484, 0], [485, 484], [483, 200]])
    graph = type(grown)(
        grown.group,
        grown.ids,
        grown.poses,
        np.vstack([grown.edges, extra]),
        np.concatenate([grown.information, grown.information[-3:] * 0.5]),
        grown.anchor,
    )
    paths = _paths(graph, 10.0, 3)
    _assert_grown_scores_as_factored(graph, [Criterion.D, Criterion.T], Spectrum.ANCHORED, paths)


def test_weights_spanning_more_than_the_incremental_range_are_factored() -> None:
    whole = _in_growth_order(random_walk_world(400, seed=5))
    _scored(whole.induced_by_first(390), [Criterion.D], Spectrum.ANCHORED, [])
    grown = whole.induced_by_first(392)
    information = grown.information.copy()
    information[-1] *= 1e10  # the growth's last edge, against weights of order 1-100
    stiff = type(grown)(
        grown.group, grown.ids, grown.poses, grown.edges, information, grown.anchor
    )
    scorer = CandidateScorer(stiff, [Criterion.D], MODEL)
    assert isinstance(scorer._extensions, ExtensionScorer)
