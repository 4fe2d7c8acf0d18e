"""The utility server's parameters: one table of specifications, with their defaults and choices.

Pure Python (no rclpy): :data:`PARAMETERS` is the one table the node declares (each
:class:`ParameterSpec` becomes a declared parameter with a descriptor in
:mod:`graph_opt.ros.utility_server`), ``config/utility_server.yaml`` mirrors and
:mod:`graph_opt.ros.settings` validates into :class:`~graph_opt.ros.settings.ServerSettings`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.base.limits import DEFAULT_BOUNDS, MAX_NEW_VERTICES_PER_CANDIDATE
from graph_opt.core.information.fim import (
    CONSTANT_INFORMATION_SE2,
    CONSTANT_INFORMATION_SE3,
    Frame,
)
from graph_opt.core.scoring.candidates import Utility
from graph_opt.ros.conversions import RtabmapProjection

ParameterValue = bool | int | float | str | list[float] | list[str]


_PAPER_ROW_MAJOR = [float(v) for v in CONSTANT_INFORMATION_SE2.ravel()]


_SE3_DIAGONAL = [float(v) for v in np.diag(CONSTANT_INFORMATION_SE3)]


class GraphDurability(enum.Enum):
    """Durability QoS of the pose-graph subscriptions (``pose_graph/*`` and the other graphs).

    ``AUTOMATIC`` (default): a volatile subscription per graph topic from the start (matches
    every publisher, e.g. ROS's default QoS, as soon as DDS discovers it), and a transient-local
    one while every publisher discovered is latched (receives their graph published before the
    server started); a message delivered to both is used once
    (:mod:`graph_opt.ros.graph_inputs`).
    ``TRANSIENT_LOCAL`` receives a latched graph but matches only transient-local publishers;
    ``VOLATILE`` matches every publisher but misses what was published before it started;
    ``BEST_AVAILABLE`` picks transient-local if every publisher discovered when the server
    starts offers it (racy: a publisher discovered later is not taken into account).
    """

    AUTOMATIC = 'automatic'
    TRANSIENT_LOCAL = 'transient_local'
    VOLATILE = 'volatile'
    BEST_AVAILABLE = 'best_available'


class GraphLayout(enum.Enum):
    """How ``pose_graph/vertices`` and ``pose_graph/edges`` are laid out.

    ``LABELLED`` (default): self-describing 2-D tables (see
    :mod:`graph_opt.ros.conversions.labelled`). ``EXPLORB_SLAM``: the paper authors'
    ExplORB-SLAM ``vertex_list`` / ``edge_list`` (:mod:`graph_opt.ros.conversions.explorb_slam`).
    """

    LABELLED = 'labelled'
    EXPLORB_SLAM = 'explorb_slam'


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: name, default (which fixes its type), description and constraints.

    ``limits`` is an inclusive ``(from, to)`` range for an integer or a double; ``read_only``
    parameters are only settable at start-up (command line or YAML file).
    """

    name: str
    default: ParameterValue
    description: str
    limits: tuple[float, float] | None = None
    read_only: bool = False
    constraints: str = ''

    @property
    def is_floating(self) -> bool:
        """Whether the value is a double or an array of doubles (an integer is accepted)."""
        if isinstance(self.default, list):
            return bool(self.default) and isinstance(self.default[0], float)
        return isinstance(self.default, float)


def choices_text(enum_type: type[enum.Enum]) -> str:
    return 'one of: ' + ', '.join(str(member.value) for member in enum_type)


PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'criteria',
        ['D'],
        'Criteria scored, one utility column each, in this order; the first ranks candidates',
        constraints='non-empty; each ' + choices_text(Criterion) + ' (case-insensitive)',
    ),
    ParameterSpec(
        'utility',
        Utility.GAIN.value,
        'How criterion values become utilities',
        constraints=choices_text(Utility),
    ),
    ParameterSpec(
        'frame',
        Frame.LOCAL.value,
        'Frame of the edge information matrices',
        constraints=choices_text(Frame),
    ),
    ParameterSpec(
        'spectrum',
        Spectrum.ANCHORED.value,
        'Eigenvalues a criterion averages',
        constraints=choices_text(Spectrum),
    ),
    ParameterSpec(
        'node_spacing', 1.0, 'Distance between expected new vertices [m]', limits=(0.01, 100.0)
    ),
    ParameterSpec(
        'odometry_scale_with_distance',
        False,
        'Scale odometry information by node_spacing / step length (random-walk noise)',
    ),
    ParameterSpec(
        'odometry_information_se2',
        _PAPER_ROW_MAJOR,
        'FIM of an expected odometry edge of length node_spacing, SE(2) (x, y, theta)',
        constraints='3 values (diagonal) or 9 (row-major); symmetric PSD',
    ),
    ParameterSpec(
        'odometry_information_se3',
        _SE3_DIAGONAL,
        'FIM of an expected odometry edge, SE(3) (x, y, z, rx, ry, rz)',
        constraints='6 values (diagonal) or 36 (row-major); symmetric PSD',
    ),
    ParameterSpec(
        'loop_closure_radius',
        2.0,
        'Expected loop closures join vertices at most this far apart [m]; 0: none',
        limits=(0.0, 1000.0),
    ),
    ParameterSpec(
        'loop_closure_min_id_gap',
        10,
        "Expected loop closures join only vertices at least this many ids older than the robot's",
        limits=(1, 1_000_000_000),
    ),
    ParameterSpec(
        'loop_closure_max_per_node',
        1,
        'Most expected loop closures per new vertex, nearest first; 0: all in radius',
        limits=(0, 100_000),
    ),
    ParameterSpec(
        'loop_closure_information_se2',
        _PAPER_ROW_MAJOR,
        'FIM of an expected loop-closure edge, SE(2)',
        constraints='3 values (diagonal) or 9 (row-major); symmetric PSD',
    ),
    ParameterSpec(
        'loop_closure_information_se3',
        _SE3_DIAGONAL,
        'FIM of an expected loop-closure edge, SE(3)',
        constraints='6 values (diagonal) or 36 (row-major); symmetric PSD',
    ),
    ParameterSpec(
        'marker_odometry_information',
        _PAPER_ROW_MAJOR,
        'FIM given to slam_toolbox marker edges between consecutive vertex ids, SE(2)',
        constraints='3 values (diagonal) or 9 (row-major); symmetric PSD',
    ),
    ParameterSpec(
        'marker_loop_closure_information',
        _PAPER_ROW_MAJOR,
        'FIM given to the other slam_toolbox marker edges (loop closures), SE(2)',
        constraints='3 values (diagonal) or 9 (row-major); symmetric PSD',
    ),
    ParameterSpec(
        'marker_match_tolerance',
        1e-3,
        'An edge end point names the nearest vertex within this distance [m]',
        limits=(0.0, 10.0),
        constraints='> 0',
    ),
    ParameterSpec(
        'rtabmap_group',
        RtabmapProjection.SE2.value,
        'Read rtabmap_msgs/MapGraph as SE2 (x, y, yaw) or SE3',
        constraints=choices_text(RtabmapProjection),
    ),
    ParameterSpec(
        'max_nodes', 200_000, 'Graphs with more vertices are refused', limits=(1, 100_000_000)
    ),
    ParameterSpec(
        'max_edges', 1_000_000, 'Graphs with more edges are refused', limits=(0, 1_000_000_000)
    ),
    ParameterSpec(
        'max_candidates', 100, 'Candidate batches with more paths are refused', limits=(1, 100_000)
    ),
    ParameterSpec(
        'max_points_per_candidate',
        10_000,
        'Candidates with more points are refused',
        limits=(2, 100_000_000),
    ),
    ParameterSpec(
        'max_new_vertices_per_candidate',
        DEFAULT_BOUNDS.max_new_vertices_per_candidate,
        'Candidates whose expected graph adds more vertices (path length / node_spacing) are '
        'refused',
        limits=(1, MAX_NEW_VERTICES_PER_CANDIDATE),
    ),
    ParameterSpec(
        'max_coordinate',
        DEFAULT_BOUNDS.max_coordinate,
        'Vertex poses and candidate points with a coordinate beyond +-this are refused [m]',
        limits=(1.0, 1e300),
    ),
    ParameterSpec(
        'max_information',
        DEFAULT_BOUNDS.max_information,
        'Information matrices with an entry beyond +-this are refused (graph edges, the '
        'expected-graph model)',
        limits=(1.0, 1e300),
    ),
    ParameterSpec(
        'max_message_bytes',
        64 * 1024 * 1024,
        'Messages whose serialized size exceeds this are refused before they are decoded [bytes]',
        limits=(1024, 2**31 - 1),
        read_only=True,
    ),
    ParameterSpec(
        'map_frame',
        'map',
        'Frame of the pose graph: candidates and graph markers stamped in another (non-empty) '
        'frame are refused; outputs are in it',
        constraints='non-empty',
    ),
    ParameterSpec(
        'frame_id',
        'map',
        'Deprecated alias of map_frame (a value other than map is used as map_frame)',
        constraints='non-empty',
    ),
    ParameterSpec(
        'graph_layout',
        GraphLayout.LABELLED.value,
        'Layout of pose_graph/vertices and pose_graph/edges',
        constraints=choices_text(GraphLayout),
    ),
    ParameterSpec(
        'repair_information',
        False,
        'Project indefinite pose_graph/edges information onto the PSD cone (negative '
        'eigenvalues to 0) and count it, instead of refusing the message',
    ),
    ParameterSpec(
        'graph_durability',
        GraphDurability.AUTOMATIC.value,
        'Durability of the pose-graph subscriptions',
        read_only=True,
        constraints=choices_text(GraphDurability),
    ),
    ParameterSpec(
        'max_pending_batches',
        10,
        'Candidate batches waiting to be scored, each answered in order; more drop the oldest',
        limits=(1, 10_000),
        read_only=True,
    ),
    ParameterSpec(
        'first_graph_timeout_sec',
        10.0,
        'Batches sent before the first graph wait this long for it, then are refused '
        '(no_graph_yet); diagnostics WARN while no graph has come this long after start [s]',
        limits=(0.0, 86400.0),
        read_only=True,
    ),
    ParameterSpec(
        'pending_warn_batches',
        5,
        'Diagnostics WARN while at least this many scorings wait',
        limits=(1, 10_000),
        read_only=True,
    ),
    ParameterSpec(
        'warning_throttle_sec',
        5.0,
        'Warnings about bad messages repeat at most this often, per topic [s]',
        limits=(0.0, 3600.0),
        read_only=True,
    ),
    ParameterSpec(
        'diagnostics_period_sec',
        1.0,
        'Counters are published on diagnostics this often, and soon after rejections [s]',
        limits=(0.01, 3600.0),
        read_only=True,
    ),
    ParameterSpec(
        'counters_log_period_sec',
        10.0,
        'Counters are logged at INFO at most this often, when they changed [s]; 0: never',
        limits=(0.0, 86400.0),
        read_only=True,
    ),
)


PARAMETER_NAMES: tuple[str, ...] = tuple(spec.name for spec in PARAMETERS)
