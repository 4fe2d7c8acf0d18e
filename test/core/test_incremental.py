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
from graph_opt.core.analysis import fim_criteria, laplacian_criteria
from graph_opt.core.candidates import (
    ExpectedGraphModel,
    Scoring,
    Utility,
    score_candidates,
)
from graph_opt.core.criteria import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.fim import Frame
from graph_opt.core.growth import run_experiment
from graph_opt.core.incremental import ExtensionScorer
from graph_opt.core.io import read_g2o
from graph_opt.core.laplacian import laplacian_of_edges
from graph_opt.core.pose_graph import Group, PoseGraph
from graph_opt.core.synthetic import grid_world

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
