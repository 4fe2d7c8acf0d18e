"""Start-up: ``--help`` imports no numerical library; each command builds only its options."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from graph_opt.commands.entry_points import COMMANDS, build_parser, main

HEAVY = ('numpy', 'scipy', 'matplotlib', 'rclpy', 'rosbags', 'tqdm', 'threadpoolctl')


def _modules_after(argv: list[str]) -> set[str]:
    """Top-level modules imported by ``main(argv)`` in a fresh interpreter."""
    code = (
        'import json, sys\n'
        'from graph_opt.commands.entry_points import main\n'
        'try:\n'
        f'    main({argv!r})\n'
        'except SystemExit:\n'
        '    pass\n'
        'sys.stdout = sys.__stderr__\n'
        'print(json.dumps(sorted({m.split(".")[0] for m in sys.modules})), file=sys.__stdout__)\n'
    )
    out = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, check=True, timeout=120
    )
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def test_help_imports_no_numerical_library() -> None:
    loaded = _modules_after(['--help'])
    assert not loaded.intersection(HEAVY), loaded.intersection(HEAVY)


def test_criteria_help_leaves_scoring_and_plotting_alone() -> None:
    loaded = _modules_after(['criteria', '--help'])
    assert 'graph_opt' in loaded
    assert not loaded.intersection({'matplotlib', 'rclpy', 'rosbags'})


def test_every_command_is_listed_with_its_own_help_line() -> None:
    """The import-free listing says what each command's own parser says."""
    full = build_parser()
    actions = [a for a in full._actions if a.dest == 'command']
    listed = {c.dest: c.help for c in actions[0]._choices_actions}
    assert listed == COMMANDS


def test_unknown_command_and_no_command_fail_as_argparse_does(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Exit code 2 with argparse's one line; ``-h`` before any command still lists them."""
    assert main(['no-such-command']) == 2
    assert 'invalid choice' in capsys.readouterr().err
    assert main([]) == 2
    # Options before the command do not hide it.
    assert main(['-h']) == 0
    assert 'paper-table' in capsys.readouterr().out
