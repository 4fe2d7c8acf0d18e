"""The explore task: frontier-only candidates, full coverage, the authors' normalised D, and
the map error of a route from the GTSAM back end (small graphs, fast)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_simulation import model, two_laps

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.fim import Frame
from graph_opt.core.information.laplacian import edge_weights, weighted_laplacian
from graph_opt.core.loop.exploration import (
    ExplorationSimulation,
    ExploreUtility,
    explore,
    explore_utilities,
    normalised_d,
    run_exploration,
)
from graph_opt.core.loop.roadmap import Roadmap
from graph_opt.core.loop.strategies import DecisionScoring, Strategy
from graph_opt.core.scoring.candidate_geometry import expected_graph


def scoring() -> DecisionScoring:
    return DecisionScoring(model=model())


def test_candidates_lead_only_to_frontier_places() -> None:
    simulation = ExplorationSimulation(Roadmap.of(two_laps(spur=3)), leg_budget=3.0)
    for _ in range(6):
        candidates = simulation.candidates()
        assert candidates
        frontier = set(simulation.frontier_places())
        visited = set(simulation.visit_order)
        for candidate in candidates:
            assert candidate.places[0] == simulation.robot
            # Over visited places up to the frontier place, then only unvisited ones.
            cut = candidate.places.index(candidate.target)
            assert set(candidate.places[:cut]) <= visited
            assert candidate.target in frontier
            assert not set(candidate.places[cut:]) & visited
        simulation.drive(candidates[-1])


def test_frontier_limit_keeps_the_nearest_places() -> None:
    simulation = ExplorationSimulation(Roadmap.of(two_laps(spur=3)), leg_budget=2.0)
    simulation.drive(simulation.candidates()[0])
    every = ExplorationSimulation(Roadmap.of(two_laps(spur=3)), leg_budget=2.0, frontiers=0)
    every.drive(every.candidates()[0])
    all_targets = {c.target: c.target_distance for c in every.candidates()}
    limited = ExplorationSimulation(Roadmap.of(two_laps(spur=3)), leg_budget=2.0, frontiers=1)
    limited.drive(limited.candidates()[0])
    targets = {c.target for c in limited.candidates()}
    assert len(targets) == 1
    assert all_targets[targets.pop()] == min(all_targets.values())
    assert set(all_targets) == set(every.frontier_places())


@pytest.mark.parametrize('strategy', list(Strategy))
def test_every_strategy_explores_to_full_coverage(strategy: Strategy) -> None:
    world = two_laps(spur=3)
    run = run_exploration(Roadmap.of(world), strategy, scoring(), leg_budget=3.0)
    assert run.coverage == 1.0
    assert sorted(run.visit_order) == list(range(world.node_count))
    assert run.decisions == len(run.steps) - 1 > 1
    assert run.distance == pytest.approx(run.steps[-1][0])
    assert set(run.final) == {Criterion.ETILDE, Criterion.T, Criterion.D, Criterion.E}
    assert all(v > 0 for v in run.final.values())


def test_distance_budget_stops_deciding() -> None:
    world = two_laps()
    run = run_exploration(
        Roadmap.of(world), Strategy.NEAREST, scoring(), budget=4.0, leg_budget=2.0
    )
    assert run.coverage < 1.0
    assert run.distance >= 4.0
    # The last decision was made below the budget.
    assert run.steps[-2][0] < 4.0
    with pytest.raises(GraphError, match='distance budget must be positive'):
        run_exploration(Roadmap.of(world), Strategy.NEAREST, scoring(), budget=0.0)


def test_a_disconnected_world_ends_with_partial_coverage() -> None:
    poses = [[0, 0, 0], [1, 0, 0], [5, 5, 0], [6, 5, 0]]
    world = PoseGraph.from_arrays(
        Group.SE2, [0, 1, 2, 3], poses, [[0, 1], [2, 3]], [np.eye(3), np.eye(3)]
    )
    run = run_exploration(Roadmap.of(world), Strategy.RANDOM, scoring())
    assert run.coverage == 0.5 and run.decisions == 1


def test_normalised_d_is_the_authors_value_from_the_spanning_trees() -> None:
    world = two_laps()
    weights = edge_weights(world, Criterion.D, Frame.LOCAL)
    laplacian = weighted_laplacian(world.node_count, world.edges, weights).toarray()
    n = world.node_count
    sign, log_det = np.linalg.slogdet(laplacian[1:, 1:])
    assert sign > 0
    authors = n ** (1 / n) * math.exp(log_det / n)
    d_anchored = math.exp(log_det / (n - 1))
    assert normalised_d(d_anchored, n) == pytest.approx(authors, rel=1e-12)
    nonzero = np.linalg.eigvalsh(laplacian)[1:]
    d_nonzero = math.exp(np.mean(np.log(nonzero)))
    assert normalised_d(d_nonzero, n, Spectrum.NONZERO) == pytest.approx(authors, rel=1e-9)
    assert normalised_d(0.0, n) == 0.0
    with pytest.raises(GraphError, match='at least 2 vertices'):
        normalised_d(1.0, 1)


def test_normalised_d_utilities_match_a_rebuilt_reference() -> None:
    simulation = ExplorationSimulation(Roadmap.of(two_laps(spur=3)), leg_budget=3.0, frontiers=0)
    simulation.drive(simulation.candidates()[0])
    graph = simulation.graph()
    candidates = simulation.candidates()
    assert len(candidates) > 1
    values = explore_utilities(
        Strategy.LAPLACIAN, graph, candidates, scoring(), ExploreUtility.NORMALISED_D
    )
    for value, candidate in zip(values, candidates, strict=True):
        future = expected_graph(graph, candidate.points, model())
        w = edge_weights(future, Criterion.D, Frame.LOCAL)
        lap = weighted_laplacian(future.node_count, future.edges, w).toarray()
        n = future.node_count
        _, log_det = np.linalg.slogdet(lap[1:, 1:])
        assert value == pytest.approx(n ** (1 / n) * math.exp(log_det / n), rel=1e-8)


def test_explore_report_schema_and_map_error() -> None:
    world = two_laps(spur=3)
    report = explore(
        world, scoring=scoring(), leg_budget=3.0, noise_seeds=[4, 5], error_trace=True
    )
    out = report.as_json()
    assert set(out) == {'strategies', 'decision_agreement', 'seeds'}
    assert out['seeds'] == [4, 5]
    strategies = out['strategies']
    assert isinstance(strategies, dict)
    assert set(strategies) == {s.value for s in Strategy}
    for name, entry in strategies.items():
        assert set(entry) == {
            'coverage',
            'distance',
            'decisions',
            'final',
            'map_error',
            'seconds_deciding',
        }
        assert entry['coverage'] == 1.0
        error = entry['map_error']
        assert set(error) == {'ate_rmse', 'rpe_rmse'}
        for metric in error.values():
            assert set(metric) == {'mean', 'std'}
            assert metric['mean'] > 0 and metric['std'] >= 0
        run = report.runs[Strategy(name)]
        assert run.map_error is not None
        assert len(run.map_error.trace) == run.decisions
        assert run.map_error.trace[-1][0] == pytest.approx(run.distance)
    agreement = out['decision_agreement']
    assert isinstance(agreement, float) and 0 <= agreement <= 1
    assert (
        len(report.runs[Strategy.LAPLACIAN].agreement) == report.runs[Strategy.LAPLACIAN].decisions
    )


def test_map_error_falls_with_the_information() -> None:
    world = two_laps()
    run = run_exploration(Roadmap.of(world), Strategy.NEAREST, scoring())
    from graph_opt.core.loop.exploration import route_map_error

    loud = route_map_error(world, run, [0, 1, 2])
    quiet_world = PoseGraph.from_arrays(
        world.group, world.ids, world.poses, world.edges, world.information * 1e6
    )
    quiet = route_map_error(quiet_world, run, [0, 1, 2])
    # Noise of standard deviation 1000x smaller: the error scales with it.
    assert np.mean(quiet.ate) == pytest.approx(np.mean(loud.ate) * 1e-3, rel=0.2)
    assert np.mean(quiet.rpe) == pytest.approx(np.mean(loud.rpe) * 1e-3, rel=0.2)
    again = route_map_error(world, run, [0, 1, 2])
    assert again.ate == loud.ate and again.rpe == loud.rpe
