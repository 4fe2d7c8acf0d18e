"""What the utility server does with a message, without ROS: convert, pair, hold, score, build.

:class:`UtilityEngine` is the whole behaviour of ``utility_server`` apart from the middleware:
it converts an incoming message (:mod:`graph_opt.ros.conversions`), applies the pairing rule of
``pose_graph/vertices`` and ``pose_graph/edges``, keeps the latest graph and candidate batch,
scores them with a :class:`graph_opt.core.scoring.candidates.CandidateScorer` kept per graph (a
graph update pays the factorization once, each batch only its candidates) and builds the three
output messages. :meth:`UtilityEngine.handle` does all of it at once (offline replay);
:meth:`UtilityEngine.accept` only converts and keeps, returning a :class:`ScoringJob` when a
scoring is due, which :meth:`UtilityEngine.score` runs later (the live node does that in its
scoring worker, so heavy scoring never blocks receiving). The live node
(:mod:`graph_opt.ros.utility_server`) calls it from its subscriptions and publishes what it
returns; offline replay (:mod:`graph_opt.replay`) calls it on messages decoded
from a bag, with rosbags' message classes. So an offline result is what the node would have
published for the same messages in the same order.

This module imports no rclpy and no message package: the output classes come from an
:class:`~graph_opt.ros.conversions.OutputTypes` (``ros_output_types()`` live,
``rosbags_output_types()`` offline).
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from graph_opt.core.base.errors import GraphOptError, LimitError, MessageError
from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.base.limits import graph_problem
from graph_opt.core.graph.pose_graph import (
    FloatArray,
    IntArray,
    PoseGraph,
    information_problems,
    repair_information,
)
from graph_opt.core.scoring.candidates import CandidateScorer, best_candidate
from graph_opt.ros import conversions
from graph_opt.ros.conversions.serialized import check_serialized
from graph_opt.ros.parameters import GraphLayout
from graph_opt.ros.settings import ServerSettings


class InputKind(enum.Enum):
    """What an incoming message is; each kind has its topic and message type (:data:`INPUTS`)."""

    VERTICES = 'vertices'
    EDGES = 'edges'
    MARKER_GRAPH = 'marker_graph'
    MAP_GRAPH = 'map_graph'
    SLAM_TOOLBOX_GRAPH = 'slam_toolbox_graph'
    CANDIDATE_MARKERS = 'candidate_markers'
    CANDIDATE_PATH = 'candidate_path'

    @property
    def is_graph(self) -> bool:
        """Whether messages of this kind carry (part of) the pose graph."""
        return self not in (InputKind.CANDIDATE_MARKERS, InputKind.CANDIDATE_PATH)


class OutputKind(enum.Enum):
    """The three outputs of the server."""

    UTILITIES = 'utilities'
    MARKERS = 'markers'
    BEST_PATH = 'best_path'


@dataclass(frozen=True)
class TopicSpec:
    """A topic of the server: its name relative to the node's namespace and message type."""

    name: str
    msgtype: str
    #: Whether the server's endpoint is transient local (latched).
    latched: bool


#: The server's inputs. ``latched``: the graph topics, whose durability is ``graph_durability``
#: (by default both transient-local and volatile publishers are heard).
INPUTS: dict[InputKind, TopicSpec] = {
    InputKind.VERTICES: TopicSpec('pose_graph/vertices', 'std_msgs/msg/Float64MultiArray', True),
    InputKind.EDGES: TopicSpec('pose_graph/edges', 'std_msgs/msg/Float64MultiArray', True),
    InputKind.MARKER_GRAPH: TopicSpec(
        'slam_toolbox/graph_visualization', 'visualization_msgs/msg/MarkerArray', True
    ),
    InputKind.MAP_GRAPH: TopicSpec('rtabmap/mapGraph', 'rtabmap_msgs/msg/MapGraph', True),
    InputKind.SLAM_TOOLBOX_GRAPH: TopicSpec(
        'slam_toolbox/pose_graph', 'slam_toolbox/msg/PoseGraph', True
    ),
    InputKind.CANDIDATE_MARKERS: TopicSpec(
        'candidate_paths', 'visualization_msgs/msg/MarkerArray', False
    ),
    InputKind.CANDIDATE_PATH: TopicSpec('candidate_path', 'nav_msgs/msg/Path', False),
}

#: The server's outputs, all latched (reliable, transient local, depth 1).
OUTPUTS: dict[OutputKind, TopicSpec] = {
    OutputKind.UTILITIES: TopicSpec('candidate_utilities', 'std_msgs/msg/Float64MultiArray', True),
    OutputKind.MARKERS: TopicSpec(
        'candidate_utilities/markers', 'visualization_msgs/msg/MarkerArray', True
    ),
    OutputKind.BEST_PATH: TopicSpec('best_path', 'nav_msgs/msg/Path', True),
}


class Status(enum.Enum):
    """What became of one incoming message."""

    #: The candidates were scored: :attr:`EngineResult.scored` holds the outputs.
    SCORED = 'scored'
    #: Kept, but there is nothing to score yet (no graph, or no candidates).
    STORED = 'stored'
    #: A vertices or edges message waiting for its partner (see the pairing rule).
    HELD = 'held'
    #: Refused (bad content or over a limit); the previous state stays in use.
    REJECTED = 'rejected'
    #: Kept, and a scoring of the latest graph and batch is due (:attr:`EngineResult.job`);
    #: only :meth:`UtilityEngine.accept` returns it, :meth:`UtilityEngine.handle` scores it.
    PENDING = 'pending'


@dataclass(frozen=True, eq=False)
class ScoringJob:
    """A scoring that is due: the graph, batch and settings it uses, immutable.

    Taken when the message that made it due was accepted, so later messages do not change it.
    A batch that arrives before the first graph is a job without a graph (``graph`` is
    ``None``): it waits until the first graph is given to it.
    """

    graph: PoseGraph | None
    batch: conversions.CandidateBatch
    settings: ServerSettings
    #: 1-based numbers of the graph update and of the batch, in the order accepted.
    graph_update: int
    batch_update: int
    #: The message that made the scoring due (``None``: a parameter change).
    kind: InputKind | None
    topic: str
    #: Wall-clock time (``time.time()``) when that message was accepted.
    accepted_at: float
    #: The graph's header stamp, or when it was received [s] (``graph_stamp`` of the answer).
    graph_stamp: float = float('nan')

    @property
    def answers_new_batch(self) -> bool:
        """Whether a new candidate batch made it due (its answer must not be dropped); else
        it re-scores the latest batch after a new graph or a parameter change."""
        return self.kind is not None and not self.kind.is_graph

    @property
    def waits_for_graph(self) -> bool:
        """Whether this batch arrived before any graph and waits for the first one."""
        return self.graph is None


@dataclass(frozen=True, eq=False)
class ScoredBatch:
    """One scoring: the utilities, the batch they belong to and the three output messages."""

    batch: conversions.CandidateBatch
    criteria: tuple[Criterion, ...]
    utilities: FloatArray
    best: int | None
    node_count: int
    edge_count: int
    scoring_seconds: float
    #: The graph it was scored on, as the answer's ``graph_*`` columns name it.
    graph: conversions.GraphIdentity
    #: Whether it re-scores a batch answered before (the answer's ``rescore`` column).
    rescore: bool
    utilities_message: Any
    markers_message: Any
    #: ``None`` when no candidate has a finite utility.
    best_path_message: Any
    #: What the planner must know of these utilities
    # : (:attr:`~graph_opt.core.scoring.candidates.CandidateScores.notes`; empty when all is
    # certified).
    notes: tuple[str, ...] = ()

    @property
    def ids(self) -> IntArray:
        """Candidate ids, in the order of :attr:`utilities`' rows."""
        return self.batch.ids

    def messages(self) -> dict[OutputKind, Any]:
        """The output messages to publish, by output (``best_path`` only when there is one)."""
        out = {
            OutputKind.UTILITIES: self.utilities_message,
            OutputKind.MARKERS: self.markers_message,
        }
        if self.best_path_message is not None:
            out[OutputKind.BEST_PATH] = self.best_path_message
        return out


@dataclass(frozen=True, eq=False)
class EngineResult:
    """The outcome of :meth:`UtilityEngine.handle` for one message."""

    status: Status
    #: ``None`` for the result of a parameter change (:meth:`UtilityEngine.rescore`).
    kind: InputKind | None
    topic: str
    #: A warning to log (rejection or held pair), or ``None``.
    warning: str | None = None
    #: The graph this message made current, if it did.
    graph: PoseGraph | None = None
    #: The outputs, when :attr:`status` is :attr:`Status.SCORED` (the last of :attr:`answers`).
    scored: ScoredBatch | None = None
    #: Every scoring :meth:`UtilityEngine.handle` did for this message, in order: more than
    #: one when batches waited for the first graph and this message brought it.
    answers: tuple[ScoredBatch, ...] = ()
    #: The error that rejected the message, when :attr:`status` is :attr:`Status.REJECTED`.
    error: GraphOptError | None = None
    #: The scoring that is due, when :attr:`status` is :attr:`Status.PENDING`.
    job: ScoringJob | None = None
    #: Edges whose information had to be made PSD in this message (ExplORB-SLAM layout, or
    #: ``repair_information``); ``None`` for messages that carry no edges table.
    repaired_edges: int | None = None
    #: A vertices or edges message held because the pair was not consistent.
    unpaired: bool = False


class UtilityEngine:
    """The utility server's message handling and state, independent of the middleware.

    Parameters
    ----------
    settings
        Validated settings (:func:`~graph_opt.ros.settings.settings_from_parameters`); may be
        replaced later through :attr:`settings` (a parameter change).
    types
        Message classes of the outputs.

    Notes
    -----
    State: the latest vertices and edges tables with how many of each arrived, the latest
    current graph and the latest candidate batch. A new graph re-scores the latest batch, a new
    batch is scored on the latest graph. The vertices and edges of an update are used when both
    topics have a new message since the last update and the pair is consistent
    (:func:`~graph_opt.ros.conversions.pairing_problem`); otherwise they are held. A message
    that raises :class:`~graph_opt.core.base.errors.GraphOptError` is rejected and changes nothing.

    The :class:`~graph_opt.core.scoring.candidates.CandidateScorer` of the latest scored graph (and
    settings) is kept, so a new batch on the same graph costs only its candidates. Thread use:
    :meth:`accept` from one thread, :meth:`score` from one (possibly other) thread.
    """

    def __init__(self, settings: ServerSettings, types: conversions.OutputTypes) -> None:
        self.settings = settings
        self.types = types
        self.graph: PoseGraph | None = None
        #: :attr:`graph`'s header stamp, or when it was received [s].
        self.graph_stamp = float('nan')
        self.batch: conversions.CandidateBatch | None = None
        self._vertices: conversions.VertexTable | None = None
        self._edges: conversions.EdgeTable | None = None
        self._vertices_count = 0
        self._edges_count = 0
        self._paired = (0, 0)
        self.graph_updates = 0
        self.batch_updates = 0
        self._scorer: CandidateScorer | None = None
        self._scorer_settings: ServerSettings | None = None
        #: Batches that arrived before the first graph (:meth:`handle` only; the live node
        #: keeps them in its scoring queue).
        self._awaiting: list[ScoringJob] = []

    def handle(
        self, kind: InputKind, topic: str, msg: Any, received: float | None = None
    ) -> EngineResult:
        """Process one message of ``kind`` received on ``topic`` (named in warnings) at
        ``received`` seconds: accept it and, when a scoring is due, score at once.

        Batches that arrive before the first graph wait (at most ``max_pending_batches``, the
        oldest dropped) and are each answered, in order, when it arrives, as the live node does.

        Returns
        -------
        EngineResult
            Status, warning and, when scored, the outputs (:attr:`EngineResult.answers`). Errors
            that bad input causes are returned as :attr:`Status.REJECTED` with the reason; any
            other exception propagates.
        """
        result = self.accept(kind, topic, msg, received)
        job = result.job
        if job is None:
            return result
        if job.waits_for_graph:
            self._awaiting.append(job)
            del self._awaiting[: -self.settings.max_pending_batches]
            return replace(result, status=Status.STORED, job=None)
        jobs = [
            replace(j, graph=job.graph, graph_stamp=job.graph_stamp, settings=job.settings)
            for j in self._awaiting
        ]
        if not (jobs and not job.answers_new_batch and jobs[-1].batch_update == job.batch_update):
            jobs.append(job)  # else the first graph's re-scoring is the latest batch's answer
        self._awaiting = []
        answers = []
        for each in jobs:
            try:
                answers.append(self.score(each))
            except GraphOptError as exc:
                return EngineResult(
                    Status.REJECTED,
                    kind,
                    topic,
                    f'rejected: {exc}',
                    error=exc,
                    answers=tuple(answers),
                )
        return EngineResult(
            Status.SCORED,
            kind,
            topic,
            graph=result.graph,
            scored=answers[-1],
            answers=tuple(answers),
        )

    def accept(
        self, kind: InputKind, topic: str, msg: Any, received: float | None = None
    ) -> EngineResult:
        """Convert and keep one message of ``kind`` from ``topic``, without scoring.

        ``received`` [s] (default: now, ``time.time()``) is the graph's stamp when its message
        has no header stamp.

        Returns
        -------
        EngineResult
            :attr:`Status.PENDING` with the :class:`ScoringJob` when the latest graph and batch
            are to be scored (or, before the first graph, a job that waits for it), else stored,
            held or rejected. Errors that bad input causes are returned as
            :attr:`Status.REJECTED` with the reason and the error; any other exception
            propagates.
        """
        if received is None:
            received = time.time()
        settings = self.settings
        labelled = settings.graph_layout is GraphLayout.LABELLED
        try:
            if kind is InputKind.VERTICES:
                read_vertices = (
                    conversions.vertices_from_multiarray
                    if labelled
                    else conversions.vertices_from_explorb
                )
                self._vertices = read_vertices(msg, topic, settings.limits)
                self._vertices_count += 1
                return self._pair(kind, topic, received)
            if kind is InputKind.EDGES:
                read_edges = (
                    conversions.edges_from_multiarray
                    if labelled
                    else conversions.edges_from_explorb
                )
                edges = read_edges(msg, topic, settings.limits)
                warning = None
                if settings.repair_information:
                    repair = repair_information(edges.information)
                    if repair.count:
                        edges = replace(
                            edges,
                            information=repair.information,
                            repaired=edges.repaired + repair.count,
                        )
                        warning = (
                            f'{repair.count} edges had indefinite information (smallest '
                            f'eigenvalue {repair.smallest_eigenvalue:.3g}), projected onto the '
                            'PSD cone (repair_information)'
                        )
                # Refuse bad information now, not when the pair is built: a held edges message
                # is then known good, and the rejection is counted on the edges topic.
                for row, reason in information_problems(edges.information)[:1]:
                    raise MessageError(topic, 'data', f'row {row}: {reason}')
                # Symmetrised once here as PoseGraph.from_arrays would, so pairing skips both.
                info = edges.information
                self._edges = replace(edges, information=0.5 * info + 0.5 * info.swapaxes(1, 2))
                self._edges_count += 1
                result = self._pair(kind, topic, received)
                return replace(
                    result, repaired_edges=edges.repaired, warning=result.warning or warning
                )
            if kind.is_graph:
                graph = self._convert_graph(kind, topic, msg)
                return self._set_graph(kind, topic, graph, _header_stamp(kind, msg) or received)
            if kind is InputKind.CANDIDATE_MARKERS:
                self.batch = conversions.candidates_from_markers(
                    msg, topic, settings.limits, settings.map_frame
                )
            else:
                self.batch = conversions.candidate_from_path(
                    msg, topic, settings.limits, map_frame=settings.map_frame
                )
            self.batch_updates += 1
            return self._due(kind, topic, None)
        except GraphOptError as exc:
            return EngineResult(Status.REJECTED, kind, topic, f'rejected: {exc}', error=exc)

    def accept_serialized(
        self,
        kind: InputKind,
        topic: str,
        data: bytes,
        decode: Callable[[bytes], Any],
        received: float | None = None,
    ) -> EngineResult:
        """:meth:`accept` for a message still serialized: refused undecoded when over
        ``max_message_bytes`` or (a Path) over ``max_points_per_candidate``
        (:func:`~graph_opt.ros.conversions.serialized.check_serialized`), else ``decode``-d
        and accepted (``received`` as :meth:`accept` takes it)."""
        settings = self.settings
        is_path = kind is InputKind.CANDIDATE_PATH
        try:
            check_serialized(data, topic, settings.max_message_bytes, settings.limits, is_path)
            try:
                msg = decode(data)
            except Exception as exc:  # whatever the middleware's decoder raises on bad bytes
                raise MessageError(topic, 'serialized', f'does not decode: {exc}') from None
        except GraphOptError as exc:
            return EngineResult(Status.REJECTED, kind, topic, f'rejected: {exc}', error=exc)
        return self.accept(kind, topic, msg, received)

    def forget_batch(self, batch_update: int) -> None:
        """Drop the latest batch if it is batch number ``batch_update`` (it was refused while
        waiting for the first graph: that graph must not answer it as a re-scoring)."""
        if self.batch is not None and self.batch_updates == batch_update:
            self.batch = None

    def rescore(self, topic: str = 'parameters') -> ScoringJob | None:
        """The scoring of the latest graph and batch with the current :attr:`settings` (after a
        parameter change), or ``None`` when there is nothing to score yet."""
        return self._due(None, topic, None).job

    def _convert_graph(self, kind: InputKind, topic: str, msg: Any) -> PoseGraph:
        settings = self.settings
        if kind is InputKind.MARKER_GRAPH:
            return conversions.graph_from_markers(
                msg,
                settings.marker_odometry_information,
                settings.marker_loop_closure_information,
                topic,
                settings.marker_match_tolerance,
                settings.limits,
                settings.map_frame,
            )
        if kind is InputKind.MAP_GRAPH:
            return conversions.graph_from_map_graph(
                msg, settings.rtabmap_projection, topic, settings.limits, settings.map_frame
            )
        return conversions.graph_from_slam_toolbox_pose_graph(msg, topic, settings.limits)

    def _pair(self, kind: InputKind, topic: str, received: float) -> EngineResult:
        if self._vertices is None or self._edges is None:
            return EngineResult(Status.HELD, kind, topic)
        vertices_new = self._vertices_count != self._paired[0]
        edges_new = self._edges_count != self._paired[1]
        if not (vertices_new and edges_new):
            return EngineResult(Status.HELD, kind, topic)
        problem = conversions.pairing_problem(self._vertices, self._edges)
        if problem is not None:
            return EngineResult(
                Status.HELD,
                kind,
                topic,
                f'holding the graph until the other topic catches up: {problem}',
                unpaired=True,
            )
        self._paired = (self._vertices_count, self._edges_count)
        graph = conversions.graph_from_tables(
            self._vertices, self._edges, topic, information_checked=True
        )
        return self._set_graph(kind, topic, graph, received)

    def _set_graph(
        self, kind: InputKind, topic: str, graph: PoseGraph, stamp: float
    ) -> EngineResult:
        beyond = graph_problem(graph, self.settings.bounds)
        if beyond is not None:
            raise LimitError(topic, 'graph', beyond)
        self.graph = conversions.require_connected(graph, topic)
        self.graph_stamp = stamp
        self.graph_updates += 1
        return self._due(kind, topic, graph)

    def _due(
        self, kind: InputKind | None, topic: str, new_graph: PoseGraph | None
    ) -> EngineResult:
        graph, batch = self.graph, self.batch
        new_batch = kind is not None and not kind.is_graph
        if batch is None or (graph is None and not new_batch):
            return EngineResult(Status.STORED, kind, topic, graph=new_graph)
        job = ScoringJob(
            graph,
            batch,
            self.settings,
            self.graph_updates,
            self.batch_updates,
            kind,
            topic,
            time.time(),
            self.graph_stamp,
        )
        return EngineResult(Status.PENDING, kind, topic, graph=new_graph, job=job)

    def _scorer_for(self, graph: PoseGraph, settings: ServerSettings) -> CandidateScorer:
        scorer = self._scorer
        if scorer is None or scorer.graph is not graph or self._scorer_settings is not settings:
            scorer = settings.scorer(graph)
            self._scorer, self._scorer_settings = scorer, settings
        return scorer

    def score(self, job: ScoringJob) -> ScoredBatch:
        """Score ``job`` and build its output messages.

        The graph's :class:`~graph_opt.core.scoring.candidates.CandidateScorer` is reused when the
        previous job had the same graph and settings.

        Raises
        ------
        GraphOptError
            From the core, when a candidate cannot be scored on the graph.
        """
        graph, batch, settings = job.graph, job.batch, job.settings
        if graph is None:
            raise ValueError('a job waiting for the first graph cannot be scored')
        start = time.perf_counter()
        scores = self._scorer_for(graph, settings).evaluate(batch.paths, settings.utility)
        utilities = scores.utilities
        seconds = time.perf_counter() - start
        if not batch.frame_id:
            batch = replace(batch, frame_id=settings.map_frame)
        best = best_candidate(utilities)
        types = self.types
        identity = conversions.GraphIdentity.of(graph, job.graph_stamp)
        rescore = not job.answers_new_batch
        scored = ScoredBatch(
            batch=batch,
            criteria=settings.criteria,
            utilities=utilities,
            best=best,
            node_count=graph.node_count,
            edge_count=graph.edge_count,
            scoring_seconds=seconds,
            graph=identity,
            rescore=rescore,
            utilities_message=conversions.utilities_message(
                types, batch.ids, settings.criteria, utilities, batch.stamp, identity, rescore
            ),
            markers_message=conversions.utility_markers(
                types, batch, utilities, settings.criteria[0], best
            ),
            best_path_message=(
                None if best is None else conversions.best_path_message(types, batch, best)
            ),
            notes=scores.notes,
        )
        return scored


def first_marker_header(msg: Any) -> Any:
    """The header of a MarkerArray's first marker that is not a DELETE or DELETEALL (``None``
    when there is none): what a batch or a marker graph is stamped with."""
    skipped = (conversions.DELETE, conversions.DELETEALL)
    return next((m.header for m in msg.markers if m.action not in skipped), None)


def _header_stamp(kind: InputKind, msg: Any) -> float | None:
    """The header stamp [s] of a graph message that has one (``None``: none, or zero).

    slam_toolbox's markers: the first vertex or edge marker's; rtabmap's MapGraph and
    slam_toolbox's PoseGraph: the message's. The ``pose_graph/*`` tables have no header.
    """
    if kind is InputKind.MARKER_GRAPH:
        header = first_marker_header(msg)
    else:
        header = getattr(msg, 'header', None)
    if header is None:
        return None
    stamp = int(header.stamp.sec) + 1e-9 * int(header.stamp.nanosec)
    return stamp if stamp != 0.0 else None
