"""The sensor model of a pressure probe (docs/theory.md §11.1): where a probe samples the
pressure field and how it averages it in space (over a sensor's circular face on the wall)
and in time (over a moving window, as a sensor's acquisition integrates).

Space. A probe with `diameter` D > 0 stands for a flush-mounted sensor whose face is the
disc of diameter D on the tank wall, centred on the probe point. Its reading is the mean
pressure over the face,

    p_face = (1 / A) \\int_face p dA  ~  sum_i w_i p(x_i),

from interpolated values at quadrature points x_i of the disc (in 2-D, where the field
does not vary across the breadth, the disc's chords weight the line across it:
w(s) ~ sqrt(1 - s^2), Gauss-Chebyshev of the second kind; in 3-D a polar rule, Gauss-
Legendre in r^2 times equal angles). A point of the face where the interpolation finds
no liquid (kernel sum below 0.5) carries no load: it counts as 0 Pa. `offset_h` moves the
sampled points (of the face, or the single point) `offset_h` h into the fluid along the
wall's inward normal, as codes that read the probe away from the wall do.

Time. A probe with `window` W > 0 reports the mean of its value over the last W seconds,

    p_W(t) = (1 / W) \\int_{t-W}^{t} p dt',

integrated over every time step by the midpoint rule (the probe is evaluated at the state
of each step's corrector stage, t^n + dt/2) and dry samples counting 0 Pa. Until t = W the
mean is over the time since t = 0. The running integrals and their recent history are part
of the checkpoint, so a restarted run reports the same bits.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .derivation import lattice_extent
from .schema import Case, CaseError, case_dim

#: quadrature points per dp across the face (the interpolated field is smooth on the
#: scale of h = 2 dp; the extra points follow a free surface crossing the face)
POINTS_PER_DP = 2
#: a probe with a face or an offset must lie within this many dp of a tank wall
ON_WALL_DP = 1.0


@dataclass(frozen=True)
class ProbeFace:
    """Where one probe samples: tank-frame points (k x D), their weights (sum 1) and
    whether wall particles enter the interpolation."""
    points: np.ndarray
    weights: np.ndarray
    include_walls: bool


def chord_rule(n):
    """Nodes s_i in (-1, 1) and weights (sum 1) of the mean over a disc of radius 1 of a
    function of one coordinate: weight sqrt(1 - s^2) (Gauss-Chebyshev of the second
    kind, exact for polynomials of degree 2n - 1)."""
    theta = np.arange(1, n + 1) * math.pi / (n + 1)
    w = np.sin(theta) ** 2
    return np.cos(theta), w / w.sum()


def disc_rule(n_r, n_theta):
    """Points (u, v) in the unit disc and weights (sum 1) of the mean over it: Gauss-
    Legendre in r^2 (n_r nodes) times n_theta equal angles (exact for polynomials of
    degree 2 n_r - 1 in r^2 times trigonometric polynomials of degree < n_theta)."""
    x, w = np.polynomial.legendre.leggauss(n_r)
    r = np.sqrt(0.5 * (x + 1.0))
    theta = 2.0 * math.pi * (np.arange(n_theta) + 0.5) / n_theta
    u = (r[:, None] * np.cos(theta)[None, :]).ravel()
    v = (r[:, None] * np.sin(theta)[None, :]).ravel()
    weights = np.repeat(0.5 * w, n_theta) / n_theta
    return np.column_stack([u, v]), weights


def nearest_wall(case: Case, point):
    """(distance, inward unit normal, tangent unit vectors) of the tank wall surface
    nearest to a tank-frame point (x, z) or (x, y, z). Tank walls only: the lid of an open
    tank and obstacles are not candidates."""
    tk = case.tank
    dim = case_dim(case)
    p = np.asarray(point, dtype=np.float64)
    axes = np.eye(dim)
    candidates = []   # (distance, inward normal, tangents)
    if tk.shape in ("rectangular", "box"):
        ext = lattice_extent(case)
        lo = [tk.x_left] + ([tk.y_front] if dim == 3 else []) + [0.0]
        hi = [a + e for a, e in zip(lo, ext)]
        for a in range(dim):
            others = [axes[b] for b in range(dim) if b != a]
            candidates.append((abs(p[a] - lo[a]), axes[a], others))
            if a < dim - 1 or tk.closed_top:
                candidates.append((abs(hi[a] - p[a]), -axes[a], others))
    else:
        cx, cz = tk.centre
        rx, rz = p[0] - cx, p[-1] - cz
        r = math.hypot(rx, rz)
        if r == 0.0:
            raise CaseError("the tank centre has no nearest wall point")
        inward = np.zeros(dim)
        inward[0], inward[-1] = -rx / r, -rz / r
        along = np.zeros(dim)
        along[0], along[-1] = -inward[-1], inward[0]
        candidates.append((abs(tk.radius - r), inward, [along] + ([axes[1]] if dim == 3
                                                                  else [])))
        if dim == 3:   # the cylinder's end walls
            y_lo, y_hi = tk.y_front, tk.y_front + lattice_extent(case)[0]
            for dist, n in ((abs(p[1] - y_lo), axes[1]), (abs(y_hi - p[1]), -axes[1])):
                candidates.append((dist, n, [axes[0], axes[2]]))
    return min(candidates, key=lambda c: c[0])


def probe_face(case: Case, index: int, h: float) -> ProbeFace:
    """The sampling points and weights of probe `index` (CaseError naming the probe if a
    face or an offset is asked of a probe that is not on a tank wall)."""
    pr = case.probes[index]
    dim = case_dim(case)
    dp = case.particles.dp
    centre = np.array([pr.x, pr.y, pr.z] if dim == 3 else [pr.x, pr.z])
    include_walls = not pr.fluid_only
    if pr.diameter == 0.0 and pr.offset_h == 0.0:
        return ProbeFace(centre[None, :], np.ones(1), include_walls)
    dist, normal, tangents = nearest_wall(case, centre)
    if dist > ON_WALL_DP * dp:
        raise CaseError(f"probes[{index}] ({pr.name}): diameter and offset_h need the probe "
                        f"on a tank wall, but the nearest wall surface is {dist:.4g} m away "
                        f"(more than particles.dp = {dp:g} m)")
    centre = centre - dist * normal + pr.offset_h * h * normal
    if pr.diameter == 0.0:
        return ProbeFace(centre[None, :], np.ones(1), include_walls)
    radius = 0.5 * pr.diameter
    if dim == 2:
        s, w = chord_rule(max(2, math.ceil(POINTS_PER_DP * pr.diameter / dp) + 1))
        pts = centre[None, :] + radius * s[:, None] * tangents[0][None, :]
    else:
        n_r = max(2, math.ceil(POINTS_PER_DP * radius / dp) + 1)
        n_theta = max(8, math.ceil(POINTS_PER_DP * math.pi * pr.diameter / dp))
        uv, w = disc_rule(n_r, n_theta)
        pts = (centre[None, :] + radius * uv[:, :1] * tangents[0][None, :]
               + radius * uv[:, 1:] * tangents[1][None, :])
    return ProbeFace(np.ascontiguousarray(pts), w, include_walls)


def probe_faces(case: Case, h: float) -> list[ProbeFace]:
    return [probe_face(case, i, h) for i in range(len(case.probes))]


def face_value(values, weights):
    """A face's reading from the interpolated pressures at its points (NaN where dry):
    the weighted mean with dry points at 0 Pa; NaN if the whole face is dry."""
    wet = ~np.isnan(values)
    if not wet.any():
        return math.nan
    return float(np.sum(np.where(wet, values, 0.0) * weights))


class MovingWindows:
    """The moving-window means of the probes with `window` > 0: running integrals of each
    probe's value and of its wet time, with the history of their values at the end of each
    step that the longest window still reaches."""

    def __init__(self, names, windows, t_start=0.0):
        self.names = list(names)
        self.windows = np.asarray(windows, dtype=np.float64)
        m = len(self.names)
        # rows: [t, integral_1..m, wet_time_1..m]
        self.rows = [[float(t_start)] + [0.0] * (2 * m)]

    def add(self, t0, dt, values):
        """Integrate one step [t0, t0 + dt] with the probes' values at its midpoint (NaN:
        dry, 0 Pa)."""
        last = self.rows[-1]
        m = len(self.names)
        row = [float(t0 + dt)]
        for j in range(m):
            v = values[j]
            row.append(last[1 + j] + (0.0 if math.isnan(v) else float(v) * dt))
        for j in range(m):
            row.append(last[1 + m + j] + (0.0 if math.isnan(values[j]) else dt))
        self.rows.append(row)
        horizon = row[0] - float(self.windows.max())
        while len(self.rows) > 2 and self.rows[1][0] <= horizon:
            del self.rows[0]

    def _at(self, t, col):
        """The running integral in column `col` at time t (linear between step ends)."""
        rows = self.rows
        if t <= rows[0][0]:
            return rows[0][col]
        for a, b in zip(rows[:-1], rows[1:]):
            if t <= b[0]:
                return a[col] + (b[col] - a[col]) * (t - a[0]) / (b[0] - a[0])
        return rows[-1][col]

    def means(self):
        """Each probe's mean over its window ending at the last step (NaN if the probe was
        dry all along it)."""
        m = len(self.names)
        now = self.rows[-1]
        out = []
        for j, w in enumerate(self.windows):
            start = max(now[0] - w, self.rows[0][0])
            span = now[0] - start
            wet = now[1 + m + j] - self._at(start, 1 + m + j)
            if span <= 0.0 or wet <= 0.0:
                out.append(math.nan)
            else:
                out.append((now[1 + j] - self._at(start, 1 + j)) / span)
        return out

    def state(self):
        """A JSON-able copy for the checkpoint (floats survive JSON bit for bit)."""
        return {"names": self.names, "windows": [float(w) for w in self.windows],
                "rows": [list(r) for r in self.rows]}

    def restore(self, state):
        if state["names"] != self.names or state["windows"] != [float(w) for w in
                                                                self.windows]:
            raise ValueError(f"the checkpoint's windowed probes {state['names']} "
                             f"({state['windows']} s) are not the case's {self.names}")
        self.rows = [[float(x) for x in r] for r in state["rows"]]
