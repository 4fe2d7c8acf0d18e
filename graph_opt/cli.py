"""Command line: ``python -m graph_opt <command>``, thin over library functions.

Known errors (:class:`~graph_opt.core.errors.GraphOptError`) print as one line on stderr and
exit with code 2; anything else keeps its traceback.

Start-up: only the chosen command's options are built, so only its modules are imported
(``python -m graph_opt --help`` imports neither numpy nor scipy); modules needed by one
command alone are imported inside it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from graph_opt.arguments import (
    OneLineParser,
    every_option,
    output_directory,
    positive_int,
    seed,
)
from graph_opt.core.errors import GraphOptError

if TYPE_CHECKING:
    from graph_opt.core.criteria import Spectrum
    from graph_opt.core.experiment import ExperimentResult
    from graph_opt.core.fim import Frame
    from graph_opt.core.pose_graph import PoseGraph

EXIT_INPUT_ERROR = 2


def _json_safe(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def _print_json(payload: dict[str, object], args: argparse.Namespace | None = None) -> None:
    """``payload`` as JSON on stdout, with ``repaired_edges`` when :func:`_load` read a file."""
    if args is not None and hasattr(args, 'repaired_edges'):
        payload = {**payload, 'repaired_edges': args.repaired_edges}
    json.dump(_json_safe(payload), sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write('\n')


def _convention_options(
    parser: argparse.ArgumentParser, frame: Frame, spectrum: Spectrum, note: str
) -> None:
    """``--frame`` and ``--spectrum`` with their defaults."""
    from graph_opt.core.criteria import Spectrum
    from graph_opt.core.fim import Frame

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


def _graph_options(parser: argparse.ArgumentParser) -> None:
    from graph_opt.core.criteria import Spectrum
    from graph_opt.core.fim import Frame

    parser.add_argument('file', type=Path, help='pose graph in g2o format')
    _convention_options(parser, Frame.LOCAL, Spectrum.ANCHORED, '')
    parser.add_argument('--json', action='store_true', help='print JSON')
    add_repair_information_option(parser)


def add_repair_information_option(parser: argparse.ArgumentParser) -> None:
    """``--repair-information``, for every command that reads g2o through :func:`_load`."""
    parser.add_argument(
        '--repair-information',
        action='store_true',
        help='project edge information that is not positive semi-definite onto the PSD cone '
        '(negative eigenvalues to 0) instead of refusing the file; counted in repaired_edges',
    )


def _load(path: Path, args: argparse.Namespace | None = None) -> PoseGraph:
    """Read a g2o file, repairing its information if ``args.repair_information``.

    Repairs are warned about once on stderr and counted in ``args.repaired_edges`` (which
    :func:`_print_json` adds to the JSON).
    """
    from graph_opt.core.io import read_g2o_file

    repair = bool(getattr(args, 'repair_information', False))
    read = read_g2o_file(path, repair_information=repair)
    if args is not None:
        args.repaired_edges = read.repaired_edges
    if read.repaired_edges:
        print(
            f'graph_opt: warning: {path}: the information of {read.repaired_edges} edges is '
            f'not positive semi-definite (smallest eigenvalue {read.smallest_eigenvalue:.3g}, '
            f'first on line {read.repaired_lines[0]}): projected onto the PSD cone',
            file=sys.stderr,
        )
    return read.graph


def _fixed(value: float, digits: int) -> str:
    """``value`` with ``digits`` decimals; ``-`` where it is not defined (NaN)."""
    return f'{value:.{digits}f}' if math.isfinite(value) else '-'


def _format_value(value: float) -> str:
    """A criterion for the table; ``-`` where it is not defined (one vertex: NaN)."""
    return f'{value:.6g}' if math.isfinite(value) else '-'


def run_criteria(args: argparse.Namespace) -> int:
    """The ``criteria`` command."""
    from graph_opt.core.analysis import analyse_graph
    from graph_opt.core.criteria import ALL_CRITERIA, Spectrum
    from graph_opt.core.fim import Frame
    from graph_opt.core.gauged import Method

    graph = _load(args.file, args)
    report = analyse_graph(graph, Frame(args.frame), Spectrum(args.spectrum), Method(args.method))
    if args.json:
        _print_json(report.as_json(), args)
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
            f'{c.value:>9}  {_format_value(report.fim[c]):>14}  '
            f'{_format_value(report.laplacian[c]):>14}  {_format_value(lo):>14}  '
            f'{_format_value(hi):>14}'
        )
    print(f'seconds: FIM {report.seconds["fim"]:.3f}, Laplacian {report.seconds["laplacian"]:.3f}')
    if report.accuracy_notes:
        print('accuracy NOT certified: ' + '; '.join(report.accuracy_notes))
    else:
        print('accuracy: certified (converged solves, eigenpair residuals below 1e-6)')
    return 0


def _progress(total: int | None, label: str) -> Callable[[Iterator[int]], Iterator[int]]:
    """A progress bar on stderr, only when stderr is a terminal (never in pipes, logs, CI)."""
    from tqdm import tqdm

    show = sys.stderr.isatty()

    def wrap(steps: Iterator[int]) -> Iterator[int]:
        if not show:
            return steps
        return iter(tqdm(steps, total=total, desc=label, unit='step', delay=1.0, file=sys.stderr))

    return wrap


def format_table_row(name: str, result: ExperimentResult) -> str:
    """The paper's Table I row: n, m, d, median % errors, accumulated seconds, time reduction."""
    from graph_opt.core.criteria import ALL_CRITERIA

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


TABLE_HEADER = (
    'dataset | n | m | d | ΔẼ | ΔT | ΔD | ΔA | ΔE | t(Y) | t(L_γ) | Δt | trend Ẽ/T/D/A/E'
)


def _print_constants(graph: PoseGraph, result: ExperimentResult) -> None:
    """Eq. 34's constants ``||Phi_bar||_p`` and the measured ratios ``X(Y) / X(L)``."""
    from graph_opt.core.criteria import ALL_CRITERIA, kiefer_matrix_norms
    from graph_opt.core.fim import constant_information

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
        print(f'{c.value:>9}  {constant:>14.10g}  {ratio:>20.10g}  {errors[c]:>22.2e}')


def run_experiment_command(args: argparse.Namespace) -> int:
    """The ``experiment`` command."""
    output_directory(args.plot, '--plot')
    from graph_opt.core.criteria import ALL_CRITERIA, Spectrum
    from graph_opt.core.experiment import run_experiment
    from graph_opt.core.fim import Frame, Information, with_information
    from graph_opt.core.growth import Weighting, until_first_loop

    information = Information(args.information)
    if information is Information.CONSTANT and Frame(args.frame) is not Frame.LOCAL:
        raise GraphOptError('--information constant sets every Phi_j itself: use --frame local')
    graph = with_information(_load(args.file, args), information)
    if args.until_first_loop:
        graph = until_first_loop(graph)
    result = run_experiment(
        graph,
        every=args.every,
        frame=Frame(args.frame),
        spectrum=Spectrum(args.spectrum),
        laplacian_only=args.laplacian_only,
        progress=_progress(graph.node_count - 1, args.file.stem),
        weighting=Weighting(args.weights),
    )
    if args.plot is not None:
        from graph_opt.plots import plot_experiment

        for path in plot_experiment(result, args.plot, args.file.stem):
            print(f'wrote {path}', file=sys.stderr)
    if args.json:
        payload = result.as_json()
        payload['information'] = information.value
        if information is Information.CONSTANT:
            from graph_opt.core.criteria import kiefer_matrix_norms
            from graph_opt.core.fim import constant_information

            phi = constant_information(graph.group)
            payload['constant_information'] = phi.tolist()
            payload['proportionality'] = {
                c.value: float(kiefer_matrix_norms(phi[None], c)[0]) for c in ALL_CRITERIA
            }
        _print_json(payload, args)
        return 0
    print(TABLE_HEADER)
    print(format_table_row(args.file.stem, result))
    print(accuracy_line(result))
    if information is Information.CONSTANT:
        _print_constants(graph, result)
    return 0


def run_paper_table(args: argparse.Namespace) -> int:
    """The ``paper-table`` command: Table I of the paper beside its reproduction."""
    from graph_opt.core.criteria import Spectrum
    from graph_opt.core.fim import Frame
    from graph_opt.paper import MARKDOWN_HEADER, PAPER_TABLE, markdown_rows, reproduce

    frame, spectrum = Frame(args.frame), Spectrum(args.spectrum)
    label = f'graph_opt, {frame.value}, {spectrum.value}'
    output_directory(args.json_dir, '--json-dir')
    lines = list(MARKDOWN_HEADER)
    payload: dict[str, object] = {}
    for dataset in args.datasets:
        if dataset not in PAPER_TABLE:
            raise GraphOptError(f'no published row for {dataset!r} (have {sorted(PAPER_TABLE)})')
        every = args.every.get(dataset, 1) if isinstance(args.every, dict) else args.every
        result = reproduce(dataset, every, frame, spectrum, _progress(None, dataset))
        lines += markdown_rows(dataset, result, label + (f', every {every}' if every > 1 else ''))
        payload[dataset] = {**result.as_json(), 'every': every}
        if args.json_dir is not None:
            with open(args.json_dir / f'{dataset}.json', 'w', encoding='utf-8') as out:
                json.dump(_json_safe(payload[dataset]), out, indent=1, allow_nan=False)
        print(lines[-2], lines[-1], sep='\n', file=sys.stderr)
    print('\n'.join(lines))
    return 0


def run_agreement(args: argparse.Namespace) -> int:
    """The ``agreement`` command: do Y and L_gamma rank candidate batches alike?"""
    from graph_opt.core.agreement import ranking_agreement
    from graph_opt.core.criteria import ALL_CRITERIA, Spectrum
    from graph_opt.core.fim import Frame

    graph = _load(args.file, args)
    if graph.poses is None:
        raise GraphOptError(f'{args.file}: agreement needs vertex poses')
    result = ranking_agreement(
        graph,
        batches=args.batches,
        candidates=args.candidates,
        frame=Frame(args.frame),
        spectrum=Spectrum(args.spectrum),
        seed=args.seed,
        progress=_progress(args.batches, args.file.stem),
    )
    payload = {'dataset': args.file.stem, **result.as_json()}
    if args.json:
        _print_json(payload, args)
        return 0
    print(f'{args.file.stem}: {result.batches} batches of {result.candidates} candidates')
    print(f'{"criterion":>9}  {"top-1 agreement":>15}  {"Kendall tau":>11}')
    for c in ALL_CRITERIA:
        top1, tau = _fixed(result.top1[c], 2), _fixed(result.kendall_tau[c], 3)
        print(f'{c.value:>9}  {top1:>15}  {tau:>11}')
    return 0


def _add_criteria_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from graph_opt.core.gauged import Method

    criteria = sub.add_parser('criteria', help=COMMANDS['criteria'])
    _graph_options(criteria)
    criteria.add_argument(
        '--method',
        choices=[m.value for m in Method],
        default=Method.SPARSE.value,
        help='how criteria of Y are computed: sparse (default), dense (accurate reference) or '
        "eigh (dense eigvalsh, the paper's way)",
    )
    criteria.set_defaults(run=run_criteria)


def _add_experiment_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    experiment = sub.add_parser('experiment', help=COMMANDS['experiment'])
    _graph_options(experiment)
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


def _add_paper_table_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from graph_opt.core.criteria import Spectrum
    from graph_opt.core.fim import Frame

    table = sub.add_parser('paper-table', help=COMMANDS['paper-table'])
    table.add_argument(
        'datasets', nargs='*', default=['MITb', 'CSAIL', 'INTEL', 'garage'], help='bundled names'
    )
    _convention_options(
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


def _add_agreement_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    agreement = sub.add_parser('agreement', help=COMMANDS['agreement'])
    _graph_options(agreement)
    agreement.add_argument('--batches', type=positive_int, default=8, help='growth steps sampled')
    agreement.add_argument('--candidates', type=positive_int, default=20, help='paths per batch')
    agreement.add_argument('--seed', type=seed, default=0, help='seed of the path generator')
    agreement.set_defaults(run=run_agreement)


def _add_external_parser(
    sub: argparse._SubParsersAction[argparse.ArgumentParser], command: str
) -> None:
    import importlib

    module, function = _EXTERNAL[command]
    getattr(importlib.import_module(module), function)(sub)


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
}
#: Commands whose options are built in other modules: (module, function).
_EXTERNAL = {
    'replay': ('graph_opt.replay.command', 'add_replay_parser'),
    'paper-figures': ('graph_opt.figures', 'add_paper_figures_parser'),
    'score': ('graph_opt.score', 'add_score_parser'),
    'simulate': ('graph_opt.simulate', 'add_simulate_parser'),
    'demo': ('graph_opt.demo', 'add_demo_parser'),
}
_BUILDERS: dict[str, Callable[[argparse._SubParsersAction[argparse.ArgumentParser]], None]] = {
    'criteria': _add_criteria_parser,
    'experiment': _add_experiment_parser,
    'paper-table': _add_paper_table_parser,
    'agreement': _add_agreement_parser,
}


def build_parser(commands: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser of ``python -m graph_opt``.

    Parameters
    ----------
    commands
        Commands whose options are built (importing their modules); the others appear with
        their help line only. ``None``: all.
    """
    parser = OneLineParser(
        prog='graph_opt', description='Optimality criteria of pose graphs and their Laplacians.'
    )
    sub = parser.add_subparsers(dest='command', required=True)
    for name, text in COMMANDS.items():
        if commands is not None and name not in commands:
            sub.add_parser(name, help=text)
        elif name in _BUILDERS:
            _BUILDERS[name](sub)
        else:
            _add_external_parser(sub, name)
    return parser


def _chosen_command(argv: Sequence[str]) -> list[str]:
    """The command named by ``argv`` (its first word not starting with ``-``), if any."""
    for word in argv:
        if not word.startswith('-'):
            return [word] if word in COMMANDS else []
    return []


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m graph_opt``: its exit code.

    0 on success; 2 for a bad argument (argparse's one line naming the option, raised while
    parsing, before any work) or a :class:`~graph_opt.core.errors.GraphOptError` (one line
    naming the file and line, the option or the parameter). Anything else keeps its traceback.
    """
    words = sys.argv[1:] if argv is None else list(argv)
    try:
        args = build_parser(_chosen_command(words)).parse_args(words)
    except SystemExit as exc:  # argparse: --help (0) or a bad argument (2), already printed
        return exc.code if isinstance(exc.code, int) else EXIT_INPUT_ERROR
    from graph_opt.threads import single_threaded_blas

    try:
        with single_threaded_blas():
            return int(args.run(args))
    except GraphOptError as exc:
        print(f'graph_opt {args.command}: error: {exc}', file=sys.stderr)
        return EXIT_INPUT_ERROR


def _main_with(command: str) -> int:
    return main([command, *sys.argv[1:]])


def criteria_main() -> int:
    """Entry point of the ``criteria`` executable (``ros2 run graph_opt criteria``)."""
    return _main_with('criteria')


def experiment_main() -> int:
    """Entry point of the ``experiment`` executable (``ros2 run graph_opt experiment``)."""
    return _main_with('experiment')


def replay_main() -> int:
    """Entry point of the ``replay`` executable (``ros2 run graph_opt replay``)."""
    return _main_with('replay')
