"""Closed-loop active SLAM on a recorded pose graph (``simulate --task revisit``): the runs.

:func:`run_strategy` drives one strategy (:mod:`graph_opt.core.loop.strategies`) on the roadmap
(:mod:`graph_opt.core.loop.roadmap`) from the first vertex, decision after decision;
:func:`simulate` runs it for each strategy from the same start and reports (a
:class:`SimulationReport`) the decisions, the distance driven, the final criteria of the built
graph's FIM and the time spent deciding. The exploration task is
:mod:`graph_opt.core.loop.exploration`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion
from graph_opt.core.criteria.analysis import fim_criteria
from graph_opt.core.graph.pose_graph import PoseGraph
from graph_opt.core.loop.roadmap import ActiveSlamSimulation, Candidate, Roadmap
from graph_opt.core.loop.strategies import (
    Decider,
    DecisionScoring,
    Strategy,
    decider_for,
    fim_utilities,
    is_best,
    timed_choice,
)


@dataclass
class StrategyRun:
    """One strategy's run.

    Attributes
    ----------
    strategy
        The :class:`Strategy`.
    decisions
        Decisions made.
    distance
        Distance driven [m].
    final
        All five criteria of the built graph's ``Y`` at the end.
    seconds_deciding
        Time spent scoring and choosing (not generating candidates, which every strategy
        shares).
    places_visited, edges_observed
        Size of the built graph at the end.
    route
        Places in the order driven, the start first.
    chosen
        Per decision, the chosen candidate.
    trace
        Per decision (and at the start), the distance so far and the criteria of ``Y``, when
        asked for (empty otherwise).
    agreement
        Per decision, whether the ``FIM`` strategy would have picked the same (for a
        ``LAPLACIAN`` run compared with it; empty otherwise).
    """

    strategy: Strategy
    decisions: int
    distance: float
    final: dict[Criterion, float]
    seconds_deciding: float
    places_visited: int
    edges_observed: int
    route: list[int]
    chosen: list[Candidate]
    trace: list[tuple[float, dict[Criterion, float]]] = field(default_factory=list)
    agreement: list[bool] = field(default_factory=list)

    def as_json(self) -> dict[str, object]:
        """``{"decisions", "distance", "final", "seconds_deciding", "places_visited",
        "edges_observed"}``."""
        return {
            'decisions': self.decisions,
            'distance': self.distance,
            'final': {c.value: v for c, v in self.final.items()},
            'seconds_deciding': self.seconds_deciding,
            'places_visited': self.places_visited,
            'edges_observed': self.edges_observed,
        }


def _all_criteria(graph: PoseGraph, scoring: DecisionScoring) -> dict[Criterion, float]:
    if graph.node_count <= 1:
        return {c: math.nan for c in ALL_CRITERIA}
    return fim_criteria(graph, scoring.frame, scoring.spectrum)


def run_strategy(
    roadmap: Roadmap,
    strategy: Strategy,
    scoring: DecisionScoring,
    decisions: int,
    seed: int = 0,
    budget: float | None = None,
    revisits: int = 4,
    compare_with_fim: bool = False,
    trace: bool = False,
    decider: Decider | None = None,
) -> StrategyRun:
    """Run one strategy for up to ``decisions`` decisions (fewer if every place is visited).

    Parameters
    ----------
    roadmap
        The world.
    strategy
        The :class:`Strategy`.
    scoring
        The node's scoring settings (for ``LAPLACIAN`` and ``FIM``, and the revisit age).
    decisions
        Most decisions made.
    seed
        Seed of ``RANDOM``.
    budget, revisits
        As for :class:`ActiveSlamSimulation`.
    compare_with_fim
        Also find, at every state, the candidate ``FIM`` would pick (untimed), filling
        :attr:`StrategyRun.agreement`.
    trace
        Record the criteria of ``Y`` after every decision (for plots; costs a full
        evaluation per decision).
    decider
        Chooses instead of ``strategy``'s own :func:`decider_for` (``strategy`` then only
        labels the run), e.g. one that sends the candidates to a live server.

    Raises
    ------
    GraphError
        A negative number of decisions, a decider's index out of range, or as
        :class:`ActiveSlamSimulation`.
    """
    if decisions < 0:
        raise GraphError(f'decisions must be >= 0, not {decisions}')
    simulation = ActiveSlamSimulation(
        roadmap, budget, revisits, scoring.model.loop_closure_min_id_gap
    )
    chooser = decider if decider is not None else decider_for(strategy, scoring, seed)
    seconds = 0.0
    chosen: list[Candidate] = []
    agreement: list[bool] = []
    states: list[tuple[float, dict[Criterion, float]]] = []
    if trace:
        states.append((0.0, _all_criteria(simulation.graph(), scoring)))
    for _ in range(decisions):
        candidates = simulation.candidates()
        if not candidates:
            break
        graph = simulation.graph()
        choice, spent = timed_choice(chooser, graph, candidates)
        seconds += spent
        if compare_with_fim:
            agreement.append(is_best(fim_utilities(graph, candidates, scoring), choice))
        chosen.append(candidates[choice])
        simulation.drive(candidates[choice])
        if trace:
            states.append((simulation.distance, _all_criteria(simulation.graph(), scoring)))
    built = simulation.graph()
    return StrategyRun(
        strategy=strategy,
        decisions=len(chosen),
        distance=simulation.distance,
        final=_all_criteria(built, scoring),
        seconds_deciding=seconds,
        places_visited=built.node_count,
        edges_observed=built.edge_count,
        route=list(simulation.route),
        chosen=chosen,
        trace=states,
        agreement=agreement,
    )


@dataclass
class SimulationReport:
    """Every strategy's run, and how often ``LAPLACIAN`` picked what ``FIM`` would have."""

    runs: dict[Strategy, StrategyRun]
    decision_agreement: float | None

    def as_json(self) -> dict[str, object]:
        """``{"strategies": {name: {...}}, "decision_agreement": fraction or null}``."""
        return {
            'strategies': {s.value: run.as_json() for s, run in self.runs.items()},
            'decision_agreement': self.decision_agreement,
        }


def simulate(
    graph: PoseGraph,
    strategies: Sequence[Strategy] = tuple(Strategy),
    scoring: DecisionScoring | None = None,
    decisions: int = 30,
    seed: int = 0,
    budget: float | None = None,
    revisits: int = 4,
    trace: bool = False,
) -> SimulationReport:
    """Run each strategy from the dataset's first vertex and compare.

    Parameters
    ----------
    graph
        The dataset, with poses (the world, see :class:`Roadmap`).
    strategies
        Strategies run, each from the same start.
    scoring
        The node's scoring settings; default :class:`DecisionScoring` ``()``.
    decisions, seed, budget, revisits, trace
        As for :func:`run_strategy`.

    Returns
    -------
    SimulationReport
        ``decision_agreement`` is measured along the ``LAPLACIAN`` run: the fraction of its
        decisions at which its pick is also a best candidate for ``Y`` (ties within
        :data:`DECISION_TIE` count), ``None`` when ``LAPLACIAN`` is not run or made no
        decision.

    Raises
    ------
    GraphError
        As :class:`Roadmap` and :func:`run_strategy`.
    """
    chosen_scoring = scoring if scoring is not None else DecisionScoring()
    if chosen_scoring.model.group is not graph.group:
        raise GraphError(
            f'the model is for {chosen_scoring.model.group.value} and the graph is '
            f'{graph.group.value}'
        )
    roadmap = Roadmap.of(graph)
    runs: dict[Strategy, StrategyRun] = {}
    for strategy in dict.fromkeys(strategies):
        runs[strategy] = run_strategy(
            roadmap,
            strategy,
            chosen_scoring,
            decisions,
            seed,
            budget,
            revisits,
            compare_with_fim=strategy is Strategy.LAPLACIAN,
            trace=trace,
        )
    laplacian = runs.get(Strategy.LAPLACIAN)
    agreement = (
        float(np.mean(laplacian.agreement))
        if laplacian is not None and laplacian.agreement
        else None
    )
    return SimulationReport(runs, agreement)
