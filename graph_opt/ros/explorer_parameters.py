"""The explorer's parameters: one table of specifications, validated into settings.

Pure Python (no rclpy): :data:`EXPLORER_PARAMETERS` is what :mod:`graph_opt.ros.explorer`
declares (each with a descriptor), what ``config/explorer.yaml`` lists and what
``explorer --help`` prints; :func:`explorer_settings` checks a full set of values (a
misspelt choice or a value out of range raises ``ValueError`` naming the parameter).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass

from graph_opt.core.base.errors import GraphOptError
from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.grid.planning import DEFAULT_OCCUPIED_THRESHOLD
from graph_opt.core.loop.frontier_goals import PlanSettings
from graph_opt.core.loop.goal_rule import GoalRule, RuleWeights
from graph_opt.ros.parameters import ParameterSpec, ParameterValue, choices_text
from graph_opt.ros.startup import parameter_lines


class PoseSource(enum.Enum):
    """Where the robot's position comes from.

    ``GRAPH``: the pose graph's latest vertex (highest id) on ``pose_graph/vertices`` or
    slam_toolbox's ``slam_toolbox/graph_visualization``, whichever came last. ``POSE``: the
    ``pose`` topic (geometry_msgs/PoseWithCovarianceStamped, as slam_toolbox publishes it).
    """

    GRAPH = 'graph'
    POSE = 'pose'


EXPLORER_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'rule',
        GoalRule.GRAPH_OPT.value,
        'How the goal is picked: graph_opt (utility with distance and size) or baseline '
        "(explore_lite's potential_scale * distance - gain_scale * size)",
        constraints=choices_text(GoalRule),
    ),
    ParameterSpec(
        'potential_scale', 3.0, 'Cost per metre of travel to a frontier', limits=(0.0, 1e6)
    ),
    ParameterSpec('gain_scale', 1.0, 'Cost removed per metre of frontier', limits=(0.0, 1e6)),
    ParameterSpec(
        'utility_scale',
        10.0,
        "Cost removed for the batch's best normalised graph_opt utility (graph_opt rule)",
        limits=(0.0, 1e6),
    ),
    ParameterSpec(
        'utility_criterion',
        '',
        'Utility column of candidate_utilities the rule uses; empty: the first criterion',
        constraints='empty or ' + choices_text(Criterion),
    ),
    ParameterSpec('robot_radius', 0.2, 'Obstacles are inflated by this [m]', limits=(0.0, 100.0)),
    ParameterSpec(
        'occupied_threshold',
        DEFAULT_OCCUPIED_THRESHOLD,
        'Map values at or above this are obstacles; known cells below it are free',
        limits=(1, 100),
    ),
    ParameterSpec(
        'min_frontier_size',
        0.75,
        'Frontiers shorter than this are ignored [m] (cells times resolution)',
        limits=(0.0, 1e4),
    ),
    ParameterSpec(
        'goal_radius',
        0.4,
        "A frontier's goal is the reachable cell within this of it nearest its centroid [m]",
        limits=(0.0, 100.0),
    ),
    ParameterSpec(
        'path_spacing', 0.5, 'Waypoints of candidate paths every this [m]', limits=(0.01, 100.0)
    ),
    ParameterSpec(
        'planner_frequency',
        0.25,
        'Frontiers are searched and the goal reconsidered this often [Hz] (also at once on '
        'arrival, when the goal leaves the frontier, after a blacklisting)',
        limits=(0.001, 100.0),
    ),
    ParameterSpec(
        'progress_timeout',
        30.0,
        'A goal the robot has not come progress_min_distance closer to for this long is '
        'blacklisted [s]',
        limits=(0.1, 1e6),
    ),
    ParameterSpec(
        'progress_min_distance',
        0.1,
        'Coming this much closer to the goal counts as progress [m]',
        limits=(0.0, 100.0),
    ),
    ParameterSpec(
        'goal_tolerance',
        0.5,
        'The goal is reached within this [m]; a goal still on the frontier once reached is '
        'blacklisted',
        limits=(0.01, 100.0),
    ),
    ParameterSpec(
        'blacklist_radius',
        0.5,
        'A frontier whose goal lies within this of a blacklisted goal is skipped [m]',
        limits=(0.0, 100.0),
    ),
    ParameterSpec(
        'blacklist_retries',
        1,
        'When only blacklisted frontiers are left, a goal blacklisted on an older map is '
        'tried again, at most this many times (0: never)',
        limits=(0, 1000),
    ),
    ParameterSpec(
        'server_timeout',
        5.0,
        'Wait this long for utility_server to answer a batch (and, from start, to be '
        'discovered), then decide by the baseline rule (graph_opt rule) [s]',
        limits=(0.01, 3600.0),
    ),
    ParameterSpec(
        'pose_source',
        PoseSource.GRAPH.value,
        "Where the robot's position comes from",
        constraints=choices_text(PoseSource),
    ),
    ParameterSpec(
        'map_frame',
        'map',
        'Frame of map, pose and the pose graph; outputs are stamped in it',
        constraints='non-empty',
    ),
    ParameterSpec(
        'max_candidates',
        100,
        'At most this many candidate paths per batch (those of lowest baseline cost)',
        limits=(1, 100_000),
    ),
    ParameterSpec(
        'stop_on_pause',
        True,
        "On explore/resume false, send the robot's current position as goal_pose (stops it)",
    ),
    ParameterSpec(
        'navigation_status_topic',
        'navigate_to_pose/_action/status',
        "nav2's NavigateToPose status (action_msgs/GoalStatusArray): an aborted goal is "
        'blacklisted, a succeeded one replans; empty: not watched',
        read_only=True,
    ),
    ParameterSpec('visualize', True, 'Publish explore/frontiers markers'),
    ParameterSpec(
        'diagnostics_period',
        1.0,
        'Status on /diagnostics this often [s]',
        limits=(0.01, 3600.0),
        read_only=True,
    ),
)

EXPLORER_PARAMETER_NAMES: tuple[str, ...] = tuple(spec.name for spec in EXPLORER_PARAMETERS)

NODE_NAME = 'explorer'
#: Topics: name, type, direction.
TOPICS = (
    ('map', 'nav_msgs/msg/OccupancyGrid', 'in'),
    ('pose', 'geometry_msgs/msg/PoseWithCovarianceStamped', 'in'),
    ('pose_graph/vertices', 'std_msgs/msg/Float64MultiArray', 'in'),
    ('slam_toolbox/graph_visualization', 'visualization_msgs/msg/MarkerArray', 'in'),
    ('candidate_utilities', 'std_msgs/msg/Float64MultiArray', 'in'),
    ('candidate_utilities/status', 'diagnostic_msgs/msg/DiagnosticArray', 'in'),
    ('explore/resume', 'std_msgs/msg/Bool', 'in'),
    ('navigate_to_pose/_action/status', 'action_msgs/msg/GoalStatusArray', 'in'),
    ('candidate_paths', 'visualization_msgs/msg/MarkerArray', 'out'),
    ('goal_pose', 'geometry_msgs/msg/PoseStamped', 'out'),
    ('explore/path', 'nav_msgs/msg/Path', 'out'),
    ('explore/frontiers', 'visualization_msgs/msg/MarkerArray', 'out'),
    ('explore/status', 'std_msgs/msg/String', 'out'),
    ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', 'out'),
)


def usage(program: str = NODE_NAME) -> str:
    """The text of ``explorer --help``."""
    lines = [
        f'usage: {program} [-h] [--ros-args [-p NAME:=VALUE] [--params-file FILE] ...]',
        '',
        'Frontier exploration: frontiers of the map, a path to each, scored by utility_server,',
        'the goal on goal_pose (nav2). Ctrl-C or SIGTERM: exit 0; invalid parameters: exit 2.',
        '',
        'topics (relative to the node namespace):',
    ]
    lines += [f'  {d:<4} {name:<34} {msgtype}' for name, msgtype, d in TOPICS]
    lines += ['', 'parameters (name, default, meaning):', *parameter_lines(EXPLORER_PARAMETERS)]
    lines += ['', 'documentation: docs/explorer.md']
    return '\n'.join(lines)


@dataclass(frozen=True)
class ExplorerSettings:
    """The explorer's validated parameters (:data:`EXPLORER_PARAMETERS`)."""

    rule: GoalRule
    weights: RuleWeights
    utility_criterion: Criterion | None
    plan: PlanSettings
    planner_frequency: float
    progress_timeout: float
    progress_min_distance: float
    goal_tolerance: float
    blacklist_retries: int
    server_timeout: float
    pose_source: PoseSource
    map_frame: str
    stop_on_pause: bool
    navigation_status_topic: str
    visualize: bool
    diagnostics_period: float


def _number(values: Mapping[str, ParameterValue], name: str) -> float:
    value = values[name]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f'{name}: expected a number, got {value!r}')
    number = float(value)
    spec = next(s for s in EXPLORER_PARAMETERS if s.name == name)
    if not math.isfinite(number):
        raise ValueError(f'{name}: must be finite, got {value!r}')
    if spec.limits is not None and not spec.limits[0] <= number <= spec.limits[1]:
        raise ValueError(f'{name}: {value!r} is outside {spec.limits[0]:g} to {spec.limits[1]:g}')
    return number


def _choice(values: Mapping[str, ParameterValue], name: str, kind: type[enum.Enum]) -> enum.Enum:
    value = str(values[name]).strip().lower()
    for member in kind:
        if member.value == value:
            return member
    raise ValueError(f'{name}: {values[name]!r} is not {choices_text(kind)}')


def explorer_settings(values: Mapping[str, ParameterValue]) -> ExplorerSettings:
    """Validate a full set of parameter values (name to value).

    Raises
    ------
    ValueError
        A value of the wrong type, out of range, or not one of its choices (naming it).
    """
    missing = [name for name in EXPLORER_PARAMETER_NAMES if name not in values]
    if missing:
        raise ValueError(f'missing parameters: {", ".join(missing)}')
    criterion_text = str(values['utility_criterion']).strip()
    try:
        criterion = Criterion.parse(criterion_text) if criterion_text else None
    except (GraphOptError, ValueError, KeyError):
        raise ValueError(
            f'utility_criterion: {criterion_text!r} is not empty or {choices_text(Criterion)}'
        ) from None
    frame = str(values['map_frame']).strip()
    if not frame:
        raise ValueError('map_frame: must not be empty')
    plan = PlanSettings(
        robot_radius=_number(values, 'robot_radius'),
        occupied_threshold=int(_number(values, 'occupied_threshold')),
        min_frontier_size=_number(values, 'min_frontier_size'),
        goal_radius=_number(values, 'goal_radius'),
        path_spacing=_number(values, 'path_spacing'),
        blacklist_radius=_number(values, 'blacklist_radius'),
        min_goal_distance=_number(values, 'goal_tolerance'),
        max_candidates=int(_number(values, 'max_candidates')),
    )
    rule = _choice(values, 'rule', GoalRule)
    source = _choice(values, 'pose_source', PoseSource)
    assert isinstance(rule, GoalRule) and isinstance(source, PoseSource)
    return ExplorerSettings(
        rule=rule,
        weights=RuleWeights(
            _number(values, 'potential_scale'),
            _number(values, 'gain_scale'),
            _number(values, 'utility_scale'),
        ),
        utility_criterion=criterion,
        plan=plan,
        planner_frequency=_number(values, 'planner_frequency'),
        progress_timeout=_number(values, 'progress_timeout'),
        progress_min_distance=_number(values, 'progress_min_distance'),
        goal_tolerance=_number(values, 'goal_tolerance'),
        blacklist_retries=int(_number(values, 'blacklist_retries')),
        server_timeout=_number(values, 'server_timeout'),
        pose_source=source,
        map_frame=frame,
        stop_on_pause=bool(values['stop_on_pause']),
        navigation_status_topic=str(values['navigation_status_topic']).strip(),
        visualize=bool(values['visualize']),
        diagnostics_period=_number(values, 'diagnostics_period'),
    )


def default_values() -> dict[str, ParameterValue]:
    """Every parameter at its default."""
    return {spec.name: spec.default for spec in EXPLORER_PARAMETERS}
