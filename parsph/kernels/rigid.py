"""Placement of tank-frame points by a prescribed rigid motion (docs/theory.md §9.4, §13.3).

A tank-frame point X (columns x, z in 2-D; x, y, z in 3-D) of a tank turning about the
pivot p and translated by s(t) is, in the world frame [m, m/s, m/s^2],

    x = R d + (p + s),          d = X - p,
    3-D:  v = R' d + s',        a = R'' d + s''          (R', R'' the time derivatives)
    2-D:  v = omega J e + s',   a = (alpha J - omega^2) e + s'',   e = R d,  J = [[0, -1], [1, 0]]

(parsph.rigid_motion builds R, R', R'' by the product rule; in 2-D omega J and
alpha J - omega^2 I are given as the matrices `vel_matrix` and `acc_matrix`, and the
velocity uses only the off-diagonal entries of omega J, whose diagonal is zero). Each
component is summed left to right, products first, with no fused multiply-add: the
same bits as the element-wise column arithmetic of parsph.motion.TankMotion in 2-D and
of RigidMotion in 3-D, for any subset of rows (any rank count). Wall normals turn by R.
"""
import numba
from numba import prange


@numba.njit(cache=True, inline="always")
def _times(M, d0, d1, d2, dim):
    """M d for the D x D matrix M, each row's products summed left to right."""
    if dim == 3:
        return (M[0, 0] * d0 + M[0, 1] * d1 + M[0, 2] * d2,
                M[1, 0] * d0 + M[1, 1] * d1 + M[1, 2] * d2,
                M[2, 0] * d0 + M[2, 1] * d1 + M[2, 2] * d2)
    return M[0, 0] * d0 + M[0, 1] * d1, M[1, 0] * d0 + M[1, 1] * d1, 0.0


@numba.njit(parallel=True, cache=True)
def place_rows(rows, X, frame, with_acc, x, v, a):
    """x[k], v[k] and a[k] (or a[k] = 0 without `with_acc`) of the tank-frame points
    X[k] for every k in `rows`, by the rigid motion `frame` (kernels.record.RigidFrame; equations in
    the module docstring)."""
    dim = X.shape[1]
    pivot = frame.pivot
    R = frame.R
    V = frame.vel_matrix
    A = frame.acc_matrix
    shift = frame.shift
    vel_shift = frame.vel_shift
    acc_shift = frame.acc_shift
    for k in prange(rows.shape[0]):
        i = rows[k]
        d0 = X[i, 0] - pivot[0]
        d1 = X[i, 1] - pivot[1]
        d2 = X[i, 2] - pivot[2] if dim == 3 else 0.0
        e0, e1, e2 = _times(R, d0, d1, d2, dim)
        if dim == 3:
            v0, v1, v2 = _times(V, d0, d1, d2, dim)
            a0, a1, a2 = _times(A, d0, d1, d2, dim)
        else:
            v0, v1, v2 = V[0, 1] * e1, V[1, 0] * e0, 0.0
            a0, a1, a2 = _times(A, e0, e1, e2, dim)
        x[i, 0] = e0 + shift[0]
        x[i, 1] = e1 + shift[1]
        v[i, 0] = v0 + vel_shift[0]
        v[i, 1] = v1 + vel_shift[1]
        if with_acc:
            a[i, 0] = a0 + acc_shift[0]
            a[i, 1] = a1 + acc_shift[1]
        else:
            a[i, 0] = 0.0
            a[i, 1] = 0.0
        if dim == 3:
            x[i, 2] = e2 + shift[2]
            v[i, 2] = v2 + vel_shift[2]
            a[i, 2] = a2 + acc_shift[2] if with_acc else 0.0


@numba.njit(parallel=True, cache=True)
def rotate_rows(rows, N, R, out):
    """out[k] = R N[k] for every k in `rows` (tank-frame vectors, e.g. wall normals, to
    the world frame)."""
    dim = N.shape[1]
    for k in prange(rows.shape[0]):
        i = rows[k]
        n0, n1, n2 = _times(R, N[i, 0], N[i, 1], N[i, 2] if dim == 3 else 0.0, dim)
        out[i, 0] = n0
        out[i, 1] = n1
        if dim == 3:
            out[i, 2] = n2


@numba.njit(parallel=True, cache=True)
def copy_rows(rows, src, dst):
    """dst[k] = src[k] for every k in `rows` (a tank that does not move)."""
    for k in prange(rows.shape[0]):
        i = rows[k]
        for c in range(src.shape[1]):
            dst[i, c] = src[i, c]
