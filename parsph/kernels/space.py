"""Vectors of D components inside the kernels (D = 2: x, z; D = 3: x, y, z).

Kernels are written with three scalar components x, y, z; in 2-D, y is the constant 0 and
arrays have the two columns (x, z). The helpers below take D as an argument; every kernel
passes a constant captured when its module's ``build(dim)`` made it, so after inlining the
compiler removes the branches and every y term of a 2-D kernel (a y accumulator that is
never stored is dead code). In 2-D the arithmetic is the two-component arithmetic, term
for term, so 2-D results do not depend on the code also serving 3-D.
"""
import numba

from ..codes import FLUID, WALL


@numba.njit(cache=True, inline="always")
def load(a, i, dim):
    """(x, y, z) of row i of an (n, D) array; y = 0 in 2-D."""
    if dim == 3:
        return a[i, 0], a[i, 1], a[i, 2]
    return a[i, 0], 0.0, a[i, 1]


@numba.njit(cache=True, inline="always")
def store(a, i, x, y, z, dim):
    """Row i of an (n, D) array = (x, y, z) (y dropped in 2-D)."""
    a[i, 0] = x
    if dim == 3:
        a[i, 1] = y
        a[i, 2] = z
    else:
        a[i, 1] = z


@numba.njit(cache=True, inline="always")
def dot(ax, ay, az, bx, by, bz, dim):
    if dim == 3:
        return ax * bx + ay * by + az * bz
    return ax * bx + az * bz


@numba.njit(cache=True, inline="always")
def separation(pos, xi, yi, zi, j, dim):
    """(dx, dy, dz, r^2) of r_i - r_j, the neighbour-pair prologue of every pair loop."""
    xj, yj, zj = load(pos, j, dim)
    dx = xi - xj
    dy = yi - yj
    dz = zi - zj
    return dx, dy, dz, dot(dx, dy, dz, dx, dy, dz, dim)


@numba.njit(cache=True, inline="always")
def apply_matrix(m, i, x, y, z, dim):
    """The row-major D x D matrix in row i of m (n, D*D) times (x, y, z)."""
    if dim == 3:
        return (m[i, 0] * x + m[i, 1] * y + m[i, 2] * z,
                m[i, 3] * x + m[i, 4] * y + m[i, 5] * z,
                m[i, 6] * x + m[i, 7] * y + m[i, 8] * z)
    return m[i, 0] * x + m[i, 1] * z, 0.0, m[i, 2] * x + m[i, 3] * z


# which neighbours a pair loop takes (the `accept` argument of `pair`)
FLUID_OR_WALL = 0
FLUID_ONLY = 1
WALL_ONLY = 2


@numba.njit(cache=True, inline="always")
def pair(pos, kind, nb_index, k, xi, yi, zi, support2, accept, dim):
    """The neighbour-pair prologue of the pair loops, for entry k of i's neighbour list:
    (accepted, j, dx, dy, dz, r^2) with r_i - r_j = (dx, dy, dz); not accepted when the
    neighbour is not of the accepted kind (FLUID_OR_WALL, FLUID_ONLY, WALL_ONLY), lies
    beyond the support (r^2 > support2) or on top of i (r^2 < 1e-18).

    j stays the unsigned integer of the neighbour list (uint32, and k the uint64 of its
    row starts): numba corrects every array index of a signed type for negative values,
    a compare and select per access, which cost 15 % of the 3-D fluid interaction."""
    j = nb_index[k]
    kj = kind[j]
    if accept == FLUID_ONLY:
        wanted = kj == FLUID
    elif accept == WALL_ONLY:
        wanted = kj == WALL
    else:
        wanted = kj == FLUID or kj == WALL
    if not wanted:
        return False, j, 0.0, 0.0, 0.0, 0.0
    dx, dy, dz, r2 = separation(pos, xi, yi, zi, j, dim)
    return r2 <= support2 and r2 >= 1e-18, j, dx, dy, dz, r2


@numba.njit(cache=True, inline="always")
def particle_volume(mass, rho, kind, j, with_walls):
    """V_j = m_j / rho_j of a fluid particle, and of a wall particle when `with_walls`
    (its dummy density); 0 for any other [m^D]. The pair loops form it once per
    particle, in a prologue, instead of dividing once per pair."""
    kj = kind[j]
    if kj == FLUID or (with_walls and kj == WALL):
        return mass[j] / rho[j]
    return 0.0
