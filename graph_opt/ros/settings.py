"""The utility server's parameters validated into settings, from values or a parameters file.

Pure Python (no rclpy), so the validation is tested without ROS: :func:`settings_from_parameters`
checks the values of every parameter of :data:`~graph_opt.ros.parameters.PARAMETERS` into
:class:`ServerSettings`; :func:`settings_from_yaml` reads a ROS 2 parameters file first.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.base.limits import Bounds, information_problem
from graph_opt.core.base.text import quoted
from graph_opt.core.graph.pose_graph import FloatArray, Group, PoseGraph, information_problems
from graph_opt.core.information.fim import Frame
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel
from graph_opt.core.scoring.candidates import CandidateScorer, Utility, model_weight_problem
from graph_opt.ros.conversions import Limits, RtabmapProjection
from graph_opt.ros.parameters import (
    PARAMETER_NAMES,
    PARAMETERS,
    GraphDurability,
    GraphLayout,
    ParameterValue,
    choices_text,
)

E = TypeVar('E', bound=enum.Enum)


@dataclass(frozen=True, eq=False)
class ServerSettings:
    """Validated settings of the utility server (see :data:`PARAMETERS`)."""

    criteria: tuple[Criterion, ...]
    utility: Utility
    frame: Frame
    spectrum: Spectrum
    models: Mapping[Group, ExpectedGraphModel]
    marker_odometry_information: FloatArray
    marker_loop_closure_information: FloatArray
    marker_match_tolerance: float
    rtabmap_projection: RtabmapProjection
    limits: Limits
    bounds: Bounds
    max_message_bytes: int
    map_frame: str
    graph_layout: GraphLayout
    repair_information: bool
    graph_durability: GraphDurability
    max_pending_batches: int
    first_graph_timeout_sec: float
    pending_warn_batches: int
    warning_throttle_sec: float
    diagnostics_period_sec: float
    counters_log_period_sec: float

    def scorer(self, graph: PoseGraph) -> CandidateScorer:
        """The :class:`~graph_opt.core.scoring.candidates.CandidateScorer` the server keeps for
        ``graph``: these settings' criteria, frame and spectrum, and the expected-graph model
        of the graph's group."""
        return CandidateScorer(
            graph,
            self.criteria,
            self.models[graph.group],
            self.frame,
            self.spectrum,
            bounds=self.bounds,
        )

    def scoring_problem(self, graph: PoseGraph | None = None) -> str | None:
        """Why these settings would make scoring fail on ``graph``, naming the parameter
        (``None``: they would not).

        The check scoring applies to a batch's edge weights
        (:func:`~graph_opt.core.scoring.candidates.model_weight_problem`), on ``graph``, or
        without one on a :func:`reference_graph` of each group (the paper's constant FIM,
        eq. 47), so that a value inside its range that scoring would refuse anyway (expected
        information of 1e15 or 1e-15 beside a graph of information near 1) is refused when it
        is set.
        """
        graphs = [graph] if graph is not None else [reference_graph(g) for g in Group]
        for each in graphs:
            found = model_weight_problem(each, self.models[each.group], self.criteria, self.frame)
            if found is not None:
                name, reason = found
                on = 'the current graph' if graph is not None else "a graph of the paper's FIM"
                return f'{name}_{each.group.value.lower()}: {reason} (on {on})'
        return None

    def score(self, graph: PoseGraph, paths: Sequence[ArrayLike]) -> FloatArray:
        """Utilities of ``paths`` on ``graph`` as the server scores them, with these
        settings' utility (see :func:`~graph_opt.core.scoring.candidates.score_candidates`)."""
        return self.scorer(graph).score(paths, self.utility)


def reference_graph(group: Group) -> PoseGraph:
    """Two vertices 1 m apart joined by an edge of the paper's constant FIM (eq. 47): what
    settings are checked on before the first graph (:meth:`ServerSettings.scoring_problem`)."""
    from graph_opt.core.information.fim import constant_information

    pose = [1.0, 0.0, 0.0] if group is Group.SE2 else [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    start = [0.0] * (len(pose) - 1) + [1.0 if group is Group.SE3 else 0.0]
    return PoseGraph.from_arrays(
        group, [0, 1], [start, pose], [[0, 1]], [constant_information(group)]
    )


def information_from_values(values: Sequence[float], group: Group, name: str) -> FloatArray:
    """An ``l x l`` FIM from ``l`` diagonal or ``l * l`` row-major parameter values.

    Raises
    ------
    ValueError
        Another number of values, naming the parameter.

    Examples
    --------
    >>> information_from_values([1.0, 2.0, 3.0], Group.SE2, 'x').diagonal().tolist()
    [1.0, 2.0, 3.0]
    """
    array = np.asarray(list(values), dtype=np.float64)
    dof = group.dof
    if array.shape == (dof,):
        return np.diag(array)
    if array.shape == (dof * dof,):
        return array.reshape(dof, dof)
    raise ValueError(
        f'{name}: expected {dof} (diagonal) or {dof * dof} (row-major) values, got {array.size}'
    )


def _shown(value: object) -> str:
    """``repr(value)`` cut to 60 characters, for one-line messages."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + '...'


def _as_float(name: str, value: float | np.number) -> float:
    """``float(value)``; an integer beyond the float range (over 308 digits) is a ValueError
    naming the parameter (not an OverflowError)."""
    try:
        return float(value)
    except OverflowError:
        digits = len(str(abs(int(value))))
        raise ValueError(f'{name}: {digits}-digit integer is beyond the float range') from None


class _Values:
    """Typed reads of raw parameter values; a wrong type is a ValueError naming the parameter."""

    def __init__(self, values: Mapping[str, object]) -> None:
        missing = [name for name in PARAMETER_NAMES if name not in values]
        if missing:
            raise ValueError(f'missing parameters: {", ".join(missing)}')
        self.values = values

    def number(self, name: str) -> float:
        value = self.values[name]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f'{name}: expected a number, got {_shown(value)}')
        return _as_float(name, value)

    def integer(self, name: str) -> int:
        value = self.values[name]
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f'{name}: expected an integer, got {_shown(value)}')
        return value

    def flag(self, name: str) -> bool:
        value = self.values[name]
        if not isinstance(value, bool):
            raise ValueError(f'{name}: expected true or false, got {_shown(value)}')
        return value

    def text(self, name: str) -> str:
        value = self.values[name]
        if not isinstance(value, str):
            raise ValueError(f'{name}: expected a string, got {_shown(value)}')
        return value

    def texts(self, name: str) -> list[str]:
        value = self.values[name]
        if isinstance(value, str) or not isinstance(value, Sequence):
            raise ValueError(f'{name}: expected a list of strings, got {_shown(value)}')
        for v in value:
            if not isinstance(v, str):
                raise ValueError(f'{name}: expected a list of strings, got {_shown(v)} in it')
        return list(value)

    def numbers(self, name: str) -> list[float]:
        value = self.values[name]
        if isinstance(value, str) or not isinstance(value, Sequence | np.ndarray):
            raise ValueError(f'{name}: expected a list of numbers, got {_shown(value)}')
        numbers = []
        for v in value:
            if isinstance(v, bool | np.bool_) or not isinstance(v, int | float | np.number):
                raise ValueError(f'{name}: expected a list of numbers, got {_shown(v)} in it')
            numbers.append(_as_float(name, v))
        return numbers

    def choice(self, name: str, parse: Callable[[str], E]) -> E:
        try:
            return parse(self.text(name))
        except ValueError as exc:
            raise ValueError(f'{name}: {exc}') from None

    def information(self, name: str, group: Group) -> FloatArray:
        matrix = information_from_values(self.numbers(name), group, name)
        for _, reason in information_problems(matrix[None]):
            raise ValueError(f'{name}: {reason}')
        found = information_problem(matrix[None], self.number('max_information'))
        if found is not None:
            raise ValueError(f'{name}: {found[1]}')
        return matrix


def _enum_parser(enum_type: type[E]) -> Callable[[str], E]:
    def parse(text: str) -> E:
        key = text.strip().lower()
        for member in enum_type:
            if str(member.value).lower() == key:
                return member
        raise ValueError(f'{_shown(text)} is not {choices_text(enum_type)}')

    return parse


def _check_limits(read: _Values) -> None:
    """Every ranged parameter within its range (ROS checks them too, but not for an integer
    given to a double parameter, nor for values read from a YAML file offline)."""
    for spec in PARAMETERS:
        if spec.limits is None:
            continue
        value = read.number(spec.name)
        low, high = spec.limits
        if not low <= value <= high:
            raise ValueError(f'{spec.name}: {_shown(value)} is outside [{low:g}, {high:g}]')


def _map_frame(read: _Values) -> str:
    map_frame, alias = read.text('map_frame'), read.text('frame_id')
    for name, value in (('map_frame', map_frame), ('frame_id', alias)):
        if not value.strip():
            raise ValueError(f'{name}: must not be empty')
    default = 'map'
    if alias != default and map_frame != default and alias != map_frame:
        raise ValueError(
            f'frame_id (deprecated alias of map_frame) is {_shown(alias)} but map_frame is '
            f'{_shown(map_frame)}: set map_frame only'
        )
    return map_frame if map_frame != default else alias


def settings_from_parameters(values: Mapping[str, object]) -> ServerSettings:
    """Validate parameter values (every name of :data:`PARAMETERS`) into settings.

    Raises
    ------
    ValueError
        The first invalid value, with the parameter's name and the reason.

    Examples
    --------
    >>> settings_from_parameters(default_parameters()).criteria
    (<Criterion.D: 'D'>,)
    """
    read = _Values(values)
    _check_limits(read)
    names = read.texts('criteria')
    if not names:
        raise ValueError('criteria: at least one criterion is needed')
    try:
        criteria = tuple(Criterion.parse(name) for name in names)
    except ValueError as exc:
        raise ValueError(f'criteria: {exc}') from None
    if len(set(criteria)) != len(criteria):
        raise ValueError('criteria: a criterion is listed twice')
    models = {}
    for group in Group:
        suffix = group.value.lower()
        try:
            models[group] = ExpectedGraphModel(
                node_spacing=read.number('node_spacing'),
                odometry_information=read.information(f'odometry_information_{suffix}', group),
                odometry_scale_with_distance=read.flag('odometry_scale_with_distance'),
                loop_closure_radius=read.number('loop_closure_radius'),
                loop_closure_min_id_gap=read.integer('loop_closure_min_id_gap'),
                loop_closure_information=read.information(
                    f'loop_closure_information_{suffix}', group
                ),
                loop_closure_max_per_node=read.integer('loop_closure_max_per_node'),
            )
        except GraphError as exc:
            raise ValueError(f'expected-graph model: {exc}') from None
    tolerance = read.number('marker_match_tolerance')
    if not tolerance > 0.0:
        raise ValueError(f'marker_match_tolerance: must be > 0, not {tolerance}')
    bounds = Bounds(
        max_coordinate=read.number('max_coordinate'),
        max_information=read.number('max_information'),
        max_new_vertices_per_candidate=read.integer('max_new_vertices_per_candidate'),
    )
    limits = Limits(
        max_nodes=read.integer('max_nodes'),
        max_edges=read.integer('max_edges'),
        max_candidates=read.integer('max_candidates'),
        max_points_per_candidate=read.integer('max_points_per_candidate'),
        max_coordinate=bounds.max_coordinate,
        max_path_length=bounds.max_new_vertices_per_candidate * read.number('node_spacing'),
    )
    return ServerSettings(
        criteria=criteria,
        utility=read.choice('utility', Utility.parse),
        frame=read.choice('frame', _enum_parser(Frame)),
        spectrum=read.choice('spectrum', _enum_parser(Spectrum)),
        models=models,
        marker_odometry_information=read.information('marker_odometry_information', Group.SE2),
        marker_loop_closure_information=read.information(
            'marker_loop_closure_information', Group.SE2
        ),
        marker_match_tolerance=tolerance,
        rtabmap_projection=read.choice('rtabmap_group', RtabmapProjection.parse),
        limits=limits,
        bounds=bounds,
        max_message_bytes=read.integer('max_message_bytes'),
        map_frame=_map_frame(read),
        graph_layout=read.choice('graph_layout', _enum_parser(GraphLayout)),
        repair_information=read.flag('repair_information'),
        graph_durability=read.choice('graph_durability', _enum_parser(GraphDurability)),
        max_pending_batches=read.integer('max_pending_batches'),
        first_graph_timeout_sec=read.number('first_graph_timeout_sec'),
        pending_warn_batches=read.integer('pending_warn_batches'),
        warning_throttle_sec=read.number('warning_throttle_sec'),
        diagnostics_period_sec=read.number('diagnostics_period_sec'),
        counters_log_period_sec=read.number('counters_log_period_sec'),
    )


def default_parameters() -> dict[str, ParameterValue]:
    """Every parameter's default value, by name."""
    return {spec.name: spec.default for spec in PARAMETERS}


def parameters_from_yaml(path: str | Path) -> dict[str, ParameterValue]:
    """Every parameter's value from a ROS 2 parameters file, defaults for those it omits.

    Reads the ``ros__parameters`` of the entry for ``/**``, ``utility_server`` or
    ``/utility_server`` (the forms ``--params-file`` matches for this node), or a plain mapping
    of parameter names.

    Raises
    ------
    ParseError
        The file cannot be read or is not YAML, has no entry for this node, or names a parameter
        the server does not have.
    """
    from graph_opt.core.base.errors import ParseError
    from graph_opt.ros.safe_yaml import load_yaml

    source = str(path)
    document = load_yaml(path)
    if not isinstance(document, dict):
        raise ParseError(source, None, 'expected a mapping of node names to ros__parameters')
    values: object = None
    for key in ('/**', '**', 'utility_server', '/utility_server'):
        entry = document.get(key)
        if isinstance(entry, dict) and isinstance(entry.get('ros__parameters'), dict):
            values = entry['ros__parameters']
            break
    if values is None:
        if all(isinstance(k, str) and k in PARAMETER_NAMES for k in document):
            values = document
        else:
            unknown = sorted(quoted(str(k), 40) for k in document if k not in PARAMETER_NAMES)
            raise ParseError(
                source,
                None,
                "no '/**' or 'utility_server' entry with ros__parameters, nor a mapping of "
                f'parameter names (unknown: {", ".join(unknown[:5])})',
            )
    assert isinstance(values, dict)
    unknown = sorted(str(k)[:60] for k in values if k not in PARAMETER_NAMES)
    if unknown:
        raise ParseError(source, None, f'unknown parameters: {", ".join(unknown[:10])}')
    return {**default_parameters(), **values}


def settings_from_yaml(path: str | Path | None) -> ServerSettings:
    """Validated settings from a parameters file (``None``: the defaults).

    Raises
    ------
    ParseError
        As :func:`parameters_from_yaml`, or an invalid value (naming the parameter).
    """
    from graph_opt.core.base.errors import ParseError

    values = default_parameters() if path is None else parameters_from_yaml(path)
    try:
        return settings_from_parameters(values)
    except ValueError as exc:
        raise ParseError(str(path), None, str(exc)) from None
