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


#: Deepest chain of embedded message types accepted in a recorded definition (Jazzy's deepest
#: standard messages nest about six).
MAX_DEFINITION_DEPTH = 64


def definition_problem(text: str, msgtype: str) -> str | None:
    """Why the ``ros2msg`` definition ``text`` of ``msgtype`` (as a bag embeds it, the
    dependencies after ``MSG:`` lines) cannot be used, else ``None``: a type that contains
    itself (directly or through others), or a chain of embedded types deeper than
    :data:`MAX_DEFINITION_DEPTH`. rosbags would recurse without end building either.

    Text that does not parse gives ``None`` (rosbags' own error says why).

    Examples
    --------
    >>> sep = '\\n' + '=' * 80 + '\\nMSG: '
    >>> text = 'pkg/B b' + sep + 'pkg/B\\npkg/C c' + sep + 'pkg/C\\npkg/B b'
    >>> definition_problem(text, 'pkg/msg/A')
    'pkg/msg/B contains itself (pkg/msg/B -> pkg/msg/C -> pkg/msg/B)'
    >>> definition_problem('float64 x', 'pkg/msg/A') is None
    True
    """
    from rosbags.typesys import get_types_from_msg

    try:
        types = get_types_from_msg(text, msgtype)
    except Exception:  # whatever the parser raises on bad text: rosbags reports it
        return None

    def named(node: Any) -> list[str]:
        kind, rest = node
        if kind.name == 'NAME':
            return [str(rest)]
        if kind.name in ('ARRAY', 'SEQUENCE'):
            return named(rest[0])
        return []

    children = {
        name: [ref for _, node in fields for ref in named(node)]
        for name, (_, fields) in types.items()
    }
    state: dict[str, int] = {}  # 1: on the path being walked, 2: done
    depth: dict[str, int] = {}  # the longest chain of embedded types from a type done
    for root in children:
        if root in state:
            continue
        state[root] = 1
        path = [root]
        stack = [iter(children[root])]
        while stack:
            child = next(stack[-1], None)
            if child is None:
                name = path.pop()
                stack.pop()
                state[name] = 2
                depth[name] = 1 + max((depth.get(c, 0) for c in children[name]), default=0)
                if depth[name] > MAX_DEFINITION_DEPTH:
                    return (
                        f'embedded types nest more than {MAX_DEFINITION_DEPTH} deep (from {name})'
                    )
                continue
            if child not in children or state.get(child) == 2:
                continue
            if state.get(child) == 1:
                cycle = ' -> '.join([*path[path.index(child) :], child])
                cycle = cycle if len(cycle) <= 100 else cycle[:97] + '...'
                return f'{child} contains itself ({cycle})'
            state[child] = 1
            path.append(child)
            stack.append(iter(children[child]))
    return None


def complete_types(typestore: Any) -> list[str]:
    """Register in ``typestore`` the types of :func:`jazzy_typestore` its types refer to but it
    lacks (a bag written by the mcap library may embed a definition without those it uses);
    the names added, sorted (empty: it was complete).

    Examples
    --------
    >>> from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    >>> store = get_typestore(Stores.EMPTY)
    >>> text = 'std_msgs/MultiArrayLayout layout\\nfloat64[] data'
    >>> store.register(get_types_from_msg(text, 'std_msgs/msg/Float64MultiArray'))
    >>> complete_types(store)
    ['std_msgs/msg/MultiArrayDimension', 'std_msgs/msg/MultiArrayLayout']
    """

    def names(node: Any) -> list[str]:
        kind, rest = node
        if kind.name == 'NAME':
            return [str(rest)]
        if kind.name in ('ARRAY', 'SEQUENCE'):
            return names(rest[0])
        return []

    def referenced(among: Any) -> set[str]:
        return {ref for _, fields in among for _, node in fields for ref in names(node)}

    have = typestore.fielddefs
    wanted = {name for name in referenced(have.values()) if name not in have}
    if not wanted:
        return []
    jazzy = jazzy_typestore().fielddefs
    added: dict[str, Any] = {}
    while wanted:
        name = wanted.pop()
        if name in added or name in have or name not in jazzy:
            continue
        added[name] = jazzy[name]
        wanted |= referenced([jazzy[name]])
    if added:
        typestore.register(added)
    return sorted(added)
