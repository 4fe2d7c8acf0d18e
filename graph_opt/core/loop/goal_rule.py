"""Which frontier to drive to: explore_lite's baseline cost, and graph_opt's rule beside it.

Both rules give each reachable frontier a *cost* and pick the lowest:

* :attr:`GoalRule.BASELINE`, explore_lite's (m-explore-ros2 ``frontier_search.cpp``,
  ``frontierCost``)::

      cost = potential_scale * distance - gain_scale * size

  with ``distance`` [m] the travel to the frontier and ``size`` [m] its length (cells times
  resolution); defaults ``potential_scale = 3.0``, ``gain_scale = 1.0`` as explore_lite's
  ``params.yaml``.
* :attr:`GoalRule.GRAPH_OPT` adds the candidate path's graph_opt utility (the first criterion's
  column of ``utility_server``'s answer), normalised across the batch to ``[0, 1]``::

      cost = potential_scale * distance - gain_scale * size - utility_scale * u_norm
      u_norm = (u - min u) / (max u - min u)

  so ``utility_scale`` [m-equivalent of cost] is how much the best-utility candidate of a batch
  gains over the worst: with the defaults (3, 1, 10) it is worth 10/3 m of extra travel.
  Normalising makes the weight independent of the criterion, the utility (gain, absolute, per
  metre) and the graph's size, which change the utilities' scale by orders of magnitude. A
  batch whose utilities are all equal (range at most ``1e-12`` relative) gives ``u_norm = 0``
  to all, i.e. the baseline; a NaN utility (undefined criterion) counts as the batch's worst
  (``u_norm = 0``).

Differences from explore_lite, on purpose: ``distance`` is the planned path length to the
frontier's goal (explore_lite: the straight-line distance from the robot to the nearest
frontier cell, in metres, which its ``frontierCost`` then multiplies by the resolution once
more), and ``size`` is the frontier's cell count times the resolution, as explore_lite's.
Unreachable frontiers (infinite distance) never win.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from graph_opt.core.base.errors import GraphOptError

FloatArray = npt.NDArray[np.float64]

#: Relative range under which a batch's utilities count as all equal.
UTILITY_TIE = 1e-12


class GoalRule(enum.Enum):
    """How the explorer picks its goal among the reachable frontiers."""

    BASELINE = 'baseline'
    GRAPH_OPT = 'graph_opt'


@dataclass(frozen=True)
class RuleWeights:
    """The weights of the goal rules (module docstring), each >= 0 and finite.

    Attributes
    ----------
    potential_scale
        Cost per metre of travel (explore_lite's ``potential_scale``, default 3.0).
    gain_scale
        Cost removed per metre of frontier (explore_lite's ``gain_scale``, default 1.0).
    utility_scale
        Cost removed for the batch's best normalised utility (:attr:`GoalRule.GRAPH_OPT`).
    """

    potential_scale: float = 3.0
    gain_scale: float = 1.0
    utility_scale: float = 10.0

    def __post_init__(self) -> None:
        for name in ('potential_scale', 'gain_scale', 'utility_scale'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise GraphOptError(f'{name} must be finite and >= 0, got {value!r}')


#: The default weights (explore_lite's scales, ``utility_scale`` 10).
DEFAULT_WEIGHTS = RuleWeights()


@dataclass(frozen=True)
class GoalChoice:
    """A decision: the index picked, every candidate's cost, and the rule that decided.

    Attributes
    ----------
    index
        The candidate picked, or ``None`` when none is reachable.
    costs
        ``(n,)`` each candidate's cost under ``rule`` (``inf`` when unreachable).
    rule
        The rule that decided: :attr:`GoalRule.BASELINE` also when ``GRAPH_OPT`` was asked for
        without utilities (``fallback`` is then true).
    fallback
        Whether ``GRAPH_OPT`` was asked for but the baseline decided.
    normalised
        ``(n,)`` the normalised utilities used (zeros under the baseline).
    """

    index: int | None
    costs: FloatArray
    rule: GoalRule
    fallback: bool
    normalised: FloatArray


def _vector(name: str, values: npt.ArrayLike) -> FloatArray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1:
        raise GraphOptError(f'{name} must be a 1-D array, got shape {array.shape}')
    return array


def baseline_costs(
    distances: npt.ArrayLike, sizes: npt.ArrayLike, weights: RuleWeights = DEFAULT_WEIGHTS
) -> FloatArray:
    """explore_lite's ``potential_scale * distance - gain_scale * size`` per candidate.

    A NaN or infinite distance (unreachable) gives ``inf``.

    Examples
    --------
    >>> baseline_costs([1.0, 2.0], [3.0, 9.0]).tolist()
    [0.0, -3.0]
    """
    d = _vector('distances', distances)
    s = _vector('sizes', sizes)
    if d.shape != s.shape:
        raise GraphOptError(f'distances {d.shape} and sizes {s.shape} differ in length')
    costs = weights.potential_scale * d - weights.gain_scale * s
    return np.where(np.isfinite(d) & np.isfinite(s), costs, np.inf)


def normalise_utilities(utilities: npt.ArrayLike) -> FloatArray:
    """Utilities mapped onto ``[0, 1]`` across the batch: worst 0, best 1.

    NaN (and infinite) utilities get 0; a batch whose finite utilities span at most
    :data:`UTILITY_TIE` relative (or fewer than two of them) gets 0 everywhere.

    Examples
    --------
    >>> normalise_utilities([2.0, 4.0, 3.0]).tolist()
    [0.0, 1.0, 0.5]
    >>> normalise_utilities([1.0, float('nan')]).tolist()
    [0.0, 0.0]
    """
    u = _vector('utilities', utilities)
    out = np.zeros_like(u)
    finite = np.isfinite(u)
    if finite.sum() < 2:
        return out
    low, high = float(u[finite].min()), float(u[finite].max())
    span = high - low
    if span <= UTILITY_TIE * max(abs(low), abs(high), 1e-300):
        return out
    out[finite] = (u[finite] - low) / span
    return out


def goal_costs(
    rule: GoalRule,
    distances: npt.ArrayLike,
    sizes: npt.ArrayLike,
    utilities: npt.ArrayLike | None = None,
    weights: RuleWeights = DEFAULT_WEIGHTS,
) -> tuple[FloatArray, FloatArray]:
    """The costs of the candidates under ``rule``, and the normalised utilities used.

    Raises
    ------
    GraphOptError
        If ``rule`` is ``GRAPH_OPT`` and ``utilities`` is ``None`` or of another length.
    """
    base = baseline_costs(distances, sizes, weights)
    if rule is GoalRule.BASELINE:
        return base, np.zeros_like(base)
    if utilities is None:
        raise GraphOptError("the graph_opt rule needs the candidates' utilities")
    u = _vector('utilities', utilities)
    if u.shape != base.shape:
        raise GraphOptError(f'{len(u)} utilities for {len(base)} candidates')
    normalised = normalise_utilities(u)
    return base - weights.utility_scale * normalised, normalised


def choose_goal(
    rule: GoalRule,
    distances: npt.ArrayLike,
    sizes: npt.ArrayLike,
    utilities: npt.ArrayLike | None = None,
    weights: RuleWeights = DEFAULT_WEIGHTS,
) -> GoalChoice:
    """Pick the candidate of lowest cost under ``rule`` (the first of equal ones).

    ``GRAPH_OPT`` without utilities (``None``: the server gave no answer) falls back to the
    baseline and says so (``fallback``).

    Examples
    --------
    A nearer frontier wins under the baseline; a better utility can outweigh 2 m of travel:

    >>> choose_goal(GoalRule.BASELINE, [1.0, 3.0], [1.0, 1.0]).index
    0
    >>> choose_goal(GoalRule.GRAPH_OPT, [1.0, 3.0], [1.0, 1.0], [0.1, 0.5]).index
    1
    """
    fallback = rule is GoalRule.GRAPH_OPT and utilities is None
    used = GoalRule.BASELINE if fallback else rule
    costs, normalised = goal_costs(used, distances, sizes, utilities, weights)
    finite = np.isfinite(costs)
    index = int(np.argmin(np.where(finite, costs, np.inf))) if finite.any() else None
    return GoalChoice(index, costs, used, fallback, normalised)
