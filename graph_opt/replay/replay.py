"""Offline replay: a bag's messages through the utility server's own engine, in timestamp order.

:func:`replay` opens a recording (:class:`~graph_opt.replay.bag_reader.BagReader`), hands every
input message to a :class:`~graph_opt.ros.engine.UtilityEngine` built with rosbags' message
classes, and collects what the live node would have published. The outputs can be written as a
new bag (the node's output topics and types, for Foxglove or RViz), as CSV, or summarized; the
plots of each candidate's utility over time are :mod:`graph_opt.plots.replay`'s.

Offline every message is processed. The live node's inputs have depth-1 queues, so a node that
is still scoring when two messages arrive on one topic drops the older; at recorded rate with
scoring faster than the gaps between messages, the two agree exactly (tested).
"""

from __future__ import annotations

import csv
import enum
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graph_opt.core.base.errors import BagError
from graph_opt.replay.bag_reader import BagContents, BagFault, BagMessage, BagReader
from graph_opt.replay.bag_writer import BagRecorder
from graph_opt.ros import conversions
from graph_opt.ros.engine import OUTPUTS, ScoredBatch, Status, UtilityEngine
from graph_opt.ros.message_definitions import jazzy_typestore
from graph_opt.ros.settings import ServerSettings, settings_from_yaml


class OutputFormat(enum.Enum):
    """Where :func:`replay` writes the utilities, chosen by the ``out`` path's suffix."""

    #: A rosbag2 bag (MCAP) of the node's output topics: ``OUT.mcap`` -> directory ``OUT/``.
    MCAP = '.mcap'
    #: One row per candidate and scoring.
    CSV = '.csv'

    @classmethod
    def of(cls, path: Path) -> OutputFormat:
        """The format of an output path, from its suffix.

        Raises
        ------
        BagError
            Another suffix.
        """
        for member in cls:
            if path.suffix.lower() == member.value:
                return member
        raise BagError(f'{path}: unknown output format (use .mcap or .csv)')


@dataclass(frozen=True, eq=False)
class ReplayOutput:
    """One scoring: when (the bag time of the message that caused it), after what, the result."""

    timestamp_ns: int
    topic: str
    scored: ScoredBatch


@dataclass(frozen=True)
class ReplayWarning:
    """A message the engine rejected or held, with the engine's warning."""

    timestamp_ns: int
    topic: str
    status: Status
    text: str


@dataclass(eq=False)
class ReplayResult:
    """Everything a replay produced."""

    contents: BagContents
    settings: ServerSettings
    outputs: list[ReplayOutput] = field(default_factory=list)
    warnings: list[ReplayWarning] = field(default_factory=list)
    #: Input messages fed to the engine.
    messages_read: int = 0
    #: Messages by status.
    status_counts: dict[Status, int] = field(default_factory=lambda: dict.fromkeys(Status, 0))
    #: When the bag broke part-way: the error (the outputs are those read before it).
    fault: BagFault | None = None

    @property
    def start_ns(self) -> int:
        """The bag's first timestamp (times in tables and plots are relative to it)."""
        return self.contents.start_ns


def run_engine(
    messages: Iterable[BagMessage], engine: UtilityEngine, result: ReplayResult
) -> ReplayResult:
    """Feed ``messages`` to ``engine`` in the order given and collect into ``result``."""
    for message in messages:
        received = message.timestamp_ns * 1e-9  # the recorder's receive time
        handled = engine.handle(message.kind, '/' + message.topic, message.msg, received)
        result.messages_read += 1
        result.status_counts[handled.status] += 1
        if handled.warning is not None:
            result.warnings.append(
                ReplayWarning(message.timestamp_ns, message.topic, handled.status, handled.warning)
            )
        for scored in handled.answers:
            result.outputs.append(ReplayOutput(message.timestamp_ns, message.topic, scored))
    return result


def _progress(messages: Iterator[BagMessage], total: int, enabled: bool) -> Iterator[BagMessage]:
    if not enabled:
        return messages
    from tqdm import tqdm

    bar = tqdm(messages, total=total, desc='replay', unit='msg', file=sys.stderr, disable=None)
    return iter(bar)


def replay(
    bag: Path | str,
    params_yaml: Path | str | None = None,
    out: Path | str | None = None,
    *,
    topic_remap: Mapping[str, str] | None = None,
    progress: bool = False,
) -> ReplayResult:
    """Replay a bag through the utility server's engine and collect (and write) the outputs.

    Parameters
    ----------
    bag
        A rosbag2 bag: directory with ``metadata.yaml``, or an ``.mcap`` / ``.db3`` file.
    params_yaml
        A ROS 2 parameters file for the server (as ``--params-file``); ``None``: defaults.
    out
        ``*.mcap``: write a bag of the node's output topics (see :func:`write_output_bag`);
        ``*.csv``: write :func:`write_csv`; ``None``: write nothing.
    topic_remap
        ``{bag topic: server topic}``, e.g. from :func:`~graph_opt.replay.bag_reader.parse_remap`.
    progress
        Show a progress bar on stderr.

    Returns
    -------
    ReplayResult
        The outputs in order, the rejected or held messages with their warnings.

    Raises
    ------
    BagError
        The bag cannot be opened, lacks a graph or candidate topic, has an input topic of another
        type, or an output cannot be written.
    ReplayFault
        The bag broke part-way: the outputs of the messages read before the fault were written
        (to ``out``) and are in the error's ``result``.
    ParseError
        ``params_yaml`` is not a valid parameters file.
    """
    settings = settings_from_yaml(params_yaml)
    out_path = None if out is None else Path(out)
    out_format = None if out_path is None else OutputFormat.of(out_path)
    with BagReader(bag, topic_remap) as reader:
        assert reader.contents is not None
        result = ReplayResult(reader.contents, settings)
        engine = UtilityEngine(settings, conversions.rosbags_output_types(jazzy_typestore()))
        total = reader.contents.input_message_count
        try:
            run_engine(_progress(reader.messages(), total, progress), engine, result)
        except BagFault as fault:
            result.fault = fault
    if out_path is not None:
        if out_format is OutputFormat.MCAP:
            write_output_bag(result, out_path)
        else:
            write_csv(result, out_path)
    if result.fault is not None:
        raise ReplayFault(result)
    return result


class ReplayFault(BagError):
    """The bag broke part-way; :attr:`result` holds what was replayed before the fault."""

    def __init__(self, result: ReplayResult) -> None:
        assert result.fault is not None
        self.result = result
        super().__init__(
            f'{result.fault}; kept the {len(result.outputs)} outputs of the '
            f'{result.messages_read} messages read before it'
        )


# ----------------------------------------------------------------------------- writers


def output_bag_path(out: Path) -> Path:
    """The bag directory :func:`write_output_bag` creates for ``OUT.mcap``: ``OUT/``."""
    return out.with_suffix('') if out.suffix.lower() == '.mcap' else out


def write_output_bag(result: ReplayResult, out: Path | str) -> Path:
    """Write the outputs as a rosbag2 MCAP bag with the live node's output topics and types.

    Topics ``/candidate_utilities``, ``/candidate_utilities/markers`` and ``/best_path``
    (transient local, as the node offers them); each message at the bag time of the input that
    caused it. Returns the bag directory (``OUT.mcap`` becomes ``OUT/OUT.mcap`` with its
    ``metadata.yaml``).

    Raises
    ------
    BagError
        The bag exists already or cannot be written.
    """
    path = output_bag_path(Path(out))
    typestore = jazzy_typestore()
    try:
        with BagRecorder(path, typestore) as bag:
            for spec in OUTPUTS.values():
                bag.add_topic('/' + spec.name, spec.msgtype, latched=spec.latched)
            for output in result.outputs:
                for kind, msg in output.scored.messages().items():
                    bag.write('/' + OUTPUTS[kind].name, output.timestamp_ns, msg)
    except OSError as exc:
        raise BagError(f'{path}: cannot write: {exc}') from None
    return path


CSV_COLUMNS = (
    'time_s',
    'timestamp_ns',
    'after_topic',
    'vertices',
    'edges',
    'candidate',
    'best',
    'stamp',
    'graph_stamp',
    'graph_latest_id',
    'rescore',
)


def utility_rows(result: ReplayResult) -> Iterator[list[object]]:
    """One row per candidate and scoring: :data:`CSV_COLUMNS`, then one utility per criterion."""
    for output in result.outputs:
        scored = output.scored
        time_s = (output.timestamp_ns - result.start_ns) * 1e-9
        for row, candidate_id in enumerate(scored.ids.tolist()):
            yield [
                f'{time_s:.9f}',
                output.timestamp_ns,
                output.topic,
                scored.node_count,
                scored.edge_count,
                candidate_id,
                int(row == scored.best),
                repr(scored.batch.stamp),
                repr(scored.graph.stamp),
                scored.graph.latest_id,
                int(scored.rescore),
                *(repr(float(v)) for v in scored.utilities[row]),
            ]


def write_csv(result: ReplayResult, out: Path | str) -> Path:
    """Write :func:`utility_rows` with a header (criteria named by the settings)."""
    path = Path(out)
    criteria = [c.value for c in result.settings.criteria]
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open('w', newline='', encoding='utf-8') as stream:
            writer = csv.writer(stream)
            writer.writerow([*CSV_COLUMNS, *criteria])
            writer.writerows(utility_rows(result))
    except OSError as exc:
        raise BagError(f'{path}: cannot write: {exc}') from None
    return path


def summary_lines(result: ReplayResult) -> list[str]:
    """A table of the replay: one line per scoring, the best candidate and the utility range."""
    contents = result.contents
    criterion = result.settings.criteria[0].value
    counts = ', '.join(f'{s.value} {n}' for s, n in result.status_counts.items() if n)
    criteria = ','.join(c.value for c in result.settings.criteria)
    lines = [
        f'{contents.path}: {result.messages_read} input messages ({counts or "none"}), '
        f'{len(result.outputs)} scorings, criteria {criteria} ({result.settings.utility.value})',
        f'{"time [s]":>9}  {"after":<34} {"vertices":>8} {"edges":>7} {"candidates":>10}  '
        f'{"best":>5} {"max " + criterion:>12} {"min " + criterion:>12}',
    ]
    lines[1:1] = [f'note: {note}' for note in contents.notes]
    for output in result.outputs:
        scored = output.scored
        column = scored.utilities[:, 0]
        finite = column[np.isfinite(column)]
        best = '-' if scored.best is None else str(int(scored.ids[scored.best]))
        high = f'{finite.max():.6g}' if finite.size else 'nan'
        low = f'{finite.min():.6g}' if finite.size else 'nan'
        lines.append(
            f'{(output.timestamp_ns - result.start_ns) * 1e-9:>9.3f}  {output.topic:<34} '
            f'{scored.node_count:>8} {scored.edge_count:>7} {len(scored.ids):>10}  '
            f'{best:>5} {high:>12} {low:>12}'
        )
    for warning in result.warnings:
        lines.append(
            f'{(warning.timestamp_ns - result.start_ns) * 1e-9:>9.3f}  {warning.topic}: '
            f'{warning.text}'
        )
    return lines


def print_summary(result: ReplayResult, write: Callable[[str], Any] = print) -> None:
    """Print :func:`summary_lines`."""
    for line in summary_lines(result):
        write(line)
