"""The commands that read g2o: FIX anchors, --repair-information, one warning, repaired_edges."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import graph_opt
from graph_opt.commands.entry_points import main
from graph_opt.core.graph.io import read_g2o

DATA = Path(graph_opt.__file__).parent / 'data'
#: An SE(3) information matrix with eigenvalues from -6e6 to 4e6 (upper triangle, 21 entries).
_Q, _ = np.linalg.qr(np.random.default_rng(5).normal(size=(6, 6)))
_INDEFINITE = _Q @ np.diag([-6e6, -1.0, 10.0, 100.0, 1e3, 4e6]) @ _Q.T
INDEFINITE_SE3 = ' '.join(repr(float(v)) for v in _INDEFINITE[np.triu_indices(6)])


def indefinite_grid(tmp_path: Path, edges: tuple[int, ...]) -> Path:
    """tinyGrid3D with the information of the given edge lines (0-based) made indefinite."""
    lines, count = [], 0
    for raw in (DATA / 'tinyGrid3D.g2o').read_text(encoding='utf-8').splitlines():
        if raw.startswith('EDGE'):
            if count in edges:
                raw = ' '.join(raw.split()[:10]) + ' ' + INDEFINITE_SE3
            count += 1
        lines.append(raw)
    path = tmp_path / 'indefinite.g2o'
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


@pytest.mark.parametrize(
    'argv',
    [
        ['criteria'],
        ['experiment', '--every', '4'],
        ['agreement', '--batches', '2', '--candidates', '3'],
        ['score', '--random', '3'],
    ],
    ids=lambda argv: argv[0],
)
def test_repair_information_flag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    path = indefinite_grid(tmp_path, (2, 5, 7))
    command, *options = argv
    assert main([command, str(path), *options, '--json']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'not positive semi-definite (eigenvalue -6e+06)' in err[0]
    assert f'{path}:' in err[0]
    assert main([command, str(path), *options, '--json', '--repair-information']) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out['repaired_edges'] == 3
    warnings = captured.err.strip().splitlines()
    assert len(warnings) == 1
    assert 'information of 3 edges' in warnings[0] and 'smallest eigenvalue -6e+06' in warnings[0]
    assert main([command, str(DATA / 'tinyGrid3D.g2o'), *options, '--json']) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)['repaired_edges'] == 0 and captured.err == ''


def test_criteria_reports_the_fixed_vertex_as_anchor(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / 'fixed.g2o'
    text = (DATA / 'tinyGrid3D.g2o').read_text(encoding='utf-8')
    path.write_text('\ufeff' + text + 'FIX 4  # the middle of the grid\nFIX 6\n', 'utf-8')
    assert read_g2o(path).anchor_id == 4
    assert main(['criteria', str(path), '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['anchor'] == 4
    assert main(['criteria', str(path)]) == 0
    assert ' anchor=4 ' in capsys.readouterr().out


def test_quaternions_off_unit_norm_are_normalised_with_one_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A vertex quaternion of norm 2 and an edge's of norm 0.5 are normalised (the graph is
    the unit-quaternion one) and said so once, naming the first line; printed rounding of a
    unit quaternion (1e-6) is not."""
    from graph_opt.core.graph.io import read_g2o_file

    lines = (DATA / 'tinyGrid3D.g2o').read_text(encoding='utf-8').splitlines()
    vertex = next(k for k, line in enumerate(lines) if line.startswith('VERTEX'))
    edge = next(k for k, line in enumerate(lines) if line.startswith('EDGE'))
    scaled = list(lines)
    fields = scaled[vertex].split()
    fields[5:9] = [repr(2.0 * float(v)) for v in fields[5:9]]
    scaled[vertex] = ' '.join(fields)
    fields = scaled[edge].split()
    fields[6:10] = [repr(0.5 * float(v)) for v in fields[6:10]]
    scaled[edge] = ' '.join(fields)
    rounded = list(lines)
    fields = rounded[edge].split()
    fields[6:10] = [f'{float(v) * (1 + 1e-6):.9f}' for v in fields[6:10]]
    rounded[edge] = ' '.join(fields)
    paths = {}
    for name, text in (('scaled', scaled), ('rounded', rounded)):
        paths[name] = tmp_path / f'{name}.g2o'
        paths[name].write_text('\n'.join(text) + '\n', encoding='utf-8')
    read = read_g2o_file(paths['scaled'])
    assert read.normalised_lines == (vertex + 1, edge + 1)
    assert read.quaternion_norms == pytest.approx((0.5, 2.0))
    original = read_g2o(DATA / 'tinyGrid3D.g2o')
    assert read.graph.poses is not None and original.poses is not None
    np.testing.assert_allclose(read.graph.poses, original.poses, atol=1e-12)
    assert main(['criteria', str(paths['scaled']), '--json']) == 0
    warnings = capsys.readouterr().err.strip().splitlines()
    assert len(warnings) == 1
    assert f'{paths["scaled"]}: 2 quaternions are not of unit norm' in warnings[0]
    assert f'first on line {vertex + 1}' in warnings[0] and warnings[0].endswith('normalised')
    assert read_g2o_file(paths['rounded']).normalised_lines == ()
    assert main(['criteria', str(paths['rounded']), '--json']) == 0
    assert capsys.readouterr().err == ''
