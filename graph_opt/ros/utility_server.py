"""``utility_server``: the ROS 2 node that scores candidate paths from the live pose graph.

A thin adapter: messages are converted by :mod:`graph_opt.ros.conversions`, parameters are
validated by :mod:`graph_opt.ros.settings`, candidates are scored by
:func:`graph_opt.core.candidates.score_candidates`. Topics, QoS, parameters and the pairing rule
of the two ``pose_graph/*`` topics are documented in ``docs/utility_server.md``.
"""

from __future__ import annotations

import sys
import time
import traceback
from collections.abc import Callable
from typing import Any

import rclpy
from nav_msgs.msg import Path
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from graph_opt.core.candidates import best_candidate, score_candidates
from graph_opt.core.errors import GraphOptError
from graph_opt.core.pose_graph import PoseGraph
from graph_opt.ros import conversions
from graph_opt.ros.settings import (
    PARAMETER_NAMES,
    PARAMETERS,
    GraphDurability,
    ParameterSpec,
    ServerSettings,
    settings_from_parameters,
)

NODE_NAME = 'utility_server'

VERTICES_TOPIC = 'pose_graph/vertices'
EDGES_TOPIC = 'pose_graph/edges'
MARKER_GRAPH_TOPIC = 'slam_toolbox/graph_visualization'
RTABMAP_GRAPH_TOPIC = 'rtabmap/mapGraph'
SLAM_TOOLBOX_GRAPH_TOPIC = 'slam_toolbox/pose_graph'
CANDIDATES_TOPIC = 'candidate_paths'
CANDIDATE_PATH_TOPIC = 'candidate_path'
UTILITIES_TOPIC = 'candidate_utilities'
MARKERS_TOPIC = 'candidate_utilities/markers'
BEST_PATH_TOPIC = 'best_path'

_DURABILITY = {
    GraphDurability.TRANSIENT_LOCAL: DurabilityPolicy.TRANSIENT_LOCAL,
    GraphDurability.VOLATILE: DurabilityPolicy.VOLATILE,
    GraphDurability.BEST_AVAILABLE: DurabilityPolicy.BEST_AVAILABLE,
}


def _qos(durability: DurabilityPolicy) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=durability,
    )


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The ROS parameter descriptor of a :class:`~graph_opt.ros.settings.ParameterSpec`."""
    result = ParameterDescriptor(
        name=spec.name,
        description=spec.description,
        additional_constraints=spec.constraints,
        read_only=spec.read_only,
    )
    if spec.limits is not None:
        low, high = spec.limits
        if isinstance(spec.default, int) and not isinstance(spec.default, bool):
            result.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            result.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
            ]
    return result


def _optional_message_type(module: str, name: str) -> Any | None:
    try:
        return getattr(__import__(module, fromlist=[name]), name)
    except (ImportError, AttributeError):
        return None


class UtilityServer(Node):
    """Scores candidate paths against the latest pose graph and publishes their utilities.

    Raises
    ------
    ValueError
        On construction, when the start-up parameters are invalid (the reason names the
        parameter).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for spec in PARAMETERS:
            self.declare_parameter(spec.name, spec.default, descriptor(spec))
        self._settings: ServerSettings = settings_from_parameters(self._parameter_values())
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._types = conversions.ros_output_types()
        self._topic_loggers: dict[str, Any] = {}

        self._vertices: conversions.VertexTable | None = None
        self._edges: conversions.EdgeTable | None = None
        self._vertices_count = 0
        self._edges_count = 0
        self._paired = (0, 0)
        self._graph: PoseGraph | None = None
        self._batch: conversions.CandidateBatch | None = None

        graph_qos = _qos(_DURABILITY[self._settings.graph_durability])
        latest_qos = _qos(DurabilityPolicy.VOLATILE)
        output_qos = _qos(DurabilityPolicy.TRANSIENT_LOCAL)
        self._subscriptions_by_topic: dict[str, Any] = {}
        self._subscribe(Float64MultiArray, VERTICES_TOPIC, self._on_vertices, graph_qos)
        self._subscribe(Float64MultiArray, EDGES_TOPIC, self._on_edges, graph_qos)
        self._subscribe(MarkerArray, MARKER_GRAPH_TOPIC, self._on_marker_graph, latest_qos)
        self._subscribe(MarkerArray, CANDIDATES_TOPIC, self._on_candidate_markers, latest_qos)
        self._subscribe(Path, CANDIDATE_PATH_TOPIC, self._on_candidate_path, latest_qos)
        map_graph = _optional_message_type('rtabmap_msgs.msg', 'MapGraph')
        if map_graph is not None:
            self._subscribe(map_graph, RTABMAP_GRAPH_TOPIC, self._on_map_graph, latest_qos)
        else:
            self.get_logger().info(f'rtabmap_msgs not importable: {RTABMAP_GRAPH_TOPIC} unused')
        pose_graph = _optional_message_type('slam_toolbox.msg', 'PoseGraph')
        if pose_graph is not None:
            self._subscribe(
                pose_graph, SLAM_TOOLBOX_GRAPH_TOPIC, self._on_slam_toolbox_graph, latest_qos
            )
        else:
            self.get_logger().info(
                f'slam_toolbox messages not importable: {SLAM_TOOLBOX_GRAPH_TOPIC} unused'
            )
        self._utilities_pub = self.create_publisher(Float64MultiArray, UTILITIES_TOPIC, output_qos)
        self._markers_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, output_qos)
        self._best_path_pub = self.create_publisher(Path, BEST_PATH_TOPIC, output_qos)
        self.get_logger().info(
            f'ready: scoring {",".join(c.value for c in self._settings.criteria)} '
            f'({self._settings.utility.value}); utilities on {self._utilities_pub.topic_name}'
        )

    # ------------------------------------------------------------------ parameters

    def _parameter_values(self) -> dict[str, object]:
        return {name: self.get_parameter(name).value for name in PARAMETER_NAMES}

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        values = self._parameter_values()
        values.update({p.name: p.value for p in parameters})
        try:
            settings = settings_from_parameters(values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._settings = settings
        self.get_logger().info(
            'parameters changed: ' + ', '.join(f'{p.name}={p.value!r}' for p in parameters)
        )
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ plumbing

    def _subscribe(
        self, msg_type: Any, topic: str, callback: Callable[[str, Any], None], qos: QoSProfile
    ) -> None:
        holder: dict[str, str] = {}

        def guarded(msg: Any) -> None:
            resolved = holder['topic']
            try:
                callback(resolved, msg)
            except GraphOptError as exc:
                self._warn(resolved, f'rejected: {exc}')
            except Exception:  # the node keeps serving, whatever a message holds
                self._warn(resolved, f'unexpected error, dropped:\n{traceback.format_exc()}')

        subscription = self.create_subscription(msg_type, topic, guarded, qos)
        holder['topic'] = subscription.topic_name
        self._subscriptions_by_topic[topic] = subscription

    def _warn(self, topic: str, text: str) -> None:
        logger = self._topic_loggers.get(topic)
        if logger is None:
            relative = topic.removeprefix(self.get_namespace().rstrip('/') + '/')
            logger = self.get_logger().get_child(relative.replace('/', '.'))
            self._topic_loggers[topic] = logger
        logger.warning(text, throttle_duration_sec=self._settings.warning_throttle_sec)

    # ------------------------------------------------------------------ graph inputs

    def _on_vertices(self, topic: str, msg: Any) -> None:
        self._vertices = conversions.vertices_from_multiarray(msg, topic, self._settings.limits)
        self._vertices_count += 1
        self._pair(topic)

    def _on_edges(self, topic: str, msg: Any) -> None:
        self._edges = conversions.edges_from_multiarray(msg, topic, self._settings.limits)
        self._edges_count += 1
        self._pair(topic)

    def _pair(self, topic: str) -> None:
        if self._vertices is None or self._edges is None:
            return
        vertices_new = self._vertices_count != self._paired[0]
        edges_new = self._edges_count != self._paired[1]
        if not (vertices_new and edges_new):
            return
        problem = conversions.pairing_problem(self._vertices, self._edges)
        if problem is not None:
            self._warn(topic, f'holding the graph until the other topic catches up: {problem}')
            return
        self._paired = (self._vertices_count, self._edges_count)
        graph = conversions.graph_from_tables(self._vertices, self._edges, topic)
        self._set_graph(topic, graph)

    def _on_marker_graph(self, topic: str, msg: Any) -> None:
        graph = conversions.graph_from_markers(
            msg,
            self._settings.marker_odometry_information,
            self._settings.marker_loop_closure_information,
            topic,
            self._settings.marker_match_tolerance,
            self._settings.limits,
        )
        self._set_graph(topic, graph)

    def _on_map_graph(self, topic: str, msg: Any) -> None:
        graph = conversions.graph_from_map_graph(
            msg, self._settings.rtabmap_projection, topic, self._settings.limits
        )
        self._set_graph(topic, graph)

    def _on_slam_toolbox_graph(self, topic: str, msg: Any) -> None:
        graph = conversions.graph_from_slam_toolbox_pose_graph(msg, topic, self._settings.limits)
        self._set_graph(topic, graph)

    def _set_graph(self, topic: str, graph: PoseGraph) -> None:
        self._graph = conversions.require_connected(graph, topic)
        self.get_logger().debug(
            f'graph from {topic}: {graph.node_count} vertices, {graph.edge_count} edges'
        )
        self._score(topic)

    # ------------------------------------------------------------------ candidates

    def _on_candidate_markers(self, topic: str, msg: Any) -> None:
        self._batch = conversions.candidates_from_markers(msg, topic, self._settings.limits)
        self._score(topic)

    def _on_candidate_path(self, topic: str, msg: Any) -> None:
        self._batch = conversions.candidate_from_path(msg, topic, self._settings.limits)
        self._score(topic)

    def _score(self, topic: str) -> None:
        graph, batch, settings = self._graph, self._batch, self._settings
        if graph is None or batch is None:
            return
        start = time.perf_counter()
        utilities = score_candidates(
            graph,
            batch.paths,
            settings.criteria,
            settings.utility,
            settings.models[graph.group],
            settings.frame,
            settings.spectrum,
        )
        scored = time.perf_counter()
        if not batch.frame_id:
            batch = conversions.CandidateBatch(
                settings.frame_id, batch.stamp_sec, batch.stamp_nanosec, batch.candidates
            )
        best = best_candidate(utilities)
        self._utilities_pub.publish(
            conversions.utilities_message(self._types, batch.ids, settings.criteria, utilities)
        )
        self._markers_pub.publish(
            conversions.utility_markers(self._types, batch, utilities, settings.criteria[0], best)
        )
        if best is not None:
            self._best_path_pub.publish(conversions.best_path_message(self._types, batch, best))
        self.get_logger().debug(
            f'{len(batch.candidates)} candidates scored on {graph.node_count} vertices '
            f'in {1e3 * (scored - start):.1f} ms, outputs published '
            f'{1e3 * (time.perf_counter() - scored):.1f} ms later (after {topic})'
        )


def main(args: list[str] | None = None) -> int:
    """Run the node until Ctrl-C or shutdown: ``utility_server [--ros-args ...]``.

    Returns 0 after a shutdown, 2 when the start-up parameters are invalid.
    """
    rclpy.init(args=args)
    try:
        node = UtilityServer()
    except (ValueError, ParameterException) as exc:
        print(f'{NODE_NAME}: invalid parameters: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # A signal that shuts the context down while the executor builds its wait set makes
        # rclpy raise its internal RCLError instead of ExternalShutdownException.
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
