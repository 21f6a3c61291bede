"""Prescribed rigid motion of a 2-D (x-z) tank.

Units: metres, seconds, radians (unless a name ends in ``_deg``).

The tank frame X maps to the world frame x by

    x = R(theta(t)) (X - p) + p + s(t),
    R(theta) = [[cos theta, -sin theta], [sin theta, cos theta]],

with p the pivot and s(t) = (sway(t), heave(t)).  Positive theta is
counter-clockwise in the x-z plane, i.e. it raises the right wall.  The two
frames coincide at t = 0 when theta(0) = 0 and s(0) = 0.

theta(t) is the sum of an optional tabulated roll (:class:`RollTable`) and an
optional harmonic roll (:class:`Harmonic`); sway and heave are optional
harmonics.  Everything is evaluated directly from t (no internal state), so
positions never drift however many times they are requested.
"""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np

from .config import read_utf8
from .exactsum import exact_sum

__all__ = ["RollTable", "Harmonic", "TankMotion"]

_SPLIT = re.compile(r"[\s;,]+")


def _finite(name, value) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value}")
    return v


def _positive(name, value) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value}")
    return v


def _scalar_or_array(t):
    """Return (float64 array, was_scalar)."""
    arr = np.asarray(t, dtype=np.float64)
    return arr, arr.ndim == 0


def _out(x, scalar):
    return float(x) if scalar else x


def _whitespace_table(text):
    """The (rows, 2) table of a well-formed whitespace-separated file with '#' comments,
    parsed at numpy's speed (a measured table has ~10^5 rows); None for anything else,
    which the line-by-line reader then parses or rejects with the offending line."""
    try:
        with warnings.catch_warnings():
            # a table without data rows (empty, only comments) is reported by the
            # line-by-line reader as one error; numpy's warning would come first
            warnings.filterwarnings("ignore", ".*input contained no data", UserWarning)
            table = np.loadtxt(text.splitlines(), comments="#", ndmin=2)
    except ValueError:
        return None
    if table.ndim != 2 or table.shape[1] != 2 or table.shape[0] < 2 \
            or not np.all(np.isfinite(table)) or np.any(np.diff(table[:, 0]) <= 0.0):
        return None
    return table


# --------------------------------------------------------------------------- #
# tabulated roll
# --------------------------------------------------------------------------- #
class RollTable:
    """Roll angle theta(t) given by a table of (time [s], angle [deg]).

    theta(t) is the linear interpolation of the table (``np.interp``); before
    the first time it is the first angle.  After the last time:

    * ``after_end="hold"``: the last angle;
    * ``after_end="fit"``: the least-squares sine
      theta_fit(t) = A sin(omega t + phi) + c fitted to the rows with
      t >= ``fit_from`` (see :meth:`fit`).  The join at the table's end is
      not smoothed (the jump is the fit residual there).

    Angular velocity and acceleration are *centred differences of the
    interpolated angle* with step delta = ``derivative_step`` (s):

        omega(t) = (theta(t+delta) - theta(t-delta)) / (2 delta)
        alpha(t) = (theta(t+delta) - 2 theta(t) + theta(t-delta)) / delta**2

    Why: the piecewise-linear interpolant has a piecewise-constant first
    derivative and a second derivative that is zero almost everywhere and a
    Dirac comb at the nodes, i.e. no usable alpha.  The centred difference
    equals the interpolant's derivative averaged over [t-delta, t+delta]
    (a smoothing over 2 delta), and delta larger than the table step also
    damps the round-off noise of the tabulated digits.  Because omega is the
    exact derivative of a moving average of theta, integrating it in time
    still returns theta to within O(delta^2 theta'').

    Fit attributes (fitted on first use when ``after_end="fit"``, ``None`` with "hold";
    radians, rad/s):
    ``fit_amplitude`` (A >= 0), ``fit_omega``, ``fit_phase`` (in (-pi, pi]),
    ``fit_offset`` (c), ``fit_rms`` (rms residual over the fitted rows).
    """

    def __init__(self, times, angles_deg, after_end="hold", fit_from=1.0,
                 derivative_step=1e-3):
        t = np.asarray(times, dtype=np.float64).ravel()
        a = np.asarray(angles_deg, dtype=np.float64).ravel()
        if t.size != a.size:
            raise ValueError(f"times and angles_deg must have the same length, "
                             f"got {t.size} and {a.size}")
        if t.size < 2:
            raise ValueError(f"roll table must have at least 2 rows, got {t.size}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
            raise ValueError("roll table times and angles must be finite")
        bad = np.nonzero(np.diff(t) <= 0.0)[0]
        if bad.size:
            i = int(bad[0]) + 1
            raise ValueError(f"roll table times must be strictly increasing: "
                             f"row {i} has t={t[i]} after t={t[i - 1]}")
        if after_end not in ("hold", "fit"):
            raise ValueError(f"after_end must be 'hold' or 'fit', got {after_end!r}")
        self.times = t
        self.angles = np.deg2rad(a)            # radians
        self.after_end = after_end
        self.fit_from = _finite("fit_from", fit_from)
        self.derivative_step = _positive("derivative_step", derivative_step)
        self._fitted = None       # (A, omega, phi, c, rms) once fitted
        if after_end == "fit":
            # the fit itself waits until it is needed (a time past the table's end, or
            # a fit_* attribute): runs that end inside the table never pay for it
            self._fit_rows()

    def _fit_rows(self):
        sel = self.times >= self.fit_from
        if int(sel.sum()) < 8:
            raise ValueError(f"fit_from={self.fit_from} leaves {int(sel.sum())} table rows; "
                             f"need at least 8 for the sine fit")
        return self.times[sel], self.angles[sel]

    def _fit_attribute(self, index):
        if self._fitted is None and self.after_end == "fit":
            self.fit()
        return None if self._fitted is None else self._fitted[index]

    fit_amplitude = property(lambda self: self._fit_attribute(0), doc="A >= 0 (rad)")
    fit_omega = property(lambda self: self._fit_attribute(1), doc="omega (rad/s)")
    fit_phase = property(lambda self: self._fit_attribute(2), doc="phi in (-pi, pi]")
    fit_offset = property(lambda self: self._fit_attribute(3), doc="c (rad)")
    fit_rms = property(lambda self: self._fit_attribute(4),
                       doc="rms residual over the fitted rows (rad)")

    # ------------------------------------------------------------------ io
    @classmethod
    def from_file(cls, path, after_end="hold", fit_from=1.0, derivative_step=1e-3):
        """Read a two-column text table: time [s], angle [deg].

        Blank lines and lines starting with '#' are skipped; columns may be
        separated by tabs, spaces, ';' or ','.  Raises ValueError naming the
        file and the (1-based) line for malformed rows or non-increasing times.
        """
        path = Path(path)
        text = read_utf8(path)      # CaseError (a ValueError) naming the file
        table = _whitespace_table(text)
        if table is not None:
            return cls(table[:, 0], table[:, 1], after_end=after_end, fit_from=fit_from,
                       derivative_step=derivative_step)
        times, angles, lines = [], [], []
        for lineno, line in enumerate(text.splitlines(), start=1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            cols = [c for c in _SPLIT.split(s) if c]
            if len(cols) != 2:
                raise ValueError(f"{path}, line {lineno}: expected 2 columns "
                                 f"(time, angle_deg), got {len(cols)}: {s!r}")
            try:
                tv, av = float(cols[0]), float(cols[1])
            except ValueError:
                raise ValueError(f"{path}, line {lineno}: not a number: {s!r}") from None
            if not (math.isfinite(tv) and math.isfinite(av)):
                raise ValueError(f"{path}, line {lineno}: non-finite value: {s!r}")
            times.append(tv)
            angles.append(av)
            lines.append(lineno)
        if len(times) < 2:
            raise ValueError(f"{path}: roll table needs at least 2 data rows, "
                             f"got {len(times)}")
        t = np.array(times)
        bad = np.nonzero(np.diff(t) <= 0.0)[0]
        if bad.size:
            i = int(bad[0]) + 1
            raise ValueError(f"{path}, line {lines[i]}: times must be strictly "
                             f"increasing (t={t[i]} after t={t[i - 1]})")
        return cls(t, np.array(angles), after_end=after_end, fit_from=fit_from,
                   derivative_step=derivative_step)

    # ------------------------------------------------------------- fitting
    def fit(self):
        """Least-squares fit A sin(omega t + phi) + c to the rows with t >= fit_from.

        omega is first estimated from the FFT peak of the linearly detrended
        data (resampled uniformly), then refined by a bounded 1-D search
        (grid scan + golden section over +-1 FFT bin) minimising the residual
        of the linear least-squares fit of (sin omega t, cos omega t, 1).
        Sets and returns (A, omega, phi, c) in radians / rad/s.

        Every rank of a run, and every restart of it, fits for itself, so the fit must not
        depend on how the process is launched: LAPACK's least squares (np.linalg.lstsq,
        np.polyfit) sums in an order set by the number of BLAS threads, which follows the
        cores a rank may use (its last bits differed between 1 and 2 threads, and a run
        continued past the table's end parted from itself). The fits here solve the normal
        equations from exact sums instead (:func:`_least_squares`).
        """
        t, y = self._fit_rows()
        span = t[-1] - t[0]
        n = t.size
        tu = np.linspace(t[0], t[-1], n)
        yu = np.interp(tu, t, y)
        slope, intercept = _least_squares([tu - tu[0], np.ones_like(tu)], yu)
        yu = yu - (slope * (tu - tu[0]) + intercept)
        spec = np.abs(np.fft.rfft(yu))
        spec[0] = 0.0
        dt = span / (n - 1)
        freqs = np.fft.rfftfreq(n, dt)
        ipk = int(np.argmax(spec))
        w0 = 2.0 * math.pi * freqs[ipk]
        dw = 2.0 * math.pi / (n * dt)          # one FFT bin, rad/s
        lo, hi = max(w0 - dw, 0.25 * dw), w0 + dw

        one = np.ones_like(t)

        def solve(w):
            sin_wt, cos_wt = np.sin(w * t), np.cos(w * t)
            coef = _least_squares([sin_wt, cos_wt, one], y)
            r = y - (coef[0] * sin_wt + coef[1] * cos_wt + coef[2])
            return exact_sum(r * r), coef

        grid = np.linspace(lo, hi, 41)
        res = [solve(w)[0] for w in grid]
        j = int(np.argmin(res))
        a, b = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
        gr = (math.sqrt(5.0) - 1.0) / 2.0
        c1, c2 = b - gr * (b - a), a + gr * (b - a)
        f1, f2 = solve(c1)[0], solve(c2)[0]
        while b - a > 1e-12 * max(abs(b), 1.0):
            if f1 < f2:
                b, c2, f2 = c2, c1, f1
                c1 = b - gr * (b - a)
                f1 = solve(c1)[0]
            else:
                a, c1, f1 = c1, c2, f2
                c2 = a + gr * (b - a)
                f2 = solve(c2)[0]
        w = 0.5 * (a + b)
        ss, (ps, pc, c) = solve(w)
        self._fitted = (float(math.hypot(ps, pc)), float(w), float(math.atan2(pc, ps)),
                        float(c), float(math.sqrt(ss / t.size)))
        return self._fitted[:4]

    def fit_value(self, t):
        """theta_fit(t) (rad); requires :meth:`fit` to have been run."""
        if self._fitted is None:
            self.fit()
        t = np.asarray(t, dtype=np.float64)
        return (self.fit_amplitude * np.sin(self.fit_omega * t + self.fit_phase)
                + self.fit_offset)

    # ----------------------------------------------------------- evaluation
    @property
    def t_end(self) -> float:
        """Last tabulated time (s)."""
        return float(self.times[-1])

    def theta(self, t):
        """Roll angle (rad) at time(s) t (s); scalar in, float out."""
        ta, scalar = _scalar_or_array(t)
        th = np.interp(ta, self.times, self.angles)
        if self.after_end == "fit":
            late = ta > self.times[-1]
            if np.any(late):
                th = np.where(late, self.fit_value(ta), th)
        return _out(th, scalar)

    def angle(self, t):
        """(theta, omega, alpha) at time(s) t: rad, rad/s, rad/s^2 (centred differences)."""
        ta, scalar = _scalar_or_array(t)
        d = self.derivative_step
        th0 = np.asarray(self.theta(ta))
        thp = np.asarray(self.theta(ta + d))
        thm = np.asarray(self.theta(ta - d))
        om = (thp - thm) / (2.0 * d)
        al = (thp - 2.0 * th0 + thm) / (d * d)
        return _out(th0, scalar), _out(om, scalar), _out(al, scalar)


def _least_squares(columns, y):
    """The coefficients x minimising |sum_j x_j columns[j] - y|^2, from the normal equations
    G x = b (G_ij = sum_k c_ik c_jk, b_i = sum_k c_ik y_k) with every sum exact
    (parsph.exactsum) and G solved by Gaussian elimination with partial pivoting in Python
    floats: the same bits whatever the number of BLAS threads. For a few well-conditioned
    columns (a line; a sine, a cosine and a constant over several periods) the normal
    equations lose nothing that matters."""
    n = len(columns)
    g = [[exact_sum(columns[i] * columns[j]) for j in range(n)] for i in range(n)]
    b = [exact_sum(columns[i] * y) for i in range(n)]
    for k in range(n):
        pivot = max(range(k, n), key=lambda i: abs(g[i][k]))
        if g[pivot][k] == 0.0:
            raise ValueError("least squares: the columns are linearly dependent")
        g[k], g[pivot] = g[pivot], g[k]
        b[k], b[pivot] = b[pivot], b[k]
        for i in range(k + 1, n):
            f = g[i][k] / g[k][k]
            for j in range(k, n):
                g[i][j] -= f * g[k][j]
            b[i] -= f * b[k]
    x = [0.0] * n
    for k in reversed(range(n)):
        x[k] = (b[k] - sum(g[k][j] * x[j] for j in range(k + 1, n))) / g[k][k]
    return x


# --------------------------------------------------------------------------- #
# harmonic signal
# --------------------------------------------------------------------------- #
class Harmonic:
    """f(t) = A r(t) sin(2 pi t / T + phase), optionally ramped in.

    amplitude A (m for sway/heave, rad for roll), period T (s, > 0), phase
    (rad), ramp_periods n >= 0.  Ramp r(t) = (1 - cos(pi t / (n T))) / 2 for
    0 <= t < n T, 1 afterwards and 0 for t < 0; it is C1 at t = 0 and t = nT.
    n = 0 means no ramp (r = 1 for all t, including t < 0).
    """

    def __init__(self, amplitude, period, phase=0.0, ramp_periods=0.0):
        self.amplitude = _finite("amplitude", amplitude)
        self.period = _positive("period", period)
        self.phase = _finite("phase", phase)
        n = float(ramp_periods)
        if not math.isfinite(n) or n < 0.0:
            raise ValueError(f"ramp_periods must be >= 0, got {ramp_periods}")
        self.ramp_periods = n

    @property
    def omega(self) -> float:
        """Angular frequency 2 pi / T (rad/s)."""
        return 2.0 * math.pi / self.period

    def ramp(self, t):
        """(r, r', r'') at time(s) t."""
        ta, scalar = _scalar_or_array(t)
        if self.ramp_periods == 0.0:
            one = np.ones_like(ta)
            zero = np.zeros_like(ta)
            return _out(one, scalar), _out(zero, scalar), _out(zero, scalar)
        tau = self.ramp_periods * self.period
        q = math.pi / tau
        inside = (ta >= 0.0) & (ta < tau)
        r = np.where(ta >= tau, 1.0, np.where(inside, 0.5 * (1.0 - np.cos(q * ta)), 0.0))
        r1 = np.where(inside, 0.5 * q * np.sin(q * ta), 0.0)
        r2 = np.where(inside, 0.5 * q * q * np.cos(q * ta), 0.0)
        return _out(r, scalar), _out(r1, scalar), _out(r2, scalar)

    def _ramp_scalar(self, t):
        if self.ramp_periods == 0.0:
            return 1.0, 0.0, 0.0
        tau = self.ramp_periods * self.period
        if t >= tau:
            return 1.0, 0.0, 0.0
        if t < 0.0:
            return 0.0, 0.0, 0.0
        q = math.pi / tau
        return (0.5 * (1.0 - math.cos(q * t)), 0.5 * q * math.sin(q * t),
                0.5 * q * q * math.cos(q * t))

    def evaluate(self, t):
        """(f, f', f'') at time(s) t, analytically (ramp included)."""
        if isinstance(t, (float, int)):           # fast scalar path (same formulas)
            w = self.omega
            ph = w * t + self.phase
            s, c = math.sin(ph), math.cos(ph)
            r, r1, r2 = self._ramp_scalar(float(t))
            A = self.amplitude
            return (A * r * s, A * (r1 * s + r * w * c),
                    A * (r2 * s + 2.0 * r1 * w * c - r * w * w * s))
        ta, scalar = _scalar_or_array(t)
        w = self.omega
        ph = w * ta + self.phase
        s, c = np.sin(ph), np.cos(ph)
        r, r1, r2 = (np.asarray(v) for v in self.ramp(ta))
        A = self.amplitude
        f = A * r * s
        f1 = A * (r1 * s + r * w * c)
        f2 = A * (r2 * s + 2.0 * r1 * w * c - r * w * w * s)
        return _out(f, scalar), _out(f1, scalar), _out(f2, scalar)

    def __call__(self, t):
        """f(t) only."""
        return self.evaluate(t)[0]


# --------------------------------------------------------------------------- #
# full tank motion
# --------------------------------------------------------------------------- #
class TankMotion:
    """Rigid tank motion: roll about ``pivot`` plus sway (x) and heave (z).

    pivot : (2,) tank-frame point (m) about which the tank rolls.
    roll_table : optional :class:`RollTable` (tabulated roll).
    roll : optional :class:`Harmonic`, amplitude in radians (added to the table).
    sway, heave : optional :class:`Harmonic`, amplitudes in metres.
    """

    def __init__(self, pivot=(0.0, 0.0), roll_table=None, roll=None, sway=None,
                 heave=None):
        p = np.asarray(pivot, dtype=np.float64).ravel()
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ValueError(f"pivot must be 2 finite numbers (x, z), got {pivot!r}")
        if roll_table is not None and not isinstance(roll_table, RollTable):
            raise ValueError(f"roll_table must be a RollTable, got {type(roll_table).__name__}")
        for name, h in (("roll", roll), ("sway", sway), ("heave", heave)):
            if h is not None and not isinstance(h, Harmonic):
                raise ValueError(f"{name} must be a Harmonic, got {type(h).__name__}")
        self.pivot = p
        self.roll_table = roll_table
        self.roll = roll
        self.sway = sway
        self.heave = heave

    @property
    def is_moving(self) -> bool:
        """False when no motion component is given (tank fixed in the world)."""
        return any(c is not None for c in (self.roll_table, self.roll, self.sway, self.heave))

    def angle(self, t):
        """(theta, omega, alpha): roll angle (rad), rate (rad/s), acceleration (rad/s^2)."""
        th = om = al = 0.0
        if self.roll_table is not None:
            a, b, c = self.roll_table.angle(t)
            th, om, al = th + a, om + b, al + c
        if self.roll is not None:
            a, b, c = self.roll.evaluate(t)
            th, om, al = th + a, om + b, al + c
        return th, om, al

    def offset(self, t):
        """(s, s_dot, s_ddot): translation (m), velocity (m/s), acceleration (m/s^2),
        each a length-2 array (sway, heave); t is a scalar time (s)."""
        s = np.zeros(2)
        sd = np.zeros(2)
        sdd = np.zeros(2)
        for i, h in ((0, self.sway), (1, self.heave)):
            if h is not None:
                s[i], sd[i], sdd[i] = h.evaluate(float(t))
        return s, sd, sdd

    @staticmethod
    def _rot(theta):
        c, s = math.cos(theta), math.sin(theta)
        return np.array([[c, -s], [s, c]])

    def rotation(self, t):
        """Rotation matrix R(theta(t)) (2, 2)."""
        return self._rot(float(self.angle(float(t))[0]))

    def place(self, X, t):
        """World positions, velocities and accelerations of tank-frame points.

        X : (n, 2) tank-frame positions (m); t : time (s).
        x = R (X - p) + p + s,
        v = omega J R (X - p) + s_dot,
        a = alpha J R (X - p) - omega^2 R (X - p) + s_ddot,   J = [[0, -1], [1, 0]].
        Always computed from the reference X, so repeated calls never drift.
        Returns three (n, 2) float64 arrays.
        """
        t = float(t)
        X = np.asarray(X, dtype=np.float64)
        th, om, al = self.angle(t)
        s, sd, sdd = self.offset(t)
        c, sn = math.cos(th), math.sin(th)
        # Element-wise arithmetic, not matmul: BLAS may fuse multiply-adds differently for
        # different array lengths, and positions must be bit-identical on any rank count.
        X0 = X[:, 0] - self.pivot[0]
        X1 = X[:, 1] - self.pivot[1]
        d = np.empty_like(X)
        d[:, 0] = c * X0 - sn * X1                       # R (X - p)
        d[:, 1] = sn * X0 + c * X1
        x = d + (self.pivot + s)
        v = np.empty_like(X)
        v[:, 0] = -om * d[:, 1] + sd[0]                  # omega J d + s_dot
        v[:, 1] = om * d[:, 0] + sd[1]
        w2 = om * om
        a = np.empty_like(X)
        a[:, 0] = -w2 * d[:, 0] - al * d[:, 1] + sdd[0]  # (alpha J - omega^2) d + s_ddot
        a[:, 1] = -w2 * d[:, 1] + al * d[:, 0] + sdd[1]
        return x, v, a

    def to_tank_frame(self, x, t):
        """Inverse of :meth:`place` for positions: X = R^T (x - p - s) + p."""
        t = float(t)
        x = np.asarray(x, dtype=np.float64)
        th = float(self.angle(t)[0])
        c, sn = math.cos(th), math.sin(th)
        s = self.offset(t)[0]
        d0 = x[:, 0] - self.pivot[0] - s[0]
        d1 = x[:, 1] - self.pivot[1] - s[1]
        X = np.empty_like(x)     # element-wise, as in place(): the same bits on any split
        X[:, 0] = c * d0 + sn * d1 + self.pivot[0]
        X[:, 1] = -sn * d0 + c * d1 + self.pivot[1]
        return X

    def rotate_vectors(self, n, t):
        """Rotate tank-frame vectors (e.g. wall normals) to the world frame: R n."""
        n = np.asarray(n, dtype=np.float64)
        th = float(self.angle(float(t))[0])
        c, sn = math.cos(th), math.sin(th)
        out = np.empty_like(n)
        out[:, 0] = c * n[:, 0] - sn * n[:, 1]
        out[:, 1] = sn * n[:, 0] + c * n[:, 1]
        return out
