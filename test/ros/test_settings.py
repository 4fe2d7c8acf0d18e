"""The server's parameter table, its YAML file, its documentation and its validation (no ROS)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.graph.pose_graph import Group
from graph_opt.core.information.fim import CONSTANT_INFORMATION_SE2
from graph_opt.core.scoring.candidates import Utility
from graph_opt.ros.parameters import PARAMETER_NAMES, PARAMETERS, GraphDurability
from graph_opt.ros.settings import default_parameters, settings_from_parameters

REPO = Path(__file__).resolve().parents[2]


def yaml_parameters() -> dict[str, object]:
    text = (REPO / 'config' / 'utility_server.yaml').read_text()
    return yaml.safe_load(text)['/**']['ros__parameters']


def test_the_yaml_file_lists_every_parameter_at_its_default_and_type() -> None:
    values = yaml_parameters()
    assert list(values) == list(PARAMETER_NAMES)
    for spec in PARAMETERS:
        assert values[spec.name] == spec.default, spec.name
        assert type(values[spec.name]) is type(spec.default), spec.name
        if isinstance(spec.default, list):
            assert {type(v) for v in values[spec.name]} == {type(spec.default[0])}, spec.name


def test_the_documentation_describes_every_parameter() -> None:
    text = (REPO / 'docs' / 'utility_server.md').read_text()
    missing = [name for name in PARAMETER_NAMES if f'`{name}`' not in text]
    assert not missing


def test_specs_are_complete_and_defaults_in_range() -> None:
    for spec in PARAMETERS:
        assert spec.description, spec.name
        if spec.limits is not None:
            assert isinstance(spec.default, int | float) and not isinstance(spec.default, bool)
            assert spec.limits[0] <= spec.default <= spec.limits[1], spec.name


def test_defaults_make_the_documented_settings() -> None:
    settings = settings_from_parameters(default_parameters())
    assert settings.criteria == (Criterion.D,)
    assert settings.utility is Utility.GAIN
    assert settings.graph_durability is GraphDurability.AUTOMATIC
    se2 = settings.models[Group.SE2]
    np.testing.assert_array_equal(se2.odometry_information, CONSTANT_INFORMATION_SE2)
    assert settings.models[Group.SE3].odometry_information.shape == (6, 6)
    assert settings.limits.max_candidates == 100


@pytest.mark.parametrize(
    ('name', 'value', 'reason'),
    [
        ('criteria', [], 'criteria: at least one'),
        ('criteria', ['D', 'Q'], "criteria: unknown criterion 'Q'"),
        ('criteria', ['D', 'd'], 'listed twice'),
        ('utility', 'best', 'utility: unknown utility'),
        ('frame', 'world', "frame: 'world' is not one of: local, rotated, adjoint"),
        ('odometry_information_se2', [1.0, 2.0, 3.0, 4.0], 'expected 3 (diagonal) or 9'),
        ('odometry_information_se2', [1.0, -2.0, 3.0], 'not positive semi-definite'),
        ('loop_closure_information_se3', [1.0, 0.5] + [0.0] * 34, 'not symmetric'),
        ('node_spacing', 'far', 'node_spacing: expected a number'),
        ('node_spacing', 0.0, 'node_spacing: 0.0 is outside [0.01, 100]'),
        ('node_spacing', 0, 'node_spacing: 0.0 is outside [0.01, 100]'),
        ('map_frame', '', 'map_frame: must not be empty'),
        ('frame_id', ' ', 'frame_id: must not be empty'),
        ('graph_layout', 'orb', 'graph_layout'),
        ('marker_match_tolerance', 0.0, 'must be > 0'),
        ('max_nodes', 2.5, 'max_nodes: expected an integer'),
        ('graph_durability', 'durable', 'graph_durability'),
    ],
)
def test_invalid_values_are_refused_with_a_reason(name: str, value: object, reason: str) -> None:
    values = {**default_parameters(), name: value}
    with pytest.raises(ValueError) as caught:
        settings_from_parameters(values)
    assert reason in str(caught.value)


def test_an_integer_is_accepted_for_a_double() -> None:
    values = {**default_parameters(), 'node_spacing': 2, 'odometry_information_se2': [1, 2, 3]}
    settings = settings_from_parameters(values)
    assert settings.models[Group.SE2].node_spacing == 2.0
    np.testing.assert_array_equal(
        settings.models[Group.SE2].odometry_information, np.diag([1, 2, 3])
    )


def test_frame_id_is_a_deprecated_alias_of_map_frame() -> None:
    alias = settings_from_parameters({**default_parameters(), 'frame_id': 'world'})
    assert alias.map_frame == 'world'
    both = {**default_parameters(), 'frame_id': 'world', 'map_frame': 'odom'}
    with pytest.raises(ValueError, match='set map_frame only'):
        settings_from_parameters(both)


def test_a_missing_parameter_is_refused() -> None:
    values = default_parameters()
    del values['utility']
    with pytest.raises(ValueError, match='missing parameters: utility'):
        settings_from_parameters(values)


def test_the_settings_module_imports_no_rclpy() -> None:
    import subprocess
    import sys

    code = 'import sys, graph_opt.ros.settings; sys.exit("rclpy" in sys.modules)'
    assert subprocess.run([sys.executable, '-c', code], check=False).returncode == 0


@pytest.mark.parametrize('scale', [1e15, 1e-15])
def test_a_model_scoring_would_refuse_is_found_at_set_time(scale: float) -> None:
    """Inside every range, but its weights span over TRUSTED_RANGE with a graph of the
    paper's FIM: named before the first graph, and on a graph of the same scale it is fine."""
    from graph_opt.core.graph.pose_graph import PoseGraph

    values = {**default_parameters(), 'odometry_information_se2': [scale] * 3}
    settings = settings_from_parameters(values)
    problem = settings.scoring_problem()
    assert problem is not None and problem.startswith('odometry_information_se2: ')
    assert "(on a graph of the paper's FIM)" in problem
    assert settings_from_parameters(default_parameters()).scoring_problem() is None
    same_scale = PoseGraph.from_arrays(
        Group.SE2, [0, 1], [[0, 0, 0], [1, 0, 0]], [[0, 1]], [scale * np.eye(3)]
    )
    loop = {**values, 'loop_closure_information_se2': [scale] * 3}
    assert settings_from_parameters(loop).scoring_problem(same_scale) is None
