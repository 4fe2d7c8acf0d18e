"""Definitions of the optional message types graph_opt reads, and a rosbags typestore with them.

rtabmap_msgs and slam_toolbox are seldom installed next to graph_opt, yet their messages are in
the bags users record. The definitions below are written from the public ``.msg`` files
(rtabmap_msgs of introlab/rtabmap_ros for ROS 2; slam_toolbox's ``msg/`` since its
``Pose2D -> Pose`` change); registering them lets rosbags build, serialize and embed the schemas
of these types without the packages. Pure Python: rosbags is imported only when a typestore is
asked for.
"""

from __future__ import annotations

from typing import Any

#: ``msgtype -> .msg text`` of the types of the two optional packages.
EXTRA_MESSAGE_DEFINITIONS: dict[str, str] = {
    'rtabmap_msgs/msg/Link': """
int32 from_id
int32 to_id
int32 type
geometry_msgs/Transform transform
float64[36] information
""",
    'rtabmap_msgs/msg/MapGraph': """
std_msgs/Header header
geometry_msgs/Transform map_to_odom
int32[] poses_id
geometry_msgs/Pose[] poses
Link[] links
""",
    'slam_toolbox/msg/GraphNode': """
int32 node_id
geometry_msgs/Pose pose
""",
    'slam_toolbox/msg/GraphEdge': """
int32 source_id
int32 target_id
geometry_msgs/Pose relative_pose
float64[9] covariance
""",
    'slam_toolbox/msg/PoseGraph': """
std_msgs/Header header
GraphNode[] nodes
GraphEdge[] edges
""",
}


def jazzy_typestore() -> Any:
    """A rosbags typestore of ROS 2 Jazzy plus :data:`EXTRA_MESSAGE_DEFINITIONS`.

    Examples
    --------
    >>> 'rtabmap_msgs/msg/MapGraph' in jazzy_typestore().types
    True
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    for msgtype, text in EXTRA_MESSAGE_DEFINITIONS.items():
        typestore.register(get_types_from_msg(text, msgtype))
    return typestore
