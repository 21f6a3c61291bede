"""Numba kernels: plain functions over structure-of-arrays, no classes, no I/O, no MPI.

Every kernel is written once for both dimensions: a module's ``build(dim)`` returns its
kernels compiled for D = 2 (columns x, z) or D = 3 (columns x, y, z), the dimension being
a constant of the compiled code (parsph.kernels.space). The integer codes they compare
against are in parsph.codes.
"""
