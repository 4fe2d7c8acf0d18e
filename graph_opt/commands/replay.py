"""The ``replay`` command of ``python -m graph_opt`` (and the ``replay`` executable).

Thin over :func:`graph_opt.replay.replay.replay` (offline) and
:func:`graph_opt.ros.playback.play_bag` (``--publish``, imported only then, as it needs rclpy).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from graph_opt.commands.arguments import (
    non_negative_float,
    output_directory,
    output_file,
    positive_float,
)
from graph_opt.core.base.errors import GraphOptError

if TYPE_CHECKING:
    from graph_opt.replay.replay import ReplayResult

DESCRIPTION = """\
Replay a rosbag2 recording (MCAP or sqlite3) through the utility server's own code, offline,
and write the utilities it would have published: a bag of its output topics (--out OUT.mcap,
written as directory OUT/), CSV (--out OUT.csv) or a table on stdout. With --publish, play the
bag onto live ROS 2 topics instead, its recorded bytes unchanged, for a running utility_server.
"""


def add_replay_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``replay`` subcommand to ``python -m graph_opt``'s subparsers."""
    parser = sub.add_parser(
        'replay',
        help='replay a bag through the utility server offline, or --publish it onto DDS',
        description=DESCRIPTION,
    )
    parser.add_argument('bag', type=Path, help='bag directory (metadata.yaml), .mcap or .db3')
    parser.add_argument(
        '--params', type=Path, default=None, metavar='YAML', help='server parameters file'
    )
    parser.add_argument(
        '--out', type=Path, default=None, metavar='OUT.mcap|OUT.csv', help='write the outputs'
    )
    parser.add_argument('--plot', type=Path, default=None, metavar='DIR', help='write PNGs')
    parser.add_argument(
        '--topic-remap',
        nargs='+',
        default=[],
        metavar='OLD:=NEW',
        help='feed bag topic OLD to the server topic NEW (or publish it as NEW)',
    )
    parser.add_argument(
        '--publish', action='store_true', help='play the bag onto live topics (needs rclpy)'
    )
    parser.add_argument(
        '--rate',
        type=positive_float,
        default=None,
        help='--publish: speed factor (2: twice as fast; default 1)',
    )
    parser.add_argument(
        '--wait-for-subscribers',
        type=non_negative_float,
        default=None,
        metavar='SEC',
        help='--publish: wait up to SEC for every topic to have a subscriber before playing',
    )
    parser.add_argument(
        '--no-progress', action='store_true', help='no progress bar (shown only on a terminal)'
    )
    parser.set_defaults(run=run_replay)


def run_replay(args: argparse.Namespace) -> int:
    """The ``replay`` command."""
    from graph_opt.replay.bag_reader import parse_remap

    remap = parse_remap(args.topic_remap)
    if args.publish:
        if args.out is not None or args.plot is not None or args.params is not None:
            raise GraphOptError('--publish plays the bag; --out, --plot and --params are offline')
        try:
            from graph_opt.ros.playback import play_bag
        except ImportError as exc:
            raise GraphOptError(f'--publish needs rclpy: {exc}') from None
        from graph_opt.replay.bag_reader import BagReader

        with BagReader(args.bag, remap, inputs_only=False) as reader:
            played = play_bag(
                reader,
                rate=1.0 if args.rate is None else args.rate,
                wait_for_subscribers=args.wait_for_subscribers or 0.0,
                progress=not args.no_progress,
            )
        print(
            f'published {played.published} messages on {len(played.topics)} topics',
            file=sys.stderr,
        )
        for topic in played.skipped:
            print(f'skipped {topic}', file=sys.stderr)
        if played.unsubscribed:
            print(
                f'note: no subscriber on {", ".join(played.unsubscribed)} within '
                f'--wait-for-subscribers {args.wait_for_subscribers:g} s: played anyway',
                file=sys.stderr,
            )
        return 0

    if args.rate is not None or args.wait_for_subscribers is not None:
        raise GraphOptError('--rate and --wait-for-subscribers apply to --publish only')
    from graph_opt.replay.replay import ReplayFault, output_bag_path, print_summary, replay

    output_directory(args.plot, '--plot')
    output_file(args.out, '--out')

    try:
        result = replay(
            args.bag,
            args.params,
            args.out,
            topic_remap=remap,
            progress=not args.no_progress,
        )
    except ReplayFault as fault:
        _plot(fault.result, args.plot)
        if args.out is None:
            print_summary(fault.result)
        raise
    _plot(result, args.plot)
    if args.out is None:
        print_summary(result)
    else:
        for note in result.contents.notes:
            print(f'note: {note}', file=sys.stderr)
        written = output_bag_path(args.out)
        where = f'the bag {written}/' if written != args.out else str(args.out)
        print(f'wrote {len(result.outputs)} scorings to {where}', file=sys.stderr)
    return 0


def _plot(result: ReplayResult, directory: Path | None) -> None:
    """``--plot DIR``: the utilities over the replay (:mod:`graph_opt.plots.replay`)."""
    if directory is not None:
        from graph_opt.plots.replay import plot_utilities

        plot_utilities(result, Path(directory))
