"""``python -m graph_opt paper-table [NAME ...]``: the paper's Table I re-measured on bundled data.

Thin over :func:`graph_opt.paper.table.reproduce`, side by side with the paper's own numbers.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from graph_opt.commands.arguments import (
    every_option,
    output_directory,
)
from graph_opt.commands.common import COMMANDS, convention_options, json_safe, progress
from graph_opt.core.base.errors import GraphOptError

if TYPE_CHECKING:
    pass


def add_paper_table_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from graph_opt.core.base.kiefer import Spectrum
    from graph_opt.core.information.fim import Frame

    table = sub.add_parser('paper-table', help=COMMANDS['paper-table'])
    table.add_argument(
        'datasets', nargs='*', default=['MITb', 'CSAIL', 'INTEL', 'garage'], help='bundled names'
    )
    convention_options(
        table,
        Frame.LOCAL,
        Spectrum.NONZERO,
        " (the convention that reproduces the paper's numbers)",
    )
    table.add_argument(
        '--every',
        type=every_option,
        default={'garage': 10},
        metavar='K|NAME=K,...',
        help='evaluate every K-th step (default: every step, garage every 10th)',
    )
    table.add_argument('--json-dir', type=Path, default=None, help='also write JSON per dataset')
    table.set_defaults(run=run_paper_table)


def run_paper_table(args: argparse.Namespace) -> int:
    """The ``paper-table`` command: Table I of the paper beside its reproduction."""
    from graph_opt.commands.experiment import accuracy_line
    from graph_opt.core.base.kiefer import Spectrum
    from graph_opt.core.information.fim import Frame
    from graph_opt.paper.table import MARKDOWN_HEADER, PAPER_TABLE, markdown_rows, reproduce

    frame, spectrum = Frame(args.frame), Spectrum(args.spectrum)
    label = f'graph_opt, {frame.value}, {spectrum.value}'
    output_directory(args.json_dir, '--json-dir')
    lines = list(MARKDOWN_HEADER)
    payload: dict[str, object] = {}
    accuracy: list[str] = []
    for dataset in args.datasets:
        if dataset not in PAPER_TABLE:
            raise GraphOptError(
                f'no published row for {dataset!r} (have: {", ".join(sorted(PAPER_TABLE))})'
            )
        every = args.every.get(dataset, 1) if isinstance(args.every, dict) else args.every
        result = reproduce(dataset, every, frame, spectrum, progress(None, dataset))
        lines += markdown_rows(dataset, result, label + (f', every {every}' if every > 1 else ''))
        payload[dataset] = {**result.as_json(), 'every': every}
        accuracy.append(f'{dataset}: {accuracy_line(result)}')
        if args.json_dir is not None:
            with open(args.json_dir / f'{dataset}.json', 'w', encoding='utf-8') as out:
                json.dump(json_safe(payload[dataset]), out, indent=1, allow_nan=False)
        print(lines[-2], lines[-1], sep='\n', file=sys.stderr)
    print('\n'.join(lines))
    print('\n'.join(accuracy))
    return 0
