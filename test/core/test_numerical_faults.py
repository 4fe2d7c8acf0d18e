"""Numerical faults with defined results: each case below states what graph_opt returns.

* Near-singular FIMs (an edge of condition 2.4e11, as INTEL's): criteria finite, the sparse
  path equal to the dense reference (:data:`Method.DENSE`) to 1e-6.
* Zero-weight edges: PSD singular information makes ``gamma_j = 0`` for D, A and E; the
  Laplacian then treats the edge as absent, and D = A = E = 0 when that disconnects it.
* Scale: every criterion of ``c Y`` (and of ``L_gamma(c Phi)``) is ``c`` times that of ``Y``,
  for ``c = 1e12`` and ``1e-12``, to 1e-9.
* Duplicate edges are merged by adding their information: criteria equal those of one edge
  with the summed FIM.
* Self-loops are refused: GraphError (ParseError from g2o) naming the edge.
* Disconnected graphs: D = A = E = 0, log-determinant -inf, T and E~ finite; the growth
  experiment and candidate scoring run.
* A graph that shrinks (SLAM restart): scoring the smaller graph after a bigger one gives what
  it gives fresh.
* Ids not starting at 0 and with gaps: the anchor is the lowest id, criteria equal those of
  the graph relabelled ``0..n-1``.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from graphs import (
    PHI_BAR,
    assert_close,
    assert_criteria_close,
    make_graph,
    random_poses,
    random_spd,
)

from graph_opt.core.base.errors import GraphError, ParseError
from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.criteria.analysis import analyse_graph, fim_criteria, laplacian_criteria
from graph_opt.core.graph.io import parse_g2o
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.growth.experiment import run_experiment
from graph_opt.core.information.fim import Frame, fim_matrix
from graph_opt.core.information.laplacian import laplacian_of_edges
from graph_opt.core.linalg.gauged import Method
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel
from graph_opt.core.scoring.candidates import CandidateScorer, Scoring, Utility, score_candidates

ZERO_WHEN_DEGENERATE = (Criterion.D, Criterion.A, Criterion.E)
FINITE_ALWAYS = (Criterion.T, Criterion.ETILDE)
SPECTRA = tuple(Spectrum)


def loop_graph(
    n: int, information: list[np.ndarray], ids: list[int] | None = None, seed: int = 0
) -> PoseGraph:
    """A cycle of ``n`` SE(2) vertices plus chords ``0-2, 1-3``; edge ``j`` gets info ``j``."""
    edges = [(k, (k + 1) % n) for k in range(n)] + [(0, 2), (1, 3)]
    poses = random_poses(np.random.default_rng(seed), Group.SE2, n, 3.0)
    return make_graph(Group.SE2, ids or list(range(n)), edges, information[: len(edges)], poses)


def conditioned(rng: np.random.Generator, eigenvalues: list[float]) -> np.ndarray:
    q, _ = np.linalg.qr(rng.standard_normal((len(eigenvalues), len(eigenvalues))))
    m = (q * np.array(eigenvalues)) @ q.T
    return 0.5 * (m + m.T)


def scaled(graph: PoseGraph, c: float) -> PoseGraph:
    return PoseGraph(graph.group, graph.ids, graph.poses, graph.edges, c * graph.information)


# --- near-singular FIMs ------------------------------------------------------------------


def exact_anchored_a(graph: PoseGraph) -> float:
    """A-opt of ``Y_r`` in rational arithmetic, the stored float blocks taken as exact."""
    b, n = graph.dof, graph.node_count
    size = b * (n - 1)
    y = [[Fraction(0)] * size for _ in range(size)]
    for (i, k), phi in zip(graph.edges, graph.information, strict=True):
        block = [[Fraction(float(v)) for v in row] for row in phi]
        for p, q, sign in ((i, i, 1), (k, k, 1), (i, k, -1), (k, i, -1)):
            if p == 0 or q == 0:
                continue
            for r in range(b):
                for c in range(b):
                    y[(p - 1) * b + r][(q - 1) * b + c] += sign * block[r][c]
    m = [row + [Fraction(int(r == c)) for c in range(size)] for r, row in enumerate(y)]
    for col in range(size):
        pivot = m[col][col]
        m[col] = [v / pivot for v in m[col]]
        for r in range(size):
            if r != col and m[r][col]:
                f = m[r][col]
                m[r] = [a - f * c for a, c in zip(m[r], m[col], strict=True)]
    return float(size / sum(m[r][size + r] for r in range(size)))


def intel_like(seed: int) -> PoseGraph:
    """8 vertices, 10 edges; edge 7 of condition 2.4e11 (INTEL's worst), edge 3 of 2.4e11."""
    rng = np.random.default_rng(seed)
    info = [random_spd(rng, 3) for _ in range(10)]
    info[3] = conditioned(rng, [0.02, 40.0, 4.8e9])
    info[7] = conditioned(rng, [1.0, 3e3, 2.4e11])
    return loop_graph(8, info, seed=seed)


@pytest.mark.parametrize('seed', [0, 1, 2])
@pytest.mark.parametrize('spectrum', SPECTRA)
def test_near_singular_edge_fim_sparse_equals_dense(seed: int, spectrum: Spectrum) -> None:
    """An INTEL-like edge FIM (condition 2.4e11) in an 8-vertex graph: finite, sparse = dense."""
    graph = intel_like(seed)
    assert np.linalg.cond(graph.information[7]) > 1e11
    sparse = fim_criteria(graph, Frame.LOCAL, spectrum, Method.SPARSE)
    assert all(math.isfinite(v) and v > 0.0 for v in sparse.values()), sparse
    lap = laplacian_criteria(graph, Frame.LOCAL, spectrum)
    assert all(math.isfinite(v) and v > 0.0 for v in lap.values()), lap
    dense = fim_criteria(graph, Frame.LOCAL, spectrum, Method.DENSE)
    assert_criteria_close(sparse, dense, 1e-6, f'seed {seed} {spectrum.value}')


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_near_singular_edge_fim_sparse_equals_exact_rational_value(seed: int) -> None:
    """The sparse path's A-opt (refined solves) is within 1e-6 of exact at condition 2.4e11.

    1e-6 is the certification level
    (:data:`~graph_opt.core.linalg.gauged_operator.CERTIFIED_RESIDUAL`). The
    float64 square-root form of an edge of condition 2.4e11 is itself rounded by about
    ``eps cond = 5e-5`` in its weak direction, so the last digits vary with the processor's
    kernels: measured on seeds 0-5, 1e-9 to 4.7e-7 (seed 0: 1.4e-8 on one machine, below 1e-8
    on another), always closer than the dense references (5e-9 to 1.3e-6).
    """
    graph = intel_like(seed)
    exact = exact_anchored_a(graph)
    assert_close(fim_criteria(graph, which=[Criterion.A])[Criterion.A], exact, 1e-6, 'A')


def test_every_edge_near_singular_in_a_larger_graph() -> None:
    """40 vertices (Lanczos, not the small dense path), every edge of condition 1e11.

    Sparse and dense agree to 1e-5, the bound ``eps * cond(Phi_j) = 2e-5`` of an ``eigh``
    root of the blocks (``Method.DENSE`` roots them by Cholesky, which does better).
    """
    rng = np.random.default_rng(5)
    n = 40
    info = [conditioned(rng, [1e-2, 1.0, 1e9]) for _ in range(n + 2)]
    graph = loop_graph(n, info, seed=5)
    sparse = fim_criteria(graph, method=Method.SPARSE)
    dense = fim_criteria(graph, method=Method.DENSE)
    assert all(math.isfinite(v) and v > 0.0 for v in sparse.values())
    assert_criteria_close(sparse, dense, 1e-5, 'cond 1e11 everywhere')


# --- zero-weight edges -------------------------------------------------------------------

NO_ROTATION = np.diag([10.0, 10.0, 0.0])  # PSD, singular: lambda_min = 0


def test_zero_weight_edge_is_absent_from_the_laplacian() -> None:
    """A triangle whose chord has singular information: L_gamma for D, A, E is the path's."""
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    triangle = make_graph(
        Group.SE2, [0, 1, 2], [(0, 1), (1, 2), (0, 2)], [PHI_BAR, PHI_BAR, NO_ROTATION], poses
    )
    path = make_graph(Group.SE2, [0, 1, 2], [(0, 1), (1, 2)], [PHI_BAR, PHI_BAR], poses)
    for spectrum in SPECTRA:
        with_zero = laplacian_criteria(triangle, spectrum=spectrum, which=ZERO_WHEN_DEGENERATE)
        without = laplacian_criteria(path, spectrum=spectrum, which=ZERO_WHEN_DEGENERATE)
        assert_criteria_close(with_zero, without, 1e-12, f'zero-weight chord {spectrum.value}')
        assert all(v > 0.0 for v in with_zero.values())
    # T and E~ weigh the edge by its trace and largest eigenvalue, both positive
    t_tri = laplacian_criteria(triangle, which=[Criterion.T])[Criterion.T]
    t_path = laplacian_criteria(path, which=[Criterion.T])[Criterion.T]
    assert t_tri > t_path


def test_zero_weight_bridge_disconnects_d_a_e() -> None:
    """Vertex 3 hangs by a singular-information edge only: D = A = E = 0, T and E~ finite."""
    graph = make_graph(
        Group.SE2,
        [0, 1, 2, 3],
        [(0, 1), (1, 2), (0, 2), (2, 3)],
        [PHI_BAR, PHI_BAR, PHI_BAR, NO_ROTATION],
    )
    for spectrum in SPECTRA:
        lap = laplacian_criteria(graph, spectrum=spectrum)
        assert [lap[c] for c in ZERO_WHEN_DEGENERATE] == [0.0, 0.0, 0.0]
        assert all(math.isfinite(lap[c]) and lap[c] > 0.0 for c in FINITE_ALWAYS)
        weights = np.array([1.0, 1.0, 1.0, 0.0])
        assert laplacian_of_edges(4, graph.edges, weights).log_det(spectrum) == -math.inf
        fim = fim_criteria(graph, spectrum=spectrum)
        assert [fim[c] for c in ZERO_WHEN_DEGENERATE] == [0.0, 0.0, 0.0]
        assert all(math.isfinite(fim[c]) and fim[c] > 0.0 for c in FINITE_ALWAYS)
    assert fim_matrix(graph).log_det() == -math.inf


def test_all_zero_information_is_valid_and_disconnects() -> None:
    """A zero information matrix is PSD: accepted, and the edge counts as absent."""
    graph = make_graph(Group.SE2, [0, 1, 2], [(0, 1), (1, 2)], [PHI_BAR, np.zeros((3, 3))])
    lap = laplacian_criteria(graph)
    fim = fim_criteria(graph)
    for values in (lap, fim):
        assert [values[c] for c in ZERO_WHEN_DEGENERATE] == [0.0, 0.0, 0.0]
        assert all(math.isfinite(values[c]) for c in FINITE_ALWAYS)


# --- huge and tiny scales ----------------------------------------------------------------


@pytest.mark.parametrize('n', [6, 40])
@pytest.mark.parametrize('c', [1e12, 1e-12])
@pytest.mark.parametrize('spectrum', SPECTRA)
def test_criteria_scale_exactly_with_the_information(n: int, c: float, spectrum: Spectrum) -> None:
    rng = np.random.default_rng(n)
    graph = loop_graph(n, [random_spd(rng, 3, 1e3) for _ in range(n + 2)], seed=n)
    big = scaled(graph, c)
    PoseGraph.from_arrays(  # the scaled information passes validation
        big.group, big.ids, big.poses, big.ids[big.edges], big.information
    )
    for name, criteria in (('fim', fim_criteria), ('laplacian', laplacian_criteria)):
        base = criteria(graph, spectrum=spectrum)
        got = criteria(big, spectrum=spectrum)
        want = {k: c * v for k, v in base.items()}
        assert_criteria_close(got, want, 1e-9, f'{name} n={n} c={c:g} {spectrum.value}')


# --- duplicate edges ---------------------------------------------------------------------


def test_duplicate_edges_merge_into_one_with_the_summed_information() -> None:
    rng = np.random.default_rng(3)
    a, b, c = (random_spd(rng, 3) for _ in range(3))
    poses = random_poses(rng, Group.SE2, 3, 2.0)
    twice = make_graph(Group.SE2, [0, 1, 2], [(0, 1), (1, 2), (0, 1), (1, 0)], [a, c, b, a], poses)
    once = make_graph(Group.SE2, [0, 1, 2], [(0, 1), (1, 2)], [a + b + a, c], poses)
    assert twice.edge_count == 2
    np.testing.assert_allclose(twice.information, once.information, rtol=1e-15)
    for spectrum in SPECTRA:
        for criteria in (fim_criteria, laplacian_criteria):
            assert_criteria_close(
                criteria(twice, spectrum=spectrum),
                criteria(once, spectrum=spectrum),
                1e-12,
                f'{criteria.__name__} {spectrum.value}',
            )
    text = (
        'VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n'
        'EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 0 -1 0 0 2 0 0 2 0 2\n'
    )
    np.testing.assert_array_equal(parse_g2o(text).information, [3 * np.eye(3)])


# --- self-loops --------------------------------------------------------------------------


def test_self_loops_are_refused_naming_the_edge() -> None:
    with pytest.raises(GraphError, match=r'edge 1 joins vertex 7 to itself'):
        PoseGraph.from_arrays(Group.SE2, [5, 7], None, [[5, 7], [7, 7]], [PHI_BAR, PHI_BAR])
    text = 'VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 1 1 1 0 0 1 0 0 1 0 1\n'
    with pytest.raises(ParseError, match=r'^g\.g2o:3: edge joins vertex 1 to itself$'):
        parse_g2o(text, 'g.g2o')


# --- disconnected graphs -----------------------------------------------------------------


def two_components() -> PoseGraph:
    poses = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [10, 0, 0], [11, 0, 0.0]])
    return make_graph(
        Group.SE2, [0, 1, 2, 3, 4], [(0, 1), (1, 2), (0, 2), (3, 4)], [PHI_BAR] * 4, poses
    )


@pytest.mark.parametrize('spectrum', SPECTRA)
def test_disconnected_graph_criteria_are_defined(spectrum: Spectrum) -> None:
    graph = two_components()
    for method in (Method.SPARSE, Method.DENSE):
        fim = fim_criteria(graph, spectrum=spectrum, method=method)
        assert [fim[c] for c in ZERO_WHEN_DEGENERATE] == [0.0, 0.0, 0.0], method
        assert all(math.isfinite(fim[c]) and fim[c] > 0.0 for c in FINITE_ALWAYS), method
    lap = laplacian_criteria(graph, spectrum=spectrum)
    assert [lap[c] for c in ZERO_WHEN_DEGENERATE] == [0.0, 0.0, 0.0]
    assert all(math.isfinite(lap[c]) and lap[c] > 0.0 for c in FINITE_ALWAYS)
    assert fim_matrix(graph).log_det(spectrum) == -math.inf


def test_growth_experiment_and_scoring_of_a_disconnected_graph_run() -> None:
    graph = two_components()
    result = run_experiment(graph)
    assert result.steps and result.steps[-1].nodes == graph.node_count
    last = result.steps[-1]
    assert last.fim is not None
    assert [last.fim[c] for c in ZERO_WHEN_DEGENERATE] == [0.0, 0.0, 0.0]
    model = ExpectedGraphModel(loop_closure_radius=1.5, loop_closure_min_id_gap=1)
    # paths start at the newest vertex (id 4, at x = 11): the first two stay in its
    # component, the third drives back to the first component and closes a loop there
    paths = [[[11.0, 0.0], [14.0, 0.0]], [[11.0, 0.0], [12.0, 3.0]], [[11.0, 0.0], [1.0, 0.0]]]
    for scoring in Scoring:
        values = score_candidates(
            graph, paths, ALL_CRITERIA, Utility.ABSOLUTE, model, scoring=scoring
        )
        assert values.shape == (3, len(ALL_CRITERIA))
        assert not np.isnan(values).any()
        d = ALL_CRITERIA.index(Criterion.D)
        assert values[0, d] == 0.0 and values[1, d] == 0.0  # still disconnected
        assert values[2, d] > 0.0  # the third path joins the components


# --- a graph that shrinks ----------------------------------------------------------------


def chain(n: int, seed: int) -> PoseGraph:
    rng = np.random.default_rng(seed)
    poses = np.column_stack([np.arange(n, dtype=float), rng.uniform(-0.2, 0.2, n), np.zeros(n)])
    edges = [(k, k + 1) for k in range(n - 1)] + [(0, n - 1)]
    return make_graph(Group.SE2, range(n), edges, [PHI_BAR] * n, poses)


@pytest.mark.parametrize('scoring', list(Scoring))
def test_scoring_after_a_slam_restart_equals_fresh(scoring: Scoring) -> None:
    small, big = chain(6, 1), chain(120, 2)
    model = ExpectedGraphModel(loop_closure_min_id_gap=3)
    paths = [[[5.0, 0.0], [5.0, 3.0], [0.0, 3.0], [0.0, 0.0]], [[5.0, 0.0], [9.0, 0.0]]]
    fresh = score_candidates(small, paths, ALL_CRITERIA, Utility.GAIN, model, scoring=scoring)
    big_paths = [[[119.0, 0.0], [119.0, 3.0], [60.0, 3.0]], [[119.0, 0.0], [125.0, 0.0]]]
    before = CandidateScorer(big, ALL_CRITERIA, model, scoring=scoring)
    before.score(big_paths, Utility.GAIN)
    after = CandidateScorer(small, ALL_CRITERIA, model, scoring=scoring)
    np.testing.assert_array_equal(after.score(paths, Utility.GAIN), fresh)
    np.testing.assert_array_equal(
        score_candidates(small, paths, ALL_CRITERIA, Utility.GAIN, model, scoring=scoring), fresh
    )


# --- ids not starting at 0, with gaps ----------------------------------------------------


@pytest.mark.parametrize(
    'ids', [[100, 103, 250, 251, 1000, 1001, 5000, 5002], [-7, -3, 0, 2, 9, 10, 11, 40]]
)
def test_ids_with_gaps_anchor_the_lowest_and_equal_the_relabelled_graph(ids: list[int]) -> None:
    rng = np.random.default_rng(11)
    n = len(ids)
    info = [random_spd(rng, 3, 1e3) for _ in range(n + 2)]
    relabelled = loop_graph(n, info, seed=11)
    gapped = loop_graph(n, info, ids=ids, seed=11)
    shuffled_order = rng.permutation(n)
    assert gapped.poses is not None
    shuffled = PoseGraph.from_arrays(  # ids given out of order: vertices are still sorted
        Group.SE2,
        gapped.ids[shuffled_order],
        gapped.poses[shuffled_order],
        gapped.ids[gapped.edges],
        gapped.information,
    )
    assert gapped.anchor_id == shuffled.anchor_id == min(ids)
    for spectrum in SPECTRA:
        for frame in Frame:
            want = fim_criteria(relabelled, frame, spectrum)
            for graph in (gapped, shuffled):
                assert_criteria_close(
                    fim_criteria(graph, frame, spectrum), want, 1e-12, f'{frame} {spectrum}'
                )
            assert_criteria_close(
                laplacian_criteria(gapped, frame, spectrum),
                laplacian_criteria(relabelled, frame, spectrum),
                1e-12,
                f'L {frame} {spectrum}',
            )
    # the anchored spectrum depends on the anchor: another anchor gives other values
    moved = (np.arange(n) + 1) % n  # vertex k gets id k + 1; the last one becomes the anchor
    other = PoseGraph.from_arrays(
        Group.SE2, moved, relabelled.poses, moved[relabelled.edges], relabelled.information
    )
    assert other.anchor_id == 0
    assert fim_criteria(other)[Criterion.A] != pytest.approx(fim_criteria(relabelled)[Criterion.A])


# --- edge blocks beyond double precision -------------------------------------------------


def exact_anchored_log_det(graph: PoseGraph) -> float:
    """``log det Y_r`` in rational arithmetic, the stored float blocks taken as exact."""
    b, n = graph.dof, graph.node_count
    size = b * (n - 1)
    y = [[Fraction(0)] * size for _ in range(size)]
    for (i, k), phi in zip(graph.edges, graph.information, strict=True):
        for p, q, sign in ((i, i, 1), (k, k, 1), (i, k, -1), (k, i, -1)):
            if p and q:
                for r in range(b):
                    for c in range(b):
                        y[(p - 1) * b + r][(q - 1) * b + c] += sign * Fraction(float(phi[r, c]))
    total = 0.0
    for col in range(size):
        pivot = y[col][col]
        total += math.log(pivot)
        for r in range(col + 1, size):
            if y[r][col]:
                f = y[r][col] / pivot
                y[r] = [a - f * c for a, c in zip(y[r], y[col], strict=True)]
    return total


def bridged_by_a_near_singular_block() -> PoseGraph:
    """Two 4-vertex loops joined by one edge (3-4) whose information has condition 3e15 along
    axes that are not the coordinate axes."""
    rng = np.random.default_rng(1)
    edges = [(i, i + 1) for i in range(7)] + [(0, 2), (1, 3), (4, 6), (5, 7)]
    info = [random_spd(rng, 3) for _ in edges]
    info[3] = conditioned(rng, [1e-6, 1.0, 4.5e9])
    poses = random_poses(rng, Group.SE2, 8, 3.0)
    return PoseGraph.from_arrays(Group.SE2, list(range(8)), poses, edges, info)


def named(notes: list[str], criterion: Criterion, matrix: str) -> bool:
    """Whether a note names ``criterion`` of ``matrix`` (``'D, A and E of Y: ...'``)."""
    for note in notes:
        head = note.split(':')[0]
        names, _, of = head.rpartition(' of ')
        if of == matrix and criterion.value in names.replace(' and ', ', ').split(', '):
            return True
    return False


@pytest.mark.parametrize('method', list(Method))
def test_near_singular_edge_block_of_y_is_right_or_marked(method: Method) -> None:
    """An edge block of condition 3e15 is beyond what double precision resolves: Y's dense
    square root (and eigvalsh) put D 9e-4 and A 2% off the exact values. Every method gives
    D and A of Y right to 1e-6 or names them in a note, and the dense ones name the block."""
    graph = bridged_by_a_near_singular_block()
    report = analyse_graph(graph, method=method)
    size = graph.dof * (graph.node_count - 1)
    exact = {
        Criterion.D: math.exp(exact_anchored_log_det(graph) / size),
        Criterion.A: exact_anchored_a(graph),
    }
    for c, value in exact.items():
        right = abs(report.fim[c] - value) <= 1e-6 * value
        assert right or named(report.accuracy_notes, c, 'Y'), (method, c, report.fim[c], value)
    assert not report.as_json()['accuracy']['certified']  # type: ignore[index]
    if method is not Method.SPARSE:
        assert any(
            note.startswith('D, A and E of Y: 1 edge blocks beyond what double precision')
            and '(edges 3;' in note
            for note in report.accuracy_notes
        ), report.accuracy_notes


def test_resolved_edge_blocks_leave_y_dense_certified() -> None:
    """The same graph with the bridge's condition at 1e6: no note, dense = sparse."""
    graph = bridged_by_a_near_singular_block()
    information = graph.information.copy()
    information[3] = conditioned(np.random.default_rng(2), [1.0, 30.0, 1e6])
    graph = PoseGraph.from_arrays(
        graph.group, graph.ids, graph.poses, graph.edges, list(information)
    )
    dense = analyse_graph(graph, method=Method.DENSE)
    sparse = analyse_graph(graph, method=Method.SPARSE)
    assert dense.accuracy_notes == [] and sparse.accuracy_notes == []
    assert_criteria_close(dense.fim, sparse.fim, 1e-9, 'resolved blocks')
