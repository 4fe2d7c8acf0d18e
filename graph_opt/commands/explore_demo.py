"""The ``explore-demo`` command of ``python -m graph_opt``: a grid world explored over DDS.

Thin over :func:`graph_opt.ros.explore_demo.run_explore_demo` (the grid SLAM simulator, the
``explorer`` and the real ``utility_server``, three processes per run): prints, per rule, the
coverage of the free area reachable from the start (the map aligned to the true frame as the ATE
aligns the keyframes, and as drawn in its own frame), the distance, the simulated time, the
decisions and the final map's ATE and RPE over the seeds, and when the map reached 50, 75, 90
and 95 % of that area.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from graph_opt.commands.arguments import at_least, positive_float

#: The simulated robot's radius [m] (the simulator's and the explorer's default).
ROBOT_RADIUS = 0.2


def explorer_parameter(text: str) -> str:
    """An argparse type: ``NAME:=VALUE`` naming one of the explorer's parameters.

    The explorer would ignore a name it does not declare (with a warning in its own log only),
    so such a name is refused here, before any run. Its value is checked by the explorer.
    """
    from graph_opt.core.base.text import quoted
    from graph_opt.ros.explorer_parameters import EXPLORER_PARAMETER_NAMES
    from graph_opt.ros.startup import unknown_parameters

    name, sep, _ = text.partition(':=')
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f'{quoted(text)} is not NAME:=VALUE')
    if unknown_parameters([name.strip()], EXPLORER_PARAMETER_NAMES):
        raise argparse.ArgumentTypeError(
            f'unknown explorer parameter {quoted(name.strip())} (explorer --help lists them)'
        )
    return text


DESCRIPTION = """\
Explore a floor plan (map_server YAML + PGM) over DDS: a simulated robot with a 2-D lidar,
nav2-like path following and a slam_toolbox-like SLAM (keyframes every 0.5 m, noisy odometry,
loop closures, GTSAM) publishes map, pose and the pose graph on a simulated /clock; the explorer
chooses frontier goals with the chosen rule; utility_server scores its candidate paths. Each
rule runs on the same map, start and noise seeds 0..N-1.
"""


def add_explore_demo_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``explore-demo`` subcommand to ``python -m graph_opt``'s subparsers."""
    parser = sub.add_parser(
        'explore-demo',
        help='explore a floor plan over DDS: grid SLAM simulator, explorer, utility_server',
        description=DESCRIPTION,
    )
    parser.add_argument(
        '--map', type=Path, required=True, metavar='MAP.yaml', help="a map in map_server's format"
    )
    parser.add_argument(
        '--start',
        type=float,
        nargs=2,
        metavar=('X', 'Y'),
        default=None,
        help='start in the map frame [m] (default: the free cell farthest '
        'from every wall, printed)',
    )
    parser.add_argument(
        '--rule',
        choices=('graph_opt', 'baseline', 'both'),
        default='both',
        help="the explorer's goal rule (default both)",
    )
    parser.add_argument(
        '--seeds', type=at_least(1), default=1, help='noise seeds 0..N-1 per rule (default 1)'
    )
    parser.add_argument(
        '--time-scale',
        type=positive_float,
        default=10.0,
        help='simulated seconds per wall second (default 10)',
    )
    parser.add_argument(
        '--max-time',
        type=positive_float,
        default=3600.0,
        metavar='SECONDS',
        help='most simulated seconds per run (default 3600)',
    )
    parser.add_argument(
        '--wall-timeout',
        type=positive_float,
        default=900.0,
        metavar='SECONDS',
        help='most wall seconds per run (default 900)',
    )
    parser.add_argument(
        '--domain-id',
        type=at_least(0, 232),
        default=None,
        help='ROS_DOMAIN_ID of the runs (default: $ROS_DOMAIN_ID or 0)',
    )
    parser.add_argument(
        '--explorer-param',
        action='append',
        type=explorer_parameter,
        default=[],
        metavar='NAME:=VALUE',
        help='a parameter for the explorer (repeatable)',
    )
    parser.add_argument('--no-noise', action='store_true', help='exact odometry and loop closures')
    parser.add_argument(
        '--odometry-sigma',
        type=positive_float,
        nargs=2,
        metavar=('XY', 'THETA'),
        default=None,
        help='odometry noise per keyframe [m, rad] (default 0.01 0.001: scan matching)',
    )
    parser.add_argument(
        '--log-dir', type=Path, default=None, help="keep every run's process logs here"
    )
    parser.add_argument('--json', action='store_true', help='print JSON')
    parser.add_argument(
        '--plot',
        type=Path,
        default=None,
        metavar='DIR',
        help="write the map with each rule's route to DIR",
    )
    parser.set_defaults(run=run_explore_demo_command)


def _fmt(summary: dict[str, float], digits: str = '.3g') -> str:
    return f'{summary["mean"]:{digits}} ± {summary["std"]:.2g}'


def print_explore_report(payload: dict[str, object]) -> None:
    """The report's table: per rule, coverage, distance, time, decisions, ATE, RPE."""
    rules = payload['rules']
    assert isinstance(rules, dict)
    start = payload['start']
    assert isinstance(start, list)
    print(
        f'{payload["map"]}: start {start[0]:.2f} {start[1]:.2f}, reachable free area '
        f'{payload["reachable_area"]:.1f} m²'
    )
    header = ('rule', 'coverage', 'in map frame', 'distance m', 'time s', 'decisions', 'ATE m')
    header += ('RPE m',)
    print('  '.join(f'{h:>14}' for h in header))
    for rule, r in rules.items():
        cells = [
            rule,
            f'{100 * r["coverage"]["mean"]:.1f}% (min {100 * r["coverage"]["min"]:.1f})',
            f'{100 * r["coverage_map_frame"]["mean"]:.1f}%',
            _fmt(r['distance'], '.1f'),
            _fmt(r['time'], '.0f'),
            _fmt(r['decisions'], '.1f'),
            _fmt(r['map_error']['ate_rmse']),
            _fmt(r['map_error']['rpe_rmse']),
        ]
        print('  '.join(f'{c:>14}' for c in cells))
    print('explored area against distance and time (first seed): coverage reached at')
    for rule, r in rules.items():
        run = r['runs'][0]
        marks = []
        for level, at in run['milestones'].items():
            mark = '-' if at is None else f'{at["distance"]:.0f} m / {at["time"]:.0f} s'
            marks.append(f'{100 * float(level):.0f}%: {mark}')
        print(f'  {rule:>10}: ' + ', '.join(marks) + f'; ended: {run["ended"]}')


def run_explore_demo_command(args: argparse.Namespace) -> int:
    """The ``explore-demo`` command."""
    import numpy as np

    from graph_opt.commands.common import json_safe, print_json
    from graph_opt.core.base.errors import GraphOptError
    from graph_opt.core.grid.world import load_map, pick_start, reachable_free
    from graph_opt.ros.explore_demo import RULES, run_explore_demo

    world = load_map(args.map)
    if args.start is None:
        start = tuple(float(v) for v in pick_start(world, ROBOT_RADIUS))
        print(
            f'start: {start[0]:.2f} {start[1]:.2f} (the free cell farthest from a wall)',
            file=sys.stderr,
        )
    else:
        start = (float(args.start[0]), float(args.start[1]))
        try:
            reachable_free(world, np.array(start), ROBOT_RADIUS)
        except GraphOptError as exc:
            raise GraphOptError(f'--start: {exc}') from None
    rules = RULES if args.rule == 'both' else (args.rule,)

    def progress(run: object) -> None:
        from graph_opt.ros.explore_demo import ExploreRun

        assert isinstance(run, ExploreRun)
        r = run.result
        print(
            f'{run.rule} seed {run.seed}: {run.ended}, coverage {100 * r["coverage"]:.1f}%, '
            f'{r["distance"]:.1f} m, {r["time"]:.0f} s simulated in {run.wall_seconds:.0f} s',
            file=sys.stderr,
            flush=True,
        )

    report = run_explore_demo(
        args.map,
        (start[0], start[1]),
        rules,
        args.seeds,
        args.domain_id,
        args.log_dir,
        args.time_scale,
        args.max_time,
        args.wall_timeout,
        args.explorer_param,
        not args.no_noise,
        progress,
        []
        if args.odometry_sigma is None
        else ['--odometry-sigma', *map(repr, args.odometry_sigma)],
    )
    payload = report.as_json()
    if args.plot is not None:
        from graph_opt.plots.explore import plot_explore

        for path in plot_explore(world, report, args.plot, args.map.stem):
            print(f'wrote {path}', file=sys.stderr)
    if args.json:
        print_json(payload)
    else:
        print_explore_report(json_safe(payload))  # type: ignore[arg-type]
    return 0
