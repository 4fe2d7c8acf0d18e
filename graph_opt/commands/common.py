"""What every command shares: loading a graph, JSON output, progress, common options.

Known errors (:class:`~graph_opt.core.base.errors.GraphOptError`) print as one line on stderr and
exit with :data:`EXIT_INPUT_ERROR` (:func:`graph_opt.commands.entry_points.main`). Everything here
is light to import: the core is imported inside the helpers that need it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from graph_opt.core.base.kiefer import Spectrum
    from graph_opt.core.base.limits import Bounds
    from graph_opt.core.graph.pose_graph import PoseGraph
    from graph_opt.core.information.fim import Frame


#: Every command and its one-line help (the ``--help`` listing, built without imports).
COMMANDS = {
    'criteria': 'criteria of Y and L_gamma for a whole graph',
    'experiment': "the paper's growth experiment (Table I)",
    'paper-table': "reproduce the paper's Table I on the bundled datasets",
    'agreement': 'rank candidate batches by Y and by L_gamma: top-1 agreement, tau',
    'replay': 'replay a bag through the utility server offline, or --publish it onto DDS',
    'paper-figures': "the paper's Figs. 2, 3a-d and 4a-b as PNGs in DIR",
    'score': "score candidate paths on a graph with the utility server's model and engine",
    'simulate': 'closed-loop active SLAM on a dataset: fim, laplacian, nearest, random',
    'demo': 'the simulate loop over DDS: SLAM simulator, planner and utility_server',
    'explore-demo': 'explore a floor plan over DDS: grid SLAM simulator, explorer, utility_server',
}
EXIT_INPUT_ERROR = 2


def json_safe(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def print_json(payload: dict[str, object], args: argparse.Namespace | None = None) -> None:
    """``payload`` as JSON on stdout, with ``repaired_edges`` when :func:`load_graph` read it."""
    if args is not None and hasattr(args, 'repaired_edges'):
        payload = {**payload, 'repaired_edges': args.repaired_edges}
    json.dump(json_safe(payload), sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write('\n')


def convention_options(
    parser: argparse.ArgumentParser, frame: Frame, spectrum: Spectrum, note: str
) -> None:
    """``--frame`` and ``--spectrum`` with their defaults."""
    from graph_opt.core.base.kiefer import Spectrum
    from graph_opt.core.information.fim import Frame

    parser.add_argument(
        '--frame',
        choices=[f.value for f in Frame],
        default=frame.value,
        help=f'frame of edge information: as recorded (local), rotated into the world '
        f"(rotated), or the paper's eq. 28 Ad(T_wi^-1)^T Phi Ad(T_wi^-1) (adjoint); "
        f'default {frame.value}{note}',
    )
    parser.add_argument(
        '--spectrum',
        choices=[s.value for s in Spectrum],
        default=spectrum.value,
        help='eigenvalues a criterion averages: all of the anchored matrix, or the non-zero '
        f"ones of the unanchored matrix (the paper's Table); default {spectrum.value}{note}",
    )


def graph_options(parser: argparse.ArgumentParser) -> None:
    from graph_opt.core.base.kiefer import Spectrum
    from graph_opt.core.information.fim import Frame

    parser.add_argument('file', type=Path, help='pose graph in g2o format')
    convention_options(parser, Frame.LOCAL, Spectrum.ANCHORED, '')
    parser.add_argument('--json', action='store_true', help='print JSON')
    add_repair_information_option(parser)


def add_repair_information_option(parser: argparse.ArgumentParser) -> None:
    """``--repair-information``, for every command that reads g2o through :func:`load_graph`."""
    parser.add_argument(
        '--repair-information',
        action='store_true',
        help='project edge information that is not positive semi-definite onto the PSD cone '
        '(negative eigenvalues to 0) instead of refusing the file; counted in repaired_edges',
    )


def load_graph(
    path: Path, args: argparse.Namespace | None = None, bounds: Bounds | None = None
) -> PoseGraph:
    """Read a g2o file within ``bounds`` (default: the defaults), repairing its information
    if ``args.repair_information``.

    Repairs are warned about once on stderr and counted in ``args.repaired_edges`` (which
    :func:`print_json` adds to the JSON); so are quaternions normalised from a norm off 1
    (:data:`~graph_opt.core.graph.io.QUATERNION_NORM_TOLERANCE`), warned about once.
    """
    from graph_opt.core.base.limits import DEFAULT_BOUNDS
    from graph_opt.core.graph.io import read_g2o_file

    repair = bool(getattr(args, 'repair_information', False))
    read = read_g2o_file(path, repair_information=repair, bounds=bounds or DEFAULT_BOUNDS)
    if args is not None:
        args.repaired_edges = read.repaired_edges
    if read.repaired_edges:
        print(
            f'graph_opt: warning: {path}: the information of {read.repaired_edges} edges is '
            f'not positive semi-definite (smallest eigenvalue {read.smallest_eigenvalue:.3g}, '
            f'first on line {read.repaired_lines[0]}): projected onto the PSD cone',
            file=sys.stderr,
        )
    if read.normalised_lines:
        low, high = read.quaternion_norms
        count = len(read.normalised_lines)
        print(
            f'graph_opt: warning: {path}: {count} quaternions are not of unit norm (norms '
            f'{low:.6g} to {high:.6g}, first on line {read.normalised_lines[0]}): normalised',
            file=sys.stderr,
        )
    return read.graph


def fixed_digits(value: float, digits: int) -> str:
    """``value`` with ``digits`` decimals; ``-`` where it is not defined (NaN)."""
    return f'{value:.{digits}f}' if math.isfinite(value) else '-'


def format_value(value: float) -> str:
    """A criterion for the table; ``-`` where it is not defined (one vertex: NaN)."""
    return f'{value:.6g}' if math.isfinite(value) else '-'


def progress(total: int | None, label: str) -> Callable[[Iterator[int]], Iterator[int]]:
    """A progress bar on stderr, only when stderr is a terminal (never in pipes, logs, CI)."""
    from tqdm import tqdm

    show = sys.stderr.isatty()

    def wrap(steps: Iterator[int]) -> Iterator[int]:
        if not show:
            return steps
        return iter(tqdm(steps, total=total, desc=label, unit='step', delay=1.0, file=sys.stderr))

    return wrap
