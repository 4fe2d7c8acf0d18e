"""Every criterion right to 1e-6 or marked, on cluster trees with an exact reference.

Clusters joined in a tree by bridges of scale 1e-2 down to 1e-16 and a chain whose edge
information spans up to 15 decades (:mod:`cluster_trees`), SE(2) and SE(3), all three frames:
``analyse_graph`` (what ``criteria`` prints) must give each criterion of ``Y`` and ``L_gamma``
within 1e-6 of the extended-precision reference or name it in a note, every bound must hold,
and no criterion of these connected graphs with positive-definite information may be 0.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from graph_opt.commands.entry_points import main
from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.criteria.analysis import GraphReport, analyse_graph
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.fim import Frame, fim_matrix
from graph_opt.core.linalg import checked_log_det
from graph_opt.core.linalg.pieces import bridge_edges, piece_decomposition

sys.path.insert(0, str(Path(__file__).parent))
from cluster_trees import ClusterTree, cluster_tree, exact_reference, write_g2o  # noqa: E402

TOLERANCE = 1e-6


def marked(notes: list[str], criterion: Criterion, matrix: str) -> bool:
    """Whether a note's head (``'D, A and E of Y: ...'``) names ``criterion`` and ``matrix``."""
    for note in notes:
        head = note.split(':', 1)[0]
        names, _, of = head.partition(' of ')
        if of == matrix and criterion.value in names.replace(' and ', ', ').split(', '):
            return True
    return False


def check(tree: ClusterTree, frame: Frame, report: GraphReport) -> list[str]:
    """What the report gets wrong against the exact reference (in the report's spectrum),
    unmarked."""
    fim, laplacian, bounds = exact_reference(tree, frame, report.spectrum)
    wrong = []
    for c in Criterion:
        for matrix, got, ref in (('Y', report.fim, fim), ('L_gamma', report.laplacian, laplacian)):
            error = abs(got[c] - ref[c]) / abs(ref[c])
            if not error <= TOLERANCE and not marked(report.accuracy_notes, c, matrix):
                wrong.append(f'{c.value} of {matrix}: {got[c]!r} vs {ref[c]!r} ({error:.1e})')
            if got[c] == 0.0:
                wrong.append(f'{c.value} of {matrix} is 0 (exact {ref[c]!r})')
        lo, hi = report.bounds[c]
        exact_lo, exact_hi = bounds[c]
        if lo > fim[c] * (1 + 1e-12) or hi < fim[c] * (1 - 1e-12):
            wrong.append(f'bounds of {c.value} [{lo!r}, {hi!r}] exclude {fim[c]!r}')
        if lo > exact_lo * (1 + TOLERANCE) or hi < exact_hi * (1 - TOLERANCE):
            wrong.append(f'bounds of {c.value} [{lo!r}, {hi!r}] past [{exact_lo!r}, {exact_hi!r}]')
    return wrong


CASES = [
    (Group.SE2, 1e-2, 0.0, Frame.LOCAL),
    (Group.SE2, 1e-8, 15.0, Frame.ADJOINT),
    (Group.SE2, 1e-13, 0.0, Frame.ROTATED),
    (Group.SE2, 1e-16, 15.0, Frame.LOCAL),
    (Group.SE3, 1e-2, 15.0, Frame.ROTATED),
    (Group.SE3, 1e-13, 0.0, Frame.LOCAL),
    (Group.SE3, 1e-16, 15.0, Frame.ADJOINT),
]


@pytest.mark.parametrize(('group', 'scale', 'spread', 'frame'), CASES)
def test_cluster_trees_right_or_marked(
    group: Group, scale: float, spread: float, frame: Frame
) -> None:
    tree = cluster_tree(group, bridge_scale=scale, spread=spread, seed=1)
    report = analyse_graph(tree.graph, frame)
    assert check(tree, frame, report) == []


@pytest.mark.parametrize(('group', 'scale', 'spread', 'frame'), CASES)
def test_cluster_trees_right_or_marked_in_the_nonzero_spectrum(
    group: Group, scale: float, spread: float, frame: Frame
) -> None:
    tree = cluster_tree(group, bridge_scale=scale, spread=spread, seed=1)
    report = analyse_graph(tree.graph, frame, Spectrum.NONZERO)
    assert check(tree, frame, report) == []


@pytest.mark.parametrize('spectrum', list(Spectrum))
def test_beyond_the_dense_fallback_a_and_e_come_from_the_pieces_in_both_spectra(
    monkeypatch: pytest.MonkeyPatch, spectrum: Spectrum
) -> None:
    """Bridges of 1e-16: the factorization cannot resolve Y or L_gamma. Without the dense
    fallback (as for graphs of N above it) A and E of both come from the pieces and bridges,
    in the nonzero spectrum too (through the pseudo-inverse ``P X P``), right to 1e-6 and
    unmarked."""
    monkeypatch.setattr(checked_log_det, 'DENSE_FALLBACK_SIZE', 0)
    tree = cluster_tree(Group.SE2, bridge_scale=1e-16, spread=15.0, seed=1)
    report = analyse_graph(tree.graph, Frame.LOCAL, spectrum)
    fim, laplacian, _ = exact_reference(tree, Frame.LOCAL, spectrum)
    for c in (Criterion.A, Criterion.E):
        for matrix, got, ref in (('Y', report.fim, fim), ('L_gamma', report.laplacian, laplacian)):
            assert abs(got[c] - ref[c]) <= TOLERANCE * ref[c], (c, matrix, got[c], ref[c])
            assert not marked(report.accuracy_notes, c, matrix), report.accuracy_notes


@pytest.mark.slow
@pytest.mark.parametrize('group', [Group.SE2, Group.SE3])
@pytest.mark.parametrize('frame', list(Frame))
@pytest.mark.parametrize('seed', [2, 3])
@pytest.mark.parametrize('spectrum', list(Spectrum))
def test_cluster_tree_sweep(group: Group, frame: Frame, seed: int, spectrum: Spectrum) -> None:
    """Bridge scales 1e-2 ... 1e-16 and chain spreads 0, 8, 15 decades, larger graphs, both
    spectra."""
    wrong = []
    for scale in (1e-2, 1e-5, 1e-8, 1e-11, 1e-13, 1e-14, 1e-16):
        for spread in (0.0, 8.0, 15.0):
            tree = cluster_tree(
                group,
                clusters=6,
                cluster_size=8,
                chain=12,
                bridge_scale=scale,
                spread=spread,
                seed=seed,
            )
            found = check(tree, frame, analyse_graph(tree.graph, frame, spectrum))
            wrong += [f'scale {scale:.0e} spread {spread}: {w}' for w in found]
    assert wrong == []


def test_far_from_the_origin_in_the_adjoint_frame() -> None:
    """1000 m from the origin the adjoint blocks are ill-conditioned (lever arms); L_gamma's
    D weight is frame-invariant, so D of L_gamma stays exact and unmarked."""
    tree = cluster_tree(Group.SE2, bridge_scale=1e-3, offset=1000.0, seed=4)
    report = analyse_graph(tree.graph, Frame.ADJOINT)
    assert check(tree, Frame.ADJOINT, report) == []
    _, laplacian, _ = exact_reference(tree, Frame.ADJOINT)
    d = report.laplacian[Criterion.D]
    assert abs(d - laplacian[Criterion.D]) <= 1e-9 * laplacian[Criterion.D]
    assert not marked(report.accuracy_notes, Criterion.D, 'L_gamma')


def test_a_chain_spanning_fifteen_decades_has_its_exact_d() -> None:
    """A chain's determinant is the product of its edges' (all bridges): the factorization's
    pivots cannot resolve it, the sum over pieces does."""
    tree = cluster_tree(Group.SE2, clusters=1, cluster_size=3, chain=200, spread=15.0, seed=5)
    y = fim_matrix(tree.graph)
    fim, _, _ = exact_reference(tree, Frame.LOCAL)
    d = y.criterion(Criterion.D)
    assert abs(d - fim[Criterion.D]) <= 1e-9 * fim[Criterion.D]
    assert not marked(y.notes(), Criterion.D, 'Y')


def test_bridges_and_pieces() -> None:
    tree = cluster_tree(Group.SE2, clusters=3, cluster_size=5, chain=2, seed=0)
    edges = tree.graph.edges
    expected = np.zeros(edges.shape[0], dtype=bool)
    expected[[e for e, _, _ in tree.bridges]] = True
    assert np.array_equal(bridge_edges(tree.graph.node_count, edges), expected)
    pieces = piece_decomposition(tree.graph.node_count, edges)
    assert pieces.count == len(tree.pieces)
    for vertices in tree.pieces:
        assert len(set(pieces.labels[vertices].tolist())) == 1


def test_criteria_command_on_two_maps_joined_by_a_weak_edge(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """As a user runs it: the JSON's every criterion right or named in a note, D never 0."""
    tree = cluster_tree(Group.SE2, clusters=2, cluster_size=30, chain=0, bridge_scale=1e-12)
    path = write_g2o(tree.graph, tmp_path / 'joined.g2o')
    assert main(['criteria', str(path), '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    fim, laplacian, bounds = exact_reference(tree, Frame.LOCAL)
    notes = out['accuracy']['notes']
    assert out['accuracy']['certified'] == (notes == [])
    for c in Criterion:
        for matrix, key, ref in (('Y', 'fim', fim), ('L_gamma', 'laplacian', laplacian)):
            got = out[key][c.value]
            assert got is not None and got != 0.0
            assert abs(got - ref[c]) <= TOLERANCE * ref[c] or marked(notes, c, matrix)
        lo, hi = out['bounds'][c.value]
        assert lo <= fim[c] * (1 + 1e-12) and hi >= fim[c] * (1 - 1e-12)
    assert math.isclose(out['fim']['D'], fim[Criterion.D], rel_tol=1e-9)


@pytest.mark.parametrize(
    ('scale', 'frame'),
    [
        (1e-13, Frame.LOCAL),
        (1e-15, Frame.ADJOINT),
    ],
)
def test_growth_survives_a_factorization_that_cannot_resolve_the_bridges(
    scale: float, frame: Frame
) -> None:
    """Bridges below what double precision resolves leave a structurally definite prefix
    whose fresh factorization has a pivot that is not positive: the growth's log-det check
    and rebuild take that as 'no factor' (the sum over pieces stands) instead of failing an
    assertion, and the final step is right to 1e-6 or names the criterion. At 1e-15 in the
    adjoint frame the last cluster's bridge adds a weaker mode while the last step's weakest
    stays an exact eigenvector: the warm start's eigenvalue (E of Y and L_gamma 20 % off) is
    not shown the largest by the kept inverse's Frobenius norm, and Lanczos from a start mixed
    with a pseudo-random vector finds the largest."""
    from graph_opt.core.growth.experiment import run_experiment

    tree = cluster_tree(Group.SE2, clusters=3, cluster_size=6, chain=4, bridge_scale=scale)
    result = run_experiment(tree.graph, every=3, frame=frame)
    last = result.steps[-1]
    assert last.nodes == tree.graph.node_count
    fim, laplacian, _ = exact_reference(tree, frame)
    notes = last.accuracy.notes
    for c in Criterion:
        for side, got, ref in (('Y', last.fim, fim), ('L_gamma', last.laplacian, laplacian)):
            assert got is not None and got[c] != 0.0
            named = any(n.startswith(f'{side}: ') and f'{c.value} ({side})' in n for n in notes)
            assert abs(got[c] - ref[c]) <= TOLERANCE * ref[c] or named, (c, side, got[c], notes)


def test_growth_keeps_d_right_after_loops_within_a_weakly_bridged_piece() -> None:
    """Loops closed inside a cluster that hangs off the anchor by a bridge of 1e-13: each
    update's ``S`` cancels the bridge's covariance common to both ends, losing digits of the
    kept log-determinant between the doubling checks. The updates' rounding bound makes the
    growth check at once and adopt the better-known sum over pieces: D of every whole-cluster
    step is right to 1e-6 (it printed 2.6e-4 off, certified)."""
    from graph_opt.core.growth.experiment import run_experiment

    tree = cluster_tree(
        Group.SE2, clusters=3, cluster_size=8, chain=0, bridge_scale=1e-13, seed=41
    )
    result = run_experiment(tree.graph, every=1)
    graph = tree.graph
    for k in (2, 3):
        m = 8 * k
        step = next(s for s in result.steps if s.nodes == m)
        keep = (graph.edges[:, 0] < m) & (graph.edges[:, 1] < m)
        assert graph.poses is not None
        part = PoseGraph.from_arrays(
            graph.group, graph.ids[:m], graph.poses[:m], graph.edges[keep], graph.information[keep]
        )
        fim, laplacian, _ = exact_reference(
            ClusterTree(part, tree.pieces[:k], tree.bridges[: k - 1]), Frame.LOCAL
        )
        assert step.fim is not None
        for got, ref in ((step.fim, fim), (step.laplacian, laplacian)):
            assert abs(got[Criterion.D] - ref[Criterion.D]) <= TOLERANCE * ref[Criterion.D], m


def test_incremental_scores_across_weak_bridges_match_the_rebuild_or_are_named() -> None:
    """Candidates on a cluster tree with bridges of 1e-6 (edge weights within the incremental
    range): A and E of each expected ``L_gamma`` as the scorer's rebuild gives them (right to
    1e-6 against the extended-precision reference), or a note names that criterion of that
    path. Their low-rank updates cancel ``tr L_r^-1`` and the weak mode's solves (they were
    4e-4 and 3e-4 off, unmarked): the update's error bound sends those candidates to the
    rebuild, and the rebuild's count says it did."""
    from graph_opt.core.scoring.agreement import candidate_batch, typical_spacing
    from graph_opt.core.scoring.candidates import CandidateScorer, Scoring, Utility
    from graph_opt.ros.settings import settings_from_yaml

    tree = cluster_tree(
        Group.SE2, clusters=3, cluster_size=10, chain=10, bridge_scale=1e-6, seed=51
    )
    graph = tree.graph
    model = settings_from_yaml(None).models[graph.group]
    rng = np.random.default_rng(0)
    paths = candidate_batch(graph, 20, 10 * typical_spacing(graph), rng).paths
    criteria = (Criterion.A, Criterion.E)
    scorers = {s: CandidateScorer(graph, criteria, model, scoring=s) for s in Scoring}
    got = {s: scorer.evaluate(paths, Utility.ABSOLUTE) for s, scorer in scorers.items()}
    fast, slow = got[Scoring.INCREMENTAL], got[Scoring.REBUILD]
    for i in range(len(paths)):
        for j, c in enumerate(criteria):
            value, ref = fast.utilities[i, j], slow.utilities[i, j]
            named = any(n.startswith(f'path {i}: {c.value} ') for n in fast.notes)
            assert abs(value - ref) <= TOLERANCE * ref or named, (i, c, value, ref, fast.notes)
    assert scorers[Scoring.INCREMENTAL].rebuilt_criteria > 0


def test_incremental_scores_of_ordinary_graphs_keep_their_updates() -> None:
    """The same batch on the same graph with bridges of 1e-2: every update's error bound
    holds, nothing is rebuilt, and A and E agree with the rebuild to 1e-9."""
    from graph_opt.core.scoring.agreement import candidate_batch, typical_spacing
    from graph_opt.core.scoring.candidates import CandidateScorer, Scoring, Utility
    from graph_opt.ros.settings import settings_from_yaml

    tree = cluster_tree(
        Group.SE2, clusters=3, cluster_size=10, chain=10, bridge_scale=1e-2, seed=51
    )
    graph = tree.graph
    model = settings_from_yaml(None).models[graph.group]
    paths = candidate_batch(graph, 20, 10 * typical_spacing(graph), np.random.default_rng(0)).paths
    criteria = (Criterion.A, Criterion.E)
    fast = CandidateScorer(graph, criteria, model)
    got = fast.evaluate(paths, Utility.ABSOLUTE).utilities
    ref = CandidateScorer(graph, criteria, model, scoring=Scoring.REBUILD)
    want = ref.evaluate(paths, Utility.ABSOLUTE).utilities
    assert fast.rebuilt_criteria == 0
    assert np.allclose(got, want, rtol=1e-9, atol=0.0)


def test_the_dense_method_names_what_its_singular_values_cannot_resolve() -> None:
    """``--method dense`` squares singular values of the square root, each known to
    ``eps sqrt(lambda_max / lambda)`` of itself: 50 m from the origin in the adjoint frame the
    lever arms raise ``lambda_max`` to 1e10 beside bridges of 1e-13, and A and E of ``Y`` came
    out 1.6e-5 and 2.1e-5 off, certified. Right to 1e-6 or named."""
    from graph_opt.core.linalg.gauged import Method

    tree = cluster_tree(
        Group.SE3,
        clusters=4,
        cluster_size=6,
        chain=6,
        bridge_scale=1e-13,
        spread=9.0,
        offset=50.0,
        seed=11,
    )
    report = analyse_graph(tree.graph, Frame.ADJOINT, method=Method.DENSE)
    assert check(tree, Frame.ADJOINT, report) == []


@pytest.mark.parametrize('seed', [2, 883633])
def test_growth_e_follows_clusters_hung_on_other_branches(seed: int) -> None:
    """Clusters hung by bridges of 2e-5 on branches apart from the one that held the smallest
    eigenvector: the warm-started power iteration on the kept inverse took the old vector,
    an eigenvector of the grown ``Z`` too, for the top (E of ``Y`` and ``L_gamma`` 8% to 32%
    off, certified, in the local frame). The last step's E right to 1e-6 or named."""
    from graph_opt.core.growth.experiment import run_experiment

    tree = cluster_tree(
        Group.SE2, clusters=8, cluster_size=9, chain=4, bridge_scale=2e-5, seed=seed
    )
    last = run_experiment(tree.graph, every=1).steps[-1]
    fim, laplacian, _ = exact_reference(tree, Frame.LOCAL)
    notes = last.accuracy.notes
    for side, got, ref in (('Y', last.fim, fim), ('L_gamma', last.laplacian, laplacian)):
        assert got is not None
        named = any(n.startswith(f'{side}: ') and f'E ({side})' in n for n in notes)
        error = abs(got[Criterion.E] - ref[Criterion.E]) / ref[Criterion.E]
        assert error <= TOLERANCE or named, (side, got[Criterion.E], ref[Criterion.E], notes)


def test_growth_notes_from_the_rebuilt_matrix_name_y() -> None:
    """Two real maps (MITb's and CSAIL's first 80 vertices, CSAIL's 300 m away) joined by two
    edges of 1e-9 x eq. 47, the adjoint frame: once the kept inverse is given up, the sparse
    rebuild's solves stop short and A and E of ``Y`` are 6e-5 off; the step's notes must name
    them as ``criteria`` does (they named a matrix ``M``)."""
    from graph_opt.core.graph.io import read_g2o
    from graph_opt.core.growth.experiment import run_experiment
    from graph_opt.core.information.fim import constant_information

    data = Path(__file__).parents[2] / 'graph_opt' / 'data'
    parts = []
    for k, name in enumerate(('MITb', 'CSAIL')):
        g = read_g2o(data / f'{name}.g2o')
        keep = (g.edges[:, 0] < 80) & (g.edges[:, 1] < 80)
        assert g.poses is not None
        poses = g.poses[:80].copy()
        poses[:, 0] += 300.0 * k
        parts.append((poses, g.edges[keep] + 80 * k, g.information[keep]))
    weak = np.array([1.9 * constant_information(Group.SE2), 1.7 * constant_information(Group.SE2)])
    graph = PoseGraph.from_arrays(
        Group.SE2,
        np.arange(160),
        np.vstack([p for p, _, _ in parts]),
        np.vstack([e for _, e, _ in parts] + [np.array([[74, 100], [50, 145]])]),
        np.concatenate([i for _, _, i in parts] + [1e-9 * weak]),
    )
    last = run_experiment(graph, every=20, frame=Frame.ADJOINT).steps[-1]
    assert last.nodes == 160 and not last.accuracy.certified
    inner = [n.removeprefix('Y: ') for n in last.accuracy.notes if n.startswith('Y: ')]
    for c in (Criterion.A, Criterion.E):
        assert marked(inner, c, 'Y'), last.accuracy.notes
