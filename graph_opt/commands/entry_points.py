"""Command line: ``python -m graph_opt <command>`` and the console scripts, thin over the library.

Each command lives in its own module of :mod:`graph_opt.commands` with an ``add_*_parser``
function; :func:`build_parser` builds only the chosen command's options, so only its modules are
imported (``python -m graph_opt --help`` imports neither numpy nor scipy). Known errors
(:class:`~graph_opt.core.base.errors.GraphOptError`) print as one line on stderr and exit with code
2; anything else keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from graph_opt.commands.arguments import (
    OneLineParser,
)
from graph_opt.commands.common import COMMANDS, EXIT_INPUT_ERROR
from graph_opt.core.base.errors import GraphOptError

if TYPE_CHECKING:
    pass


#: The module of :mod:`graph_opt.commands` and the function that adds each command's options.
_PARSERS = {
    'criteria': ('criteria', 'add_criteria_parser'),
    'experiment': ('experiment', 'add_experiment_parser'),
    'paper-table': ('paper_table', 'add_paper_table_parser'),
    'agreement': ('agreement', 'add_agreement_parser'),
    'replay': ('replay', 'add_replay_parser'),
    'paper-figures': ('paper_figures', 'add_paper_figures_parser'),
    'score': ('score', 'add_score_parser'),
    'simulate': ('simulate', 'add_simulate_parser'),
    'demo': ('demo', 'add_demo_parser'),
    'explore-demo': ('explore_demo', 'add_explore_demo_parser'),
}


def _add_command_parser(
    sub: argparse._SubParsersAction[argparse.ArgumentParser], command: str
) -> None:
    """Import the command's module and add its options (the only import of that module)."""
    module, function = _PARSERS[command]
    getattr(importlib.import_module(f'graph_opt.commands.{module}'), function)(sub)


def build_parser(commands: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser of ``python -m graph_opt``.

    Parameters
    ----------
    commands
        Commands whose options are built (importing their modules); the others appear with
        their help line only. ``None``: all.
    """
    parser = OneLineParser(
        prog='graph_opt', description='Optimality criteria of pose graphs and their Laplacians.'
    )
    sub = parser.add_subparsers(dest='command', required=True)
    for name, text in COMMANDS.items():
        if commands is not None and name not in commands:
            sub.add_parser(name, help=text)
        else:
            _add_command_parser(sub, name)
    return parser


def _chosen_command(argv: Sequence[str]) -> list[str]:
    """The command named by ``argv`` (its first word not starting with ``-``), if any."""
    for word in argv:
        if not word.startswith('-'):
            return [word] if word in COMMANDS else []
    return []


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m graph_opt``: its exit code.

    0 on success; 2 for a bad argument (argparse's one line naming the option, raised while
    parsing, before any work) or a :class:`~graph_opt.core.base.errors.GraphOptError` (one line
    naming the file and line, the option or the parameter). Anything else keeps its traceback.
    """
    words = sys.argv[1:] if argv is None else list(argv)
    try:
        args = build_parser(_chosen_command(words)).parse_args(words)
    except SystemExit as exc:  # argparse: --help (0) or a bad argument (2), already printed
        return exc.code if isinstance(exc.code, int) else EXIT_INPUT_ERROR
    try:
        return int(args.run(args))
    except GraphOptError as exc:
        print(f'graph_opt {args.command}: error: {exc}', file=sys.stderr)
        return EXIT_INPUT_ERROR


def _main_with(command: str) -> int:
    return main([command, *sys.argv[1:]])


def criteria_main() -> int:
    """Entry point of the ``criteria`` executable (``ros2 run graph_opt criteria``)."""
    return _main_with('criteria')


def experiment_main() -> int:
    """Entry point of the ``experiment`` executable (``ros2 run graph_opt experiment``)."""
    return _main_with('experiment')


def replay_main() -> int:
    """Entry point of the ``replay`` executable (``ros2 run graph_opt replay``)."""
    return _main_with('replay')
