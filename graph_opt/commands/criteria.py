"""``python -m graph_opt criteria FILE.g2o``: all five criteria of ``Y`` and ``L_gamma``.

Thin over :func:`graph_opt.core.criteria.analysis.analyse_graph`.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from graph_opt.commands.common import COMMANDS, format_value, graph_options, load_graph, print_json

if TYPE_CHECKING:
    pass


def add_criteria_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from graph_opt.core.linalg.gauged import Method

    criteria = sub.add_parser('criteria', help=COMMANDS['criteria'])
    graph_options(criteria)
    criteria.add_argument(
        '--method',
        choices=[m.value for m in Method],
        default=Method.SPARSE.value,
        help='how criteria of Y are computed: sparse (default), dense (accurate reference) or '
        "eigh (dense eigvalsh, the paper's way)",
    )
    criteria.set_defaults(run=run_criteria)


def run_criteria(args: argparse.Namespace) -> int:
    """The ``criteria`` command."""
    from graph_opt.core.base.kiefer import ALL_CRITERIA, Spectrum
    from graph_opt.core.criteria.analysis import analyse_graph
    from graph_opt.core.information.fim import Frame
    from graph_opt.core.linalg.gauged import Method

    graph = load_graph(args.file, args)
    report = analyse_graph(graph, Frame(args.frame), Spectrum(args.spectrum), Method(args.method))
    if args.json:
        print_json(report.as_json(), args)
        return 0
    print(
        f'{args.file.name}: n={graph.node_count} m={graph.edge_count} {graph.group.value} '
        f'anchor={graph.anchor_id} frame={args.frame} spectrum={args.spectrum}'
    )
    heads = ('FIM Y', 'L_gamma', 'lower bound', 'upper bound')
    print(f'{"criterion":>9}  ' + '  '.join(f'{h:>14}' for h in heads))
    for c in ALL_CRITERIA:
        lo, hi = report.bounds[c]
        print(
            f'{c.value:>9}  {format_value(report.fim[c]):>14}  '
            f'{format_value(report.laplacian[c]):>14}  {format_value(lo):>14}  '
            f'{format_value(hi):>14}'
        )
    print(f'seconds: FIM {report.seconds["fim"]:.3f}, Laplacian {report.seconds["laplacian"]:.3f}')
    for note in report.graph_notes:
        print(f'note: {note}')
    # The zeros of a graph in pieces are exact: said so on the accuracy line, not certified
    # without a word.
    zeros = ''.join(f'; {mark}' for mark in report.zero_marks)
    if report.accuracy_notes:
        print('accuracy NOT certified: ' + '; '.join(report.accuracy_notes) + zeros)
    else:
        print(
            'accuracy: certified (converged solves, eigenpair residuals below 1e-6, log det '
            'bounded to 1e-6 per eigenvalue, p-mean order and bounds checked)' + zeros
        )
    return 0
