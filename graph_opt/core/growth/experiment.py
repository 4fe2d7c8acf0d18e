"""The paper's growth experiment (Sec. V): criteria of ``Y`` and ``L_gamma`` as a graph is built.

:func:`run_experiment` grows the FIM and the weighted Laplacians side by side
(:mod:`graph_opt.core.growth.growth`), evaluates all five criteria at every ``K``-th step and
returns an
:class:`ExperimentResult`: the paper's Table I row, the per-step values with their
certificates, and the trend agreement of Sec. V-B.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.criteria.analysis import order_notes
from graph_opt.core.graph.pose_graph import PoseGraph
from graph_opt.core.growth.growth import (
    Weighting,
    dense_growth,
    fim_growth,
    growth_order,
    laplacian_growth,
)
from graph_opt.core.growth.growth_checks import (
    StepAccuracy,
)
from graph_opt.core.information.fim import Frame

Values = dict[Criterion, float]

#: A change of a criterion below this fraction of its value counts as no change (sign 0)
#: in :meth:`ExperimentResult.trend_agreement`.
TREND_TOLERANCE = 1e-9


@dataclass
class ExperimentStep:
    """Criteria at one step of the growth."""

    nodes: int
    edges: int
    fim: Values | None
    laplacian: Values
    fim_seconds: float = math.nan
    laplacian_seconds: float = math.nan
    #: What the self-checks found on both sides (notes prefixed ``Y:`` / ``L_gamma:``).
    accuracy: StepAccuracy = field(default_factory=StepAccuracy)


@dataclass
class ExperimentResult:
    """The paper's table row for one dataset (Table I), and the per-step values."""

    nodes: int
    edges: int
    steps: list[ExperimentStep]
    seconds: dict[str, float]
    weighting: Weighting = Weighting.P

    @property
    def avg_degree(self) -> float:
        """``d = 2 m / n``."""
        return 2.0 * self.edges / self.nodes

    def median_error_pct(self) -> dict[Criterion, float]:
        """Median over steps of ``100 |X(L_gamma) - X(Y)| / |X(Y)|`` per criterion."""
        out: dict[Criterion, float] = {}
        for c in ALL_CRITERIA:
            errors = [
                100.0 * abs(s.laplacian[c] - s.fim[c]) / abs(s.fim[c])
                for s in self.steps
                if s.fim is not None and s.fim[c] != 0.0 and math.isfinite(s.fim[c])
            ]
            out[c] = float(np.median(errors)) if errors else math.nan
        return out

    def max_relative_error(self) -> dict[Criterion, float]:
        """Largest ``|X(L_gamma) - X(Y)| / |X(Y)|`` over the evaluated steps, per criterion."""
        out: dict[Criterion, float] = {}
        for c in ALL_CRITERIA:
            errors = [
                abs(s.laplacian[c] - s.fim[c]) / abs(s.fim[c])
                for s in self.steps
                if s.fim is not None and s.fim[c] != 0.0 and math.isfinite(s.fim[c])
            ]
            out[c] = max(errors) if errors else math.nan
        return out

    def trend_agreement(self) -> dict[Criterion, float]:
        """Fraction of consecutive evaluated steps where ``X(Y)`` and ``X(L_gamma)`` move alike.

        Notes
        -----
        The paper (Sec. V-B) states that the two curves always share their trend ("either
        both increase or decrease"). For each pair of consecutive evaluated steps the sign
        of the change of ``X(Y)`` is compared with that of ``X(L_gamma)``; a change below
        :data:`TREND_TOLERANCE` of the larger value counts as sign 0. Pairs with a missing or
        non-finite value are left out; NaN when none is left (e.g. ``--laplacian-only``).
        """

        def sign(before: float, after: float) -> int:
            change = after - before
            if abs(change) <= TREND_TOLERANCE * max(abs(before), abs(after)):
                return 0
            return 1 if change > 0 else -1

        out: dict[Criterion, float] = {}
        for c in ALL_CRITERIA:
            agree = total = 0
            for prev, step in zip(self.steps, self.steps[1:], strict=False):
                if prev.fim is None or step.fim is None:
                    continue
                values = (prev.fim[c], step.fim[c], prev.laplacian[c], step.laplacian[c])
                if not all(math.isfinite(v) for v in values):
                    continue
                total += 1
                agree += sign(values[0], values[1]) == sign(values[2], values[3])
            out[c] = agree / total if total else math.nan
        return out

    def uncertified_steps(self) -> list[ExperimentStep]:
        """The evaluated steps whose values a self-check could not certify."""
        return [s for s in self.steps if not s.accuracy.certified]

    def time_reduction_pct(self) -> float:
        """``100 (1 - t(L_gamma) / t(Y))``; NaN when no step was evaluated (the times are then
        set-up alone) or ``Y`` was not timed."""
        fim = self.seconds.get('fim', 0.0)
        if fim <= 0 or not self.steps:
            return math.nan
        return 100.0 * (1.0 - self.seconds['laplacian'] / fim)

    def as_json(self) -> dict[str, object]:
        """The ``experiment`` command's JSON contract."""

        def values(v: Values | None) -> dict[str, float] | None:
            return None if v is None else {c.value: x for c, x in v.items()}

        return {
            'nodes': self.nodes,
            'edges': self.edges,
            'avg_degree': self.avg_degree,
            'weights': self.weighting.value,
            'steps': [
                {
                    'nodes': s.nodes,
                    'edges': s.edges,
                    'fim': values(s.fim),
                    'laplacian': values(s.laplacian),
                    'seconds': {
                        'fim': s.fim_seconds if math.isfinite(s.fim_seconds) else None,
                        'laplacian': s.laplacian_seconds,
                    },
                    'accuracy': s.accuracy.as_json(),
                }
                for s in self.steps
            ],
            'median_error_pct': {
                c.value: (v if math.isfinite(v) else None)
                for c, v in self.median_error_pct().items()
            },
            'max_relative_error': {
                c.value: (v if math.isfinite(v) else None)
                for c, v in self.max_relative_error().items()
            },
            'trend_agreement': {
                c.value: (v if math.isfinite(v) else None)
                for c, v in self.trend_agreement().items()
            },
            'seconds': self.seconds,
            'accuracy': {
                'certified': not self.uncertified_steps(),
                'uncertified_steps': [s.nodes for s in self.uncertified_steps()],
                'rebuilds': sum(len(s.accuracy.rebuilt) for s in self.steps),
            },
            'time_reduction_pct': (
                self.time_reduction_pct() if math.isfinite(self.time_reduction_pct()) else None
            ),
        }


def experiment_steps(node_count: int, every: int) -> list[int]:
    """Vertex counts at which criteria are evaluated: every ``every``-th, and the last."""
    steps = list(range(2, node_count + 1, every))
    if steps and steps[-1] != node_count:
        steps.append(node_count)
    return steps


def _labelled(accuracy: StepAccuracy, side: str) -> StepAccuracy:
    return StepAccuracy(
        [f'{side}: {n}' for n in accuracy.notes],
        [f'{side}: {n}' for n in accuracy.rebuilt],
        accuracy.probe,
    )


def run_experiment(
    graph: PoseGraph,
    every: int = 1,
    frame: Frame = Frame.LOCAL,
    spectrum: Spectrum = Spectrum.ANCHORED,
    laplacian_only: bool = False,
    progress: Callable[[Iterator[int]], Iterator[int]] | None = None,
    weighting: Weighting = Weighting.P,
) -> ExperimentResult:
    """Replay the graph's growth and compute criteria of ``Y`` and ``L_gamma`` (Sec. V).

    Parameters
    ----------
    graph
        The whole pose graph; growth follows vertex id order.
    every
        Evaluate at every ``every``-th step (the state is still updated at every step).
    frame, spectrum
        As for :func:`graph_opt.core.criteria.analysis.fim_criteria`.
    laplacian_only
        Skip the FIM (its values are then ``None``).
    progress
        Wraps the step iterator (e.g. a progress bar).
    weighting
        ``gamma_j = ||Phi_j||_p`` (the approximation, default) or ``||Phi_j||_inf`` (the
        upper bound), see :class:`Weighting`.

    Returns
    -------
    ExperimentResult
        Per-step criteria, each step's :class:`~graph_opt.core.growth.growth_checks.StepAccuracy`,
        and accumulated seconds for each side (``fim_checks`` and ``laplacian_checks``: the
        part of them spent on the self-checks of :mod:`~graph_opt.core.growth.growth_checks`).

    Notes
    -----
    The growth anchors vertex 0, the first vertex grown (a vertex that g2o's ``FIX`` names
    elsewhere does not exist at the first steps); the anchored criteria of a step are those
    of the prefix graph anchored there.
    """
    ordered = growth_order(graph)
    # One choice for both sides, on the FIM's sizes: on the same path every operation on
    # L_gamma (blocks of 1) costs less than on Y (blocks of l).
    dense = dense_growth(graph.node_count, graph.edge_count, graph.dof)
    seconds = {'fim': 0.0, 'laplacian': 0.0}
    start = time.perf_counter()
    lap = laplacian_growth(ordered, frame, spectrum, weighting, dense)
    seconds['laplacian'] += time.perf_counter() - start
    fim = None
    if not laplacian_only:
        start = time.perf_counter()
        fim = fim_growth(ordered, frame, spectrum, dense)
        seconds['fim'] += time.perf_counter() - start
    evaluate = set(experiment_steps(graph.node_count, every))
    steps: list[ExperimentStep] = []
    counts: Iterator[int] = iter(range(2, graph.node_count + 1))
    if progress is not None:
        counts = progress(counts)
    since = {'fim': 0.0, 'laplacian': 0.0}
    for count in counts:
        evaluated = count in evaluate
        final = count == graph.node_count
        start = time.perf_counter()
        lap.grow()
        lap_values = lap.criteria(final=final) if evaluated else None
        since['laplacian'] += time.perf_counter() - start
        fim_values = None
        if fim is not None:
            start = time.perf_counter()
            fim.grow()
            fim_values = fim.criteria(final=final) if evaluated else None
            since['fim'] += time.perf_counter() - start
        if lap_values is not None:
            m = int(lap.edge_count)
            fim_seconds = since['fim'] if fim is not None else math.nan
            accuracy = _labelled(lap.accuracy, 'L_gamma')
            if fim is not None:
                accuracy = _labelled(fim.accuracy, 'Y').merged(accuracy)
            # Kiefer means grow with p, and so do the weights ||Phi_j||_p: both rows are ordered.
            accuracy.notes.extend(order_notes('L_gamma', lap_values))
            if fim_values is not None:
                accuracy.notes.extend(order_notes('Y', fim_values))
            steps.append(
                ExperimentStep(
                    count, m, fim_values, lap_values, fim_seconds, since['laplacian'], accuracy
                )
            )
            for key in since:
                seconds[key] += since[key]
                since[key] = 0.0
    seconds['laplacian_checks'] = lap.check_seconds
    if laplacian_only:
        seconds.pop('fim')
    else:
        assert fim is not None
        seconds['fim_checks'] = fim.check_seconds
    return ExperimentResult(graph.node_count, graph.edge_count, steps, seconds, weighting)
