"""The command line: JSON contracts, exit codes, plots (in-process and as executables)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

import graph_opt
from graph_opt.commands.entry_points import main

DATA = Path(graph_opt.__file__).parent / 'data'
KEYS = {'T', 'D', 'A', 'E', 'Etilde'}


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, object]:
    assert main([*argv, '--json']) == 0
    return json.loads(capsys.readouterr().out)


def test_criteria_json_contract(capsys: pytest.CaptureFixture[str]) -> None:
    out = run_json(capsys, 'criteria', str(DATA / 'tinyGrid3D.g2o'))
    assert {
        'nodes',
        'edges',
        'dim',
        'anchor',
        'frame',
        'fim',
        'laplacian',
        'bounds',
        'seconds',
    } <= set(out)
    assert (out['nodes'], out['edges'], out['dim'], out['anchor']) == (9, 11, 6, 0)
    assert out['frame'] == 'local'
    fim, lap, bounds = out['fim'], out['laplacian'], out['bounds']
    assert isinstance(fim, dict) and isinstance(lap, dict) and isinstance(bounds, dict)
    assert set(fim) == set(lap) == set(bounds) == KEYS
    assert math.isclose(fim['T'], lap['T'], rel_tol=1e-12)
    for key in KEYS:
        lo, hi = bounds[key]
        assert lo * (1 - 1e-9) <= fim[key] <= hi * (1 + 1e-9)
    assert set(out['seconds']) == {'fim', 'laplacian'}


def test_criteria_methods_agree(capsys: pytest.CaptureFixture[str]) -> None:
    path = str(DATA / 'smallGrid3D.g2o')
    sparse = run_json(capsys, 'criteria', path, '--frame', 'adjoint')['fim']
    dense = run_json(capsys, 'criteria', path, '--frame', 'adjoint', '--method', 'dense')['fim']
    assert isinstance(sparse, dict) and isinstance(dense, dict)
    for key in KEYS:
        assert math.isclose(sparse[key], dense[key], rel_tol=1e-8)


def test_experiment_json_contract(capsys: pytest.CaptureFixture[str]) -> None:
    out = run_json(capsys, 'experiment', str(DATA / 'tinyGrid3D.g2o'), '--every', '3')
    assert {
        'nodes',
        'edges',
        'avg_degree',
        'steps',
        'median_error_pct',
        'seconds',
        'time_reduction_pct',
    } <= set(out)
    steps = out['steps']
    assert isinstance(steps, list)
    assert [s['nodes'] for s in steps] == [2, 5, 8, 9]
    errors = out['median_error_pct']
    assert isinstance(errors, dict) and set(errors) == KEYS
    assert errors['T'] < 1e-9
    # every step says what the growth's self-checks found, as criteria does
    for step in steps:
        assert set(step['accuracy']) == {'certified', 'notes', 'rebuilt', 'probe'}
        assert step['accuracy']['certified'] is True and step['accuracy']['probe'] < 1e-10
    assert out['accuracy'] == {'certified': True, 'uncertified_steps': [], 'rebuilds': 0}
    seconds = out['seconds']
    assert isinstance(seconds, dict) and {'fim_checks', 'laplacian_checks'} <= set(seconds)


def test_experiment_laplacian_only_and_plots(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = run_json(
        capsys,
        'experiment',
        str(DATA / 'tinyGrid3D.g2o'),
        '--laplacian-only',
        '--plot',
        str(tmp_path),
    )
    steps = out['steps']
    assert isinstance(steps, list) and all(s['fim'] is None for s in steps)
    assert out['time_reduction_pct'] is None
    pngs = sorted(p.name for p in tmp_path.glob('*.png'))
    assert pngs == ['tinyGrid3D_criteria.png', 'tinyGrid3D_time.png']
    assert all((tmp_path / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' for name in pngs)


def test_table_row_text(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['experiment', str(DATA / 'tinyGrid3D.g2o')]) == 0
    header, row, accuracy = capsys.readouterr().out.strip().splitlines()
    assert header.startswith('dataset | n | m | d')
    assert row.startswith('tinyGrid3D | 9 | 11 |')
    assert accuracy.startswith('accuracy: every evaluated step certified (self-checks ')


def test_accuracy_line_names_the_uncertified_steps() -> None:
    from graph_opt.commands.experiment import accuracy_line
    from graph_opt.core.growth.experiment import ExperimentResult, ExperimentStep
    from graph_opt.core.growth.growth_checks import StepAccuracy

    good = ExperimentStep(2, 1, None, {}, accuracy=StepAccuracy(rebuilt=['Y: inverse: ...']))
    bad = ExperimentStep(3, 2, None, {}, accuracy=StepAccuracy(['Y: E: did not converge']))
    result = ExperimentResult(3, 2, [good, bad], {'laplacian': 1.0})
    line = accuracy_line(result)
    assert line.startswith('accuracy NOT certified at 1 of 2 evaluated steps (first n=3: ')
    assert 'Y: E: did not converge' in line and '1 rebuild(s)' in line
    assert result.as_json()['accuracy'] == {
        'certified': False,
        'uncertified_steps': [3],
        'rebuilds': 1,
    }


@pytest.mark.parametrize(
    ('text', 'needle'),
    [
        ('EDGE_SE2 0 1 a\n', 'bad.g2o:1: EDGE_SE2 needs 11 fields, got 3'),
        ('VERTEX_SE2 0 0 0 0\nFOO 1\n', "bad.g2o:2: unknown tag 'FOO'"),
        ('', 'bad.g2o: no vertices and no edges'),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, needle: str
) -> None:
    bad = tmp_path / 'bad.g2o'
    bad.write_text(text)
    assert main(['criteria', str(bad)]) == 2
    err = capsys.readouterr().err
    assert needle in err
    assert err.count('\n') == 1 and 'Traceback' not in err


def test_missing_file_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['experiment', str(tmp_path / 'nope.g2o')]) == 2
    assert 'nope.g2o: cannot read' in capsys.readouterr().err


def test_module_and_executables_run(tmp_path: Path) -> None:
    bad = tmp_path / 'bad.g2o'
    bad.write_text('VERTEX_SE2 0 0 0 nan\n')
    module = subprocess.run(
        [sys.executable, '-m', 'graph_opt', 'criteria', str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert module.returncode == 2
    assert "bad.g2o:1: 'nan' is not finite" in module.stderr
    exe = Path(sys.executable).parent / 'criteria'
    assert exe.exists(), 'scripts/setup.sh puts the console scripts next to the venv python'
    good = subprocess.run(
        [str(exe), str(DATA / 'tinyGrid3D.g2o'), '--json'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert good.returncode == 0, good.stderr
    assert json.loads(good.stdout)['nodes'] == 9


def test_experiment_constant_information_json_and_no_progress_bar(
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = run_json(
        capsys,
        'experiment',
        str(DATA / 'MITb.g2o'),
        '--information',
        'constant',
        '--until-first-loop',
        '--every',
        '5',
    )
    assert out['information'] == 'constant' and out['weights'] == 'p'
    trend, errors, constants = (
        out['trend_agreement'],
        out['max_relative_error'],
        out['proportionality'],
    )
    assert isinstance(trend, dict) and isinstance(errors, dict) and isinstance(constants, dict)
    assert set(trend) == set(errors) == set(constants) == KEYS
    assert all(v <= 1e-10 for v in errors.values())
    assert constants['Etilde'] == 250.0
    assert capsys.readouterr().err == ''


def test_experiment_inf_weights_table_has_trend_column(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['experiment', str(DATA / 'tinyGrid3D.g2o'), '--weights', 'inf']) == 0
    header, row = capsys.readouterr().out.splitlines()[:2]
    assert header.endswith('trend Ẽ/T/D/A/E') and len(row.split(' | ')) == 13


TWO_PARTS = (
    'VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 5 0 0\nVERTEX_SE2 3 6 0 0\n'
    'VERTEX_SE2 4 9 0 0\n'
    'EDGE_SE2 0 1 1 0 0 10 0 0 10 0 100\nEDGE_SE2 2 3 1 0 0 10 0 0 10 0 100\n'
    'EDGE_SE2 3 4 1 0 0 10 0 0 10 0 100\n'
)


@pytest.mark.parametrize('spectrum', ['anchored', 'nonzero'])
@pytest.mark.parametrize('method', ['sparse', 'dense'])
def test_criteria_of_a_disconnected_graph_say_why_they_are_zero(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], spectrum: str, method: str
) -> None:
    """Two parts, no edge between them: D, A and E of Y and L_gamma are 0, and both the note
    (worded as ``score`` words it, one function) and the accuracy line say why."""
    from graph_opt.core.base.kiefer import Criterion
    from graph_opt.core.criteria.analysis import ZERO_WHEN_DISCONNECTED, disconnected_note

    path = tmp_path / 'two_parts.g2o'
    path.write_text(TWO_PARTS, encoding='utf-8')
    argv = ['criteria', str(path), '--spectrum', spectrum, '--method', method]
    out = run_json(capsys, *argv)
    expected = disconnected_note(2, ZERO_WHEN_DISCONNECTED, ['Y', 'L_gamma'])
    assert out['notes'] == [expected]
    assert out['zero'] == ['D, A and E of Y and L_gamma: 0: the graph is disconnected']
    for matrix in ('fim', 'laplacian'):
        values = out[matrix]
        assert isinstance(values, dict)
        assert [values[c.value] for c in ZERO_WHEN_DISCONNECTED] == [0.0, 0.0, 0.0]
        assert values[Criterion.T.value] > 0.0
    assert main(argv) == 0
    text = capsys.readouterr().out.splitlines()
    assert f'note: {expected}' in text
    assert 'leave 2 components' in expected
    accuracy = [line for line in text if line.startswith('accuracy')]
    assert len(accuracy) == 1
    assert accuracy[0].endswith('; D, A and E of Y and L_gamma: 0: the graph is disconnected')


def test_experiment_refuses_a_graph_that_stays_in_pieces(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Its last steps would be rebuilt from scratch each (quadratic) with D, A and E 0 on
    both sides: one line, exit 2, before any step."""
    path = tmp_path / 'two_parts.g2o'
    path.write_text(TWO_PARTS, encoding='utf-8')
    assert main(['experiment', str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'leave 2 components' in err[0] and 'two_parts.g2o' in err[0]


def test_score_words_a_disconnected_graph_as_criteria_does(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from graph_opt.core.base.kiefer import Criterion
    from graph_opt.core.criteria.analysis import disconnected_note

    path = tmp_path / 'two_parts.g2o'
    path.write_text(TWO_PARTS, encoding='utf-8')
    out = run_json(capsys, 'score', str(path), '--random', '3', '--criteria', 'D')
    notes = out['notes']
    assert isinstance(notes, list)
    shared = disconnected_note(2, [Criterion.D], ['L_gamma'], [Criterion.D])
    assert any(note.startswith(shared) for note in notes), notes


def test_a_connected_graph_with_a_zero_weight_edge_says_which_criteria_are_zero(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The second edge observes no rotation: Y is singular (vertex 2's heading unobserved)
    and the D, A and E weights of that edge are 0; each zero is named, none certified
    silently."""
    path = tmp_path / 'no_rotation.g2o'
    path.write_text(
        'VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\n'
        'EDGE_SE2 0 1 1 0 0 10 0 0 10 0 100\nEDGE_SE2 1 2 1 0 0 10 0 0 10 0 0\n',
        encoding='utf-8',
    )
    out = run_json(capsys, 'criteria', str(path))
    assert out['zero'] == [
        'D, A and E of Y: 0: Y is singular (edge blocks not definite)',
        'D, A and E of L_gamma: 0: the graph is disconnected under its D, A and E weights',
    ]
    notes = out['notes']
    assert isinstance(notes, list) and len(notes) == 2
    assert 'leave 2 components' in notes[1]


def test_paper_figures_refuses_an_unknown_figure_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--figures fig9`` is one line naming the option and the choices, exit 2, no file."""
    out = tmp_path / 'figs'
    assert main(['paper-figures', str(out), '--figures', 'fig3c', 'fig9']) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "argument --figures: invalid choice: 'fig9'" in err and 'fig4a' in err, err
    assert not out.exists() or not any(out.iterdir())


def test_paper_figures_time_panel_names_select_their_figure(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--figures fig2b`` draws Fig. 2 (fig2a and its time panel fig2b), as fig2a does."""
    from graph_opt.commands import paper_figures as command

    ran: list[str] = []
    monkeypatch.setattr(command, 'figure_experiment', lambda spec, every, bar: spec.name)

    def plot(spec: object, result: str, directory: Path) -> list[Path]:
        ran.append(result)
        return []

    monkeypatch.setattr(command, 'plot_figure', plot)
    assert main(['paper-figures', str(tmp_path), '--figures', 'fig2b', 'fig3c']) == 0
    assert ran == ['fig2a', 'fig3c']


@pytest.mark.parametrize(
    ('words', 'said'),
    [
        (
            ['--explorer-param', 'nosuch:=3'],
            "argument --explorer-param: unknown explorer parameter 'nosuch'",
        ),
        (['--explorer-param', 'bogus'], "argument --explorer-param: 'bogus' is not NAME:=VALUE"),
        (['--odometry-sigma', '-1', '0.001'], "argument --odometry-sigma: '-1' is not a positive"),
    ],
)
def test_explore_demo_refuses_bad_options_before_any_run(
    capsys: pytest.CaptureFixture[str], words: list[str], said: str
) -> None:
    """An explorer parameter the explorer does not declare (which it would ignore) or a
    non-positive odometry noise is one line naming the option, exit 2, before any process."""
    map_yaml = Path(graph_opt.__file__).parent / 'data' / 'maps' / 'rooms_20m.yaml'
    assert main(['explore-demo', '--map', str(map_yaml), *words]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and said in err, err


def test_explore_demo_report_prints_the_start_as_the_progress_line_does(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The report's first line gives the start to the centimetre, not a list's float repr."""
    from graph_opt.commands.explore_demo import print_explore_report

    summary = {'mean': 1.0, 'std': 0.0, 'min': 1.0, 'max': 1.0}
    error = {'mean': 0.01, 'std': 0.0}
    run = {'milestones': {'0.5': {'distance': 1.0, 'time': 2.0}, '0.95': None}, 'ended': 'done'}
    rule = dict.fromkeys(('coverage', 'coverage_map_frame', 'distance', 'time', 'decisions'))
    rule = {name: summary for name in rule}
    rule.update(map_error={'ate_rmse': error, 'rpe_rmse': error}, runs=[run])
    payload = {'map': 'm.yaml', 'start': [3.1500000000000004, 0.1 + 0.2], 'reachable_area': 9.0}
    print_explore_report({**payload, 'rules': {'baseline': rule}})
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == 'm.yaml: start 3.15 0.30, reachable free area 9.0 m²'
    assert lines[-1].strip() == 'baseline: 50%: 1 m / 2 s, 95%: -; ended: done'
