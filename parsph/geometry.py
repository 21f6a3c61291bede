"""Particle generation for 2-D (x-z) tanks, in the TANK frame (x right, z up).

Units: metres, seconds, kilograms (SI); angles in radians.

Every particle stands for one dp x dp lattice cell, so a particle centre
sits half a spacing away from the physical surface it lines.  All functions
take plain numbers / numpy arrays and return float64 arrays; bad parameters
raise ``ValueError`` naming the offending quantity.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "rectangular_tank_walls",
    "circular_tank_walls",
    "fill_rectangle",
    "fill_circle",
    "hydrostatic_density",
    "standing_wave_omega",
    "standing_wave_velocity",
]

# Relative tolerance (in units of dp) used for every lattice cut-off test.
_TOL = 1e-9


# --------------------------------------------------------------------------- #
# parameter checks
# --------------------------------------------------------------------------- #
def _positive(name: str, value) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value}")
    return v


def _finite(name: str, value) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value}")
    return v


def _layers(value) -> int:
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"layers must be an integer >= 1, got {value!r}") from None
    if n != value or n < 1:
        raise ValueError(f"layers must be an integer >= 1, got {value!r}")
    return n


def _ordered(lo_name: str, lo, hi_name: str, hi) -> tuple[float, float]:
    lo, hi = _finite(lo_name, lo), _finite(hi_name, hi)
    if not hi > lo:
        raise ValueError(f"{hi_name} must be > {lo_name}, got {hi_name}={hi}, {lo_name}={lo}")
    return lo, hi


def _count(length: float, dp: float) -> int:
    """Number of cell centres (i + 1/2) dp lying strictly below ``length``.

    A centre counts only if it is below ``length - 1e-9 dp`` so that round-off
    in ``length / dp`` (e.g. 0.9 / 0.004) never adds or drops a column.
    """
    n = math.ceil(length / dp - 0.5 - _TOL)
    return max(n, 0)


def _centres(start: float, length: float, dp: float) -> np.ndarray:
    """Lattice coordinates start + (i + 1/2) dp strictly inside [start, start+length)."""
    return start + (np.arange(_count(length, dp)) + 0.5) * dp


def _offsets(n: int, dp: float) -> np.ndarray:
    """(i + 1/2) dp for i = 0 .. n-1: the wall layers' distances outside their wall, and
    the half rows of a lattice symmetric about an axis."""
    return (np.arange(n) + 0.5) * dp


def _grid(xs: np.ndarray, zs: np.ndarray) -> np.ndarray:
    """All (x, z) pairs, z varying slowest (row by row), as an (n, 2) array."""
    X, Z = np.meshgrid(xs, zs, indexing="xy")
    return np.column_stack([X.ravel(), Z.ravel()]).astype(np.float64)


# --------------------------------------------------------------------------- #
# walls
# --------------------------------------------------------------------------- #
def rectangular_tank_walls(x_left, x_right, z_bottom, z_top, dp, layers, closed_top=True):
    """Dummy wall particles around the interior rectangle [x_left, x_right] x [z_bottom, z_top].

    Parameters (metres unless stated)
    ----------
    x_left, x_right, z_bottom, z_top : interior (fluid-side) wall surfaces.
    dp : particle spacing (> 0).
    layers : number of wall layers (integer >= 1).
    closed_top : add a lid of ``layers`` layers above z_top and the two top
        corner blocks; otherwise the side walls stop at z_top.

    Layout: layer k (k = 0 .. layers-1) lies (k + 1/2) dp outside its wall;
    along a wall the particles are spaced dp starting half a spacing from
    the wall's start corner (bottom/lid: x = x_left + (i + 1/2) dp < x_right;
    sides: z = z_bottom + (j + 1/2) dp < z_top).  The layers x layers corner
    blocks continue both walls' lattices.  If the interior width/height is
    not a multiple of dp, the gap between the last along-wall particle and
    the far corner block is between dp/2 and 3 dp/2 instead of dp.

    Returns
    -------
    pos : (n, 2) float64 positions, ordered bottom, left, right, lid, then
        corner blocks bottom-left, bottom-right, top-left, top-right.
    normal : (n, 2) float64 unit vectors pointing into the interior:
        (clamp(X) - X) / |clamp(X) - X| with clamp the projection onto the
        closed interior rectangle (wall-normal on the sides, diagonal in the
        corners).
    """
    x_left, x_right = _ordered("x_left", x_left, "x_right", x_right)
    z_bottom, z_top = _ordered("z_bottom", z_bottom, "z_top", z_top)
    dp = _positive("dp", dp)
    nl = _layers(layers)

    width, height = x_right - x_left, z_top - z_bottom
    xs = _centres(x_left, width, dp)          # along bottom / lid
    zs = _centres(z_bottom, height, dp)       # along the side walls
    off = _offsets(nl, dp)                    # outward offsets of the layers

    blocks = [
        _grid(xs, z_bottom - off),            # bottom
        _grid(x_left - off, zs),              # left
        _grid(x_right + off, zs),             # right
    ]
    if closed_top:
        blocks.append(_grid(xs, z_top + off))  # lid
    blocks.append(_grid(x_left - off, z_bottom - off))   # bottom-left corner
    blocks.append(_grid(x_right + off, z_bottom - off))  # bottom-right corner
    if closed_top:
        blocks.append(_grid(x_left - off, z_top + off))   # top-left corner
        blocks.append(_grid(x_right + off, z_top + off))  # top-right corner

    pos = np.ascontiguousarray(np.concatenate(blocks, axis=0), dtype=np.float64)
    clamped = np.column_stack([
        np.clip(pos[:, 0], x_left, x_right),
        np.clip(pos[:, 1], z_bottom, z_top),
    ])
    d = clamped - pos
    normal = d / np.linalg.norm(d, axis=1)[:, None]
    return pos, np.ascontiguousarray(normal, dtype=np.float64)


def circular_tank_walls(centre_x, centre_z, radius, dp, layers):
    """Dummy wall particles around a circular tank of inner radius ``radius``.

    Ring k (k = 0 .. layers-1) has radius r_k = radius + (k + 1/2) dp and
    n_k = max(3, round(2 pi r_k / dp)) equally spaced particles at angles
    2 pi (i + o_k) / n_k, o_k = 1/2 for odd k (interleaving layers), else 0.

    Returns pos (n, 2) and normal (n, 2) float64, the normal being the unit
    vector from the particle towards the centre.  Ordered ring by ring,
    anticlockwise from angle 0.
    """
    cx, cz = _finite("centre_x", centre_x), _finite("centre_z", centre_z)
    radius = _positive("radius", radius)
    dp = _positive("dp", dp)
    nl = _layers(layers)

    rings = [wall_ring(cx, cz, radius, dp, k) for k in range(nl)]
    return (np.concatenate([pos for pos, _ in rings]).astype(np.float64),
            np.concatenate([nrm for _, nrm in rings]).astype(np.float64))


def wall_ring(cx: float, cz: float, radius: float, dp: float, k: int):
    """(pos, normal), (n_k, 2) each, of ring k of ``circular_tank_walls`` (its rule; the
    parameters already checked there): also what parsph.hull takes the outermost ring
    from, without the rings inside it."""
    r = radius + (k + 0.5) * dp
    n = max(3, int(round(2.0 * math.pi * r / dp)))
    phi = 2.0 * math.pi * (np.arange(n) + (0.5 if k % 2 else 0.0)) / n
    c, s = np.cos(phi), np.sin(phi)
    return np.column_stack([cx + r * c, cz + r * s]), np.column_stack([-c, -s])


# --------------------------------------------------------------------------- #
# fluid
# --------------------------------------------------------------------------- #
def fill_rectangle(x0, x1, z0, z1, dp):
    """Fluid lattice (x0 + (i + 1/2) dp, z0 + (j + 1/2) dp) with x < x1, z < z1.

    Centres must be strictly inside (tolerance 1e-9 dp against round-off, so
    e.g. a 0.9 m span at dp = 0.004 m gives exactly 225 columns).  Returns
    (n, 2) float64, rows of constant z from the bottom up.
    """
    x0, x1 = _ordered("x0", x0, "x1", x1)
    z0, z1 = _ordered("z0", z0, "z1", z1)
    dp = _positive("dp", dp)
    return _grid(_centres(x0, x1 - x0, dp), _centres(z0, z1 - z0, dp))


def fill_circle(centre_x, centre_z, radius, dp, z_fill):
    """Fluid lattice inside a circular tank filled up to the level ``z_fill``.

    Lattice: x = centre_x +- (i + 1/2) dp, z = (centre_z - radius) + (j + 1/2) dp
    (symmetric about the vertical axis, cells resting on the lowest point).
    Kept: |X - c| <= radius - dp/2 (+ 1e-9 dp) and z < z_fill (- 1e-9 dp);
    ``z_fill`` is an absolute tank-frame level.  Returns (n, 2) float64
    (possibly empty).
    """
    cx, cz = _finite("centre_x", centre_x), _finite("centre_z", centre_z)
    radius = _positive("radius", radius)
    dp = _positive("dp", dp)
    z_fill = _finite("z_fill", z_fill)
    if radius <= 0.5 * dp:
        raise ValueError(f"radius must be > dp/2, got radius={radius}, dp={dp}")

    r_in = radius - 0.5 * dp + _TOL * dp
    n_half = _count(radius, dp)                     # |x - cx| < radius
    half = (np.arange(n_half) + 0.5) * dp
    xs = np.concatenate([cx - half[::-1], cx + half])
    top = min(z_fill, cz + radius) - (cz - radius)   # fill height above lowest point
    zs = _centres(cz - radius, top, dp) if top > 0 else np.empty(0)
    pts = _grid(xs, zs)
    keep = np.hypot(pts[:, 0] - cx, pts[:, 1] - cz) <= r_in
    return np.ascontiguousarray(pts[keep])


def hydrostatic_density(z, z_surface, rho0, g, B, gamma):
    """Density giving the hydrostatic pressure rho0 g (z_surface - z) under Tait's EOS.

    rho = rho0 (1 + rho0 g (z_surface - z) / B) ** (1 / gamma), the inverse
    of p = B ((rho / rho0) ** gamma - 1).  ``z`` (m) may be an array; ``g`` is
    the gravity magnitude (m/s^2, > 0); ``B`` (Pa) the EOS stiffness.
    Note the pressure uses the reference density rho0, not the local one.
    """
    z_surface = _finite("z_surface", z_surface)
    rho0 = _positive("rho0", rho0)
    g = _positive("g", g)
    B = _positive("B", B)
    gamma = _positive("gamma", gamma)
    base = 1.0 + rho0 * g * (z_surface - np.asarray(z, dtype=np.float64)) / B
    if np.any(base <= 0.0):
        raise ValueError("z too far above z_surface: hydrostatic pressure below -B "
                         "(negative Tait base)")
    return rho0 * base ** (1.0 / gamma)


# --------------------------------------------------------------------------- #
# standing wave (linear theory)
# --------------------------------------------------------------------------- #
def _wave_k(length: float) -> float:
    # The benchmark takes the wavelength equal to the tank length:
    # lambda = L, k = 2 pi / L (k = pi for L = 2).
    return 2.0 * math.pi / length


def standing_wave_omega(length, depth, g):
    """Angular frequency (rad/s) of the linear standing wave, omega = sqrt(g k tanh(k H)).

    k = 2 pi / length (wavelength equal to the tank length, as in the
    benchmark: L = 2 m gives k = pi), H = ``depth`` (m), g = |gravity| (m/s^2).
    """
    length = _positive("length", length)
    depth = _positive("depth", depth)
    g = _positive("g", g)
    k = _wave_k(length)
    return math.sqrt(g * k * math.tanh(k * depth))


def standing_wave_velocity(pos, length, depth, epsilon, g):
    """Initial velocity (m/s) of the linear standing wave in a tank x in [0, length].

    Bottom at z = 0, still free surface at z = depth; y = z - depth is
    measured from the free surface.  With k = 2 pi / length, H = depth,
    omega = sqrt(g k tanh kH) and K = epsilon g H k / (2 omega cosh kH):

        u =  K sin(k x) cosh(k (H + y))
        v = -K cos(k x) sinh(k (H + y))

    (divergence-free, u = 0 on the side walls x = 0 and x = length, v = 0 on
    the bottom).  ``epsilon`` is the dimensionless wave steepness parameter
    given by the benchmark (0.1 there).  ``pos`` is (n, 2); returns (n, 2).
    """
    length = _positive("length", length)
    depth = _positive("depth", depth)
    epsilon = _finite("epsilon", epsilon)
    g = _positive("g", g)
    pos = np.asarray(pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ValueError(f"pos must have shape (n, 2), got {pos.shape}")
    k = _wave_k(length)
    omega = standing_wave_omega(length, depth, g)
    K = epsilon * g * depth * k / (2.0 * omega * math.cosh(k * depth))
    x = pos[:, 0]
    h = pos[:, 1]  # = H + y with y = z - depth
    vel = np.empty_like(pos)
    vel[:, 0] = K * np.sin(k * x) * np.cosh(k * h)
    vel[:, 1] = -K * np.cos(k * x) * np.sinh(k * h)
    return vel
