"""The goal rules: explore_lite's baseline cost and graph_opt's rule with normalised utilities."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graph_opt.core.base.errors import GraphOptError
from graph_opt.core.loop.goal_rule import (
    GoalRule,
    RuleWeights,
    baseline_costs,
    choose_goal,
    goal_costs,
    normalise_utilities,
)


def test_baseline_is_explore_lite_cost_with_its_default_scales() -> None:
    weights = RuleWeights()
    assert (weights.potential_scale, weights.gain_scale) == (3.0, 1.0)
    costs = baseline_costs([2.0, 4.0, math.inf], [1.5, 6.0, 10.0])
    np.testing.assert_allclose(costs, [3 * 2.0 - 1.5, 3 * 4.0 - 6.0, math.inf])
    # A larger frontier farther away can win: 12 - 6 = 6 against 6 - 1.5 = 4.5 does not.
    assert choose_goal(GoalRule.BASELINE, [2.0, 4.0], [1.5, 6.0]).index == 0
    assert choose_goal(GoalRule.BASELINE, [2.0, 4.0], [1.5, 9.0]).index == 1
    custom = RuleWeights(potential_scale=1.0, gain_scale=0.0)
    assert baseline_costs([2.0], [5.0], custom).tolist() == [2.0]


def test_normalised_utilities_span_zero_to_one() -> None:
    np.testing.assert_allclose(normalise_utilities([-3.0, 1.0, -1.0]), [0.0, 1.0, 0.5])
    assert normalise_utilities([2.0, 2.0, 2.0]).tolist() == [0.0, 0.0, 0.0]
    assert normalise_utilities([1.0, 1.0 + 1e-15]).tolist() == [0.0, 0.0]
    assert normalise_utilities([math.nan, 1.0, 3.0]).tolist() == [0.0, 0.0, 1.0]
    assert normalise_utilities([5.0]).tolist() == [0.0]
    # Scale-free: the same ranking whatever the utilities' units.
    u = np.array([0.2, 0.9, 0.4])
    np.testing.assert_allclose(normalise_utilities(u), normalise_utilities(1e6 * u - 7.0))


def test_graph_opt_rule_trades_utility_against_distance_by_utility_scale() -> None:
    distances, sizes, utilities = [1.0, 3.0], [1.0, 1.0], [0.1, 0.5]
    # Baseline: 2 against 8. graph_opt: 2 - 0 against 8 - utility_scale.
    assert choose_goal(GoalRule.GRAPH_OPT, distances, sizes, utilities).index == 1
    low = RuleWeights(utility_scale=5.0)
    assert choose_goal(GoalRule.GRAPH_OPT, distances, sizes, utilities, low).index == 0
    costs, normalised = goal_costs(GoalRule.GRAPH_OPT, distances, sizes, utilities)
    np.testing.assert_allclose(costs, [2.0, 8.0 - 10.0])
    np.testing.assert_allclose(normalised, [0.0, 1.0])
    # utility_scale 0 is the baseline.
    zero = RuleWeights(utility_scale=0.0)
    np.testing.assert_allclose(
        goal_costs(GoalRule.GRAPH_OPT, distances, sizes, utilities, zero)[0],
        baseline_costs(distances, sizes),
    )


def test_graph_opt_without_utilities_falls_back_and_says_so() -> None:
    choice = choose_goal(GoalRule.GRAPH_OPT, [1.0, 3.0], [1.0, 1.0], None)
    assert choice.fallback and choice.rule is GoalRule.BASELINE and choice.index == 0
    answered = choose_goal(GoalRule.GRAPH_OPT, [1.0, 3.0], [1.0, 1.0], [0.0, 0.0])
    assert not answered.fallback and answered.rule is GoalRule.GRAPH_OPT
    with pytest.raises(GraphOptError, match='needs the candidates'):
        goal_costs(GoalRule.GRAPH_OPT, [1.0], [1.0], None)
    with pytest.raises(GraphOptError, match='2 utilities for 1 candidates'):
        goal_costs(GoalRule.GRAPH_OPT, [1.0], [1.0], [1.0, 2.0])


def test_unreachable_never_wins_and_none_reachable_gives_none() -> None:
    choice = choose_goal(GoalRule.GRAPH_OPT, [math.inf, 5.0], [100.0, 0.1], [1.0, 0.0])
    assert choice.index == 1
    assert choose_goal(GoalRule.BASELINE, [math.inf], [1.0]).index is None
    assert choose_goal(GoalRule.BASELINE, [], []).index is None


def test_weights_are_checked() -> None:
    with pytest.raises(GraphOptError, match='gain_scale'):
        RuleWeights(gain_scale=-1.0)
    with pytest.raises(GraphOptError, match='utility_scale'):
        RuleWeights(utility_scale=math.nan)
    assert [r.value for r in GoalRule] == ['baseline', 'graph_opt']
