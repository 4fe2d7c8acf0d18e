"""The computation core: numpy/scipy only, never ROS.

Rooms: :mod:`~graph_opt.core.lie` (SE(2)/SE(3)), :mod:`~graph_opt.core.pose_graph` (the
validated graph), :mod:`~graph_opt.core.io` (g2o), :mod:`~graph_opt.core.fim` (``Y``, eq. 29),
:mod:`~graph_opt.core.laplacian` (``L_gamma``, eq. 11), :mod:`~graph_opt.core.criteria`
(Kiefer means, eq. 2-7), :mod:`~graph_opt.core.gauged` (sparse and dense criteria of block
Laplacians), :mod:`~graph_opt.core.spectral` (graph indices), :mod:`~graph_opt.core.analysis`
(whole-graph reports) and :mod:`~graph_opt.core.growth` (the paper's growth experiment).
"""
