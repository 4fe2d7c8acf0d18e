"""The paper's growth experiment (Sec. V).

Kept inverses, the band of a narrow graph, one state under growth, its self-checks and
``run_experiment``.

May import: ``base``, ``graph``, ``linalg``, ``information``, ``criteria``.
"""
