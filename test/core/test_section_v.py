"""The paper's Section V from the library: constant uncertainty, trends, the inf-norm bound,
and bounded, self-certifying criteria on an ill-conditioned adjoint-frame FIM."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from graphs import PHI_BAR, assert_at_most, random_spd

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum, kiefer_mean
from graph_opt.core.criteria.analysis import analyse_graph
from graph_opt.core.graph.lie import homogeneous_inverse, se2_adjoint, se2_to_matrix
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.growth.experiment import ExperimentResult, ExperimentStep, run_experiment
from graph_opt.core.growth.growth import Weighting, first_loop_vertex, until_first_loop
from graph_opt.core.information.fim import (
    Frame,
    Information,
    constant_information,
    fim_matrix,
    with_information,
)
from graph_opt.core.information.synthetic import stiff_lever_graph
from graph_opt.core.linalg.gauged import Method


def chain_graph(
    group: Group, n: int, loops: list[tuple[int, int]], seed: int = 0, offset: float = 0.0
) -> PoseGraph:
    """Odometry chain ``i -> i+1`` and ``i -> i+2`` along x, plus ``loops``; random SPD FIMs."""
    rng = np.random.default_rng(seed)
    pairs = [(i, i + 1) for i in range(n - 1)] + [(i, i + 2) for i in range(n - 2)] + loops
    width = group.pose_width
    poses = np.zeros((n, width))
    poses[:, 0] = offset + np.arange(n, dtype=float)
    if group is Group.SE3:
        poses[:, 6] = 1.0
    info = np.array([random_spd(rng, group.dof, 1e3) for _ in pairs])
    return PoseGraph.from_arrays(group, np.arange(n), poses, pairs, info)


@pytest.mark.parametrize('group', list(Group))
@pytest.mark.parametrize('spectrum', list(Spectrum))
def test_constant_uncertainty_criteria_of_y_and_l_gamma_agree_to_rounding(
    group: Group, spectrum: Spectrum
) -> None:
    graph = with_information(chain_graph(group, 40, [(3, 35), (10, 30)]), Information.CONSTANT)
    assert np.array_equal(graph.information[5], constant_information(group))
    result = run_experiment(graph, spectrum=spectrum)
    for c, error in result.max_relative_error().items():
        assert error <= 1e-10, (c, error)
    assert all(v == 1.0 for v in result.trend_agreement().values())


def test_constant_information_is_the_papers_eq_47() -> None:
    assert np.array_equal(constant_information(Group.SE2), PHI_BAR)
    se3 = constant_information(Group.SE3)
    assert np.linalg.eigvalsh(se3).min() > 0.0 and np.array_equal(se3, se3.T)


def test_until_first_loop_keeps_the_odometry_chain_before_the_first_distant_edge() -> None:
    graph = chain_graph(Group.SE2, 50, [(4, 31), (2, 45)])
    assert first_loop_vertex(graph) == 31
    reduced = until_first_loop(graph)
    assert reduced.node_count == 31
    np.testing.assert_array_equal(reduced.edges, [(i, i + 1) for i in range(30)])
    odometry = np.abs(graph.edges[:, 0] - graph.edges[:, 1]) == 1
    np.testing.assert_array_equal(reduced.information, graph.information[odometry][:30])
    whole = until_first_loop(chain_graph(Group.SE2, 20, []))
    assert (whole.node_count, whole.edge_count) == (20, 19)


def test_until_first_loop_refuses_a_path_that_is_not_a_chain() -> None:
    rng = np.random.default_rng(3)
    pairs = [(0, 1), (1, 3), (2, 3)]
    info = np.array([random_spd(rng, 3, 1e3) for _ in pairs])
    graph = PoseGraph.from_arrays(Group.SE2, np.arange(4), np.zeros((4, 3)), pairs, info)
    with pytest.raises(GraphError, match='vertex 2 has no odometry edge to vertex 1'):
        until_first_loop(graph)


def test_trend_agreement_counts_matching_signs() -> None:
    def step(y: float, lap: float) -> ExperimentStep:
        return ExperimentStep(
            2, 1, dict.fromkeys(ALL_CRITERIA, y), dict.fromkeys(ALL_CRITERIA, lap)
        )

    # Y: up, up, down, flat; L: up, down, down, flat -> 3 of 4 agree.
    steps = [step(1, 1), step(2, 2), step(3, 1), step(2, 0.5), step(2, 0.5)]
    result = ExperimentResult(3, 2, steps, {'fim': 1.0, 'laplacian': 1.0})
    assert result.trend_agreement() == dict.fromkeys(ALL_CRITERIA, 0.75)
    only_laplacian = ExperimentResult(
        3, 2, [ExperimentStep(2, 1, None, s.laplacian) for s in steps], {'laplacian': 1.0}
    )
    assert all(math.isnan(v) for v in only_laplacian.trend_agreement().values())


@pytest.mark.parametrize('spectrum', list(Spectrum))
def test_inf_weights_bound_every_criterion_of_y_from_above(spectrum: Spectrum) -> None:
    graph = chain_graph(Group.SE2, 30, [(2, 25), (7, 20)], seed=3)
    result = run_experiment(graph, spectrum=spectrum, weighting=Weighting.INF)
    assert result.weighting is Weighting.INF
    for s in result.steps:
        assert s.fim is not None
        for c in ALL_CRITERIA:
            assert_at_most(s.fim[c], s.laplacian[c], 1e-9, f'{c.value} at {s.nodes}')


@pytest.mark.parametrize('spectrum', list(Spectrum))
def test_ill_conditioned_adjoint_fim_is_certified_and_matches_the_dense_reference(
    spectrum: Spectrum,
) -> None:
    # The dense reference roots each block by Cholesky: an eigh root of these blocks
    # (eigenvalues 0.5 to 2e14) moved tr(Y_r^-1) by 0.8% and lambda_min by 1.5%.
    graph = stiff_lever_graph()
    lam = fim_matrix(graph, Frame.ADJOINT).eigenvalues(spectrum, Method.DENSE)
    assert lam[-1] / lam[0] > 1e15
    report = analyse_graph(graph, Frame.ADJOINT, spectrum)
    payload = report.as_json()['accuracy']
    assert payload == {'certified': True, 'notes': []}
    for c in ALL_CRITERIA:
        assert math.isclose(report.fim[c], kiefer_mean(lam, c), rel_tol=1e-6), c


def test_dense_reference_keeps_the_weak_directions_of_graded_blocks() -> None:
    graph = stiff_lever_graph()
    phi = fim_matrix(graph, Frame.ADJOINT)
    t = se2_to_matrix(graph.poses[graph.edges[:, 0]])
    ad = se2_adjoint(homogeneous_inverse(t))
    # Phi'^(1/2) Ad (Phi' diagonal): a root that never forms the ill-conditioned block.
    roots = np.sqrt(np.diagonal(graph.information, axis1=1, axis2=2))[:, :, None] * ad
    stacked = np.zeros((3 * graph.edge_count, phi.size))
    for j, (a, c) in enumerate(graph.edges):
        rows = slice(3 * j, 3 * j + 3)
        if a:
            stacked[rows, 3 * (a - 1) : 3 * a] += roots[j]
        if c:
            stacked[rows, 3 * (c - 1) : 3 * c] -= roots[j]
    exact = np.sort(np.linalg.svd(stacked, compute_uv=False) ** 2)
    np.testing.assert_allclose(phi.eigenvalues(Spectrum.ANCHORED, Method.DENSE), exact, rtol=1e-6)


def test_well_conditioned_graph_is_certified() -> None:
    report = analyse_graph(chain_graph(Group.SE2, 80, [(1, 70)]), Frame.LOCAL)
    assert report.accuracy_notes == []
    assert report.as_json()['accuracy'] == {'certified': True, 'notes': []}


def test_a_from_an_inaccurate_factor_is_reported_uncertified() -> None:
    # 2000 vertices: the factor's probe solve changes by 3e-6 under refinement.
    y = fim_matrix(stiff_lever_graph(2000), Frame.ADJOINT)
    a = y.criterion(Criterion.A)
    assert not y.factor_is_accurate
    assert math.isfinite(a) and a > 0.0
    assert any(
        note.startswith('A of Y: trace of the inverse by selected inversion') for note in y.notes()
    )
    small = fim_matrix(stiff_lever_graph(), Frame.ADJOINT)
    small.criterion(Criterion.A)
    assert small.factor_is_accurate
    assert not any(note.startswith('A of Y:') for note in small.notes())


def test_paper_figure_is_a_small_png_with_readable_axes(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from graph_opt.paper.figures import FIGURES
    from graph_opt.plots.paper_figures import _set_scale, plot_figure

    graph = with_information(chain_graph(Group.SE2, 25, [(1, 20)]), Information.CONSTANT)
    result = run_experiment(until_first_loop(graph), spectrum=Spectrum.NONZERO)
    spec = next(s for s in FIGURES if s.name == 'fig2a')
    written = plot_figure(spec, result, tmp_path)
    assert [p.name for p in written] == ['fig2a.png', 'fig2b.png']
    for path in written:
        assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and path.stat().st_size < 100_000
    _, (wide, flat) = plt.subplots(1, 2)
    _set_scale(wide, [[1.0, 100.0]])
    _set_scale(flat, [[178.24, 178.24]])
    assert wide.get_yscale() == 'log' and flat.get_yscale() == 'linear'
    assert flat.get_ylim() == pytest.approx((0.9 * 178.24, 1.1 * 178.24))
    plt.close('all')
