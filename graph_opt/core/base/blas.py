"""BLAS threads: one for the executables, and one around kernels whose last bits depend on it.

:func:`single_threaded_blas` is the node's (and the benchmarks') process-wide policy: BLAS on
one thread; :func:`one_blas_thread` holds one thread around a kernel whatever the process's
setting, for results that must not depend on it.

OpenBLAS splits a triangular solve (``trsm``) among its threads in blocks whose shape follows
the thread count, so the same solve gives results that differ in the last bits between
processes with different thread counts; the utilities a replay compares must not
(``test/replay``). :func:`one_blas_thread` runs such a kernel on one thread whatever the
process's setting.

Its :class:`threadpoolctl.ThreadpoolController` is made once, when this module is imported,
after numpy and ``scipy.linalg`` have loaded their BLAS libraries (a controller only sees the
libraries loaded before it is made): the scan takes the ``realpath`` of every loaded library,
6-12 ms in a fresh process, which a node's start-up pays instead of its first ``score``.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np  # noqa: F401 (loads numpy's BLAS before the controller looks)
import scipy.linalg  # noqa: F401 (and scipy's)
from threadpoolctl import ThreadpoolController

_lock = threading.Lock()
_controller = ThreadpoolController()
#: How many :func:`single_threaded_blas` blocks are open (process-wide).
_single_threaded = [0]


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run BLAS on one thread for the duration of the ``with`` block.

    graph_opt's products and solves are small and memory-bound; on a 2-core machine shared
    with a SLAM stack, OpenBLAS threads only contend (measured here: a 400-vertex growth
    experiment ran 5x slower with 2 BLAS threads than with 1 while another process was busy).
    The node applies this around its spin, and the benchmarks around what they time; the
    command line and the library leave BLAS its own count (alone on this machine the main job,
    ``experiment MITb.g2o``, took 7.8-8.7 s on two threads and 13.0 s on one). The limit
    covers the libraries loaded when this module was imported (numpy's and scipy's): entered
    before numpy was imported, as the command line once did, it limited nothing.
    """
    with _controller.limit(limits=1, user_api='blas'):
        with _lock:
            _single_threaded[0] += 1
        try:
            yield
        finally:
            with _lock:
                _single_threaded[0] -= 1


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the ``with`` block's BLAS calls on one thread, then restore the previous limits.

    Blocks of concurrent threads run one after the other (a lock), so that one thread's exit
    does not restore the limits while another still relies on them. Inside
    :func:`single_threaded_blas` BLAS is on one thread already and the limits are left alone
    (setting and restoring them costs 0.1 ms); the lock, held throughout, keeps that block from
    ending meanwhile.
    """
    with _lock:
        if _single_threaded[0]:
            yield
            return
        with _controller.limit(limits=1, user_api='blas'):
            yield
