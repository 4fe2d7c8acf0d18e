"""The ``simulate`` command of ``python -m graph_opt``: closed-loop active SLAM on a dataset.

Thin over :func:`graph_opt.core.loop.simulation.simulate`; candidates are scored with the utility
server's settings (its defaults, or a parameters file), read by
:func:`graph_opt.ros.settings.settings_from_yaml` so that the two never disagree.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from graph_opt.commands.arguments import (
    non_negative_int,
    output_directory,
    positive_float,
    positive_int,
    seed,
)
from graph_opt.commands.common import load_graph
from graph_opt.core.base.errors import GraphOptError
from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion
from graph_opt.core.graph.pose_graph import PoseGraph
from graph_opt.core.loop.exploration import (
    DEFAULT_FRONTIERS,
    FINAL_CRITERIA,
    ExplorationReport,
    ExploreUtility,
    Task,
    explore,
)
from graph_opt.core.loop.simulation import SimulationReport, simulate
from graph_opt.core.loop.strategies import DecisionScoring, Strategy

DESCRIPTION = """\
Close the active-SLAM loop on a recorded pose graph: its vertices are the places, its edges the
roads and (with their recorded FIMs) the measurements. From the first vertex each strategy
scores candidate paths as utility_server does and drives its pick. --task explore (default):
only paths to frontier places (unvisited places next to the visited set) are offered, until
every place is visited or --budget metres are driven; with --noise every measurement is drawn
from its edge's information and the built graph is optimised by GTSAM, giving the map error
(ATE, RPE) over --seeds noise seeds. --task revisit: K decisions among frontier paths and
revisits. Reports per strategy the decisions, distance, coverage, final criteria of the built
graph's FIM, map error and seconds deciding, and how often laplacian picked what fim would
have picked at the same state.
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


#: ``--decisions`` when not given.
DEFAULT_DECISIONS = 30


def add_loop_options(parser: argparse.ArgumentParser, budget_help: str | None = None) -> None:
    """``--decisions``, ``--seed``, ``--budget`` and ``--revisits``: the loop's options, shared
    by ``simulate`` and ``demo`` so that the same values give the same run."""
    parser.add_argument(
        '--decisions',
        type=non_negative_int,
        default=DEFAULT_DECISIONS,
        help=f'decisions per strategy (default {DEFAULT_DECISIONS})',
    )
    parser.add_argument('--seed', type=seed, default=0, help='seed of the random strategy')
    parser.add_argument(
        '--budget',
        type=positive_float,
        default=None,
        metavar='METRES',
        help=budget_help or 'length budget of a candidate path (default 20 median odometry steps)',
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
    parser.add_argument(
        '--task',
        choices=[t.value for t in Task],
        default=Task.EXPLORE.value,
        help='explore (default): frontier paths only, to full coverage; revisit: --decisions '
        'decisions among frontier paths and revisits',
    )
    add_loop_options(
        parser,
        budget_help='explore: stop deciding once this distance is driven (default: at full '
        'coverage); revisit: length budget of a candidate path (default 20 median odometry '
        'steps)',
    )
    parser.add_argument(
        '--leg-budget',
        type=positive_float,
        default=None,
        metavar='METRES',
        help='explore: length of a path beyond its frontier (default 20 median odometry steps)',
    )
    parser.add_argument(
        '--frontiers',
        type=non_negative_int,
        default=DEFAULT_FRONTIERS,
        help=f'explore: nearest frontier places offered per decision, 0 for all '
        f'(default {DEFAULT_FRONTIERS})',
    )
    parser.add_argument(
        '--utility',
        choices=[u.value for u in ExploreUtility],
        default=ExploreUtility.NODE.value,
        help="explore: how fim and laplacian rank, the node's utility (default) or the "
        "authors' normalised D",
    )
    parser.add_argument(
        '--final-criteria',
        default=','.join(c.value for c in FINAL_CRITERIA),
        metavar='LIST',
        help="explore: criteria of the final graph's FIM reported (default "
        f'{",".join(c.value for c in FINAL_CRITERIA)}; A is slow on large graphs)',
    )
    parser.add_argument(
        '--noise',
        action='store_true',
        help='explore: draw the measurements, optimise with GTSAM, report the map error',
    )
    parser.add_argument(
        '--seeds',
        type=positive_int,
        default=3,
        metavar='S',
        help='explore --noise: noise seeds --seed .. --seed+S-1 (default 3)',
    )
    parser.add_argument(
        '--params', type=Path, default=None, metavar='YAML', help='utility_server parameters file'
    )
    parser.add_argument('--json', action='store_true', help='print JSON')
    parser.add_argument('--plot', type=Path, default=None, metavar='DIR', help='write PNGs')
    # None tells an explicit --decisions apart from the default (refused with --task explore).
    parser.set_defaults(run=run_simulate, decisions=None)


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


def _mean_std(summary: dict[str, dict[str, float]] | None, key: str) -> str:
    if summary is None:
        return '-'
    return f'{summary[key]["mean"]:.3g} ± {summary[key]["std"]:.2g}'


def print_exploration(name: str, report: ExplorationReport) -> None:
    """The explore task's report as a table on stdout."""
    print(f"{name}: explore; final criteria of the built graph's FIM Y, map error [m]")
    which = list(next(iter(report.runs.values())).final) if report.runs else []
    heads = ['strategy', 'decisions', 'distance [m]', 'coverage', *(c.value for c in which)]
    print(' | '.join([*heads, 'ATE', 'RPE', 'seconds deciding']))
    for strategy, run in report.runs.items():
        error = None if run.map_error is None else run.map_error.as_json()
        cells = [
            strategy.value,
            str(run.decisions),
            f'{run.distance:.1f}',
            f'{run.coverage:.3f}',
            *(_format(run.final[c]) for c in which),
            _mean_std(error, 'ate_rmse'),
            _mean_std(error, 'rpe_rmse'),
            f'{run.seconds_deciding:.3f}',
        ]
        print(' | '.join(cells))
    agreement = report.decision_agreement
    shown = '-' if agreement is None else f'{agreement:.2f}'
    print(f'decision agreement (laplacian picks what fim would have): {shown}')
    if report.seeds:
        print(f'noise seeds: {report.seeds}')


def run_explore(args: argparse.Namespace, graph: PoseGraph) -> int:
    """The ``simulate --task explore`` command."""
    try:
        final = [Criterion.parse(name) for name in args.final_criteria.split(',') if name.strip()]
    except ValueError as error:
        raise GraphOptError(f'--final-criteria: {error}') from None
    if not final:
        raise GraphOptError('--final-criteria names no criterion')
    from graph_opt.core.graph.graph_structure import component_count

    pieces = component_count(graph.node_count, graph.edges)
    if pieces > 1:
        # Exploration would end, without a word, once the start's piece is mapped.
        raise GraphOptError(
            f'{args.file}: the world is not connected (its roads leave {pieces} components), '
            'so --task explore cannot reach every place; it needs a connected world'
        )
    strategies = list(Strategy) if args.strategy == ALL else [Strategy(args.strategy)]
    seeds = list(range(args.seed, args.seed + args.seeds)) if args.noise else []
    report = explore(
        graph,
        strategies,
        scoring_from_settings(graph, args.params),
        ExploreUtility(args.utility),
        budget=args.budget,
        leg_budget=args.leg_budget,
        frontiers=args.frontiers,
        seed=args.seed,
        noise_seeds=seeds,
        error_trace=args.plot is not None and args.noise,
        final_criteria=final,
    )
    if args.plot is not None:
        from graph_opt.plots.simulation import plot_exploration

        _wrote(plot_exploration(graph, report, args.plot, args.file.stem))
    return _print(args, report, print_exploration)


def _wrote(paths: list[Path]) -> None:
    for path in paths:
        print(f'wrote {path}', file=sys.stderr)


def _print(
    args: argparse.Namespace,
    report: ExplorationReport | SimulationReport,
    table: Callable[[str, Any], None],
) -> int:
    """The report as JSON (``--json``) or as ``table``'s text; exit code 0."""
    if args.json:
        from graph_opt.commands.common import print_json

        print_json(report.as_json())
    else:
        table(args.file.stem, report)
    return 0


def run_simulate(args: argparse.Namespace) -> int:
    """The ``simulate`` command."""
    output_directory(args.plot, '--plot')
    explore_task = Task(args.task) is Task.EXPLORE
    if args.noise and not explore_task:
        raise GraphOptError('--noise needs --task explore')
    graph = load_graph(args.file)
    if graph.poses is None:
        raise GraphOptError(f'{args.file}: simulate needs vertex poses')
    if graph.node_count < 2:
        raise GraphOptError(
            f'{args.file}: simulate needs at least 2 vertices, got {graph.node_count}'
        )
    if explore_task:
        if args.decisions is not None:
            raise GraphOptError(
                '--decisions applies to --task revisit; --task explore decides until full '
                'coverage (cap it with --budget METRES)'
            )
        return run_explore(args, graph)
    if args.decisions is None:
        args.decisions = DEFAULT_DECISIONS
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
        from graph_opt.plots.simulation import plot_simulation

        _wrote(plot_simulation(graph, report, args.plot, args.file.stem))
    return _print(args, report, print_report)
