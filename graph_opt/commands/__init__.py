"""The command line: one module per command of ``python -m graph_opt``, thin over the library.

:mod:`~graph_opt.commands.entry_points` builds the parser (only the chosen command's module is
imported) and holds ``main`` and the console scripts; every command module (``criteria``,
``experiment``, ``paper_table``, ``agreement``, ``paper_figures``, ``score``, ``simulate``,
``demo``, ``replay``) adds its options and runs a library function; below them all,
:mod:`~graph_opt.commands.common` (loading a graph, JSON, progress, shared options) and
:mod:`~graph_opt.commands.arguments` (typed argument parsers). Commands leave BLAS its own
thread count (all cores unless ``OPENBLAS_NUM_THREADS`` says otherwise); the node runs on one
(:func:`graph_opt.core.base.blas.single_threaded_blas`).
"""
