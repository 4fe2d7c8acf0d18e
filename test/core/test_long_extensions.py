"""D of long extensions (banded Schur complement or sparse refactoring) equals the rebuild.

References: the expected graph's reduced Laplacian rebuilt from its edges
(:func:`~graph_opt.core.information.laplacian.laplacian_of_edges`) and, for the small graphs of the
property test, numpy's dense ``slogdet`` of that matrix. Tolerance 1e-9 relative on D.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import graph_opt
import graph_opt.core.scoring.long_extensions as long_extensions
from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.information.laplacian import laplacian_of_edges
from graph_opt.core.scoring.candidates import Scoring, Utility, score_candidates
from graph_opt.core.scoring.incremental import ExtensionScorer
from graph_opt.core.scoring.long_extensions import LongRoute, choose_route, long_log_dets

DATA = Path(graph_opt.__file__).parent / 'data'


def dense_log_det(node_count: int, edges: np.ndarray, weights: np.ndarray) -> float:
    """``log det L_r`` from numpy's dense ``slogdet`` (``-inf`` when not positive)."""
    matrix = laplacian_of_edges(node_count, edges, weights).reduced.toarray()
    sign, value = np.linalg.slogdet(matrix)
    return float(value) if sign > 0 else -np.inf


@st.composite
def long_batch(draw: st.DrawFn) -> tuple[int, np.ndarray, np.ndarray, list[tuple]]:
    """A random connected graph and a batch of chains, short and long, with loop closures.

    Some chains have extra edges among their own vertices (within or beyond the band the
    banded route accepts), some close loops onto the anchor.
    """
    n = draw(st.integers(2, 30))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    edges = [(int(rng.integers(0, i)), i) for i in range(1, n)]
    edges += [tuple(int(v) for v in rng.choice(n, 2, replace=False)) for _ in range(n // 3)]
    weights = 10.0 ** rng.uniform(-1, 2) * rng.uniform(0.1, 10.0, len(edges))
    extensions = []
    for _ in range(draw(st.integers(1, 5))):
        k = int(rng.choice([int(rng.integers(1, 20)), int(rng.integers(25, 90))]))
        new = [(int(rng.integers(0, n)), n)] + [(n + i, n + i + 1) for i in range(k - 1)]
        for _ in range(int(rng.integers(0, min(3 * k, 60)))):
            new.append((n + int(rng.integers(0, k)), int(rng.integers(0, n))))
        for _ in range(int(rng.integers(0, 3))):
            a = int(rng.integers(0, k))
            reach = int(rng.choice([2, 8, 30]))
            new.append((n + a, n + min(k - 1, a + int(rng.integers(1, reach + 1)))))
        extensions.append((k, np.array(new), rng.uniform(0.1, 10.0, len(new))))
    return n, np.array(edges), weights, extensions


def batch_arrays(extensions: list[tuple]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    counts = np.array([k for k, _, _ in extensions])
    edges = np.vstack([e for _, e, _ in extensions])
    owner = np.concatenate([np.full(len(e), i) for i, (_, e, _) in enumerate(extensions)])
    weights = np.concatenate([w for _, _, w in extensions])
    return counts, edges, owner, weights


@settings(max_examples=60, deadline=None)
@given(case=long_batch(), spectrum=st.sampled_from(list(Spectrum)))
def test_long_and_short_extensions_in_one_batch_equal_the_rebuild(
    case: tuple, spectrum: Spectrum
) -> None:
    n, edges, weights, extensions = case
    scorer = ExtensionScorer(n, edges, {Criterion.D: weights}, spectrum)
    scorer.current()
    counts, new_edges, owner, new_weights = batch_arrays(extensions)
    got = scorer.extended_batch(counts, new_edges, owner, {Criterion.D: new_weights})
    for i, (k, new, w) in enumerate(extensions):
        want = laplacian_of_edges(
            n + k, np.vstack([edges, new]), np.concatenate([weights, w])
        ).criterion(Criterion.D, spectrum)
        assert got[Criterion.D][i] == pytest.approx(want, rel=1e-9), (i, k)


@settings(max_examples=40, deadline=None)
@given(case=long_batch(), route=st.sampled_from(list(LongRoute)))
def test_each_route_equals_the_dense_determinant(case: tuple, route: LongRoute) -> None:
    n, edges, weights, extensions = case
    scorer = ExtensionScorer(n, edges, {Criterion.D: weights})
    scorer.current()
    base = scorer.bases[Criterion.D]
    counts, new_edges, owner, new_weights = batch_arrays(extensions)
    got = long_log_dets(
        scorer._partial(Criterion.D), base, counts, new_edges, owner, new_weights, route
    )
    for i, (k, new, w) in enumerate(extensions):
        want = dense_log_det(n + k, np.vstack([edges, new]), np.concatenate([weights, w]))
        assert got[i] == pytest.approx(want, rel=1e-9, abs=1e-9), (i, k, route)


@pytest.mark.parametrize('chain_weight', [1.0, 0.1, 3.7])
def test_an_unattached_long_chain_is_singular_on_every_route(chain_weight: float) -> None:
    # The chain's only edge to the graph has zero weight: C is singular, so is L'_r (its
    # last Cholesky pivot is 0 exactly for weight 1, round-off for the others).
    n, k = 5, 80  # long: more than LONG_NEW_VERTICES new vertices
    edges = np.array([(i, i + 1) for i in range(n - 1)])
    new = np.array([(n - 1, n)] + [(n + i, n + i + 1) for i in range(k - 1)])
    w = np.concatenate([[0.0], np.full(k - 1, chain_weight)])
    scorer = ExtensionScorer(n, edges, {Criterion.D: np.ones(n - 1)})
    scorer.current()
    owner = np.zeros(k, dtype=np.int64)
    got = scorer.extended_batch(np.array([k]), new, owner, {Criterion.D: w})
    assert got[Criterion.D][0] == 0.0
    assert (
        laplacian_of_edges(
            n + k, np.vstack([edges, new]), np.concatenate([np.ones(n - 1), w])
        ).criterion(Criterion.D)
        == 0.0
    )
    base = scorer.bases[Criterion.D]
    for route in LongRoute:
        value = long_log_dets(base.inverse_entries, base, np.array([k]), new, owner, w, route)
        assert value[0] == -np.inf, route


@pytest.mark.parametrize('route', [*LongRoute, None])
def test_paths_of_hundreds_of_vertices_along_mitb_score_as_the_rebuild(
    route: LongRoute | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Long paths back along the driven roads (many loop closures) and short ones."""
    from graph_opt.core.scoring.agreement import dataset_model, typical_spacing

    graph = read_g2o(DATA / 'MITb.g2o').induced_by_first(300)
    spacing = typical_spacing(graph)
    model = dataset_model(graph, spacing, 2.0 * spacing)
    assert graph.poses is not None
    trail = graph.poses[::-1, :2]
    paths = [trail[:2], trail[:40], trail[:150], trail[:299], trail[100:299:3]]
    if route is not None:
        monkeypatch.setattr(long_extensions, 'choose_route', lambda *_: route)
    got = score_candidates(graph, paths, [Criterion.D], Utility.ABSOLUTE, model)
    want = score_candidates(
        graph, paths, [Criterion.D], Utility.ABSOLUTE, model, scoring=Scoring.REBUILD
    )
    np.testing.assert_allclose(got, want, rtol=1e-9)


def test_the_route_follows_the_predicted_work() -> None:
    graph = read_g2o(DATA / 'MITb.g2o').induced_by_first(300)
    base = laplacian_of_edges(graph.node_count, graph.gauge_edges, np.ones(len(graph.edges)))
    assert choose_route(base, 300, 1) is LongRoute.BANDED
    assert choose_route(base, 300, 300) is LongRoute.REBUILD
