"""Hostile input, class by class: each is refused in one line naming where, or answered.

The classes of the hostile trial (issue 16): numbers in other scripts and forms, line breaks
other than ``\\n``, finite but huge values, degenerate graphs, candidates whose expected graph
would not fit, weights the incremental scorer cannot resolve, parameter files of the wrong
shape, arguments out of range, outputs that cannot be written, serialized messages over a limit.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pytest

from graph_opt.commands.arguments import at_least, every_option, output_directory, positive_float
from graph_opt.commands.entry_points import main
from graph_opt.commands.score import read_candidates
from graph_opt.core.base.errors import (
    GraphError,
    GraphOptError,
    LimitError,
    MessageError,
    ParseError,
)
from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion
from graph_opt.core.base.limits import DEFAULT_BOUNDS, Bounds, graph_problem
from graph_opt.core.graph.io import parse_g2o, read_g2o, split_lines
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel
from graph_opt.core.scoring.candidates import (
    INCREMENTAL_RANGE,
    TRUSTED_RANGE,
    CandidateScorer,
    Scoring,
    Utility,
)
from graph_opt.ros.conversions import Limits, candidates_message, rosbags_output_types
from graph_opt.ros.conversions.candidates import candidates_from_markers
from graph_opt.ros.conversions.serialized import check_serialized, path_pose_count
from graph_opt.ros.settings import settings_from_yaml

DATA = Path(__file__).resolve().parents[1] / 'graph_opt' / 'data'
EDGE = 'EDGE_SE2 0 1 1 0 0 10 0 0 10 0 100'


def two_vertices(*extra: str) -> str:
    return '\n'.join(['VERTEX_SE2 0 0 0 0', 'VERTEX_SE2 1 1 0 0', *extra]) + '\n'


# ----------------------------------------------------------------------------- g2o text


@pytest.mark.parametrize(
    'token',
    ['1_000', '+7', '\u0661', '\uff11', '1\u00a0', '0x1', '1.0', '1e2', '\u0967'],
    ids=[
        'underscore',
        'plus',
        'arabic-indic',
        'full-width',
        'nbsp',
        'hex',
        'float',
        'exp',
        'devanagari',
    ],  # fmt: skip
)
def test_ids_are_ascii_digits_only(token: str) -> None:
    with pytest.raises(ParseError, match=r'<string>:2: vertex id .* is not an integer'):
        parse_g2o(f'VERTEX_SE2 0 0 0 0\nVERTEX_SE2 {token} 1 0 0\n')


@pytest.mark.parametrize('token', ['1_0', '\uff11', '\u0663.5', '0x10', '1e', '٣'])
def test_numbers_are_ascii_decimals_only(token: str) -> None:
    with pytest.raises(ParseError, match=r'<string>:2: .* is not a number'):
        parse_g2o(f'VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 {token} 0 0\n')


def test_negative_ids_and_signed_numbers_are_read() -> None:
    graph = parse_g2o('VERTEX_SE2 -3 +1.5 -2e0 .5\nVERTEX_SE2 7 1. 0 0\n')
    assert graph.ids.tolist() == [-3, 7]
    assert graph.poses is not None and graph.poses[0].tolist() == [1.5, -2.0, 0.5]


@pytest.mark.parametrize('brk', ['\u2028', '\u0085', '\u2029', '\x0c', '\x1c', '\r'])
def test_only_newline_ends_a_line(brk: str) -> None:
    # A comment holding another line break stays one line: the next line is still read.
    text = f'VERTEX_SE2 0 0 0 0 # a comment{brk}EDGE_SE2 with words\nVERTEX_SE2 1 1 0 0\n{EDGE}\n'
    graph = parse_g2o(text)
    assert (graph.node_count, graph.edge_count) == (2, 1)
    assert split_lines(text)[0].endswith('with words')


def test_crlf_files_read_like_lf_files() -> None:
    lf = two_vertices(EDGE)
    crlf = parse_g2o(lf.replace('\n', '\r\n'))
    np.testing.assert_array_equal(crlf.information, parse_g2o(lf).information)


def test_unicode_spaces_do_not_separate_fields() -> None:
    with pytest.raises(ParseError, match=':1: VERTEX_SE2 needs 4 fields, got 3'):
        parse_g2o('VERTEX_SE2 0 0\u00a00 0\n')


def test_undecodable_byte_counts_lines_at_newlines_only(tmp_path: Path) -> None:
    path = tmp_path / 'f.g2o'
    path.write_bytes('# a\u2028b\nFIX \xff\n'.encode().replace(b'\xc3\xbf', b'\xff'))
    with pytest.raises(ParseError, match=r'f\.g2o:2: not UTF-8 text: byte 0xff at column 5'):
        read_g2o(path)


# ----------------------------------------------------------------------------- bounds


@pytest.mark.parametrize(
    ('text', 'line', 'needle'),
    [
        (two_vertices().replace('1 1 0 0', '1 1e300 0 0'), 2, 'max_coordinate'),
        (two_vertices('EDGE_SE2 0 1 1 0 0 1e300 0 0 1 0 1'), 3, 'max_information'),
        (two_vertices('EDGE_SE2 0 1 1 0 0 1.7e308 0 0 1.7e308 0 1.7e308'), 3, 'max_information'),
        (two_vertices('EDGE_SE2 0 1 2e7 0 0 1 0 0 1 0 1'), 3, 'max_coordinate'),
    ],
    ids=['pose', 'information', 'information-near-max', 'measurement'],
)
def test_finite_but_huge_values_are_refused_naming_the_line(
    text: str, line: int, needle: str
) -> None:
    with pytest.raises(ParseError, match=rf'<string>:{line}: .*{needle}'):
        parse_g2o(text)


@pytest.mark.parametrize('tiny', ['1e-101', '1e-200', '1e-310', '5e-324'])
def test_information_too_small_to_invert_is_refused_naming_the_line(tiny: str) -> None:
    # a positive diagonal entry whose inverse squared overflows: one line, not a LinAlgError
    with pytest.raises(ParseError, match=r'<string>:3: information diagonal entry .* is below'):
        parse_g2o(two_vertices(f'EDGE_SE2 0 1 1 0 0 100 0 0 100 0 {tiny}'))
    with pytest.raises(GraphError, match='below MIN_INFORMATION_DIAGONAL'):
        PoseGraph.from_arrays(
            Group.SE2, [0, 1], [[0, 0, 0], [1, 0, 0]], [[0, 1]], [np.eye(3) * float(tiny)]
        )


def test_information_at_the_floor_or_zero_is_answered(tmp_path: Path) -> None:
    chain = [f'VERTEX_SE2 {i} {i} 0 0' for i in range(4)]
    chain += [f'EDGE_SE2 {i} {i + 1} 1 0 0 1e-100 0 0 1e-100 0 1e-100' for i in range(3)]
    path = tmp_path / 'faint.g2o'
    path.write_text('\n'.join(chain) + '\n')
    assert main(['criteria', str(path), '--json']) == 0
    for info in ('1e-100 0 0 1e-100 0 1e-100', '0 0 0 0 0 0'):
        edge = f'EDGE_SE2 0 1 1 0 0 {info}'
        assert parse_g2o(two_vertices(edge)).edge_count == 1


def test_chained_poses_beyond_the_bound_are_refused() -> None:
    edges = '\n'.join(f'EDGE_SE2 {i} {i + 1} 6e6 0 0 1 0 0 1 0 1' for i in range(3)) + '\n'
    with pytest.raises(ParseError, match='chained from the edges: coordinate'):
        parse_g2o(edges)


def test_the_bounds_are_parameters() -> None:
    text = two_vertices().replace('1 1 0 0', '1 5e7 0 0')
    from graph_opt.core.graph.io import parse_g2o_file

    assert parse_g2o_file(text, bounds=Bounds(max_coordinate=1e8)).graph.node_count == 2
    with pytest.raises(GraphError, match='max_coordinate must be positive'):
        Bounds(max_coordinate=math.nan)


def test_every_bundled_dataset_is_within_the_default_bounds() -> None:
    for path in sorted(DATA.glob('*.g2o')):
        assert graph_problem(read_g2o(path), DEFAULT_BOUNDS) is None, path.name


# ----------------------------------------------------------------------------- the scorer


def line_graph(n: int, weight: float = 1.0) -> PoseGraph:
    return PoseGraph.from_arrays(
        Group.SE2,
        list(range(n)),
        [[float(i), 0.0, 0.0] for i in range(n)],
        [[i, i + 1] for i in range(n - 1)],
        [weight * np.eye(3)] * (n - 1),
    )


def test_a_candidate_over_the_new_vertex_bound_is_refused_before_it_is_built() -> None:
    scorer = CandidateScorer(line_graph(5), [Criterion.D], ExpectedGraphModel())
    here = np.array([4.0, 0.0])
    ten_km = np.array([here, here + [1e4, 0.0]])
    with pytest.raises(GraphError, match='path 1: 10000 m .* 10000 vertices, over max_new'):
        scorer.score([np.array([here, here + [3.0, 0.0]]), ten_km], Utility.GAIN)
    with pytest.raises(GraphError, match='path 0: coordinate 1e\\+300 exceeds max_coordinate'):
        scorer.score([np.array([here, [1e300, 0.0]])], Utility.GAIN)


def test_model_information_beyond_the_bound_is_refused() -> None:
    model = ExpectedGraphModel(odometry_information=1e50 * np.eye(3))
    with pytest.raises(GraphError, match='odometry_information: .* exceeds max_information'):
        CandidateScorer(line_graph(5), [Criterion.D], model)


@pytest.mark.parametrize('graph', ['disconnected', 'zero information', 'vertices only'])
def test_degenerate_graphs_are_scored_by_the_rebuild(graph: str) -> None:
    poses = [[0, 0, 0], [1, 0, 0], [5, 0, 0], [6, 0, 0]]
    g = {
        'disconnected': PoseGraph.from_arrays(
            Group.SE2, range(4), poses, [[0, 1], [2, 3]], [np.eye(3)] * 2
        ),
        'zero information': PoseGraph.from_arrays(
            Group.SE2, range(4), poses, [[0, 1], [1, 2], [2, 3]], [np.zeros((3, 3))] * 3
        ),
        'vertices only': PoseGraph.from_arrays(Group.SE2, range(4), poses, [], []),
    }[graph]
    paths = [np.array([[6.0, 0.0], [9.0, 0.0]]), np.array([[6.0, 0.0], [6.0, 4.0]])]
    model = ExpectedGraphModel()
    got = CandidateScorer(g, ALL_CRITERIA, model).score(paths, Utility.GAIN)
    want = CandidateScorer(g, ALL_CRITERIA, model, scoring=Scoring.REBUILD).score(
        paths, Utility.GAIN
    )
    assert np.isfinite(got).all()
    np.testing.assert_array_equal(got, want)


def test_weights_spanning_a_wide_range_fall_back_to_the_rebuild() -> None:
    graph = line_graph(40)
    paths = [np.array([[39.0, 0.0], [42.0, 4.0]]), np.array([[39.0, 0.0], [34.0, 0.0], [34, 5]])]
    # expected odometry of 1e10 I on edges of weight ~1: a range of 1e10, over 1e9
    model = ExpectedGraphModel(
        odometry_information=1e10 * np.eye(3), loop_closure_radius=1.5, loop_closure_min_id_gap=2
    )
    criteria = [Criterion.D, Criterion.A, Criterion.E]
    scorer = CandidateScorer(graph, criteria, model)
    scores = scorer.evaluate(paths, Utility.GAIN)
    rebuilt = CandidateScorer(graph, criteria, model, scoring=Scoring.REBUILD)
    assert scorer.fallbacks == 1
    assert any(note.startswith('the batch was rebuilt from scratch') for note in scores.notes)
    np.testing.assert_array_equal(scores.utilities, rebuilt.score(paths, Utility.GAIN))
    ordinary = CandidateScorer(graph, criteria, ExpectedGraphModel())
    assert ordinary.evaluate(paths, Utility.GAIN).notes == ()
    assert ordinary.fallbacks == 0
    assert INCREMENTAL_RANGE < TRUSTED_RANGE


def test_weights_spanning_beyond_trust_are_refused() -> None:
    graph = line_graph(30, weight=1e-4)
    model = ExpectedGraphModel(odometry_information=1e10 * np.eye(3))
    scorer = CandidateScorer(graph, [Criterion.D], model)
    with pytest.raises(GraphError, match='span a ratio of .* cannot be computed accurately'):
        scorer.score([np.array([[29.0, 0.0], [33.0, 0.0]])], Utility.GAIN)


# ----------------------------------------------------------------------------- parameters


@pytest.mark.parametrize(
    ('content', 'needle'),
    [
        (b'node_spacing: 1e-1\n', None),
        (b'/**:\n  ros__parameters:\n    max_information: 1e20\n', None),
        (b'odometry_information_se2: null\n', 'expected a list of numbers, got None'),
        (b'odometry_information_se2: {a: 1}\n', "expected a list of numbers, got {'a': 1}"),
        (b'odometry_information_se2: [true, false, true]\n', 'got True in it'),
        (b'odometry_information_se2: ["1", "2", "3"]\n', "got '1' in it"),
        (b'criteria: [1]\n', 'expected a list of strings, got 1 in it'),
        (b'criteria: ' + b'[' * 2000 + b']' * 2000 + b'\n', 'nested 2000 levels deep'),
        (b'node_spacing: 1\n\xff\n', ':2: not UTF-8 text'),
        (b'odometry_information_se2: [1e50, 1, 1]\n', 'exceeds max_information'),
        (b'loop_closure_information_se2: [[1, 2], 3, 4]\n', 'got [1, 2] in it'),
        (b'max_candidates: 1' + b'0' * 400 + b'\n', '401-digit integer is beyond the float'),
        (b'max_candidates: 5\nmax_candidate: 6\n', "(unknown: 'max_candidate')"),
        (b'odometry_information_se2: [1, 1, 1' + b'0' * 320 + b']\n', 'beyond the float range'),
    ],
)
def test_parameter_files_of_the_wrong_shape_are_one_line(
    tmp_path: Path, content: bytes, needle: str | None
) -> None:
    path = tmp_path / 'p.yaml'
    path.write_bytes(content)
    if needle is None:
        settings_from_yaml(path)
        return
    with pytest.raises(ParseError, match=None) as caught:
        settings_from_yaml(path)
    assert needle in str(caught.value) and '\n' not in str(caught.value)


def test_1e_minus_3_is_a_number_as_in_ros_parameter_files(tmp_path: Path) -> None:
    path = tmp_path / 'p.yaml'
    path.write_text('marker_match_tolerance: 1e-3\nnode_spacing: 2E0\n')
    settings = settings_from_yaml(path)
    assert settings.marker_match_tolerance == 1e-3
    assert settings.models[Group.SE2].node_spacing == 2.0


# ----------------------------------------------------------------------------- candidate CSVs


@pytest.mark.parametrize(
    ('content', 'needle'),
    [
        (b'0,1,2\n0,3,\xff\n', 'c.csv:2: not UTF-8 text'),
        (b'0,1,' + b'9' * 200_000 + b'\n', 'c.csv:1: not CSV: field larger than field limit'),
        (
            b'id,x,y\n0,1,2\n0,1e300,2\n',
            "c.csv:3: candidate '0': coordinate 1e+300 exceeds max_coordinate",
        ),
        (b'0,1,2\n0,nan,2\n', "c.csv:2: candidate '0': not finite: ['nan', '2']"),
        (b'0,1,2\n0,x,2\n', "c.csv:2: candidate '0': not an ASCII decimal number: 'x'"),
    ],
    ids=['not-utf8', 'long-field', 'huge', 'nan', 'text'],
)
def test_candidate_csvs_are_refused_naming_the_line(
    tmp_path: Path, content: bytes, needle: str
) -> None:
    path = tmp_path / 'c.csv'
    path.write_bytes(content)
    with pytest.raises(ParseError) as caught:
        read_candidates(path)
    assert needle in str(caught.value)


# ----------------------------------------------------------------------------- arguments


@pytest.mark.parametrize(
    ('argv', 'needle'),
    [
        (['agreement', 'g', '--seed', '-1'], 'argument --seed: -1 is below 0'),
        (['agreement', 'g', '--candidates', '0'], 'argument --candidates: 0 is below 1'),
        (['agreement', 'g', '--batches', '-1'], 'argument --batches: -1 is below 1'),
        (['score', 'g', '--random', '3', '--seed', '-1'], 'argument --seed: -1 is below 0'),
        (['score', 'g', '--random', '0'], 'argument --random: 0 is below 1'),
        (['simulate', 'g', '--decisions', '1e9'], "argument --decisions: '1e9' is not an"),
        (['simulate', 'g', '--budget', 'nan'], "argument --budget: 'nan' is not a positive"),
        (['experiment', 'g', '--every', '0'], 'argument --every: 0 is below 1'),
        (['paper-table', '--every', 'garage=0'], 'argument --every: 0 is below 1'),
        (['replay', 'b', '--rate', '-1'], "argument --rate: '-1' is not a positive"),
        (['agreement', 'g', '--batches', '10000000'], 'argument --batches: 10000000 is above'),
    ],
)
def test_arguments_out_of_range_are_one_line_exit_2(
    capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count('\n') == 1, err


def test_argument_types() -> None:
    assert at_least(0)(' 7 ') == 7 and positive_float('1e-3') == 1e-3
    assert every_option('garage=10,MITb=2') == {'garage': 10, 'MITb': 2}
    for bad in ('\uff11', '+1', '1_0', ''):
        with pytest.raises(argparse.ArgumentTypeError):
            at_least(0)(bad)


def test_outputs_are_checked_before_the_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    graph = tmp_path / 'g.g2o'
    graph.write_text(two_vertices(EDGE))
    existing = tmp_path / 'file'
    existing.write_text('')
    assert main(['experiment', str(graph), '--plot', str(existing)]) == 2
    assert 'exists and is not a directory' in capsys.readouterr().err
    with pytest.raises(GraphOptError, match='cannot create'):
        output_directory(existing / 'sub', '--plot')


def test_no_nan_printed_for_a_single_vertex(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    graph = tmp_path / 'one.g2o'
    graph.write_text('VERTEX_SE2 0 0 0 0\n')
    assert main(['criteria', str(graph)]) == 0
    out = capsys.readouterr().out
    assert 'nan' not in out.lower() and ' - ' in out


@pytest.mark.parametrize('information', ['recorded', 'constant'])
def test_no_nan_printed_by_experiment_on_vertices_without_edges(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], information: str
) -> None:
    """Found by the command fuzzer: eq. 34's table printed nan for a graph with no edges. A
    graph in pieces is now refused in one line (its D, A and E are 0 on both sides)."""
    graph = tmp_path / 'two.g2o'
    graph.write_text('VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n')
    assert main(['experiment', str(graph), '--information', information]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and 'not connected' in err[0]
    out = captured.out.lower()
    assert 'nan' not in out and 'inf' not in out.replace('information', '')


def test_criteria_of_vertices_without_edges_are_zero(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    graph = tmp_path / 'v.g2o'
    graph.write_text(''.join(f'VERTEX_SE2 {i} {i} 0 0\n' for i in range(200)))
    assert main(['criteria', str(graph), '--json']) == 0
    assert '"E": 0.0' in capsys.readouterr().out


# ----------------------------------------------------------------------------- messages


def test_candidate_messages_beyond_the_bounds_are_over_limit() -> None:
    types = rosbags_output_types()
    limits = Limits(max_coordinate=1e7, max_path_length=2000.0)
    far = candidates_message(types, [np.array([[0.0, 0.0], [1e300, 0.0]])], [0])
    with pytest.raises(LimitError, match=r'markers\[0\]\.points\[1\]: coordinate'):
        candidates_from_markers(far, 'c', limits)
    long = candidates_message(types, [np.array([[0.0, 0.0], [1e4, 0.0]])], [0])
    with pytest.raises(LimitError, match='path length 10000 m exceeds 2000 m'):
        candidates_from_markers(long, 'c', limits)


def test_a_serialized_path_is_refused_from_its_header() -> None:
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    path_type, pose_type = (
        store.types['nav_msgs/msg/Path'],
        store.types['geometry_msgs/msg/PoseStamped'],
    )
    header = store.types['std_msgs/msg/Header']
    stamp = store.types['builtin_interfaces/msg/Time'](sec=1, nanosec=2)
    for frame in ('', 'm', 'map', 'odom_frame'):
        point, quaternion = (
            store.types['geometry_msgs/msg/Point'],
            store.types['geometry_msgs/msg/Quaternion'],
        )
        pose = store.types['geometry_msgs/msg/Pose'](
            position=point(x=1.0, y=2.0, z=0.0), orientation=quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        )
        poses = [pose_type(header=header(stamp=stamp, frame_id=frame), pose=pose)] * 7
        msg = path_type(header=header(stamp=stamp, frame_id=frame), poses=poses)
        data = bytes(store.serialize_cdr(msg, 'nav_msgs/msg/Path'))
        assert path_pose_count(data) == 7, frame
        with pytest.raises(LimitError, match='poses: 7 points exceed the limit of 5'):
            check_serialized(data, 't', 1 << 20, Limits(max_points_per_candidate=5), True)
        with pytest.raises(LimitError, match='serialized: .* bytes exceed max_message_bytes 64'):
            check_serialized(data, 't', 64, Limits(), True)
        check_serialized(data, 't', 1 << 20, Limits(max_points_per_candidate=7), True)
    with pytest.raises(MessageError, match='not a serialized nav_msgs/Path'):
        check_serialized(b'\x01\x02', 't', 1 << 20, Limits(), True)


def test_the_engine_refuses_serialized_messages_before_decoding() -> None:
    from graph_opt.ros.engine import InputKind, Status, UtilityEngine
    from graph_opt.ros.reliability import RejectReason
    from graph_opt.ros.settings import default_parameters, settings_from_parameters

    settings = settings_from_parameters({**default_parameters(), 'max_message_bytes': 2048})
    engine = UtilityEngine(settings, rosbags_output_types())
    decoded: list[bytes] = []

    def decode(data: bytes) -> object:
        decoded.append(data)
        raise ValueError('garbage')

    big = engine.accept_serialized(InputKind.CANDIDATE_MARKERS, 'c', bytes(4096), decode)
    assert big.status is Status.REJECTED and RejectReason.of(big.error) is RejectReason.OVER_LIMIT
    assert decoded == []  # refused from its size, never decoded
    bad = engine.accept_serialized(InputKind.CANDIDATE_MARKERS, 'c', b'\x00\x01\x00\x00', decode)
    assert bad.status is Status.REJECTED and 'serialized: does not decode: garbage' in str(
        bad.error
    )
