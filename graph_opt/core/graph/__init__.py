"""The pose graph: Lie groups, the validated graph, g2o I/O, connectivity.

SE(2)/SE(3) poses and adjoints, ``PoseGraph``, reading and writing g2o files, and
connected components.

May import: ``graph_opt.core.base``.
"""
