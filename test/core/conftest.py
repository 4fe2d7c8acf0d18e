"""Shared configuration of the core tests.

The helpers live in ``graphs.py`` next to this file; test modules import them as
``from graphs import ...`` (there is deliberately no ``test/__init__.py``). pytest's default
``prepend`` import mode puts this directory on ``sys.path``; doing it here as well keeps the
import working under ``--import-mode=importlib``.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from graph_opt.core.base.blas import single_threaded_blas

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)


@pytest.fixture(autouse=True)
def _one_blas_thread() -> Iterator[None]:
    """Run every core test with single-threaded BLAS, the executables' policy.

    On this shared 2-core machine two OpenBLAS threads only contend: measured while other
    processes were busy, MITb's dense reference took 20 s with 2 threads and 4.4 s with 1, and
    its sparse A-opt 15 s against 0.07 s.
    """
    with single_threaded_blas():
        yield
