"""The ``demo`` command of ``python -m graph_opt``: the ``simulate`` loop over DDS.

Thin over :func:`graph_opt.ros.demo.run_demo` (a SLAM simulator, a planner and the real
``utility_server``, three processes); it prints the report
``simulate --task revisit --strategy laplacian`` prints, from the same settings
(:func:`graph_opt.commands.simulate.scoring_from_settings`).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

from graph_opt.commands.arguments import positive_float
from graph_opt.commands.common import load_graph
from graph_opt.commands.simulate import add_loop_options, print_report, scoring_from_settings
from graph_opt.core.base.errors import GraphOptError
from graph_opt.paper import DATA_DIR

#: The dataset of ``demo`` when none is given (bundled, 808 places).
DEFAULT_DATASET = DATA_DIR / 'MITb.g2o'

DESCRIPTION = """\
The closed loop of `simulate --task revisit --strategy laplacian`, over DDS: a simulated SLAM
node publishes the graph the robot builds on pose_graph/vertices and pose_graph/edges (default
QoS), a planner publishes each decision's candidates on candidate_paths with a stamp of its own
and drives the best of the candidate_utilities answer with that stamp, and utility_server (the
venv's, started here unless --no-server) scores them; RViz can show its
candidate_utilities/markers. Prints the report simulate prints for the same dataset and options.
With --noise the SLAM simulator is a real back end: it draws every measurement from its edge's
information and publishes GTSAM's iSAM2 estimate, whose final map error the report adds (the
decisions can then differ from simulate's, as the server scores the estimated poses).
"""


def add_demo_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``demo`` subcommand to ``python -m graph_opt``'s subparsers."""
    parser = sub.add_parser(
        'demo',
        help='the simulate loop over DDS: SLAM simulator, planner and utility_server',
        description=DESCRIPTION,
    )
    parser.add_argument(
        'file',
        type=Path,
        nargs='?',
        default=DEFAULT_DATASET,
        help='pose graph in g2o format, with poses (default: the bundled MITb)',
    )
    add_loop_options(parser)
    parser.add_argument(
        '--params',
        type=Path,
        default=None,
        metavar='YAML',
        help="utility_server's parameters file (given to the server started here, and used "
        'for the report)',
    )
    parser.add_argument(
        '--no-server',
        action='store_true',
        help='use a utility_server already running on this ROS domain (default namespace, '
        'started with the same --params)',
    )
    parser.add_argument(
        '--timeout',
        type=positive_float,
        default=30.0,
        metavar='SECONDS',
        help='most seconds to wait for any one answer or match (default 30)',
    )
    parser.add_argument(
        '--log-dir',
        type=Path,
        default=None,
        help="keep the server's and the SLAM simulator's output here",
    )
    parser.add_argument(
        '--noise',
        action='store_true',
        help="a real back end: the SLAM simulator draws every measurement from its edge's "
        "information (noise seed --seed) and publishes GTSAM's iSAM2 estimate; the report "
        "adds the final estimate's map error (ATE, RPE)",
    )
    parser.add_argument('--json', action='store_true', help="print simulate's JSON")
    parser.set_defaults(run=run_demo_command)


def run_demo_command(args: argparse.Namespace) -> int:
    """The ``demo`` command."""
    from graph_opt.ros.demo import run_demo
    from graph_opt.ros.settings import settings_from_yaml

    graph = load_graph(args.file)
    if graph.poses is None:
        raise GraphOptError(f'{args.file}: demo needs vertex poses')
    result = run_demo(
        args.file,
        scoring_from_settings(graph, args.params),
        settings_from_yaml(args.params),
        decisions=args.decisions,
        seed=args.seed,
        budget=args.budget,
        revisits=args.revisits,
        params=args.params,
        start_server=not args.no_server,
        timeout=args.timeout,
        log_dir=args.log_dir,
        noise_seed=args.seed if args.noise else None,
    )
    trips = result.round_trips
    server = f'pid {result.pids["server"]}' if 'server' in result.pids else 'yours'
    timing = (
        f'batch to answer median {1e3 * statistics.median(trips):.1f} ms, '
        f'max {1e3 * max(trips):.1f} ms'
        if trips
        else 'no batch sent'
    )
    print(
        f'demo over DDS: planner pid {result.pids["planner"]}, SLAM simulator pid '
        f'{result.pids["slam"]}, utility_server {server}; {len(trips)} batches answered, '
        f'{timing}',
        file=sys.stderr,
    )
    map_error = None
    if result.map_error is not None:
        ate, rpe = result.map_error
        map_error = {'ate_rmse': ate, 'rpe_rmse': rpe, 'noise_seed': args.seed}
    if args.json:
        from graph_opt.commands.common import print_json

        payload = result.report.as_json()
        if map_error is not None:
            payload['map_error'] = map_error
        print_json(payload)
        return 0
    print_report(args.file.stem, result.report)
    if map_error is not None:
        print(
            f"map error of the SLAM simulator's final estimate (GTSAM iSAM2, noise seed "
            f'{args.seed}): ATE {map_error["ate_rmse"]:.3f} m, RPE {map_error["rpe_rmse"]:.3f} m'
        )
    return 0
