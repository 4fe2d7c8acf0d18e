"""Fuzzing the checks made before the work: serialized bytes and candidate bounds.

``check_serialized`` over arbitrary bytes and over real CDR Paths (rosbags' Jazzy types, any
frame id and pose count) reads the pose count exactly or refuses in one ``MessageError`` /
``LimitError``; candidate markers with arbitrary finite coordinates either convert within the
bounds or are refused as ``LimitError`` / ``MessageError``, never anything else.
"""

from __future__ import annotations

import numpy as np
from fuzz_support import FUZZ, count, report_counts  # noqa: F401 (autouse fixture)
from hypothesis import given
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from graph_opt.core.base.errors import LimitError, MessageError
from graph_opt.ros.conversions import Limits, candidates_message, rosbags_output_types
from graph_opt.ros.conversions.candidates import candidates_from_markers
from graph_opt.ros.conversions.serialized import check_serialized, path_pose_count

STORE = get_typestore(Stores.ROS2_JAZZY)
TYPES = rosbags_output_types()
LIMITS = Limits(max_points_per_candidate=20, max_coordinate=1e7, max_path_length=2000.0)


@FUZZ
@given(st.binary(max_size=200), st.integers(16, 1 << 20), st.booleans())
def test_arbitrary_bytes_are_checked_or_refused(
    data: bytes, max_bytes: int, is_path: bool
) -> None:
    try:
        check_serialized(data, 't', max_bytes, LIMITS, is_path)
    except (LimitError, MessageError) as exc:
        count('serialized_bytes', type(exc).__name__)
        assert '\n' not in str(exc)
        return
    count('serialized_bytes', 'ok')


@FUZZ
@given(st.text(max_size=40), st.integers(0, 40), st.booleans())
def test_the_pose_count_of_a_real_path_is_read_exactly(frame: str, poses: int, big: bool) -> None:
    t = STORE.types
    header = t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=3, nanosec=4), frame_id=frame
    )
    pose = t['geometry_msgs/msg/Pose'](
        position=t['geometry_msgs/msg/Point'](x=1.0, y=2.0, z=3.0),
        orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
    )
    msg = t['nav_msgs/msg/Path'](
        header=header, poses=[t['geometry_msgs/msg/PoseStamped'](header=header, pose=pose)] * poses
    )
    data = bytes(STORE.serialize_cdr(msg, 'nav_msgs/msg/Path', little_endian=not big))
    assert path_pose_count(data) == poses
    try:
        check_serialized(data, 't', 1 << 20, LIMITS, True)
    except LimitError:
        assert poses > 20
        count('serialized_path', 'LimitError')
        return
    assert poses <= 20
    count('serialized_path', 'ok')


coordinate = st.floats(allow_nan=False, allow_infinity=False, width=64)


@FUZZ
@given(st.lists(st.lists(st.tuples(coordinate, coordinate), min_size=0, max_size=6), max_size=4))
def test_candidate_markers_are_within_the_bounds_or_refused(paths: list) -> None:
    arrays = [np.array(p, dtype=np.float64).reshape(-1, 2) for p in paths]
    msg = candidates_message(TYPES, arrays, list(range(len(arrays))))
    try:
        batch = candidates_from_markers(msg, 'c', LIMITS)
    except (LimitError, MessageError) as exc:
        count('candidate_bounds', type(exc).__name__)
        return
    for candidate in batch.candidates:
        assert np.abs(candidate.points).max() <= 1e7
        length = np.linalg.norm(np.diff(candidate.points, axis=0), axis=1).sum()
        assert 0 < length <= 2000.0
    count('candidate_bounds', 'ok')
