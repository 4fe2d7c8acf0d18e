"""The closed-loop simulation: roadmap, candidates, what driving measures, the strategies."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion
from graph_opt.core.criteria.analysis import fim_criteria
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.loop.roadmap import ActiveSlamSimulation, Candidate, CandidateKind, Roadmap
from graph_opt.core.loop.simulation import run_strategy, simulate
from graph_opt.core.loop.strategies import (
    DecisionScoring,
    Strategy,
    decider_for,
    fim_utilities,
    laplacian_utilities,
)
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel
from graph_opt.core.scoring.candidates import Utility, score_candidates

SIDE = 4
LAP = 4 * SIDE


def square_lap(offset: float) -> list[list[float]]:
    """Poses every metre around a ``SIDE`` m square, counter-clockwise from the origin."""
    poses = []
    for side, (dx, dy) in enumerate([(1, 0), (0, 1), (-1, 0), (0, -1)]):
        corner = [[0, 0], [SIDE, 0], [SIDE, SIDE], [0, SIDE]][side]
        for step in range(SIDE):
            poses.append(
                [corner[0] + dx * step + offset, corner[1] + dy * step, np.arctan2(dy, dx)]
            )
    return poses


def two_laps(information: np.ndarray | None = None, spur: int = 0) -> PoseGraph:
    """Two laps of a square corridor (ids 0..31), odometry between consecutive ids, a loop
    closure between each place of the second lap and the same place of the first, and
    optionally a spur of ``spur`` places off the first corner, recorded last."""
    rng = np.random.default_rng(3)
    poses = square_lap(0.0) + square_lap(0.1)
    edges = [(i, i + 1) for i in range(2 * LAP - 1)]
    edges += [(i, i + LAP) for i in range(LAP)]
    for k in range(spur):
        poses.append([1.0, -1.0 - k, -np.pi / 2])
        edges.append((1 if k == 0 else len(poses) - 2, len(poses) - 1))
    infos = []
    for _ in edges:
        if information is not None:
            infos.append(information)
        else:
            a = rng.normal(size=(3, 3))
            infos.append(a @ a.T + np.diag([5.0, 5.0, 50.0]))
    return PoseGraph.from_arrays(Group.SE2, np.arange(len(poses)), poses, edges, infos)


def model(information: np.ndarray | None = None) -> ExpectedGraphModel:
    info = np.diag([10.0, 10.0, 100.0]) if information is None else information
    return ExpectedGraphModel(
        node_spacing=1.0,
        odometry_information=info,
        loop_closure_radius=0.5,
        loop_closure_min_id_gap=4,
        loop_closure_information=info,
    )


def test_roadmap_roads_and_kinds() -> None:
    roadmap = Roadmap.of(two_laps())
    assert roadmap.place_count == 2 * LAP
    assert int(roadmap.odometry.sum()) == 2 * LAP - 1
    assert int((~roadmap.odometry).sum()) == LAP
    closures = roadmap.road_length[~roadmap.odometry]
    np.testing.assert_allclose(closures, 0.1)
    assert roadmap.median_odometry_length() == pytest.approx(1.0)


def test_roadmap_needs_poses_and_two_places() -> None:
    lone = PoseGraph.from_arrays(
        Group.SE2, [0], [[0, 0, 0]], np.zeros((0, 2)), np.zeros((0, 3, 3))
    )
    with pytest.raises(GraphError, match='at least 2 vertices'):
        Roadmap.of(lone)


def test_first_candidate_follows_the_corridor_within_the_budget() -> None:
    simulation = ActiveSlamSimulation(Roadmap.of(two_laps()), budget=5.0)
    assert simulation.graph().node_count == 1
    only, *across = simulation.candidates()
    assert only.kind is CandidateKind.EXPLORATION
    # The loop closure 0-16 is a road too: across it, the second lap both ways.
    assert {c.places[:2] for c in across} == {(0, 16)}
    assert {c.places[2] for c in across} == {15, 17}
    assert only.places == (0, 1, 2, 3, 4, 5)
    assert only.length == pytest.approx(5.0)
    assert only.points.shape == (6, 2)
    np.testing.assert_array_equal(only.points[0], [0.0, 0.0])


def test_driving_measures_roads_and_loop_closures_and_numbers_places_in_visit_order() -> None:
    world = two_laps()
    simulation = ActiveSlamSimulation(Roadmap.of(world), budget=100.0, revisit_min_age=4)
    exploration = [c for c in simulation.candidates() if c.kind is CandidateKind.EXPLORATION]
    simulation.drive(exploration[0])
    built = simulation.graph()
    visited = simulation.visit_order
    assert visited == list(exploration[0].places)
    np.testing.assert_array_equal(built.ids, np.arange(len(visited)))
    assert built.poses is not None and world.poses is not None
    np.testing.assert_array_equal(built.poses, world.poses[np.array(visited)])
    # Every odometry road driven, and a loop closure for each place of the second lap reached.
    second_lap = [p for p in visited if p >= LAP]
    assert built.edge_count == len(visited) - 1 + len(second_lap)
    assert simulation.distance == pytest.approx(exploration[0].length)
    assert simulation.robot == visited[-1]


def test_a_road_driven_twice_counts_twice() -> None:
    world = two_laps()
    simulation = ActiveSlamSimulation(Roadmap.of(world), budget=3.0, revisit_min_age=1)
    out = simulation.candidates()[0]
    assert out.places == (0, 1, 2, 3)
    simulation.drive(out)
    back = next(
        c for c in simulation.candidates() if c.kind is CandidateKind.REVISIT and c.target == 0
    )
    assert back.places == (3, 2, 1, 0)
    simulation.drive(back)
    built = simulation.graph()
    assert built.edge_count == 3
    np.testing.assert_allclose(built.information, 2.0 * world.information[:3])
    assert simulation.distance == pytest.approx(6.0)


def test_revisits_go_to_old_places_within_the_budget() -> None:
    simulation = ActiveSlamSimulation(
        Roadmap.of(two_laps()), budget=6.0, revisits=3, revisit_min_age=4
    )
    simulation.drive(simulation.candidates()[0])
    revisits = [c for c in simulation.candidates() if c.kind is CandidateKind.REVISIT]
    assert 1 <= len(revisits) <= 3
    latest = simulation.visited_count - 1
    for candidate in revisits:
        assert candidate.places[0] == simulation.robot
        assert simulation.visit_index[candidate.target] <= latest - 4
        assert candidate.length <= 6.0 + 1e-12


def test_a_candidate_must_start_at_the_robot() -> None:
    simulation = ActiveSlamSimulation(Roadmap.of(two_laps()), budget=3.0)
    first = simulation.candidates()[0]
    simulation.drive(first)
    with pytest.raises(GraphError, match='must start at the robot'):
        simulation.drive(first)


def test_exploring_everything_rebuilds_the_dataset_places_and_stops() -> None:
    world = two_laps(spur=3)
    scoring = DecisionScoring(model=model())
    run = run_strategy(Roadmap.of(world), Strategy.NEAREST, scoring, decisions=200, budget=4.0)
    assert run.places_visited == world.node_count
    assert run.decisions < 200
    assert sorted(set(run.route)) == list(range(world.node_count))
    assert all(v > 0 for v in run.final.values())
    assert set(run.final) == set(ALL_CRITERIA)


def test_laplacian_scores_as_the_node_and_t_of_y_equals_t_of_l() -> None:
    world = two_laps()
    simulation = ActiveSlamSimulation(Roadmap.of(world), budget=6.0, revisit_min_age=4)
    for _ in range(3):
        simulation.drive(simulation.candidates()[0])
    graph, candidates = simulation.graph(), simulation.candidates()
    assert len(candidates) >= 2
    scoring = DecisionScoring(criteria=(Criterion.T, Criterion.D), model=model())
    node = score_candidates(
        graph, [c.points for c in candidates], scoring.criteria, Utility.GAIN, scoring.model
    )
    lap = laplacian_utilities(graph, candidates, scoring)
    np.testing.assert_array_equal(lap, node)
    fim = fim_utilities(graph, candidates, scoring)
    # T of L_gamma is T of Y exactly (trace), so the T columns agree.
    np.testing.assert_allclose(fim[:, 0], lap[:, 0], rtol=1e-9)
    current = fim_criteria(graph, which=[Criterion.D])[Criterion.D]
    assert fim.shape == (len(candidates), 2) and np.isfinite(current)


def test_under_constant_information_laplacian_always_picks_what_fim_picks() -> None:
    # Every edge, recorded and expected, has one FIM: Y = L (x) Phi (paper eq. 34).
    phi = np.array([[11.11, -3.0, 0.0], [-3.0, 6.25, 0.0], [0.0, 0.0, 250.0]])
    report = simulate(
        two_laps(phi, spur=4),
        [Strategy.LAPLACIAN],
        DecisionScoring(model=model(phi)),
        decisions=8,
        budget=5.0,
    )
    run = report.runs[Strategy.LAPLACIAN]
    assert run.decisions == len(run.agreement) > 0
    assert report.decision_agreement == 1.0


def test_runs_are_deterministic_for_a_seed_and_json_has_the_contract() -> None:
    world = two_laps(spur=3)
    scoring = DecisionScoring(model=model())
    first = simulate(world, scoring=scoring, decisions=6, seed=5, budget=4.0)
    again = simulate(world, scoring=scoring, decisions=6, seed=5, budget=4.0)
    for strategy in Strategy:
        a, b = first.runs[strategy], again.runs[strategy]
        assert a.route == b.route and a.distance == b.distance and a.final == b.final
    payload = first.as_json()
    assert set(payload) == {'strategies', 'decision_agreement'}
    strategies = payload['strategies']
    assert isinstance(strategies, dict) and set(strategies) == {s.value for s in Strategy}
    for entry in strategies.values():
        assert {'decisions', 'distance', 'final', 'seconds_deciding'} <= set(entry)
        assert set(entry['final']) == {c.value for c in ALL_CRITERIA}
    agreement = payload['decision_agreement']
    assert isinstance(agreement, float) and 0.0 <= agreement <= 1.0


def test_the_random_strategy_draws_from_its_seed() -> None:
    simulation = ActiveSlamSimulation(Roadmap.of(two_laps(spur=3)), budget=4.0, revisit_min_age=2)
    for _ in range(3):
        simulation.drive(simulation.candidates()[0])
    graph, candidates = simulation.graph(), simulation.candidates()
    scoring = DecisionScoring(model=model())
    picks = [decider_for(Strategy.RANDOM, scoring, 11).choose(graph, candidates) for _ in '12']
    expected = int(np.random.default_rng(11).integers(len(candidates)))
    assert picks == [expected, expected]


def test_the_trace_starts_at_zero_distance_and_follows_each_decision() -> None:
    run = run_strategy(
        Roadmap.of(two_laps()),
        Strategy.NEAREST,
        DecisionScoring(model=model()),
        decisions=3,
        budget=4.0,
        trace=True,
    )
    distances = [d for d, _ in run.trace]
    assert distances[0] == 0.0 and len(distances) == run.decisions + 1
    assert distances == sorted(distances) and distances[-1] == pytest.approx(run.distance)
    assert run.trace[-1][1] == run.final


class LastCandidate:
    """A decider from outside the core, as a planner over DDS would be."""

    def __init__(self) -> None:
        self.seen: list[int] = []

    def choose(self, graph: PoseGraph, candidates: Sequence[Candidate]) -> int:
        self.seen.append(graph.node_count)
        return len(candidates) - 1


def test_an_outside_decider_drives_the_same_loop() -> None:
    roadmap, scoring = Roadmap.of(two_laps(spur=3)), DecisionScoring(model=model())
    outside = LastCandidate()
    run = run_strategy(roadmap, Strategy.LAPLACIAN, scoring, 4, budget=4.0, decider=outside)
    simulation = ActiveSlamSimulation(roadmap, 4.0, revisit_min_age=4)
    for count in outside.seen:
        assert simulation.graph().node_count == count
        simulation.drive(simulation.candidates()[-1])
    assert run.route == simulation.route and run.decisions == len(outside.seen) == 4


class OutOfRange:
    def choose(self, graph: PoseGraph, candidates: Sequence[Candidate]) -> int:
        return len(candidates)


def test_bad_arguments_are_graph_errors() -> None:
    roadmap = Roadmap.of(two_laps())
    with pytest.raises(GraphError, match='budget'):
        ActiveSlamSimulation(roadmap, budget=0.0)
    with pytest.raises(GraphError, match='decisions'):
        run_strategy(roadmap, Strategy.NEAREST, DecisionScoring(), decisions=-1)
    with pytest.raises(GraphError, match='chose candidate'):
        run_strategy(roadmap, Strategy.NEAREST, DecisionScoring(), 1, decider=OutOfRange())
    se3 = ExpectedGraphModel(odometry_information=np.eye(6), loop_closure_information=np.eye(6))
    with pytest.raises(GraphError, match='model is for SE3'):
        simulate(two_laps(), scoring=DecisionScoring(model=se3))
