"""The server's engine and scoring queue without ROS: layouts, repair, stamps, re-scoring."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.ros import conversions
from graph_opt.ros.engine import InputKind, ScoringJob, Status, UtilityEngine
from graph_opt.ros.reliability import Counters, RejectReason, ScoringQueue
from graph_opt.ros.settings import default_parameters, settings_from_parameters

TYPES = conversions.rosbags_output_types()
TOPICS = {kind: f'/{kind.value}' for kind in InputKind}


def engine(**parameters: Any) -> UtilityEngine:
    settings = settings_from_parameters({**default_parameters(), **parameters})
    return UtilityEngine(settings, TYPES)


def square() -> PoseGraph:
    return PoseGraph.from_arrays(
        Group.SE2,
        [0, 1, 2, 3],
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
        [[0, 1], [1, 2], [2, 3], [3, 0]],
        [np.eye(3) * 10.0] * 4,
    )


def feed_graph(
    target: UtilityEngine, graph: PoseGraph, last_information: np.ndarray | None = None
) -> Any:
    """Publish ``graph``'s tables to the engine, the last edge's information replaced."""
    vertices, edges = conversions.graph_messages(TYPES, graph)
    if last_information is not None:
        table = np.array(edges.data).reshape(graph.edge_count, -1)
        table[-1, 2:] = last_information.reshape(-1)
        edges.data = table.reshape(-1)
    target.handle(InputKind.VERTICES, TOPICS[InputKind.VERTICES], vertices)
    return target.handle(InputKind.EDGES, TOPICS[InputKind.EDGES], edges)


def batch(paths: list[np.ndarray], stamp: tuple[int, int], frame: str = 'map') -> Any:
    ids = list(range(len(paths)))
    return conversions.candidates_message(TYPES, paths, ids, frame, stamp)


PATHS = [np.array([[0.0, 1.0], [0.0, 4.0]]), np.array([[0.0, 1.0], [0.5, 0.5], [0.0, 0.0]])]


def test_indefinite_edges_are_refused_unless_repaired() -> None:
    indefinite = np.diag([5.0, 5.0, -2.0])
    graph = square()
    refused = feed_graph(engine(), graph, indefinite)
    assert refused.status is Status.REJECTED and 'positive semi-definite' in refused.warning
    repairing = engine(repair_information=True)
    accepted = feed_graph(repairing, graph, indefinite)
    assert accepted.status is Status.STORED and accepted.repaired_edges == 1
    assert 'smallest eigenvalue -2' in accepted.warning
    assert repairing.graph is not None
    np.testing.assert_allclose(repairing.graph.information[3], np.diag([5.0, 5.0, 0.0]))
    counters = Counters([])
    counters.message(accepted.topic, accepted)
    topics, _ = counters.snapshot()
    assert topics[accepted.topic].repaired_edges == 1 and topics[accepted.topic].unpaired == 0


def test_answers_carry_the_batch_stamp_and_a_parameter_change_rescores() -> None:
    target = engine()
    feed_graph(target, square())
    result = target.handle(
        InputKind.CANDIDATE_MARKERS, '/candidate_paths', batch(PATHS, (12, 500_000_000))
    )
    assert result.status is Status.SCORED and result.scored is not None
    table = conversions.utilities_from_multiarray(result.scored.utilities_message)
    assert table.stamp == 12.5 and table.ids.tolist() == [0, 1]
    target.settings = settings_from_parameters({**default_parameters(), 'criteria': ['D', 'T']})
    job = target.rescore()
    assert job is not None and job.kind is None and not job.answers_new_batch
    rescored = conversions.utilities_from_multiarray(target.score(job).utilities_message)
    assert rescored.stamp == 12.5 and rescored.utilities.shape == (2, 2)
    np.testing.assert_allclose(rescored.utilities[:, 0], table.utilities[:, 0], rtol=1e-12)


def test_candidates_in_another_frame_are_rejected_as_wrong_frame() -> None:
    target = engine()
    feed_graph(target, square())
    result = target.handle(InputKind.CANDIDATE_MARKERS, '/c', batch(PATHS, (1, 0), 'odom'))
    assert result.status is Status.REJECTED
    assert RejectReason.of(result.error) is RejectReason.WRONG_FRAME
    assert "'odom' is not the map frame 'map'" in str(result.error)
    moved = engine(map_frame='odom')
    feed_graph(moved, square())
    scored = moved.handle(InputKind.CANDIDATE_MARKERS, '/c', batch(PATHS, (1, 0), 'odom'))
    assert scored.status is Status.SCORED and scored.scored is not None
    assert scored.scored.best_path_message.header.frame_id == 'odom'


def test_the_explorb_layout_is_read_when_asked_for() -> None:
    from graph_opt.core.graph.io import read_g2o
    from graph_opt.ros.conversions import explorb_graph_messages

    graph = read_g2o(conversions.__file__.rsplit('/ros/', 1)[0] + '/data/tinyGrid3D.g2o')
    vertices, edges = explorb_graph_messages(TYPES, graph)
    labelled = engine()
    refused = labelled.handle(InputKind.VERTICES, '/pose_graph/vertices', vertices)
    assert (
        refused.status is Status.REJECTED and 'set graph_layout: explorb_slam' in refused.warning
    )
    explorb = engine(graph_layout='explorb_slam')
    explorb.handle(InputKind.VERTICES, '/pose_graph/vertices', vertices)
    result = explorb.handle(InputKind.EDGES, '/pose_graph/edges', edges)
    assert result.status is Status.STORED and result.repaired_edges == 0
    assert explorb.graph is not None and explorb.graph.node_count == graph.node_count


def job(kind: InputKind | None, batch_update: int, graph: str) -> ScoringJob:
    return ScoringJob(graph, None, 's', 1, batch_update, kind, 't', 0.0)  # type: ignore[arg-type]


def test_the_queue_answers_every_batch_and_coalesces_rescoring() -> None:
    queue = ScoringQueue(max_batches=3)
    offered = dropped = 0

    def put(item: ScoringJob) -> None:
        nonlocal offered, dropped
        offered += 1
        dropped += len(queue.put(item))

    put(job(InputKind.EDGES, 0, 'g1'))  # a re-scoring of the latest batch
    put(job(InputKind.CANDIDATE_MARKERS, 1, 'g1'))  # supersedes it
    assert [j.batch_update for j in queue.jobs()] == [1] and dropped == 1
    put(job(InputKind.CANDIDATE_MARKERS, 2, 'g1'))
    put(job(InputKind.EDGES, 2, 'g2'))  # batch 2 waits: it will use g2, nothing added
    put(job(None, 2, 'g3'))  # a parameter change, likewise
    assert [(j.batch_update, j.graph) for j in queue.jobs()] == [(1, 'g3'), (2, 'g3')]
    taken = [queue.take(0.0), queue.take(0.0)]
    put(job(InputKind.EDGES, 2, 'g4'))  # nothing waits: the latest batch is re-scored
    taken.append(queue.take(0.0))
    for k in range(3, 8):
        put(job(InputKind.CANDIDATE_MARKERS, k, 'g4'))
    assert [j.batch_update for j in queue.jobs()] == [5, 6, 7]  # the oldest two dropped
    while queue.pending:
        taken.append(queue.take(0.0))
    assert offered == len(taken) + dropped  # every offer is taken or counted as dropped


@pytest.mark.parametrize('depth', [1, 10])
def test_a_full_queue_drops_the_oldest_batch(depth: int) -> None:
    queue = ScoringQueue(max_batches=depth)
    drops = [queue.put(job(InputKind.CANDIDATE_PATH, k, 'g')) for k in range(depth + 2)]
    assert [j.batch_update for d in drops for j in d] == [0, 1] and queue.pending == depth
    assert queue.jobs()[0].batch_update == 2
    assert queue.jobs()[-1].answers_new_batch


def test_batches_before_the_first_graph_are_each_answered_on_it_in_order() -> None:
    target = engine(max_pending_batches=2)
    stamps = [(1, 0), (2, 0), (3, 0)]
    for stamp in stamps:
        waiting = target.handle(InputKind.CANDIDATE_MARKERS, '/c', batch(PATHS, stamp))
        assert waiting.status is Status.STORED and not waiting.answers
    vertices, edges = conversions.graph_messages(TYPES, square())
    target.handle(InputKind.VERTICES, '/v', vertices, received=50.0)
    result = target.handle(InputKind.EDGES, '/e', edges, received=51.25)
    # The oldest was dropped (two may wait); the first graph's own re-scoring is not added.
    assert [a.batch.stamp for a in result.answers] == [2.0, 3.0]
    assert all(not a.rescore for a in result.answers)
    assert [a.graph for a in result.answers] == [conversions.GraphIdentity(51.25, 4, 3)] * 2
    table = conversions.utilities_from_multiarray(result.answers[-1].utilities_message)
    assert (table.graph_stamp, table.graph_vertices, table.graph_latest_id) == (51.25, 4, 3)
    want = target.settings.score(square(), PATHS)
    np.testing.assert_allclose(table.utilities, want, rtol=1e-12)
    again = feed_graph(target, square())
    assert [a.rescore for a in again.answers] == [True]


def test_a_graph_with_a_header_is_stamped_by_it() -> None:
    from graph_opt.ros.engine import _header_stamp

    message = conversions.candidates_message(TYPES, PATHS, [0, 1], 'map', (7, 250_000_000))
    assert _header_stamp(InputKind.MARKER_GRAPH, message) == 7.25
    message.markers[0].header.stamp.sec = 0
    message.markers[0].header.stamp.nanosec = 0
    assert _header_stamp(InputKind.MARKER_GRAPH, message) is None  # zero: use receive time
    assert (
        _header_stamp(InputKind.VERTICES, conversions.graph_messages(TYPES, square())[0]) is None
    )


def test_a_waiting_batch_expires_and_is_never_taken_before_a_graph() -> None:
    queue = ScoringQueue(max_batches=5)
    early = ScoringJob(None, None, 's', 0, 1, InputKind.CANDIDATE_PATH, 't', 10.0)  # type: ignore[arg-type]
    late = ScoringJob(None, None, 's', 0, 2, InputKind.CANDIDATE_PATH, 't', 20.0)  # type: ignore[arg-type]
    queue.put(early)
    queue.put(late)
    assert queue.take(0.0) is None  # waiting for the first graph
    assert queue.expire(15.0) == [early] and [j.batch_update for j in queue.jobs()] == [2]
    assert [j.batch_update for j in queue.put(job(InputKind.EDGES, 2, 'g1'))] == [2]
    taken = queue.take(0.0)
    assert taken is not None and taken.graph == 'g1' and taken.batch_update == 2


def test_a_refused_message_is_replied_to_with_the_stamp_it_would_have_had() -> None:
    from graph_opt.ros import replies

    markers = batch(PATHS, (12, 345))
    path = conversions.best_path_message(
        TYPES,
        conversions.candidates_from_markers(markers, '/c', conversions.NO_LIMITS, 'map'),
        0,
    )
    path.header.stamp.sec, path.header.stamp.nanosec = 99, 7
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    for kind, msg, want in (
        (InputKind.CANDIDATE_MARKERS, markers, (12, 345)),
        (InputKind.CANDIDATE_PATH, path, (99, 7)),
    ):
        assert replies.batch_stamp(kind, msg) == want
        raw = store.serialize_cdr(msg, msg.__msgtype__)
        assert replies.batch_stamp(kind, bytes(raw)) == want  # still serialized: same stamp
        reply = replies.message_refused(kind, '/c', msg, 'over_limit', 'too big\nsecond line')
        assert (reply.stamp_sec, reply.stamp_nanosec, reply.reason) == (*want, 'too big')
        assert reply.final and reply.refused and reply.level.name == 'WARN'
    assert replies.batch_stamp(InputKind.CANDIDATE_MARKERS, object()) == (0, 0)
    assert replies.Reply('scoring_failed', 'x', '/c', 0, 0).level.name == 'ERROR'


def test_the_scoring_report_names_every_condition_a_monitor_acts_on() -> None:
    from graph_opt.ros.reliability import (
        HealthThresholds,
        Level,
        ScoringCounters,
        diagnostic_reports,
        scoring_health,
    )

    thresholds = HealthThresholds(no_graph_seconds=10.0, pending_batches=3)
    quiet = ScoringCounters(graph_updates=1, uptime_seconds=100.0, last_reply='answered')
    assert scoring_health(quiet, thresholds) == (Level.OK, '')
    assert scoring_health(ScoringCounters(uptime_seconds=9.9), thresholds)[0] is Level.OK
    backlog = ScoringCounters(graph_updates=1, pending=3)
    assert scoring_health(backlog, thresholds) == (Level.WARN, '3 scorings pending')
    refused = ScoringCounters(graph_updates=1, pending=2, last_reply='superseded')
    assert scoring_health(refused, thresholds) == (Level.WARN, 'last batch refused: superseded')
    failing = ScoringCounters(uptime_seconds=11.0, failing=True, last_failure='boom', pending=5)
    level, why = scoring_health(failing, thresholds)
    assert level is Level.ERROR
    assert why == 'scoring failed: boom; no graph 11 s after start; 5 scorings pending'
    (report,) = [
        r
        for r in diagnostic_reports('/s', {}, failing, None, thresholds)
        if r.name == '/s: scoring'
    ]
    assert report.level is Level.ERROR and report.message.startswith(why)


def test_a_graph_disconnected_under_d_weights_is_answered_with_its_note_at_warn() -> None:
    """A graph whose only bridge has singular information (det 0, so D weight 0; PSD, so the
    node takes it: a graph in two pieces is refused at the input) is scored, and the reply
    says why D is 0 (``notes``, level WARN); on a connected graph the reply has no notes and
    level OK."""
    from graph_opt.ros import replies
    from graph_opt.ros.reliability import Level

    bridge = np.diag([10.0, 10.0, 0.0])
    halves = PoseGraph.from_arrays(
        Group.SE2,
        [0, 1, 2, 3],
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
        [[0, 1], [1, 2], [2, 3]],
        [np.eye(3) * 10.0, bridge, np.eye(3) * 10.0],
    )
    for graph, connected in ((halves, False), (square(), True)):
        target = engine()
        feed_graph(target, graph)
        accepted = target.accept(InputKind.CANDIDATE_MARKERS, '/c', batch(PATHS, (3, 0)))
        assert accepted.job is not None
        scored = target.score(accepted.job)
        reply = replies.answered(accepted.job, scored)
        values = dict(replies.reply_values(reply))
        assert reply.code == 'answered' and reply.final
        if connected:
            assert scored.notes == () and values['notes'] == '' and reply.level is Level.OK
            continue
        (note,) = scored.notes
        assert 'not connected' in note and 'leave 2 components' in note
        assert values['notes'] == note and reply.level is Level.WARN
        assert f'note: {note}' in reply.reason
