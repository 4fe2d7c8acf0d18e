"""Argument types and output checks shared by the commands of ``python -m graph_opt``.

Each type refuses a bad value while the command line is parsed, so argparse prints one line
naming the option (``argument --seed: ...``) and exits with code 2 before any work starts;
:func:`output_directory` does the same for a ``--plot``-like directory before the expensive
work, not after it.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from graph_opt.core.base.errors import GraphOptError
from graph_opt.core.base.text import quoted


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (no usage block), exit code 2.

    Sub-command parsers made by :meth:`add_subparsers` are of the same class.
    """

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE (see PROG --help)`` and exit with code 2."""
        self.exit(2, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


#: Most digits of an integer argument (far beyond every bound; int64 has 19).
_MAX_DIGITS = 30


def _integer(text: str) -> int:
    stripped = text.strip()
    digits = stripped.removeprefix('-')
    if not digits.isascii() or not digits.isdigit():
        raise argparse.ArgumentTypeError(f'{quoted(text)} is not an integer')
    if len(digits.lstrip('0')) > _MAX_DIGITS:
        raise argparse.ArgumentTypeError(
            f'{quoted(text)} has more than {_MAX_DIGITS} digits (out of range)'
        )
    return int(stripped)


def at_least(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: an ASCII integer ``>= low`` (and ``<= high``, when given).

    Examples
    --------
    >>> at_least(1)('3')
    3
    >>> at_least(0)('-1')
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: -1 is below 0
    >>> at_least(1, 10)('11')
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: 11 is above 10
    """

    def parse(text: str) -> int:
        value = _integer(text)
        if value < low:
            raise argparse.ArgumentTypeError(f'{value} is below {low}')
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f'{value} is above {high}')
        return value

    parse.__name__ = f'integer >= {low}'
    return parse


#: Largest count of batches, candidates, decisions... a command takes: a bound of its time.
MAX_COUNT = 100_000
#: A seed of numpy's generators: a non-negative integer below 2**63.
seed = at_least(0, 2**63 - 1)
#: A count that must be at least one (at most :data:`MAX_COUNT`).
positive_int = at_least(1, MAX_COUNT)
#: A count that may be zero (at most :data:`MAX_COUNT`).
non_negative_int = at_least(0, MAX_COUNT)


def positive_float(text: str) -> float:
    """An argparse type: a finite float ``> 0``.

    Examples
    --------
    >>> positive_float('0.5')
    0.5
    >>> positive_float('nan')
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: 'nan' is not a positive finite number
    """
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{quoted(text)} is not a number') from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f'{quoted(text)} is not a positive finite number')
    return value


def non_negative_float(text: str) -> float:
    """An argparse type: a finite float ``>= 0``."""
    if text.strip() in ('0', '0.0'):
        return 0.0
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{quoted(text)} is not a number') from None
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f'{quoted(text)} is not a finite number >= 0')
    return value


def every_option(text: str) -> int | dict[str, int]:
    """``K`` for all datasets, or ``NAME=K,NAME=K`` per dataset; every ``K >= 1``.

    Examples
    --------
    >>> every_option('3'), every_option('garage=10, MITb=2')
    (3, {'garage': 10, 'MITb': 2})
    """
    if '=' not in text:
        return positive_int(text)
    every = {}
    for item in text.split(','):
        if not item.strip():
            continue
        name, sep, k = item.partition('=')
        if not sep or not name.strip():
            raise argparse.ArgumentTypeError(f'{quoted(item)} is not NAME=K')
        every[name.strip()] = positive_int(k)
    return every


def output_directory(path: Path | None, option: str) -> None:
    """Make sure ``path`` (``--plot`` and the like) can receive files, before any work.

    Creates it (and its parents) when missing.

    Raises
    ------
    GraphOptError
        It is an existing file, cannot be created, or is not writable; naming ``option``.
    """
    if path is None:
        return
    if path.exists() and not path.is_dir():
        raise GraphOptError(f'{option} {path}: exists and is not a directory')
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise GraphOptError(f'{option} {path}: cannot create: {exc.strerror or exc}') from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise GraphOptError(f'{option} {path}: not writable')


def output_file(path: Path | None, option: str) -> None:
    """Make sure ``path`` (``--out``) can be written: its directory exists and is writable.

    Raises
    ------
    GraphOptError
        It is a directory, or its directory is missing or not writable; naming ``option``.
    """
    if path is None:
        return
    if path.is_dir():
        raise GraphOptError(f'{option} {path}: is a directory')
    parent = path.parent if str(path.parent) else Path('.')
    if not parent.is_dir():
        raise GraphOptError(f'{option} {path}: no directory {parent}')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise GraphOptError(f'{option} {path}: directory {parent} is not writable')
