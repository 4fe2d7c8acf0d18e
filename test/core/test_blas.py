"""The executables' BLAS policy (:mod:`graph_opt.core.base.blas`) in a fresh process.

threadpoolctl limits only the libraries loaded when it looks, and the command line entered
the limit before numpy was imported: BLAS then ran on every core. The check runs where no
BLAS library is loaded yet, as at the start of ``python -m graph_opt``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

_PROBE = """
import json, sys
assert 'numpy' not in sys.modules
from graph_opt.core.base.blas import single_threaded_blas
with single_threaded_blas():
    import numpy, scipy.linalg, scipy.sparse.linalg
    from threadpoolctl import threadpool_info
    inside = [
        (i['filepath'], i['num_threads']) for i in threadpool_info() if i['user_api'] == 'blas'
    ]
print(json.dumps(inside))
"""


def test_single_threaded_blas_limits_every_blas_library_even_when_entered_first() -> None:
    env = {**os.environ, 'OPENBLAS_NUM_THREADS': '2', 'OMP_NUM_THREADS': '2'}
    out = subprocess.run(
        [sys.executable, '-c', _PROBE], capture_output=True, text=True, env=env, check=True
    )
    libraries = json.loads(out.stdout)
    assert len(libraries) >= 2, libraries  # numpy's OpenBLAS and scipy's
    assert all(threads == 1 for _, threads in libraries), libraries
