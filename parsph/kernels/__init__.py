"""Numba kernels: plain functions over structure-of-arrays, no classes, no I/O, no MPI.

Particle kinds (the `kind` array): FLUID = 0, WALL = 1, LOST = 2 (flagged out this step,
ignored by every kernel, removed at the next sort).
"""
FLUID = 0
WALL = 1
LOST = 2
