"""The ``score`` command: utilities of candidate paths on a g2o graph, as the node scores them.

``python -m graph_opt score GRAPH.g2o (--candidates FILE.csv | --random N [--seed S])
[--criteria D,...] [--utility ...] [--params config.yaml] [--json]`` builds the expected graph
of every candidate with the utility server's model and parameters
(:mod:`graph_opt.ros.settings`, the defaults or a parameters file) and scores the batch with
the node's own :class:`~graph_opt.core.scoring.candidates.CandidateScorer`. It also times one
factorization of the current graph's reduced ``L_gamma``, the yardstick of scoring speed.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graph_opt.commands.arguments import positive_int, seed
from graph_opt.core.base.errors import GraphError, GraphOptError, ParseError
from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms
from graph_opt.core.base.limits import DEFAULT_BOUNDS, Bounds, coordinate_problem
from graph_opt.core.base.text import quoted
from graph_opt.core.graph.pose_graph import FloatArray, PoseGraph
from graph_opt.core.information.fim import edge_information
from graph_opt.core.information.laplacian import laplacian_matrix
from graph_opt.core.scoring.agreement import candidate_batch, typical_spacing
from graph_opt.core.scoring.candidates import CandidateScores, Utility
from graph_opt.ros.conversions import Limits
from graph_opt.ros.settings import ServerSettings, settings_from_yaml

#: Factorizations timed for ``seconds.factorization`` (their median).
_FACTORIZATION_REPEAT = 5
#: Times the graph state is prepared and the batch scored for ``seconds`` (medians).
_SCORE_REPEAT = 3


@dataclass(frozen=True)
class ScoreReport:
    """What the ``score`` command prints: one row per candidate and the timings."""

    ids: list[str]
    criteria: tuple[Criterion, ...]
    scores: CandidateScores
    seconds: dict[str, float]

    def as_json(self) -> dict[str, object]:
        """``{"candidates": [{"id", "utilities", "loop_closures"}], "seconds": {...},
        "notes": [...]}`` (``notes``: :attr:`CandidateScores.notes`, ``path i`` the ``i``-th
        candidate counting from 0)."""
        rows = [
            {
                'id': _json_id(name),
                'utilities': {
                    c.value: float(self.scores.utilities[i, j])
                    for j, c in enumerate(self.criteria)
                },
                'loop_closures': int(self.scores.loop_closures[i]),
            }
            for i, name in enumerate(self.ids)
        ]
        return {'candidates': rows, 'seconds': self.seconds, 'notes': list(self.scores.notes)}


def _json_id(name: str) -> int | str:
    try:
        return int(name)
    except ValueError:
        return name


#: A coordinate: an ASCII decimal number (``inf`` and ``nan`` are read, then refused as not
#: finite); ``float`` alone would take other scripts' digits and underscores too.
_NUMBER = re.compile(
    r'[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|inf(?:inity)?|nan)',
    re.ASCII | re.IGNORECASE,
)
#: A column name of a header row: ASCII letters first, then letters, digits, ``_ -.``.
_NAME = re.compile(r'[A-Za-z_][A-Za-z0-9_ .-]*', re.ASCII)


def _is_header(cells: list[str]) -> bool:
    """Whether a row is a row of column names: every cell a name, none a number."""
    return all(_NAME.fullmatch(c) and not _NUMBER.fullmatch(c) for c in cells)


def read_candidates(
    path: Path, bounds: Bounds = DEFAULT_BOUNDS, limits: Limits | None = None
) -> tuple[list[str], list[FloatArray]]:
    """Candidate polylines from a CSV of rows ``id,x,y[,z]``; the first row may be a header.

    Rows of one id are that candidate's points in order; candidates keep the order of their
    first row. The file is UTF-8; coordinates are ASCII decimal numbers within
    ``bounds.max_coordinate``. Only the first row can be a header, and only if every cell is a
    name (letters first, no number): any other row that does not read is refused. ``limits``
    (the node's ``max_candidates`` and ``max_points_per_candidate``) are checked row by row,
    before the points are kept.

    Raises
    ------
    ParseError
        For an unreadable or non-UTF-8 file, a row of the wrong width, a field over 131,072
        characters (the csv module's limit), a coordinate that is not an ASCII decimal number,
        not finite or beyond ``bounds``, a candidate mixing 2-D and 3-D points, more candidates
        or points than ``limits``, a candidate of one point or of zero length (named at its
        first row), naming the file, the line and the candidate; for a file with no
        candidates.
    """
    import io

    from graph_opt.core.graph.io import decode_text

    limits = limits if limits is not None else Limits()
    points: dict[str, list[list[float]]] = {}
    first_line: dict[str, int] = {}
    source = str(path)
    try:
        text = decode_text(path.read_bytes(), source)
    except OSError as exc:
        raise ParseError(source, None, f'cannot read: {exc.strerror or exc}') from None
    reader = csv.reader(io.StringIO(text, newline=''))
    first = True
    while True:
        try:
            row = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:
            raise ParseError(source, reader.line_num, f'not CSV: {exc}') from None
        line = reader.line_num
        # ASCII spaces and tabs only: a no-break space or a line break inside a quoted cell
        # is not part of an ASCII decimal number
        cells = [cell.strip(' \t') for cell in row]
        if not cells or not any(cells) or cells[0].startswith('#'):
            continue
        header, first = first and _is_header(cells), False
        if header:
            continue
        name = cells[0]
        who = f'candidate {quoted(name, 40)}'
        if len(cells) not in (3, 4):
            raise ParseError(source, line, f'{who}: expected id,x,y[,z], got {len(cells)} fields')
        bad = next((c for c in cells[1:] if not _NUMBER.fullmatch(c)), None)
        if bad is not None:
            raise ParseError(source, line, f'{who}: not an ASCII decimal number: {quoted(bad)}')
        coordinates = [float(cell) for cell in cells[1:]]
        if not all(math.isfinite(v) for v in coordinates):
            raise ParseError(source, line, f'{who}: not finite: {_shown(cells[1:])}')
        far = coordinate_problem([coordinates], bounds.max_coordinate)
        if far is not None:
            raise ParseError(source, line, f'{who}: {far[1]}')
        rows = points.get(name)
        if rows is None:
            if limits.max_candidates is not None and len(points) >= limits.max_candidates:
                raise ParseError(
                    source, line, f'{who}: more than max_candidates {limits.max_candidates}'
                )
            rows = points[name] = []
            first_line[name] = line
        elif len(rows[0]) != len(coordinates):
            raise ParseError(source, line, f'{who} mixes 2-D and 3-D points')
        most = limits.max_points_per_candidate
        if most is not None and len(rows) >= most:
            raise ParseError(source, line, f'{who}: more than max_points_per_candidate {most}')
        rows.append(coordinates)
    if not points:
        raise ParseError(source, None, 'no candidates')
    paths = [np.array(rows, dtype=np.float64) for rows in points.values()]
    for name, path_points in zip(points, paths, strict=True):
        # the node's checks of a candidate (at least two points, not all in one place)
        who = f'candidate {quoted(name, 40)}'
        if path_points.shape[0] < 2:
            reason = f'a candidate needs at least two points, got {path_points.shape[0]}'
            raise ParseError(source, first_line[name], f'{who}: {reason}')
        if not (np.diff(path_points, axis=0) != 0.0).any():
            reason = 'zero length (all its points coincide)'
            raise ParseError(source, first_line[name], f'{who}: {reason}')
    return list(points), paths


def _shown(cells: list[str]) -> str:
    """Cells for an error message, each cut to 40 characters."""
    return '[' + ', '.join(quoted(c, 40) for c in cells) + ']'


def random_candidates(graph: PoseGraph, count: int, seed: int) -> list[FloatArray]:
    """``count`` paths of the ``agreement`` generator: 10 median odometry steps long."""
    if graph.poses is None:
        raise GraphOptError('random candidates need vertex poses')
    length = 10.0 * typical_spacing(graph)
    return candidate_batch(graph, count, length, np.random.default_rng(seed)).paths


def timed_cold_score(
    graph: PoseGraph, settings: ServerSettings, paths: Sequence[FloatArray]
) -> tuple[CandidateScores, float, float]:
    """One cold ``score``: a new scorer for ``graph``, its current criteria, then the batch.

    Nothing is kept from an earlier scorer: the edge weights and Laplacians that
    :mod:`~graph_opt.core.information.edge_weights` and
    :mod:`~graph_opt.core.information.kept_laplacians` keep for a growing graph are dropped first.
    Returns the batch's scores and the seconds of the two parts (prepare, batch), as the command
    and the benchmarks time them.
    """
    from graph_opt.core.information import edge_weights

    edge_weights.forget()
    start = time.perf_counter()
    scorer = settings.scorer(graph)
    scorer.current()
    prepared = time.perf_counter()
    scores = scorer.evaluate(paths, settings.utility)
    return scores, prepared - start, time.perf_counter() - prepared


def factorization_seconds(graph: PoseGraph, settings: ServerSettings) -> float:
    """Median time of one factorization of the current reduced ``L_gamma``, as the scorer
    factors it: ``qdldl`` in its AMD order, the ordering included, given the upper triangle
    the scorer assembles (:class:`~graph_opt.core.linalg.block_factor.Factor`,
    :mod:`~graph_opt.core.linalg.ordering`).

    The weights are the first criterion's.
    """
    from graph_opt.core.linalg.block_factor import Factor
    from graph_opt.core.linalg.ordering import Ordering

    phi = edge_information(graph, settings.frame)
    upper = laplacian_matrix(graph, kiefer_matrix_norms(phi, settings.criteria[0])).reduced_upper
    if upper.shape[0] == 0:
        return 0.0
    times = []
    for _ in range(_FACTORIZATION_REPEAT):
        start = time.perf_counter()
        if Factor(upper, ordering=Ordering.AMD, upper=True).lu is None:
            return math.nan  # singular: a disconnected graph (or zero information)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def score_graph(
    graph: PoseGraph,
    paths: Sequence[FloatArray],
    ids: Sequence[str],
    settings: ServerSettings,
) -> ScoreReport:
    """Score ``paths`` on ``graph`` with the server's ``settings``, timed.

    ``seconds``: ``prepare`` builds the graph state (factorizations and current criteria),
    ``score`` is the whole batch on the prepared graph, ``factorization`` one factorization
    of the current reduced ``L_gamma`` (:func:`factorization_seconds`, NaN when singular).
    Each is the median of a few runs (the state is built afresh each time; every run gives the
    same utilities), so that one busy moment of a shared machine does not decide the ratios.

    Raises
    ------
    GraphOptError
        For a graph without poses or a bad path (:class:`~graph_opt.core.base.errors.GraphError`).
    """
    prepare_times, score_times = [], []
    for _ in range(_SCORE_REPEAT):
        scores, prepare, score = timed_cold_score(graph, settings, paths)
        prepare_times.append(prepare)
        score_times.append(score)
    seconds = {
        'prepare': float(np.median(prepare_times)),
        'score': float(np.median(score_times)),
        'factorization': factorization_seconds(graph, settings),
    }
    return ScoreReport(list(ids), settings.criteria, scores, seconds)


def graph_over_limits(graph: PoseGraph, settings: ServerSettings) -> str | None:
    """Why ``graph`` is beyond the node's limits in ``settings`` (``max_nodes``,
    ``max_edges``, the bounds), quoting the limits in force; ``None`` when within."""
    from graph_opt.core.base.limits import graph_problem

    limits = settings.limits
    if limits.max_nodes is not None and graph.node_count > limits.max_nodes:
        return f'{graph.node_count} vertices, over max_nodes {limits.max_nodes}'
    if limits.max_edges is not None and graph.edge_count > limits.max_edges:
        return f'{graph.edge_count} edges, over max_edges {limits.max_edges}'
    return graph_problem(graph, settings.bounds)


def _settings(args: argparse.Namespace) -> ServerSettings:
    import dataclasses

    settings = settings_from_yaml(args.params)
    changes: dict[str, object] = {}
    try:
        if args.criteria is not None:
            option = '--criteria'
            criteria = [Criterion.parse(name) for name in args.criteria.split(',') if name]
            if not criteria:
                raise GraphOptError('--criteria names no criterion')
            changes['criteria'] = tuple(dict.fromkeys(criteria))
        if args.utility is not None:
            option = '--utility'
            changes['utility'] = Utility.parse(args.utility)
    except ValueError as exc:
        raise GraphOptError(f'{option}: {exc}') from None
    return dataclasses.replace(settings, **changes)  # type: ignore[arg-type]


def _format(value: float) -> str:
    return f'{value:.6g}' if math.isfinite(value) else '-'


def run_score(args: argparse.Namespace) -> int:
    """The ``score`` command."""
    from graph_opt.commands.common import load_graph, print_json

    settings = _settings(args)
    graph = load_graph(args.file, args, settings.bounds)
    if graph.poses is None:
        raise GraphOptError(f'{args.file}: scoring candidates needs vertex poses')
    over = graph_over_limits(graph, settings)
    if over is not None:
        raise GraphOptError(f'{args.file}: {over}')
    if args.candidates is not None:
        ids, paths = read_candidates(args.candidates, settings.bounds, settings.limits)
    else:
        most = settings.limits.max_candidates
        if most is not None and args.random > most:
            raise GraphOptError(f'--random {args.random}: over max_candidates {most}')
        paths = random_candidates(graph, args.random, args.seed)
        ids = [str(i) for i in range(len(paths))]
    try:
        report = score_graph(graph, paths, ids, settings)
    except GraphError as exc:  # the graph's information beside the model's: name the graph
        raise GraphError(f'{args.file}: {exc}') from None
    if args.json:
        print_json(report.as_json(), args)
        return 0
    heads = [c.value for c in report.criteria]
    print(f'{"id":>8}  ' + '  '.join(f'{h:>12}' for h in heads) + f'  {"loops":>5}')
    for i, name in enumerate(report.ids):
        values = '  '.join(f'{_format(v):>12}' for v in report.scores.utilities[i])
        print(f'{name:>8}  {values}  {int(report.scores.loop_closures[i]):>5}')
    s = report.seconds
    ratio = s['score'] / s['factorization'] if s['factorization'] > 0 else math.nan
    one = _format(s['factorization'])
    print(
        f'seconds: prepare {s["prepare"]:.4f}, score {s["score"]:.4f} '
        f'({len(paths)} candidates), one factorization {one} '
        f'(score = {_format(ratio)} factorizations)'
    )
    for note in report.scores.notes:
        print(f'note: {note}')
    return 0


def add_score_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``score`` subcommand to ``python -m graph_opt``'s subparsers."""
    parser = sub.add_parser(
        'score',
        help="score candidate paths on a graph with the utility server's model and engine",
        description=__doc__.splitlines()[0] if __doc__ else None,
    )
    parser.add_argument('file', type=Path, help='pose graph in g2o format')
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        '--candidates', type=Path, metavar='FILE.csv', help='rows id,x,y[,z], points in order'
    )
    source.add_argument(
        '--random',
        type=positive_int,
        metavar='N',
        help="N paths of the agreement command's generator",
    )
    parser.add_argument('--seed', type=seed, default=0, help='seed of --random')
    parser.add_argument(
        '--criteria', default=None, help='comma-separated criteria (default: the parameters)'
    )
    parser.add_argument(
        '--utility', default=None, help='absolute, gain or gain_per_metre (default: parameters)'
    )
    parser.add_argument(
        '--params', type=Path, default=None, metavar='YAML', help='server parameters file'
    )
    parser.add_argument('--json', action='store_true', help='print JSON')
    from graph_opt.commands.common import add_repair_information_option

    add_repair_information_option(parser)
    parser.set_defaults(run=run_score)
