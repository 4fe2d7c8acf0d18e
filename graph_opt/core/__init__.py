"""The computation core: numpy/scipy only, never ROS.

Rooms, each importing only those above it in this list: :mod:`~graph_opt.core.base` (errors,
limits, Kiefer means), :mod:`~graph_opt.core.graph` (Lie groups, ``PoseGraph``, g2o),
:mod:`~graph_opt.core.linalg` (factorizations, selected inversion, eigensolvers),
:mod:`~graph_opt.core.information` (``Y``, eq. 29; ``L_gamma``, eq. 11),
:mod:`~graph_opt.core.criteria` (whole-graph criteria, graph indices),
:mod:`~graph_opt.core.scoring` and :mod:`~graph_opt.core.growth` (candidate paths; the
paper's growth experiment), :mod:`~graph_opt.core.loop` (the closed loop).
"""
