"""The exploration task: drive to frontiers until the whole world is mapped, the authors' way.

In the :mod:`graph_opt.core.loop.simulation` world (a dataset's pose graph as a roadmap), the
``explore`` task offers, at every decision, only paths to frontier places, as ExplORB-SLAM's
decision maker (Placed et al.) only scores paths to the frontiers its detector reports: a
*frontier place* is an unvisited place next to the visited set. So every decision maps new
places, and a strategy only chooses *which* frontier. The run ends when every place is visited
(coverage 1) or when the distance driven reaches a budget.

The utilities are the node's (:class:`~graph_opt.core.scoring.candidates.CandidateScorer`, the
``utility_server`` settings) or the authors' normalised D (:class:`ExploreUtility`). With
``noise`` seeds, every run's measurements are drawn and optimised by GTSAM
(:func:`graph_opt.core.loop.backend.measured_graph_error`) to give the map error of the route.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.graph.pose_graph import FloatArray, PoseGraph
from graph_opt.core.loop.map_error import MapError
from graph_opt.core.loop.roadmap import ActiveSlamSimulation, Candidate, CandidateKind, Roadmap
from graph_opt.core.loop.strategies import (
    Decider,
    DecisionScoring,
    Strategy,
    _RandomDecider,
    fim_utilities,
    is_best,
    laplacian_utilities,
    timed_choice,
)
from graph_opt.core.scoring.candidate_geometry import candidate_extension
from graph_opt.core.scoring.candidates import Utility

#: Criteria of the final built graph reported by default: A is left out, as on a fully mapped
#: INTEL its certified value takes minutes (refined solves of every column).
FINAL_CRITERIA: tuple[Criterion, ...] = (Criterion.ETILDE, Criterion.T, Criterion.D, Criterion.E)

#: Frontier places offered per decision by default (nearest first), as a frontier detector's
#: filtered handful.
DEFAULT_FRONTIERS = 8


class Task(enum.Enum):
    """What the simulated robot is asked to do.

    ``EXPLORE`` (the default of ``simulate``): only paths to frontier places, until every place
    is visited or the distance budget is driven (this module). ``REVISIT``: a fixed number of
    decisions among frontier paths and revisits of old places
    (:func:`graph_opt.core.loop.simulation.simulate`).
    """

    EXPLORE = 'explore'
    REVISIT = 'revisit'


class ExploreUtility(enum.Enum):
    """How the ``FIM`` and ``LAPLACIAN`` strategies rank frontier paths.

    ``NODE``: the node's utility of its first criterion (:class:`DecisionScoring`'s
    ``utility``, default the D gain). ``NORMALISED_D``: the authors' normalised D of the
    expected graph (:func:`normalised_d`).
    """

    NODE = 'node'
    NORMALISED_D = 'normalised_d'


def normalised_d(d_value: float, vertices: int, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
    """The authors' normalised D, ``n^(1/n) exp(log det L_r / n)``, from graph_opt's D.

    Parameters
    ----------
    d_value
        graph_opt's D-opt (Kiefer mean, ``p = 0``) of a graph of ``vertices`` vertices, of its
        anchored ``L_r`` (``n - 1`` eigenvalues) or its non-zero Laplacian spectrum.
    vertices
        ``n``, at least 2.
    spectrum
        Which eigenvalues ``d_value`` averages.

    Notes
    -----
    ExplORB-SLAM ranks a frontier by ``n^(1/n) exp(log det L_r / n)`` of its expected graph.
    By the matrix-tree theorem ``det L_r = t(G)``, the weighted number of spanning trees (paper
    eq. 14-15), and ``n det L_r = prod_{i>=2} mu_i``, the product of ``L``'s non-zero
    eigenvalues; so the authors' value is ``(n t(G))^(1/n) = (prod_{i>=2} mu_i)^(1/n)``: the
    geometric mean of the non-zero eigenvalues, but over ``n`` rather than their number
    ``n - 1``. In graph_opt's terms, with ``D_r = det(L_r)^(1/(n-1))`` (the default anchored
    D) it is ``n^(1/n) D_r^((n-1)/n)``, and with the non-zero spectrum's
    ``D_nz = (prod mu_i)^(1/(n-1))`` it is ``D_nz^((n-1)/n)``. For an FIM the same map is
    applied to ``D(Y_r)`` (``log det(Y_r) / l = (n-1) log D(Y_r)``). A graph with
    ``D = 0`` (disconnected) gives 0 (anchored: ``n^(1/n) * 0``).

    Examples
    --------
    Two vertices joined by an edge of weight 4: ``L_r = [4]``, the authors' value is
    ``2^(1/2) 4^(1/2)``:

    >>> round(normalised_d(4.0, 2), 12) == round(math.sqrt(8.0), 12)
    True
    """
    if vertices < 2:
        raise GraphError(f'the normalised D needs at least 2 vertices, got {vertices}')
    if not d_value > 0.0:
        return 0.0
    exponent = (vertices - 1) * math.log(d_value)
    if spectrum is Spectrum.ANCHORED:
        exponent += math.log(vertices)
    return math.exp(exponent / vertices)


class ExplorationSimulation(ActiveSlamSimulation):
    """The robot in the roadmap world, offered only paths to frontier places.

    Parameters
    ----------
    roadmap
        The world.
    leg_budget
        Most length of the part of a candidate beyond its frontier place's visited neighbour
        [m] (default 20 median odometry roads): the leg into the unvisited places.
    frontiers
        Frontier places offered per decision, nearest first (0 for all).

    Notes
    -----
    A candidate is the shortest path over visited roads to a visited neighbour of a frontier
    place, the road to it, then on along the recorded odometry chain while places are
    unvisited and ``leg_budget`` lasts (both ways from a loop-closure road), as
    :meth:`ActiveSlamSimulation.candidates` builds its exploration candidates; but every
    frontier place is reachable whatever its distance, there are no revisits, and each
    frontier place is reached through its nearest visited neighbour. No candidate is offered
    once every place is visited, or when no unvisited place touches the visited set (a
    disconnected world).

    Examples
    --------
    A corridor of four places, 1 m apart: one decision to map it all.

    >>> from graph_opt.core.graph.pose_graph import Group
    >>> g = PoseGraph.from_arrays(Group.SE2, [0, 1, 2, 3], [[i, 0, 0] for i in range(4)],
    ...                           [[0, 1], [1, 2], [2, 3]], [np.eye(3)] * 3)
    >>> simulation = ExplorationSimulation(Roadmap.of(g))
    >>> [c.places for c in simulation.candidates()]
    [(0, 1, 2, 3)]
    """

    def __init__(
        self, roadmap: Roadmap, leg_budget: float | None = None, frontiers: int = DEFAULT_FRONTIERS
    ) -> None:
        if frontiers < 0:
            raise GraphError(f'frontiers must be >= 0, not {frontiers}')
        super().__init__(roadmap, leg_budget, revisits=0)
        self.frontiers = frontiers

    def frontier_places(self) -> list[int]:
        """The unvisited places next to a visited place, in index order."""
        ends = self.roadmap.graph.edges
        seen = self.visit_index[ends] >= 0
        touching = np.concatenate(
            [ends[seen[:, 0] & ~seen[:, 1], 1], ends[~seen[:, 0] & seen[:, 1], 0]]
        )
        return sorted(set(touching.tolist()))

    def candidates(self) -> list[Candidate]:
        """The paths to the nearest :attr:`frontiers` frontier places (see the class Notes).

        Ordered by the distance to the frontier place, then by place, then as the legs are
        generated; paths of zero length are left out unless no other path exists.
        """
        if self._candidates is not None:
            return self._candidates
        if self.finished:
            self._candidates = []
            return self._candidates
        distance, predecessor = self._distances()
        roadmap = self.roadmap
        best: dict[tuple[int, ...], tuple[float, int, list[int]]] = {}
        for place in self.visit_order:
            if not np.isfinite(distance[place]):
                continue
            for leg in self._exploration_legs(place, 0.0):
                road = self._road_between(place, leg[0])
                reach = float(distance[place] + roadmap.road_length[road])
                key = tuple(leg)
                if key not in best or reach < best[key][0]:
                    best[key] = (reach, place, leg)
        by_place: dict[int, float] = {}
        for reach, _, leg in best.values():
            by_place[leg[0]] = min(reach, by_place.get(leg[0], math.inf))
        order = sorted(by_place, key=lambda p: (by_place[p], p))
        chosen = set(order[: self.frontiers] if self.frontiers else order)
        entries = sorted(
            (
                (by_place[leg[0]], leg[0], reach, index, place, leg)
                for index, (reach, place, leg) in enumerate(best.values())
                if leg[0] in chosen
            ),
            key=lambda e: e[:4],
        )
        out: list[Candidate] = []
        for _, target, reach, _, place, leg in entries:
            candidate = self._candidate(
                CandidateKind.EXPLORATION,
                self._route_to(place, predecessor) + leg,
                target,
                reach,
            )
            out.append(candidate)
        positive = [c for c in out if c.length > 0.0]
        self._candidates = positive or out
        return self._candidates


def explore_utilities(
    strategy: Strategy,
    graph: PoseGraph,
    candidates: Sequence[Candidate],
    scoring: DecisionScoring,
    utility: ExploreUtility,
) -> FloatArray:
    """``(c,)`` utilities of ``FIM`` (exact ``Y``) or ``LAPLACIAN`` (``L_gamma``, the node's
    :class:`~graph_opt.core.scoring.candidates.CandidateScorer`) for the frontier paths.

    ``NODE``: column 0 of :func:`~graph_opt.core.loop.strategies.laplacian_utilities` /
    :func:`~graph_opt.core.loop.strategies.fim_utilities` (the node's first criterion and utility).
    ``NORMALISED_D``: :func:`normalised_d` of the expected graph's absolute D.

    Raises
    ------
    GraphError
        A strategy other than ``FIM`` and ``LAPLACIAN``.
    """
    if strategy not in (Strategy.FIM, Strategy.LAPLACIAN):
        raise GraphError(f'{strategy.value} has no utilities')
    score = laplacian_utilities if strategy is Strategy.LAPLACIAN else fim_utilities
    if utility is ExploreUtility.NODE:
        return np.asarray(score(graph, candidates, scoring)[:, 0], dtype=np.float64)
    absolute = DecisionScoring(
        criteria=(Criterion.D,),
        utility=Utility.ABSOLUTE,
        model=scoring.model,
        frame=scoring.frame,
        spectrum=scoring.spectrum,
    )
    values = score(graph, candidates, absolute)[:, 0]
    sizes = [
        graph.node_count + candidate_extension(graph, c.points, scoring.model).ids.size
        for c in candidates
    ]
    return np.array(
        [normalised_d(float(v), n, scoring.spectrum) for v, n in zip(values, sizes, strict=True)]
    )


def _pick(values: FloatArray) -> int:
    """The first best finite value (``best_candidate``'s rule on one column)."""
    finite = np.where(np.isfinite(values), values, -np.inf)
    return int(np.argmax(finite))


class _UtilityDecider:
    def __init__(self, strategy: Strategy, scoring: DecisionScoring, utility: ExploreUtility):
        self.strategy, self.scoring, self.utility = strategy, scoring, utility

    def choose(self, graph: PoseGraph, candidates: Sequence[Candidate]) -> int:
        if len(candidates) == 1:
            return 0
        return _pick(
            explore_utilities(self.strategy, graph, candidates, self.scoring, self.utility)
        )


class _NearestFrontier:
    def choose(self, graph: PoseGraph, candidates: Sequence[Candidate]) -> int:
        return min(range(len(candidates)), key=lambda i: (candidates[i].target_distance, i))


def explore_decider(
    strategy: Strategy, scoring: DecisionScoring, utility: ExploreUtility, seed: int = 0
) -> Decider:
    """The :class:`~graph_opt.core.loop.strategies.Decider` of ``strategy`` in the explore task.

    ``FIM`` and ``LAPLACIAN`` take the first best of :func:`explore_utilities` (a single
    candidate is taken unscored, as ExplORB-SLAM does); ``NEAREST`` the nearest frontier
    place (then the first); ``RANDOM`` a draw of ``numpy.random.default_rng(seed)``.
    """
    if strategy in (Strategy.FIM, Strategy.LAPLACIAN):
        return _UtilityDecider(strategy, scoring, utility)
    if strategy is Strategy.NEAREST:
        return _NearestFrontier()
    return _RandomDecider(seed)


@dataclass
class ExplorationRun:
    """One strategy's exploration.

    Attributes
    ----------
    strategy
        The :class:`~graph_opt.core.loop.strategies.Strategy`.
    decisions, distance, coverage
        Decisions made, distance driven [m], fraction of places visited.
    final
        Criteria of the built graph's ``Y`` at the end (:data:`FINAL_CRITERIA` by default).
    seconds_deciding
        Time spent scoring and choosing.
    route
        Places in the order driven.
    visit_order
        Places in the order of their first visit (the built graph's vertex ids).
    measured
        The dataset's edge of every measurement, in the order made.
    steps
        ``(distance, measurements made)`` at the start and after every decision.
    agreement
        Per decision of a ``LAPLACIAN`` run, whether ``FIM`` would have picked the same.
    map_error
        With noise seeds, the :class:`MapError`.
    """

    strategy: Strategy
    decisions: int
    distance: float
    coverage: float
    final: dict[Criterion, float]
    seconds_deciding: float
    route: list[int]
    visit_order: list[int]
    measured: list[int]
    steps: list[tuple[float, int]]
    agreement: list[bool] = field(default_factory=list)
    map_error: MapError | None = None

    @property
    def places_visited(self) -> int:
        """Number of places visited."""
        return len(self.visit_order)

    def as_json(self) -> dict[str, object]:
        """``{"coverage", "distance", "decisions", "final", "map_error", "seconds_deciding"}``."""
        return {
            'coverage': self.coverage,
            'distance': self.distance,
            'decisions': self.decisions,
            'final': {c.value: v for c, v in self.final.items()},
            'map_error': None if self.map_error is None else self.map_error.as_json(),
            'seconds_deciding': self.seconds_deciding,
        }


def run_exploration(
    roadmap: Roadmap,
    strategy: Strategy,
    scoring: DecisionScoring,
    utility: ExploreUtility = ExploreUtility.NODE,
    budget: float | None = None,
    leg_budget: float | None = None,
    frontiers: int = DEFAULT_FRONTIERS,
    seed: int = 0,
    compare_with_fim: bool = False,
    decider: Decider | None = None,
    final_criteria: Sequence[Criterion] = FINAL_CRITERIA,
) -> ExplorationRun:
    """Explore until every place is visited or ``budget`` metres are driven.

    Parameters
    ----------
    roadmap
        The world.
    strategy
        The strategy (labels the run when ``decider`` is given).
    scoring, utility
        The node's settings and how ``FIM`` / ``LAPLACIAN`` rank (:class:`ExploreUtility`).
    budget
        Distance after which no new decision is made [m] (the last path may end beyond it);
        ``None`` for none.
    leg_budget, frontiers
        As :class:`ExplorationSimulation`.
    seed
        Seed of ``RANDOM``.
    compare_with_fim
        Also find, untimed, whether ``FIM`` would pick the same at every state.
    decider
        Chooses instead of :func:`explore_decider`.
    final_criteria
        Criteria of the built graph's ``Y`` reported at the end.

    Raises
    ------
    GraphError
        A non-positive budget, a decider's index out of range, or as
        :class:`ExplorationSimulation`.
    """
    if budget is not None and not (math.isfinite(budget) and budget > 0.0):
        raise GraphError(f'the distance budget must be positive, not {budget}')
    simulation = ExplorationSimulation(roadmap, leg_budget, frontiers)
    chooser = decider if decider is not None else explore_decider(strategy, scoring, utility, seed)
    seconds = 0.0
    decisions = 0
    agreement: list[bool] = []
    steps = [(0.0, 0)]
    while budget is None or simulation.distance < budget:
        candidates = simulation.candidates()
        if not candidates:
            break
        graph = simulation.graph()
        choice, spent = timed_choice(chooser, graph, candidates)
        seconds += spent
        if compare_with_fim:
            if len(candidates) == 1:
                agreement.append(True)
            else:
                values = explore_utilities(Strategy.FIM, graph, candidates, scoring, utility)
                agreement.append(is_best(values[:, None], choice))
        simulation.drive(candidates[choice])
        decisions += 1
        steps.append((simulation.distance, len(simulation.measurement_log)))
    built = simulation.graph()
    which = tuple(dict.fromkeys(final_criteria))
    final = (
        {c: math.nan for c in which}
        if built.node_count <= 1
        else _final_criteria(built, scoring, which)
    )
    return ExplorationRun(
        strategy=strategy,
        decisions=decisions,
        distance=simulation.distance,
        coverage=simulation.visited_count / roadmap.place_count,
        final=final,
        seconds_deciding=seconds,
        route=list(simulation.route),
        visit_order=list(simulation.visit_order),
        measured=list(simulation.measurement_log),
        steps=steps,
        agreement=agreement,
    )


def _final_criteria(
    graph: PoseGraph, scoring: DecisionScoring, which: Sequence[Criterion]
) -> dict[Criterion, float]:
    from graph_opt.core.criteria.analysis import fim_criteria

    values = fim_criteria(graph, scoring.frame, scoring.spectrum, which=which)
    return {c: values[c] for c in which}


@dataclass
class ExplorationReport:
    """Every strategy's exploration, the decision agreement and the noise seeds."""

    runs: dict[Strategy, ExplorationRun]
    decision_agreement: float | None
    seeds: list[int]

    def as_json(self) -> dict[str, object]:
        """``{"strategies": {name: {...}}, "decision_agreement", "seeds"}``."""
        return {
            'strategies': {s.value: run.as_json() for s, run in self.runs.items()},
            'decision_agreement': self.decision_agreement,
            'seeds': list(self.seeds),
        }


def explore(
    graph: PoseGraph,
    strategies: Sequence[Strategy] = tuple(Strategy),
    scoring: DecisionScoring | None = None,
    utility: ExploreUtility = ExploreUtility.NODE,
    budget: float | None = None,
    leg_budget: float | None = None,
    frontiers: int = DEFAULT_FRONTIERS,
    seed: int = 0,
    noise_seeds: Sequence[int] = (),
    error_trace: bool = False,
    final_criteria: Sequence[Criterion] = FINAL_CRITERIA,
) -> ExplorationReport:
    """Run the explore task for each strategy from the dataset's first vertex.

    Parameters
    ----------
    graph
        The dataset, with poses.
    strategies, scoring, utility, budget, leg_budget, frontiers, seed, final_criteria
        As :func:`run_exploration` (``scoring`` defaults to :class:`DecisionScoring` ``()``).
    noise_seeds
        For each seed, every run's measurements are drawn with it and the built graph is
        optimised by GTSAM (:func:`graph_opt.core.loop.backend.measured_graph_error`); none for no
        map error.
    error_trace
        Also the ATE along each route (first seed, after every decision).

    Notes
    -----
    Decisions are made on the noise-free built graph (its recorded poses and information),
    so a strategy drives the same route whatever the noise seed; the seeds vary the
    measurements only (``RANDOM`` draws its choices from ``seed``).

    Raises
    ------
    GraphError
        A model for another group, or as :func:`run_exploration`.
    """
    chosen_scoring = scoring if scoring is not None else DecisionScoring()
    if chosen_scoring.model.group is not graph.group:
        raise GraphError(
            f'the model is for {chosen_scoring.model.group.value} and the graph is '
            f'{graph.group.value}'
        )
    roadmap = Roadmap.of(graph)
    runs: dict[Strategy, ExplorationRun] = {}
    for strategy in dict.fromkeys(strategies):
        run = run_exploration(
            roadmap,
            strategy,
            chosen_scoring,
            utility,
            budget,
            leg_budget,
            frontiers,
            seed,
            compare_with_fim=strategy is Strategy.LAPLACIAN,
            final_criteria=final_criteria,
        )
        if noise_seeds:
            run.map_error = route_map_error(graph, run, noise_seeds, error_trace)
        runs[strategy] = run
    laplacian = runs.get(Strategy.LAPLACIAN)
    agreement = (
        float(np.mean(laplacian.agreement))
        if laplacian is not None and laplacian.agreement
        else None
    )
    return ExplorationReport(runs, agreement, list(noise_seeds))


def route_map_error(
    graph: PoseGraph, run: ExplorationRun, seeds: Sequence[int], trace: bool = False
) -> MapError:
    """The ATE and RPE of GTSAM's estimate of ``run``'s built graph, per noise seed.

    Notes
    -----
    :func:`graph_opt.core.loop.backend.measured_graph_error`, the back end updating after every
    decision; the trace is the first seed's ATE of the incremental estimate after each
    decision, against the distance driven.
    """
    from graph_opt.core.loop.backend import measured_graph_error

    ate: list[float] = []
    rpe: list[float] = []
    points: list[tuple[float, float]] = []
    counts = [count for _, count in run.steps[1:]]
    for index, seed in enumerate(seeds):
        wanted = trace and index == 0
        errors = measured_graph_error(
            graph, run.visit_order, run.measured, seed, counts, step_errors=wanted
        )
        ate.append(errors.ate)
        rpe.append(errors.rpe)
        if wanted:
            distances = [d for d, count in run.steps[1:] if count > 0]
            points = list(zip(distances, errors.step_ate, strict=False))
    return MapError(ate, rpe, points)
