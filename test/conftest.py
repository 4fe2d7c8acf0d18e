"""Configuration shared by every test directory.

Each test starts without the edge weights and Laplacians that
:mod:`graph_opt.core.information.edge_weights` and
:mod:`graph_opt.core.information.kept_laplacians` keep from the graphs a process scored before, so
that no test's result depends on which tests ran before it in the same process (the tests of
keeping itself make their graphs in order).
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from graph_opt.core.information import edge_weights


@pytest.fixture(autouse=True)
def _nothing_kept() -> Iterator[None]:
    edge_weights.forget()
    yield
