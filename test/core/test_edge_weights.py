"""Edge weights carried across the updates of a growing graph, against the from-scratch ones."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest

from graph_opt.commands.score import random_candidates
from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import FloatArray, PoseGraph
from graph_opt.core.information import edge_weights, laplacian
from graph_opt.core.information.edge_weights import graph_edge_weights
from graph_opt.core.information.fim import Frame
from graph_opt.core.information.laplacian import accurate_norms, weight_sources
from graph_opt.core.information.synthetic import random_walk_world
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel, extend_graph
from graph_opt.core.scoring.candidates import CandidateScorer, Scoring, Utility

DATA = Path(__file__).resolve().parents[2] / 'graph_opt' / 'data'


@pytest.fixture(autouse=True)
def _fresh() -> Iterator[None]:
    edge_weights.forget()
    yield
    edge_weights.forget()


@pytest.fixture
def computed(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Number of blocks whose norms are computed, per call of the norms."""
    counts: list[int] = []

    def counting(
        criteria: Sequence[Criterion],
        source: FloatArray,
        in_frame: FloatArray,
        adjoints: FloatArray | Callable[[], FloatArray] | None = None,
    ) -> dict[Criterion, FloatArray]:
        counts.append(len(source))
        return accurate_norms(criteria, source, in_frame, adjoints)

    monkeypatch.setattr(laplacian, 'accurate_norms', counting)
    return counts


def _first_edges(graph: PoseGraph, m: int) -> PoseGraph:
    return dataclasses.replace(graph, edges=graph.edges[:m], information=graph.information[:m])


def _scratch(graph: PoseGraph, frame: Frame = Frame.LOCAL) -> dict[Criterion, FloatArray]:
    sources = weight_sources(graph, frame)
    adjoints = None if sources.from_poses is None else sources.adjoints()
    return accurate_norms(ALL_CRITERIA, sources.source, sources.in_frame, adjoints)


@pytest.mark.parametrize('frame', [Frame.LOCAL, Frame.ADJOINT])
def test_appended_edges_are_the_only_ones_computed(computed: list[int], frame: Frame) -> None:
    graph = random_walk_world(600, seed=2)
    first = graph_edge_weights(_first_edges(graph, 500), frame, ALL_CRITERIA)
    grown = graph_edge_weights(graph, frame, ALL_CRITERIA)
    assert computed == [500, graph.edge_count - 500]
    for c, expected in _scratch(graph, frame).items():
        np.testing.assert_array_equal(grown[c], expected)  # bit for bit
        np.testing.assert_array_equal(first[c], expected[:500])


@pytest.mark.parametrize('frame', [Frame.LOCAL, Frame.ADJOINT])
def test_appended_edges_repeating_the_last_block_take_its_weight(
    computed: list[int], frame: Frame
) -> None:
    """One information matrix on every edge: the appended edges' weights are the last shared
    edge's (nothing computed in the local frame, where the weights do not depend on poses), the
    same bits as from scratch; an appended edge with another block is computed."""
    walk = random_walk_world(600, seed=2)
    one = np.broadcast_to(walk.information[0], walk.information.shape).copy()
    graph = dataclasses.replace(walk, information=one)
    graph_edge_weights(_first_edges(graph, 500), frame, ALL_CRITERIA)
    grown = graph_edge_weights(graph, frame, ALL_CRITERIA)
    assert computed[1:] == ([] if frame is Frame.LOCAL else [graph.edge_count - 500])
    for c, expected in _scratch(graph, frame).items():
        assert grown[c].tobytes() == expected.tobytes()
    other = one.copy()
    other[-1] *= 2.0
    changed = dataclasses.replace(graph, information=other)
    again = graph_edge_weights(changed, frame, [Criterion.D])
    assert computed[-1] == 1
    np.testing.assert_array_equal(again[Criterion.D], _scratch(changed, frame)[Criterion.D])


def test_a_changed_edge_is_recomputed_from_there_on(computed: list[int]) -> None:
    graph = random_walk_world(300, seed=5)
    graph_edge_weights(graph, Frame.LOCAL, [Criterion.D])
    information = graph.information.copy()
    information[120] *= 3.0
    changed = dataclasses.replace(graph, information=information)
    again = graph_edge_weights(changed, Frame.LOCAL, [Criterion.D, Criterion.A])
    # A was never kept, so all of it; D from edge 120 on.
    assert computed[1:] == [changed.edge_count, changed.edge_count - 120]
    for c in (Criterion.D, Criterion.A):
        np.testing.assert_array_equal(again[c], _scratch(changed)[c])
    # Another frame's weights share nothing.
    graph_edge_weights(changed, Frame.ROTATED, [Criterion.D])
    assert computed[-1] == changed.edge_count


def test_returned_weights_do_not_alias_the_kept_ones() -> None:
    graph = random_walk_world(100, seed=1)
    graph_edge_weights(graph, Frame.LOCAL, [Criterion.T])[Criterion.T][:] = -1.0
    np.testing.assert_array_equal(
        graph_edge_weights(graph, Frame.LOCAL, [Criterion.T])[Criterion.T],
        _scratch(graph)[Criterion.T],
    )


@pytest.mark.parametrize('frame', list(Frame))
@pytest.mark.parametrize('stiff', [False, True])
def test_incremental_utilities_equal_the_accurate_rebuild(frame: Frame, stiff: bool) -> None:
    """Every weight of the expected graph, the current edges' and the new ones', is the
    accurate routine's: the incremental utilities equal those of each expected graph rebuilt
    from scratch, 1000 m from the origin, with expected odometry of condition 1e10 (whose
    eigenvalues in the rotated frame ``eigvalsh`` finds 6e-7 off, and in the adjoint frame
    not at all)."""
    graph = read_g2o(DATA / 'MITb.g2o').induced_by_first(300)
    poses = graph.poses.copy()
    poses[:, :2] += 1000.0
    graph = dataclasses.replace(graph, poses=poses)
    model = (
        ExpectedGraphModel(odometry_information=np.diag([1e6, 1e-4, 1.0]))
        if stiff
        else ExpectedGraphModel()
    )
    paths = random_candidates(graph, 12, 3)
    criteria = list(ALL_CRITERIA)
    found = CandidateScorer(graph, criteria, model, frame).evaluate(paths, Utility.ABSOLUTE)
    rebuilt = CandidateScorer(graph, criteria, model, frame, scoring=Scoring.REBUILD).evaluate(
        paths, Utility.ABSOLUTE
    )
    assert found.notes == ()
    assert np.all(rebuilt.utilities > 0.0)
    np.testing.assert_allclose(found.utilities, rebuilt.utilities, rtol=1e-9, atol=0.0)


def test_a_growing_graph_scores_as_from_scratch(computed: list[int]) -> None:
    """The node's path: a scorer per update of a graph grown by a candidate's vertices and
    edges scores a batch as a scorer built with no kept weights, and computes only the new
    edges' weights."""
    graph = read_g2o(DATA / 'MITb.g2o').induced_by_first(400)
    model = ExpectedGraphModel()
    criteria = [Criterion.D, Criterion.A]
    scorer = CandidateScorer(graph, criteria, model)
    scorer.current()
    grown = extend_graph(graph, scorer.extensions(random_candidates(graph, 1, 4))[0])
    assert grown.edge_count > graph.edge_count
    paths = random_candidates(grown, 20, 7)
    before = len(computed)
    kept = CandidateScorer(grown, criteria, model).evaluate(paths, Utility.GAIN).utilities
    assert computed[before : before + 1] == [grown.edge_count - graph.edge_count]
    edge_weights.forget()
    scratch = CandidateScorer(grown, criteria, model).evaluate(paths, Utility.GAIN).utilities
    np.testing.assert_array_equal(kept, scratch)


@pytest.mark.parametrize('b', [3, 6])
def test_one_block_on_every_edge_is_weighed_as_a_stack_of_them(b: int) -> None:
    """A stack holding one block (a dataset's one information matrix) is weighed once: the
    same bits as the stack weighed block by block, well or badly conditioned; a stack that
    differs after its first blocks is weighed whole."""
    rng = np.random.default_rng(b)
    for condition in (10.0, 1e6):
        q = np.linalg.qr(rng.standard_normal((b, b)))[0]
        block = q @ np.diag(np.geomspace(1.0, condition, b)) @ q.T
        stack = np.repeat(block[None], 300, axis=0)
        found = accurate_norms(ALL_CRITERIA, stack, stack)
        alone = laplacian._accurate_norms(ALL_CRITERIA, stack, stack, None)[0]
        for c in ALL_CRITERIA:
            assert found[c].tobytes() == alone[c].tobytes(), (condition, c)
        late = stack.copy()
        late[200] *= 2.0
        found = accurate_norms([Criterion.D], late, late)[Criterion.D]
        whole = laplacian._accurate_norms([Criterion.D], late, late, None)[0][Criterion.D]
        assert np.array_equal(found, whole)
        np.testing.assert_allclose(found[200], 2.0 * found[0], rtol=1e-14)
        assert found[199] == found[0]


def test_a_graph_with_one_information_matrix_is_weighed_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    walk = random_walk_world(300, seed=6)
    one = np.broadcast_to(walk.information[0], walk.information.shape).copy()
    graph = dataclasses.replace(walk, information=one)
    sizes: list[int] = []
    weigh = laplacian._accurate_norms

    def counting(*args: object) -> object:
        sizes.append(len(args[1]))  # type: ignore[arg-type]
        return weigh(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(laplacian, '_accurate_norms', counting)
    found = graph_edge_weights(graph, Frame.LOCAL, ALL_CRITERIA)
    assert sizes == [2]
    for c, expected in weigh(ALL_CRITERIA, one, one, None)[0].items():  # the whole stack
        assert found[c].tobytes() == expected.tobytes()
