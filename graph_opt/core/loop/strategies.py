"""Decision strategies of the simulated robot: by ``Y``, by ``L_gamma``, nearest, random.

A :class:`Decider` picks one of a decision's candidates
(:class:`~graph_opt.core.loop.roadmap.Candidate`): :func:`fim_utilities` scores each expected
graph's exact FIM ``Y``, :func:`laplacian_utilities` its weighted Laplacian as the node does
(:class:`~graph_opt.core.scoring.candidates.CandidateScorer`); the nearest and random deciders
ignore uncertainty. :func:`decider_for` maps a :class:`Strategy` to its decider.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from graph_opt.core.base.errors import GraphError
from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.criteria.analysis import fim_criteria
from graph_opt.core.graph.pose_graph import FloatArray, PoseGraph
from graph_opt.core.information.fim import Frame
from graph_opt.core.loop.roadmap import Candidate, CandidateKind
from graph_opt.core.scoring.candidate_geometry import candidate_extension
from graph_opt.core.scoring.candidate_model import ExpectedGraphModel, extend_graph
from graph_opt.core.scoring.candidates import CandidateScorer, Utility, best_candidate

#: Relative tolerance within which a pick counts as the best (equal expected graphs tie).
DECISION_TIE = 1e-9


class Strategy(enum.Enum):
    """How a candidate is chosen at each decision.

    ``FIM``: the best criterion of the exact expected FIM ``Y``. ``LAPLACIAN``: graph_opt's
    ``L_gamma`` (:class:`~graph_opt.core.scoring.candidates.CandidateScorer`, as the node scores).
    ``NEAREST``: the exploration candidate whose frontier place is nearest, no uncertainty.
    ``RANDOM``: uniformly at random, seeded.
    """

    FIM = 'fim'
    LAPLACIAN = 'laplacian'
    NEAREST = 'nearest'
    RANDOM = 'random'


@dataclass(frozen=True, eq=False, kw_only=True)
class DecisionScoring:
    """How candidates are scored: the node's settings (``graph_opt.ros.settings`` builds them).

    Attributes
    ----------
    criteria
        Criteria scored; the first ranks candidates.
    utility
        :class:`~graph_opt.core.scoring.candidates.Utility`.
    model
        The :class:`~graph_opt.core.scoring.candidate_model.ExpectedGraphModel` of the graph's
        group.
    frame, spectrum
        Frame of the edge information and eigenvalues averaged.
    """

    criteria: tuple[Criterion, ...] = (Criterion.D,)
    utility: Utility = Utility.GAIN
    model: ExpectedGraphModel = field(default_factory=ExpectedGraphModel)
    frame: Frame = Frame.LOCAL
    spectrum: Spectrum = Spectrum.ANCHORED


def laplacian_utilities(
    graph: PoseGraph, candidates: Sequence[Candidate], scoring: DecisionScoring
) -> FloatArray:
    """``(c, len(criteria))`` utilities of ``L_gamma``, as the node scores (eq. 41).

    Raises
    ------
    GraphError
        As :meth:`~graph_opt.core.scoring.candidates.CandidateScorer.score`.
    """
    scorer = CandidateScorer(
        graph, scoring.criteria, scoring.model, scoring.frame, scoring.spectrum
    )
    return scorer.score([c.points for c in candidates], scoring.utility)


def fim_utilities(
    graph: PoseGraph, candidates: Sequence[Candidate], scoring: DecisionScoring
) -> FloatArray:
    """``(c, len(criteria))`` utilities of the exact FIM ``Y`` of the same expected graphs.

    Notes
    -----
    Each candidate's expected graph is the node's (the same
    :class:`~graph_opt.core.scoring.candidate_model.ExpectedGraphModel`); ``X(Y)`` is the Kiefer
    mean of the eigenvalues of its ``Y = sum_j E_j (x) Phi_j`` (paper eq. 2-7, 29), computed
    exactly (sparse). Utilities follow ``scoring.utility`` as for ``L_gamma``; a graph of one
    vertex counts as 0.
    """
    which = scoring.criteria
    if graph.node_count > 1:
        current = fim_criteria(graph, scoring.frame, scoring.spectrum, which=which)
        base = np.array([current[c] for c in which])
    else:
        base = np.zeros(len(which))
    rows = []
    for candidate in candidates:
        extension = candidate_extension(graph, candidate.points, scoring.model)
        values = fim_criteria(
            extend_graph(graph, extension), scoring.frame, scoring.spectrum, which=which
        )
        row = np.array([values[c] for c in which])
        if scoring.utility is Utility.GAIN:
            row = row - base
        elif scoring.utility is Utility.GAIN_PER_METRE:
            row = (row - base) / extension.path_length
        rows.append(row)
    return np.array(rows, dtype=np.float64).reshape(len(candidates), len(which))


def is_best(utilities: FloatArray, choice: int) -> bool:
    """Whether ``choice`` is a best row of column 0, ties within :data:`DECISION_TIE`."""
    column = np.asarray(utilities, dtype=np.float64)[:, 0]
    best = float(np.nanmax(column))
    tolerance = DECISION_TIE * max(abs(best), float(np.nanmax(np.abs(column))), 1e-300)
    return bool(column[choice] >= best - tolerance)


class Decider(Protocol):
    """Chooses one of a state's candidates: :func:`decider_for` gives each strategy's; a
    program driving the loop elsewhere (a planner asking the live ``utility_server``) passes
    its own to :func:`run_strategy`."""

    def choose(self, graph: PoseGraph, candidates: Sequence[Candidate]) -> int:
        """Index of the chosen candidate in ``candidates`` (non-empty) for the built
        ``graph``."""
        ...


def timed_choice(
    decider: Decider, graph: PoseGraph, candidates: Sequence[Candidate]
) -> tuple[int, float]:
    """``decider``'s choice among ``candidates`` and the seconds it took to decide.

    Raises
    ------
    GraphError
        The decider chose an index outside ``candidates``.
    """
    start = time.perf_counter()
    choice = decider.choose(graph, candidates)
    seconds = time.perf_counter() - start
    if not 0 <= choice < len(candidates):
        raise GraphError(f'the decider chose candidate {choice} of {len(candidates)}')
    return choice, seconds


class _ScoringDecider:
    def __init__(
        self,
        utilities: Callable[[PoseGraph, Sequence[Candidate], DecisionScoring], FloatArray],
        scoring: DecisionScoring,
    ) -> None:
        self.utilities = utilities
        self.scoring = scoring

    def choose(self, graph: PoseGraph, candidates: Sequence[Candidate]) -> int:
        best = best_candidate(self.utilities(graph, candidates, self.scoring))
        return 0 if best is None else best


class _NearestDecider:
    def choose(self, graph: PoseGraph, candidates: Sequence[Candidate]) -> int:
        order = [
            (c.kind is not CandidateKind.EXPLORATION, c.target_distance, c.length, i)
            for i, c in enumerate(candidates)
        ]
        return min(order)[3]


class _RandomDecider:
    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def choose(self, graph: PoseGraph, candidates: Sequence[Candidate]) -> int:
        return int(self.rng.integers(len(candidates)))


def decider_for(strategy: Strategy, scoring: DecisionScoring, seed: int = 0) -> Decider:
    """The :class:`Decider` of ``strategy``.

    ``LAPLACIAN`` and ``FIM`` take the best utility of the first criterion (first on ties, as
    :func:`~graph_opt.core.scoring.candidates.best_candidate`); ``NEAREST`` the exploration
    candidate with the nearest frontier place (then the shortest, then the first); ``RANDOM`` draws
    from ``numpy.random.default_rng(seed)``, one draw per decision.
    """
    if strategy is Strategy.LAPLACIAN:
        return _ScoringDecider(laplacian_utilities, scoring)
    if strategy is Strategy.FIM:
        return _ScoringDecider(fim_utilities, scoring)
    if strategy is Strategy.NEAREST:
        return _NearestDecider()
    return _RandomDecider(seed)
