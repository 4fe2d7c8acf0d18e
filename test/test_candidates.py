"""graph_opt.core.scoring.candidates: the expected-graph model and the utilities of candidate
paths."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.criteria.analysis import laplacian_criteria
from graph_opt.core.graph.lie import quaternion_to_matrix
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.fim import Frame
from graph_opt.core.scoring.candidate_geometry import (
    VertexIndex,
    candidate_extension,
    expected_graph,
    extension_batch,
    segment_headings,
)
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel
from graph_opt.core.scoring.candidates import (
    CandidateScorer,
    Scoring,
    Utility,
    best_candidate,
    score_candidates,
)

UNIT = np.eye(3)


def row_graph(ids: list[int], spacing: float = 1.0) -> PoseGraph:
    """Vertices on the x axis in id order, chained by unit-information edges."""
    n = len(ids)
    poses = np.column_stack([spacing * np.arange(n), np.zeros(n), np.zeros(n)])
    edges = [[ids[k], ids[k + 1]] for k in range(n - 1)]
    return PoseGraph.from_arrays(Group.SE2, ids, poses, edges, [UNIT] * (n - 1))


def unit_model(**changes: object) -> ExpectedGraphModel:
    settings: dict[str, object] = {
        'odometry_information': UNIT,
        'loop_closure_information': UNIT,
        'loop_closure_radius': 0.5,
        'loop_closure_min_id_gap': 2,
    }
    settings.update(changes)
    return ExpectedGraphModel(**settings)  # type: ignore[arg-type]


def test_new_vertices_split_the_path_into_equal_steps_near_the_spacing() -> None:
    graph = row_graph([0, 1])
    ext = candidate_extension(graph, [[1, 0], [1, 2.4], [3.6, 2.4]], unit_model())
    assert ext.ids.tolist() == [2, 3, 4, 5, 6]
    assert ext.path_length == pytest.approx(5.0)
    np.testing.assert_allclose(
        ext.poses[:, :2], [[1, 1], [1, 2], [1.6, 2.4], [2.6, 2.4], [3.6, 2.4]], atol=1e-12
    )
    np.testing.assert_allclose(ext.poses[:, 2], [np.pi / 2] * 2 + [0.0] * 3)
    assert ext.edges[:5].tolist() == [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6]]


def test_a_path_shorter_than_the_spacing_gets_one_vertex_at_its_end() -> None:
    ext = candidate_extension(row_graph([0, 1]), [[1, 0], [1.3, 0]], unit_model())
    np.testing.assert_allclose(ext.poses, [[1.3, 0, 0]])


def test_extension_chains_from_the_highest_id_and_continues_the_ids() -> None:
    graph = PoseGraph.from_arrays(
        Group.SE2, [42, 3, 10], [[5, 5, 0], [0, 0, 0], [1, 0, 0]], [[3, 10], [10, 42]], [UNIT] * 2
    )
    ext = candidate_extension(graph, [[5, 5], [5, 7]], unit_model())
    assert ext.ids.tolist() == [43, 44]
    assert graph.ids[ext.edges[0, 0]] == 42


def test_loop_closures_respect_radius_id_gap_and_count() -> None:
    graph = row_graph(list(range(6)))
    back = [[5, 0], [5, 1], [0, 1], [0, 0.1]]
    one = candidate_extension(graph, back, unit_model(loop_closure_radius=1.05))
    nearest = one.edges[one.ids.size :]
    # The last new vertex (0, 0.1) closes with vertex 0 only: the nearest, and old enough.
    assert graph.ids[nearest[:, 1]].tolist()[-1] == 0
    assert len({tuple(e) for e in nearest.tolist()}) == nearest.shape[0]
    every = candidate_extension(
        graph, back, unit_model(loop_closure_radius=1.05, loop_closure_max_per_node=0)
    )
    assert every.loop_closure_count > one.loop_closure_count
    for new, old in every.edges[every.ids.size :]:
        new_id = every.ids[new - graph.node_count]
        assert new_id - graph.ids[old] >= 2
        position = every.poses[new - graph.node_count, :2]
        assert np.linalg.norm(position - graph.poses[old, :2]) <= 1.05  # type: ignore[index]
    gapped = candidate_extension(graph, back, unit_model(loop_closure_min_id_gap=100))
    assert gapped.loop_closure_count == 0
    none = candidate_extension(graph, back, unit_model(loop_closure_radius=0.0))
    assert none.loop_closure_count == 0


def test_odometry_information_can_scale_with_distance() -> None:
    graph = row_graph([0, 1])
    path = [[2, 0], [3.5, 0]]
    plain = candidate_extension(graph, path, unit_model(node_spacing=1.0))
    scaled = candidate_extension(
        graph, path, unit_model(node_spacing=1.0, odometry_scale_with_distance=True)
    )
    np.testing.assert_allclose(plain.information[:2], [UNIT, UNIT])
    # Two steps of 0.75 m; the first also covers the 1 m from the robot to the path's start.
    np.testing.assert_allclose(scaled.information[0], UNIT / 1.75)
    np.testing.assert_allclose(scaled.information[1], UNIT / 0.75)


def test_se3_graphs_take_z_from_the_path_or_the_latest_pose() -> None:
    six = np.eye(6)
    graph = PoseGraph.from_arrays(
        Group.SE3, [0, 1], [[0, 0, 2, 0, 0, 0, 1], [1, 0, 2, 0, 0, 0, 1]], [[0, 1]], [six]
    )
    model = ExpectedGraphModel(odometry_information=six, loop_closure_information=six)
    flat = candidate_extension(graph, [[1, 0], [1, 2]], model)
    np.testing.assert_allclose(flat.poses[:, :3], [[1, 1, 2], [1, 2, 2]])
    rotation = quaternion_to_matrix(flat.poses[-1, 3:])
    np.testing.assert_allclose(rotation @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    climbing = candidate_extension(graph, [[1, 0, 2], [1, 0, 4]], model)
    np.testing.assert_allclose(climbing.poses[:, :3], [[1, 0, 3], [1, 0, 4]])
    assert expected_graph(graph, [[1, 0], [1, 2]], model).group is Group.SE3


@pytest.mark.parametrize(
    ('path', 'reason'),
    [
        ([[0, 0]], 'at least two points'),
        ([], 'must be rows'),
        ([[1, 1], [1, 1]], 'zero length'),
        ([[0, 0], [np.nan, 0]], 'not finite'),
        ([[0, 0, 0, 0], [1, 1, 1, 1]], 'must be rows'),
    ],
)
def test_bad_paths_raise_graph_errors(path: list[list[float]], reason: str) -> None:
    with pytest.raises(GraphError, match=reason):
        candidate_extension(row_graph([0, 1]), path, unit_model())


def test_graphs_that_cannot_be_extended() -> None:
    empty = PoseGraph.from_arrays(Group.SE2, [], None, np.zeros((0, 2)), np.zeros((0, 3, 3)))
    with pytest.raises(GraphError, match='empty graph'):
        candidate_extension(empty, [[0, 0], [1, 0]], unit_model())
    no_poses = PoseGraph.from_arrays(Group.SE2, [0, 1], None, [[0, 1]], [UNIT])
    with pytest.raises(GraphError, match='need vertex poses'):
        candidate_extension(no_poses, [[0, 0], [1, 0]], unit_model())
    se3_model = ExpectedGraphModel(
        odometry_information=np.eye(6), loop_closure_information=np.eye(6)
    )
    with pytest.raises(GraphError, match='model is for SE3'):
        candidate_extension(row_graph([0, 1]), [[0, 0], [1, 0]], se3_model)


@pytest.mark.parametrize(
    ('changes', 'reason'),
    [
        ({'node_spacing': 0.0}, 'node_spacing'),
        ({'loop_closure_radius': -1.0}, 'loop_closure_radius'),
        ({'loop_closure_min_id_gap': 0}, 'loop_closure_min_id_gap'),
        ({'loop_closure_max_per_node': -1}, 'loop_closure_max_per_node'),
        ({'odometry_information': np.eye(2)}, '3x3 .SE2. or 6x6'),
        ({'odometry_information': -UNIT}, 'positive semi-definite'),
        ({'loop_closure_information': np.eye(6)}, 'loop_closure_information is 6x6'),
    ],
)
def test_bad_models_are_refused(changes: dict[str, object], reason: str) -> None:
    with pytest.raises(GraphError, match=reason):
        unit_model(**changes)


def test_the_model_is_frozen_and_its_matrices_read_only() -> None:
    model = unit_model()
    with pytest.raises(AttributeError):
        model.node_spacing = 2.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        model.odometry_information[0, 0] = 5.0


def test_the_model_norms_are_the_accurate_norms_kept_per_model() -> None:
    from graph_opt.core.information.laplacian import accurate_norms
    from graph_opt.core.scoring.candidate_model import model_norms

    criteria = [Criterion.D, Criterion.A, Criterion.E]
    stiff = np.diag([1.7, 2.6, 361.0])  # condition over 100: the extended-precision route
    model = unit_model(odometry_information=stiff)
    found = model_norms(model, criteria)
    both = np.stack([stiff, model.loop_closure_information])
    for c, expected in accurate_norms(criteria, both, both).items():
        assert np.array_equal(found[c], expected)
        with pytest.raises(ValueError):
            found[c][0] = 1.0
    assert model_norms(unit_model(odometry_information=stiff), criteria) is found
    other = model_norms(unit_model(odometry_information=2.0 * stiff), criteria)
    np.testing.assert_allclose(other[Criterion.D][0], 2.0 * found[Criterion.D][0], rtol=1e-15)


@pytest.mark.parametrize('utility', list(Utility))
def test_utilities_are_criteria_of_the_rebuilt_expected_graphs(utility: Utility) -> None:
    graph = row_graph(list(range(8)))
    model = unit_model(loop_closure_radius=1.1, loop_closure_information=2 * UNIT)
    paths = [np.array([[7, 0], [7, 2], [3, 2], [3, 0.2]]), np.array([[7, 0], [12, 0]])]
    criteria = [Criterion.D, Criterion.T, Criterion.E]
    got = score_candidates(graph, paths, criteria, utility, model, Frame.LOCAL, Spectrum.ANCHORED)
    base = laplacian_criteria(graph, which=criteria)
    for row, path in enumerate(paths):
        expected = laplacian_criteria(expected_graph(graph, path, model), which=criteria)
        length = candidate_extension(graph, path, model).path_length
        for col, criterion in enumerate(criteria):
            want = expected[criterion]
            if utility is not Utility.ABSOLUTE:
                want -= base[criterion]
            if utility is Utility.GAIN_PER_METRE:
                want /= length
            assert got[row, col] == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_d_of_a_cycle_is_the_spanning_tree_count_root() -> None:
    # A cycle of n vertices with unit weights has n spanning trees: D = n^(1/(n-1)) (eq. 44).
    graph = row_graph([0, 1, 2])
    model = unit_model(loop_closure_radius=0.01)
    closing = [[2, 0], [2, 1], [0, 1], [0, 0]]
    [[d]] = score_candidates(graph, [closing], [Criterion.D], Utility.ABSOLUTE, model)
    assert d == pytest.approx(7 ** (1 / 6), rel=1e-12)


def test_a_returning_candidate_beats_exploration_of_the_same_length_under_d() -> None:
    graph = row_graph(list(range(20)))
    model = unit_model(loop_closure_radius=1.5, loop_closure_min_id_gap=5)
    back = np.array([[19, 0], [19, 2], [9, 2], [9, 1.0]])
    away = np.array([[19, 0], [19 + 13.0, 0]])
    assert candidate_extension(graph, away, model).loop_closure_count == 0
    gains = score_candidates(graph, [back, away], ALL_CRITERIA, Utility.GAIN, model)
    d = ALL_CRITERIA.index(Criterion.D)
    assert gains[0, d] > gains[1, d]
    assert gains[1, d] == pytest.approx(0.0, abs=1e-12)


def test_scoring_edge_cases() -> None:
    graph = row_graph([0, 1])
    model = unit_model()
    assert score_candidates(graph, [], [Criterion.D, Criterion.T], Utility.GAIN, model).shape == (
        0,
        2,
    )
    single = PoseGraph.from_arrays(
        Group.SE2, [0], [[0, 0, 0]], np.zeros((0, 2)), np.zeros((0, 3, 3))
    )
    [[gain]] = score_candidates(single, [[[0, 0], [2, 0]]], [Criterion.D], Utility.GAIN, model)
    assert gain == pytest.approx(1.0)
    with pytest.raises(GraphError, match='at least two points'):
        score_candidates(graph, [[[0, 0], [1, 0]], [[0, 0]]], [Criterion.D], Utility.GAIN, model)


def test_best_candidate_and_headings() -> None:
    assert best_candidate(np.zeros((0, 1))) is None
    assert best_candidate(np.array([[math.nan]])) is None
    assert best_candidate(np.array([[1.0, 9.0], [2.0, 0.0]]), column=1) == 0
    np.testing.assert_allclose(segment_headings([[0, 0, 0], [0, 0, 1], [-1, 0, 1]]), [0, np.pi])


def test_the_core_imports_no_ros() -> None:
    code = 'import sys, graph_opt.core.scoring.candidates; sys.exit("rclpy" in sys.modules)'
    assert subprocess.run([sys.executable, '-c', code], check=False).returncode == 0


def test_the_id_gap_is_measured_from_the_robots_vertex() -> None:
    # Robot at id 29 (x = 29); gap 10: ids <= 19 may close loops, id 20 may not.
    graph = row_graph(list(range(30)))
    model = unit_model(loop_closure_radius=0.25, loop_closure_min_id_gap=10)
    to_19 = candidate_extension(graph, [[29, 0], [29, 1], [19, 1], [19, 0.1]], model)
    to_20 = candidate_extension(graph, [[29, 0], [29, 1], [20, 1], [20, 0.1]], model)
    assert graph.ids[to_19.edges[to_19.ids.size :, 1]].tolist() == [19]
    assert to_20.loop_closure_count == 0


def test_a_path_back_along_the_recent_trail_scores_as_exploration() -> None:
    # The robot drove along x; 6 m back along its own trail pass only vertices 23-29, all
    # closer than the id gap to the robot's vertex 29, so nothing old is near the path.
    graph = row_graph(list(range(30)))
    model = unit_model(loop_closure_radius=2.0, loop_closure_min_id_gap=10)
    back = np.array([[29.0, 0.0], [23.0, 0.0]])
    away = np.array([[29.0, 0.0], [35.0, 0.0]])
    assert candidate_extension(graph, back, model).loop_closure_count == 0
    for scoring in Scoring:
        utilities = score_candidates(
            graph, [back, away], ALL_CRITERIA, Utility.GAIN, model, scoring=scoring
        )
        np.testing.assert_array_equal(utilities[0], utilities[1])
    # Driving on, back to vertex 19 and beyond, does close loops and scores higher under D.
    further = np.array([[29.0, 0.0], [17.0, 0.0]])
    longer = np.array([[29.0, 0.0], [41.0, 0.0]])
    assert candidate_extension(graph, further, model).loop_closure_count > 0
    gains = score_candidates(graph, [further, longer], [Criterion.D], Utility.GAIN, model)
    assert gains[0, 0] > gains[1, 0]


def test_the_batched_geometry_equals_one_path_at_a_time() -> None:
    graph = row_graph(list(range(25)))
    model = unit_model(
        loop_closure_radius=1.5, loop_closure_min_id_gap=3, loop_closure_max_per_node=0
    )
    paths = [
        np.array([[24, 0], [24, 2], [10, 2], [10, 0.5]]),
        np.array([[24, 0], [24, 0], [30, 0], [30, 0], [30, 4]]),
        np.array([[23.5, 1], [12.2, 0.3]]),
    ]
    scorer = CandidateScorer(graph, [Criterion.D], model)
    for path, batched in zip(paths, scorer.extensions(paths), strict=True):
        alone = candidate_extension(graph, path, model)
        np.testing.assert_array_equal(batched.ids, alone.ids)
        np.testing.assert_allclose(batched.poses, alone.poses, atol=1e-12)
        np.testing.assert_array_equal(batched.edges, alone.edges)
        np.testing.assert_allclose(batched.information, alone.information)
    scores = scorer.evaluate(paths, Utility.GAIN)
    counts = [candidate_extension(graph, p, model).loop_closure_count for p in paths]
    assert scores.loop_closures.tolist() == counts
    assert counts[0] > 0 and counts[1] == 0


def test_paths_of_one_shape_are_placed_as_when_given_one_by_one() -> None:
    """A batch of equal-length paths is converted at once: the same extensions bit for bit as
    a ragged batch holding the same paths, whose edge information is the model's."""
    graph = row_graph(list(range(25)))
    model = unit_model(loop_closure_radius=1.5, loop_closure_min_id_gap=3)
    paths = np.random.default_rng(4).uniform([-2, -1], [26, 1], size=(6, 4, 2))
    index = VertexIndex.of(graph, model)
    stacked = extension_batch(graph, paths, model, index)
    ragged = extension_batch(graph, [*paths, [[24, 0], [26, 0], [27, 1]]], model, index)
    edges, vertices = int(stacked.edge_offsets[-1]), int(stacked.vertex_offsets[-1])
    for name in ('counts', 'path_lengths', 'loop_closures'):
        np.testing.assert_array_equal(getattr(stacked, name), getattr(ragged, name)[:6])
    np.testing.assert_array_equal(stacked.poses, ragged.poses[:vertices])
    for name in ('edges', 'candidate', 'is_loop', 'scale', 'information'):
        np.testing.assert_array_equal(getattr(stacked, name), getattr(ragged, name)[:edges])
    assert stacked.is_loop.any() and not stacked.is_loop.all()
    loop, odometry = model.loop_closure_information, model.odometry_information
    expected = np.where(stacked.is_loop[:, None, None], loop, odometry)
    np.testing.assert_array_equal(stacked.information, expected)
    with pytest.raises(GraphError, match='path 1: needs at least two points'):
        extension_batch(graph, [paths[0], paths[1][:1]], model, index)


def test_a_fixed_anchor_is_kept_by_incremental_and_rebuilt_scoring() -> None:
    """A g2o FIX vertex is the anchor of the expected graphs too, in both scorings."""
    from pathlib import Path

    from graph_opt.core.graph.io import read_g2o
    from graph_opt.core.scoring.candidate_model import extend_graph
    from graph_opt.core.scoring.candidates import Scoring

    data = Path(__file__).resolve().parents[1] / 'graph_opt' / 'data'
    base = read_g2o(data / 'MITb.g2o').induced_by_first(120)
    assert base.poses is not None
    fixed = PoseGraph.from_arrays(
        base.group, base.ids, base.poses, base.ids[base.edges], base.information, anchor_id=60
    )
    here = fixed.poses[-1, :2]
    paths = [np.array([here, here + [3.0, 1.0]]), fixed.poses[-1:-30:-1, :2]]
    model = ExpectedGraphModel()
    criteria = [Criterion.T, Criterion.D, Criterion.A, Criterion.E]
    incremental = score_candidates(fixed, paths, criteria, Utility.ABSOLUTE, model)
    rebuilt = score_candidates(
        fixed, paths, criteria, Utility.ABSOLUTE, model, scoring=Scoring.REBUILD
    )
    np.testing.assert_allclose(incremental, rebuilt, rtol=1e-8)
    extension = CandidateScorer(fixed, criteria, model).extensions(paths[:1])[0]
    assert extend_graph(fixed, extension).anchor_id == 60
    lowest = score_candidates(base, paths, criteria, Utility.ABSOLUTE, model)
    assert not np.allclose(incremental[:, 0], lowest[:, 0])  # T depends on the anchor
    np.testing.assert_allclose(incremental[:, 1], lowest[:, 1], rtol=1e-9)  # D does not


# ----------------------------------------------------------------------------- notes


def two_rows() -> PoseGraph:
    """Two chains with no edge between them: ids 0-9 along y = 0, 10-19 along y = 3."""
    poses = [[float(i), 0.0, 0.0] for i in range(10)] + [[float(i), 3.0, 0.0] for i in range(10)]
    edges = [[i, i + 1] for i in range(9)] + [[i, i + 1] for i in range(10, 19)]
    return PoseGraph.from_arrays(Group.SE2, list(range(20)), poses, edges, [UNIT] * 18)


def test_a_connected_graph_scores_without_notes() -> None:
    scores = CandidateScorer(row_graph(list(range(10))), [Criterion.D], unit_model()).evaluate(
        [np.array([[9.0, 0.0], [12.0, 0.0]])], Utility.GAIN
    )
    assert scores.notes == ()


def test_a_disconnected_graph_says_so_and_only_a_joining_candidate_gains() -> None:
    """The anchored D of a disconnected graph is 0; a candidate that closes loops onto the
    other chain connects it (D above 0), one that drives away does not (0), and the note
    says which graph and why."""
    graph = two_rows()
    model = unit_model(loop_closure_radius=1.2, loop_closure_min_id_gap=5)
    scorer = CandidateScorer(graph, [Criterion.D, Criterion.T], model)
    joining = np.array([[9.0, 3.0], [9.0, 1.0], [5.0, 0.5]])  # passes over ids 0-9
    away = np.array([[9.0, 3.0], [15.0, 6.0]])
    scores = scorer.evaluate([joining, away], Utility.ABSOLUTE)
    (note,) = scores.notes
    assert 'not connected' in note and 'leave 2 components' in note and 'positive D weight' in note
    assert scores.loop_closures[0] > 0
    assert scores.utilities[0, 0] > 0.0 and scores.utilities[1, 0] == 0.0
    assert scorer.current()[0] == 0.0 and scorer.current()[1] > 0.0  # T needs no connectivity
    rebuilt = CandidateScorer(graph, [Criterion.D, Criterion.T], model, scoring=Scoring.REBUILD)
    again = rebuilt.evaluate([joining, away], Utility.ABSOLUTE)
    np.testing.assert_allclose(again.utilities, scores.utilities, rtol=1e-10)
    assert again.notes == scores.notes


def test_an_uncertified_eigenvalue_is_noted_for_the_graph_and_each_path(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """An eigensolver that reports non-convergence (made to, here) reaches the batch's notes:
    the current graph's own, and each expected graph's as ``path i``."""
    from graph_opt.core.linalg import gauged_operator

    solver = gauged_operator.extreme_eigenpair

    def unconverged(*args: object, **kwargs: object) -> object:
        found = solver(*args, **kwargs)
        notes = args[3] if len(args) > 3 else kwargs.get('notes')
        assert isinstance(notes, list)
        notes.append('eigenvalue: ARPACK did not converge in 0 restarts (made to fail)')
        return found

    monkeypatch.setattr(gauged_operator, 'extreme_eigenpair', unconverged)
    graph = row_graph(list(range(12)))
    paths = [np.array([[11.0, 0.0], [14.0, 0.0]]), np.array([[11.0, 0.0], [11.0, 3.0]])]
    for scoring in Scoring:
        scorer = CandidateScorer(graph, [Criterion.E], unit_model(), scoring=scoring)
        notes = scorer.evaluate(paths, Utility.GAIN).notes
        made = 'eigenvalue: ARPACK did not converge in 0 restarts (made to fail)'
        # each note names the criterion and the matrix: L_gamma, the expected graphs' L_gamma
        assert f'E of L_gamma: {made}' in notes
        expected = {f'path {i}: E of expected L_gamma: {made}' for i in range(2)}
        rebuilt = {f'path {i}: E of L_gamma: {made}' for i in range(2)}
        assert expected <= set(notes) or rebuilt <= set(notes), (scoring, notes)
        assert len(notes) == len(set(notes))
