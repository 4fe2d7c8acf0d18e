"""Candidate paths: a visualization_msgs/MarkerArray of LINE_STRIPs, or one nav_msgs/Path."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from graph_opt.core.base.errors import LimitError, MessageError
from graph_opt.core.base.limits import coordinate_problem
from graph_opt.core.graph import lie
from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.ros.conversions.validation import (
    ADD,
    DELETE,
    DELETEALL,
    LINE_STRIP,
    NO_LIMITS,
    Limits,
    check_frame,
    check_limit,
    header_of,
    poses_array,
    read_field,
)


@dataclass(frozen=True, eq=False)
class Candidate:
    """One candidate path: its id and ``(k, 3)`` points ``x, y, z``."""

    id: int
    points: FloatArray


@dataclass(frozen=True, eq=False)
class CandidateBatch:
    """Candidates of one message, in the order received, with the message's header."""

    frame_id: str
    stamp_sec: int
    stamp_nanosec: int
    candidates: tuple[Candidate, ...]

    @property
    def ids(self) -> IntArray:
        """Candidate ids, ``(n,)``."""
        return np.array([c.id for c in self.candidates], dtype=np.int64)

    @property
    def paths(self) -> list[FloatArray]:
        """Candidate points, one ``(k, 3)`` array each."""
        return [c.points for c in self.candidates]

    @property
    def stamp(self) -> float:
        """The header stamp in seconds (float64), as the ``stamp`` column of the answer."""
        return self.stamp_sec + 1e-9 * self.stamp_nanosec


def _candidate_points(
    points: FloatArray, topic: str, field_name: str, limits: Limits
) -> FloatArray:
    if points.shape[0] < 2:
        raise MessageError(
            topic, field_name, f'a candidate needs at least two points, got {points.shape[0]}'
        )
    if not np.isfinite(points).all():
        raise MessageError(topic, field_name, 'a point is not finite')
    if limits.max_coordinate is not None:
        far = coordinate_problem(points, limits.max_coordinate)
        if far is not None:
            raise LimitError(topic, f'{field_name}[{far[0]}]', far[1])
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if not (steps > 0.0).any():
        raise MessageError(topic, field_name, 'the candidate has zero length')
    length = float(steps.sum())
    if limits.max_path_length is not None and length > limits.max_path_length:
        raise LimitError(
            topic,
            field_name,
            f'path length {length:.6g} m exceeds {limits.max_path_length:g} m '
            '(max_new_vertices_per_candidate * node_spacing)',
        )
    return points


def candidates_from_markers(
    msg: Any,
    topic: str = 'candidate_paths',
    limits: Limits = NO_LIMITS,
    map_frame: str | None = None,
) -> CandidateBatch:
    """Read a batch of candidates from a visualization_msgs/MarkerArray.

    One LINE_STRIP marker per candidate, ``marker.id`` = candidate id, points in the marker's
    frame (its ``pose`` is applied). DELETE and DELETEALL markers are skipped. The batch's
    frame and stamp are the first LINE_STRIP marker's header. With ``map_frame`` given, a batch
    in another non-empty frame is refused and an empty frame becomes ``map_frame``.

    Raises
    ------
    MessageError
        No candidates, another marker type, an unknown action, a duplicate id, fewer than two
        points, points that are not finite, a zero-length candidate, candidates in different
        frames.
    FrameMismatchError
        Candidates in a frame other than ``map_frame``.
    LimitError
        More candidates than ``limits.max_candidates`` or more points than
        ``limits.max_points_per_candidate``.
    """
    markers = list(read_field(msg, 'markers', topic))
    candidates: list[Candidate] = []
    header: tuple[str, int, int] | None = None
    seen: set[int] = set()
    for i, marker in enumerate(markers):
        if marker.action in (DELETE, DELETEALL):
            continue
        if marker.action != ADD:
            raise MessageError(topic, f'markers[{i}].action', f'unknown action {marker.action}')
        if marker.type != LINE_STRIP:
            raise MessageError(
                topic,
                f'markers[{i}].type',
                f'expected LINE_STRIP ({LINE_STRIP}), got {marker.type}',
            )
        check_limit(len(candidates) + 1, limits.max_candidates, topic, 'markers', 'candidates')
        candidate_id = int(marker.id)
        if candidate_id in seen:
            raise MessageError(topic, f'markers[{i}].id', f'candidate id {candidate_id} repeats')
        seen.add(candidate_id)
        this_header = header_of(marker, f'{topic} markers[{i}]')
        if header is None:
            check_frame(this_header[0], map_frame, topic, f'markers[{i}].header.frame_id')
            header = this_header
        elif this_header[0] != header[0]:
            raise MessageError(
                topic,
                f'markers[{i}].header.frame_id',
                f"{this_header[0]!r} differs from the first candidate's {header[0]!r}",
            )
        field_name = f'markers[{i}].points'
        check_limit(
            len(marker.points), limits.max_points_per_candidate, topic, field_name, 'points'
        )
        points = np.array([(p.x, p.y, p.z) for p in marker.points], dtype=np.float64)
        points = points.reshape(-1, 3)
        pose = poses_array([marker.pose])[0]
        if not np.isfinite(pose).all() or np.linalg.norm(pose[3:]) < 1e-12:
            raise MessageError(topic, f'markers[{i}].pose', 'not finite or zero quaternion')
        if np.any(pose != (0, 0, 0, 0, 0, 0, 1)):
            points = points @ lie.quaternion_to_matrix(pose[3:]).T + pose[:3]
        candidates.append(
            Candidate(candidate_id, _candidate_points(points, topic, field_name, limits))
        )
    if header is None:
        raise MessageError(topic, 'markers', 'no LINE_STRIP candidates')
    frame_id = header[0] or (map_frame or '')
    return CandidateBatch(frame_id, header[1], header[2], tuple(candidates))


def candidate_from_path(
    msg: Any,
    topic: str = 'candidate_path',
    limits: Limits = NO_LIMITS,
    candidate_id: int = 0,
    map_frame: str | None = None,
) -> CandidateBatch:
    """Read one candidate from a nav_msgs/Path (its poses' positions), as a batch of one.

    The frame is the path's header's, checked against ``map_frame`` as
    :func:`candidates_from_markers` does.

    Raises
    ------
    MessageError
        Fewer than two poses, positions that are not finite, zero length.
    FrameMismatchError
        A path in a frame other than ``map_frame``.
    LimitError
        More poses than ``limits.max_points_per_candidate``.
    """
    poses = list(read_field(msg, 'poses', topic))
    check_limit(len(poses), limits.max_points_per_candidate, topic, 'poses', 'points')
    points = np.array(
        [(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in poses],
        dtype=np.float64,
    ).reshape(-1, 3)
    frame_id, sec, nanosec = header_of(msg, topic)
    check_frame(frame_id, map_frame, topic, 'header.frame_id')
    return CandidateBatch(
        frame_id or (map_frame or ''),
        sec,
        nanosec,
        (Candidate(candidate_id, _candidate_points(points, topic, 'poses', limits)),),
    )
