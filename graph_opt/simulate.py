"""The ``simulate`` command of ``python -m graph_opt``: closed-loop active SLAM on a dataset.

Thin over :func:`graph_opt.core.simulation.simulate`; candidates are scored with the utility
server's settings (its defaults, or a parameters file), read by
:func:`graph_opt.ros.settings.settings_from_yaml` so that the two never disagree.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from graph_opt.arguments import non_negative_int, output_directory, positive_float, seed
from graph_opt.core.criteria import ALL_CRITERIA
from graph_opt.core.errors import GraphOptError
from graph_opt.core.io import read_g2o
from graph_opt.core.pose_graph import PoseGraph
from graph_opt.core.simulation import DecisionScoring, SimulationReport, Strategy, simulate

DESCRIPTION = """\
Close the active-SLAM loop on a recorded pose graph: its vertices are the places, its edges the
roads and (with their recorded FIMs) the measurements. From the first vertex, each strategy
makes up to K decisions among candidate paths to frontier places and revisits, scoring them as
utility_server does, and drives its pick. Reports per strategy the decisions, distance, final
criteria of the built graph's FIM and seconds deciding, and how often laplacian picked what fim
would have picked at the same state.
"""

ALL = 'all'


def scoring_from_settings(graph: PoseGraph, params: Path | None) -> DecisionScoring:
    """The node's scoring settings (defaults, or the parameters file) for ``graph``'s group.

    Raises
    ------
    ParseError
        As :func:`graph_opt.ros.settings.settings_from_yaml`.
    """
    from graph_opt.ros.settings import settings_from_yaml

    settings = settings_from_yaml(params)
    return DecisionScoring(
        criteria=settings.criteria,
        utility=settings.utility,
        model=settings.models[graph.group],
        frame=settings.frame,
        spectrum=settings.spectrum,
    )


def add_loop_options(parser: argparse.ArgumentParser) -> None:
    """``--decisions``, ``--seed``, ``--budget`` and ``--revisits``: the loop's options, shared
    by ``simulate`` and ``demo`` so that the same values give the same run."""
    parser.add_argument(
        '--decisions', type=non_negative_int, default=30, help='decisions per strategy'
    )
    parser.add_argument('--seed', type=seed, default=0, help='seed of the random strategy')
    parser.add_argument(
        '--budget',
        type=positive_float,
        default=None,
        metavar='METRES',
        help='length budget of a candidate path (default 20 median odometry steps)',
    )
    parser.add_argument(
        '--revisits', type=non_negative_int, default=4, help='most revisit candidates per decision'
    )


def add_simulate_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``simulate`` subcommand to ``python -m graph_opt``'s subparsers."""
    parser = sub.add_parser(
        'simulate',
        help='closed-loop active SLAM on a dataset: fim, laplacian, nearest, random',
        description=DESCRIPTION,
    )
    parser.add_argument('file', type=Path, help='pose graph in g2o format (with poses)')
    parser.add_argument(
        '--strategy',
        choices=[*(s.value for s in Strategy), ALL],
        default=ALL,
        help='strategy run (default all, each from the same start)',
    )
    add_loop_options(parser)
    parser.add_argument(
        '--params', type=Path, default=None, metavar='YAML', help='utility_server parameters file'
    )
    parser.add_argument('--json', action='store_true', help='print JSON')
    parser.add_argument('--plot', type=Path, default=None, metavar='DIR', help='write PNGs')
    parser.set_defaults(run=run_simulate)


def _format(value: float) -> str:
    return f'{value:.6g}' if math.isfinite(value) else '-'


def print_report(name: str, report: SimulationReport) -> None:
    """The report as a table on stdout (``simulate`` and ``demo``)."""
    heads = ['strategy', 'decisions', 'distance [m]', 'places', *(c.value for c in ALL_CRITERIA)]
    print(f"{name}: final criteria of the built graph's FIM Y")
    print(' | '.join([*heads, 'seconds deciding']))
    for strategy, run in report.runs.items():
        cells = [
            strategy.value,
            str(run.decisions),
            f'{run.distance:.1f}',
            str(run.places_visited),
            *(_format(run.final[c]) for c in ALL_CRITERIA),
            f'{run.seconds_deciding:.3f}',
        ]
        print(' | '.join(cells))
    agreement = report.decision_agreement
    shown = '-' if agreement is None else f'{agreement:.2f}'
    print(f'decision agreement (laplacian picks what fim would have): {shown}')


def run_simulate(args: argparse.Namespace) -> int:
    """The ``simulate`` command."""
    output_directory(args.plot, '--plot')
    graph = read_g2o(args.file)
    if graph.poses is None:
        raise GraphOptError(f'{args.file}: simulate needs vertex poses')
    strategies = list(Strategy) if args.strategy == ALL else [Strategy(args.strategy)]
    report = simulate(
        graph,
        strategies,
        scoring_from_settings(graph, args.params),
        decisions=args.decisions,
        seed=args.seed,
        budget=args.budget,
        revisits=args.revisits,
        trace=args.plot is not None,
    )
    if args.plot is not None:
        from graph_opt.simulation_plots import plot_simulation

        for path in plot_simulation(graph, report, args.plot, args.file.stem):
            print(f'wrote {path}', file=sys.stderr)
    if args.json:
        from graph_opt.cli import _print_json

        _print_json(report.as_json())
        return 0
    print_report(args.file.stem, report)
    return 0
