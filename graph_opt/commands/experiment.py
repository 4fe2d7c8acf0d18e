"""``python -m graph_opt experiment FILE.g2o``: the paper's growth experiment (Sec. V, Table I).

Thin over :func:`graph_opt.core.growth.experiment.run_experiment`: the table row, every evaluated
step's values and certificates (``--json``), plots (``--plot``).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from graph_opt.commands.arguments import (
    output_directory,
    positive_int,
)
from graph_opt.commands.common import COMMANDS, graph_options, load_graph, print_json, progress
from graph_opt.core.base.errors import GraphOptError

if TYPE_CHECKING:
    from graph_opt.core.graph.pose_graph import PoseGraph
    from graph_opt.core.growth.experiment import ExperimentResult


def add_experiment_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    experiment = sub.add_parser('experiment', help=COMMANDS['experiment'])
    graph_options(experiment)
    experiment.add_argument(
        '--every', type=positive_int, default=1, help='evaluate every K-th step'
    )
    experiment.add_argument(
        '--laplacian-only', action='store_true', help='skip the FIM (only L_gamma criteria)'
    )
    experiment.add_argument('--plot', type=Path, default=None, metavar='DIR', help='write PNGs')
    experiment.add_argument(
        '--information',
        choices=['recorded', 'constant'],
        default='recorded',
        help="edge information: as recorded, or the paper's constant FIM of eq. 47 for every "
        'edge (Sec. V-A; prints the proportionality constants of eq. 34)',
    )
    experiment.add_argument(
        '--until-first-loop',
        action='store_true',
        help='keep only the path before the first loop closure (an edge between vertices more '
        'than 10 apart in growth order) and its odometry edges (i, i+1): the purely '
        'exploratory chain of the paper\'s "reduced FRH" (Sec. V-A)',
    )
    experiment.add_argument(
        '--weights',
        choices=['p', 'inf'],
        default='p',
        help='gamma_j = ||Phi_j||_p per criterion (default, eq. 41) or ||Phi_j||_inf, the upper '
        'bound X(Y) <= X(L_gamma) for every p (eq. 40)',
    )
    experiment.set_defaults(run=run_experiment_command)


TABLE_HEADER = (
    'dataset | n | m | d | ΔẼ | ΔT | ΔD | ΔA | ΔE | t(Y) | t(L_γ) | Δt | trend Ẽ/T/D/A/E'
)


def format_table_row(name: str, result: ExperimentResult) -> str:
    """The paper's Table I row: n, m, d, median % errors, accumulated seconds, time reduction."""
    from graph_opt.core.base.kiefer import ALL_CRITERIA

    errors = result.median_error_pct()
    cells = [f'{errors[c]:.2f}%' if math.isfinite(errors[c]) else '-' for c in ALL_CRITERIA]
    trends = result.trend_agreement()
    trend = '/'.join(f'{trends[c]:.2f}' if math.isfinite(trends[c]) else '-' for c in ALL_CRITERIA)
    fim = result.seconds.get('fim')
    lap = result.seconds['laplacian']
    reduction = result.time_reduction_pct()
    return ' | '.join(
        [
            name,
            str(result.nodes),
            str(result.edges),
            f'{result.avg_degree:.1f}',
            *cells,
            f'{fim:.2f} s' if fim is not None else '-',
            f'{lap:.2f} s',
            f'{reduction:.1f}%' if math.isfinite(reduction) else '-',
            trend,
        ]
    )


def accuracy_line(result: ExperimentResult) -> str:
    """Whether every evaluated step was certified by the growth's self-checks, and their cost."""
    failed = result.uncertified_steps()
    rebuilds = sum(len(s.accuracy.rebuilt) for s in result.steps)
    checks = result.seconds.get('fim_checks', 0.0) + result.seconds.get('laplacian_checks', 0.0)
    total = result.seconds.get('fim', 0.0) + result.seconds['laplacian']
    cost = f'self-checks {checks:.2f} s of {total:.2f} s, {rebuilds} rebuild(s)'
    if not failed:
        return f'accuracy: every evaluated step certified ({cost})'
    first = failed[0]
    return (
        f'accuracy NOT certified at {len(failed)} of {len(result.steps)} evaluated steps '
        f'(first n={first.nodes}: {"; ".join(first.accuracy.notes)}) ({cost})'
    )


def _print_constants(graph: PoseGraph, result: ExperimentResult) -> None:
    """Eq. 34's constants ``||Phi_bar||_p`` and the measured ratios ``X(Y) / X(L)``."""
    from graph_opt.core.base.kiefer import ALL_CRITERIA, kiefer_matrix_norms
    from graph_opt.core.information.fim import constant_information

    phi = constant_information(graph.group)[None]
    last = result.steps[-1] if result.steps else None
    print(f'constant information Phi_bar ({graph.group.value}): {phi[0].tolist()}')
    print('eq. 34: X(Y) = X(L) ||Phi_bar||_p, L the unweighted Laplacian')
    errors = result.max_relative_error()
    print(
        f'{"criterion":>9}  {"||Phi_bar||_p":>14}  {"X(Y)/X(L), last step":>20}  '
        f'{"max |X(L_g)-X(Y)|/X(Y)":>22}'
    )
    for c in ALL_CRITERIA:
        constant = float(kiefer_matrix_norms(phi, c)[0])
        ratio = math.nan
        if last is not None and last.fim is not None and last.laplacian[c] != 0.0:
            ratio = last.fim[c] / (last.laplacian[c] / constant)
        shown_ratio = f'{ratio:.10g}' if math.isfinite(ratio) else '-'
        shown_error = f'{errors[c]:.2e}' if math.isfinite(errors[c]) else '-'
        print(f'{c.value:>9}  {constant:>14.10g}  {shown_ratio:>20}  {shown_error:>22}')


def run_experiment_command(args: argparse.Namespace) -> int:
    """The ``experiment`` command."""
    output_directory(args.plot, '--plot')
    from graph_opt.core.base.kiefer import ALL_CRITERIA, Spectrum
    from graph_opt.core.growth.experiment import run_experiment
    from graph_opt.core.growth.growth import Weighting, until_first_loop
    from graph_opt.core.information.fim import Frame, Information, with_information

    information = Information(args.information)
    if information is Information.CONSTANT and Frame(args.frame) is not Frame.LOCAL:
        raise GraphOptError('--information constant sets every Phi_j itself: use --frame local')
    graph = with_information(load_graph(args.file, args), information)
    if args.until_first_loop:
        graph = until_first_loop(graph)
    from graph_opt.core.graph.graph_structure import component_count

    pieces = component_count(graph.node_count, graph.edges)
    if pieces > 1:
        # Each step of a graph that stays in pieces would be rebuilt from scratch (O(n^2)), and
        # its D, A and E are 0 on both sides: nothing to compare.
        raise GraphOptError(
            f'{args.file}: the graph is not connected (its edges leave {pieces} components), so '
            'D, A and E of Y and L_gamma are 0 at its last steps; the growth experiment needs '
            'a connected graph'
        )
    result = run_experiment(
        graph,
        every=args.every,
        frame=Frame(args.frame),
        spectrum=Spectrum(args.spectrum),
        laplacian_only=args.laplacian_only,
        progress=progress(graph.node_count - 1, args.file.stem),
        weighting=Weighting(args.weights),
    )
    if args.plot is not None:
        from graph_opt.plots.growth import plot_experiment

        for path in plot_experiment(result, args.plot, args.file.stem):
            print(f'wrote {path}', file=sys.stderr)
    if args.json:
        payload = result.as_json()
        payload['information'] = information.value
        if information is Information.CONSTANT:
            from graph_opt.core.base.kiefer import kiefer_matrix_norms
            from graph_opt.core.information.fim import constant_information

            phi = constant_information(graph.group)
            payload['constant_information'] = phi.tolist()
            payload['proportionality'] = {
                c.value: float(kiefer_matrix_norms(phi[None], c)[0]) for c in ALL_CRITERIA
            }
        print_json(payload, args)
        return 0
    print(TABLE_HEADER)
    print(format_table_row(args.file.stem, result))
    print(accuracy_line(result))
    if information is Information.CONSTANT:
        _print_constants(graph, result)
    return 0
