"""The ``score`` command: the node's model and engine offline, its JSON contract and errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import graph_opt
from graph_opt.commands.entry_points import main
from graph_opt.commands.score import random_candidates, read_candidates
from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.scoring.candidates import score_candidates
from graph_opt.ros.settings import settings_from_yaml

DATA = Path(graph_opt.__file__).parent / 'data'


def write_row_graph(path: Path, count: int) -> None:
    """``count`` SE(2) vertices 1 m apart on the x axis, chained by odometry edges."""
    lines = [f'VERTEX_SE2 {i} {i}.0 0.0 0.0' for i in range(count)]
    lines += [
        f'EDGE_SE2 {i} {i + 1} 1.0 0.0 0.0 11.11 -3.0 0.0 6.25 0.0 250.0' for i in range(count - 1)
    ]
    path.write_text('\n'.join(lines) + '\n')


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    assert main([*argv, '--json']) == 0
    return json.loads(capsys.readouterr().out)


def test_score_csv_candidates_as_the_server_scores_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    graph_file = tmp_path / 'row.g2o'
    write_row_graph(graph_file, 30)
    csv_file = tmp_path / 'candidates.csv'
    csv_file.write_text(
        'id,x,y\n7,29,0\n7,29,2\n7,14,2\n7,14,0.5\n3,29,0\n3,40,0\n9,29,0\n9,23,0\n'
    )
    out = run_json(
        capsys, 'score', str(graph_file), '--candidates', str(csv_file), '--criteria', 'D,T'
    )
    assert [c['id'] for c in out['candidates']] == [7, 3, 9]
    assert set(out['seconds']) == {'prepare', 'score', 'factorization'}
    assert all(v >= 0 for v in out['seconds'].values())
    settings = settings_from_yaml(None)
    graph = read_g2o(graph_file)
    _, paths = read_candidates(csv_file)
    want = score_candidates(
        graph,
        paths,
        [Criterion.D, Criterion.T],
        settings.utility,
        settings.models[graph.group],
        settings.frame,
        settings.spectrum,
    )
    got = np.array([[c['utilities']['D'], c['utilities']['T']] for c in out['candidates']])
    np.testing.assert_allclose(got, want, rtol=1e-12)
    loops = [c['loop_closures'] for c in out['candidates']]
    # Only the path back to x = 14 passes old vertices (id <= 29 - 10); the trail path does not.
    assert loops[0] > 0 and loops[1] == 0 and loops[2] == 0


def test_score_random_candidates_and_parameters(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    params = tmp_path / 'params.yaml'
    params.write_text(
        'utility_server:\n  ros__parameters:\n    criteria: [T, A]\n    utility: absolute\n'
    )
    out = run_json(
        capsys,
        'score',
        str(DATA / 'MITb.g2o'),
        '--random',
        '12',
        '--seed',
        '4',
        '--params',
        str(params),
    )
    assert len(out['candidates']) == 12
    assert all(set(c['utilities']) == {'T', 'A'} for c in out['candidates'])
    graph = read_g2o(DATA / 'MITb.g2o')
    settings = settings_from_yaml(params)
    want = score_candidates(
        graph,
        random_candidates(graph, 12, 4),
        settings.criteria,
        settings.utility,
        settings.models[graph.group],
        settings.frame,
        settings.spectrum,
    )
    got = np.array([[c['utilities']['T'], c['utilities']['A']] for c in out['candidates']])
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert main(['score', str(DATA / 'MITb.g2o'), '--random', '3']) == 0
    assert 'factorizations' in capsys.readouterr().out


@pytest.mark.parametrize(
    ('content', 'message'),
    [
        ('id,x,y\n1,0,0\n1,zero,1\n', "candidates.csv:3: candidate '1': not an ASCII decimal"),
        ('1,0\n', "candidates.csv:1: candidate '1': expected id,x,y"),
        ('id,x,y\n', 'no candidates'),
        ('1,0,0\n', 'at least two points'),
    ],
)
def test_score_errors_are_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, message: str
) -> None:
    graph_file = tmp_path / 'row.g2o'
    write_row_graph(graph_file, 5)
    csv_file = tmp_path / 'candidates.csv'
    csv_file.write_text(content)
    assert main(['score', str(graph_file), '--candidates', str(csv_file)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert main(['score', str(graph_file), '--random', '2', '--criteria', 'X']) == 2
    assert 'unknown criterion' in capsys.readouterr().err


def test_a_disconnected_graph_is_scored_with_a_note(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A file whose edges stop half-way (the rest of its vertices unjoined) scores D = 0 with a
    note naming the cause, in JSON and in the table; a connected one has no notes."""
    whole = tmp_path / 'row.g2o'
    write_row_graph(whole, 20)
    lines = whole.read_text().splitlines()
    cut = tmp_path / 'cut.g2o'
    cut.write_text('\n'.join(lines[:20] + lines[20:29]) + '\n')  # edges of ids 0-9 only
    out = run_json(capsys, 'score', str(cut), '--random', '3', '--criteria', 'D')
    assert [c['utilities']['D'] for c in out['candidates']] == [0.0] * 3
    (note,) = out['notes']
    assert 'not connected' in note and 'leave 11 components' in note
    assert main(['score', str(cut), '--random', '3', '--criteria', 'D']) == 0
    assert f'note: {note}' in capsys.readouterr().out.splitlines()
    assert run_json(capsys, 'score', str(whole), '--random', '3')['notes'] == []


@pytest.mark.parametrize(
    ('option', 'value', 'message'),
    [
        ('--criteria', 'D,X', "--criteria: unknown criterion 'X'"),
        ('--criteria', ',', '--criteria names no criterion'),
        ('--utility', 'best', "--utility: unknown utility 'best'"),
    ],
)
def test_a_bad_criteria_or_utility_option_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, value: str, message: str
) -> None:
    """A refused ``--criteria`` or ``--utility`` value is one line naming the option, exit 2."""
    graph_file = tmp_path / 'row.g2o'
    write_row_graph(graph_file, 5)
    assert main(['score', str(graph_file), '--random', '2', option, value]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
