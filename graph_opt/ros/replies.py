"""The planner's contract: one final reply per candidate batch, on ``candidate_utilities/status``.

Every batch a planner sends gets exactly one *final* reply: ``answered`` (its utilities are on
``candidate_utilities``) or a refusal whose code says why (a rejection reason of
:class:`~graph_opt.ros.reliability.RejectReason`, ``superseded``, ``no_graph_yet``,
``scoring_failed``). A re-scoring of the latest batch on a newer graph or after a parameter
change is replied to again, with ``rescore`` true (not final: the batch had its final reply
before). A :class:`Reply` is what the node publishes; :func:`reply_values` are its key-value
pairs. Refusals of candidate messages are made from the rejection's reason and text by
:func:`message_refused`, whatever the reason, so a reason added later reaches the planner too.

Pure Python (no rclpy): :mod:`graph_opt.ros.utility_server` turns a reply into a
``diagnostic_msgs/DiagnosticArray`` whose header stamp is the batch's.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass
from typing import Any

from graph_opt.ros import conversions
from graph_opt.ros.engine import InputKind, ScoredBatch, ScoringJob, first_marker_header
from graph_opt.ros.reliability import Level, RejectReason


class ReplyCode(enum.Enum):
    """Codes of replies that are not rejections of the message itself (those carry the
    :class:`~graph_opt.ros.reliability.RejectReason` value: ``over_limit``, ``wrong_frame``,
    ``malformed``, ``invalid``, ``unexpected``, and any reason added there)."""

    #: Scored: the utilities are on ``candidate_utilities`` with the same ``stamp``.
    ANSWERED = 'answered'
    #: Dropped unscored: more than ``max_pending_batches`` batches waited.
    SUPERSEDED = 'superseded'
    #: Waited ``first_graph_timeout_sec`` for the first graph, none came.
    NO_GRAPH_YET = 'no_graph_yet'
    #: Scoring raised an error (named in the reason).
    SCORING_FAILED = 'scoring_failed'


@dataclass(frozen=True)
class Reply:
    """One reply to a candidate batch."""

    #: A :class:`ReplyCode` value or a :class:`RejectReason` value.
    code: str
    #: One line: what happened (for a refusal, why).
    reason: str
    #: The topic of the message that caused the reply (the batch's, or for ``rescored`` the
    #: graph topic or ``parameters``).
    topic: str
    #: The batch's header stamp (the ``stamp`` column of its answer).
    stamp_sec: int
    stamp_nanosec: int
    #: Candidates in the batch (-1 when the message could not be read that far).
    candidates: int = -1
    #: The graph it was scored on (answered, scoring_failed).
    graph: conversions.GraphIdentity | None = None
    #: A re-scoring of the latest batch, answered (or refused) before: not a final reply.
    rescore: bool = False
    #: What the answer's utilities come with: the graph is not connected, a value is not
    #: certified, the batch was rebuilt (:attr:`ScoredBatch.notes`).
    notes: tuple[str, ...] = ()

    @property
    def stamp(self) -> float:
        """The batch's stamp in seconds, as the ``stamp`` column of ``candidate_utilities``."""
        return self.stamp_sec + 1e-9 * self.stamp_nanosec

    @property
    def final(self) -> bool:
        """Whether this is the batch's final reply (its first; not a re-scoring)."""
        return not self.rescore

    @property
    def refused(self) -> bool:
        """Whether the batch (or its re-scoring) was not answered."""
        return self.code != ReplyCode.ANSWERED.value

    @property
    def level(self) -> Level:
        """OK when answered (WARN with notes), ERROR when scoring failed or a bug refused it,
        else WARN."""
        if not self.refused:
            return Level.WARN if self.notes else Level.OK
        errors = (ReplyCode.SCORING_FAILED.value, RejectReason.UNEXPECTED.value)
        return Level.ERROR if self.code in errors else Level.WARN


def reply_values(reply: Reply) -> list[tuple[str, str]]:
    """The key-value pairs of a reply's ``DiagnosticStatus`` (strings; NaN when unknown).

    ``stamp`` is written with ``repr`` (it reads back to the same float64); ``notes`` are one
    per line (empty: none).

    Examples
    --------
    >>> dict(reply_values(Reply('superseded', 'more waited', '/candidate_paths', 12, 5)))['stamp']
    '12.000000005'
    """
    graph = reply.graph
    nan = 'nan'
    return [
        ('code', reply.code),
        ('stamp', repr(reply.stamp)),
        ('stamp_sec', str(reply.stamp_sec)),
        ('stamp_nanosec', str(reply.stamp_nanosec)),
        ('final', str(reply.final).lower()),
        ('rescore', str(reply.rescore).lower()),
        ('topic', reply.topic),
        ('candidates', str(reply.candidates)),
        ('graph_stamp', nan if graph is None else repr(graph.stamp)),
        ('graph_vertices', nan if graph is None else str(graph.vertices)),
        ('graph_latest_id', nan if graph is None else str(graph.latest_id)),
        ('notes', '\n'.join(reply.notes)),
    ]


def answered(job: ScoringJob, scored: ScoredBatch) -> Reply:
    """The reply to a scoring that was published."""
    batch = scored.batch
    graph = scored.graph
    notes = scored.notes
    noted = ''
    if notes:
        noted = f'; note: {notes[0]}' + (f' (and {len(notes) - 1} more)' if len(notes) > 1 else '')
    return Reply(
        ReplyCode.ANSWERED.value,
        f'{len(batch.candidates)} candidates scored on the graph of {graph.vertices} vertices '
        f'(latest id {graph.latest_id}, stamp {graph.stamp:.9f}){noted}',
        job.topic,
        batch.stamp_sec,
        batch.stamp_nanosec,
        len(batch.candidates),
        graph,
        scored.rescore,
        notes,
    )


def job_refused(job: ScoringJob, code: ReplyCode, reason: str) -> Reply:
    """The reply to a batch whose job was dropped or failed (``reason``: one line)."""
    batch = job.batch
    graph = None if job.graph is None else conversions.GraphIdentity.of(job.graph, job.graph_stamp)
    return Reply(
        code.value,
        reason.splitlines()[0] if reason else code.value,
        job.topic,
        batch.stamp_sec,
        batch.stamp_nanosec,
        len(batch.candidates),
        graph,
        not job.answers_new_batch,
    )


def message_refused(kind: InputKind, topic: str, msg: Any, code: str, reason: str) -> Reply:
    """The reply to a candidate message refused before it became a batch.

    The stamp is read as the batch's would be (:func:`batch_stamp`), so the planner can match
    it; a message that cannot be read that far replies with stamp 0.
    """
    sec, nanosec = batch_stamp(kind, msg)
    return Reply(
        code, reason.splitlines()[0] if reason else code, topic, sec, nanosec, _count(kind, msg)
    )


def batch_stamp(kind: InputKind, msg: Any) -> tuple[int, int]:
    """``(sec, nanosec)`` of a candidate message as its batch would carry it, or ``(0, 0)``.

    ``candidate_path``: the header's; ``candidate_paths``: the first marker's that is not a
    ``DELETE``/``DELETEALL`` (as :func:`~graph_opt.ros.conversions.candidates_from_markers`).
    A message still serialized (``bytes``, CDR) is read at the offsets of those fields. Never
    raises: a malformed message still gets a reply.

    Examples
    --------
    >>> batch_stamp(InputKind.CANDIDATE_PATH, object())
    (0, 0)
    """
    try:
        if isinstance(msg, bytes | bytearray | memoryview):
            return _cdr_stamp(kind, bytes(msg))
        if kind is InputKind.CANDIDATE_MARKERS:
            header = first_marker_header(msg)
        else:
            header = getattr(msg, 'header', None)
        if header is None:
            return 0, 0
        return int(header.stamp.sec), int(header.stamp.nanosec)
    except Exception:  # anything a malformed message holds: no stamp to reply with
        return 0, 0


def _cdr_stamp(kind: InputKind, data: bytes) -> tuple[int, int]:
    """The stamp of a serialized ``Path`` (its header's) or ``MarkerArray`` (its first
    marker's): after the 4-byte encapsulation header, and for the array its 4-byte length."""
    offset = 8 if kind is InputKind.CANDIDATE_MARKERS else 4
    order = '<' if data[1] & 1 else '>'
    sec, nanosec = struct.unpack_from(order + 'iI', data, offset)
    return int(sec), int(nanosec)


def _count(kind: InputKind, msg: Any) -> int:
    if isinstance(msg, bytes | bytearray | memoryview):
        return -1
    try:
        if kind is InputKind.CANDIDATE_PATH:
            return 1
        return sum(
            1 for m in msg.markers if m.action not in (conversions.DELETE, conversions.DELETEALL)
        )
    except Exception:  # a malformed message: the count is unknown
        return -1
