"""The growth experiment against ``criteria`` of its prefix graphs, on every bundled dataset.

``run_experiment`` keeps inverses by Woodbury updates; the reference here factors (or, when
small, fully decomposes) each evaluated prefix graph from scratch. Every dataset is grown with
recorded and with constant information (eq. 47), in the local and the adjoint frame, and
evaluated at six steps including the last: each criterion of ``Y`` and of ``L_gamma`` must be
within 1e-8 of the reference (1e-6, the certificate, where the reference's own notes say it does
not resolve that criterion of ``Y``), or the step must say it is not certified. With constant
information in the local frame, eq. 34 makes every criterion of ``L_gamma`` equal to ``Y``'s:
to 1e-9 at every evaluated step.

The default run grows the first :data:`PREFIX` vertices of each dataset (every dataset, six
steps, about a minute in all); ``-m slow`` grows the whole of every dataset.

The reference is ``Method.DENSE`` (squared singular values of the square root) while
``N = l (n - 1)`` is at most :data:`DENSE_LIMIT` (:data:`SLOW_DENSE_LIMIT` under ``-m slow``),
and the sparse path of ``criteria``
otherwise: in the adjoint frame the sparse path itself is only certified to 1e-6 (MITb's
whole graph: E 2.2e-8 and A 1.0e-8 off the dense values, where the growth is 8e-11 off), so
where the growth and the sparse reference disagree beyond 1e-8 and ``N`` is at most
:data:`ARBITER_LIMIT` the dense decomposition decides.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from graphs import dataset

from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.criteria.analysis import fim_criteria, laplacian_criteria
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import PoseGraph
from graph_opt.core.growth.experiment import ExperimentResult, run_experiment
from graph_opt.core.information.fim import Frame, Information, fim_matrix, with_information
from graph_opt.core.linalg.gauged import Method
from graph_opt.core.linalg.gauged_operator import CERTIFIED_RESIDUAL

DATASETS = [
    'tinyGrid3D',
    'smallGrid3D',
    'MITb',
    'CSAIL',
    'INTEL',
    'FRH',
    'garage',
    'M3500',
    'city10000',
    'kitti_00',
]
#: Vertices grown in the default run.
PREFIX = 100
#: Evaluated steps (the last included).
STEPS = 6
#: Largest ``N`` whose reference is the dense decomposition (default run, and ``-m slow``:
#: MITb's whole graph, ``N = 2421``, where the sparse reference's E is 1.05e-8 off the dense
#: one in the adjoint frame at 807 vertices while the growth is 8e-11 off).
DENSE_LIMIT = 1500
SLOW_DENSE_LIMIT = 2500
#: Largest ``N`` at which the dense decomposition arbitrates when the growth and the sparse
#: reference disagree (kitti_00's first 909 vertices in the adjoint frame under constant
#: information, ``N = 5448``, 13 s: a chain whose tree-kept A is 5e-14 off the dense value and
#: the sparse reference's 1.2e-8).
ARBITER_LIMIT = 6000
RELATIVE = 1e-8
EQ34_RELATIVE = 1e-9


def _reference(
    prefix: PoseGraph, frame: Frame, dense_limit: int = DENSE_LIMIT
) -> tuple[dict[Criterion, float], dict[Criterion, float], set[Criterion]]:
    """``Y``'s and ``L_gamma``'s criteria of ``prefix``, and those of ``Y`` its notes say it
    does not resolve to the certificate (an edge block beyond double precision, solves or
    singular values short of it)."""
    y = fim_matrix(prefix, frame)
    if prefix.dof * (prefix.node_count - 1) <= dense_limit:
        fim = y.dense_criteria(ALL_CRITERIA, Spectrum.ANCHORED, Method.DENSE)
    else:
        fim = y.criteria(ALL_CRITERIA, Spectrum.ANCHORED)
    heads = [re.split(r'[ ,]+', note.split(':')[0]) for note in y.accuracy_notes]
    unresolved = {c for c in ALL_CRITERIA if any(c.value in head for head in heads)}
    return fim, laplacian_criteria(prefix, frame, Spectrum.ANCHORED), unresolved


def _relative(actual: float, expected: float) -> float:
    if actual == expected:
        return 0.0
    return abs(actual - expected) / abs(expected)


def _cross_check(
    graph: PoseGraph, frame: Frame, information: Information, dense_limit: int = DENSE_LIMIT
) -> ExperimentResult:
    graph = with_information(graph, information)
    every = max(1, (graph.node_count - 2) // (STEPS - 1))
    result = run_experiment(graph, every=every, frame=frame)
    assert len(result.steps) >= 5
    assert result.steps[-1].nodes == graph.node_count
    for step in result.steps:
        assert step.fim is not None
        if not step.accuracy.certified:
            continue
        prefix = graph.induced_by_first(step.nodes)
        fim, lap, unresolved = _reference(prefix, frame, dense_limit)
        arbiter: dict[Criterion, float] | None = None
        for c in ALL_CRITERIA:
            what = f'n={step.nodes} {c.value}'
            off = _relative(step.fim[c], fim[c])
            size = prefix.dof * (prefix.node_count - 1)
            if off > RELATIVE and dense_limit < size <= ARBITER_LIMIT:
                # The sparse reference is the less accurate one here (adjoint frame: certified
                # to 1e-6 only); the dense decomposition decides.
                if arbiter is None:
                    arbiter = fim_criteria(prefix, frame, Spectrum.ANCHORED, Method.DENSE)
                off = _relative(step.fim[c], arbiter[c])
            # Where the reference itself is not certified (INTEL's edge 160 in the adjoint
            # frame: 8.8e-6 of its block beyond double precision), the two agree to what the
            # growth's certificate vouches for.
            tolerance = CERTIFIED_RESIDUAL if c in unresolved else RELATIVE
            assert off <= tolerance, f'Y {what}: {step.fim[c]} {fim[c]}'
            assert _relative(step.laplacian[c], lap[c]) <= RELATIVE, f'L {what}'
    if information is Information.CONSTANT and frame is Frame.LOCAL:
        worst = result.max_relative_error()
        assert all(worst[c] <= EQ34_RELATIVE for c in ALL_CRITERIA), worst
    return result


COMBINATIONS = [
    (Frame.LOCAL, Information.RECORDED),
    (Frame.ADJOINT, Information.RECORDED),
    (Frame.LOCAL, Information.CONSTANT),
    (Frame.ADJOINT, Information.CONSTANT),
]


@pytest.mark.parametrize('name', DATASETS)
def test_growth_matches_criteria_of_prefix_graphs(name: str) -> None:
    graph = dataset(name).induced_by_first(PREFIX)
    certified = 0
    for frame, information in COMBINATIONS:
        result = _cross_check(graph, frame, information)
        certified += len(result.steps) - len(result.uncertified_steps())
    assert certified > 0  # the checks compared something


@pytest.mark.slow
@pytest.mark.parametrize('name', DATASETS)
@pytest.mark.parametrize(('frame', 'information'), COMBINATIONS)
def test_whole_growth_matches_criteria_of_prefix_graphs(
    name: str, frame: Frame, information: Information
) -> None:
    _cross_check(dataset(name), frame, information, SLOW_DENSE_LIMIT)


def test_a_corrupted_kept_inverse_is_caught_and_rebuilt() -> None:
    """A perturbation of ``Z`` the growth cannot see itself: the probe finds and repairs it."""
    from graph_opt.core.growth.growth import fim_growth, growth_order
    from graph_opt.core.information.fim import Frame as F

    graph = dataset('MITb').induced_by_first(120)
    state = fim_growth(growth_order(graph), F.LOCAL, Spectrum.ANCHORED)
    for _ in range(80):
        state.grow()
    inverse = state.inverses[Criterion.D]
    inverse.z[5, 40] += 1e-6 * abs(inverse.z).max()
    inverse.z[40, 5] = inverse.z[5, 40]
    values = state.criteria()
    assert state.accuracy.rebuilt and state.accuracy.certified
    reference = fim_criteria(graph.induced_by_first(81), F.LOCAL, Spectrum.ANCHORED, Method.DENSE)
    for c in ALL_CRITERIA:
        assert _relative(values[c], reference[c]) <= RELATIVE, c
    # a wrong kept log-determinant is caught at the next check of it (doubling steps, last)
    inverse.log_det += 1e-3
    for _ in range(39):
        state.grow()
    values = state.criteria(final=True)
    assert any('log det' in r for r in state.accuracy.rebuilt)
    reference = fim_criteria(graph, F.LOCAL, Spectrum.ANCHORED, Method.DENSE)
    assert _relative(values[Criterion.D], reference[Criterion.D]) <= RELATIVE
    assert math.isfinite(values[Criterion.E])


def test_a_rank_deficient_first_edge_in_the_adjoint_frame_is_not_inverted(tmp_path: Path) -> None:
    """A vertex whose only edge has rank-2 information (no rotation) in the adjoint frame.

    The transformed block's smallest eigenvalue is a round-off of either sign, so it must not
    be inverted into the kept inverse (found by the CLI fuzzing: ``LinAlgError`` from
    ``np.linalg.inv``). The growth goes on from the sparse matrix and agrees with
    ``criteria`` of every prefix (sparse: D, A and E 0, the graph is singular).
    """
    path = tmp_path / 'g.g2o'
    path.write_text(
        'VERTEX_SE2 0 1 0 1\nVERTEX_SE2 1 0 0 0\nVERTEX_SE2 2 0 0 0\nVERTEX_SE2 3 0 0 0\n'
        'EDGE_SE2 0 1 0 0 0 1 0 0 1 0 0\n'
    )
    graph = read_g2o(path)
    result = run_experiment(graph, frame=Frame.ADJOINT)
    for step in result.steps:
        assert step.fim is not None
        prefix = graph.induced_by_first(step.nodes)
        # criteria's default (sparse) path: its factorization calls the round-off pivot zero
        reference = fim_criteria(prefix, Frame.ADJOINT, Spectrum.ANCHORED, Method.SPARSE)
        for c in ALL_CRITERIA:
            want, got = reference[c], step.fim[c]
            assert (math.isnan(want) and math.isnan(got)) or _relative(got, want) <= 1e-9, (
                step.nodes,
                c,
                got,
                want,
            )
