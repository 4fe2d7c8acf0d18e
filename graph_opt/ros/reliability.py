"""The utility server's bookkeeping: counters of what became of each message, the hand-off of
scoring work to one worker thread (:class:`ScoringQueue`: every new batch answered, re-scorings
latest-wins) and the filter that uses a message delivered to two subscriptions once.

Pure Python (no rclpy), so both are tested without ROS; :mod:`graph_opt.ros.utility_server`
turns :func:`diagnostic_reports` into a ``diagnostic_msgs/DiagnosticArray``.
"""

from __future__ import annotations

import copy
import enum
import threading
from collections import OrderedDict, deque
from collections.abc import Hashable, Iterable
from dataclasses import dataclass, field, replace

from graph_opt.core.base.errors import FrameMismatchError, GraphOptError, LimitError, MessageError
from graph_opt.ros.engine import EngineResult, ScoringJob, Status


class RejectReason(enum.Enum):
    """Why a message was refused, from the type of the error the engine returned."""

    #: :class:`~graph_opt.core.base.errors.LimitError`: over a ``max_*`` parameter, refused before
    #: its data was read.
    OVER_LIMIT = 'over_limit'
    #: :class:`~graph_opt.core.base.errors.FrameMismatchError`: stamped in a frame other than
    #: ``map_frame``.
    WRONG_FRAME = 'wrong_frame'
    #: :class:`~graph_opt.core.base.errors.MessageError`: a field is malformed or holds bad values
    #: (layout, labels, strides, NaN, ids, information, disconnected graph, short candidate).
    MALFORMED = 'malformed'
    #: Another :class:`~graph_opt.core.base.errors.GraphOptError` (from the core).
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
        if isinstance(error, FrameMismatchError):
            return cls.WRONG_FRAME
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
    #: Messages delivered twice (to the transient-local and the volatile subscription) and
    #: used once; not counted in ``received``.
    duplicates: int = 0
    #: Edges of the latest edges message whose information was made PSD (ExplORB-SLAM).
    repaired_edges: int = 0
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
    #: Dropped before it started: a re-scoring superseded by newer work, or the oldest batch
    #: when more than ``max_pending_batches`` waited.
    dropped_stale: int = 0
    failed: int = 0
    busy: bool = False
    #: Scorings waiting in the queue (filled in by the node when it reports).
    pending: int = 0
    last_scoring_seconds: float = float('nan')
    #: From accepting the message that made the scoring due to publishing its outputs.
    last_latency_seconds: float = float('nan')
    last_failure: str = ''
    #: Whether the latest scoring failed (until one succeeds).
    failing: bool = False
    #: Final replies to batches on ``candidate_utilities/status``, by code (``answered``,
    #: ``superseded``, ``no_graph_yet``, ``scoring_failed``, a rejection reason); replies to
    #: re-scorings as ``rescore_<code>``.
    replies: dict[str, int] = field(default_factory=dict)
    #: The latest batch's final reply: its code, stamp [s] and reason ('' before any).
    last_reply: str = ''
    last_reply_stamp: float = float('nan')
    last_reply_reason: str = ''
    #: Seconds since the node started (filled in by the node when it reports).
    uptime_seconds: float = 0.0
    #: ``use_sim_time`` is on and no ``/clock`` has come yet (filled in by the node).
    waiting_for_clock: bool = False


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
            if result.unpaired:
                counters.unpaired += 1
            if result.repaired_edges is not None:
                counters.repaired_edges = result.repaired_edges
            if result.graph is not None:
                self.scoring.graph_updates += 1
            if result.kind is not None and not result.kind.is_graph:
                self.scoring.batch_updates += 1
            return None

    def duplicate(self, topic: str) -> None:
        """A message of ``topic`` arrived a second time (on the other subscription)."""
        with self._lock:
            self.topics.setdefault(topic, TopicCounters()).duplicates += 1

    def requested(self, dropped: int) -> None:
        """A scoring became due; ``dropped`` waiting ones were dropped for it."""
        with self._lock:
            self.version += 1
            self.scoring.requested += 1
            self.scoring.dropped_stale += dropped

    def dropped(self, count: int) -> None:
        """``count`` requested scorings were dropped after they were queued (expired)."""
        with self._lock:
            self.version += 1
            self.scoring.dropped_stale += count

    def started(self) -> None:
        with self._lock:
            self.scoring.busy = True

    def finished(self, seconds: float, latency: float | None, failure: str | None = None) -> None:
        """A scoring ended: published (``failure`` is ``None``) or failed."""
        with self._lock:
            self.version += 1
            scoring = self.scoring
            scoring.busy = False
            scoring.failing = failure is not None
            if failure is None:
                scoring.scored += 1
                scoring.last_scoring_seconds = seconds
                if latency is not None:
                    scoring.last_latency_seconds = latency
            else:
                scoring.failed += 1
                scoring.last_failure = failure.splitlines()[0][:300]

    def replied(self, code: str, final: bool, stamp: float, reason: str) -> None:
        """A reply went out on ``candidate_utilities/status``; ``final``: a batch's first
        (answered or refused), not a re-scoring."""
        with self._lock:
            self.version += 1
            scoring = self.scoring
            key = code if final else f'rescore_{code}'
            scoring.replies[key] = scoring.replies.get(key, 0) + 1
            if final:
                scoring.last_reply = code
                scoring.last_reply_stamp = stamp
                scoring.last_reply_reason = reason.splitlines()[0][:300] if reason else ''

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


@dataclass(frozen=True)
class HealthThresholds:
    """When the scoring report stops being OK (see :func:`diagnostic_reports`)."""

    #: WARN while no graph has arrived this long after start [s].
    no_graph_seconds: float = float('inf')
    #: WARN while at least this many batches wait.
    pending_batches: int = 2**31


def scoring_health(scoring: ScoringCounters, thresholds: HealthThresholds) -> tuple[Level, str]:
    """The level of the scoring report and why ('' when OK).

    ERROR while the latest scoring failed; WARN while ``use_sim_time`` has no ``/clock`` yet,
    while no graph has arrived
    ``no_graph_seconds`` after start, while ``pending_batches`` or more wait, or while the
    latest batch's final reply was a refusal; else OK. Every condition that holds is named.

    Examples
    --------
    >>> scoring_health(ScoringCounters(uptime_seconds=12.0), HealthThresholds(10.0, 5))
    (<Level.WARN: 1>, 'no graph 12 s after start')
    >>> scoring_health(ScoringCounters(graph_updates=1, failing=True), HealthThresholds())[0]
    <Level.ERROR: 2>
    """
    s = scoring
    reasons: list[tuple[Level, str]] = []
    if s.failing:
        reasons.append((Level.ERROR, f'scoring failed: {s.last_failure}'))
    if s.waiting_for_clock:
        reasons.append((Level.WARN, 'use_sim_time: no /clock yet (node clock at 0)'))
    if s.graph_updates == 0 and s.uptime_seconds >= thresholds.no_graph_seconds:
        reasons.append((Level.WARN, f'no graph {s.uptime_seconds:.0f} s after start'))
    if s.pending >= thresholds.pending_batches:
        reasons.append((Level.WARN, f'{s.pending} scorings pending'))
    if s.last_reply and s.last_reply != 'answered':
        reasons.append((Level.WARN, f'last batch refused: {s.last_reply}'))
    if not reasons:
        return Level.OK, ''
    return max(level for level, _ in reasons), '; '.join(text for _, text in reasons)


def diagnostic_reports(
    node: str,
    topics: dict[str, TopicCounters],
    scoring: ScoringCounters,
    previous: tuple[dict[str, TopicCounters], ScoringCounters] | None = None,
    thresholds: HealthThresholds | None = None,
) -> list[Report]:
    """One report per input topic (``<node>: <topic>``) and one for scoring (``<node>:
    scoring``).

    A topic's level is WARN when it rejected a message since the ``previous`` counters (ERROR
    for an unexpected exception), else OK; scoring's is :func:`scoring_health` with
    ``thresholds``, and at least WARN when a scoring failed since the ``previous`` counters.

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
            ('duplicates', str(c.duplicates)),
            ('repaired_edges', str(c.repaired_edges)),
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
        ('pending', str(s.pending > 0).lower()),
        ('pending_count', str(s.pending)),
        ('last_scoring_ms', _seconds_ms(s.last_scoring_seconds)),
        ('last_latency_ms', _seconds_ms(s.last_latency_seconds)),
        ('last_failure', s.last_failure),
        *((f'replies.{code}', str(n)) for code, n in sorted(s.replies.items())),
        ('last_reply', s.last_reply),
        ('last_reply_stamp', repr(s.last_reply_stamp)),
        ('last_reply_reason', s.last_reply_reason),
        ('waiting_for_clock', str(s.waiting_for_clock).lower()),
    ]
    message = (
        f'{s.scored} scored, {s.dropped_stale} dropped as stale, {s.failed} failed '
        f'of {s.requested} requested'
    )
    level, why = scoring_health(s, thresholds or HealthThresholds())
    if s.failed > before_scoring.failed:
        level = max(level, Level.WARN)
    if why:
        message = f'{why}; {message}'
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


class ScoringQueue:
    """The hand-off of scoring work to one worker thread.

    A job that answers a new candidate batch is kept until it is scored (each batch gets its
    own answer, in order); at most ``max_batches`` wait, more drop the oldest. A re-scoring
    (new graph, parameter change) is latest-wins: it replaces a waiting re-scoring, and it is
    not queued at all when the latest batch waits anyway. Every waiting job is moved onto the
    newest graph and settings, so answers use the newest graph there is. Batches that arrive
    before the first graph (jobs without a graph) wait, in order, until a graph moves them onto
    it; they are not taken before.

    Examples
    --------
    >>> from graph_opt.ros.engine import InputKind
    >>> def job(kind, batch, graph):
    ...     return ScoringJob(graph, None, 's', 1, batch, kind, 't', 0.0)
    >>> queue = ScoringQueue(max_batches=2)
    >>> new = InputKind.CANDIDATE_MARKERS
    >>> [len(queue.put(job(new, k, 'g1'))) for k in (1, 2, 3)]
    [0, 0, 1]
    >>> len(queue.put(job(InputKind.EDGES, 3, 'g2')))
    1
    >>> [(j.batch_update, j.graph) for j in queue.jobs()]
    [(2, 'g2'), (3, 'g2')]
    >>> queue.take(0.0).batch_update, len(queue.close()), queue.take() is None
    (2, 1, True)
    """

    def __init__(self, max_batches: int = 10) -> None:
        self.max_batches = max_batches
        self._condition = threading.Condition()
        self._jobs: deque[ScoringJob] = deque()
        self._closed = False

    def put(self, job: ScoringJob) -> list[ScoringJob]:
        """Offer ``job``; the jobs dropped (waiting ones, or ``job`` itself when the batch it
        would re-score waits anyway), so that every job offered is either taken or returned
        here as dropped. A dropped job that answers a new batch leaves that batch unanswered
        (superseded by a newer one)."""
        with self._condition:
            dropped: list[ScoringJob] = []
            if job.answers_new_batch:
                dropped += [j for j in self._jobs if not j.answers_new_batch]
                self._jobs = deque(j for j in self._jobs if j.answers_new_batch)
                self._jobs.append(job)
                while len(self._jobs) > self.max_batches:
                    dropped.append(self._jobs.popleft())
            else:
                dropped += [j for j in self._jobs if not j.answers_new_batch]
                self._jobs = deque(
                    replace(
                        j,
                        graph=job.graph,
                        graph_stamp=job.graph_stamp,
                        settings=job.settings,
                        graph_update=job.graph_update,
                    )
                    for j in self._jobs
                    if j.answers_new_batch
                )
                if any(j.batch_update == job.batch_update for j in self._jobs):
                    dropped.append(job)  # the latest batch waits: its answer uses this graph
                else:
                    self._jobs.append(job)
            self._condition.notify()
            return dropped

    def expire(self, accepted_before: float) -> list[ScoringJob]:
        """Remove and return the batches waiting for the first graph that were accepted
        before ``accepted_before`` (``time.time()`` seconds)."""
        with self._condition:
            expired = [
                j for j in self._jobs if j.waits_for_graph and j.accepted_at < accepted_before
            ]
            self._jobs = deque(j for j in self._jobs if j not in expired)
            return expired

    def jobs(self) -> list[ScoringJob]:
        """The waiting jobs, oldest first (a copy)."""
        with self._condition:
            return list(self._jobs)

    @property
    def pending(self) -> int:
        """How many jobs wait."""
        with self._condition:
            return len(self._jobs)

    def _ready(self) -> bool:
        return bool(self._jobs) and not self._jobs[0].waits_for_graph

    def take(self, timeout: float | None = None) -> ScoringJob | None:
        """Wait for the oldest job with a graph and take it; ``None`` when closed (or after
        ``timeout``)."""
        with self._condition:
            self._condition.wait_for(lambda: self._ready() or self._closed, timeout)
            if self._closed or not self._ready():
                return None
            return self._jobs.popleft()

    def close(self) -> list[ScoringJob]:
        """Wake the taker with ``None``; later jobs are ignored. Returns the jobs that waited."""
        with self._condition:
            self._closed = True
            left = list(self._jobs)
            self._jobs.clear()
            self._condition.notify_all()
            return left


class DeliveryFilter:
    """Passes each message once when it may arrive on two subscriptions of one topic.

    A message is known by a key its delivery carries (the publisher's source timestamp and
    sequence number); the last ``memory`` keys per topic are remembered.

    Examples
    --------
    >>> seen = DeliveryFilter()
    >>> seen.first('/t', (10, 1)), seen.first('/t', (10, 1)), seen.first('/t', (11, 2))
    (True, False, True)
    """

    def __init__(self, memory: int = 64) -> None:
        self.memory = memory
        self._keys: dict[str, OrderedDict[Hashable, None]] = {}
        self._lock = threading.Lock()

    def first(self, topic: str, key: Hashable) -> bool:
        """Whether this is the first delivery of the message ``key`` on ``topic``."""
        with self._lock:
            keys = self._keys.setdefault(topic, OrderedDict())
            if key in keys:
                return False
            keys[key] = None
            while len(keys) > self.memory:
                keys.popitem(last=False)
            return True
