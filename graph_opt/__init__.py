"""graph_opt: weighted-Laplacian optimality criteria for active graph-SLAM."""

__version__ = '0.2.0'
