"""``score``'s inputs and outputs under hostile use: candidate CSVs, the node's limits, the
``--params`` bounds on the graph, long arguments, and an output that cannot be written.

Each case exits 0 with the right answer or 2 with one line naming where (file:line and
candidate, or the option), the offending text quoted to at most about 80 characters.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from graph_opt.commands.entry_points import main
from graph_opt.commands.score import read_candidates
from graph_opt.core.base.errors import ParseError
from graph_opt.core.base.text import QUOTED
from graph_opt.ros.conversions import Limits

REPO = Path(__file__).resolve().parents[2]


def write_row_graph(path: Path, count: int = 5) -> Path:
    """``count`` SE(2) vertices 1 m apart on the x axis, chained by odometry edges."""
    lines = [f'VERTEX_SE2 {i} {i}.0 0.0 0.0' for i in range(count)]
    lines += [
        f'EDGE_SE2 {i} {i + 1} 1.0 0.0 0.0 11.11 -3.0 0.0 6.25 0.0 250.0' for i in range(count - 1)
    ]
    path.write_text('\n'.join(lines) + '\n')
    return path


def refusal(tmp_path: Path, content: str, **limits: int) -> str:
    path = tmp_path / 'c.csv'
    path.write_text(content, encoding='utf-8')
    with pytest.raises(ParseError) as caught:
        read_candidates(path, limits=Limits(**limits))  # type: ignore[arg-type]
    return str(caught.value)


def test_a_malformed_first_data_row_is_refused_not_taken_for_a_header(tmp_path: Path) -> None:
    text = refusal(tmp_path, '1,O.5,2\n1,0.5,2\n1,3,2\n')
    assert text.endswith("c.csv:1: candidate '1': not an ASCII decimal number: 'O.5'"), text


def test_only_the_first_row_can_be_a_header(tmp_path: Path) -> None:
    path = tmp_path / 'c.csv'
    path.write_text('id,x,y\n1,0,0\n1,3,0\n')
    assert read_candidates(path)[0] == ['1']
    text = refusal(tmp_path, '1,0,0\nid,x,y\n1,3,0\n')
    assert "c.csv:2: candidate 'id': not an ASCII decimal number: 'x'" in text
    text = refusal(tmp_path, 'id,x,1\n1,0,0\n1,3,0\n')  # a half-numeric first row: not names
    assert "c.csv:1: candidate 'id': not an ASCII decimal number: 'x'" in text


@pytest.mark.parametrize(
    'digit',
    ['\u0661', '\uff11', '\u0967', '1_0'],
    ids=['arabic-indic', 'full-width', 'devanagari', 'underscore'],
)
def test_coordinates_are_ascii_decimal_numbers(tmp_path: Path, digit: str) -> None:
    text = refusal(tmp_path, f'1,0,0\n1,{digit},0\n')
    assert "c.csv:2: candidate '1': not an ASCII decimal number" in text, text


@pytest.mark.parametrize('cell', ['\u00a05', '5\u2028', '"5\n"', '\u30005'])
def test_only_ascii_spaces_surround_a_coordinate(tmp_path: Path, cell: str) -> None:
    text = refusal(tmp_path, f'id,x,y\n0,0,0\n0,{cell},1\n')
    assert re.search(r"c\.csv:[34]: candidate '0': not an ASCII decimal number", text), text
    path = tmp_path / 'spaced.csv'
    path.write_text('id,x,y\n0, 0 ,\t0\n0,  5\t,1\n')
    np.testing.assert_allclose(read_candidates(path)[1][0], [[0.0, 0.0], [5.0, 1.0]])


@pytest.mark.parametrize(
    ('rows', 'reason'),
    [
        ('0,5,1\n1,3,0\n0,6,1\n', 'a candidate needs at least two points, got 1'),
        ('0,5,1\n1,3,0\n1,3.0,0\n0,6,1\n1,3,0.0\n', 'zero length'),
    ],
    ids=['one point', 'zero length'],
)
def test_a_degenerate_candidate_is_refused_at_its_first_row(
    tmp_path: Path, rows: str, reason: str
) -> None:
    text = refusal(tmp_path, 'id,x,y\n' + rows)
    assert text.split('c.csv:', 1)[1].startswith(f"3: candidate '1': {reason}"), text


def test_the_nodes_limits_apply_row_by_row(tmp_path: Path) -> None:
    rows = ''.join(f'7,{k}.0,0\n' for k in range(6))
    text = refusal(tmp_path, rows, max_points_per_candidate=5)
    assert "c.csv:6: candidate '7': more than max_points_per_candidate 5" in text
    text = refusal(tmp_path, '1,0,0\n1,1,0\n2,0,0\n2,1,0\n', max_candidates=1)
    assert "c.csv:3: candidate '2': more than max_candidates 1" in text


def test_a_long_candidate_of_the_default_limits_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The default max_points_per_candidate (10,000) stops a 10^6-point candidate at its
    10,001st row, before its points are kept."""
    graph = write_row_graph(tmp_path / 'row.g2o')
    csv = tmp_path / 'long.csv'
    csv.write_text(''.join(f'0,4,{k * 1e-4:.4f}\n' for k in range(10_001)))
    assert main(['score', str(graph), '--candidates', str(csv)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "long.csv:10001: candidate '0': more than max_points_per_candidate 10000" in err


def test_long_offending_text_is_quoted_short(tmp_path: Path) -> None:
    text = refusal(tmp_path, '1,0,0\n1,' + '9' * 50_000 + 'x,0\n')
    assert len(text) < 200 + len(str(tmp_path)) and '...' in text
    quote = text.split('number: ', 1)[1]
    assert len(quote) <= QUOTED


def test_params_bounds_apply_to_the_graph_and_quote_the_limit_in_force(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    graph = write_row_graph(tmp_path / 'row.g2o')
    csv = tmp_path / 'c.csv'
    csv.write_text('0,4,0\n0,4,1\n')
    params = tmp_path / 'p.yaml'
    params.write_text('max_coordinate: 3\n')
    assert main(['score', str(graph), '--candidates', str(csv), '--params', str(params)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith('row.g2o:5: coordinate 4 exceeds max_coordinate 3 m'), err
    params.write_text('max_nodes: 3\n')
    assert main(['score', str(graph), '--candidates', str(csv), '--params', str(params)]) == 2
    assert capsys.readouterr().err.strip().endswith('row.g2o: 5 vertices, over max_nodes 3')


def test_a_header_does_not_change_the_answer(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    graph = write_row_graph(tmp_path / 'row.g2o')
    plain, headed = tmp_path / 'a.csv', tmp_path / 'b.csv'
    plain.write_text('0,4,0\n0,4,3\n1,4,0\n1,1,0.4\n')
    headed.write_text('id,x,y\n' + plain.read_text())
    results = []
    for csv in (plain, headed):
        assert main(['score', str(graph), '--candidates', str(csv), '--json']) == 0
        results.append(json.loads(capsys.readouterr().out)['candidates'])
    assert results[0] == results[1] and len(results[0]) == 2


def test_an_argument_of_many_digits_is_refused_quoted_short(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    graph = write_row_graph(tmp_path / 'row.g2o')
    assert main(['score', str(graph), '--random', '9' * 5000]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and len(err) < 250, err
    assert 'more than 30 digits' in err


def _score_command(tmp_path: Path) -> list[str]:
    graph = write_row_graph(tmp_path / 'row.g2o')
    csv = tmp_path / 'c.csv'
    csv.write_text('0,4,0\n0,4,3\n')
    return [sys.executable, '-m', 'graph_opt', 'score', str(graph), '--candidates', str(csv)]


def test_a_reader_that_goes_away_ends_the_command_silently(tmp_path: Path) -> None:
    command = _score_command(tmp_path)
    reader = subprocess.Popen(['true'], stdin=subprocess.PIPE)
    assert reader.stdin is not None
    reader.wait()  # gone before anything is written: the first write meets EPIPE
    done = subprocess.run(command, stdout=reader.stdin, stderr=subprocess.PIPE, cwd=REPO)
    reader.stdin.close()
    assert done.returncode == 2 and done.stderr == b'', done.stderr.decode()


@pytest.mark.skipif(not Path('/dev/full').exists(), reason='needs /dev/full')
@pytest.mark.parametrize('json_output', [False, True])
def test_a_full_output_is_one_line(tmp_path: Path, json_output: bool) -> None:
    command = _score_command(tmp_path) + (['--json'] if json_output else [])
    with open('/dev/full', 'w') as full:
        done = subprocess.run(command, stdout=full, stderr=subprocess.PIPE, cwd=REPO)
    err = done.stderr.decode().strip()
    assert done.returncode == 2
    assert err == 'graph_opt score: error: cannot write the output: No space left on device', err


def test_a_closed_output_is_one_line(tmp_path: Path) -> None:
    done = subprocess.run(
        _score_command(tmp_path), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=REPO,
        close_fds=True, preexec_fn=lambda: __import__('os').close(1),
    )  # fmt: skip
    err = done.stderr.decode().strip()
    assert done.returncode == 2 and err.endswith('cannot write the output: stdout is closed'), err


def test_a_degenerate_model_is_noted_in_score(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    graph = write_row_graph(tmp_path / 'row.g2o')
    csv = tmp_path / 'c.csv'
    csv.write_text('0,4,0\n0,4,3\n')
    params = tmp_path / 'p.yaml'
    params.write_text('odometry_information_se2: [0.0, 0.0, 0.0]\nloop_closure_radius: 0.0\n')
    argv = ['score', str(graph), '--candidates', str(csv), '--params', str(params), '--json']
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert len(report['notes']) == 1 and 'zero D weight' in report['notes'][0], report['notes']


def test_random_candidates_keep_to_max_candidates(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    graph = write_row_graph(tmp_path / 'row.g2o')
    assert main(['score', str(graph), '--random', '101']) == 2
    assert capsys.readouterr().err.strip().endswith('--random 101: over max_candidates 100')


def test_graph_information_beside_the_models_beyond_trust_names_the_graph(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    graph = write_row_graph(tmp_path / 'faint.g2o')
    graph.write_text(
        graph.read_text().replace('11.11 -3.0 0.0 6.25 0.0 250.0', '1e-30 0 0 1e-30 0 1e-30')
    )
    assert main(['score', str(graph), '--random', '2']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f'graph_opt score: error: {graph}: edge weights')
    assert 'span a ratio' in err[0]
