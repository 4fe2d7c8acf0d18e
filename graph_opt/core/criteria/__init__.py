"""Whole-graph criteria with certificates, and graph indices.

The criteria of ``Y`` and ``L_gamma`` of a whole graph (what ``criteria`` prints), and
the unreduced Laplacian's indices under their own names (spanning trees, ``mu_2``, Kirchhoff).

May import: ``base``, ``graph``, ``linalg``, ``information``.
"""
