"""Scoring candidate paths on the expected graph.

The expected-graph model, candidate geometry, the candidate scorer with its incremental,
batched and grown paths, and the agreement of ``Y`` and ``L_gamma`` decisions.

May import: ``base``, ``graph``, ``linalg``, ``information``, ``criteria``.
"""
