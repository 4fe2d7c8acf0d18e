"""``python -m graph_opt criteria FILE.g2o``: all five criteria of ``Y`` and ``L_gamma``.

Thin over :func:`graph_opt.core.criteria.analysis.analyse_graph`.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from graph_opt.commands.arguments import at_least
from graph_opt.commands.common import COMMANDS, format_value, graph_options, load_graph, print_json
from graph_opt.core.base.text import quoted

if TYPE_CHECKING:
    from graph_opt.core.base.kiefer import Criterion

#: Largest ``N = l (n - 1)`` (eigenvalues of ``Y_r``) for which A, E and Etilde are computed
#: unless ``--max-unknowns`` says otherwise: their solves, selected inversion and eigensolvers
#: cost minutes and GBs beyond it (a 100,000-vertex SE(2) chain, N = 299,997: 4.9 minutes and
#: 0.67 GB at load 7 on 2 cores; 380,000 vertices: 14.8 minutes and 3.3 GB, Etilde of Y not
#: converged), while T and D stay ``O(n)`` on sparse graphs (13 s and 1.34 GB at 380,000).
MAX_UNKNOWNS = 300_000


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
    criteria.add_argument(
        '--criteria',
        type=criteria_list,
        default=None,
        help='comma-separated criteria to compute, e.g. T,D (default all five: Etilde,T,D,A,E)',
    )
    criteria.add_argument(
        '--max-unknowns',
        type=at_least(1),
        default=MAX_UNKNOWNS,
        help=f'largest N = l(n-1) for which A, E and Etilde are computed; a larger graph '
        f'asking for them is refused before any work (default {MAX_UNKNOWNS}; T and D have '
        'no such bound)',
    )
    criteria.set_defaults(run=run_criteria)


def criteria_list(text: str) -> tuple[Criterion, ...]:
    """An argparse type: comma-separated criterion names, at least one, repeats dropped."""
    from graph_opt.core.base.kiefer import Criterion

    try:
        found = [Criterion.parse(name) for name in text.split(',') if name.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if not found:
        raise argparse.ArgumentTypeError(f'{quoted(text)} names no criterion')
    return tuple(dict.fromkeys(found))


def size_problem(
    node_count: int, dof: int, which: tuple[Criterion, ...], max_unknowns: int
) -> str | None:
    """Why A, E or Etilde in ``which`` are not computed for ``node_count`` vertices of ``dof``
    degrees of freedom under ``--max-unknowns`` (``None``: they are, or none is asked for).

    Examples
    --------
    >>> from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion
    >>> size_problem(380_000, 3, ALL_CRITERIA, MAX_UNKNOWNS).split(' for ')[0]
    '380000 vertices (N = 1139997 unknowns) are over --max-unknowns 300000'
    >>> size_problem(380_000, 3, (Criterion.T, Criterion.D), MAX_UNKNOWNS) is None
    True
    """
    from graph_opt.core.base.kiefer import Criterion

    costly = [c for c in which if c in (Criterion.ETILDE, Criterion.A, Criterion.E)]
    unknowns = dof * max(node_count - 1, 0)
    if not costly or unknowns <= max_unknowns:
        return None
    asked = ', '.join(c.value for c in costly)
    cheap = ','.join(c.value for c in which if c not in costly) or 'T,D'
    return (
        f'{node_count} vertices (N = {unknowns} unknowns) are over --max-unknowns '
        f'{max_unknowns} for {asked} (their solves and eigensolvers would take minutes and '
        f'GBs); use --criteria {cheap} (O(n)), or raise --max-unknowns'
    )


def run_criteria(args: argparse.Namespace) -> int:
    """The ``criteria`` command."""
    from graph_opt.core.base.errors import GraphOptError
    from graph_opt.core.base.kiefer import ALL_CRITERIA, Spectrum
    from graph_opt.core.criteria.analysis import analyse_graph
    from graph_opt.core.information.fim import Frame
    from graph_opt.core.linalg.gauged import Method

    which = args.criteria or ALL_CRITERIA
    graph = load_graph(args.file, args)
    problem = size_problem(graph.node_count, graph.dof, which, args.max_unknowns)
    if problem is not None:
        raise GraphOptError(f'{args.file}: {problem}')
    try:
        report = analyse_graph(
            graph, Frame(args.frame), Spectrum(args.spectrum), Method(args.method), which
        )
    except MemoryError:
        names = ','.join(c.value for c in which)
        costly = size_problem(graph.node_count, graph.dof, which, 0)
        advice = '; use --criteria T,D (O(n)) or a lower --max-unknowns' if costly else ''
        raise GraphOptError(
            f'{args.file}: out of memory computing {names} of {graph.node_count} vertices '
            f'(N = {graph.dof * (graph.node_count - 1)} unknowns){advice}'
        ) from None
    if args.json:
        print_json(report.as_json(), args)
        return 0
    print(
        f'{args.file.name}: n={graph.node_count} m={graph.edge_count} {graph.group.value} '
        f'anchor={graph.anchor_id} frame={args.frame} spectrum={args.spectrum}'
    )
    heads = ('FIM Y', 'L_gamma', 'lower bound', 'upper bound')
    print(f'{"criterion":>9}  ' + '  '.join(f'{h:>14}' for h in heads))
    for c in which:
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
