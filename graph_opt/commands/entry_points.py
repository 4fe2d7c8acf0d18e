"""Command line: ``python -m graph_opt <command>`` and the console scripts, thin over the library.

Each command lives in its own module of :mod:`graph_opt.commands` with an ``add_*_parser``
function; :func:`build_parser` builds only the chosen command's options, so only its modules are
imported (``python -m graph_opt --help`` imports neither numpy nor scipy). Known errors
(:class:`~graph_opt.core.base.errors.GraphOptError`) print as one line on stderr and exit with code
2; anything else keeps its traceback.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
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
    naming the file and line, the option or the parameter), or when the output cannot be
    written: silently when its reader went away (``| head``, ``| true``: EPIPE), else one line
    (``> /dev/full``: ENOSPC; stdout closed). Anything else keeps its traceback.
    """
    words = sys.argv[1:] if argv is None else list(argv)
    command = 'graph_opt'
    try:
        try:
            args = build_parser(_chosen_command(words)).parse_args(words)
        except SystemExit as exc:  # argparse: --help (0) or a bad argument (2), already printed
            _flush_stdout()
            return exc.code if isinstance(exc.code, int) else EXIT_INPUT_ERROR
        command = f'graph_opt {args.command}'
        if sys.stdout is None:  # started with its standard output closed (`>&-`)
            print(f'{command}: error: cannot write the output: stdout is closed', file=sys.stderr)
            return EXIT_INPUT_ERROR
        try:
            code = int(args.run(args))
            _flush_stdout()
            return code
        except GraphOptError as exc:
            prefix = f'{command}: error: '
            print(prefix + one_line(str(exc), 400 - len(prefix)), file=sys.stderr)
            return EXIT_INPUT_ERROR
    except BrokenPipeError:
        # The reader went away (`| head`, `| true`): stop quietly, as Python's documentation
        # of SIGPIPE recommends; later writes (the interpreter's last flush) go nowhere.
        _discard_stdout()
        return EXIT_INPUT_ERROR
    except OSError as exc:
        if exc.errno not in _FULL:
            if exc.filename is None:
                raise
            # a path given on the command line that the system refuses (a name too long,
            # a loop of links, ...): one line naming it, as for a file that cannot be read
            prefix = f'{command}: error: '
            print(prefix + one_line(f'{exc.filename}: {exc.strerror}', 400 - len(prefix)),
                  file=sys.stderr)  # fmt: skip
            return EXIT_INPUT_ERROR
        _discard_stdout()
        print(f'{command}: error: cannot write the output: {exc.strerror}', file=sys.stderr)
        return EXIT_INPUT_ERROR


#: ``errno`` values of an output that cannot take more (``> /dev/full``, a full disk, a
#: quota, a file-size limit).
_FULL = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})


def _flush_stdout() -> None:
    """Flush stdout now, where a full or closed output is caught (not at the exit)."""
    if sys.stdout is not None:
        sys.stdout.flush()


def _discard_stdout() -> None:
    """Point stdout at ``/dev/null``: what is still buffered is dropped without a word."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # no file descriptor behind it
        pass


def one_line(text: str, limit: int = 400) -> str:
    """The first line of ``text``, cut to ``limit`` characters in its middle.

    A message names where first (file, topic) and what last (the reason): both are kept.

    Examples
    --------
    >>> one_line('a.g2o:3: ' + 'x' * 500 + ': refused', limit=40)
    'a.g2o:3: xxxxxxxx ... xxxxxxxxx: refused'
    """
    line = text.strip().splitlines()[0] if text.strip() else text
    if len(line) <= limit:
        return line
    head = (limit - 5) // 2
    return line[:head] + ' ... ' + line[len(line) - (limit - 5 - head) :]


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
