"""Prescribed rigid-body motion of a tank in 2-D (x, z) or 3-D (x, y, z).

Units: metres, seconds, radians.  A tank-frame point X maps to the world frame by

    x(t) = R(t) (X - p) + p + s(t),        R(t) = R_z(c) R_y(b) R_x(a),

p the pivot, s(t) the translation and a, b, c the angles about x, y, z (R_x is
applied first).  Each angle is the sum of its sources (:class:`~parsph.motion.RollTable`
or :class:`~parsph.motion.Harmonic`, radians), with rate and acceleration the sums of
theirs; each translation component is a :class:`~parsph.motion.Harmonic` (metres).

Sign conventions
----------------
* About y, the 2-D convention of :mod:`parsph.motion` (the existing "roll"):
  R_y(b) maps (x, z) -> (x cos b - z sin b, x sin b + z cos b), so a positive angle
  raises the +x end.  This is a rotation by -b about +y in the right-hand sense.
* About x and z, right-handed: R_x(a) maps (y, z) -> (y cos a - z sin a, y sin a + z cos a),
  R_z(c) maps (x, y) -> (x cos c - y sin c, x sin c + y cos c).
* 2-D (dim = 2): only "y" rotations and "x", "z" translations; the motion is exactly
  (bit for bit) :class:`~parsph.motion.TankMotion` with roll = the y angle, sway = x,
  heave = z, whose angle it takes and whose arithmetic kernels.rigid repeats.

Velocities and accelerations are the exact time derivatives of the composed motion,
v = R' (X - p) + s', a = R'' (X - p) + s'', with R' and R'' from the product rule and
each factor's dM/dt = omega dM/dtheta, d2M/dt2 = alpha dM/dtheta - omega^2 Q (Q the
rotating 2x2 block of M: the axis' own diagonal 1 does not accelerate).  Per-particle
arithmetic is element-wise on columns (no matmul over particles), so results are
bit-identical however the particles are split between ranks.
"""

from __future__ import annotations

import math

import numpy as np

from .kernels.record import RigidFrame
from .kernels.rigid import place_rows, rotate_rows
from .motion import Harmonic, RollTable, TankMotion

__all__ = ["RigidMotion"]

_AXES = ("x", "y", "z")
_PLANE = {"x": (1, 2), "y": (0, 2), "z": (0, 1)}   # the (i, j) plane each axis turns


def _factor(axis, theta, omega, alpha):
    """(M, dM/dt, d2M/dt2) of the single-axis rotation about ``axis`` (conventions above).

    With G = dM/dtheta: dM/dt = omega G and d2M/dt2 = alpha G - omega^2 Q, Q the rotating
    2x2 block of M (the axis' own entry is constant 1, so its second derivative is 0)."""
    c, s = math.cos(theta), math.sin(theta)
    i, j = _PLANE[axis]
    M, G, Q = np.eye(3), np.zeros((3, 3)), np.zeros((3, 3))
    M[i, i], M[i, j], M[j, i], M[j, j] = c, -s, s, c     # (u, w) -> (u c - w s, u s + w c)
    G[i, i], G[i, j], G[j, i], G[j, j] = -s, -c, c, -s
    Q[i, i], Q[i, j], Q[j, i], Q[j, j] = c, -s, s, c
    return M, omega * G, alpha * G - (omega * omega) * Q


def _sum_angles(sources, t):
    """(theta, omega, alpha) summed over RollTable / Harmonic sources, in list order."""
    th = om = al = 0.0
    for src in sources:
        a, b, c = src.angle(t) if isinstance(src, RollTable) else src.evaluate(t)
        th, om, al = th + a, om + b, al + c
    return th, om, al


class _Planar(TankMotion):
    """TankMotion whose roll is the sum of a list of sources (same formulas, same bits)."""

    def __init__(self, pivot, sources, sway, heave):
        super().__init__(pivot=pivot, sway=sway, heave=heave)
        self.sources = sources

    def angle(self, t):
        return _sum_angles(self.sources, t)


class RigidMotion:
    """Prescribed rigid motion of a tank; see the module docstring for conventions.

    dim : 2 (points (n, 2) as (x, z)) or 3 (points (n, 3) as (x, y, z)).
    pivot : tank-frame centre of rotation, length dim (m).
    rotations : dict axis -> RollTable / Harmonic or a list of them (radians);
        2-D allows "y" only.
    translations : dict axis -> Harmonic (m); 2-D allows "x" and "z" only.
    """

    def __init__(self, dim, pivot, rotations=None, translations=None):
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        self.dim = int(dim)
        p = np.asarray(pivot, dtype=np.float64).ravel()
        if p.shape != (self.dim,) or not np.all(np.isfinite(p)):
            raise ValueError(f"pivot must be {self.dim} finite numbers, got {pivot!r}")
        self.pivot = p
        rot_axes = ("y",) if self.dim == 2 else _AXES
        tr_axes = ("x", "z") if self.dim == 2 else _AXES
        self.rotations = {}
        for axis, srcs in dict(rotations or {}).items():
            if axis not in rot_axes:
                raise ValueError(f"rotation axis {axis!r} not allowed in {self.dim}-D "
                                 f"(allowed: {', '.join(rot_axes)})")
            srcs = list(srcs) if isinstance(srcs, (list, tuple)) else [srcs]
            for src in srcs:
                if not isinstance(src, (RollTable, Harmonic)):
                    raise ValueError(f"rotation source about {axis!r} must be a RollTable "
                                     f"or a Harmonic, got {type(src).__name__}")
            if srcs:
                self.rotations[axis] = srcs
        self.translations = {}
        for axis, h in dict(translations or {}).items():
            if axis not in tr_axes:
                raise ValueError(f"translation axis {axis!r} not allowed in {self.dim}-D "
                                 f"(allowed: {', '.join(tr_axes)})")
            if h is None:
                continue
            if not isinstance(h, Harmonic):
                raise ValueError(f"translation along {axis!r} must be a Harmonic, "
                                 f"got {type(h).__name__}")
            self.translations[axis] = h
        self._axes = ("x", "z") if self.dim == 2 else _AXES    # coordinate columns
        if self.dim == 2:
            self._planar = _Planar(p, self.rotations.get("y", []),
                                   self.translations.get("x"), self.translations.get("z"))

    # ------------------------------------------------------------ scalars
    @property
    def is_moving(self) -> bool:
        """False when there is no rotation source and no translation."""
        return bool(self.rotations or self.translations)

    def angles(self, t):
        """dict axis -> (theta, omega, alpha) (rad, rad/s, rad/s^2), every allowed axis."""
        t = float(t)
        axes = ("y",) if self.dim == 2 else _AXES
        return {ax: _sum_angles(self.rotations.get(ax, []), t) for ax in axes}

    def offset(self, t):
        """(s, s', s''): translation, velocity, acceleration, each a length-dim array."""
        s, sd, sdd = np.zeros(self.dim), np.zeros(self.dim), np.zeros(self.dim)
        for i, ax in enumerate(self._axes):
            h = self.translations.get(ax)
            if h is not None:
                s[i], sd[i], sdd[i] = h.evaluate(float(t))
        return s, sd, sdd

    def _matrices(self, t):
        """(R, R', R'') (3, 3) of the 3-D motion, by the product rule over Z Y X."""
        ang = self.angles(t)
        fac = {ax: _factor(ax, *ang[ax]) for ax in _AXES}
        (Z, Z1, Z2), (Y, Y1, Y2), (X, X1, X2) = fac["z"], fac["y"], fac["x"]
        R = Z @ Y @ X
        R1 = Z1 @ Y @ X + Z @ Y1 @ X + Z @ Y @ X1
        R2 = (Z2 @ Y @ X + Z @ Y2 @ X + Z @ Y @ X2
              + 2.0 * (Z1 @ Y1 @ X + Z1 @ Y @ X1 + Z @ Y1 @ X1))
        return R, R1, R2

    def rotation(self, t):
        """The (dim, dim) rotation matrix R(t)."""
        if self.dim == 2:
            return self._planar.rotation(t)
        return self._matrices(t)[0]

    def angular_velocity(self, t):
        """World-frame angular velocity.

        3-D: the length-3 vector w (rad/s, right-handed) with v = w x (x - p - s) + s';
        note its y part is *minus* the y-angle rate when only y rotates (2-D convention).
        2-D: the scalar rate of the y angle, positive counter-clockwise in the x-z plane
        (raising +x), with v = omega J (x - p - s) + s', J = [[0, -1], [1, 0]].
        """
        if self.dim == 2:
            return float(self.angles(t)["y"][1])
        ang = self.angles(t)
        Z = _factor("z", ang["z"][0], 0.0, 0.0)[0]
        Y = _factor("y", ang["y"][0], 0.0, 0.0)[0]
        # each axis' rate along its axis as rotated by the factors applied after it;
        # the y convention is a right-handed turn about -y
        return (np.array([0.0, 0.0, ang["z"][1]]) + Z @ np.array([0.0, -ang["y"][1], 0.0])
                + Z @ Y @ np.array([ang["x"][1], 0.0, 0.0]))

    # ------------------------------------------------------------ points
    def _points(self, X, name):
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.dim:
            raise ValueError(f"{name} must be an (n, {self.dim}) array, got shape {X.shape}")
        return X

    @staticmethod
    def _apply(M, d, add=None, transpose=False):
        """M d (or M^T d) column by column, element-wise; plus the vector ``add``."""
        k = len(d)
        out = []
        for i in range(k):
            row = [M[j, i] if transpose else M[i, j] for j in range(k)]
            acc = row[0] * d[0]
            for j in range(1, k):
                acc = acc + row[j] * d[j]
            out.append(acc if add is None else acc + add[i])
        return np.stack(out, axis=1)

    def frame(self, t):
        """The motion at time t as the kernels take it (kernels.record.RigidFrame)."""
        t = float(t)
        s, sd, sdd = self.offset(t)
        if self.dim == 2:
            th, om, al = self._planar.angle(t)
            c, sn = math.cos(th), math.sin(th)
            w2 = om * om
            R = np.array([[c, -sn], [sn, c]])
            V = np.array([[0.0, -om], [om, 0.0]])
            A = np.array([[-w2, -al], [al, -w2]])
        else:
            R, V, A = self._matrices(t)
        return RigidFrame(self.pivot, R, V, A, self.pivot + s, sd, sdd)

    def place(self, X, t):
        """(x, v, a), each (n, dim): world positions, velocities and accelerations of the
        tank-frame points X at time t (exact derivatives, never drifting;
        kernels.rigid.place_rows)."""
        X = self._points(X, "X")
        x, v, a = np.empty_like(X), np.empty_like(X), np.empty_like(X)
        place_rows(np.arange(len(X)), X, self.frame(t), True, x, v, a)
        return x, v, a

    def to_tank_frame(self, x, t):
        """Inverse of :meth:`place` for positions: X = R^T (x - p - s) + p."""
        x = self._points(x, "x")
        if self.dim == 2:
            return self._planar.to_tank_frame(x, t)
        R = self._matrices(t)[0]
        s = self.offset(t)[0]
        d = [x[:, i] - self.pivot[i] - s[i] for i in range(3)]
        return self._apply(R, d, self.pivot, transpose=True)

    def rotate_vectors(self, n, t):
        """Tank-frame vectors (e.g. wall normals) to the world frame: R n, (n, dim)."""
        n = self._points(n, "n")
        out = np.empty_like(n)
        rotate_rows(np.arange(len(n)), n, self.frame(t).R, out)
        return out

    def swept_bounds(self, X):
        """(lo, hi), length-dim arrays bounding every world position the tank-frame points
        X can reach: with any rotation, the sphere (3-D) / circle (2-D) about the pivot
        through the farthest point; without, their bounding box; either grown per axis
        by the |amplitude| of that axis's translation.  (The 2-D numbers equal those of
        case_setup.build_grid.)"""
        X = self._points(X, "X")
        lo, hi = X.min(axis=0), X.max(axis=0)
        if not self.is_moving:
            return lo, hi
        if self.rotations:
            r = float(np.sqrt(((X - self.pivot) ** 2).sum(axis=1)).max())
            lo, hi = self.pivot - r, self.pivot + r
        shift = np.array([abs(self.translations[ax].amplitude) if ax in self.translations
                          else 0.0 for ax in self._axes])
        return lo - shift, hi + shift
