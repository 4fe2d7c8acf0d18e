"""The paper's links between the FIM and the graph Laplacian (Sec. III-D and IV)."""

from __future__ import annotations

import itertools
import math

import networkx as nx
import numpy as np
import pytest
from graphs import (
    DATA,
    PHI_BAR,
    PROPERTY,
    assert_at_most,
    assert_close,
    assert_criteria_close,
    complete_edges,
    dataset,
    dataset_fim_criteria,
    dense_fim,
    dense_laplacian,
    random_pose_graph,
    random_spd,
)
from hypothesis import given
from hypothesis import strategies as st

from graph_opt.core.base.kiefer import (
    ALL_CRITERIA,
    Criterion,
    Spectrum,
    kiefer_matrix_norms,
    kiefer_mean,
)
from graph_opt.core.criteria.analysis import fim_criteria, laplacian_bounds, laplacian_criteria
from graph_opt.core.criteria.spectral import (
    algebraic_connectivity,
    average_weighted_degree,
    kirchhoff_index,
    log_spanning_tree_count,
)
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.fim import Frame, fim_matrix
from graph_opt.core.information.laplacian import edge_weights, laplacian_of_edges
from graph_opt.core.linalg.gauged import Method

SE3_PHI = random_spd(np.random.default_rng(46), 6, condition=50.0)


# --- (a) constant uncertainty: ||Y||_p = ||L||_p ||Phi||_p (eq. 34-36) -------------------


@PROPERTY
@given(
    st.sampled_from([(Group.SE2, PHI_BAR), (Group.SE3, SE3_PHI)]).flatmap(
        lambda gp: random_pose_graph(gp[0], information=gp[1], simple=True, max_nodes=10)
    ),
    st.sampled_from(Spectrum),
)
def test_constant_fim_criteria_factor_into_laplacian_and_phi(
    graph: PoseGraph, spectrum: Spectrum
) -> None:
    phi = graph.information[0]
    assert np.all(graph.information == phi)
    y = fim_criteria(graph, Frame.LOCAL, spectrum)
    lap = laplacian_of_edges(graph.node_count, graph.edges, np.ones(graph.edge_count))
    l_crit = lap.criteria(spectrum=spectrum)
    for c in ALL_CRITERIA:
        phi_norm = float(kiefer_matrix_norms(phi[None], c)[0])
        assert_close(y[c], l_crit[c] * phi_norm, 1e-9, f'{spectrum.value} {c.value}')
    # eq. 33: the spectrum of L (x) Phi is every product mu_k rho_b
    mu = np.linalg.eigvalsh(
        dense_laplacian(graph.node_count, graph.edges.tolist(), np.ones(graph.edge_count))[1:, 1:]
    )
    rho = np.linalg.eigvalsh(phi)
    got = fim_matrix(graph).eigenvalues(Spectrum.ANCHORED, Method.DENSE)
    np.testing.assert_allclose(got, np.sort(np.outer(mu, rho).ravel()), rtol=1e-9)


def test_papers_constant_fim_on_a_loop() -> None:
    """The paper's Phi_bar on a 6-cycle: eigenvalues of L_r are 2 - 2 cos(2 pi k / 6) products."""
    n = 6
    edges = [(k, (k + 1) % n) for k in range(n)]
    graph = PoseGraph.from_arrays(
        Group.SE2, range(n), None, edges, np.broadcast_to(PHI_BAR, (n, 3, 3))
    )
    mu_nonzero = np.sort([2 - 2 * math.cos(2 * math.pi * k / n) for k in range(1, n)])
    rho = np.linalg.eigvalsh(PHI_BAR)
    lam = np.sort(np.outer(mu_nonzero, rho).ravel())
    expected = {c: kiefer_mean(lam, c) for c in ALL_CRITERIA}
    assert_criteria_close(fim_criteria(graph, spectrum=Spectrum.NONZERO), expected, 1e-10, 'C6')
    # ||Phi_bar||_1 = (11.11 + 6.25 + 250) / 3 and T of the cycle's L is 2n / (n - 1)
    assert fim_criteria(graph, spectrum=Spectrum.NONZERO)[Criterion.T] == pytest.approx(
        2 * n / (n - 1) * (11.11 + 6.25 + 250.0) / 3, rel=1e-12
    )


# --- (b) T-opt(Y) = T-opt(L_gamma) with gamma_j = ||Phi_j||_1 (eq. 42) --------------------


@PROPERTY
@given(random_pose_graph(max_nodes=12), st.sampled_from(Frame), st.sampled_from(Spectrum))
def test_t_opt_of_fim_equals_t_opt_of_weighted_laplacian(
    graph: PoseGraph, frame: Frame, spectrum: Spectrum
) -> None:
    y = fim_criteria(graph, frame, spectrum, which=[Criterion.T])[Criterion.T]
    lap = laplacian_criteria(graph, frame, spectrum, which=[Criterion.T])[Criterion.T]
    assert_close(lap, y, 1e-12, f'T {frame.value} {spectrum.value}')
    gamma = edge_weights(graph, Criterion.T, frame)
    d_bar = average_weighted_degree(graph.node_count, gamma)
    if spectrum is Spectrum.NONZERO:  # T(L) = tr(L) / (n - 1) = d_bar n / (n - 1)
        assert_close(y, d_bar * graph.node_count / (graph.node_count - 1), 1e-12, 'd_bar')


# --- (c) Loewner bounds X(L_min) <= X(Y) <= X(L_max) (eq. 31-32) --------------------------


def _check_bounds(
    values: dict[Criterion, float], bounds: dict[Criterion, tuple[float, float]], what: str
) -> None:
    assert set(bounds) == set(ALL_CRITERIA)
    for c in ALL_CRITERIA:
        low, high = bounds[c]
        assert_at_most(low, values[c], 1e-9, f'{what} {c.value} lower')
        assert_at_most(values[c], high, 1e-9, f'{what} {c.value} upper')


@PROPERTY
@given(
    random_pose_graph(max_nodes=10, condition=1e3),
    st.sampled_from(Frame),
    st.sampled_from(Spectrum),
)
def test_laplacian_bounds_hold_on_random_graphs(
    graph: PoseGraph, frame: Frame, spectrum: Spectrum
) -> None:
    _check_bounds(
        fim_criteria(graph, frame, spectrum), laplacian_bounds(graph, frame, spectrum), 'random'
    )


def test_laplacian_bounds_are_tight_for_isotropic_information() -> None:
    """Phi_j = s_j I: lambda_min = lambda_max, so both bounds equal the FIM's criteria."""
    rng = np.random.default_rng(5)
    edges = complete_edges(5)
    info = np.array([rng.uniform(1, 10) * np.eye(3) for _ in edges])
    graph = PoseGraph.from_arrays(Group.SE2, range(5), None, edges, info)
    values = fim_criteria(graph)
    for c, (low, high) in laplacian_bounds(graph).items():
        assert_close(low, values[c], 1e-10, f'{c.value} low')
        assert_close(high, values[c], 1e-10, f'{c.value} high')


#: Every bundled dataset: with the sparse core each takes at most a few seconds (city10000).
DATASETS = sorted(p.stem for p in DATA.glob('*.g2o'))


@pytest.mark.parametrize('name', DATASETS)
def test_laplacian_bounds_hold_on_bundled_datasets(name: str) -> None:
    graph = dataset(name)
    _check_bounds(dataset_fim_criteria(name), laplacian_bounds(graph), name)


def test_laplacian_bounds_hold_on_mitb_in_the_adjoint_frame() -> None:
    graph = dataset('MITb')
    values = dataset_fim_criteria('MITb', Frame.ADJOINT)
    _check_bounds(values, laplacian_bounds(graph, Frame.ADJOINT), 'MITb adjoint')


# --- (d) the spectral indices against networkx oracles (Sec. III-D) ----------------------


@st.composite
def weighted_simple_graphs(draw: st.DrawFn, max_nodes: int = 9) -> nx.Graph:
    n = draw(st.integers(2, max_nodes))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    g = nx.Graph()
    g.add_nodes_from(range(n))
    for k in range(1, n):
        g.add_edge(int(rng.integers(0, k)), k)
    for i, k in complete_edges(n):
        if rng.random() < 0.3:
            g.add_edge(i, k)
    for i, k in g.edges:
        g.edges[i, k]['weight'] = float(np.exp(rng.uniform(-2.0, 2.0)))
    return g


def _arrays(g: nx.Graph) -> tuple[int, np.ndarray, np.ndarray]:
    edges = np.array(list(g.edges), dtype=np.int64).reshape(-1, 2)
    weights = np.array([g.edges[e]['weight'] for e in g.edges])
    return g.number_of_nodes(), edges, weights


@PROPERTY
@given(weighted_simple_graphs())
def test_spectral_indices_match_networkx(g: nx.Graph) -> None:
    n, edges, w = _arrays(g)
    lap = nx.laplacian_matrix(g, nodelist=range(n), weight='weight').toarray()
    np.testing.assert_allclose(lap, dense_laplacian(n, edges.tolist(), w), rtol=1e-15)
    sign, logdet = np.linalg.slogdet(lap[1:, 1:])
    assert sign == 1.0
    log_t = log_spanning_tree_count(n, edges, w)
    assert_close(log_t, logdet, 1e-10, 'log t(G)')
    assert_close(
        math.exp(log_t),
        float(nx.number_of_spanning_trees(g, weight='weight')),
        1e-9,
        'networkx spanning trees',
    )
    mu = np.linalg.eigvalsh(lap)
    mu2 = algebraic_connectivity(n, edges, w)
    assert_close(mu2, mu[1], 1e-9, 'mu_2 vs eigvalsh')
    if n > 2:
        oracle = nx.algebraic_connectivity(g, weight='weight', method='tracemin_lu', tol=1e-12)
        assert_close(mu2, oracle, 1e-6, 'mu_2 vs networkx')
    kirchhoff = kirchhoff_index(n, edges, w)
    assert_close(kirchhoff, n * np.trace(np.linalg.pinv(lap)), 1e-9, 'Kirchhoff vs pinv')
    resistance = nx.effective_graph_resistance(g, weight='weight', invert_weight=False)
    assert_close(kirchhoff, resistance, 1e-8, 'Kirchhoff vs effective graph resistance')
    assert_close(average_weighted_degree(n, w), 2 * w.sum() / n, 1e-15, 'average degree')


@pytest.mark.parametrize('n', [2, 3, 5, 8])
def test_cayley_formula_for_complete_graphs(n: int) -> None:
    edges = np.array(complete_edges(n))
    count = math.exp(log_spanning_tree_count(n, edges, np.ones(len(edges))))
    assert count == pytest.approx(n ** (n - 2), rel=1e-12)


def test_k5_has_125_spanning_trees() -> None:
    k5 = np.array(list(itertools.combinations(range(5), 2)))
    assert round(math.exp(log_spanning_tree_count(5, k5, np.ones(10))), 6) == 125.0
    assert nx.number_of_spanning_trees(nx.complete_graph(5)) == pytest.approx(125)


def test_weighted_triangle_spanning_trees_and_known_indices() -> None:
    edges = np.array([[0, 1], [1, 2], [2, 0]])
    a, b, c = 2.0, 3.0, 5.0
    w = np.array([a, b, c])
    assert math.exp(log_spanning_tree_count(3, edges, w)) == pytest.approx(a * b + b * c + c * a)
    # unweighted cycle C_n: n spanning trees, mu_2 = 2 - 2 cos(2 pi / n), K = (n^3 - n) / 12
    n = 7
    cycle = np.array([(k, (k + 1) % n) for k in range(n)])
    ones = np.ones(n)
    assert math.exp(log_spanning_tree_count(n, cycle, ones)) == pytest.approx(n)
    assert algebraic_connectivity(n, cycle, ones) == pytest.approx(
        2 - 2 * math.cos(2 * math.pi / n)
    )
    assert kirchhoff_index(n, cycle, ones) == pytest.approx((n**3 - n) / 12)


def test_spectral_indices_of_degenerate_graphs() -> None:
    two_parts = np.array([[0, 1], [2, 3]])
    ones = np.ones(2)
    assert log_spanning_tree_count(4, two_parts, ones) == -math.inf
    assert algebraic_connectivity(4, two_parts, ones) == 0.0
    assert kirchhoff_index(4, two_parts, ones) == math.inf
    none = np.zeros((0, 2), dtype=np.int64)
    assert log_spanning_tree_count(1, none, np.zeros(0)) == 0.0
    assert math.isnan(algebraic_connectivity(1, none, np.zeros(0)))
    assert math.isnan(average_weighted_degree(0, np.zeros(0)))


# --- (e) the NONZERO (paper's) and ANCHORED spectra --------------------------------------


@PROPERTY
@given(random_pose_graph(max_nodes=10), st.sampled_from(Frame))
def test_nonzero_log_det_is_anchored_plus_b_log_n(graph: PoseGraph, frame: Frame) -> None:
    y = fim_matrix(graph, frame)
    n, b = graph.node_count, graph.dof
    anchored, nonzero = y.log_det(Spectrum.ANCHORED), y.log_det(Spectrum.NONZERO)
    assert_close(nonzero, anchored + b * math.log(n), 1e-12, 'log det')
    # independently: pseudo-determinant of the dense unreduced Y vs det of Y_r
    full = np.linalg.eigvalsh(dense_fim(graph, y.blocks))[b:]
    _, reduced = np.linalg.slogdet(dense_fim(graph, y.blocks)[b:, b:])
    assert_close(float(np.log(full).sum()), reduced + b * math.log(n), 1e-8, 'pdet identity')
    assert_close(nonzero, float(np.log(full).sum()), 1e-8, 'pdet')
    # D_nonzero^N = n^b D_anchored^N
    d_a = fim_criteria(graph, frame, Spectrum.ANCHORED, which=[Criterion.D])[Criterion.D]
    d_n = fim_criteria(graph, frame, Spectrum.NONZERO, which=[Criterion.D])[Criterion.D]
    assert_close(y.size * math.log(d_n), y.size * math.log(d_a) + b * math.log(n), 1e-10, 'D')


@PROPERTY
@given(weighted_simple_graphs())
def test_nonzero_laplacian_criteria_are_the_papers_graph_indices(g: nx.Graph) -> None:
    """Eq. 42-45 with N = n - 1 non-zero eigenvalues (the paper writes 1/n for 1/N)."""
    n, edges, w = _arrays(g)
    lap = laplacian_of_edges(n, edges, w)
    crit = lap.criteria(spectrum=Spectrum.NONZERO)
    big_n = n - 1
    assert_close(crit[Criterion.T], average_weighted_degree(n, w) * n / big_n, 1e-12, 'T')
    log_t = log_spanning_tree_count(n, edges, w)
    assert_close(big_n * math.log(crit[Criterion.D]), math.log(n) + log_t, 1e-10, 'D')
    assert_close(crit[Criterion.A], n * big_n / kirchhoff_index(n, edges, w), 1e-10, 'A')
    assert_close(crit[Criterion.E], algebraic_connectivity(n, edges, w), 1e-10, 'E')
    # the anchored E is lambda_min(L_r), which interlaces below mu_2
    assert lap.criterion(Criterion.E) <= crit[Criterion.E] * (1 + 1e-12)
