"""``python -m graph_opt simulate``: JSON contracts of both tasks, one strategy, plots, bad
input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from graph_opt.commands.entry_points import main

STRATEGIES = {'fim', 'laplacian', 'nearest', 'random'}
CRITERIA = {'T', 'D', 'A', 'E', 'Etilde'}


def write_world(tmp_path: Path) -> Path:
    """Two laps of a 4 m square corridor, 1 m steps, with loop closures between the laps (1 m
    apart sideways, inside the node's default 2 m loop-closure radius), as g2o."""
    poses: list[tuple[float, float, float]] = []
    for lap in range(2):
        for side, (dx, dy) in enumerate([(1, 0), (0, 1), (-1, 0), (0, -1)]):
            cx, cy = [(0, 0), (4, 0), (4, 4), (0, 4)][side]
            for step in range(4):
                poses.append((cx + dx * step, cy + dy * step + lap, math.atan2(dy, dx)))
    edges = [(i, i + 1) for i in range(len(poses) - 1)] + [(i, i + 16) for i in range(0, 16, 3)]
    lines = [f'VERTEX_SE2 {i} {x} {y} {t}' for i, (x, y, t) in enumerate(poses)]
    rng = np.random.default_rng(1)
    for i, j in edges:
        a = rng.normal(size=(3, 3))
        info = a @ a.T + np.diag([20.0, 20.0, 200.0])
        upper = ' '.join(f'{info[r, c]:.6f}' for r in range(3) for c in range(r, 3))
        lines.append(f'EDGE_SE2 {i} {j} 0 0 0 {upper}')
    path = tmp_path / 'laps.g2o'
    path.write_text('\n'.join(lines) + '\n')
    return path


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, object]:
    """``simulate --task revisit`` (unless ``argv`` names a task) as JSON."""
    task = [] if '--task' in argv else ['--task', 'revisit']
    assert main(['simulate', *argv, *task, '--json']) == 0
    return json.loads(capsys.readouterr().out)


def test_explore_is_the_default_and_its_json_contract(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plots = tmp_path / 'plots'
    world = str(write_world(tmp_path))
    argv = ['simulate', world, '--noise', '--seeds', '2', '--seed', '5', '--json']
    assert main([*argv, '--plot', str(plots)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {'strategies', 'decision_agreement', 'seeds'}
    assert out['seeds'] == [5, 6]
    strategies = out['strategies']
    assert isinstance(strategies, dict) and set(strategies) == STRATEGIES
    for entry in strategies.values():
        assert set(entry) == {
            'coverage',
            'distance',
            'decisions',
            'final',
            'map_error',
            'seconds_deciding',
        }
        assert entry['coverage'] == 1.0 and entry['decisions'] >= 1
        assert set(entry['final']) == {'Etilde', 'T', 'D', 'E'}
        for metric in ('ate_rmse', 'rpe_rmse'):
            summary = entry['map_error'][metric]
            assert set(summary) == {'mean', 'std'} and summary['mean'] > 0
    pngs = sorted(p.name for p in plots.glob('*.png'))
    assert pngs == ['laps_ate.png', 'laps_explore_routes.png']
    # Without --noise: no map error, no seeds; the routes are the same.
    assert main(['simulate', world, '--seed', '5', '--json', '--final-criteria', 'D,A']) == 0
    quiet = json.loads(capsys.readouterr().out)
    assert quiet['seeds'] == []
    for name, entry in quiet['strategies'].items():
        assert entry['map_error'] is None and set(entry['final']) == {'D', 'A'}
        assert entry['distance'] == strategies[name]['distance']


def test_explore_normalised_d_and_text_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    world = str(write_world(tmp_path))
    assert main(['simulate', world, '--utility', 'normalised_d', '--budget', '6']) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == "laps: explore; final criteria of the built graph's FIM Y, map error [m]"
    assert lines[1].startswith('strategy | decisions | distance [m] | coverage')
    rows = [line.split(' | ') for line in lines[2:6]]
    assert [row[0] for row in rows] == ['fim', 'laplacian', 'nearest', 'random']
    # A 6 m budget ends the runs before the 31 places of the two laps are mapped.
    assert all(float(row[3]) < 1.0 for row in rows)


def test_simulate_json_contract(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = run_json(capsys, str(write_world(tmp_path)), '--decisions', '4', '--budget', '5')
    assert set(out) == {'strategies', 'decision_agreement'}
    strategies = out['strategies']
    assert isinstance(strategies, dict) and set(strategies) == STRATEGIES
    for entry in strategies.values():
        assert {'decisions', 'distance', 'final', 'seconds_deciding'} <= set(entry)
        assert entry['decisions'] == 4
        assert entry['distance'] > 0 and entry['seconds_deciding'] >= 0
        final = entry['final']
        assert set(final) == CRITERIA and all(v > 0 for v in final.values())
    agreement = out['decision_agreement']
    assert isinstance(agreement, float) and 0.0 <= agreement <= 1.0


def test_simulate_is_deterministic_for_a_seed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    world = str(write_world(tmp_path))
    runs = [run_json(capsys, world, '--decisions', '5', '--seed', '3') for _ in range(2)]
    for out in runs:
        strategies = out['strategies']
        assert isinstance(strategies, dict)
        for entry in strategies.values():
            entry.pop('seconds_deciding')
    assert runs[0] == runs[1]


def test_one_strategy_and_its_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plots = tmp_path / 'plots'
    out = run_json(
        capsys, str(write_world(tmp_path)), '--strategy', 'nearest', '--plot', str(plots)
    )
    strategies = out['strategies']
    assert isinstance(strategies, dict) and set(strategies) == {'nearest'}
    assert out['decision_agreement'] is None
    pngs = sorted(p.name for p in plots.glob('*.png'))
    assert pngs == ['laps_criteria.png', 'laps_routes.png']
    assert all((plots / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' for name in pngs)


def test_params_file_changes_the_scoring(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    world = str(write_world(tmp_path))
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    criteria: [T]\n')
    out = run_json(capsys, world, '--strategy', 'laplacian', '--params', str(params))
    # T of L_gamma is T of Y exactly, so laplacian always picks what fim would.
    assert out['decision_agreement'] == 1.0


def test_text_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ['simulate', str(write_world(tmp_path)), '--task', 'revisit', '--decisions', '2']
    assert main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[1].startswith('strategy | decisions | distance [m] | places')
    assert [line.split(' | ')[0] for line in lines[2:6]] == [
        'fim',
        'laplacian',
        'nearest',
        'random',
    ]
    assert lines[-1].startswith('decision agreement')


@pytest.mark.parametrize(
    ('extra', 'needle'),
    [
        (['--task', 'revisit', '--decisions', '-1'], 'argument --decisions: -1 is below 0'),
        (
            ['--task', 'revisit', '--budget', '0'],
            "argument --budget: '0' is not a positive finite number",
        ),
        (['--task', 'revisit', '--noise'], '--noise needs --task explore'),
        (['--budget', '0'], "argument --budget: '0' is not a positive finite number"),
        (['--leg-budget', 'nan'], "argument --leg-budget: 'nan' is not a positive finite number"),
        (['--frontiers', '-1'], 'argument --frontiers: -1 is below 0'),
        (['--noise', '--seeds', '0'], 'argument --seeds: 0 is below 1'),
        (['--final-criteria', 'D,Q'], "--final-criteria: unknown criterion 'Q'"),
        (['--decisions', '20'], '--decisions applies to --task revisit; --task explore decides'),
        (['--params', 'missing.yaml'], 'missing.yaml: cannot read'),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], needle: str
) -> None:
    assert main(['simulate', str(write_world(tmp_path)), *extra]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count('\n') == 1 and 'Traceback' not in err


def test_simulate_runs_as_a_module(tmp_path: Path) -> None:
    done = subprocess.run(
        [
            sys.executable,
            '-m',
            'graph_opt',
            'simulate',
            str(write_world(tmp_path)),
            '--task',
            'revisit',
            '--json',
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    assert set(json.loads(done.stdout)['strategies']) == STRATEGIES


def test_a_graph_too_small_is_refused_naming_its_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from command_line import one_error_line

    single = tmp_path / 'single.g2o'
    single.write_text('VERTEX_SE2 0 0 0 0\n')
    line = one_error_line(capsys, ['simulate', str(single)], 'graph_opt simulate: error: ')
    assert f'{single}: simulate needs at least 2 vertices, got 1' in line
    line = one_error_line(capsys, ['agreement', str(single)], 'graph_opt agreement: error: ')
    assert f'{single}: agreement needs edges' in line
    # experiment evaluates no step: no time reduction is made of its set-up times.
    assert main(['experiment', str(single)]) == 0
    row = capsys.readouterr().out.splitlines()[1].split(' | ')
    assert row[:3] == ['single', '1', '0'] and row[11] == '-'
    assert main(['paper-table', 'NOSUCH']) == 2
    assert '(have: CSAIL, INTEL, MITb, garage)' in capsys.readouterr().err


def test_explore_refuses_a_world_it_cannot_cover(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A world whose roads leave it in pieces cannot be explored to full coverage: one line
    naming the file, exit 2 (it ended quietly at the start's piece); revisit still runs."""
    lines = write_world(tmp_path).read_text().splitlines()
    cut = tmp_path / 'pieces.g2o'
    # keep the 32 vertices and the odometry edges of the first 10 places only
    cut.write_text('\n'.join(lines[:32] + lines[32:41]) + '\n')
    assert main(['simulate', str(cut)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1, err
    assert f'{cut}: the world is not connected (its roads leave 23 components)' in err, err
    assert main(['simulate', str(cut), '--task', 'revisit', '--decisions', '2']) == 0
