"""Shared pieces of the fuzz tests: example budgets, input counters, output invariants.

Every fuzz target counts the inputs it was given in :data:`COUNTS` (``target -> outcome ->
count``); each fuzz module's autouse fixture :func:`report_counts` writes them to
``out/fuzz_counts.json`` when the module ends (targets of this run replace those of earlier
runs), the figures docs/reliability.md reports.

Budgets: ``GRAPH_OPT_FUZZ_EXAMPLES`` (default 500) examples per property in the default run;
the ``slow``-marked variants run ``GRAPH_OPT_FUZZ_SLOW_EXAMPLES`` (default 5000). Under
``CI=true`` the examples are derandomized (the same every run).
"""

from __future__ import annotations

import json
import os
from collections import Counter, defaultdict
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from graph_opt.core.graph.pose_graph import PoseGraph

#: ``target -> outcome -> number of inputs`` (outcome: ``ok`` or the error class's name).
COUNTS: defaultdict[str, Counter[str]] = defaultdict(Counter)

EXAMPLES = int(os.environ.get('GRAPH_OPT_FUZZ_EXAMPLES', '500'))
#: Under CI (``CI=true``) every run draws the same examples, as Hypothesis advises for CI, so
#: a submission's result does not depend on its luck; elsewhere each run draws new ones.
DERANDOMIZE = os.environ.get('CI', '').lower() == 'true'
SLOW_EXAMPLES = int(os.environ.get('GRAPH_OPT_FUZZ_SLOW_EXAMPLES', '5000'))

#: A deadline per input that a hang would exceed by far (parsing a small input takes
#: milliseconds; the margin absorbs a loaded 2-core machine), no shrinking time limit.
_COMMON: dict[str, Any] = {
    'deadline': timedelta(seconds=5),
    'suppress_health_check': [HealthCheck.too_slow, HealthCheck.data_too_large],
    'derandomize': DERANDOMIZE,
}
FUZZ = settings(max_examples=EXAMPLES, **_COMMON)
FUZZ_SLOW = settings(max_examples=SLOW_EXAMPLES, **_COMMON)

#: Per-test wall-clock limit (pytest-timeout), far above the budget's run time.
TIMEOUT = 300


def count(target: str, outcome: str) -> None:
    """Record one input given to ``target`` and how it ended."""
    COUNTS[target][outcome] += 1


#: Where the counts go: ``out/`` at the repository root (git-ignored output).
COUNTS_FILE = Path(__file__).resolve().parents[2] / 'out' / 'fuzz_counts.json'


def write_counts(path: Path = COUNTS_FILE) -> None:
    """Merge this run's counts into ``path``: ``{target: {total, ok, <Error>: n}}``."""
    table = json.loads(path.read_text()) if path.exists() else {}
    for target, outcomes in COUNTS.items():
        table[target] = {'total': sum(outcomes.values()), **dict(sorted(outcomes.items()))}
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(dict(sorted(table.items())), indent=2) + '\n')


@pytest.fixture(scope='module', autouse=True)
def report_counts() -> Iterator[None]:
    """Write the counts when a fuzz module ends (import it into the module to use it)."""
    yield
    if COUNTS:
        write_counts()


def assert_valid_graph(graph: PoseGraph) -> None:
    """Check the documented invariants of a :class:`PoseGraph`, independently of its code.

    Ids strictly increasing; poses ``None`` or finite of the group's width; edges valid,
    distinct indices with one edge per unordered pair; information ``(m, l, l)`` finite,
    exactly symmetric and positive semi-definite (smallest eigenvalue of ``A / max|A|`` at
    least ``-1e-6 * max(1 / max|A|, lambda_max)``, the documented check with slack for merged
    parallel edges).
    """
    n, dof = graph.node_count, graph.dof
    assert graph.ids.dtype == np.int64 and graph.ids.shape == (n,)
    assert (np.diff(graph.ids) > 0).all(), f'ids not strictly increasing: {graph.ids}'
    if graph.poses is not None:
        assert graph.poses.shape == (n, graph.group.pose_width)
        assert np.isfinite(graph.poses).all()
    m = graph.edge_count
    assert graph.edges.shape == (m, 2)
    if m:
        assert graph.edges.min() >= 0 and graph.edges.max() < n
        assert (graph.edges[:, 0] != graph.edges[:, 1]).all()
        pairs = {frozenset(int(v) for v in e) for e in graph.edges}
        assert len(pairs) == m, 'parallel edges left unmerged'
    info = graph.information
    assert info.shape == (m, dof, dof)
    assert np.isfinite(info).all()
    np.testing.assert_array_equal(info, np.swapaxes(info, 1, 2))
    if m:
        scale = np.abs(info).max(axis=(1, 2))
        scale = np.where(scale > 0.0, scale, 1.0)
        lam = np.linalg.eigvalsh(info / scale[:, None, None])
        with np.errstate(over='ignore'):
            floor = np.maximum(1.0 / scale, lam[:, -1])
        assert (lam[:, 0] >= -1e-6 * floor).all(), f'not PSD: {lam[:, 0]}'
