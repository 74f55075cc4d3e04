"""Running closed loops: one experiment, a fan-out over workers, task evaluation, sweeps.

May import designing/ (a sweep reads a run's stability); nothing above it.
"""
