"""The process-wide BLAS threading policy of graph_opt's executables."""

from __future__ import annotations

from contextlib import AbstractContextManager

from threadpoolctl import threadpool_limits


def single_threaded_blas() -> AbstractContextManager[object]:
    """Run BLAS on one thread for the duration of the ``with`` block.

    graph_opt's products and solves are small and memory-bound; on a 2-core machine shared
    with a SLAM stack, OpenBLAS threads only contend (measured here: a 400-vertex growth
    experiment ran 5x slower with 2 BLAS threads than with 1 while another process was busy).
    The executables (command line, node) apply this; the library itself leaves threads alone.
    """
    return threadpool_limits(limits=1, user_api='blas')
