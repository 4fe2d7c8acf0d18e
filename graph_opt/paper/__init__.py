"""The paper's reproduction: Table I and the figures, over the bundled datasets.

:mod:`~graph_opt.paper.table` holds the paper's Table I (its own numbers) and re-measures its
rows; :mod:`~graph_opt.paper.figures` says what each figure grows. The datasets the paper uses,
with their provenance, are in :data:`DATA_DIR` (``graph_opt/data``, ``SOURCES.md``).
"""

from pathlib import Path

#: The bundled g2o datasets (``SOURCES.md`` gives each one's provenance).
DATA_DIR = Path(__file__).resolve().parent.parent / 'data'
