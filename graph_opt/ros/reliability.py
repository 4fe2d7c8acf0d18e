"""The utility server's bookkeeping: counters of what became of each message, and the hand-off
of scoring work to one worker thread (latest wins).

Pure Python (no rclpy), so both are tested without ROS; :mod:`graph_opt.ros.utility_server`
turns :func:`diagnostic_reports` into a ``diagnostic_msgs/DiagnosticArray``.
"""

from __future__ import annotations

import copy
import enum
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

from graph_opt.core.errors import GraphOptError, LimitError, MessageError
from graph_opt.ros.engine import EngineResult, Status

T = TypeVar('T')


class RejectReason(enum.Enum):
    """Why a message was refused, from the type of the error the engine returned."""

    #: :class:`~graph_opt.core.errors.LimitError`: over a ``max_*`` parameter, refused before
    #: its data was read.
    OVER_LIMIT = 'over_limit'
    #: :class:`~graph_opt.core.errors.MessageError`: a field is malformed or holds bad values
    #: (layout, labels, strides, NaN, ids, information, disconnected graph, short candidate).
    MALFORMED = 'malformed'
    #: Another :class:`~graph_opt.core.errors.GraphOptError` (from the core).
    INVALID = 'invalid'
    #: Not a ``GraphOptError``: a bug; logged with its traceback.
    UNEXPECTED = 'unexpected'

    @classmethod
    def of(cls, error: BaseException | None) -> RejectReason:
        """The reason for ``error``.

        Examples
        --------
        >>> RejectReason.of(LimitError('/t', 'layout.dim[0].size', 'too many')).value
        'over_limit'
        >>> RejectReason.of(ValueError('bug')).value
        'unexpected'
        """
        if isinstance(error, LimitError):
            return cls.OVER_LIMIT
        if isinstance(error, MessageError):
            return cls.MALFORMED
        if isinstance(error, GraphOptError):
            return cls.INVALID
        return cls.UNEXPECTED


class Level(enum.IntEnum):
    """Levels of ``diagnostic_msgs/DiagnosticStatus`` (same values)."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclass
class TopicCounters:
    """What became of the messages of one input topic, since the node started."""

    received: int = 0
    #: Converted and kept (scored, stored, waiting for its partner, or held unpaired).
    accepted: int = 0
    rejected: dict[RejectReason, int] = field(
        default_factory=lambda: dict.fromkeys(RejectReason, 0)
    )
    #: Accepted ``pose_graph/*`` messages held because the pair was not consistent.
    unpaired: int = 0
    last_rejection: str = ''

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


@dataclass
class ScoringCounters:
    """Scoring work: requested (a graph or batch made one due), done, dropped or failed."""

    graph_updates: int = 0
    batch_updates: int = 0
    requested: int = 0
    scored: int = 0
    #: Replaced by newer work before it started (latest wins).
    dropped_stale: int = 0
    failed: int = 0
    busy: bool = False
    #: Whether work waits in the slot (filled in by the node when it reports).
    pending: bool = False
    last_scoring_seconds: float = float('nan')
    #: From accepting the message that made the scoring due to publishing its outputs.
    last_latency_seconds: float = float('nan')
    last_failure: str = ''


class Counters:
    """Thread-safe counters of the server: per input topic and for scoring.

    Every change goes through a method; :meth:`snapshot` returns a consistent copy.
    ``version`` grows with every change (to log only when something changed).
    """

    def __init__(self, topics: Iterable[str]) -> None:
        self._lock = threading.Lock()
        self.topics = {topic: TopicCounters() for topic in topics}
        self.scoring = ScoringCounters()
        self.version = 0

    def add_topic(self, topic: str) -> None:
        """Report ``topic`` from the start, before its first message."""
        with self._lock:
            self.topics.setdefault(topic, TopicCounters())

    def message(
        self, topic: str, result: EngineResult | None, error: BaseException | None = None
    ) -> RejectReason | None:
        """Count one message from ``topic``: the engine's result, or an unexpected ``error``.

        Returns the reason when it was rejected.
        """
        with self._lock:
            counters = self.topics.setdefault(topic, TopicCounters())
            counters.received += 1
            self.version += 1
            if result is None or result.status is Status.REJECTED:
                failure = error if result is None else result.error
                reason = RejectReason.of(failure)
                counters.rejected[reason] += 1
                text = result.warning if result is not None and result.warning else str(failure)
                counters.last_rejection = text.splitlines()[0][:300] if text else reason.value
                return reason
            counters.accepted += 1
            if result.status is Status.HELD and result.warning is not None:
                counters.unpaired += 1
            if result.graph is not None:
                self.scoring.graph_updates += 1
            if result.kind.is_graph is False:
                self.scoring.batch_updates += 1
            return None

    def requested(self, replaced_pending: bool) -> None:
        """A scoring became due; ``replaced_pending``: it replaced one not yet started."""
        with self._lock:
            self.version += 1
            self.scoring.requested += 1
            if replaced_pending:
                self.scoring.dropped_stale += 1

    def started(self) -> None:
        with self._lock:
            self.scoring.busy = True

    def finished(self, seconds: float, latency: float | None, failure: str | None = None) -> None:
        """A scoring ended: published (``failure`` is ``None``) or failed."""
        with self._lock:
            self.version += 1
            scoring = self.scoring
            scoring.busy = False
            if failure is None:
                scoring.scored += 1
                scoring.last_scoring_seconds = seconds
                if latency is not None:
                    scoring.last_latency_seconds = latency
            else:
                scoring.failed += 1
                scoring.last_failure = failure.splitlines()[0][:300]

    def snapshot(self) -> tuple[dict[str, TopicCounters], ScoringCounters]:
        with self._lock:
            return copy.deepcopy(self.topics), copy.deepcopy(self.scoring)


@dataclass(frozen=True)
class Report:
    """One ``DiagnosticStatus``: name, level, message and key-value pairs (strings)."""

    name: str
    level: Level
    message: str
    values: tuple[tuple[str, str], ...]


def _seconds_ms(value: float) -> str:
    return 'nan' if value != value else f'{1e3 * value:.1f}'


def diagnostic_reports(
    node: str,
    topics: dict[str, TopicCounters],
    scoring: ScoringCounters,
    previous: tuple[dict[str, TopicCounters], ScoringCounters] | None = None,
) -> list[Report]:
    """One report per input topic (``<node>: <topic>``) and one for scoring (``<node>:
    scoring``).

    A topic's level is WARN when it rejected a message since the ``previous`` counters (ERROR
    for an unexpected exception), else OK; scoring's is WARN when a scoring failed since.

    Examples
    --------
    >>> reports = diagnostic_reports('s', {'/a': TopicCounters(received=2, accepted=2)},
    ...                              ScoringCounters())
    >>> [r.name for r in reports], dict(reports[0].values)['received'], reports[0].level.name
    (['s: /a', 's: scoring'], '2', 'OK')
    """
    before_topics, before_scoring = previous if previous is not None else ({}, ScoringCounters())
    reports = []
    for topic, c in topics.items():
        old = before_topics.get(topic, TopicCounters())
        values = [
            ('received', str(c.received)),
            ('accepted', str(c.accepted)),
            ('rejected', str(c.rejected_total)),
            *((f'rejected.{reason.value}', str(n)) for reason, n in c.rejected.items()),
            ('unpaired', str(c.unpaired)),
            ('last_rejection', c.last_rejection),
        ]
        level = Level.OK
        if c.rejected[RejectReason.UNEXPECTED] > old.rejected[RejectReason.UNEXPECTED]:
            level = Level.ERROR
        elif c.rejected_total > old.rejected_total:
            level = Level.WARN
        message = f'{c.received} received, {c.accepted} accepted, {c.rejected_total} rejected'
        reports.append(Report(f'{node}: {topic}', level, message, tuple(values)))
    s = scoring
    values = [
        ('graph_updates', str(s.graph_updates)),
        ('batch_updates', str(s.batch_updates)),
        ('requested', str(s.requested)),
        ('scored', str(s.scored)),
        ('dropped_stale', str(s.dropped_stale)),
        ('failed', str(s.failed)),
        ('busy', str(s.busy).lower()),
        ('pending', str(s.pending).lower()),
        ('last_scoring_ms', _seconds_ms(s.last_scoring_seconds)),
        ('last_latency_ms', _seconds_ms(s.last_latency_seconds)),
        ('last_failure', s.last_failure),
    ]
    message = (
        f'{s.scored} scored, {s.dropped_stale} dropped as stale, {s.failed} failed '
        f'of {s.requested} requested'
    )
    level = Level.WARN if s.failed > before_scoring.failed else Level.OK
    reports.append(Report(f'{node}: scoring', level, message, tuple(values)))
    return reports


def counters_summary(topics: dict[str, TopicCounters], scoring: ScoringCounters) -> str:
    """One log line: per topic ``received/accepted/rejected``, then scoring."""
    parts = [
        f'{topic} {c.received}/{c.accepted}/{c.rejected_total}'
        for topic, c in topics.items()
        if c.received
    ]
    return (
        'messages received/accepted/rejected: '
        + (', '.join(parts) if parts else 'none')
        + f'; scorings {scoring.scored} done, {scoring.dropped_stale} dropped as stale, '
        f'{scoring.failed} failed of {scoring.requested}'
    )


class LatestSlot(Generic[T]):
    """A one-item hand-off between threads: a newer item replaces one not yet taken.

    Examples
    --------
    >>> slot = LatestSlot()
    >>> slot.put('a'), slot.put('b'), slot.take(0.0)
    (False, True, 'b')
    >>> slot.close(); slot.take() is None
    True
    """

    def __init__(self) -> None:
        self._condition = threading.Condition()
        self._item: T | None = None
        self._closed = False

    def put(self, item: T) -> bool:
        """Offer ``item``; whether it replaced an item that had not been taken (stale)."""
        with self._condition:
            replaced = self._item is not None
            self._item = item
            self._condition.notify()
            return replaced

    @property
    def pending(self) -> bool:
        """Whether an item waits to be taken."""
        with self._condition:
            return self._item is not None

    def take(self, timeout: float | None = None) -> T | None:
        """Wait for an item and take it; ``None`` when closed (or after ``timeout``)."""
        with self._condition:
            self._condition.wait_for(lambda: self._item is not None or self._closed, timeout)
            if self._closed:
                return None
            item, self._item = self._item, None
            return item

    def close(self) -> None:
        """Wake the taker with ``None``; later items are ignored."""
        with self._condition:
            self._closed = True
            self._item = None
            self._condition.notify_all()
