"""Laplacians kept across a growing graph's updates: reused when unchanged, extended when
grown, always the from-scratch matrix bit for bit."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp

from graph_opt.commands.score import random_candidates
from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms
from graph_opt.core.graph.graph_structure import is_connected
from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.information import edge_weights, kept_laplacians
from graph_opt.core.information.fim import Frame, edge_information
from graph_opt.core.information.kept_laplacians import connects_appended, kept_laplacian
from graph_opt.core.information.synthetic import random_walk_world
from graph_opt.core.linalg.gauged import BlockLaplacian, scalar_reduced_upper
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel
from graph_opt.core.scoring.candidates import CandidateScorer, Utility


def _growing_walk() -> tuple[IntArray, FloatArray]:
    """A random walk's edges in growth order (by their newer vertex), with a parallel edge,
    a self-loop, a zero-weight edge and edges to the anchor added along the way."""
    graph = random_walk_world(900, seed=3)
    edges = graph.gauge_edges
    weights = kiefer_matrix_norms(edge_information(graph, Frame.LOCAL), Criterion.D)
    extra_edges = np.array([[400, 399], [500, 500], [0, 650], [700, 0], [801, 802]])
    extra_weights = np.array([0.7, 2.0, 0.3, 1.1, 0.0])
    edges = np.vstack([edges, extra_edges])
    weights = np.concatenate([weights, extra_weights])
    order = np.argsort(edges.max(axis=1), kind='stable')
    return edges[order], weights[order]


def _same(a: sp.csc_matrix, b: sp.csc_matrix) -> bool:
    return (
        a.shape == b.shape
        and np.array_equal(a.indptr, b.indptr)
        and np.array_equal(a.indices, b.indices)
        and np.array_equal(a.data, b.data)
    )


def test_the_direct_assembly_is_the_upper_triangle_of_the_reduced_laplacian() -> None:
    edges, weights = _growing_walk()
    laplacian = BlockLaplacian(900, edges, weights.reshape(-1, 1, 1))
    expected = sp.triu(laplacian.reduced, format='csc')
    upper = scalar_reduced_upper(900, edges, weights)
    assert upper.has_sorted_indices
    np.testing.assert_allclose(upper.toarray(), expected.toarray(), rtol=1e-14, atol=1e-12)
    # the same sums in another order: equal to the last bits
    np.testing.assert_allclose(upper.diagonal(), expected.diagonal(), rtol=1e-15)


def test_a_growing_graph_extends_the_kept_matrix_bit_for_bit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    edges, weights = _growing_walk()
    extended: list[bool] = []
    extend = kept_laplacians.extended_reduced_upper

    def spy(*args: object) -> sp.csc_matrix | None:
        out = extend(*args)  # type: ignore[arg-type]
        extended.append(out is not None)
        return out

    monkeypatch.setattr(kept_laplacians, 'extended_reduced_upper', spy)
    newest = edges.max(axis=1)
    for count in range(300, 901, 50):
        m = int(np.searchsorted(newest, count))
        laplacian = kept_laplacian(count, edges[:m], weights[:m])
        assert _same(laplacian.reduced_upper, scalar_reduced_upper(count, edges[:m], weights[:m]))
        assert laplacian.connected == is_connected(count, edges[:m], weights[:m])
        if count > 300:
            assert extended[-1], count
    assert len(extended) == 12


def test_a_kept_laplacian_is_definite_as_one_made_from_scratch() -> None:
    """``definite`` is taken from the connectivity search (not repeated): the same answer as
    a fresh :class:`BlockLaplacian`'s, connected or cut by a zero weight, grown or not."""
    edges, weights = _growing_walk()
    newest = edges.max(axis=1)
    cut = weights.copy()
    cut[(edges == 850).any(axis=1)] = 0.0  # vertex 850 hangs only on zero weights
    for w in (weights, cut):
        edge_weights.forget()
        for count in (600, 700, 900):
            m = int(np.searchsorted(newest, count))
            kept = kept_laplacian(count, edges[:m], w[:m])
            fresh = BlockLaplacian(
                count, edges[:m], w[:m].reshape(-1, 1, 1), is_connected(count, edges[:m], w[:m])
            )
            assert kept.definite == fresh.definite
            assert kept.definite == (w is weights or count < 850)


def test_connectivity_on_the_assembled_matrix_is_the_edge_search() -> None:
    """Positive weights: the search runs on ``L_r``'s upper triangle and the anchor's
    neighbours; the same answer as the edge list's for graphs cut apart, held together only
    by the anchor, with the anchor alone, or with a self-loop at it."""
    edges, weights = _growing_walk()
    keep = weights > 0.0
    edges, weights = edges[keep], weights[keep]
    at_300 = (edges == 300).any(axis=1)
    cases = {
        'whole': (edges, weights),
        'vertex 300 cut off': (edges[~at_300], weights[~at_300]),
        'anchor cut off': (edges[~(edges == 0).any(axis=1)], weights[~(edges == 0).any(axis=1)]),
        'a star at the anchor': (np.array([[0, 1], [2, 0], [0, 3], [0, 0]]), np.ones(4)),
        'a star and a pair': (np.array([[0, 1], [2, 0], [3, 4], [0, 0]]), np.ones(4)),
    }
    for name, (e, w) in cases.items():
        n = 900 if len(e) > 10 else int(e.max()) + 1
        edge_weights.forget()
        found = kept_laplacian(n, e, w).connected
        assert found == is_connected(n, e, w), name
        assert found == (name in ('whole', 'a star at the anchor')), name


def test_an_edge_between_old_vertices_is_assembled_from_scratch() -> None:
    edges, weights = _growing_walk()
    m = int(np.searchsorted(edges.max(axis=1), 500))
    kept_laplacian(500, edges[:m], weights[:m])
    closing = np.vstack([edges[:m], [[120, 480]]])
    closing_weights = np.concatenate([weights[:m], [0.9]])
    kept = kept_laplacian(500, edges[:m], weights[:m])
    appended = closing[m:], closing_weights[m:]
    assert kept_laplacians.extended_reduced_upper(kept, 500, *appended) is None
    laplacian = kept_laplacian(500, closing, closing_weights)
    assert _same(laplacian.reduced_upper, scalar_reduced_upper(500, closing, closing_weights))


def test_an_unchanged_laplacian_is_the_kept_one_with_its_factorization() -> None:
    edges, weights = _growing_walk()
    first = kept_laplacian(900, edges, weights)
    log_det = first.reduced_log_det()
    again = kept_laplacian(900, edges.copy(), weights.copy())
    assert again is first and again.reduced_log_det() == log_det
    changed = weights.copy()
    changed[10] *= 1.5
    assert kept_laplacian(900, edges, changed) is not first
    edge_weights.forget()
    assert kept_laplacian(900, edges, weights) is not first


def test_only_the_last_two_graphs_are_kept() -> None:
    """Memory: the Laplacians (and factors) of the last two graphs, every criterion's."""
    edges, weights = _growing_walk()
    newest = edges.max(axis=1)
    made = {}
    for count in (600, 700, 800):
        m = int(np.searchsorted(newest, count))
        made[count] = [kept_laplacian(count, edges[:m], w) for w in (weights[:m], 2 * weights[:m])]
    assert made[800][0].edges is made[800][1].edges  # one graph's edges held once
    for count in (700, 800):
        m = int(np.searchsorted(newest, count))
        assert kept_laplacian(count, edges[:m], 2 * weights[:m]) is made[count][1]
    m = int(np.searchsorted(newest, 600))
    assert kept_laplacian(600, edges[:m], weights[:m]) is not made[600][0]


def test_new_weights_on_the_same_edges_refactor_in_the_kept_order() -> None:
    """The kept factor hands its solver over (numeric refactorization only); the result is the
    from-scratch factor bit for bit, and the kept factor still solves, with a solver of its own."""
    from graph_opt.core.linalg.ordering import QdldlLU

    edges, weights = _growing_walk()
    first = kept_laplacian(900, edges, weights)
    first_lu = first.factor.lu
    assert isinstance(first_lu, QdldlLU)
    rhs = np.random.default_rng(0).standard_normal(899)
    before = first_lu.solve(rhs)
    changed = weights * np.where(np.arange(weights.size) % 3 == 0, 1.7, 1.0)
    second = kept_laplacian(900, edges, changed)
    assert second.pattern_donor is first
    lu = second.factor.lu
    assert isinstance(lu, QdldlLU) and first_lu._solver is None  # handed over
    fresh = BlockLaplacian(900, edges, changed.reshape(-1, 1, 1))
    expected = fresh.factor.lu
    assert isinstance(expected, QdldlLU)
    np.testing.assert_array_equal(lu.order, expected.order)
    np.testing.assert_array_equal(lu.pivots, expected.pivots)
    np.testing.assert_array_equal(lu.L.data, expected.L.data)
    assert second.reduced_log_det() == fresh.reduced_log_det()
    np.testing.assert_array_equal(lu.solve(rhs), expected.solve(rhs))
    np.testing.assert_array_equal(first_lu.solve(rhs), before)  # a new solver of its own


def test_each_criterion_of_a_reweighted_graph_gets_a_donor_of_its_own() -> None:
    edges, weights = _growing_walk()
    donors = [kept_laplacian(900, edges, weights * s) for s in (1.0, 2.0)]
    for laplacian in donors:
        assert laplacian.factor.lu is not None
    made = [kept_laplacian(900, edges, weights * s) for s in (1.5, 3.0)]
    assert {id(m.pattern_donor) for m in made} == {id(d) for d in donors}
    for m in made:
        assert m.factor.lu is not None
    assert not any(d.factor.lu.can_hand_over for d in donors)  # type: ignore[union-attr]


def test_appended_vertices_are_connected_only_through_positive_edges() -> None:
    edges = np.array([[1, 2], [2, 3], [0, 4]])
    for weights in ([1.0, 1.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [1.0, 1.0, 0.0]):
        w = np.array(weights)
        whole = np.vstack([[[0, 1]], edges])
        expected = is_connected(5, whole, np.concatenate([[1.0], w]))
        assert connects_appended(2, 5, edges, w) == expected, weights


def test_a_republished_graph_reuses_the_factorization_and_scores_the_same() -> None:
    """The node's case: the same graph published again with re-optimized poses (local frame:
    the same information, so the same L_gamma) is scored on the kept factorization, with the
    utilities of a scorer that keeps nothing."""
    graph = random_walk_world(1500, seed=4)
    model = ExpectedGraphModel()
    criteria = [Criterion.D, Criterion.A]
    first = CandidateScorer(graph, criteria, model)
    first.current()
    assert graph.poses is not None
    moved = replace(graph, poses=graph.poses + np.array([0.01, -0.02, 0.001]))
    paths = random_candidates(moved, 30, 2)
    second = CandidateScorer(moved, criteria, model)
    assert second._extensions is not None and first._extensions is not None
    for c in criteria:
        assert second._extensions.bases[c] is first._extensions.bases[c]
    kept = second.evaluate(paths, Utility.GAIN).utilities
    edge_weights.forget()
    fresh = CandidateScorer(moved, criteria, model)
    assert fresh._extensions is not None
    assert fresh._extensions.bases[Criterion.D] is not first._extensions.bases[Criterion.D]
    np.testing.assert_array_equal(kept, fresh.evaluate(paths, Utility.GAIN).utilities)
