"""One BLAS thread around the dense kernels whose last bits depend on BLAS's thread count.

OpenBLAS splits a triangular solve (``trsm``) among its threads in blocks whose shape follows
the thread count, so the same solve gives results that differ in the last bits between
processes with different thread counts; the utilities a replay compares must not
(``test/replay``). :func:`one_blas_thread` runs such a kernel on one thread whatever the
process's setting, through one :class:`threadpoolctl.ThreadpoolController` made on first use.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

_lock = threading.Lock()
_controller: list[Any] = []


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the ``with`` block's BLAS calls on one thread, then restore the previous limits.

    Blocks of concurrent threads run one after the other (a lock), so that one thread's exit
    does not restore the limits while another still relies on them.
    """
    with _lock:
        if not _controller:
            from threadpoolctl import ThreadpoolController

            _controller.append(ThreadpoolController())
        with _controller[0].limit(limits=1, user_api='blas'):
            yield
