"""Conversions between ROS messages and the core's types, duck-typed on field names.

Converters read message fields by name and never check message classes, so the same code reads
messages received by rclpy and messages decoded from bags by rosbags (including types such as
rtabmap_msgs/MapGraph that need not be installed). Array fields are read as numpy views
(``array.array`` from rclpy, ``numpy.ndarray`` from rosbags), never row by row.

One module per message family, the shared checks in :mod:`.validation`:

* :mod:`.labelled`: ``pose_graph/vertices`` and ``pose_graph/edges`` as self-describing tables;
* :mod:`.explorb_slam`: the same two topics in the paper authors' ExplORB-SLAM layout;
* :mod:`.slam_toolbox`: slam_toolbox's graph markers and PoseGraph;
* :mod:`.rtabmap`: rtabmap_msgs/MapGraph;
* :mod:`.candidates`: candidate batches (MarkerArray, nav_msgs/Path);
* :mod:`.outputs`: the server's outputs and the messages its peers publish.

Every bad input raises :class:`~graph_opt.core.base.errors.MessageError` naming the topic and the
field, :class:`~graph_opt.core.base.errors.LimitError` when a configured size limit is exceeded, or
:class:`~graph_opt.core.base.errors.FrameMismatchError` for a message in another frame. This
package imports no ROS package until :func:`ros_output_types` is called.
"""

from graph_opt.ros.conversions.candidates import (
    Candidate,
    CandidateBatch,
    candidate_from_path,
    candidates_from_markers,
)
from graph_opt.ros.conversions.explorb_slam import (
    edges_from_explorb,
    explorb_tables,
    vertices_from_explorb,
)
from graph_opt.ros.conversions.labelled import (
    EDGES_LABEL,
    VERTEX_COLUMNS,
    VERTICES_LABEL,
    EdgeTable,
    VertexTable,
    edge_columns,
    edges_from_multiarray,
    graph_from_tables,
    pairing_problem,
    vertices_from_multiarray,
)
from graph_opt.ros.conversions.outputs import (
    CANDIDATES_LABEL,
    OUTPUT_MSGTYPES,
    REPLY_COLUMNS,
    GraphIdentity,
    OutputTypes,
    UtilityTable,
    best_path_message,
    candidates_message,
    default_message,
    explorb_graph_messages,
    graph_messages,
    ros_output_types,
    rosbags_output_types,
    utilities_from_multiarray,
    utilities_message,
    utility_markers,
)
from graph_opt.ros.conversions.rtabmap import RtabmapProjection, graph_from_map_graph
from graph_opt.ros.conversions.slam_toolbox import (
    SLAM_TOOLBOX_EDGE_NS,
    SLAM_TOOLBOX_VERTEX_NS,
    graph_from_markers,
    graph_from_slam_toolbox_pose_graph,
)
from graph_opt.ros.conversions.validation import (
    ADD,
    DELETE,
    DELETEALL,
    LINE_LIST,
    LINE_STRIP,
    NO_LIMITS,
    SPHERE,
    TEXT_VIEW_FACING,
    Limits,
    require_connected,
)

__all__ = [
    'ADD',
    'CANDIDATES_LABEL',
    'DELETE',
    'DELETEALL',
    'EDGES_LABEL',
    'LINE_LIST',
    'LINE_STRIP',
    'NO_LIMITS',
    'OUTPUT_MSGTYPES',
    'REPLY_COLUMNS',
    'SLAM_TOOLBOX_EDGE_NS',
    'SLAM_TOOLBOX_VERTEX_NS',
    'SPHERE',
    'TEXT_VIEW_FACING',
    'VERTEX_COLUMNS',
    'VERTICES_LABEL',
    'Candidate',
    'CandidateBatch',
    'EdgeTable',
    'GraphIdentity',
    'Limits',
    'OutputTypes',
    'RtabmapProjection',
    'UtilityTable',
    'VertexTable',
    'best_path_message',
    'candidate_from_path',
    'candidates_from_markers',
    'candidates_message',
    'default_message',
    'edge_columns',
    'edges_from_explorb',
    'edges_from_multiarray',
    'explorb_graph_messages',
    'explorb_tables',
    'graph_from_map_graph',
    'graph_from_markers',
    'graph_from_slam_toolbox_pose_graph',
    'graph_from_tables',
    'graph_messages',
    'pairing_problem',
    'require_connected',
    'ros_output_types',
    'rosbags_output_types',
    'utilities_from_multiarray',
    'utilities_message',
    'utility_markers',
    'vertices_from_explorb',
    'vertices_from_multiarray',
]
