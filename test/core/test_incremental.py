"""Incremental evaluation equals the rebuild from scratch (issue 4).

Three incremental paths are checked against the reference ``BlockLaplacian`` of the whole
graph: bordered extensions (candidate scoring), the growth experiment's kept inverses, and
``score_candidates`` itself. Tolerances: 1e-9 relative for D, T, A; 1e-6 for E and E~.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import graph_opt
from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.criteria.analysis import fim_criteria, laplacian_criteria
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.growth.experiment import run_experiment
from graph_opt.core.information.fim import Frame
from graph_opt.core.information.laplacian import laplacian_of_edges
from graph_opt.core.information.synthetic import grid_world
from graph_opt.core.linalg.selected_inverse import PartialInverse
from graph_opt.core.scoring import batched_extensions
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel
from graph_opt.core.scoring.candidates import Scoring, Utility, score_candidates
from graph_opt.core.scoring.incremental import ExtensionScorer

DATA = Path(graph_opt.__file__).parent / 'data'
TOLERANCE = {
    Criterion.D: 1e-9,
    Criterion.T: 1e-9,
    Criterion.A: 1e-9,
    Criterion.E: 1e-6,
    Criterion.ETILDE: 1e-6,
}


def assert_same(
    got: dict[Criterion, float],
    want: dict[Criterion, float],
    what: str,
    tolerance: float | None = None,
) -> None:
    for c in got:
        scale = max(abs(want[c]), 1e-300)
        rel = TOLERANCE[c] if tolerance is None else tolerance
        assert abs(got[c] - want[c]) <= rel * scale, (what, c, got[c], want[c])


@st.composite
def graph_and_extension(draw: st.DrawFn) -> tuple[int, np.ndarray, dict, int, np.ndarray, dict]:
    """A random connected weighted graph and a chain of new vertices with loop closures."""
    n = draw(st.integers(2, 40))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    parents = [int(rng.integers(0, i)) for i in range(1, n)]
    edges = [(p, i) for i, p in zip(range(1, n), parents, strict=True)]
    for _ in range(draw(st.integers(0, 10))):
        a, b = rng.choice(n, size=2, replace=False)
        edges.append((int(a), int(b)))
    k = draw(st.integers(1, 12))
    start = int(rng.integers(0, n))
    new = [(start, n)] + [(n + i, n + i + 1) for i in range(k - 1)]
    for _ in range(draw(st.integers(0, 6))):
        new.append((n + int(rng.integers(0, k)), int(rng.integers(0, n))))
    if draw(st.booleans()):
        new.append((n + int(rng.integers(0, k)), 0))
    scale = 10.0 ** rng.uniform(-2, 3, size=len(ALL_CRITERIA))
    weights = {
        c: s * rng.uniform(0.1, 10.0, len(edges)) for c, s in zip(ALL_CRITERIA, scale, strict=True)
    }
    new_weights = {
        c: s * rng.uniform(0.1, 10.0, len(new)) for c, s in zip(ALL_CRITERIA, scale, strict=True)
    }
    return (n, np.array(edges), weights, k, np.array(new), new_weights)


@settings(max_examples=60, deadline=None)
@given(case=graph_and_extension(), spectrum=st.sampled_from(list(Spectrum)))
def test_bordered_extension_equals_rebuild(case: tuple, spectrum: Spectrum) -> None:
    n, edges, weights, k, new, new_weights = case
    scorer = ExtensionScorer(n, edges, weights, spectrum)
    scorer.current()
    got = scorer.extended(k, new, new_weights)
    all_edges = np.vstack([edges, new])
    want = {
        c: laplacian_of_edges(
            n + k, all_edges, np.concatenate([weights[c], new_weights[c]])
        ).criterion(c, spectrum)
        for c in ALL_CRITERIA
    }
    assert_same(got, want, 'bordered')


def test_extension_repairs_a_disconnected_graph() -> None:
    # Vertices 0-1 and 2-3 are apart; the new vertex 4 joins them.
    edges = np.array([[0, 1], [2, 3]])
    weights = {c: np.ones(2) for c in ALL_CRITERIA}
    scorer = ExtensionScorer(4, edges, weights)
    assert scorer.current()[Criterion.D] == 0.0
    new = np.array([[1, 4], [4, 2]])
    got = scorer.extended(1, new, {c: np.ones(2) for c in ALL_CRITERIA})
    # A path of 5 unit edges from vertex 0: det(L_r) = 1, so D = 1.
    assert got[Criterion.D] == pytest.approx(1.0, rel=1e-12)
    assert got[Criterion.E] > 0.0


def test_pendant_chain_multiplies_spanning_trees_by_its_weights() -> None:
    edges = np.array([[0, 1], [1, 2], [2, 0]])
    weights = {Criterion.D: np.array([1.0, 2.0, 3.0])}
    scorer = ExtensionScorer(3, edges, weights)
    base = laplacian_of_edges(3, edges, weights[Criterion.D]).log_det()
    chain = np.array([[2, 3], [3, 4]])
    got = scorer.extended(2, chain, {Criterion.D: np.array([5.0, 7.0])})
    assert np.log(got[Criterion.D]) * 4 == pytest.approx(base + np.log(35.0), rel=1e-12)


@pytest.mark.parametrize('frame', list(Frame))
@pytest.mark.parametrize('spectrum', list(Spectrum))
def test_score_candidates_incremental_equals_rebuild(frame: Frame, spectrum: Spectrum) -> None:
    graph = read_g2o(DATA / 'MITb.g2o').induced_by_first(300)
    assert graph.poses is not None
    start = graph.poses[-1, :2]
    back = graph.poses[250, :2]
    paths = [
        np.array([start, start + [5.0, 0.0], start + [10.0, 0.0]]),
        np.array([start, back]),
        np.array([start, start + [0.0, 3.0], back]),
    ]
    info = np.median(graph.information, axis=0)
    model = ExpectedGraphModel(
        node_spacing=1.0,
        odometry_information=info,
        loop_closure_radius=3.0,
        loop_closure_information=info,
    )
    got, want = (
        score_candidates(
            graph, paths, ALL_CRITERIA, Utility.ABSOLUTE, model, frame, spectrum, scoring
        )
        for scoring in (Scoring.INCREMENTAL, Scoring.REBUILD)
    )
    for j, c in enumerate(ALL_CRITERIA):
        scale = np.abs(want[:, j]).max()
        assert np.abs(got[:, j] - want[:, j]).max() <= TOLERANCE[c] * scale, c


@pytest.mark.parametrize(
    ('name', 'count', 'frame', 'spectrum'),
    [
        ('MITb', 808, Frame.LOCAL, Spectrum.ANCHORED),
        ('INTEL', 400, Frame.ADJOINT, Spectrum.NONZERO),
        ('smallGrid3D', 125, Frame.ROTATED, Spectrum.ANCHORED),
    ],
)
def test_growth_experiment_equals_rebuild(
    name: str, count: int, frame: Frame, spectrum: Spectrum
) -> None:
    graph = read_g2o(DATA / f'{name}.g2o').induced_by_first(count)
    result = run_experiment(graph, every=max(1, count // 4), frame=frame, spectrum=spectrum)
    assert result.steps[-1].nodes == count
    for step in result.steps[1:]:
        sub = graph.induced_by_first(step.nodes)
        assert step.fim is not None
        assert_same(step.laplacian, laplacian_criteria(sub, frame, spectrum), f'L {step.nodes}')
        # INTEL's FIMs (condition 2.4e11) in the adjoint frame are not determined to 1e-9 by
        # any double-precision method: growth, sparse and the dense reference differ by up
        # to 3e-7 (measured). Laplacians keep 1e-9.
        assert_same(step.fim, fim_criteria(sub, frame, spectrum), f'Y {step.nodes}', 1e-6)


def test_growth_rebuilds_when_a_vertex_arrives_unattached() -> None:
    # Vertex 2 has no edge to earlier vertices until vertex 3 joins it to the rest.
    eye = np.eye(3)
    graph = PoseGraph.from_arrays(
        Group.SE2,
        [0, 1, 2, 3],
        np.zeros((4, 3)),
        [[0, 1], [3, 1], [3, 2]],
        [eye, 2 * eye, 3 * eye],
    )
    result = run_experiment(graph)
    by_nodes = {s.nodes: s for s in result.steps}
    assert by_nodes[3].laplacian[Criterion.D] == 0.0
    assert by_nodes[3].fim is not None and by_nodes[3].fim[Criterion.E] == 0.0
    assert_same(by_nodes[4].laplacian, laplacian_criteria(graph), 'reconnected')
    assert by_nodes[4].fim is not None
    assert_same(by_nodes[4].fim, fim_criteria(graph), 'reconnected FIM')


def test_100k_vertex_grid_world_scores_candidates() -> None:
    graph = grid_world(316, 317)
    assert graph.node_count == 100172
    assert graph.poses is not None
    start = graph.poses[-1, :2]
    paths = [
        np.array([start, start + [0.0, -6.0]]),
        np.array([start, start + [0.0, 6.0]]),
    ]
    model = ExpectedGraphModel(node_spacing=1.0, loop_closure_radius=1.1)
    gains = score_candidates(graph, paths, [Criterion.D, Criterion.T], Utility.GAIN, model)
    # Driving back over the swept grid closes loops; driving off it does not.
    assert gains[0, 0] > gains[1, 0]
    expected = score_candidates(
        graph, paths[:1], [Criterion.D], Utility.GAIN, model, scoring=Scoring.REBUILD
    )
    assert gains[0, 0] == pytest.approx(expected[0, 0], rel=1e-9, abs=1e-12)


@st.composite
def graph_and_extensions(draw: st.DrawFn) -> tuple[int, np.ndarray, dict, list[tuple]]:
    """A random connected weighted graph and several extensions of it (a candidate batch)."""
    n, edges, weights, *_ = draw(graph_and_extension())
    extensions = []
    for _ in range(draw(st.integers(1, 6))):
        _, _, _, k, new, new_weights = draw(graph_and_extension())
        new = new.copy()
        # Re-target the drawn extension's old endpoints onto this graph's vertices.
        old = new < new.max() - k + 1
        new[new >= new.max() - k + 1] += n - (new.max() - k + 1)
        new[old] %= n
        extensions.append((k, new, new_weights))
    return n, edges, weights, extensions


@settings(max_examples=60, deadline=None)
@given(case=graph_and_extensions(), spectrum=st.sampled_from(list(Spectrum)))
def test_batched_extensions_equal_rebuild(case: tuple, spectrum: Spectrum) -> None:
    n, edges, weights, extensions = case
    scorer = ExtensionScorer(n, edges, weights, spectrum)
    scorer.current()
    counts = np.array([k for k, _, _ in extensions])
    new_edges = np.vstack([e for _, e, _ in extensions])
    owner = np.concatenate([np.full(len(e), i) for i, (_, e, _) in enumerate(extensions)])
    new_weights = {c: np.concatenate([w[c] for _, _, w in extensions]) for c in ALL_CRITERIA}
    got = scorer.extended_batch(counts, new_edges, owner, new_weights)
    for i, (k, new, w) in enumerate(extensions):
        want = {
            c: laplacian_of_edges(
                n + k, np.vstack([edges, new]), np.concatenate([weights[c], w[c]])
            ).criterion(c, spectrum)
            for c in ALL_CRITERIA
        }
        assert_same({c: float(got[c][i]) for c in ALL_CRITERIA}, want, f'batch {i}')


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), size=st.integers(2, 60))
def test_partial_inverse_blocks_equal_the_dense_inverse(seed: int, size: int) -> None:
    rng = np.random.default_rng(seed)
    parents = [int(rng.integers(0, i)) for i in range(1, size)]
    edges = [(p, i) for i, p in zip(range(1, size), parents, strict=True)]
    edges += [tuple(rng.choice(size, 2, replace=False)) for _ in range(size // 3)]
    base = laplacian_of_edges(size, np.array(edges), rng.uniform(0.1, 10.0, len(edges)))
    assert base.factor.lu is not None
    partial = PartialInverse.of(base.factor.lu)
    assert partial is not None
    rows = rng.choice(size - 1, int(rng.integers(1, size)), replace=False)
    want = np.linalg.inv(base.reduced.toarray())[np.ix_(rows, rows)]
    np.testing.assert_allclose(
        partial.block(rows), want, rtol=1e-9, atol=1e-12 * np.abs(want).max()
    )


@pytest.mark.parametrize('spectrum', list(Spectrum))
@pytest.mark.parametrize('name', ['MITb', 'INTEL'])
def test_a_random_batch_scores_as_the_rebuild(name: str, spectrum: Spectrum) -> None:
    from graph_opt.core.scoring.agreement import candidate_batch, dataset_model, typical_spacing

    graph = read_g2o(DATA / f'{name}.g2o').induced_by_first(500)
    spacing = typical_spacing(graph)
    model = dataset_model(graph, spacing, 2.0 * spacing)
    paths = candidate_batch(graph, 30, 10.0 * spacing, np.random.default_rng(3)).paths
    got, want = (
        score_candidates(
            graph, paths, ALL_CRITERIA, Utility.ABSOLUTE, model, Frame.LOCAL, spectrum, scoring
        )
        for scoring in (Scoring.INCREMENTAL, Scoring.REBUILD)
    )
    for j, c in enumerate(ALL_CRITERIA):
        scale = np.abs(want[:, j]).max()
        assert np.abs(got[:, j] - want[:, j]).max() <= TOLERANCE[c] * scale, c


@pytest.mark.parametrize(
    ('name', 'frame', 'spectrum'),
    [
        ('MITb', Frame.LOCAL, Spectrum.ANCHORED),
        ('INTEL', Frame.ADJOINT, Spectrum.NONZERO),
        ('smallGrid3D', Frame.ROTATED, Spectrum.ANCHORED),
    ],
)
def test_expected_fim_criteria_equal_rebuild(name: str, frame: Frame, spectrum: Spectrum) -> None:
    from graph_opt.core.scoring.agreement import (
        candidate_batch,
        dataset_model,
        expected_fim_criteria,
        typical_spacing,
    )
    from graph_opt.core.scoring.candidate_model import extend_graph
    from graph_opt.core.scoring.candidates import CandidateScorer

    graph = read_g2o(DATA / f'{name}.g2o').induced_by_first(120)
    spacing = typical_spacing(graph)
    model = dataset_model(graph, spacing, 3.0 * spacing)
    paths = candidate_batch(graph, 6, 10.0 * spacing, np.random.default_rng(1)).paths
    extensions = CandidateScorer(graph, [Criterion.D], model, frame, spectrum).extensions(paths)
    assert sum(e.loop_closure_count for e in extensions) > 0
    got = expected_fim_criteria(graph, extensions, frame, spectrum)
    for row, extension in zip(got, extensions, strict=True):
        want = fim_criteria(extend_graph(graph, extension), frame, spectrum)
        # As for the growth experiment: FIMs of INTEL's condition are good to 1e-6.
        tolerance = 1e-6 if name == 'INTEL' else None
        assert_same(dict(zip(ALL_CRITERIA, row, strict=True)), want, name, tolerance)


def test_a_single_vertex_graph_extends_under_every_criterion() -> None:
    scorer = ExtensionScorer(
        1, np.zeros((0, 2), dtype=np.int64), {c: np.zeros(0) for c in ALL_CRITERIA}
    )
    chain = np.array([[0, 1], [1, 2]])
    weights = {c: np.array([2.0, 3.0]) for c in ALL_CRITERIA}
    got = scorer.extended_batch(np.array([2]), chain, np.array([0, 0]), weights)
    want = laplacian_of_edges(3, chain, np.array([2.0, 3.0])).criteria(ALL_CRITERIA)
    assert_same({c: float(v[0]) for c, v in got.items()}, want, 'single vertex')


def test_long_batches_are_scored_in_chunks_with_the_same_results(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from graph_opt.core.scoring.agreement import candidate_batch, dataset_model, typical_spacing

    graph = read_g2o(DATA / 'MITb.g2o').induced_by_first(400)
    spacing = typical_spacing(graph)
    model = dataset_model(graph, spacing, 2.0 * spacing)
    rng = np.random.default_rng(5)
    paths = candidate_batch(graph, 20, 10.0 * spacing, rng).paths
    paths += candidate_batch(graph, 5, 40.0 * spacing, rng).paths
    whole = score_candidates(graph, paths, [Criterion.D], Utility.ABSOLUTE, model)
    monkeypatch.setattr(batched_extensions, '_STACK_ENTRIES', 2000)
    chunked = score_candidates(graph, paths, [Criterion.D], Utility.ABSOLUTE, model)
    np.testing.assert_allclose(chunked, whole, rtol=1e-12)
    rebuilt = score_candidates(
        graph, paths, [Criterion.D], Utility.ABSOLUTE, model, scoring=Scoring.REBUILD
    )
    np.testing.assert_allclose(chunked, rebuilt, rtol=1e-9)
