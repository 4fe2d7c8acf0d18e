"""rtabmap's rtabmap_msgs/MapGraph, read as SE(3) or projected to SE(2)."""

from __future__ import annotations

import enum
from typing import Any

import numpy as np

from graph_opt.core.base.errors import MessageError
from graph_opt.core.graph.pose_graph import Group, PoseGraph, information_problems
from graph_opt.ros.conversions.validation import (
    NO_LIMITS,
    Limits,
    build_graph,
    check_finite,
    check_frame,
    check_limit,
    first_duplicate,
    poses_array,
    read_field,
    yaw_of_quaternions,
)

#: rtabmap's information is over x, y, z, roll, pitch, yaw; SE(2) keeps these rows/columns.
RTABMAP_SE2_AXES = [0, 1, 5]


class RtabmapProjection(enum.Enum):
    """How rtabmap_msgs/MapGraph is read: full SE(3), or projected to SE(2)."""

    SE2 = 'SE2'
    SE3 = 'SE3'

    @classmethod
    def parse(cls, name: str) -> RtabmapProjection:
        """A projection from its name, case-insensitive."""
        for projection in cls:
            if projection.value.lower() == name.strip().lower():
                return projection
        raise ValueError(f'unknown group {name!r} (choose from SE2, SE3)')


def graph_from_map_graph(
    msg: Any,
    projection: RtabmapProjection = RtabmapProjection.SE3,
    topic: str = 'rtabmap/mapGraph',
    limits: Limits = NO_LIMITS,
    map_frame: str | None = None,
) -> PoseGraph:
    """Read an rtabmap_msgs/MapGraph: ``poses_id``, ``poses`` and ``links``.

    Each link's ``information`` is a ``6 x 6`` row-major FIM over ``x, y, z, roll, pitch, yaw``
    in the frame of ``from_id``. ``SE3`` keeps it whole (for small angles roll, pitch, yaw are
    the rotation vector of :mod:`graph_opt.core.graph.lie`); ``SE2`` keeps the ``x, y, yaw`` rows
    and columns, the information conditioned on ``z, roll, pitch`` (exact in rtabmap's 3-DoF mode,
    where those are not estimated), and the poses' ``x, y, yaw``. Links with ``from_id == to_id``
    (priors, gravity) are unary factors, not graph edges, and are skipped.

    A message whose ``header.frame_id`` is set and is not ``map_frame`` is refused
    (:class:`~graph_opt.core.base.errors.FrameMismatchError`; ``None`` checks nothing).

    Raises
    ------
    MessageError
        ``poses_id`` and ``poses`` of different lengths, duplicate ids, values that are not
        finite, a zero orientation quaternion, a link to an id not in ``poses_id``,
        information that is not PSD.
    LimitError
        Too many poses or links.
    """
    header = getattr(msg, 'header', None)
    if header is not None:
        check_frame(str(header.frame_id), map_frame, topic, 'header.frame_id')
    ids = np.asarray(read_field(msg, 'poses_id', topic), dtype=np.int64).reshape(-1)
    poses_msg = list(read_field(msg, 'poses', topic))
    links = list(read_field(msg, 'links', topic))
    check_limit(ids.size, limits.max_nodes, topic, 'poses_id', 'poses')
    check_limit(len(links), limits.max_edges, topic, 'links', 'links')
    if ids.size != len(poses_msg):
        raise MessageError(
            topic, 'poses', f'{len(poses_msg)} poses for {ids.size} ids in poses_id'
        )
    pose7 = poses_array(poses_msg)
    check_finite(pose7, topic, 'poses')
    duplicate = first_duplicate(ids)
    if duplicate is not None:
        raise MessageError(topic, 'poses_id', f'id {duplicate} appears more than once')
    from_to = np.array([(link.from_id, link.to_id) for link in links], dtype=np.int64)
    from_to = from_to.reshape(-1, 2)
    information = np.array(
        [np.asarray(link.information, dtype=np.float64) for link in links]
    ).reshape(-1, 36)
    binary = from_to[:, 0] != from_to[:, 1]
    kept = np.flatnonzero(binary)
    check_finite(information[kept], topic, 'links.information')
    info6 = information[kept].reshape(-1, 6, 6)
    if projection is RtabmapProjection.SE2:
        group = Group.SE2
        axes = np.array(RTABMAP_SE2_AXES)
        info = info6[:, axes[:, None], axes[None, :]]
        poses = np.column_stack([pose7[:, :2], yaw_of_quaternions(pose7[:, 3:7], topic, 'poses')])
    else:
        group = Group.SE3
        info = info6
        poses = pose7
        bad = np.flatnonzero(np.linalg.norm(pose7[:, 3:7], axis=1) < 1e-12)
        if bad.size:
            raise MessageError(topic, f'poses[{int(bad[0])}]', 'orientation quaternion is zero')
    for j, reason in information_problems(info):
        raise MessageError(topic, f'links[{int(kept[j])}].information', reason)
    known = np.isin(from_to[kept], ids)
    if not known.all():
        row, col = (int(v) for v in np.argwhere(~known)[0])
        raise MessageError(
            topic, f'links[{int(kept[row])}]', f'id {int(from_to[kept][row, col])} not in poses_id'
        )
    return build_graph(topic, group, ids, poses, from_to[kept], info, 'links')
